//! One decoded video frame.

use image::{ImageBuffer, Luma, Rgb, RgbImage};
use std::borrow::Cow;
use std::sync::OnceLock;

/// A single-channel image of linear-in-code-value luma, 0.0 (black) to 1.0 (white).
pub type LumaImage = ImageBuffer<Luma<f32>, Vec<f32>>;

/// The pixels of a frame as decoded, keeping 16-bit precision when the camera has it.
#[derive(Debug, Clone)]
pub enum Pixels {
    /// 8-bit grey.
    Gray8(ImageBuffer<Luma<u8>, Vec<u8>>),
    /// 16-bit grey.
    Gray16(ImageBuffer<Luma<u16>, Vec<u16>>),
    /// 8-bit RGB.
    Rgb8(RgbImage),
    /// 16-bit RGB.
    Rgb16(ImageBuffer<Rgb<u16>, Vec<u16>>),
}

impl Pixels {
    /// Width and height in pixels.
    pub fn dimensions(&self) -> (u32, u32) {
        match self {
            Pixels::Gray8(i) => i.dimensions(),
            Pixels::Gray16(i) => i.dimensions(),
            Pixels::Rgb8(i) => i.dimensions(),
            Pixels::Rgb16(i) => i.dimensions(),
        }
    }

    /// From any image the `image` crate decodes; other layouts are converted to 8-bit RGB.
    pub fn from_dynamic(img: image::DynamicImage) -> Self {
        use image::DynamicImage as D;
        match img {
            D::ImageLuma8(i) => Pixels::Gray8(i),
            D::ImageLuma16(i) => Pixels::Gray16(i),
            D::ImageRgb8(i) => Pixels::Rgb8(i),
            D::ImageRgb16(i) => Pixels::Rgb16(i),
            D::ImageLumaA16(_) => Pixels::Gray16(img.into_luma16()),
            D::ImageRgba16(_) => Pixels::Rgb16(img.into_rgb16()),
            D::ImageLumaA8(_) => Pixels::Gray8(img.into_luma8()),
            other => Pixels::Rgb8(other.into_rgb8()),
        }
    }
}

/// One frame of a capture, with its place in the video and its time.
///
/// Its luma plane (what the line tracker and the contour stage read) is computed once, on
/// first use, and shared by every conductor's tracker.
#[derive(Debug)]
pub struct Frame {
    /// Index of the frame in the source video (at the capture's native fps).
    pub index: usize,
    /// Time from the first frame, seconds.
    pub t_s: f64,
    pixels: Pixels,
    luma: OnceLock<LumaImage>,
}

// Rec. 709 luma weights, applied to the code values as a camera's Y channel is.
const LUMA_WEIGHTS: [f32; 3] = [0.2126, 0.7152, 0.0722];

impl Frame {
    /// A frame from decoded pixels.
    pub fn new(index: usize, t_s: f64, pixels: Pixels) -> Self {
        Frame {
            index,
            t_s,
            pixels,
            luma: OnceLock::new(),
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.pixels.dimensions().0
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.pixels.dimensions().1
    }

    /// The decoded pixels.
    pub fn pixels(&self) -> &Pixels {
        &self.pixels
    }

    /// Luma in 0..1, computed on first call.
    pub fn luma(&self) -> &LumaImage {
        self.luma.get_or_init(|| {
            let (w, h) = self.pixels.dimensions();
            let n = w as usize * h as usize;
            let mut data = vec![0f32; n];
            // 8-bit input goes through per-channel lookup tables: this runs once per frame for
            // every conductor's benefit, and table lookups measured ~1.5x faster than the
            // multiply-adds (which do not vectorise over interleaved RGB without AVX).
            match &self.pixels {
                Pixels::Gray8(i) => {
                    let lut: [f32; 256] = std::array::from_fn(|v| v as f32 / 255.0);
                    for (o, &v) in data.iter_mut().zip(i.as_raw()) {
                        *o = lut[v as usize];
                    }
                }
                Pixels::Gray16(i) => {
                    for (o, &v) in data.iter_mut().zip(i.as_raw()) {
                        *o = v as f32 * (1.0 / 65535.0);
                    }
                }
                Pixels::Rgb8(i) => {
                    let lut: [[f32; 256]; 3] = std::array::from_fn(|c| {
                        std::array::from_fn(|v| LUMA_WEIGHTS[c] * v as f32 / 255.0)
                    });
                    for (o, p) in data.iter_mut().zip(i.as_raw().chunks_exact(3)) {
                        *o = lut[0][p[0] as usize] + lut[1][p[1] as usize] + lut[2][p[2] as usize];
                    }
                }
                Pixels::Rgb16(i) => {
                    let k = LUMA_WEIGHTS.map(|c| c / 65535.0);
                    for (o, p) in data.iter_mut().zip(i.as_raw().chunks_exact(3)) {
                        *o = k[0] * p[0] as f32 + k[1] * p[1] as f32 + k[2] * p[2] as f32;
                    }
                }
            }
            LumaImage::from_raw(w, h, data).expect("buffer size matches dimensions")
        })
    }

    /// The frame as 8-bit RGB (for SAM2's input and for overlays); borrowed when it already is.
    pub fn rgb8(&self) -> Cow<'_, RgbImage> {
        match &self.pixels {
            Pixels::Rgb8(i) => Cow::Borrowed(i),
            Pixels::Gray8(i) => Cow::Owned(image::DynamicImage::ImageLuma8(i.clone()).into_rgb8()),
            Pixels::Gray16(i) => {
                Cow::Owned(image::DynamicImage::ImageLuma16(i.clone()).into_rgb8())
            }
            Pixels::Rgb16(i) => Cow::Owned(image::DynamicImage::ImageRgb16(i.clone()).into_rgb8()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_of_each_layout_agrees() {
        let rgb8 = RgbImage::from_pixel(4, 2, Rgb([255, 255, 255]));
        let g16 = ImageBuffer::from_pixel(4, 2, Luma([32768u16]));
        let white = Frame::new(0, 0.0, Pixels::Rgb8(rgb8));
        let grey = Frame::new(1, 0.04, Pixels::Gray16(g16));
        assert!((white.luma().get_pixel(3, 1).0[0] - 1.0).abs() < 1e-6);
        assert!((grey.luma().get_pixel(0, 0).0[0] - 0.5).abs() < 1e-4);
        assert_eq!(grey.rgb8().get_pixel(0, 0).0[0], 128);
        assert_eq!((white.width(), white.height()), (4, 2));
    }
}
