//! `sam2/modeling/sam2_base.py`: the SAM2 model and one tracking step: image features, memory
//! conditioning (`_prepare_memory_conditioned_features`), the SAM heads
//! (`_forward_sam_heads`), object pointers, and memory encoding (`_encode_new_memory`).
//!
//! The batch is always one object (the official predictor runs each object alone too); the
//! per-object memory lives in a [`MemoryBank`], which the caller owns.
//!
//! The model and the tracking step are here, the memory conditioning in `memory.rs`, what a
//! step reads and returns in `types.rs`; `Sam2Base::from_checkpoint` is in `load`.

use crate::config::Sam2Config;
use crate::cpu::interpolate::{interpolate, Mode};
use crate::error::{Result, Sam2Error};
use crate::modeling::backbones::image_encoder::{compose_lateral, ImageEncoder};
use crate::modeling::memory_attention::MemoryAttention;
use crate::modeling::memory_encoder::{MemoryEncoder, MemoryEncoderOutput};
use crate::modeling::sam::mask_decoder::MaskDecoder;
use crate::modeling::sam::prompt_encoder::PromptEncoder;
use crate::modeling::sam2_utils::{
    argmax_first, conv2d, round_to_bf16, scalar, Activation, Linear, Mlp,
};
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};
use types::ms_since;

mod memory;
mod types;

pub use types::{
    FrameFeatures, FrameMemory, MemoryBank, MemoryInputs, PointInputs, SamOutputs, StageTimes,
    TrackOutput, NO_OBJ_SCORE,
};

/// `SAM2Base`.
#[derive(Debug, Clone)]
pub struct Sam2Base {
    /// The config it was built from.
    pub cfg: Sam2Config,
    /// `image_encoder`.
    pub image_encoder: ImageEncoder,
    /// `memory_attention`.
    pub memory_attention: MemoryAttention,
    /// `memory_encoder`.
    pub memory_encoder: MemoryEncoder,
    /// `sam_prompt_encoder`.
    pub sam_prompt_encoder: PromptEncoder,
    /// `sam_mask_decoder`.
    pub sam_mask_decoder: MaskDecoder,
    /// `maskmem_tpos_enc`, `[num_maskmem, 1, 1, M]`.
    pub maskmem_tpos_enc: Tensor,
    /// `no_mem_embed`, `[1, 1, C]`.
    pub no_mem_embed: Tensor,
    /// `no_mem_pos_enc`, `[1, 1, C]`.
    pub no_mem_pos_enc: Tensor,
    /// `mask_downsample` (mask inputs to the decoder's scale; with object pointers).
    pub mask_downsample: Option<Conv2d>,
    /// `no_obj_ptr`, `[1, C]`.
    pub no_obj_ptr: Option<Tensor>,
    /// `obj_ptr_proj` (MLP, or a linear layer as a 1-layer MLP; `None` = identity).
    pub obj_ptr_proj: Option<Mlp>,
    /// `obj_ptr_tpos_proj` (`None` = identity).
    pub obj_ptr_tpos_proj: Option<Linear>,
    /// `no_obj_embed_spatial`, `[1, M]`.
    pub no_obj_embed_spatial: Option<Tensor>,
    /// The memory position encoding flattened to `[1, hw, M]` (same for every frame).
    pub maskmem_pos_flat: Tensor,
    /// `conv_s0` and `conv_s1` composed with the neck's lateral convs of levels 0 and 1
    /// (see `image_encoder::compose_lateral`), where the config allows it: `forward_image`
    /// then skips those two neck levels.
    pub high_res_direct: Option<(Conv2d, Conv2d)>,
}

impl Sam2Base {
    /// Builds the model from weights under `vb` (the state-dict root).
    pub fn new(cfg: &Sam2Config, vb: VarBuilder) -> Result<Self> {
        cfg.validate()?;
        Ok(Self::build(cfg, vb)?)
    }

