//! Frames and masks: deterministic, the lines where the truth says, the masks consistent with
//! the truth centrelines, and the captures on disk readable by the capture reader.

use gallop_capture::{frames, truth::Truth, Capture};
use gallop_sim::{write_capture, Scene, SimError, Simulation, WriteOptions};
use image::{GrayImage, RgbImage};

fn scene(name: &str, frames: usize) -> Scene {
    let mut s = Scene::preset(name, 21).unwrap();
    s.frames = frames;
    s
}

fn render(sim: &Simulation, frame: usize) -> (RgbImage, GrayImage) {
    let mut rgb = RgbImage::new(1, 1);
    let mut labels = GrayImage::new(1, 1);
    sim.render(frame, &mut rgb, Some(&mut labels));
    (rgb, labels)
}

/// Imaged width of conductor `c` at station `x` on `frame`, pixels.
fn width_px(sim: &Simulation, c: usize, frame: usize, x: f64) -> f64 {
    let cam = sim.camera_at(frame);
    let p = sim.conductor_world(c, sim.time_s(frame), x);
    cam.intrinsics.fx * sim.scene().conductors[c].outer_diameter_m()
        / (p - cam.pose.position_m).norm()
}

/// Distance from `p` to the segment `a`-`b`; `open_start` / `open_end` extend it beyond an
/// end (the truth polyline stops at its last station inside the image, the drawn line at the
/// image border).
fn point_segment_distance(
    p: [f64; 2],
    a: [f64; 2],
    b: [f64; 2],
    open_start: bool,
    open_end: bool,
) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let mut t = if l2 > 0.0 {
        ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2
    } else {
        0.0
    };
    if !open_start {
        t = t.max(0.0);
    }
    if !open_end {
        t = t.min(1.0);
    }
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

#[test]
fn same_seed_same_bytes_whatever_the_thread_count() {
    let sim = Simulation::new(&scene("snow-heavy", 40)).unwrap();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let (a, la) = one.install(|| render(&sim, 17));
    let (b, lb) = two.install(|| render(&sim, 17));
    assert!(
        a.as_raw() == b.as_raw(),
        "frame bytes differ between 1 and 3 threads"
    );
    assert!(la.as_raw() == lb.as_raw());
    let other = Simulation::new(&{
        let mut s = scene("snow-heavy", 40);
        s.seed = 22;
        s
    })
    .unwrap();
    let (c, _) = render(&other, 17);
    assert!(
        a.as_raw() != c.as_raw(),
        "another seed, other noise and snow"
    );
}

#[test]
fn masks_agree_with_the_truth_centrelines() {
    for (name, frames_to_check) in [
        ("lianyungang", vec![0, 33]),
        ("close-range", vec![0, 40]),
        ("crossing", vec![5, 30]),
        ("tripod-shake", vec![3, 44]),
        ("huaian", vec![12]),
    ] {
        let sim = Simulation::new(&scene(name, 50)).unwrap();
        let (w, h) = (
            sim.intrinsics().width as i64,
            sim.intrinsics().height as i64,
        );
        for frame in frames_to_check {
            let (_, labels) = render(&sim, frame);
            let mut checked = 0usize;
            let mut missed = 0usize;
            for c in 0..sim.conductor_count() {
                let value = (c + 1) as u8;
                let line = sim.true_centreline(c, frame);
                // Every truth point has its label among the pixels around it (unless another,
                // nearer conductor covers it there).
                for p in &line.points_px {
                    let (u, v) = (p[0].round() as i64, p[1].round() as i64);
                    if u < 1 || v < 1 || u >= w - 1 || v >= h - 1 {
                        continue;
                    }
                    let around: Vec<u8> = (-1..=1)
                        .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                        .map(|(dx, dy)| labels.get_pixel((u + dx) as u32, (v + dy) as u32).0[0])
                        .collect();
                    checked += 1;
                    if !around.contains(&value) {
                        assert!(
                            around.iter().any(|&l| l != 0),
                            "{name} frame {frame} conductor {c}: no label near {p:?}"
                        );
                        missed += 1;
                    }
                }
                // Every labelled pixel lies within max(w/2, 0.5) px of the truth polyline.
                let max_half = line
                    .x_m
                    .iter()
                    .map(|&x| (0.5 * width_px(&sim, c, frame, x)).max(0.5))
                    .fold(0.0, f64::max);
                for (x, y, l) in labels.enumerate_pixels() {
                    if l.0[0] != value {
                        continue;
                    }
                    let q = [x as f64, y as f64];
                    let n = line.points_px.len() - 1;
                    let d = line
                        .points_px
                        .windows(2)
                        .enumerate()
                        .map(|(i, s)| point_segment_distance(q, s[0], s[1], i == 0, i + 1 == n))
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        d <= max_half + 0.1,
                        "{name} frame {frame}: pixel {q:?} labelled {c} is {d:.2} px from its centreline (half width {max_half:.2})"
                    );
                }
            }
            // Only the crossing scene has truth points hidden by another conductor.
            let limit = if name == "crossing" { checked / 20 } else { 0 };
            assert!(
                missed <= limit,
                "{name} frame {frame}: {missed} of {checked} covered"
            );
        }
    }
}

