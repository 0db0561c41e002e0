//! The measurements behind `gallop bench sam2`: per-frame time of the streaming predictor
//! (image encoder + one tracked object, as the official `propagate_in_video` does per frame)
//! with random weights, and memory over a long clip.
//!
//! Weights are random (deterministic for a seed): the official checkpoints cannot be
//! downloaded here, and timing does not depend on the values. Frames are a deterministic
//! synthetic pattern (a bright sagging line on a gradient sky), normalised as the predictor
//! normalises RGB.

use crate::config::Sam2Config;
use crate::error::Result;
use crate::load::random_var_builder;
use crate::modeling::sam2_base::{PointInputs, Sam2Base, StageTimes};
use crate::predict::PromptEntry;
use crate::sam2_video_predictor::{ObjectTracker, TrackerOptions};
use candle_core::{Device, Tensor};
use std::sync::Arc;
use std::time::Instant;

/// Sets the thread count of candle's CPU kernels (and rayon's pool) for this process. Call it
/// before any tensor work; candle reads `RAYON_NUM_THREADS` like rayon does.
pub fn set_threads(n: usize) {
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    // A global pool can be built once; a second call (or rayon already running) keeps the
    // first, which the env var above matches when it came first.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global();
}

/// Resident and peak resident memory of this process in MiB (`/proc/self/status`; `None`
/// where there is no procfs).
pub fn rss_mib() -> Option<(f64, f64)> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| -> Option<f64> {
        let line = s.lines().find(|l| l.starts_with(name))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

/// CPU time (user + system, all threads) this process has used, in ms (`/proc/self/stat`, 10 ms
/// ticks; `None` without procfs). Less sensitive than wall time to other load on the machine.
pub fn cpu_time_ms() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = s.get(s.rfind(')')? + 2..)?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks * 10.0)
}

/// A model with the given config and random weights.
pub fn random_model(cfg: &Sam2Config, seed: u64, dev: &Device) -> Result<Arc<Sam2Base>> {
    Ok(Arc::new(Sam2Base::new(cfg, random_var_builder(seed, dev))?))
}

/// Synthetic normalised frame `t` (`[1, 3, S, S]`): a gradient sky with a bright line that
/// sways with `t`.
pub fn synthetic_frame(t: usize, s: usize, dev: &Device) -> Result<Tensor> {
    let mean = [0.485f32, 0.456, 0.406];
    let std = [0.229f32, 0.224, 0.225];
    let n = s * s;
    let mut data = vec![0f32; 3 * n];
    let sway = 0.05 * (t as f32 * 0.3).sin();
    for y in 0..s {
        for x in 0..s {
            let u = x as f32 / s as f32;
            let v = y as f32 / s as f32;
            let line_v = 0.4 + sway + 0.15 * (4.0 * (u - 0.5) * (u - 0.5));
            let d = ((v - line_v) * s as f32).abs();
            let line = (-d * d / 8.0).exp();
            let sky = 0.5 + 0.3 * v;
            for c in 0..3 {
                let rgb = (sky * (1.0 - line) + 0.95 * line).clamp(0.0, 1.0);
                data[c * n + y * s + x] = (rgb - mean[c]) / std[c];
            }
        }
    }
    Ok(Tensor::from_vec(data, (1, 3, s, s), dev)?)
}

/// Per-frame timings of one run.
#[derive(Debug, Clone)]
pub struct Timing {
    /// Input size.
    pub image_size: usize,
    /// Timed frames (after warm-up).
    pub frames: usize,
    /// Whole-frame times (image encoder + tracking step), ms.
    pub per_frame_ms: Vec<f64>,
    /// Image-encoder part, ms.
    pub encoder_ms: Vec<f64>,
    /// Process CPU time per frame (all threads), ms.
    pub cpu_ms: Vec<f64>,
    /// Per frame, the tracking step's stages summed over the objects.
    pub stages: Vec<StageTimes>,
    /// Per frame, tracking time outside those stages (hole filling, storing the memory in
    /// bfloat16, pruning the bank), ms.
    pub tracker_other_ms: Vec<f64>,
    /// Peak resident memory at the end, MiB.
    pub peak_rss_mib: Option<f64>,
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    if s.is_empty() {
        return f64::NAN;
    }
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        0.5 * (s[m - 1] + s[m])
    }
}

