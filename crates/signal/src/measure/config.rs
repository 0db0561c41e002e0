//! The settings of stage 4b and their checks.

use crate::amplitude::AmplitudeOptions;
use crate::series::StaticShape;
use crate::uncertainty::{NoiseError, NoiseModel};
use gallop_geometry::{GeometryConfig, GeometryError};

/// Settings of stage 4b (and the geometry it runs first).
#[derive(Debug, Clone, PartialEq)]
pub struct MeasureConfig {
    /// The geometry stage's settings (mapping, span azimuth, laser conductor, planes).
    pub geometry: GeometryConfig,
    /// Span stations per conductor.
    pub stations: usize,
    /// How the static shape is removed.
    pub static_shape: StaticShape,
    /// The galloping band searched for the dominant peak, Hz.
    pub band_hz: [f64; 2],
    /// Least peak/median power ratio for a dominant peak.
    pub min_prominence: f64,
    /// Fewest galloping cycles in the clip for frequency, amplitude and stationarity.
    pub min_cycles: f64,
    /// Least share of frames with a mapped centreline for a conductor to be measured.
    pub min_tracked_fraction: f64,
    /// The sliding-window amplitude model.
    pub amplitude: AmplitudeOptions,
    /// Highest harmonic order listed.
    pub report_harmonics: u32,
    /// Significance level of the ADF test.
    pub adf_alpha: f64,
    /// Sub-windows for the frequency-drift analysis.
    pub drift_windows: usize,
    /// List the sub-window frequencies even when the ADF test finds the series stationary.
    pub always_drift_windows: bool,
    /// Pairs whose spacing is measured; `None`: every pair, in spatial order (neighbours
    /// first), whatever order the conductors were tapped in.
    pub pairs: Option<Vec<[usize; 2]>>,
    /// The sensors' noise.
    pub noise: NoiseModel,
    /// Monte-Carlo replicates: at least 20, or 0 for first-order intervals only (much faster;
    /// the frequency interval is then the Cramér-Rao bound of a tone in the residual noise).
    pub monte_carlo: usize,
    /// Stations per conductor in each Monte-Carlo replicate (a subset, for speed; it always
    /// holds the nominal amplitude station).
    pub mc_stations: usize,
    /// Seed of the replicates.
    pub seed: u64,
    /// Points of the spectrum series.
    pub spectrum_points: usize,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        MeasureConfig {
            geometry: GeometryConfig::default(),
            stations: 200,
            static_shape: StaticShape::Mean,
            band_hz: [0.05, 5.0],
            min_prominence: 20.0,
            min_cycles: 3.0,
            min_tracked_fraction: 0.5,
            amplitude: AmplitudeOptions::default(),
            report_harmonics: 5,
            adf_alpha: 0.05,
            drift_windows: 4,
            always_drift_windows: false,
            pairs: None,
            noise: NoiseModel::default(),
            monte_carlo: 200,
            mc_stations: 40,
            seed: 1,
            spectrum_points: 600,
        }
    }
}

/// Why a clip cannot be measured at all (per-quantity failures are
/// [`crate::Quantity::NotMeasurable`] instead).
#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    /// The geometry could not be solved.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// Too few frames for any analysis.
    #[error("the clip has {0} frame(s); at least 16 are needed")]
    TooFewFrames(usize),
    /// A setting is out of range.
    #[error(transparent)]
    BadOption(#[from] SettingError),
}

