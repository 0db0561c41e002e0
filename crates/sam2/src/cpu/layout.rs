//! Layout kernels: channels-last <-> channels-first transposes, Hiera's max pooling and window
//! (un)partition, and the im2col patches of the strided convolutions.
//!
//! Why by hand: candle runs a permute + `contiguous` and a reshape + `max` reduction as serial
//! strided loops; on the first stage's 65 536 x 96 maps they took 75 ms (stage outputs) and
//! 67 ms (query pooling) of a ~1.9 s image encoding.

use super::op::{apply1, cpu_f32, par_build, with_cpu_f32, zeros_par, F32Kernel};
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

struct BhwcToBchw;

impl F32Kernel<1> for BhwcToBchw {
    const NAME: &'static str = "sam2-bhwc-to-bchw";
    const INPUTS: [&'static str; 1] = ["x"];

    fn forward(&self, [src]: [&[f32]; 1], [shape]: [&Shape; 1]) -> Option<(Vec<f32>, Shape)> {
        let (b, h, w, c) = shape.dims4().ok()?;
        let hw = h * w;
        let mut out = zeros_par(src.len());
        // Blocks of 16 channels: each pixel's 16 values are one cache line of the input, and the
        // block's 16 output planes are written in order.
        const CB: usize = 16;
        for (o, x) in out
            .chunks_mut((c * hw).max(1))
            .zip(src.chunks((c * hw).max(1)))
            .take(b)
        {
            o.par_chunks_mut(CB * hw.max(1))
                .enumerate()
                .for_each(|(blk, planes)| {
                    let c0 = blk * CB;
                    let nc = planes.len() / hw.max(1);
                    for p in 0..hw {
                        let px = &x[p * c + c0..p * c + c0 + nc];
                        for (cc, &v) in px.iter().enumerate() {
                            planes[cc * hw + p] = v;
                        }
                    }
                });
        }
        Some((out, Shape::from((b, c, h, w))))
    }
}

/// `x.permute((0, 3, 1, 2)).contiguous()` for a `[B, H, W, C]` tensor.
pub(crate) fn bhwc_to_bchw(x: &Tensor) -> candle_core::Result<Tensor> {
    if cpu_f32(x) {
        apply1(x, &BhwcToBchw)
    } else {
        x.permute((0, 3, 1, 2))?.contiguous()
    }
}

/// `x.permute((0, 2, 3, 1)).contiguous()` for a `[B, C, H, W]` tensor (the same transpose of
/// each image's `[C, HW]` matrix, done by [`bhwc_to_bchw`] on a `[B, C, 1, HW]` view).
pub(crate) fn bchw_to_bhwc(x: &Tensor) -> candle_core::Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    bhwc_to_bchw(&x.reshape((b, c, 1, h * w))?)?.reshape((b, h, w, c))
}

struct MaxPoolBhwc {
    sh: usize,
    sw: usize,
}

impl CustomOp1 for MaxPoolBhwc {
    fn name(&self) -> &'static str {
        "sam2-max-pool-bhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else {
            candle_core::bail!("max pool expects f32 data");
        };
        let (b, h, w, c) = layout.shape().dims4()?;
        // Any layout whose channels are contiguous per pixel (a channel slice of a wider map
        // is read in place).
        let st = layout.stride();
        if c > 1 && st[3] != 1 {
            candle_core::bail!("max pool expects contiguous channels");
        }
        let (sb, sy_, sx_) = (st[0], st[1], st[2]);
        let base = layout.start_offset();
        let last = base + (b - 1) * sb + (h - 1) * sy_ + (w - 1) * sx_ + c;
        if last > data.len() {
            candle_core::bail!("max pool: layout runs past its storage");
        }
        let (sh, sw) = (self.sh, self.sw);
        let (oh, ow) = (h / sh, w / sw);
        let mut out = zeros_par(b * oh * ow * c);
        // One output row (b, oy) per task; rows and columns past a whole window are dropped,
        // as `nn.MaxPool2d` without padding does.
        out.par_chunks_mut((ow * c).max(1))
            .enumerate()
            .for_each(|(row, o)| {
                let (bi, oy) = (row / oh.max(1), row % oh.max(1));
                for ox in 0..ow {
                    max_pool_cell(&mut o[ox * c..(ox + 1) * c], (sh, sw), |sy, sx| {
                        let at = base + bi * sb + (oy * sh + sy) * sy_ + (ox * sw + sx) * sx_;
                        &data[at..at + c]
                    });
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((b, oh, ow, c))))
    }
}

/// `dst` = the channel-wise maximum over the `sh x sw` pixels `pixel(sy, sx)` of one pooling
/// cell: the first pixel, then the larger of it and each next one in row order (also the
/// query pooling inside `flash_attention::window_attention`).
pub(crate) fn max_pool_cell<'a>(
    dst: &mut [f32],
    (sh, sw): (usize, usize),
    pixel: impl Fn(usize, usize) -> &'a [f32],
) {
    for sy in 0..sh {
        for sx in 0..sw {
            let s = pixel(sy, sx);
            if sy == 0 && sx == 0 {
                dst.copy_from_slice(s);
            } else {
                for (d, &v) in dst.iter_mut().zip(s) {
                    *d = if v > *d { v } else { *d };
                }
            }
        }
    }
}

