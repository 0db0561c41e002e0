//! Issue 13's weather and camera presets: each effect's physics or truth, on a few frames.

use gallop_sim::render::weather;
use gallop_sim::scene::exposure_factors_at;
use gallop_sim::{Scene, Simulation};
use image::{GrayImage, RgbImage};

/// A preset with `frames` frames and `sets` applied, seed 5.
fn scene(name: &str, frames: usize, sets: &[&str]) -> Scene {
    let mut s = Scene::preset(name, 5).unwrap();
    s.frames = frames;
    let sets: Vec<String> = sets.iter().map(|x| x.to_string()).collect();
    s.with_overrides(&sets).unwrap()
}

/// The same without sensor noise or vignetting, so line profiles can be read off the pixels.
fn clean(name: &str, frames: usize, sets: &[&str]) -> Simulation {
    let mut all = vec![
        "look.read_noise=0",
        "look.shot_noise=0",
        "look.vignetting=0",
    ];
    all.extend_from_slice(sets);
    Simulation::new(&scene(name, frames, &all)).unwrap()
}

fn render(sim: &Simulation, frame: usize) -> (RgbImage, GrayImage) {
    let mut rgb = RgbImage::new(1, 1);
    let mut labels = GrayImage::new(1, 1);
    sim.render(frame, &mut rgb, Some(&mut labels));
    (rgb, labels)
}

/// Whether conductor `c`'s label is among the 3x3 pixels round `(u, v)`.
fn labelled_near(labels: &GrayImage, u: u32, v: u32, c: usize) -> bool {
    (u - 1..=u + 1).any(|x| (v - 1..=v + 1).any(|y| labels.get_pixel(x, y).0[0] == c as u8 + 1))
}

