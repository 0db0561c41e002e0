//! Whether a traced polyline stays on a thin line along its whole length: the self-check
//! that catches a centreline which left the conductor and followed a cloud edge, a branch or
//! a shadow. It reads the same bar response the tracker follows ([`column_response`]), so
//! "on the line" means the same thing to both.

use crate::ridge::{column_response, Bar, Polarity};
use crate::stats::{median_in_place, robust_sigma};
use gallop_capture::LumaImage;

/// How well a polyline is supported by a line in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support {
    /// Points checked (inside the image).
    pub points: usize,
    /// Share of its stretches (of `SEGMENT` points) on a line of the conductor's polarity
    /// within `tolerance_px` rows.
    pub on_line_fraction: f64,
    /// The longest run of consecutive unsupported stretches, as a share of them.
    pub longest_gap_fraction: f64,
    /// Median line contrast at the supported points, luma (0-1).
    pub contrast: f64,
    /// Robust spread of the response away from the line, the threshold's unit, luma (0-1).
    pub noise: f64,
}

/// Checks `points_px` (ordered along the line, `[u, v]`) against the bar response of a line of
/// `polarity` and `width_px` in `luma`. A bundle's centreline runs between its sub-conductors,
/// so the line is looked for at each of `offsets_px` (rows from the centreline; `[0.0]` for a
/// single conductor). A point is supported when the response peaks within `tolerance_px` rows
/// of it, on average over a stretch of points, above the background's: `min_snr` robust
/// deviations above the responses of the same columns well away from the line (so the
/// threshold follows the clip's noise, snow and clutter included), and above a third of the
/// line's typical contrast (over its best stretches), so a faint stretch of a strong wire
/// still counts but a step edge does not.
pub fn support(
    luma: &LumaImage,
    points_px: &[[f64; 2]],
    offsets_px: &[f64],
    polarity: Polarity,
    width_px: f64,
    tolerance_px: f64,
    min_snr: f64,
) -> Support {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let bar = Bar::for_width(width_px);
    let tol = tolerance_px.max(1.0).ceil() as i64;
    let offsets: Vec<i64> = if offsets_px.is_empty() {
        vec![0]
    } else {
        offsets_px.iter().map(|o| o.round() as i64).collect()
    };
    let spread = offsets.iter().map(|o| o.abs()).max().unwrap_or(0);
    // Far enough that neither the line nor its flanks are in the bar.
    let away = spread + 2 * bar.reach() as i64 + tol + 2;
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut peak = |u: i64, lo: i64, hi: i64| -> Option<f64> {
        column_response(
            luma,
            u as u32,
            lo,
            hi,
            bar,
            polarity,
            &mut scratch,
            &mut out,
        );
        out.iter().map(|&r| r as f64).reduce(f64::max)
    };
    let mut best: Vec<Option<f64>> = Vec::with_capacity(points_px.len());
    let mut null: Vec<f64> = Vec::new();
    for &[u, v] in points_px {
        let (ui, vi) = (u.round() as i64, v.round() as i64);
        if !(u.is_finite() && v.is_finite()) || ui < 0 || ui >= w || vi < 0 || vi >= h {
            continue;
        }
        best.push(
            offsets
                .iter()
                .filter_map(|o| peak(ui, vi + o - tol, vi + o + tol))
                .reduce(f64::max),
        );
        for side in [-away, away] {
            let c = vi + side;
            if c - tol >= 0 && c + tol < h {
                null.extend(peak(ui, c - tol, c + tol));
            }
        }
    }
    let n = best.len();
    if n == 0 {
        return Support {
            points: 0,
            on_line_fraction: 0.0,
            longest_gap_fraction: 1.0,
            contrast: 0.0,
            noise: 0.0,
        };
    }
    let (null_centre, null_sigma) = if null.len() >= 8 {
        (median_in_place(&mut null.clone()), robust_sigma(&null))
    } else {
        (0.0, pixel_noise_floor())
    };
    let noise = null_sigma.max(pixel_noise_floor());
    // One column's response is noisy at night or in snow, where the tracker still holds the
    // wire through its memory and fits: judge stretches of SEGMENT points (columns are
    // independent, so their mean's noise is the column's over sqrt(SEGMENT)).
    let segments: Vec<f64> = best
        .chunks(SEGMENT)
        .map(|c| c.iter().map(|b| b.unwrap_or(null_centre)).sum::<f64>() / c.len() as f64)
        .collect();
    let m = segments.len();
    let mut sorted = segments.clone();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let typical = sorted[(m / 4).min(m - 1)];
    let seg_noise = noise / (SEGMENT as f64).sqrt();
    let threshold =
        (null_centre + min_snr * seg_noise).max(null_centre + (typical - null_centre) / 3.0);
    let on: Vec<bool> = segments.iter().map(|&r| r >= threshold).collect();
    let mut supported: Vec<f64> = segments
        .iter()
        .zip(&on)
        .filter(|(_, &o)| o)
        .map(|(&r, _)| r - null_centre)
        .collect();
    let mut longest = 0usize;
    let mut run = 0usize;
    for &o in &on {
        run = if o { 0 } else { run + 1 };
        longest = longest.max(run);
    }
    let k = supported.len();
    Support {
        points: n,
        on_line_fraction: k as f64 / m as f64,
        longest_gap_fraction: longest as f64 / m as f64,
        contrast: if k > 0 {
            median_in_place(&mut supported)
        } else {
            0.0
        },
        noise,
    }
}

