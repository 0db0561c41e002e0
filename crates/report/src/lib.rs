//! Where results leave gallop: `report.json`, `displacement.csv`, the amplitude and spectrum
//! plots, `report.html` (one self-contained page of it all), and overlays of masks and fitted
//! centrelines on the frames.
//!
//! Plotting goes through [`plot`], which embeds its own font (DejaVu Sans) so charts render on
//! a machine without fontconfig or system fonts.

pub mod html;
pub mod overlay;
pub mod plot;
pub mod report;

/// Why a report file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Writing a file failed.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
}

impl ReportError {
    pub(crate) fn write(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        ReportError::Write {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}
