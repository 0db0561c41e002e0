//! A field recorder's timing faults measured end to end: the simulator writes a capture whose
//! H.264 video lost every fifth capture instant and repeats every seventh picture (each frame
//! at its own timestamp, through the ffmpeg tool), `measure_capture` reads it back and
//! measures. Timing the frames `i / fps` would compress the clip by a fifth after the gaps and
//! read the 0.5 Hz galloping as about 0.6 Hz; the timestamps give it right, and the report's
//! warnings say how the frames were timed.

use gallop_capture::{names, Capture};
use gallop_eval::{Operator, Sighting};
use gallop_geometry::PlaneSpec;
use gallop_pipeline::{measure_capture, RunConfig};
use gallop_segment::LineFactory;
use gallop_sim::{write_capture, Scene, Simulation, WriteOptions};

#[test]
fn dropped_and_duplicated_frames_keep_the_frequency_and_are_reported() {
    let scene = Scene::compose(
        Some("table5-30"),
        None,
        Some(2),
        Some(220),
        &[
            "camera.width_px=640".into(),
            "camera.height_px=360".into(),
            "camera.focal_mm=6".into(),
            "recording.codec=h264".into(),
            "recording.bitrate_mbps=2".into(),
            "recording.drop_every=5".into(),
            "recording.duplicate_every=7".into(),
        ],
    )
    .unwrap();
    let sim = Simulation::new(&scene).unwrap();
    let truth = sim.truth();
    let op = Operator::demo(4.0).taps(&Sighting::of_simulation(&sim));
    let dir = tempfile::tempdir().unwrap();
    let opts = WriteOptions {
        overwrite: true,
        masks: false,
        grey: false,
    };
    write_capture(&sim, dir.path(), &opts, &mut |_, _| {}).unwrap();
    assert!(dir.path().join(names::VIDEO).is_file());
    assert!(!dir.path().join(names::FRAMES).exists());

    let capture = Capture::open(dir.path()).unwrap();
    let mut cfg = RunConfig::default();
    let g = &mut cfg.measure.geometry;
    g.laser_conductor = op.laser_tap.expect("table5-30's conductor is tappable");
    g.span_azimuth_deg = capture.meta.span_azimuth_deg;
    g.planes = PlaneSpec::vertical_arrangement(1, g.laser_conductor);
    cfg.measure.monte_carlo = 20;
    // Every frame analysed, so each repeat follows an analysed copy of its picture.
    cfg.analysis_fps = 25.0;
    let outcome = measure_capture(
        &capture,
        Box::new(LineFactory::default()),
        op.taps.clone(),
        cfg,
        &mut [],
        &mut |_, _| {},
    )
    .unwrap();

    let m = &outcome.measurement;
    let f = m.conductors[0]
        .frequency
        .value()
        .expect("the frequency is measured")
        .frequency_hz;
    let want = truth.conductors[0].frequency_hz;
    assert!(
        (f - want).abs() <= 0.01,
        "frequency {f} Hz, truth {want} Hz (i / fps timing would read about {:.3})",
        want / 0.8
    );
    let timing = m
        .warnings
        .iter()
        .find(|w| w.starts_with("video timing"))
        .unwrap_or_else(|| panic!("no timing warning in {:?}", m.warnings));
    // 220 frames over slots 0..=273, every fifth lost: 54 gaps; every seventh frame a repeat
    // (frames 6, 13, ..., 216: 31 of them).
    assert!(timing.contains("54 frame(s) dropped"), "{timing}");
    assert!(timing.contains("31 duplicated frame(s)"), "{timing}");
    // The analysis saw each picture once: the repeats were left out.
    assert_eq!(outcome.tracking.frames, 220 - 31);
}
