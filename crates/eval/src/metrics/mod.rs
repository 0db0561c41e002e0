//! The metric definitions, one copy for `gallop eval`, the segment tracker's tests and the
//! development examples, on plain masks, polylines and flags so each can be checked on tiny
//! hand-made inputs.
//!
//! - [`LabelPixels`] + [`score_mask`] (or [`mask_score`] for a one-off): raw and
//!   1-px-tolerant IoU, precision and recall of one predicted mask against one truth label,
//!   and how many of the predicted pixels touch each truth label (for identity). A ratio with
//!   an empty denominator is `None` (undefined), not 1;
//! - [`centreline_distance_px`]: mean perpendicular distance of the truth centreline from the
//!   fitted one;
//! - [`JitterAccumulator`]: static-edge jitter, the temporal spread of the signed
//!   fitted-minus-truth offset at fixed image columns;
//! - [`IdentityCounter`]: ID switches;
//! - [`RecoveryCounter`]: frames to recover after an occlusion ends.
//!
//! Why a tolerant IoU: conductors under 3 px wide make raw pixel IoU a measure of +-1 px
//! quantisation, not of tracking (a one-pixel trace shifted by one row scores 0). As the
//! boundary F-measure does, a predicted pixel counts as matched when a truth pixel lies within
//! `tol_px` of it (Chebyshev distance, i.e. in its (2 tol + 1)^2 window), and a truth pixel
//! when a predicted one does. With `tol_px = 0` every tolerant score equals its raw one.

mod counters;
mod line;
mod mask;
#[cfg(test)]
mod tests;

pub use counters::{IdentityCounter, JitterAccumulator, RecoveryCounter};
pub use line::{centreline_distance_px, sorted_by_u, v_at};
pub use mask::{mask_score, score_mask, LabelPixels, MaskScore};