fn luma(rgb: &RgbImage, u: u32, v: u32) -> f64 {
    let p = rgb.get_pixel(u, v).0;
    (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
}

/// Imaged width of conductor `c` at station `x` on `frame`, pixels.
fn width_px(sim: &Simulation, c: usize, frame: usize, x: f64) -> f64 {
    let cam = sim.camera_at(frame);
    let p = sim.conductor_world(c, sim.time_s(frame), x);
    cam.intrinsics.fx * sim.scene().conductors[c].outer_diameter_m()
        / (p - cam.pose.position_m).norm()
}

/// The Weber contrast `(sky - line) / sky` of conductor `c` on `frame` read off the pixels at
/// its truth points `points` (indices): the darkness integrated across the column is the
/// imaged width (over the cosine of the slope) times `sky - line`, so the contrast is that
/// integral over width x sky. Averaged over the points.
fn measured_contrast(
    sim: &Simulation,
    rgb: &RgbImage,
    c: usize,
    frame: usize,
    points: std::ops::Range<usize>,
) -> f64 {
    let line = sim.true_centreline(c, frame);
    let mut sum = 0.0;
    let n = points.len();
    for k in points {
        let p = line.points_px[k];
        let q = line.points_px[k + 1];
        let u = p[0].round() as u32;
        let v = p[1].round() as u32;
        let sky = 0.5 * (luma(rgb, u, v - 14) + luma(rgb, u, v + 14));
        let dark: f64 = (v - 8..=v + 8).map(|y| sky - luma(rgb, u, y)).sum();
        let slope = (q[1] - p[1]) / (q[0] - p[0]);
        let w = width_px(sim, c, frame, line.x_m[k]) * (1.0 + slope * slope).sqrt();
        sum += dark / (w * sky);
    }
    sum / n as f64
}

#[test]
fn fog_leaves_the_laser_phase_twenty_percent_contrast() {
    let sim = clean("fog-20", 3, &[]);
    let (rgb, _) = render(&sim, 1);
    let c = sim.scene().laser_target.conductor;
    let n = sim.true_centreline(c, 1).points_px.len();
    // The middle half of the line, around the laser target.
    let got = measured_contrast(&sim, &rgb, c, 1, n / 4..3 * n / 4);
    assert!((got - 0.20).abs() < 0.02, "contrast {got:.3}");
    // In clear air the same wire has its full contrast against the grey sky.
    let clear = clean("fog-20", 3, &["weather.visibility_m=0"]);
    let (rgb, _) = render(&clear, 1);
    let clear_contrast = measured_contrast(&clear, &rgb, c, 1, n / 4..3 * n / 4);
    let look = &clear.scene().look;
    let l = |c: [f64; 3]| c.iter().sum::<f64>() / 3.0;
    let want = (l(look.sky_horizon_rgb) - l(look.conductor_rgb)) / l(look.sky_horizon_rgb);
    assert!(
        (clear_contrast - want).abs() < 0.03,
        "clear-air contrast {clear_contrast:.3} vs {want:.3}"
    );
}

#[test]
fn rain_streaks_are_long_thin_near_vertical_and_not_in_the_truth() {
    let s = scene("rain", 3, &[]);
    let r = &s.weather.rain;
    let exposure_s = 0.5 / s.fps;
    let draws = weather::rain_draws(&s, &weather::drops(&s), 0.6, exposure_s);
    assert_eq!(draws.len(), r.drops);
    let mut long = 0;
    for d in &draws {
        let (du, dv) = (d.b[0] - d.a[0], d.b[1] - d.a[1]);
        let len = du.hypot(dv) as f64;
        // Straight down, slanted by the wind, as long as the exposure's travel.
        let slant = (du as f64).atan2(dv as f64).to_degrees();
        assert!((slant - r.slant_deg).abs() < 1e-3, "slant {slant}");
        assert!(
            len <= r.fall_px_s * exposure_s + 1e-3 && len >= 0.3 * r.fall_px_s * exposure_s - 1e-3
        );
        assert!(2.0 * d.sigma_px as f64 <= r.width_px + 1e-6);
        long += usize::from(len > 40.0 * 2.0 * d.sigma_px as f64);
    }
    assert!(
        long > draws.len() / 2,
        "{long} of {} streaks long and thin",
        draws.len()
    );
    // Drawn over the frame, lighter than what they cross; the masks and truth do not change.
    let wet = Simulation::new(&s).unwrap();
    let dry = Simulation::new(&scene("rain", 3, &["weather.rain.drops=0"])).unwrap();
    let (rgb_wet, labels_wet) = render(&wet, 1);
    let (rgb_dry, labels_dry) = render(&dry, 1);
    assert_eq!(labels_wet, labels_dry);
    let (tw, td) = (wet.truth(), dry.truth());
    assert_eq!(tw.frames, td.frames);
    assert_eq!(tw.conductors, td.conductors);
    let (mut lighter, mut darker) = (0usize, 0usize);
    for (a, b) in rgb_wet.pixels().zip(rgb_dry.pixels()) {
        let d: i32 = (0..3).map(|k| a.0[k] as i32 - b.0[k] as i32).sum();
        if d > 6 {
            lighter += 1;
        } else if d < -6 {
            darker += 1;
        }
    }
    assert!(lighter > 20_000, "{lighter} pixels lightened by rain");
    assert!(darker < lighter / 20, "{darker} darkened vs {lighter}");
}

#[test]
fn glare_adds_light_and_takes_the_contrast_on_its_side() {
    let sets = ["look.cloud_cover=0", "clutter.trees=0"];
    let glare = clean("glare", 3, &sets);
    let mut no = sets.to_vec();
    no.extend(["look.glare.bloom=0", "look.glare.veil=0"]);
    let plain = clean("glare", 3, &no);
    let (a, _) = render(&glare, 1);
    let (b, _) = render(&plain, 1);
    // Far from the sun only the veil is left: veil / (1 + r^2 / 9 R^2), in the sun's colour,
    // through the sensor's exposure and gain (sqrt(exposure) for a still scene).
    let g = &glare.scene().look.glare;
    let (w, h) = (a.width() as f64, a.height() as f64);
    let (u, v) = (a.width() - 1, (g.centre[1] * h) as u32);
    let r2 = ((u as f64 - g.centre[0] * w).powi(2) + (v as f64 - g.centre[1] * h).powi(2))
        / (g.radius * w).powi(2);
    let added = g.bloom * (-0.5 * r2).exp() + g.veil / (1.0 + r2 / 9.0);
    let want = added * g.rgb[1] * glare.scene().look.exposure.sqrt() * 255.0;
    let got = a.get_pixel(u, v).0[1] as f64 - b.get_pixel(u, v).0[1] as f64;
    assert!((got - want).abs() < 1.5, "added {got} vs {want:.2}");
    // The contrast of each phase falls near the sun (to under half for the one passing
    // nearest it), little far from it.
    let nearest = (0..glare.conductor_count())
        .min_by_key(|&c| {
            let p = glare.true_centreline(c, 1).points_px[0];
            (p[1] - g.centre[1] * h).abs() as i64
        })
        .unwrap();
    for c in 0..glare.conductor_count() {
        let n = glare.true_centreline(c, 1).points_px.len();
        let left = 1..n / 8;
        let right = n - n / 8..n - 2;
        let (gl, pl) = (
            measured_contrast(&glare, &a, c, 1, left.clone()),
            measured_contrast(&plain, &b, c, 1, left),
        );
        let (gr, pr) = (
            measured_contrast(&glare, &a, c, 1, right.clone()),
            measured_contrast(&plain, &b, c, 1, right),
        );
        let most = if c == nearest { 0.5 } else { 0.8 };
        assert!(gl < most * pl, "c{c} left: {gl:.3} vs {pl:.3}");
        assert!(gr > 0.8 * pr, "c{c} right: {gr:.3} vs {pr:.3}");
    }
}

#[test]
fn exposure_and_white_balance_step_and_ramp_on_schedule() {
    let s = scene("exposure-steps", 3, &[]);
    let changes = &s.look.exposure_changes;
    assert_eq!(exposure_factors_at(changes, 0.0), [1.0; 3]);
    assert_eq!(exposure_factors_at(changes, 3.0), [1.0; 3]);
    assert_eq!(exposure_factors_at(changes, 3.04), [1.2; 3]);
    // Half way through the ramp from (0.7, white) to (1.0, warm).
    let mid = exposure_factors_at(changes, 10.0);
    for (k, wb) in [1.15, 1.0, 0.85].into_iter().enumerate() {
        let want = 0.85 * (1.0 + (wb - 1.0) * 0.5);
        assert!((mid[k] - want).abs() < 1e-12, "{k}: {} vs {want}", mid[k]);
    }
    // On the pixels: the frame after the jump at 3.02 s is 1.2 times the one before it, the
    // frame at 12 s is warm (red up, blue down relative to green).
    let sim = clean(
        "exposure-steps",
        3,
        &["look.cloud_cover=0", "clutter.trees=0"],
    );
    let (before, _) = render(&sim, 75);
    let (after, _) = render(&sim, 76);
    let (warm, _) = render(&sim, 300);
    let (first, _) = render(&sim, 0);
    let mean = |img: &RgbImage, ch: usize| {
        // A patch of sky above the lines, away from the conductors.
        let mut sum = 0.0;
        for v in 20..60 {
            for u in 600..700 {
                sum += img.get_pixel(u, v).0[ch] as f64;
            }
        }
        sum / 4000.0
    };
    let jump = mean(&after, 1) / mean(&before, 1);
    assert!((jump - 1.2).abs() < 0.01, "jump x{jump:.3}");
    let ratio = |img: &RgbImage, a: usize, b: usize| mean(img, a) / mean(img, b);
    let red = ratio(&warm, 0, 1) / ratio(&first, 0, 1);
    let blue = ratio(&warm, 2, 1) / ratio(&first, 2, 1);
    assert!((red - 1.15).abs() < 0.02, "red x{red:.3}");
    assert!((blue - 0.85).abs() < 0.02, "blue x{blue:.3}");
}

#[test]
fn focus_breathing_scales_the_truth_and_blurs_the_lines() {
    let sim = clean("focus-breathing", 3, &[]);
    let sharp = clean(
        "focus-breathing",
        3,
        &["camera.focus.magnification=0", "camera.focus.defocus_px=0"],
    );
    let k = *sim.intrinsics();
    // At mid-cycle (10 s) the image is 0.4 % larger about the principal point.
    let frame = 250;
    let m = 1.0 + sim.scene().camera.focus.magnification;
    for c in 0..sim.conductor_count() {
        let a = sim.true_centreline(c, frame);
        let b = sharp.true_centreline(c, frame);
        let mut compared = 0;
        for (x, p) in a.x_m.iter().zip(&a.points_px) {
            let Some(j) = b.x_m.iter().position(|y| y == x) else {
                continue;
            };
            let q = b.points_px[j];
            for (pi, qi, ci) in [(p[0], q[0], k.cx), (p[1], q[1], k.cy)] {
                assert!(((pi - ci) - m * (qi - ci)).abs() < 1e-6, "{p:?} vs {q:?}");
            }
            compared += 1;
        }
        assert!(compared > 100);
    }
    // The lines stay on the scaled truth, keep their integrated darkness, and lose peak
    // darkness to the defocus.
    let (blurred, _) = render(&sim, frame);
    let (crisp, _) = render(&sharp, frame);
    let c = 0;
    let n = sim.true_centreline(c, frame).points_px.len();
    let (cb, cs) = (
        measured_contrast(&sim, &blurred, c, frame, n / 3..2 * n / 3),
        measured_contrast(&sharp, &crisp, c, frame, n / 3..2 * n / 3),
    );
    assert!(
        (cb - cs).abs() < 0.1 * cs,
        "integrated contrast {cb:.3} vs {cs:.3}"
    );
    let line = sim.true_centreline(c, frame);
    let (mut peak_blurred, mut peak_crisp) = (0.0, 0.0);
    for k in n / 3..2 * n / 3 {
        let p = line.points_px[k];
        let (u, v) = (p[0].round() as u32, p[1].round() as u32);
        let darkest = |img: &RgbImage| {
            (v - 3..=v + 3)
                .min_by(|&a, &b| luma(img, u, a).total_cmp(&luma(img, u, b)))
                .unwrap()
        };
        assert!((darkest(&blurred) as f64 - p[1]).abs() <= 1.0);
        let sky = |img: &RgbImage| luma(img, u, v - 14);
        peak_blurred += sky(&blurred) - luma(&blurred, u, darkest(&blurred));
        peak_crisp += sky(&crisp) - luma(&crisp, u, darkest(&crisp));
    }
    assert!(
        peak_blurred < 0.7 * peak_crisp,
        "{peak_blurred} vs {peak_crisp}"
    );
}

#[test]
fn rolling_shutter_truth_is_each_rows_own_time() {
    let sim = Simulation::new(&scene("rolling-shutter", 60, &[])).unwrap();
    let global = Simulation::new(&scene("rolling-shutter", 60, &["camera.readout_ms=0"])).unwrap();
    let plain = clean(
        "rolling-shutter",
        60,
        &["look.cloud_cover=0", "clutter.trees=0"],
    );
    let h = sim.intrinsics().height as f64;
    let mut largest_skew: f64 = 0.0;
    for frame in [7, 31, 52] {
        let t = sim.time_s(frame);
        for c in 0..sim.conductor_count() {
            let line = sim.true_centreline(c, frame);
            let flat = global.true_centreline(c, frame);
            for (x, p) in line.x_m.iter().zip(&line.points_px) {
                // The point's row was read out at t + 30 ms * v / (H - 1), and that camera saw
                // the conductor there at that time.
                let t_row = t + 0.030 * p[1] / (h - 1.0);
                assert!((sim.row_time_s(t, p[1]) - t_row).abs() < 1e-12);
                let seen = sim
                    .camera_at_time(t_row)
                    .project(&sim.conductor_world(c, t_row, *x))
                    .unwrap();
                assert!((seen[0] - p[0]).abs() < 1e-5 && (seen[1] - p[1]).abs() < 1e-5);
                if let Some(j) = flat.x_m.iter().position(|y| y == x) {
                    largest_skew = largest_skew.max((flat.points_px[j][1] - p[1]).abs());
                }
            }
        }
        // The drawn lines (and masks) follow the rolling truth, not the global one (read on
        // a clear sky without noise).
        let (rgb, labels) = render(&plain, frame);
        let w = sim.intrinsics().width as f64;
        for c in 0..sim.conductor_count() {
            let line = plain.true_centreline(c, frame);
            assert_eq!(line, sim.true_centreline(c, frame));
            for p in line.points_px.iter().step_by(10) {
                let (u, v) = (p[0].round() as u32, p[1].round() as u32);
                if v < 4 || v as f64 > h - 5.0 || p[0] < 2.0 || p[0] > w - 3.0 {
                    continue;
                }
                let darkest = (v - 3..=v + 3)
                    .min_by(|&a, &b| luma(&rgb, u, a).total_cmp(&luma(&rgb, u, b)))
                    .unwrap();
                assert!((darkest as f64 - p[1]).abs() <= 1.0, "{frame} c{c} {p:?}");
                assert!(labelled_near(&labels, u, v, c), "{frame} c{c} {p:?}");
            }
        }
    }
    // The 0.1 deg shake over a 30 ms readout moves rows by pixels, not hundredths.
    assert!(largest_skew > 0.3, "largest skew {largest_skew:.3} px");
}

#[test]
fn gimbal_drift_is_in_the_sensor_log_and_the_truth() {
    let s = scene("gimbal-drift", 500, &[]);
    let sim = Simulation::new(&s).unwrap();
    let still = Simulation::new(&scene(
        "gimbal-drift",
        500,
        &["camera.drift.pan_deg=0", "camera.drift.tilt_deg=0"],
    ))
    .unwrap();
    let rows = sim.sensor_rows();
    let angles: Vec<(f64, f64, f64)> = rows
        .iter()
        .filter_map(|r| Some((r.t_s, r.pitch_deg?, r.yaw_deg?)))
        .collect();
    let (t0, p0, y0) = angles[0];
    let (t1, p1, y1) = *angles.last().unwrap();
    assert!(t0 == 0.0 && (t1 - s.duration_s()).abs() < 1e-9);
    // The log holds the turn (noise is 0.3 arc-seconds): pitch -0.3 deg, yaw +0.5 deg.
    assert!(
        (p1 - p0 - s.camera.drift.tilt_deg).abs() < 1e-3,
        "pitch {}",
        p1 - p0
    );
    assert!(
        (y1 - y0 - s.camera.drift.pan_deg).abs() < 1e-3,
        "yaw {}",
        y1 - y0
    );
    // Half way, half the turn: a steady drift.
    let (_, pm, ym) = angles[angles.len() / 2];
    assert!((pm - p0 - 0.5 * s.camera.drift.tilt_deg).abs() < 2e-3);
    assert!((ym - y0 - 0.5 * s.camera.drift.pan_deg).abs() < 2e-3);
    // The truth follows the turned camera: by the end the wires have moved by about
    // fx * 0.5 deg * cos(elevation) to the left (a pan turns about the vertical) and
    // fx * 0.3 deg up (the camera tilted down).
    let fx = sim.intrinsics().fx;
    let last = sim.frame_count() - 1;
    let a = sim.true_centreline(0, last);
    let b = still.true_centreline(0, last);
    let mid = a.points_px.len() / 2;
    let j = b.x_m.iter().position(|x| *x == a.x_m[mid]).unwrap();
    let (du, dv) = (
        a.points_px[mid][0] - b.points_px[j][0],
        a.points_px[mid][1] - b.points_px[j][1],
    );
    let elevation = s.camera.elevation_deg.to_radians();
    assert!(
        (du + fx * 0.5f64.to_radians() * elevation.cos()).abs() < 1.5,
        "du {du:.2}"
    );
    assert!((dv + fx * 0.3f64.to_radians()).abs() < 1.5, "dv {dv:.2}");
    // The picture moves with it: the lines are drawn on that truth.
    let (rgb, labels) = render(&sim, last);
    for p in a.points_px.iter().step_by(10) {
        let (u, v) = (p[0].round() as u32, p[1].round() as u32);
        assert!(labelled_near(&labels, u, v, 0), "{p:?}");
        let darkest = (v - 3..=v + 3)
            .min_by(|&x, &y| luma(&rgb, u, x).total_cmp(&luma(&rgb, u, y)))
            .unwrap();
        assert!((darkest as f64 - p[1]).abs() <= 1.0, "{p:?}");
    }
}

#[test]
fn scenes_without_the_new_effects_serialise_and_render_as_before() {
    // Setting every new group to its off value changes nothing: same scene, same tree (so
    // truth.json keeps its bytes), same pixels.
    for name in ["lianyungang", "tripod-shake", "close-range-snow"] {
        let base = scene(name, 3, &[]);
        let off = scene(
            name,
            3,
            &[
                "camera.readout_ms=0",
                "camera.focus.magnification=0",
                "camera.drift.pan_deg=0",
                "look.glare.bloom=0",
                "look.exposure_changes=[]",
                "weather.rain.drops=0",
            ],
        );
        assert_eq!(base, off);
        let tree = base.to_value();
        for path in gallop_sim::scene::OFF_BY_DEFAULT {
            let p = format!("/{}", path.replace('.', "/"));
            assert!(tree.pointer(&p).is_none(), "{name}: {path} in the tree");
        }
        assert!(base
            .to_full_value()
            .pointer("/weather/rain/drops")
            .is_some());
        let sim = Simulation::new(&base).unwrap();
        let (a, la) = render(&sim, 2);
        let sim_off = Simulation::new(&off).unwrap();
        let (b, lb) = render(&sim_off, 2);
        assert!(a == b && la == lb, "{name}");
    }
    // The new presets' groups are written, and read back to the same scene.
    for name in [
        "rain",
        "glare",
        "exposure-steps",
        "focus-breathing",
        "rolling-shutter",
        "gimbal-drift",
    ] {
        let s = scene(name, 3, &[]);
        let back = Scene::from_value(s.to_value(), name).unwrap();
        assert_eq!(back, s, "{name}");
    }
}
