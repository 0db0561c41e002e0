//! The evaluation plan (which clips, which variants) and the tables made from its results:
//! Table 3 (methods), Table 4 (conditions), the parameter table, prompt accuracy, captures,
//! the ablation (Tables 7 and 8), and the targets with PASS/FAIL.

use super::clip::{
    eval_jobs, Backend, ClipEval, ClipJob, EvalOptions, MakeFactory, Progress, Variant,
};
use super::score::{ConductorEval, ParamError};
use super::source::ClipSpec;
use super::taps::{PromptAccuracy, TapError};
use super::EvalError;
use crate::run::RunConfig;
use gallop_contour::ContourConfig;
use gallop_geometry::Mapping;
use gallop_segment::{HoughConfig, LineConfig};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::PathBuf;

/// Table 3's presets: the paper's benchmark condition, the three field sites, low light, and
/// close range (conductors 5-7 px wide, where raw IoU means something).
pub const METHOD_PRESETS: &[&str] = &[
    "table5-30",
    "lianyungang",
    "huaian",
    "suqian",
    "night",
    "close-range",
];
/// Table 4's conditions: (row label, preset). `none` is `lianyungang`, the scene the
/// occlusion presets add their occluder to.
pub const CONDITIONS: &[(&str, &str)] = &[
    ("none", "lianyungang"),
    ("occlusion 10 %", "occlusion-10"),
    ("occlusion 20 %", "occlusion-20"),
    ("occlusion 30 %", "occlusion-30"),
    ("crossing", "crossing"),
    ("rapid deformation", "rapid-deformation"),
    ("close range", "close-range"),
    ("close range, snow", "close-range-snow"),
];
/// The parameter table's presets (the end-to-end targets).
pub const PARAM_PRESETS: &[&str] = &[
    "table5-15",
    "table5-30",
    "table5-45",
    "huaian",
    "lianyungang",
    "suqian",
];
/// The ablation's presets: the paper's benchmark condition, a three-phase field scene, and the
/// two conditions where memory, Z-score rejection and K have something to do (an occluder over
/// 30 % of a phase; a shaking tripod that moves the whole image between frames). On the clean
/// scenes alone every setting scores the same and the defaults would not be chosen by data.
pub const ABLATION_PRESETS: &[&str] = &["table5-30", "huaian", "occlusion-30", "tripod-shake"];
/// Largest miss of the taps of the main tables, px (uniform 0..this, seeded per clip).
pub const DEFAULT_TAP_MISS_PX: f64 = 10.0;

/// What to evaluate.
#[derive(Clone)]
pub struct EvalRequest {
    /// Presets to use instead of each table's own list (`None`: the lists above).
    pub presets: Option<Vec<String>>,
    /// Seeds 1..=seeds for every preset.
    pub seeds: u64,
    /// Clip length in video frames (`None`: each preset's).
    pub frames: Option<usize>,
    /// Capture folders to score (Table "captures"); presets are then only run when
    /// `presets` is given.
    pub captures: Vec<PathBuf>,
    /// Run the ablation instead of Tables 3, 4 and the parameter table.
    pub ablation: bool,
    /// Further methods for Table 3 (SAM2 with a checkpoint).
    pub extra_methods: Vec<(String, MakeFactory)>,
    /// The run settings of the default variant (`RunConfig::default()` with the caller's
    /// Monte-Carlo count, analysis rate, ...).
    pub base: RunConfig,
    /// Largest tap miss of the main tables, px.
    pub tap_miss_px: f64,
    /// The evaluation's own settings.
    pub options: EvalOptions,
}

impl std::fmt::Debug for EvalRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvalRequest")
            .field("presets", &self.presets)
            .field("seeds", &self.seeds)
            .field("frames", &self.frames)
            .field("captures", &self.captures)
            .field("ablation", &self.ablation)
            .finish()
    }
}

impl Default for EvalRequest {
    fn default() -> Self {
        EvalRequest {
            presets: None,
            seeds: 1,
            frames: None,
            captures: Vec::new(),
            ablation: false,
            extra_methods: Vec::new(),
            base: RunConfig::default(),
            tap_miss_px: DEFAULT_TAP_MISS_PX,
            options: EvalOptions::default(),
        }
    }
}

/// The default line backend with the request's settings.
fn default_variant(req: &EvalRequest) -> Variant {
    Variant {
        name: "line (default)".into(),
        backend: Backend::Line(LineConfig::default()),
        config: req.base.clone(),
        tap_error: TapError::Random {
            max_px: req.tap_miss_px,
        },
    }
}

/// Table 3's methods, in row order.
fn method_variants(req: &EvalRequest) -> Vec<Variant> {
    let d = default_variant(req);
    let mut v = vec![
        Variant {
            name: "Canny + Hough".into(),
            backend: Backend::Hough(HoughConfig::default()),
            ..d.clone()
        },
        Variant {
            name: "line, no memory (single-frame)".into(),
            backend: Backend::Line(LineConfig::single_frame()),
            ..d.clone()
        },
        d.clone(),
    ];
    for (name, make) in &req.extra_methods {
        v.push(Variant {
            name: name.clone(),
            backend: Backend::External {
                name: name.clone(),
                make: make.clone(),
            },
            ..d.clone()
        });
    }
    v
}

