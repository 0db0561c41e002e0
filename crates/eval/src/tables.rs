//! The tables `gallop eval` makes from its clips' results: their rows, and the report that
//! holds them all ([`EvalReport`]; assembled in `assemble.rs`, printed in `text.rs`).

use crate::clip::{ClipEval, RunEval};
use crate::options::EvalOptions;
use crate::prompt::PromptAccuracy;
use crate::score::ParamError;
use serde::Serialize;

/// One method on one clip (Table 3 row), averaged over the tapped conductors.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MethodRow {
    /// Method.
    pub method: String,
    /// Raw IoU.
    pub iou: Option<f64>,
    /// Tolerant IoU.
    pub iou_tolerant: Option<f64>,
    /// Tolerant IoU of the worst conductor.
    pub iou_tolerant_worst: Option<f64>,
    /// Raw IoU of the worst conductor.
    pub iou_worst: Option<f64>,
    /// Raw precision.
    pub precision: Option<f64>,
    /// Tolerant precision.
    pub precision_tolerant: Option<f64>,
    /// Raw recall.
    pub recall: Option<f64>,
    /// Tolerant recall.
    pub recall_tolerant: Option<f64>,
    /// ID switches per 500 frames, summed over conductors.
    pub id_switches_per_500: f64,
    /// Mean static-edge jitter, px.
    pub jitter_px: Option<f64>,
    /// Largest conductor jitter, px.
    pub jitter_worst_px: Option<f64>,
    /// Mean centreline distance, px.
    pub centreline_px: Option<f64>,
    /// Share of visible conductor-frames tracked.
    pub tracked: Option<f64>,
    /// Conductors never lost while visible, of all tapped.
    pub track_success: [usize; 2],
    /// Why the run stopped, if it did.
    pub error: Option<String>,
    /// Seconds the run took.
    pub seconds: f64,
}

