//! The streaming core: a frame/sensor source -> a `Segmenter` per conductor -> contours ->
//! geometry -> signal -> sinks. `gallop measure`, `gallop demo`, `gallop eval` and the
//! benchmarks all run through it; there is no second pipeline.
//!
//! - [`run`]: a measurement fed frame by frame ([`run::Run`]), and [`run::measure_capture`]
//!   which drives it from a capture folder into [`run::FrameSink`]s.
//! - [`session`]: stages 2 and 3 for all conductors of one frame (trackers, occlusion and
//!   crossing correction, contour fits); it lives in gallop-segment, where the trackers and
//!   the occlusion stage are, and is re-exported here as part of the core.
//! - [`sinks`]: what sees each frame's result as it happens (overlay frames) and the report.
//! - [`eval`]: `gallop eval`, the same [`run::Run`] scored against the simulator's truth.

pub mod eval;
pub mod run;
pub mod sinks;
pub use gallop_segment::session;

pub use run::{
    analysed, measure_capture, measure_capture_timed, FrameSink, Outcome, PipelineError, Run,
    RunConfig, RunTiming, Taps, Tracking, DEFAULT_ANALYSIS_FPS,
};
pub use session::{
    prompts_for, ConductorFrame, FrameResult, SessionConfig, StageTiming, TrackSession,
};
pub use sinks::{report_of, OverlaySink, OverlayStats};