/// The ablation's rows (paper Tables 7 and 8), in order; rows equal to the default run once.
pub fn ablation_variants(req: &EvalRequest) -> Vec<Variant> {
    let d = default_variant(req);
    let line = |f: &dyn Fn(&mut LineConfig)| {
        let mut c = LineConfig::default();
        f(&mut c);
        Backend::Line(c)
    };
    let contour = |f: &dyn Fn(&mut ContourConfig)| {
        let mut c = d.config.clone();
        f(&mut c.session.contour);
        c
    };
    let mut rows = vec![
        Variant {
            name: "default".into(),
            ..d.clone()
        },
        Variant {
            name: "without memory".into(),
            backend: Backend::Line(LineConfig::single_frame()),
            ..d.clone()
        },
        Variant {
            name: "without Z-score rejection".into(),
            config: contour(&|c| c.z_rejection = false),
            ..d.clone()
        },
        Variant {
            name: "without perspective correction (pixel)".into(),
            config: {
                let mut c = d.config.clone();
                c.measure.geometry.mapping = Mapping::Pixel;
                c
            },
            ..d.clone()
        },
    ];
    for n in [2usize, 4, 6, 8, 10] {
        rows.push(Variant {
            name: format!("memory N = {n}"),
            backend: line(&|c| c.memory_frames = n),
            ..d.clone()
        });
    }
    for z in [2.0f64, 3.0, 4.0, 5.0] {
        rows.push(Variant {
            name: format!("Z threshold {z}"),
            config: contour(&|c| c.z_threshold = z),
            ..d.clone()
        });
    }
    for k in [5usize, 10, 15, 20, 30] {
        rows.push(Variant {
            name: format!("K = {k}"),
            config: contour(&|c| c.groups = k),
            ..d.clone()
        });
    }
    for e in [0.0f64, 5.0, 10.0, 15.0, 20.0] {
        rows.push(Variant {
            name: format!("prompt error {e} px"),
            tap_error: TapError::Fixed { px: e },
            ..d.clone()
        });
    }
    rows
}

fn preset_jobs(names: &[String], req: &EvalRequest, variants: &[Variant]) -> Vec<ClipJob> {
    let mut jobs = Vec::new();
    for name in names {
        for seed in 1..=req.seeds.max(1) {
            jobs.push(ClipJob {
                clip: ClipSpec::Preset {
                    name: name.clone(),
                    seed,
                    frames: req.frames,
                },
                variants: variants.to_vec(),
            });
        }
    }
    jobs
}

/// Merges jobs on the same clip (their variants are deduplicated when run).
fn merge(jobs: Vec<ClipJob>) -> Vec<ClipJob> {
    let mut by: BTreeMap<ClipSpec, Vec<Variant>> = BTreeMap::new();
    for j in jobs {
        by.entry(j.clip).or_default().extend(j.variants);
    }
    by.into_iter()
        .map(|(clip, variants)| ClipJob { clip, variants })
        .collect()
}

/// The plan: which tables, over which clips, with which variants.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Table 3: presets and methods.
    pub methods: Option<(Vec<String>, Vec<Variant>)>,
    /// Table 4: (condition, preset) rows.
    pub conditions: Option<Vec<(String, String)>>,
    /// The parameter table's presets.
    pub params: Option<Vec<String>>,
    /// Capture folders and their methods.
    pub captures: Option<(Vec<PathBuf>, Vec<Variant>)>,
    /// The ablation's presets and rows.
    pub ablation: Option<(Vec<String>, Vec<Variant>)>,
    /// The default variant.
    pub default: Variant,
    /// The clips to run.
    pub jobs: Vec<ClipJob>,
}

/// Checks preset names, naming the bad one and listing the good ones.
fn check_presets(names: &[String]) -> Result<(), EvalError> {
    let known = gallop_sim::preset_names();
    for n in names {
        if !known.contains(&n.as_str()) {
            return Err(EvalError::Invalid(format!(
                "unknown preset `{n}`; presets are: {}",
                known.join(", ")
            )));
        }
    }
    Ok(())
}

