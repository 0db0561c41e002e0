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

/// Smallest gap between neighbouring sub-lines of `offsets` (infinite for a single
/// conductor), px.
pub fn min_gap(offsets: &[f64]) -> f64 {
    offsets
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min)
}

/// The widest bar that looks at one sub-line of `offsets` without its flanks reaching the
/// next (each sub-line's neighbours would darken them): the smallest gap less 2 px, at least
/// 1 px.
pub fn bar_between(offsets: &[f64]) -> f64 {
    (min_gap(offsets) - 2.0).max(1.0)
}

/// How dark (bright, for a bright line) the sky between two neighbouring sub-lines at rows
/// `pair` (relative to `seed`, as [`detect_bundle`] gives them) stays, as a share of the
/// shallower sub-line's darkness: 0 where the profile recovers to the background between
/// them, near 1 where they touch. Same cross-section as [`detect_bundle`] (the median over
/// 81 columns along `slope`); `None` off the image.
pub fn valley_share(
    luma: &LumaImage,
    seed: [f64; 2],
    slope: f64,
    polarity: Polarity,
    pair: [f64; 2],
) -> Option<f64> {
    let prof = bundle_profile(luma, seed, slope)?;
    let dark = darkness(&prof, polarity.sign() as f64);
    let c = BUNDLE_REACH as f64;
    let row = |o: f64| (c + o).round().clamp(0.0, (dark.len() - 1) as f64) as usize;
    let (a, b) = (row(pair[0].min(pair[1])), row(pair[0].max(pair[1])));
    if b <= a + 1 {
        return Some(1.0);
    }
    // Each sub-line's darkness: the deepest row within 1 px of it.
    let peak = |k: usize| {
        dark[k.saturating_sub(1)..=(k + 1).min(dark.len() - 1)]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let shallower = peak(a).min(peak(b));
    if shallower <= 0.0 {
        return None;
    }
    let valley = dark[a + 1..b].iter().copied().fold(f64::INFINITY, f64::min);
    Some((valley / shallower).max(0.0))
}

/// A bundle found around its centre (see [`bundle_around`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CentredBundle {
    /// A point on the sub-conductor nearest to the centre (where a line follower can start).
    pub line_px: [f64; 2],
    /// Slope dv/du of the bundle (the one that gives the sharpest cross-section).
    pub slope: f64,
    /// Rows of the sub-lines relative to `line_px` (as [`detect_bundle`] gives them).
    pub sub_offsets: Vec<f64>,
}

