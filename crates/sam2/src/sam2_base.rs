//! `sam2/modeling/sam2_base.py`: the SAM2 model and one tracking step: image features, memory
//! conditioning (`_prepare_memory_conditioned_features`), the SAM heads
//! (`_forward_sam_heads`), object pointers, and memory encoding (`_encode_new_memory`).
//!
//! The batch is always one object (the official predictor runs each object alone too); the
//! per-object memory lives in a [`MemoryBank`], which the caller owns.

use crate::config::Sam2Config;
use crate::image_encoder::ImageEncoder;
use crate::interpolate::{interpolate, Mode};
use crate::mask_decoder::{DecoderOut, MaskDecoder};
use crate::memory_attention::MemoryAttention;
use crate::memory_encoder::{MemoryEncoder, MemoryEncoderOutput};
use crate::prompt_encoder::PromptEncoder;
use crate::sam2_utils::{
    argmax_first, get_1d_sine_pe, round_to_bf16, scalar, select_closest_cond_frames, Activation,
    Linear, Mlp,
};
use crate::{Result, Sam2Error};
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};
use std::collections::BTreeMap;

/// Placeholder score for a missing object (`NO_OBJ_SCORE`).
pub const NO_OBJ_SCORE: f32 = -1024.0;

/// The image features of one frame, computed once and shared by every object.
#[derive(Debug, Clone)]
pub struct FrameFeatures {
    /// Lowest-resolution kept level (`vision_features`), `[1, C, h, w]`.
    pub vision_feats: Tensor,
    /// Its sine position encoding, `[1, C, h, w]`.
    pub vision_pos: Tensor,
    /// The decoder's high-resolution features after `conv_s0` / `conv_s1`
    /// (`[1, C/8, 4h, 4w]`, `[1, C/4, 2h, 2w]`).
    pub high_res: Option<(Tensor, Tensor)>,
}

/// Point prompts of one frame, in model input pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct PointInputs {
    /// `(x, y)` per point.
    pub coords: Vec<[f32; 2]>,
    /// 1 positive, 0 negative, 2/3 box corners.
    pub labels: Vec<i32>,
}

/// What `_forward_sam_heads` returns (batch 1).
#[derive(Debug, Clone)]
pub struct SamOutputs {
    /// Candidate mask logits after the no-object substitution, `[1, m, 4h, 4w]`.
    pub low_res_multimasks: Tensor,
    /// Their IoU predictions, `[1, m]`.
    pub ious: Tensor,
    /// The selected mask logits, `[1, 1, 4h, 4w]`.
    pub low_res_masks: Tensor,
    /// The selected mask upsampled to the input size, `[1, 1, S, S]`.
    pub high_res_masks: Tensor,
    /// Object pointer, `[1, C]`.
    pub obj_ptr: Tensor,
    /// Object score logit.
    pub object_score_logits: f32,
    /// Predicted IoU of the selected mask.
    pub iou: f32,
    /// The decoder call (for parity checks).
    pub decoder: DecoderOut,
}

/// What one frame leaves in an object's memory.
#[derive(Debug, Clone)]
pub struct FrameMemory {
    /// Memory features `[1, M, h, w]`, stored in bfloat16 as the official predictor stores
    /// them (`None` once the frame is too old to be a spatial memory).
    pub maskmem_features: Option<Tensor>,
    /// Object pointer `[1, C]`.
    pub obj_ptr: Tensor,
    /// Low-resolution mask logits `[1, 1, 4h, 4w]` (`None` once no longer needed).
    pub pred_masks: Option<Tensor>,
    /// Object score logit.
    pub object_score_logits: f32,
}

/// One object's memory: `output_dict` of the reference (conditioning frames in insertion
/// order, non-conditioning frames by index).
#[derive(Debug, Clone, Default)]
pub struct MemoryBank {
    /// `cond_frame_outputs`.
    pub cond: Vec<(usize, FrameMemory)>,
    /// `non_cond_frame_outputs`.
    pub non_cond: BTreeMap<usize, FrameMemory>,
}

impl MemoryBank {
    /// A conditioning frame's memory.
    pub fn cond_get(&self, t: usize) -> Option<&FrameMemory> {
        self.cond.iter().find(|(f, _)| *f == t).map(|(_, m)| m)
    }

    /// Inserts or replaces a conditioning frame (keeps its first insertion position, as a
    /// Python dict does).
    pub fn cond_insert(&mut self, t: usize, m: FrameMemory) {
        match self.cond.iter_mut().find(|(f, _)| *f == t) {
            Some(slot) => slot.1 = m,
            None => self.cond.push((t, m)),
        }
    }
}

