//! The sky (a gradient over elevation), clouds (fractal noise on a cloud deck) and a distant
//! ridge line, drawn once per clip for the gimbal's view.
//!
//! Every pixel is placed by the direction of its ray in the world, so the sky is what the
//! camera would see in that direction (the horizon is level whatever the roll, clouds shrink
//! towards the horizon as a cloud deck does), and the tripod-shake warp of the static layer
//! moves it consistently with the conductors.

use super::noise::{fbm, fbm1};
use super::Rgb;
use crate::scene::Scene;
use gallop_camera::{Intrinsics, Pose};
use nalgebra::Vector3;

/// Height of the cloud deck, metres (sets how fast clouds shrink towards the horizon).
const CLOUD_DECK_M: f32 = 1500.0;
/// Size of a cloud cell on the deck, metres.
const CLOUD_SCALE_M: f32 = 1400.0;

fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The world direction of a pixel of the gimbal's (unshaken) camera. Distortion is ignored:
/// the sky is smooth, and the ridge shifts by well under a pixel.
pub fn pixel_direction(k: &Intrinsics, pose: &Pose, u: f32, v: f32) -> Vector3<f32> {
    let d = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
    pose.camera_to_world_dir(&d).normalize().cast::<f32>()
}

/// Colour of the sky (with clouds and ridge) in the world direction `d` (unit).
pub fn sky_colour(scene: &Scene, d: &Vector3<f32>, px_angle_rad: f32) -> Rgb {
    let look = &scene.look;
    let to = |c: [f64; 3]| [c[0] as f32, c[1] as f32, c[2] as f32];
    let (zenith, horizon) = (to(look.sky_zenith_rgb), to(look.sky_horizon_rgb));
    let elev = d.z.clamp(-1.0, 1.0).asin();
    let azimuth = d.x.atan2(d.y);
    let seed = scene.seed;
    // Brighter near the horizon (longer path through scattering air), saturating upwards.
    let t = (elev.max(0.0) / 1.0).sqrt().min(1.0);
    let mut c = mix(horizon, zenith, t);
    // Gentle large-scale unevenness so the sky is not a perfect gradient.
    let wobble = 0.97 + 0.06 * fbm1(azimuth * 2.0 + 11.0, 3, seed ^ 0x51);
    c = [c[0] * wobble, c[1] * wobble, c[2] * wobble];
    if d.z > 0.02 && look.cloud_cover > 0.0 {
        let s = CLOUD_DECK_M / d.z / CLOUD_SCALE_M;
        let (x, y) = (d.x * s, d.y * s);
        let n = fbm(x, y, 5, 0.52, seed ^ 0xc10d);
        let th = 0.63 - 0.32 * look.cloud_cover as f32;
        let density = smoothstep(th - 0.05, th + 0.12, n);
        // Thicker parts of a cloud are darker underneath.
        let shade = 0.88 + 0.3 * (fbm(x * 2.1 + 5.0, y * 2.1, 3, 0.5, seed ^ 0x5ade) - 0.5)
            - 0.18 * smoothstep(th, th + 0.3, n);
        let b = look.cloud_brightness as f32 * shade;
        let cloud = [horizon[0] * b, horizon[1] * b, horizon[2] * b];
        // Fade into the horizon haze.
        let haze = smoothstep(0.02, 0.15, d.z);
        c = mix(c, cloud, density * haze);
    }
    if scene.clutter.ridge && scene.clutter.ridge_height_deg > 0.0 {
        let h = (scene.clutter.ridge_height_deg as f32).to_radians()
            * (0.3 + 0.7 * fbm1(azimuth * 4.0, 5, seed ^ 0x41d6));
        let a = (0.5 - (elev - h) / px_angle_rad).clamp(0.0, 1.0);
        if a > 0.0 {
            // A snowy, hazy distant ridge: nearer (lower in the view) hills are less hazy;
            // snowy fields and dark woods mottle them.
            let below = ((h - elev) / (2.0 * h.max(px_angle_rad))).clamp(0.0, 1.0);
            let ridge = mix([0.30, 0.32, 0.33], horizon, 0.55 - 0.35 * below);
            let mottle = fbm(azimuth * 90.0, elev * 160.0, 4, 0.55, seed ^ 7);
            let snow = 0.6 * ((mottle - 0.45) * 3.0).clamp(0.0, 1.0);
            let ridge = mix(ridge, [0.62, 0.63, 0.65], snow);
            c = mix(c, ridge, a);
        }
    } else if elev < 0.0 {
        c = mix(c, [0.55, 0.56, 0.57], (-elev / px_angle_rad).min(1.0));
    }
    c
}
