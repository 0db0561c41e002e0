//! What can stop the geometry stage, each error naming the value at fault.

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
    /// The conductor plane specification is inconsistent.
    #[error("conductor planes: {0}")]
    BadPlanes(String),
    /// A configuration value is out of range.
    #[error("geometry option {field} = {value}: {message}")]
    BadOption {
        /// The option's name.
        field: &'static str,
        /// Its value, as text.
        value: String,
        /// What is wrong.
        message: String,
    },
    /// The span direction was not given and the vanishing point cannot provide it.
    #[error("span_azimuth_deg is absent and the vanishing point cannot replace it: {0}")]
    VanishingPoint(String),
}
