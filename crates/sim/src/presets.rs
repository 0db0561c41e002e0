//! The built-in scenes: the paper's simulation check (Table 5), its three field sites
//! (Table 6) and the hard cases tracking and measurement must survive.
//!
//! | preset | conductors | amplitude | frequency | what makes it hard |
//! |---|---|---|---|---|
//! | `table5-15/30/45/60` | 1 | 2.0 m | 0.5 Hz | elevation 15/30/45/60 deg (perspective) |
//! | `huaian` | 3 phases vertical + ground wire | 4.3 m | 0.37 Hz | snow, poor light, min spacing ~8 m |
//! | `lianyungang` | 3 phases vertical | 2.33 m | 0.30 Hz | snow, min spacing ~9.6 m |
//! | `suqian` | 2 phases (500 kV, 4-bundles) | 1.6 m | 0.74 Hz | strong wind: shake, blowing snow |
//! | `snow-heavy` | 3 | 2.33 m | 0.30 Hz | dense large flakes, low visibility |
//! | `night` | 3 | 3.0 m | 0.4 Hz | very low light, high gain noise |
//! | `occlusion-10/20/30` | 3 | 2.33 m | 0.30 Hz | 10/20/30 % of the middle phase hidden for 8 s |
//! | `crossing` | 2 | 2.0 m | 0.45 Hz | the two conductors cross in the image |
//! | `rapid-deformation` | 2 | 2.5 m | 0.35 Hz | single + two-loop modes: > 50 % shape change per half cycle |
//! | `tripod-shake` | 1 | 2.0 m | 0.5 Hz | whole-image motion of a few pixels |
//! | `drift` | 2 | 2.0 m | 0.40 -> 0.58 Hz | non-stationary: frequency drift and amplitude growth |
//! | `elliptical` | 1 | 2.0 m | 0.5 Hz | `table5-30` with an elliptical orbit (axis ratio 0.4, tilt 10 deg): across-span motion a single camera cannot see |
//! | `close-range` | 3 | 1.0 m | 0.6 Hz | conductors 4-7 px wide, trees and tower clutter |
//! | `close-range-snow` | 3 | 1.0 m | 0.6 Hz | snow, dusk light, looking towards a lattice tower |
//! | `shake-still` | 2 | 2.0 m | 0.5 Hz | the shake presets' scene with a still camera (their reference) |
//! | `shake-0.05/0.1/0.2` | 2 | 2.0 m | 0.5 Hz | tripod rocked by wind, 0.05/0.1/0.2 deg RMS up to 8 Hz, trees and clouds behind |
//! | `shake-clear-sky` | 2 | 2.0 m | 0.5 Hz | 0.1 deg RMS shake against a clear sky: no background to measure it on |
//! | `h264-2mbps` | 3 | 2.33 m | 0.30 Hz | `lianyungang` without snow, H.264 at 2 Mbit/s: blocking and ringing around the wires |
//! | `h265-4mbps` | 3 | 2.33 m | 0.30 Hz | the same, H.265 at 4 Mbit/s |
//! | `dropped-frames` | 3 | 2.33 m | 0.30 Hz | H.264 at 4 Mbit/s, every 10th capture instant lost (gaps in the timestamps) |
//! | `duplicated-frames` | 3 | 2.33 m | 0.30 Hz | H.264 at 4 Mbit/s, every 12th frame repeats the one before |
//! | `vfr` | 3 | 2.33 m | 0.30 Hz | H.264 at 4 Mbit/s, timestamps jittered by up to 8 ms, every 25th instant lost |
//! | `wide-telephoto` | 2 | 0.35 m | 0.8 Hz | 50 mm lens on the 1/2.8" sensor: conductors 17 and 29 px wide |
//! | `wide-fittings` | 2 (one 4-bundle) | 0.5 m | 0.6 Hz | ~10 px wires, bright sky: clamp and dropper at the tap, Stockbridge dampers, a warning sphere, spacer dampers |
//! | `bright-wire` | 3 | 1.5 m | 0.45 Hz | lit wires brighter than a dusk sky; one goes from bright on dark to dark on bright along its length |
//! | `clutter-trees` | 3 | 2.0 m | 0.45 Hz | tall bare trees whose crowns reach the lower phases |
//! | `clutter-tower` | 3 | 1.5 m | 0.5 Hz | tower A 30 m away at the left edge: lattice, cross-arms, insulator strings |
//! | `clutter-far-line` | 3 | 2.0 m | 0.45 Hz | a still second line 150 m behind, thin wires between the phases (not in the truth) |
//! | `clutter-birds` | 3 | 2.0 m | 0.45 Hz | birds perched on the phases, a dozen on the middle one |
//! | `clutter-droppers` | 3 | 2.0 m | 0.45 Hz | dropper loops 2-3 m deep every 17 m on each phase |
//! | `clutter-snow-branches` | 3 | 2.0 m | 0.45 Hz | winter dusk, snow falling and lying on tall trees' branches |
//! | `fog-20` | 3 | 2.33 m | 0.30 Hz | `lianyungang` in fog: the laser phase keeps 20 % contrast against the grey sky (visibility solved for it) |
//! | `rain` | 3 | 2.33 m | 0.30 Hz | `lianyungang` in rain: 1500 thin, fast, near-vertical streaks ~100 px long, overcast |
//! | `glare` | 3 | 2.33 m | 0.30 Hz | `lianyungang` with a low sun beyond the left edge: bloom and veiling glare wash out the left half |
//! | `exposure-steps` | 2 | 2.0 m | 0.5 Hz | `shake-still` with auto-exposure jumps (-30 %..+20 %) and ramps, white balance warm and cool |
//! | `focus-breathing` | 2 | 2.0 m | 0.5 Hz | `shake-still` with the lens breathing: scale +0.4 % and 1.2 px defocus blur at mid-clip |
//! | `rolling-shutter` | 2 | 2.0 m | 0.5 Hz | `shake-0.1` read out top to bottom in 30 ms: the truth of each row at its own time |
//! | `gimbal-drift` | 2 | 2.0 m | 0.5 Hz | `shake-still` with the gimbal drifting 0.5 deg in pan and -0.3 deg in tilt, recorded in sensors.csv |
//!
//! Amplitudes are exact by construction (the simulation scales the modes); the field sites'
//! minimum spacings are met by solving the static phase spacing for them.

