//! What a measuring command ends with: its exit code and the `--json` summary. Every command
//! that measures (`measure`, `demo`, and later `monitor` and `detect`) ends through here, so
//! the codes mean the same everywhere.

use anyhow::Context;
use gallop_report::report::{Alarm, MinSpacing, Report};
use gallop_signal::{Quality, Status};
use serde::Serialize;
use std::path::Path;

/// The exit codes, as `--help` and the README list them.
pub const EXIT_CODES: &str = "Exit codes (measure, demo):
  0  everything measured, every value ok, no alarm
  1  error (bad input, a file that cannot be read or written)
  2  usage (an unknown option, a malformed value)
  3  measured, but some value is suspect or not measurable (see its quality)
  4  an alarm was raised (wins over 3; an alarm resting on a suspect value is still raised,
     marked uncertain)";

/// The exit code of a finished measurement: 4 with an alarm, else 3 when any value is not
/// ok, else 0.
pub fn exit_code(r: &Report) -> u8 {
    if !r.alarms.is_empty() {
        4
    } else if r.status != Status::Ok {
        3
    } else {
        0
    }
}

/// The `--json` summary: names, values, intervals, quality and alarms.
#[derive(Debug, Serialize)]
pub struct Summary<'a> {
    /// Always `gallop-summary/1`.
    pub format: &'static str,
    /// The exit code the command ends with.
    pub exit_code: u8,
    /// The worst status over every value.
    pub status: Status,
    /// Per conductor, in spatial order.
    pub conductors: Vec<ConductorSummary<'a>>,
    /// Per pair, in spatial order, neighbours first.
    pub pairs: Vec<PairSummary<'a>>,
    /// The smallest spacing over all pairs.
    pub min_spacing: Option<&'a MinSpacing>,
    /// Thresholds crossed.
    pub alarms: &'a [Alarm],
}

/// One conductor in the summary.
#[derive(Debug, Serialize)]
pub struct ConductorSummary<'a> {
    /// Its name.
    pub name: &'a str,
    /// Its tap (click order).
    pub tap: usize,
    /// Where its tap snapped, `[u_px, v_px]`.
    pub prompt_px: [f64; 2],
    /// Peak-to-trough amplitude, metres.
    pub amplitude_m: Option<f64>,
    /// Its 95 % interval.
    pub amplitude_ci95_m: Option<[f64; 2]>,
    /// Dominant frequency, Hz.
    pub frequency_hz: Option<f64>,
    /// Its 95 % interval.
    pub frequency_ci95_hz: Option<[f64; 2]>,
    /// The values' quality.
    pub quality: &'a Quality,
}

/// One pair in the summary.
#[derive(Debug, Serialize)]
pub struct PairSummary<'a> {
    /// The two names.
    pub conductors: &'a [String; 2],
    /// Whether they are neighbours.
    pub adjacent: bool,
    /// Minimum spacing, metres.
    pub min_spacing_m: Option<f64>,
    /// Its 95 % interval.
    pub min_spacing_ci95_m: Option<[f64; 2]>,
    /// The value's quality.
    pub quality: &'a Quality,
}

/// The summary of a report.
pub fn summary(r: &Report) -> Summary<'_> {
    Summary {
        format: "gallop-summary/1",
        exit_code: exit_code(r),
        status: r.status,
        conductors: r
            .conductors
            .iter()
            .map(|c| ConductorSummary {
                name: &c.name,
                tap: c.tap,
                prompt_px: c.track.prompt_px,
                amplitude_m: c.amplitude_m,
                amplitude_ci95_m: c.amplitude_ci95_m,
                frequency_hz: c.frequency_hz,
                frequency_ci95_hz: c.frequency_ci95_hz,
                quality: &c.quality,
            })
            .collect(),
        pairs: r
            .pairs
            .iter()
            .map(|p| PairSummary {
                conductors: &p.conductors,
                adjacent: p.adjacent,
                min_spacing_m: p.min_spacing_m,
                min_spacing_ci95_m: p.min_spacing_ci95_m,
                quality: &p.quality,
            })
            .collect(),
        min_spacing: r.min_spacing.as_ref(),
        alarms: &r.alarms,
    }
}

/// Writes the summary to `path` (`-`: stdout).
pub fn write_json(r: &Report, path: &Path) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(&summary(r))? + "\n";
    if path == Path::new("-") {
        out!("{text}");
        Ok(())
    } else {
        std::fs::write(path, text)
            .with_context(|| format!("cannot write --json {}", path.display()))
    }
}
