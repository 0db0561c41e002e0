//! The frequency estimator's own error on one clip, which the Monte-Carlo replicates cannot
//! see.
//!
//! The replicates re-estimate the frequency on the smooth model plus resampled residuals and
//! compare with the same estimator on the smooth model: they measure the noise around the
//! estimate, never the estimator's systematic error (the basic bootstrap's "truth" is the
//! estimator's own value). Over a few cycles the Hann-windowed peak is pulled by the
//! negative-frequency image and the harmonics leaking through the window, by a few 1e-4 Hz at
//! 3-4 cycles, while the replicates' spread shrinks to 1e-5..1e-4 Hz; the interval then
//! excluded the truth. Three terms, each computed from this clip's own data:
//!
//! - **bias**: a noiseless model of the measured motion (trend line, fundamental and its
//!   harmonics with their fitted amplitudes and phases, at the measured frequency, with the
//!   series' gaps interpolated the same way) goes through the same estimator on the same
//!   stations and grid; what it returns minus the model's frequency is the estimator's bias
//!   for a motion of this shape, which the reported value is corrected by (a parametric
//!   bootstrap bias correction). Half of it stays in the interval, for the error of the fitted
//!   shape it rests on.
//! - **correlated noise**: the model plus Gaussian surrogates of the residuals about it, with
//!   the residuals' smoothed spectrum (and their phase relations across the stations),
//!   re-estimated. Unlike the replicates' time resampling these keep the residuals' colour,
//!   the tracker's slow correlated errors and any modulation the model leaves out included,
//!   so the noise near the peak is what the data show, not a white extrapolation.
//! - **drift**: when the sub-window frequencies drift, their spread (the clip has no single
//!   frequency; the truth of a drifting clip lies somewhere in that range).

use super::config::MeasureConfig;
use super::frequency::FreqInfo;
use crate::result::FrequencyBudget;
use crate::series::{detrend, forward_plan, inverse_plan, Displacement};
use crate::spectrum;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use realfft::num_complex::Complex;

/// Surrogate series per clip: enough for a standard deviation good to about 10 %.
const SURROGATES: usize = 48;
/// Share of the bias correction kept in the interval: the fitted shape the bias rests on
/// carries the noise of its harmonic amplitudes and phases.
const BIAS_UNCERTAINTY: f64 = 0.5;
/// Half-width of the periodogram smoothing behind the surrogates' noise power, FFT bins.
const SMOOTH_BINS: usize = 6;

/// The error budget of the dominant frequency `fi.peak` over the reference stations `refs`
/// of `d`; `None` when the model cannot be fitted (too few samples for its basis).
pub(super) fn frequency_budget(
    d: &Displacement,
    refs: &[usize],
    fi: &FreqInfo,
    cfg: &MeasureConfig,
) -> Option<FrequencyBudget> {
    let fs = d.grid.fs_hz;
    let f0 = fi.peak.frequency_hz;
    // The harmonics the series can hold, as many as the report lists.
    let harmonics = (1..=cfg.report_harmonics.max(1) as usize)
        .take_while(|h| *h as f64 * f0 < 0.98 * fs / 2.0)
        .count()
        .max(1);
    let mut models = Vec::with_capacity(refs.len());
    let mut residuals = Vec::with_capacity(refs.len());
    for &k in refs {
        let x = detrend(&d.motion_m[k]);
        let m = tone_model(&x, &d.gap[k], fs, f0, harmonics)?;
        residuals.push(x.iter().zip(&m).map(|(a, b)| a - b).collect::<Vec<f64>>());
        models.push(m);
    }
    // Prominence 0: the noiseless model always has its peak; only its position is wanted.
    let estimate = |s: &[Vec<f64>]| -> Option<f64> {
        let v: Vec<&[f64]> = s.iter().map(|x| x.as_slice()).collect();
        spectrum::dominant(&v, fs, cfg.band_hz, 0.0)
            .ok()
            .map(|p| p.frequency_hz)
    };
    let bias_hz = estimate(&models)? - f0;
    let n = d.grid.len as f64;
    let notch: Vec<f64> = (1..=harmonics).map(|h| h as f64 * f0 * n / fs).collect();
    let noise_sigma_hz = surrogate_sigma(&models, &residuals, &notch, cfg.seed, &estimate)?;
    let drift_sigma_hz = if fi.drifting && fi.windows.len() >= 2 {
        let f: Vec<f64> = fi.windows.iter().map(|w| w.frequency_hz).collect();
        std_dev(&f)
    } else {
        0.0
    };
    Some(FrequencyBudget {
        bias_hz,
        noise_sigma_hz,
        drift_sigma_hz,
        surrogates: SURROGATES,
    })
}

