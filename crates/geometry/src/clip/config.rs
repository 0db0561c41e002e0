//! What the geometry stage takes: one clip's plain data and the settings, and the
//! perturbation of the sensor values used for uncertainty.

use crate::planes::PlaneSpec;
use crate::vanishing::VanishingPointOptions;
use crate::Mapping;
use gallop_camera::Intrinsics;
use gallop_capture::Sensors;
use serde::{Deserialize, Serialize};

/// Largest |pitch| the mapping accepts: beyond it the span plane is seen (almost) edge-on
/// and the optical axis' azimuth is ill-defined.
pub const MAX_PITCH_DEG: f64 = 89.0;

/// The vanishing point may replace `span_azimuth_deg` only when it fixes the span azimuth to
/// better than this (one standard deviation, degrees).
pub const MAX_VP_AZIMUTH_SIGMA_DEG: f64 = 10.0;

/// The paper's pitch formula is used only when the vanishing point fixes θ to better than
/// this (degrees); otherwise the IPM takes the gimbal pitch.
pub const MAX_VP_PITCH_SIGMA_DEG: f64 = 1.0;

/// `tracks[conductor][frame]`: each conductor's centreline per frame, distorted pixel
/// coordinates `[u_px, v_px]` ordered along the image x axis, `None` where it was lost.
pub type CentrelineTracks = Vec<Vec<Option<Vec<[f64; 2]>>>>;

/// The data one clip offers the geometry stage. Plain data, so the stage does not depend on
/// the tracker.
#[derive(Debug, Clone, Copy)]
pub struct ClipInput<'a> {
    /// Time of each analysed frame, seconds from the first frame, strictly increasing.
    pub frame_times_s: &'a [f64],
    /// `centrelines[conductor][frame]`: the conductor's centreline on that frame as distorted
    /// pixel coordinates `[u_px, v_px]` ordered along the image x axis (~200 points), or
    /// `None` where it was lost.
    pub centrelines: &'a [Vec<Option<Vec<[f64; 2]>>>],
    /// Camera intrinsics and distortion (`capture.json` `camera`).
    pub intrinsics: &'a Intrinsics,
    /// The laser and gimbal log (`sensors.csv`).
    pub sensors: &'a Sensors,
}

/// How to solve the geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryConfig {
    /// Which pixel-to-metre mapping.
    pub mapping: Mapping,
    /// The span direction in the gimbal's yaw frame (`capture.json` `span_azimuth_deg`);
    /// `None`: estimated from the vanishing point.
    pub span_azimuth_deg: Option<f64>,
    /// Index of the conductor the laser is aimed at.
    pub laser_conductor: usize,
    /// One plane spec per conductor; empty means "vertical arrangement" (all in the laser
    /// conductor's plane), which is then reported as an assumption.
    pub planes: Vec<PlaneSpec>,
    /// Sections of the equidistant linear transform (ipm-elt only).
    pub elt_sections: usize,
    /// Frames per conductor offered to the vanishing-point estimator (evenly spaced).
    pub vp_frames_per_conductor: usize,
    /// Vanishing-point estimator options.
    pub vanishing_point: VanishingPointOptions,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        GeometryConfig {
            mapping: Mapping::SpanPlane,
            span_azimuth_deg: None,
            laser_conductor: 0,
            planes: Vec::new(),
            elt_sections: 16,
            vp_frames_per_conductor: 60,
            vanishing_point: VanishingPointOptions::default(),
        }
    }
}

/// A small change of the sensor values, for uncertainty propagation (Monte Carlo and first
/// order): the solved geometry is re-placed as if the sensors had read this much more.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Added to every laser range, metres.
    pub range_offset_m: f64,
    /// Added to every gimbal pitch, radians.
    pub pitch_offset_rad: f64,
    /// Added to the optical axis' azimuth relative to the span (gimbal yaw bias, or error of
    /// the span azimuth), radians.
    pub azimuth_offset_rad: f64,
}
