//! Frequencies and stationarity from the motion in pixels, when the sensors leave no metric
//! scale (amplitudes and spacings are then not measurable).

use super::conductor::{lost_spans, time_grid, variance, Conductor, Data};
use super::config::{MeasureConfig, MeasureError};
use super::freq_budget::corrected;
use super::replicates::FLOOR_HZ;
use crate::adf::adfuller;
use crate::quantity::{Quantity, Reason};
use crate::result::*;
use crate::series::TimeGrid;
use crate::spectrum;
use crate::uncertainty::EffectiveSigmas;
use gallop_geometry::{ClipInput, GeometryError, SpanPoint};

/// Frequencies and stationarity from the undistorted pixel motion, when no metric scale
/// exists (see [`super::measure`]). The frequency interval is the Cramér-Rao one (no sensor
/// model applies); amplitudes and spacings are not measurable for `code`.
pub(super) fn scale_free(
    input: &ClipInput,
    cfg: &MeasureConfig,
    code: Reason,
    why: String,
) -> Result<Measurement, MeasureError> {
    if let Err(e) = input.intrinsics.validate() {
        return Err(GeometryError::Intrinsics(e).into());
    }
    let times = input.frame_times_s;
    let grid = time_grid(times)?;
    let fs = grid.fs_hz;
    let n_cond = input.centrelines.len();
    for (c, t) in input.centrelines.iter().enumerate() {
        if t.len() != times.len() {
            return Err(GeometryError::FrameCountMismatch {
                conductor: c,
                got: t.len(),
                expected: times.len(),
            }
            .into());
        }
    }
    let why = format!("no metric scale: {why}");
    let mut warnings = vec![format!(
        "{why}; frequencies and stationarity are measured from the motion in pixels, amplitudes and spacings are not measurable"
    )];
    let mut results = Vec::with_capacity(n_cond);
    for c in 0..n_cond {
        let cond = Conductor::analyse(undistorted_tracks(input, c), times, &grid, cfg);
        let track = TrackSummary {
            frames: times.len(),
            mapped: cond.mapped_count,
            mapped_fraction: cond.mapped_count as f64 / times.len() as f64,
            lost_s: lost_spans(&cond.mapped, times),
        };
        let not = |q: &str| Quantity::not(code, format!("{q}: {why}"));
        let (frequency, stationarity) = match &cond.data {
            Err(nm) => (
                Quantity::NotMeasurable(nm.clone()),
                Quantity::NotMeasurable(nm.clone()),
            ),
            Ok(d) => (pixel_frequency(d, &grid, cfg), pixel_stationarity(d, cfg)),
        };
        results.push(ConductorResult {
            conductor: c,
            plane: None,
            track,
            stations: None,
            amplitude: not("amplitude"),
            frequency,
            stationarity,
            displacement: None,
            quality: crate::quality::Quality::new(&crate::quality::CONDUCTOR_VALUES),
        });
    }
    // No solved planes: the configured offsets (side-by-side phases) order them, then rows.
    let offsets_m: Vec<f64> = (0..n_cond)
        .map(|c| match cfg.geometry.planes.get(c) {
            Some(gallop_geometry::PlaneSpec::OffsetFromLaser { offset_m }) => *offset_m,
            _ => 0.0,
        })
        .collect();
    let order = super::order::spatial_order(input, &offsets_m);
    let (pairs, adjacent) = cfg.analysed_pairs(&order);
    let pair_results = pairs
        .iter()
        .zip(adjacent)
        .map(|(&[a, b], adjacent)| PairResult {
            a,
            b,
            adjacent,
            spacing: Quantity::not(code, format!("spacing: {why}")),
            quality: crate::quality::Quality::new(&crate::quality::PAIR_VALUES),
        })
        .collect();
    if fs / 2.0 < cfg.band_hz[1] {
        warnings.push(format!(
            "the analysis rate {fs:.2} fps resolves frequencies only up to {:.2} Hz (Nyquist)",
            fs / 2.0
        ));
    }
    Ok(Measurement {
        mapping: cfg.geometry.mapping,
        geometry: None,
        analysis_fps: fs,
        duration_s: grid.duration_s(),
        order,
        conductors: results,
        pairs: pair_results,
        uncertainty: UncertaintyReport {
            noise: cfg.noise,
            effective: EffectiveSigmas {
                range_reading_m: 0.0,
                range_reading_source: "none: no usable range".into(),
                range_readings: 0,
                range_m: 0.0,
                pitch_deg: 0.0,
                azimuth_deg: 0.0,
                clock_ppm: cfg.noise.clock_ppm,
            },
            pixel_jitter_px: vec![None; n_cond],
            replicates: 0,
            seed: cfg.seed,
            method: "no metric scale: frequency intervals from the Cramér-Rao bound of a tone in the residual noise".into(),
        },
        warnings,
    })
}

