//! The element-wise and row kernels: layer norm over the last dimension, the residual add, and
//! exact GELU (the activation of the fused linear layers too), with the [`Activation`] enum
//! the fused kernels and the model's layers share.

use super::math::{gelu_f32_with, madd};
use super::op::{apply1, apply2, apply3, cpu_f32, par_build, F32Kernel, CHUNK};
use candle_core::{Shape, Tensor};
use rayon::prelude::*;

/// Activations the reference uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `nn.ReLU`.
    Relu,
    /// `nn.GELU()` (exact, erf form: PyTorch's default, not the tanh approximation).
    Gelu,
}

impl Activation {
    /// From the config string (`relu`, `gelu`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "relu" => Some(Activation::Relu),
            "gelu" => Some(Activation::Gelu),
            _ => None,
        }
    }

    /// Applies the activation.
    pub fn apply(self, x: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Activation::Relu => x.relu(),
            Activation::Gelu => gelu(x),
        }
    }
}

struct LayerNormRows {
    eps: f32,
}

// Rows per task of the layer norm.
const LN_ROWS: usize = 64;

impl F32Kernel<3> for LayerNormRows {
    const NAME: &'static str = "sam2-layer-norm";
    const INPUTS: [&'static str; 3] = ["x", "weight", "bias"];

    fn forward(
        &self,
        [x, w, b]: [&[f32]; 3],
        [xs, _, _]: [&Shape; 3],
    ) -> Option<(Vec<f32>, Shape)> {
        let d = xs.dims().last().copied().unwrap_or(0);
        if d == 0 || w.len() != d || b.len() != d {
            return None;
        }
        let eps = self.eps;
        let out = par_build(x.len(), LN_ROWS * d, |i, o| {
            let x = &x[i * LN_ROWS * d..i * LN_ROWS * d + o.len()];
            layer_norm_block(x, o, w, b, eps);
        });
        Some((out, xs.clone()))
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
pub(crate) fn layer_norm(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    eps: f32,
) -> candle_core::Result<Tensor> {
    if !cpu_f32(x) {
        return candle_nn::ops::layer_norm(&x.contiguous()?, weight, bias, eps);
    }
    apply3(x, weight, bias, &LayerNormRows { eps })
}

struct AddSame;

impl F32Kernel<2> for AddSame {
    const NAME: &'static str = "sam2-add";
    const INPUTS: [&'static str; 2] = ["a", "b"];

    fn forward(&self, [a, b]: [&[f32]; 2], [sa, sb]: [&Shape; 2]) -> Option<(Vec<f32>, Shape)> {
        if sa != sb {
            return None;
        }
        let out = par_build(a.len(), CHUNK, |i, o| {
            let (a, b) = (&a[i * CHUNK..], &b[i * CHUNK..]);
            for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                *o = a + b;
            }
        });
        Some((out, sa.clone()))
    }
}

/// `a + b` for two f32 tensors of one shape; on the CPU in parallel chunks written once
/// (residual connections over 25 MB maps), elsewhere candle's add.
pub(crate) fn add(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    if cpu_f32(a) && cpu_f32(b) && a.shape() == b.shape() {
        apply2(a, b, &AddSame)
    } else {
        a + b
    }
}

struct Gelu;

impl F32Kernel<1> for Gelu {
    const NAME: &'static str = "sam2-gelu";
    const INPUTS: [&'static str; 1] = ["x"];

    fn forward(&self, [x]: [&[f32]; 1], [shape]: [&Shape; 1]) -> Option<(Vec<f32>, Shape)> {
        let mut out = x.to_vec();
        out.par_chunks_mut(CHUNK).for_each(gelu_in_place);
        Some((out, shape.clone()))
    }
}

/// GELU (exact form) of an f32 tensor; on the CPU with the kernel above, elsewhere candle's.
pub(crate) fn gelu(x: &Tensor) -> candle_core::Result<Tensor> {
    if cpu_f32(x) {
        apply1(x, &Gelu)
    } else {
        x.gelu_erf()
    }
}

avx512_dispatch! {
    // Exact GELU in place (the GELU op above and the fused linear layers' activation).
    pub(crate) fn gelu_in_place(v: &mut [f32]) => gelu_generic
}

#[inline(always)]
fn gelu_generic<const FMA: bool>(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = gelu_f32_with::<FMA>(*x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;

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
    fn gelu_matches_candle_exact_gelu() {
        let dev = candle_core::Device::Cpu;
        let x = crate::test_util::randn(506, 0f32, 4.0, 10_000, &dev).unwrap();
        let d = max_abs_diff(&gelu(&x).unwrap(), &x.gelu_erf().unwrap()).unwrap();
        assert!(d < 2e-6, "{d}");
    }
}
