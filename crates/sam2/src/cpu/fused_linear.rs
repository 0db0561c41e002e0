//! `nn.Linear` (and the activation after it) on the CPU in one call: the output rows start as
//! the bias, `gemm` adds `x W^T` to them, and GELU or ReLU runs in place on the result. The
//! weight comes transposed (`[in, out]`, see the model's `sam2_utils::Linear`), which gemm reads in place;
//! 1x1 convolutions (`conv1x1`) are the same bias-first product per image.
//!
//! Why hand-written: candle's form is a matmul into a fresh tensor, a broadcast bias add into a
//! second one and the activation into a third. SAM2's linears write ~10^8 outputs per 1024-px
//! frame (Hiera's first-stage MLP alone is 65 536 x 384), so each extra pass over them, and the
//! zeroing of each new buffer (serial, once freed memory is kept mapped), showed in the
//! profile. The product itself is `gemm`'s, the crate behind candle's CPU matmul, with the
//! same parallelism.
//!
//! Numerics: `gemm` accumulates `x W^T` onto the bias; where the inner dimension fits one
//! of its k-blocks that is `bias + sum`, as candle computes it; for longer rows the bias
//! enters the sum earlier, a difference of an ulp or so.

use super::elementwise::{gelu_in_place, Activation};
use super::gemm::{gemm_rows, linear_block};
use super::op::{apply3, cpu_f32, par_build, F32Kernel};
use candle_core::{Shape, Tensor};
use rayon::prelude::*;

struct FusedLinear {
    act: Option<Activation>,
}