impl Plan {
    /// The plan for a request.
    pub fn new(req: &EvalRequest) -> Result<Self, EvalError> {
        if let Some(p) = &req.presets {
            if p.is_empty() {
                return Err(EvalError::Invalid("--presets is empty".into()));
            }
            check_presets(p)?;
        }
        if req.seeds == 0 {
            return Err(EvalError::Invalid("--seeds must be at least 1".into()));
        }
        if let Some(f) = req.frames {
            if f < 2 {
                return Err(EvalError::Invalid(format!(
                    "--frames {f}: a clip needs at least 2 frames"
                )));
            }
        }
        if !(req.tap_miss_px.is_finite() && req.tap_miss_px >= 0.0) {
            return Err(EvalError::Invalid(format!(
                "tap miss {} px must be a number >= 0",
                req.tap_miss_px
            )));
        }
        let own = |list: &[&str]| -> Vec<String> {
            list.iter().map(|s| s.to_string()).collect::<Vec<_>>()
        };
        let d = default_variant(req);
        let mut plan = Plan {
            methods: None,
            conditions: None,
            params: None,
            captures: None,
            ablation: None,
            default: d.clone(),
            jobs: Vec::new(),
        };
        let mut jobs = Vec::new();
        if req.ablation {
            let presets = req.presets.clone().unwrap_or_else(|| own(ABLATION_PRESETS));
            let rows = ablation_variants(req);
            jobs.extend(preset_jobs(&presets, req, &rows));
            plan.ablation = Some((presets, rows));
        } else {
            let run_presets = req.presets.is_some() || req.captures.is_empty();
            if run_presets {
                let methods = method_variants(req);
                let t3 = req.presets.clone().unwrap_or_else(|| own(METHOD_PRESETS));
                jobs.extend(preset_jobs(&t3, req, &methods));
                plan.methods = Some((t3, methods));
                let conditions: Vec<(String, String)> = CONDITIONS
                    .iter()
                    .filter(|(_, p)| {
                        req.presets
                            .as_ref()
                            .is_none_or(|l| l.iter().any(|x| x == p))
                    })
                    .map(|(c, p)| (c.to_string(), p.to_string()))
                    .collect();
                let cond_presets: Vec<String> = conditions.iter().map(|c| c.1.clone()).collect();
                jobs.extend(preset_jobs(&cond_presets, req, std::slice::from_ref(&d)));
                if !conditions.is_empty() {
                    plan.conditions = Some(conditions);
                }
                let params = req.presets.clone().unwrap_or_else(|| own(PARAM_PRESETS));
                jobs.extend(preset_jobs(&params, req, std::slice::from_ref(&d)));
                plan.params = Some(params);
            }
            if !req.captures.is_empty() {
                let methods = method_variants(req);
                for dir in &req.captures {
                    jobs.push(ClipJob {
                        clip: ClipSpec::Capture { dir: dir.clone() },
                        variants: methods.clone(),
                    });
                }
                plan.captures = Some((req.captures.clone(), methods));
            }
        }
        plan.jobs = merge(jobs);
        Ok(plan)
    }
}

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

