//! CPU kernels for the element-wise work of SAM2 outside the matmuls: `exp`, `erf` and GELU
//! (used by the fused linear layers and the attention softmax of `flash_attention`), and
//! layout kernels for Hiera.
//!
//! Why hand-written: candle's `gelu_erf` calls a scalar `erf` (~20 ns per element) and its
//! softmax a scalar `exp`; per 1024-px frame the tiny model pushes ~10^8 elements through GELU
//! and ~7.5 x 10^8 attention scores through softmax, which made them the largest costs after
//! the matmuls. These are branch-free f32 arithmetic the compiler vectorises (with AVX-512
//! where the callers dispatch to it), run in parallel over rows (rayon).
//!
//! They follow what PyTorch's CPU kernels compute, not just the mathematical function:
//! * GELU: PyTorch's vectorised `GeluKernel` evaluates `x * 0.5 * (1 + erf(x / sqrt 2))` with
//!   `Vectorized<float>::erf`, which is the Abramowitz–Stegun 7.1.26 rational approximation
//!   (max abs error 1.5e-7) around a 1-ulp `exp`; the same formula is used here.
//! * softmax (in `flash_attention`): scale, subtract the row maximum, `exp`, divide by the
//!   sum, as the attention kernels do. `exp` is the Cephes single-precision polynomial
//!   (about 1 ulp on the range used), with round-to-nearest by the 1.5 * 2^23 trick so no
//!   libm call blocks vectorisation.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

/// `a * b + c`, as one fused multiply-add when `FMA` (only inside the `avx512_dispatch!`
/// builds, which enable the instruction; elsewhere `mul_add` would be a libm call per element).
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `exp(x)` for f32 in about 1 ulp (Cephes `expf`), saturating below -87.3 (to ~1e-38) and above
/// 88.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    exp_f32_with::<false>(x)
}

/// [`exp_f32`] with its polynomial in fused multiply-adds when `FMA` (see [`madd`]).
#[inline(always)]
pub(crate) fn exp_f32_with<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding and subtracting it rounds to nearest
                                     // max/min rather than clamp: the same result here, and it vectorises (clamp's NaN
                                     // handling does not).
    #[allow(clippy::manual_clamp)]
    let x = x.max(-87.3).min(88.0);
    let n = madd::<FMA>(x, LOG2E, MAGIC) - MAGIC;
    let r = madd::<FMA>(-n, C2, madd::<FMA>(-n, C1, x));
    let mut p = 1.987_569_1e-4_f32;
    p = madd::<FMA>(p, r, 1.398_199_9e-3);
    p = madd::<FMA>(p, r, 8.333_452e-3);
    p = madd::<FMA>(p, r, 4.166_579_6e-2);
    p = madd::<FMA>(p, r, 1.666_666_5e-1);
    p = madd::<FMA>(p, r, 0.5); // Cephes: 5.0000001201e-1, which rounds to 0.5 in f32
    let e = madd::<FMA>(p * r, r, r) + 1.0;
    // 2^n from its exponent bits, n + 127 in 1..=254 after the clamp. The integer n + 127 is
    // read from the mantissa of (n + 127) + 2^23 instead of a float-to-int conversion, which
    // keeps the whole function in plain SIMD lanes.
    let biased = ((n + 127.0) + 8_388_608.0)
        .to_bits()
        .wrapping_sub(0x4B00_0000);
    e * f32::from_bits(biased << 23)
}

/// `erf(x)` as PyTorch's vectorised CPU path computes it (Abramowitz–Stegun 7.1.26).
#[inline(always)]
pub fn erf_f32(x: f32) -> f32 {
    erf_f32_with::<false>(x)
}

/// [`erf_f32`] in fused multiply-adds when `FMA` (see [`madd`]).
#[inline(always)]
pub(crate) fn erf_f32_with<const FMA: bool>(x: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A1: f32 = 0.254_829_6;
    const A2: f32 = -0.284_496_74;
    const A3: f32 = 1.421_413_7;
    const A4: f32 = -1.453_152;
    const A5: f32 = 1.061_405_4;
    let a = x.abs();
    let t = 1.0 / madd::<FMA>(P, a, 1.0);
    let r = madd::<FMA>(
        madd::<FMA>(madd::<FMA>(madd::<FMA>(A5, t, A4), t, A3), t, A2),
        t,
        A1,
    );
    // exp(-x^2) capped below at exp(-80): beyond |x| = 3.9 the f32 result is exactly +-1
    // either way, and the cap keeps `r t exp` out of the subnormal range (slow on x86).
    let y = 1.0 - r * t * exp_f32_with::<FMA>((-x * x).max(-80.0));
    if x < 0.0 {
        -y
    } else {
        y
    }
}

