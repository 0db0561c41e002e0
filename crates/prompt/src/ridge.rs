//! Thin-structure responses: how much a pixel looks like the middle of a thin dark (or
//! bright) line.
//!
//! Two detectors serve two needs:
//! - [`LineMeasure`], a multi-scale Hessian line measure over a small 2D window. It needs no
//!   prior on direction or width, so adsorption (§3.3) uses it around the operator's tap. A
//!   line has one large second derivative across it and ~0 along it; a blob (a snow flake, a
//!   dark spot) has two, and is suppressed by subtracting the smaller eigenvalue. Each scale's
//!   response is divided by its own robust noise level, so scales compare as signal-to-noise.
//! - [`column_response`], a bar detector along one image column: for a dark line, the darker
//!   of the two flanking strips' mean luma minus the bar's mean, via a prefix sum so a whole
//!   search window costs O(rows). Taking the flank that
//!   looks *least* like background rejects a step edge (one flank equals the bar) and the
//!   gradient of the sky. Tracking (a band around the predicted conductor, column by column)
//!   runs on it because it reads each pixel once and walks memory in order.

use gallop_capture::LumaImage;
use image::{ImageBuffer, Luma};

/// Whether the conductor is darker or brighter than what lies behind it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// Darker than the background (a conductor against the sky, the usual case).
    Dark,
    /// Brighter than the background (lit or iced, against dark clouds, trees or night sky).
    Bright,
}

impl Polarity {
    /// +1 for dark, -1 for bright: the sign that makes the line's contrast positive when
    /// multiplied with (background - line).
    pub fn sign(self) -> f32 {
        match self {
            Polarity::Dark => 1.0,
            Polarity::Bright => -1.0,
        }
    }
}

/// A bar detector across a line: `inner` rows each side of the centre row form the bar, then
/// `gap` rows skipped (the blurred flank), then `side` rows of background on each side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bar {
    /// Half height of the bar, rows (0 = one row).
    pub half_inner: u32,
    /// Rows skipped between bar and flanks.
    pub gap: u32,
    /// Rows in each flank.
    pub side: u32,
}

impl Bar {
    /// The bar matched to a conductor whose vertical extent (across the column) is
    /// `width_px`: the bar covers its core, the gap its blurred edge.
    pub fn for_width(width_px: f64) -> Bar {
        let w = if width_px.is_finite() {
            width_px.clamp(0.0, 24.0)
        } else {
            1.0
        };
        let half_inner = ((w - 1.0) / 2.0).round().max(0.0) as u32;
        Bar {
            half_inner,
            gap: 1 + (w / 6.0).floor() as u32,
            side: 2 + (w / 4.0).ceil() as u32,
        }
    }

    /// Rows from the centre to the outer edge of a flank.
    pub fn reach(&self) -> u32 {
        self.half_inner + self.gap + self.side
    }
}

/// The bar response of column `u` at rows `lo..=hi` (inclusive; rows outside the image read
/// the nearest edge row). `scratch` is reused between calls to avoid allocation. Positive
/// values mean "line of this polarity here", in luma units (the line's contrast).
#[allow(clippy::too_many_arguments)]
pub fn column_response(
    luma: &LumaImage,
    u: u32,
    lo: i64,
    hi: i64,
    bar: Bar,
    polarity: Polarity,
    scratch: &mut Vec<f32>,
    out: &mut Vec<f32>,
) {
    out.clear();
    if hi < lo || u >= luma.width() {
        return;
    }
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let raw = luma.as_raw();
    let reach = bar.reach() as i64;
    let (a, b) = (lo - reach, hi + reach);
    // Prefix sums over rows a..=b of this column: prefix[k] = sum of rows a..a+k-1.
    scratch.clear();
    scratch.push(0.0);
    let mut acc = 0.0f32;
    for v in a..=b {
        let vv = v.clamp(0, h - 1);
        acc += raw[(vv * w + u as i64) as usize];
        scratch.push(acc);
    }
    let sum = |from: i64, to: i64| -> f32 {
        // rows from..=to, relative to a
        scratch[(to - a + 1) as usize] - scratch[(from - a) as usize]
    };
    let hi_ = bar.half_inner as i64;
    let g = bar.gap as i64;
    let s = bar.side as i64;
    let n_in = (2 * hi_ + 1) as f32;
    let n_side = s as f32;
    for c in lo..=hi {
        let inner = sum(c - hi_, c + hi_) / n_in;
        let above = sum(c - hi_ - g - s, c - hi_ - g - 1) / n_side;
        let below = sum(c + hi_ + g + 1, c + hi_ + g + s) / n_side;
        let r = match polarity {
            Polarity::Dark => above.min(below) - inner,
            Polarity::Bright => inner - above.max(below),
        };
        out.push(r);
    }
}