/// Inputs of memory attention for one frame (for parity checks).
#[derive(Debug, Clone)]
pub struct MemoryInputs {
    /// `[1, N_mem, M]`.
    pub memory: Tensor,
    /// `[1, N_mem, M]`.
    pub memory_pos: Tensor,
    /// Pointer tokens at the end of `memory`.
    pub num_obj_ptr_tokens: usize,
}

/// Wall time of each stage of one tracking step, ms (`gallop bench sam2` reports them).
///
/// On the CPU candle runs every op before returning, so these are the stages' own times; on a
/// GPU, work queued by one stage may finish in the next.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Assembling the memory bank's tokens (`gather_memory`: spatial memories back to f32,
    /// position encodings, object pointers and their temporal encoding).
    pub memory_bank_ms: f64,
    /// Memory attention over the bank.
    pub memory_attention_ms: f64,
    /// Prompt encoder, mask decoder, mask upsampling and the object pointer.
    pub mask_decoder_ms: f64,
    /// Memory encoder (the new frame's memory features).
    pub memory_encoder_ms: f64,
}

impl StageTimes {
    /// Sum of the stages, ms.
    pub fn total_ms(&self) -> f64 {
        self.memory_bank_ms
            + self.memory_attention_ms
            + self.mask_decoder_ms
            + self.memory_encoder_ms
    }
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// What one tracking step produces.
#[derive(Debug, Clone)]
pub struct TrackOutput {
    /// The SAM head outputs.
    pub sam: SamOutputs,
    /// Memory-conditioned features given to the decoder, `[1, C, h, w]`.
    pub pix_feat_with_mem: Tensor,
    /// Memory-attention inputs (tracked frames only).
    pub memory_inputs: Option<MemoryInputs>,
    /// Memory-attention per-layer outputs (tracked frames only).
    pub memory_layers: Vec<Tensor>,
    /// The new memory features in f32 (before bf16 rounding), when the memory encoder ran.
    pub maskmem_features: Option<Tensor>,
    /// The memory encoder's intermediates, when it ran.
    pub memory_encoder: Option<MemoryEncoderOutput>,
    /// Time spent in each stage.
    pub stage_ms: StageTimes,
}

impl TrackOutput {
    /// The compact memory entry the predictor stores (features rounded to bfloat16).
    pub fn to_memory(&self) -> Result<FrameMemory> {
        Ok(FrameMemory {
            maskmem_features: match &self.maskmem_features {
                Some(f) => Some(f.to_dtype(DType::BF16)?),
                None => None,
            },
            obj_ptr: self.sam.obj_ptr.clone(),
            pred_masks: Some(self.sam.low_res_masks.clone()),
            object_score_logits: self.sam.object_score_logits,
        })
    }
}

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

    /// Opens a checkpoint, checks every key and shape, and builds the model on `dev`.
    pub fn from_checkpoint(
        cfg: &Sam2Config,
        ck: &crate::load::Checkpoint,
        dev: &Device,
    ) -> Result<Self> {
        cfg.validate()?;
        ck.check(cfg)?;
        Self::build(cfg, ck.var_builder(dev)).map_err(|e| Sam2Error::Checkpoint {
            path: ck.path().display().to_string(),
            message: e.to_string(),
        })
    }

