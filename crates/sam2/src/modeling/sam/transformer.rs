//! `sam2/modeling/sam/transformer.py`: the two-way transformer of the mask decoder, its
//! attention layer, and the rotary attention used by memory attention.

use crate::config::RoPEAttentionConfig;
use crate::cpu::{self, flash_attention};
use crate::modeling::position_encoding::AxialRope;
use crate::modeling::sam2_utils::{sdpa, Activation, LayerNorm, Linear, Mlp};
use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

/// `Attention`: projections to an internal width (`embedding_dim / downsample_rate`), heads,
/// scaled dot-product attention, output projection.
#[derive(Debug, Clone)]
pub struct Attention {
    /// `q_proj`.
    pub q_proj: Linear,
    /// `k_proj`.
    pub k_proj: Linear,
    /// `v_proj`.
    pub v_proj: Linear,
    /// `out_proj`.
    pub out_proj: Linear,
    /// Heads.
    pub num_heads: usize,
    /// Internal width.
    pub internal_dim: usize,
}

impl Attention {
    /// Loads the four projections under `vb`.
    pub fn new(
        embedding_dim: usize,
        num_heads: usize,
        downsample_rate: usize,
        kv_in_dim: Option<usize>,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let internal_dim = embedding_dim / downsample_rate;
        if num_heads == 0 || !internal_dim.is_multiple_of(num_heads) {
            candle_core::bail!("num_heads {num_heads} must divide internal dim {internal_dim}");
        }
        let kv = kv_in_dim.unwrap_or(embedding_dim);
        Ok(Attention {
            q_proj: Linear::new(embedding_dim, internal_dim, vb.pp("q_proj"))?,
            k_proj: Linear::new(kv, internal_dim, vb.pp("k_proj"))?,
            v_proj: Linear::new(kv, internal_dim, vb.pp("v_proj"))?,
            out_proj: Linear::new(internal_dim, embedding_dim, vb.pp("out_proj"))?,
            num_heads,
            internal_dim,
        })
    }

    // [B, N, C] -> [B, heads, N, C/heads]
    fn separate_heads(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, n, c) = x.dims3()?;
        x.reshape((b, n, self.num_heads, c / self.num_heads))?
            .transpose(1, 2)?
            .contiguous()
    }

    fn recombine_heads(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, h, n, d) = x.dims4()?;
        x.transpose(1, 2)?.reshape((b, n, h * d))
    }

    /// `forward(q, k, v)` on `[B, N, C]` tensors.
    pub fn forward(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> candle_core::Result<Tensor> {
        let q = self.separate_heads(&self.q_proj.forward(q)?)?;
        let k = self.separate_heads(&self.k_proj.forward(k)?)?;
        let v = self.separate_heads(&self.v_proj.forward(v)?)?;
        let o = sdpa(&q, &k, &v)?;
        self.out_proj.forward(&self.recombine_heads(&o)?)
    }
}

/// `RoPEAttention`: [`Attention`] with 2-D axial rotary encoding of queries and of the first
/// `L - num_k_exclude_rope` keys (the object-pointer tokens at the end are not rotated).
#[derive(Debug, Clone)]
pub struct RoPEAttention {
    /// The projections.
    pub attn: Attention,
    /// Repeat the query table over memory keys.
    pub rope_k_repeat: bool,
    /// Frequency base.
    pub rope_theta: f32,
    /// Tables for the model's feature map (built once at load).
    pub rope: AxialRope,
}

impl RoPEAttention {
    /// Loads the projections under `vb` and builds the RoPE tables for a `side x side` map.
    pub fn new(c: &RoPEAttentionConfig, side: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let attn = Attention::new(
            c.embedding_dim,
            c.num_heads,
            c.downsample_rate,
            c.kv_in_dim,
            vb.clone(),
        )?;
        let head_dim = attn.internal_dim / attn.num_heads;
        let rope = AxialRope::new(head_dim, side, side, c.rope_theta as f32, vb.device())?;
        Ok(RoPEAttention {
            attn,
            rope_k_repeat: c.rope_k_repeat,
            rope_theta: c.rope_theta as f32,
            rope,
        })
    }

