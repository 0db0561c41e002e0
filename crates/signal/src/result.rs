//! What stage 4b reports: plain, serialisable result types (the report writer turns them into
//! `report.json`). Every number is finite; what cannot be measured is a
//! [`Quantity::NotMeasurable`] with its reason.
//!
//! Units are in the field names. Stations (`x_m`) are metres along the span (tower A -> B)
//! from the laser's aim point; heights are metres above the camera centre; times are seconds
//! from the first frame.

use crate::adf::AdfResult;
use crate::quality::Quality;
use crate::quantity::Quantity;
use crate::spectrum::Harmonic;
use crate::uncertainty::{EffectiveSigmas, FirstOrder, McSummary, NoiseModel};
use gallop_geometry::{GeometryReport, Mapping, PlaneReport};
use serde::{Deserialize, Serialize};

/// Everything measured on one clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// The pixel-to-metre mapping used.
    pub mapping: Mapping,
    /// What the geometry stage decided (span direction, range, planes, vanishing point, IPM);
    /// `None` when the sensors left no metric scale (then only frequencies and stationarity are
    /// measured, from the motion in pixels).
    pub geometry: Option<GeometryReport>,
    /// Rate of the uniform time base, Hz.
    pub analysis_fps: f64,
    /// Length of the analysed clip, seconds.
    pub duration_s: f64,
    /// The conductors (input indices) in spatial order: nearest plane first, then top down.
    pub order: Vec<usize>,
    /// One entry per conductor, in input order.
    pub conductors: Vec<ConductorResult>,
    /// One entry per analysed pair: every pair in spatial order, neighbours first, unless the
    /// caller chose pairs.
    pub pairs: Vec<PairResult>,
    /// How the intervals were obtained.
    pub uncertainty: UncertaintyReport,
    /// Things the user should know (assumptions, Nyquist, gaps, fallbacks).
    pub warnings: Vec<String>,
}

impl Measurement {
    /// Marks every value that rests on the metric scale (each conductor's amplitude, each
    /// pair's spacing) suspect for `code`, leaving values that are not measurable as they are:
    /// what a doubt about the sensors or the camera does to a clip.
    pub fn flag_metric(&mut self, code: &str, message: &str) {
        let values = self
            .conductors
            .iter_mut()
            .map(|c| (&mut c.quality, "amplitude_m"))
            .chain(
                self.pairs
                    .iter_mut()
                    .map(|p| (&mut p.quality, "min_spacing_m")),
            );
        for (q, value) in values {
            if q.of(value) != crate::quality::Status::NotMeasurable {
                q.flag(value, crate::quality::Status::Suspect, code, message);
            }
        }
    }
}

/// A place on the span.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Station {
    /// Metres along the span from the laser's aim point (+ towards tower B).
    pub x_m: f64,
    /// Where it is imaged on the first tracked frame, `[u_px, v_px]` (distorted pixels).
    pub pixel_first_frame: Option<[f64; 2]>,
}

/// One conductor's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConductorResult {
    /// Index in the input.
    pub conductor: usize,
    /// Its plane (measured or assumed); `None` without a metric scale.
    pub plane: Option<PlaneReport>,
    /// Tracking coverage.
    pub track: TrackSummary,
    /// The station grid the series were built on (absent when there is none).
    pub stations: Option<StationGrid>,
    /// Full (peak-to-trough) galloping amplitude.
    pub amplitude: Quantity<Amplitude>,
    /// Dominant galloping frequency.
    pub frequency: Quantity<Frequency>,
    /// Stationarity test and, when it fails, the frequency per sub-window.
    pub stationarity: Quantity<Stationarity>,
    /// The displacement series at the amplitude station (for `displacement.csv` and the
    /// amplitude-time plot).
    pub displacement: Option<DisplacementSeries>,
    /// The self-checks' verdict on `amplitude_m`, `frequency_hz` and `stationary`.
    pub quality: Quality,
}

impl ConductorResult {
    /// How much the displacement at the amplitude station moves beyond the smooth galloping
    /// model, as a robust standard deviation, metres (camera shake, tracking jitter); `None`
    /// without a displacement series.
    pub fn motion_noise_m(&self) -> Option<f64> {
        let d = self.displacement.as_ref()?;
        let residual: Vec<f64> = d
            .displacement_m
            .iter()
            .zip(&d.smoothed_m)
            .zip(&d.gap)
            .filter(|(_, &g)| !g)
            .map(|((x, s), _)| x - s)
            .collect();
        (!residual.is_empty()).then(|| gallop_imgproc::stats::robust_sigma(&residual))
    }

