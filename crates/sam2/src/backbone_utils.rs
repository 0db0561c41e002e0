//! `sam2/modeling/backbones/utils.py`: window partitioning and the patch embedding.

use candle_core::{CpuStorage, CustomOp1, DType, Layout, Module, Shape, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};
use rayon::prelude::*;

/// `window_partition`: `[B, H, W, C]` -> `[B * nW, ws, ws, C]`, zero-padding H and W up to
/// multiples of `ws`. Returns the windows and the padded size.
pub fn window_partition(x: &Tensor, ws: usize) -> candle_core::Result<(Tensor, (usize, usize))> {
    let (b, h, w, c) = x.dims4()?;
    if ws == 0 {
        candle_core::bail!("window size 0");
    }
    let pad_h = (ws - h % ws) % ws;
    let pad_w = (ws - w % ws) % ws;
    let (hp, wp) = (h + pad_h, w + pad_w);
    if x.device().is_cpu() && x.dtype() == DType::F32 {
        let op = WindowShuffle {
            ws,
            hw: (h, w),
            padded: (hp, wp),
            to_windows: true,
        };
        return Ok((x.contiguous()?.apply_op1_no_bwd(&op)?, (hp, wp)));
    }
    let mut x = x.clone();
    if pad_h > 0 {
        x = x.pad_with_zeros(1, 0, pad_h)?;
    }
    if pad_w > 0 {
        x = x.pad_with_zeros(2, 0, pad_w)?;
    }
    let windows = x
        .reshape((b, hp / ws, ws, wp / ws, ws, c))?
        .permute((0, 1, 3, 2, 4, 5))?
        .contiguous()?
        .reshape((b * (hp / ws) * (wp / ws), ws, ws, c))?;
    Ok((windows, (hp, wp)))
}

/// `window_unpartition`: the inverse of [`window_partition`], cropping the padding.
pub fn window_unpartition(
    windows: &Tensor,
    ws: usize,
    (hp, wp): (usize, usize),
    (h, w): (usize, usize),
) -> candle_core::Result<Tensor> {
    let nw = (hp / ws.max(1)) * (wp / ws.max(1));
    let (n, wh, ww, _) = windows.dims4()?;
    if ws == 0 || nw == 0 || n % nw != 0 || (wh, ww) != (ws, ws) || h > hp || w > wp {
        candle_core::bail!(
            "window_unpartition: {:?} windows of {ws} for {hp}x{wp} cropped to {h}x{w}",
            windows.dims()
        );
    }
    let b = windows.dim(0)? / nw;
    let c = windows.dim(3)?;
    if windows.device().is_cpu() && windows.dtype() == DType::F32 {
        let op = WindowShuffle {
            ws,
            hw: (h, w),
            padded: (hp, wp),
            to_windows: false,
        };
        return windows.contiguous()?.apply_op1_no_bwd(&op);
    }
    let mut x = windows
        .reshape((b, hp / ws, wp / ws, ws, ws, c))?
        .permute((0, 1, 3, 2, 4, 5))?
        .contiguous()?
        .reshape((b, hp, wp, c))?;
    if hp > h || wp > w {
        x = x.narrow(1, 0, h)?.narrow(2, 0, w)?.contiguous()?;
    }
    Ok(x)
}

// Window partition / unpartition on the CPU in one parallel pass that also pads or crops.
// Why by hand: the tensor form is a pad copy, a 6-D permute copy and a crop copy, each a
// serial strided loop in candle (~50 ms of a 1024-px encoding).
struct WindowShuffle {
    ws: usize,
    hw: (usize, usize),
    padded: (usize, usize),
    to_windows: bool,
}

impl CustomOp1 for WindowShuffle {
    fn name(&self) -> &'static str {
        "sam2-window-shuffle"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let src = crate::kernels::contiguous_f32(storage, layout)?;
        let ws = self.ws;
        let ((h, w), (hp, wp)) = (self.hw, self.padded);
        let (nh, nw) = (hp / ws, wp / ws);
        let c = layout.shape().dims()[3];
        if self.to_windows {
            let b = layout.shape().dims()[0];
            let mut out = crate::kernels::zeros_par(b * nh * nw * ws * ws * c);
            // One window per task; rows and columns past the image stay zero (the padding).
            out.par_chunks_mut((ws * ws * c).max(1))
                .enumerate()
                .for_each(|(win, o)| {
                    let (bi, wy, wx) = (win / (nh * nw), (win / nw) % nh, win % nw);
                    let run = ws.min(w.saturating_sub(wx * ws));
                    for r in 0..ws {
                        let y = wy * ws + r;
                        if y >= h || run == 0 {
                            continue;
                        }
                        let from = ((bi * h + y) * w + wx * ws) * c;
                        o[r * ws * c..(r * ws + run) * c]
                            .copy_from_slice(&src[from..from + run * c]);
                    }
                });
            Ok((CpuStorage::F32(out), Shape::from((b * nh * nw, ws, ws, c))))
        } else {
            let b = layout.shape().dims()[0] / (nh * nw);
            let mut out = crate::kernels::zeros_par(b * h * w * c);
            // One output row per task, gathered from the windows it crosses.
            out.par_chunks_mut((w * c).max(1))
                .enumerate()
                .for_each(|(row, o)| {
                    let (bi, y) = (row / h, row % h);
                    let (wy, r) = (y / ws, y % ws);
                    for wx in 0..nw {
                        let run = ws.min(w.saturating_sub(wx * ws));
                        if run == 0 {
                            break;
                        }
                        let win = (bi * nh + wy) * nw + wx;
                        let from = ((win * ws + r) * ws) * c;
                        o[wx * ws * c..(wx * ws + run) * c]
                            .copy_from_slice(&src[from..from + run * c]);
                    }
                });
            Ok((CpuStorage::F32(out), Shape::from((b, h, w, c))))
        }
    }
}

