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
//! [`Capture::open`] reads and checks the metadata and the sensors up front, so a bad file is
//! reported before any frame is processed; frames are streamed one at a time by a
//! [`frames::FrameSource`], never held all at once.

pub mod frame;
pub mod frames;
pub mod meta;
pub mod sensors;
pub mod truth;

pub use frame::{Frame, LumaImage, Pixels};
pub use meta::CaptureMeta;
pub use sensors::{SensorReading, SensorTrack, Sensors};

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
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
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
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        CaptureError::Io {
            path: path.to_path_buf(),
            source,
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
}

impl Capture {
    /// Opens a capture folder, reading and checking `capture.json` and `sensors.csv`.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, CaptureError> {
        let dir = dir.as_ref().to_path_buf();
        if !dir.is_dir() {
            return Err(CaptureError::invalid(
                &dir,
                None,
                "not a capture folder (it does not exist or is not a directory)",
            ));
        }
        let meta = CaptureMeta::read(&dir.join(names::META))?;
        let sensors = Sensors::read(&dir.join(names::SENSORS))?;
        Ok(Capture { dir, meta, sensors })
    }

    /// Opens the frame stream (`frames/` or `video.mp4`).
    pub fn frames(&self) -> Result<frames::FrameSource, CaptureError> {
        frames::FrameSource::open(&self.dir, &self.meta)
    }
}
