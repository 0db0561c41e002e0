//! The whole of stage 4b for one clip: geometry, displacement, frequency, amplitude,
//! stationarity, spacing, and their uncertainty.
//!
//! [`measure`] is the driver; its steps live apart: the settings (`config`), the nominal
//! analysis of each conductor (`conductor`, its frequency in `frequency`), the runs
//! behind the intervals (`replicates`), the per-conductor and per-pair results
//! (`results`, `pairs`) and the fallback without a metric scale (`scale_free`).

mod checks;
mod conductor;
mod config;
mod freq_budget;
mod frequency;
mod order;
mod pairs;
mod replicates;
mod results;
mod scale_free;

pub use config::{MeasureConfig, MeasureError, SettingError};

use crate::quantity::Reason;
use crate::result::*;
use conductor::{map_all, time_grid, Conductor};
use gallop_geometry::{ClipGeometry, ClipInput, GeometryError};
use rayon::prelude::*;
use replicates::{effective_sigmas, Ctx, Propagation, Sub};
use results::Report;

/// Measures amplitude, frequency, stationarity and spacing of every conductor of a clip,
/// with 95 % intervals. The pipeline calls this once per clip.
///
/// When the sensors leave no metric scale (no range reading in the clip, a range <= 0, a
/// pitch beyond ±89°) the frequencies and the stationarity are still measured from the motion
/// in pixels, and amplitudes and spacings are not measurable with that reason; every other
/// geometry failure is an error.
pub fn measure(input: &ClipInput, cfg: &MeasureConfig) -> Result<Measurement, MeasureError> {
    cfg.validate(input.centrelines.len())?;
    let [a, b] = checks::sensor_cover(input);
    let cover_warning = checks::cover_warning(input, [a, b]);
    let trimmed: Vec<Vec<Option<Vec<[f64; 2]>>>>;
    let input = &if cover_warning.is_some() {
        trimmed = input
            .centrelines
            .iter()
            .map(|c| c.get(a..b).map(<[_]>::to_vec).unwrap_or_default())
            .collect();
        ClipInput {
            frame_times_s: &input.frame_times_s[a..b],
            centrelines: &trimmed,
            ..*input
        }
    } else {
        *input
    };
    let mut m = measure_frames(input, cfg)?;
    m.warnings.splice(0..0, cover_warning);
    checks::assess(&mut m, input.frame_times_s.len());
    Ok(m)
}

/// [`measure`] on the frames the sensors cover.
fn measure_frames(input: &ClipInput, cfg: &MeasureConfig) -> Result<Measurement, MeasureError> {
    let geo = match ClipGeometry::solve(input, &cfg.geometry) {
        Ok(g) => g,
        Err(e) => {
            let code = match e {
                GeometryError::NoRangeSamples { .. } => Reason::NoRangeSamples,
                GeometryError::RangeNotPositive { .. } => Reason::RangeNotPositive,
                GeometryError::PitchOutOfRange { .. } => Reason::PitchOutOfRange,
                _ => return Err(e.into()),
            };
            return scale_free::scale_free(input, cfg, code, e.to_string());
        }
    };
    let times = input.frame_times_s;
    let grid = time_grid(times)?;
    let fs = grid.fs_hz;
    let mut warnings = geo.report().warnings.clone();
    if fs / 2.0 < cfg.band_hz[1] {
        warnings.push(format!(
            "the analysis rate {fs:.2} fps resolves frequencies only up to {:.2} Hz (Nyquist); galloping faster than that (the band reaches {} Hz) would alias to a lower frequency",
            fs / 2.0,
            cfg.band_hz[1]
        ));
    }
    let n_cond = input.centrelines.len();
    let conductors: Vec<Conductor> = (0..n_cond)
        .into_par_iter()
        .map(|c| Conductor::analyse(map_all(&geo, input, c), times, &grid, cfg))
        .collect();
    let offsets_m: Vec<f64> = (0..n_cond).map(|c| geo.plane_offset_m(c)).collect();
    let order = order::spatial_order(input, &offsets_m);
    let (pairs, adjacent) = cfg.analysed_pairs(&order);
    let sigmas = effective_sigmas(&geo, &cfg.noise, times.len());
    let subs: Vec<Option<Sub>> = conductors
        .iter()
        .map(|c| c.data.as_ref().ok().map(Sub::new))
        .collect();
    let ctx = Ctx {
        input,
        grid: &grid,
        cfg,
        subs: &subs,
        pairs: &pairs,
    };
    let runs = Propagation::new(&geo, &ctx, &sigmas);
    let report = Report {
        geo: &geo,
        ctx: &ctx,
        sigmas: &sigmas,
        runs: &runs,
    };

    let mut pixel_jitter_px = Vec::with_capacity(n_cond);
    let mut results = Vec::with_capacity(n_cond);
    for (c, cond) in conductors.iter().enumerate() {
        let (result, jitter_px) = report.conductor(c, cond, &mut warnings);
        results.push(result);
        pixel_jitter_px.push(jitter_px);
    }
    let mut pair_results = Vec::with_capacity(pairs.len());
    for (i, &pair) in pairs.iter().enumerate() {
        let mut result = report.pair(
            i,
            pair,
            &conductors,
            &results,
            &pixel_jitter_px,
            &mut warnings,
        );
        result.adjacent = adjacent[i];
        pair_results.push(result);
    }

    Ok(Measurement {
        mapping: geo.mapping(),
        geometry: Some(geo.report().clone()),
        analysis_fps: fs,
        duration_s: grid.duration_s(),
        order,
        conductors: results,
        pairs: pair_results,
        uncertainty: UncertaintyReport {
            noise: cfg.noise,
            effective: sigmas,
            pixel_jitter_px,
            replicates: cfg.monte_carlo,
            seed: cfg.seed,
            method: if cfg.monte_carlo > 0 {
                "Monte Carlo over the sensor noise model (range, pitch, azimuth re-solved exactly) and resampled fit residuals; basic bootstrap 95 % intervals".into()
            } else {
                "first order only (Monte Carlo off): ±1.96 σ of the paper's §5.2 budget; frequency: Cramér-Rao bound of a tone in the residual noise".into()
            },
        },
        warnings,
    })
}
