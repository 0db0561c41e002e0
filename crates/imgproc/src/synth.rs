//! Small synthetic scenes for tests: anti-aliased conductors on a noisy sky.
//!
//! The simulator (`gallop-sim`) renders the real test scenes; these few lines of drawing let
//! the unit tests of the prompt, segment and contour crates build exactly the case they need
//! (a 0.7 px line at 3 % noise, a branch 10 px from the conductor, a crossing) in
//! microseconds, without depending on the simulator's choices.

use gallop_capture::LumaImage;
use image::Luma;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// A line `v = c0 + c1 u + c2 u^2 + amp sin(2 pi u / wavelength + phase)` of a given width and
/// contrast (the fraction by which it darkens the sky; negative brightens).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Polynomial coefficients `[c0, c1, c2]`.
    pub poly: [f64; 3],
    /// Sine amplitude, px.
    pub amp_px: f64,
    /// Sine wavelength, px.
    pub wavelength_px: f64,
    /// Sine phase, radians.
    pub phase_rad: f64,
    /// Width across the line, px.
    pub width_px: f64,
    /// Fractional darkening at full coverage (0.6 = 60 % darker than the sky).
    pub contrast: f64,
    /// Columns where the line exists (`u_from..u_to`); outside it is not drawn.
    pub u_range: [f64; 2],
}

impl Line {
    /// A straight line `v = v0 + slope u` of the given width and 60 % contrast.
    pub fn straight(slope: f64, v0: f64, width_px: f64) -> Line {
        Line {
            poly: [v0, slope, 0.0],
            amp_px: 0.0,
            wavelength_px: 1.0,
            phase_rad: 0.0,
            width_px,
            contrast: 0.6,
            u_range: [f64::NEG_INFINITY, f64::INFINITY],
        }
    }

    /// The centre row at column `u`.
    pub fn v_at(&self, u: f64) -> f64 {
        let [a, b, c] = self.poly;
        a + b * u
            + c * u * u
            + self.amp_px
                * (2.0 * std::f64::consts::PI * u / self.wavelength_px + self.phase_rad).sin()
    }

    /// The slope dv/du at column `u`.
    pub fn slope_at(&self, u: f64) -> f64 {
        let k = 2.0 * std::f64::consts::PI / self.wavelength_px;
        self.poly[1] + 2.0 * self.poly[2] * u + self.amp_px * k * (k * u + self.phase_rad).cos()
    }

    /// Fraction of pixel `(u, v)` covered by the line (4x4 supersampling, perpendicular
    /// distance from the local tangent).
    pub fn coverage(&self, u: u32, v: u32) -> f64 {
        let mut cov = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                let uu = u as f64 - 0.375 + 0.25 * i as f64;
                let vv = v as f64 - 0.375 + 0.25 * j as f64;
                if uu < self.u_range[0] || uu > self.u_range[1] {
                    continue;
                }
                let s = self.slope_at(uu);
                let d = (vv - self.v_at(uu)).abs() / (1.0 + s * s).sqrt();
                if d <= 0.5 * self.width_px {
                    cov += 1.0 / 16.0;
                }
            }
        }
        cov
    }
}

/// A `w x h` luma image: a sky of brightness `sky` (with a gentle vertical gradient), the
/// lines drawn by coverage then blurred by a 0.7 px Gaussian (optics), and Gaussian noise of
/// standard deviation `noise` (deterministic for `seed`).
pub fn draw_scene(w: u32, h: u32, lines: &[Line], noise: f64, sky: f64, seed: u64) -> LumaImage {
    let mut img = LumaImage::new(w, h);
    for v in 0..h {
        let s = sky * (0.9 + 0.1 * v as f64 / h as f64);
        for u in 0..w {
            img.put_pixel(u, v, Luma([s as f32]));
        }
    }
    for line in lines {
        for u in 0..w {
            let c = line.v_at(u as f64);
            let s = line.slope_at(u as f64);
            let reach = (0.5 * line.width_px * (1.0 + s * s).sqrt() + 2.0).ceil() as i64;
            for v in (c.round() as i64 - reach)..=(c.round() as i64 + reach) {
                if v < 0 || v >= h as i64 {
                    continue;
                }
                let cov = line.coverage(u, v as u32);
                if cov > 0.0 {
                    let p = img.get_pixel_mut(u, v as u32);
                    p.0[0] *= (1.0 - line.contrast * cov) as f32;
                }
            }
        }
    }
    let mut img = imageproc::filter::gaussian_blur_f32(&img, 0.7);
    if noise > 0.0 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise).expect("finite noise");
        for p in img.pixels_mut() {
            p.0[0] += n.sample(&mut rng) as f32;
        }
    }
    img
}

/// Darkens (`delta < 0`) or brightens a filled disc: a snow flake, a bird, a dark spot.
pub fn blob(img: &mut LumaImage, centre: [f64; 2], radius_px: f64, delta: f32) {
    let r = radius_px.ceil() as i64;
    for dv in -r..=r {
        for du in -r..=r {
            if ((du * du + dv * dv) as f64) <= radius_px * radius_px {
                let (u, v) = (centre[0] as i64 + du, centre[1] as i64 + dv);
                if u >= 0 && v >= 0 && (u as u32) < img.width() && (v as u32) < img.height() {
                    img.get_pixel_mut(u as u32, v as u32).0[0] += delta;
                }
            }
        }
    }
}

/// A [`gallop_capture::Frame`] holding `luma` as 16-bit grey, for code that takes frames.
pub fn frame_from_luma(index: usize, t_s: f64, luma: &LumaImage) -> gallop_capture::Frame {
    let g16 = image::ImageBuffer::from_fn(luma.width(), luma.height(), |u, v| {
        Luma([(luma.get_pixel(u, v).0[0].clamp(0.0, 1.0) * 65535.0).round() as u16])
    });
    gallop_capture::Frame::new(index, t_s, gallop_capture::Pixels::Gray16(g16))
}
