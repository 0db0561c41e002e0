//! Pieces several subcommands share: point parsing, the segmenter choice, run settings.

use anyhow::{bail, Context};
use clap::ValueEnum;
use gallop_capture::CaptureMeta;
use gallop_geometry::{Mapping, PlaneSpec};
use gallop_pipeline::{RunConfig, Taps, DEFAULT_ANALYSIS_FPS};
use gallop_report::report::AlarmThresholds;
use gallop_segment::SegmenterFactory;
use gallop_segment::{LineConfig, LineFactory};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Parses `u,v` (pixels) from the command line.
pub fn parse_point(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [u, v] = parts.as_slice() else {
        return Err(format!(
            "`{s}` is not a point: write it as u,v in pixels, e.g. 640,360"
        ));
    };
    let num = |x: &str| {
        x.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{x}` in `{s}` is not a finite number of pixels"))
    };
    Ok([num(u)?, num(v)?])
}

/// Segmentation backends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmenterKind {
    /// The weight-free thin-line tracker (default; runs anywhere).
    Line,
    /// SAM2 with an official checkpoint (`--checkpoint`).
    Sam2,
}

/// How the conductors' vertical planes are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arrangement {
    /// Phases one above the other: all in the laser conductor's plane.
    Vertical,
    /// Phases side by side, `--phase-spacing-m` apart, listed nearest to farthest.
    Horizontal,
}

/// Options shared by `measure`, `demo` and `eval` for stages 1-4.
#[derive(Debug, Clone, clap::Args, Serialize)]
pub struct PipelineArgs {
    /// Segmentation backend.
    #[arg(long, value_enum, default_value_t = SegmenterKind::Line)]
    pub segmenter: SegmenterKind,
    /// SAM2 checkpoint (`sam2.1_hiera_*.pt` or `.safetensors`), for `--segmenter sam2`.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// SAM2 config YAML (official format); default: recognised from the checkpoint.
    #[arg(long, value_name = "FILE")]
    pub sam2_config: Option<PathBuf>,
    /// Pixel-to-metre mapping: pixel, ipm-elt or span-plane.
    #[arg(long, default_value = "span-plane", value_parser = parse_mapping)]
    #[serde(serialize_with = "ser_mapping")]
    pub mapping: Mapping,
    /// Frames per second analysed (the paper uses 10-15 of 25).
    #[arg(long, default_value_t = DEFAULT_ANALYSIS_FPS)]
    pub analysis_fps: f64,
    /// Memory of the line tracker: the anchor frame plus this many recent frames (at least 1).
    #[arg(long, default_value_t = 6)]
    pub memory: usize,
    /// Which tapped conductor (0-based, click order) the laser rangefinder is aimed at.
    #[arg(long, default_value_t = 0)]
    pub laser_conductor: usize,
    /// How the conductors' planes lie.
    #[arg(long, value_enum, default_value_t = Arrangement::Vertical)]
    pub arrangement: Arrangement,
    /// Distance between adjacent phases' planes for `--arrangement horizontal`, metres.
    #[arg(long)]
    pub phase_spacing_m: Option<f64>,
    /// Each conductor's plane offset from the laser conductor's plane, metres across the span
    /// (+ = farther from the camera), one per tap in click order, e.g. `-10.2,0,10.2` (from the
    /// line's design drawings). Overrides --arrangement.
    #[arg(
        long,
        value_name = "M,M,...",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub plane_offsets_m: Vec<f64>,
    /// Ignore `span_azimuth_deg` of capture.json and estimate the span from the vanishing point.
    #[arg(long)]
    pub ignore_span_azimuth: bool,
    /// Do not measure and remove camera shake on the static background (for a background that
    /// moves by itself, e.g. fast-drifting cloud filling the view; the report then says the
    /// stabilisation was off).
    #[arg(long)]
    pub no_stabilise: bool,
    /// Largest minor/major axis ratio of the galloping orbits (0 = purely vertical motion):
    /// one camera does not see their across-span motion, which it reads as height, and the
    /// amplitude and spacing intervals allow for what orbits up to this ratio can do.
    // Hyphen values allowed: a negative ratio is refused naming the flag, not taken for one.
    #[arg(
        long,
        allow_hyphen_values = true,
        default_value_t = gallop_signal::uncertainty::NoiseModel::default().unobserved_orbit_axis_ratio
    )]
    pub orbit_axis_ratio: f64,
    /// Monte-Carlo replicates for the 95 % intervals.
    #[arg(long, default_value_t = 200)]
    pub monte_carlo: usize,
    /// Seed of the Monte Carlo.
    #[arg(long, default_value_t = 1)]
    pub mc_seed: u64,
}

fn parse_mapping(s: &str) -> Result<Mapping, String> {
    s.parse()
}

fn ser_mapping<S: serde::Serializer>(m: &Mapping, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(m.name())
}

impl PipelineArgs {
    /// The segmenter factory these options ask for.
    pub fn factory(&self) -> anyhow::Result<Box<dyn SegmenterFactory>> {
        match self.segmenter {
            SegmenterKind::Line => {
                // LineConfig's own message speaks of its `memory` field, which no flag sets.
                if self.memory == 0 {
                    bail!(
                        "--memory 0: the line tracker remembers the anchor frame plus at least 1 recent frame; pass --memory 1 or more (the default is 6)"
                    );
                }
                let cfg = LineConfig {
                    memory_frames: self.memory,
                    ..LineConfig::default()
                };
                cfg.validate()?;
                Ok(Box::new(LineFactory::new(cfg)))
            }
            SegmenterKind::Sam2 => {
                let Some(ck) = &self.checkpoint else {
                    bail!("--segmenter sam2 needs --checkpoint FILE (an official sam2.1_hiera_*.pt); no weights ship with gallop");
                };
                let f = match &self.sam2_config {
                    Some(cfg) => {
                        let c = gallop_sam2::Sam2Config::from_yaml_file(cfg)?;
                        gallop_sam2::Sam2Factory::from_checkpoint(ck, &c)?
                    }
                    None => gallop_sam2::Sam2Factory::from_official_checkpoint(ck)?,
                };
                Ok(Box::new(f))
            }
        }
    }

    /// The run settings for `conductors` tapped conductors and a capture's span azimuth.
    pub fn run_config(
        &self,
        conductors: usize,
        span_azimuth_deg: Option<f64>,
    ) -> anyhow::Result<RunConfig> {
        if self.segmenter == SegmenterKind::Line && self.checkpoint.is_some() {
            bail!("--checkpoint is for --segmenter sam2");
        }
        let mut cfg = RunConfig {
            analysis_fps: self.analysis_fps,
            ..RunConfig::default()
        };
        cfg.stabilise.enabled = !self.no_stabilise;
        let g = &mut cfg.measure.geometry;
        g.mapping = self.mapping;
        g.laser_conductor = self.laser_conductor;
        g.span_azimuth_deg = if self.ignore_span_azimuth {
            None
        } else {
            span_azimuth_deg
        };
        g.planes = if !self.plane_offsets_m.is_empty() {
            self.offsets_planes(conductors)?
        } else {
            self.arrangement_planes(conductors)?
        };
        let r = self.orbit_axis_ratio;
        if !(0.0..=1.0).contains(&r) {
            bail!("--orbit-axis-ratio {r}: must be from 0 (purely vertical motion) to 1 (a circular orbit), the orbit's minor over its major axis");
        }
        cfg.measure.noise.unobserved_orbit_axis_ratio = r;
        cfg.measure.monte_carlo = self.monte_carlo;
        cfg.measure.seed = self.mc_seed;
        Ok(cfg)
    }

    fn offsets_planes(&self, conductors: usize) -> anyhow::Result<Vec<PlaneSpec>> {
        let o = &self.plane_offsets_m;
        if o.len() != conductors {
            bail!(
                "--plane-offsets-m has {} value(s) but {conductors} conductor(s) were tapped",
                o.len()
            );
        }
        if let Some(v) = o.iter().find(|v| !v.is_finite()) {
            bail!("--plane-offsets-m holds {v}, not a finite number of metres");
        }
        let laser = o.get(self.laser_conductor).copied().unwrap_or(0.0);
        if laser != 0.0 {
            bail!(
                "--plane-offsets-m gives the laser conductor (tap {}) an offset of {laser} m; it must be 0 (offsets are from its plane)",
                self.laser_conductor
            );
        }
        Ok(PlaneSpec::from_offsets(o, self.laser_conductor))
    }

    fn arrangement_planes(&self, conductors: usize) -> anyhow::Result<Vec<PlaneSpec>> {
        Ok(match (self.arrangement, self.phase_spacing_m) {
            (Arrangement::Vertical, None) => {
                PlaneSpec::vertical_arrangement(conductors, self.laser_conductor)
            }
            (Arrangement::Vertical, Some(_)) => {
                bail!("--phase-spacing-m goes with --arrangement horizontal")
            }
            (Arrangement::Horizontal, Some(s)) if s.is_finite() && s > 0.0 => {
                PlaneSpec::horizontal_arrangement(conductors, self.laser_conductor, s)
            }
            (Arrangement::Horizontal, Some(s)) => {
                bail!("--phase-spacing-m = {s} must be a number > 0")
            }
            (Arrangement::Horizontal, None) => bail!(
                "--arrangement horizontal needs --phase-spacing-m: a single camera cannot see how far apart side-by-side phases are"
            ),
        })
    }
}

/// What `measure` and `monitor` share: the operator's taps, names, alarms, calibration and
/// the settings of stages 1-4.
#[derive(Debug, Clone, clap::Args, Serialize)]
pub struct JobArgs {
    /// A tap on a conductor on frame 0, `u,v` in pixels; one per conductor, in order.
    // Hyphen values allowed: `--click -5,-5` is a (bad) tap to be refused by stage 1 naming
    // it, not an unknown flag `-5`.
    #[arg(
        long = "click",
        value_name = "U,V",
        value_parser = parse_point,
        required_unless_present = "auto",
        allow_hyphen_values = true
    )]
    pub clicks: Vec<[f64; 2]>,
    /// Measure every phase conductor `gallop detect` finds on frame 0, as if tapped at its tap
    /// point (top down, so `--laser-conductor` and `--names` count in that order, then any
    /// --click that is not on a detected conductor). A --click within 20 px of a detected
    /// conductor selects it (no duplicate); any other --click adds a conductor (`gallop
    /// measure` only).
    // Settings are recorded in report.json; these only when they were used, so a run without
    // --auto records what it always did.
    #[arg(long)]
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub auto: bool,
    /// With --auto: drop the detected conductor whose line passes within 20 px of `u,v`
    /// (--negative stays what it was: a negative prompt on something that is not a conductor).
    #[arg(
        long = "reject",
        value_name = "U,V",
        value_parser = parse_point,
        requires = "auto",
        allow_hyphen_values = true
    )]
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rejects: Vec<[f64; 2]>,
    /// With --auto: analysed frames after frame 0 whose motion the detector looks at.
    #[arg(long, default_value_t = gallop_detect::DEFAULT_MOTION_FRAMES, value_name = "N")]
    #[serde(skip_serializing_if = "is_default_motion_frames")]
    pub motion_frames: usize,
    /// A tap on something that is not a conductor (corrects a wrong pick), `u,v`.
    #[arg(
        long = "negative",
        value_name = "U,V",
        value_parser = parse_point,
        allow_hyphen_values = true
    )]
    pub negatives: Vec<[f64; 2]>,
    /// OpenCV calibration file (YAML/XML with camera_matrix, distortion_coefficients) to use
    /// instead of capture.json's camera.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Alarm when a conductor's amplitude exceeds this, metres.
    #[arg(long)]
    pub alarm_amplitude_m: Option<f64>,
    /// Alarm when a pair's minimum spacing falls below this clearance, metres.
    #[arg(long)]
    pub alarm_spacing_m: Option<f64>,
    /// The conductors' names, one per tap in click order, e.g. `--names L1,L2,L3`
    /// (default: A, B, C, ... top down, or nearest to farthest for side-by-side phases).
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    pub names: Vec<String>,
    /// The tap (0-based, click order) that is the ground (earth) wire: named G, and not
    /// counted among the phases' letters.
    #[arg(long, value_name = "N")]
    pub ground_wire: Option<usize>,
    /// The site profile (site.toml: calibration, conductors' layout and names, alarm
    /// thresholds); a flag given here wins over it. See docs/site.example.toml.
    #[arg(long, value_name = "FILE")]
    pub site_profile: Option<PathBuf>,
    /// Stages 1-4.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