fn mean(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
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
    fn of(method: &str, r: &super::clip::RunEval) -> Self {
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
    fn average(method: &str, rows: &[&MethodRow]) -> Self {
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

fn is_close_range(preset: &str) -> bool {
    preset.starts_with("close-range")
}

/// Runs the plan and assembles the tables.
pub fn evaluate(req: &EvalRequest, progress: &Progress<'_>) -> Result<EvalReport, EvalError> {
    let plan = Plan::new(req)?;
    let results = eval_jobs(&plan.jobs, &req.options, progress);
    let mut clips = Vec::new();
    let mut failed_clips = Vec::new();
    for (job, r) in plan.jobs.iter().zip(results) {
        match r {
            Ok(c) => clips.push(c),
            Err(e) => failed_clips.push(format!("{}: {e}", job.clip)),
        }
    }
    Ok(assemble(&plan, req, clips, failed_clips))
}

fn clip_of<'a>(clips: &'a [ClipEval], name: &str, seed: u64) -> Option<&'a ClipEval> {
    clips.iter().find(|c| {
        matches!(&c.clip, ClipSpec::Preset { name: n, .. } if n == name) && c.seed == seed
    })
}

fn param_rows(preset: &str, c: &ClipEval, key: &str) -> Vec<ParamRow> {
    let Some(r) = c.run(key) else {
        return Vec::new();
    };
    let mut rows: Vec<ParamRow> = r
        .conductors
        .iter()
        .map(|k| ParamRow {
            preset: preset.to_string(),
            seed: c.seed,
            what: k.label.clone(),
            amplitude_m: Some(k.amplitude_m.clone()),
            frequency_hz: Some(k.frequency_hz.clone()),
            min_spacing_m: None,
        })
        .collect();
    for p in &r.pairs {
        let label = |id: usize| {
            r.conductors
                .iter()
                .find(|k| k.conductor == id)
                .map_or(id.to_string(), |k| k.label.clone())
        };
        rows.push(ParamRow {
            preset: preset.to_string(),
            seed: c.seed,
            what: format!("{}-{}", label(p.conductors[0]), label(p.conductors[1])),
            amplitude_m: None,
            frequency_hz: None,
            min_spacing_m: Some(p.min_spacing_m.clone()),
        });
    }
    rows
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".into(), |x| format!("{x:.digits$}"))
}

fn assemble(
    plan: &Plan,
    req: &EvalRequest,
    clips: Vec<ClipEval>,
    failed_clips: Vec<String>,
) -> EvalReport {
    let dkey = plan.default.key();
    let mut targets: Vec<TargetCheck> = Vec::new();
    let mut checked = std::collections::HashSet::new();
    let mut check = |target: &str, scope: String, value: String, pass: bool| {
        if checked.insert((target.to_string(), scope.clone())) {
            targets.push(TargetCheck {
                target: target.to_string(),
                scope,
                value,
                pass,
            });
        }
    };
    let seeds: Vec<u64> = (1..=req.seeds.max(1)).collect();
    // Table 3.
    let mut table3 = Vec::new();
    let mut table3_summary = Vec::new();
    if let Some((presets, methods)) = &plan.methods {
        for p in presets {
            for &s in &seeds {
                let Some(c) = clip_of(&clips, p, s) else {
                    continue;
                };
                let rows: Vec<MethodRow> = methods
                    .iter()
                    .filter_map(|m| c.run(&m.key()).map(|r| MethodRow::of(&m.name, r)))
                    .collect();
                table3.push(MethodsBlock {
                    clip: p.clone(),
                    seed: s,
                    frames: c.analysed_frames,
                    conductors: c.runs.first().map_or(0, |r| r.conductors.len()),
                    rows,
                });
            }
        }
        for m in methods {
            let rows: Vec<&MethodRow> = table3
                .iter()
                .flat_map(|b| b.rows.iter().filter(|r| r.method == m.name))
                .collect();
            if !rows.is_empty() {
                table3_summary.push(MethodRow::average(&m.name, &rows));
            }
        }
    }
    // Targets on the default backend, per clip (Table 3 and Table 4 share them).
    let mut mask_targets =
        |preset: &str, seed: u64, c: &ClipEval, occluded: bool, crossing: bool| {
            let Some(r) = c.run(&dkey) else {
                return;
            };
            let row = MethodRow::of("default", r);
            let scope = format!("{preset} seed {seed} (worst conductor)");
            if c.masks {
                let (want, what) = if occluded || crossing {
                    (0.90, "tolerant IoU >= 0.90 (30 % occlusion, crossings)")
                } else {
                    (0.95, "tolerant IoU >= 0.95 without occlusion")
                };
                let v = row.iou_tolerant_worst;
                check(
                    what,
                    scope.clone(),
                    fmt_opt(v, 3),
                    v.is_some_and(|v| v >= want),
                );
                if is_close_range(preset) {
                    let v = row.iou_worst;
                    check(
                        "raw IoU >= 0.95 on close-range (3-8 px conductors)",
                        scope.clone(),
                        fmt_opt(v, 3),
                        v.is_some_and(|v| v >= 0.95),
                    );
                }
            }
            check(
                "0 ID switches per 500 frames",
                format!("{preset} seed {seed}"),
                format!("{:.1}", row.id_switches_per_500),
                row.id_switches_per_500 == 0.0 && r.error.is_none(),
            );
            if !occluded && !crossing {
                let v = row.jitter_worst_px;
                check(
                    "static jitter <= 0.5 px",
                    scope,
                    fmt_opt(v, 3),
                    v.is_some_and(|v| v <= 0.5),
                );
            }
        };
    for b in &table3 {
        if let Some(c) = clip_of(&clips, &b.clip, b.seed) {
            mask_targets(
                &b.clip,
                b.seed,
                c,
                b.clip.starts_with("occlusion"),
                b.clip == "crossing",
            );
        }
    }
    // Table 4.
    let mut table4 = Vec::new();
    if let Some(conds) = &plan.conditions {
        for (cond, p) in conds {
            for &s in &seeds {
                let Some(c) = clip_of(&clips, p, s) else {
                    continue;
                };
                let Some(r) = c.run(&dkey) else {
                    continue;
                };
                let occluded = p.starts_with("occlusion");
                mask_targets(p, s, c, occluded, p == "crossing");
                table4.push(ConditionRow {
                    condition: cond.clone(),
                    preset: p.clone(),
                    seed: s,
                    scores: MethodRow::of("line (default)", r),
                    recovery_frames: r
                        .conductors
                        .iter()
                        .flat_map(|k| k.recovery_frames.iter().copied())
                        .collect(),
                });
            }
        }
    }
    // Parameters.
    let mut params = Vec::new();
    if let Some(presets) = &plan.params {
        for p in presets {
            for &s in &seeds {
                let Some(c) = clip_of(&clips, p, s) else {
                    continue;
                };
                let rows = param_rows(p, c, &dkey);
                for row in &rows {
                    let scope = format!("{p} seed {s} {}", row.what);
                    if p.starts_with("table5-") {
                        if let Some(a) = &row.amplitude_m {
                            check(
                                "amplitude error <= 0.1 m (table5-15/30/45)",
                                scope.clone(),
                                fmt_opt(a.error, 3),
                                a.error.is_some_and(|e| e.abs() <= 0.1),
                            );
                        }
                        if let Some(f) = &row.frequency_hz {
                            check(
                                "frequency error <= 0.02 Hz (table5-15/30/45)",
                                scope.clone(),
                                fmt_opt(f.error, 4),
                                f.error.is_some_and(|e| e.abs() <= 0.02),
                            );
                        }
                    }
                    if ["huaian", "lianyungang", "suqian"].contains(&p.as_str()) {
                        if let Some(a) = &row.amplitude_m {
                            check(
                                "amplitude within 5 % (huaian, lianyungang, suqian)",
                                scope.clone(),
                                fmt_opt(a.rel_error.map(|r| 100.0 * r), 1) + " %",
                                a.rel_error.is_some_and(|e| e <= 0.05),
                            );
                        }
                        if let Some(sp) = &row.min_spacing_m {
                            check(
                                "spacing within 5 % (huaian, lianyungang, suqian)",
                                scope.clone(),
                                fmt_opt(sp.rel_error.map(|r| 100.0 * r), 1) + " %",
                                sp.rel_error.is_some_and(|e| e <= 0.05),
                            );
                        }
                    }
                }
                params.extend(rows);
            }
        }
    }
    // Prompt accuracy, over every preset clip (once per clip).
    let mut prompt = Vec::new();
    let mut all = PromptAccuracy::default();
    for c in &clips {
        if let Some(a) = &c.prompt {
            all.merge(a);
            prompt.push(PromptRow {
                clip: c.clip.name(),
                seed: c.seed,
                accuracy: a.clone(),
            });
        }
    }
    if all.taps > 0 && plan.ablation.is_none() {
        let v = all.share().unwrap_or(0.0);
        check(
            "prompt accuracy >= 98 % (taps up to 20 px off)",
            format!("{} taps on {} clips", all.taps, prompt.len()),
            format!("{:.1} %", 100.0 * v),
            v >= 0.98,
        );
    }
    // Captures.
    let mut captures = Vec::new();
    let mut capture_params = Vec::new();
    if let Some((dirs, methods)) = &plan.captures {
        for dir in dirs {
            let Some(c) = clips
                .iter()
                .find(|c| matches!(&c.clip, ClipSpec::Capture { dir: d } if d == dir))
            else {
                continue;
            };
            captures.push(MethodsBlock {
                clip: dir.display().to_string(),
                seed: c.seed,
                frames: c.analysed_frames,
                conductors: c.runs.first().map_or(0, |r| r.conductors.len()),
                rows: methods
                    .iter()
                    .filter_map(|m| c.run(&m.key()).map(|r| MethodRow::of(&m.name, r)))
                    .collect(),
            });
            capture_params.extend(param_rows(&dir.display().to_string(), c, &dkey));
        }
    }
    // Ablation.
    let mut ablation = Vec::new();
    if let Some((presets, rows)) = &plan.ablation {
        for p in presets {
            let runs: Vec<&ClipEval> = seeds
                .iter()
                .filter_map(|&s| clip_of(&clips, p, s))
                .collect();
            if runs.is_empty() {
                continue;
            }
            let table_rows: Vec<AblationRow> = rows
                .iter()
                .map(|v| {
                    let key = v.key();
                    let rs: Vec<&super::clip::RunEval> =
                        runs.iter().filter_map(|c| c.run(&key)).collect();
                    let cs: Vec<&ConductorEval> =
                        rs.iter().flat_map(|r| r.conductors.iter()).collect();
                    let vis: usize = cs.iter().map(|x| x.visible_frames).sum();
                    let tr: usize = cs.iter().map(|x| x.tracked_visible_frames).sum();
                    AblationRow {
                        row: v.name.clone(),
                        amplitude_error_m: mean(
                            cs.iter().map(|x| x.amplitude_m.error.map(f64::abs)),
                        ),
                        amplitude_rel_error: mean(cs.iter().map(|x| x.amplitude_m.rel_error)),
                        frequency_error_hz: mean(
                            cs.iter().map(|x| x.frequency_hz.error.map(f64::abs)),
                        ),
                        not_measured: cs
                            .iter()
                            .filter(|x| x.amplitude_m.measured.is_none())
                            .count(),
                        track_success: [cs.iter().filter(|x| x.track_success).count(), cs.len()],
                        tracked: (vis > 0).then(|| tr as f64 / vis as f64),
                        iou_tolerant: mean(cs.iter().map(|x| x.iou_tolerant)),
                        jitter_px: mean(cs.iter().map(|x| x.jitter_px)),
                        errors: rs.iter().filter_map(|r| r.error.clone()).collect(),
                    }
                })
                .collect();
            let findings = ablation_findings(&table_rows);
            ablation.push(AblationBlock {
                preset: p.clone(),
                seeds: runs.iter().map(|c| c.seed).collect(),
                rows: table_rows,
                findings,
            });
        }
    }
    EvalReport {
        version: env!("CARGO_PKG_VERSION").to_string(),
        options: req.options.clone(),
        tap_miss_px: req.tap_miss_px,
        table3,
        table3_summary,
        table4,
        params,
        prompt,
        captures,
        capture_params,
        ablation,
        targets,
        failed_clips,
        clips,
    }
}

/// For each family of rows (memory N, Z threshold, K), the value with the smallest amplitude
/// error and the one with the highest tolerant IoU, against the default.
fn ablation_findings(rows: &[AblationRow]) -> Vec<String> {
    let families = [
        ("memory N = ", "memory N", "6"),
        ("Z threshold ", "Z threshold", "3"),
        (
            "K = ",
            "K",
            &*format!("{}", ContourConfig::default().groups),
        ),
    ];
    let mut out = Vec::new();
    for (prefix, name, default) in families {
        let fam: Vec<(&str, &AblationRow)> = rows
            .iter()
            .filter_map(|r| r.row.strip_prefix(prefix).map(|v| (v, r)))
            .collect();
        if fam.is_empty() {
            continue;
        }
        let best_amp = fam
            .iter()
            .filter(|(_, r)| r.amplitude_error_m.is_some())
            .min_by(|a, b| a.1.amplitude_error_m.total_cmp_opt(&b.1.amplitude_error_m));
        let best_iou = fam
            .iter()
            .filter(|(_, r)| r.iou_tolerant.is_some())
            .max_by(|a, b| a.1.iou_tolerant.total_cmp_opt(&b.1.iou_tolerant));
        let mut s = format!("{name} (default {default}):");
        if let Some((v, r)) = best_amp {
            let _ = write!(
                s,
                " smallest amplitude error at {v} ({:.3} m)",
                r.amplitude_error_m.unwrap_or(f64::NAN)
            );
        }
        if let Some((v, r)) = best_iou {
            let _ = write!(
                s,
                "; highest tolerant IoU at {v} ({:.3})",
                r.iou_tolerant.unwrap_or(f64::NAN)
            );
        }
        out.push(s);
    }
    out
}

trait CmpOpt {
    fn total_cmp_opt(&self, other: &Self) -> std::cmp::Ordering;
}

impl CmpOpt for Option<f64> {
    fn total_cmp_opt(&self, other: &Self) -> std::cmp::Ordering {
        self.unwrap_or(f64::INFINITY)
            .total_cmp(&other.unwrap_or(f64::INFINITY))
    }
}

fn pct(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |x| format!("{:.1}", 100.0 * x))
}

