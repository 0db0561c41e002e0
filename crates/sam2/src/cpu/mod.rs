//! The hand-written CPU kernels behind the model's heavy and element-wise ops. Every public
//! entry point takes candle tensors and runs the kernel on CPU f32 tensors; the model's layers
//! call candle's own ops elsewhere (other devices, other dtypes).
//!
//! | file | what |
//! |---|---|
//! | `op.rs` | [`F32Kernel`]: the custom-op plumbing every kernel shares; parallel output buffers |
//! | `math.rs` | `exp`, `erf`, GELU in f32, as PyTorch's CPU kernels compute them |
//! | `elementwise.rs` | layer norm, residual add, GELU; [`Activation`] |
//! | `layout.rs` | BHWC <-> BCHW, Hiera's max pooling and window shuffles, im2col |
//! | `gemm.rs` | the `gemm` products the fused kernels are built on |
//! | `fused_linear.rs` | linear (+ activation), 1x1 conv and two-layer MLP in one call each |
//! | `flash_attention.rs` | blocked attention with an online softmax; Hiera's window attention layer |
//! | `interpolate.rs` | `F.interpolate` (bicubic, bilinear) with PyTorch's CPU arithmetic |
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
//!
//! `unsafe` is allowed in four of these modules only (and for the checkpoint memory map in
//! `load`): `gemm`'s products take raw pointers and strides (`gemm`, `flash_attention`),
//! `avx512_dispatch!` calls AVX-512 builds after run-time feature detection (`elementwise`,
//! `flash_attention`), and `op::par_build` (the one place) fills an output buffer in parallel
//! before setting its length.

/// Defines `$vis fn $name($arg: $ty, ..)` calling the `#[inline(always)]` function
/// `$generic::<FMA>` through an AVX-512 (else AVX2) build of it with fused multiply-add where
/// the CPU has those (detected at run time, `FMA = true`), else as is (`FMA = false`).
/// Why: the crate is compiled for baseline x86-64, whose SSE2 runs the `exp`/`erf` polynomials
/// of the softmax and GELU loops at a quarter of the width and without FMA (Rust does not
/// contract `a * b + c`, and `mul_add` without the instruction is a libm call, hence the
/// parameter: see `math::madd`). Expands to `unsafe` code, so it is used only in the
/// modules that allow it.
macro_rules! avx512_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),*) => $generic:ident) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
                unsafe fn wide($($arg: $ty),*) {
                    $generic::<true>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) {
                    $generic::<true>($($arg),*)
                }
                let fma = std::arch::is_x86_feature_detected!("fma");
                if fma && std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the features were detected at run time.
                    unsafe { wide($($arg),*) };
                    return;
                }
                if fma && std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the features were detected at run time.
                    unsafe { avx2($($arg),*) };
                    return;
                }
            }
            $generic::<false>($($arg),*)
        }
    };
}

#[allow(unsafe_code)]
mod elementwise;
#[allow(unsafe_code)]
pub(crate) mod flash_attention;
pub(crate) mod fused_linear;
#[allow(unsafe_code)]
mod gemm;
pub mod interpolate;
mod layout;
mod math;
#[allow(unsafe_code)]
mod op;

pub use elementwise::Activation;
pub(crate) use elementwise::{add, gelu, layer_norm};
pub(crate) use layout::{
    bchw_to_bhwc, bhwc_to_bchw, from_windows, im2col, im2col_channels_last, max_pool_bhwc,
    to_windows,
};
pub(crate) use op::{apply1, cpu_f32, par_build, with_cpu_f32, zeros_par, F32Kernel};