/// The bundle whose centre is `centre`, if it is one: the prompt handed to a tracker is the
/// adsorbed bundle centre, which lies in the sky between the sub-conductors, so neither a
/// line measure nor an adsorption at that point finds the bundle (the nearest line-like
/// structure may be a blowing snow streak). The cross-section through `centre` is formed for
/// slopes -1..1 (the one with the deepest line within half a bundle of the centre is the
/// bundle's direction), the sub-line nearest to the centre is taken as the seed of
/// [`detect_bundle`], and the bundle it gives must have its centre within
/// `CENTRE_TOL_PX` of `centre`. `None` for a single conductor (its sub-lines are itself), or
/// when nothing there is a bundle centred on the point.
pub fn bundle_around(
    luma: &LumaImage,
    centre: [f64; 2],
    polarity: Polarity,
) -> Option<CentredBundle> {
    const CENTRE_TOL_PX: f64 = 1.5;
    let sign = polarity.sign() as f64;
    let c = BUNDLE_REACH as usize;
    let near = (BUNDLE_GAP_PX as usize).min(c - 2);
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    for k in -50..=50 {
        let s = 0.02 * k as f64;
        let Some(prof) = bundle_profile(luma, centre, s) else {
            continue;
        };
        let dark = darkness(&prof, sign);
        let depth = dark[c - near..=c + near]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        if best.as_ref().is_none_or(|b| depth > b.0) {
            best = Some((depth, s, dark));
        }
    }
    let (depth, slope, dark) = best?;
    if depth <= 0.0 {
        return None;
    }
    // The nearest clear peak to the centre (at least half as deep as the deepest).
    let seed = (c - near..=c + near)
        .filter(|&k| dark[k] >= 0.5 * depth && dark[k] >= dark[k - 1] && dark[k] > dark[k + 1])
        .min_by_key(|&k| k.abs_diff(c))?;
    let (a, b, cc) = (dark[seed - 1], dark[seed], dark[seed + 1]);
    let den = a - 2.0 * b + cc;
    let off = if den < 0.0 {
        (0.5 * (a - cc) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    let dv = seed as f64 + off - c as f64;
    let line_px = [centre[0], centre[1] + dv];
    let offsets = detect_bundle(luma, line_px, slope, polarity);
    if offsets.len() < 2 {
        return None;
    }
    let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
    ((dv + mean).abs() <= CENTRE_TOL_PX).then_some(CentredBundle {
        line_px,
        slope,
        sub_offsets: offsets,
    })
}

/// Darkness (brightness for a bright line) of a cross-section above its background, a line
/// through the medians of the outer six rows on each side.
fn darkness(prof: &[f64], sign: f64) -> Vec<f64> {
    let n = prof.len();
    let side = |r: std::ops::Range<usize>| {
        let mut v: Vec<f64> = prof[r].to_vec();
        crate::stats::upper_median(&mut v).unwrap_or(0.0)
    };
    let (b_lo, b_hi) = (side(0..6), side(n - 6..n));
    (0..n)
        .map(|k| sign * (b_lo + (b_hi - b_lo) * k as f64 / (n - 1) as f64 - prof[k]))
        .collect()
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
        .map(|r| crate::stats::upper_median_f32(r).map(f64::from))
        .collect()
}

/// The sub-line offsets in a bundle cross-section `prof` (see [`detect_bundle`]).
fn bundle_offsets(prof: &[f64], sign: f64) -> Vec<f64> {
    let n = prof.len();
    let dark = darkness(prof, sign);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{draw_scene, Line};

    #[test]
    fn the_sky_between_touching_sub_lines_stays_dark_and_between_parted_ones_does_not() {
        // Two 3 px wires 5 px apart (2 px of sky between them, as at wide-fittings' touching
        // pair; the tracker's threshold is 0.2), and 6 and 7 px apart (a wire's width of sky
        // and more). Measured: 0.26, 0.07, 0.02.
        for (gap, lo, hi) in [(5.0, 0.22, 0.5), (6.0, 0.0, 0.12), (7.0, 0.0, 0.05)] {
            let ls = [0.0, gap].map(|o| Line::straight(0.05, 70.0 + o, 3.0));
            let img = draw_scene(320, 160, &ls, 0.01, 0.7, 5);
            let seed = [160.0, ls[0].v_at(160.0)];
            let offsets = detect_bundle(&img, seed, 0.05, Polarity::Dark);
            assert_eq!(offsets.len(), 2, "gap {gap}: {offsets:?}");
            let share =
                valley_share(&img, seed, 0.05, Polarity::Dark, [offsets[0], offsets[1]]).unwrap();
            assert!((lo..=hi).contains(&share), "gap {gap}: share {share:.3}");
        }
    }

    #[test]
    fn a_bundle_is_found_around_its_centre_and_a_single_line_is_not_one() {
        let ls = [0.0, 4.5, 11.0, 16.0].map(|o| Line::straight(0.1, 60.0 + o, 1.0));
        let img = draw_scene(320, 160, &ls, 0.01, 0.7, 3);
        let centre = ls.iter().map(|l| l.v_at(160.0)).sum::<f64>() / 4.0;
        let b = bundle_around(&img, [160.0, centre], Polarity::Dark).unwrap();
        assert!((b.slope - 0.1).abs() <= 0.021, "{b:?}");
        assert_eq!(b.sub_offsets.len(), 4, "{b:?}");
        for (o, l) in b.sub_offsets.iter().zip(&ls) {
            assert!((b.line_px[1] + o - l.v_at(160.0)).abs() < 0.3, "{b:?}");
        }
        // On a single conductor the nearest line is the conductor itself: no bundle.
        let one = draw_scene(320, 160, &[ls[0]], 0.01, 0.7, 3);
        assert_eq!(
            bundle_around(&one, [160.0, ls[0].v_at(160.0)], Polarity::Dark),
            None
        );
        // Nor is a point beside a bundle its centre.
        assert_eq!(
            bundle_around(&img, [160.0, ls[1].v_at(160.0)], Polarity::Dark),
            None
        );
    }
}