fn pair(a: Option<f64>, b: Option<f64>, digits: usize) -> String {
    format!("{}/{}", fmt_opt(a, digits), fmt_opt(b, digits))
}

fn method_header(out: &mut String, first: &str) {
    let _ = writeln!(
        out,
        "{:<34} {:>11} {:>11} {:>11} {:>11} {:>9} {:>9} {:>9} {:>8} {:>7}",
        first,
        "IoU raw/tol",
        "worst tol",
        "prec r/t",
        "recall r/t",
        "IDsw/500",
        "jitter px",
        "cl. px",
        "tracked%",
        "s"
    );
}

fn method_line(out: &mut String, r: &MethodRow) {
    let _ = writeln!(
        out,
        "{:<34} {:>11} {:>11} {:>11} {:>11} {:>9.1} {:>9} {:>9} {:>8} {:>7.1}{}",
        r.method,
        pair(r.iou, r.iou_tolerant, 3),
        fmt_opt(r.iou_tolerant_worst, 3),
        pair(r.precision, r.precision_tolerant, 2),
        pair(r.recall, r.recall_tolerant, 2),
        r.id_switches_per_500,
        fmt_opt(r.jitter_px, 3),
        fmt_opt(r.centreline_px, 2),
        pct(r.tracked),
        r.seconds,
        r.error
            .as_ref()
            .map(|e| format!("  (stopped: {e})"))
            .unwrap_or_default()
    );
}