    /// `forward(q, k, v, num_k_exclude_rope)` on `[B, N, C]` tensors.
    pub fn forward(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        num_k_exclude_rope: usize,
    ) -> candle_core::Result<Tensor> {
        let a = &self.attn;
        let q = a.separate_heads(&a.q_proj.forward(q)?)?;
        let k = a.separate_heads(&a.k_proj.forward(k)?)?;
        // Memory cross-attention reads 64-wide memory tokens projected to 256-wide values. The
        // rows of the attention matrix P sum to 1, so P (M Wv^T + bv) = (P M) Wv^T + bv: with one
        // head, attending over the raw memory and projecting the Nq outputs afterwards is the
        // same product with the largest matmul (Nq x Nk x width) 4x narrower.
        let project_after =
            a.num_heads == 1 && v.dim(2)? < a.internal_dim && flash_attention::supported(v);
        let v = if project_after {
            v.unsqueeze(1)?
        } else {
            a.separate_heads(&a.v_proj.forward(v)?)?
        };
        let nq = q.dim(2)?;
        // The reference takes w = h = sqrt(N) and rebuilds the table when N changes.
        let rebuilt;
        let rope = if nq == self.rope.n {
            &self.rope
        } else {
            let side = (nq as f64).sqrt().round() as usize;
            if side * side != nq {
                candle_core::bail!("RoPE attention needs a square feature map, got {nq} tokens");
            }
            rebuilt = AxialRope::new(self.rope.dim, side, side, self.rope_theta, q.device())?;
            &rebuilt
        };
        let nk = k.dim(2)?;
        if nk != nq && !self.rope_k_repeat {
            candle_core::bail!("RoPE attention: {nk} keys for {nq} queries needs rope_k_repeat");
        }
        let q = rope.apply(&q)?;
        let k = rope.apply_except_last(&k, num_k_exclude_rope.min(nk))?;
        let o = a.recombine_heads(&sdpa(&q, &k, &v)?)?;
        let o = if project_after {
            a.v_proj.forward(&o)?
        } else {
            o
        };
        a.out_proj.forward(&o)
    }
}

/// `TwoWayAttentionBlock`.
#[derive(Debug, Clone)]
pub struct TwoWayAttentionBlock {
    /// `self_attn`.
    pub self_attn: Attention,
    /// `norm1`.
    pub norm1: LayerNorm,
    /// `cross_attn_token_to_image`.
    pub cross_attn_token_to_image: Attention,
    /// `norm2`.
    pub norm2: LayerNorm,
    /// `mlp`.
    pub mlp: Mlp,
    /// `norm3`.
    pub norm3: LayerNorm,
    /// `norm4`.
    pub norm4: LayerNorm,
    /// `cross_attn_image_to_token`.
    pub cross_attn_image_to_token: Attention,
    /// The first layer adds no position encoding to its self-attention queries.
    pub skip_first_layer_pe: bool,
}

impl TwoWayAttentionBlock {
    fn new(
        dim: usize,
        num_heads: usize,
        mlp_dim: usize,
        downsample: usize,
        skip_first_layer_pe: bool,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(TwoWayAttentionBlock {
            self_attn: Attention::new(dim, num_heads, 1, None, vb.pp("self_attn"))?,
            norm1: LayerNorm::new(dim, 1e-5, vb.pp("norm1"))?,
            cross_attn_token_to_image: Attention::new(
                dim,
                num_heads,
                downsample,
                None,
                vb.pp("cross_attn_token_to_image"),
            )?,
            norm2: LayerNorm::new(dim, 1e-5, vb.pp("norm2"))?,
            mlp: Mlp::new(dim, mlp_dim, dim, 2, Activation::Relu, false, vb.pp("mlp"))?,
            norm3: LayerNorm::new(dim, 1e-5, vb.pp("norm3"))?,
            norm4: LayerNorm::new(dim, 1e-5, vb.pp("norm4"))?,
            cross_attn_image_to_token: Attention::new(
                dim,
                num_heads,
                downsample,
                None,
                vb.pp("cross_attn_image_to_token"),
            )?,
            skip_first_layer_pe,
        })
    }

