//! `sam2/modeling/memory_attention.py`: conditions the current frame's features on the memory
//! bank (self-attention with RoPE, cross-attention to spatial memories with RoPE and to object
//! pointers without it, MLP), batch-first throughout.

use crate::config::{MemoryAttentionConfig, MemoryAttentionLayerConfig};
use crate::cpu;
use crate::modeling::sam::transformer::RoPEAttention;
use crate::modeling::sam2_utils::{two_layers, Activation, LayerNorm, Linear};
use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

/// `MemoryAttentionLayer`.
#[derive(Debug, Clone)]
pub struct MemoryAttentionLayer {
    /// `self_attn`.
    pub self_attn: RoPEAttention,
    /// `cross_attn_image`.
    pub cross_attn_image: RoPEAttention,
    /// `linear1`.
    pub linear1: Linear,
    /// `linear2`.
    pub linear2: Linear,
    /// `norm1`.
    pub norm1: LayerNorm,
    /// `norm2`.
    pub norm2: LayerNorm,
    /// `norm3`.
    pub norm3: LayerNorm,
    /// MLP activation.
    pub activation: Activation,
    /// See the config.
    pub pos_enc_at_attn: bool,
    /// See the config.
    pub pos_enc_at_cross_attn_queries: bool,
    /// See the config.
    pub pos_enc_at_cross_attn_keys: bool,
}

impl MemoryAttentionLayer {
    fn new(
        c: &MemoryAttentionLayerConfig,
        side: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let d = c.d_model;
        Ok(MemoryAttentionLayer {
            self_attn: RoPEAttention::new(&c.self_attention, side, vb.pp("self_attn"))?,
            cross_attn_image: RoPEAttention::new(
                &c.cross_attention,
                side,
                vb.pp("cross_attn_image"),
            )?,
            linear1: Linear::new(d, c.dim_feedforward, vb.pp("linear1"))?,
            linear2: Linear::new(c.dim_feedforward, d, vb.pp("linear2"))?,
            norm1: LayerNorm::new(d, 1e-5, vb.pp("norm1"))?,
            norm2: LayerNorm::new(d, 1e-5, vb.pp("norm2"))?,
            norm3: LayerNorm::new(d, 1e-5, vb.pp("norm3"))?,
            activation: Activation::from_name(&c.activation)
                .ok_or_else(|| candle_core::Error::Msg(format!("activation {:?}", c.activation)))?,
            pos_enc_at_attn: c.pos_enc_at_attn,
            pos_enc_at_cross_attn_queries: c.pos_enc_at_cross_attn_queries,
            pos_enc_at_cross_attn_keys: c.pos_enc_at_cross_attn_keys,
        })
    }

    /// One layer on batch-first `[B, N, C]` / `[B, M, C_mem]` tensors. The reference's `pos`
    /// enters only through the cross-attention keys, so it is taken as `memory_with_pos`:
    /// `Some(memory + pos)` where `pos_enc_at_cross_attn_keys` (formed once by
    /// [`MemoryAttention::forward`] for all its layers), else `None` (the keys are the memory).
    pub fn forward(
        &self,
        tgt: &Tensor,
        memory: &Tensor,
        memory_with_pos: Option<&Tensor>,
        query_pos: &Tensor,
        num_k_exclude_rope: usize,
    ) -> candle_core::Result<Tensor> {
        // Self-attention.
        let t2 = self.norm1.forward(tgt)?;
        let qk = if self.pos_enc_at_attn {
            cpu::add(&t2, query_pos)?
        } else {
            t2.clone()
        };
        let t2 = self.self_attn.forward(&qk, &qk, &t2, 0)?;
        let tgt = cpu::add(tgt, &t2)?;
        // Cross-attention to the memory.
        let t2 = self.norm2.forward(&tgt)?;
        let q = if self.pos_enc_at_cross_attn_queries {
            cpu::add(&t2, query_pos)?
        } else {
            t2
        };
        let keys = memory_with_pos.unwrap_or(memory);
        let t2 = self
            .cross_attn_image
            .forward(&q, keys, memory, num_k_exclude_rope)?;
        let tgt = cpu::add(&tgt, &t2)?;
        // MLP.
        let t2 = self.norm3.forward(&tgt)?;
        let t2 = two_layers(&t2, &self.linear1, self.activation, &self.linear2)?;
        cpu::add(&tgt, &t2)
    }
}

/// `MemoryAttention`.
#[derive(Debug, Clone)]
pub struct MemoryAttention {
    /// `layers`.
    pub layers: Vec<MemoryAttentionLayer>,
    /// `norm`.
    pub norm: LayerNorm,
    /// Add 0.1 x the position encoding to the input.
    pub pos_enc_at_input: bool,
}

impl MemoryAttention {
    /// Loads under `vb` (`memory_attention`); `side` is the feature map size (image_size / 16).
    pub fn new(
        c: &MemoryAttentionConfig,
        side: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(MemoryAttention {
            layers: (0..c.num_layers)
                .map(|i| MemoryAttentionLayer::new(&c.layer, side, vb.pp(format!("layers.{i}"))))
                .collect::<candle_core::Result<Vec<_>>>()?,
            norm: LayerNorm::new(c.d_model, 1e-5, vb.pp("norm"))?,
            pos_enc_at_input: c.pos_enc_at_input,
        })
    }

    /// `curr`, `curr_pos`: `[B, HW, C]`; `memory`, `memory_pos`: `[B, M, C_mem]`; the last
    /// `num_obj_ptr_tokens` memory tokens are object pointers (no RoPE). Returns the normed
    /// output `[B, HW, C]` and each layer's output.
    pub fn forward(
        &self,
        curr: &Tensor,
        memory: &Tensor,
        curr_pos: &Tensor,
        memory_pos: &Tensor,
        num_obj_ptr_tokens: usize,
    ) -> candle_core::Result<(Tensor, Vec<Tensor>)> {
        let mut output = if self.pos_enc_at_input {
            (curr + (curr_pos * 0.1)?)?
        } else {
            curr.clone()
        };
        let mut per_layer = Vec::with_capacity(self.layers.len());
        // `memory + memory_pos` once for all layers that take it as keys.
        let memory_with_pos = if self.layers.iter().any(|l| l.pos_enc_at_cross_attn_keys) {
            Some(cpu::add(memory, memory_pos)?)
        } else {
            None
        };
        for layer in &self.layers {
            let keys = memory_with_pos
                .as_ref()
                .filter(|_| layer.pos_enc_at_cross_attn_keys);
            output = layer.forward(&output, memory, keys, curr_pos, num_obj_ptr_tokens)?;
            per_layer.push(output.clone());
        }
        Ok((self.norm.forward(&output)?, per_layer))
    }
}