/// The corrected estimate and its 95 % interval: `ci` (the replicates' or first-order
/// interval around the uncorrected `f0`) moved by the bias correction, each side's noise
/// half-width the wider of the replicates' and the surrogates' (both measure the noise, the
/// surrogates with its real correlation: adding them would count it twice), combined in
/// quadrature with the drift and the uncertain share of the bias.
pub(super) fn corrected(
    f0: f64,
    ci: [f64; 2],
    budget: Option<&FrequencyBudget>,
) -> (f64, [f64; 2]) {
    let Some(b) = budget else {
        return (f0, ci);
    };
    let f = f0 - b.bias_hz;
    let noise = 1.96 * b.noise_sigma_hz;
    let extra = (1.96 * b.drift_sigma_hz).hypot(BIAS_UNCERTAINTY * b.bias_hz);
    let lo = (f0 - ci[0]).max(noise).hypot(extra);
    let hi = (ci[1] - f0).max(noise).hypot(extra);
    (f, [f - lo, f + hi])
}

/// Least-squares fit of `1, τ, cos(hφ), sin(hφ)` (h = 1..=harmonics, φ = 2π f t, constant
/// coefficients: a slope in the coefficients would absorb a frequency error, and the model
/// must sit exactly at `f_hz`) over the samples not in a gap; the model at every sample, gap
/// samples linearly interpolated between the model at the gap's edges as the series' own
/// are. `None` when the basis is rank-deficient.
fn tone_model(x: &[f64], gap: &[bool], fs: f64, f_hz: f64, harmonics: usize) -> Option<Vec<f64>> {
    let n = x.len();
    let p = 2 + 2 * harmonics;
    let basis = |j: usize| -> Vec<f64> {
        let tau = 2.0 * j as f64 / (n.max(2) - 1) as f64 - 1.0;
        let phi = std::f64::consts::TAU * f_hz * j as f64 / fs;
        let mut b = vec![1.0, tau];
        for h in 1..=harmonics {
            let (s, c) = (h as f64 * phi).sin_cos();
            b.push(c);
            b.push(s);
        }
        b
    };
    let used: Vec<usize> = (0..n).filter(|&j| !gap[j]).collect();
    if used.len() <= p + 2 {
        return None;
    }
    let a = DMatrix::from_fn(used.len(), p, |r, c| basis(used[r])[c]);
    let y = DVector::from_iterator(used.len(), used.iter().map(|&j| x[j]));
    let coef = (a.transpose() * &a).cholesky()?.solve(&(a.transpose() * y));
    let at = |j: usize| -> f64 { basis(j).iter().zip(coef.iter()).map(|(b, c)| b * c).sum() };
    let mut m: Vec<f64> = (0..n).map(at).collect();
    // Gap runs: the series there is a straight line between the observations around it (or
    // the nearest one held at the clip's ends); so is the model.
    let mut j = 0;
    while j < n {
        if !gap[j] {
            j += 1;
            continue;
        }
        let start = j;
        while j < n && gap[j] {
            j += 1;
        }
        let (before, after) = (start.checked_sub(1), (j < n).then_some(j));
        for i in start..j {
            m[i] = match (before, after) {
                (Some(b), Some(e)) => m[b] + (i - b) as f64 / (e - b) as f64 * (m[e] - m[b]),
                (Some(b), None) => m[b],
                (None, Some(e)) => m[e],
                (None, None) => m[i],
            };
        }
    }
    Some(m)
}

