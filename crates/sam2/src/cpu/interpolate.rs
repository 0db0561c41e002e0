//! `F.interpolate` for `[B, C, H, W]` f32 tensors: bicubic and bilinear with
//! `align_corners=False`, written to give PyTorch's CPU results.
//!
//! candle has no bicubic resize and its bilinear differs at the borders, and the reference
//! uses both where values matter: the Hiera background position embedding is a bicubic resize
//! (`hieradet.py`, `_get_pos_embed`), and every mask the predictor emits or feeds to its memory
//! is a bilinear upsampling of the low-resolution logits. PyTorch's kernel
//! (`aten/src/ATen/native/cpu/UpSampleKernel.cpp`, `upsample_generic_Nd_kernel_impl`) computes,
//! in the input's precision (f32 here): the scale `in/out`, the source coordinate
//! `scale * (dst + 0.5) - 0.5` (clamped at 0 for linear, not for cubic), index and fraction,
//! the per-axis weights (cubic convolution with A = -0.75), then for each output point
//! `sum_i wy_i * (sum_j wx_j * x[y_i][x_j])` with indices clamped to the border, summed in
//! that order. This file does exactly that.

use super::op::par_build;
use candle_core::{Device, Tensor};

/// One output coordinate's taps: input indices and weights.
struct Taps {
    idx: Vec<[usize; 4]>,
    w: Vec<[f32; 4]>,
    n: usize,
}

fn cubic_conv1(x: f32, a: f32) -> f32 {
    ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
}

fn cubic_conv2(x: f32, a: f32) -> f32 {
    ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
}

fn cubic_taps(in_size: usize, out_size: usize) -> Taps {
    const A: f32 = -0.75;
    let scale = in_size as f32 / out_size as f32;
    let mut idx = Vec::with_capacity(out_size);
    let mut w = Vec::with_capacity(out_size);
    for o in 0..out_size {
        let real = scale * (o as f32 + 0.5) - 0.5;
        let i0 = (real.floor() as i64).min(in_size as i64 - 1);
        let t = (real - i0 as f32).clamp(0.0, 1.0);
        w.push([
            cubic_conv2(t + 1.0, A),
            cubic_conv1(t, A),
            cubic_conv1(1.0 - t, A),
            cubic_conv2(2.0 - t, A),
        ]);
        let clampi = |i: i64| i.clamp(0, in_size as i64 - 1) as usize;
        idx.push([clampi(i0 - 1), clampi(i0), clampi(i0 + 1), clampi(i0 + 2)]);
    }
    Taps { idx, w, n: 4 }
}

fn linear_taps(in_size: usize, out_size: usize) -> Taps {
    let scale = in_size as f32 / out_size as f32;
    let mut idx = Vec::with_capacity(out_size);
    let mut w = Vec::with_capacity(out_size);
    for o in 0..out_size {
        let real = (scale * (o as f32 + 0.5) - 0.5).max(0.0);
        let i0 = (real.floor() as i64).min(in_size as i64 - 1) as usize;
        let lambda = (real - i0 as f32).clamp(0.0, 1.0);
        let i1 = if i0 + 1 < in_size { i0 + 1 } else { i0 };
        w.push([1.0 - lambda, lambda, 0.0, 0.0]);
        idx.push([i0, i1, i1, i1]);
    }
    Taps { idx, w, n: 2 }
}

fn resize_planes(
    data: &[f32],
    planes: usize,
    (h, w): (usize, usize),
    (oh, ow): (usize, usize),
    ty: &Taps,
    tx: &Taps,
) -> Vec<f32> {
    // One output row per task (a mask upsampled to 1024 px is one plane).
    par_build(planes * oh * ow, ow, |r, dst| {
        let (p, oy) = (r / oh, r % oh);
        let src = &data[p * h * w..(p + 1) * h * w];
        let (iy, wy) = (&ty.idx[oy], &ty.w[oy]);
        for ((ix, wx), out) in tx.idx.iter().zip(&tx.w).zip(dst.iter_mut()) {
            // Sequential sums in PyTorch's order: first tap, then += the others.
            let row = |r: usize| {
                let base = &src[iy[r] * w..iy[r] * w + w];
                let mut acc = base[ix[0]] * wx[0];
                for (&i, &wj) in ix.iter().zip(wx.iter()).take(tx.n).skip(1) {
                    acc += base[i] * wj;
                }
                acc
            };
            let mut acc = row(0) * wy[0];
            for (r, &wr) in wy.iter().enumerate().take(ty.n).skip(1) {
                acc += row(r) * wr;
            }
            *out = acc;
        }
    })
}

/// Interpolation mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// `mode="bicubic", align_corners=False`.
    Bicubic,
    /// `mode="bilinear", align_corners=False` (no antialias).
    Bilinear,
}

