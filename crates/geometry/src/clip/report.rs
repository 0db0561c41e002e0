//! What the geometry stage gives: points in the span plane and the report of what it
//! decided.

use crate::ipm::IpmReport;
use crate::planes::PlaneReport;
use crate::vanishing::VanishingPoint;
use crate::Mapping;
use serde::{Deserialize, Serialize};

/// A point in a conductor's span plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpanPoint {
    /// Along the span (tower A -> B), metres from the laser's aim point.
    pub x_m: f64,
    /// Height above the camera centre, metres.
    pub z_m: f64,
}

/// Where the span direction came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpanSource {
    /// `span_azimuth_deg` of `capture.json`.
    Given,
    /// Estimated from the conductors' vanishing point (tower A taken on the image left).
    VanishingPoint,
}

/// The span direction used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpanDirection {
    /// Span azimuth in the gimbal's yaw frame, degrees.
    pub azimuth_deg: f64,
    /// Where it came from.
    pub source: SpanSource,
    /// Its standard deviation when estimated, degrees.
    pub sigma_deg: Option<f64>,
    /// Azimuth of the optical axis from the perpendicular to the span, degrees (0 = the
    /// camera faces the span squarely; + = turned towards tower B).
    pub view_yaw_deg: f64,
}

/// The laser ranges used to place the planes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeSummary {
    /// Mean of the kept readings, metres.
    pub mean_m: f64,
    /// Readings kept (within the clip, attitude known, not outliers).
    pub readings: usize,
    /// Readings rejected as outliers (more than 5 robust standard deviations off).
    pub rejected: usize,
    /// Short-term noise of the readings (standard deviation), metres, when there are enough.
    pub noise_sigma_m: Option<f64>,
    /// Smallest kept reading, metres.
    pub min_m: f64,
    /// Largest kept reading, metres.
    pub max_m: f64,
    /// Gaps in the range log within the clip, `[start_s, end_s]`.
    pub gaps_s: Vec<[f64; 2]>,
}

/// Everything the geometry stage decided, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeometryReport {
    /// The mapping.
    pub mapping: Mapping,
    /// The span direction.
    pub span: SpanDirection,
    /// The laser ranges.
    pub range: RangeSummary,
    /// Clip-median gimbal pitch, degrees.
    pub pitch_deg: f64,
    /// Clip-median gimbal yaw, degrees.
    pub yaw_deg: f64,
    /// The laser's aim point, metres, in the camera-centred span frame (x along the span,
    /// y across towards the span, z up).
    pub laser_point_m: [f64; 3],
    /// The conductor the laser is aimed at.
    pub laser_conductor: usize,
    /// One entry per conductor.
    pub planes: Vec<PlaneReport>,
    /// The vanishing point, when it was estimated.
    pub vanishing_point: Option<VanishingPoint>,
    /// Why the vanishing point could not be estimated, when it was tried and failed.
    pub vanishing_point_error: Option<String>,
    /// What the IPM-ELT used (ipm-elt only).
    pub ipm: Option<IpmReport>,
    /// Frames whose gimbal attitude fell in a sensor gap or beyond ±89° (not mapped).
    pub frames_without_attitude: usize,
    /// Where the sensors disagree with the image (the vanishing point): each makes the
    /// metric values suspect.
    pub sensor_checks: Vec<super::cross_check::SensorCheck>,
    /// Things the user should know (assumptions, gaps, fallbacks).
    pub warnings: Vec<String>,
}
