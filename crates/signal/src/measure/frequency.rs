//! The dominant frequency of one conductor: over the whole clip, and per sub-window to
//! see a drift.

use super::config::MeasureConfig;
use super::freq_budget::frequency_budget;
use crate::quantity::{NotMeasurable, Reason};
use crate::result::{FrequencyBudget, WindowFrequency};
use crate::series::Displacement;
use crate::spectrum::{self, Peak, PeakError};

/// The nominal frequency analysis of one conductor.
#[derive(Debug, Clone)]
pub(super) struct FreqInfo {
    /// The dominant peak over the whole clip.
    pub(super) peak: Peak,
    /// Sub-window frequencies (always computed; used by the amplitude model when drifting).
    pub(super) windows: Vec<WindowFrequency>,
    /// The sub-window frequencies spread beyond their noise.
    pub(super) drifting: bool,
    /// The estimator's own error on this clip (`None`: the model could not be fitted).
    pub(super) budget: Option<FrequencyBudget>,
}

impl FreqInfo {
    /// The frequency at time `t` (s from the grid start), scaled by `scale` (a replicate's
    /// fundamental over the nominal one).
    pub(super) fn at(&self, t: f64, scale: f64) -> f64 {
        if !self.drifting || self.windows.len() < 2 {
            return self.peak.frequency_hz * scale;
        }
        let c: Vec<f64> = self
            .windows
            .iter()
            .map(|w| 0.5 * (w.start_s + w.end_s))
            .collect();
        let f: Vec<f64> = self.windows.iter().map(|w| w.frequency_hz).collect();
        let i = c.partition_point(|&v| v < t);
        let v = if i == 0 {
            f[0]
        } else if i == c.len() {
            f[c.len() - 1]
        } else {
            f[i - 1] + (t - c[i - 1]) / (c[i] - c[i - 1]) * (f[i] - f[i - 1])
        };
        v * scale
    }
}

/// Why no frequency, in the report's words.
fn peak_error(e: PeakError, fs: f64) -> NotMeasurable {
    match e {
        PeakError::EmptyBand { band_hz } => NotMeasurable {
            code: Reason::FrameRateTooLow,
            reason: format!(
                "the analysis rate {fs:.2} fps and the clip length leave no searchable galloping band ({:.3}..{:.3} Hz)",
                band_hz[0], band_hz[1]
            ),
        },
        PeakError::NotProminent {
            frequency_hz,
            prominence,
        } => NotMeasurable {
            code: Reason::NoDominantPeak,
            reason: format!(
                "the strongest spectral peak ({frequency_hz:.3} Hz) is only {prominence:.1}x the band's median power; the conductor hardly moves or its motion is noise"
            ),
        },
    }
}

/// Dominant frequency of the reference stations over a sample range.
pub(super) fn frequency_of(
    d: &Displacement,
    refs: &[usize],
    range: std::ops::Range<usize>,
    cfg: &MeasureConfig,
) -> Result<Peak, PeakError> {
    let series: Vec<&[f64]> = refs
        .iter()
        .map(|&k| &d.motion_m[k][range.clone()])
        .collect();
    spectrum::dominant(&series, d.grid.fs_hz, cfg.band_hz, cfg.min_prominence)
}

/// The dominant frequency over the whole clip (enough cycles of it, or not measurable), the
/// sub-window frequencies and whether they drift.
pub(super) fn analyse_frequency(
    d: &Displacement,
    refs: &[usize],
    cfg: &MeasureConfig,
) -> Result<FreqInfo, NotMeasurable> {
    let n = d.grid.len;
    let fs = d.grid.fs_hz;
    let peak = frequency_of(d, refs, 0..n, cfg).map_err(|e| peak_error(e, fs))?;
    let cycles = peak.frequency_hz * d.grid.duration_s();
    if cycles < cfg.min_cycles {
        return Err(NotMeasurable {
            code: Reason::TooFewCycles,
            reason: format!(
                "{cycles:.1} cycles of the {:.3} Hz peak in the {:.1} s clip; at least {} are needed",
                peak.frequency_hz,
                d.grid.duration_s(),
                cfg.min_cycles
            ),
        });
    }
    // Sub-windows: each at least `min_cycles` long, overlapping by half.
    let min_len = (cfg.min_cycles * fs / peak.frequency_hz).ceil() as usize;
    let len = (2 * n / (cfg.drift_windows + 1)).max(min_len).min(n);
    let step = (len / 2).max(1);
    let mut windows = Vec::new();
    let mut s = 0;
    while s + len <= n {
        if let Ok(p) = frequency_of(d, refs, s..s + len, cfg) {
            windows.push(WindowFrequency {
                start_s: s as f64 / fs,
                end_s: (s + len) as f64 / fs,
                frequency_hz: p.frequency_hz,
            });
        }
        if s + len == n {
            break;
        }
        s = (s + step).min(n - len);
    }
    // A drift shows as a spread of the window frequencies well beyond their noise.
    let spread = windows
        .iter()
        .map(|w| (w.frequency_hz - peak.frequency_hz).abs())
        .fold(0.0, f64::max);
    let drifting = windows.len() >= 2 && spread > 0.02 * peak.frequency_hz;
    let mut info = FreqInfo {
        peak,
        windows,
        drifting,
        budget: None,
    };
    info.budget = frequency_budget(d, refs, &info, cfg);
    Ok(info)
}
