//! `sam2/modeling/position_encoding.py`: the sine encoding of feature maps (FPN levels and
//! memories), the random-Fourier encoding of prompt points, and 2-D axial rotary encoding
//! (RoPE) for memory attention, with real arithmetic in place of `torch.polar` /
//! `view_as_complex`.
//!
//! All tables depend only on sizes (and, for the random encoding, one buffer), so they are
//! built once at load and reused for every frame.

use crate::config::PositionEmbeddingSineConfig;
use crate::cpu::{self, F32Kernel};
use candle_core::{Device, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;
use std::sync::Arc;

/// `PositionEmbeddingSine`.
#[derive(Debug, Clone)]
pub struct PositionEmbeddingSine {
    /// Half the output channels (the reference's `self.num_pos_feats`).
    pub num_pos_feats: usize,
    /// Frequency base.
    pub temperature: f32,
    /// Normalise to 0..scale.
    pub normalize: bool,
    /// Scale (2 pi by default).
    pub scale: f32,
}

impl PositionEmbeddingSine {
    /// From its config.
    pub fn new(c: &PositionEmbeddingSineConfig) -> Self {
        PositionEmbeddingSine {
            num_pos_feats: c.num_pos_feats / 2,
            temperature: c.temperature as f32,
            normalize: c.normalize,
            scale: c.scale.unwrap_or(2.0 * std::f64::consts::PI) as f32,
        }
    }

    /// The `[1, 2 * num_pos_feats, h, w]` encoding (`_pe(1, device, h, w)`), y channels first.
    pub fn encode(&self, h: usize, w: usize, dev: &Device) -> candle_core::Result<Tensor> {
        let n = self.num_pos_feats;
        let dim_t: Vec<f32> = (0..n)
            .map(|i| self.temperature.powf(2.0 * ((i / 2) as f32) / n as f32))
            .collect();
        let eps = 1e-6f32;
        let embed = |i: usize, size: usize| {
            let v = (i + 1) as f32;
            if self.normalize {
                v / (size as f32 + eps) * self.scale
            } else {
                v
            }
        };
        let mut out = vec![0f32; 2 * n * h * w];
        for y in 0..h {
            let ye = embed(y, h);
            for x in 0..w {
                let xe = embed(x, w);
                for k in 0..n {
                    // Even channels take sin, odd channels cos (the stack + flatten of the
                    // reference interleaves them).
                    let (py, px) = (ye / dim_t[k], xe / dim_t[k]);
                    let (vy, vx) = if k % 2 == 0 {
                        (py.sin(), px.sin())
                    } else {
                        (py.cos(), px.cos())
                    };
                    out[(k * h + y) * w + x] = vy;
                    out[((n + k) * h + y) * w + x] = vx;
                }
            }
        }
        Tensor::from_vec(out, (1, 2 * n, h, w), dev)
    }
}

/// `PositionEmbeddingRandom`: random spatial frequencies (`positional_encoding_gaussian_matrix`,
/// `[2, num_pos_feats]`, a buffer in the checkpoint).
#[derive(Debug, Clone)]
pub struct PositionEmbeddingRandom {
    /// `positional_encoding_gaussian_matrix`, row-major `[2, n]`.
    pub positional_encoding_gaussian_matrix: Vec<f32>,
    /// `n`.
    pub num_pos_feats: usize,
}

impl PositionEmbeddingRandom {
    /// Loads the buffer under `vb` (`sam_prompt_encoder.pe_layer`).
    pub fn new(num_pos_feats: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let m = vb.get((2, num_pos_feats), "positional_encoding_gaussian_matrix")?;
        Ok(PositionEmbeddingRandom {
            positional_encoding_gaussian_matrix: m.flatten_all()?.to_vec1::<f32>()?,
            num_pos_feats,
        })
    }

    // `_pe_encoding` of one point in 0..1 coordinates: [sin(2 pi c G), cos(2 pi c G)].
    fn encode_point(&self, x: f32, y: f32, out: &mut Vec<f32>) {
        let n = self.num_pos_feats;
        let g = &self.positional_encoding_gaussian_matrix;
        let (cx, cy) = (2.0 * x - 1.0, 2.0 * y - 1.0);
        let two_pi = (2.0 * std::f64::consts::PI) as f32;
        let start = out.len();
        out.resize(start + 2 * n, 0.0);
        for k in 0..n {
            let v = two_pi * (cx * g[k] + cy * g[n + k]);
            out[start + k] = v.sin();
            out[start + n + k] = v.cos();
        }
    }

    /// `forward((h, w))`: the dense `[1, 2n, h, w]` encoding of pixel centres.
    pub fn dense(&self, h: usize, w: usize, dev: &Device) -> candle_core::Result<Tensor> {
        let c = 2 * self.num_pos_feats;
        let mut hwc = Vec::with_capacity(h * w * c);
        for y in 0..h {
            for x in 0..w {
                // cumsum of ones - 0.5, divided by the size, in f32.
                let xe = ((x + 1) as f32 - 0.5) / w as f32;
                let ye = ((y + 1) as f32 - 0.5) / h as f32;
                self.encode_point(xe, ye, &mut hwc);
            }
        }
        Tensor::from_vec(hwc, (h, w, c), dev)?
            .permute((2, 0, 1))?
            .contiguous()?
            .unsqueeze(0)
    }

    /// `forward_with_coords`: `[N, 2n]` encodings of pixel coordinates `(x, y)` in an image of
    /// `(h, w)` pixels.
    pub fn with_coords(
        &self,
        coords: &[[f32; 2]],
        (h, w): (usize, usize),
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let mut out = Vec::with_capacity(coords.len() * 2 * self.num_pos_feats);
        for c in coords {
            self.encode_point(c[0] / w as f32, c[1] / h as f32, &mut out);
        }
        Tensor::from_vec(out, (coords.len(), 2 * self.num_pos_feats), dev)
    }
}

/// 2-D axial rotary position encoding (`compute_axial_cis` + `apply_rotary_enc`), as cos/sin
/// tables of shape `[N, dim / 2, 1]` for the N = end_x * end_y tokens of a feature map.
///
/// The reference views consecutive channel pairs `(2p, 2p+1)` as a complex number and multiplies
/// it by `exp(i * angle_p)`; the first `dim / 4` pairs rotate with the x position, the rest with
/// the y position. Here: `out_2p = a cos - b sin`, `out_2p+1 = a sin + b cos`.
#[derive(Debug, Clone)]
pub struct AxialRope {
    /// `cos(angle)`, `[N, dim/2, 1]`.
    pub cos: Tensor,
    /// `sin(angle)`, `[N, dim/2, 1]`.
    pub sin: Tensor,
    /// Tokens per map.
    pub n: usize,
    /// Channels per head.
    pub dim: usize,
    // The same tables, `[N, dim/2]`, for the CPU kernel.
    cos_host: Arc<[f32]>,
    sin_host: Arc<[f32]>,
}

impl AxialRope {
    /// Tables for a `end_x x end_y` map and head dim `dim` (a multiple of 4).
    pub fn new(
        dim: usize,
        end_x: usize,
        end_y: usize,
        theta: f32,
        dev: &Device,
    ) -> candle_core::Result<Self> {
        let q = dim / 4;
        // freqs = 1 / theta^(arange(0, dim, 4)[:dim/4] / dim), in f32.
        let freqs: Vec<f32> = (0..q)
            .map(|i| 1.0 / theta.powf((4 * i) as f32 / dim as f32))
            .collect();
        let n = end_x * end_y;
        let mut cos = Vec::with_capacity(n * 2 * q);
        let mut sin = Vec::with_capacity(n * 2 * q);
        for t in 0..n {
            let tx = (t % end_x) as f32;
            let ty = (t / end_x) as f32;
            for (pos, f) in [(tx, &freqs), (ty, &freqs)] {
                for &fr in f.iter() {
                    let a = pos * fr;
                    cos.push(a.cos());
                    sin.push(a.sin());
                }
            }
        }
        Ok(AxialRope {
            cos: Tensor::from_slice(&cos, (n, 2 * q, 1), dev)?,
            sin: Tensor::from_slice(&sin, (n, 2 * q, 1), dev)?,
            n,
            dim,
            cos_host: cos.into(),
            sin_host: sin.into(),
        })
    }

    /// Rotates `x` (`[B, H, L, dim]`) where `L = r * N`: the same table repeated `r` times
    /// along the tokens (`repeat_freqs_k` of the reference; r = 1 for queries).
    pub fn apply(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.apply_except_last(x, 0)
    }

    /// [`Self::apply`] to all but the last `exclude` tokens of each head, which pass unchanged
    /// (memory attention's object-pointer tokens, `num_k_exclude_rope`).
    pub fn apply_except_last(&self, x: &Tensor, exclude: usize) -> candle_core::Result<Tensor> {
        let (b, h, l, d) = x.dims4()?;
        let rotate = l.saturating_sub(exclude);
        if d != self.dim || exclude > l || rotate % self.n != 0 {
            candle_core::bail!(
                "RoPE on [{b}, {h}, {l}, {d}] (last {exclude} excluded): tables are for {} tokens of dim {}",
                self.n,
                self.dim
            );
        }
        if cpu::cpu_f32(x) {
            let kernel = RopeKernel {
                rope: self,
                tokens: l,
                rotate,
            };
            return cpu::apply1(x, &kernel);
        }
        if rotate == 0 {
            return Ok(x.clone());
        }
        if exclude == 0 {
            return self.apply_by_tensor_ops(x);
        }
        let rotated = self.apply_by_tensor_ops(&x.narrow(2, 0, rotate)?)?;
        Tensor::cat(&[rotated, x.narrow(2, rotate, exclude)?], 2)
    }

    // The rotation as tensor operations (other devices; the reference for the CPU kernel).
    fn apply_by_tensor_ops(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, h, l, d) = x.dims4()?;
        let r = l / self.n;
        let xr = x.reshape((b * h * r, self.n, d / 2, 2))?;
        let a = xr.narrow(3, 0, 1)?;
        let bb = xr.narrow(3, 1, 1)?;
        let c = self.cos.unsqueeze(0)?;
        let s = self.sin.unsqueeze(0)?;
        let re = (a.broadcast_mul(&c)? - bb.broadcast_mul(&s)?)?;
        let im = (a.broadcast_mul(&s)? + bb.broadcast_mul(&c)?)?;
        Tensor::cat(&[re, im], 3)?.reshape((b, h, l, d))
    }
}

