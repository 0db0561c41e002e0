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
