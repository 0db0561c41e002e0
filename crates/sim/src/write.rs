//! Writing a simulated capture folder.
//!
//! ```text
//! DIR/capture.json   fps, intrinsics, span azimuth (when the scene reveals it)
//! DIR/sensors.csv    laser at its rate, gimbal at its rate, empty cells elsewhere
//! DIR/frames/NNNNNN.png   8-bit RGB (or grey) frames, or
//! DIR/video.mp4           the frames encoded by the ffmpeg tool (`recording.codec`), with the
//!                         recording's timestamps (see `encode`)
//! DIR/masks/NNNNNN.png    8-bit label masks, pixel = conductor id + 1
//! DIR/truth.json     the scene and the exact answers (written last: its presence means done)
//! ```
//!
//! Frames are rendered and encoded a few at a time in parallel; each frame depends only on
//! the scene and its index, so the bytes are the same whatever the thread count.

use crate::{SimError, Simulation};
use gallop_capture::{frames, names, Sensors};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, GrayImage, ImageEncoder, RgbImage};
use rayon::prelude::*;
use std::path::Path;

/// How to write a capture.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteOptions {
    /// Allow writing into a folder that is not empty (the capture's own files are replaced,
    /// other files are left alone).
    pub overwrite: bool,
    /// Write the label masks (`masks/`).
    pub masks: bool,
    /// Write the frames as 8-bit grey instead of RGB (a third of the disk space).
    pub grey: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            overwrite: false,
            masks: true,
            grey: false,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |cause| SimError::Io {
        path: path.to_path_buf(),
        cause,
    }
}

/// Encodes an image as PNG with fast compression: noisy frames barely compress at higher
/// levels, and encoding would then cost more than rendering.
fn write_png(
    path: &Path,
    bytes: &[u8],
    w: u32,
    h: u32,
    colour: ExtendedColorType,
) -> Result<(), SimError> {
    let file = std::fs::File::create(path).map_err(io(path))?;
    let writer = std::io::BufWriter::new(file);
    PngEncoder::new_with_quality(writer, CompressionType::Fast, FilterType::Adaptive)
        .write_image(bytes, w, h, colour)
        .map_err(|e| SimError::Io {
            path: path.to_path_buf(),
            cause: std::io::Error::other(e),
        })
}

/// Writes the capture of `sim` into `dir` (created if missing). `progress(done, total)` is
/// called after each batch of frames.
pub fn write_capture(
    sim: &Simulation,
    dir: &Path,
    opts: &WriteOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(), SimError> {
    if dir.exists() {
        if !dir.is_dir() {
            return Err(SimError::Io {
                path: dir.to_path_buf(),
                cause: std::io::Error::other("exists and is not a folder"),
            });
        }
        let non_empty = std::fs::read_dir(dir).map_err(io(dir))?.next().is_some();
        if non_empty && !opts.overwrite {
            return Err(SimError::NotEmpty {
                path: dir.to_path_buf(),
            });
        }
        // Remove the previous capture's own files, so no stale frame of a longer clip remains.
        for name in [names::FRAMES, names::MASKS] {
            let p = dir.join(name);
            if p.is_dir() {
                std::fs::remove_dir_all(&p).map_err(io(&p))?;
            }
        }
        for name in [names::META, names::SENSORS, names::TRUTH, names::VIDEO] {
            let p = dir.join(name);
            if p.is_file() {
                std::fs::remove_file(&p).map_err(io(&p))?;
            }
        }
    }
    std::fs::create_dir_all(dir.join(names::FRAMES)).map_err(io(dir))?;
    if opts.masks {
        std::fs::create_dir_all(dir.join(names::MASKS)).map_err(io(dir))?;
    }
    sim.meta().write(&dir.join(names::META))?;
    Sensors::write(&dir.join(names::SENSORS), &sim.sensor_rows())?;

    let n = sim.frame_count();
    // Build the static layers once, before the parallel batches share them.
    sim.static_layers();
    let batch = (2 * rayon::current_num_threads()).max(2);
    let mut done = 0;
    progress(0, n);
    while done < n {
        let end = (done + batch).min(n);
        (done..end)
            .into_par_iter()
            .map(|i| -> Result<(), SimError> {
                let mut rgb = RgbImage::new(1, 1);
                let mut labels = GrayImage::new(1, 1);
                sim.render(i, &mut rgb, opts.masks.then_some(&mut labels));
                let (w, h) = rgb.dimensions();
                let path = frames::frame_path(dir, i);
                if opts.grey {
                    let grey = image::DynamicImage::ImageRgb8(rgb).into_luma8();
                    write_png(&path, grey.as_raw(), w, h, ExtendedColorType::L8)?;
                } else {
                    write_png(&path, rgb.as_raw(), w, h, ExtendedColorType::Rgb8)?;
                }
                if opts.masks {
                    write_png(
                        &frames::mask_path(dir, i),
                        labels.as_raw(),
                        w,
                        h,
                        ExtendedColorType::L8,
                    )?;
                }
                Ok(())
            })
            .collect::<Result<Vec<()>, SimError>>()?;
        done = end;
        progress(done, n);
    }
    crate::encode::encode_video(dir, &sim.scene().recording, sim.scene().fps, sim.timing())?;
    sim.truth().write(&dir.join(names::TRUTH))?;
    Ok(())
}
