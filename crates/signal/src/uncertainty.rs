//! Uncertainty: the sensor noise model, the Monte-Carlo draws, the intervals, and the
//! paper's first-order propagation (§5.2).
//!
//! **Monte Carlo** (the reported 95 % intervals). Each replicate
//! 1. draws a sensor error from the noise model — range: the accuracy-class bias plus the
//!    mean of the per-reading noise over the readings used (`σ/√n`); pitch: mounting bias plus
//!    mean noise; azimuth relative to the span: the gimbal yaw bias and the span azimuth's
//!    survey error, or the vanishing point's own uncertainty when it replaced the survey —
//!    and re-solves the geometry with it (exact, not linearised);
//! 2. re-maps every centreline, rebuilds the displacement series, and replaces their noise by
//!    a resampling of the fit residuals (the series minus its low-pass model, resampled over
//!    time indices, the same index for every station so the along-span correlation of a
//!    tracker's errors is kept; scaled up for the in-band share the low-pass removed);
//! 3. re-estimates frequency, amplitude and spacing.
//!
//! The interval is the basic bootstrap interval `[2θ̂ − q97.5, 2θ̂ − q2.5]` around the
//! estimate (with replicate deviations taken from the same estimator run on the same station
//! subset), which also corrects a bias of the estimator (e.g. a maximum over noisy windows
//! reads high) to first order.
//!
//! **First order** (as the paper): `σ_A² = (∂A/∂Z)² σ_Z² + (∂A/∂θ)² σ_θ² + (∂A/∂Δu)² σ_Δu²`, the
//! partial derivatives by central differences of the whole estimate (∂A/∂Δu = metres per
//! pixel at the amplitude station), reported beside the Monte-Carlo figure.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The sensors' noise, as the device's specification (or the user) states it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Per-reading laser noise (standard deviation), metres; `None`: estimated from the
    /// readings themselves (their short-term scatter), or 1 m (the paper's figure) when there
    /// are too few.
    pub range_sigma_m: Option<f64>,
    /// Standard deviation of the laser's constant bias (its accuracy class), metres.
    pub range_bias_sigma_m: f64,
    /// Per-reading gimbal angle noise, degrees.
    pub angle_sigma_deg: f64,
    /// Standard deviation of the gimbal's constant mounting bias (pitch and yaw each), degrees.
    pub angle_bias_sigma_deg: f64,
    /// Standard deviation of `span_azimuth_deg` from the site survey, degrees.
    pub span_azimuth_sigma_deg: f64,
    /// Centreline jitter in pixels; `None`: taken from the residuals of the displacement
    /// series about their smooth model (the default, and what the Monte Carlo resamples).
    pub pixel_sigma_px: Option<f64>,
    /// Accuracy of the camera's frame clock, parts per million (standard deviation): frame
    /// times are `index / fps`, and a crystal running fast by ε makes every frequency read
    /// high by the same fraction. Typical crystals hold ±20-100 ppm.
    pub clock_ppm: f64,
    /// Largest minor/major axis ratio assumed for the across-span part of a galloping orbit,
    /// which one camera looking across the span cannot see. It widens the spacing intervals of
    /// phases that lie side by side (where that motion changes their distance) by this ratio
    /// times their half amplitudes, projected on the direction between them. Field orbits are
    /// mostly vertical (the simulator's field presets use 0.1; the range is 0-0.5); 0
    /// asserts purely vertical motion.
    pub unobserved_orbit_axis_ratio: f64,
}

impl Default for NoiseModel {
    /// The paper's device (Table 1 / §5.2): a laser of accuracy class < 1 m, a gimbal of
    /// 0.3 arc-second encoders; biases of a careful set-up.
    fn default() -> Self {
        NoiseModel {
            range_sigma_m: None,
            range_bias_sigma_m: 0.3,
            angle_sigma_deg: 0.3 / 3600.0,
            angle_bias_sigma_deg: 0.05,
            span_azimuth_sigma_deg: 0.2,
            pixel_sigma_px: None,
            clock_ppm: 50.0,
            unobserved_orbit_axis_ratio: 0.3,
        }
    }
}

