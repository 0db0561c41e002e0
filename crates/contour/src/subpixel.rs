//! Sub-pixel conductor centre: the intensity-weighted centroid across the conductor.
//!
//! A mask says which pixels belong to the conductor, so its centre is quantised to half a
//! pixel and flickers with noise at the mask's edge. The image itself says more: the
//! conductor's cross-section is a dip (or, against a dark background, a bump) whose centroid
//! is a sub-pixel estimate of the centre. For each column run we take the luma over the run
//! widened by [`PAD_PX`] rows each side (optical blur spreads the profile beyond the mask),
//! subtract a linear background interpolated from two rows further out on each side, and
//! weigh each row by the remaining contrast. The window is re-centred once on the result so
//! that a mask lying off-centre does not truncate one flank.
//!
//! A vertical cut is used, not the normal: for a locally straight conductor of slope s, the
//! profile along a column is the normal profile stretched by sqrt(1 + s^2) and stays
//! symmetric about the centre line, so its centroid lies on the centreline at that column.

use gallop_capture::LumaImage;
use gallop_imgproc::columns::{MaskColumns, Run};

/// Rows added on each side of the mask run for the centroid window.
pub const PAD_PX: i64 = 2;
/// Rows used on each side (beyond the window) for the background estimate.
pub const BG_ROWS: i64 = 2;

/// The sign of the conductor's contrast: `+1.0` when darker than its surroundings (a
/// conductor against sky), `-1.0` when brighter (lit against a dark background); `None` when
/// the mask shows no consistent contrast (then the geometric centre is used).
pub fn polarity(cols: &MaskColumns, luma: &LumaImage) -> Option<f64> {
    let mut diffs = Vec::new();
    for u in (0..cols.width()).step_by(3) {
        for r in cols.column(u) {
            let c = (r.v0 as i64 + r.v1 as i64) / 2;
            let (bg, _) = background(luma, u, r.v0 as i64 - PAD_PX, r.v1 as i64 + PAD_PX);
            if let Some(bg) = bg {
                diffs.push(bg - sample(luma, u, c)? as f64);
            }
        }
    }
    if diffs.len() < 3 {
        return None;
    }
    let sigma = gallop_imgproc::stats::robust_sigma(&diffs);
    let med = gallop_imgproc::stats::median_in_place(&mut diffs);
    // The contrast must stand out of its own scatter, else the centroid would chase noise.
    (med.abs() > 0.5 * sigma / (diffs.len() as f64).sqrt().max(1.0) && med.abs() > 1e-3)
        .then_some(med.signum())
}

/// The sub-pixel centre row of the conductor in column `u`, around mask run `r`.
pub fn centre(luma: &LumaImage, u: u32, r: Run, sign: f64) -> f64 {
    let mut centre = r.mid();
    let half = 0.5 * (r.v1 as f64 - r.v0 as f64) + PAD_PX as f64;
    for _ in 0..2 {
        let lo = (centre - half).round() as i64;
        let hi = (centre + half).round() as i64;
        match centroid(luma, u, lo, hi, sign) {
            Some(c) if (c - r.mid()).abs() <= half => centre = c,
            _ => return r.mid(),
        }
    }
    centre
}

fn sample(luma: &LumaImage, u: u32, v: i64) -> Option<f32> {
    (v >= 0 && (v as u32) < luma.height()).then(|| luma.get_pixel(u, v as u32).0[0])
}

/// Mean luma of the `BG_ROWS` rows above `lo` and below `hi`, and the two side means.
fn background(luma: &LumaImage, u: u32, lo: i64, hi: i64) -> (Option<f64>, Option<(f64, f64)>) {
    let side = |from: i64, to: i64| -> Option<f64> {
        let mut s = 0.0;
        let mut n = 0;
        for v in from..=to {
            if let Some(x) = sample(luma, u, v) {
                s += x as f64;
                n += 1;
            }
        }
        (n > 0).then(|| s / n as f64)
    };
    let above = side(lo - BG_ROWS, lo - 1);
    let below = side(hi + 1, hi + BG_ROWS);
    match (above, below) {
        (Some(a), Some(b)) => (Some(0.5 * (a + b)), Some((a, b))),
        (Some(a), None) => (Some(a), Some((a, a))),
        (None, Some(b)) => (Some(b), Some((b, b))),
        (None, None) => (None, None),
    }
}

