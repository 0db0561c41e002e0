//! The stabilisation end to end on simulated clips: a tripod rocked by 0.2 deg RMS in front of
//! a treeline measures what the still camera measures; against a clear sky the shake cannot
//! be seen, and the report says so, marks the amplitude suspect and widens its interval; and a
//! still camera's galloping conductor is not taken for shake.

use gallop_eval::{ClipSpec, OpenClip, Operator, Sighting};
use gallop_geometry::{PlaneSpec, StabilisationStatus};
use gallop_pipeline::{Outcome, Run, RunConfig};
use gallop_segment::LineFactory;
use gallop_signal::Status;
use gallop_sim::Simulation;

const FRAMES: usize = 200;

fn measure(preset: &str, stabilise: bool) -> Outcome {
    measure_seed(preset, 1, stabilise)
}

fn measure_seed(preset: &str, seed: u64, stabilise: bool) -> Outcome {
    let spec = ClipSpec::Preset {
        name: preset.into(),
        seed,
        frames: Some(FRAMES),
        sets: Vec::new(),
    };
    let clip = OpenClip::open(&spec).unwrap();
    let sim = Simulation::new(&clip.scene).unwrap();
    let op = Operator::demo(6.0).taps(&Sighting::of_simulation(&sim));
    let laser = op.laser_tap.expect("the laser's phase is tappable");
    let mut cfg = RunConfig::default();
    cfg.stabilise.enabled = stabilise;
    cfg.measure.monte_carlo = 40;
    let g = &mut cfg.measure.geometry;
    g.laser_conductor = laser;
    g.span_azimuth_deg = clip.meta.span_azimuth_deg;
    g.planes = PlaneSpec::vertical_arrangement(op.taps.clicks_px.len(), laser);
    let mut run = Run::new(
        &clip.meta,
        &clip.sensors,
        Box::new(LineFactory::default()),
        op.taps.clone(),
        cfg.clone(),
    )
    .unwrap();
    for f in clip.frames(cfg.analysis_fps).unwrap() {
        run.push(&f.unwrap().0).unwrap();
    }
    run.finish().unwrap()
}

fn amplitudes(o: &Outcome) -> Vec<f64> {
    o.measurement
        .conductors
        .iter()
        .map(|c| c.amplitude.value().expect("measured").amplitude_m)
        .collect()
}

#[test]
fn a_rocking_tripod_measures_what_a_still_one_does() {
    let still = measure("shake-still", true);
    let shaken = measure("shake-0.2", true);
    let raw = measure("shake-0.2", false);
    let s = &shaken.stabilisation;
    assert_eq!(s.status, StabilisationStatus::Applied, "{s:?}");
    // 0.2 deg RMS per axis is 0.28 deg in tilt and pan together.
    assert!((0.2..0.36).contains(&s.shake_rms_deg), "{s:?}");
    assert!(s.precision_px < 0.08, "{s:?}");
    assert_eq!(s.frames_stabilised, s.frames);
    assert_eq!(raw.stabilisation.status, StabilisationStatus::Off);
    for ((a, b), r) in amplitudes(&shaken)
        .iter()
        .zip(amplitudes(&still))
        .zip(amplitudes(&raw))
    {
        assert!(
            (a - b).abs() <= 0.01 * b + 0.02,
            "stabilised {a:.3} m against the still camera's {b:.3} m"
        );
        // Without the stabilisation the shake reads as galloping.
        assert!(
            (r - b).abs() > 2.0 * (a - b).abs(),
            "raw {r:.3}, stabilised {a:.3}, still {b:.3}"
        );
    }
    assert!(shaken
        .measurement
        .conductors
        .iter()
        .all(|c| c.quality.of("amplitude_m") == Status::Ok));
}

#[test]
fn a_clear_sky_cannot_show_the_shake_and_the_report_says_so() {
    let o = measure("shake-clear-sky", true);
    assert_eq!(
        o.stabilisation.status,
        StabilisationStatus::NoBackground,
        "{:?}",
        o.stabilisation
    );
    assert!(o
        .measurement
        .warnings
        .iter()
        .any(|w| w.contains("too little static background") && w.contains("widened")));
    let truth = 2.0;
    for c in &o.measurement.conductors {
        let a = c.amplitude.value().unwrap();
        assert_eq!(
            c.quality.of("amplitude_m"),
            Status::Suspect,
            "{:?}",
            c.quality
        );
        assert!(
            a.ci95_m[0] <= truth && truth <= a.ci95_m[1],
            "{} m [{:?}] misses the truth",
            a.amplitude_m,
            a.ci95_m
        );
    }
}

/// On `table5-30` seed 2 the sky has just enough cloud texture to be registered, and with the
/// old 6 px margin the wire's blurred edge reached the samples beside it: the galloping
/// itself was "removed" as 0.025 deg of shake and the amplitude read +3.8 %, marked ok.
#[test]
fn a_still_cameras_galloping_conductor_is_not_taken_for_shake() {
    let stabilised = measure_seed("table5-30", 2, true);
    let raw = measure_seed("table5-30", 2, false);
    let s = &stabilised.stabilisation;
    assert!(
        s.status != StabilisationStatus::Applied || s.shake_rms_deg < 0.005,
        "a still camera was stabilised by {s:?}"
    );
    for (a, r) in amplitudes(&stabilised).iter().zip(amplitudes(&raw)) {
        assert!(
            (a - r).abs() <= 0.005 && (a - 2.0).abs() <= 0.02,
            "stabilised {a:.3} m, unstabilised {r:.3} m, truth 2.000 m"
        );
    }
}
