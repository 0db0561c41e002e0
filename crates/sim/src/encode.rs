//! Encoding a capture's PNG frames into `video.mp4` as a field camera records it: H.264 or
//! H.265 at a set bitrate, with each frame's own presentation timestamp.
//!
//! The ffmpeg tool is driven through its concat demuxer: a list of the PNG files, each with
//! its duration to the next frame, so every frame's timestamp is the recording's (gaps after
//! dropped frames, jitter, repeated pictures at their own slots) to the 90 kHz track clock
//! (11 µs). Durations are written as whole microseconds, differences of the rounded absolute
//! times, so the rounding does not accumulate over the clip. `option framerate 90000` makes
//! each PNG's own time base fine enough to carry them (the image demuxer's default, 1/25 s,
//! rounds jitter away), and `-vsync passthrough` keeps them as they are (ffmpeg would
//! otherwise make the stream constant-rate by repeating and dropping frames).

use crate::scene::{RecordingSpec, VideoCodec};
use crate::timing::FrameTiming;
use crate::SimError;
use gallop_capture::{frames, names};
use std::fmt::Write as _;
use std::path::Path;
use std::process::{Command, Stdio};

/// The name of the concat list inside `frames/` while the video is encoded.
const LIST: &str = "frames.ffconcat";

/// The ffmpeg encoder and its arguments for a codec, `None` for PNG frames.
fn encoder_args(rec: &RecordingSpec, fps: f64) -> Option<Vec<String>> {
    let (encoder, preset) = match rec.codec {
        VideoCodec::Png => return None,
        VideoCodec::H264 => ("libx264", "veryfast"),
        // x265's fast presets run at a third of x264's speed; its fastest keeps the coding
        // simple, as a camera's hardware HEVC encoder does.
        VideoCodec::H265 => ("libx265", "ultrafast"),
    };
    let kbps = (rec.bitrate_mbps * 1000.0).round() as u64;
    // A one-second GOP, as field cameras and drones record; the rate cap makes the bitrate
    // the camera's, not just an average.
    let mut args: Vec<String> = ["-c:v", encoder, "-preset", preset, "-pix_fmt", "yuv420p"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend([
        "-g".into(),
        format!("{}", fps.round().max(1.0)),
        "-b:v".into(),
        format!("{kbps}k"),
        "-maxrate".into(),
        format!("{kbps}k"),
        "-bufsize".into(),
        format!("{}k", 2 * kbps),
    ]);
    if rec.codec == VideoCodec::H265 {
        // libx265 prints its settings at every log level but `error`; and it budgets the
        // bitrate per frame from the stream's rate, which for these timestamps is the 90 kHz
        // clock (44 bits a frame) unless told the nominal one.
        args.extend(["-x265-params".into(), format!("log-level=error:fps={fps}")]);
    }
    Some(args)
}

/// The concat list: every frame's file (a duplicated frame names its original's) and the
/// time to the next frame in whole microseconds; the last frame lasts one nominal interval.
fn concat_list(timing: &FrameTiming, fps: f64) -> String {
    let us = |t: f64| (t * 1e6).round() as i64;
    let mut text = String::from("ffconcat version 1.0\n");
    let n = timing.stamp_s.len();
    for i in 0..n {
        let file = frames::frame_path(Path::new(""), timing.picture_of[i]);
        let name = file
            .file_name()
            .expect("a frame file name")
            .to_string_lossy();
        let next_us = match timing.stamp_s.get(i + 1) {
            Some(&t) => us(t),
            None => us(timing.stamp_s[i] + 1.0 / fps),
        };
        let _ = writeln!(
            text,
            "file '{name}'\noption framerate 90000\nduration {}us",
            next_us - us(timing.stamp_s[i])
        );
    }
    text
}

/// Encodes the PNG frames in `dir/frames/` into `dir/video.mp4` with `timing`'s timestamps
/// and removes `frames/`; nothing to do for PNG frames. Frames that are repeats need no file
/// of their own (the list names the original).
pub(crate) fn encode_video(
    dir: &Path,
    rec: &RecordingSpec,
    fps: f64,
    timing: &FrameTiming,
) -> Result<(), SimError> {
    let Some(args) = encoder_args(rec, fps) else {
        return Ok(());
    };
    let folder = dir.join(names::FRAMES);
    let list = folder.join(LIST);
    let video = dir.join(names::VIDEO);
    std::fs::write(&list, concat_list(timing, fps)).map_err(|cause| SimError::Io {
        path: list.clone(),
        cause,
    })?;
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y", "-f", "concat", "-safe", "0", "-i"])
        .arg(&list)
        .args(&args)
        .args(["-vsync", "passthrough", "-video_track_timescale", "90000"])
        .arg(&video)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| SimError::Encode {
            path: video.clone(),
            message: format!("cannot start `ffmpeg` ({e}); install ffmpeg or record as PNG (recording.codec = \"png\")"),
        })?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
        return Err(SimError::Encode {
            path: video,
            message: format!("{} ({})", last.unwrap_or("no message").trim(), out.status),
        });
    }
    std::fs::remove_dir_all(&folder).map_err(|cause| SimError::Io {
        path: folder,
        cause,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scene;

    #[test]
    fn the_list_carries_exact_durations_and_names_originals() {
        let mut s = Scene {
            frames: 6,
            ..Scene::default()
        };
        s.recording.codec = VideoCodec::H264;
        s.recording.drop_every = 3;
        s.recording.duplicate_every = 4;
        let t = FrameTiming::new(&s);
        let list = concat_list(&t, 25.0);
        let durations: Vec<&str> = list.lines().filter(|l| l.starts_with("duration")).collect();
        // Slots 0 1 3 4 6 7: frame 1 -> 2 skips slot 2.
        assert_eq!(durations[0], "duration 40000us");
        assert_eq!(durations[1], "duration 80000us");
        assert_eq!(durations.len(), 6);
        // Frame 3 repeats frame 2's picture.
        assert!(
            list.contains(
                "file '000002.png'\noption framerate 90000\nduration 40000us\nfile '000002.png'"
            ),
            "{list}"
        );
        assert!(encoder_args(&RecordingSpec::default(), 25.0).is_none());
        let args = encoder_args(&s.recording, 25.0).unwrap().join(" ");
        assert!(
            args.contains("libx264") && args.contains("-b:v 4000k"),
            "{args}"
        );
    }
}