fn is_default_motion_frames(n: &usize) -> bool {
    *n == gallop_detect::DEFAULT_MOTION_FRAMES
}

impl JobArgs {
    /// Checks the alarm thresholds and builds the run's settings, its segmenter and its taps
    /// for a capture (or a live source) described by `meta`.
    pub fn setup(
        &self,
        meta: &CaptureMeta,
    ) -> anyhow::Result<(RunConfig, Box<dyn SegmenterFactory>, Taps)> {
        for (name, v) in [
            ("--alarm-amplitude-m", self.alarm_amplitude_m),
            ("--alarm-spacing-m", self.alarm_spacing_m),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    bail!("{name} = {v} must be a number > 0");
                }
            }
        }
        let mut config = self
            .pipeline
            .run_config(self.clicks.len(), meta.span_azimuth_deg)?;
        config.names = (!self.names.is_empty()).then(|| self.names.clone());
        config.ground_wire = self.ground_wire;
        let factory = self.pipeline.factory()?;
        let taps = Taps {
            clicks_px: self.clicks.clone(),
            negatives_px: self.negatives.clone(),
        };
        Ok((config, factory, taps))
    }

    /// The alarm thresholds the report checks.
    pub fn thresholds(&self) -> AlarmThresholds {
        AlarmThresholds {
            amplitude_m: self.alarm_amplitude_m,
            min_spacing_m: self.alarm_spacing_m,
        }
    }
}

