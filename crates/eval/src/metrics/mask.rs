//! Mask scores: raw and tolerant IoU, precision and recall of one predicted mask against one
//! truth label, and which truth label the mask is on.

use image::GrayImage;

/// The pixels of every label of a truth label mask (0 = background, `c + 1` = conductor `c`),
/// gathered once per frame so that scoring each tracker's mask only touches object pixels.
#[derive(Debug, Clone)]
pub struct LabelPixels {
    width: u32,
    height: u32,
    /// Flat pixel indices per label value (index 0 unused).
    by_label: Vec<Vec<u32>>,
}

impl LabelPixels {
    /// Gathers the labelled pixels of `labels`.
    pub fn new(labels: &GrayImage) -> Self {
        let (width, height) = labels.dimensions();
        let mut by_label: Vec<Vec<u32>> = vec![Vec::new(); 256];
        for_each_nonzero(labels.as_raw(), |i, v| by_label[v as usize].push(i as u32));
        LabelPixels {
            width,
            height,
            by_label,
        }
    }

    /// Number of pixels with label value `label`.
    pub fn count(&self, label: u8) -> usize {
        self.by_label[label as usize].len()
    }

    /// Image size.
    pub fn dimensions(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

/// Calls `f(index, value)` for every non-zero byte, skipping zero runs eight bytes at a time
/// (masks are mostly empty: a conductor covers a few thousand of 921 600 pixels).
fn for_each_nonzero(raw: &[u8], mut f: impl FnMut(usize, u8)) {
    let chunks = raw.chunks_exact(8);
    let tail = chunks.remainder();
    for (k, c) in chunks.enumerate() {
        if u64::from_ne_bytes(c.try_into().expect("chunks of 8")) == 0 {
            continue;
        }
        for (j, &v) in c.iter().enumerate() {
            if v != 0 {
                f(k * 8 + j, v);
            }
        }
    }
    let base = raw.len() - tail.len();
    for (j, &v) in tail.iter().enumerate() {
        if v != 0 {
            f(base + j, v);
        }
    }
}

/// Pixel scores of one predicted mask against one truth label.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct MaskScore {
    /// Predicted pixels.
    pub pred_px: usize,
    /// Truth pixels of the label.
    pub truth_px: usize,
    /// Pixels in both.
    pub intersection_px: usize,
    /// Predicted pixels with a truth pixel of the label within the tolerance.
    pub pred_matched_px: usize,
    /// Truth pixels with a predicted pixel within the tolerance.
    pub truth_matched_px: usize,
    /// Per truth label value (index = label), predicted pixels with a pixel of that label
    /// within the tolerance; what [`Self::identity`] decides on.
    pub touches: Vec<usize>,
}

impl MaskScore {
    /// |pred ∩ truth| / |pred ∪ truth|; `None` when both are empty.
    pub fn iou(&self) -> Option<f64> {
        let union = self.pred_px + self.truth_px - self.intersection_px;
        (union > 0).then(|| self.intersection_px as f64 / union as f64)
    }

    /// Tolerant IoU: matched pixels of both sides are true positives (averaged over the two
    /// sides), unmatched predicted pixels false positives, unmatched truth pixels false
    /// negatives: `tp / (tp + fp + fn)`; equal to [`Self::iou`] at zero tolerance. `None`
    /// when both masks are empty.
    pub fn iou_tolerant(&self) -> Option<f64> {
        let tp = 0.5 * (self.pred_matched_px + self.truth_matched_px) as f64;
        let fp = (self.pred_px - self.pred_matched_px) as f64;
        let fn_ = (self.truth_px - self.truth_matched_px) as f64;
        (tp + fp + fn_ > 0.0).then(|| tp / (tp + fp + fn_))
    }

    /// |pred ∩ truth| / |pred|; `None` when nothing is predicted.
    pub fn precision(&self) -> Option<f64> {
        ratio(self.intersection_px, self.pred_px)
    }

    /// |pred ∩ truth| / |truth|; `None` when there is no truth.
    pub fn recall(&self) -> Option<f64> {
        ratio(self.intersection_px, self.truth_px)
    }

    /// Matched predicted pixels / predicted pixels.
    pub fn precision_tolerant(&self) -> Option<f64> {
        ratio(self.pred_matched_px, self.pred_px)
    }

    /// Matched truth pixels / truth pixels.
    pub fn recall_tolerant(&self) -> Option<f64> {
        ratio(self.truth_matched_px, self.truth_px)
    }

    /// Which truth label the predicted mask is on: the label most of its pixels touch
    /// (within the tolerance), `own` when `own` ties for the most; `None` when the mask
    /// touches no labelled pixel at all (lost, or on clutter).
    pub fn identity(&self, own: u8) -> Option<u8> {
        let best = self.touches.iter().copied().max().unwrap_or(0);
        if best == 0 {
            return None;
        }
        if self.touches.get(own as usize).copied() == Some(best) {
            return Some(own);
        }
        self.touches
            .iter()
            .position(|&n| n == best)
            .map(|l| l as u8)
    }
}

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// Scores `pred` (non-zero = object) against the truth pixels of label `label`, matching
/// within `tol_px` (Chebyshev).
///
/// # Panics
/// When `pred` and the truth masks differ in size (the caller checks frame sizes first).
pub fn score_mask(
    pred: &GrayImage,
    labels: &GrayImage,
    truth: &LabelPixels,
    label: u8,
    tol_px: u32,
) -> MaskScore {
    assert_eq!(pred.dimensions(), truth.dimensions(), "mask sizes differ");
    assert_eq!(
        labels.dimensions(),
        truth.dimensions(),
        "label sizes differ"
    );
    let (w, h) = (truth.width as i64, truth.height as i64);
    let (p, l) = (pred.as_raw(), labels.as_raw());
    let r = tol_px as i64;
    let mut s = MaskScore {
        touches: vec![0; 256],
        truth_px: truth.count(label),
        ..MaskScore::default()
    };
    // The labels around one pixel, each counted once.
    let mut seen = [false; 256];
    let mut near: Vec<u8> = Vec::with_capacity(9);
    for_each_nonzero(p, |i, _| {
        s.pred_px += 1;
        if l[i] == label {
            s.intersection_px += 1;
        }
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        near.clear();
        for yy in (y - r).max(0)..=(y + r).min(h - 1) {
            let row = (yy * w) as usize;
            for xx in (x - r).max(0)..=(x + r).min(w - 1) {
                let v = l[row + xx as usize];
                if v != 0 && !seen[v as usize] {
                    seen[v as usize] = true;
                    near.push(v);
                }
            }
        }
        for &v in &near {
            seen[v as usize] = false;
            s.touches[v as usize] += 1;
            if v == label {
                s.pred_matched_px += 1;
            }
        }
    });
    for &i in &truth.by_label[label as usize] {
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        let hit = ((y - r).max(0)..=(y + r).min(h - 1)).any(|yy| {
            let row = (yy * w) as usize;
            ((x - r).max(0)..=(x + r).min(w - 1)).any(|xx| p[row + xx as usize] != 0)
        });
        if hit {
            s.truth_matched_px += 1;
        }
    }
    s
}

/// [`score_mask`] against a label mask whose pixels are not gathered yet: gathers them, for a
/// one-off score (a frame scored for several trackers gathers once with [`LabelPixels::new`]).
/// `label` is a conductor's label (>= 1: 0 is the background).
pub fn mask_score(pred: &GrayImage, labels: &GrayImage, label: u8, tol_px: u32) -> MaskScore {
    score_mask(pred, labels, &LabelPixels::new(labels), label, tol_px)
}