/// Standard deviation of the estimator over model-plus-surrogate series. Each surrogate
/// draws every Fourier coefficient of the noise as a complex Gaussian whose power is the
/// residual's periodogram smoothed over ±[`SMOOTH_BINS`] bins, and whose phase across the
/// stations is the residual's own times one random factor common to all (keeping the
/// stations' correlation along the span). The smoothing skips the bins within 1.5 of the
/// model's harmonics (`notch_bins`, in FFT bins): the fit took the noise there into the model,
/// and that noise, within the window's main lobe, is exactly what moves the peak; the
/// residual's own coefficients would leave it out. `None` with fewer than 10 surrogates that
/// gave a peak.
fn surrogate_sigma(
    models: &[Vec<f64>],
    residuals: &[Vec<f64>],
    notch_bins: &[f64],
    seed: u64,
    estimate: &(dyn Fn(&[Vec<f64>]) -> Option<f64> + Sync),
) -> Option<f64> {
    let n = models[0].len();
    if n < 4 {
        return None;
    }
    let fwd = forward_plan(n);
    let spectra: Vec<Vec<Complex<f64>>> = residuals
        .iter()
        .map(|r| {
            let mut buf = r.clone();
            let mut out = fwd.make_output_vec();
            fwd.process(&mut buf, &mut out)
                .expect("sizes from the plan");
            out
        })
        .collect();
    let bins = spectra[0].len();
    let notched = |j: usize| notch_bins.iter().any(|b| (j as f64 - b).abs() < 1.5);
    // Per station and bin: the residual's unit phase and the smoothed amplitude.
    let shape: Vec<Vec<Complex<f64>>> = spectra
        .iter()
        .map(|sp| {
            (0..bins)
                .map(|i| {
                    let lo = i.saturating_sub(SMOOTH_BINS).max(1);
                    let hi = (i + SMOOTH_BINS).min(bins - 1);
                    let (mut sum, mut cnt) = (0.0, 0usize);
                    for j in (lo..=hi).filter(|&j| !notched(j)) {
                        sum += sp[j].norm_sqr();
                        cnt += 1;
                    }
                    let power = if cnt > 0 {
                        sum / cnt as f64
                    } else {
                        sp[i].norm_sqr()
                    };
                    let norm = sp[i].norm();
                    let unit = if norm > 0.0 {
                        sp[i] / norm
                    } else {
                        Complex::new(1.0, 0.0)
                    };
                    unit * power.sqrt()
                })
                .collect()
        })
        .collect();
    let values: Vec<f64> = (0..SURROGATES)
        .into_par_iter()
        .filter_map(|s| {
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed ^ 0x5eed_f00d ^ (s as u64).wrapping_mul(0x9e37_79b9),
            );
            let last_real = n.is_multiple_of(2);
            let z: Vec<Complex<f64>> = (0..bins)
                .map(|i| {
                    let g = |r: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(r) };
                    if i == 0 {
                        Complex::new(0.0, 0.0)
                    } else if last_real && i == bins - 1 {
                        Complex::new(g(&mut rng), 0.0)
                    } else {
                        Complex::new(g(&mut rng), g(&mut rng)) * std::f64::consts::FRAC_1_SQRT_2
                    }
                })
                .collect();
            let inv = inverse_plan(n);
            let series: Vec<Vec<f64>> = models
                .iter()
                .zip(&shape)
                .map(|(m, sh)| {
                    let mut spec: Vec<Complex<f64>> =
                        sh.iter().zip(&z).map(|(a, b)| a * b).collect();
                    spec[0].im = 0.0;
                    if last_real {
                        spec[bins - 1].im = 0.0;
                    }
                    let mut out = inv.make_output_vec();
                    inv.process(&mut spec, &mut out)
                        .expect("sizes from the plan");
                    m.iter().zip(&out).map(|(a, r)| a + r / n as f64).collect()
                })
                .collect();
            estimate(&series)
        })
        .collect();
    (values.len() >= 10).then(|| std_dev(&values))
}

