//! The paper's two-stage correction (§3.6.1-3.6.2): inverse perspective mapping from the
//! vanishing point, yaw compensation in the top view, then the equidistant linear transform.
//!
//! How each step is realised here:
//!
//! 1. **Angles.** θ = arctan((v_v − c_y)/f_y) and γ = arctan((u_v − c_x)/f_x · cos θ) from the
//!    vanishing point ([`crate::vanishing::VanishingPoint::paper_angles`]).
//! 2. **IPM homography.** `H_IPM = K R_level(θ) K⁻¹` takes the image to a virtual camera with
//!    the same centre and a horizontal optical axis; its image plane is the "inverse
//!    perspective plane", a vertical plane at unit distance.
//! 3. **Yaw compensation in the top view.** A rotation about the vertical (seen from above, in
//!    the x-z plane of the levelled camera) turns the conductors' direction onto the virtual
//!    X axis, so the projected conductors run parallel to it and the virtual camera faces the
//!    span squarely.
//! 4. **Equidistant linear transform.** The virtual image is cut into `K` equal sections along
//!    X. For each section the conductor's depth is computed from the laser range and the span
//!    geometry (the span plane placed by the range along the gimbal's optical axis, Algorithm 1
//!    line 14: `ELT(IPM(C_t), Z, θ_ptz, φ_ptz)`); that depth is the horizontal (and vertical)
//!    scale `s_x(u)` of the section, and points between section centres take the linearly
//!    interpolated scale (the piecewise affine `T_affine`).
//! 5. **Iteration with the IPM.** A sagging chord's vanishing point sits off the horizon by its
//!    slope, so θ from the vanishing point is biased by it. The ELT gives metric conductors,
//!    hence their chord slope; θ is re-solved so that the vanishing direction has that slope in
//!    the levelled frame, and the IPM and ELT are redone until θ settles.
//!
//! When the camera faces the span squarely the vanishing point is at infinity and θ is
//! undefined (the paper's formula divides by ~0); then the IPM takes the gimbal pitch, and the
//! report says so ([`PitchSource::Gimbal`]).

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Where the IPM's pitch came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PitchSource {
    /// The vanishing point, by the paper's formula (refined by the IPM-ELT iteration).
    VanishingPoint,
    /// The gimbal: the vanishing point could not fix the pitch (at or near infinity, or not
    /// estimated).
    Gimbal,
}

/// Where the yaw compensation's span direction came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawSource {
    /// The vanishing point (the paper's γ).
    VanishingPoint,
    /// The gimbal yaw and `span_azimuth_deg` (the vanishing point could not be estimated).
    SpanAzimuth,
}

/// What the IPM-ELT stage used, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IpmReport {
    /// θ by the paper's formula from the vanishing point, degrees (`None` without a VP).
    pub paper_pitch_deg: Option<f64>,
    /// Its standard deviation, degrees.
    pub paper_pitch_sigma_deg: Option<f64>,
    /// γ by the paper's formula, degrees.
    pub paper_yaw_deg: Option<f64>,
    /// Its standard deviation, degrees.
    pub paper_yaw_sigma_deg: Option<f64>,
    /// The pitch the IPM used, degrees (after the iteration).
    pub pitch_deg: f64,
    /// Where that pitch came from.
    pub pitch_source: PitchSource,
    /// Where the yaw compensation's direction came from.
    pub yaw_source: YawSource,
    /// Angle between the optical axis and the span direction seen from above, degrees, as used
    /// by the yaw compensation.
    pub span_angle_deg: f64,
    /// Number of ELT sections.
    pub sections: usize,
    /// IPM-ELT iterations run.
    pub iterations: usize,
    /// `K R K⁻¹` of the IPM and yaw compensation together (undistorted pixels -> virtual
    /// pixels), row-major.
    pub homography: [[f64; 3]; 3],
}

/// Rotation from the camera frame to a levelled camera (horizontal optical axis), for a
/// camera pitched up by `pitch_rad` with no roll.
pub fn level_rotation(pitch_rad: f64) -> Rotation3<f64> {
    let (s, c) = pitch_rad.sin_cos();
    Rotation3::from_matrix_unchecked(Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c))
}

/// Rotation from the levelled camera to the virtual camera that faces the span: the span
/// direction `span_level = (x, z)` (unit, horizontal, in the levelled frame) becomes +X and
/// the virtual optical axis is the horizontal perpendicular towards the span.
pub fn yaw_rotation(span_level: [f64; 2]) -> Rotation3<f64> {
    let [sx, sz] = span_level;
    Rotation3::from_matrix_unchecked(Matrix3::new(sx, 0.0, sz, 0.0, 1.0, 0.0, -sz, 0.0, sx))
}

