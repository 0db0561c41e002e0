//! The `sam2` backend of gallop's [`Segmenter`] trait: one shared model and per-frame image
//! encoding, one [`ObjectTracker`] per conductor (the paper runs one SAM2 tracking instance per
//! conductor, §3.4.2, each with its own memory).
//!
//! Input preprocessing follows the official predictor (`load_video_frames`): the RGB frame is
//! resized to `image_size x image_size` with a bicubic filter (PIL's default for `resize`;
//! the `image` crate's Catmull-Rom is the same a = -0.5 kernel), scaled to 0..1, normalised
//! with the ImageNet mean/std. Prompts are scaled by `image_size / width` and
//! `image_size / height` like `add_new_points_or_box(normalize_coords=True)`. Output masks are
//! the low-resolution logits resized bilinearly to the frame (as `_get_orig_video_res_output`)
//! and thresholded at 0; `present` is the object score > 0, `confidence` the IoU head.

use crate::config::Sam2Config;
use crate::cpu::interpolate::{resize_slice, Mode};
use crate::error::{Result, Sam2Error};
use crate::load::{default_device, Checkpoint};
use crate::modeling::sam2_base::{FrameFeatures, PointInputs, Sam2Base};
use crate::sam2_video_predictor::{FrameResult, ObjectTracker, TrackerOptions};
use candle_core::{Device, Tensor};
use gallop_capture::Frame;
use gallop_segment::{PointPrompt, SegmentError, SegmentOutput, Segmenter, SegmenterFactory};
use image::GrayImage;
use std::path::Path;
use std::sync::{Arc, Mutex};

const IMG_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMG_STD: [f32; 3] = [0.229, 0.224, 0.225];

// Frames whose features are kept: every conductor asks for the same frame in turn, so one is
// enough; two covers a correction on the previous frame.
const FEATURE_CACHE_FRAMES: usize = 2;

/// (frame index, frame size, features).
type CachedFeatures = (usize, (u32, u32), Arc<FrameFeatures>);

struct Shared {
    model: Arc<Sam2Base>,
    opts: TrackerOptions,
    cache: Mutex<Vec<CachedFeatures>>,
}

/// Makes per-conductor SAM2 trackers sharing one model and one image encoding per frame.
#[derive(Clone)]
pub struct Sam2Factory {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for Sam2Factory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sam2Factory")
            .field("image_size", &self.shared.model.cfg.image_size)
            .finish()
    }
}

fn backend_err(e: impl std::fmt::Display) -> SegmentError {
    SegmentError::Backend {
        backend: "sam2",
        message: e.to_string(),
    }
}

impl Sam2Factory {
    /// Loads a checkpoint (`.pt` or `.safetensors`) for `config`, checking every key and
    /// shape first. For an official checkpoint use
    /// `Sam2Config::preset("tiny")?.with_video_postprocessing()` (or the matching size), which
    /// is how `build_sam2_video_predictor` runs it, or [`Sam2Factory::from_official_checkpoint`].
    pub fn from_checkpoint(path: &Path, config: &Sam2Config) -> Result<Self> {
        let ck = Checkpoint::open(path)?;
        let model = Sam2Base::from_checkpoint(config, &ck, &default_device())?;
        Ok(Self::from_model(Arc::new(model), TrackerOptions::default()))
    }

    /// Loads an official sam2.1 checkpoint, recognising its size (tiny/small/base_plus/large)
    /// from its key shapes, with the official video-predictor post-processing.
    pub fn from_official_checkpoint(path: &Path) -> Result<Self> {
        let ck = Checkpoint::open(path)?;
        let cfg = detect_preset(&ck)?.with_video_postprocessing();
        let model = Sam2Base::from_checkpoint(&cfg, &ck, &default_device())?;
        Ok(Self::from_model(Arc::new(model), TrackerOptions::default()))
    }

    /// Wraps an already built model. Corrections become conditioning frames (the `Segmenter`
    /// contract) unless `opts.correction_as_cond` says otherwise.
    pub fn from_model(model: Arc<Sam2Base>, mut opts: TrackerOptions) -> Self {
        if opts.correction_as_cond.is_none() {
            opts.correction_as_cond = Some(true);
        }
        Sam2Factory {
            shared: Arc::new(Shared {
                model,
                opts,
                cache: Mutex::new(Vec::new()),
            }),
        }
    }

    /// The model.
    pub fn model(&self) -> &Arc<Sam2Base> {
        &self.shared.model
    }

