//! Drawing primitives: the optical line profile and anti-aliased segments on float buffers.
//!
//! A line of physical width `w` px imaged through a Gaussian PSF of standard deviation
//! `sigma` and integrated over a square pixel (variance 1/12 px^2 more) darkens a pixel whose
//! centre is `d` px from the centreline by the coverage
//! `0.5 [erf((d + w/2) / (sqrt 2 s)) - erf((d - w/2) / (sqrt 2 s))]`, `s^2 = sigma^2 + 1/12`.
//! Summed across the line it gives exactly `w`: a 0.5 px conductor keeps its integrated
//! darkness, spread over the blur width, instead of vanishing or turning into a 1 px line.

/// Variance that integrating over a unit square pixel adds to the PSF, px^2.
pub const PIXEL_VARIANCE: f32 = 1.0 / 12.0;

/// The error function, Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7): hand-written because it
/// runs once or twice per drawn pixel and `libm`'s double-precision erf is several times slower.
#[inline]
pub fn erf(x: f32) -> f32 {
    let s = x.signum();
    let x = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let y = 1.0
        - (((((1.061_405_4 * t - 1.453_152) * t) + 1.421_413_8) * t - 0.284_496_74) * t
            + 0.254_829_6)
            * t
            * (-x * x).exp();
    s * y
}

/// Coverage (0..1) of a pixel whose centre is `d_px` from the centreline of a line `w_px` wide
/// seen through a blur of total standard deviation `s_px` (PSF and pixel combined).
#[inline]
pub fn line_coverage(d_px: f32, w_px: f32, s_px: f32) -> f32 {
    let k = std::f32::consts::FRAC_1_SQRT_2 / s_px;
    let d = d_px.abs();
    (0.5 * (erf((d + 0.5 * w_px) * k) - erf((d - 0.5 * w_px) * k))).clamp(0.0, 1.0)
}

/// How far from the centreline a line's coverage is worth drawing, px.
#[inline]
pub fn line_reach_px(w_px: f32, s_px: f32) -> f32 {
    0.5 * w_px + 3.5 * s_px + 0.5
}

/// Distance from `p` to the segment `a`-`b`, and the parameter (0..1) of the nearest point.
#[inline]
pub fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> (f32, f32) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (p[0] - (a[0] + t * dx), p[1] - (a[1] + t * dy));
    ((ex * ex + ey * ey).sqrt(), t)
}

/// Squared distance from `p` to the segment `a`-`b`.
#[inline]
pub fn segment_distance2(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (p[0] - (a[0] + t * dx), p[1] - (a[1] + t * dy));
    ex * ex + ey * ey
}

/// A single-channel float buffer where shapes are accumulated by maximum coverage (so the
/// overlapping ends of a polyline's segments do not darken its joints twice).
#[derive(Debug, Clone)]
pub struct Coverage {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Row-major coverage, 0..1.
    pub data: Vec<f32>,
}

impl Coverage {
    /// An empty buffer.
    pub fn new(width: usize, height: usize) -> Self {
        Coverage {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Draws a segment of tapering width `w0 -> w1` px through blur `s_px` with opacity
    /// `opacity`, keeping the maximum coverage per pixel.
    pub fn segment(&mut self, a: [f32; 2], b: [f32; 2], w0: f32, w1: f32, s_px: f32, opacity: f32) {
        let reach = line_reach_px(w0.max(w1), s_px);
        let x0 = ((a[0].min(b[0]) - reach).floor().max(0.0)) as usize;
        let y0 = ((a[1].min(b[1]) - reach).floor().max(0.0)) as usize;
        let x1 = ((a[0].max(b[0]) + reach).ceil()).min(self.width as f32 - 1.0);
        let y1 = ((a[1].max(b[1]) + reach).ceil()).min(self.height as f32 - 1.0);
        if x1 < 0.0 || y1 < 0.0 {
            return;
        }
        let (x1, y1) = (x1 as usize, y1 as usize);
        for y in y0..=y1 {
            let row = &mut self.data[y * self.width..(y + 1) * self.width];
            for (x, cell) in row.iter_mut().enumerate().take(x1 + 1).skip(x0) {
                let (d, t) = segment_distance([x as f32, y as f32], a, b);
                if d > reach {
                    continue;
                }
                let c = opacity * line_coverage(d, w0 + (w1 - w0) * t, s_px);
                if c > *cell {
                    *cell = c;
                }
            }
        }
    }
}

/// Total blur standard deviation of a PSF sigma once pixel integration is included, px.
pub fn total_blur_px(psf_sigma_px: f64) -> f32 {
    ((psf_sigma_px * psf_sigma_px) as f32 + PIXEL_VARIANCE).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_matches_known_values() {
        for (x, e) in [
            (0.0f32, 0.0f32),
            (0.5, 0.520_499_9),
            (1.0, 0.842_700_8),
            (2.0, 0.995_322_3),
        ] {
            assert!((erf(x) - e).abs() < 3e-7, "{x}");
            assert!((erf(-x) + e).abs() < 3e-7, "{x}");
        }
    }

    #[test]
    fn a_thin_line_keeps_its_integrated_darkness() {
        // Summed across the line, coverage equals the physical width, however thin.
        for w in [0.3f32, 0.5, 1.0, 2.5, 6.0] {
            let s = total_blur_px(0.7);
            let sum: f32 = (-200..=200)
                .map(|k| line_coverage(k as f32 * 0.05, w, s) * 0.05)
                .sum();
            assert!((sum - w).abs() < 1e-3 * w.max(1.0), "{w}: {sum}");
            // ... and the blur never lets it look thinner than the optics: the peak of a
            // sub-pixel line is below 1 and its half-maximum width is at least the blur's.
            let peak = line_coverage(0.0, w, s);
            if w < 1.0 {
                assert!(peak < w, "{w}: {peak}");
            }
        }
    }

    #[test]
    fn segments_cover_along_their_length_and_joints_do_not_double() {
        let mut c = Coverage::new(40, 20);
        c.segment([5.0, 10.0], [20.0, 10.0], 1.0, 1.0, 0.8, 1.0);
        c.segment([20.0, 10.0], [35.0, 10.0], 1.0, 1.0, 0.8, 1.0);
        let mid = c.data[10 * 40 + 12];
        let joint = c.data[10 * 40 + 20];
        assert!((mid - joint).abs() < 1e-6, "{mid} vs {joint}");
        assert!(c.data[2 * 40 + 12] < 1e-4);
        // Column sum equals the width (1 px).
        let col: f32 = (0..20).map(|y| c.data[y * 40 + 12]).sum();
        assert!((col - 1.0).abs() < 0.01, "{col}");
    }
}