impl Timing {
    /// Median whole-frame time, ms.
    pub fn median_ms(&self) -> f64 {
        median(&self.per_frame_ms)
    }
    /// Mean whole-frame time, ms.
    pub fn mean_ms(&self) -> f64 {
        self.per_frame_ms.iter().sum::<f64>() / self.per_frame_ms.len().max(1) as f64
    }
    /// Median image-encoder time, ms.
    pub fn median_encoder_ms(&self) -> f64 {
        median(&self.encoder_ms)
    }
    /// Median CPU time per frame, ms (NaN without procfs).
    pub fn median_cpu_ms(&self) -> f64 {
        median(&self.cpu_ms)
    }
    /// Per-stage medians over the timed frames, ms: (stage name, values per frame).
    pub fn stage_breakdown(&self) -> Vec<(&'static str, Vec<f64>)> {
        let col = |f: fn(&StageTimes) -> f64| self.stages.iter().map(f).collect::<Vec<_>>();
        vec![
            ("image encoder", self.encoder_ms.clone()),
            ("memory bank", col(|s| s.memory_bank_ms)),
            ("memory attention", col(|s| s.memory_attention_ms)),
            ("mask decoder", col(|s| s.mask_decoder_ms)),
            ("memory encoder", col(|s| s.memory_encoder_ms)),
            ("tracker other", self.tracker_other_ms.clone()),
        ]
    }
}

/// Median of a list (NaN when empty).
pub fn median_of(v: &[f64]) -> f64 {
    median(v)
}

/// Synthetic clip: `frames` normalised frames `[T, 3, S, S]` and one positive click on
/// frame 0.
pub fn synthetic_clip(frames: usize, s: usize, dev: &Device) -> Result<(Tensor, Vec<PromptEntry>)> {
    let imgs = (0..frames)
        .map(|t| synthetic_frame(t, s, dev))
        .collect::<Result<Vec<_>>>()?;
    let p = s as f32 * 0.5;
    let prompts = vec![PromptEntry {
        frame: 0,
        obj: 1,
        points: vec![[p, p * 0.8]],
        labels: vec![1],
    }];
    Ok((Tensor::cat(&imgs, 0)?, prompts))
}

/// Times the predictor as `propagate_in_video` runs: every prompt added first (not timed),
/// then each frame from the first prompted one; a frame's time is its image encoding plus the
/// tracking step of every object. Frames that are conditioning frames of every object only
/// return stored outputs and are not timed; the first `warmup` timed frames are dropped.
pub fn time_clip(
    model: &Arc<Sam2Base>,
    frames: &Tensor,
    prompts: &[PromptEntry],
    warmup: usize,
) -> Result<Timing> {
    let t_len = frames.dim(0)?;
    let mut ids: Vec<i64> = Vec::new();
    for p in prompts {
        if !ids.contains(&p.obj) {
            ids.push(p.obj);
        }
    }
    let opts = TrackerOptions {
        num_frames: Some(t_len),
        ..TrackerOptions::default()
    };
    let mut trackers = ids
        .iter()
        .map(|_| ObjectTracker::new(model.clone(), opts.clone()))
        .collect::<Result<Vec<_>>>()?;
    let mut cond: Vec<Vec<usize>> = vec![Vec::new(); ids.len()];
    for p in prompts {
        let k = ids.iter().position(|&i| i == p.obj).expect("collected");
        let feats = model.forward_image(&frames.get(p.frame)?.unsqueeze(0)?)?;
        trackers[k].add_points(
            p.frame,
            &feats,
            PointInputs {
                coords: p.points.clone(),
                labels: p.labels.clone(),
            },
        )?;
        cond[k].push(p.frame);
    }
    let start = prompts.iter().map(|p| p.frame).min().unwrap_or(0);
    let mut per_frame_ms = Vec::new();
    let mut encoder_ms = Vec::new();
    let mut cpu_ms = Vec::new();
    let mut stages = Vec::new();
    let mut tracker_other_ms = Vec::new();
    let mut timed = 0;
    for t in start..t_len {
        let all_cond = cond.iter().all(|c| c.contains(&t));
        let c0 = cpu_time_ms();
        let t0 = Instant::now();
        let feats = model.forward_image(&frames.get(t)?.unsqueeze(0)?)?;
        let t1 = Instant::now();
        let mut st = StageTimes::default();
        for tr in trackers.iter_mut() {
            let (r, detail) = tr.track_detailed(t, &feats)?;
            // Read a value back: candle is eager on the CPU, and this syncs a GPU.
            let _ = r.pred_masks.sum_all()?.to_scalar::<f32>()?;
            if let Some(d) = detail {
                st.memory_bank_ms += d.stage_ms.memory_bank_ms;
                st.memory_attention_ms += d.stage_ms.memory_attention_ms;
                st.mask_decoder_ms += d.stage_ms.mask_decoder_ms;
                st.memory_encoder_ms += d.stage_ms.memory_encoder_ms;
            }
        }
        let t2 = Instant::now();
        let c2 = cpu_time_ms();
        if all_cond {
            continue;
        }
        timed += 1;
        if timed > warmup {
            per_frame_ms.push((t2 - t0).as_secs_f64() * 1e3);
            encoder_ms.push((t1 - t0).as_secs_f64() * 1e3);
            tracker_other_ms.push(((t2 - t1).as_secs_f64() * 1e3 - st.total_ms()).max(0.0));
            stages.push(st);
            if let (Some(a), Some(b)) = (c0, c2) {
                cpu_ms.push(b - a);
            }
        }
    }
    Ok(Timing {
        image_size: model.cfg.image_size,
        frames: per_frame_ms.len(),
        per_frame_ms,
        encoder_ms,
        cpu_ms,
        stages,
        tracker_other_ms,
        peak_rss_mib: rss_mib().map(|(_, p)| p),
    })
}

