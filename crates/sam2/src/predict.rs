//! The reference run behind `gallop sam2 predict`: normalised frames + point prompts in, per
//! object low-resolution mask logits and object scores out, so any parity fixture can be
//! checked without writing Rust.
//!
//! Two modes:
//! * [`Mode::Official`] reproduces `SAM2VideoPredictor` as it is normally driven: `init_state`
//!   on the whole clip (so `num_frames = T`), every prompt added up front (file order), then one
//!   `propagate_in_video` from the earliest prompted frame. A prompt on a later frame F is an
//!   initial conditioning frame whose memory every tracked frame attends to, including the
//!   frames before F: the future influences the past. Frames before the earliest prompt are not
//!   produced by the official predictor; they are written as -1024 here.
//! * [`Mode::Streaming`] is what a live tracker can compute: frames in order, a prompt applied
//!   only when its frame arrives (before that frame is tracked, so it is an initial
//!   conditioning frame), the clip length unknown (object-pointer offsets normalised by
//!   `max_obj_ptrs_in_encoder - 1`). Frames before an object's first prompt are -1024.
//!
//! With every prompt on frame 0 and a clip of at least `max_obj_ptrs_in_encoder` frames the two
//! modes give the same numbers; with shorter clips they differ only by the pointer
//! normalisation.

use crate::error::{Result, Sam2Error};
use crate::modeling::sam2_base::{FrameFeatures, PointInputs, Sam2Base, NO_OBJ_SCORE};
use crate::sam2_video_predictor::{ObjectTracker, TrackerOptions};
use candle_core::{DType, Tensor};
use std::path::Path;
use std::sync::Arc;

/// Which predictor behaviour to reproduce (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// All prompts first, then one forward propagation (`propagate_in_video`).
    Official,
    /// Causal: frame by frame, prompts applied when their frame arrives.
    Streaming,
}

impl std::str::FromStr for Mode {
    type Err = Sam2Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "official" => Ok(Mode::Official),
            "streaming" => Ok(Mode::Streaming),
            other => Err(Sam2Error::Input(format!(
                "mode {other:?}: expected official or streaming"
            ))),
        }
    }
}

/// One entry of PROMPTS.json: one `add_new_points_or_box` call.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PromptEntry {
    /// Frame index.
    pub frame: usize,
    /// Object id.
    pub obj: i64,
    /// `[x, y]` in input pixels.
    pub points: Vec<[f32; 2]>,
    /// 1 positive, 0 negative.
    pub labels: Vec<i32>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PromptsFile {
    prompts: Vec<PromptEntry>,
}