/// A [`MeasureConfig`] setting out of range: the variant names the setting and holds its
/// value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingError {
    /// `stations` is below 4.
    #[error("setting stations = {0}: need at least 4")]
    Stations(usize),
    /// `band_hz` is not `0 < low < high` (both finite).
    #[error("setting band_hz = {}..{}: need 0 < low < high", .0[0], .0[1])]
    BandHz([f64; 2]),
    /// `min_prominence` is below 1 or not finite.
    #[error("setting min_prominence = {0}: need >= 1")]
    MinProminence(f64),
    /// `min_cycles` is below 1 or not finite.
    #[error("setting min_cycles = {0}: need >= 1")]
    MinCycles(f64),
    /// `min_tracked_fraction` is outside 0..1.
    #[error("setting min_tracked_fraction = {0}: need 0..1")]
    MinTrackedFraction(f64),
    /// `amplitude.window_cycles` is below 1 or not finite.
    #[error("setting amplitude.window_cycles = {0}: need >= 1")]
    AmplitudeWindowCycles(f64),
    /// `amplitude.harmonics` is outside 1..8.
    #[error("setting amplitude.harmonics = {0}: need 1..8")]
    AmplitudeHarmonics(usize),
    /// `amplitude.max_gap_fraction` is outside 0..1 (1 excluded).
    #[error("setting amplitude.max_gap_fraction = {0}: need 0..1")]
    AmplitudeMaxGapFraction(f64),
    /// `adf_alpha` is not strictly between 0 and 1.
    #[error("setting adf_alpha = {0}: need 0 < alpha < 1")]
    AdfAlpha(f64),
    /// `drift_windows` is below 2.
    #[error("setting drift_windows = {0}: need at least 2")]
    DriftWindows(usize),
    /// `monte_carlo` is 1..20: too few replicates for a 95 % interval.
    #[error("setting monte_carlo = {0}: need at least 20 replicates for a 95 % interval (or 0 for first-order intervals)")]
    MonteCarlo(usize),
    /// `mc_stations` is below 4.
    #[error("setting mc_stations = {0}: need at least 4")]
    McStations(usize),
    /// A value of the noise model is out of range.
    #[error("setting noise = : {0}")]
    Noise(NoiseError),
    /// A pair names a conductor that does not exist, or the same conductor twice.
    #[error("setting pairs = [{}, {}]: need two different conductors below {conductors}", .pair[0], .pair[1])]
    Pairs {
        /// The pair at fault.
        pair: [usize; 2],
        /// Number of conductors in the clip.
        conductors: usize,
    },
}

impl MeasureConfig {
    /// The pairs whose spacing is measured and whether each joins spatial neighbours:
    /// `pairs`, or every pair in spatial `order` (neighbours first).
    pub(super) fn analysed_pairs(&self, order: &[usize]) -> (Vec<[usize; 2]>, Vec<bool>) {
        match &self.pairs {
            Some(p) => (
                p.clone(),
                p.iter()
                    .map(|&q| super::order::adjacent(order, q))
                    .collect(),
            ),
            None => super::order::pairs_in_order(order).into_iter().unzip(),
        }
    }

    /// Checks every setting for a clip of `conductors` conductors, naming the first one out of
    /// range.
    pub(super) fn validate(&self, conductors: usize) -> Result<(), SettingError> {
        if self.stations < 4 {
            return Err(SettingError::Stations(self.stations));
        }
        let [lo, hi] = self.band_hz;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
            return Err(SettingError::BandHz(self.band_hz));
        }
        if !(self.min_prominence.is_finite() && self.min_prominence >= 1.0) {
            return Err(SettingError::MinProminence(self.min_prominence));
        }
        if !(self.min_cycles.is_finite() && self.min_cycles >= 1.0) {
            return Err(SettingError::MinCycles(self.min_cycles));
        }
        if !(0.0..=1.0).contains(&self.min_tracked_fraction) {
            return Err(SettingError::MinTrackedFraction(self.min_tracked_fraction));
        }
        let a = &self.amplitude;
        if !(a.window_cycles.is_finite() && a.window_cycles >= 1.0) {
            return Err(SettingError::AmplitudeWindowCycles(a.window_cycles));
        }
        if !(1..=8).contains(&a.harmonics) {
            return Err(SettingError::AmplitudeHarmonics(a.harmonics));
        }
        if !(0.0..1.0).contains(&a.max_gap_fraction) {
            return Err(SettingError::AmplitudeMaxGapFraction(a.max_gap_fraction));
        }
        if !(self.adf_alpha > 0.0 && self.adf_alpha < 1.0) {
            return Err(SettingError::AdfAlpha(self.adf_alpha));
        }
        if self.drift_windows < 2 {
            return Err(SettingError::DriftWindows(self.drift_windows));
        }
        if (1..20).contains(&self.monte_carlo) {
            return Err(SettingError::MonteCarlo(self.monte_carlo));
        }
        if self.mc_stations < 4 {
            return Err(SettingError::McStations(self.mc_stations));
        }
        self.noise.validate().map_err(SettingError::Noise)?;
        if let Some(p) = &self.pairs {
            for &[a, b] in p {
                if a >= conductors || b >= conductors || a == b {
                    return Err(SettingError::Pairs {
                        pair: [a, b],
                        conductors,
                    });
                }
            }
        }
        Ok(())
    }
}
