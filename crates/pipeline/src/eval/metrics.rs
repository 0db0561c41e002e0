//! The metric definitions of `gallop eval`, on plain masks, polylines and flags, so each can be
//! checked on tiny hand-made inputs.
//!
//! - [`LabelPixels`] + [`score_mask`]: raw and 1-px-tolerant IoU, precision and recall of one
//!   predicted mask against one truth label, and how many of the predicted pixels touch each
//!   truth label (for identity);
//! - [`centreline_distance_px`]: mean perpendicular distance of the truth centreline from the
//!   fitted one;
//! - [`JitterAccumulator`]: static-edge jitter, the temporal spread of the signed
//!   fitted-minus-truth offset at fixed image columns;
//! - [`IdentityCounter`]: ID switches;
//! - [`RecoveryCounter`]: frames to recover after an occlusion ends.
//!
//! Why a tolerant IoU: conductors under 3 px wide make raw pixel IoU a measure of +-1 px
//! quantisation, not of tracking (a one-pixel trace shifted by one row scores 0). As the
//! boundary F-measure does, a predicted pixel counts as matched when a truth pixel lies within
//! `tol_px` of it (Chebyshev distance, i.e. in its (2 tol + 1)^2 window), and a truth pixel
//! when a predicted one does. With `tol_px = 0` every tolerant score equals its raw one.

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

/// Linear interpolation of a polyline ordered by u at column `u`; `None` outside its range.
pub fn v_at(line: &[[f64; 2]], u: f64) -> Option<f64> {
    let n = line.len();
    if n < 2 || u < line[0][0] || u > line[n - 1][0] {
        return None;
    }
    let k = line.partition_point(|p| p[0] < u).clamp(1, n - 1);
    let (a, b) = (line[k - 1], line[k]);
    let du = b[0] - a[0];
    Some(if du > 1e-12 {
        a[1] + (u - a[0]) / du * (b[1] - a[1])
    } else {
        0.5 * (a[1] + b[1])
    })
}

/// A polyline sorted by u (truth centrelines are ordered by span station, which is u order
/// unless the camera looks almost along the span).
pub fn sorted_by_u(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut v = points.to_vec();
    v.sort_by(|a, b| a[0].total_cmp(&b[0]));
    v
}