#[test]
fn occluders_hide_the_set_fraction() {
    for fraction in [0.1, 0.2, 0.3] {
        let name = format!("occlusion-{}", (fraction * 100.0) as u32);
        let sim = Simulation::new(&scene(&name, 500)).unwrap();
        let truth_occ = &sim.truth().occlusions[0];
        assert_eq!(truth_occ.conductor, 1);
        // While it is in place, the stated fraction of the conductor's imaged extent (in
        // columns) is unlabelled.
        let frame = ((truth_occ.start_s + truth_occ.end_s) / 2.0 * 25.0) as usize;
        let (_, labels) = render(&sim, frame);
        let w = labels.width();
        let mut cols_seen = 0;
        let mut cols_hidden = 0;
        for u in 0..w {
            let has = (0..labels.height()).any(|v| labels.get_pixel(u, v).0[0] == 2);
            let line = sim.true_centreline(1, frame);
            let in_extent = line.points_px.first().unwrap()[0] <= u as f64
                && u as f64 <= line.points_px.last().unwrap()[0];
            if in_extent {
                cols_seen += 1;
                cols_hidden += usize::from(!has);
            }
        }
        let hidden = cols_hidden as f64 / cols_seen as f64;
        assert!(
            (hidden - fraction).abs() < 0.02,
            "{name}: hidden {hidden:.3}"
        );
        // Before and after, nothing is hidden.
        let (_, before) = render(&sim, 10);
        let visible_cols = (0..w)
            .filter(|&u| (0..before.height()).any(|v| before.get_pixel(u, v).0[0] == 2))
            .count();
        assert!(visible_cols as f64 > 0.97 * cols_seen as f64);
    }
}

