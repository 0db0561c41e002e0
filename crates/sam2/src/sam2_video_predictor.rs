//! `sam2/sam2_video_predictor.py`, reshaped for streaming: one [`ObjectTracker`] per object,
//! holding only the memory the next frame can read.
//!
//! The official predictor loads the whole clip, keeps every frame's output, and re-reads the
//! memory it needs from that growing store. What a frame t actually reads is bounded:
//! the conditioning frames (prompted frames; all of them, as `max_cond_frames_in_attn = -1`),
//! the spatial memories of the last `num_maskmem - 1` frames, and the object pointers of the
//! last `max_obj_ptrs_in_encoder - 1` frames. After each frame the tracker drops everything
//! older, so its memory is flat over any clip length while every read the reference would make
//! still finds the same entry: the numbers are the official ones.
//!
//! Semantics kept from the reference, per object:
//! * [`ObjectTracker::add_points`] on a frame the object has not been tracked on is an
//!   *initial conditioning frame* (decoded from the prompt alone, no memory); on a frame it has
//!   been tracked on, it is a correction (memory plus the previous mask logits as a mask
//!   prompt) stored as conditioning when `add_all_frames_to_correct_as_cond` (or
//!   [`TrackerOptions::correction_as_cond`]) is set, else as that frame's regular memory. A
//!   later call on the same frame replaces the points and feeds the previous mask, as
//!   `add_new_points_or_box(clear_old_points=True)` does.
//! * [`ObjectTracker::track`] on a conditioning frame returns its stored output; elsewhere it
//!   runs `track_step` with the memory encoder.
//! * Prompt memories are encoded from the (hole-filled) low-res mask upsampled to the input
//!   size, with `is_mask_from_pts`, as `propagate_in_video_preflight` does.

use crate::cpu::interpolate::{interpolate, Mode};
use crate::error::{Result, Sam2Error};
use crate::modeling::sam2_base::{
    FrameFeatures, FrameMemory, MemoryBank, PointInputs, Sam2Base, TrackOutput,
};
use candle_core::{DType, Tensor};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// How a tracker keeps memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackerOptions {
    /// Non-conditioning frames kept as spatial memory (N of the paper; at most
    /// `num_maskmem - 1`, the default, = 6 for the official configs).
    pub num_recent_frames: Option<usize>,
    /// Clip length when known (the official predictor normalises object-pointer time offsets
    /// by `min(num_frames, max_obj_ptrs_in_encoder) - 1`); `None` for a stream.
    pub num_frames: Option<usize>,
    /// Store corrections as conditioning frames (`None` = the config's
    /// `add_all_frames_to_correct_as_cond`).
    pub correction_as_cond: Option<bool>,
}

/// One object's result on one frame.
#[derive(Debug, Clone)]
pub struct FrameResult {
    /// Frame index.
    pub frame_idx: usize,
    /// Low-resolution mask logits `[1, 1, S/4, S/4]` (`pred_masks`, after hole filling).
    pub pred_masks: Tensor,
    /// Object score logit (> 0: present).
    pub object_score_logits: f32,
    /// Predicted IoU of the mask.
    pub iou: f32,
    /// Object pointer `[1, C]`.
    pub obj_ptr: Tensor,
    /// Memory features as stored (bf16 values, in f32), `[1, M, h, w]`.
    pub maskmem_features: Option<Tensor>,
    /// Whether the frame is a conditioning frame of the object.
    pub is_cond: bool,
}

/// One object's streaming tracker (see the module doc).
#[derive(Debug, Clone)]
pub struct ObjectTracker {
    model: Arc<Sam2Base>,
    opts: TrackerOptions,
    bank: MemoryBank,
    points: BTreeMap<usize, PointInputs>,
    ious: BTreeMap<usize, f32>,
    tracked: BTreeSet<usize>,
    latest: Option<usize>,
}