/// Mean perpendicular distance (px) from the truth centreline points to the fitted
/// centreline (both ordered by u; the fitted one linearly interpolated), over the truth
/// points within the fitted u range; `None` when they do not overlap.
pub fn centreline_distance_px(fitted: &[[f64; 2]], truth: &[[f64; 2]]) -> Option<f64> {
    if fitted.len() < 2 {
        return None;
    }
    let mut sum = 0.0;
    let mut n = 0usize;
    for p in truth {
        let Some(v) = v_at(fitted, p[0]) else {
            continue;
        };
        let k = fitted
            .partition_point(|q| q[0] < p[0])
            .clamp(1, fitted.len() - 1);
        let (a, b) = (fitted[k - 1], fitted[k]);
        let slope = (b[1] - a[1]) / (b[0] - a[0]).max(1e-12);
        sum += (p[1] - v).abs() / (1.0 + slope * slope).sqrt();
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}

/// Static-edge jitter of one conductor.
///
/// At fixed image columns `u_j` (chosen once per clip), every frame with both a fitted and a
/// truth centreline there gives the signed offset `e_j(t) = v_fit(u_j, t) - v_truth(u_j, t)`.
/// Its mean over time (a constant bias: the fitted centre sits a little off the true one) is
/// removed, and the jitter is the root mean over columns of the temporal variance:
/// `sqrt(mean_j var_t e_j(t))`, pixels. A column seen on fewer than half the frames (or fewer
/// than 3) is left out, so a conductor lost for a while does not count its few frames as
/// "stable". This is how much a fitted centreline wobbles against the truth from frame to
/// frame; galloping itself cancels because the truth moves with it.
#[derive(Debug, Clone, PartialEq)]
pub struct JitterAccumulator {
    columns_u_px: Vec<f64>,
    /// Welford state per column: (n, mean, M2).
    stats: Vec<(usize, f64, f64)>,
    frames: usize,
}

impl JitterAccumulator {
    /// Measures at these columns.
    pub fn new(columns_u_px: Vec<f64>) -> Self {
        let n = columns_u_px.len();
        JitterAccumulator {
            columns_u_px,
            stats: vec![(0, 0.0, 0.0); n],
            frames: 0,
        }
    }

    /// `count` columns spread evenly over the central 80 % of `[u0, u1]`.
    pub fn spread(u0: f64, u1: f64, count: usize) -> Self {
        let (a, b) = (u0 + 0.1 * (u1 - u0), u1 - 0.1 * (u1 - u0));
        let cols = (0..count)
            .map(|j| a + (b - a) * (j as f64 + 0.5) / count as f64)
            .collect();
        Self::new(cols)
    }

    /// Adds one frame: `fitted(u)` gives the fitted v at a column (`None` where it has none),
    /// `truth` is the truth polyline sorted by u. A frame without a fitted centreline still
    /// counts towards the frames a column should have been seen on.
    pub fn push(&mut self, fitted: Option<&dyn Fn(f64) -> Option<f64>>, truth: &[[f64; 2]]) {
        self.frames += 1;
        let Some(fitted) = fitted else {
            return;
        };
        for (j, &u) in self.columns_u_px.iter().enumerate() {
            if let (Some(vf), Some(vt)) = (fitted(u), v_at(truth, u)) {
                let e = vf - vt;
                let (n, mean, m2) = &mut self.stats[j];
                *n += 1;
                let d = e - *mean;
                *mean += d / *n as f64;
                *m2 += d * (e - *mean);
            }
        }
    }

    /// The jitter, px; `None` when no column was seen often enough.
    pub fn jitter_px(&self) -> Option<f64> {
        let need = (self.frames / 2).max(3);
        let vars: Vec<f64> = self
            .stats
            .iter()
            .filter(|s| s.0 >= need)
            .map(|&(n, _, m2)| m2 / (n - 1) as f64)
            .collect();
        (!vars.is_empty()).then(|| (vars.iter().sum::<f64>() / vars.len() as f64).sqrt())
    }

    /// Mean over the used columns of the removed bias (signed, px): how far the fitted
    /// centre sits from the true one on average (+ = below it in the image).
    pub fn bias_px(&self) -> Option<f64> {
        let need = (self.frames / 2).max(3);
        let means: Vec<f64> = self
            .stats
            .iter()
            .filter(|s| s.0 >= need)
            .map(|s| s.1)
            .collect();
        (!means.is_empty()).then(|| means.iter().sum::<f64>() / means.len() as f64)
    }
}

/// ID switches of one tracker.
///
/// Each frame the tracker's mask is given an identity ([`MaskScore::identity`]: the truth
/// label most of its pixels touch). The tracker starts on its own conductor; every change of
/// identity from the last known one is a switch (so going onto another conductor and coming
/// back counts two). A frame whose mask touches no conductor (lost, empty, on clutter) keeps
/// the last identity: losing a conductor is counted by track success, not here.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentityCounter {
    own: u8,
    current: u8,
    switches: usize,
    frames_on_other: usize,
}

impl IdentityCounter {
    /// A tracker of label `own`.
    pub fn new(own: u8) -> Self {
        IdentityCounter {
            own,
            current: own,
            switches: 0,
            frames_on_other: 0,
        }
    }

    /// Adds one frame's identity.
    pub fn push(&mut self, identity: Option<u8>) {
        if let Some(id) = identity {
            if id != self.current {
                self.switches += 1;
                self.current = id;
            }
        }
        if self.current != self.own {
            self.frames_on_other += 1;
        }
    }

    /// Identity changes so far.
    pub fn switches(&self) -> usize {
        self.switches
    }

    /// Frames on which the tracker followed another conductor.
    pub fn frames_on_other(&self) -> usize {
        self.frames_on_other
    }
}

/// Frames to recover after occlusions end.
///
/// For an occlusion ending at `end_s`, counting starts at the first analysed frame after
/// `end_s` and stops at the first frame on which the tracker is good again (the caller's
/// test, e.g. present with a close centreline); the count is in video frames between the two
/// (0 when it is good on the first frame after the occlusion). An occlusion with no good
/// frame after it by the end of the clip has recovery `None` (never recovered).
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveryCounter {
    /// Per occlusion: its end time, the first frame index after it, and the recovery.
    pending: Vec<(f64, Option<usize>, Option<usize>)>,
}

impl RecoveryCounter {
    /// Counts recoveries after occlusions ending at these times (seconds).
    pub fn new(ends_s: &[f64]) -> Self {
        RecoveryCounter {
            pending: ends_s.iter().map(|&e| (e, None, None)).collect(),
        }
    }