    pub(crate) fn build(cfg: &Sam2Config, vb: VarBuilder) -> candle_core::Result<Self> {
        let c = cfg.hidden_dim();
        let m = cfg.mem_dim();
        let side = cfg.embedding_size();
        let image_encoder =
            ImageEncoder::new(&cfg.image_encoder, cfg.image_size, vb.pp("image_encoder"))?;
        let memory_attention =
            MemoryAttention::new(&cfg.memory_attention, side, vb.pp("memory_attention"))?;
        let memory_encoder =
            MemoryEncoder::new(&cfg.memory_encoder, side, vb.pp("memory_encoder"))?;
        let sam_prompt_encoder = PromptEncoder::new(
            c,
            (side, side),
            (cfg.image_size, cfg.image_size),
            16,
            vb.pp("sam_prompt_encoder"),
        )?;
        let sam_mask_decoder = MaskDecoder::new(
            c,
            cfg.use_high_res_features_in_sam,
            cfg.iou_prediction_use_sigmoid,
            cfg.pred_obj_scores,
            cfg.pred_obj_scores_mlp,
            cfg.use_multimask_token_for_obj_ptr,
            cfg.sam_mask_decoder_extra_args.clone(),
            vb.pp("sam_mask_decoder"),
        )?;
        let mask_downsample = if cfg.use_obj_ptrs_in_encoder {
            Some(Conv2d::new(
                vb.get((1, 1, 4, 4), "mask_downsample.weight")?,
                Some(vb.get(1, "mask_downsample.bias")?),
                Conv2dConfig {
                    stride: 4,
                    ..Default::default()
                },
            ))
        } else {
            None
        };
        let obj_ptr_proj = if !cfg.use_obj_ptrs_in_encoder {
            None
        } else if cfg.use_mlp_for_obj_ptr_proj {
            Some(Mlp::new(
                c,
                c,
                c,
                3,
                Activation::Relu,
                false,
                vb.pp("obj_ptr_proj"),
            )?)
        } else {
            Some(Mlp {
                layers: vec![Linear::new(c, c, vb.pp("obj_ptr_proj"))?],
                sigmoid_output: false,
                act: Activation::Relu,
            })
        };
        let high_res_direct = Self::compose_high_res(cfg, &image_encoder, &sam_mask_decoder)?;
        let maskmem_pos_flat = memory_encoder
            .pos
            .flatten_from(2)?
            .transpose(1, 2)?
            .contiguous()?;
        Ok(Sam2Base {
            cfg: cfg.clone(),
            maskmem_tpos_enc: vb.get((cfg.num_maskmem, 1, 1, m), "maskmem_tpos_enc")?,
            no_mem_embed: vb.get((1, 1, c), "no_mem_embed")?,
            no_mem_pos_enc: vb.get((1, 1, c), "no_mem_pos_enc")?,
            mask_downsample,
            no_obj_ptr: if cfg.pred_obj_scores && cfg.use_obj_ptrs_in_encoder {
                Some(vb.get((1, c), "no_obj_ptr")?)
            } else {
                None
            },
            obj_ptr_proj,
            obj_ptr_tpos_proj: if cfg.proj_tpos_enc_in_obj_ptrs {
                Some(Linear::new(c, m, vb.pp("obj_ptr_tpos_proj"))?)
            } else {
                None
            },
            no_obj_embed_spatial: if cfg.no_obj_embed_spatial {
                Some(vb.get((1, m), "no_obj_embed_spatial")?)
            } else {
                None
            },
            image_encoder,
            memory_attention,
            memory_encoder,
            sam_prompt_encoder,
            sam_mask_decoder,
            maskmem_pos_flat,
            high_res_direct,
        })
    }

    // The decoder's high-resolution projections composed with the neck levels they read:
    // those must be levels 0 and 1 (three levels left after `scalp`, as in every SAM2
    // config) and plain laterals.
    fn compose_high_res(
        cfg: &Sam2Config,
        image_encoder: &ImageEncoder,
        decoder: &MaskDecoder,
    ) -> candle_core::Result<Option<(Conv2d, Conv2d)>> {
        let Some((s0, s1)) = &decoder.conv_s else {
            return Ok(None);
        };
        let neck = &image_encoder.neck;
        if !cfg.use_high_res_features_in_sam
            || neck.convs.len().checked_sub(image_encoder.scalp) != Some(3)
        {
            return Ok(None);
        }
        Ok(
            match (compose_lateral(neck, 0, s0)?, compose_lateral(neck, 1, s1)?) {
                (Some(c0), Some(c1)) => Some((c0, c1)),
                _ => None,
            },
        )
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        self.no_mem_embed.device()
    }