use crate::scene::{ConductorSpec, ModeSpec, OccluderSpec, Scene, VideoCodec};
use crate::{SimError, Simulation};

// issue 13: the wide-conductor and fitting presets.
mod wide;
// issue 16: clutter for the automatic detector.
mod clutter;
// issue 13: weather and camera effects.
mod camera;
mod weather;

/// The names of the built-in scenes, in the order of the table above.
pub fn preset_names() -> &'static [&'static str] {
    &[
        "table5-15",
        "table5-30",
        "table5-45",
        "table5-60",
        "huaian",
        "lianyungang",
        "suqian",
        "snow-heavy",
        "night",
        "occlusion-10",
        "occlusion-20",
        "occlusion-30",
        "crossing",
        "rapid-deformation",
        "tripod-shake",
        "drift",
        "elliptical",
        "close-range",
        "close-range-snow",
        // Issue 13: camera shake.
        "shake-still",
        "shake-0.05",
        "shake-0.1",
        "shake-0.2",
        "shake-clear-sky",
        "h264-2mbps",
        "h265-4mbps",
        "dropped-frames",
        "duplicated-frames",
        "vfr",
        // issue 13: wide conductors and fittings (kept together for merging)
        "wide-telephoto",
        "wide-fittings",
        "bright-wire",
        // issue 16: clutter for the automatic detector
        "clutter-trees",
        "clutter-tower",
        "clutter-far-line",
        "clutter-birds",
        "clutter-droppers",
        "clutter-snow-branches",
        // issue 13: weather and camera effects
        "fog-20",
        "rain",
        "glare",
        "exposure-steps",
        "focus-breathing",
        "rolling-shutter",
        "gimbal-drift",
    ]
}

