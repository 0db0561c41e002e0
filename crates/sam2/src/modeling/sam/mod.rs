//! `sam2/modeling/sam/`: the SAM heads (prompt encoder, mask decoder) and their two-way
//! transformer, with the RoPE attention memory attention reuses.

pub(crate) mod mask_decoder;
pub(crate) mod prompt_encoder;
pub(crate) mod transformer;
