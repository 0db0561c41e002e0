//! Why an evaluation could not run, by kind: a caller can tell a bad request (fix the
//! arguments) from a clip whose truth or masks cannot be used (fix or rewrite the capture).

use gallop_capture::names;
use std::path::PathBuf;

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The scene could not be built.
    #[error(transparent)]
    Sim(#[from] gallop_sim::SimError),
    /// The capture could not be read.
    #[error(transparent)]
    Capture(#[from] gallop_capture::CaptureError),
    /// The request cannot be planned.
    #[error(transparent)]
    Request(#[from] RequestError),
    /// A clip's truth is missing or disagrees with its capture.
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// A label mask cannot be used.
    #[error(transparent)]
    Mask(#[from] MaskError),
    /// A clip was given no variant to run.
    #[error("no variant to run")]
    NoVariant,
    /// The variants of one clip analyse at different rates (a clip is read once, at one rate).
    #[error("variant `{variant}` analyses at {analysis_fps} fps, the others at {others_fps}: one clip is read at one rate")]
    MixedAnalysisRates {
        /// The first variant that differs.
        variant: String,
        /// Its analysis rate, frames/s.
        analysis_fps: f64,
        /// The first variant's rate, frames/s.
        others_fps: f64,
    },
    /// The detector refused the clip's frames.
    #[error("detection: {0}")]
    Detect(String),
    /// The conductor the laser is aimed at is not a phase the operator could tap on frame 0.
    #[error("the laser conductor {conductor} is not a phase in view on frame 0: nothing to range")]
    LaserNotInView {
        /// Scene conductor id of the laser target.
        conductor: usize,
    },
}

/// A request setting that cannot be planned (each names the command-line flag it comes from).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// An empty preset list.
    #[error("--presets is empty")]
    NoPresets,
    /// A preset the simulator does not know.
    #[error("unknown preset `{name}`; presets are: {}", known.join(", "))]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The simulator's presets.
        known: Vec<&'static str>,
    },
    /// Zero seeds.
    #[error("--seeds must be at least 1")]
    NoSeeds,
    /// A clip too short to track.
    #[error("--frames {frames}: a clip needs at least 2 frames")]
    TooFewFrames {
        /// The length asked for, video frames.
        frames: usize,
    },
    /// A tap miss that is negative or not a number.
    #[error("tap miss {px} px must be a number >= 0")]
    BadTapMiss {
        /// The miss asked for, px.
        px: f64,
    },
    /// Capture folders given to a table that runs only the simulator's presets.
    #[error("{option} runs the simulator's presets only (it draws each seed's own scene) and cannot score capture folders such as {first}; score captures with `gallop eval CAPTURE...` without {option}, or pick presets with --presets")]
    CapturesNotScored {
        /// The option (`--intervals`, `--ablation`).
        option: &'static str,
        /// The first capture folder given.
        first: String,
    },
}

/// A clip's truth is missing or does not fit its capture.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TruthError {
    /// A capture folder without `truth.json` (not written by the simulator).
    #[error("{}: no {} (gallop eval scores simulator captures; write one with `gallop simulate`)", dir.display(), names::TRUTH)]
    Missing {
        /// The capture folder.
        dir: PathBuf,
    },
    /// `truth.json` and `capture.json` disagree on the frame rate.
    #[error("{}: fps = {truth_fps} but capture.json says {capture_fps}", path.display())]
    FpsMismatch {
        /// `truth.json`.
        path: PathBuf,
        /// Its frame rate.
        truth_fps: f64,
        /// `capture.json`'s.
        capture_fps: f64,
    },
    /// The truth's frame list is not `0, 1, ..., frame_count - 1`.
    #[error("{}: frames must hold frame_count = {frame_count} entries indexed 0, 1, ...", path.display())]
    FrameList {
        /// `truth.json`.
        path: PathBuf,
        /// Its `frame_count`.
        frame_count: usize,
    },
    /// The capture has a frame the truth does not cover.
    #[error("{}: frame {index} is beyond truth.json's frame_count = {frame_count}", dir.display())]
    FrameBeyond {
        /// The capture folder.
        dir: PathBuf,
        /// The frame's index.
        index: usize,
        /// The truth's `frame_count`.
        frame_count: usize,
    },
    /// A truth without frames (nothing to tap).
    #[error("truth has no frames")]
    NoFrames,
    /// An analysed frame the truth has no entry for.
    #[error("truth has no frame {index}")]
    NoFrame {
        /// The frame's index.
        index: usize,
    },
    /// The truth and its scene list different conductors.
    #[error("truth lists {truth} conductors but its scene {scene}")]
    ConductorCount {
        /// Conductors in the truth.
        truth: usize,
        /// Conductors in its scene.
        scene: usize,
    },
}

/// A label mask that cannot be scored against.
#[derive(Debug, thiserror::Error)]
pub enum MaskError {
    /// The file could not be read or decoded.
    #[error("{}: cannot read the label mask: {error}", path.display())]
    Unreadable {
        /// The mask file.
        path: PathBuf,
        /// What the decoder said (in the message, not chained: it is the whole story).
        error: image::ImageError,
    },
    /// Not 8-bit grey.
    #[error("{}: a label mask is 8-bit grey (pixel = conductor id + 1), this one is {colour:?}", path.display())]
    NotGrey {
        /// The mask file.
        path: PathBuf,
        /// Its colour type.
        colour: image::ColorType,
    },
    /// A mask file of another size than the frames.
    #[error("{}: {}x{} but the frames are {}x{}", path.display(), mask_px.0, mask_px.1, frame_px.0, frame_px.1)]
    WrongSize {
        /// The mask file.
        path: PathBuf,
        /// Its width and height.
        mask_px: (u32, u32),
        /// The frames' width and height.
        frame_px: (u32, u32),
    },
    /// A mask of another size than its frame.
    #[error("frame {index}: label mask {}x{} but frame {}x{}", mask_px.0, mask_px.1, frame_px.0, frame_px.1)]
    FrameSize {
        /// The frame's index.
        index: usize,
        /// The mask's width and height.
        mask_px: (u32, u32),
        /// The frame's width and height.
        frame_px: (u32, u32),
    },
}