    /// The normalised `[1, 3, S, S]` input of a frame (official preprocessing).
    pub fn preprocess(&self, frame: &Frame) -> Result<Tensor> {
        preprocess(
            frame,
            self.shared.model.cfg.image_size,
            self.shared.model.device(),
        )
    }

    /// The image features of `frame`, computed once and shared by every tracker.
    pub fn features(&self, frame: &Frame) -> Result<Arc<FrameFeatures>> {
        let size = (frame.width(), frame.height());
        {
            let cache = self
                .shared
                .cache
                .lock()
                .map_err(|_| Sam2Error::Input("feature cache lock poisoned".into()))?;
            if let Some((_, _, f)) = cache
                .iter()
                .find(|(i, s, _)| *i == frame.index && *s == size)
            {
                return Ok(f.clone());
            }
        }
        let img = self.preprocess(frame)?;
        let feats = Arc::new(self.shared.model.forward_image(&img)?);
        let mut cache = self
            .shared
            .cache
            .lock()
            .map_err(|_| Sam2Error::Input("feature cache lock poisoned".into()))?;
        cache.retain(|(i, s, _)| !(*i == frame.index && *s == size));
        cache.push((frame.index, size, feats.clone()));
        while cache.len() > FEATURE_CACHE_FRAMES {
            cache.remove(0);
        }
        Ok(feats)
    }

    /// A tracker for one object (the typed form of [`SegmenterFactory::create`]).
    pub fn tracker(&self) -> Result<Sam2Segmenter> {
        Ok(Sam2Segmenter {
            factory: self.clone(),
            tracker: ObjectTracker::new(self.shared.model.clone(), self.shared.opts.clone())?,
            size: None,
            last_frame: None,
        })
    }
}

/// Which official size a checkpoint is, from the trunk's width and depth.
pub fn detect_preset(ck: &Checkpoint) -> Result<Sam2Config> {
    let shapes = ck.shapes();
    let width = shapes
        .get("image_encoder.trunk.patch_embed.proj.weight")
        .map(|s| s[0]);
    let depth = shapes
        .keys()
        .filter(|k| k.starts_with("image_encoder.trunk.blocks.") && k.ends_with(".norm1.weight"))
        .count();
    let name = match (width, depth) {
        (Some(96), 12) => "tiny",
        (Some(96), 16) => "small",
        (Some(112), 24) => "base_plus",
        (Some(144), 48) => "large",
        _ => {
            return Err(Sam2Error::Checkpoint {
                path: ck.path().display().to_string(),
                message: format!(
                    "not an official sam2.1 size (trunk width {width:?}, {depth} blocks); pass its config"
                ),
            })
        }
    };
    Sam2Config::preset(name)
}

/// The official preprocessing of a frame to a normalised `[1, 3, S, S]` tensor.
pub fn preprocess(frame: &Frame, image_size: usize, dev: &Device) -> Result<Tensor> {
    let rgb = frame.rgb8();
    let s = image_size as u32;
    let resized = if rgb.dimensions() == (s, s) {
        rgb.into_owned()
    } else {
        image::imageops::resize(rgb.as_ref(), s, s, image::imageops::FilterType::CatmullRom)
    };
    let n = image_size * image_size;
    let mut data = vec![0f32; 3 * n];
    for (i, p) in resized.pixels().enumerate() {
        for c in 0..3 {
            data[c * n + i] = (p.0[c] as f32 / 255.0 - IMG_MEAN[c]) / IMG_STD[c];
        }
    }
    Ok(Tensor::from_vec(data, (1, 3, image_size, image_size), dev)?)
}

/// One conductor's SAM2 tracker behind the [`Segmenter`] trait.
pub struct Sam2Segmenter {
    factory: Sam2Factory,
    tracker: ObjectTracker,
    size: Option<(u32, u32)>,
    last_frame: Option<usize>,
}

impl Sam2Segmenter {
    fn check_frame(&self, frame: &Frame) -> std::result::Result<(), SegmentError> {
        gallop_segment::check_frame_size(self.size, frame)
    }

