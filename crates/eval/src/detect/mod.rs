//! `gallop eval --detect`: the automatic detector (`gallop_detect`, issue 16) scored against
//! the simulator's truth on every preset (or the ones asked for, or simulator captures).
//!
//! Per scene only frame 0 and the next `DEFAULT_MOTION_FRAMES` analysed frames are needed, so
//! a preset is simulated as a short clip (just long enough), its frames come through the same
//! source as every eval clip ([`OpenClip`]: rendered in memory, or for a video preset encoded
//! by ffmpeg and read back), and the detector runs exactly as `gallop detect` runs it, timed on
//! its own (reading and rendering the frames are not detection). Scenes run one after the
//! other, so that one scene's time is not another's load. The scoring is in [`score`].

pub mod score;
mod text;

use crate::error::{EvalError, RequestError};
use crate::source::{ClipSpec, OpenClip};
use crate::tables::TargetCheck;
use gallop_capture::truth::Truth;
use gallop_detect::{DetectConfig, Detections, DEFAULT_MOTION_FRAMES};
use gallop_pipeline::analysed;
use score::{score_scene, SceneScore, TruthLine};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// What `gallop eval --detect` is asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectRequest {
    /// Presets (`None`: every simulator preset, unless captures are given).
    pub presets: Option<Vec<String>>,
    /// Seeds 1..=K per preset.
    pub seeds: u64,
    /// Simulator capture folders (with truth.json) scored as well.
    pub captures: Vec<PathBuf>,
    /// Frames per second analysed (which frames are the motion frames).
    pub analysis_fps: f64,
}

/// One scene's row.
#[derive(Debug, Clone, Serialize)]
pub struct DetectRow {
    /// The scene: its preset name or its folder.
    pub scene: String,
    /// Its seed.
    pub seed: u64,
    /// Image width and height, px.
    pub image_size: [u32; 2],
    /// Motion frames the detector looked at.
    pub motion_frames: usize,
    /// The detector's time on this scene, seconds (frames in memory already).
    pub detect_s: f64,
    /// The score.
    pub score: SceneScore,
    /// Every detection, in the detector's order.
    pub found: Vec<Found>,
}

/// One detection, as the JSON lists it.
#[derive(Debug, Clone, Serialize)]
pub struct Found {
    /// Its name (A, B, G, x1...).
    pub name: String,
    /// Its label.
    pub label: gallop_detect::Label,
    /// Where it would be tapped, px.
    pub tap_px: [f64; 2],
    /// Its width, px.
    pub width_px: f64,
    /// Why it got its label.
    pub reason: String,
    /// Its ink (darkness across it relative to the sky's), px.
    pub ink: f64,
    /// Its motion over the motion frames, px (peak to peak).
    pub motion_px: f64,
    /// The scene id of the true conductor it matches, if any.
    pub matches: Option<usize>,
}

/// Everything `gallop eval --detect` found.
#[derive(Debug, Clone, Serialize)]
pub struct DetectReport {
    /// One row per scene.
    pub rows: Vec<DetectRow>,
    /// Scenes that could not be evaluated, with the reason.
    pub failed: Vec<(String, String)>,
    /// The targets.
    pub targets: Vec<TargetCheck>,
}

/// Progress of [`evaluate_detect`]: a scene done (index from 1, of all), or failed.
pub type DetectProgress<'a> = &'a (dyn Fn(usize, usize, &str, Result<&DetectRow, &str>) + Sync);

/// The scenes of a request, checked.
fn scenes(req: &DetectRequest) -> Result<Vec<ClipSpec>, EvalError> {
    if req.seeds == 0 {
        return Err(RequestError::NoSeeds.into());
    }
    let presets: Vec<String> = match &req.presets {
        Some(p) if p.is_empty() => return Err(RequestError::NoPresets.into()),
        Some(p) => p.clone(),
        None if req.captures.is_empty() => gallop_sim::preset_names()
            .iter()
            .map(|s| s.to_string())
            .collect(),
        None => Vec::new(),
    };
    crate::plan::check_presets(&presets)?;
    let frames = clip_frames(DEFAULT_MOTION_FRAMES, req.analysis_fps);
    let mut out: Vec<ClipSpec> = presets
        .iter()
        .flat_map(|name| {
            (1..=req.seeds).map(move |seed| ClipSpec::Preset {
                name: name.clone(),
                seed,
                frames: Some(frames),
                sets: Vec::new(),
            })
        })
        .collect();
    out.extend(
        req.captures
            .iter()
            .map(|dir| ClipSpec::Capture { dir: dir.clone() }),
    );
    Ok(out)
}

/// Video frames a short clip needs to hold frame 0 and `motion` more analysed frames at 25
/// fps (every preset's rate), with room for the frames a video preset drops.
fn clip_frames(motion: usize, analysis_fps: f64) -> usize {
    let mut n = 0usize;
    let mut kept = 0usize;
    while kept < motion + 1 {
        kept += usize::from(analysed(n, 25.0, analysis_fps));
        n += 1;
    }
    n + n / 4 + 2
}

/// Runs the detector on every scene of `req` and scores it.
pub fn evaluate_detect(
    req: &DetectRequest,
    progress: DetectProgress<'_>,
) -> Result<DetectReport, EvalError> {
    let specs = scenes(req)?;
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    for (k, spec) in specs.iter().enumerate() {
        match detect_scene(spec, req.analysis_fps) {
            Ok(row) => {
                progress(k + 1, specs.len(), &spec.to_string(), Ok(&row));
                rows.push(row);
            }
            Err(e) => {
                let why = e.to_string();
                progress(k + 1, specs.len(), &spec.to_string(), Err(&why));
                failed.push((spec.to_string(), why));
            }
        }
    }
    let targets = targets(&rows);
    Ok(DetectReport {
        rows,
        failed,
        targets,
    })
}

