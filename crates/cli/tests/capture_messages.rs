//! What `gallop measure` says about a capture that is wrong before anything is tracked: each
//! case is one error (exit 1, never a panic or an abort) naming the file, the field and both
//! values, in one sentence.

mod common;
use common::output;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// Runs `gallop measure DIR --click ...` (plus `extra`) and returns its stderr, checking that
/// it failed with exit 1 and said `needles`.
fn refused(dir: &Path, extra: &[&str], needles: &[&str]) -> String {
    let out = tempfile::tempdir().unwrap();
    let mut args = vec![
        "measure",
        dir.to_str().unwrap(),
        "--click",
        "320,180",
        "--out",
        out.path().to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = output(&args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "gallop {args:?}:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(
            err.contains(n),
            "gallop {args:?}: expected `{n}` in:\n{err}"
        );
    }
    assert!(err.matches("os error").count() <= 1, "{err}");
    err
}

/// A 640x360 grey capture, 20 frames, made once.
fn capture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("capture-messages");
        let o = output(&[
            "simulate",
            "--preset",
            "table5-30",
            "--out",
            dir.to_str().unwrap(),
            "--force",
            "--frames",
            "20",
            "--grey",
            "--no-masks",
            "--set",
            "camera.width_px=640",
            "--set",
            "camera.height_px=360",
            "--set",
            "camera.pixel_um=11.72",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir
    })
}

/// A copy of the capture's files in a fresh folder (frames copied when `frames`).
fn copy(frames: bool) -> tempfile::TempDir {
    let to = tempfile::tempdir().unwrap();
    for f in ["capture.json", "sensors.csv"] {
        std::fs::copy(capture().join(f), to.path().join(f)).unwrap();
    }
    if frames {
        std::fs::create_dir(to.path().join("frames")).unwrap();
        for e in std::fs::read_dir(capture().join("frames")).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.path().join("frames").join(e.file_name())).unwrap();
        }
    }
    to
}

/// capture.json of `dir` with a field changed (`camera.` fields in the camera object).
fn edit_meta(dir: &Path, field: &str, value: serde_json::Value) {
    let p = dir.join("capture.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    match field.strip_prefix("camera.") {
        Some(f) => v["camera"][f] = value,
        None => v[field] = value,
    }
    std::fs::write(p, v.to_string()).unwrap();
}

/// A copy with the frames as an H.264 video.mp4 at `fps`, `width` x `height`.
fn with_video(fps: f64, width: u32, height: u32) -> tempfile::TempDir {
    let to = copy(false);
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", &fps.to_string(), "-i"])
        .arg(capture().join("frames/%06d.png"))
        .args(["-vf", &format!("scale={width}:{height}")])
        .args([
            "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p",
        ])
        .arg(to.path().join("video.mp4"))
        .status()
        .expect("ffmpeg must be installed for the video tests (scripts/test installs it)");
    assert!(status.success());
    to
}

#[test]
fn missing_folder_and_files_are_one_sentence_each() {
    let e = refused(
        Path::new("/nonexistent/capture"),
        &[],
        &["/nonexistent/capture: does not exist; a capture folder holds capture.json"],
    );
    assert!(!e.contains("os error"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    refused(empty.path(), &[], &["capture.json: no such file"]);
    std::fs::copy(
        capture().join("capture.json"),
        empty.path().join("capture.json"),
    )
    .unwrap();
    refused(empty.path(), &[], &["sensors.csv: no such file"]);
    let d = copy(true);
    refused(
        d.path(),
        &["--calibration", "/nonexistent/calib.yml"],
        &["/nonexistent/calib.yml: No such file or directory"],
    );
}

#[test]
fn implausible_frame_rates_name_fps() {
    for (fps, shown) in [
        (serde_json::json!(1e9), "fps = 1000000000"),
        (serde_json::json!(0), "fps = 0"),
        (serde_json::json!(-25), "fps = -25"),
    ] {
        let d = copy(true);
        edit_meta(d.path(), "fps", fps);
        refused(d.path(), &[], &["capture.json", shown, "1..=1000"]);
    }
}

#[test]
fn a_video_that_disagrees_with_capture_json_is_refused_before_any_allocation() {
    let fps: f64 = {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(capture().join("capture.json")).unwrap())
                .unwrap();
        v["fps"].as_f64().unwrap()
    };
    // Size: the stretched 640x300 video of the 1280x600 case.
    let d = with_video(fps, 640, 300);
    refused(
        d.path(),
        &[],
        &["video.mp4: the video is 640x300 but capture.json camera.height = 360"],
    );
    // Frame rate.
    let d = with_video(fps, 640, 360);
    edit_meta(d.path(), "fps", serde_json::json!(29.97));
    refused(
        d.path(),
        &[],
        &["video.mp4: the video runs at ", "capture.json fps = 29.97"],
    );
    // A width of 1e9 once aborted allocating 2160000000000 bytes.
    let d = with_video(fps, 640, 360);
    edit_meta(d.path(), "camera.width", serde_json::json!(1e9));
    refused(
        d.path(),
        &[],
        &["capture.json: camera.width = 1000000000 is outside 16..=16384 pixels"],
    );
}

#[test]
fn png_frames_of_another_size_and_duplicates_are_named() {
    let d = copy(true);
    edit_meta(d.path(), "camera.height", serde_json::json!(300));
    refused(
        d.path(),
        &[],
        &["000000.png: the frame is 640x360 but capture.json camera.height = 300"],
    );
    let d = copy(true);
    std::fs::copy(
        d.path().join("frames/000001.png"),
        d.path().join("frames/1.png"),
    )
    .unwrap();
    let e = refused(d.path(), &[], &["000001.png and 1.png are both frame 1"]);
    assert!(!e.contains("missing"), "{e}");
}

#[test]
fn unix_times_in_sensors_are_refused_on_open() {
    let d = copy(true);
    let p = d.path().join("sensors.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            out += line;
        } else {
            let (t, rest) = line.split_once(',').unwrap();
            let t: f64 = t.parse().unwrap();
            out += &format!("{},{rest}", 1_734_700_000.0 + t);
        }
        out += "\n";
    }
    std::fs::write(&p, out).unwrap();
    refused(
        d.path(),
        &[],
        &[
            "sensors.csv:2: t_s = 1734700000 looks like Unix time",
            "t_s must be seconds from the first frame",
        ],
    );
}

#[test]
fn memory_zero_says_what_to_pass() {
    let e = refused(capture(), &["--memory", "0"], &["--memory 1 or more"]);
    assert!(!e.contains("memory: false"), "{e}");
}