/// Conductor `c`'s centrelines as undistorted pixels `(x, z) = (u, -v)`: the frequency does
/// not depend on the scale.
fn undistorted_tracks(input: &ClipInput, c: usize) -> Vec<Option<Vec<SpanPoint>>> {
    input.centrelines[c]
        .iter()
        .map(|p| {
            p.as_ref().filter(|p| p.len() >= 2).map(|p| {
                p.iter()
                    .map(|q| {
                        let u = input.intrinsics.undistort_pixel(*q);
                        SpanPoint {
                            x_m: u[0],
                            z_m: -u[1],
                        }
                    })
                    .collect()
            })
        })
        .collect()
}

/// The dominant frequency of the pixel motion at the most-moving station, with its
/// Cramér-Rao interval.
fn pixel_frequency(d: &Data, grid: &TimeGrid, cfg: &MeasureConfig) -> Quantity<Frequency> {
    let fs = grid.fs_hz;
    let k = d.ref_idx[0];
    let series = &d.disp.motion_m[k];
    match &d.freq {
        Err(nm) => Quantity::NotMeasurable(nm.clone()),
        Ok(fi) => {
            let f0 = fi.peak.frequency_hz;
            let res: Vec<f64> = series
                .iter()
                .zip(&d.smooth[k])
                .map(|(a, b)| a - b)
                .collect();
            let tone =
                spectrum::tone_amplitude(series, &spectrum::hann(series.len()), fs, f0).max(1e-12);
            let n = series.len() as f64;
            // Real tone: √24 (see `Report::frequency`); the budget adds the correlation.
            let crlb = 24f64.sqrt() * variance(&res).sqrt() / (tone * n.powf(1.5)) * fs
                / std::f64::consts::TAU;
            let sigma_f = crlb.hypot(f0 * cfg.noise.clock_ppm * 1e-6);
            let h = (1.96 * sigma_f).max(FLOOR_HZ);
            let (f_hz, ci) = corrected(f0, [f0 - h, f0 + h], fi.budget.as_ref());
            Quantity::Measured(Frequency {
                frequency_hz: f_hz,
                ci95_hz: ci,
                bin_width_hz: fs / grid.len as f64,
                cycles: f0 * grid.duration_s(),
                prominence: fi.peak.prominence,
                nyquist_hz: fs / 2.0,
                harmonics: Vec::new(),
                spectrum: SpectrumSeries {
                    station_x_m: 0.0,
                    frequency_hz: Vec::new(),
                    amplitude_m: Vec::new(),
                },
                monte_carlo: None,
                budget: fi.budget,
            })
        }
    }
}

/// The ADF test of the pixel motion at the most-moving station.
fn pixel_stationarity(d: &Data, cfg: &MeasureConfig) -> Quantity<Stationarity> {
    let series = &d.disp.motion_m[d.ref_idx[0]];
    match &d.freq {
        Err(nm) if nm.code == Reason::TooFewCycles => Quantity::NotMeasurable(nm.clone()),
        _ => match adfuller(series) {
            Err(e) => Quantity::not(Reason::SeriesTooShort, format!("ADF test: {e}")),
            Ok(adf) => {
                let stationary = adf.p_value <= cfg.adf_alpha;
                let windows = match &d.freq {
                    Ok(fi) if !stationary || cfg.always_drift_windows => fi.windows.clone(),
                    _ => Vec::new(),
                };
                Quantity::Measured(Stationarity {
                    adf,
                    station_x_m: 0.0,
                    stationary,
                    alpha: cfg.adf_alpha,
                    windows,
                })
            }
        },
    }
}