impl ObjectTracker {
    /// A tracker with empty memory.
    pub fn new(model: Arc<Sam2Base>, opts: TrackerOptions) -> Result<Self> {
        let max = model.cfg.num_maskmem.saturating_sub(1);
        if let Some(n) = opts.num_recent_frames {
            if n > max {
                return Err(Sam2Error::Config(format!(
                    "num_recent_frames = {n}, but the model has temporal encodings for {max} (num_maskmem - 1)"
                )));
            }
        }
        Ok(ObjectTracker {
            model,
            opts,
            bank: MemoryBank::default(),
            points: BTreeMap::new(),
            ious: BTreeMap::new(),
            tracked: BTreeSet::new(),
            latest: None,
        })
    }

    /// The memory bank (for inspection).
    pub fn bank(&self) -> &MemoryBank {
        &self.bank
    }

    /// Whether the object has a conditioning frame yet.
    pub fn has_prompt(&self) -> bool {
        !self.bank.cond.is_empty()
    }

    fn correction_as_cond(&self) -> bool {
        self.opts
            .correction_as_cond
            .unwrap_or(self.model.cfg.add_all_frames_to_correct_as_cond)
    }

    fn check_not_past(&self, frame_idx: usize) -> Result<()> {
        if let Some(l) = self.latest {
            if frame_idx < l {
                return Err(Sam2Error::FrameBehind {
                    frame_idx,
                    latest: l,
                });
            }
        }
        Ok(())
    }

    fn stored(&self, t: usize) -> Option<(&FrameMemory, bool)> {
        if let Some(m) = self.bank.cond_get(t) {
            return Some((m, true));
        }
        self.bank.non_cond.get(&t).map(|m| (m, false))
    }

    fn result(&self, t: usize) -> Result<FrameResult> {
        let (m, is_cond) = self
            .stored(t)
            .ok_or_else(|| Sam2Error::Input(format!("no output stored for frame {t}")))?;
        let pred_masks = m
            .pred_masks
            .clone()
            .ok_or_else(|| Sam2Error::Input(format!("frame {t}: its mask was already dropped")))?;
        Ok(FrameResult {
            frame_idx: t,
            pred_masks,
            object_score_logits: m.object_score_logits,
            iou: self.ious.get(&t).copied().unwrap_or(0.0),
            obj_ptr: m.obj_ptr.clone(),
            maskmem_features: match &m.maskmem_features {
                Some(f) => Some(f.to_dtype(DType::F32)?),
                None => None,
            },
            is_cond,
        })
    }

    /// `add_new_points_or_box(frame_idx, points, labels, clear_old_points=True)` for this
    /// object, with the frame's features. Returns the frame's new output.
    pub fn add_points(
        &mut self,
        frame_idx: usize,
        feats: &FrameFeatures,
        points: PointInputs,
    ) -> Result<FrameResult> {
        self.check_not_past(frame_idx)?;
        if points.coords.len() != points.labels.len() || points.coords.is_empty() {
            return Err(Sam2Error::Input(format!(
                "frame {frame_idx}: {} points with {} labels (need the same non-zero number)",
                points.coords.len(),
                points.labels.len()
            )));
        }
        if let Some(l) = points.labels.iter().find(|l| !(0..=3).contains(*l)) {
            return Err(Sam2Error::Input(format!(
                "frame {frame_idx}: point label {l} (1 positive, 0 negative, 2/3 box corners)"
            )));
        }
        let model = self.model.clone();
        let is_init_cond_frame = !self.tracked.contains(&frame_idx);
        let is_cond = is_init_cond_frame || self.correction_as_cond();
        // The previous mask on this frame goes in as a mask prompt (clamped as the reference
        // does, against rare numerical issues).
        let prev = match self.stored(frame_idx) {
            Some((m, _)) => match &m.pred_masks {
                Some(p) => Some(p.clamp(-32f32, 32f32)?),
                None => None,
            },
            None => None,
        };
        if self.bank.cond.is_empty() && !is_init_cond_frame {
            return Err(Sam2Error::NoPrompt { frame_idx });
        }
        let out = model.track_step(
            frame_idx,
            is_init_cond_frame,
            feats,
            Some(&points),
            &self.bank,
            self.opts.num_frames,
            false,
            prev.as_ref(),
        )?;
        let pred_masks = self.fill_holes(&out.sam.low_res_masks)?;
        // Memory of an interacted frame: from the (filled) low-res mask upsampled to the input
        // size, as propagate_in_video_preflight encodes it.
        let s = model.cfg.image_size;
        let hr = interpolate(&pred_masks, (s, s), Mode::Bilinear)?;
        let (maskmem, _) =
            model.encode_new_memory(feats, &hr, out.sam.object_score_logits, true)?;
        let mem = FrameMemory {
            maskmem_features: Some(maskmem.to_dtype(DType::BF16)?),
            obj_ptr: out.sam.obj_ptr.clone(),
            pred_masks: Some(pred_masks),
            object_score_logits: out.sam.object_score_logits,
        };
        if is_cond {
            self.bank.non_cond.remove(&frame_idx);
            self.bank.cond_insert(frame_idx, mem);
        } else {
            self.bank.non_cond.insert(frame_idx, mem);
        }
        self.ious.insert(frame_idx, out.sam.iou);
        self.points.insert(frame_idx, points);
        self.result(frame_idx)
    }

