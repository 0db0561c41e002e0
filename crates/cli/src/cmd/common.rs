//! Pieces several subcommands share: point parsing, the segmenter choice, run settings.

use anyhow::bail;
use clap::ValueEnum;
use gallop_geometry::{Mapping, PlaneSpec};
use gallop_pipeline::{RunConfig, DEFAULT_ANALYSIS_FPS};
use gallop_segment::SegmenterFactory;
use gallop_segment::{LineConfig, LineFactory};
use serde::Serialize;
use std::path::PathBuf;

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