    /// Widens the amplitude's interval for camera shake that could not be removed: the
    /// sliding-window peak-to-trough reads the shake's extremes as galloping, so the
    /// amplitude may be high by up to four deviations of the motion noise (and low by one).
    /// Returns the noise used, metres.
    pub fn widen_for_shake(&mut self) -> Option<f64> {
        let sigma_m = self.motion_noise_m()?;
        let crate::quantity::Quantity::Measured(a) = &mut self.amplitude else {
            return None;
        };
        a.ci95_m = [
            (a.ci95_m[0] - 4.0 * sigma_m).max(0.0),
            a.ci95_m[1] + sigma_m,
        ];
        Some(sigma_m)
    }
}

/// How much of the clip the conductor was tracked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackSummary {
    /// Frames in the clip.
    pub frames: usize,
    /// Frames with a centreline that could be mapped.
    pub mapped: usize,
    /// `mapped / frames`.
    pub mapped_fraction: f64,
    /// Time spans `[start_s, end_s]` of consecutive frames without a mapped centreline.
    pub lost_s: Vec<[f64; 2]>,
}

/// The station grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StationGrid {
    /// First station, metres from the laser's aim point.
    pub first_x_m: f64,
    /// Last station.
    pub last_x_m: f64,
    /// Number of stations.
    pub count: usize,
}

/// The full galloping amplitude of a conductor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Amplitude {
    /// Largest peak-to-trough vertical motion over the stations and the clip's windows, metres.
    pub amplitude_m: f64,
    /// 95 % interval, metres (Monte Carlo, basic bootstrap; ±1.96 σ of the first-order budget
    /// when the Monte Carlo is off).
    pub ci95_m: [f64; 2],
    /// Where along the span it occurs.
    pub station: Station,
    /// Centre of the window where it occurs, seconds.
    pub time_s: f64,
    /// Length of the sliding window, seconds.
    pub window_s: f64,
    /// The amplitude at every station (the along-span profile).
    pub profile: Vec<ProfilePoint>,
    /// The amplitude at the amplitude station per window (the amplitude-time curve).
    pub envelope: Vec<EnvelopePoint>,
    /// The paper's first-order budget (§5.2).
    pub first_order: FirstOrder,
    /// The Monte-Carlo distribution behind the interval (`None` when the Monte Carlo was
    /// switched off and the interval is the first-order one).
    pub monte_carlo: Option<McSummary>,
    /// How far below the interval's lower end was moved for the orbit's across-span motion,
    /// which one camera reads as height (`noise.unobserved_orbit_axis_ratio`), metres.
    #[serde(default)]
    pub unobserved_motion_m: f64,
}

/// Amplitude at one station.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    /// Station, metres from the laser's aim point.
    pub x_m: f64,
    /// Largest peak-to-trough there, metres.
    pub amplitude_m: f64,
}

/// Amplitude in one window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvelopePoint {
    /// Window centre, seconds.
    pub t_s: f64,
    /// Peak-to-trough in that window, metres.
    pub amplitude_m: f64,
}

/// The dominant galloping frequency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frequency {
    /// Dominant frequency in the galloping band, Hz (sub-bin refined).
    pub frequency_hz: f64,
    /// 95 % interval, Hz.
    pub ci95_hz: [f64; 2],
    /// FFT bin width of the clip, `fs / N`, Hz (the paper's "resolution").
    pub bin_width_hz: f64,
    /// Galloping cycles in the clip at this frequency.
    pub cycles: f64,
    /// Peak power over the band's median power.
    pub prominence: f64,
    /// Nyquist frequency of the analysis rate, Hz.
    pub nyquist_hz: f64,
    /// Harmonics of the fundamental at the amplitude station.
    pub harmonics: Vec<Harmonic>,
    /// The amplitude spectrum at the amplitude station, for the plot (empty without a metric
    /// scale, as are the harmonics: their amplitudes would have no unit).
    pub spectrum: SpectrumSeries,
    /// The Monte-Carlo distribution behind the interval (`None` when the Monte Carlo was
    /// switched off and the interval is the first-order one).
    pub monte_carlo: Option<McSummary>,
    /// The estimator's own error on this clip, which the replicates cannot see (`None` when
    /// it could not be computed; the interval is then the replicates' alone).
    #[serde(default)]
    pub budget: Option<FrequencyBudget>,
}

/// The frequency estimator's error on one clip beyond the noise the Monte-Carlo replicates
/// resample: the bias of the windowed peak for a motion of the measured shape (the leakage of
/// the negative-frequency image and the harmonics over few cycles), the noise with its real
/// correlation, and a drift. `frequency_hz` is already corrected by `bias_hz`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrequencyBudget {
    /// The estimator on a noiseless model of the measured motion minus the model's frequency,
    /// Hz (subtracted from the reported frequency).
    pub bias_hz: f64,
    /// Standard deviation of the estimator over the model plus Gaussian surrogates of its
    /// residuals with their smoothed spectrum (their colour, correlated errors included), Hz.
    pub noise_sigma_hz: f64,
    /// Standard deviation of the sub-window frequencies when the frequency drifts, else 0, Hz.
    pub drift_sigma_hz: f64,
    /// Surrogate series run.
    pub surrogates: usize,
}