pub(crate) fn mean(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let xs: Vec<f64> = v.flatten().collect();
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

fn min(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    v.flatten().reduce(f64::min)
}

fn max(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    v.flatten().reduce(f64::max)
}

impl MethodRow {
    pub(crate) fn of(method: &str, r: &RunEval) -> Self {
        let c = &r.conductors;
        let vis: usize = c.iter().map(|x| x.visible_frames).sum();
        let tr: usize = c.iter().map(|x| x.tracked_visible_frames).sum();
        MethodRow {
            method: method.to_string(),
            iou: mean(c.iter().map(|x| x.iou)),
            iou_tolerant: mean(c.iter().map(|x| x.iou_tolerant)),
            iou_tolerant_worst: min(c.iter().map(|x| x.iou_tolerant)),
            iou_worst: min(c.iter().map(|x| x.iou)),
            precision: mean(c.iter().map(|x| x.precision)),
            precision_tolerant: mean(c.iter().map(|x| x.precision_tolerant)),
            recall: mean(c.iter().map(|x| x.recall)),
            recall_tolerant: mean(c.iter().map(|x| x.recall_tolerant)),
            id_switches_per_500: c.iter().map(|x| x.id_switches_per_500).sum(),
            jitter_px: mean(c.iter().map(|x| x.jitter_px)),
            jitter_worst_px: max(c.iter().map(|x| x.jitter_px)),
            centreline_px: mean(c.iter().map(|x| x.centreline_distance_px)),
            tracked: (vis > 0).then(|| tr as f64 / vis as f64),
            track_success: [c.iter().filter(|x| x.track_success).count(), c.len()],
            error: r.error.clone(),
            seconds: r.seconds,
        }
    }

    /// The mean of several rows (the summary over clips).
    pub(crate) fn average(method: &str, rows: &[&MethodRow]) -> Self {
        MethodRow {
            method: method.to_string(),
            iou: mean(rows.iter().map(|r| r.iou)),
            iou_tolerant: mean(rows.iter().map(|r| r.iou_tolerant)),
            iou_tolerant_worst: min(rows.iter().map(|r| r.iou_tolerant_worst)),
            iou_worst: min(rows.iter().map(|r| r.iou_worst)),
            precision: mean(rows.iter().map(|r| r.precision)),
            precision_tolerant: mean(rows.iter().map(|r| r.precision_tolerant)),
            recall: mean(rows.iter().map(|r| r.recall)),
            recall_tolerant: mean(rows.iter().map(|r| r.recall_tolerant)),
            id_switches_per_500: rows.iter().map(|r| r.id_switches_per_500).sum::<f64>()
                / rows.len().max(1) as f64,
            jitter_px: mean(rows.iter().map(|r| r.jitter_px)),
            jitter_worst_px: max(rows.iter().map(|r| r.jitter_worst_px)),
            centreline_px: mean(rows.iter().map(|r| r.centreline_px)),
            tracked: mean(rows.iter().map(|r| r.tracked)),
            track_success: [
                rows.iter().map(|r| r.track_success[0]).sum(),
                rows.iter().map(|r| r.track_success[1]).sum(),
            ],
            error: None,
            seconds: rows.iter().map(|r| r.seconds).sum(),
        }
    }
}

/// Table 3 for one clip.
#[derive(Debug, Clone, Serialize)]
pub struct MethodsBlock {
    /// The clip.
    pub clip: String,
    /// Its seed.
    pub seed: u64,
    /// Analysed frames.
    pub frames: usize,
    /// Conductors tapped.
    pub conductors: usize,
    /// One row per method.
    pub rows: Vec<MethodRow>,
}

/// One Table 4 row.
#[derive(Debug, Clone, Serialize)]
pub struct ConditionRow {
    /// Condition.
    pub condition: String,
    /// Preset.
    pub preset: String,
    /// Seed.
    pub seed: u64,
    /// The scores (default backend).
    pub scores: MethodRow,
    /// Recovery frames after each truth occlusion (all conductors; `None`: never).
    pub recovery_frames: Vec<Option<usize>>,
}

/// One parameter-table row (a conductor or a pair).
#[derive(Debug, Clone, Serialize)]
pub struct ParamRow {
    /// Preset.
    pub preset: String,
    /// Seed.
    pub seed: u64,
    /// Conductor label ("A") or pair ("A-B").
    pub what: String,
    /// Amplitude (conductors).
    pub amplitude_m: Option<ParamError>,
    /// Frequency (conductors).
    pub frequency_hz: Option<ParamError>,
    /// Minimum spacing (pairs).
    pub min_spacing_m: Option<ParamError>,
}

/// One ablation row on one preset.
#[derive(Debug, Clone, Serialize)]
pub struct AblationRow {
    /// Row label.
    pub row: String,
    /// Mean |amplitude error| over conductors and seeds, metres.
    pub amplitude_error_m: Option<f64>,
    /// Mean relative amplitude error.
    pub amplitude_rel_error: Option<f64>,
    /// Mean |frequency error|, Hz.
    pub frequency_error_hz: Option<f64>,
    /// Conductors whose amplitude was not measurable.
    pub not_measured: usize,
    /// Conductors never lost while visible / all.
    pub track_success: [usize; 2],
    /// Share of visible conductor-frames tracked.
    pub tracked: Option<f64>,
    /// Mean tolerant IoU.
    pub iou_tolerant: Option<f64>,
    /// Mean static-edge jitter, px.
    pub jitter_px: Option<f64>,
    /// Errors of runs that stopped.
    pub errors: Vec<String>,
}

/// The ablation on one preset.
#[derive(Debug, Clone, Serialize)]
pub struct AblationBlock {
    /// Preset.
    pub preset: String,
    /// Seeds averaged.
    pub seeds: Vec<u64>,
    /// Rows.
    pub rows: Vec<AblationRow>,
    /// What the data say about each default.
    pub findings: Vec<String>,
}

/// Prompt accuracy on one clip.
#[derive(Debug, Clone, Serialize)]
pub struct PromptRow {
    /// Clip.
    pub clip: String,
    /// Seed.
    pub seed: u64,
    /// The trial.
    pub accuracy: PromptAccuracy,
}

/// One target of the issue against what was measured.
#[derive(Debug, Clone, Serialize)]
pub struct TargetCheck {
    /// The target.
    pub target: String,
    /// Where it was checked.
    pub scope: String,
    /// What was measured.
    pub value: String,
    /// Met or not.
    pub pass: bool,
}

/// Everything `gallop eval` found.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// gallop's version.
    pub version: String,
    /// The evaluation's settings.
    pub options: EvalOptions,
    /// Largest tap miss of the main tables, px.
    pub tap_miss_px: f64,
    /// Table 3, per clip.
    pub table3: Vec<MethodsBlock>,
    /// Table 3 averaged over clips.
    pub table3_summary: Vec<MethodRow>,
    /// Table 4.
    pub table4: Vec<ConditionRow>,
    /// The parameter table.
    pub params: Vec<ParamRow>,
    /// Prompt accuracy per clip.
    pub prompt: Vec<PromptRow>,
    /// Capture folders (rows capture x method).
    pub captures: Vec<MethodsBlock>,
    /// Parameter rows of the captures.
    pub capture_params: Vec<ParamRow>,
    /// The ablation.
    pub ablation: Vec<AblationBlock>,
    /// The targets.
    pub targets: Vec<TargetCheck>,
    /// Clips that could not be evaluated.
    pub failed_clips: Vec<String>,
    /// Every clip's full results.
    pub clips: Vec<ClipEval>,
}

/// A value with `digits` decimals, `n/a` when undefined.
pub(crate) fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".into(), |x| format!("{x:.digits$}"))
}