/// The horizontal span direction in the levelled frame, from a camera-frame direction,
/// oriented to the image right.
pub fn span_level_from_direction(d_cam: &Vector3<f64>, pitch_rad: f64) -> Option<[f64; 2]> {
    let l = level_rotation(pitch_rad) * d_cam;
    let h = l.x.hypot(l.z);
    if h < 1e-9 {
        return None;
    }
    let (x, z) = (l.x / h, l.z / h);
    Some(if x < 0.0 { [-x, -z] } else { [x, z] })
}

/// The pitch at which a camera-frame direction has elevation `atan(slope)` in the levelled
/// frame: θ corrected for the conductors' chord slope (step 5 of the module doc). Solved by
/// bisection near `start_rad`; `None` if no root is bracketed within ±20°.
pub fn pitch_for_slope(d_cam: &Vector3<f64>, slope: f64, start_rad: f64) -> Option<f64> {
    let target = slope.atan();
    let elev = |theta: f64| {
        let l = level_rotation(theta) * d_cam;
        // Up is -y in the levelled camera frame.
        (-l.y).atan2(l.x.hypot(l.z))
    };
    let f = |theta: f64| elev(theta) - target;
    let (mut lo, mut hi) = (
        start_rad - 20f64.to_radians(),
        start_rad + 20f64.to_radians(),
    );
    let (mut flo, fhi) = (f(lo), f(hi));
    if flo * fhi > 0.0 {
        return None;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        let fm = f(mid);
        if fm * flo <= 0.0 {
            hi = mid;
        } else {
            lo = mid;
            flo = fm;
        }
        if hi - lo < 1e-13 {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

/// Linear interpolation of `ys` at `x` over increasing `xs`, clamped at the ends.
pub(crate) fn interp_clamped(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if n == 1 || x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    let i = xs.partition_point(|&v| v <= x);
    let (x0, x1) = (xs[i - 1], xs[i]);
    let w = if x1 > x0 { (x - x0) / (x1 - x0) } else { 0.0 };
    ys[i - 1] * (1.0 - w) + ys[i] * w
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_camera::Pose;
    use nalgebra::Point3;

    #[test]
    fn level_rotation_makes_the_axis_horizontal() {
        let pitch = 35f64.to_radians();
        let pose = Pose::from_angles(Point3::origin(), 0.4, pitch, 0.0);
        // The world's up direction in camera coordinates, levelled, is -y exactly.
        let up_cam = pose.world_to_camera * Vector3::z();
        let up_level = level_rotation(pitch) * up_cam;
        assert!((up_level - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn yaw_rotation_sends_the_span_to_x() {
        let pitch = 20f64.to_radians();
        let az = 25f64.to_radians();
        let pose = Pose::from_angles(Point3::origin(), az, pitch, 0.0);
        let span_cam = pose.world_to_camera * Vector3::x();
        let s = span_level_from_direction(&span_cam, pitch).unwrap();
        let v = yaw_rotation(s) * (level_rotation(pitch) * span_cam);
        assert!((v - Vector3::x()).norm() < 1e-12, "{v:?}");
        // The virtual optical axis is the horizontal perpendicular towards the span (+y).
        let axis_world = pose.camera_to_world_dir(
            &(level_rotation(pitch).inverse() * (yaw_rotation(s).inverse() * Vector3::z())),
        );
        assert!((axis_world - Vector3::y()).norm() < 1e-12, "{axis_world:?}");
    }

    #[test]
    fn slope_correction_recovers_the_pitch() {
        // A chord with slope 0.03 seen by a camera pitched 30°, 50° off the span direction.
        let pitch = 30f64.to_radians();
        let pose = Pose::from_angles(Point3::origin(), 40f64.to_radians(), pitch, 0.0);
        let chord = Vector3::new(1.0, 0.0, 0.03).normalize();
        let d_cam = pose.world_to_camera * chord;
        let naive = d_cam.y.atan2(d_cam.z);
        assert!(
            (naive - pitch).abs() > 0.01,
            "the chord slope biases the paper's θ"
        );
        let fixed = pitch_for_slope(&d_cam, 0.03, naive).unwrap();
        assert!(
            (fixed - pitch).abs() < 1e-9,
            "{} vs {}",
            fixed.to_degrees(),
            30.0
        );
    }

    #[test]
    fn interpolation_clamps() {
        let xs = [0.0, 1.0, 3.0];
        let ys = [10.0, 20.0, 0.0];
        assert_eq!(interp_clamped(&xs, &ys, -1.0), 10.0);
        assert_eq!(interp_clamped(&xs, &ys, 0.5), 15.0);
        assert_eq!(interp_clamped(&xs, &ys, 2.0), 10.0);
        assert_eq!(interp_clamped(&xs, &ys, 9.0), 0.0);
    }
}
