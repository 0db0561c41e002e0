//! `sam2/modeling/backbones/utils.py`: window partitioning and the patch embedding (their CPU
//! kernels are in `cpu::layout`).

use crate::cpu::{self, fused_linear};
use candle_core::{Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

/// `window_partition`: `[B, H, W, C]` -> `[B * nW, ws, ws, C]`, zero-padding H and W up to
/// multiples of `ws`. Returns the windows and the padded size.
pub(crate) fn window_partition(
    x: &Tensor,
    ws: usize,
) -> candle_core::Result<(Tensor, (usize, usize))> {
    let (b, h, w, c) = x.dims4()?;
    if ws == 0 {
        candle_core::bail!("window size 0");
    }
    let pad_h = (ws - h % ws) % ws;
    let pad_w = (ws - w % ws) % ws;
    let (hp, wp) = (h + pad_h, w + pad_w);
    if cpu::cpu_f32(x) {
        return Ok((cpu::to_windows(x, ws, (h, w), (hp, wp))?, (hp, wp)));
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
pub(crate) fn window_unpartition(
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
    if cpu::cpu_f32(windows) {
        return cpu::from_windows(windows, ws, (h, w), (hp, wp));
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
            Some(b) if fused_linear::supported(x, &self.weight_t, Some(b)) => {
                let cols = cpu::im2col(x, PATCH, PATCH_STRIDE, PATCH_PAD)?;
                let (bn, oh, ow, kk) = cols.dims4()?;
                let co = self.weight_t.dim(1)?;
                let rows = cols.reshape((bn * oh * ow, kk))?;
                fused_linear::linear(&rows, &self.weight_t, b, None)?.reshape((bn, oh, ow, co))
            }
            _ => cpu::bchw_to_bhwc(&self.proj.forward(x)?),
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
        let want = cpu::bchw_to_bhwc(&Conv2d::new(w, Some(b), cfg).forward(&x).unwrap()).unwrap();
        let got = pe.forward(&x).unwrap();
        assert_eq!(got.dims(), want.dims());
        let d = crate::test_util::max_abs_diff(&got, &want).unwrap();
        assert!(d < 1e-5, "{d}");
        assert!(cpu::im2col(&x, 7, 4, 0).is_ok());
        assert!(cpu::im2col(&x.narrow(2, 0, 4).unwrap(), 7, 4, 1).is_err());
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