    /// `forward_image` + `_prepare_backbone_features` for one normalised `[1, 3, S, S]` image.
    pub fn forward_image(&self, img: &Tensor) -> Result<FrameFeatures> {
        let s = self.cfg.image_size;
        let dims = img.dims();
        if dims != [1, 3, s, s] {
            return Err(Sam2Error::Input(format!(
                "image tensor is {dims:?}, the model needs [1, 3, {s}, {s}]"
            )));
        }
        let img = img.to_dtype(DType::F32)?;
        if let Some((c0, c1)) = &self.high_res_direct {
            let (out, trunk) = self.image_encoder.forward_from(&img, 2)?;
            let (Some(vision_feats), Some(vision_pos)) =
                (out.backbone_fpn.last(), out.vision_pos_enc.last())
            else {
                return Err(
                    candle_core::Error::Msg("image encoder returned no level".into()).into(),
                );
            };
            return Ok(FrameFeatures {
                vision_feats: vision_feats.clone(),
                vision_pos: vision_pos.clone(),
                high_res: Some((conv2d(c0, &trunk[0])?, conv2d(c1, &trunk[1])?)),
            });
        }
        let out = self.image_encoder.forward(&img)?;
        let n = out.backbone_fpn.len();
        let high_res = match &self.sam_mask_decoder.conv_s {
            Some((c0, c1)) if self.cfg.use_high_res_features_in_sam => Some((
                conv2d(c0, &out.backbone_fpn[n - 3])?,
                conv2d(c1, &out.backbone_fpn[n - 2])?,
            )),
            _ => None,
        };
        Ok(FrameFeatures {
            vision_feats: out.backbone_fpn[n - 1].clone(),
            vision_pos: out.vision_pos_enc[n - 1].clone(),
            high_res,
        })
    }

    /// `_use_multimask`.
    pub fn use_multimask(
        &self,
        is_init_cond_frame: bool,
        point_inputs: Option<&PointInputs>,
    ) -> bool {
        let num_pts = point_inputs.map_or(0, |p| p.labels.len());
        self.cfg.multimask_output_in_sam
            && (is_init_cond_frame || self.cfg.multimask_output_for_tracking)
            && (self.cfg.multimask_min_pt_num <= num_pts
                && num_pts <= self.cfg.multimask_max_pt_num)
    }

    /// `_forward_sam_heads` (batch 1). `mask_inputs` must already be at the prompt encoder's
    /// mask size (`4h x 4w`).
    pub fn forward_sam_heads(
        &self,
        backbone_features: &Tensor,
        point_inputs: Option<&PointInputs>,
        mask_inputs: Option<&Tensor>,
        high_res: Option<(&Tensor, &Tensor)>,
        multimask_output: bool,
    ) -> Result<SamOutputs> {
        let empty = PointInputs {
            coords: vec![[0.0, 0.0]],
            labels: vec![-1],
        };
        let p = point_inputs.unwrap_or(&empty);
        if let Some(m) = mask_inputs {
            let (mh, mw) = self.sam_prompt_encoder.mask_input_size();
            if m.dims() != [1, 1, mh, mw] {
                return Err(Sam2Error::Input(format!(
                    "mask input is {:?}, expected [1, 1, {mh}, {mw}] (resizing mask inputs is not implemented)",
                    m.dims()
                )));
            }
        }
        let (sparse, dense) =
            self.sam_prompt_encoder
                .forward(Some((&p.coords, &p.labels)), None, mask_inputs)?;
        let dec = self.sam_mask_decoder.forward(
            backbone_features,
            self.sam_prompt_encoder.get_dense_pe(),
            &sparse,
            &dense,
            multimask_output,
            high_res,
        )?;
        let score = scalar(&dec.object_score_logits)?;
        let mut low_res_multimasks = dec.masks.clone();
        let is_obj_appearing = score > 0.0;
        if self.cfg.pred_obj_scores && !is_obj_appearing {
            low_res_multimasks = low_res_multimasks
                .ones_like()?
                .affine(0.0, NO_OBJ_SCORE as f64)?;
        }
        let ious_v = dec.iou_pred.flatten_all()?.to_vec1::<f32>()?;
        let ntok = dec.sam_tokens_out.dim(1)?;
        let (best, mut token) = if multimask_output {
            let best = argmax_first(&ious_v);
            let tok_i = if ntok > 1 { best } else { 0 };
            (best, dec.sam_tokens_out.narrow(1, tok_i, 1)?.squeeze(1)?)
        } else {
            (0, dec.sam_tokens_out.narrow(1, 0, 1)?.squeeze(1)?)
        };
        let low_res_masks = low_res_multimasks.narrow(1, best, 1)?;
        let s = self.cfg.image_size;
        let high_res_masks = interpolate(&low_res_masks, (s, s), Mode::Bilinear)?;
        if let Some(proj) = &self.obj_ptr_proj {
            token = proj.forward(&token)?;
        }
        let mut obj_ptr = token;
        if self.cfg.pred_obj_scores {
            if let Some(no_obj_ptr) = &self.no_obj_ptr {
                let lambda = if self.cfg.soft_no_obj_ptr {
                    1.0 / (1.0 + (-score).exp())
                } else if is_obj_appearing {
                    1.0
                } else {
                    0.0
                };
                if self.cfg.fixed_no_obj_ptr {
                    obj_ptr = (obj_ptr * lambda as f64)?;
                }
                obj_ptr = (obj_ptr + (no_obj_ptr * (1.0 - lambda as f64))?)?;
            }
        }
        Ok(SamOutputs {
            low_res_multimasks,
            ious: dec.iou_pred.clone(),
            low_res_masks,
            high_res_masks,
            obj_ptr,
            object_score_logits: score,
            iou: ious_v[best],
            decoder: dec,
        })
    }
    /// `_encode_new_memory` (batch 1): memory features `[1, M, h, w]` in f32.
    pub fn encode_new_memory(
        &self,
        feats: &FrameFeatures,
        high_res_masks: &Tensor,
        object_score_logits: f32,
        is_mask_from_pts: bool,
    ) -> Result<(Tensor, MemoryEncoderOutput)> {
        let cfg = &self.cfg;
        let binarize = cfg.binarize_mask_from_pts_for_mem_enc && is_mask_from_pts;
        let mut mask_for_mem = if binarize {
            high_res_masks.gt(0.0)?.to_dtype(DType::F32)?
        } else {
            candle_nn::ops::sigmoid(high_res_masks)?
        };
        if cfg.sigmoid_scale_for_mem_enc != 1.0 {
            mask_for_mem = (mask_for_mem * cfg.sigmoid_scale_for_mem_enc)?;
        }
        if cfg.sigmoid_bias_for_mem_enc != 0.0 {
            mask_for_mem = (mask_for_mem + cfg.sigmoid_bias_for_mem_enc)?;
        }
        let out = self
            .memory_encoder
            .forward(&feats.vision_feats, &mask_for_mem, true)?;
        let mut maskmem = out.vision_features.clone();
        if let Some(e) = &self.no_obj_embed_spatial {
            if object_score_logits <= 0.0 {
                let m = e.dim(1)?;
                maskmem = maskmem.broadcast_add(&e.reshape((1, m, 1, 1))?)?;
            }
        }
        Ok((maskmem, out))
    }

