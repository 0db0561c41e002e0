//! Everything gallop scores against the simulator's truth, out of the streaming core: `gallop
//! eval`'s tables, the `gallop bench accuracy` and `gallop bench track` benchmarks, the one
//! simulated operator that taps simulated scenes, and the one set of metric definitions.
//!
//! **`gallop eval`** ([`evaluate`]) runs tracking and measurement through the same streaming
//! core ([`gallop_pipeline::Run`]) that `gallop measure` uses: there is no second pipeline.
//! Clips come from two sources with one scoring path ([`ClipSpec`], [`OpenClip`]): presets
//! rendered in memory (only the analysed frames, nothing on disk; what the tables use) and
//! simulator capture folders (`truth.json`, `masks/`, frames through the capture reader).
//! Frames are analysed by the core's rule ([`gallop_pipeline::analysed`]).
//!
//! The operator is simulated from the truth ([`Operator`]): for `gallop eval`, one tap per
//! phase conductor on frame 0, moved off the true centreline along its normal by a seeded miss
//! (uniform 0..10 px by default) so adsorption is exercised; the laser conductor is the
//! truth's `laser_target`; phases in a vertical arrangement share the laser conductor's
//! plane, and phases side by side are given their true horizontal offset (a stated
//! assumption, as a user takes it from the line's drawings). `gallop demo` and the benches tap
//! through the same operator, each with its own placement.
//!
//! Metric definitions ([`metrics`], [`RunScorer`]), per clip, run and tapped conductor;
//! "visible" means the truth mask holds at least [`MIN_VISIBLE_PX`] pixels of the conductor,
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
//!   within [`RECOVERED_DISTANCE_PX`] of the truth and covering [`RECOVERED_COVERAGE`] of its
//!   extent.
//! - **prompt accuracy**: share of seeded taps 0-20 px off (along the normal, at random
//!   places, 50 per conductor) whose P_center lies within 5 px of the true centreline
//!   ([`prompt_accuracy`]).
//! - **parameter errors**: amplitude, frequency (per conductor) and minimum spacing (per
//!   adjacent phase pair) measured minus true, relative error, and whether the 95 % interval
//!   holds the truth.
//!
//! [`Plan`] plans the clips and variants of Table 3 (methods), Table 4 (conditions), the
//! parameter table, the capture table and the ablation (Tables 7 and 8); [`eval_jobs`] runs
//! them in parallel; [`EvalReport`] holds the tables with the targets and prints them
//! ([`EvalReport::to_text`]).
//!
//! **Detection** ([`detect`], `gallop eval --detect`): the automatic detector of issue 16 on
//! every preset's frame 0 and first motion frames, scored against the true centrelines: phases
//! found and missed, false conductors, labels, names out of order, time.
//!
//! **Trust** ([`trust`], `gallop eval --trust`): nominal and misused captures (taps on trees or
//! in the wrong order, logs in the wrong unit, a wrong azimuth, partial sensors) measured as
//! `gallop measure` measures them, every value classed ok-and-right, ok-and-wrong (the defect)
//! or flagged.
//!
//! **Benchmarks**: [`accuracy`] (`gallop bench accuracy`: pixels to metres on truth
//! centrelines), [`throughput`] (`gallop bench track`: stages 2-3 frame by frame, and memory),
//! and the measuring tools they share ([`perf`]: process CPU time, memory, quantiles, and the
//! simulator's rendering speed for `gallop bench render`).

pub mod accuracy;
mod assemble;
mod clip;
pub mod detect;
mod error;
pub mod metrics;
mod operator;
mod options;
pub mod perf;
mod plan;
mod prompt;
mod score;
mod source;
mod tables;
#[cfg(test)]
mod tests;
mod text;
pub mod throughput;
pub mod trust;

pub use assemble::evaluate;
pub use clip::{
    eval_clip, eval_clip_observed, eval_jobs, Backend, ClipEval, ClipJob, EvalProgress,
    MakeFactory, Progress, RunEval, Variant,
};
pub use error::{EvalError, MaskError, RequestError, TruthError};
pub use operator::{
    distance_to_polyline, taps_from_truth, unit, Operator, OperatorTaps, Sighting, TapError,
    TapPlace, Tapped,
};
pub use options::EvalOptions;
pub use plan::{
    ablation_variants, EvalRequest, Plan, ABLATION_PRESETS, CONDITIONS, DEFAULT_TAP_MISS_PX,
    METHOD_PRESETS, PARAM_PRESETS,
};
pub use prompt::{prompt_accuracy, PromptAccuracy, PromptBand, PromptMiss};
pub use score::{
    ConductorEval, PairEval, ParamError, RunScorer, JITTER_COLUMNS, MIN_VISIBLE_PX,
    RECOVERED_COVERAGE, RECOVERED_DISTANCE_PX,
};
pub use source::{ClipSpec, FrameStream, OpenClip};
pub use tables::{
    AblationBlock, AblationRow, ConditionRow, EvalReport, MethodRow, MethodsBlock, ParamRow,
    PromptRow, TargetCheck,
};