    fn build(cfg: &Sam2Config, vb: VarBuilder) -> candle_core::Result<Self> {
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
        use crate::image_encoder::compose_lateral;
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
                high_res: Some((
                    crate::sam2_utils::conv2d(c0, &trunk[0])?,
                    crate::sam2_utils::conv2d(c1, &trunk[1])?,
                )),
            });
        }
        let out = self.image_encoder.forward(&img)?;
        let n = out.backbone_fpn.len();
        let high_res = match &self.sam_mask_decoder.conv_s {
            Some((c0, c1)) if self.cfg.use_high_res_features_in_sam => Some((
                crate::sam2_utils::conv2d(c0, &out.backbone_fpn[n - 3])?,
                crate::sam2_utils::conv2d(c1, &out.backbone_fpn[n - 2])?,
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

    /// Assembles the memory bank's tokens for frame `frame_idx` (the `not is_init_cond_frame`
    /// branch of `_prepare_memory_conditioned_features`). `num_frames = None` is a stream of
    /// unknown length. Returns `None` when there is nothing to attend to.
    pub fn gather_memory(
        &self,
        frame_idx: usize,
        bank: &MemoryBank,
        num_frames: Option<usize>,
    ) -> Result<Option<MemoryInputs>> {
        let cfg = &self.cfg;
        let c = cfg.hidden_dim();
        let m = cfg.mem_dim();
        let dev = self.device();
        let cond_frames: Vec<usize> = bank.cond.iter().map(|(t, _)| *t).collect();
        let (selected, unselected) =
            select_closest_cond_frames(frame_idx, &cond_frames, cfg.max_cond_frames_in_attn);
        let get_cond = |t: usize| bank.cond_get(t);
        let mut t_pos_and_prevs: Vec<(usize, &FrameMemory)> = Vec::new();
        for &t in &selected {
            if let Some(mem) = get_cond(t) {
                t_pos_and_prevs.push((0, mem));
            }
        }
        let stride = cfg.memory_temporal_stride_for_eval as i64;
        let fi = frame_idx as i64;
        let nm = cfg.num_maskmem;
        for t_pos in 1..nm {
            let t_rel = (nm - t_pos) as i64;
            let prev = if t_rel == 1 {
                fi - t_rel
            } else {
                (fi - 2).div_euclid(stride) * stride - (t_rel - 2) * stride
            };
            if prev < 0 {
                continue;
            }
            let prev = prev as usize;
            let out = bank
                .non_cond
                .get(&prev)
                .or_else(|| unselected.contains(&prev).then(|| get_cond(prev)).flatten());
            if let Some(o) = out {
                t_pos_and_prevs.push((t_pos, o));
            }
        }
        let mut mem_parts = Vec::new();
        let mut pos_parts = Vec::new();
        for (t_pos, prev) in &t_pos_and_prevs {
            let Some(feats) = &prev.maskmem_features else {
                continue; // pruned (cannot happen for frames inside the window)
            };
            let f = feats
                .to_dtype(DType::F32)?
                .flatten_from(2)?
                .transpose(1, 2)?;
            mem_parts.push(f);
            let tpos = self
                .maskmem_tpos_enc
                .get(nm - t_pos - 1)?
                .reshape((1, 1, m))?;
            pos_parts.push(self.maskmem_pos_flat.broadcast_add(&tpos)?);
        }
        let mut num_obj_ptr_tokens = 0;
        if cfg.use_obj_ptrs_in_encoder {
            let max_obj_ptrs = num_frames.map_or(cfg.max_obj_ptrs_in_encoder, |n| {
                n.min(cfg.max_obj_ptrs_in_encoder)
            });
            let mut pos_and_ptrs: Vec<(i64, &Tensor)> = Vec::new();
            for &t in &selected {
                if cfg.only_obj_ptrs_in_the_past_for_eval && t > frame_idx {
                    continue;
                }
                if let Some(o) = get_cond(t) {
                    let d = fi - t as i64;
                    let p = if cfg.use_signed_tpos_enc_to_obj_ptrs {
                        d
                    } else {
                        d.abs()
                    };
                    pos_and_ptrs.push((p, &o.obj_ptr));
                }
            }
            for t_diff in 1..max_obj_ptrs {
                let t = fi - t_diff as i64;
                if t < 0 || num_frames.is_some_and(|n| t >= n as i64) {
                    break;
                }
                let t = t as usize;
                let out = bank
                    .non_cond
                    .get(&t)
                    .or_else(|| unselected.contains(&t).then(|| get_cond(t)).flatten());
                if let Some(o) = out {
                    pos_and_ptrs.push((t_diff as i64, &o.obj_ptr));
                }
            }
            if !pos_and_ptrs.is_empty() {
                let ptrs: Vec<Tensor> = pos_and_ptrs.iter().map(|(_, p)| (*p).clone()).collect();
                let obj_ptrs = Tensor::cat(&ptrs, 0)?; // [n, C]
                let n = obj_ptrs.dim(0)?;
                let obj_pos = if cfg.add_tpos_enc_to_obj_ptrs {
                    let t_diff_max = (max_obj_ptrs as i64 - 1) as f32;
                    let tpos_dim = if cfg.proj_tpos_enc_in_obj_ptrs { c } else { m };
                    let rel: Vec<f32> = pos_and_ptrs
                        .iter()
                        .map(|(p, _)| *p as f32 / t_diff_max)
                        .collect();
                    let pe = Tensor::from_vec(
                        get_1d_sine_pe(&rel, tpos_dim, 10000.0),
                        (n, tpos_dim),
                        dev,
                    )?;
                    match &self.obj_ptr_tpos_proj {
                        Some(l) => l.forward(&pe)?,
                        None => pe,
                    }
                } else {
                    Tensor::zeros((n, m), DType::F32, dev)?
                };
                let (tokens, pos) = if m < c {
                    let k = c / m;
                    let toks = obj_ptrs.reshape((n * k, m))?;
                    let pos = obj_pos
                        .unsqueeze(1)?
                        .broadcast_as((n, k, m))?
                        .contiguous()?
                        .reshape((n * k, m))?;
                    (toks, pos)
                } else {
                    (obj_ptrs, obj_pos)
                };
                num_obj_ptr_tokens = tokens.dim(0)?;
                mem_parts.push(tokens.unsqueeze(0)?);
                pos_parts.push(pos.unsqueeze(0)?);
            }
        }
        if mem_parts.is_empty() {
            return Ok(None);
        }
        Ok(Some(MemoryInputs {
            memory: Tensor::cat(&mem_parts, 1)?,
            memory_pos: Tensor::cat(&pos_parts, 1)?,
            num_obj_ptr_tokens,
        }))
    }

    /// `_prepare_memory_conditioned_features` (batch 1): returns the conditioned features
    /// `[1, C, h, w]`, the memory inputs and per-layer outputs (tracked frames).
    pub fn prepare_memory_conditioned_features(
        &self,
        frame_idx: usize,
        is_init_cond_frame: bool,
        feats: &FrameFeatures,
        bank: &MemoryBank,
        num_frames: Option<usize>,
    ) -> Result<(Tensor, Option<MemoryInputs>, Vec<Tensor>)> {
        let mut times = StageTimes::default();
        self.prepare_memory_conditioned_features_timed(
            frame_idx,
            is_init_cond_frame,
            feats,
            bank,
            num_frames,
            &mut times,
        )
    }

    // As above, recording the bank assembly and attention times in `times`.
    fn prepare_memory_conditioned_features_timed(
        &self,
        frame_idx: usize,
        is_init_cond_frame: bool,
        feats: &FrameFeatures,
        bank: &MemoryBank,
        num_frames: Option<usize>,
        times: &mut StageTimes,
    ) -> Result<(Tensor, Option<MemoryInputs>, Vec<Tensor>)> {
        let t_bank = std::time::Instant::now();
        let cfg = &self.cfg;
        let x = &feats.vision_feats;
        let (b, c, h, w) = x.dims4()?;
        if cfg.num_maskmem == 0 {
            return Ok((x.clone(), None, Vec::new()));
        }
        let inputs = if !is_init_cond_frame {
            if bank.cond.is_empty() {
                return Err(Sam2Error::Input(format!(
                    "frame {frame_idx}: tracking needs at least one conditioning frame (a prompt)"
                )));
            }
            self.gather_memory(frame_idx, bank, num_frames)?
        } else {
            None
        };
        let inputs = match inputs {
            Some(i) => i,
            None => {
                if is_init_cond_frame && cfg.directly_add_no_mem_embed {
                    let f = x.broadcast_add(&self.no_mem_embed.reshape((1, c, 1, 1))?)?;
                    return Ok((f, None, Vec::new()));
                }
                let m = cfg.mem_dim();
                if self.no_mem_embed.dim(2)? != m {
                    return Err(Sam2Error::Config(format!(
                        "no_mem_embed ({} channels) used as memory of {m} channels",
                        self.no_mem_embed.dim(2)?
                    )));
                }
                MemoryInputs {
                    memory: self.no_mem_embed.clone(),
                    memory_pos: self.no_mem_pos_enc.clone(),
                    num_obj_ptr_tokens: 0,
                }
            }
        };
        times.memory_bank_ms += ms_since(t_bank);
        let t_attn = std::time::Instant::now();
        let curr = x.flatten_from(2)?.transpose(1, 2)?.contiguous()?;
        let curr_pos = feats
            .vision_pos
            .flatten_from(2)?
            .transpose(1, 2)?
            .contiguous()?;
        let (out, layers) = self.memory_attention.forward(
            &curr,
            &inputs.memory,
            &curr_pos,
            &inputs.memory_pos,
            inputs.num_obj_ptr_tokens,
        )?;
        let pix = out.transpose(1, 2)?.reshape((b, c, h, w))?;
        times.memory_attention_ms += ms_since(t_attn);
        Ok((pix, Some(inputs), layers))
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
