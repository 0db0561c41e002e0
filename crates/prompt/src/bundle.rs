//! Bundled conductors: a 500 kV phase is two or four sub-conductors a few pixels apart.
//!
//! Its centreline, and the truth's, is the bundle's centre, so a tap on one sub-conductor
//! must be moved to the bundle's centre (adsorption) and the tracker must follow the group.
//! [`detect_bundle`] finds the sub-lines parallel to the line through a point.

use crate::ridge::Polarity;
use gallop_capture::LumaImage;

/// The rows, relative to the line through `seed`, of the parallel sub-lines of the bundle the
/// line belongs to (`[0.0]` for a single conductor). A 500 kV phase is a bundle of two or
/// four sub-conductors a few pixels apart; its centreline (and the truth's) is the bundle's
/// centre, so the tracker follows the group. The luma in the columns +-40 px along the line,
/// median per row, gives the cross-section; its darkness (brightness) peaks about as deep
/// (half to twice) and as narrow as the seed's, each separated from the next by sky (the
/// profile recovering half-way to the background) and by at most `BUNDLE_GAP_PX`,
/// chained from the seed, are the sub-lines (at most four). A single thick conductor is one
/// broad peak; a cloud band beside a conductor is wider than it.
pub fn detect_bundle(luma: &LumaImage, seed: [f64; 2], slope: f64, polarity: Polarity) -> Vec<f64> {
    // The tap's tangent may be off by a little; a wrong slope smears the 81-column profile,
    // so the slope that gives the sharpest (deepest) seed line is used.
    let sign = polarity.sign() as f64;
    let mut best: Option<(f64, Vec<f64>)> = None;
    for k in -5..=5 {
        let s = slope + 0.02 * k as f64;
        let Some(prof) = bundle_profile(luma, seed, s) else {
            continue;
        };
        let n = prof.len();
        let c = n / 2;
        let bg = 0.5 * (prof[0] + prof[n - 1]);
        let depth = prof[c - 1..=c + 1]
            .iter()
            .map(|p| sign * (bg - p))
            .fold(f64::NEG_INFINITY, f64::max);
        if best.as_ref().is_none_or(|b| depth > b.0) {
            best = Some((depth, prof));
        }
    }
    let Some((_, prof)) = best else {
        return vec![0.0];
    };
    bundle_offsets(&prof, sign)
}

/// Rows either side of the seed in the bundle cross-section.
const BUNDLE_REACH: i64 = 24;

/// The median luma per row offset (-24..=24) over the 81 columns along `slope` through `seed`.
fn bundle_profile(luma: &LumaImage, seed: [f64; 2], slope: f64) -> Option<Vec<f64>> {
    const HALF_COLS: i64 = 40;
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let n = (2 * BUNDLE_REACH + 1) as usize;
    let mut per_row: Vec<Vec<f32>> = vec![Vec::new(); n];
    let u0 = seed[0].round() as i64;
    for du in -HALF_COLS..=HALF_COLS {
        let u = u0 + du;
        if u < 0 || u >= w {
            continue;
        }
        let c = (seed[1] + slope * du as f64).round() as i64;
        for (k, row) in per_row.iter_mut().enumerate() {
            let v = c - BUNDLE_REACH + k as i64;
            if v >= 0 && v < h {
                row.push(luma.get_pixel(u as u32, v as u32).0[0]);
            }
        }
    }
    per_row
        .iter_mut()
        .map(|r| {
            if r.is_empty() {
                return None;
            }
            let mid = r.len() / 2;
            Some(*r.select_nth_unstable_by(mid, f32::total_cmp).1 as f64)
        })
        .collect()
}

/// The sub-line offsets in a bundle cross-section `prof` (see [`detect_bundle`]).
fn bundle_offsets(prof: &[f64], sign: f64) -> Vec<f64> {
    let n = prof.len();
    // Background: a line through the medians of the outer rows on each side.
    let side = |r: std::ops::Range<usize>| {
        let mut v: Vec<f64> = prof[r].to_vec();
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let (b_lo, b_hi) = (side(0..6), side(n - 6..n));
    let dark: Vec<f64> = (0..n)
        .map(|k| sign * (b_lo + (b_hi - b_lo) * k as f64 / (n - 1) as f64 - prof[k]))
        .collect();
    let centre = n / 2;
    let (k0, &d0) = dark[centre - 1..=centre + 1]
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap_or((1, &0.0));
    let k0 = k0 + centre - 1;
    if d0 <= 0.0 {
        return vec![0.0];
    }
    let is_peak = |k: usize| k > 0 && k < n - 1 && dark[k] >= dark[k - 1] && dark[k] > dark[k + 1];
    let sub_pixel = |k: usize| {
        let (a, b, c) = (dark[k - 1], dark[k], dark[k + 1]);
        let den = a - 2.0 * b + c;
        let off = if den < 0.0 {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        k as f64 + off
    };
    let seed_pos = if is_peak(k0) {
        sub_pixel(k0)
    } else {
        k0 as f64
    };
    // Full width at half maximum of the peak at k (a sub-conductor is as narrow as the seed
    // line; a cloud band next to it is not).
    let fwhm = |k: usize| -> f64 {
        let half = 0.5 * dark[k];
        let mut lo = k;
        while lo > 0 && dark[lo - 1] >= half {
            lo -= 1;
        }
        let mut hi = k;
        while hi + 1 < n && dark[hi + 1] >= half {
            hi += 1;
        }
        (hi - lo + 1) as f64
    };
    let seed_fwhm = fwhm(k0);
    let mut group = vec![seed_pos];
    for dir in [-1i64, 1] {
        let mut last = k0;
        loop {
            // Walk to the next peak, noting the lowest darkness (the sky) in between.
            let mut k = last as i64 + dir;
            let mut valley = dark[last];
            let mut found = None;
            while k > 0 && (k as usize) < n - 1 && ((k - last as i64).abs() as f64) <= BUNDLE_GAP_PX
            {
                let ku = k as usize;
                valley = valley.min(dark[ku]);
                if is_peak(ku)
                    && dark[ku] >= 0.5 * d0
                    && dark[ku] <= 2.0 * d0
                    && fwhm(ku) <= 2.0 * seed_fwhm + 2.0
                {
                    found = Some((ku, valley));
                    break;
                }
                k += dir;
            }
            match found {
                Some((ku, valley)) if valley <= 0.5 * dark[ku].min(dark[last]) => {
                    group.push(sub_pixel(ku));
                    last = ku;
                }
                _ => break,
            }
        }
    }
    if group.len() > 4 {
        return vec![0.0];
    }
    group.sort_by(f64::total_cmp);
    group.iter().map(|g| g - seed_pos).collect()
}

/// Largest gap between neighbouring sub-lines of a bundle, px.
pub const BUNDLE_GAP_PX: f64 = 12.0;