/// A multi-scale Hessian line measure over a window of the frame.
#[derive(Debug, Clone)]
pub struct LineMeasure {
    /// Window origin in the frame (column, row of the window's pixel 0, 0).
    pub origin: [i64; 2],
    /// Window size.
    pub size: [u32; 2],
    /// Line strength as signal-to-noise (max over scales), per polarity: `[dark, bright]`.
    pub snr: [Vec<f32>; 2],
    /// The scale (Gaussian sigma, px) that gave the maximum, per polarity.
    pub scale: [Vec<f32>; 2],
    /// Direction of the line (angle of its tangent from +u, radians, in (-pi/2, pi/2]).
    pub angle: [Vec<f32>; 2],
}

impl LineMeasure {
    /// Computes the measure over the window of `luma` centred at `centre` with the given
    /// half size, at the Gaussian scales `scales_px`.
    pub fn compute(luma: &LumaImage, centre: [f64; 2], half_px: u32, scales_px: &[f32]) -> Self {
        let (fw, fh) = (luma.width() as i64, luma.height() as i64);
        let cu = centre[0].round() as i64;
        let cv = centre[1].round() as i64;
        let x0 = (cu - half_px as i64).max(0);
        let y0 = (cv - half_px as i64).max(0);
        let x1 = (cu + half_px as i64).min(fw - 1);
        let y1 = (cv + half_px as i64).min(fh - 1);
        let ww = (x1 - x0 + 1).max(1) as u32;
        let wh = (y1 - y0 + 1).max(1) as u32;
        let mut win: ImageBuffer<Luma<f32>, Vec<f32>> = ImageBuffer::new(ww, wh);
        for y in 0..wh {
            for x in 0..ww {
                let p = luma.get_pixel((x0 + x as i64) as u32, (y0 + y as i64) as u32);
                win.put_pixel(x, y, *p);
            }
        }
        let n = (ww * wh) as usize;
        let mut snr = [vec![0.0f32; n], vec![0.0f32; n]];
        let mut scale = [vec![0.0f32; n], vec![0.0f32; n]];
        let mut angle = [vec![0.0f32; n], vec![0.0f32; n]];
        let mut signed = vec![0.0f32; n];
        for &sigma in scales_px {
            let blurred = if sigma > 0.0 {
                imageproc::filter::gaussian_blur_f32(&win, sigma)
            } else {
                win.clone()
            };
            let at = |x: i64, y: i64| -> f32 {
                let x = x.clamp(0, ww as i64 - 1) as u32;
                let y = y.clamp(0, wh as i64 - 1) as u32;
                blurred.get_pixel(x, y).0[0]
            };
            // Lindeberg's normalisation for ridges (gamma = 3/4 on second derivatives) makes
            // lines of different widths peak at a scale proportional to their width.
            let norm = sigma.max(0.5).powf(1.5);
            let mut eig = vec![(0.0f32, 0.0f32, 0.0f32); n];
            for y in 0..wh as i64 {
                for x in 0..ww as i64 {
                    let c = at(x, y);
                    let dxx = at(x + 1, y) - 2.0 * c + at(x - 1, y);
                    let dyy = at(x, y + 1) - 2.0 * c + at(x, y - 1);
                    let dxy = 0.25
                        * (at(x + 1, y + 1) - at(x + 1, y - 1) - at(x - 1, y + 1)
                            + at(x - 1, y - 1));
                    let tr = dxx + dyy;
                    let disc = ((dxx - dyy) * (dxx - dyy) + 4.0 * dxy * dxy).sqrt();
                    let l_max = 0.5 * (tr + disc);
                    let l_min = 0.5 * (tr - disc);
                    // Eigenvector of l_max (the direction across the line); the tangent is
                    // perpendicular to it.
                    let across = 0.5 * (2.0 * dxy).atan2(dxx - dyy);
                    eig[(y * ww as i64 + x) as usize] = (l_max * norm, l_min * norm, across);
                }
            }
            for (pol, sgn) in [(0usize, 1.0f32), (1usize, -1.0f32)] {
                // Dark line: large positive curvature across, small along; bright: mirrored.
                for (k, &(l_max, l_min, _)) in eig.iter().enumerate() {
                    let (big, small) = if sgn > 0.0 {
                        (l_max, l_min)
                    } else {
                        (-l_min, -l_max)
                    };
                    signed[k] = big - small.abs();
                }
                let noise = robust_spread(&signed).max(1e-6);
                for (k, &(l_max, l_min, across)) in eig.iter().enumerate() {
                    let z = signed[k] / noise;
                    if z > snr[pol][k] {
                        snr[pol][k] = z;
                        scale[pol][k] = sigma;
                        // The across direction of a bright line is l_min's eigenvector.
                        let across_dir = if sgn > 0.0 || l_max.abs() >= l_min.abs() {
                            across
                        } else {
                            across + std::f32::consts::FRAC_PI_2
                        };
                        let mut t = across_dir + std::f32::consts::FRAC_PI_2;
                        while t > std::f32::consts::FRAC_PI_2 {
                            t -= std::f32::consts::PI;
                        }
                        while t <= -std::f32::consts::FRAC_PI_2 {
                            t += std::f32::consts::PI;
                        }
                        angle[pol][k] = t;
                    }
                }
            }
        }
        // The flanks of a strong dark line look like two weak bright lines (the second
        // derivative of a blurred dip changes sign at one sigma), and vice versa; such ghosts
        // reach at most 0.45 of the true line's strength. A response much weaker than the
        // opposite polarity's within a few pixels is such a ghost and is dropped.
        let reach = (2.0 * scales_px.iter().cloned().fold(0.0, f32::max)).ceil() as usize + 1;
        let near_max = [
            max_filter(&snr[0], ww as usize, wh as usize, reach),
            max_filter(&snr[1], ww as usize, wh as usize, reach),
        ];
        for pol in 0..2 {
            for k in 0..n {
                if snr[pol][k] < GHOST_RATIO * near_max[1 - pol][k] {
                    snr[pol][k] = 0.0;
                }
            }
        }
        LineMeasure {
            origin: [x0, y0],
            size: [ww, wh],
            snr,
            scale,
            angle,
        }
    }

