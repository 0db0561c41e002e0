//! Decoding ahead on its own thread changes nothing measured: `measure_capture` (which
//! prefetches, and here also writes overlays) gives the same measurement and tracking, bit for
//! bit, as the plain frame loop it replaced, from PNG frames and from a lossy H.264 video.

use gallop_capture::{names, Capture};
use gallop_eval::{Operator, Sighting};
use gallop_geometry::PlaneSpec;
use gallop_pipeline::{
    analysed, measure_capture, measure_capture_timed, FrameSink, OverlaySink, Run, RunConfig, Taps,
};
use gallop_segment::LineFactory;
use gallop_sim::{write_capture, Scene, Simulation, WriteOptions};
use std::path::Path;
use std::process::Command;

/// The run settings `gallop measure` makes for these taps (vertical arrangement).
fn config(capture: &Capture, conductors: usize, laser: usize) -> RunConfig {
    let mut cfg = RunConfig::default();
    let g = &mut cfg.measure.geometry;
    g.laser_conductor = laser;
    g.span_azimuth_deg = capture.meta.span_azimuth_deg;
    g.planes = PlaneSpec::vertical_arrangement(conductors, laser);
    // Fewer replicates keep the test quick; both paths use the same.
    cfg.measure.monte_carlo = 20;
    cfg
}

/// The frame loop `measure_capture` ran before it decoded ahead.
fn plain(capture: &Capture, taps: &Taps, cfg: RunConfig) -> gallop_pipeline::Outcome {
    let mut run = Run::new(
        &capture.meta,
        &capture.sensors,
        Box::new(LineFactory::default()),
        taps.clone(),
        cfg,
    )
    .unwrap();
    let (fps, afps) = (capture.meta.fps, run.analysis_fps());
    for frame in capture
        .frames()
        .unwrap()
        .keep(move |i| analysed(i, fps, afps))
    {
        run.push(&frame.unwrap()).unwrap();
    }
    run.finish().unwrap()
}

fn same_outcome(a: &gallop_pipeline::Outcome, b: &gallop_pipeline::Outcome) {
    assert_eq!(a.measurement, b.measurement);
    assert_eq!(
        serde_json::to_string(&a.tracking).unwrap(),
        serde_json::to_string(&b.tracking).unwrap()
    );
}

fn check(dir: &Path, taps: &Taps, laser: usize) {
    let capture = Capture::open(dir).unwrap();
    let cfg = config(&capture, taps.clicks_px.len(), laser);
    let before = plain(&capture, taps, cfg.clone());
    let out = tempfile::tempdir().unwrap();
    let mut overlay = OverlaySink::new(out.path(), 5).unwrap();
    let mut sinks: Vec<&mut dyn FrameSink> = vec![&mut overlay];
    let (after, timing) = measure_capture_timed(
        &capture,
        Box::new(LineFactory::default()),
        taps.clone(),
        cfg.clone(),
        &mut sinks,
        &mut |_, _| {},
    )
    .unwrap();
    same_outcome(&before, &after);
    let stats = overlay.finish().unwrap();
    assert_eq!(timing.frames, before.tracking.frames);
    assert_eq!(stats.written, timing.frames.div_ceil(5));
    assert!(out.path().join("000000.jpg").is_file());
    let no_sinks = measure_capture(
        &capture,
        Box::new(LineFactory::default()),
        taps.clone(),
        cfg,
        &mut [],
        &mut |_, _| {},
    )
    .unwrap();
    same_outcome(&before, &no_sinks);
}

#[test]
fn prefetching_measures_exactly_what_the_plain_loop_measured() {
    let mut scene = Scene::preset("lianyungang", 1).unwrap();
    scene.frames = 60;
    let sim = Simulation::new(&scene).unwrap();
    let op = Operator::demo(6.0).taps(&Sighting::of_simulation(&sim));
    let laser_tap = op.laser_tap.expect("lianyungang's phases are tappable");
    let taps = op.taps.clone();
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("png");
    let opts = WriteOptions {
        overwrite: true,
        masks: false,
        grey: false,
    };
    write_capture(&sim, &png, &opts, &mut |_, _| {}).unwrap();
    check(&png, &taps, laser_tap);

    // The same clip as a field camera's lossy H.264 video.
    let video = dir.path().join("video");
    std::fs::create_dir_all(&video).unwrap();
    for f in [names::META, names::SENSORS] {
        std::fs::copy(png.join(f), video.join(f)).unwrap();
    }
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(png.join("frames/%06d.png"))
        .args(["-c:v", "libx264", "-preset", "ultrafast", "-b:v", "4M"])
        .args(["-pix_fmt", "yuv420p"])
        .arg(video.join(names::VIDEO))
        .status()
        .expect("ffmpeg must be installed for the video tests (scripts/test installs it)");
    assert!(status.success());
    check(&video, &taps, laser_tap);
}
