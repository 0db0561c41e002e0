//! `sam2/modeling/sam/prompt_encoder.py`: points (with labels: 1 positive, 0 negative,
//! -1 padding, 2/3 box corners), boxes and mask inputs to sparse and dense prompt embeddings.

use crate::modeling::position_encoding::PositionEmbeddingRandom;
use crate::modeling::sam2_utils::{Activation, LayerNorm2d};
use candle_core::{Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

/// `PromptEncoder`.
#[derive(Debug, Clone)]
pub struct PromptEncoder {
    /// Channels.
    pub embed_dim: usize,
    /// `(h, w)` of the image embedding.
    pub image_embedding_size: (usize, usize),
    /// `(H, W)` of the model input.
    pub input_image_size: (usize, usize),
    /// `pe_layer`.
    pub pe_layer: PositionEmbeddingRandom,
    /// `point_embeddings.{0..3}.weight`, each `[1, C]`.
    pub point_embeddings: Vec<Tensor>,
    /// `not_a_point_embed.weight`.
    pub not_a_point_embed: Tensor,
    /// `mask_downscaling.{0,1,3,4,6}`.
    pub mask_downscaling: (Conv2d, LayerNorm2d, Conv2d, LayerNorm2d, Conv2d),
    /// `no_mask_embed.weight`, `[1, C]`.
    pub no_mask_embed: Tensor,
    /// The dense positional encoding `get_dense_pe()`, built once.
    pub dense_pe: Tensor,
}

fn conv(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    vb: VarBuilder,
) -> candle_core::Result<Conv2d> {
    Ok(Conv2d::new(
        vb.get((cout, cin, k, k), "weight")?,
        Some(vb.get(cout, "bias")?),
        Conv2dConfig {
            stride,
            ..Default::default()
        },
    ))
}

impl PromptEncoder {
    /// Loads under `vb` (`sam_prompt_encoder`).
    pub fn new(
        embed_dim: usize,
        image_embedding_size: (usize, usize),
        input_image_size: (usize, usize),
        mask_in_chans: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let pe_layer = PositionEmbeddingRandom::new(embed_dim / 2, vb.pp("pe_layer"))?;
        let point_embeddings = (0..4)
            .map(|i| vb.get((1, embed_dim), &format!("point_embeddings.{i}.weight")))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let md = vb.pp("mask_downscaling");
        let q = mask_in_chans / 4;
        let mask_downscaling = (
            conv(1, q, 2, 2, md.pp("0"))?,
            LayerNorm2d::new(q, md.pp("1"))?,
            conv(q, mask_in_chans, 2, 2, md.pp("3"))?,
            LayerNorm2d::new(mask_in_chans, md.pp("4"))?,
            conv(mask_in_chans, embed_dim, 1, 1, md.pp("6"))?,
        );
        let dense_pe =
            pe_layer.dense(image_embedding_size.0, image_embedding_size.1, vb.device())?;
        Ok(PromptEncoder {
            embed_dim,
            image_embedding_size,
            input_image_size,
            point_embeddings,
            not_a_point_embed: vb.get((1, embed_dim), "not_a_point_embed.weight")?,
            mask_downscaling,
            no_mask_embed: vb.get((1, embed_dim), "no_mask_embed.weight")?,
            pe_layer,
            dense_pe,
        })
    }

    /// `mask_input_size`: 4x the embedding size.
    pub fn mask_input_size(&self) -> (usize, usize) {
        (
            4 * self.image_embedding_size.0,
            4 * self.image_embedding_size.1,
        )
    }

    /// `get_dense_pe()`, `[1, C, h, w]`.
    pub fn get_dense_pe(&self) -> &Tensor {
        &self.dense_pe
    }

    /// `_embed_points` for one prompt (batch 1): `[N (+1), C]`.
    pub fn embed_points(
        &self,
        points: &[[f32; 2]],
        labels: &[i32],
        pad: bool,
    ) -> candle_core::Result<Tensor> {
        let mut coords: Vec<[f32; 2]> = points.iter().map(|p| [p[0] + 0.5, p[1] + 0.5]).collect();
        let mut labels = labels.to_vec();
        if pad {
            coords.push([0.0, 0.0]);
            labels.push(-1);
        }
        let dev = self.no_mask_embed.device();
        let pe = self
            .pe_layer
            .with_coords(&coords, self.input_image_size, dev)?;
        let mut rows = Vec::with_capacity(labels.len());
        for (i, &l) in labels.iter().enumerate() {
            let row = pe.narrow(0, i, 1)?;
            let row = match l {
                -1 => self.not_a_point_embed.clone(),
                0..=3 => (row + &self.point_embeddings[l as usize])?,
                other => candle_core::bail!("point label {other} (expected -1, 0, 1, 2 or 3)"),
            };
            rows.push(row);
        }
        Tensor::cat(&rows, 0)
    }

    /// `_embed_boxes` for one box `[x0, y0, x1, y1]`: `[2, C]`.
    pub fn embed_box(&self, b: [f32; 4]) -> candle_core::Result<Tensor> {
        let coords = [[b[0] + 0.5, b[1] + 0.5], [b[2] + 0.5, b[3] + 0.5]];
        let dev = self.no_mask_embed.device();
        let pe = self
            .pe_layer
            .with_coords(&coords, self.input_image_size, dev)?;
        let c0 = (pe.narrow(0, 0, 1)? + &self.point_embeddings[2])?;
        let c1 = (pe.narrow(0, 1, 1)? + &self.point_embeddings[3])?;
        Tensor::cat(&[c0, c1], 0)
    }

    /// `_embed_masks`: `[1, 1, 4h, 4w]` -> `[1, C, h, w]`.
    pub fn embed_mask(&self, mask: &Tensor) -> candle_core::Result<Tensor> {
        let (c0, n1, c3, n4, c6) = &self.mask_downscaling;
        let g = Activation::Gelu;
        let x = g.apply(&n1.forward(&c0.forward(mask)?)?)?;
        let x = g.apply(&n4.forward(&c3.forward(&x)?)?)?;
        c6.forward(&x)
    }

    /// `forward(points, boxes, masks)` for batch 1: sparse `[1, N, C]` and dense `[1, C, h, w]`.
    /// Points are padded with a not-a-point when there is no box, as in the reference.
    pub fn forward(
        &self,
        points: Option<(&[[f32; 2]], &[i32])>,
        boxes: Option<[f32; 4]>,
        mask: Option<&Tensor>,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let mut parts = Vec::new();
        if let Some((p, l)) = points {
            parts.push(self.embed_points(p, l, boxes.is_none())?);
        }
        if let Some(b) = boxes {
            parts.push(self.embed_box(b)?);
        }
        let sparse = if parts.is_empty() {
            Tensor::zeros(
                (0, self.embed_dim),
                candle_core::DType::F32,
                self.no_mask_embed.device(),
            )?
        } else {
            Tensor::cat(&parts, 0)?
        };
        let dense = match mask {
            Some(m) => self.embed_mask(m)?,
            None => {
                let (h, w) = self.image_embedding_size;
                self.no_mask_embed
                    .reshape((1, self.embed_dim, 1, 1))?
                    .broadcast_as((1, self.embed_dim, h, w))?
                    .contiguous()?
            }
        };
        Ok((sparse.unsqueeze(0)?, dense))
    }
}
