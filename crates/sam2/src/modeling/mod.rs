//! The port of `sam2/modeling/`, module for module (file names are the reference's module
//! names), with struct fields named after the checkpoint keys. The CPU kernels the layers call
//! are in `cpu`; the gallop side (config, loading, predictor, segmenter, bench) is outside.

pub(crate) mod backbones;
pub(crate) mod memory_attention;
pub(crate) mod memory_encoder;
pub(crate) mod position_encoding;
pub(crate) mod sam;
pub(crate) mod sam2_base;
pub(crate) mod sam2_utils;
