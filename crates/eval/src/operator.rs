//! The one simulated operator: what a careful operator gives gallop for a simulated scene,
//! taken from the truth. `gallop demo`, `gallop eval`, both benches (`gallop bench accuracy`
//! takes only the laser conductor and the planes) and the tracker's tests and examples all
//! tap through [`Operator::taps`]; they differ only in where on each conductor the finger
//! lands and which conductors are tapped ([`Operator::demo`], [`Operator::eval`],
//! [`Operator::bench`], [`Operator::centre`]), each keeping the taps it always had.
//!
//! Besides the taps: which of them is on the conductor the laser is aimed at, and where each
//! tapped conductor's vertical plane lies relative to the laser conductor's. A phase whose
//! plane is the laser conductor's (a vertical arrangement) shares it; a phase beside it is
//! given its true horizontal offset, as an operator takes it from the line's drawings: an
//! input, not a measurement, and the report says so.
//!
//! What the operator sees is a [`Sighting`]: the true frame-0 centrelines, from a
//! [`Simulation`] (exact) or from a clip's `truth.json` (as written, rounded), so a preset in
//! memory and its capture folder are tapped from the same kind of data.

use crate::error::{EvalError, TruthError};
use gallop_capture::truth::{ProjectedCentreline, Truth};
use gallop_geometry::PlaneSpec;
pub use gallop_imgproc::polyline::distance_to_polyline;
use gallop_pipeline::Taps;
use gallop_sim::rng::hash_u64;
use gallop_sim::{Scene, Simulation};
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

/// Which conductors the operator taps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tapped {
    /// The phases (a measurement is of phases; ground wires are left alone).
    Phases,
    /// Every conductor in view, ground wires too (a tracking benchmark tracks all it sees).
    Every,
}

/// Where on a conductor's frame-0 centreline the finger lands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TapPlace {
    /// At the centreline point nearest to column `u_frac` x width (among the points more than
    /// `v_margin_px` inside the top and bottom edges, when given), then `below_px` straight
    /// down the image.
    Column {
        /// Column as a share of the image width.
        u_frac: f64,
        /// Points this close to the top or bottom edge are not tapped, px.
        v_margin_px: Option<f64>,
        /// How far below the line the finger lands, px.
        below_px: f64,
    },
    /// At the first of the columns 50, 40, 60, 30, 70, 20, 80 % of the width where every
    /// other conductor is at least 45 px away (more than any tap error, so the tap is always
    /// nearer its own conductor) and the point is 25 px inside the image, or else the most
    /// separated of them; then moved along the line's normal by the seeded `error`.
    Clear {
        /// The miss.
        error: TapError,
        /// Seeds the miss (the clip's seed).
        seed: u64,
    },
}

/// The simulated operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Operator {
    /// Which conductors are tapped.
    pub tapped: Tapped,
    /// Where.
    pub place: TapPlace,
}

impl Operator {
    /// `gallop demo`'s operator: every phase at 40 % of the width, `below_px` under its line.
    pub fn demo(below_px: f64) -> Self {
        Operator {
            tapped: Tapped::Phases,
            place: TapPlace::Column {
                u_frac: 0.4,
                v_margin_px: None,
                below_px,
            },
        }
    }

    /// `gallop eval`'s operator: every phase where the others are clear of it, missed by
    /// `error` (seeded by the clip's `seed`), so adsorption has work to do.
    pub fn eval(error: TapError, seed: u64) -> Self {
        Operator {
            tapped: Tapped::Phases,
            place: TapPlace::Clear { error, seed },
        }
    }

    /// `gallop bench track`'s operator: every conductor, ground wires too, on its line at the
    /// centre column (20 px inside the top and bottom edges): adsorption is not what is timed.
    pub fn bench() -> Self {
        Self::centre(20.0, 0.0)
    }

