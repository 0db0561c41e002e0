//! Thin-line image primitives that several stages share, one operation per module (as
//! kornia-rs's imgproc is laid out). A conductor in gallop's images is a thin, long, dark or
//! bright curve running across the frame; stage 1 (adsorbing a tap), stage 2 (the line
//! tracker, the occlusion stage) and stage 3 (the contour fit) all measure, follow and fit such
//! curves, so the operations live here once and the stage crates depend downward on them:
//!
//! - [`ridge`]: the oriented multi-width line measure ([`ridge::LineMeasure`]), the detrended
//!   bar response of one column ([`ridge::column_response`]) and the frame's pixel noise;
//! - [`trace`]: following a line column by column from a seed ([`trace::Follower`]), with its
//!   look (width, contrast, noise) measured first ([`trace::look_at`]);
//! - [`bundle`]: the sub-conductors of a bundle across a line, and its centre;
//! - [`adsorb`]: line-centre adsorption, a point moved onto the centre of the nearest line
//!   (the paper's §3.3);
//! - [`columns`]: a binary mask as runs per column, with 8-connected components;
//! - [`curve`]: smooth `v = f(u)` fits (Chebyshev polynomial or penalised cubic spline) with
//!   robust reweighting;
//! - [`polyline`]: a point's distance from a polyline, its row at a column, whether two are
//!   one line;
//! - [`register`]: a frame registered to a reference under a small camera rotation (the
//!   stabilisation's measurement of tripod shake on the static background);
//! - [`stats`]: the median and MAD-based spreads;
//! - `synth` (feature `test-util`): small synthetic scenes for tests.
#![deny(missing_docs)]

pub mod adsorb;
pub mod bundle;
pub mod columns;
pub mod curve;
pub mod polyline;
pub mod register;
pub mod ridge;
pub mod stats;
pub mod support;
#[cfg(any(test, feature = "test-util"))]
pub mod synth;
pub mod trace;

pub use gallop_capture::LumaImage;

/// A setting outside its valid range: which one (as the settings file names it), the value it
/// had and the rule it breaks, so that a caller can point at the field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value} ({rule})")]
pub struct InvalidSetting {
    /// The setting's name, e.g. `contour.groups`.
    pub field: &'static str,
    /// The value it had, as written.
    pub value: String,
    /// What it must be.
    pub rule: &'static str,
}

impl InvalidSetting {
    /// `field = value (rule)`.
    pub fn new(field: &'static str, value: impl std::fmt::Display, rule: &'static str) -> Self {
        InvalidSetting {
            field,
            value: value.to_string(),
            rule,
        }
    }
}
