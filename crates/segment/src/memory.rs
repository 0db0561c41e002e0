//! The line tracker's memory, shaped like SAM2's memory bank (paper §3.4.3).
//!
//! SAM2 keeps the prompted (conditioning) frames for good and a FIFO of the last N frames;
//! the paper forces the first frame to stay as a global anchor. The line tracker's memory is
//! the same shape with explicit contents instead of learned features: per remembered frame
//! the fitted centreline and the conductor's look (cross-section width and contrast, its
//! polarity being fixed at the anchor).
//!
//! Memory serves two purposes:
//! - **appearance**: the expected width and contrast are medians over the anchor(s) and the
//!   recent frames, so a snow-covered frame or a momentary crossing does not redefine what
//!   the conductor looks like, yet a slow change (clouds, dusk) is followed; the width
//!   samples of all remembered frames are pooled into the width profile along the image
//!   (the imaged width at a column hardly changes from frame to frame: the camera stands
//!   still and the conductor's distance changes by a few per cent as it gallops);
//! - **motion**: the centreline of the next frame is predicted per column by a least-squares
//!   polynomial in time (quadratic over the last four frames; linear or constant with fewer)
//!   through the remembered centrelines. Galloping is smooth at the analysis rate (0.1-3 Hz
//!   sampled at 10-15 fps), so this predicts to a fraction of a pixel, and the search band
//!   can stay narrow, which is both fast and keeps other conductors out.

use gallop_imgproc::curve::Curve;
use std::collections::VecDeque;

/// One remembered frame.
#[derive(Debug, Clone)]
pub struct FrameMemory {
    /// Frame index in the video.
    pub frame_index: usize,
    /// Frame time, seconds.
    pub t_s: f64,
    /// The fitted centreline.
    pub curve: Curve,
    /// Columns the centreline was supported on (first, last).
    pub u_range: [f64; 2],
    /// Vertical extent of the conductor across a column, px.
    pub width_px: f64,
    /// The width measured at sampled columns, `[u_px, width_px]` (empty where only the
    /// median `width_px` is measured): pooled over the memory, they give the width profile
    /// along the image that the mask is painted with.
    pub width_samples: Vec<[f64; 2]>,
    /// Bar-response contrast of the conductor (luma units).
    pub contrast: f32,
    /// Fraction of the expected columns that held the conductor.
    pub support: f64,
}

/// Anchor frames plus the last N frames.
#[derive(Debug, Clone)]
pub struct MemoryBank {
    capacity: usize,
    anchors: Vec<FrameMemory>,
    recent: VecDeque<FrameMemory>,
}

impl MemoryBank {
    /// An empty bank keeping the last `capacity` (N) frames besides its anchors.
    pub fn new(capacity: usize) -> Self {
        MemoryBank {
            capacity,
            anchors: Vec::new(),
            recent: VecDeque::with_capacity(capacity + 1),
        }
    }

    /// Removes everything.
    pub fn clear(&mut self) {
        self.anchors.clear();
        self.recent.clear();
    }

    /// Adds a conditioning frame (the prompted first frame, or a corrected frame): kept for
    /// good, and also the start of the recent history.
    pub fn add_anchor(&mut self, m: FrameMemory) {
        self.recent.clear();
        self.anchors.push(m.clone());
        self.push(m);
    }

    /// Adds a tracked frame, forgetting the oldest beyond N.
    pub fn push(&mut self, m: FrameMemory) {
        if self.capacity == 0 {
            return;
        }
        self.recent.push_back(m);
        while self.recent.len() > self.capacity {
            self.recent.pop_front();
        }
    }

    /// The anchors (first frame first).
    pub fn anchors(&self) -> &[FrameMemory] {
        &self.anchors
    }

    /// The recent frames, oldest first.
    pub fn recent(&self) -> impl DoubleEndedIterator<Item = &FrameMemory> + ExactSizeIterator {
        self.recent.iter()
    }

    /// The most recent frame (the anchor right after init).
    pub fn last(&self) -> Option<&FrameMemory> {
        self.recent.back().or(self.anchors.last())
    }

    /// Whether the bank is empty.
    pub fn is_empty(&self) -> bool {
        self.anchors.is_empty() && self.recent.is_empty()
    }

    fn all(&self) -> impl Iterator<Item = &FrameMemory> {
        self.anchors.iter().chain(self.recent.iter())
    }

    /// Expected width: median over anchors and recent frames.
    pub fn width_px(&self) -> f64 {
        median(self.all().map(|m| m.width_px).collect())
    }

    /// Every remembered frame's width samples (anchors, then recent frames).
    pub fn width_samples(&self) -> impl Iterator<Item = &[f64; 2]> {
        self.all().flat_map(|m| m.width_samples.iter())
    }

    /// Expected contrast: median over anchors and recent frames.
    pub fn contrast(&self) -> f32 {
        median(self.all().map(|m| m.contrast as f64).collect()) as f32
    }

    /// The column range the conductor is expected on: the union of the anchors' ranges and
    /// the last frame's (a conductor does not leave the image between frames, but part of it
    /// may be hidden for a while).
    pub fn u_range(&self) -> Option<[f64; 2]> {
        let mut r: Option<[f64; 2]> = None;
        for m in self.anchors.iter().chain(self.recent.back()) {
            r = Some(match r {
                None => m.u_range,
                Some([a, b]) => [a.min(m.u_range[0]), b.max(m.u_range[1])],
            });
        }
        r
    }

