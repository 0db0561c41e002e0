//! Issue 13's weather: fog at 20 % contrast, rain streaks and low-sun glare, each on
//! `lianyungang` in clear air (the video presets' base) with a few parameters changed.

use super::lianyungang;
use crate::scene::{GlareSpec, RainSpec, Scene};
use crate::{SimError, Simulation};

/// Contrast the fog leaves between the laser conductor and the sky behind it.
pub(super) const FOG_CONTRAST: f64 = 0.20;

/// `lianyungang` without its snow, in daylight.
fn clear() -> Result<Scene, SimError> {
    let mut s = lianyungang()?;
    s.weather.snow_flakes = 0;
    s.weather.visibility_m = 0.0;
    s.look.exposure = 0.8;
    Ok(s)
}

/// Weber contrast of a conductor of colour `conductor_rgb` against a sky of `sky_rgb`, by
/// their mean over the channels (grey colours here): `(L_sky - L_conductor) / L_sky`.
pub(super) fn weber_contrast(sky_rgb: [f64; 3], conductor_rgb: [f64; 3]) -> f64 {
    let l = |c: [f64; 3]| (c[0] + c[1] + c[2]) / 3.0;
    (l(sky_rgb) - l(conductor_rgb)) / l(sky_rgb)
}

/// Fog so thick that the laser conductor keeps [`FOG_CONTRAST`] of contrast against the sky.
/// The sky in fog is the fog itself: one even grey (the horizon colour, which is also the
/// airlight the fog mixes in), no clouds, the ridge and the far trees gone. By Koschmieder the
/// conductor at range d keeps `exp(-3.912 d / V)` of its clear-air contrast C0, so the
/// visibility is `V = 3.912 d / ln(C0 / 0.2)` (other phases, a little nearer or farther,
/// keep a little more or less).
pub(super) fn fog() -> Result<Scene, SimError> {
    let mut s = clear()?;
    let grey = [0.78, 0.79, 0.80];
    s.look.sky_zenith_rgb = grey;
    s.look.sky_horizon_rgb = grey;
    s.look.cloud_cover = 0.0;
    s.clutter.ridge = false;
    let sim = Simulation::new(&s)?;
    let range_m = (sim.laser_target_m() - sim.gimbal_pose().position_m).norm();
    let clear_contrast = weber_contrast(grey, s.look.conductor_rgb);
    s.weather.visibility_m = 3.912 * range_m / (clear_contrast / FOG_CONTRAST).ln();
    Ok(s)
}

/// Steady rain under an overcast sky: 1500 streaks in view, the nearest falling at
/// 5000 px/s (100 px within the 20 ms exposure), slanted 6 deg by the wind; the rain haze
/// cuts the visibility to 3 km.
pub(super) fn rain() -> Result<Scene, SimError> {
    let mut s = clear()?;
    s.look.sky_zenith_rgb = [0.50, 0.53, 0.57];
    s.look.sky_horizon_rgb = [0.72, 0.74, 0.77];
    s.look.cloud_cover = 0.85;
    s.look.cloud_brightness = 0.9;
    s.look.exposure = 0.6;
    s.weather.visibility_m = 3000.0;
    s.weather.rain = RainSpec {
        drops: 1500,
        ..RainSpec::default()
    };
    Ok(s)
}

/// A low winter sun just beyond the left edge of the view: a bloom that clips the sky at the
/// left edge and a veiling glare over the left half, where the wires lose most of their
/// contrast.
pub(super) fn glare() -> Result<Scene, SimError> {
    let mut s = clear()?;
    s.look.glare = GlareSpec {
        bloom: 0.6,
        veil: 0.25,
        centre: [-0.05, 0.35],
        radius: 0.18,
        ..GlareSpec::default()
    };
    Ok(s)
}