    /// Index of frame pixel `(u, v)` in the window, if inside.
    pub fn index(&self, u: i64, v: i64) -> Option<usize> {
        let x = u - self.origin[0];
        let y = v - self.origin[1];
        (x >= 0 && y >= 0 && x < self.size[0] as i64 && y < self.size[1] as i64)
            .then(|| (y * self.size[0] as i64 + x) as usize)
    }

    /// Frame pixel of window index `k`.
    pub fn pixel(&self, k: usize) -> [i64; 2] {
        let w = self.size[0] as usize;
        [
            self.origin[0] + (k % w) as i64,
            self.origin[1] + (k / w) as i64,
        ]
    }

    /// Bilinear sample of a polarity's SNR map at a sub-pixel frame position (0 outside).
    pub fn snr_at(&self, pol: usize, u: f64, v: f64) -> f64 {
        let x = u - self.origin[0] as f64;
        let y = v - self.origin[1] as f64;
        let (w, h) = (self.size[0] as i64, self.size[1] as i64);
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let get = |xx: i64, yy: i64| -> f64 {
            if xx < 0 || yy < 0 || xx >= w || yy >= h {
                0.0
            } else {
                self.snr[pol][(yy * w + xx) as usize] as f64
            }
        };
        get(x0, y0) * (1.0 - fx) * (1.0 - fy)
            + get(x0 + 1, y0) * fx * (1.0 - fy)
            + get(x0, y0 + 1) * (1.0 - fx) * fy
            + get(x0 + 1, y0 + 1) * fx * fy
    }
}

/// A response below this fraction of the opposite polarity's nearby maximum is a ghost.
const GHOST_RATIO: f32 = 0.6;