    /// Adds one analysed frame (video index, time, whether the tracker is good on it).
    pub fn push(&mut self, index: usize, t_s: f64, good: bool) {
        for (end_s, first, done) in &mut self.pending {
            if done.is_some() || t_s <= *end_s {
                continue;
            }
            let start = *first.get_or_insert(index);
            if good {
                *done = Some(index - start);
            }
        }
    }

    /// Per occlusion (in the given order), the frames it took to recover; `None`: never (or
    /// the clip ended before the occlusion did).
    pub fn recoveries(&self) -> Vec<Option<usize>> {
        self.pending.iter().map(|p| p.2).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    fn row_mask(w: u32, h: u32, rows: &[u32], value: u8) -> GrayImage {
        let mut m = GrayImage::new(w, h);
        for &r in rows {
            for u in 0..w {
                m.put_pixel(u, r, Luma([value]));
            }
        }
        m
    }

    fn score(pred: &GrayImage, labels: &GrayImage, label: u8, tol: u32) -> MaskScore {
        score_mask(pred, labels, &LabelPixels::new(labels), label, tol)
    }

    #[test]
    fn iou_raw_and_tolerant_on_hand_made_masks() {
        // Truth: conductor 0 (label 1) on row 10, 50 px long.
        let labels = row_mask(50, 20, &[10], 1);
        // Exact prediction: everything 1.
        let s = score(&row_mask(50, 20, &[10], 255), &labels, 1, 1);
        assert_eq!((s.iou(), s.iou_tolerant()), (Some(1.0), Some(1.0)));
        // One row off: raw 0, tolerant 1 (every pixel within 1 px of the other mask).
        let s = score(&row_mask(50, 20, &[11], 255), &labels, 1, 1);
        assert_eq!(s.iou(), Some(0.0));
        assert_eq!(s.iou_tolerant(), Some(1.0));
        assert_eq!(s.precision_tolerant(), Some(1.0));
        // Two rows off: out of tolerance too.
        let s = score(&row_mask(50, 20, &[12], 255), &labels, 1, 1);
        assert_eq!((s.iou(), s.iou_tolerant()), (Some(0.0), Some(0.0)));
        // Three rows predicted around the truth row: raw IoU 1/3, precision 1/3, recall 1;
        // tolerant: all 150 predicted and all 50 truth pixels matched.
        let s = score(&row_mask(50, 20, &[9, 10, 11], 255), &labels, 1, 1);
        assert!((s.iou().unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.precision().unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.recall(), Some(1.0));
        assert_eq!(s.iou_tolerant(), Some(1.0));
        // Zero tolerance makes the tolerant scores the raw ones.
        let s = score(&row_mask(50, 20, &[9, 10, 11], 255), &labels, 1, 0);
        assert!((s.iou_tolerant().unwrap() - s.iou().unwrap()).abs() < 1e-12);
        // Half the truth predicted: IoU 0.5, precision 1, recall 0.5.
        let mut half = GrayImage::new(50, 20);
        for u in 0..25 {
            half.put_pixel(u, 10, Luma([255]));
        }
        let s = score(&half, &labels, 1, 0);
        assert_eq!(
            (s.iou(), s.precision(), s.recall()),
            (Some(0.5), Some(1.0), Some(0.5))
        );
        // Nothing predicted: IoU 0, precision undefined, recall 0.
        let s = score(&GrayImage::new(50, 20), &labels, 1, 1);
        assert_eq!(
            (s.iou(), s.precision(), s.recall()),
            (Some(0.0), None, Some(0.0))
        );
        // Neither: undefined, not 1.
        let s = score(&GrayImage::new(50, 20), &labels, 2, 1);
        assert_eq!(s.iou(), None);
    }

    #[test]
    fn identity_follows_the_label_most_pixels_touch() {
        // Conductor 0 (label 1) on row 5, conductor 1 (label 2) on row 15.
        let mut labels = row_mask(40, 20, &[5], 1);
        for u in 0..40 {
            labels.put_pixel(u, 15, Luma([2]));
        }
        let on_own = score(&row_mask(40, 20, &[5], 255), &labels, 1, 1);
        assert_eq!(on_own.identity(1), Some(1));
        let on_other = score(&row_mask(40, 20, &[16], 255), &labels, 1, 1);
        assert_eq!(on_other.identity(1), Some(2));
        assert_eq!(on_other.touches[2], 40);
        let on_nothing = score(&row_mask(40, 20, &[10], 255), &labels, 1, 1);
        assert_eq!(on_nothing.identity(1), None);
        // A tie goes to the tracker's own conductor.
        let both = score(&row_mask(40, 20, &[5, 15], 255), &labels, 1, 1);
        assert_eq!(both.identity(1), Some(1));
    }

    #[test]
    fn an_id_switch_is_counted_at_each_change_of_identity() {
        let mut c = IdentityCounter::new(1);
        // On its own, lost for two frames (no identity), own again: no switch.
        for id in [Some(1), None, None, Some(1)] {
            c.push(id);
        }
        assert_eq!(c.switches(), 0);
        // Jumps to conductor 2 for three frames (one of them lost), then back: two switches.
        for id in [Some(2), None, Some(2), Some(1), Some(1)] {
            c.push(id);
        }
        assert_eq!(c.switches(), 2);
        assert_eq!(c.frames_on_other(), 3);
    }

    #[test]
    fn jitter_of_a_known_signal() {
        // The fitted line is the truth plus a constant bias of 0.7 px and an alternating
        // +-0.2 px wobble: the bias is removed, the jitter is the wobble's standard deviation
        // (sample form over 40 frames: 0.2 sqrt(40/39)).
        let truth: Vec<[f64; 2]> = (0..=100)
            .map(|u| [u as f64, 50.0 + 0.1 * u as f64])
            .collect();
        let mut j = JitterAccumulator::spread(0.0, 100.0, 8);
        for k in 0..40 {
            let wobble = if k % 2 == 0 { 0.2 } else { -0.2 };
            let fit = |u: f64| Some(50.0 + 0.1 * u + 0.7 + wobble);
            j.push(Some(&fit), &truth);
        }
        let want = 0.2 * (40.0f64 / 39.0).sqrt();
        assert!((j.jitter_px().unwrap() - want).abs() < 1e-9);
        assert!((j.bias_px().unwrap() - 0.7).abs() < 1e-9);
        // Frames without a centreline count against the columns: seen on 3 of 10 frames is
        // too few to call a jitter.
        let mut few = JitterAccumulator::spread(0.0, 100.0, 4);
        for k in 0..10 {
            let fit = |u: f64| Some(50.0 + 0.1 * u);
            few.push(
                (k < 3).then_some(&fit as &dyn Fn(f64) -> Option<f64>),
                &truth,
            );
        }
        assert_eq!(few.jitter_px(), None);
    }

    #[test]
    fn recovery_counts_video_frames_from_the_end_of_the_occlusion() {
        // Analysed every 2nd frame at 25 fps; occlusions end at 1.0 s and 3.0 s.
        let mut r = RecoveryCounter::new(&[1.0, 3.0, 9.0]);
        for idx in (0..100).step_by(2) {
            let t = idx as f64 / 25.0;
            // Bad from frame 20 to 29 (t 0.8..1.16), good otherwise.
            let good = !(20..30).contains(&idx);
            r.push(idx, t, good);
        }
        // First frame after 1.0 s is 26 (1.04 s); good again at 30: 4 frames. After 3.0 s
        // (frame 76) it is good at once: 0. The clip ends (3.96 s) before 9.0 s: None.
        assert_eq!(r.recoveries(), vec![Some(4), Some(0), None]);
    }

    #[test]
    fn centreline_distance_is_perpendicular_and_limited_to_the_overlap() {
        let fitted: Vec<[f64; 2]> = (0..11).map(|i| [i as f64 * 10.0, 5.0]).collect();
        let truth: Vec<[f64; 2]> = (0..30).map(|i| [i as f64 * 5.0, 6.5]).collect();
        assert!((centreline_distance_px(&fitted, &truth).unwrap() - 1.5).abs() < 1e-12);
        assert!(centreline_distance_px(&fitted, &[[500.0, 1.0]]).is_none());
        // A 45-degree line offset by 1 px vertically is 1/sqrt 2 px away.
        let diag: Vec<[f64; 2]> = (0..11).map(|i| [i as f64, i as f64]).collect();
        let t: Vec<[f64; 2]> = (2..8).map(|i| [i as f64, i as f64 + 1.0]).collect();
        let d = centreline_distance_px(&diag, &t).unwrap();
        assert!((d - 0.5f64.sqrt()).abs() < 1e-12);
    }
}
