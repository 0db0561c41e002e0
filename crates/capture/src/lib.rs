//! The capture folder, the one format every reader and writer in gallop uses.
//!
//! ```text
//! CAPTURE/
//!   capture.json      format tag, fps, camera intrinsics, optional span azimuth   (meta)
//!   sensors.csv       t_s,range_m,pitch_deg,yaw_deg (laser + gimbal, own rates)   (sensors)
//!   frames/000000.png 8/16-bit grey or RGB frames ... or one video.mp4            (frames)
//!   truth.json        simulator only: the scene and its exact answers             (truth)
//!   masks/000000.png  simulator only: pixel value = conductor id + 1
//! ```
//!
//! [`Capture::open`] reads and checks the metadata and the sensors up front, and the frames
//! against the metadata (the first PNG's header, or the video as `ffprobe` sees it), so a bad
//! file is reported before any frame is processed and no buffer is sized from an unchecked
//! number; frames are streamed one at a time by a [`frames::FrameSource`], never held all at
//! once.

pub mod frame;
pub mod frames;
pub mod import;
pub mod meta;
mod probe;
pub mod range;
pub mod sensors;
pub mod site;
pub mod timing;
pub mod truth;

pub use frame::{Frame, LumaImage, Pixels};
pub use meta::CaptureMeta;
pub use range::FrameRange;
pub use sensors::{SensorReading, SensorRow, SensorTrack, Sensors};

use std::path::{Path, PathBuf};

/// File names inside a capture folder.
pub mod names {
    /// The metadata file.
    pub const META: &str = "capture.json";
    /// The sensor log.
    pub const SENSORS: &str = "sensors.csv";
    /// The folder of numbered frames.
    pub const FRAMES: &str = "frames";
    /// The single video file used instead of `frames/`.
    pub const VIDEO: &str = "video.mp4";
    /// The simulator's ground truth.
    pub const TRUTH: &str = "truth.json";
    /// The simulator's per-frame label masks.
    pub const MASKS: &str = "masks";
}

/// Anything wrong with a capture, naming the file (and line or field) at fault.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// A file or folder could not be read or written.
    // The I/O error is part of the message and deliberately not its `source()`: error chains
    // printed in full (`{:#}`) would otherwise say "(os error 2)" twice.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A file's content is wrong; `line` is 1-based where it applies.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The 1-based line, for line-oriented files.
        line: Option<usize>,
        /// What is wrong, naming the field or column.
        message: String,
    },
}

