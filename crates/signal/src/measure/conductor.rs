//! The nominal analysis of one conductor: its mapped centrelines become displacement series,
//! a frequency, a smooth model and an amplitude scan.

use super::config::{MeasureConfig, MeasureError};
use super::frequency::{analyse_frequency, FreqInfo};
use crate::amplitude::{self, AmplitudeOptions, AmplitudeScan};
use crate::model::{self, HarmonicModel};
use crate::quantity::{NotMeasurable, Reason};
use crate::series::{self, Displacement, TimeGrid};
use gallop_geometry::{ClipGeometry, ClipInput, SpanPoint};
use std::sync::Arc;

/// Stations whose series are used for the frequency: the most-moving ones.
const REFERENCE_STATIONS: usize = 8;

/// How a station's series is smoothed into its noise-free stand-in.
#[derive(Debug, Clone)]
pub(super) enum Smoother {
    /// The harmonic model (see [`crate::model`]), when the frequency is known.
    Model(Arc<HarmonicModel>),
    /// A zero-phase low-pass, when it is not.
    LowPass { cutoff_hz: f64 },
}

impl Smoother {
    fn for_conductor(
        freq: &Result<FreqInfo, NotMeasurable>,
        grid: &TimeGrid,
        harmonics: usize,
    ) -> Smoother {
        let fs = grid.fs_hz;
        if let Ok(fi) = freq {
            let cycles = fi.peak.frequency_hz * grid.duration_s();
            // Slow changes (growth, modulation) need more polynomial terms in longer clips.
            let degree = ((cycles / 8.0).round() as usize).clamp(3, 10);
            // Harmonics above Nyquist cannot be fitted.
            let h = (1..=harmonics)
                .take_while(|h| *h as f64 * fi.peak.frequency_hz < 0.45 * fs)
                .count()
                .max(1);
            let ph = model::phases(grid.len, fs, &|t| fi.at(t, 1.0));
            if let Some(m) = HarmonicModel::new(&ph, h, degree) {
                return Smoother::Model(Arc::new(m));
            }
        }
        Smoother::LowPass {
            cutoff_hz: cutoff(freq, harmonics, fs),
        }
    }

    pub(super) fn apply(&self, z: &[f64], fs: f64) -> Vec<f64> {
        match self {
            Smoother::Model(m) => m.fit(z),
            Smoother::LowPass { cutoff_hz } => series::lowpass(z, fs, *cutoff_hz),
        }
    }

    /// Share of white noise the smoothed series keeps.
    pub(super) fn kept(&self, n: usize, fs: f64) -> f64 {
        match self {
            Smoother::Model(m) => m.parameters() as f64 / n.max(1) as f64,
            // The taper passes about 1.125 x the cutoff.
            Smoother::LowPass { cutoff_hz } => 2.0 * 1.125 * cutoff_hz / fs,
        }
        .min(0.9)
    }
}

/// Degree of the along-span smoothing of the amplitude profile.
pub(super) fn profile_degree(stations: usize) -> usize {
    (stations / 10).clamp(1, 4)
}

/// Nominal analysis of one conductor with a usable series.
#[derive(Debug, Clone)]
pub(super) struct Data {
    /// The displacement series on the station grid.
    pub(super) disp: Displacement,
    /// The stretch of span seen in most frames, metres (the stations span it).
    pub(super) interval: [f64; 2],
    /// The most-moving stations, most first (the frequency is taken from them).
    pub(super) ref_idx: Vec<usize>,
    pub(super) freq: Result<FreqInfo, NotMeasurable>,
    pub(super) smoother: Smoother,
    /// Each station's series smoothed by `smoother`.
    pub(super) smooth: Vec<Vec<f64>>,
    /// The amplitude scan and its maximum: `(scan, amplitude_m, station, window)`.
    pub(super) amp: Option<(AmplitudeScan, f64, usize, usize)>,
    /// Monte-Carlo station subset (indices into `disp`'s stations).
    pub(super) subset: Vec<usize>,
}

/// One conductor's mapped centrelines and their analysis.
pub(super) struct Conductor {
    /// The centreline of each frame in the span plane; `None` where lost or not mapped.
    pub(super) mapped: Vec<Option<Vec<SpanPoint>>>,
    /// Frames with a mapped centreline.
    pub(super) mapped_count: usize,
    /// The analysis, or why the conductor cannot be measured at all.
    pub(super) data: Result<Data, NotMeasurable>,
}

/// Conductor `c`'s centreline on every frame, mapped into its span plane.
pub(super) fn map_all(
    geo: &ClipGeometry,
    input: &ClipInput,
    c: usize,
) -> Vec<Option<Vec<SpanPoint>>> {
    input.centrelines[c]
        .iter()
        .enumerate()
        .map(|(f, pts)| pts.as_ref().and_then(|p| geo.map(c, f, p)))
        .collect()
}

