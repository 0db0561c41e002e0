//! `nn.Linear` (and the activation after it) on the CPU in one call: the output rows start as
//! the bias, `gemm` adds `x W^T` to them, and GELU or ReLU runs in place on the result.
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

use crate::kernels::contiguous_f32;
use crate::sam2_utils::Activation;
use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

struct FusedLinear {
    act: Option<Activation>,
}

// Output rows per parallel task of the bias fill and the activation.
const ROWS: usize = 64;

impl CustomOp3 for FusedLinear {
    fn name(&self) -> &'static str {
        "sam2-fused-linear"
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
        let x = contiguous_f32(s1, l1)?;
        let w = contiguous_f32(s2, l2)?;
        let b = contiguous_f32(s3, l3)?;
        let (n, k) = l1.shape().dims2()?;
        let (m, kw) = l2.shape().dims2()?;
        if kw != k || b.len() != m {
            candle_core::bail!(
                "fused linear shapes: x {:?}, weight {:?}, bias {:?}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let mut out: Vec<f32> = Vec::with_capacity(n * m);
        out.spare_capacity_mut()[..n * m]
            .par_chunks_mut(ROWS * m.max(1))
            .for_each(|rows| {
                for row in rows.chunks_exact_mut(m.max(1)) {
                    for (o, &bias) in row.iter_mut().zip(b) {
                        o.write(bias);
                    }
                }
            });
        // SAFETY: the loop above wrote all n * m elements (every chunk is whole rows of m).
        unsafe { out.set_len(n * m) };
        if n > 0 && m > 0 && k > 0 {
            // SAFETY: x is n x k, w is m x k (read as its transpose k x m: row stride 1,
            // column stride k) and out is n x m, all row-major and in bounds.
            unsafe {
                gemm::gemm(
                    n,
                    m,
                    k,
                    out.as_mut_ptr(),
                    1,
                    m as isize,
                    true,
                    x.as_ptr(),
                    1,
                    k as isize,
                    w.as_ptr(),
                    k as isize,
                    1,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::Rayon(rayon::current_num_threads()),
                );
            }
        }
        match self.act {
            None => {}
            Some(Activation::Relu) => out
                .par_chunks_mut(ROWS * m.max(1))
                .for_each(|c| c.iter_mut().for_each(|v| *v = v.max(0.0))),
            Some(Activation::Gelu) => out.par_chunks_mut(ROWS * m.max(1)).for_each(gelu_in_place),
        }
        Ok((CpuStorage::F32(out), Shape::from((n, m))))
    }
}

avx512_dispatch! {
    // Exact GELU in place (also the GELU op of `kernels`).
    pub(crate) fn gelu_in_place(v: &mut [f32]) => gelu_generic
}

#[inline(always)]
fn gelu_generic(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x = crate::kernels::gelu_f32(*x);
    }
}

/// Whether [`linear`] runs fused here (CPU, f32 input, weight and bias).
pub fn supported(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>) -> bool {
    let f32_cpu = |t: &Tensor| t.device().is_cpu() && t.dtype() == candle_core::DType::F32;
    f32_cpu(x) && f32_cpu(weight) && bias.is_some_and(f32_cpu)
}

/// `act(x W^T + b)` for `x` `[N, in]`, `weight` `[out, in]`, `bias` `[out]` (see [`supported`]).
pub fn linear(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    act: Option<Activation>,
) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op3_no_bwd(
        &weight.contiguous()?,
        &bias.contiguous()?,
        &FusedLinear { act },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sam2_utils::max_abs_diff;
    use candle_core::Device;

    #[test]
    fn equals_matmul_bias_and_activation() {
        let dev = Device::Cpu;
        // Rows not a multiple of the task size, an inner dimension longer than one k-block.
        let x = Tensor::randn(0f32, 1.0, (203, 700), &dev).unwrap();
        let w = Tensor::randn(0f32, 0.05, (37, 700), &dev).unwrap();
        let b = Tensor::randn(0f32, 1.0, 37, &dev).unwrap();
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
            let got = linear(&x, &w, &b, act).unwrap();
            assert_eq!(got.dims(), &[203, 37]);
            let d = max_abs_diff(&got, &want).unwrap();
            assert!(d < 2e-5, "{act:?}: {d}");
        }
    }

    #[test]
    fn mismatched_shapes_are_an_error() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((4, 8), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::zeros((3, 7), candle_core::DType::F32, &dev).unwrap();
        let b = Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap();
        assert!(linear(&x, &w, &b, None).is_err());
    }
}