impl Scene {
    /// The built-in scene `name` with random seed `seed`.
    pub fn preset(name: &str, seed: u64) -> Result<Scene, SimError> {
        let mut s = match name {
            "table5-15" => table5(15.0),
            "table5-30" => table5(30.0),
            "table5-45" => table5(45.0),
            "table5-60" => table5(60.0),
            "huaian" => huaian()?,
            "lianyungang" => lianyungang()?,
            "suqian" => suqian(),
            "snow-heavy" => snow_heavy()?,
            "night" => night(),
            "occlusion-10" => occlusion(0.10)?,
            "occlusion-20" => occlusion(0.20)?,
            "occlusion-30" => occlusion(0.30)?,
            "crossing" => crossing()?,
            "rapid-deformation" => rapid_deformation(),
            "tripod-shake" => tripod_shake(),
            "drift" => drift(),
            "elliptical" => elliptical(),
            "close-range" => close_range(false),
            "close-range-snow" => close_range(true),
            "shake-still" => shaken(0.0, true),
            "shake-0.05" => shaken(0.05, true),
            "shake-0.1" => shaken(0.1, true),
            "shake-0.2" => shaken(0.2, true),
            "shake-clear-sky" => shaken(0.1, false),
            "h264-2mbps" => video(VideoCodec::H264, 2.0, [0, 0], 0.0)?,
            "h265-4mbps" => video(VideoCodec::H265, 4.0, [0, 0], 0.0)?,
            "dropped-frames" => video(VideoCodec::H264, 4.0, [10, 0], 0.0)?,
            "duplicated-frames" => video(VideoCodec::H264, 4.0, [0, 12], 0.0)?,
            "vfr" => video(VideoCodec::H264, 4.0, [25, 0], 8.0)?,
            // issue 13: wide conductors and fittings
            "wide-telephoto" => wide::wide_telephoto(),
            "wide-fittings" => wide::wide_fittings(),
            "bright-wire" => wide::bright_wire(),
            // issue 16: clutter for the automatic detector
            "clutter-trees" => clutter::trees(),
            "clutter-tower" => clutter::tower(),
            "clutter-far-line" => clutter::far_line(),
            "clutter-birds" => clutter::birds(),
            "clutter-droppers" => clutter::droppers(),
            "clutter-snow-branches" => clutter::snow_branches(),
            // issue 13: weather and camera effects
            "fog-20" => weather::fog()?,
            "rain" => weather::rain()?,
            "glare" => weather::glare()?,
            "exposure-steps" => camera::exposure_steps(),
            "focus-breathing" => camera::focus_breathing(),
            "rolling-shutter" => camera::rolling_shutter(),
            "gimbal-drift" => camera::gimbal_drift(),
            _ => {
                return Err(SimError::UnknownPreset {
                    name: name.to_string(),
                    known: preset_names().join(", "),
                })
            }
        };
        s.name = name.to_string();
        s.seed = seed;
        Ok(s)
    }
}

/// Three (or `n`) phases stacked vertically at `y_m`, the lowest attached at `lowest_z_m`.
fn vertical_phases(
    n: usize,
    y_m: f64,
    lowest_z_m: f64,
    spacing_m: f64,
    sag_m: f64,
    lag_step_deg: f64,
) -> Vec<ConductorSpec> {
    // Top phase first (scene order is the order spacings are reported in).
    (0..n)
        .map(|k| {
            let z = lowest_z_m + spacing_m * (n - 1 - k) as f64;
            ConductorSpec {
                label: ["A", "B", "C", "D"][k].into(),
                a_y_m: y_m,
                b_y_m: y_m,
                a_z_m: z,
                b_z_m: z,
                sag_m,
                phase_lag_deg: lag_step_deg * k as f64,
                ..ConductorSpec::default()
            }
        })
        .collect()
}