fn param_cell(p: &Option<ParamError>, digits: usize) -> [String; 4] {
    match p {
        None => ["".into(), "".into(), "".into(), "".into()],
        Some(p) => [
            format!("{:.digits$}", p.truth),
            match (p.measured, p.ci95) {
                (Some(m), Some([a, b])) => format!("{m:.digits$} [{a:.digits$},{b:.digits$}]"),
                _ => "not measurable".into(),
            },
            p.error
                .map(|e| format!("{e:+.digits$} ({:.1}%)", 100.0 * p.rel_error.unwrap_or(0.0)))
                .unwrap_or_default(),
            p.covered
                .map_or("".into(), |c| if c { "yes" } else { "no" }.into()),
        ],
    }
}

fn param_table(out: &mut String, rows: &[ParamRow]) {
    let _ = writeln!(
        out,
        "{:<14} {:>4} {:<6} {:>6} {:>22} {:>16} {:>4} | {:>6} {:>24} {:>16} {:>4}",
        "preset",
        "seed",
        "what",
        "true",
        "amplitude m [95 %]",
        "error",
        "cov",
        "true",
        "frequency Hz / spacing m",
        "error",
        "cov"
    );
    for r in rows {
        let a = param_cell(&r.amplitude_m, 3);
        let f = if r.min_spacing_m.is_some() {
            param_cell(&r.min_spacing_m, 3)
        } else {
            param_cell(&r.frequency_hz, 4)
        };
        let _ = writeln!(
            out,
            "{:<14} {:>4} {:<6} {:>6} {:>22} {:>16} {:>4} | {:>6} {:>24} {:>16} {:>4}",
            r.preset, r.seed, r.what, a[0], a[1], a[2], a[3], f[0], f[1], f[2], f[3]
        );
        for (name, q) in [
            ("amplitude", &r.amplitude_m),
            ("frequency", &r.frequency_hz),
            ("spacing", &r.min_spacing_m),
        ] {
            if let Some(reason) = q.as_ref().and_then(|q| q.reason.as_ref()) {
                let _ = writeln!(out, "{:>28} {name}: {reason}", "");
            }
        }
    }
}