/// Exact-erf GELU, `x * 0.5 * (1 + erf(x / sqrt 2))`.
#[inline(always)]
pub fn gelu_f32(x: f32) -> f32 {
    gelu_f32_with::<false>(x)
}

/// [`gelu_f32`] in fused multiply-adds when `FMA` (see [`madd`]).
#[inline(always)]
pub(crate) fn gelu_f32_with<const FMA: bool>(x: f32) -> f32 {
    x * 0.5 * (1.0 + erf_f32_with::<FMA>(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// The f32 values of a contiguous CPU tensor, as a custom op receives it (every CPU kernel of
/// this crate reads its contiguous inputs through here).
pub(crate) fn contiguous_f32<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("kernel expects f32 data");
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("kernel expects a contiguous tensor"),
    }
}

/// `f` over the f32 values of a CPU tensor (made contiguous first), read in place: outside a
/// custom op this saves the copy `to_vec1` makes.
pub(crate) fn with_cpu_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("kernel expects a CPU tensor");
    };
    Ok(f(contiguous_f32(cpu, layout)?))
}

/// The three contiguous f32 inputs of a `CustomOp3` (input, weight, bias in every kernel here).
pub(crate) fn contiguous_f32_3<'a>(
    (s1, l1): (&'a CpuStorage, &Layout),
    (s2, l2): (&'a CpuStorage, &Layout),
    (s3, l3): (&'a CpuStorage, &Layout),
) -> candle_core::Result<(&'a [f32], &'a [f32], &'a [f32])> {
    Ok((
        contiguous_f32(s1, l1)?,
        contiguous_f32(s2, l2)?,
        contiguous_f32(s3, l3)?,
    ))
}

const CHUNK: usize = 1 << 14;

/// A zeroed `len`-float buffer, zeroed in parallel: `vec![0.0; len]` zeroes on the calling
/// thread while the pool waits, and the kernels' outputs are 10-100 MB at 1024 px.
pub(crate) fn zeros_par(len: usize) -> Vec<f32> {
    par_build(len, CHUNK, |_, _| {})
}

/// A `len`-float buffer whose chunks of `chunk` floats (the last may be shorter) are written
/// in parallel by `f(chunk_index, chunk)`, which must write every element of its chunk.
/// Each chunk is zeroed by its own task first, in cache just before `f` writes it.
pub(crate) fn par_build(
    len: usize,
    chunk: usize,
    f: impl Fn(usize, &mut [f32]) + Sync + Send,
) -> Vec<f32> {
    let mut out: Vec<f32> = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each(|(i, c)| {
            c.iter_mut().for_each(|v| {
                v.write(0.0);
            });
            // SAFETY: all of `c` was initialised just above.
            let c = unsafe { &mut *(c as *mut [std::mem::MaybeUninit<f32>] as *mut [f32]) };
            f(i, c);
        });
    // SAFETY: the chunks cover the first `len` elements and each was initialised.
    unsafe { out.set_len(len) };
    out
}

struct LayerNormRows {
    eps: f32,
}

// Rows per task of the layer norm.
const LN_ROWS: usize = 64;

impl CustomOp3 for LayerNormRows {
    fn name(&self) -> &'static str {
        "sam2-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, w, b) = contiguous_f32_3((s1, l1), (s2, l2), (s3, l3))?;
        let d = l1.shape().dims().last().copied().unwrap_or(0);
        if d == 0 || w.len() != d || b.len() != d {
            candle_core::bail!(
                "layer norm shapes: x {:?}, weight {:?}, bias {:?}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let eps = self.eps;
        let out = par_build(x.len(), LN_ROWS * d, |i, o| {
            let x = &x[i * LN_ROWS * d..i * LN_ROWS * d + o.len()];
            layer_norm_block(x, o, w, b, eps);
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

avx512_dispatch! {
    // Rows of `w.len()` values: `(x - mean) / sqrt(var + eps) * w + b`, the variance taken
    // about the mean (two passes, as PyTorch's CPU kernel: no cancellation in E[x^2] - mean^2).
    fn layer_norm_block(x: &[f32], out: &mut [f32], w: &[f32], b: &[f32], eps: f32) => layer_norm_generic
}

#[inline(always)]
fn layer_norm_generic<const FMA: bool>(x: &[f32], out: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
    let d = w.len();
    for (xr, or) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let mean = lane_sum(xr, |v| v) / d as f32;
        let var = lane_sum(xr, |v| (v - mean) * (v - mean)) / d as f32;
        let inv = 1.0 / (var + eps).sqrt();
        for (((o, &v), &wv), &bv) in or.iter_mut().zip(xr).zip(w).zip(b) {
            *o = madd::<FMA>((v - mean) * inv, wv, bv);
        }
    }
}

// A sum in 16 interleaved partial sums (one vector register), so that it vectorises.
#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 16];
    let mut chunks = x.chunks_exact(16);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v);
        }
    }
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    acc.iter().sum::<f32>() + tail
}

/// Layer norm over the last dimension, `weight` and `bias` of that length: on the CPU (f32)
/// with the kernel above, in parallel over rows (candle's kernel zeroes its output serially
/// first), elsewhere candle's fused kernel.
pub fn layer_norm(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    eps: f32,
) -> candle_core::Result<Tensor> {
    if !(x.device().is_cpu() && x.dtype() == candle_core::DType::F32) {
        return candle_nn::ops::layer_norm(&x.contiguous()?, weight, bias, eps);
    }
    x.contiguous()?.apply_op3_no_bwd(
        &weight.contiguous()?,
        &bias.contiguous()?,
        &LayerNormRows { eps },
    )
}

struct AddSame;

impl CustomOp2 for AddSame {
    fn name(&self) -> &'static str {
        "sam2-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let a = contiguous_f32(s1, l1)?;
        let b = contiguous_f32(s2, l2)?;
        if l1.shape() != l2.shape() {
            candle_core::bail!("add shapes: {:?} and {:?}", l1.shape(), l2.shape());
        }
        let out = par_build(a.len(), CHUNK, |i, o| {
            let (a, b) = (&a[i * CHUNK..], &b[i * CHUNK..]);
            for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                *o = a + b;
            }
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `a + b` for two f32 tensors of one shape; on the CPU in parallel chunks written once
/// (residual connections over 25 MB maps), elsewhere candle's add.
pub fn add(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let cpu_f32 = |t: &Tensor| t.device().is_cpu() && t.dtype() == candle_core::DType::F32;
    if cpu_f32(a) && cpu_f32(b) && a.shape() == b.shape() {
        a.contiguous()?.apply_op2_no_bwd(&b.contiguous()?, &AddSame)
    } else {
        a + b
    }
}

struct Gelu;

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "sam2-gelu"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let mut out = contiguous_f32(storage, layout)?.to_vec();
        out.par_chunks_mut(CHUNK)
            .for_each(crate::fused_linear::gelu_in_place);
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }
}

/// GELU (exact form) of an f32 tensor; on the CPU with the kernel above, elsewhere candle's.
pub fn gelu(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1_no_bwd(&Gelu)
    } else {
        x.gelu_erf()
    }
}

// Layout kernels for Hiera. Why by hand: candle runs a permute + `contiguous` and a reshape
// + `max` reduction as serial strided loops; on the first stage's 65 536 x 96 maps they took
// 75 ms (stage outputs) and 67 ms (query pooling) of a ~1.9 s image encoding.

struct BhwcToBchw;

impl CustomOp1 for BhwcToBchw {
    fn name(&self) -> &'static str {
        "sam2-bhwc-to-bchw"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let src = contiguous_f32(storage, layout)?;
        let (b, h, w, c) = layout.shape().dims4()?;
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
        Ok((CpuStorage::F32(out), Shape::from((b, c, h, w))))
    }
}