/// Resizes a slice of `planes` row-major `h x w` planes to `oh x ow`.
pub fn resize_slice(
    data: &[f32],
    planes: usize,
    hw: (usize, usize),
    out_hw: (usize, usize),
    mode: Mode,
) -> Vec<f32> {
    let (ty, tx) = match mode {
        Mode::Bicubic => (cubic_taps(hw.0, out_hw.0), cubic_taps(hw.1, out_hw.1)),
        Mode::Bilinear => (linear_taps(hw.0, out_hw.0), linear_taps(hw.1, out_hw.1)),
    };
    resize_planes(data, planes, hw, out_hw, &ty, &tx)
}

/// `F.interpolate(x, size=(oh, ow), mode=..., align_corners=False)` for a `[B, C, H, W]`
/// tensor (computed on the CPU, returned on `x`'s device).
pub fn interpolate(
    x: &Tensor,
    (oh, ow): (usize, usize),
    mode: Mode,
) -> candle_core::Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if (h, w) == (oh, ow) {
        return Ok(x.clone());
    }
    let data = x
        .to_device(&Device::Cpu)?
        .to_dtype(candle_core::DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    let out = resize_slice(&data, b * c, (h, w), (oh, ow), mode);
    Tensor::from_vec(out, (b, c, oh, ow), x.device())
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // reference values as PyTorch printed them
mod tests {
    use super::*;

    fn input() -> Tensor {
        // x = a*a*0.1 - a for a = 0..11, shape [1, 1, 3, 4].
        let v: Vec<f32> = (0..12)
            .map(|a| {
                let a = a as f32;
                a * a * 0.1 - a
            })
            .collect();
        Tensor::from_vec(v, (1, 1, 3, 4), &Device::Cpu).unwrap()
    }

    fn check(got: Tensor, want: &[f32]) {
        let got = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(got.len(), want.len());
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 2e-6, "element {i}: {g} vs {w}");
        }
    }

    // Expected values printed by PyTorch 2.15 (CPU) for the same input:
    // F.interpolate(x, size=..., mode=..., align_corners=False).flatten().tolist()
    #[test]
    fn bicubic_upsampling_matches_pytorch() {
        let want = [
            0.327_314_65,
            -0.054_666_314,
            -0.654_629_7,
            -1.172_300_3,
            -1.592_084_9,
            -1.951_230_6,
            -2.157_228_2,
            -0.924_588_03,
            -1.181_827_2,
            -1.578_312_8,
            -1.897_099_9,
            -2.118_001,
            -2.273_669,
            -2.354_925_6,
            -2.390_079_5,
            -2.440_224,
            -2.498_897_3,
            -2.4875,
            -2.378_216_5,
            -2.196_073,
            -2.070_235,
            -2.127_57,
            -1.970_620_8,
            -1.691_481_8,
            -1.349_899_5,
            -0.910_431_1,
            -0.390_476_2,
            -0.057_543_475,
            -1.600_272_2,
            -1.318_582_1,
            -0.835_965_3,
            -0.295_499_86,
            0.342_852_3,
            1.066_284_3,
            1.523_958_4,
        ];
        check(interpolate(&input(), (5, 7), Mode::Bicubic).unwrap(), &want);
    }

    #[test]
    fn bicubic_downsampling_matches_pytorch() {
        let want = [
            -0.669_571_16,
            -1.629_687_4,
            -2.172_211_9,
            -1.800_105_1,
            -0.982_812_35,
            0.252_072_24,
        ];
        check(interpolate(&input(), (2, 3), Mode::Bicubic).unwrap(), &want);
    }

    #[test]
    fn bilinear_matches_pytorch() {
        let want = [
            0.0,
            -0.321_428_6,
            -0.835_714_3,
            -1.250_000_1,
            -1.635_714_4,
            -1.921_428_6,
            -2.1,
            -0.960_000_1,
            -1.167_142_9,
            -1.498_571_4,
            -1.73,
            -1.932_857_1,
            -2.035_714_1,
            -2.1,
            -2.400_000_1,
            -2.435_714_2,
            -2.492_857_2,
            -2.45,
            -2.378_571_3,
            -2.207_142_6,
            -2.1,
            -1.919_999_8,
            -1.784_285_4,
            -1.567_142_5,
            -1.249_999_5,
            -0.904_285_13,
            -0.458_570_7,
            -0.179_999_3,
            -1.6,
            -1.349_999_8,
            -0.949_999_6,
            -0.449_999_7,
            0.078_571_685,
            0.707_143_3,
            1.100_000_3,
        ];
        check(
            interpolate(&input(), (5, 7), Mode::Bilinear).unwrap(),
            &want,
        );
        let want_down = [
            -0.716_666_7,
            -1.55,
            -2.05,
            -1.716_666_6,
            -0.949_999_8,
            0.150_000_41,
        ];
        check(
            interpolate(&input(), (2, 3), Mode::Bilinear).unwrap(),
            &want_down,
        );
    }
}