/// `PatchEmbed`: 7x7 conv, stride 4, padding 3, then BCHW -> BHWC.
#[derive(Debug, Clone)]
pub struct PatchEmbed {
    /// `proj`.
    pub proj: Conv2d,
    // `proj.weight` as `[C * 7 * 7, Co]`: on the CPU the conv runs as im2col patches times
    // this matrix, which gives channels-last rows directly.
    weight_t: Tensor,
}

const PATCH: usize = 7;
const PATCH_STRIDE: usize = 4;
const PATCH_PAD: usize = 3;

impl PatchEmbed {
    /// Loads `proj.weight` / `proj.bias` under `vb`.
    pub fn new(in_chans: usize, embed_dim: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let cfg = Conv2dConfig {
            padding: PATCH_PAD,
            stride: PATCH_STRIDE,
            ..Default::default()
        };
        let vb = vb.pp("proj");
        let w = vb.get((embed_dim, in_chans, PATCH, PATCH), "weight")?;
        let b = vb.get(embed_dim, "bias")?;
        let weight_t = w
            .reshape((embed_dim, in_chans * PATCH * PATCH))?
            .t()?
            .contiguous()?;
        Ok(PatchEmbed {
            proj: Conv2d::new(w, Some(b), cfg),
            weight_t,
        })
    }
}

impl Module for PatchEmbed {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let bias = self.proj.bias();
        match bias {
            Some(b) if crate::fused_linear::supported(x, &self.weight_t, Some(b)) => {
                let cols = im2col(x, PATCH, PATCH_STRIDE, PATCH_PAD)?;
                let (bn, oh, ow, kk) = cols.dims4()?;
                let co = self.weight_t.dim(1)?;
                let rows = cols.reshape((bn * oh * ow, kk))?;
                crate::fused_linear::linear(&rows, &self.weight_t, b, None)?
                    .reshape((bn, oh, ow, co))
            }
            _ => crate::kernels::bchw_to_bhwc(&self.proj.forward(x)?),
        }
    }
}

/// The `k x k` patches (stride `stride`, zero padding `pad`) of a `[B, C, H, W]` f32 CPU tensor
/// as `[B, OH, OW, C * k * k]`, in the order of a flattened `[Co, C, k, k]` conv weight.
/// Why by hand: candle's conv2d makes the same matrix but returns BCHW, which Hiera then
/// transposes; with these rows one matmul gives the channels-last map. One output row of
/// patches per task.
pub fn im2col(x: &Tensor, k: usize, stride: usize, pad: usize) -> candle_core::Result<Tensor> {
    im2col_any(x, k, stride, pad, false)
}

/// [`im2col`] of a channels-last `[B, H, W, C]` map (same patch order, so the same weight).
pub fn im2col_channels_last(
    x: &Tensor,
    k: usize,
    stride: usize,
    pad: usize,
) -> candle_core::Result<Tensor> {
    im2col_any(x, k, stride, pad, true)
}

fn im2col_any(
    x: &Tensor,
    k: usize,
    stride: usize,
    pad: usize,
    channels_last: bool,
) -> candle_core::Result<Tensor> {
    let (b, c, h, w) = if channels_last {
        let (b, h, w, c) = x.dims4()?;
        (b, c, h, w)
    } else {
        x.dims4()?
    };
    if k == 0 || stride == 0 || h + 2 * pad < k || w + 2 * pad < k {
        candle_core::bail!("im2col: {k}x{k} patches, stride {stride}, pad {pad} of a {h}x{w} map");
    }
    let (oh, ow) = (
        (h + 2 * pad - k) / stride + 1,
        (w + 2 * pad - k) / stride + 1,
    );
    let kk = c * k * k;
    // Element strides of (image, channel, row, column) in the input's layout.
    let strides = if channels_last {
        (h * w * c, 1, w * c, c)
    } else {
        (c * h * w, h * w, w, 1)
    };
    let g = PatchGeometry {
        c,
        hw: (h, w),
        ohw: (oh, ow),
        k,
        stride,
        pad,
        strides,
    };
    let cols = crate::kernels::with_cpu_f32(x, |src| {
        crate::kernels::par_build(b * oh * ow * kk, ow * kk, |row, dst| {
            patch_row(src, &g, row, dst)
        })
    })?;
    Tensor::from_vec(cols, (b, oh, ow, kk), x.device())
}