/// Replaces a capture's (or a stream's) camera by an OpenCV calibration file's, checking that
/// it was calibrated for images of this size.
pub fn apply_calibration(meta: &mut CaptureMeta, path: &Path) -> anyhow::Result<()> {
    let cal = gallop_camera::calibration::read_opencv(path)?;
    let mut k = cal.intrinsics;
    let (w, h) = (meta.camera.width, meta.camera.height);
    if cal.has_image_size && (k.width, k.height) != (w, h) {
        bail!(
            "{}: calibrated for {}x{} images but the capture is {w}x{h}",
            path.display(),
            k.width,
            k.height
        );
    }
    k.width = w;
    k.height = h;
    k.validate()
        .with_context(|| format!("{}", path.display()))?;
    meta.camera = k;
    Ok(())
}

/// A progress bar for frames (a spinner when the total is unknown).
pub fn frame_bar(total: Option<usize>, what: &str) -> indicatif::ProgressBar {
    let bar = match total {
        Some(n) => indicatif::ProgressBar::new(n as u64),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = indicatif::ProgressStyle::with_template(&format!(
        "{what} [{{bar:40}}] {{pos}}/{{len}} frames ({{per_sec}}, eta {{eta}})"
    ))
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style.progress_chars("=> "));
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_parse_or_say_why() {
        assert_eq!(parse_point("640, 360.5").unwrap(), [640.0, 360.5]);
        assert!(parse_point("640").unwrap_err().contains("u,v"));
        assert!(parse_point("a,3").unwrap_err().contains("`a`"));
        assert!(parse_point("NaN,3").is_err());
    }
}