    /// Segments frame `frame_idx` (the per-object body of `propagate_in_video`).
    pub fn track(&mut self, frame_idx: usize, feats: &FrameFeatures) -> Result<FrameResult> {
        self.track_detailed(frame_idx, feats).map(|(r, _)| r)
    }

    /// As [`ObjectTracker::track`], also returning the step's intermediates when it ran.
    pub fn track_detailed(
        &mut self,
        frame_idx: usize,
        feats: &FrameFeatures,
    ) -> Result<(FrameResult, Option<TrackOutput>)> {
        self.check_not_past(frame_idx)?;
        if self.bank.cond.is_empty() {
            return Err(Sam2Error::NoPrompt { frame_idx });
        }
        let detail = if self.bank.cond_get(frame_idx).is_some() {
            None
        } else {
            let out = self.model.track_step(
                frame_idx,
                false,
                feats,
                None,
                &self.bank,
                self.opts.num_frames,
                true,
                None,
            )?;
            let mut mem = out.to_memory()?;
            let filled = self.fill_holes(&out.sam.low_res_masks)?;
            mem.pred_masks = Some(filled);
            self.bank.non_cond.insert(frame_idx, mem);
            self.ious.insert(frame_idx, out.sam.iou);
            Some(out)
        };
        self.tracked.insert(frame_idx);
        self.latest = Some(frame_idx);
        let r = self.result(frame_idx)?;
        self.prune(frame_idx);
        Ok((r, detail))
    }

    // Drops what no later frame reads (see the module doc).
    fn prune(&mut self, t: usize) {
        let cfg = &self.model.cfg;
        let next = t as i64 + 1;
        let stride = cfg.memory_temporal_stride_for_eval as i64;
        let nm = cfg.num_maskmem;
        let n_keep = self.opts.num_recent_frames.unwrap_or(nm.saturating_sub(1));
        // Frames whose spatial memory frame t+1 reads (t_rel = 1..n_keep).
        let mut keep_mem = BTreeSet::new();
        for t_rel in 1..=n_keep as i64 {
            let prev = if t_rel == 1 {
                next - 1
            } else {
                (next - 2).div_euclid(stride) * stride - (t_rel - 2) * stride
            };
            keep_mem.insert(prev);
        }
        let ptr_from = next - (cfg.max_obj_ptrs_in_encoder as i64 - 1).max(0);
        let oldest_mem = keep_mem.iter().next().copied().unwrap_or(next);
        self.bank
            .non_cond
            .retain(|&f, _| (f as i64) >= ptr_from.min(oldest_mem));
        for (&f, m) in self.bank.non_cond.iter_mut() {
            if !keep_mem.contains(&(f as i64)) {
                m.maskmem_features = None;
            }
            if f < t {
                m.pred_masks = None;
            }
        }
        for (f, m) in self.bank.cond.iter_mut() {
            if *f < t {
                m.pred_masks = None;
            }
        }
        let keep_from = t.saturating_sub(1);
        self.tracked.retain(|&f| f >= keep_from);
        self.points.retain(|&f, _| f >= t);
        self.ious
            .retain(|&f, _| f >= t || self.bank.cond.iter().any(|(c, _)| *c == f));
    }

