//! The operator's input for a simulated clip, taken from its truth: one tap per phase
//! conductor on frame 0 (moved off the line by a seeded error, so adsorption has work to do),
//! the laser conductor, and the conductors' planes; and the prompt-accuracy trial (many
//! seeded taps per conductor through stage 1).

use super::clip::EvalOptions;
use super::EvalError;
use crate::run::Taps;
use gallop_capture::truth::Truth;
use gallop_capture::LumaImage;
use gallop_geometry::PlaneSpec;
use gallop_prompt::{adsorb, AdsorbConfig};
use gallop_sim::rng::hash_u64;
use gallop_sim::Scene;
use serde::Serialize;

/// How far taps land from the true centreline, measured along the line's normal (a miss along
/// the line changes nothing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TapError {
    /// Uniform in `[0, max_px]`, random side (seeded per clip and conductor).
    Random {
        /// Largest miss, px.
        max_px: f64,
    },
    /// Exactly `px`, random side: the ablation's "prompt placement error".
    Fixed {
        /// The miss, px.
        px: f64,
    },
}

/// Taps (and what goes with them) for one clip.
#[derive(Debug, Clone, Serialize)]
pub struct TruthTaps {
    /// Scene conductor id of each tap, in tap order (phases seen on frame 0; ground wires are
    /// not tapped, as an operator measures phases).
    pub conductors: Vec<usize>,
    /// The taps.
    pub taps: Taps,
    /// The point on the true frame-0 centreline each tap was moved off.
    pub on_line_px: Vec<[f64; 2]>,
    /// Signed miss of each tap along the line's normal, px.
    pub miss_px: Vec<f64>,
    /// Which tap is on the conductor the laser is aimed at.
    pub laser_tap: usize,
    /// One plane per tap for the geometry stage.
    #[serde(skip)]
    pub planes: Vec<PlaneSpec>,
    /// Each tap's plane offset from the laser conductor's plane, metres (+ = farther).
    pub plane_offsets_m: Vec<f64>,
}