/// One scene: its frames, the detector, the score.
pub fn detect_scene(spec: &ClipSpec, analysis_fps: f64) -> Result<DetectRow, EvalError> {
    let clip = OpenClip::open(spec)?;
    let mut frames = Vec::with_capacity(DEFAULT_MOTION_FRAMES + 1);
    for f in clip.frames(analysis_fps)?.take(DEFAULT_MOTION_FRAMES + 1) {
        let (f, _) = f?;
        f.luma();
        frames.push(f);
    }
    let Some(first) = frames.first() else {
        return Err(crate::error::TruthError::NoFrames.into());
    };
    let (w, h) = (first.width(), first.height());
    let motion: Vec<&gallop_capture::LumaImage> = frames[1..].iter().map(|f| f.luma()).collect();
    let t0 = Instant::now();
    let found = gallop_detect::detect(first.luma(), &motion, &DetectConfig::default())
        .map_err(|e| EvalError::Detect(e.to_string()))?;
    let detect_s = t0.elapsed().as_secs_f64();
    let truth = truth_lines(&clip.truth, [w, h])?;
    let (seed, scene) = match spec {
        ClipSpec::Preset { name, seed, .. } => (*seed, name.clone()),
        ClipSpec::Capture { dir } => (clip.truth.seed, dir.display().to_string()),
    };
    Ok(row(scene, seed, &found, detect_s, &truth))
}

fn row(
    scene: String,
    seed: u64,
    found: &Detections,
    detect_s: f64,
    truth: &[TruthLine],
) -> DetectRow {
    let score = score_scene(truth, found);
    DetectRow {
        scene,
        seed,
        image_size: found.image_size,
        motion_frames: found.motion_frames,
        detect_s,
        found: found
            .conductors
            .iter()
            .zip(&score.matched)
            .map(|(d, m)| Found {
                name: d.name.clone(),
                label: d.label,
                tap_px: d.tap_px,
                width_px: d.width_px,
                reason: d.reason.clone(),
                ink: d.features.ink,
                motion_px: d.features.motion.range_px,
                matches: *m,
            })
            .collect(),
        score,
    }
}

/// The truth's frame-0 conductors, each with the points of its centreline inside the image.
pub fn truth_lines(truth: &Truth, [w, h]: [u32; 2]) -> Result<Vec<TruthLine>, EvalError> {
    let lines = crate::operator::frame0_lines(truth)?;
    Ok(truth
        .conductors
        .iter()
        .map(|c| {
            let mut points: Vec<[f64; 2]> = lines
                .get(c.id)
                .map(|l| l.points_px.clone())
                .unwrap_or_default()
                .into_iter()
                .filter(|p| {
                    p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= w as f64 - 1.0 && p[1] <= h as f64 - 1.0
                })
                .collect();
            points.sort_by(|a, b| a[0].total_cmp(&b[0]));
            TruthLine {
                id: c.id,
                label: c.label.clone(),
                ground_wire: c.ground_wire,
                points_px: points,
            }
        })
        .collect())
}

/// The targets over the rows.
fn targets(rows: &[DetectRow]) -> Vec<TargetCheck> {
    let phases: usize = rows.iter().map(|r| r.score.phases).sum();
    let found: usize = rows.iter().map(|r| r.score.found).sum();
    let false_n: usize = rows.iter().map(|r| r.score.false_conductors.len()).sum();
    let misordered: usize = rows.iter().map(|r| r.score.misordered).sum();
    let scenes = rows.len();
    let scope = format!("{scenes} scene(s)");
    let recall = if phases > 0 {
        found as f64 / phases as f64
    } else {
        f64::NAN
    };
    let per20 = 20.0 * false_n as f64 / scenes.max(1) as f64;
    let hd: Vec<f64> = rows
        .iter()
        .filter(|r| r.image_size == [1280, 720] && r.motion_frames == DEFAULT_MOTION_FRAMES)
        .map(|r| r.detect_s)
        .collect();
    let worst = hd.iter().copied().fold(f64::NAN, f64::max);
    vec![
        TargetCheck {
            target: ">= 99 % of phase conductors found".into(),
            scope: scope.clone(),
            value: format!("{found} of {phases} ({:.1} %)", 100.0 * recall),
            pass: phases > 0 && recall >= 0.99,
        },
        TargetCheck {
            target: "<= 1 false conductor per 20 scenes".into(),
            scope: scope.clone(),
            value: format!("{false_n} false ({per20:.2} per 20 scenes)"),
            pass: scenes > 0 && per20 <= 1.0,
        },
        TargetCheck {
            target: "0 mis-ordered names".into(),
            scope,
            value: format!("{misordered} mis-ordered"),
            pass: scenes > 0 && misordered == 0,
        },
        TargetCheck {
            target: format!("detection < 1 s at 720p, {DEFAULT_MOTION_FRAMES} motion frames"),
            scope: format!("{} 1280x720 scene(s)", hd.len()),
            value: if hd.is_empty() {
                "no 1280x720 scene with 25 motion frames: not checked".into()
            } else {
                format!("slowest {worst:.2} s")
            },
            pass: !hd.is_empty() && worst < 1.0,
        },
    ]
}

impl DetectReport {
    /// Whether every target is met and every scene was evaluated.
    pub fn passes(&self) -> bool {
        self.failed.is_empty() && self.targets.iter().all(|t| t.pass)
    }
}
