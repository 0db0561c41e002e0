//! Issue 13's wide conductors and fittings: the widths the presets claim, fittings drawn but
//! not in the conductor's mask, bright-on-dark and graded wires.

use gallop_sim::{Scene, Simulation};
use image::{GrayImage, RgbImage};

fn sim(name: &str, frames: usize) -> Simulation {
    let mut s = Scene::preset(name, 5).unwrap();
    s.frames = frames;
    Simulation::new(&s).unwrap()
}

fn render(sim: &Simulation, frame: usize) -> (RgbImage, GrayImage) {
    let mut rgb = RgbImage::new(1, 1);
    let mut labels = GrayImage::new(1, 1);
    sim.render(frame, &mut rgb, Some(&mut labels));
    (rgb, labels)
}

/// Imaged widths (min, max) of conductor `c` over its truth centreline inside the image on
/// `frame`, pixels.
fn width_range_px(sim: &Simulation, c: usize, frame: usize) -> (f64, f64) {
    let cam = sim.camera_at(frame);
    let k = sim.intrinsics();
    let d_m = sim.scene().conductors[c].outer_diameter_m();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &x in sim.centreline_stations_m(c) {
        let p = sim.conductor_world(c, sim.time_s(frame), x);
        let Some(px) = cam.project(&p) else { continue };
        if px[0] < 0.0 || px[1] < 0.0 || px[0] >= k.width as f64 || px[1] >= k.height as f64 {
            continue;
        }
        let w = cam.intrinsics.fx * d_m / (p - cam.pose.position_m).norm();
        lo = lo.min(w);
        hi = hi.max(w);
    }
    (lo, hi)
}