/// Population variance.
pub(super) fn variance(x: &[f64]) -> f64 {
    let n = x.len().max(1) as f64;
    let m = x.iter().sum::<f64>() / n;
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n
}

/// Low-pass cutoff: the fundamental and `harmonics` harmonics, or 3 Hz without a frequency.
fn cutoff(freq: &Result<FreqInfo, NotMeasurable>, harmonics: usize, fs: f64) -> f64 {
    let f = match freq {
        Ok(fi) => {
            let fmax = fi
                .windows
                .iter()
                .map(|w| w.frequency_hz)
                .fold(fi.peak.frequency_hz, f64::max);
            (harmonics as f64 + 0.5) * fmax
        }
        Err(_) => 3.0,
    };
    f.min(0.45 * fs)
}

/// The sliding-window amplitude scan of `stations`, the windows following the frequency
/// scaled by `scale`.
pub(super) fn scan_amplitude(
    d: &Displacement,
    stations: &[usize],
    freq: &FreqInfo,
    scale: f64,
    opts: &AmplitudeOptions,
) -> AmplitudeScan {
    let fs = d.grid.fs_hz;
    let w = amplitude::windows(d.grid.len, fs, &|t| freq.at(t, scale), opts);
    amplitude::scan(d, stations, &w, opts)
}

impl Conductor {
    /// The nominal analysis of one conductor's mapped centrelines: coverage, station grid,
    /// displacement, reference stations, frequency, smooth model, amplitude scan and the
    /// Monte-Carlo station subset.
    pub(super) fn analyse(
        mapped: Vec<Option<Vec<SpanPoint>>>,
        times: &[f64],
        grid: &TimeGrid,
        cfg: &MeasureConfig,
    ) -> Conductor {
        let frames = mapped.len();
        let mapped_count = mapped.iter().filter(|m| m.is_some()).count();
        let frac = mapped_count as f64 / frames.max(1) as f64;
        if frac < cfg.min_tracked_fraction {
            return Conductor {
                mapped,
                mapped_count,
                data: Err(NotMeasurable {
                    code: Reason::MostlyLost,
                    reason: format!(
                        "a centreline was mapped on {mapped_count} of {frames} frames ({:.0} %); at least {:.0} % are needed",
                        100.0 * frac,
                        100.0 * cfg.min_tracked_fraction
                    ),
                }),
            };
        }
        let Some(interval) = series::common_interval(&mapped) else {
            return Conductor {
                mapped,
                mapped_count,
                data: Err(NotMeasurable {
                    code: Reason::NoCommonStations,
                    reason: "no stretch of the span is seen in most frames".into(),
                }),
            };
        };
        let stations = series::stations(interval, cfg.stations);
        let disp = series::build(&mapped, times, &stations, grid, cfg.static_shape);
        let mut by_var: Vec<(usize, f64)> = disp
            .motion_m
            .iter()
            .enumerate()
            .map(|(k, m)| (k, variance(m)))
            .collect();
        by_var.sort_by(|a, b| b.1.total_cmp(&a.1));
        if by_var[0].1 <= 0.0 {
            return Conductor {
                mapped,
                mapped_count,
                data: Err(NotMeasurable {
                    code: Reason::ConstantSeries,
                    reason: "the conductor's mapped position does not change over the clip".into(),
                }),
            };
        }
        let ref_idx: Vec<usize> = by_var
            .iter()
            .take(REFERENCE_STATIONS)
            .map(|(k, _)| *k)
            .collect();
        let freq = analyse_frequency(&disp, &ref_idx, cfg);
        let fs = grid.fs_hz;
        let smoother = Smoother::for_conductor(&freq, grid, cfg.amplitude.harmonics);
        let smooth: Vec<Vec<f64>> = disp
            .motion_m
            .iter()
            .map(|m| smoother.apply(m, fs))
            .collect();
        // Stations the line's visible end wanders across miss the same phase of every cycle
        // and read low, and through the along-span fit they pulled the whole profile down
        // (huaian seed 1 through the tracker: the two end stations took 0.07-0.12 % off all
        // three amplitudes). Kept when they are most of the stations.
        let seen: Vec<usize> = (0..stations.len())
            .filter(|&k| disp.on_line_throughout(k))
            .collect();
        let all: Vec<usize> = if seen.len() >= stations.len() / 2 {
            seen
        } else {
            (0..stations.len()).collect()
        };
        let amp = freq.as_ref().ok().and_then(|fi| {
            let scan = scan_amplitude(&disp, &all, fi, 1.0, &cfg.amplitude)
                .smoothed(&disp.stations_x_m, profile_degree(all.len()));
            scan.maximum().map(|(a, k, w)| (scan, a, k, w))
        });
        // The replicates' station subset: evenly spaced, plus the amplitude and reference
        // stations so their nominal values are reproduced exactly.
        let (first, last) = trusted_ends(&disp, &smooth);
        let m = cfg.mc_stations.min(last - first + 1);
        let mut subset: Vec<usize> = (0..m)
            .map(|i| first + i * (last - first) / (m - 1).max(1))
            .chain(ref_idx.iter().copied())
            .chain(amp.as_ref().map(|a| a.2))
            .collect();
        subset.sort_unstable();
        subset.dedup();
        Conductor {
            mapped,
            mapped_count,
            data: Ok(Data {
                disp,
                interval,
                ref_idx,
                freq,
                smoother,
                smooth,
                amp,
                subset,
            }),
        }
    }
}