/// Sample standard deviation (0 for fewer than two values).
fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::series::TimeGrid;
    use crate::spectrum::Peak;

    /// 3.6 cycles of 0.3 Hz at 12.5 fps (lianyungang's 300 frames) with a 6 % second
    /// harmonic: few enough cycles for the image and the harmonic to pull the windowed peak.
    fn few_cycles(phase: f64) -> Displacement {
        let (fs, n, f) = (12.5, 150, 0.3);
        let x: Vec<f64> = (0..n)
            .map(|j| {
                let p = std::f64::consts::TAU * f * j as f64 / fs + phase;
                2.3 * p.sin() + 0.14 * (2.0 * p + 0.4).sin()
            })
            .collect();
        Displacement {
            stations_x_m: vec![0.0],
            grid: TimeGrid {
                t0_s: 0.0,
                fs_hz: fs,
                len: n,
            },
            motion_m: vec![x],
            static_z_m: vec![0.0],
            gap: vec![vec![false; n]],
            outside_share: vec![0.0],
        }
    }

    #[test]
    fn the_bias_correction_puts_the_truth_back_inside_the_interval() {
        let cfg = MeasureConfig::default();
        for phase in [0.0, 0.7, 1.9] {
            let d = few_cycles(phase);
            let p = spectrum::dominant(&[&d.motion_m[0]], 12.5, cfg.band_hz, 0.0).unwrap();
            let f0 = p.frequency_hz;
            let fi = FreqInfo {
                peak: Peak {
                    frequency_hz: f0,
                    prominence: p.prominence,
                },
                windows: Vec::new(),
                drifting: false,
                budget: None,
            };
            // The replicates' interval of a noiseless series is the 1e-5 Hz floor; the raw
            // peak is further than that from the truth.
            let old = [f0 - 1e-5, f0 + 1e-5];
            assert!(
                (f0 - 0.3).abs() > 2e-5,
                "phase {phase}: raw error {}",
                f0 - 0.3
            );
            assert!(!(old[0] <= 0.3 && 0.3 <= old[1]));
            let b = frequency_budget(&d, &[0], &fi, &cfg).expect("budget");
            let (f, ci) = corrected(f0, old, Some(&b));
            assert!(
                (f - 0.3).abs() < 0.2 * (f0 - 0.3).abs(),
                "phase {phase}: corrected {f} from {f0}"
            );
            assert!(ci[0] <= 0.3 && 0.3 <= ci[1], "phase {phase}: {ci:?}");
            assert!(
                ci[1] - ci[0] < 0.004,
                "half-width {}",
                0.5 * (ci[1] - ci[0])
            );
        }
    }

    #[test]
    fn gaps_are_interpolated_in_the_model_as_in_the_series() {
        let x: Vec<f64> = (0..100).map(|j| (0.2 * j as f64).sin()).collect();
        let mut gap = vec![false; 100];
        gap[40..50].iter_mut().for_each(|g| *g = true);
        let fs = 10.0;
        let m = tone_model(&x, &gap, fs, 2.0 / std::f64::consts::TAU * fs / 10.0, 1).unwrap();
        for j in 41..50 {
            let line = m[39] + (j - 39) as f64 / 11.0 * (m[50] - m[39]);
            assert!((m[j] - line).abs() < 1e-12);
        }
        assert!((m[10] - x[10]).abs() < 1e-9, "{} vs {}", m[10], x[10]);
    }
}