/// `n` phases side by side at height `z_m`, the nearest (to the camera, lowest y) first.
fn horizontal_phases(
    n: usize,
    first_y_m: f64,
    z_m: f64,
    spacing_m: f64,
    sag_m: f64,
    lag_step_deg: f64,
) -> Vec<ConductorSpec> {
    (0..n)
        .map(|k| {
            let y = first_y_m + spacing_m * k as f64;
            ConductorSpec {
                label: ["A", "B", "C", "D"][k].into(),
                a_y_m: y,
                b_y_m: y,
                a_z_m: z_m,
                b_z_m: z_m,
                sag_m,
                phase_lag_deg: lag_step_deg * k as f64,
                ..ConductorSpec::default()
            }
        })
        .collect()
}

/// Adjusts the static phase spacing so the clip's minimum spacing over all adjacent pairs is
/// `want_m`. `apply(scene, spacing)` rebuilds the conductors for a spacing. The minimum grows
/// with the static spacing almost one for one, so a fixed-point iteration converges in a few
/// steps.
fn solve_spacing(
    mut scene: Scene,
    want_m: f64,
    mut spacing_m: f64,
    apply: impl Fn(&mut Scene, f64),
) -> Result<Scene, SimError> {
    for _ in 0..12 {
        apply(&mut scene, spacing_m);
        let sim = Simulation::new(&scene)?;
        let got = crate::truth::phase_pairs(&sim)
            .into_iter()
            .filter_map(|(a, b)| crate::truth::min_spacing(&sim, a, b))
            .map(|s| s.min_spacing_m)
            .fold(f64::INFINITY, f64::min);
        if (got - want_m).abs() < 1e-4 {
            break;
        }
        spacing_m += want_m - got;
    }
    Ok(scene)
}

fn table5(elevation_deg: f64) -> Scene {
    let mut s = Scene::default();
    s.camera.elevation_deg = elevation_deg;
    s.gallop.amplitude_m = 2.0;
    s.gallop.frequency_hz = 0.5;
    s.look.cloud_cover = 0.25;
    s
}

/// Grey winter dusk with snow, the light of the paper's field sites.
fn winter(s: &mut Scene, exposure: f64, flakes: usize) {
    s.look.sky_zenith_rgb = [0.55, 0.58, 0.62];
    s.look.sky_horizon_rgb = [0.80, 0.81, 0.83];
    s.look.cloud_cover = 0.8;
    s.look.cloud_brightness = 0.88;
    s.look.conductor_rgb = [0.16, 0.16, 0.17];
    s.look.exposure = exposure;
    s.weather.snow_flakes = flakes;
    s.weather.visibility_m = 2500.0;
}

fn huaian() -> Result<Scene, SimError> {
    let mut s = Scene::default();
    s.span.length_m = 280.0;
    s.gallop.amplitude_m = 4.3;
    s.gallop.frequency_hz = 0.37;
    // Field galloping is mildly elliptical. The orbit's axes are kept vertical/horizontal: a
    // tilted orbit moves the conductor across the span in step with its vertical motion, which
    // a single camera reads as extra vertical motion (see the `elliptical` preset).
    s.gallop.axis_ratio = 0.1;
    s.gallop.tilt_deg = 0.0;
    s.gallop.modes = vec![
        ModeSpec::default(),
        ModeSpec {
            loops: 1,
            harmonic: 2,
            weight: 0.08,
            phase_deg: 30.0,
        },
    ];
    s.camera.elevation_deg = 14.0;
    s.camera.yaw_deg = 12.0;
    s.laser_target.conductor = 1;
    s.laser_target.station_x_m = 140.0;
    winter(&mut s, 0.35, 3000);
    s.look.read_noise = 0.006;
    s.clutter.trees = 3;
    s.clutter.tree_height_frac = 0.25;
    s.clutter.ridge_height_deg = 9.0;
    let build = |s: &mut Scene, spacing: f64| {
        let mut c = vertical_phases(3, 0.0, 24.0, spacing, 7.0, 40.0);
        for (k, cond) in c.iter_mut().enumerate() {
            cond.amplitude_scale = [1.0, 0.97, 0.92][k];
        }
        let top = c[0].a_z_m;
        c.push(ConductorSpec {
            label: "ground".into(),
            ground_wire: true,
            a_y_m: 0.0,
            b_y_m: 0.0,
            a_z_m: top + 5.0,
            b_z_m: top + 5.0,
            sag_m: 6.0,
            diameter_m: 0.0135,
            ice_thickness_m: 0.008,
            amplitude_scale: 0.6,
            phase_lag_deg: -20.0,
            ..ConductorSpec::default()
        });
        s.conductors = c;
    };
    solve_spacing(s, 7.99, 10.0, build)
}