/// `x.permute((0, 3, 1, 2)).contiguous()` for a `[B, H, W, C]` tensor.
pub fn bhwc_to_bchw(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1_no_bwd(&BhwcToBchw)
    } else {
        x.permute((0, 3, 1, 2))?.contiguous()
    }
}

/// `x.permute((0, 2, 3, 1)).contiguous()` for a `[B, C, H, W]` tensor (the same transpose of
/// each image's `[C, HW]` matrix, done by [`bhwc_to_bchw`] on a `[B, C, 1, HW]` view).
pub fn bchw_to_bhwc(x: &Tensor) -> candle_core::Result<Tensor> {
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
pub fn max_pool_bhwc(x: &Tensor, (sh, sw): (usize, usize)) -> candle_core::Result<Tensor> {
    let (b, h, w, c) = x.dims4()?;
    let (oh, ow) = (h / sh.max(1), w / sw.max(1));
    if sh == 0 || sw == 0 || oh == 0 || ow == 0 {
        candle_core::bail!("max pool {sh}x{sw} of a {h}x{w} map");
    }
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sam2_utils::max_abs_diff;

    #[test]
    fn layer_norm_equals_the_two_pass_formula() {
        let dev = candle_core::Device::Cpu;
        // Rows not a multiple of the task size, a width not a multiple of 16, and an offset
        // large next to the spread (where E[x^2] - mean^2 would cancel).
        let x =
            (crate::test_util::randn(501, 0f32, 1.0, (3, 67, 37), &dev).unwrap() + 300.0).unwrap();
        let w = crate::test_util::randn(502, 1f32, 0.1, 37, &dev).unwrap();
        let b = crate::test_util::randn(503, 0f32, 0.1, 37, &dev).unwrap();
        let mean = x.mean_keepdim(2).unwrap();
        let xc = x.broadcast_sub(&mean).unwrap();
        let var = xc.sqr().unwrap().mean_keepdim(2).unwrap();
        let want = xc
            .broadcast_div(&(var + 1e-6).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(&w)
            .unwrap()
            .broadcast_add(&b)
            .unwrap();
        let got = layer_norm(&x, &w, &b, 1e-6).unwrap();
        assert_eq!(got.dims(), &[3, 67, 37]);
        let d = max_abs_diff(&got, &want).unwrap();
        assert!(d < 2e-4, "{d}");
        let short = Tensor::zeros(36, candle_core::DType::F32, &dev).unwrap();
        assert!(layer_norm(&x, &short, &b, 1e-6).is_err());
    }

    #[test]
    fn add_equals_candle_add_and_checks_shapes() {
        let dev = candle_core::Device::Cpu;
        let a = crate::test_util::randn(504, 0f32, 1.0, (5, CHUNK + 3), &dev).unwrap();
        let b = crate::test_util::randn(505, 0f32, 1.0, (5, CHUNK + 3), &dev).unwrap();
        let want = (&a + &b).unwrap();
        assert_eq!(max_abs_diff(&add(&a, &b).unwrap(), &want).unwrap(), 0.0);
        // A transposed view is made contiguous first.
        let at = a.t().unwrap();
        let bt = b.t().unwrap();
        let want = (&at + &bt).unwrap();
        assert_eq!(max_abs_diff(&add(&at, &bt).unwrap(), &want).unwrap(), 0.0);
        // Shapes that differ fall back to candle's broadcasting rules (an error here).
        assert!(add(&a, &b.narrow(1, 0, 3).unwrap()).is_err());
    }

    #[test]
    fn par_build_writes_every_chunk_once() {
        let v = par_build(10_001, 100, |i, c| {
            for (j, x) in c.iter_mut().enumerate() {
                *x = (i * 100 + j) as f32;
            }
        });
        assert_eq!(v.len(), 10_001);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as f32));
        assert!(zeros_par(CHUNK * 3 + 1).iter().all(|&x| x == 0.0));
    }

    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        let mut worst = 0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            let (a, b) = (exp_f32(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            // The fused form of the dispatched kernels.
            let a = exp_f32_with::<true>(x);
            worst = worst.max(((a - b) / b).abs());
            x += 0.0137;
        }
        assert!(worst < 2.5e-7, "relative error {worst}");
        assert_eq!(exp_f32(-200.0).min(1e-37), exp_f32(-200.0));
        assert!(exp_f32(0.0) == 1.0);
    }

    #[test]
    fn erf_approximation_is_within_its_published_bound() {
        // Abramowitz–Stegun 7.1.26: |error| <= 1.5e-7 (plus f32 rounding).
        let mut x = -5.0f64;
        while x < 5.0 {
            let exact = libm_erf(x);
            for got in [erf_f32(x as f32), erf_f32_with::<true>(x as f32)] {
                let got = got as f64;
                assert!(
                    (got - exact).abs() < 4e-7,
                    "erf({x}) = {got}, exact {exact}"
                );
            }
            x += 0.01;
        }
    }

    // erf by its Taylor series / continued fraction in f64, good to ~1e-12 on [-5, 5].
    fn libm_erf(x: f64) -> f64 {
        if x.abs() < 2.5 {
            let mut term = x;
            let mut sum = x;
            let mut n = 0.0;
            loop {
                n += 1.0;
                term *= -x * x / n;
                let add = term / (2.0 * n + 1.0);
                sum += add;
                if add.abs() < 1e-17 {
                    break;
                }
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // erfc continued fraction (Lentz), then erf = 1 - erfc.
            let a = x.abs();
            let mut f = 0.0;
            for k in (1..60).rev() {
                f = (k as f64 / 2.0) / (a + f);
            }
            let erfc = (-a * a).exp() / (std::f64::consts::PI.sqrt() * (a + f));
            (1.0 - erfc).copysign(x)
        }
    }

    #[test]
    fn gelu_matches_candle_exact_gelu() {
        let dev = candle_core::Device::Cpu;
        let x = crate::test_util::randn(506, 0f32, 4.0, 10_000, &dev).unwrap();
        let d = max_abs_diff(&gelu(&x).unwrap(), &x.gelu_erf().unwrap()).unwrap();
        assert!(d < 2e-6, "{d}");
    }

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