/// Reads and validates PROMPTS.json against `num_frames` frames of `image_size` pixels.
pub fn read_prompts(path: &Path, num_frames: usize, image_size: usize) -> Result<Vec<PromptEntry>> {
    let text = std::fs::read_to_string(path).map_err(|source| Sam2Error::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_prompts(&text, num_frames, image_size)
        .map_err(|e| Sam2Error::Input(format!("{}: {e}", path.display())))
}

/// Parses and validates a prompts document (see [`read_prompts`]).
pub fn parse_prompts(
    text: &str,
    num_frames: usize,
    image_size: usize,
) -> std::result::Result<Vec<PromptEntry>, String> {
    let f: PromptsFile =
        serde_json::from_str(text).map_err(|e| format!("not a prompts file: {e}"))?;
    if f.prompts.is_empty() {
        return Err("\"prompts\" is empty".into());
    }
    for (i, p) in f.prompts.iter().enumerate() {
        if p.frame >= num_frames {
            return Err(format!(
                "prompts[{i}]: frame {} but the clip has {num_frames} frames",
                p.frame
            ));
        }
        if p.points.is_empty() || p.points.len() != p.labels.len() {
            return Err(format!(
                "prompts[{i}]: {} points and {} labels (need the same non-zero number)",
                p.points.len(),
                p.labels.len()
            ));
        }
        if let Some(l) = p.labels.iter().find(|l| !(0..=3).contains(*l)) {
            return Err(format!(
                "prompts[{i}]: label {l} (1 positive, 0 negative, 2/3 box corners)"
            ));
        }
        let s = image_size as f32;
        if let Some(q) = p.points.iter().find(|q| {
            !(q[0].is_finite() && q[1].is_finite())
                || q[0] < 0.0
                || q[1] < 0.0
                || q[0] > s
                || q[1] > s
        }) {
            return Err(format!(
                "prompts[{i}]: point [{}, {}] is outside the {image_size}x{image_size} input",
                q[0], q[1]
            ));
        }
    }
    Ok(f.prompts)
}

/// Reads FRAMES.npy (`T x 3 x S x S` f32, normalised).
pub fn read_frames(path: &Path, image_size: usize) -> Result<Tensor> {
    let t = Tensor::read_npy(path)
        .map_err(|e| Sam2Error::Input(format!("cannot read {} as .npy: {e}", path.display())))?;
    let d = t.dims();
    if d.len() != 4 || d[1] != 3 || d[2] != image_size || d[3] != image_size || d[0] == 0 {
        return Err(Sam2Error::Input(format!(
            "{}: frames are {d:?}, expected [T, 3, {image_size}, {image_size}] (the config's image_size)",
            path.display()
        )));
    }
    Ok(t.to_dtype(DType::F32)?)
}

/// Per-object output of a run.
#[derive(Debug, Clone)]
pub struct ObjectOutput {
    /// Object id.
    pub obj: i64,
    /// Low-resolution logits per frame, `[T, S/4, S/4]`.
    pub masks: Tensor,
    /// Object score logits per frame, `[T]`.
    pub scores: Vec<f32>,
}

struct FeatureCache<'a> {
    model: &'a Sam2Base,
    frames: &'a Tensor,
    last: Option<(usize, FrameFeatures)>,
}

impl FeatureCache<'_> {
    // Like the official `cached_features`: the most recent frame only.
    fn get(&mut self, t: usize) -> Result<FrameFeatures> {
        if let Some((f, feats)) = &self.last {
            if *f == t {
                return Ok(feats.clone());
            }
        }
        let img = self.frames.get(t)?.unsqueeze(0)?;
        let feats = self.model.forward_image(&img)?;
        self.last = Some((t, feats.clone()));
        Ok(feats)
    }
}