    /// Every conductor, ground wires too, at the centre column (among the points
    /// `v_margin_px` inside the top and bottom edges), `below_px` under its line: the tracker
    /// tests' and the development examples' operator (15 px, 8 px).
    pub fn centre(v_margin_px: f64, below_px: f64) -> Self {
        Operator {
            tapped: Tapped::Every,
            place: TapPlace::Column {
                u_frac: 0.5,
                v_margin_px: Some(v_margin_px),
                below_px,
            },
        }
    }

    /// The taps on a sighting, in scene order of the conductors. A conductor the place rule
    /// cannot tap (too few centreline points in view) is left out and listed in
    /// [`OperatorTaps::untapped`].
    pub fn taps(&self, s: &Sighting) -> OperatorTaps {
        let mut out = OperatorTaps {
            conductors: Vec::new(),
            taps: Taps::default(),
            on_line_px: Vec::new(),
            miss_px: Vec::new(),
            laser_tap: None,
            planes: Vec::new(),
            plane_offsets_m: Vec::new(),
            untapped: Vec::new(),
        };
        for c in 0..s.ground_wire.len() {
            if self.tapped == Tapped::Phases && s.ground_wire[c] {
                continue;
            }
            let line = s.lines_px.get(c).map_or(&[][..], Vec::as_slice);
            let tap = match self.place {
                TapPlace::Column {
                    u_frac,
                    v_margin_px,
                    below_px,
                } => column_tap(line, s, u_frac, v_margin_px, below_px),
                TapPlace::Clear { error, seed } => clear_tap(line, s, c, error, seed),
            };
            let Some((on_line, tap, miss)) = tap else {
                out.untapped.push(c);
                continue;
            };
            if c == s.laser {
                out.laser_tap = Some(out.conductors.len());
            }
            out.conductors.push(c);
            out.on_line_px.push(on_line);
            out.miss_px.push(miss);
            out.taps.clicks_px.push(tap);
            out.plane_offsets_m
                .push(s.plane_y_m[c] - s.plane_y_m[s.laser]);
        }
        out.planes = plane_specs(&out.plane_offsets_m, out.laser_tap);
        out
    }
}

/// What the operator sees of a scene on frame 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Sighting {
    /// Per scene conductor, its true frame-0 centreline in the image, `[u_px, v_px]` ordered
    /// by span station (empty when out of view).
    pub lines_px: Vec<Vec<[f64; 2]>>,
    /// Per scene conductor, whether it is a ground wire.
    pub ground_wire: Vec<bool>,
    /// Per scene conductor, where its vertical plane crosses the y axis (the mean of its two
    /// attachments), metres; the camera stands on the -y side, so larger is farther.
    pub plane_y_m: Vec<f64>,
    /// Scene id of the conductor the laser is aimed at.
    pub laser: usize,
    /// Image width and height, px.
    pub image_size: (u32, u32),
}

/// The plane of a conductor strung between its two attachments.
fn plane_y_m(scene: &Scene) -> Vec<f64> {
    scene
        .conductors
        .iter()
        .map(|c| 0.5 * (c.a_y_m + c.b_y_m))
        .collect()
}

impl Sighting {
    /// From a simulation: its exact frame-0 centrelines.
    pub fn of_simulation(sim: &Simulation) -> Self {
        let scene = sim.scene();
        let k = sim.intrinsics();
        Sighting {
            lines_px: (0..sim.conductor_count())
                .map(|c| sim.true_centreline_px(c, 0))
                .collect(),
            ground_wire: scene.conductors.iter().map(|c| c.ground_wire).collect(),
            plane_y_m: plane_y_m(scene),
            laser: scene.laser_target.conductor,
            image_size: (k.width, k.height),
        }
    }

    /// From a clip's truth (as `truth.json` holds it) and its scene.
    pub fn of_truth(
        truth: &Truth,
        scene: &Scene,
        image_size: (u32, u32),
    ) -> Result<Self, EvalError> {
        let lines = frame0_lines(truth)?;
        if scene.conductors.len() != truth.conductors.len() {
            return Err(TruthError::ConductorCount {
                truth: truth.conductors.len(),
                scene: scene.conductors.len(),
            }
            .into());
        }
        Ok(Sighting {
            lines_px: lines.iter().map(|l| l.points_px.clone()).collect(),
            ground_wire: truth.conductors.iter().map(|c| c.ground_wire).collect(),
            plane_y_m: plane_y_m(scene),
            laser: truth.laser_target.conductor,
            image_size,
        })
    }
}

