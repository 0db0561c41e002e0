//! The contour stage's settings; the defaults are the paper's.

use gallop_imgproc::curve::CurveModel;
use gallop_imgproc::InvalidSetting;

/// How group statistics are turned into Z-scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZScore {
    /// (x - median) / (1.4826 MAD): not diluted by the outliers it looks for.
    Robust,
    /// (x - mean) / std, as the paper writes it.
    Classic,
}

/// Settings of the contour stage; [`Default`] gives the paper's values.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ContourConfig {
    /// K: number of equal sub-intervals along u for the local fits (paper: 10-20).
    pub groups: usize,
    /// Degree of each group's local least-squares polynomial.
    pub local_order: usize,
    /// Whether groups and points are rejected by Z-score at all (ablation switch).
    pub z_rejection: bool,
    /// The |z| above which a group (or a point) is rejected (paper: 3).
    pub z_threshold: f64,
    /// Robust or classic Z-scores.
    pub z_score: ZScore,
    /// The global smooth fit.
    pub global: CurveModel,
    /// Number of resampled output points (paper: 200).
    pub points: usize,
    /// Components smaller than this many pixels are dropped.
    pub min_component_px: usize,
    /// Components smaller than this fraction of the largest are dropped.
    pub min_component_frac: f64,
    /// Gaps up to this many rows inside a column are closed (holes in a wide mask, and the
    /// sky between the sub-conductors of a bundle, a few pixels apart).
    pub close_gap_px: u32,
    /// Intensity-weighted sub-pixel centre across the conductor (needs the luma plane).
    pub subpixel: bool,
    /// Fewer supported columns than this: no centreline.
    pub min_columns: usize,
    /// A final RMS residual above this (px) means the mask is not one smooth conductor.
    pub max_residual_px: f64,
}

impl Default for ContourConfig {
    fn default() -> Self {
        ContourConfig {
            groups: 12,
            local_order: 2,
            z_rejection: true,
            z_threshold: 3.0,
            z_score: ZScore::Robust,
            global: CurveModel::Spline {
                intervals: 12,
                smoothing: 1e-3,
            },
            points: 200,
            min_component_px: 6,
            min_component_frac: 0.02,
            close_gap_px: 12,
            subpixel: true,
            min_columns: 20,
            max_residual_px: 3.0,
        }
    }
}

impl ContourConfig {
    /// Checks the settings, naming the field at fault.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if !(2..=200).contains(&self.groups) {
            return Err(InvalidSetting::new(
                "contour.groups",
                self.groups,
                "must be 2..=200",
            ));
        }
        if self.local_order > 4 {
            return Err(InvalidSetting::new(
                "contour.local_order",
                self.local_order,
                "must be 0..=4",
            ));
        }
        if !(self.z_threshold.is_finite() && self.z_threshold > 0.0) {
            return Err(InvalidSetting::new(
                "contour.z_threshold",
                self.z_threshold,
                "must be > 0",
            ));
        }
        if self.points < 2 {
            return Err(InvalidSetting::new(
                "contour.points",
                self.points,
                "must be >= 2",
            ));
        }
        match self.global {
            CurveModel::Polynomial { order } if order > 20 => {
                return Err(InvalidSetting::new(
                    "contour.global polynomial order",
                    order,
                    "must be <= 20",
                ))
            }
            CurveModel::Spline {
                intervals,
                smoothing,
            } if intervals == 0 || intervals > 60 || smoothing.is_nan() || smoothing < 0.0 => {
                return Err(InvalidSetting::new(
                    "contour.global spline intervals",
                    format!("{intervals}, smoothing = {smoothing}"),
                    "intervals 1..=60, smoothing >= 0",
                ))
            }
            _ => {}
        }
        if self.max_residual_px.is_nan() || self.max_residual_px <= 0.0 {
            return Err(InvalidSetting::new(
                "contour.max_residual_px",
                self.max_residual_px,
                "must be > 0",
            ));
        }
        Ok(())
    }
}