/// Square max filter of half size `r` (separable: rows, then columns).
fn max_filter(x: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut tmp = vec![0.0f32; x.len()];
    for y in 0..h {
        for cx in 0..w {
            let (a, b) = (cx.saturating_sub(r), (cx + r).min(w - 1));
            tmp[y * w + cx] = x[y * w + a..=y * w + b].iter().cloned().fold(0.0, f32::max);
        }
    }
    let mut out = vec![0.0f32; x.len()];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for cx in 0..w {
            out[y * w + cx] = (a..=b).map(|yy| tmp[yy * w + cx]).fold(0.0, f32::max);
        }
    }
    out
}

/// 1.4826 x MAD of a sample (the Gaussian sigma of its bulk).
pub fn robust_spread(x: &[f32]) -> f32 {
    if x.len() < 2 {
        return 0.0;
    }
    let mut s: Vec<f32> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if s.len() < 2 {
        return 0.0;
    }
    let mid = s.len() / 2;
    s.select_nth_unstable_by(mid, f32::total_cmp);
    let med = s[mid];
    for v in s.iter_mut() {
        *v = (*v - med).abs();
    }
    s.select_nth_unstable_by(mid, f32::total_cmp);
    1.4826 * s[mid]
}

/// Bilinear sample of luma at a sub-pixel position (edges clamped).
pub fn luma_at(luma: &LumaImage, u: f64, v: f64) -> f32 {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (u.floor() as i64, v.floor() as i64);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
    let raw = luma.as_raw();
    let g = |x: i64, y: i64| raw[(y * w + x) as usize];
    g(x0, y0) * (1.0 - fx) * (1.0 - fy)
        + g(x1, y0) * fx * (1.0 - fy)
        + g(x0, y1) * (1.0 - fx) * fy
        + g(x1, y1) * fx * fy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{draw_scene, Line};

    #[test]
    fn bar_peaks_on_the_line_and_ignores_an_edge() {
        let line = Line::straight(0.0, 30.4, 1.5);
        let img = draw_scene(64, 64, &[line], 0.0, 0.8, 1);
        let mut scratch = Vec::new();
        let mut out = Vec::new();
        column_response(
            &img,
            20,
            0,
            63,
            Bar::for_width(1.5),
            Polarity::Dark,
            &mut scratch,
            &mut out,
        );
        let best = (0..out.len())
            .max_by(|&a, &b| out[a].total_cmp(&out[b]))
            .unwrap();
        assert!((best as i64 - 30).abs() <= 1, "peak at row {best}");
        assert!(out[best] > 0.15);
        // A step edge: the darker half below row 32 gives no dark-line response.
        let mut edge = LumaImage::from_pixel(8, 64, Luma([0.8]));
        for v in 32..64 {
            for u in 0..8 {
                edge.put_pixel(u, v, Luma([0.3]));
            }
        }
        column_response(
            &edge,
            3,
            0,
            63,
            Bar::for_width(1.0),
            Polarity::Dark,
            &mut scratch,
            &mut out,
        );
        assert!(out.iter().all(|&r| r < 1e-6));
    }

    #[test]
    fn hessian_measure_finds_a_thin_line_not_a_blob() {
        let line = Line::straight(0.2, 40.0, 0.8);
        let mut img = draw_scene(81, 81, &[line], 0.01, 0.8, 2);
        // A dark 3x3 blob (a snow flake seen against the sky is bright; a dark one is worse).
        for v in 14..17 {
            for u in 60..63 {
                img.put_pixel(u, v, Luma([0.3]));
            }
        }
        let m = LineMeasure::compute(&img, [40.0, 40.0], 40, &[1.0, 1.6, 2.5]);
        let on_line = m.index(40, (40.0 + 0.2 * 40.0_f64).round() as i64).unwrap();
        let on_blob = m.index(61, 15).unwrap();
        assert!(m.snr[0][on_line] > 8.0, "line snr {}", m.snr[0][on_line]);
        assert!(m.snr[0][on_blob] < 0.5 * m.snr[0][on_line]);
        // Tangent angle of slope 0.2.
        let a = m.angle[0][on_line] as f64;
        assert!((a - 0.2f64.atan()).abs() < 0.1, "angle {a}");
    }
}
