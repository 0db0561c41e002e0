//! `sam2/modeling/backbones/utils.py`: window partitioning and the patch embedding.

use candle_core::{Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

/// `window_partition`: `[B, H, W, C]` -> `[B * nW, ws, ws, C]`, zero-padding H and W up to
/// multiples of `ws`. Returns the windows and the padded size.
pub fn window_partition(x: &Tensor, ws: usize) -> candle_core::Result<(Tensor, (usize, usize))> {
    let (b, h, w, c) = x.dims4()?;
    let pad_h = (ws - h % ws) % ws;
    let pad_w = (ws - w % ws) % ws;
    let mut x = x.clone();
    if pad_h > 0 {
        x = x.pad_with_zeros(1, 0, pad_h)?;
    }
    if pad_w > 0 {
        x = x.pad_with_zeros(2, 0, pad_w)?;
    }
    let (hp, wp) = (h + pad_h, w + pad_w);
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
    let nw = (hp / ws) * (wp / ws);
    let b = windows.dim(0)? / nw;
    let c = windows.dim(3)?;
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
        self.proj.forward(x)?.permute((0, 2, 3, 1))?.contiguous()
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
        let back = window_unpartition(&w, 4, pad, (5, 6)).unwrap();
        let diff = (back - &x).unwrap().abs().unwrap().sum_all().unwrap();
        assert_eq!(diff.to_scalar::<f32>().unwrap(), 0.0);
    }
}
