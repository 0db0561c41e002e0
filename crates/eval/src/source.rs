//! Where an evaluated clip comes from: a preset rendered in memory (only the analysed frames,
//! nothing written to disk), or a simulator capture folder (`truth.json`, `masks/` and the
//! frames through the capture reader). Both give the same things: the truth, the scene, the
//! capture metadata and sensors, and the analysed frames with their label masks, so both are
//! scored by one path.
//!
//! A preset recorded as a video (`recording.codec` H.264 or H.265, with its dropped, repeated
//! or jittered frames) is not rendered in memory: it is written as a capture into a temporary
//! folder, encoded by the ffmpeg tool, and read back through the capture reader like any
//! video, so its scores measure the compression and the timing for real.

use crate::error::{EvalError, MaskError, TruthError};
use gallop_capture::frames::mask_path;
use gallop_capture::timing::TimingNotes;
use gallop_capture::truth::Truth;
use gallop_capture::{names, Capture, CaptureMeta, Frame, Pixels, Sensors};
use gallop_pipeline::analysed;
use gallop_sim::scene::VideoCodec;
use gallop_sim::{write_capture, Scene, SimError, Simulation, WriteOptions};
use image::GrayImage;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// An evaluated clip.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ClipSpec {
    /// A simulator preset rendered in memory.
    Preset {
        /// Preset name.
        name: String,
        /// Scene seed.
        seed: u64,
        /// Clip length in video frames (`None`: the preset's).
        frames: Option<usize>,
        /// Scene settings changed from the preset's, as `gallop simulate --set` takes them.
        #[serde(skip_serializing_if = "Vec::is_empty")]
        sets: Vec<String>,
    },
    /// A capture folder written by `gallop simulate` (with `truth.json`).
    Capture {
        /// The folder.
        dir: PathBuf,
    },
}

impl ClipSpec {
    /// A short name for tables: the preset (or folder) name.
    pub fn name(&self) -> String {
        match self {
            ClipSpec::Preset { name, .. } => name.clone(),
            ClipSpec::Capture { dir } => dir.display().to_string(),
        }
    }
}

impl std::fmt::Display for ClipSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClipSpec::Preset { name, seed, .. } => write!(f, "{name} (seed {seed})"),
            ClipSpec::Capture { dir } => write!(f, "{}", dir.display()),
        }
    }
}

/// Analysed frames with their label masks, in order.
pub type FrameStream<'a> =
    Box<dyn Iterator<Item = Result<(Frame, Option<GrayImage>), EvalError>> + 'a>;

enum Feed {
    Sim(Box<Simulation>),
    Disk { capture: Box<Capture>, masks: bool },
}

/// An opened clip: truth, scene, metadata, sensors, and a way to stream its frames.
pub struct OpenClip {
    /// What was opened.
    pub spec: ClipSpec,
    /// The exact answers.
    pub truth: Truth,
    /// The scene (from the preset, or read back from `truth.json`).
    pub scene: Scene,
    /// `capture.json`'s content.
    pub meta: CaptureMeta,
    /// The sensor log.
    pub sensors: Sensors,
    feed: Feed,
    /// What the video's timestamps and pictures said (filled as its frames are read).
    timing: TimingNotes,
    /// The temporary folder of a preset written as a video, removed with the clip.
    _written: Option<tempfile::TempDir>,
}

impl std::fmt::Debug for OpenClip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenClip")
            .field("spec", &self.spec)
            .finish()
    }
}

impl OpenClip {
    /// Opens a clip: builds the simulation (a preset) or reads and checks the capture folder.
    pub fn open(spec: &ClipSpec) -> Result<Self, EvalError> {
        match spec {
            ClipSpec::Preset {
                name,
                seed,
                frames,
                sets,
            } => {
                let scene = Scene::compose(Some(name), None, Some(*seed), *frames, sets)?;
                let sim = Simulation::new(&scene)?;
                if scene.recording.codec != VideoCodec::Png {
                    return Self::written(spec, scene, &sim);
                }
                Ok(OpenClip {
                    spec: spec.clone(),
                    truth: sim.truth(),
                    meta: sim.meta(),
                    sensors: Sensors::from_rows(&sim.sensor_rows()),
                    scene,
                    feed: Feed::Sim(Box::new(sim)),
                    timing: TimingNotes::default(),
                    _written: None,
                })
            }
            ClipSpec::Capture { dir } => {
                let capture = Capture::open(dir)?;
                let truth_path = dir.join(names::TRUTH);
                if !truth_path.is_file() {
                    return Err(TruthError::Missing { dir: dir.clone() }.into());
                }
                let truth = Truth::read(&truth_path)?;
                let scene =
                    Scene::from_value(truth.scene.clone(), &truth_path.display().to_string())?;
                if (truth.fps - capture.meta.fps).abs() > 1e-9 {
                    return Err(TruthError::FpsMismatch {
                        path: truth_path,
                        truth_fps: truth.fps,
                        capture_fps: capture.meta.fps,
                    }
                    .into());
                }
                if truth.frames.len() != truth.frame_count
                    || truth.frames.iter().enumerate().any(|(k, f)| f.index != k)
                {
                    return Err(TruthError::FrameList {
                        path: truth_path,
                        frame_count: truth.frame_count,
                    }
                    .into());
                }
                let masks = dir.join(names::MASKS).is_dir();
                Ok(OpenClip {
                    spec: spec.clone(),
                    meta: capture.meta.clone(),
                    sensors: capture.sensors.clone(),
                    truth,
                    scene,
                    feed: Feed::Disk {
                        capture: Box::new(capture),
                        masks,
                    },
                    timing: TimingNotes::default(),
                    _written: None,
                })
            }
        }
    }

