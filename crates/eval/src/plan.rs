//! The evaluation plan: which clips, which variants, for Table 3 (methods), Table 4
//! (conditions), the parameter table, the capture table and the ablation (Tables 7 and 8).

use crate::clip::{Backend, ClipJob, MakeFactory, Variant};
use crate::error::{EvalError, RequestError};
use crate::operator::TapError;
use crate::options::EvalOptions;
use crate::source::ClipSpec;
use gallop_contour::ContourConfig;
use gallop_geometry::Mapping;
use gallop_pipeline::RunConfig;
use gallop_segment::{HoughConfig, LineConfig};
use std::collections::BTreeMap;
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
/// occlusion presets add their occluder to, and the video presets record through ffmpeg (a
/// real encode and decode; see `source`).
pub const CONDITIONS: &[(&str, &str)] = &[
    ("none", "lianyungang"),
    ("occlusion 10 %", "occlusion-10"),
    ("occlusion 20 %", "occlusion-20"),
    ("occlusion 30 %", "occlusion-30"),
    ("crossing", "crossing"),
    ("rapid deformation", "rapid-deformation"),
    ("close range", "close-range"),
    ("close range, snow", "close-range-snow"),
    ("H.264 2 Mbit/s", "h264-2mbps"),
    ("H.265 4 Mbit/s", "h265-4mbps"),
    ("dropped frames", "dropped-frames"),
    ("duplicated frames", "duplicated-frames"),
    ("variable frame rate", "vfr"),
    // issue 13: wide conductors and fittings
    ("wide, telephoto", "wide-telephoto"),
    ("wide, fittings", "wide-fittings"),
    ("bright wire", "bright-wire"),
];
/// The parameter table's presets (the end-to-end targets).
pub const PARAM_PRESETS: &[&str] = &[
    "table5-15",
    "table5-30",
    "table5-45",
    "huaian",
    "lianyungang",
    "suqian",
    "tripod-shake",
    // Issue 13: shake, against the same scene filmed still, and shake with nothing to
    // measure it on.
    "shake-still",
    "shake-0.05",
    "shake-0.1",
    "shake-0.2",
    "shake-clear-sky",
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
    /// Run only the parameter table (the default variant) and check its intervals'
    /// coverage per preset and quantity.
    pub intervals: bool,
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
            .field("intervals", &self.intervals)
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
            intervals: false,
            extra_methods: Vec::new(),
            base: RunConfig::default(),
            tap_miss_px: DEFAULT_TAP_MISS_PX,
            options: EvalOptions::default(),
        }
    }
}

/// The default line backend with the request's settings.
pub(crate) fn default_variant(req: &EvalRequest) -> Variant {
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
    let sets = if req.intervals {
        instrument_error_sets()
    } else {
        Vec::new()
    };
    let mut jobs = Vec::new();
    for name in names {
        for seed in 1..=req.seeds.max(1) {
            jobs.push(ClipJob {
                clip: ClipSpec::Preset {
                    name: name.clone(),
                    seed,
                    frames: req.frames,
                    sets: sets.clone(),
                },
                variants: variants.to_vec(),
            });
        }
    }
    jobs
}

/// The `--set`s that give a simulated recording the instrument errors the measurement allows
/// for (`NoiseModel::default()`), drawn per seed: the camera clock's rate error, the laser's
/// accuracy-class bias, the gimbal's mounting biases and the span azimuth's survey error. The
/// simulator leaves all of them exact or fixed unless told, which keeps every other table free
/// of them; a coverage trial without them would find the intervals wide for the wrong reason
/// (they are sized for errors the clips do not have).
pub fn instrument_error_sets() -> Vec<String> {
    let noise = gallop_signal::uncertainty::NoiseModel::default();
    vec![
        format!("recording.clock_sigma_ppm={}", noise.clock_ppm),
        format!("sensors.range_bias_sigma_m={}", noise.range_bias_sigma_m),
        // The drawn mounting biases replace the scene's fixed ones.
        "sensors.pitch_bias_deg=0".to_string(),
        "sensors.yaw_bias_deg=0".to_string(),
        format!(
            "sensors.angle_bias_sigma_deg={}",
            noise.angle_bias_sigma_deg
        ),
        format!(
            "sensors.span_azimuth_survey_sigma_deg={}",
            noise.span_azimuth_sigma_deg
        ),
    ]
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
pub(crate) fn check_presets(names: &[String]) -> Result<(), EvalError> {
    let known = gallop_sim::preset_names();
    for n in names {
        if !known.contains(&n.as_str()) {
            return Err(RequestError::UnknownPreset {
                name: n.clone(),
                known: known.to_vec(),
            }
            .into());
        }
    }
    Ok(())
}

impl Plan {
    /// The plan for a request.
    pub fn new(req: &EvalRequest) -> Result<Self, EvalError> {
        if let Some(p) = &req.presets {
            if p.is_empty() {
                return Err(RequestError::NoPresets.into());
            }
            check_presets(p)?;
        }
        if req.seeds == 0 {
            return Err(RequestError::NoSeeds.into());
        }
        if let Some(f) = req.frames {
            if f < 2 {
                return Err(RequestError::TooFewFrames { frames: f }.into());
            }
        }
        if !(req.tap_miss_px.is_finite() && req.tap_miss_px >= 0.0) {
            return Err(RequestError::BadTapMiss {
                px: req.tap_miss_px,
            }
            .into());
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
        let preset_only = [(req.ablation, "--ablation"), (req.intervals, "--intervals")];
        if let (Some((_, option)), Some(first)) =
            (preset_only.iter().find(|(on, _)| *on), req.captures.first())
        {
            return Err(RequestError::CapturesNotScored {
                option,
                first: first.display().to_string(),
            }
            .into());
        }
        if req.ablation {
            let presets = req.presets.clone().unwrap_or_else(|| own(ABLATION_PRESETS));
            let rows = ablation_variants(req);
            jobs.extend(preset_jobs(&presets, req, &rows));
            plan.ablation = Some((presets, rows));
        } else if req.intervals {
            let params = req.presets.clone().unwrap_or_else(|| own(PARAM_PRESETS));
            jobs.extend(preset_jobs(&params, req, std::slice::from_ref(&d)));
            plan.params = Some(params);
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