fn lianyungang() -> Result<Scene, SimError> {
    let mut s = Scene::default();
    s.span.length_m = 320.0;
    s.gallop.amplitude_m = 2.33;
    s.gallop.frequency_hz = 0.30;
    s.gallop.axis_ratio = 0.1;
    s.gallop.tilt_deg = 0.0;
    s.gallop.modes = vec![
        ModeSpec::default(),
        ModeSpec {
            loops: 1,
            harmonic: 2,
            weight: 0.06,
            phase_deg: 0.0,
        },
    ];
    s.camera.elevation_deg = 16.0;
    s.camera.yaw_deg = -8.0;
    s.laser_target.conductor = 1;
    s.laser_target.station_x_m = 165.0;
    winter(&mut s, 0.6, 3000);
    s.clutter.trees = 2;
    // A 110 kV double-circuit line: each circuit's phases hang one above the other, so the
    // phase lag compresses their spacing in the vertical plane the camera sees (the paper
    // measured the 9.56 m minimum from the image).
    let build = |s: &mut Scene, spacing: f64| {
        let mut c = vertical_phases(3, 0.0, 20.0, spacing, 8.0, 60.0);
        for (k, cond) in c.iter_mut().enumerate() {
            cond.amplitude_scale = [0.93, 1.0, 0.95][k];
        }
        s.conductors = c;
    };
    solve_spacing(s, 9.6, 10.0, build)
}

fn suqian() -> Scene {
    let mut s = Scene::default();
    s.span.length_m = 450.0;
    s.gallop.amplitude_m = 1.6;
    s.gallop.frequency_hz = 0.74;
    s.gallop.axis_ratio = 0.1;
    s.gallop.tilt_deg = 0.0;
    // 500 kV: four-bundles of LGJ-400 (27.6 mm) with 450 mm spacing, 13 m between phases.
    s.conductors = horizontal_phases(2, -6.5, 44.0, 13.0, 14.0, 50.0);
    for c in &mut s.conductors {
        c.diameter_m = 0.0276;
        c.ice_thickness_m = 0.008;
        c.bundle_count = 4;
        c.bundle_spacing_m = 0.45;
    }
    s.conductors[1].amplitude_scale = 0.9;
    s.camera.elevation_deg = 22.0;
    s.camera.yaw_deg = 15.0;
    s.laser_target.conductor = 0;
    s.laser_target.station_x_m = 225.0;
    winter(&mut s, 0.5, 1200);
    // Strong wind: the tripod rocks and the snow blows sideways.
    s.shake.rms_deg = 0.03;
    s.shake.bandwidth_hz = 3.0;
    s.weather.snow_drift_px_s = 420.0;
    s.weather.snow_fall_px_s = 200.0;
    s
}

fn snow_heavy() -> Result<Scene, SimError> {
    let mut s = lianyungang()?;
    s.weather.snow_flakes = 7000;
    s.weather.snow_size_px = 8.0;
    s.weather.visibility_m = 450.0;
    s.look.exposure = 0.5;
    Ok(s)
}

