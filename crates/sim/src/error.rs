//! The simulator's error type.

use gallop_capture::CaptureError;
use std::path::PathBuf;

/// Anything that stops a simulation; every variant names the parameter, key or file at fault.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scene parameter has an impossible value (the scene cannot be built).
    #[error("scene parameter `{field}` = {value}: {message}")]
    Invalid {
        /// Dotted path of the parameter in the scene (`conductors.1.sag_m`), as `--set` takes it.
        field: String,
        /// The offending value, as text.
        value: String,
        /// What is wrong and what would be right.
        message: String,
    },
    /// No preset has this name.
    #[error("unknown preset `{name}`; the presets are: {known}")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// A `key=value` override cannot be applied.
    #[error("override `{key}`: {message}")]
    Override {
        /// The dotted key as given.
        key: String,
        /// Why it cannot be applied.
        message: String,
    },
    /// A scene (file or merged tree) does not have the scene's shape.
    #[error("{source_name}: {message}")]
    SceneFormat {
        /// Where the scene came from (a file path or "scene").
        source_name: String,
        /// serde's description, naming the field.
        message: String,
    },
    /// Writing the capture failed.
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// A file or folder could not be read or written.
    // Not `source`: thiserror would chain it, and `{:#}` would print the OS error twice.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        cause: std::io::Error,
    },
    /// The ffmpeg tool could not encode the frames into `video.mp4`.
    #[error("{}: cannot encode the video with ffmpeg: {message}", path.display())]
    Encode {
        /// The video file being written.
        path: PathBuf,
        /// What ffmpeg said, or why it could not be started.
        message: String,
    },
    /// The output folder is not empty and overwriting was not allowed.
    #[error("{} is not empty; choose an empty folder or allow overwriting (--force)", path.display())]
    NotEmpty {
        /// The folder.
        path: PathBuf,
    },
}

impl SimError {
    /// An [`SimError::Invalid`] for `field` holding `value`.
    pub fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        message: impl Into<String>,
    ) -> Self {
        SimError::Invalid {
            field: field.into(),
            value: value.to_string(),
            message: message.into(),
        }
    }
}
