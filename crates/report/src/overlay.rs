//! Masks and fitted centrelines drawn over a frame, so a person can check what was tracked.

use crate::plot::PALETTE;
use image::{GrayImage, Rgb, RgbImage};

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
                for (m, px) in mask.pixels().zip(out.pixels_mut()) {
                    if m.0[0] != 0 {
                        for (v, c) in px.0.iter_mut().zip(color) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
