//! The crate's error type: one variant per failure a caller could handle differently.

use std::path::PathBuf;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum Sam2Error {
    /// A config is invalid or not an official-format config (the message names the key).
    #[error("config: {0}")]
    Config(String),
    /// A preset name that is not one of the official sizes.
    #[error("config: unknown preset {name:?}; expected one of {expected:?}")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The names there are (`config::PRESET_NAMES`).
        expected: &'static [&'static str],
    },
    /// A file could not be read (config, prompts, checkpoint).
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {}: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A checkpoint is unreadable, truncated, or not a SAM2 checkpoint.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong (names the key).
        message: String,
    },
    /// A readable checkpoint whose keys or shapes are not those of the config's model (another
    /// size or variant: pass its config).
    #[error("checkpoint {path}: {}", mismatch_summary(problems))]
    CheckpointMismatch {
        /// The file.
        path: String,
        /// Every missing, unexpected or wrongly shaped key, one line each.
        problems: Vec<String>,
    },
    /// Bad input data (frames, prompts).
    #[error("input: {0}")]
    Input(String),
    /// An object was tracked before it was prompted: a conditioning frame must come first.
    #[error("input: frame {frame_idx}: the object has no prompt yet")]
    NoPrompt {
        /// The frame asked for.
        frame_idx: usize,
    },
    /// A streaming tracker was asked for a frame before the latest one it saw (it keeps no
    /// memory to go back with: make a new tracker).
    #[error(
        "input: frame {frame_idx} is behind the tracker (at frame {latest}); a streaming tracker only goes forward"
    )]
    FrameBehind {
        /// The frame asked for.
        frame_idx: usize,
        /// The latest frame the tracker saw.
        latest: usize,
    },
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
}

// At most 12 problems, then how many more.
fn mismatch_summary(problems: &[String]) -> String {
    let n = problems.len();
    let shown: Vec<&str> = problems.iter().take(12).map(String::as_str).collect();
    let more = if n > shown.len() {
        format!("; and {} more", n - shown.len())
    } else {
        String::new()
    };
    format!(
        "does not match the config ({n} problem{}): {}{more}",
        if n == 1 { "" } else { "s" },
        shown.join("; ")
    )
}

/// Result with [`Sam2Error`].
pub type Result<T> = std::result::Result<T, Sam2Error>;
