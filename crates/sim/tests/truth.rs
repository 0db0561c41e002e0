//! The truth is what everything else is scored against: check it against brute force.

use gallop_sim::{truth, Scene, Simulation};
use std::f64::consts::PI;

fn sim(name: &str) -> Simulation {
    Simulation::new(&Scene::preset(name, 11).unwrap()).unwrap()
}

/// A shorter clip keeps the brute-force scans fast.
fn short(name: &str, frames: usize) -> Simulation {
    let mut s = Scene::preset(name, 11).unwrap();
    s.frames = frames;
    Simulation::new(&s).unwrap()
}

#[test]
fn preset_figures_are_the_papers() {
    for (name, amp, freq) in [
        ("lianyungang", 2.33, 0.30),
        ("huaian", 4.3, 0.37),
        ("suqian", 1.6, 0.74),
        ("table5-15", 2.0, 0.5),
        ("table5-60", 2.0, 0.5),
    ] {
        let t = sim(name).truth();
        let max_amp = t
            .conductors
            .iter()
            .filter(|c| !c.ground_wire)
            .map(|c| c.amplitude_m)
            .fold(0.0, f64::max);
        assert!((max_amp - amp).abs() < 1e-9, "{name}: {max_amp}");
        for c in &t.conductors {
            assert!(
                (c.frequency_hz - freq).abs() < 1e-12,
                "{name}: {}",
                c.frequency_hz
            );
        }
    }
    let min_spacing = |name: &str| {
        sim(name)
            .truth()
            .spacings
            .iter()
            .map(|s| s.min_spacing_m)
            .fold(f64::INFINITY, f64::min)
    };
    assert!((min_spacing("huaian") - 7.99).abs() < 0.01);
    assert!((min_spacing("lianyungang") - 9.6).abs() < 0.01);
    // Huai'an's ground wire is not a phase: three phases, two spacings.
    assert_eq!(sim("huaian").truth().spacings.len(), 2);
}

#[test]
fn amplitude_is_the_brute_force_maximum() {
    for name in ["lianyungang", "rapid-deformation", "drift"] {
        let s = short(name, 120);
        for c in 0..s.conductor_count() {
            let a = truth::amplitude(&s, c);
            let [lo, hi] = s.visible_x_m(c);
            let mut brute: f64 = 0.0;
            for j in 0..=1500 {
                let x = lo + (hi - lo) * j as f64 / 1500.0;
                let (mut zmin, mut zmax) = (f64::INFINITY, f64::NEG_INFINITY);
                for k in 0..s.frame_count() {
                    let z = s.conductor_world(c, s.time_s(k), x).z - s.rest_point(c, x).z;
                    zmin = zmin.min(z);
                    zmax = zmax.max(z);
                }
                brute = brute.max(zmax - zmin);
            }
            assert!(
                a.amplitude_m >= brute - 1e-9,
                "{name} {c}: {} < {brute}",
                a.amplitude_m
            );
            assert!(
                a.amplitude_m <= brute + 1e-4,
                "{name} {c}: {} > {brute}",
                a.amplitude_m
            );
            assert!(a.station_x_m >= lo && a.station_x_m <= hi);
        }
    }
}

#[test]
fn spacing_minimum_is_the_brute_force_minimum() {
    for name in ["huaian", "crossing", "rapid-deformation"] {
        let s = short(name, 150);
        for (a, b) in truth::phase_pairs(&s) {
            let got = truth::min_spacing(&s, a, b).unwrap();
            let [lo, hi] = truth::common_visible_m(&s, a, b).unwrap();
            let mut brute = f64::INFINITY;
            for k in 0..s.frame_count() {
                for j in 0..=2000 {
                    let x = lo + (hi - lo) * j as f64 / 2000.0;
                    let d = (s.conductor_world(a, s.time_s(k), x)
                        - s.conductor_world(b, s.time_s(k), x))
                    .norm();
                    brute = brute.min(d);
                }
            }
            assert!(
                got.min_spacing_m <= brute + 1e-9,
                "{name}: {} > {brute}",
                got.min_spacing_m
            );
            assert!(
                got.min_spacing_m >= brute - 1e-4,
                "{name}: {} << {brute}",
                got.min_spacing_m
            );
            let at = truth::distance_m(&s, a, b, s.time_s(got.frame), got.station_x_m);
            assert!((at - got.min_spacing_m).abs() < 1e-12);
        }
    }
}