    /// `track_step` (batch 1, forward in time, no mask inputs): memory conditioning, SAM heads,
    /// and (if `run_mem_encoder`) the new memory.
    #[allow(clippy::too_many_arguments)]
    pub fn track_step(
        &self,
        frame_idx: usize,
        is_init_cond_frame: bool,
        feats: &FrameFeatures,
        point_inputs: Option<&PointInputs>,
        bank: &MemoryBank,
        num_frames: Option<usize>,
        run_mem_encoder: bool,
        prev_sam_mask_logits: Option<&Tensor>,
    ) -> Result<TrackOutput> {
        let mut stage_ms = StageTimes::default();
        let (pix, memory_inputs, memory_layers) = self.prepare_memory_conditioned_features_timed(
            frame_idx,
            is_init_cond_frame,
            feats,
            bank,
            num_frames,
            &mut stage_ms,
        )?;
        let t_dec = std::time::Instant::now();
        let multimask = self.use_multimask(is_init_cond_frame, point_inputs);
        let hr = feats.high_res.as_ref().map(|(a, b)| (a, b));
        let sam =
            self.forward_sam_heads(&pix, point_inputs, prev_sam_mask_logits, hr, multimask)?;
        stage_ms.mask_decoder_ms = ms_since(t_dec);
        let t_enc = std::time::Instant::now();
        let (maskmem_features, memory_encoder) = if run_mem_encoder && self.cfg.num_maskmem > 0 {
            let (f, o) = self.encode_new_memory(
                feats,
                &sam.high_res_masks,
                sam.object_score_logits,
                point_inputs.is_some(),
            )?;
            (Some(f), Some(o))
        } else {
            (None, None)
        };
        stage_ms.memory_encoder_ms = ms_since(t_enc);
        Ok(TrackOutput {
            sam,
            pix_feat_with_mem: pix,
            memory_inputs,
            memory_layers,
            maskmem_features,
            memory_encoder,
            stage_ms,
        })
    }

    /// The bf16-rounded copy of memory features, in f32 (what the stored memory reads back as).
    pub fn stored_memory_values(features: &Tensor) -> Result<Tensor> {
        Ok(round_to_bf16(features)?)
    }
}
