//! The memory conditioning of a tracking step (`_prepare_memory_conditioned_features`): the
//! memory bank's tokens for a frame (spatial memories, position and temporal encodings, object
//! pointers) and memory attention over them.

use super::types::{ms_since, FrameFeatures, FrameMemory, MemoryBank, MemoryInputs, StageTimes};
use super::Sam2Base;
use crate::error::{Result, Sam2Error};
use crate::modeling::sam2_utils::{get_1d_sine_pe, select_closest_cond_frames};
use candle_core::{DType, Module, Tensor};

impl Sam2Base {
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
    pub(super) fn prepare_memory_conditioned_features_timed(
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
                return Err(Sam2Error::NoPrompt { frame_idx });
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
}