#[test]
fn spacing_compresses_below_the_static_spacing() {
    let t = sim("lianyungang").truth();
    for s in &t.spacings {
        assert!(s.min_spacing_m < s.static_spacing_m - 0.3, "{s:?}");
    }
}

#[test]
fn dominant_frequency_is_the_spectral_peak() {
    // A zero-padded DFT of dz at the amplitude station peaks at the truth frequency.
    for name in ["lianyungang", "suqian", "rapid-deformation"] {
        let s = sim(name);
        let t = s.truth();
        let c = &t.conductors[0];
        let x = c.amplitude_station_x_m;
        let dz: Vec<f64> = (0..s.frame_count())
            .map(|k| s.displacement(0, x, s.time_s(k)).dz_m)
            .collect();
        let mean = dz.iter().sum::<f64>() / dz.len() as f64;
        let power = |f: f64| {
            let (mut re, mut im) = (0.0, 0.0);
            for (k, v) in dz.iter().enumerate() {
                let ph = 2.0 * PI * f * s.time_s(k);
                re += (v - mean) * ph.cos();
                im += (v - mean) * ph.sin();
            }
            re * re + im * im
        };
        let peak = (1..=3000)
            .map(|i| i as f64 * 0.001)
            .max_by(|a, b| power(*a).total_cmp(&power(*b)))
            .unwrap();
        // Resolution of a 20 s clip with leakage from the harmonics: well under 1/T.
        assert!(
            (peak - c.frequency_hz).abs() < 0.01,
            "{name}: {peak} vs {}",
            c.frequency_hz
        );
    }
}

#[test]
fn drift_reports_start_and_end_frequencies() {
    let t = sim("drift").truth();
    let c = &t.conductors[0];
    assert!((c.frequency_start_hz - 0.40).abs() < 1e-12);
    let dur = 499.0 / 25.0;
    assert!((c.frequency_end_hz - (0.40 + 0.009 * dur)).abs() < 1e-12);
    assert!(c.frequency_hz > c.frequency_start_hz && c.frequency_hz < c.frequency_end_hz);
}

#[test]
fn rapid_deformation_changes_shape_and_a_standing_mode_does_not() {
    let t = sim("rapid-deformation").truth();
    assert!(t.conductors[0].shape_change_half_cycle > 0.5);
    let t = sim("table5-30").truth();
    assert!(t.conductors[0].shape_change_half_cycle < 1e-6);
}

#[test]
fn crossing_conductors_cross_in_the_image() {
    let s = sim("crossing");
    let mut crossed_frames = 0;
    for k in (0..s.frame_count()).step_by(10) {
        let a = s.true_centreline(0, k);
        let b = s.true_centreline(1, k);
        // v of b at a's u, by linear interpolation along b (ordered by station, u increasing).
        let diffs: Vec<f64> = a
            .points_px
            .iter()
            .filter_map(|p| {
                let w = b
                    .points_px
                    .windows(2)
                    .find(|w| w[0][0] <= p[0] && p[0] <= w[1][0])?;
                let f = (p[0] - w[0][0]) / (w[1][0] - w[0][0]);
                Some(p[1] - (w[0][1] + f * (w[1][1] - w[0][1])))
            })
            .collect();
        if diffs.iter().any(|d| *d > 0.0) && diffs.iter().any(|d| *d < 0.0) {
            crossed_frames += 1;
        }
    }
    assert!(
        crossed_frames >= 40,
        "crossed on {crossed_frames} of 50 sampled frames"
    );
}