struct PatchGeometry {
    c: usize,
    hw: (usize, usize),
    ohw: (usize, usize),
    k: usize,
    stride: usize,
    pad: usize,
    strides: (usize, usize, usize, usize),
}

// The patches of output row `row` (image row / oh, output row % oh) into `dst` (zeroed: the
// padding stays 0).
fn patch_row(src: &[f32], g: &PatchGeometry, row: usize, dst: &mut [f32]) {
    let ((h, w), (oh, _), k) = (g.hw, g.ohw, g.k);
    let (sb, sc, sy, sx) = g.strides;
    let (bi, oy) = (row / oh, row % oh);
    let inside =
        |o: usize, kk: usize, n: usize| (o * g.stride + kk).checked_sub(g.pad).filter(|&v| v < n);
    for (ox, patch) in dst.chunks_exact_mut(g.c * k * k).enumerate() {
        for (ci, ky) in (0..g.c).flat_map(|ci| (0..k).map(move |ky| (ci, ky))) {
            let Some(iy) = inside(oy, ky, h) else {
                continue;
            };
            let out = &mut patch[(ci * k + ky) * k..(ci * k + ky + 1) * k];
            for (kx, o) in out.iter_mut().enumerate() {
                if let Some(ix) = inside(ox, kx, w) {
                    *o = src[bi * sb + ci * sc + iy * sy + ix * sx];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_embed_equals_candle_conv() {
        let dev = candle_core::Device::Cpu;
        let x = crate::test_util::randn(101, 0f32, 1.0, (2, 3, 30, 26), &dev).unwrap();
        let w = crate::test_util::randn(102, 0f32, 0.1, (8, 3, 7, 7), &dev).unwrap();
        let b = crate::test_util::randn(103, 0f32, 0.1, 8, &dev).unwrap();
        let mut ts = std::collections::HashMap::new();
        ts.insert("proj.weight".to_string(), w.clone());
        ts.insert("proj.bias".to_string(), b.clone());
        let vb = VarBuilder::from_tensors(ts, candle_core::DType::F32, &dev);
        let pe = PatchEmbed::new(3, 8, vb).unwrap();
        let cfg = Conv2dConfig {
            padding: 3,
            stride: 4,
            ..Default::default()
        };
        let want = crate::kernels::bchw_to_bhwc(&Conv2d::new(w, Some(b), cfg).forward(&x).unwrap())
            .unwrap();
        let got = pe.forward(&x).unwrap();
        assert_eq!(got.dims(), want.dims());
        let d = crate::sam2_utils::max_abs_diff(&got, &want).unwrap();
        assert!(d < 1e-5, "{d}");
        assert!(im2col(&x, 7, 4, 0).is_ok());
        assert!(im2col(&x.narrow(2, 0, 4).unwrap(), 7, 4, 1).is_err());
    }

    #[test]
    fn partition_roundtrip_with_padding() {
        let dev = candle_core::Device::Cpu;
        let x = Tensor::arange(0f32, (2 * 5 * 6 * 3) as f32, &dev)
            .unwrap()
            .reshape((2, 5, 6, 3))
            .unwrap();
        let (w, pad) = window_partition(&x, 4).unwrap();
        assert_eq!(pad, (8, 8));
        assert_eq!(w.dims(), &[2 * 4, 4, 4, 3]);
        // Window 1 of image 0 starts at column 4 of row 0.
        let first = w.get(1).unwrap().get(0).unwrap().get(0).unwrap();
        assert_eq!(first.to_vec1::<f32>().unwrap(), vec![12.0, 13.0, 14.0]);
        // The tensor form (as for other devices) gives the same windows.
        let xp = x
            .pad_with_zeros(1, 0, 3)
            .unwrap()
            .pad_with_zeros(2, 0, 2)
            .unwrap();
        let want = xp
            .reshape((2, 2, 4, 2, 4, 3))
            .unwrap()
            .permute((0, 1, 3, 2, 4, 5))
            .unwrap()
            .contiguous()
            .unwrap()
            .reshape((8, 4, 4, 3))
            .unwrap();
        let d = (&w - &want).unwrap().abs().unwrap().sum_all().unwrap();
        assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0);
        let back = window_unpartition(&w, 4, pad, (5, 6)).unwrap();
        let diff = (back - &x).unwrap().abs().unwrap().sum_all().unwrap();
        assert_eq!(diff.to_scalar::<f32>().unwrap(), 0.0);
    }
}
