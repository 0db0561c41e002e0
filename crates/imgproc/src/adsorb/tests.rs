//! Adsorption of single taps on synthetic scenes.

use super::*;
use crate::synth::{blob, draw_scene, Line};

fn cfg() -> AdsorbConfig {
    AdsorbConfig::default()
}

#[test]
fn taps_up_to_20_px_off_land_on_the_centre() {
    let mut cond = Line::straight(0.1, 80.0, 1.0);
    cond.poly[2] = 1e-4;
    let img = draw_scene(320, 200, &[cond], 0.015, 0.75, 5);
    for (du, dv) in [
        (0.0, 0.0),
        (0.0, 12.0),
        (5.0, -20.0),
        (-3.0, 15.5),
        (0.0, -8.0),
    ] {
        let u = 160.0 + du;
        let tap = [u, cond.v_at(u) + dv];
        let a = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
        let err = (a.centre_px[1] - cond.v_at(a.centre_px[0])).abs();
        assert!(
            err < 0.3,
            "tap {tap:?}: centre {:?} is {err} px off",
            a.centre_px
        );
        assert!((a.slope() - cond.slope_at(a.centre_px[0])).abs() < 0.05);
        assert_eq!(a.polarity, Polarity::Dark);
    }
}

#[test]
fn a_bright_line_at_night_is_found() {
    let mut cond = Line::straight(-0.05, 60.0, 2.0);
    cond.contrast = -0.8; // brighter than the dark sky
    let img = draw_scene(200, 120, &[cond], 0.02, 0.15, 6);
    let a = adsorb(&img, 0, [100.0, 70.0], &[], &cfg()).unwrap();
    assert_eq!(a.polarity, Polarity::Bright);
    assert!(
        (a.centre_px[1] - cond.v_at(a.centre_px[0])).abs() < 0.4,
        "{a:?} vs {}",
        cond.v_at(a.centre_px[0])
    );
}

#[test]
fn a_tap_on_a_bundle_lands_on_its_centre() {
    // Four sub-conductors 5 px apart: the prompt is the bundle's centre.
    let ls = [0.0, 5.0, 10.0, 15.0].map(|o| Line::straight(0.04, 80.0 + o, 0.9));
    let img = draw_scene(320, 200, &ls, 0.01, 0.7, 13);
    let a = adsorb(&img, 0, [160.0, ls[3].v_at(160.0) + 9.0], &[], &cfg()).unwrap();
    let centre = ls[0].v_at(a.centre_px[0]) + 7.5;
    assert!((a.centre_px[1] - centre).abs() < 0.5, "{a:?}");
    assert_eq!(a.sub_offsets.len(), 4);
    assert!((a.line_px[1] - ls[3].v_at(a.line_px[0])).abs() < 0.5);
}

#[test]
fn snow_flakes_are_not_conductors() {
    let cond = Line::straight(0.0, 100.0, 1.0);
    let mut img = draw_scene(200, 200, &[cond], 0.01, 0.7, 7);
    // Flakes between the tap and the conductor, nearer to the tap.
    for (u, v) in [(100.0, 82.0), (85.0, 90.0), (113.0, 72.0), (96.0, 68.0)] {
        blob(&mut img, [u, v], 1.5, 0.25);
        blob(&mut img, [u + 20.0, v - 4.0], 1.0, -0.3);
    }
    let a = adsorb(&img, 0, [100.0, 78.0], &[], &cfg()).unwrap();
    assert!((a.centre_px[1] - 100.0).abs() < 0.5, "{:?}", a.centre_px);
}

#[test]
fn a_short_branch_is_passed_over_and_a_negative_tap_corrects_a_wire_pick() {
    // A branch nearer to the tap than the conductor ends within a few dozen columns: the
    // conductor, which crosses the frame, is taken.
    let cond = Line::straight(0.0, 100.0, 1.0);
    let mut branch = Line::straight(1.2, 70.0 - 1.2 * 100.0, 2.0);
    branch.u_range = [75.0, 130.0];
    let img = draw_scene(240, 200, &[cond, branch], 0.01, 0.7, 8);
    let tap = [103.0, 85.0];
    let a = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
    assert!((a.centre_px[1] - 100.0).abs() < 0.5, "{a:?}");
    // A stay wire across the frame, through the tap, is a line like the conductor: it is
    // taken, and one negative tap on it gives the conductor.
    let wire = Line::straight(0.5, 85.0 - 0.5 * 103.0, 1.0);
    let img = draw_scene(240, 200, &[cond, wire], 0.01, 0.7, 8);
    let wrong = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
    assert!(
        (wrong.centre_px[1] - wire.v_at(wrong.centre_px[0])).abs() < 1.0,
        "{wrong:?}"
    );
    let right = adsorb(&img, 0, tap, &[wrong.centre_px], &cfg()).unwrap();
    assert!(
        (right.centre_px[1] - 100.0).abs() < 0.5,
        "{wrong:?} then {right:?}"
    );
}