#[test]
fn projection_round_trip_through_the_true_camera() {
    // Distortion and shake both on: the truth pixels are where the true camera images the
    // 3D centreline, and the ray back through them passes through the 3D point.
    let mut scene = Scene::preset("tripod-shake", 4).unwrap();
    scene.camera.distortion = [-0.12, 0.05, 0.001, -0.0008, 0.0];
    scene.frames = 60;
    let s = Simulation::new(&scene).unwrap();
    for frame in [0, 17, 59] {
        let cam = s.camera_at(frame);
        let line = s.true_centreline(0, frame);
        assert!(line.points_px.len() > 50);
        for (x, px) in line.x_m.iter().zip(&line.points_px) {
            let p = s.conductor_world(0, s.time_s(frame), *x);
            let again = cam.project(&p).unwrap();
            assert!((again[0] - px[0]).abs() < 1e-9 && (again[1] - px[1]).abs() < 1e-9);
            let ray = cam.ray(*px);
            let to_p = (p - ray.origin_m).normalize();
            assert!((to_p - ray.direction).norm() < 1e-9);
            assert!(s.intrinsics().contains(*px));
        }
        // Stations increase along the line.
        assert!(line.x_m.windows(2).all(|w| w[1] > w[0]));
    }
    // Shake moves the image: frame 17's camera is not the gimbal's.
    assert_ne!(s.camera_at(17).pose, s.gimbal_pose());
    // The laser target at rest is at the image centre of the unshaken camera.
    let still = Simulation::new(&Scene::preset("lianyungang", 1).unwrap()).unwrap();
    let px = still.camera_at(0).project(&still.laser_target_m()).unwrap();
    assert!((px[0] - still.intrinsics().cx).abs() < 1e-9);
    assert!((px[1] - still.intrinsics().cy).abs() < 1e-9);
}

#[test]
fn truth_frames_hold_every_conductor_and_round_trip() {
    let s = short("huaian", 30);
    let t = s.truth();
    t.validate().unwrap();
    assert_eq!(t.frames.len(), 30);
    assert_eq!(t.frames[5].centrelines.len(), 4);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("truth.json");
    t.write(&p).unwrap();
    let back = gallop_capture::truth::Truth::read(&p).unwrap();
    assert_eq!(back.conductors, t.conductors);
    // The scene inside the truth rebuilds the same simulation.
    let again = Scene::from_value(back.scene, "truth.json").unwrap();
    assert_eq!(&again, s.scene());
    // Amplitude pixel on frame 0 is inside the image.
    for c in &t.conductors {
        assert!(s.intrinsics().contains(c.amplitude_px_frame0), "{c:?}");
    }
}

#[test]
fn same_seed_same_truth_and_sensors() {
    let a = short("suqian", 40);
    let b = short("suqian", 40);
    assert_eq!(a.truth(), b.truth());
    assert_eq!(a.sensor_rows(), b.sensor_rows());
    let mut other = Scene::preset("suqian", 12).unwrap();
    other.frames = 40;
    let c = Simulation::new(&other).unwrap();
    assert_ne!(a.sensor_rows(), c.sensor_rows());
}

#[test]
fn a_clip_shorter_than_a_period_sees_less_than_the_full_amplitude() {
    // 8 frames of a 0.45 Hz gallop: the motion is the preset's (to the frame sampling of the
    // peak, a few mm), only partly seen.
    let full = sim("crossing");
    let s = short("crossing", 8);
    let x = 150.0;
    for k in 0..8 {
        let (a, b) = (
            full.displacement(0, x, full.time_s(k)),
            s.displacement(0, x, s.time_s(k)),
        );
        assert!((a.dz_m - b.dz_m).abs() < 5e-3 && (a.dy_m - b.dy_m).abs() < 5e-3);
    }
    let t = s.truth();
    assert!(t.conductors[0].amplitude_m < 2.0);
    assert!(t.spacings[0].min_spacing_m >= full.truth().spacings[0].min_spacing_m - 0.01);
}

#[test]
fn resampled_centrelines_are_uniform_in_u_and_stay_on_the_polyline() {
    let sim = Simulation::new(&Scene::preset("huaian", 1).unwrap()).unwrap();
    let p = sim.true_centreline_px(0, 3);
    let r = sim.true_centreline_resampled_px(0, 3, 200).unwrap();
    assert_eq!(r.len(), 200);
    assert_eq!(r[0], p[0]);
    assert!((r[199][0] - p[p.len() - 1][0]).abs() < 1e-9);
    assert!((r[199][1] - p[p.len() - 1][1]).abs() < 1e-9);
    let du = (r[199][0] - r[0][0]) / 199.0;
    for (k, q) in r.iter().enumerate() {
        assert!((q[0] - (r[0][0] + du * k as f64)).abs() < 1e-9);
        // Between the two polyline points that bracket it.
        let i = p.iter().position(|a| a[0] >= q[0]).unwrap().max(1);
        let (lo, hi) = (p[i - 1][1].min(p[i][1]), p[i - 1][1].max(p[i][1]));
        assert!(q[1] >= lo - 1e-9 && q[1] <= hi + 1e-9, "point {k}");
    }
    assert!(sim.true_centreline_resampled_px(0, 3, 1).is_none());
}