#[test]
fn lines_are_dark_where_the_truth_says_with_their_physical_darkness() {
    // A clean scene (no noise, clouds, vignetting or snow) to read the line profile.
    for (name, sets) in [
        ("table5-30", vec![]),
        ("tripod-shake", vec![]),
        (
            "huaian",
            vec!["weather.snow_flakes=0", "weather.visibility_m=0"],
        ),
    ] {
        let mut s = scene(name, 30);
        let mut sets: Vec<String> = sets.iter().map(|x| x.to_string()).collect();
        sets.extend(
            [
                "look.read_noise=0",
                "look.shot_noise=0",
                "look.cloud_cover=0",
                "look.vignetting=0",
                "clutter.trees=0",
            ]
            .map(String::from),
        );
        s = s.with_overrides(&sets).unwrap();
        let sim = Simulation::new(&s).unwrap();
        let frame = 21;
        let (rgb, _) = render(&sim, frame);
        let luma = |u: u32, v: u32| {
            let p = rgb.get_pixel(u, v).0;
            (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
        };
        let look = &sim.scene().look;
        let gain = look.exposure.sqrt();
        let line_luma = look.conductor_rgb.iter().sum::<f64>() / 3.0 * 255.0 * gain;
        for c in 0..sim.conductor_count() {
            if sim.scene().conductors[c].ground_wire {
                continue;
            }
            let line = sim.true_centreline(c, frame);
            for k in [line.points_px.len() / 3, line.points_px.len() / 2] {
                let p = line.points_px[k];
                let u = p[0].round() as u32;
                let (v0, v1) = ((p[1] - 8.0) as u32, (p[1] + 8.0) as u32);
                // The darkest pixel of the column is on the true centreline.
                let darkest = (v0..=v1)
                    .min_by(|&a, &b| luma(u, a).total_cmp(&luma(u, b)))
                    .unwrap();
                assert!(
                    (darkest as f64 - p[1]).abs() <= 1.0,
                    "{name} c{c}: darkest row {darkest} vs truth {:.2}",
                    p[1]
                );
                // Integrated darkness across the column = width / cos(slope) x contrast.
                let sky = 0.5 * (luma(u, v0 - 6) + luma(u, v1 + 6));
                let dark: f64 = (v0..=v1).map(|v| sky - luma(u, v)).sum();
                let q = line.points_px[k + 1];
                let slope = (q[1] - p[1]) / (q[0] - p[0]);
                let want = width_px(&sim, c, frame, line.x_m[k])
                    * (1.0 + slope * slope).sqrt()
                    * (sky - line_luma);
                assert!(
                    (dark - want).abs() < 0.12 * want + 6.0,
                    "{name} c{c}: integrated darkness {dark:.1} vs {want:.1}"
                );
            }
        }
    }
}

#[test]
fn capture_on_disk_is_deterministic_and_readable() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let sim = Simulation::new(&scene("huaian", 6)).unwrap();
    let mut calls = Vec::new();
    write_capture(&sim, &a, &WriteOptions::default(), &mut |d, n| {
        calls.push((d, n))
    })
    .unwrap();
    assert_eq!(calls.first(), Some(&(0, 6)));
    assert_eq!(calls.last(), Some(&(6, 6)));
    let again = Simulation::new(&scene("huaian", 6)).unwrap();
    write_capture(&again, &b, &WriteOptions::default(), &mut |_, _| {}).unwrap();
    for rel in ["capture.json", "sensors.csv", "truth.json"] {
        assert_eq!(
            std::fs::read(a.join(rel)).unwrap(),
            std::fs::read(b.join(rel)).unwrap(),
            "{rel}"
        );
    }
    for i in 0..6 {
        assert_eq!(
            std::fs::read(frames::frame_path(&a, i)).unwrap(),
            std::fs::read(frames::frame_path(&b, i)).unwrap()
        );
        assert_eq!(
            std::fs::read(frames::mask_path(&a, i)).unwrap(),
            std::fs::read(frames::mask_path(&b, i)).unwrap()
        );
    }
    // The capture reader takes it as it is.
    let cap = Capture::open(&a).unwrap();
    assert_eq!(cap.meta.fps, 25.0);
    let got: Vec<_> = cap.frames().unwrap().map(|f| f.unwrap()).collect();
    assert_eq!(got.len(), 6);
    assert_eq!(got[3].width(), 1280);
    let truth = Truth::read(&a.join("truth.json")).unwrap();
    assert_eq!(truth.frames.len(), 6);
    let mask = image::open(frames::mask_path(&a, 2)).unwrap().into_luma8();
    let max = mask.pixels().map(|p| p.0[0]).max().unwrap();
    assert_eq!(max as usize, sim.conductor_count(), "labels are id + 1");

    // A non-empty folder is refused without overwrite; with it, the old capture is replaced
    // (no stale frames of a longer clip remain).
    let e = write_capture(&sim, &a, &WriteOptions::default(), &mut |_, _| {}).unwrap_err();
    assert!(matches!(e, SimError::NotEmpty { .. }), "{e}");
    assert!(e.to_string().contains("--force"));
    let short = Simulation::new(&scene("huaian", 3)).unwrap();
    let opts = WriteOptions {
        overwrite: true,
        masks: false,
        grey: true,
    };
    write_capture(&short, &a, &opts, &mut |_, _| {}).unwrap();
    assert_eq!(frames::list_frames(&a).unwrap().len(), 3);
    assert!(!a.join("masks").exists());
    let grey = image::open(frames::frame_path(&a, 0)).unwrap();
    assert_eq!(grey.color(), image::ColorType::L8);
}
