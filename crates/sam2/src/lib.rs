//! SAM2 (Segment Anything 2) video segmentation on candle, ported from the official
//! implementation (`facebookresearch/sam2`, commit 2b90b9f = PyPI `sam2==1.1.0`), module for
//! module, with struct fields named after the checkpoint keys:
//!
//! | reference (`sam2/modeling/...`) | here |
//! |---|---|
//! | `backbones/hieradet.py` | [`hieradet`] |
//! | `backbones/utils.py` | [`backbone_utils`] |
//! | `backbones/image_encoder.py` | [`image_encoder`] |
//! | `position_encoding.py` | [`position_encoding`] |
//! | `sam/prompt_encoder.py` | [`prompt_encoder`] |
//! | `sam/mask_decoder.py` | [`mask_decoder`] |
//! | `sam/transformer.py` | [`transformer`] |
//! | `memory_encoder.py` | [`memory_encoder`] |
//! | `memory_attention.py` | [`memory_attention`] |
//! | `sam2_utils.py` | [`sam2_utils`] |
//! | `sam2_base.py` | [`sam2_base`] |
//! | `sam2_video_predictor.py` | [`video_predictor`] |
//! | `configs/sam2.1/*.yaml`, Hydra | [`config`] |
//! | `build_sam.py` checkpoint loading | [`load`] |
//! | `F.interpolate` (bicubic, bilinear) | [`interpolate`] |
//! | PyTorch's CPU GELU / softmax arithmetic | [`kernels`] |
//!
//! The official video predictor loads every frame up front and keeps every output; the
//! [`video_predictor::ObjectTracker`] here keeps only what the next frame can read (the
//! conditioning frames, the last `num_maskmem - 1` memories, the last
//! `max_obj_ptrs_in_encoder - 1` object pointers), so memory is flat over any clip length, and
//! [`segmenter::Sam2Factory`] plugs it into gallop's `Segmenter` trait with one image encoding per
//! frame shared by all objects.

/// Defines `$vis fn $name($arg: $ty, ..)` calling the `#[inline(always)]` function
/// `$generic::<FMA>` through an AVX-512 (else AVX2) build of it with fused multiply-add where
/// the CPU has those (detected at run time, `FMA = true`), else as is (`FMA = false`).
/// Why: the crate is compiled for baseline x86-64, whose SSE2 runs the `exp`/`erf` polynomials
/// of the softmax and GELU loops at a quarter of the width and without FMA (Rust does not
/// contract `a * b + c`, and `mul_add` without the instruction is a libm call, hence the
/// parameter: see `kernels::madd`). Expands to `unsafe` code, so it is used only in the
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

pub mod backbone_utils;
pub mod bench;
pub mod config;
// `unsafe` is allowed in these three modules only (and for the checkpoint memory map in
// `load`): gemm's products take raw pointers and strides, `avx512_dispatch!` calls AVX-512
// builds after run-time feature detection, and `kernels::par_build` (the one place) fills an
// output buffer in parallel before setting its length.
#[allow(unsafe_code)]
pub mod flash_attention;
#[allow(unsafe_code)]
pub mod fused_linear;
pub mod hieradet;
pub mod image_encoder;
pub mod interpolate;
#[allow(unsafe_code)]
pub mod kernels;
pub mod load;
pub mod mask_decoder;
pub mod memory_attention;
pub mod memory_encoder;
pub mod position_encoding;
pub mod predict;
pub mod prompt_encoder;
pub mod sam2_base;
pub mod sam2_utils;
pub mod segmenter;
#[cfg(test)]
pub(crate) mod test_util;
pub mod transformer;
pub mod video_predictor;

pub use candle_core;
pub use config::Sam2Config;
pub use load::Checkpoint;
pub use sam2_base::Sam2Base;
pub use segmenter::Sam2Factory;
pub use video_predictor::{ObjectTracker, TrackerOptions};

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum Sam2Error {
    /// A config is invalid or not an official-format config.
    #[error("config: {0}")]
    Config(String),
    /// A checkpoint is unreadable, truncated, or does not match the config.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong (names the key).
        message: String,
    },
    /// Bad input data (frames, prompts).
    #[error("input: {0}")]
    Input(String),
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
}

/// Result with [`Sam2Error`].
pub type Result<T> = std::result::Result<T, Sam2Error>;

/// The device the CPU build runs on; with the `cuda` feature, the first GPU if there is one.
pub fn default_device() -> candle_core::Device {
    #[cfg(feature = "cuda")]
    {
        if let Ok(d) = candle_core::Device::new_cuda(0) {
            return d;
        }
    }
    candle_core::Device::Cpu
}
