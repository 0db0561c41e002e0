//! Mask and centreline scores against the simulator's truth, as `gallop eval` reports them.
//!
//! Conductors under 3 px wide make raw pixel IoU a measure of +-1 px quantisation rather than
//! of tracking (a one-pixel trace shifted by one row scores 0), so besides the raw scores
//! there is a tolerant IoU in the spirit of the boundary F-measure: a predicted pixel counts as
//! matched when a truth pixel lies within `tol_px` of it (Chebyshev distance), and a truth
//! pixel when a predicted one does. With `tol_px = 0` it is the raw IoU.

use image::GrayImage;

/// Pixel scores of one predicted mask against one truth object.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct MaskScore {
    /// Predicted pixels.
    pub pred_px: usize,
    /// Truth pixels.
    pub truth_px: usize,
    /// |pred ∩ truth| / |pred ∪ truth| (1 when both are empty).
    pub iou: f64,
    /// |pred ∩ truth| / |pred| (1 when nothing is predicted).
    pub precision: f64,
    /// |pred ∩ truth| / |truth| (1 when there is no truth).
    pub recall: f64,
    /// IoU with matches within `tol_px`.
    pub iou_tolerant: f64,
    /// Precision with matches within `tol_px`.
    pub precision_tolerant: f64,
    /// Recall with matches within `tol_px`.
    pub recall_tolerant: f64,
}

/// Scores `pred` (non-zero = object) against the pixels of `truth` equal to `label`.
pub fn mask_score(pred: &GrayImage, truth: &GrayImage, label: u8, tol_px: u32) -> MaskScore {
    assert_eq!(pred.dimensions(), truth.dimensions(), "mask sizes differ");
    let (w, h) = pred.dimensions();
    let p = pred.as_raw();
    let t = truth.as_raw();
    let is_p = |i: usize| p[i] != 0;
    let is_t = |i: usize| t[i] == label;
    // Bounding box of both, so the work is proportional to the objects, not the frame.
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0u32, 0u32);
    let mut any = false;
    for y in 0..h {
        let row = (y * w) as usize;
        for x in 0..w {
            let i = row + x as usize;
            if is_p(i) || is_t(i) {
                any = true;
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    if !any {
        return MaskScore {
            iou: 1.0,
            precision: 1.0,
            recall: 1.0,
            iou_tolerant: 1.0,
            precision_tolerant: 1.0,
            recall_tolerant: 1.0,
            ..MaskScore::default()
        };
    }
    let near = |i_x: u32, i_y: u32, f: &dyn Fn(usize) -> bool| -> bool {
        let r = tol_px as i64;
        for dy in -r..=r {
            let yy = i_y as i64 + dy;
            if yy < 0 || yy >= h as i64 {
                continue;
            }
            for dx in -r..=r {
                let xx = i_x as i64 + dx;
                if xx < 0 || xx >= w as i64 {
                    continue;
                }
                if f((yy as usize) * w as usize + xx as usize) {
                    return true;
                }
            }
        }
        false
    };
    let (mut np, mut nt, mut both, mut mp, mut mt) = (0usize, 0usize, 0usize, 0usize, 0usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let i = (y * w + x) as usize;
            let (a, b) = (is_p(i), is_t(i));
            if a {
                np += 1;
                if near(x, y, &is_t) {
                    mp += 1;
                }
            }
            if b {
                nt += 1;
                if near(x, y, &is_p) {
                    mt += 1;
                }
            }
            if a && b {
                both += 1;
            }
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 1.0 } else { a as f64 / b as f64 };
    let union = np + nt - both;
    // Tolerant: matched pixels of both sides count as true positives (averaged), unmatched
    // predicted pixels as false positives, unmatched truth pixels as false negatives.
    let tp = 0.5 * (mp + mt) as f64;
    let fp = (np - mp) as f64;
    let fn_ = (nt - mt) as f64;
    MaskScore {
        pred_px: np,
        truth_px: nt,
        iou: ratio(both, union),
        precision: ratio(both, np),
        recall: ratio(both, nt),
        iou_tolerant: if tp + fp + fn_ > 0.0 {
            tp / (tp + fp + fn_)
        } else {
            1.0
        },
        precision_tolerant: ratio(mp, np),
        recall_tolerant: ratio(mt, nt),
    }
}

/// Mean perpendicular distance (px) from the truth centreline points to a fitted centreline
/// (given as points ordered by u, linearly interpolated), over the truth points within the
/// fitted u range. `None` when they do not overlap.
pub fn centreline_distance_px(fitted: &[[f64; 2]], truth: &[[f64; 2]]) -> Option<f64> {
    if fitted.len() < 2 {
        return None;
    }
    let (a, b) = (fitted[0][0], fitted[fitted.len() - 1][0]);
    let mut sum = 0.0;
    let mut n = 0usize;
    let mut k = 0usize;
    let mut sorted: Vec<[f64; 2]> = truth.to_vec();
    sorted.sort_by(|p, q| p[0].total_cmp(&q[0]));
    for p in &sorted {
        if p[0] < a || p[0] > b {
            continue;
        }
        while k + 2 < fitted.len() && fitted[k + 1][0] < p[0] {
            k += 1;
        }
        let (p0, p1) = (fitted[k], fitted[k + 1]);
        let du = (p1[0] - p0[0]).max(1e-12);
        let f = ((p[0] - p0[0]) / du).clamp(0.0, 1.0);
        let v = p0[1] + f * (p1[1] - p0[1]);
        let slope = (p1[1] - p0[1]) / du;
        sum += (p[1] - v).abs() / (1.0 + slope * slope).sqrt();
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    fn line_mask(w: u32, h: u32, row: u32, value: u8) -> GrayImage {
        let mut m = GrayImage::new(w, h);
        for u in 0..w {
            m.put_pixel(u, row, Luma([value]));
        }
        m
    }

    #[test]
    fn a_one_row_shift_is_zero_raw_and_one_tolerant() {
        let truth = line_mask(50, 20, 10, 3);
        let pred = line_mask(50, 20, 11, 255);
        let s = mask_score(&pred, &truth, 3, 1);
        assert_eq!(s.iou, 0.0);
        assert_eq!(s.iou_tolerant, 1.0);
        let same = mask_score(&line_mask(50, 20, 10, 255), &truth, 3, 0);
        assert_eq!((same.iou, same.iou_tolerant), (1.0, 1.0));
        // Other labels are not this object's truth.
        let s = mask_score(&pred, &truth, 2, 1);
        assert_eq!((s.truth_px, s.recall, s.precision), (0, 1.0, 0.0));
    }

    #[test]
    fn half_overlap() {
        let truth = line_mask(40, 10, 5, 1);
        let mut pred = GrayImage::new(40, 10);
        for u in 0..20 {
            pred.put_pixel(u, 5, Luma([255]));
        }
        let s = mask_score(&pred, &truth, 1, 0);
        assert!(
            (s.iou - 0.5).abs() < 1e-12 && s.precision == 1.0 && (s.recall - 0.5).abs() < 1e-12
        );
    }

    #[test]
    fn centreline_distance() {
        let fitted: Vec<[f64; 2]> = (0..11).map(|i| [i as f64 * 10.0, 5.0]).collect();
        let truth: Vec<[f64; 2]> = (0..30).map(|i| [i as f64 * 5.0, 6.5]).collect();
        assert!((centreline_distance_px(&fitted, &truth).unwrap() - 1.5).abs() < 1e-12);
        assert!(centreline_distance_px(&fitted, &[[500.0, 1.0]]).is_none());
    }
}
