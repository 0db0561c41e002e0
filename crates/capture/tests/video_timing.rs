//! Frame times from real ffmpeg-written videos: dropped frames, a wandering clock and repeated
//! pictures, each encoded (H.264, yuv420p) with its own timestamps through ffmpeg's
//! concat demuxer, then read back through `FrameSource`.

use gallop_camera::{Distortion, Intrinsics};
use gallop_capture::frames::{frame_path, FrameSource};
use gallop_capture::{names, CaptureMeta, Frame};
use std::path::Path;
use std::process::Command;

const W: u32 = 128;
const H: u32 = 64;

fn meta() -> CaptureMeta {
    CaptureMeta::new(
        25.0,
        Intrinsics::from_sensor(W, H, 12.0, 5.86e-3, Distortion::default()),
        None,
    )
}

/// Picture `k`: a bar that moves a few pixels per picture over a textured background, so
/// every new picture differs from the last along the bar's edges, as a galloping wire does.
fn picture(k: usize) -> image::RgbImage {
    image::RgbImage::from_fn(W, H, |x, y| {
        let bar = (x as usize + 200 - 3 * k) % 40 < 6;
        let texture = ((x * 37 + y * 91) % 64) as u8;
        if bar {
            image::Rgb([20, 20, 24])
        } else {
            image::Rgb([150 + texture, 170 + texture / 2, 200])
        }
    })
}

/// Writes `video.mp4` in `dir` whose frame `i` shows picture `pictures[i]` at `stamps_s[i]`,
/// encoded with `quality` (x264's rate arguments).
fn encode(dir: &Path, pictures: &[usize], stamps_s: &[f64], quality: [&str; 2]) {
    std::fs::create_dir_all(dir.join(names::FRAMES)).unwrap();
    let mut list = String::from("ffconcat version 1.0\n");
    let us = |t: f64| (t * 1e6).round() as i64;
    for (i, &k) in pictures.iter().enumerate() {
        let path = frame_path(dir, k);
        if !path.exists() {
            picture(k).save(&path).unwrap();
        }
        let next = stamps_s.get(i + 1).copied().unwrap_or(stamps_s[i] + 0.04);
        list.push_str(&format!(
            "file '{}'\noption framerate 90000\nduration {}us\n",
            path.display(),
            us(next) - us(stamps_s[i])
        ));
    }
    let list_path = dir.join("list.ffconcat");
    std::fs::write(&list_path, list).unwrap();
    let status = Command::new("ffmpeg")
        .args([
            "-v", "error", "-nostdin", "-y", "-f", "concat", "-safe", "0", "-i",
        ])
        .arg(&list_path)
        .args([
            "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p",
        ])
        .args(quality)
        .args(["-vsync", "passthrough", "-video_track_timescale", "90000"])
        .arg(dir.join(names::VIDEO))
        .status()
        .expect("ffmpeg must be installed for the video tests (scripts/test installs it)");
    assert!(status.success());
    std::fs::remove_dir_all(dir.join(names::FRAMES)).unwrap();
}

fn read_all(dir: &Path, keep: impl FnMut(usize) -> bool + Send + 'static) -> Vec<Frame> {
    FrameSource::open(dir, &meta())
        .unwrap()
        .keep(keep)
        .map(|f| f.unwrap())
        .collect()
}