/// An amplitude spectrum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpectrumSeries {
    /// Station the spectrum was taken at, metres from the laser's aim point.
    pub station_x_m: f64,
    /// Frequencies, Hz.
    pub frequency_hz: Vec<f64>,
    /// Sinusoid amplitude (half peak-to-trough) at each frequency, metres.
    pub amplitude_m: Vec<f64>,
}

/// The augmented Dickey-Fuller test of the displacement and the frequency per sub-window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stationarity {
    /// The test (constant, AIC lag, MacKinnon p-value), on the amplitude station's series.
    pub adf: AdfResult,
    /// Station tested, metres from the laser's aim point.
    pub station_x_m: f64,
    /// `p <= alpha`: the unit-root hypothesis is rejected, the series is stationary.
    pub stationary: bool,
    /// The significance level used.
    pub alpha: f64,
    /// Frequency per sub-window, when `p > alpha` (or when asked for always).
    pub windows: Vec<WindowFrequency>,
}

/// The dominant frequency in one sub-window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowFrequency {
    /// Window start, seconds.
    pub start_s: f64,
    /// Window end, seconds.
    pub end_s: f64,
    /// Dominant frequency there, Hz.
    pub frequency_hz: f64,
}

/// The displacement series at one station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DisplacementSeries {
    /// Station, metres from the laser's aim point.
    pub station_x_m: f64,
    /// Sample times (uniform), seconds.
    pub t_s: Vec<f64>,
    /// Vertical displacement from the static shape, metres.
    pub displacement_m: Vec<f64>,
    /// Its low-pass model (fundamental and harmonics band), metres.
    pub smoothed_m: Vec<f64>,
    /// Samples interpolated across a tracking or sensor gap.
    pub gap: Vec<bool>,
}

/// One pair of conductors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairResult {
    /// First conductor index.
    pub a: usize,
    /// Second conductor index.
    pub b: usize,
    /// Whether the two are spatial neighbours (no conductor between them in `order`).
    pub adjacent: bool,
    /// Their minimum spacing.
    pub spacing: Quantity<Spacing>,
    /// The self-checks' verdict on `min_spacing_m`.
    pub quality: Quality,
}

/// Minimum inter-phase spacing of a pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spacing {
    /// Smallest 3D distance between the two centrelines at one station over the clip, metres.
    pub min_spacing_m: f64,
    /// 95 % interval, metres.
    pub ci95_m: [f64; 2],
    /// When, seconds.
    pub time_s: f64,
    /// Where.
    pub station: Station,
    /// Distance at rest (static shapes) at that station, metres.
    pub static_spacing_m: f64,
    /// Horizontal distance between the two conductors' planes, metres.
    pub plane_offset_m: f64,
    /// What the planes rest on (measurement or assumption), for both conductors.
    pub basis: String,
    /// The paper's first-order budget.
    pub first_order: FirstOrder,
    /// The Monte-Carlo distribution behind the interval (`None` when the Monte Carlo was
    /// switched off and the interval is the first-order one).
    pub monte_carlo: Option<McSummary>,
    /// Half-width added to the interval for the orbits' across-span motion, which one camera
    /// does not see (`noise.unobserved_orbit_axis_ratio`), metres.
    #[serde(default)]
    pub unobserved_motion_m: f64,
    /// The spacing over the clip at the minimum's station (the spacing-time curve).
    #[serde(default)]
    pub series: SpacingSeries,
}

/// A pair's spacing over time at one station, from the smoothed heights the minimum is read
/// from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SpacingSeries {
    /// The station, metres from the laser's aim point.
    pub station_x_m: f64,
    /// Sample times, seconds from the first frame.
    pub t_s: Vec<f64>,
    /// The spacing, metres; `null` where either conductor is in a gap.
    pub spacing_m: Vec<Option<f64>>,
}

/// How the intervals were made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UncertaintyReport {
    /// The noise model as configured.
    pub noise: NoiseModel,
    /// The standard deviations it resolved to on this clip.
    pub effective: EffectiveSigmas,
    /// Centreline jitter per conductor from the residuals, pixels at the amplitude station.
    pub pixel_jitter_px: Vec<Option<f64>>,
    /// Monte-Carlo replicates.
    pub replicates: usize,
    /// Seed of the replicates.
    pub seed: u64,
    /// One sentence on the method.
    pub method: String,
}