impl CaptureError {
    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        CaptureError::Io {
            path: path.to_path_buf(),
            error,
        }
    }

    pub(crate) fn invalid(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        CaptureError::Invalid {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}

/// An opened capture folder: checked metadata and sensors, and where its frames are.
#[derive(Debug, Clone)]
pub struct Capture {
    /// The folder.
    pub dir: PathBuf,
    /// `capture.json`.
    pub meta: CaptureMeta,
    /// `sensors.csv`, ready to interpolate.
    pub sensors: Sensors,
    /// `frames/` or the video, checked against `capture.json`.
    files: frames::FrameFiles,
    /// The time range measured ([`Capture::range`]); `None`: the whole capture.
    range: Option<FrameRange>,
}

impl Capture {
    /// Opens a capture folder, reading and checking `capture.json` and `sensors.csv`, and
    /// checking its frames against `capture.json`: the first PNG's size, or the video's size
    /// and frame rate as `ffprobe` reports them. Nothing is allocated from a size that has not
    /// been checked.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, CaptureError> {
        let dir = dir.as_ref().to_path_buf();
        if !dir.is_dir() {
            let what = if dir.exists() {
                "is not a folder"
            } else {
                "does not exist"
            };
            return Err(CaptureError::invalid(
                &dir,
                None,
                format!("{what}; a capture folder holds {LAYOUT}"),
            ));
        }
        let meta_path = dir.join(names::META);
        let sensors_path = dir.join(names::SENSORS);
        for path in [&meta_path, &sensors_path] {
            if !path.exists() {
                return Err(CaptureError::invalid(
                    path,
                    None,
                    format!("no such file; a capture folder holds {LAYOUT}"),
                ));
            }
        }
        let meta = CaptureMeta::read(&meta_path)?;
        let sensors = Sensors::read(&sensors_path)?;
        let files = frames::FrameFiles::open(&dir, &meta)?;
        Ok(Capture {
            dir,
            meta,
            sensors,
            files,
            range: None,
        })
    }

    /// The capture restricted to a time range: its frames (see [`FrameSource::range`]) and
    /// the sensor readings over it ([`Sensors::window`]). Refused, naming the capture, when
    /// the range starts after the clip's last frame or holds no frame.
    ///
    /// [`FrameSource::range`]: frames::FrameSource::range
    pub fn range(mut self, range: FrameRange) -> Result<Self, CaptureError> {
        let times = self.files.source_times_s(self.meta.fps);
        let first = range
            .first_frame(times.as_deref(), self.files.frame_count(), self.meta.fps)
            .map_err(|m| CaptureError::invalid(&self.dir, None, m))?;
        let t0 = times
            .as_ref()
            .and_then(|t| t.get(first).copied())
            .unwrap_or(first as f64 / self.meta.fps);
        self.sensors = self.sensors.window(t0, range.to_s);
        self.range = Some(range);
        Ok(self)
    }

    /// The time range measured, when [`Capture::range`] set one.
    pub fn time_range(&self) -> Option<FrameRange> {
        self.range
    }

    /// Number of frames: the PNGs in `frames/`, or the video's frame count from the probe
    /// (`None` when the container does not say and its packets could not be counted).
    pub fn frame_count(&self) -> Option<usize> {
        self.files.frame_count()
    }

    /// Opens the frame stream (`frames/` or the video), over the range when one is set.
    pub fn frames(&self) -> Result<frames::FrameSource, CaptureError> {
        let source = frames::FrameSource::from_files(self.files.clone(), &self.meta)?;
        match self.range {
            Some(r) => source
                .range(r)
                .map_err(|m| CaptureError::invalid(&self.dir, None, m)),
            None => Ok(source),
        }
    }
}

/// Reads a text file; one that is not UTF-8 (a spreadsheet's "CSV" in a legacy code page)
/// says so in words rather than as "stream did not contain valid UTF-8".
pub(crate) fn read_text(path: &Path) -> Result<String, CaptureError> {
    let bytes = std::fs::read(path).map_err(|e| CaptureError::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        CaptureError::invalid(
            path,
            None,
            format!(
                "is not UTF-8 text (from byte offset {}); save it as UTF-8",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// A number as a message shows it: as written for everyday magnitudes, in exponent form for
/// huge or tiny ones (Rust's `{}` writes 1e300 with 300 zeros).
pub(crate) fn num(v: f64) -> String {
    let a = v.abs();
    if a.is_finite() && a != 0.0 && !(1e-6..1e15).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Text from a file as a message quotes it, cut short after 40 characters.
pub(crate) fn quote(text: &str) -> String {
    match text.char_indices().nth(40) {
        Some((i, _)) => format!("{}...", &text[..i]),
        None => text.to_string(),
    }
}

/// What a capture folder holds, for messages.
const LAYOUT: &str = "capture.json, sensors.csv, and frames/ (000000.png, ...) or video.mp4";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_folder_or_file_is_one_sentence_naming_it() {
        let e = Capture::open("/nonexistent/capture")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/capture: does not exist"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let e = Capture::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("capture.json: no such file"), "{e}");
        std::fs::write(dir.path().join(names::META), "{}").unwrap();
        let e = Capture::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("sensors.csv: no such file"), "{e}");
        // The I/O error is in the message once, and not repeated as its source.
        let e = CaptureMeta::read(&dir.path().join("nope.json")).unwrap_err();
        assert!(std::error::Error::source(&e).is_none());
        assert_eq!(e.to_string().matches("os error").count(), 1, "{e}");
    }
}