impl NoiseModel {
    /// Checks that every value is finite and not negative; names the field.
    pub fn validate(&self) -> Result<(), NoiseError> {
        let opt = |v: Option<f64>| v.unwrap_or(0.0);
        for (field, value) in [
            ("range_sigma_m", opt(self.range_sigma_m)),
            ("range_bias_sigma_m", self.range_bias_sigma_m),
            ("angle_sigma_deg", self.angle_sigma_deg),
            ("angle_bias_sigma_deg", self.angle_bias_sigma_deg),
            ("span_azimuth_sigma_deg", self.span_azimuth_sigma_deg),
            ("pixel_sigma_px", opt(self.pixel_sigma_px)),
            ("clock_ppm", self.clock_ppm),
            (
                "unobserved_orbit_axis_ratio",
                self.unobserved_orbit_axis_ratio,
            ),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(NoiseError::NotNonNegative { field, value });
            }
        }
        if self.unobserved_orbit_axis_ratio > 1.0 {
            return Err(NoiseError::AxisRatioAboveOne(
                self.unobserved_orbit_axis_ratio,
            ));
        }
        Ok(())
    }
}

/// A value of the [`NoiseModel`] out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NoiseError {
    /// A standard deviation (or the axis ratio) is negative or not finite.
    #[error("noise.{field} = {value} must be a finite number >= 0")]
    NotNonNegative {
        /// The field's name in [`NoiseModel`].
        field: &'static str,
        /// Its value (`None` fields read as 0).
        value: f64,
    },
    /// `unobserved_orbit_axis_ratio` is above 1 (it is minor over major axis).
    #[error("noise.unobserved_orbit_axis_ratio = {0} must be <= 1 (minor over major axis)")]
    AxisRatioAboveOne(f64),
}

/// The standard deviations actually used for one clip (the noise model resolved against the
/// data), reported with the results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EffectiveSigmas {
    /// Per-reading laser noise used, metres.
    pub range_reading_m: f64,
    /// Where that came from: "model", "readings" or "paper default".
    pub range_reading_source: String,
    /// Laser readings averaged into the plane placement.
    pub range_readings: usize,
    /// Uncertainty of the mean range (bias and averaged noise), metres.
    pub range_m: f64,
    /// Uncertainty of the pitch (bias and averaged noise), degrees.
    pub pitch_deg: f64,
    /// Uncertainty of the azimuth relative to the span, degrees.
    pub azimuth_deg: f64,
    /// Relative uncertainty of the frame clock (a frequency scale), parts per million.
    pub clock_ppm: f64,
}

/// One replicate's sensor error, radians and metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorDraw {
    /// Range error, metres.
    pub range_m: f64,
    /// Pitch error, radians.
    pub pitch_rad: f64,
    /// Azimuth error, radians.
    pub azimuth_rad: f64,
    /// Relative frame-clock error (frequencies scale by `1 + clock`).
    pub clock: f64,
}

impl EffectiveSigmas {
    /// Draws a sensor error.
    pub fn draw(&self, rng: &mut impl Rng) -> SensorDraw {
        let mut n = || -> f64 { StandardNormal.sample(rng) };
        SensorDraw {
            range_m: self.range_m * n(),
            pitch_rad: self.pitch_deg.to_radians() * n(),
            azimuth_rad: self.azimuth_deg.to_radians() * n(),
            clock: self.clock_ppm * 1e-6 * n(),
        }
    }
}

/// Summary of a Monte-Carlo distribution, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McSummary {
    /// Replicates that gave a value.
    pub replicates: usize,
    /// Replicates that failed (e.g. no peak found); a large share makes the interval suspect.
    pub failed: usize,
    /// Standard deviation of the replicates.
    pub sigma: f64,
    /// Mean replicate minus the same estimator on the measured data (the bias the interval
    /// corrects).
    pub bias: f64,
}

/// The basic bootstrap 95 % interval around `estimate` from replicate values and the
/// estimator's value in the bootstrap world (`reference`: the same estimator on the smooth
/// models the replicates were drawn around). The interval is never narrower than
/// `estimate ± floor` (the precision the value is reported to: a quantity pinned by an
/// assumption, e.g. a spacing equal to an assumed plane offset, would otherwise get a
/// zero-width interval). Returns the interval and the summary; `None` with fewer than 10
/// values.
pub fn basic_interval(
    estimate: f64,
    reference: f64,
    replicates: &[f64],
    failed: usize,
    floor: f64,
) -> Option<([f64; 2], McSummary)> {
    if replicates.len() < 10 {
        return None;
    }
    let mut v = replicates.to_vec();
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        // Linear interpolation between order statistics (numpy's default).
        let h = (v.len() - 1) as f64 * p;
        let i = h.floor() as usize;
        let j = (i + 1).min(v.len() - 1);
        v[i] + (h - i as f64) * (v[j] - v[i])
    };
    let lo = estimate - (q(0.975) - reference);
    let hi = estimate - (q(0.025) - reference);
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sigma = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    Some((
        [lo.min(estimate - floor), hi.max(estimate + floor)],
        McSummary {
            replicates: v.len(),
            failed,
            sigma,
            bias: mean - reference,
        },
    ))
}

