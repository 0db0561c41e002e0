//! The streaming core: a frame/sensor source -> a `Segmenter` per conductor -> contours ->
//! geometry -> signal -> sinks. `gallop measure`, `gallop demo`, `gallop eval` and the
//! benchmarks all run through it; there is no second pipeline (scoring against the
//! simulator's truth lives in gallop-eval, which drives this core).
//!
//! - [`Run`] (module `run`): one measurement fed frame by frame; one frame's path from the
//!   taps to centrelines is followed there, stage by stage ([`TrackSession`] holds stages 2-3
//!   for all conductors), and [`Run::finish`] runs stage 4;
//! - [`measure_capture`]: drives a `Run` from a capture folder into [`FrameSink`]s;
//! - `checks`: the tracking stage's self-checks (centreline on a line, conductor-like, pairs
//!   apart), added to each value's quality when the run finishes;
//! - [`OverlaySink`] and [`report_of`]: what sees each frame's result as it happens, and the
//!   step from a run's outcome to `report.json`.
#![deny(missing_docs)]

mod checks;
mod history;
mod run;
mod sinks;
mod stabilise;
mod window;

pub use gallop_geometry::{Stabilisation, StabilisationStatus};
pub use run::{
    analysed, measure_capture, measure_capture_timed, prompts_for, ConductorFrame, FrameResult,
    FrameSink, Outcome, PipelineError, Run, RunConfig, RunTiming, SessionConfig, StageTiming, Taps,
    TrackSession, Tracking, Window, DEFAULT_ANALYSIS_FPS,
};
pub use sinks::{report_of, FirstFrameSink, OverlaySink, OverlayStats};
pub use stabilise::StabiliseConfig;
