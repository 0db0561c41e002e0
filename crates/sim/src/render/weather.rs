//! Falling snow in front of the lines, and fog.
//!
//! **Snow**: each flake has a depth class (near flakes are large, defocused, fast across the
//! image and faint per pixel; far ones small and slow), a start position, a fall velocity with
//! wind drift, and a sideways flutter. Its position at any time is a closed form (wrapped
//! round a slightly larger area than the image), so any frame renders on its own. During the
//! exposure (half the frame interval) it moves, so it is drawn as a motion-blurred capsule
//! whose opacity is spread over its streak. A flake scatters the diffuse daylight: it is
//! drawn near-white over whatever is behind it (in dim scenes the exposure darkens it with
//! the rest).
//!
//! **Rain**: each drop has a depth class and a start position like a flake, and falls in a
//! straight line, slanted by the wind, fast enough (thousands of pixels per second for the
//! nearest) that within the exposure it is a streak tens of pixels long and one or two wide:
//! nearer drops faster, wider and more opaque. It is drawn with the snow's capsule, in the
//! colour of the bright sky it refracts.
//!
//! **Fog**: an object at distance d keeps `exp(-3.912 d / V)` of its contrast for a
//! meteorological visibility V (Koschmieder); the rest is replaced by the horizon sky colour.

use crate::rng;
use crate::scene::Scene;
use rand::Rng;

/// Radiance of a snowflake (grey-white).
pub const FLAKE_RGB: [f32; 3] = [0.97, 0.97, 1.0];

/// Radiance of a rain streak: a drop is a wide-angle lens onto the bright sky and the ground,
/// a little lighter than an overcast sky.
pub const RAIN_RGB: [f32; 3] = [0.90, 0.92, 0.95];

/// Extra area around the image over which flakes wrap, pixels.
const WRAP_MARGIN_PX: f32 = 24.0;

/// One snowflake's constant parameters.
#[derive(Debug, Clone, Copy)]
pub struct Flake {
    u0: f32,
    v0: f32,
    /// 0 = nearest, 1 = farthest.
    depth: f32,
    flutter_px: f32,
    flutter_hz: f32,
    phase: f32,
}

/// A flake as drawn on one frame: a capsule from `a` to `b` of Gaussian radius `sigma_px`.
#[derive(Debug, Clone, Copy)]
pub struct FlakeDraw {
    /// Start of the streak, pixels.
    pub a: [f32; 2],
    /// End of the streak, pixels.
    pub b: [f32; 2],
    /// Gaussian radius, pixels.
    pub sigma_px: f32,
    /// Peak opacity.
    pub opacity: f32,
    /// Colour.
    pub rgb: [f32; 3],
}

impl FlakeDraw {
    /// Rows the flake touches, inclusive.
    pub fn rows(&self) -> (f32, f32) {
        let r = 3.0 * self.sigma_px + 1.0;
        (self.a[1].min(self.b[1]) - r, self.a[1].max(self.b[1]) + r)
    }
}

/// The snowflakes of a scene.
pub fn flakes(scene: &Scene) -> Vec<Flake> {
    let mut r = rng::stream(scene.seed, "snow");
    let (w, h) = (scene.camera.width_px as f32, scene.camera.height_px as f32);
    (0..scene.weather.snow_flakes)
        .map(|_| Flake {
            u0: r.random::<f32>() * (w + 2.0 * WRAP_MARGIN_PX),
            v0: r.random::<f32>() * (h + 2.0 * WRAP_MARGIN_PX),
            // More far flakes than near ones (a volume grows with distance).
            depth: r.random::<f32>().sqrt(),
            flutter_px: 2.0 + 10.0 * r.random::<f32>(),
            flutter_hz: 0.3 + 1.2 * r.random::<f32>(),
            phase: r.random::<f32>() * std::f32::consts::TAU,
        })
        .collect()
}