    fn points(
        &self,
        frame: &Frame,
        prompts: &[PointPrompt],
        need_positive: bool,
    ) -> std::result::Result<PointInputs, SegmentError> {
        if prompts.is_empty() {
            return Err(SegmentError::NoPositivePrompt { conductor: None });
        }
        if need_positive && !prompts.iter().any(|p| p.positive) {
            return Err(SegmentError::NoPositivePrompt { conductor: None });
        }
        let (w, h) = (frame.width() as f64, frame.height() as f64);
        let s = self.factory.shared.model.cfg.image_size as f64;
        let mut coords = Vec::with_capacity(prompts.len());
        let mut labels = Vec::with_capacity(prompts.len());
        for (i, p) in prompts.iter().enumerate() {
            if !(p.u_px.is_finite() && p.v_px.is_finite()) {
                return Err(SegmentError::PromptNotFinite {
                    conductor: None,
                    prompt: i,
                    u_px: p.u_px,
                    v_px: p.v_px,
                });
            }
            if p.u_px < -0.5 || p.v_px < -0.5 || p.u_px > w - 0.5 || p.v_px > h - 0.5 {
                return Err(SegmentError::PromptOutside {
                    conductor: None,
                    prompt: i,
                    u_px: p.u_px,
                    v_px: p.v_px,
                    width: frame.width(),
                    height: frame.height(),
                });
            }
            coords.push([(p.u_px / w * s) as f32, (p.v_px / h * s) as f32]);
            labels.push(if p.positive { 1 } else { 0 });
        }
        Ok(PointInputs { coords, labels })
    }

    fn output(
        &self,
        frame: &Frame,
        r: &FrameResult,
    ) -> std::result::Result<SegmentOutput, SegmentError> {
        let (w, h) = (frame.width(), frame.height());
        if r.object_score_logits <= 0.0 {
            return Ok(SegmentOutput::absent(w, h));
        }
        let (_, _, lh, lw) = r.pred_masks.dims4().map_err(backend_err)?;
        let low = r
            .pred_masks
            .flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(backend_err)?;
        let up = resize_slice(&low, 1, (lh, lw), (h as usize, w as usize), Mode::Bilinear);
        let raw: Vec<u8> = up.iter().map(|&v| if v > 0.0 { 255 } else { 0 }).collect();
        let mask = GrayImage::from_raw(w, h, raw).ok_or_else(|| backend_err("mask buffer size"))?;
        Ok(SegmentOutput {
            mask,
            confidence: r.iou.clamp(0.0, 1.0),
            present: true,
        })
    }
}

impl Segmenter for Sam2Segmenter {
    fn name(&self) -> &'static str {
        "sam2"
    }

    fn init(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> std::result::Result<SegmentOutput, SegmentError> {
        if self.size.is_some() {
            return Err(SegmentError::AlreadyInitialised);
        }
        self.size = Some((frame.width(), frame.height()));
        let pts = self.points(frame, prompts, true)?;
        let feats = self.factory.features(frame).map_err(backend_err)?;
        self.tracker
            .add_points(frame.index, &feats, pts)
            .map_err(backend_err)?;
        // The prompted frame is also "tracked" (the official propagation starts on it).
        let r = self
            .tracker
            .track(frame.index, &feats)
            .map_err(backend_err)?;
        self.last_frame = Some(frame.index);
        self.output(frame, &r)
    }

    fn correct(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> std::result::Result<SegmentOutput, SegmentError> {
        self.check_frame(frame)?;
        let pts = self.points(frame, prompts, false)?;
        let feats = self.factory.features(frame).map_err(backend_err)?;
        // Correct the tracked mask of this frame (track it first if it is new).
        if self.last_frame != Some(frame.index) {
            self.tracker
                .track(frame.index, &feats)
                .map_err(backend_err)?;
            self.last_frame = Some(frame.index);
        }
        let r = self
            .tracker
            .add_points(frame.index, &feats, pts)
            .map_err(backend_err)?;
        self.output(frame, &r)
    }

    fn track(&mut self, frame: &Frame) -> std::result::Result<SegmentOutput, SegmentError> {
        self.check_frame(frame)?;
        let feats = self.factory.features(frame).map_err(backend_err)?;
        let r = self
            .tracker
            .track(frame.index, &feats)
            .map_err(backend_err)?;
        self.last_frame = Some(frame.index);
        self.output(frame, &r)
    }
}

impl SegmenterFactory for Sam2Factory {
    fn name(&self) -> &'static str {
        "sam2"
    }

    fn create(&self, _object_id: usize) -> std::result::Result<Box<dyn Segmenter>, SegmentError> {
        Ok(Box::new(self.tracker().map_err(backend_err)?))
    }
}