/// The operator's input for one scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorTaps {
    /// Scene conductor id of each tap, in tap order.
    pub conductors: Vec<usize>,
    /// The taps on frame 0.
    pub taps: Taps,
    /// The point on the true frame-0 centreline each tap was moved off.
    pub on_line_px: Vec<[f64; 2]>,
    /// Signed miss of each tap, px: along the line's normal ([`TapPlace::Clear`]) or straight
    /// down the image ([`TapPlace::Column`]).
    pub miss_px: Vec<f64>,
    /// Which tap is on the conductor the laser is aimed at (`None`: that one was not tapped).
    pub laser_tap: Option<usize>,
    /// One plane per tap for the geometry stage (empty when the laser conductor was not
    /// tapped: nothing to place them from).
    #[serde(skip)]
    pub planes: Vec<PlaneSpec>,
    /// Each tap's plane offset from the laser conductor's plane, metres (+ = farther), as
    /// `--plane-offsets-m` takes it.
    pub plane_offsets_m: Vec<f64>,
    /// Conductors the operator meant to tap but could not (not enough of them in view).
    #[serde(skip)]
    pub untapped: Vec<usize>,
}

/// The planes of the taps: the laser conductor's placed by the laser, a phase in its plane
/// said to share it, a phase beside it offset.
fn plane_specs(offsets_m: &[f64], laser_tap: Option<usize>) -> Vec<PlaneSpec> {
    laser_tap.map_or_else(Vec::new, |l| PlaneSpec::from_offsets(offsets_m, l))
}

/// [`TapPlace::Column`] on one line: (point on the line, tap, miss).
fn column_tap(
    line: &[[f64; 2]],
    s: &Sighting,
    u_frac: f64,
    v_margin_px: Option<f64>,
    below_px: f64,
) -> Option<([f64; 2], [f64; 2], f64)> {
    let (w, h) = (s.image_size.0 as f64, s.image_size.1 as f64);
    let u_want = u_frac * w;
    let p = line
        .iter()
        .filter(|p| v_margin_px.is_none_or(|m| p[1] > m && p[1] < h - m))
        .min_by(|a, b| (a[0] - u_want).abs().total_cmp(&(b[0] - u_want).abs()))?;
    Some((*p, [p[0], p[1] + below_px], below_px))
}

/// [`TapPlace::Clear`] on conductor `c`'s line: (point on the line, tap, signed miss).
fn clear_tap(
    line: &[[f64; 2]],
    s: &Sighting,
    c: usize,
    error: TapError,
    seed: u64,
) -> Option<([f64; 2], [f64; 2], f64)> {
    if line.len() < 2 {
        return None;
    }
    let (w, h) = (s.image_size.0 as f64, s.image_size.1 as f64);
    let others: Vec<&[[f64; 2]]> = (0..s.lines_px.len())
        .filter(|&o| o != c)
        .map(|o| s.lines_px[o].as_slice())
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
    Some((p, tap, miss))
}

