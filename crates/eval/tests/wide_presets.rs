//! Issue 13's wide conductors end to end: a short clip of `wide-telephoto` (17 and 29 px
//! wires) through the operator's taps, adsorption, the tracker and the scoring.

use gallop_eval::{eval_clip, Backend, ClipSpec, EvalOptions, TapError, Variant};
use gallop_pipeline::RunConfig;
use gallop_segment::LineConfig;

#[test]
fn a_29_px_wire_is_tapped_tracked_and_scored_at_its_centre() {
    let variant = Variant {
        name: "line (default)".into(),
        backend: Backend::Line(LineConfig::default()),
        config: RunConfig::default(),
        tap_error: TapError::Random { max_px: 10.0 },
    };
    let opts = EvalOptions {
        prompt_taps: 10,
        ..EvalOptions::default()
    };
    let spec = ClipSpec::Preset {
        name: "wide-telephoto".into(),
        seed: 1,
        frames: Some(40),
        sets: Vec::new(),
    };
    let e = eval_clip(&spec, &[variant], &opts).unwrap();
    let p = e.prompt.as_ref().unwrap();
    assert!(
        p.hits as f64 >= 0.9 * p.taps as f64,
        "prompt hits {}/{}",
        p.hits,
        p.taps
    );
    let r = &e.runs[0];
    assert!(r.error.is_none(), "{:?}", r.error);
    assert_eq!(r.conductors.len(), 2);
    for c in &r.conductors {
        assert!(c.track_success, "lost {:?}", c.lost_ranges);
        let tol = c.iou_tolerant.unwrap();
        assert!(tol >= 0.95, "tolerant IoU {tol}");
        assert!(c.centreline_distance_px.unwrap() < 1.0);
        assert_eq!(c.id_switches, 0);
    }
}