/// Points per judged stretch of the line (a twentieth of a 200-point centreline).
const SEGMENT: usize = 10;

/// A tenth of an 8-bit code value: a synthetic sky can be noise-free.
fn pixel_noise_floor() -> f64 {
    0.1 / 255.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 200x100 sky with a dark 2 px line at row 50 from column 0 to `end`, and a cloud edge
    /// (a step of 30 luma) below row 70.
    fn scene(end: u32) -> LumaImage {
        LumaImage::from_fn(200, 100, |u, v| {
            let mut l = if v >= 70 { 120.0 } else { 150.0 };
            if u < end && (49..=50).contains(&v) {
                l -= 40.0;
            }
            image::Luma([l / 255.0])
        })
    }

    #[test]
    fn a_polyline_on_the_line_is_supported() {
        let pts: Vec<[f64; 2]> = (0..200).map(|u| [u as f64, 49.5]).collect();
        let s = support(&scene(200), &pts, &[0.0], Polarity::Dark, 2.0, 2.0, 4.0);
        assert!(s.on_line_fraction > 0.95, "{s:?}");
        assert!(s.contrast > 20.0 / 255.0, "{s:?}");
    }

    #[test]
    fn a_polyline_that_leaves_for_a_cloud_edge_is_not() {
        // On the wire for the left half, then down on the cloud's edge.
        let pts: Vec<[f64; 2]> = (0..200)
            .map(|u| [u as f64, if u < 100 { 49.5 } else { 70.0 }])
            .collect();
        let s = support(&scene(200), &pts, &[0.0], Polarity::Dark, 2.0, 2.0, 4.0);
        assert!(s.on_line_fraction <= 0.55, "{s:?}");
        assert!(s.longest_gap_fraction >= 0.45, "{s:?}");
    }
}

#[cfg(test)]
mod bundle_tests {
    use super::*;

    #[test]
    fn a_bundle_is_supported_at_its_sub_conductors() {
        // Two dark sub-conductors 8 rows apart; the centreline runs between them.
        let luma = LumaImage::from_fn(200, 100, |_, v| {
            let on = (45..=46).contains(&v) || (53..=54).contains(&v);
            image::Luma([if on { 0.4 } else { 0.6 }])
        });
        let pts: Vec<[f64; 2]> = (0..200).map(|u| [u as f64, 50.0]).collect();
        let s = support(&luma, &pts, &[-4.5, 3.5], Polarity::Dark, 2.0, 2.0, 4.0);
        assert!(s.on_line_fraction > 0.95, "{s:?}");
        assert!(s.contrast > 0.1, "the sub-conductors' contrast: {s:?}");
    }
}
