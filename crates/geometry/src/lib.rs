//! Stage 4a of the paper's pipeline: conductor centrelines in pixels become points in metres
//! in each conductor's vertical span plane.
//!
//! The principal type is [`ClipGeometry`]: [`ClipGeometry::solve`] takes one clip's plain data
//! ([`ClipInput`]: frame times, per-frame per-conductor centrelines in distorted pixels, the
//! camera intrinsics and the laser/gimbal log) and a [`GeometryConfig`] (the [`Mapping`], the
//! span azimuth if known, the laser's conductor and how the other conductors' planes are
//! placed, [`PlaneSpec`]). It fixes everything that holds for the whole clip — the attitude
//! per frame, the span direction (given, or from the conductors' [`VanishingPoint`]), the laser
//! point from the mean range, each conductor's plane, and for `ipm-elt` the paper's [`ipm`] set-up — and
//! then [`ClipGeometry::map`] turns one centreline into [`SpanPoint`]s. Stage 4b
//! (`gallop-signal`) resamples those into displacement series; for uncertainty it asks for
//! [`ClipGeometry::perturbed`] copies (sensor values shifted by a [`Perturbation`]).
//!
//! Frames: the span frame has its origin at the camera centre, x along the span (tower A ->
//! B), y horizontal across it towards the span, z up (the world frame of `gallop-camera`
//! shifted to the camera). Stations are reported from the laser's aim point.
//!
//! The three mappings:
//! - `pixel`: metres per pixel at the laser range; image vertical taken as world vertical.
//! - `ipm-elt`: the paper's vanishing point -> IPM -> yaw compensation -> ELT ([`ipm`]).
//! - `span-plane` (default): exact back-projection through the full pose onto the plane.

mod clip;
mod error;
mod homography;
pub mod ipm;
mod mapping;
mod planes;
mod shake;
mod vanishing;

#[cfg(test)]
mod tests;

pub use clip::{
    radians_hint, CentrelineTracks, ClipGeometry, ClipInput, GeometryConfig, GeometryReport,
    Perturbation, RangeSummary, SensorCheck, SpanDirection, SpanPoint, SpanSource, MAX_PITCH_DEG,
    MAX_VP_AZIMUTH_SIGMA_DEG, MAX_VP_PITCH_SIGMA_DEG,
};
pub use error::{GeometryError, OptionError, VanishingPointUnusable};
pub use homography::Homography;
pub use mapping::Mapping;
pub use planes::{PlaneError, PlaneReport, PlaneSpec};
pub use shake::{derotate_px, mean_rotation, Stabilisation, StabilisationStatus};
pub use vanishing::{PaperAngles, VanishingPoint, VanishingPointError, VanishingPointOptions};
