//! `gallop monitor`: live measurement of a span, through the same streaming core as
//! `gallop measure`.
//!
//! - [`feed`]: the [`LiveSource`] trait and the [`Feed`] that reads a source on its own
//!   thread, dropping (and counting) frames when the monitor falls behind a live source;
//! - [`sources`]: a capture folder (stored, or still being written) and anything the ffmpeg
//!   tool opens (`rtsp://`, `http://`, a V4L2 device, a video file), reconnecting;
//! - [`sensors`]: live gimbal and laser readings (a followed `sensors.csv`, lines over UDP or
//!   TCP, a stored log released as time passes);
//! - [`monitor`]: the loop: frames into one `gallop_pipeline::Run`, a rolling estimate every
//!   `every_s` over the last `window_s` (stage 4 on a worker thread, as `measure` runs it),
//!   alarms, and frames older than the window forgotten so memory stays flat;
//! - [`alarm`]: alarms with hysteresis and hold time.
#![deny(missing_docs)]

pub mod alarm;
pub mod feed;
pub mod monitor;
pub mod sensors;
pub mod sources;

pub use alarm::{AlarmConfig, AlarmEdge, AlarmEvent, AlarmKind, Alarms, Reading};
pub use feed::{Feed, FeedStats, LiveSource, Next, Paced, SourceError, SourceStats};
pub use monitor::{
    DisplacementChunk, Estimate, Monitor, MonitorConfig, MonitorSink, MonitorSummary, Note,
};
