//! A recording written as video keeps the truth's times: the simulator encodes every frame at
//! its own timestamp (lost instants, jitter, repeated pictures) through the ffmpeg tool, and
//! the capture reader gives each frame the time `truth.json` says its picture was taken.

use gallop_capture::truth::Truth;
use gallop_capture::{names, Capture};
use gallop_sim::{write_capture, Scene, Simulation, WriteOptions};

#[test]
fn frames_read_back_at_the_truths_times() {
    let scene = Scene::compose(
        Some("table5-30"),
        None,
        Some(4),
        Some(40),
        &[
            "camera.width_px=320".into(),
            "camera.height_px=180".into(),
            "camera.focal_mm=3".into(),
            "recording.codec=h265".into(),
            "recording.bitrate_mbps=1".into(),
            "recording.drop_every=6".into(),
            "recording.duplicate_every=9".into(),
            "recording.jitter_ms=7".into(),
        ],
    )
    .unwrap();
    let sim = Simulation::new(&scene).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = WriteOptions {
        overwrite: true,
        ..WriteOptions::default()
    };
    write_capture(&sim, dir.path(), &opts, &mut |_, _| {}).unwrap();
    assert!(
        !dir.path().join(names::FRAMES).exists(),
        "the PNGs were encoded and removed"
    );
    let truth = Truth::read(&dir.path().join(names::TRUTH)).unwrap();

    let capture = Capture::open(dir.path()).unwrap();
    assert_eq!(capture.frame_count(), Some(40));
    let source = capture.frames().unwrap();
    let notes = source.timing_notes();
    let frames: Vec<_> = source.map(|f| f.unwrap()).collect();
    for f in &frames {
        let want = truth.frames[f.index].t_s;
        // The mp4's 90 kHz clock rounds each timestamp by up to 5.6 us.
        assert!(
            (f.t_s - want).abs() < 2e-5,
            "frame {}: {} vs {want}",
            f.index,
            f.t_s
        );
    }
    // Frames 8, 17, 26, 35 repeat the picture before; each is left out.
    let indices: Vec<usize> = frames.iter().map(|f| f.index).collect();
    assert_eq!(frames.len(), 36, "{indices:?}");
    let r = notes.report();
    assert_eq!(r.duplicated, 4);
    assert!(r.from_timestamps && r.dropped > 0, "{r:?}");
}
