//! What the contour stage hands on: a fitted centreline, or why there is none.

use gallop_imgproc::curve::Curve;

/// A fitted conductor centreline on one frame.
#[derive(Debug, Clone)]
pub struct Centreline {
    /// The resampled points `[u_px, v_px]` (distorted pixel coordinates, as imaged), uniform in
    /// u over the supported range, ordered by increasing u.
    pub points_px: Vec<[f64; 2]>,
    /// RMS distance (px, along v) of the kept skeleton points from the global fit.
    pub residual_px: f64,
    /// First and last supported column.
    pub u_range_px: [f64; 2],
    /// Columns with a kept skeleton point.
    pub support_columns: usize,
    /// `support_columns` over the number of columns in `u_range_px` (1 = no gaps).
    pub coverage: f64,
    /// Columns supplied by the occlusion stage's prior rather than seen.
    pub prior_columns: usize,
    /// Groups removed by the Z-score test.
    pub groups_rejected: usize,
    /// Skeleton points removed (group and point rejection together).
    pub points_rejected: usize,
    /// Median vertical extent of the mask across the conductor, px.
    pub width_px: f64,
    /// The global curve, for evaluation between the resampled points.
    pub curve: Curve,
}

impl Centreline {
    /// The centreline's v at column `u`, if `u` lies in the supported range.
    pub fn v_at(&self, u_px: f64) -> Option<f64> {
        let [a, b] = self.u_range_px;
        (u_px >= a - 0.5 && u_px <= b + 0.5).then(|| self.curve.eval(u_px))
    }

    /// Mean absolute vertical distance (px) to another polyline ordered by u, over the columns
    /// both cover; `None` when they do not overlap.
    pub fn mean_distance_px(&self, other: &[[f64; 2]]) -> Option<f64> {
        let mut sum = 0.0;
        let mut n = 0usize;
        for p in other {
            if let Some(v) = self.v_at(p[0]) {
                sum += (v - p[1]).abs();
                n += 1;
            }
        }
        (n > 0).then(|| sum / n as f64)
    }
}

/// Why a mask gave no centreline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContourFailure {
    /// The mask has no pixels.
    #[error("the mask is empty")]
    EmptyMask,
    /// Too little of the conductor is covered.
    #[error("only {columns} columns hold the conductor (need {needed})")]
    TooFewColumns {
        /// Supported columns.
        columns: usize,
        /// The configured minimum.
        needed: usize,
    },
    /// The least-squares system was singular.
    #[error("the centreline fit failed (degenerate points)")]
    FitFailed,
    /// The points are not one smooth curve.
    #[error("residual {residual_px:.2} px exceeds the limit {limit_px:.2} px")]
    ResidualTooLarge {
        /// RMS residual.
        residual_px: f64,
        /// The configured limit.
        limit_px: f64,
    },
    /// The configuration is invalid.
    #[error("invalid contour settings: {0}")]
    Config(gallop_imgproc::InvalidSetting),
}