#[test]
fn far_taps_say_where_the_conductor_is() {
    let cond = Line::straight(0.0, 150.0, 1.0);
    let img = draw_scene(200, 200, &[cond], 0.01, 0.7, 9);
    let err = adsorb(&img, 3, [100.0, 60.0], &[], &cfg()).unwrap_err();
    match &err {
        AdsorbError::NoConductor {
            tap: 3,
            nearest: Some((p, d)),
            ..
        } => {
            assert!((p[1] - 150.0).abs() < 1.0 && (*d - 90.0).abs() < 3.0);
        }
        e => panic!("unexpected {e:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("no conductor within 40 px") && msg.contains("px away"),
        "{msg}"
    );
    let blank = draw_scene(100, 100, &[], 0.01, 0.7, 10);
    let msg = adsorb(&blank, 0, [50.0, 50.0], &[], &cfg())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("nothing line-like"), "{msg}");
}

#[test]
fn the_hint_never_contradicts_the_radius() {
    let near = super::hint(&Some(([10.0, 20.0], 19.0)), 40.0);
    assert!(
        near.contains("19 px away") && near.contains("too faint"),
        "{near}"
    );
    let far = super::hint(&Some(([10.0, 20.0], 80.0)), 40.0);
    assert!(
        far.contains("80 px away") && far.contains("tap closer"),
        "{far}"
    );
}

/// The never-panic harness for taps: any tap, any negatives, on a scene with a wire, a branch
/// and noise, gives an adsorbed prompt or an error naming the tap; never a panic.
#[test]
fn any_tap_is_adsorbed_or_refused_naming_it() {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut wire = Line::straight(0.1, 80.0, 2.0);
    wire.poly[2] = 1e-4;
    let branch = Line::straight(0.9, -60.0, 1.0);
    let img = draw_scene(160, 100, &[wire, branch], 0.02, 0.75, 9);
    let coord = prop_oneof![
        -50.0f64..210.0,
        Just(f64::MAX),
        Just(-1e300),
        Just(0.0),
        Just(159.999),
        Just(99.5),
    ];
    let point = (coord.clone(), coord);
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 1500,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    );
    runner
        .run(
            &(point.clone(), proptest::collection::vec(point, 0..3)),
            |((u, v), negs)| {
                let negatives: Vec<[f64; 2]> = negs.iter().map(|&(a, b)| [a, b]).collect();
                match adsorb(&img, 3, [u, v], &negatives, &cfg()) {
                    Ok(a) => {
                        prop_assert!(a.centre_px.iter().all(|x| x.is_finite()));
                        prop_assert!(a.width_px.is_finite() && a.width_px > 0.0);
                    }
                    Err(e) => {
                        let m = e.to_string();
                        prop_assert!(m.contains("tap 3"), "{m}");
                    }
                }
                Ok(())
            },
        )
        .unwrap();
}