/// How far a station's series may depart from its smooth model, as a multiple of the median
/// station's departure, and still be one of the replicates' stations.
const END_RESIDUAL_RATIO: f64 = 5.0;

/// The first and last stations whose series depart from their smooth models no more than
/// [`END_RESIDUAL_RATIO`] times the median station's: the Monte-Carlo subset is taken between
/// them.
///
/// Why: the centreline reaches the stations at the ends of the stretch seen in only part of
/// the frames (the stretch is where most frames reach), and the frames between are filled in
/// across the short gaps, so there the series departs from the galloping by tens of times the
/// pixel noise. Resampled into every frame of a replicate, that departure inflated the
/// maximum over stations: the replicates read high against their reference, and the basic
/// interval, taking that for a bias of the estimator, came out shifted low.
fn trusted_ends(disp: &Displacement, smooth: &[Vec<f64>]) -> (usize, usize) {
    let n = disp.stations_x_m.len();
    let rms: Vec<f64> = (0..n)
        .map(|k| {
            let (s, c) = disp.motion_m[k]
                .iter()
                .zip(&smooth[k])
                .zip(&disp.gap[k])
                .filter(|(_, gap)| !**gap)
                .fold((0.0, 0usize), |(s, c), ((a, b), _)| {
                    (s + (a - b).powi(2), c + 1)
                });
            (s / c.max(1) as f64).sqrt()
        })
        .collect();
    let mut sorted = rms.clone();
    sorted.sort_by(f64::total_cmp);
    let limit = END_RESIDUAL_RATIO * sorted[n / 2];
    let first = rms.iter().position(|r| *r <= limit).unwrap_or(0);
    let last = rms.iter().rposition(|r| *r <= limit).unwrap_or(n - 1);
    if last > first {
        (first, last)
    } else {
        (0, n - 1)
    }
}

/// Time spans `[start_s, end_s]` of consecutive frames without a mapped centreline.
pub(super) fn lost_spans(mapped: &[Option<Vec<SpanPoint>>], times: &[f64]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    for (f, m) in mapped.iter().enumerate() {
        match (m.is_none(), start) {
            (true, None) => start = Some(f),
            (false, Some(s)) => {
                out.push([times[s], times[f - 1]]);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push([times[s], times[mapped.len() - 1]]);
    }
    out
}

/// The clip's uniform time base; too few frames for any analysis are an error.
pub(super) fn time_grid(times: &[f64]) -> Result<TimeGrid, MeasureError> {
    TimeGrid::for_frames(times)
        .filter(|g| g.len >= 16)
        .ok_or(MeasureError::TooFewFrames(times.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 m (peak-to-trough) gallop at 0.5 Hz, flat along the stretch, whose visible ends
    /// pull in by up to 3 m while the conductor is high (a frame edge cutting it off).
    fn wandering_ends() -> (Vec<Option<Vec<SpanPoint>>>, Vec<f64>) {
        let fs = 12.5;
        let times: Vec<f64> = (0..250).map(|j| j as f64 / fs).collect();
        let frames = times
            .iter()
            .map(|t| {
                let c = (std::f64::consts::TAU * 0.5 * t).cos();
                let pull = 3.0 * (c - 0.4).max(0.0) / 0.6;
                let (lo, hi) = (-30.0 + pull, 30.0 - pull);
                let n = ((hi - lo) / 0.25) as usize;
                Some(
                    (0..=n)
                        .map(|i| {
                            let x = lo + (hi - lo) * i as f64 / n as f64;
                            SpanPoint {
                                x_m: x,
                                z_m: 20.0 + c,
                            }
                        })
                        .collect(),
                )
            })
            .collect();
        (frames, times)
    }

    #[test]
    fn stations_the_visible_end_wanders_across_do_not_pull_the_amplitude_down() {
        let (frames, times) = wandering_ends();
        let grid = time_grid(&times).unwrap();
        let cfg = MeasureConfig::default();
        let c = Conductor::analyse(frames, &times, &grid, &cfg);
        let d = c.data.as_ref().unwrap();
        // The stretch seen in most frames reaches into the wander: its end stations miss
        // the crest of every cycle.
        let cut = (0..d.disp.stations_x_m.len())
            .filter(|&k| !d.disp.on_line_throughout(k))
            .count();
        assert!(cut >= 4, "{cut} stations cut");
        let (_, a, k, _) = d.amp.as_ref().unwrap();
        assert!((a - 2.0).abs() < 0.002, "amplitude {a} at station {k}");
    }
}
