//! Camera shake as a rotation of the camera about its centre, estimated from static background
//! points and removed from a frame's pixels before they are mapped to metres.
//!
//! A tripod rocked by the wind turns the camera by a fraction of a degree; the background
//! (a treeline, a tower, clouds) is hundreds of metres away, so its image moves as under a pure
//! rotation `R` (`b = R a` for the rays `a` of the reference frame and `b` of the shaken one)
//! and the parallax of a camera centre that moves by millimetres is far below a pixel. The
//! gimbal's encoders turn with the tripod and do not see the shake, so the geometry stage,
//! which builds each frame's pose from the gimbal log, needs the pixels as the unshaken camera
//! would have seen them.
//!
//! The rotation itself is measured on the image (`gallop_imgproc::register`); this module
//! holds the camera-model side: moving a pixel back by the shake, averaging small rotations,
//! and the report of what was done.

use gallop_camera::Intrinsics;
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// What the stabilisation did, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stabilisation {
    /// `applied` (the shake was removed), `no_background` (too little static texture to see
    /// it: nothing removed), or `off`.
    pub status: StabilisationStatus,
    /// Background samples of the reference frame (reduced pixels off the conductors).
    pub samples: usize,
    /// Analysed frames whose rotation was measured.
    pub frames_stabilised: usize,
    /// Analysed frames.
    pub frames: usize,
    /// RMS of the shake removed (tilt and pan), degrees.
    pub shake_rms_deg: f64,
    /// Largest shake removed, degrees.
    pub shake_max_deg: f64,
    /// Median standard error of a frame's measured tilt and pan, pixels: how well the
    /// background fixes the shake (what may remain of it).
    pub precision_px: f64,
    /// For a person.
    pub message: String,
}

/// See [`Stabilisation::status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StabilisationStatus {
    /// The shake was measured and removed.
    Applied,
    /// Too little static background: the shake could not be measured.
    NoBackground,
    /// Switched off.
    Off,
}

/// Where the camera turned by `rotation` (`b = R a` for the rays `a` of the unturned camera
/// and `b` of the turned one) saw at
/// `px` what the unturned camera sees: the pixel moved back by the shake. `None` when the
/// ray leaves the front of the camera (never for a shake of degrees).
pub fn derotate_px(
    intrinsics: &Intrinsics,
    rotation: &Rotation3<f64>,
    px: [f64; 2],
) -> Option<[f64; 2]> {
    let b = intrinsics.unproject(px);
    intrinsics.project_camera(&(rotation.inverse() * b))
}

/// The mean of small rotations, as the rotation whose axis-angle vector is the mean of
/// theirs (exact enough for rotations of a few degrees, which shake is).
pub fn mean_rotation(rotations: &[Rotation3<f64>]) -> Rotation3<f64> {
    if rotations.is_empty() {
        return Rotation3::identity();
    }
    let sum: Vector3<f64> = rotations.iter().map(|r| r.scaled_axis()).sum();
    Rotation3::new(sum / rotations.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn the_mean_of_small_rotations_is_their_average_axis() {
        let a = Rotation3::new(Vector3::new(0.002, 0.0, 0.0));
        let b = Rotation3::new(Vector3::new(-0.001, 0.004, 0.0));
        let m = mean_rotation(&[a, b]);
        assert_relative_eq!(
            m.scaled_axis(),
            Vector3::new(0.0005, 0.002, 0.0),
            epsilon = 1e-12
        );
        assert_eq!(mean_rotation(&[]), Rotation3::identity());
    }
}