/// Darkens to `luma` every pixel within `half_width_px` of the polyline `pts` (a fitting drawn
/// over the scene, before the noise).
fn paint_polyline(img: &mut LumaImage, pts: &[[f64; 2]], half_width_px: f64, luma: f32) {
    for (u, v, p) in img.enumerate_pixels_mut() {
        let q = [u as f64, v as f64];
        let d = pts
            .windows(2)
            .map(|s| {
                let (a, b) = (s[0], s[1]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let t = (((q[0] - a[0]) * dx + (q[1] - a[1]) * dy)
                    / (dx * dx + dy * dy).max(1e-12))
                .clamp(0.0, 1.0);
                (q[0] - a[0] - t * dx).hypot(q[1] - a[1] - t * dy)
            })
            .fold(f64::INFINITY, f64::min);
        // A pixel-wide anti-aliased edge.
        let cov = (half_width_px + 0.5 - d).clamp(0.0, 1.0) as f32;
        p.0[0] += (luma - p.0[0]) * cov;
    }
}

/// The field report of issue 13: a ~10 px dark wire on a bright sky with a clamp and a dropper
/// loop hanging from it (`extra` adds noise), and the wire's centre row at column u.
fn field_wire(width_px: f64, polarity_dark: bool, seed: u64) -> (LumaImage, Line) {
    let mut wire = Line::straight(0.06, 170.0, width_px);
    wire.poly[2] = 4e-5;
    let (sky, line_luma) = if polarity_dark {
        (0.85, 0.12)
    } else {
        (0.12, 0.8)
    };
    wire.contrast = 1.0 - line_luma / sky;
    let mut img = draw_scene(480, 360, &[wire], 0.0, sky, seed);
    // The dropper: a loop as thick as the wire, clamped at u = 210 and 245, 150 px deep.
    let loop_pts: Vec<[f64; 2]> = (0..=32)
        .map(|k| {
            let th = std::f64::consts::PI * k as f64 / 32.0;
            let u = 227.5 - 17.5 * th.cos();
            [u, wire.v_at(u) + 150.0 * th.sin()]
        })
        .collect();
    paint_polyline(&mut img, &loop_pts, 0.45 * width_px, line_luma as f32);
    // The clamp: a sleeve 2.5 times as thick, 40 px long, at u = 265.
    let sleeve: Vec<[f64; 2]> = [250.0, 280.0].iter().map(|&u| [u, wire.v_at(u)]).collect();
    paint_polyline(&mut img, &sleeve, 1.25 * width_px, line_luma as f32);
    let mut img = imageproc::filter::gaussian_blur_f32(&img, 0.7);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    let n = rand_distr::Normal::new(0.0, 0.012).unwrap();
    for p in img.pixels_mut() {
        p.0[0] += rand_distr::Distribution::sample(&n, &mut rng) as f32;
    }
    (img, wire)
}

#[test]
fn issue_13_a_tap_on_a_10_px_wire_beside_a_dropper_lands_on_the_wire_centre() {
    let (img, wire) = field_wire(10.0, true, 31);
    // Squarely on the wire, beside the dropper (the field report), on the clamp's side, and
    // off the wire towards the dropper's legs.
    for (u, dv) in [
        (225.0, 0.0),
        (205.0, 2.0),
        (240.0, -3.0),
        (300.0, 0.0),
        (218.0, 14.0),
    ] {
        let tap = [u, wire.v_at(u) + dv];
        let a = adsorb(&img, 0, tap, &[], &cfg()).unwrap_or_else(|e| panic!("tap {tap:?}: {e}"));
        let err = (a.centre_px[1] - wire.v_at(a.centre_px[0])).abs();
        assert!(
            err < 1.0,
            "tap {tap:?}: centre {:?} is {err} px off the wire",
            a.centre_px
        );
        assert!(
            (a.slope() - wire.slope_at(a.centre_px[0])).abs() < 0.05,
            "{a:?}"
        );
        assert!((a.width_px - 10.0).abs() < 2.0, "width {}", a.width_px);
    }
}

#[test]
fn taps_on_or_20_px_off_a_30_px_wire_land_on_its_centre() {
    for (dark, seed) in [(true, 32), (false, 33)] {
        let (img, wire) = field_wire(30.0, dark, seed);
        // Clear of the clamp, whose rounded end reaches u = 318 at this width.
        for (u, dv) in [
            (340.0, 0.0),
            (350.0, 8.0),
            (370.0, -20.0),
            (400.0, 20.0),
            (430.0, -14.0),
        ] {
            let tap = [u, wire.v_at(u) + dv];
            let a = adsorb(&img, 0, tap, &[], &cfg())
                .unwrap_or_else(|e| panic!("dark {dark}, tap {tap:?}: {e}"));
            let err = (a.centre_px[1] - wire.v_at(a.centre_px[0])).abs();
            assert!(
                err < 1.0,
                "dark {dark}, tap {tap:?}: centre {:?} is {err} px off the wire",
                a.centre_px
            );
            assert_eq!(a.polarity == Polarity::Dark, dark);
            assert!((a.width_px - 30.0).abs() < 3.0, "width {}", a.width_px);
        }
    }
}
