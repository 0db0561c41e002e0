//! Whether a traced polyline stays on a thin line along its whole length: the self-check
//! that catches a centreline which left the conductor and followed a cloud edge, a branch or
//! a shadow. It reads the same bar response the tracker follows ([`column_response`]), so
//! "on the line" means the same thing to both.

use crate::ridge::{column_response, pixel_noise, Bar, Polarity};
use gallop_capture::LumaImage;

/// How well a polyline is supported by a line in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support {
    /// Points checked (inside the image).
    pub points: usize,
    /// Share of them with a line of the conductor's polarity within `tolerance_px` rows.
    pub on_line_fraction: f64,
    /// The longest run of consecutive unsupported points, as a share of the points.
    pub longest_gap_fraction: f64,
    /// Median line contrast at the supported points, luma (0-1).
    pub contrast: f64,
    /// The pixel noise the threshold was set from, luma (0-1).
    pub noise: f64,
}

/// Checks `points_px` (ordered along the line, `[u, v]`) against the bar response of a line of
/// `polarity` and `width_px` in `luma`: a point is supported when the response peaks within
/// `tolerance_px` rows of it at more than `min_snr` noise deviations and more than a third of
/// the line's typical contrast (the median over its best half), so a faint stretch of a
/// strong wire still counts but a step edge (about 12 % of its step) does not.
pub fn support(
    luma: &LumaImage,
    points_px: &[[f64; 2]],
    polarity: Polarity,
    width_px: f64,
    tolerance_px: f64,
    min_snr: f64,
) -> Support {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let bar = Bar::for_width(width_px);
    let tol = tolerance_px.max(1.0).ceil() as i64;
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut best: Vec<Option<f64>> = Vec::with_capacity(points_px.len());
    let mut boxes = [i64::MAX, i64::MAX, i64::MIN, i64::MIN];
    for &[u, v] in points_px {
        let (ui, vi) = (u.round() as i64, v.round() as i64);
        if !(u.is_finite() && v.is_finite()) || ui < 0 || ui >= w || vi < 0 || vi >= h {
            continue;
        }
        boxes = [
            boxes[0].min(ui),
            boxes[1].min(vi),
            boxes[2].max(ui),
            boxes[3].max(vi),
        ];
        column_response(
            luma,
            ui as u32,
            vi - tol,
            vi + tol,
            bar,
            polarity,
            &mut scratch,
            &mut out,
        );
        best.push(out.iter().copied().fold(None, |m: Option<f64>, r| {
            Some(m.map_or(r as f64, |m| m.max(r as f64)))
        }));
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
    // Noise from a band around the line (the sky or clutter it is seen against).
    let pad = 20;
    let region = [
        (boxes[0] - pad).max(0),
        (boxes[1] - pad).max(0),
        (boxes[2] + pad).min(w - 1),
        (boxes[3] + pad).min(h - 1),
    ];
    // A floor of a tenth of an 8-bit code value: a synthetic sky can be noise-free.
    let noise = pixel_noise(luma, region).max(0.1 / 255.0) as f64;
    let mut sorted: Vec<f64> = best.iter().map(|b| b.unwrap_or(0.0)).collect();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let typical = sorted[(n / 4).min(n - 1)];
    let threshold = (min_snr * noise).max(typical / 3.0);
    let on: Vec<bool> = best
        .iter()
        .map(|b| b.is_some_and(|r| r >= threshold))
        .collect();
    let supported: Vec<f64> = best
        .iter()
        .zip(&on)
        .filter(|(_, &o)| o)
        .map(|(b, _)| b.unwrap_or(0.0))
        .collect();
    let mut longest = 0usize;
    let mut run = 0usize;
    for &o in &on {
        run = if o { 0 } else { run + 1 };
        longest = longest.max(run);
    }
    let mut s = supported.clone();
    s.sort_by(f64::total_cmp);
    Support {
        points: n,
        on_line_fraction: supported.len() as f64 / n as f64,
        longest_gap_fraction: longest as f64 / n as f64,
        contrast: s.get(s.len() / 2).copied().unwrap_or(0.0),
        noise,
    }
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
        let pts: Vec<[f64; 2]> = (0..200).step_by(4).map(|u| [u as f64, 49.5]).collect();
        let s = support(&scene(200), &pts, Polarity::Dark, 2.0, 2.0, 4.0);
        assert!(s.on_line_fraction > 0.95, "{s:?}");
        assert!(s.contrast > 20.0 / 255.0, "{s:?}");
    }

    #[test]
    fn a_polyline_that_leaves_for_a_cloud_edge_is_not() {
        // On the wire for the left half, then down on the cloud's edge.
        let pts: Vec<[f64; 2]> = (0..200)
            .step_by(4)
            .map(|u| [u as f64, if u < 100 { 49.5 } else { 70.0 }])
            .collect();
        let s = support(&scene(200), &pts, Polarity::Dark, 2.0, 2.0, 4.0);
        assert!(s.on_line_fraction < 0.6, "{s:?}");
        assert!(s.longest_gap_fraction > 0.4, "{s:?}");
    }
}
