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
}

impl PatchEmbed {
    /// Loads `proj.weight` / `proj.bias` under `vb`.
    pub fn new(in_chans: usize, embed_dim: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let cfg = Conv2dConfig {
            padding: 3,
            stride: 4,
            ..Default::default()
        };
        let vb = vb.pp("proj");
        let w = vb.get((embed_dim, in_chans, 7, 7), "weight")?;
        let b = vb.get(embed_dim, "bias")?;
        Ok(PatchEmbed {
            proj: Conv2d::new(w, Some(b), cfg),
        })
    }
}

impl Module for PatchEmbed {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        crate::kernels::bchw_to_bhwc(&self.proj.forward(x)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