/// Max pooling with kernel = stride `(sh, sw)` over the H and W of a `[B, H, W, C]` tensor
/// (Hiera's `do_pool` with `nn.MaxPool2d`), on the CPU with the kernel above.
pub(crate) fn max_pool_bhwc(x: &Tensor, (sh, sw): (usize, usize)) -> candle_core::Result<Tensor> {
    let (b, h, w, c) = x.dims4()?;
    let (oh, ow) = (h / sh.max(1), w / sw.max(1));
    if sh == 0 || sw == 0 || oh == 0 || ow == 0 {
        candle_core::bail!("max pool {sh}x{sw} of a {h}x{w} map");
    }
    if cpu_f32(x) {
        let x = if c <= 1 || x.stride()[3] == 1 {
            x.clone()
        } else {
            x.contiguous()?
        };
        return x.apply_op1_no_bwd(&MaxPoolBhwc { sh, sw });
    }
    let mut x = x.clone();
    if oh * sh != h || ow * sw != w {
        x = x
            .narrow(1, 0, oh * sh)?
            .narrow(2, 0, ow * sw)?
            .contiguous()?;
    }
    x.reshape((b, oh, sh, ow, sw, c))?.max(4)?.max(2)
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

impl F32Kernel<1> for WindowShuffle {
    const NAME: &'static str = "sam2-window-shuffle";
    const INPUTS: [&'static str; 1] = ["x"];

    fn forward(&self, [src]: [&[f32]; 1], [shape]: [&Shape; 1]) -> Option<(Vec<f32>, Shape)> {
        let ws = self.ws;
        let ((h, w), (hp, wp)) = (self.hw, self.padded);
        let (nh, nw) = (hp / ws, wp / ws);
        let c = shape.dims()[3];
        if self.to_windows {
            let b = shape.dims()[0];
            let mut out = zeros_par(b * nh * nw * ws * ws * c);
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
            Some((out, Shape::from((b * nh * nw, ws, ws, c))))
        } else {
            let b = shape.dims()[0] / (nh * nw);
            let mut out = zeros_par(b * h * w * c);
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
            Some((out, Shape::from((b, h, w, c))))
        }
    }
}

/// `[B, H, W, C]` -> `[B * nW, ws, ws, C]` windows of an `(h, w)` map zero-padded to
/// `padded` (`window_partition` on a CPU f32 tensor, in one parallel pass).
pub(crate) fn to_windows(
    x: &Tensor,
    ws: usize,
    hw: (usize, usize),
    padded: (usize, usize),
) -> candle_core::Result<Tensor> {
    let op = WindowShuffle {
        ws,
        hw,
        padded,
        to_windows: true,
    };
    apply1(x, &op)
}

/// The inverse of [`to_windows`], cropping the padding (`window_unpartition`).
pub(crate) fn from_windows(
    windows: &Tensor,
    ws: usize,
    hw: (usize, usize),
    padded: (usize, usize),
) -> candle_core::Result<Tensor> {
    let op = WindowShuffle {
        ws,
        hw,
        padded,
        to_windows: false,
    };
    apply1(windows, &op)
}

/// The `k x k` patches (stride `stride`, zero padding `pad`) of a `[B, C, H, W]` f32 CPU tensor
/// as `[B, OH, OW, C * k * k]`, in the order of a flattened `[Co, C, k, k]` conv weight.
/// Why by hand: candle's conv2d makes the same matrix but returns BCHW, which Hiera then
/// transposes; with these rows one matmul gives the channels-last map. One output row of
/// patches per task.
pub(crate) fn im2col(
    x: &Tensor,
    k: usize,
    stride: usize,
    pad: usize,
) -> candle_core::Result<Tensor> {
    im2col_any(x, k, stride, pad, false)
}

/// [`im2col`] of a channels-last `[B, H, W, C]` map (same patch order, so the same weight).
pub(crate) fn im2col_channels_last(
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
    let cols = with_cpu_f32(x, |src| {
        par_build(b * oh * ow * kk, ow * kk, |row, dst| {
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
    use crate::test_util::max_abs_diff;

    #[test]
    fn layout_kernels_equal_the_tensor_ops() {
        let dev = candle_core::Device::Cpu;
        // 20 channels: one whole block of 16 and a partial one; 7 x 9 with a ragged pool.
        let x = crate::test_util::randn(507, 0f32, 1.0, (2, 7, 9, 20), &dev).unwrap();
        let want = x.permute((0, 3, 1, 2)).unwrap().contiguous().unwrap();
        let got = bhwc_to_bchw(&x).unwrap();
        assert_eq!(got.dims(), want.dims());
        assert_eq!(max_abs_diff(&got, &want).unwrap(), 0.0);
        let back = bchw_to_bhwc(&got).unwrap();
        assert_eq!(back.dims(), x.dims());
        assert_eq!(max_abs_diff(&back, &x).unwrap(), 0.0);
        let want = x
            .narrow(1, 0, 6)
            .unwrap()
            .narrow(2, 0, 8)
            .unwrap()
            .contiguous()
            .unwrap()
            .reshape((2, 3, 2, 4, 2, 20))
            .unwrap()
            .max(4)
            .unwrap()
            .max(2)
            .unwrap();
        let got = max_pool_bhwc(&x, (2, 2)).unwrap();
        assert_eq!(got.dims(), &[2, 3, 4, 20]);
        assert_eq!(max_abs_diff(&got, &want).unwrap(), 0.0);
        // A channel slice of a wider map (Hiera's queries inside the packed qkv), read in place.
        let wide = Tensor::cat(&[&x, &x.affine(2.0, 1.0).unwrap()], 3).unwrap();
        let slice = wide.narrow(3, 0, 20).unwrap();
        assert!(!slice.is_contiguous());
        let got = max_pool_bhwc(&slice, (2, 2)).unwrap();
        assert_eq!(max_abs_diff(&got, &want).unwrap(), 0.0);
        assert!(max_pool_bhwc(&x, (8, 2)).is_err());
    }
}
