//! Stage 2 of the pipeline: masks are made here.
//!
//! A [`Segmenter`] tracks **one** object (one conductor) through a video, as the paper runs one
//! SAM2 tracking instance per conductor (§3.4.2), each with its own memory. It is initialised
//! on a frame with point prompts (the output of line-centre adsorption, plus any negative
//! taps), then asked for a mask on every analysed frame. Backends are swappable: the
//! weight-free line tracker of this crate is the default, SAM2 (crate `gallop-sam2`) another.
//! A [`SegmenterFactory`] makes one instance per conductor; a backend whose per-frame work is
//! shared by all objects (SAM2's image encoder) shares it behind the factory, so that
//! per-object instances stay independent in their memory but do not repeat that work.
//!
//! Occlusion and crossing correction runs after any backend, on all conductors' masks of a
//! frame together ([`OcclusionStage`], the paper's `HoughCorrection`). The streaming core
//! (`gallop-pipeline`) runs the trackers, this stage and the contour fit for every frame.
//!
//! Modules: `line` (the default weight-free tracker, [`LineTracker`]), `memory` (its
//! streaming memory bank: the anchor frame and the last N frames), `hough` (the Canny + Hough
//! baseline of the paper's Table 3), `occlusion`, `log` (each conductor's presence history).
//! The thin-line operations they use (line measure, tracing, bundles, curve fits) are in
//! `gallop-imgproc`.

#![deny(missing_docs)]

mod hough;
mod line;
mod log;
mod memory;
mod occlusion;

pub use hough::{HoughConfig, HoughFactory, HoughSegmenter};
pub use line::{LineConfig, LineFactory, LineTracker};
pub use log::TrackLog;
pub use occlusion::{Corrected, OcclusionConfig, OcclusionReport, OcclusionStage};

use gallop_capture::Frame;
use image::GrayImage;

/// A point prompt in image pixels (sub-pixel, pixel-centre convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPrompt {
    /// Horizontal pixel coordinate.
    pub u_px: f64,
    /// Vertical pixel coordinate (down).
    pub v_px: f64,
    /// `true` for a positive point (on the object), `false` for a negative one.
    pub positive: bool,
}

/// What a backend says about one object on one frame.
#[derive(Debug, Clone)]
pub struct SegmentOutput {
    /// Binary mask of the object at frame resolution: 255 inside, 0 outside.
    pub mask: GrayImage,
    /// Confidence in the mask, 0..1 (SAM2: the predicted IoU; line tracker: its fit quality).
    pub confidence: f32,
    /// Whether the backend believes the object is visible in this frame at all (SAM2: object
    /// score > 0). A lost conductor has `present == false` and its mask is not to be used.
    pub present: bool,
}

impl SegmentOutput {
    /// An empty output for an object that is not visible.
    pub fn absent(width: u32, height: u32) -> Self {
        SegmentOutput {
            mask: GrayImage::new(width, height),
            confidence: 0.0,
            present: false,
        }
    }

    /// Number of mask pixels.
    pub fn area_px(&self) -> usize {
        self.mask.as_raw().iter().filter(|&&v| v != 0).count()
    }
}

/// Why a backend could not produce a mask.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// A prompt is not a finite point.
    #[error("{}prompt {prompt} is not a finite point ({u_px}, {v_px})", of(*conductor))]
    PromptNotFinite {
        /// The conductor (object id), when the backend knows it.
        conductor: Option<usize>,
        /// Index of the prompt among the ones given.
        prompt: usize,
        /// Column.
        u_px: f64,
        /// Row.
        v_px: f64,
    },
    /// A prompt lies outside the frame.
    #[error(
        "{}prompt {prompt} at ({u_px:.1}, {v_px:.1}) is outside the {width}x{height} frame",
        of(*conductor)
    )]
    PromptOutside {
        /// The conductor (object id), when the backend knows it.
        conductor: Option<usize>,
        /// Index of the prompt among the ones given.
        prompt: usize,
        /// Column.
        u_px: f64,
        /// Row.
        v_px: f64,
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// No positive prompt was given (at least one point on the object is needed).
    #[error("{}no positive prompt (at least one point on the conductor is needed)", of(*conductor))]
    NoPositivePrompt {
        /// The conductor (object id), when the backend knows it.
        conductor: Option<usize>,
    },
    /// The prompts did not lead to the conductor on the frame they were given on.
    #[error("conductor {conductor} on frame {frame}: {reason}")]
    NotFound {
        /// The conductor (object id).
        conductor: usize,
        /// Video frame index.
        frame: usize,
        /// What the backend saw instead.
        reason: String,
    },
    /// The backend's or a later stage's settings are invalid.
    #[error("{stage} settings: {message}")]
    Settings {
        /// Which settings (`line tracker`, `contour`).
        stage: &'static str,
        /// The setting at fault and why.
        message: String,
    },
    /// `init` was called on a tracker that is already running.
    #[error("init called twice on one tracker; use correct() for later prompts")]
    AlreadyInitialised,
    /// `track` or `correct` was called before `init`.
    #[error("the tracker was not initialised with a prompt")]
    NotInitialised,
    /// The frame does not match the one the tracker was initialised on (size).
    #[error("frame {index} is {got_w}x{got_h}, the tracker was initialised on {want_w}x{want_h}")]
    FrameSize {
        /// Frame index.
        index: usize,
        /// Frame width.
        got_w: u32,
        /// Frame height.
        got_h: u32,
        /// Expected width.
        want_w: u32,
        /// Expected height.
        want_h: u32,
    },
    /// The backend itself failed (model error, device error, ...).
    #[error("{backend}: {message}")]
    Backend {
        /// Backend name.
        backend: &'static str,
        /// What failed.
        message: String,
    },
}

/// Checks that `frame` has the size a tracker was initialised on (`size`; `None`: not
/// initialised yet). Every backend refuses such a frame the same way.
pub fn check_frame_size(size: Option<(u32, u32)>, frame: &Frame) -> Result<(), SegmentError> {
    let Some((w, h)) = size else {
        return Err(SegmentError::NotInitialised);
    };
    if (frame.width(), frame.height()) != (w, h) {
        return Err(SegmentError::FrameSize {
            index: frame.index,
            got_w: frame.width(),
            got_h: frame.height(),
            want_w: w,
            want_h: h,
        });
    }
    Ok(())
}

/// `conductor N: ` when the conductor is known.
fn of(conductor: Option<usize>) -> String {
    conductor.map_or(String::new(), |c| format!("conductor {c}: "))
}

/// A video-segmentation backend tracking one object.
pub trait Segmenter: Send {
    /// The backend's short name, as in `--segmenter` (`line`, `sam2`).
    fn name(&self) -> &'static str;

    /// Starts tracking on `frame` from point prompts (at least one positive). This frame is
    /// the global anchor of the tracker's memory.
    fn init(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<SegmentOutput, SegmentError>;

    /// Adds correction prompts on a later frame (it becomes a conditioning frame) and returns
    /// the corrected mask for that frame.
    fn correct(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<SegmentOutput, SegmentError>;

    /// Segments the next analysed frame from memory.
    fn track(&mut self, frame: &Frame) -> Result<SegmentOutput, SegmentError>;
}

/// Makes one [`Segmenter`] per tracked object.
pub trait SegmenterFactory {
    /// The backend's short name.
    fn name(&self) -> &'static str;

    /// A fresh tracker for object `object_id` (0-based, in click order).
    fn create(&self, object_id: usize) -> Result<Box<dyn Segmenter>, SegmentError>;
}
