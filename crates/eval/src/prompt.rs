//! Stage 1 alone: the prompt-accuracy trial, many seeded taps per conductor on frame 0
//! through line-centre adsorption, scored against the true centreline.

use crate::error::EvalError;
use crate::operator::{distance_to_polyline, frame0_lines, point_and_normal, unit};
use crate::options::EvalOptions;
use gallop_capture::truth::Truth;
use gallop_capture::LumaImage;
use gallop_prompt::{adsorb, AdsorbConfig};
use serde::Serialize;

/// The share of taps whose P_center lands within a distance of the true centreline.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PromptAccuracy {
    /// Taps tried.
    pub taps: usize,
    /// Taps whose P_center is within `within_px` of the truth.
    pub hits: usize,
    /// The distance that counts as a hit, px.
    pub within_px: f64,
    /// Per miss band `[lo, hi)` px (the last closed): taps and hits.
    pub bands: Vec<PromptBand>,
    /// The first few misses, to look at.
    pub misses: Vec<PromptMiss>,
}

/// Taps and hits for misses in one band.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PromptBand {
    /// Band start, px.
    pub lo_px: f64,
    /// Band end, px.
    pub hi_px: f64,
    /// Taps in the band.
    pub taps: usize,
    /// Hits among them.
    pub hits: usize,
}

/// One tap whose P_center was not on its conductor.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PromptMiss {
    /// Scene conductor id.
    pub conductor: usize,
    /// Where the tap was.
    pub tap_px: [f64; 2],
    /// Its miss along the normal, px.
    pub miss_px: f64,
    /// P_center, or `None` when adsorption refused the tap.
    pub centre_px: Option<[f64; 2]>,
    /// Distance of P_center from the truth, px (infinite when refused).
    pub distance_px: f64,
    /// The refusal, if any.
    pub error: Option<String>,
}

impl PromptAccuracy {
    /// `hits / taps`.
    pub fn share(&self) -> Option<f64> {
        (self.taps > 0).then(|| self.hits as f64 / self.taps as f64)
    }

    /// Adds another trial's counts.
    pub fn merge(&mut self, other: &PromptAccuracy) {
        self.taps += other.taps;
        self.hits += other.hits;
        self.within_px = other.within_px;
        if self.bands.is_empty() {
            self.bands = other
                .bands
                .iter()
                .map(|b| PromptBand {
                    taps: 0,
                    hits: 0,
                    ..*b
                })
                .collect();
        }
        for (a, b) in self.bands.iter_mut().zip(&other.bands) {
            a.taps += b.taps;
            a.hits += b.hits;
        }
        self.misses.extend(
            other
                .misses
                .iter()
                .take(8usize.saturating_sub(self.misses.len()))
                .cloned(),
        );
    }
}

/// The prompt-accuracy trial on frame 0: `opts.prompt_taps` taps on each tapped conductor, at
/// seeded random places along its true centreline (inside the image by 25 px, and at least
/// `prompt_max_miss_px + 20` px from every other conductor, so each tap is unambiguously
/// nearer its own), each missed along the normal by a seeded uniform distance in
/// `[0, prompt_max_miss_px]`, either side. Each goes through stage 1 exactly as `Run` adsorbs
/// a tap ([`adsorb`] with the run's settings, no negative taps); a hit is a P_center within
/// `prompt_within_px` of the truth polyline; a refused tap is a miss.
pub fn prompt_accuracy(
    luma: &LumaImage,
    truth: &Truth,
    conductors: &[usize],
    cfg: &AdsorbConfig,
    opts: &EvalOptions,
    seed: u64,
) -> Result<PromptAccuracy, EvalError> {
    let (per_conductor, max_miss_px, within_px) = (
        opts.prompt_taps,
        opts.prompt_max_miss_px,
        opts.prompt_within_px,
    );
    let lines = frame0_lines(truth)?;
    let (w, h) = (luma.width() as f64, luma.height() as f64);
    let bands = 4;
    let mut acc = PromptAccuracy {
        within_px,
        bands: (0..bands)
            .map(|b| PromptBand {
                lo_px: max_miss_px * b as f64 / bands as f64,
                hi_px: max_miss_px * (b + 1) as f64 / bands as f64,
                taps: 0,
                hits: 0,
            })
            .collect(),
        ..PromptAccuracy::default()
    };
    for &c in conductors {
        let line = lines[c].points_px.as_slice();
        if line.len() < 2 {
            continue;
        }
        let (u0, u1) = (
            line[0][0].min(line[line.len() - 1][0]),
            line[0][0].max(line[line.len() - 1][0]),
        );
        let mut draw = 0u64;
        for k in 0..per_conductor {
            // Rejection sampling of the place along the line (bounded: a conductor with no
            // admissible place simply gets fewer taps).
            let mut place = None;
            for _ in 0..200 {
                draw += 1;
                let u = u0 + (u1 - u0) * (0.05 + 0.9 * unit(seed, 0xa11 ^ c as u64, draw));
                let (p, n) = point_and_normal(line, u);
                let inside = p[0] > 25.0 && p[0] < w - 25.0 && p[1] > 25.0 && p[1] < h - 25.0;
                let clear = (0..lines.len())
                    .filter(|&o| o != c)
                    .all(|o| distance_to_polyline(p, &lines[o].points_px) >= max_miss_px + 20.0);
                if inside && clear {
                    place = Some((p, n));
                    break;
                }
            }
            let Some((p, n)) = place else {
                break;
            };
            let mag = max_miss_px * unit(seed, 0xd15 ^ c as u64, k as u64);
            let miss = if unit(seed, 0x5e1 ^ c as u64, k as u64) < 0.5 {
                -mag
            } else {
                mag
            };
            let tap = [p[0] + miss * n[0], p[1] + miss * n[1]];
            let (centre, error) = match adsorb(luma, 0, tap, &[], cfg) {
                Ok(a) => (Some(a.centre_px), None),
                Err(e) => (None, Some(e.to_string())),
            };
            let distance_px = centre.map_or(f64::INFINITY, |q| distance_to_polyline(q, line));
            let hit = distance_px <= within_px;
            acc.taps += 1;
            acc.hits += hit as usize;
            let b = ((mag / max_miss_px.max(1e-9) * bands as f64) as usize).min(bands - 1);
            acc.bands[b].taps += 1;
            acc.bands[b].hits += hit as usize;
            if !hit && acc.misses.len() < 8 {
                acc.misses.push(PromptMiss {
                    conductor: c,
                    tap_px: tap,
                    miss_px: miss,
                    centre_px: centre,
                    distance_px,
                    error,
                });
            }
        }
    }
    Ok(acc)
}
