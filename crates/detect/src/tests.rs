use super::*;
use gallop_imgproc::synth::{draw_scene, Line};

#[test]
fn finds_three_sagging_lines_and_names_them_top_down() {
    let mut lines = Vec::new();
    for (k, v0) in [60.0, 140.0, 220.0].into_iter().enumerate() {
        let mut l = Line::straight(0.02 * k as f64 - 0.02, v0, 1.5);
        l.poly[2] = 1e-4;
        lines.push(l);
    }
    let img = draw_scene(480, 300, &lines, 0.01, 0.75, 7);
    let d = detect(&img, &[], &DetectConfig::default()).unwrap();
    let phases: Vec<&Detection> = d.phases().collect();
    assert_eq!(phases.len(), 3, "{:#?}", d.conductors);
    for (p, (l, name)) in phases.iter().zip(lines.iter().zip(["A", "B", "C"])) {
        assert_eq!(p.name, name);
        assert!((p.tap_px[1] - l.v_at(p.tap_px[0])).abs() < 1.5, "{p:?}");
    }
}

#[test]
fn refuses_a_tiny_frame() {
    let img = LumaImage::new(32, 32);
    assert!(matches!(
        detect(&img, &[], &DetectConfig::default()),
        Err(DetectError::TooSmall { .. })
    ));
}

#[test]
fn a_line_hidden_for_a_stretch_is_joined_into_one_phase() {
    let mut lines = Vec::new();
    for (k, v0) in [60.0, 140.0, 220.0].into_iter().enumerate() {
        let mut l = Line::straight(0.02 * k as f64 - 0.02, v0, 1.5);
        l.poly[2] = 1e-4;
        lines.push(l);
    }
    let mut img = draw_scene(480, 300, &lines, 0.01, 0.75, 7);
    // The middle line hidden over columns 180-260 (a crown in front of it, as bright as the
    // sky around): the follower stops at both sides of the gap.
    let mid = &lines[1];
    for u in 180..260u32 {
        let v = mid.v_at(u as f64).round() as i64;
        for dv in -6..=6 {
            let sky = img.get_pixel(u, (v + 12) as u32)[0];
            img.get_pixel_mut(u, (v + dv) as u32).0[0] = sky;
        }
    }
    let d = detect(&img, &[], &DetectConfig::default()).unwrap();
    let phases: Vec<&Detection> = d.phases().collect();
    assert_eq!(phases.len(), 3, "{:#?}", d.conductors);
    let b = phases[1];
    assert_eq!(b.name, "B");
    assert!(b.features.span_frac > 0.9, "{b:?}");
}

#[test]
fn a_faint_line_at_night_is_seeded() {
    // Darkening 0.075 on a 0.3 sky under 0.02 noise: under two noise deviations of one
    // column's bar response, as a phase at night; a 9-column average leaves it under the seed
    // threshold (about 5.3), the seed search's 25 columns along its slope lift it above.
    let mut line = Line::straight(0.05, 120.0, 1.5);
    line.contrast = 0.25;
    let img = draw_scene(640, 300, &[line], 0.02, 0.3, 11);
    let seeds = seeds::column_seeds(&img, 320, &DetectConfig::default());
    let v = line.v_at(320.0);
    assert!(
        seeds.iter().any(|s| (s.v_px - v).abs() <= 1.5),
        "no seed near row {v}: {seeds:?}"
    );
}

#[test]
fn a_trace_is_cut_where_it_bends_off_the_line() {
    // Straight at row 100 to column 300, then up a branch at slope -0.5.
    let line: Vec<[f64; 2]> = (0..600)
        .map(|u| {
            let u = u as f64;
            [
                u,
                if u <= 300.0 {
                    100.0
                } else {
                    100.0 - 0.5 * (u - 300.0)
                },
            ]
        })
        .collect();
    let kept = unbent(line, 150.0);
    let (first, last) = (kept[0][0], kept[kept.len() - 1][0]);
    assert_eq!(first, 0.0);
    // Cut within one comparison stretch before the bend, never past it.
    assert!(
        (300.0 - BEND_HALF_PX..=304.0).contains(&last),
        "kept up to {last}"
    );
    // A sagging, galloping conductor is kept whole.
    let sag: Vec<[f64; 2]> = (0..1280)
        .map(|u| {
            let u = u as f64;
            [
                u,
                300.0
                    + 4e-4 * (u - 640.0).powi(2)
                    + 40.0 * (u / 1280.0 * std::f64::consts::TAU).sin(),
            ]
        })
        .collect();
    assert_eq!(unbent(sag, 640.0).len(), 1280);
}