fn night() -> Scene {
    let mut s = Scene::default();
    s.span.length_m = 300.0;
    s.gallop.amplitude_m = 3.0;
    s.gallop.frequency_hz = 0.4;
    s.conductors = vertical_phases(3, 0.0, 22.0, 9.0, 7.0, 45.0);
    s.camera.elevation_deg = 15.0;
    s.laser_target.conductor = 1;
    // A dark overcast sky lit from below by a town's glow.
    s.look.sky_zenith_rgb = [0.12, 0.11, 0.14];
    s.look.sky_horizon_rgb = [0.55, 0.42, 0.30];
    s.look.cloud_cover = 0.9;
    s.look.cloud_brightness = 1.1;
    s.look.conductor_rgb = [0.02, 0.02, 0.02];
    s.look.exposure = 0.15;
    s.look.read_noise = 0.006;
    s.look.shot_noise = 0.02;
    s.clutter.ridge = true;
    s
}

fn occlusion(fraction: f64) -> Result<Scene, SimError> {
    let mut s = lianyungang()?;
    s.weather.snow_flakes = 0;
    s.look.exposure = 0.8;
    s.occluders = vec![OccluderSpec {
        conductor: 1,
        fraction,
        position: 0.6,
        start_s: 4.0,
        end_s: 12.0,
    }];
    Ok(s)
}

fn crossing() -> Result<Scene, SimError> {
    let mut s = Scene::default();
    s.gallop.amplitude_m = 2.0;
    s.gallop.frequency_hz = 0.45;
    s.camera.elevation_deg = 20.0;
    s.camera.yaw_deg = 0.0;
    s.laser_target.station_x_m = 150.0;
    let mut near = ConductorSpec {
        label: "A".into(),
        a_z_m: 34.0,
        b_z_m: 22.0,
        ..ConductorSpec::default()
    };
    near.phase_lag_deg = 0.0;
    let far = ConductorSpec {
        label: "B".into(),
        a_y_m: 8.0,
        b_y_m: 8.0,
        a_z_m: 22.0,
        b_z_m: 34.0,
        phase_lag_deg: 70.0,
        ..ConductorSpec::default()
    };
    s.conductors = vec![near, far];
    // Raise the far conductor so that, at the target station, it lies exactly behind the near
    // one on the camera's line of sight: the two cross at the image centre.
    let sim = Simulation::new(&s)?;
    let cam = sim.camera_at(0);
    let x = s.laser_target.station_x_m;
    let on_axis = cam.ray([cam.intrinsics.cx, cam.intrinsics.cy]);
    let far_point = sim.rest_point(1, x);
    let s_along = (far_point.y - on_axis.origin_m.y) / on_axis.direction.y;
    let want_z = on_axis.origin_m.z + s_along * on_axis.direction.z;
    let lift = want_z - far_point.z;
    s.conductors[1].a_z_m += lift;
    s.conductors[1].b_z_m += lift;
    Ok(s)
}

fn rapid_deformation() -> Scene {
    let mut s = Scene::default();
    // A short span seen from far along it, so the view holds most of a loop and the node.
    s.span.length_m = 160.0;
    s.gallop.amplitude_m = 2.5;
    s.gallop.frequency_hz = 0.35;
    s.gallop.modes = vec![
        ModeSpec::default(),
        ModeSpec {
            loops: 2,
            harmonic: 2,
            weight: 0.75,
            phase_deg: 90.0,
        },
    ];
    s.conductors = horizontal_phases(2, 0.0, 26.0, 6.0, 4.0, 30.0);
    s.camera.elevation_deg = 10.0;
    s.camera.yaw_deg = 40.0;
    s.laser_target.station_x_m = 60.0;
    s
}

fn tripod_shake() -> Scene {
    let mut s = table5(30.0);
    s.shake.rms_deg = 0.08;
    s.shake.bandwidth_hz = 4.0;
    s.clutter.trees = 2;
    s
}

fn elliptical() -> Scene {
    let mut s = table5(30.0);
    s.gallop.axis_ratio = 0.4;
    s.gallop.tilt_deg = 10.0;
    s
}