impl EvalReport {
    /// The tables as text, as `gallop eval` prints them.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        if !self.table3.is_empty() {
            let _ = writeln!(
                out,
                "Table 3: methods (IoU raw/1-px-tolerant, mean over conductors; 'worst tol' = the worst conductor's tolerant IoU)"
            );
            for b in &self.table3 {
                let _ = writeln!(
                    out,
                    "\n{} (seed {}), {} analysed frames, {} conductor(s)",
                    b.clip, b.seed, b.frames, b.conductors
                );
                method_header(&mut out, "method");
                for r in &b.rows {
                    method_line(&mut out, r);
                }
            }
            let _ = writeln!(out, "\nTable 3, mean over {} clip(s)", self.table3.len());
            method_header(&mut out, "method");
            for r in &self.table3_summary {
                method_line(&mut out, r);
            }
        }
        if !self.table4.is_empty() {
            let _ = writeln!(
                out,
                "\nTable 4: conditions (line backend, default settings)"
            );
            let _ = writeln!(
                out,
                "{:<20} {:<18} {:>4} {:>9} {:>9} {:>9} {:>9} {:>12} {:>9} {:>9} {:>10}",
                "condition",
                "preset",
                "seed",
                "tol IoU",
                "worst tol",
                "raw IoU",
                "worst raw",
                "success",
                "tracked%",
                "IDsw/500",
                "recovery"
            );
            for r in &self.table4 {
                let s = &r.scores;
                let rec = if r.recovery_frames.is_empty() {
                    "-".to_string()
                } else {
                    r.recovery_frames
                        .iter()
                        .map(|x| x.map_or("never".into(), |v| v.to_string()))
                        .collect::<Vec<_>>()
                        .join(",")
                };
                let _ = writeln!(
                    out,
                    "{:<20} {:<18} {:>4} {:>9} {:>9} {:>9} {:>9} {:>12} {:>9} {:>9.1} {:>10}",
                    r.condition,
                    r.preset,
                    r.seed,
                    fmt_opt(s.iou_tolerant, 3),
                    fmt_opt(s.iou_tolerant_worst, 3),
                    fmt_opt(s.iou, 3),
                    fmt_opt(s.iou_worst, 3),
                    format!(
                        "{}/{} ({:.0}%)",
                        s.track_success[0],
                        s.track_success[1],
                        100.0 * s.track_success[0] as f64 / s.track_success[1].max(1) as f64
                    ),
                    pct(s.tracked),
                    s.id_switches_per_500,
                    rec
                );
            }
        }
        if !self.params.is_empty() {
            let _ = writeln!(
                out,
                "\nParameters against the truth (line backend; error = measured - true; cov = the 95 % interval holds the truth)"
            );
            param_table(&mut out, &self.params);
        }
        if !self.prompt.is_empty() {
            let _ = writeln!(
                out,
                "\nPrompt accuracy: P_center within {} px of the true centreline, taps 0-{} px off along the normal",
                self.options.prompt_within_px, self.options.prompt_max_miss_px
            );
            let bands = self.prompt[0].accuracy.bands.clone();
            let mut head = format!("{:<20} {:>4} {:>6} {:>8}", "clip", "seed", "taps", "hit %");
            for b in &bands {
                let _ = write!(head, " {:>9}", format!("{:.0}-{:.0}px", b.lo_px, b.hi_px));
            }
            let _ = writeln!(out, "{head}");
            let mut all = PromptAccuracy::default();
            for r in &self.prompt {
                all.merge(&r.accuracy);
                prompt_line(&mut out, &r.clip, &r.seed.to_string(), &r.accuracy);
            }
            prompt_line(&mut out, "all", "", &all);
            for m in all.misses.iter().take(8) {
                let _ = writeln!(
                    out,
                    "  miss: conductor {} tap ({:.1}, {:.1}) {:+.1} px off -> {}",
                    m.conductor,
                    m.tap_px[0],
                    m.tap_px[1],
                    m.miss_px,
                    match (&m.centre_px, &m.error) {
                        (Some(c), _) => format!(
                            "P_center ({:.1}, {:.1}), {:.1} px from the truth",
                            c[0], c[1], m.distance_px
                        ),
                        (None, Some(e)) => format!("refused: {e}"),
                        (None, None) => "refused".into(),
                    }
                );
            }
        }
        if !self.captures.is_empty() {
            let _ = writeln!(out, "\nCaptures");
            for b in &self.captures {
                let _ = writeln!(
                    out,
                    "\n{} (seed {}), {} analysed frames, {} conductor(s)",
                    b.clip, b.seed, b.frames, b.conductors
                );
                method_header(&mut out, "method");
                for r in &b.rows {
                    method_line(&mut out, r);
                }
            }
            if !self.capture_params.is_empty() {
                let _ = writeln!(out);
                param_table(&mut out, &self.capture_params);
            }
        }
        for b in &self.ablation {
            let _ = writeln!(
                out,
                "\nAblation on {} (seeds {:?}; amplitude error = mean |measured - true| over conductors)",
                b.preset, b.seeds
            );
            let _ = writeln!(
                out,
                "{:<40} {:>10} {:>8} {:>10} {:>10} {:>9} {:>9} {:>9}",
                "row",
                "amp err m",
                "amp err%",
                "freq err",
                "success",
                "tracked%",
                "tol IoU",
                "jitter"
            );
            for r in &b.rows {
                let _ = writeln!(
                    out,
                    "{:<40} {:>10} {:>8} {:>10} {:>10} {:>9} {:>9} {:>9}{}{}",
                    r.row,
                    fmt_opt(r.amplitude_error_m, 3),
                    fmt_opt(r.amplitude_rel_error.map(|x| 100.0 * x), 1),
                    fmt_opt(r.frequency_error_hz, 4),
                    format!("{}/{}", r.track_success[0], r.track_success[1]),
                    pct(r.tracked),
                    fmt_opt(r.iou_tolerant, 3),
                    fmt_opt(r.jitter_px, 3),
                    if r.not_measured > 0 {
                        format!("  ({} not measurable)", r.not_measured)
                    } else {
                        String::new()
                    },
                    if r.errors.is_empty() {
                        String::new()
                    } else {
                        format!("  (stopped: {})", r.errors.join("; "))
                    }
                );
            }
            for f in &b.findings {
                let _ = writeln!(out, "  {f}");
            }
        }
        if !self.targets.is_empty() {
            let pass = self.targets.iter().filter(|t| t.pass).count();
            let _ = writeln!(
                out,
                "\nTargets (issue 4): {pass} of {} checks pass",
                self.targets.len()
            );
            for t in &self.targets {
                let _ = writeln!(
                    out,
                    "  {}  {:<52} {:<42} {}",
                    if t.pass { "PASS" } else { "FAIL" },
                    t.target,
                    t.scope,
                    t.value
                );
            }
        }
        let failures = self.failure_cases();
        if !failures.is_empty() {
            let _ = writeln!(out, "\nFailing cases (default backend)");
            for f in failures {
                let _ = writeln!(out, "  {f}");
            }
        }
        for f in &self.failed_clips {
            let _ = writeln!(out, "\nclip not evaluated: {f}");
        }
        out
    }

    /// Concrete failures of the default backend: lost frames and frames on another conductor,
    /// per clip and conductor, as frame ranges.
    pub fn failure_cases(&self) -> Vec<String> {
        let mut out = Vec::new();
        for c in &self.clips {
            for r in c
                .runs
                .iter()
                .filter(|r| r.variant == "line (default)" || r.variant == "default")
            {
                for k in &r.conductors {
                    let ranges = |v: &[[usize; 2]]| {
                        v.iter()
                            .map(|r| format!("{}-{}", r[0], r[1]))
                            .collect::<Vec<_>>()
                            .join(", ")
                    };
                    if !k.lost_ranges.is_empty() {
                        out.push(format!(
                            "{} seed {}: conductor {} ({}) lost while visible on {} of {} analysed frames, video frames {}",
                            c.clip.name(),
                            c.seed,
                            k.conductor,
                            k.label,
                            k.visible_frames - k.tracked_visible_frames,
                            k.visible_frames,
                            ranges(&k.lost_ranges)
                        ));
                    }
                    if !k.other_ranges.is_empty() {
                        out.push(format!(
                            "{} seed {}: conductor {} ({}) followed another conductor on {} frames, video frames {} ({} ID switches)",
                            c.clip.name(),
                            c.seed,
                            k.conductor,
                            k.label,
                            k.frames_on_other,
                            ranges(&k.other_ranges),
                            k.id_switches
                        ));
                    }
                }
                if let Some(e) = &r.error {
                    out.push(format!(
                        "{} seed {}: run stopped: {e}",
                        c.clip.name(),
                        c.seed
                    ));
                }
            }
        }
        out
    }
}

fn prompt_line(out: &mut String, clip: &str, seed: &str, a: &PromptAccuracy) {
    let mut line = format!(
        "{:<20} {:>4} {:>6} {:>8}",
        clip,
        seed,
        a.taps,
        pct(a.share())
    );
    for b in &a.bands {
        let _ = write!(
            line,
            " {:>9}",
            pct((b.taps > 0).then(|| b.hits as f64 / b.taps as f64))
        );
    }
    let _ = writeln!(out, "{line}");
}
