//! Per-tracker accumulators fed one analysed frame at a time: static-edge jitter, ID switches,
//! recovery after occlusions.

use super::line::v_at;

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
/// Each frame the tracker's mask is given an identity ([`MaskScore::identity`](super::MaskScore::identity): the truth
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