/// The paper's first-order budget for one quantity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FirstOrder {
    /// Contribution of the range, `|∂q/∂Z| σ_Z`, in the quantity's unit.
    pub range: f64,
    /// Contribution of the pitch, `|∂q/∂θ| σ_θ`.
    pub pitch: f64,
    /// Contribution of the image jitter, `|∂q/∂Δu| σ_Δu`.
    pub pixel: f64,
    /// Root sum of squares.
    pub total: f64,
    /// σ_Z used, metres.
    pub sigma_range_m: f64,
    /// σ_θ used, degrees.
    pub sigma_pitch_deg: f64,
    /// σ_Δu used, pixels.
    pub sigma_pixel_px: f64,
}

impl FirstOrder {
    /// Combines the three sensitivities with their standard deviations.
    pub fn new(
        d_range: f64,
        d_pitch_per_rad: f64,
        d_pixel: f64,
        sigma_range_m: f64,
        sigma_pitch_deg: f64,
        sigma_pixel_px: f64,
    ) -> Self {
        let range = (d_range * sigma_range_m).abs();
        let pitch = (d_pitch_per_rad * sigma_pitch_deg.to_radians()).abs();
        let pixel = (d_pixel * sigma_pixel_px).abs();
        FirstOrder {
            range,
            pitch,
            pixel,
            total: (range * range + pitch * pitch + pixel * pixel).sqrt(),
            sigma_range_m,
            sigma_pitch_deg,
            sigma_pixel_px,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn basic_interval_covers_a_known_distribution() {
        // Replicates N(10, 1): interval about +-1.96 around the estimate.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let reps: Vec<f64> = (0..4000)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                10.0 + z
            })
            .collect::<Vec<f64>>();
        let (ci, s) = basic_interval(10.5, 10.0, &reps, 3, 0.001).unwrap();
        assert!((ci[0] - (10.5 - 1.96)).abs() < 0.1, "{ci:?}");
        assert!((ci[1] - (10.5 + 1.96)).abs() < 0.1, "{ci:?}");
        assert!((s.sigma - 1.0).abs() < 0.05 && s.failed == 3);
        assert!(basic_interval(1.0, 1.0, &reps[..5], 0, 0.0).is_none());
        // A degenerate distribution still gets the floor.
        let (ci, _) = basic_interval(5.0, 5.0, &[5.0; 50], 0, 0.001).unwrap();
        assert_eq!(ci, [4.999, 5.001]);
    }

    #[test]
    fn first_order_matches_the_paper_budget() {
        // §5.2's budget: 0.35 m from ranging (σ_Z = 1 m), 0.02 m from the PTZ (σ_θ = 0.3"),
        // 0.049 m/px × 2 px of jitter; combined ≈ 0.36 m (the paper rounds to ±0.37 m).
        let f = FirstOrder::new(
            0.35,
            0.02 / 1.45e-6,
            0.049,
            1.0,
            1.45e-6f64.to_degrees(),
            2.0,
        );
        assert!((f.range - 0.35).abs() < 1e-12);
        assert!((f.pitch - 0.02).abs() < 1e-9);
        assert!((f.pixel - 0.098).abs() < 1e-12);
        assert!((f.total - 0.3640).abs() < 1e-3, "{}", f.total);
    }

    #[test]
    fn noise_model_validation_names_the_field() {
        let mut m = NoiseModel::default();
        m.validate().unwrap();
        m.angle_bias_sigma_deg = -1.0;
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("angle_bias_sigma_deg"));
        let m = NoiseModel {
            unobserved_orbit_axis_ratio: 1.5,
            ..Default::default()
        };
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("unobserved_orbit_axis_ratio = 1.5"));
    }
}
