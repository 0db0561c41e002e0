//! What can stop the geometry stage, each error naming the value at fault.

use crate::planes::PlaneError;
use crate::vanishing::VanishingPointError;
use crate::MAX_VP_AZIMUTH_SIGMA_DEG;
use gallop_camera::IntrinsicsError;

/// Why a clip's geometry cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// The input holds no conductor.
    #[error("no conductors given: at least one centreline track is needed")]
    NoConductors,
    /// A conductor's track has another length than the frame list.
    #[error("conductor {conductor}: {got} centreline entries for {expected} frame times")]
    FrameCountMismatch {
        /// The conductor index.
        conductor: usize,
        /// Entries in its track.
        got: usize,
        /// Number of frame times.
        expected: usize,
    },
    /// Frame times are not finite and strictly increasing.
    #[error("frame time {index} is {t_s} s: frame times must be finite and strictly increasing")]
    BadFrameTimes {
        /// The frame index at fault.
        index: usize,
        /// Its time.
        t_s: f64,
    },
    /// The camera intrinsics are unusable.
    #[error("camera intrinsics: {0}")]
    Intrinsics(#[from] IntrinsicsError),
    /// No laser range reading falls within the clip, so nothing fixes the scale.
    #[error("sensors.csv: no range_m reading between t = {t0_s:.3} s and {t1_s:.3} s (the clip): the laser range sets the scale and cannot be missing")]
    NoRangeSamples {
        /// Clip start, seconds.
        t0_s: f64,
        /// Clip end, seconds.
        t1_s: f64,
    },
    /// A range reading is zero, negative or not finite.
    #[error("sensors.csv: range_m = {range_m} at t = {t_s} s must be a finite distance > 0")]
    RangeNotPositive {
        /// The reading.
        range_m: f64,
        /// Its time.
        t_s: f64,
    },
    /// The gimbal pitch is so steep that the vertical span plane is seen edge-on or the
    /// azimuth of the optical axis is undefined.
    #[error("sensors.csv: pitch_deg = {pitch_deg:.3} (clip median) is outside -89..89 degrees: the camera looks (almost) straight up or down and the span plane cannot be placed")]
    PitchOutOfRange {
        /// The clip-median pitch, degrees.
        pitch_deg: f64,
    },
    /// Every frame's gimbal attitude falls in a sensor gap.
    #[error("sensors.csv: the gimbal angles (pitch_deg, yaw_deg) have a gap over every frame of the clip")]
    NoAttitude,
    /// The conductor plane specification is inconsistent, or a plane would not lie in front
    /// of the camera.
    #[error("conductor planes: {0}")]
    BadPlanes(#[from] PlaneError),
    /// A configuration value is out of range.
    #[error(transparent)]
    BadOption(#[from] OptionError),
    /// The span direction was not given and the vanishing point cannot provide it (or the
    /// IPM's yaw compensation cannot use it).
    #[error("span_azimuth_deg is absent and the vanishing point cannot replace it: {0}")]
    VanishingPoint(VanishingPointUnusable),
}

/// A [`crate::GeometryConfig`] value out of range: the variant names the setting and holds
/// its value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptionError {
    /// `elt_sections` is below 2.
    #[error("geometry option elt_sections = {0}: needs at least 2 sections")]
    EltSections(usize),
    /// `vp_frames_per_conductor` is 0.
    #[error("geometry option vp_frames_per_conductor = {0}: needs at least 1 frame")]
    VpFramesPerConductor(usize),
    /// `span_azimuth_deg` is not finite.
    #[error("geometry option span_azimuth_deg = {0}: must be finite")]
    SpanAzimuthDeg(f64),
}

/// Why the vanishing point cannot give the span direction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VanishingPointUnusable {
    /// It could not be estimated.
    #[error(transparent)]
    Estimate(#[from] VanishingPointError),
    /// It fixes the span azimuth too loosely (one standard deviation above
    /// [`crate::MAX_VP_AZIMUTH_SIGMA_DEG`]).
    #[error("it fixes the span azimuth only to ±{sigma_deg:.1}° (1σ, limit {MAX_VP_AZIMUTH_SIGMA_DEG}°); the conductor lines are too alike (one conductor, or phases whose lines nearly coincide)")]
    Imprecise {
        /// Its standard deviation of the span azimuth, degrees.
        sigma_deg: f64,
    },
    /// The camera looks along the span, so the IPM's yaw compensation is undefined.
    #[error("the camera looks along the span; the IPM's yaw compensation is undefined")]
    LooksAlongSpan,
}