    /// A preset recorded as a video: written with its masks into a temporary folder (the
    /// frames encoded by ffmpeg) and opened from there.
    fn written(spec: &ClipSpec, scene: Scene, sim: &Simulation) -> Result<Self, EvalError> {
        let dir = tempfile::Builder::new()
            .prefix("gallop-eval-")
            .tempdir()
            .map_err(|cause| SimError::Io {
                path: std::env::temp_dir(),
                cause,
            })?;
        let opts = WriteOptions {
            overwrite: true,
            ..WriteOptions::default()
        };
        write_capture(sim, dir.path(), &opts, &mut |_, _| {})?;
        let capture = Capture::open(dir.path())?;
        Ok(OpenClip {
            spec: spec.clone(),
            truth: sim.truth(),
            meta: capture.meta.clone(),
            sensors: capture.sensors.clone(),
            scene,
            feed: Feed::Disk {
                capture: Box::new(capture),
                masks: true,
            },
            timing: TimingNotes::default(),
            _written: Some(dir),
        })
    }

    /// The report's sentence on the video's frame timing (dropped, duplicated, irregular
    /// frames), once the frames have been read; `None` for clean timing and PNG frames.
    pub fn timing_warning(&self) -> Option<String> {
        self.timing.warning()
    }

    /// Whether label masks come with the frames (a capture written with `--no-masks` has
    /// none: mask scores are then not available, centreline and parameter scores are).
    pub fn has_masks(&self) -> bool {
        match &self.feed {
            Feed::Sim(_) => true,
            Feed::Disk { masks, .. } => *masks,
        }
    }

    /// Streams the frames analysed at `analysis_fps`, each with its label mask. A preset
    /// renders only those frames, one at a time.
    pub fn frames(&self, analysis_fps: f64) -> Result<FrameStream<'_>, EvalError> {
        let fps = self.meta.fps;
        let afps = analysis_fps.min(fps);
        match &self.feed {
            Feed::Sim(sim) => {
                let n = sim.frame_count();
                Ok(Box::new(
                    (0..n)
                        .filter(move |&i| analysed(i, fps, afps))
                        .map(move |i| {
                            let mut rgb = image::RgbImage::new(0, 0);
                            let mut labels = GrayImage::new(0, 0);
                            sim.render(i, &mut rgb, Some(&mut labels));
                            Ok((
                                Frame::new(i, sim.stamp_s(i), Pixels::Rgb8(rgb)),
                                Some(labels),
                            ))
                        }),
                ))
            }
            Feed::Disk { capture, masks } => {
                let source = capture
                    .frames()?
                    .timing_into(&self.timing)
                    .keep(move |i| analysed(i, fps, afps));
                let dir = capture.dir.clone();
                let masks = *masks;
                let frame_count = self.truth.frame_count;
                Ok(Box::new(source.map(move |f| {
                    let f = f?;
                    if f.index >= frame_count {
                        return Err(TruthError::FrameBeyond {
                            dir: dir.clone(),
                            index: f.index,
                            frame_count,
                        }
                        .into());
                    }
                    let labels = if masks {
                        Some(read_mask(&dir, f.index, (f.width(), f.height()))?)
                    } else {
                        None
                    };
                    Ok((f, labels))
                })))
            }
        }
    }
}

fn read_mask(dir: &Path, index: usize, size: (u32, u32)) -> Result<GrayImage, EvalError> {
    let path = mask_path(dir, index);
    let img = match image::open(&path) {
        Ok(img) => img,
        Err(error) => return Err(MaskError::Unreadable { path, error }.into()),
    };
    let img = match img {
        image::DynamicImage::ImageLuma8(m) => m,
        other => {
            return Err(MaskError::NotGrey {
                path,
                colour: other.color(),
            }
            .into())
        }
    };
    if img.dimensions() != size {
        return Err(MaskError::WrongSize {
            path,
            mask_px: img.dimensions(),
            frame_px: size,
        }
        .into());
    }
    Ok(img)
}