/// One sample of the memory-flatness run.
#[derive(Debug, Clone)]
pub struct MemorySample {
    /// Frame index.
    pub frame: usize,
    /// Bytes of tensors the tracker holds.
    pub tracker_bytes: usize,
    /// Process resident memory, MiB.
    pub rss_mib: Option<f64>,
}

/// Tracks `frames` frames and samples the tracker's memory and the process RSS every
/// `every` frames.
pub fn memory_over_clip(
    model: &Arc<Sam2Base>,
    frames: usize,
    every: usize,
) -> Result<Vec<MemorySample>> {
    let s = model.cfg.image_size;
    let dev = model.device().clone();
    let mut tr = ObjectTracker::new(model.clone(), TrackerOptions::default())?;
    let f0 = model.forward_image(&synthetic_frame(0, s, &dev)?)?;
    let p = s as f32 * 0.5;
    tr.add_points(
        0,
        &f0,
        PointInputs {
            coords: vec![[p, p * 0.8]],
            labels: vec![1],
        },
    )?;
    tr.track(0, &f0)?;
    let mut out = Vec::new();
    for t in 1..frames {
        let feats = model.forward_image(&synthetic_frame(t, s, &dev)?)?;
        tr.track(t, &feats)?;
        if t % every.max(1) == 0 || t + 1 == frames {
            out.push(MemorySample {
                frame: t,
                tracker_bytes: tr.memory_bytes(),
                rss_mib: rss_mib().map(|(r, _)| r),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_config() -> Sam2Config {
        let mut c = Sam2Config::preset("tiny").unwrap();
        c.image_size = 64;
        c
    }

    #[test]
    fn tracker_memory_stops_growing_once_the_windows_are_full() {
        let model = random_model(&small_config(), 7, &Device::Cpu).unwrap();
        let samples = memory_over_clip(&model, 30, 1).unwrap();
        // After max_obj_ptrs_in_encoder (16) frames the pointer window is full; the spatial
        // window (6) earlier. From then on every frame adds one entry and drops one.
        let after: Vec<usize> = samples
            .iter()
            .filter(|s| s.frame >= 17)
            .map(|s| s.tracker_bytes)
            .collect();
        assert!(after.len() > 5);
        assert!(after.iter().all(|&b| b == after[0]), "{after:?}");
        let early = samples.iter().find(|s| s.frame == 2).unwrap().tracker_bytes;
        assert!(early < after[0], "memory grows while the windows fill");
    }
}
