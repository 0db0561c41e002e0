//! What a tracking step reads and produces: the frame's image features, point prompts, the SAM
//! heads' outputs, one object's memory bank, and the step's outputs and stage times.

use crate::error::Result;
use crate::modeling::memory_encoder::MemoryEncoderOutput;
use crate::modeling::sam::mask_decoder::DecoderOut;
use candle_core::{DType, Tensor};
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

pub(super) fn ms_since(t: std::time::Instant) -> f64 {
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