/// A uniform number in `[0, 1)` from a seed and a purpose: a stateless stream, so adding a
/// draw in one place never shifts another's numbers.
pub fn unit(seed: u64, purpose: u64, k: u64) -> f64 {
    let h = hash_u64(seed ^ hash_u64(purpose ^ hash_u64(k.wrapping_add(0x7a95))));
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Distance from `p` to a polyline (its segments).
pub fn distance_to_polyline(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    match line.len() {
        0 => f64::INFINITY,
        1 => (p[0] - line[0][0]).hypot(p[1] - line[0][1]),
        _ => line
            .windows(2)
            .map(|s| {
                let (a, b) = (s[0], s[1]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let l2 = dx * dx + dy * dy;
                let t = if l2 > 0.0 {
                    (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
            })
            .fold(f64::INFINITY, f64::min),
    }
}

/// The point of a polyline nearest to column `u` and the unit normal there (pointing down
/// the image, +v, for a near-horizontal line).
fn point_and_normal(line: &[[f64; 2]], u: f64) -> ([f64; 2], [f64; 2]) {
    let k = (0..line.len())
        .min_by(|&a, &b| (line[a][0] - u).abs().total_cmp(&(line[b][0] - u).abs()))
        .unwrap_or(0);
    let (a, b) = (line[k.saturating_sub(1)], line[(k + 1).min(line.len() - 1)]);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l = dx.hypot(dy).max(1e-12);
    let mut n = [-dy / l, dx / l];
    if n[1] < 0.0 {
        n = [-n[0], -n[1]];
    }
    (line[k], n)
}

/// Frame-0 truth centrelines by scene conductor id (empty where not in view).
fn frame0_lines(truth: &Truth) -> Result<&[gallop_capture::truth::ProjectedCentreline], EvalError> {
    truth
        .frames
        .first()
        .map(|f| f.centrelines.as_slice())
        .ok_or_else(|| EvalError::Invalid("truth has no frames".into()))
}

/// The taps an operator would give on frame 0, from the truth.
///
/// Each phase conductor in view on frame 0 is tapped, in scene order, at the point of its
/// true centreline nearest to the first of the columns 50, 40, 60, 30, 70, 20, 80 % of the
/// width where every other conductor is at least 45 px away (more than any tap error, so the
/// tap is always nearer its own conductor), then moved along the normal by the seeded error.
/// Planes: the laser conductor's plane is placed by the laser; a phase whose true plane is the
/// laser conductor's (a vertical arrangement) is said to share it; a phase beside it is given
/// its true horizontal offset, as an operator would take it from the line's drawings. That
/// offset is an input, not a measurement, and the report says so.
pub fn taps_from_truth(
    truth: &Truth,
    scene: &Scene,
    image_size: (u32, u32),
    error: TapError,
    seed: u64,
) -> Result<TruthTaps, EvalError> {
    let lines = frame0_lines(truth)?;
    let (w, h) = (image_size.0 as f64, image_size.1 as f64);
    let laser = truth.laser_target.conductor;
    if scene.conductors.len() != truth.conductors.len() {
        return Err(EvalError::Invalid(format!(
            "truth lists {} conductors but its scene {}",
            truth.conductors.len(),
            scene.conductors.len()
        )));
    }
    let plane_y = |c: usize| 0.5 * (scene.conductors[c].a_y_m + scene.conductors[c].b_y_m);
    let mut out = TruthTaps {
        conductors: Vec::new(),
        taps: Taps::default(),
        on_line_px: Vec::new(),
        miss_px: Vec::new(),
        laser_tap: usize::MAX,
        planes: Vec::new(),
        plane_offsets_m: Vec::new(),
    };
    for (c, ct) in truth.conductors.iter().enumerate() {
        let line = &lines.get(c).map(|l| l.points_px.as_slice()).unwrap_or(&[]);
        if ct.ground_wire || line.len() < 2 {
            continue;
        }
        let others: Vec<&[[f64; 2]]> = (0..lines.len())
            .filter(|&o| o != c)
            .map(|o| lines[o].points_px.as_slice())
            .collect();
        let separation = |p: [f64; 2]| {
            others
                .iter()
                .map(|l| distance_to_polyline(p, l))
                .fold(f64::INFINITY, f64::min)
        };
        let inside = |p: [f64; 2]| p[0] > 25.0 && p[0] < w - 25.0 && p[1] > 25.0 && p[1] < h - 25.0;
        let candidates: Vec<([f64; 2], [f64; 2])> = [0.5, 0.4, 0.6, 0.3, 0.7, 0.2, 0.8]
            .iter()
            .map(|f| point_and_normal(line, f * w))
            .collect();
        let (p, n) = candidates
            .iter()
            .copied()
            .find(|(p, _)| inside(*p) && separation(*p) >= 45.0)
            .unwrap_or_else(|| {
                candidates
                    .iter()
                    .copied()
                    .max_by(|a, b| separation(a.0).total_cmp(&separation(b.0)))
                    .expect("seven candidates")
            });
        let side = if unit(seed, 0x51de, c as u64) < 0.5 {
            -1.0
        } else {
            1.0
        };
        let miss = side
            * match error {
                TapError::Random { max_px } => max_px * unit(seed, 0x3155, c as u64),
                TapError::Fixed { px } => px,
            };
        let tap = [
            (p[0] + miss * n[0]).clamp(0.0, w - 1.0),
            (p[1] + miss * n[1]).clamp(0.0, h - 1.0),
        ];
        if c == laser {
            out.laser_tap = out.conductors.len();
        }
        out.conductors.push(c);
        out.on_line_px.push(p);
        out.miss_px.push(miss);
        out.taps.clicks_px.push(tap);
        out.plane_offsets_m.push(plane_y(c) - plane_y(laser));
    }
    if out.laser_tap == usize::MAX {
        return Err(EvalError::Invalid(format!(
            "the laser conductor {laser} is not a phase in view on frame 0: nothing to range"
        )));
    }
    out.planes = out
        .plane_offsets_m
        .iter()
        .enumerate()
        .map(|(i, &off)| {
            if i == out.laser_tap {
                PlaneSpec::Laser
            } else if off.abs() < 1e-6 {
                PlaneSpec::SameAsLaser
            } else {
                PlaneSpec::OffsetFromLaser { offset_m: off }
            }
        })
        .collect();
    Ok(out)
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_distance_and_unit_stream() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert!((distance_to_polyline([5.0, 3.0], &line) - 3.0).abs() < 1e-12);
        assert!((distance_to_polyline([13.0, 5.0], &line) - 3.0).abs() < 1e-12);
        assert!((distance_to_polyline([-3.0, -4.0], &line) - 5.0).abs() < 1e-12);
        let xs: Vec<f64> = (0..1000).map(|k| unit(7, 1, k)).collect();
        assert!(xs.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = xs.iter().sum::<f64>() / 1000.0;
        assert!((mean - 0.5).abs() < 0.05, "mean {mean}");
        assert_eq!(unit(7, 1, 3), unit(7, 1, 3));
        assert_ne!(unit(7, 1, 3), unit(8, 1, 3));
    }

    #[test]
    fn taps_land_on_phases_off_by_the_error() {
        let scene = Scene::preset("huaian", 1)
            .unwrap()
            .with_overrides(&["frames=2".into()])
            .unwrap();
        let sim = gallop_sim::Simulation::new(&scene).unwrap();
        let truth = sim.truth();
        let k = sim.intrinsics();
        let t = taps_from_truth(
            &truth,
            &scene,
            (k.width, k.height),
            TapError::Fixed { px: 7.0 },
            3,
        )
        .unwrap();
        // Three phases, the ground wire is not tapped.
        assert_eq!(t.conductors, vec![0, 1, 2]);
        assert_eq!(t.conductors[t.laser_tap], truth.laser_target.conductor);
        assert!(matches!(t.planes[t.laser_tap], PlaneSpec::Laser));
        for (i, &c) in t.conductors.iter().enumerate() {
            let d = distance_to_polyline(
                t.taps.clicks_px[i],
                &truth.frames[0].centrelines[c].points_px,
            );
            assert!((d - 7.0).abs() < 0.3, "tap {i} is {d} px off");
            assert_eq!(t.miss_px[i].abs(), 7.0);
        }
    }
}
