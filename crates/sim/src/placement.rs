//! Where the camera stands: on a tripod on the ground, aimed at the laser target.
//!
//! The operator aims the co-axial camera and laser at a point of one conductor (the laser
//! target) with the gimbal, so the target at rest lies on the optical axis, at the image
//! centre. The scene gives the elevation of that line of sight and its yaw from the
//! perpendicular to the span; the camera's ground distance follows from the target height:
//! `d = (z_target - z_camera) / tan(elevation)`.

use crate::scene::Scene;
use crate::SimError;
use gallop_camera::{Distortion, Intrinsics, Pose};
use nalgebra::{Point3, Vector3};

/// The camera's intrinsics from the scene's sensor and lens.
pub fn intrinsics(scene: &Scene) -> Intrinsics {
    let c = &scene.camera;
    Intrinsics::from_sensor(
        c.width_px,
        c.height_px,
        c.focal_mm,
        c.pixel_um * 1e-3,
        Distortion::from(c.distortion),
    )
}

/// The gimbal pose (no shake) that sees `target_m` on the optical axis.
///
/// `lateral_min_y_m(x)` gives the smallest conductor y at station x (the near edge of the line
/// corridor); a camera standing under the line is refused.
pub fn place_camera(
    scene: &Scene,
    target_m: &Point3<f64>,
    lateral_min_y_m: impl Fn(f64) -> f64,
) -> Result<Pose, SimError> {
    let cam = &scene.camera;
    let camera_z = scene.span.ground_z_m + cam.tripod_height_m;
    let rise_m = target_m.z - camera_z;
    if rise_m <= 1.0 {
        return Err(SimError::invalid(
            "laser_target.station_x_m",
            scene.laser_target.station_x_m,
            format!(
                "the aimed point is {:.1} m high, not above the camera ({camera_z:.1} m); aim at a higher point",
                target_m.z
            ),
        ));
    }
    let elevation = cam.elevation_deg.to_radians();
    let yaw = cam.yaw_deg.to_radians();
    let ground_distance_m = rise_m / elevation.tan();
    let back = Vector3::new(yaw.sin(), yaw.cos(), 0.0) * ground_distance_m;
    let position_m = Point3::new(target_m.x - back.x, target_m.y - back.y, camera_z);
    // Standing under the line (between the towers, inside the corridor) is not a place a
    // tripod goes, and the geometry (conductors above and behind the camera) is degenerate.
    let x = position_m.x.clamp(0.0, scene.span.length_m);
    let near_y = lateral_min_y_m(x);
    if position_m.y > near_y - 3.0 {
        return Err(SimError::invalid(
            "camera.elevation_deg",
            cam.elevation_deg,
            format!(
                "the camera would stand {ground_distance_m:.1} m from the target, at y = {:.1} m, inside the line corridor (nearest conductor at y = {near_y:.1} m): the camera must be at least 3 m outside the span; lower the elevation or aim at a higher point",
                position_m.y
            ),
        ));
    }
    Ok(Pose::from_angles(
        position_m,
        yaw,
        elevation,
        cam.roll_deg.to_radians(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn target_is_on_the_optical_axis() {
        let mut scene = Scene::default();
        scene.camera.yaw_deg = 25.0;
        scene.camera.elevation_deg = 40.0;
        let target = Point3::new(150.0, 0.0, 20.0);
        let pose = place_camera(&scene, &target, |_| 0.0).unwrap();
        let k = intrinsics(&scene);
        let px = k.project_camera(&pose.world_to_camera(&target)).unwrap();
        assert_relative_eq!(px[0], k.cx, epsilon = 1e-9);
        assert_relative_eq!(px[1], k.cy, epsilon = 1e-9);
        assert_relative_eq!(pose.pitch_rad().to_degrees(), 40.0, epsilon = 1e-9);
        assert_relative_eq!(pose.azimuth_rad().to_degrees(), 25.0, epsilon = 1e-9);
        assert_relative_eq!(pose.position_m.z, 1.5);
    }

    #[test]
    fn camera_under_the_line_is_refused() {
        let mut scene = Scene::default();
        scene.camera.elevation_deg = 80.0;
        let target = Point3::new(150.0, 0.0, 12.0);
        let e = place_camera(&scene, &target, |_| -6.0).unwrap_err();
        assert!(e.to_string().contains("camera.elevation_deg"), "{e}");
        assert!(e.to_string().contains("corridor"), "{e}");
    }
}