fn luma(rgb: &RgbImage, x: u32, y: u32) -> f64 {
    let p = rgb.get_pixel(x, y);
    (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
}

#[test]
fn presets_have_the_widths_their_table_claims() {
    let tele = sim("wide-telephoto", 30);
    let fit = sim("wide-fittings", 30);
    for f in [0, 29] {
        let (lo, hi) = width_range_px(&tele, 0, f);
        assert!(
            lo >= 25.0 && hi <= 31.0,
            "telephoto near phase {lo}-{hi} px"
        );
        let (lo, hi) = width_range_px(&tele, 1, f);
        assert!(lo >= 15.0 && hi <= 20.0, "telephoto far phase {lo}-{hi} px");
        let (lo, hi) = width_range_px(&fit, 1, f);
        assert!(lo >= 9.0 && hi <= 11.0, "fittings wire {lo}-{hi} px");
    }
    // The drawn wire is as wide as claimed: the label mask across the near phase of the
    // telephoto view (a column at the image centre) is 29 +- 1.5 px.
    let (_, labels) = render(&tele, 0);
    let rows = (0..labels.height())
        .filter(|&y| labels.get_pixel(640, y)[0] == 1)
        .count() as f64;
    assert!((rows - 29.1).abs() <= 1.5, "{rows} rows of the near phase");
}

#[test]
fn fittings_are_drawn_moving_with_the_wire_but_are_not_in_its_mask() {
    let mut s = Scene::preset("wide-fittings", 5).unwrap();
    s.frames = 30;
    let mut bare = s.clone();
    for c in &mut bare.conductors {
        c.fittings.clear();
    }
    let (with, bare) = (
        Simulation::new(&s).unwrap(),
        Simulation::new(&bare).unwrap(),
    );
    for f in [0, 29] {
        let (rgb_f, lab_f) = render(&with, f);
        let (rgb_b, lab_b) = render(&bare, f);
        assert_eq!(
            lab_f, lab_b,
            "frame {f}: fittings must not change the masks"
        );
        let changed = rgb_f
            .pixels()
            .zip(rgb_b.pixels())
            .filter(|(a, b)| a.0.iter().zip(b.0).any(|(x, y)| x.abs_diff(y) > 30))
            .count();
        // A 0.6 m sphere at ~18 m alone is a disc ~140 px across.
        assert!(changed > 20_000, "frame {f}: {changed} pixels changed");
    }
    // Each kind on its own is drawn, where its station projects, and moves with the wire.
    for (k, fitting) in s.conductors[1].fittings.iter().enumerate() {
        let mut one = s.clone();
        one.conductors[0].fittings.clear();
        one.conductors[1].fittings = vec![fitting.clone()];
        let one = Simulation::new(&one).unwrap();
        let mut drawn = Vec::new();
        for f in [0, 15] {
            let (rgb_f, _) = render(&one, f);
            let (rgb_b, _) = render(&bare, f);
            let set: std::collections::HashSet<(i64, i64)> = rgb_f
                .enumerate_pixels()
                .filter(|(x, y, p)| {
                    let q = rgb_b.get_pixel(*x, *y);
                    p.0.iter().zip(q.0).any(|(a, b)| a.abs_diff(b) > 30)
                })
                .map(|(x, y, _)| (x as i64, y as i64))
                .collect();
            assert!(
                set.len() > 40,
                "fitting {k} ({:?}): {} pixels drawn",
                fitting.kind,
                set.len()
            );
            drawn.push(set);
        }
        // The wire moves between the two frames; the fitting moves with it: frame 0's
        // drawing shifted by the wire's motion there covers frame 15's (within 2 px).
        let cam = one.camera_at(0);
        let x = fitting.station_x_m;
        let wire: Vec<f64> = [0, 15]
            .iter()
            .map(|&f| {
                cam.project(&one.conductor_world(1, one.time_s(f), x))
                    .unwrap()[1]
            })
            .collect();
        let dw = wire[1] - wire[0];
        assert!(dw.abs() > 10.0, "the wire moved {dw} px");
        let h = one.intrinsics().height as i64;
        let shifted: Vec<(i64, i64)> = drawn[0]
            .iter()
            .map(|&(x, y)| (x, y + dw.round() as i64))
            .filter(|&(_, y)| (0..h).contains(&y))
            .collect();
        let hit = shifted
            .iter()
            .filter(|&&(x, y)| {
                (-2..=2).any(|dy| (-2..=2).any(|dx| drawn[1].contains(&(x + dx, y + dy))))
            })
            .count();
        assert!(
            hit as f64 >= 0.85 * shifted.len() as f64,
            "fitting {k}: {hit} of {} pixels follow the wire",
            shifted.len()
        );
    }
}

#[test]
fn lit_wires_are_brighter_than_the_sky_and_one_turns_dark_along_its_length() {
    let s = sim("bright-wire", 5);
    let (rgb, labels) = render(&s, 0);
    // Contrast of conductor `c` in columns `cols`: mean luma on its mask minus the mean of the
    // pixels 6-10 rows above and below it.
    let contrast = |c: u8, cols: std::ops::Range<u32>| {
        let (mut on, mut off, mut n_on, mut n_off) = (0.0, 0.0, 0, 0);
        for x in cols {
            let rows: Vec<u32> = (0..labels.height())
                .filter(|&y| labels.get_pixel(x, y)[0] == c)
                .collect();
            let Some(&mid) = rows.get(rows.len() / 2) else {
                continue;
            };
            for &y in &rows {
                on += luma(&rgb, x, y);
                n_on += 1;
            }
            for d in 6..=10u32 {
                for y in [mid.saturating_sub(d), (mid + d).min(labels.height() - 1)] {
                    off += luma(&rgb, x, y);
                    n_off += 1;
                }
            }
        }
        on / n_on.max(1) as f64 - off / n_off.max(1) as f64
    };
    for c in [1u8, 2] {
        let k = contrast(c, 100..1180);
        assert!(k > 60.0, "conductor {c}: contrast {k}");
    }
    let (left, right) = (contrast(3, 20..300), contrast(3, 1000..1260));
    assert!(
        left > 60.0 && right < -20.0,
        "graded wire: {left} then {right}"
    );
}

#[test]
fn a_spacer_damper_needs_a_bundle() {
    let mut s = Scene::preset("wide-fittings", 5).unwrap();
    s.conductors[1].fittings[0].kind = gallop_sim::scene::FittingKind::SpacerDamper;
    let e = Simulation::new(&s).unwrap_err().to_string();
    assert!(
        e.contains("conductors.1.fittings.0.kind") && e.contains("bundle"),
        "{e}"
    );
    let e = Scene::preset("wide-fittings", 5)
        .unwrap()
        .with_overrides(&["conductors.1.fittings.2.station_x_m=900".into()])
        .unwrap()
        .validate()
        .unwrap_err()
        .to_string();
    assert!(e.contains("conductors.1.fittings.2.station_x_m"), "{e}");
}