/// The flakes as drawn at time `t_s` (exposure `exposure_s`).
pub fn flake_draws(scene: &Scene, flakes: &[Flake], t_s: f64, exposure_s: f64) -> Vec<FlakeDraw> {
    let wx = &scene.weather;
    let (w, h) = (scene.camera.width_px as f32, scene.camera.height_px as f32);
    let (pw, ph) = (w + 2.0 * WRAP_MARGIN_PX, h + 2.0 * WRAP_MARGIN_PX);
    let pos = |f: &Flake, t: f32, near: f32| -> [f32; 2] {
        let speed = 0.15 + 0.85 * near;
        let flutter =
            f.flutter_px * near * (std::f32::consts::TAU * f.flutter_hz * t + f.phase).sin();
        let u = f.u0 + wx.snow_drift_px_s as f32 * speed * t + flutter;
        let v = f.v0 + wx.snow_fall_px_s as f32 * speed * t;
        [
            u.rem_euclid(pw) - WRAP_MARGIN_PX,
            v.rem_euclid(ph) - WRAP_MARGIN_PX,
        ]
    };
    let t = t_s as f32;
    let half = 0.5 * exposure_s as f32;
    flakes
        .iter()
        .map(|f| {
            let near = 1.0 - f.depth;
            let centre = pos(f, t, near);
            // The streak, as an offset from the centre so wrapping never tears it in two.
            let ahead = pos(f, t + half, near);
            let behind = pos(f, t - half, near);
            let d = |p: [f32; 2]| {
                let du = p[0] - centre[0];
                let dv = p[1] - centre[1];
                let wrap = |x: f32, period: f32| x - period * (x / period).round();
                [wrap(du, pw), wrap(dv, ph)]
            };
            let (da, db) = (d(behind), d(ahead));
            let a = [centre[0] + da[0], centre[1] + da[1]];
            let b = [centre[0] + db[0], centre[1] + db[1]];
            let size = wx.snow_size_px as f32 * (0.18 + 0.82 * near * near);
            let sigma_px = (0.5 * size).max(0.45);
            let streak = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            // Near flakes are defocused (fainter per pixel); a streak spreads the same light
            // over a longer path.
            let opacity = (0.95 - 0.35 * near) * (2.0 * sigma_px / (2.0 * sigma_px + streak));
            FlakeDraw {
                a,
                b,
                sigma_px,
                opacity,
                rgb: FLAKE_RGB,
            }
        })
        .collect()
}

/// One raindrop's constant parameters: start position and depth (0 = nearest, 1 = farthest).
#[derive(Debug, Clone, Copy)]
pub struct Drop {
    u0: f32,
    v0: f32,
    depth: f32,
}

/// The raindrops of a scene.
pub fn drops(scene: &Scene) -> Vec<Drop> {
    let mut r = rng::stream(scene.seed, "rain");
    let (w, h) = (scene.camera.width_px as f32, scene.camera.height_px as f32);
    (0..scene.weather.rain.drops)
        .map(|_| Drop {
            u0: r.random::<f32>() * (w + 2.0 * WRAP_MARGIN_PX),
            v0: r.random::<f32>() * (h + 2.0 * WRAP_MARGIN_PX),
            depth: r.random::<f32>().sqrt(),
        })
        .collect()
}

/// The rain streaks as drawn at time `t_s` (exposure `exposure_s`).
pub fn rain_draws(scene: &Scene, drops: &[Drop], t_s: f64, exposure_s: f64) -> Vec<FlakeDraw> {
    let rain = &scene.weather.rain;
    let (w, h) = (scene.camera.width_px as f32, scene.camera.height_px as f32);
    let (pw, ph) = (w + 2.0 * WRAP_MARGIN_PX, h + 2.0 * WRAP_MARGIN_PX);
    let (sin, cos) = (rain.slant_deg as f32).to_radians().sin_cos();
    let t = t_s as f32;
    let half = 0.5 * exposure_s as f32;
    drops
        .iter()
        .map(|d| {
            let near = 1.0 - d.depth;
            let speed = rain.fall_px_s as f32 * (0.3 + 0.7 * near);
            let (vu, vv) = (speed * sin, speed * cos);
            let centre = [
                (d.u0 + vu * t).rem_euclid(pw) - WRAP_MARGIN_PX,
                (d.v0 + vv * t).rem_euclid(ph) - WRAP_MARGIN_PX,
            ];
            // Straight and uniform: the streak is the centre -+ half the exposure's travel.
            let a = [centre[0] - vu * half, centre[1] - vv * half];
            let b = [centre[0] + vu * half, centre[1] + vv * half];
            let sigma_px = (0.5 * rain.width_px as f32 * (0.35 + 0.65 * near)).max(0.3);
            FlakeDraw {
                a,
                b,
                sigma_px,
                opacity: rain.opacity as f32 * (0.3 + 0.7 * near),
                rgb: RAIN_RGB,
            }
        })
        .collect()
}

/// Fraction of an object's contrast lost to fog at distance `d_m` (0 = clear air).
pub fn fog_fraction(scene: &Scene, d_m: f64) -> f32 {
    let v = scene.weather.visibility_m;
    if v <= 0.0 {
        0.0
    } else {
        (1.0 - (-3.912 * d_m / v).exp()) as f32
    }
}