fn drift() -> Scene {
    let mut s = Scene::default();
    s.gallop.amplitude_m = 2.0;
    s.gallop.frequency_hz = 0.40;
    s.gallop.drift_hz_per_s = 0.009;
    s.gallop.growth_per_s = 0.04;
    s.conductors = vertical_phases(2, 0.0, 24.0, 8.0, 8.0, 35.0);
    s.camera.elevation_deg = 18.0;
    s
}

fn close_range(snow: bool) -> Scene {
    let mut s = Scene::default();
    s.span.length_m = 150.0;
    s.gallop.amplitude_m = 1.0;
    s.gallop.frequency_hz = 0.6;
    // 35 kV style: three phases side by side, 3 m apart, heavily iced.
    s.conductors = horizontal_phases(3, -3.0, 14.0, 3.0, 3.0, 40.0);
    for c in &mut s.conductors {
        c.diameter_m = 0.0216;
        c.ice_thickness_m = 0.015;
    }
    s.camera.elevation_deg = 35.0;
    s.camera.yaw_deg = -15.0;
    s.laser_target.conductor = 1;
    s.laser_target.station_x_m = 75.0;
    s.clutter.trees = 4;
    s.clutter.tree_height_frac = 0.45;
    if snow {
        winter(&mut s, 0.4, 2500);
        s.weather.snow_size_px = 7.0;
        // Look along the line towards tower B: its lattice stands behind the conductors.
        s.laser_target.station_x_m = 140.0;
        s.camera.yaw_deg = 32.0;
    }
    s
}

/// `lianyungang` in clear air, recorded as a field camera does: compressed by `codec` at
/// `bitrate_mbps`, with every `[drop, duplicate]`-th frame lost or repeated and the
/// timestamps jittered by up to `jitter_ms`.
fn video(
    codec: VideoCodec,
    bitrate_mbps: f64,
    [drop_every, duplicate_every]: [usize; 2],
    jitter_ms: f64,
) -> Result<Scene, SimError> {
    let mut s = lianyungang()?;
    s.weather.snow_flakes = 0;
    s.look.exposure = 0.8;
    let r = &mut s.recording;
    r.codec = codec;
    r.bitrate_mbps = bitrate_mbps;
    r.drop_every = drop_every;
    r.duplicate_every = duplicate_every;
    r.jitter_ms = jitter_ms;
    Ok(s)
}

/// Two phases in front of a treeline and broken cloud, the tripod rocked by gusts of
/// `rms_deg` (per axis, spread up to 8 Hz); without `background` the sky is clear and empty,
/// so nothing static shows the shake.
fn shaken(rms_deg: f64, background: bool) -> Scene {
    let mut s = Scene::default();
    s.gallop.amplitude_m = 2.0;
    s.gallop.frequency_hz = 0.5;
    s.conductors = vertical_phases(2, 0.0, 22.0, 7.0, 7.0, 40.0);
    s.camera.elevation_deg = 18.0;
    s.camera.yaw_deg = 10.0;
    // Aimed at the upper phase, the lower one below it and the treeline at the bottom.
    s.laser_target.conductor = 0;
    s.shake.rms_deg = rms_deg;
    s.shake.bandwidth_hz = 8.0;
    if background {
        s.look.cloud_cover = 0.5;
        s.clutter.trees = 5;
        s.clutter.tree_height_frac = 0.12;
    } else {
        s.look.cloud_cover = 0.0;
        s.clutter.trees = 0;
        s.clutter.ridge = false;
        s.clutter.towers = false;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_builds_and_simulates() {
        for name in preset_names() {
            let s = Scene::preset(name, 3).unwrap();
            assert_eq!(s.name, *name);
            let sim = Simulation::new(&s).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(sim.frame_count(), 500, "{name}");
            assert!(sim.scene().fps == 25.0);
        }
        let e = Scene::preset("huaiyin", 1).unwrap_err().to_string();
        assert!(e.contains("huaiyin") && e.contains("lianyungang"), "{e}");
    }
}
