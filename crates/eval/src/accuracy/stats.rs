//! The statistics of a row over its seeds.

use super::rows::Row;
use super::seed::SeedOutcome;
use serde::Serialize;

/// Errors and coverage of one quantity over a row.
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Values measured.
    pub n: usize,
    /// Values not measurable.
    pub missing: usize,
    /// Sum of |measured - true|.
    pub sum_abs: f64,
    /// Largest |measured - true|.
    pub max_abs: f64,
    /// Sum of measured - true.
    pub sum_signed: f64,
    /// Intervals that hold the truth.
    pub covered: usize,
    /// Values with an interval.
    pub with_ci: usize,
}

impl Stat {
    /// Adds one measured value (`None`: not measurable) against its truth and interval.
    pub fn add(&mut self, value: Option<f64>, truth: f64, ci: Option<[f64; 2]>) {
        match value {
            None => self.missing += 1,
            Some(v) => {
                let e = v - truth;
                self.n += 1;
                self.sum_abs += e.abs();
                self.sum_signed += e;
                self.max_abs = self.max_abs.max(e.abs());
                if let Some([lo, hi]) = ci {
                    self.with_ci += 1;
                    if lo <= truth && truth <= hi {
                        self.covered += 1;
                    }
                }
            }
        }
    }
    /// Mean |error| (0 when nothing was measured).
    pub fn mean_abs(&self) -> f64 {
        self.sum_abs / self.n.max(1) as f64
    }
    /// Mean signed error.
    pub fn bias(&self) -> f64 {
        self.sum_signed / self.n.max(1) as f64
    }
    /// Share of the intervals that hold the truth.
    pub fn coverage(&self) -> f64 {
        self.covered as f64 / self.with_ci.max(1) as f64
    }
    /// "mean / max" for a table, with the count not measurable.
    pub fn cell(&self) -> String {
        if self.n == 0 {
            return "n/a".into();
        }
        let miss = if self.missing > 0 {
            format!(" ({} n/m)", self.missing)
        } else {
            String::new()
        };
        format!("{:.3} / {:.3}{miss}", self.mean_abs(), self.max_abs)
    }
    /// Pools another row's values.
    pub fn merge(&mut self, o: &Stat) {
        self.n += o.n;
        self.missing += o.missing;
        self.sum_abs += o.sum_abs;
        self.sum_signed += o.sum_signed;
        self.max_abs = self.max_abs.max(o.max_abs);
        self.covered += o.covered;
        self.with_ci += o.with_ci;
    }
}

/// One row's statistics over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RowStats {
    /// The row's name.
    pub row: String,
    /// Its camera elevation, degrees.
    pub elevation_deg: f64,
    /// Whether its galloping is in-plane (the targets apply).
    pub in_plane: bool,
    /// Seeds measured.
    pub seeds: usize,
    /// Amplitude error per mapping (pixel, ipm-elt, span-plane).
    pub amplitude: [Stat; 3],
    /// Span-plane amplitude bias (mean signed error), metres.
    pub amplitude_bias_m: f64,
    /// Span-plane frequency error, Hz.
    pub frequency: Stat,
    /// Span-plane minimum-spacing error, metres.
    pub spacing: Stat,
    /// Share of seeds where ipm-elt took its pitch from the vanishing point.
    pub ipm_vp_pitch_share: f64,
    /// The paper's Table 5 without IPM, metres.
    pub paper_without_ipm_m: Option<f64>,
    /// The paper's Table 5 with IPM + ELT, metres.
    pub paper_ipm_elt_m: Option<f64>,
}

/// A row's statistics from its seeds' outcomes, in seed order.
pub(super) fn row_stats<'a>(
    row: &Row,
    outcomes: impl Iterator<Item = &'a SeedOutcome>,
) -> RowStats {
    let mut amp = [Stat::default(); 3];
    let mut freq = Stat::default();
    let mut spacing = Stat::default();
    let mut vp = 0usize;
    let mut seeds = 0usize;
    for o in outcomes {
        seeds += 1;
        vp += o.ipm_vp_pitch as usize;
        for (mi, per) in o.amplitude.iter().enumerate() {
            for (c, v) in per.iter().enumerate() {
                let ci = (mi == 2).then(|| o.amp_ci[c]).flatten();
                amp[mi].add(*v, o.amplitude_truth[c], ci);
            }
        }
        for (c, f) in o.frequency.iter().enumerate() {
            freq.add(f.map(|f| f.0), o.frequency_truth[c], f.map(|f| f.1));
        }
        for (p, s) in o.spacing.iter().enumerate() {
            spacing.add(s.map(|s| s.0), o.spacing_truth[p], s.map(|s| s.1));
        }
    }
    RowStats {
        row: row.name.into(),
        elevation_deg: row.elevation_deg,
        in_plane: row.in_plane,
        seeds,
        amplitude_bias_m: amp[2].bias(),
        amplitude: amp,
        frequency: freq,
        spacing,
        ipm_vp_pitch_share: vp as f64 / seeds.max(1) as f64,
        paper_without_ipm_m: row.paper.map(|p| p.0),
        paper_ipm_elt_m: row.paper.map(|p| p.1),
    }
}
