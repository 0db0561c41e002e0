use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use std::f64::consts::FRAC_PI_2;

/// Where a camera stands and where it looks, in the world frame.
///
/// The camera is built from angles the way a pan-tilt gimbal moves: azimuth of the optical axis
/// (clockwise from +y seen from above), pitch (elevation of the optical axis above horizontal,
/// positive up) and roll about the optical axis (positive turns the camera clockwise as seen
/// from behind it, so the scene turns counter-clockwise on screen; a levelled gimbal has 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Camera centre in world metres.
    pub position_m: Point3<f64>,
    /// Rotation taking world vectors to camera-frame vectors.
    pub world_to_camera: Rotation3<f64>,
}

/// World azimuth of the optical axis from the gimbal's yaw reading and the span's azimuth in
/// the gimbal's frame (`span_azimuth_deg` of `capture.json`): the span is world +x, which has
/// azimuth 90 deg.
pub fn world_azimuth_rad(gimbal_yaw_rad: f64, span_azimuth_rad: f64) -> f64 {
    gimbal_yaw_rad - span_azimuth_rad + FRAC_PI_2
}

/// Unit direction with the given azimuth and elevation, in the world frame.
pub fn direction_from_angles(azimuth_rad: f64, elevation_rad: f64) -> Vector3<f64> {
    let (sa, ca) = azimuth_rad.sin_cos();
    let (se, ce) = elevation_rad.sin_cos();
    Vector3::new(sa * ce, ca * ce, se)
}

impl Pose {
    /// A camera at `position_m` with the given optical-axis azimuth, pitch and roll.
    pub fn from_angles(
        position_m: Point3<f64>,
        azimuth_rad: f64,
        pitch_rad: f64,
        roll_rad: f64,
    ) -> Self {
        let forward = direction_from_angles(azimuth_rad, pitch_rad);
        let (sa, ca) = azimuth_rad.sin_cos();
        let right0 = Vector3::new(ca, -sa, 0.0);
        let down0 = forward.cross(&right0);
        let (sr, cr) = roll_rad.sin_cos();
        let right = right0 * cr + down0 * sr;
        let down = -right0 * sr + down0 * cr;
        let m = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
        Pose {
            position_m,
            world_to_camera: Rotation3::from_matrix_unchecked(m),
        }
    }

    /// A level (roll 0) camera at `position_m` looking at `target_m`.
    pub fn look_at(position_m: Point3<f64>, target_m: &Point3<f64>) -> Self {
        let d = target_m - position_m;
        let azimuth = d.x.atan2(d.y);
        let pitch = d.z.atan2(d.x.hypot(d.y));
        Pose::from_angles(position_m, azimuth, pitch, 0.0)
    }

    /// The same camera turned by a small extra rotation in its own frame (tripod shake):
    /// `delta` is applied after the gimbal rotation.
    pub fn perturbed(&self, delta_camera: &Rotation3<f64>) -> Self {
        Pose {
            position_m: self.position_m,
            world_to_camera: delta_camera * self.world_to_camera,
        }
    }

    /// Unit optical axis in the world frame.
    pub fn forward(&self) -> Vector3<f64> {
        self.world_to_camera.matrix().row(2).transpose()
    }

    /// Azimuth of the optical axis (clockwise from +y), radians.
    pub fn azimuth_rad(&self) -> f64 {
        let f = self.forward();
        f.x.atan2(f.y)
    }

    /// Elevation of the optical axis above horizontal, radians.
    pub fn pitch_rad(&self) -> f64 {
        let f = self.forward();
        f.z.atan2(f.x.hypot(f.y))
    }

    /// A world point in the camera frame.
    pub fn world_to_camera(&self, p_world_m: &Point3<f64>) -> Vector3<f64> {
        self.world_to_camera * (p_world_m - self.position_m)
    }

    /// A camera-frame direction in the world frame.
    pub fn camera_to_world_dir(&self, d_cam: &Vector3<f64>) -> Vector3<f64> {
        self.world_to_camera.inverse() * d_cam
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn angles_round_trip() {
        let p = Pose::from_angles(Point3::origin(), 0.7, 0.5, 0.0);
        assert_relative_eq!(p.azimuth_rad(), 0.7, epsilon = 1e-12);
        assert_relative_eq!(p.pitch_rad(), 0.5, epsilon = 1e-12);
        let r = p.world_to_camera.matrix();
        assert_relative_eq!(r * r.transpose(), Matrix3::identity(), epsilon = 1e-12);
        assert_relative_eq!(r.determinant(), 1.0, epsilon = 1e-12);
    }

    #[test]
    fn azimuth_convention() {
        // Azimuth 90 deg looks along +x (the span); 0 looks along +y.
        assert_relative_eq!(
            direction_from_angles(FRAC_PI_2, 0.0),
            Vector3::x(),
            epsilon = 1e-12
        );
        assert_relative_eq!(
            direction_from_angles(0.0, 0.0),
            Vector3::y(),
            epsilon = 1e-12
        );
        // Gimbal yaw equal to the span azimuth means looking along the span.
        assert_relative_eq!(world_azimuth_rad(1.2, 1.2), FRAC_PI_2);
    }

    #[test]
    fn camera_axes_in_world() {
        // Looking along +y, level: camera x is world +x, camera y (down) is world -z.
        let p = Pose::from_angles(Point3::origin(), 0.0, 0.0, 0.0);
        assert_relative_eq!(
            p.world_to_camera(&Point3::new(1.0, 5.0, 2.0)),
            Vector3::new(1.0, -2.0, 5.0),
            epsilon = 1e-12
        );
    }

    #[test]
    fn roll_turns_the_scene_counter_clockwise() {
        let p = Pose::from_angles(Point3::origin(), 0.0, 0.0, 0.1);
        // A point to the right of the axis moves up in the image (camera -y).
        let c = p.world_to_camera(&Point3::new(1.0, 10.0, 0.0));
        assert!(c.y < 0.0);
    }

    #[test]
    fn look_at_centres_the_target() {
        let target = Point3::new(30.0, 100.0, 40.0);
        let p = Pose::look_at(Point3::new(-5.0, 0.0, 1.5), &target);
        let c = p.world_to_camera(&target);
        assert_relative_eq!(c.x, 0.0, epsilon = 1e-9);
        assert_relative_eq!(c.y, 0.0, epsilon = 1e-9);
        assert!(c.z > 0.0);
    }
}
