//! `sam2/modeling/backbones/`: the Hiera trunk, the FPN neck around it, and their utilities.

pub(crate) mod hieradet;
pub(crate) mod image_encoder;
pub(crate) mod utils;