/// A uniform number in `[0, 1)` from a seed and a purpose: a stateless stream, so adding a
/// draw in one place never shifts another's numbers.
pub fn unit(seed: u64, purpose: u64, k: u64) -> f64 {
    let h = hash_u64(seed ^ hash_u64(purpose ^ hash_u64(k.wrapping_add(0x7a95))));
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// The point of a polyline nearest to column `u` and the unit normal there (pointing down
/// the image, +v, for a near-horizontal line).
pub(crate) fn point_and_normal(line: &[[f64; 2]], u: f64) -> ([f64; 2], [f64; 2]) {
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
pub(crate) fn frame0_lines(truth: &Truth) -> Result<&[ProjectedCentreline], EvalError> {
    truth
        .frames
        .first()
        .map(|f| f.centrelines.as_slice())
        .ok_or_else(|| TruthError::NoFrames.into())
}

/// `gallop eval`'s taps on a clip from its truth: [`Operator::eval`] on the truth's frame 0,
/// and the laser conductor's tap; refused when the laser conductor is not among the tapped
/// phases (nothing to range).
pub fn taps_from_truth(
    truth: &Truth,
    scene: &Scene,
    image_size: (u32, u32),
    error: TapError,
    seed: u64,
) -> Result<(OperatorTaps, usize), EvalError> {
    let sighting = Sighting::of_truth(truth, scene, image_size)?;
    let taps = Operator::eval(error, seed).taps(&sighting);
    match taps.laser_tap {
        Some(laser_tap) => Ok((taps, laser_tap)),
        None => Err(EvalError::LaserNotInView {
            conductor: sighting.laser,
        }),
    }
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

    fn huaian() -> (Scene, Simulation) {
        let scene = Scene::preset("huaian", 1)
            .unwrap()
            .with_overrides(&["frames=2".into()])
            .unwrap();
        let sim = Simulation::new(&scene).unwrap();
        (scene, sim)
    }

    #[test]
    fn taps_land_on_phases_off_by_the_error() {
        let (scene, sim) = huaian();
        let truth = sim.truth();
        let k = sim.intrinsics();
        let (t, laser_tap) = taps_from_truth(
            &truth,
            &scene,
            (k.width, k.height),
            TapError::Fixed { px: 7.0 },
            3,
        )
        .unwrap();
        // Three phases, the ground wire is not tapped.
        assert_eq!(t.conductors, vec![0, 1, 2]);
        assert_eq!(t.laser_tap, Some(laser_tap));
        assert_eq!(t.conductors[laser_tap], truth.laser_target.conductor);
        assert!(matches!(t.planes[laser_tap], PlaneSpec::Laser));
        for (i, &c) in t.conductors.iter().enumerate() {
            let d = distance_to_polyline(
                t.taps.clicks_px[i],
                &truth.frames[0].centrelines[c].points_px,
            );
            assert!((d - 7.0).abs() < 0.3, "tap {i} is {d} px off");
            assert_eq!(t.miss_px[i].abs(), 7.0);
        }
    }

    // From gallop-sim's operator (`gallop demo`'s taps), whose rule is `Operator::demo`.
    #[test]
    fn taps_every_phase_near_its_line() {
        let (scene, sim) = huaian();
        let op = Operator::demo(5.0).taps(&Sighting::of_simulation(&sim));
        // Three phases; the ground wire is not tapped.
        assert_eq!(op.conductors, vec![0, 1, 2]);
        assert_eq!(op.laser_tap, Some(scene.laser_target.conductor));
        assert_eq!(op.plane_offsets_m[op.laser_tap.unwrap()], 0.0);
        for (k, &id) in op.conductors.iter().enumerate() {
            let line = sim.true_centreline_px(id, 0);
            let c = op.taps.clicks_px[k];
            let d = line
                .iter()
                .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
                .fold(f64::INFINITY, f64::min);
            assert!((d - 5.0).abs() < 1.0, "tap {k} is {d} px off");
        }
    }

    #[test]
    fn the_bench_operator_taps_every_conductor_on_its_line() {
        let (_, sim) = huaian();
        let op = Operator::bench().taps(&Sighting::of_simulation(&sim));
        // The ground wire too, each tap exactly on a truth point near the centre column.
        assert_eq!(
            op.conductors,
            (0..sim.conductor_count()).collect::<Vec<_>>()
        );
        for (k, &id) in op.conductors.iter().enumerate() {
            assert!(sim
                .true_centreline_px(id, 0)
                .contains(&op.taps.clicks_px[k]));
            assert_eq!(op.miss_px[k], 0.0);
        }
    }
}