#[test]
fn dropped_frames_are_timed_by_their_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    // Every fifth capture instant lost: slots 0 1 2 3 5 6 7 8 10 ...
    let slots: Vec<usize> = (0..30).filter(|k| k % 5 != 4).collect();
    let stamps: Vec<f64> = slots.iter().map(|&k| k as f64 / 25.0).collect();
    encode(
        dir.path(),
        &(0..slots.len()).collect::<Vec<_>>(),
        &stamps,
        ["-crf", "18"],
    );
    let source = FrameSource::open(dir.path(), &meta()).unwrap();
    let notes = source.timing_notes();
    let frames: Vec<Frame> = source.map(|f| f.unwrap()).collect();
    assert_eq!(frames.len(), slots.len(), "no frame invented into the gaps");
    for (f, t) in frames.iter().zip(&stamps) {
        assert!(
            (f.t_s - t).abs() < 2e-5,
            "frame {}: {} vs {t}",
            f.index,
            f.t_s
        );
    }
    let r = notes.report();
    assert!(r.from_timestamps);
    assert_eq!((r.dropped, r.irregular, r.duplicated), (5, 0, 0));
    assert_eq!(r.decoded, slots.len());
    let w = notes.warning().unwrap();
    assert!(w.contains("5 frame(s) dropped"), "{w}");
}

#[test]
fn a_wandering_clock_with_lost_frames_keeps_its_nominal_rate() {
    let dir = tempfile::tempdir().unwrap();
    // Up to 8 ms off each slot, and every seventh instant lost: r_frame_rate and
    // avg_frame_rate both miss 25 fps, the median interval does not.
    let slots: Vec<usize> = (0..40).filter(|k| k % 7 != 6).collect();
    let stamps: Vec<f64> = slots
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let jitter_s = if i == 0 {
                0.0
            } else {
                [0.006, -0.008, 0.003, -0.002][i % 4]
            };
            k as f64 / 25.0 + jitter_s
        })
        .collect();
    encode(
        dir.path(),
        &(0..slots.len()).collect::<Vec<_>>(),
        &stamps,
        ["-crf", "18"],
    );
    let frames = read_all(dir.path(), |i| i % 2 == 0);
    for f in &frames {
        assert!((f.t_s - stamps[f.index]).abs() < 2e-5, "frame {}", f.index);
    }
    // The nominal rate is still checked: 30 fps is refused.
    let mut other = meta();
    other.fps = 30.0;
    let e = FrameSource::open(dir.path(), &other)
        .unwrap_err()
        .to_string();
    assert!(e.contains("capture.json fps = 30"), "{e}");
}

#[test]
fn duplicated_frames_are_analysed_once_at_their_first_time() {
    let dir = tempfile::tempdir().unwrap();
    // Frames 5 and 11 repeat the pictures of frames 4 and 10, at their own regular stamps.
    let pictures: Vec<usize> = (0..16)
        .map(|i| if i == 5 || i == 11 { i - 1 } else { i })
        .collect();
    let stamps: Vec<f64> = (0..16).map(|i| i as f64 / 25.0).collect();
    // Lossless: x264 refines a repeat of this small, sharp texture at any lossy quality (the
    // simulator's own recordings, where a repeat decodes unchanged, are checked in the sim
    // and eval tests).
    encode(dir.path(), &pictures, &stamps, ["-qp", "0"]);

    let source = FrameSource::open(dir.path(), &meta()).unwrap();
    let notes = source.timing_notes();
    let frames: Vec<Frame> = source.map(|f| f.unwrap()).collect();
    let indices: Vec<usize> = frames.iter().map(|f| f.index).collect();
    assert!(
        !indices.contains(&5) && !indices.contains(&11),
        "{indices:?}"
    );
    assert_eq!(frames.len(), 14);
    let r = notes.report();
    assert_eq!(r.duplicated, 2);
    assert!(!r.from_timestamps, "regular stamps: times stay i / fps");
    assert!(notes.warning().unwrap().contains("2 duplicated frame(s)"));

    // Analysing odd frames only: frame 5 repeats frame 4, which was not analysed, so it is
    // analysed, at frame 4's time; frame 11 repeats frame 10, likewise.
    let frames = read_all(dir.path(), |i| i % 2 == 1);
    let f5 = frames.iter().find(|f| f.index == 5).unwrap();
    assert!((f5.t_s - 4.0 / 25.0).abs() < 1e-12, "{}", f5.t_s);
    let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "{times:?}");
}
