//! A second line behind the measured one ([`crate::scene::FarLineSpec`]): still, thin wires
//! drawn once per clip into the static layer, through the gimbal's camera and the optical line
//! profile, as the conductors are drawn.

use super::canvas::Coverage;
use crate::Simulation;
use gallop_camera::Camera;
use nalgebra::Point3;

/// Draws the far line's wires as coverage; returns their distance from the camera at mid-span
/// (for their fog), or `None` when the scene has no far line or none of it is in view.
pub fn draw(sim: &Simulation, cov: &mut Coverage, margin: f32, blur_px: f32) -> Option<f64> {
    let scene = sim.scene();
    let spec = scene.clutter.far_line.as_ref()?;
    let cam = Camera {
        intrinsics: *sim.intrinsics(),
        pose: sim.gimbal_pose(),
    };
    let span = scene.span.length_m;
    let (w, h) = (cam.intrinsics.width as f64, cam.intrinsics.height as f64);
    let y = spec.behind_m;
    let mut drew = false;
    // A station every half metre: at these distances a segment spans a few pixels at most.
    let n = (span / 0.5).ceil() as usize;
    for k in 0..spec.wires {
        let z0 = spec.lowest_z_m + spec.spacing_m * k as f64;
        let at = |x: f64| {
            let s = x / span;
            Point3::new(x, y, z0 - 4.0 * spec.sag_m * s * (1.0 - s))
        };
        let mut prev: Option<([f64; 2], f64)> = None;
        for i in 0..=n {
            let p = at(span * i as f64 / n as f64);
            let depth = cam.pose.world_to_camera(&p).z;
            let cur = if depth > 0.5 { cam.project(&p) } else { None }.map(|px| {
                let r = (p - cam.pose.position_m).norm();
                (px, cam.intrinsics.fx * spec.diameter_m / r)
            });
            if let (Some((a, wa)), Some((b, wb))) = (prev, cur) {
                let inside = |q: [f64; 2]| {
                    q[0] > -20.0 && q[1] > -20.0 && q[0] < w + 20.0 && q[1] < h + 20.0
                };
                if inside(a) || inside(b) {
                    let off = |q: [f64; 2]| [q[0] as f32 + margin, q[1] as f32 + margin];
                    cov.segment(off(a), off(b), wa as f32, wb as f32, blur_px, 1.0);
                    drew = true;
                }
            }
            prev = cur;
        }
    }
    drew.then(|| (at_mid(span, y, spec.lowest_z_m) - cam.pose.position_m).norm())
}

fn at_mid(span: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(0.5 * span, y, z)
}