    /// Predicted centreline row at column `u` for time `t_s`, from the recent frames (at most
    /// four): quadratic in time with four, linear with two or three, the last value with one.
    pub fn predict(&self, u: f64, t_s: f64) -> Option<f64> {
        let n = self.recent.len().min(4);
        if n == 0 {
            return self.anchors.last().map(|m| m.curve.eval(u));
        }
        let hist: Vec<&FrameMemory> = self.recent.iter().rev().take(n).collect();
        let order = match n {
            1 => 0,
            2 | 3 => 1,
            _ => 2,
        };
        let t: Vec<f64> = hist.iter().map(|m| m.t_s - t_s).collect();
        let v: Vec<f64> = hist.iter().map(|m| m.curve.eval(u)).collect();
        Some(poly_at_zero(&t, &v, order))
    }

    /// The mean remembered centreline at column `u` (anchors and recent frames): where a
    /// galloping conductor is on average, the place to look after losing it.
    pub fn mean_at(&self, u: f64) -> Option<f64> {
        let (mut s, mut n) = (0.0, 0usize);
        for m in self.all() {
            s += m.curve.eval(u);
            n += 1;
        }
        (n > 0).then(|| s / n as f64)
    }

    /// The spread of the remembered centrelines at column `u` (max - min), px: how far the
    /// conductor has been seen to move there.
    pub fn spread_at(&self, u: f64) -> f64 {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for m in self.all() {
            let v = m.curve.eval(u);
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if hi >= lo {
            hi - lo
        } else {
            0.0
        }
    }
}

/// Value at t = 0 of the least-squares polynomial of `order` through `(t, v)`.
fn poly_at_zero(t: &[f64], v: &[f64], order: usize) -> f64 {
    if order == 0 || t.len() <= order {
        return v[0];
    }
    // Normal equations of a tiny (<= 3 unknowns) system, solved by Gaussian elimination;
    // times are scaled to O(1) for conditioning.
    let scale = t.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-9);
    let m = order + 1;
    let mut a = [[0.0f64; 4]; 3];
    for (ti, vi) in t.iter().zip(v) {
        let x = ti / scale;
        let pw = [1.0, x, x * x];
        for r in 0..m {
            for c in 0..m {
                a[r][c] += pw[r] * pw[c];
            }
            a[r][m] += pw[r] * vi;
        }
    }
    for col in 0..m {
        let piv = (col..m)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        if a[col][col].abs() < 1e-12 {
            return v[0];
        }
        let pivot_row = a[col];
        for (r, row) in a.iter_mut().enumerate().take(m) {
            if r != col {
                let f = row[col] / pivot_row[col];
                for (x, p) in row.iter_mut().zip(pivot_row.iter()).take(m + 1).skip(col) {
                    *x -= f * p;
                }
            }
        }
    }
    a[0][m] / a[0][0]
}

fn median(mut x: Vec<f64>) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    gallop_imgproc::stats::median_in_place(&mut x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_imgproc::curve::CurveModel;

    fn flat(v: f64, t_s: f64) -> FrameMemory {
        let u = [0.0, 50.0, 100.0];
        let curve = CurveModel::Polynomial { order: 1 }
            .fit(&u, &[v; 3], &[1.0; 3], [0.0, 100.0])
            .unwrap();
        FrameMemory {
            frame_index: (t_s * 10.0) as usize,
            t_s,
            curve,
            u_range: [0.0, 100.0],
            width_px: 2.0,
            width_samples: Vec::new(),
            contrast: 0.2,
            support: 1.0,
        }
    }

    #[test]
    fn keeps_the_anchor_and_the_last_n() {
        let mut m = MemoryBank::new(3);
        m.add_anchor(flat(10.0, 0.0));
        for k in 1..10 {
            m.push(flat(10.0 + k as f64, k as f64 * 0.1));
        }
        assert_eq!(m.anchors().len(), 1);
        assert_eq!(m.recent().len(), 3);
        assert_eq!(m.recent().next().unwrap().frame_index, 7);
        assert!((m.spread_at(50.0) - 9.0).abs() < 1e-6);
    }

    #[test]
    fn predicts_a_sinusoid_to_a_fraction_of_a_pixel() {
        // 20 px amplitude at 0.5 Hz, sampled at 12.5 fps.
        let f = |t: f64| 100.0 + 20.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
        let mut m = MemoryBank::new(6);
        m.add_anchor(flat(f(0.0), 0.0));
        let (mut worst, mut worst_still): (f64, f64) = (0.0, 0.0);
        for k in 1..40 {
            let t = k as f64 / 12.5;
            if k >= 4 {
                let p = m.predict(50.0, t).unwrap();
                worst = worst.max((p - f(t)).abs());
                let still = m.last().unwrap().curve.eval(50.0);
                worst_still = worst_still.max((still - f(t)).abs());
            }
            m.push(flat(f(t), t));
        }
        // The conductor moves up to 5 px per frame; the prediction misses by a tenth of that.
        assert!(worst < 0.6, "worst prediction error {worst} px");
        assert!(worst_still > 8.0 * worst, "{worst_still} vs {worst}");
    }
}
