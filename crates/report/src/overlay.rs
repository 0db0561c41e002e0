//! Masks and fitted centrelines drawn over a frame, so a person can check what was tracked,
//! and the JPEG files they are kept in.

use crate::plot::PALETTE;
use crate::ReportError;
use image::{GrayImage, Rgb, RgbImage};
use std::path::Path;

/// JPEG quality of overlay files: about 100 KB per 1280x720 frame (a PNG was 1.4 MB), with the
/// tints and lines plain to see.
pub const JPEG_QUALITY: u8 = 85;

/// What to draw for one conductor on one frame.
#[derive(Debug, Clone, Copy)]
pub struct OverlayItem<'a> {
    /// Conductor number in click order (picks the colour).
    pub conductor: usize,
    /// Its mask (255 inside), if any.
    pub mask: Option<&'a GrayImage>,
    /// Its fitted centreline in pixels, if any.
    pub centreline_px: Option<&'a [[f64; 2]]>,
    /// Whether the tracker reported it lost on this frame.
    pub lost: bool,
}

/// Draws masks (tinted) and centrelines (solid) over a copy of `frame`.
///
/// Masks are tinted rather than filled so the conductor's own pixels stay visible under them;
/// a lost conductor gets a marker in the top-left corner instead of an invented line.
pub fn draw(frame: &RgbImage, items: &[OverlayItem<'_>]) -> RgbImage {
    let mut out = frame.clone();
    for item in items {
        let (r, g, b) = PALETTE[item.conductor % PALETTE.len()];
        let color = [r, g, b];
        if let Some(mask) = item.mask {
            if mask.dimensions() == out.dimensions() {
                // Over the raw buffers: masks are mostly empty, and the pixel iterators cost
                // more than the test.
                for (&m, px) in mask.as_raw().iter().zip(out.chunks_exact_mut(3)) {
                    if m != 0 {
                        for (v, c) in px.iter_mut().zip(color) {
                            *v = ((*v as u16 + 2 * c as u16) / 3) as u8;
                        }
                    }
                }
            }
        }
        if let Some(line) = item.centreline_px {
            for w in line.windows(2) {
                imageproc::drawing::draw_line_segment_mut(
                    &mut out,
                    (w[0][0] as f32, w[0][1] as f32),
                    (w[1][0] as f32, w[1][1] as f32),
                    Rgb(color),
                );
            }
        }
        if item.lost {
            let x0 = 8 + 24 * item.conductor as i32;
            let rect = imageproc::rect::Rect::at(x0, 8).of_size(16, 16);
            imageproc::drawing::draw_hollow_rect_mut(&mut out, rect, Rgb(color));
            imageproc::drawing::draw_line_segment_mut(
                &mut out,
                (x0 as f32, 8.0),
                (x0 as f32 + 15.0, 23.0),
                Rgb(color),
            );
        }
    }
    out
}

/// Draws a polyline (a detected conductor's centreline) of `color`, `thick_px` wide (1 or
/// more: drawn as parallel one-pixel lines, so it stands out on a busy frame).
pub fn draw_polyline(img: &mut RgbImage, line: &[[f64; 2]], color: [u8; 3], thick_px: u32) {
    for k in 0..thick_px.max(1) {
        let dv = k as f32 - (thick_px.max(1) - 1) as f32 / 2.0;
        for w in line.windows(2) {
            imageproc::drawing::draw_line_segment_mut(
                img,
                (w[0][0] as f32, w[0][1] as f32 + dv),
                (w[1][0] as f32, w[1][1] as f32 + dv),
                Rgb(color),
            );
        }
    }
}

/// Draws a hollow square of `half_px` around `p` (a tap point).
pub fn draw_marker(img: &mut RgbImage, p: [f64; 2], color: [u8; 3], half_px: i32) {
    let (x, y) = (p[0].round() as i32, p[1].round() as i32);
    let side = (2 * half_px + 1).max(1) as u32;
    for k in 0..2 {
        let rect = imageproc::rect::Rect::at(x - half_px - k, y - half_px - k)
            .of_size(side + 2 * k as u32, side + 2 * k as u32);
        imageproc::drawing::draw_hollow_rect_mut(img, rect, Rgb(color));
    }
}

/// Writes `img` to `path` as a JPEG of `quality` (1-100).
pub fn write_jpeg(img: &RgbImage, path: &Path, quality: u8) -> Result<(), ReportError> {
    let (w, h) = img.dimensions();
    let (Ok(w16), Ok(h16)) = (u16::try_from(w), u16::try_from(h)) else {
        return Err(ReportError::write(
            path,
            format!("{w}x{h} is larger than a JPEG can hold (65535 px a side)"),
        ));
    };
    // Into memory first, so a failed write is reported rather than lost in a buffer's drop.
    let mut bytes = Vec::with_capacity(w as usize * h as usize / 8);
    jpeg_encoder::Encoder::new(&mut bytes, quality)
        .encode(img.as_raw(), w16, h16, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| ReportError::write(path, e))?;
    std::fs::write(path, &bytes).map_err(|e| ReportError::write(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_jpeg_file_or_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("o.jpg");
        let img = RgbImage::from_fn(64, 32, |x, _| Rgb([200, (x * 4) as u8, 40]));
        write_jpeg(&img, &path, JPEG_QUALITY).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..2], &[0xFF, 0xD8], "a JPEG start-of-image marker");
        let e = write_jpeg(&img, &dir.path().join("no/such/dir.jpg"), 85).unwrap_err();
        assert!(e.to_string().contains("dir.jpg"), "{e}");
    }

    #[test]
    fn draws_mask_tint_and_line() {
        let frame = RgbImage::from_pixel(40, 20, Rgb([200, 200, 200]));
        let mut mask = GrayImage::new(40, 20);
        mask.put_pixel(5, 5, image::Luma([255]));
        let line = [[0.0, 15.0], [39.0, 15.0]];
        let out = draw(
            &frame,
            &[OverlayItem {
                conductor: 0,
                mask: Some(&mask),
                centreline_px: Some(&line),
                lost: false,
            }],
        );
        assert_ne!(out.get_pixel(5, 5), frame.get_pixel(5, 5));
        let (r, g, b) = PALETTE[0];
        assert_eq!(out.get_pixel(20, 15).0, [r, g, b]);
        assert_eq!(out.get_pixel(20, 2), frame.get_pixel(20, 2));
    }
}
