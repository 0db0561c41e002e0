//! Camera geometry shared by the simulator (world -> pixel) and the measurement (pixel -> world).
//!
//! Conventions, used everywhere in gallop:
//! - **world** frame: x along the span (tower A -> tower B), y horizontal across it, z up
//!   (right-handed). Azimuth is measured clockwise seen from above, 0 = +y, 90 deg = +x.
//! - **camera** frame (OpenCV): x right, y down, z along the optical axis.
//! - **image** (pixel) coordinates `u_px` (right), `v_px` (down), integer values at pixel
//!   centres, as OpenCV does.
//!
//! [`Intrinsics`] holds the pinhole matrix and the Brown-Conrady distortion (OpenCV's
//! `k1, k2, p1, p2, k3`); [`Pose`] places the camera in the world from gimbal angles;
//! [`Camera`] joins both, projecting world points and back-projecting pixels to rays.
//! [`calibration`] reads OpenCV calibration files.

pub mod calibration;
mod intrinsics;
mod pose;

pub use intrinsics::{Distortion, Intrinsics, IntrinsicsError};
pub use pose::{direction_from_angles, world_azimuth_rad, Pose};

use nalgebra::{Point3, Vector3};

/// A ray in the world frame: every point `origin_m + s * direction` with `s > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Camera centre in world metres.
    pub origin_m: Point3<f64>,
    /// Unit direction in the world frame.
    pub direction: Vector3<f64>,
}

impl Ray {
    /// Where the ray meets the plane `n . p = d` (n need not be unit), if in front of the origin.
    pub fn intersect_plane(&self, normal: &Vector3<f64>, offset: f64) -> Option<Point3<f64>> {
        let denom = normal.dot(&self.direction);
        if denom.abs() < 1e-12 {
            return None;
        }
        let s = (offset - normal.dot(&self.origin_m.coords)) / denom;
        (s > 0.0).then(|| self.origin_m + self.direction * s)
    }
}

/// A calibrated camera placed in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Lens and sensor model.
    pub intrinsics: Intrinsics,
    /// Where the camera is and where it looks.
    pub pose: Pose,
}

impl Camera {
    /// Projects a world point to distorted pixel coordinates `[u_px, v_px]`.
    ///
    /// Returns `None` for points behind (or on) the camera plane. The result may lie outside the
    /// image; check with [`Intrinsics::contains`].
    pub fn project(&self, p_world_m: &Point3<f64>) -> Option<[f64; 2]> {
        let p_cam = self.pose.world_to_camera(p_world_m);
        self.intrinsics.project_camera(&p_cam)
    }

    /// The world ray through a distorted pixel.
    pub fn ray(&self, pixel: [f64; 2]) -> Ray {
        let d_cam = self.intrinsics.unproject(pixel);
        Ray {
            origin_m: self.pose.position_m,
            direction: self.pose.camera_to_world_dir(&d_cam).normalize(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn paper_camera() -> Camera {
        Camera {
            intrinsics: Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Distortion::default()),
            pose: Pose::from_angles(
                Point3::new(-40.0, -120.0, 1.5),
                20f64.to_radians(),
                30f64.to_radians(),
                0.0,
            ),
        }
    }

    #[test]
    fn optical_axis_projects_to_principal_point() {
        let cam = paper_camera();
        let p = cam.pose.position_m + cam.pose.forward() * 100.0;
        let px = cam.project(&p).unwrap();
        assert_relative_eq!(px[0], cam.intrinsics.cx, epsilon = 1e-9);
        assert_relative_eq!(px[1], cam.intrinsics.cy, epsilon = 1e-9);
    }

    #[test]
    fn up_in_world_is_up_in_image() {
        let cam = paper_camera();
        let p = cam.pose.position_m + cam.pose.forward() * 100.0;
        let above = p + Vector3::new(0.0, 0.0, 1.0);
        assert!(cam.project(&above).unwrap()[1] < cam.project(&p).unwrap()[1]);
    }

    #[test]
    fn point_behind_camera_has_no_pixel() {
        let cam = paper_camera();
        let p = cam.pose.position_m - cam.pose.forward() * 10.0;
        assert!(cam.project(&p).is_none());
    }

    #[test]
    fn ray_hits_plane() {
        let ray = Ray {
            origin_m: Point3::new(0.0, 0.0, 0.0),
            direction: Vector3::new(0.0, 1.0, 1.0).normalize(),
        };
        let hit = ray
            .intersect_plane(&Vector3::new(0.0, 1.0, 0.0), 50.0)
            .unwrap();
        assert_relative_eq!(hit, Point3::new(0.0, 50.0, 50.0), epsilon = 1e-9);
        assert!(ray
            .intersect_plane(&Vector3::new(0.0, 1.0, 0.0), -50.0)
            .is_none());
    }

    proptest! {
        // world -> pixel -> ray: the ray must pass through the original point.
        #[test]
        fn world_pixel_ray_round_trip(
            x in -200.0f64..200.0, y in 50.0f64..400.0, z in 5.0f64..80.0,
            k1 in -0.3f64..0.3, k2 in -0.1f64..0.1, p1 in -0.01f64..0.01, p2 in -0.01f64..0.01,
            k3 in -0.02f64..0.02,
        ) {
            let cam = Camera {
                intrinsics: Intrinsics::from_sensor(
                    1280, 720, 12.0, 5.86e-3, Distortion { k1, k2, p1, p2, k3 }),
                pose: Pose::look_at(Point3::new(0.0, 0.0, 1.5), &Point3::new(x * 0.2, y, z)),
            };
            let p = Point3::new(x * 0.2 + x.signum() * 2.0, y, z);
            let px = cam.project(&p).unwrap();
            prop_assume!(cam.intrinsics.contains(px));
            let ray = cam.ray(px);
            let to_p = (p - ray.origin_m).normalize();
            prop_assert!((to_p - ray.direction).norm() < 1e-9);
        }
    }
}