/// Runs the predictor on a clip (see the module doc); objects in order of first appearance.
pub fn run(
    model: &Arc<Sam2Base>,
    frames: &Tensor,
    prompts: &[PromptEntry],
    mode: Mode,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<ObjectOutput>> {
    let t_len = frames.dim(0)?;
    let q = model.cfg.image_size / 4;
    let mut ids: Vec<i64> = Vec::new();
    for p in prompts {
        if !ids.contains(&p.obj) {
            ids.push(p.obj);
        }
    }
    let opts = TrackerOptions {
        num_frames: match mode {
            Mode::Official => Some(t_len),
            Mode::Streaming => None,
        },
        ..TrackerOptions::default()
    };
    let mut trackers: Vec<Option<ObjectTracker>> = vec![None; ids.len()];
    let mut masks: Vec<Vec<Option<Tensor>>> = vec![vec![None; t_len]; ids.len()];
    let mut scores = vec![vec![NO_OBJ_SCORE; t_len]; ids.len()];
    let mut cache = FeatureCache {
        model,
        frames,
        last: None,
    };
    let idx_of = |id: i64| ids.iter().position(|&i| i == id).expect("collected above");
    let add = |trackers: &mut Vec<Option<ObjectTracker>>,
               cache: &mut FeatureCache,
               p: &PromptEntry|
     -> Result<()> {
        let k = idx_of(p.obj);
        if trackers[k].is_none() {
            trackers[k] = Some(ObjectTracker::new(model.clone(), opts.clone())?);
        }
        let feats = cache.get(p.frame)?;
        let tr = trackers[k].as_mut().expect("just set");
        tr.add_points(
            p.frame,
            &feats,
            PointInputs {
                coords: p.points.clone(),
                labels: p.labels.clone(),
            },
        )?;
        Ok(())
    };
    let start = match mode {
        Mode::Official => {
            for p in prompts {
                add(&mut trackers, &mut cache, p)?;
            }
            prompts.iter().map(|p| p.frame).min().unwrap_or(0)
        }
        Mode::Streaming => 0,
    };
    for t in start..t_len {
        if mode == Mode::Streaming {
            for p in prompts.iter().filter(|p| p.frame == t) {
                add(&mut trackers, &mut cache, p)?;
            }
        }
        if trackers.iter().all(|tr| tr.is_none()) {
            progress(t + 1, t_len);
            continue;
        }
        let feats = cache.get(t)?;
        for (k, tr) in trackers.iter_mut().enumerate() {
            if let Some(tr) = tr {
                let r = tr.track(t, &feats)?;
                masks[k][t] = Some(r.pred_masks.reshape((q, q))?);
                scores[k][t] = r.object_score_logits;
            }
        }
        progress(t + 1, t_len);
    }
    let fill = Tensor::full(NO_OBJ_SCORE, (q, q), model.device())?;
    let mut out = Vec::with_capacity(ids.len());
    for (k, id) in ids.iter().enumerate() {
        let per: Vec<Tensor> = masks[k]
            .iter()
            .map(|m| m.clone().unwrap_or_else(|| fill.clone()))
            .collect();
        out.push(ObjectOutput {
            obj: *id,
            masks: Tensor::stack(&per, 0)?,
            scores: scores[k].clone(),
        });
    }
    Ok(out)
}

/// Writes OUT.npz: `obj<ID>` (`[T, S/4, S/4]`) and `score<ID>` (`[T]`) per object.
pub fn write_npz(outputs: &[ObjectOutput], path: &Path) -> Result<()> {
    let mut named: Vec<(String, Tensor)> = Vec::new();
    for o in outputs {
        named.push((format!("obj{}", o.obj), o.masks.clone()));
        named.push((
            format!("score{}", o.obj),
            Tensor::new(o.scores.as_slice(), o.masks.device())?,
        ));
    }
    let refs: Vec<(&str, &Tensor)> = named.iter().map(|(n, t)| (n.as_str(), t)).collect();
    Tensor::write_npz(&refs, path).map_err(|e| Sam2Error::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompts_are_validated_with_the_entry_named() {
        let ok = r#"{"prompts": [{"frame": 0, "obj": 1, "points": [[3, 4]], "labels": [1]}]}"#;
        assert_eq!(parse_prompts(ok, 2, 64).unwrap().len(), 1);
        let e = parse_prompts(&ok.replace("\"frame\": 0", "\"frame\": 5"), 2, 64).unwrap_err();
        assert!(e.contains("prompts[0]") && e.contains("2 frames"), "{e}");
        let e = parse_prompts(&ok.replace("[[3, 4]]", "[[3, 400]]"), 2, 64).unwrap_err();
        assert!(e.contains("outside"), "{e}");
        let e = parse_prompts(&ok.replace("[1]", "[1, 0]"), 2, 64).unwrap_err();
        assert!(e.contains("1 points and 2 labels"), "{e}");
        let e = parse_prompts(&ok.replace("[1]", "[7]"), 2, 64).unwrap_err();
        assert!(e.contains("label 7"), "{e}");
        let e = parse_prompts(r#"{"prompts": []}"#, 2, 64).unwrap_err();
        assert!(e.contains("empty"), "{e}");
        let e = parse_prompts(r#"{"prompt": []}"#, 2, 64).unwrap_err();
        assert!(e.contains("not a prompts file"), "{e}");
    }
}