fn centroid(luma: &LumaImage, u: u32, lo: i64, hi: i64, sign: f64) -> Option<f64> {
    let (_, sides) = background(luma, u, lo, hi);
    let (a, b) = sides?;
    let (mut sw, mut swv) = (0.0, 0.0);
    let span = (hi - lo).max(1) as f64;
    for v in lo..=hi {
        let Some(x) = sample(luma, u, v) else {
            continue;
        };
        let t = (v - lo) as f64 / span;
        let bg = a + (b - a) * t;
        let w = (sign * (bg - x as f64)).max(0.0);
        sw += w;
        swv += w * v as f64;
    }
    (sw > 1e-6).then(|| swv / sw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{fit_centreline, ContourConfig};
    use image::{GrayImage, Luma};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// A dark line of width `w_px` centred on `f(u)`, drawn by area coverage (exact
    /// anti-aliasing of a vertical cut) then blurred, on a gradient sky with noise.
    fn scene(f: &dyn Fn(f64) -> f64, w_px: f64, noise: f64, seed: u64) -> LumaImage {
        let (wd, ht) = (320u32, 120u32);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise).unwrap();
        let mut img = LumaImage::new(wd, ht);
        for u in 0..wd {
            let c = f(u as f64);
            for v in 0..ht {
                // Coverage of [v-0.5, v+0.5] by [c - w/2, c + w/2], smoothed by a 1-px box.
                let mut cov = 0.0;
                for k in 0..8 {
                    let vv = v as f64 - 0.5 + (k as f64 + 0.5) / 8.0;
                    let lo = (vv - 0.5).max(c - w_px / 2.0);
                    let hi = (vv + 0.5).min(c + w_px / 2.0);
                    cov += (hi - lo).max(0.0) / 8.0;
                }
                let sky = 0.7 + 0.1 * v as f64 / ht as f64;
                let val = sky * (1.0 - 0.6 * cov) + n.sample(&mut rng);
                img.put_pixel(u, v, Luma([val as f32]));
            }
        }
        img
    }

    fn mask_of(f: &dyn Fn(f64) -> f64, w_px: f64) -> GrayImage {
        let mut m = GrayImage::new(320, 120);
        for u in 0..320u32 {
            let c = f(u as f64);
            for v in 0..120u32 {
                if (v as f64 - c).abs() <= (w_px / 2.0).max(0.5) {
                    m.put_pixel(u, v, Luma([255]));
                }
            }
        }
        m
    }

    #[test]
    fn centroid_beats_the_mask_by_far() {
        let f = |u: f64| 50.3 + 0.07 * u;
        let cfg = ContourConfig::default();
        for w in [0.7, 2.0, 5.0] {
            let img = scene(&f, w, 0.01, 1);
            let m = mask_of(&f, w);
            let with = fit_centreline(&m, Some(&img), &cfg).unwrap();
            let err = with
                .points_px
                .iter()
                .map(|p| (p[1] - f(p[0])).abs())
                .fold(0.0, f64::max);
            assert!(err < 0.08, "width {w}: worst sub-pixel error {err} px");
        }
    }

    #[test]
    fn static_jitter_is_a_few_hundredths() {
        // The same static conductor under fresh noise: the fitted centre barely moves.
        let f = |u: f64| 60.0 + 8.0 * (u / 320.0 * 3.0).sin();
        let m = mask_of(&f, 1.5);
        let cfg = ContourConfig::default();
        let mid: Vec<f64> = (0..10)
            .map(|s| {
                let img = scene(&f, 1.5, 0.03, 100 + s);
                let c = fit_centreline(&m, Some(&img), &cfg).unwrap();
                c.points_px[100][1]
            })
            .collect();
        let mean = mid.iter().sum::<f64>() / mid.len() as f64;
        let sd = (mid.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 9.0).sqrt();
        assert!(sd < 0.05, "jitter {sd} px");
    }

    #[test]
    fn polarity_of_a_bright_line() {
        let f = |_u: f64| 40.0;
        let mut img = LumaImage::from_pixel(320, 120, Luma([0.1]));
        for u in 0..320 {
            img.put_pixel(u, 40, Luma([0.8]));
        }
        let cols = MaskColumns::from_mask(&mask_of(&f, 1.0));
        assert_eq!(polarity(&cols, &img), Some(-1.0));
    }
}