    /// Returns the updated (queries, keys).
    pub fn forward(
        &self,
        queries: &Tensor,
        keys: &Tensor,
        query_pe: &Tensor,
        key_pe: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let mut queries = if self.skip_first_layer_pe {
            self.self_attn.forward(queries, queries, queries)?
        } else {
            let q = (queries + query_pe)?;
            (queries + self.self_attn.forward(&q, &q, queries)?)?
        };
        queries = self.norm1.forward(&queries)?;
        let q = (&queries + query_pe)?;
        let k = (keys + key_pe)?;
        queries = (&queries + self.cross_attn_token_to_image.forward(&q, &k, keys)?)?;
        queries = self.norm2.forward(&queries)?;
        queries = (&queries + self.mlp.forward(&queries)?)?;
        queries = self.norm3.forward(&queries)?;
        let q = (&queries + query_pe)?;
        let keys = (keys + self.cross_attn_image_to_token.forward(&k, &q, &queries)?)?;
        let keys = self.norm4.forward(&keys)?;
        Ok((queries, keys))
    }
}

/// Tokens `[B, N, C]`, image tokens `[B, hw, C]`, and each layer's (queries, keys).
pub type TwoWayOutput = (Tensor, Tensor, Vec<(Tensor, Tensor)>);

/// `TwoWayTransformer`.
#[derive(Debug, Clone)]
pub struct TwoWayTransformer {
    /// `layers`.
    pub layers: Vec<TwoWayAttentionBlock>,
    /// `final_attn_token_to_image`.
    pub final_attn_token_to_image: Attention,
    /// `norm_final_attn`.
    pub norm_final_attn: LayerNorm,
}

impl TwoWayTransformer {
    /// Loads the transformer under `vb` (`sam_mask_decoder.transformer`).
    pub fn new(
        depth: usize,
        dim: usize,
        num_heads: usize,
        mlp_dim: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let layers = (0..depth)
            .map(|i| {
                TwoWayAttentionBlock::new(
                    dim,
                    num_heads,
                    mlp_dim,
                    2,
                    i == 0,
                    vb.pp(format!("layers.{i}")),
                )
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(TwoWayTransformer {
            layers,
            final_attn_token_to_image: Attention::new(
                dim,
                num_heads,
                2,
                None,
                vb.pp("final_attn_token_to_image"),
            )?,
            norm_final_attn: LayerNorm::new(dim, 1e-5, vb.pp("norm_final_attn"))?,
        })
    }

    /// `image_embedding`, `image_pe`: `[B, C, h, w]`; `point_embedding`: `[B, N, C]`.
    /// Returns the tokens `[B, N, C]` and the image tokens `[B, hw, C]`, and each layer's
    /// (queries, keys) for inspection.
    pub fn forward(
        &self,
        image_embedding: &Tensor,
        image_pe: &Tensor,
        point_embedding: &Tensor,
    ) -> candle_core::Result<TwoWayOutput> {
        // [B, C, H, W] -> [B, HW, C] (the parallel channels-last copy).
        let tokens = |t: &Tensor| -> candle_core::Result<Tensor> {
            let (b, c, h, w) = t.dims4()?;
            cpu::bchw_to_bhwc(t)?.reshape((b, h * w, c))
        };
        let image_embedding = tokens(image_embedding)?;
        let image_pe = tokens(image_pe)?;
        let mut queries = point_embedding.clone();
        let mut keys = image_embedding;
        let mut per_layer = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            (queries, keys) = layer.forward(&queries, &keys, point_embedding, &image_pe)?;
            per_layer.push((queries.clone(), keys.clone()));
        }
        let q = (&queries + point_embedding)?;
        let k = (&keys + &image_pe)?;
        let attn = self.final_attn_token_to_image.forward(&q, &k, &keys)?;
        let queries = self.norm_final_attn.forward(&(queries + attn)?)?;
        Ok((queries, keys, per_layer))
    }
}