// The rotation in one pass over contiguous f32 rows. Why by hand: the tensor form above runs as
// strided views, four broadcast products, two sums and a concatenation, each a pass over the
// keys; for memory attention's 28k rotated keys per layer that was a visible share of the frame.
// The arithmetic per pair is the same (`a c - b s`, `a s + b c`, no fused multiply-add), so
// results are identical.
struct RopeKernel<'a> {
    rope: &'a AxialRope,
    // Tokens per head, and how many of them (from the first) are rotated.
    tokens: usize,
    rotate: usize,
}

impl F32Kernel<1> for RopeKernel<'_> {
    const NAME: &'static str = "sam2-axial-rope";
    const INPUTS: [&'static str; 1] = ["x"];

    fn forward(&self, [x]: [&[f32]; 1], [shape]: [&Shape; 1]) -> Option<(Vec<f32>, Shape)> {
        let (d, n) = (self.rope.dim, self.rope.n);
        let half = d / 2;
        let (cos, sin) = (&*self.rope.cos_host, &*self.rope.sin_host);
        let mut out = cpu::zeros_par(x.len());
        const ROWS: usize = 64;
        out.par_chunks_mut(ROWS * d)
            .zip(x.par_chunks(ROWS * d))
            .enumerate()
            .for_each(|(chunk, (o, x))| {
                for (j, (o, x)) in o.chunks_exact_mut(d).zip(x.chunks_exact(d)).enumerate() {
                    let t = (chunk * ROWS + j) % self.tokens.max(1);
                    if t >= self.rotate {
                        o.copy_from_slice(x);
                        continue;
                    }
                    let p = t % n;
                    let (c, s) = (&cos[p * half..][..half], &sin[p * half..][..half]);
                    for i in 0..half {
                        let (a, b) = (x[2 * i], x[2 * i + 1]);
                        o[2 * i] = a * c[i] - b * s[i];
                        o[2 * i + 1] = a * s[i] + b * c[i];
                    }
                }
            });
        Some((out, shape.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_kernel_equals_the_tensor_form_bit_for_bit() {
        let dev = Device::Cpu;
        let rope = AxialRope::new(16, 4, 3, 10000.0, &dev).unwrap();
        // Two heads, the table repeated three times along the tokens (memory keys).
        let x = crate::test_util::randn(801, 0f32, 2.0, (1, 2, 36, 16), &dev).unwrap();
        let got = rope.apply(&x).unwrap().flatten_all().unwrap();
        let want = rope.apply_by_tensor_ops(&x).unwrap().flatten_all().unwrap();
        assert_eq!(
            got.to_vec1::<f32>().unwrap(),
            want.to_vec1::<f32>().unwrap()
        );
        assert!(rope.apply(&x.narrow(2, 0, 35).unwrap()).is_err());
        // Object-pointer tokens at the end of each head pass unchanged.
        let x = crate::test_util::randn(802, 0f32, 2.0, (1, 2, 40, 16), &dev).unwrap();
        let got = rope.apply_except_last(&x, 4).unwrap();
        let want = Tensor::cat(
            &[
                rope.apply_by_tensor_ops(&x.narrow(2, 0, 36).unwrap())
                    .unwrap(),
                x.narrow(2, 36, 4).unwrap(),
            ],
            2,
        )
        .unwrap();
        assert_eq!(
            got.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            want.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
        assert!(rope.apply_except_last(&x, 5).is_err());
    }

    #[test]
    fn rope_preserves_norms_and_rotates_by_position() {
        let dev = Device::Cpu;
        let rope = AxialRope::new(8, 3, 2, 10000.0, &dev).unwrap();
        let x = Tensor::ones((1, 1, 6, 8), candle_core::DType::F32, &dev).unwrap();
        let y = rope.apply(&x).unwrap();
        let v = y.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Token 0 (x = 0, y = 0): no rotation.
        assert!(v[..8].iter().all(|&a| (a - 1.0).abs() < 1e-6));
        // Token 1 (x = 1, y = 0): first pair rotated by angle 1 (freq 1): (cos1 - sin1, sin1 + cos1).
        assert!((v[8] - (1f32.cos() - 1f32.sin())).abs() < 1e-6);
        assert!((v[9] - (1f32.sin() + 1f32.cos())).abs() < 1e-6);
        // y pairs of token 1 are untouched (y = 0).
        assert!((v[8 + 4] - 1.0).abs() < 1e-6 && (v[8 + 7] - 1.0).abs() < 1e-6);
        // Token 3 (x = 0, y = 1): y pairs rotate, x pairs do not.
        assert!((v[24] - 1.0).abs() < 1e-6);
        assert!((v[28] - (1f32.cos() - 1f32.sin())).abs() < 1e-6);
        // Norm of every pair kept.
        for p in v.chunks(2) {
            assert!((p[0] * p[0] + p[1] * p[1] - 2.0).abs() < 1e-5);
        }
    }

    #[test]
    fn sine_encoding_channels_are_sin_then_cos() {
        let pe = PositionEmbeddingSine::new(&PositionEmbeddingSineConfig {
            num_pos_feats: 4,
            temperature: 10000.0,
            normalize: true,
            scale: None,
        });
        let t = pe.encode(2, 3, &Device::Cpu).unwrap();
        assert_eq!(t.dims(), &[1, 4, 2, 3]);
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // channel 0 = sin(y_embed), y_embed of row 0 = 1/(2+eps)*2pi = pi.
        let ye = 1.0f32 / (2.0 + 1e-6) * (2.0 * std::f64::consts::PI) as f32;
        assert!((v[0] - ye.sin()).abs() < 1e-6);
        // channel 1 = cos(y_embed / 1) (dim_t[1] = 10000^(0) = 1).
        assert!((v[6] - ye.cos()).abs() < 1e-6);
    }
}
