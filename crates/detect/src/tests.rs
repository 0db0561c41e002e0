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
