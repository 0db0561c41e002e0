//! `gallop eval`: tracking and measurement scored against the simulator's truth, through the
//! same streaming core ([`crate::run::Run`]) that `gallop measure` uses: there is no second
//! pipeline. Clips come from two sources with one scoring path ([`source`]): presets rendered
//! in memory (only the analysed frames, nothing on disk; what the tables use) and simulator
//! capture folders (`truth.json`, `masks/`, frames through the capture reader).
//!
//! The operator is simulated from the truth ([`taps`]): one tap per phase conductor on
//! frame 0, moved off the true centreline along its normal by a seeded miss (uniform
//! 0..10 px by default) so adsorption is exercised; the laser conductor is the truth's
//! `laser_target`; phases in a vertical arrangement share the laser conductor's plane, and
//! phases side by side are given their true horizontal offset (a stated assumption, as a user
//! takes it from the line's drawings).
//!
//! Metric definitions ([`metrics`], [`score`]), per clip, run and tapped conductor; "visible"
//! means the truth mask holds at least [`score::MIN_VISIBLE_PX`] pixels of the conductor,
//! "tracked" that the run has it present with a fitted centreline:
//!
//! - **raw IoU / tolerant IoU**, **precision**, **recall** (raw and tolerant): per frame,
//!   the run's mask (after the occlusion stage; empty when not present) against the truth
//!   label mask; tolerant = a pixel is matched when a pixel of the other mask lies within 1 px
//!   (Chebyshev). Averaged over the frames where either mask has pixels (precision: frames
//!   with a predicted mask; recall: frames with truth pixels).
//! - **centreline distance**: mean perpendicular distance of the truth centreline's points
//!   (those within the fitted u range) from the fitted centreline, px, averaged over frames.
//! - **ID switches per 500 frames**: each frame the mask's identity is the truth label most
//!   of its pixels touch (within 1 px; ties go to its own); every change of identity counts,
//!   scaled to 500 video frames of clip.
//! - **static-edge jitter**: at 16 fixed columns over the central 80 % of the conductor's
//!   frame-0 extent, the signed offset fitted-minus-true v per frame; its temporal mean (a
//!   bias) is removed and the jitter is `sqrt(mean over columns of the temporal variance)`,
//!   px.
//! - **track success**: the conductor was tracked on every analysed frame it was visible.
//! - **recovery frames**: for each truth occlusion of the conductor, video frames from the
//!   first analysed frame after it ends to the first frame on which the tracker is tracked,
//!   within [`score::RECOVERED_DISTANCE_PX`] of the truth and covering
//!   [`score::RECOVERED_COVERAGE`] of its extent.
//! - **prompt accuracy**: share of seeded taps 0-20 px off (along the normal, at random
//!   places, 50 per conductor) whose P_center lies within 5 px of the true centreline.
//! - **parameter errors**: amplitude, frequency (per conductor) and minimum spacing (per
//!   adjacent phase pair) measured minus true, relative error, and whether the 95 % interval
//!   holds the truth.
//!
//! [`tables`] plans the clips and variants of Table 3 (methods), Table 4 (conditions), the
//! parameter table, the capture table and the ablation (Tables 7 and 8), runs them in
//! parallel ([`clip::eval_jobs`]) and prints them with the targets.

pub mod clip;
pub mod metrics;
pub mod score;
pub mod source;
pub mod tables;
pub mod taps;
#[cfg(test)]
mod tests;

pub use clip::{eval_clip, Backend, ClipEval, EvalOptions, MakeFactory, RunEval, Variant};
pub use source::ClipSpec;
pub use tables::{evaluate, EvalReport, EvalRequest, Plan};
pub use taps::TapError;

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The scene could not be built.
    #[error(transparent)]
    Sim(#[from] gallop_sim::SimError),
    /// The capture could not be read.
    #[error(transparent)]
    Capture(#[from] gallop_capture::CaptureError),
    /// The inputs do not fit together.
    #[error("{0}")]
    Invalid(String),
}