    /// `fill_holes_in_mask_scores`: background components (logits <= 0, 8-connected) of at
    /// most `fill_hole_area` pixels become 0.1 (foreground).
    fn fill_holes(&self, mask: &Tensor) -> Result<Tensor> {
        let max_area = self.model.cfg.fill_hole_area;
        if max_area == 0 {
            return Ok(mask.clone());
        }
        let (b, c, h, w) = mask.dims4()?;
        let mut v = mask.flatten_all()?.to_vec1::<f32>()?;
        for plane in v.chunks_mut(h * w) {
            fill_small_background_components(plane, h, w, max_area);
        }
        Ok(Tensor::from_vec(v, (b, c, h, w), mask.device())?)
    }

    /// Bytes of tensor data this tracker holds (memory flatness checks).
    pub fn memory_bytes(&self) -> usize {
        let t = |x: &Tensor| x.elem_count() * x.dtype().size_in_bytes();
        let m = |f: &FrameMemory| {
            f.maskmem_features.as_ref().map_or(0, t)
                + t(&f.obj_ptr)
                + f.pred_masks.as_ref().map_or(0, t)
        };
        self.bank.cond.iter().map(|(_, f)| m(f)).sum::<usize>()
            + self.bank.non_cond.values().map(m).sum::<usize>()
    }
}

/// Sets background (<= 0) 8-connected components of at most `max_area` pixels to 0.1.
pub(crate) fn fill_small_background_components(
    plane: &mut [f32],
    h: usize,
    w: usize,
    max_area: usize,
) {
    let mut label = vec![u32::MAX; h * w];
    let mut stack = Vec::new();
    let mut comp = Vec::new();
    for start in 0..h * w {
        if plane[start] > 0.0 || label[start] != u32::MAX {
            continue;
        }
        comp.clear();
        stack.push(start);
        label[start] = start as u32;
        while let Some(p) = stack.pop() {
            comp.push(p);
            let (y, x) = ((p / w) as i64, (p % w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (ny, nx) = (y + dy, x + dx);
                    if ny < 0 || nx < 0 || ny >= h as i64 || nx >= w as i64 {
                        continue;
                    }
                    let q = ny as usize * w + nx as usize;
                    if plane[q] <= 0.0 && label[q] == u32::MAX {
                        label[q] = start as u32;
                        stack.push(q);
                    }
                }
            }
        }
        if comp.len() <= max_area {
            for &p in &comp {
                plane[p] = 0.1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_holes_are_filled_large_background_is_kept() {
        // 6x6 foreground with a 1-pixel hole and a 2-pixel diagonal hole; outer border background.
        let (h, w) = (8, 8);
        let mut p = vec![-1.0f32; h * w];
        for y in 1..7 {
            for x in 1..7 {
                p[y * w + x] = 1.0;
            }
        }
        p[2 * w + 2] = -5.0;
        p[4 * w + 4] = -5.0;
        p[5 * w + 5] = -5.0; // 8-connected to (4, 4)
        let mut q = p.clone();
        fill_small_background_components(&mut q, h, w, 1);
        assert_eq!(q[2 * w + 2], 0.1);
        assert_eq!(q[4 * w + 4], -5.0, "2-pixel component is above max_area 1");
        assert_eq!(q[0], -1.0);
        let mut q = p;
        fill_small_background_components(&mut q, h, w, 2);
        assert_eq!((q[4 * w + 4], q[5 * w + 5]), (0.1, 0.1));
        assert_eq!(q[0], -1.0, "the 28-pixel border stays background");
    }
}