impl F32Kernel<3> for FusedLinear {
    const NAME: &'static str = "sam2-fused-linear";
    const INPUTS: [&'static str; 3] = ["x", "transposed weight", "bias"];

    fn forward(
        &self,
        [x, wt, b]: [&[f32]; 3],
        [xs, ws, _]: [&Shape; 3],
    ) -> Option<(Vec<f32>, Shape)> {
        let (n, k) = xs.dims2().ok()?;
        let (kw, m) = ws.dims2().ok()?;
        if kw != k || b.len() != m {
            return None;
        }
        let out = linear_rows(x, wt, b, (n, k, m), self.act);
        Some((out, Shape::from((n, m))))
    }
}

// One gemm over all rows with gemm's own threading (it blocks the operands for the caches),
// the bias fill before it and the activation after it in parallel. (Row blocks as rayon
// tasks, each with a single-threaded gemm, kept the rows in cache between the three steps
// but re-read the whole weight per block: slower on all but the smallest weights.)
fn linear_rows(
    x: &[f32],
    wt: &[f32],
    b: &[f32],
    (n, k, m): (usize, usize, usize),
    act: Option<Activation>,
) -> Vec<f32> {
    // Rows starting as the bias, 64 per task.
    let mut out = par_build(n * m, 64 * m.max(1), |_, rows| {
        for row in rows.chunks_exact_mut(m.max(1)) {
            row.copy_from_slice(b);
        }
    });
    gemm_rows(
        &mut out,
        x,
        wt,
        (n, k, m),
        gemm::Parallelism::Rayon(rayon::current_num_threads()),
    );
    match act {
        None => {}
        Some(Activation::Relu) => out
            .par_chunks_mut(64 * m.max(1))
            .for_each(|c| c.iter_mut().for_each(|v| *v = v.max(0.0))),
        Some(Activation::Gelu) => out.par_chunks_mut(64 * m.max(1)).for_each(gelu_in_place),
    }
    out
}

struct FusedConv1x1;

impl F32Kernel<3> for FusedConv1x1 {
    const NAME: &'static str = "sam2-fused-conv1x1";
    const INPUTS: [&'static str; 3] = ["x", "weight", "bias"];

    fn forward(
        &self,
        [x, w, b]: [&[f32]; 3],
        [xs, ws, _]: [&Shape; 3],
    ) -> Option<(Vec<f32>, Shape)> {
        let (bn, c, h, wd) = xs.dims4().ok()?;
        let (co, cw) = ws.dims2().ok()?;
        if cw != c || b.len() != co {
            return None;
        }
        let hw = h * wd;
        // One (image, channel) plane per task, starting as that channel's bias.
        let mut out = par_build(bn * co * hw, hw, |i, plane| {
            plane.fill(b[i % co.max(1)]);
        });
        // Per image, W (co x c) times X (c x hw) onto the co x hw planes.
        for (o, xi) in out
            .chunks_exact_mut((co * hw).max(1))
            .zip(x.chunks_exact((c * hw).max(1)))
        {
            gemm_rows(
                o,
                w,
                xi,
                (co, c, hw),
                gemm::Parallelism::Rayon(rayon::current_num_threads()),
            );
        }
        Some((out, Shape::from((bn, co, h, wd))))
    }
}

/// A 1x1 stride-1 convolution `W [Co, C] x X [C, HW] + b` per image of a `[B, C, H, W]` input
/// (CPU, f32; see [`supported`]), in the same bias-first form as [`linear`]: candle's conv
/// goes through an im2col copy of the input and a separate bias pass.
pub(crate) fn conv1x1(x: &Tensor, weight: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
    let (co, c) = (weight.dim(0)?, weight.dim(1)?);
    apply3(x, &weight.reshape((co, c))?, bias, &FusedConv1x1)
}

/// Whether [`linear`] runs fused here (CPU, f32 input, weight and bias).
pub(crate) fn supported(x: &Tensor, weight_t: &Tensor, bias: Option<&Tensor>) -> bool {
    cpu_f32(x) && cpu_f32(weight_t) && bias.is_some_and(cpu_f32)
}

/// `act(x W^T + b)` for `x` `[N, in]`, the transposed weight `weight_t = W^T` `[in, out]` and
/// `bias` `[out]` (see [`supported`]). The weight is taken transposed because gemm reads a
/// contiguous `[in, out]` matrix in place, where `[out, in]` had to be repacked on every call.
pub(crate) fn linear(
    x: &Tensor,
    weight_t: &Tensor,
    bias: &Tensor,
    act: Option<Activation>,
) -> candle_core::Result<Tensor> {
    apply3(x, weight_t, bias, &FusedLinear { act })
}

// Rows per task of `mlp`: the hidden block (512 x 384 floats in Hiera's first stage, 1.5 MB
// at its widest, 512 x 3072 in the last) stays in the core's cache between the two products.
const MLP_ROWS: usize = 512;

struct FusedMlp {
    b1: Vec<f32>,
    act: Activation,
    b2: Vec<f32>,
}

impl F32Kernel<3> for FusedMlp {
    const NAME: &'static str = "sam2-fused-mlp";
    const INPUTS: [&'static str; 3] = ["x", "transposed weight 1", "transposed weight 2"];

    fn forward(
        &self,
        [x, w1t, w2t]: [&[f32]; 3],
        [xs, w1s, w2s]: [&Shape; 3],
    ) -> Option<(Vec<f32>, Shape)> {
        let (n, k) = xs.dims2().ok()?;
        let (k1, h) = w1s.dims2().ok()?;
        let (h2, m) = w2s.dims2().ok()?;
        if k1 != k || h2 != h || self.b1.len() != h || self.b2.len() != m {
            return None;
        }
        let out = self.rows(x, w1t, w2t, (n, k, h, m));
        Some((out, Shape::from((n, m))))
    }

    fn settings(&self) -> String {
        format!("; biases of {} and {}", self.b1.len(), self.b2.len())
    }
}

impl FusedMlp {
    // `x` is n x k, `w1t` k x h, `w2t` h x m; returns n x m.
    fn rows(
        &self,
        x: &[f32],
        w1t: &[f32],
        w2t: &[f32],
        (n, k, h, m): (usize, usize, usize, usize),
    ) -> Vec<f32> {
        // Enough blocks for every thread even on short inputs (Hiera's last stage has 1024
        // rows), in whole vectors.
        let threads = rayon::current_num_threads().max(1);
        let block = MLP_ROWS
            .min(n.div_ceil(threads).next_multiple_of(16))
            .max(1);
        par_build(n * m, block * m.max(1), |i, out| {
            let rows = out.len() / m.max(1);
            let x = &x[i * block * k..(i * block + rows) * k];
            let mut hidden = self.b1.repeat(rows);
            gemm_rows(&mut hidden, x, w1t, (rows, k, h), gemm::Parallelism::None);
            match self.act {
                Activation::Relu => hidden.iter_mut().for_each(|v| *v = v.max(0.0)),
                Activation::Gelu => gelu_in_place(&mut hidden),
            }
            linear_block(out, &hidden, w2t, &self.b2, (rows, h, m));
        })
    }
}

/// `act(x W1^T + b1) W2^T + b2`, a two-layer MLP, with both weights transposed as for
/// [`linear`] (see [`supported`] for each layer). Rows run in blocks of 512 as rayon tasks,
/// each through both products on one thread, so the hidden layer never leaves the cache:
/// Hiera's first-stage MLP is a 65 536 x 384 hidden layer (100 MB) that the layer-by-layer
/// form writes, activates and reads back through memory (57 -> 42 and 49 -> 40 ms in two
/// runs on the dev machine; its weights are small enough that each block packing them again
/// costs little). The sums are the same as [`linear`]'s, term for term.
pub(crate) fn mlp(
    x: &Tensor,
    (w1t, b1): (&Tensor, &Tensor),
    act: Activation,
    (w2t, b2): (&Tensor, &Tensor),
) -> candle_core::Result<Tensor> {
    let kernel = FusedMlp {
        b1: b1.to_vec1()?,
        act,
        b2: b2.to_vec1()?,
    };
    apply3(x, w1t, w2t, &kernel)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::max_abs_diff;
    use candle_core::Device;

    #[test]
    fn equals_matmul_bias_and_activation() {
        let dev = Device::Cpu;
        // Rows not a multiple of the task size, an inner dimension longer than one k-block.
        let x = crate::test_util::randn(301, 0f32, 1.0, (203, 700), &dev).unwrap();
        let w = crate::test_util::randn(302, 0f32, 0.05, (37, 700), &dev).unwrap();
        let b = crate::test_util::randn(303, 0f32, 1.0, 37, &dev).unwrap();
        let plain = x
            .matmul(&w.t().unwrap())
            .unwrap()
            .broadcast_add(&b)
            .unwrap();
        for act in [None, Some(Activation::Relu), Some(Activation::Gelu)] {
            let want = match act {
                None => plain.clone(),
                Some(a) => a.apply(&plain).unwrap(),
            };
            let wt = w.t().unwrap().contiguous().unwrap();
            let got = linear(&x, &wt, &b, act).unwrap();
            assert_eq!(got.dims(), &[203, 37]);
            let d = max_abs_diff(&got, &want).unwrap();
            assert!(d < 2e-5, "{act:?}: {d}");
        }
    }

    #[test]
    fn mlp_equals_its_two_linears() {
        let dev = Device::Cpu;
        // More rows than one block and not a multiple of it; an inner dimension longer than
        // one k-block in the second layer.
        let x = crate::test_util::randn(304, 0f32, 1.0, (1203, 24), &dev).unwrap();
        let w1t = crate::test_util::randn(305, 0f32, 0.2, (24, 600), &dev).unwrap();
        let b1 = crate::test_util::randn(306, 0f32, 1.0, 600, &dev).unwrap();
        let w2t = crate::test_util::randn(307, 0f32, 0.05, (600, 40), &dev).unwrap();
        let b2 = crate::test_util::randn(308, 0f32, 1.0, 40, &dev).unwrap();
        for act in [Activation::Relu, Activation::Gelu] {
            let hidden = linear(&x, &w1t, &b1, Some(act)).unwrap();
            let want = linear(&hidden, &w2t, &b2, None).unwrap();
            let got = mlp(&x, (&w1t, &b1), act, (&w2t, &b2)).unwrap();
            assert_eq!(got.dims(), &[1203, 40]);
            assert_eq!(max_abs_diff(&got, &want).unwrap(), 0.0, "{act:?}");
        }
        let wrong = Tensor::zeros(39, candle_core::DType::F32, &dev).unwrap();
        assert!(mlp(&x, (&w1t, &b1), Activation::Relu, (&w2t, &wrong)).is_err());
    }

    #[test]
    fn conv1x1_equals_the_matmul_form() {
        let dev = Device::Cpu;
        let x = crate::test_util::randn(309, 0f32, 1.0, (2, 700, 5, 7), &dev).unwrap();
        let w = crate::test_util::randn(310, 0f32, 0.05, (37, 700, 1, 1), &dev).unwrap();
        let b = crate::test_util::randn(311, 0f32, 1.0, 37, &dev).unwrap();
        let want = w
            .reshape((37, 700))
            .unwrap()
            .broadcast_matmul(&x.reshape((2, 700, 35)).unwrap())
            .unwrap()
            .broadcast_add(&b.reshape((1, 37, 1)).unwrap())
            .unwrap()
            .reshape((2, 37, 5, 7))
            .unwrap();
        let got = conv1x1(&x, &w, &b).unwrap();
        assert_eq!(got.dims(), &[2, 37, 5, 7]);
        let d = max_abs_diff(&got, &want).unwrap();
        assert!(d < 2e-5, "{d}");
        let wrong = Tensor::zeros((37, 699, 1, 1), candle_core::DType::F32, &dev).unwrap();
        assert!(conv1x1(&x, &wrong, &b).is_err());
    }

    #[test]
    fn mismatched_shapes_are_an_error() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((4, 8), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::zeros((7, 3), candle_core::DType::F32, &dev).unwrap();
        let b = Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap();
        assert!(linear(&x, &w, &b, None).is_err());
        let w = Tensor::zeros((8, 4), candle_core::DType::F32, &dev).unwrap();
        let b = Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap();
        assert!(linear(&x, &w, &b, None).is_err());
    }
}
