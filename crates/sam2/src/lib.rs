//! SAM2 (Segment Anything 2) video segmentation on candle, ported from the official
//! implementation (`facebookresearch/sam2`, commit 2b90b9f = PyPI `sam2==1.1.0`), module for
//! module, with struct fields named after the checkpoint keys. `src/` is laid out like the
//! reference's package `sam2/`:
//!
//! | reference (`sam2/...`) | here (`src/...`) |
//! |---|---|
//! | `modeling/backbones/hieradet.py` | `modeling/backbones/hieradet.rs`: [`Hiera`] |
//! | `modeling/backbones/utils.py` | `modeling/backbones/utils.rs`: [`PatchEmbed`], window partition |
//! | `modeling/backbones/image_encoder.py` | `modeling/backbones/image_encoder.rs`: [`ImageEncoder`], [`FpnNeck`] |
//! | `modeling/position_encoding.py` | `modeling/position_encoding.rs`: [`PositionEmbeddingSine`], [`PositionEmbeddingRandom`], [`AxialRope`] |
//! | `modeling/sam/prompt_encoder.py` | `modeling/sam/prompt_encoder.rs`: [`PromptEncoder`] |
//! | `modeling/sam/mask_decoder.py` | `modeling/sam/mask_decoder.rs`: [`MaskDecoder`] |
//! | `modeling/sam/transformer.py` | `modeling/sam/transformer.rs`: [`TwoWayTransformer`], [`RoPEAttention`] |
//! | `modeling/memory_encoder.py` | `modeling/memory_encoder.rs`: [`MemoryEncoder`] |
//! | `modeling/memory_attention.py` | `modeling/memory_attention.rs`: [`MemoryAttention`] |
//! | `modeling/sam2_utils.py` | `modeling/sam2_utils.rs`: [`Linear`], [`Mlp`], [`LayerNorm2d`], attention |
//! | `modeling/sam2_base.py` | `modeling/sam2_base/`: [`Sam2Base`], the tracking step (`mod.rs`), memory conditioning (`memory.rs`), its inputs and outputs (`types.rs`) |
//! | `sam2_video_predictor.py` | `sam2_video_predictor.rs`: [`ObjectTracker`] |
//! | `configs/sam2.1/*.yaml`, Hydra | [`config`] (`config/`: the structs, `presets.rs`, `yaml.rs`, `validate.rs`) |
//! | `build_sam.py` checkpoint loading | [`load`] |
//! | `F.interpolate` (bicubic, bilinear) | [`interpolate`] (`cpu/interpolate.rs`) |
//! | PyTorch's CPU kernels (GELU, softmax, layer norm, fused attention) | `cpu/` |
//!
//! The gallop side: [`Sam2Factory`] (`segmenter.rs`) plugs the tracker into gallop's
//! `Segmenter` trait with one image encoding per frame shared by all objects; [`predict`] is the
//! reference run behind `gallop sam2 predict`, [`bench`](mod@bench) the measurements behind
//! `gallop bench sam2`.
//!
//! The official video predictor loads every frame up front and keeps every output; the
//! [`ObjectTracker`] here keeps only what the next frame can read (the conditioning frames, the
//! last `num_maskmem - 1` memories, the last `max_obj_ptrs_in_encoder - 1` object pointers), so
//! memory is flat over any clip length.

mod cpu;
mod error;
mod modeling;
mod sam2_video_predictor;
mod segmenter;
#[cfg(test)]
mod test_util;

pub mod bench;
pub mod config;
pub mod load;
pub mod predict;

pub use candle_core;
pub use config::Sam2Config;
pub use cpu::interpolate;
pub use error::{Result, Sam2Error};
pub use load::{default_device, Checkpoint};
pub use sam2_video_predictor::{FrameResult, ObjectTracker, TrackerOptions};
pub use segmenter::{detect_preset, preprocess, Sam2Factory, Sam2Segmenter};

// The model, by reference module.
pub use modeling::backbones::hieradet::{Hiera, MultiScaleAttention, MultiScaleBlock};
pub use modeling::backbones::image_encoder::{FpnNeck, ImageEncoder, ImageEncoderOutput};
pub use modeling::backbones::utils::PatchEmbed;
pub use modeling::memory_attention::{MemoryAttention, MemoryAttentionLayer};
pub use modeling::memory_encoder::{CXBlock, MaskDownSampler, MemoryEncoder, MemoryEncoderOutput};
pub use modeling::position_encoding::{AxialRope, PositionEmbeddingRandom, PositionEmbeddingSine};
pub use modeling::sam::mask_decoder::{ConvTranspose2x2, DecoderOut, DecoderRaw, MaskDecoder};
pub use modeling::sam::prompt_encoder::PromptEncoder;
pub use modeling::sam::transformer::{
    Attention, RoPEAttention, TwoWayAttentionBlock, TwoWayOutput, TwoWayTransformer,
};
pub use modeling::sam2_base::{
    FrameFeatures, FrameMemory, MemoryBank, MemoryInputs, PointInputs, Sam2Base, SamOutputs,
    StageTimes, TrackOutput, NO_OBJ_SCORE,
};
pub use modeling::sam2_utils::{Activation, LayerNorm, LayerNorm2d, Linear, Mlp};
