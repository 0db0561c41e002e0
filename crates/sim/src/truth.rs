//! Computing the exact answers of `truth.json` (definitions: [`gallop_capture::truth`]).
//!
//! Every quantity is taken over the clip's frame times and over continuous stations: a grid
//! search over stations finds the best neighbourhood, a golden-section search refines the
//! station to 1e-9 of the visible range. The tests check each against a brute-force scan.

use crate::Simulation;
use gallop_capture::truth::{
    CameraTruth, ConductorTruth, FrameTruth, LaserTarget, OcclusionTruth, ProjectedCentreline,
    SpacingTruth, Truth, TRUTH_FORMAT_TAG,
};

/// Grid stations per visible range for the coarse search.
const GRID: usize = 121;

/// The amplitude of one conductor: its value and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Amplitude {
    /// Full peak-to-trough vertical amplitude, metres.
    pub amplitude_m: f64,
    /// The station where it is largest, metres from tower A.
    pub station_x_m: f64,
}

/// The minimum spacing of a pair and where it happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spacing {
    /// Minimum 3D distance at the same station, metres.
    pub min_spacing_m: f64,
    /// Frame index of the minimum.
    pub frame: usize,
    /// Station of the minimum, metres from tower A.
    pub station_x_m: f64,
}

/// The clip's frame times, seconds.
pub fn clip_times_s(sim: &Simulation) -> Vec<f64> {
    (0..sim.frame_count()).map(|k| sim.time_s(k)).collect()
}

/// Peak-to-trough of dz over the clip's frames at station `x_m`.
pub fn peak_to_trough_m(sim: &Simulation, conductor: usize, x_m: f64) -> f64 {
    peak_to_trough_over_m(sim, conductor, x_m, &clip_times_s(sim))
}

/// Peak-to-trough of dz over the times `times_s` at station `x_m`.
pub fn peak_to_trough_over_m(sim: &Simulation, conductor: usize, x_m: f64, times_s: &[f64]) -> f64 {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &t in times_s {
        let dz = sim.displacement(conductor, x_m, t).dz_m;
        lo = lo.min(dz);
        hi = hi.max(dz);
    }
    hi - lo
}

/// Maximises `f` over `[lo, hi]`: grid search, then golden section around each of the three
/// best local maxima of the grid (a peak-to-trough over frames is only piecewise smooth in the
/// station, so the best grid sample may sit next to the wrong kink).
fn maximise(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let xs: Vec<f64> = (0..GRID)
        .map(|k| lo + (hi - lo) * k as f64 / (GRID - 1) as f64)
        .collect();
    let vals: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
    let mut peaks: Vec<usize> = (0..GRID)
        .filter(|&k| {
            (k == 0 || vals[k] >= vals[k - 1]) && (k == GRID - 1 || vals[k] >= vals[k + 1])
        })
        .collect();
    peaks.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
    peaks.truncate(3);
    let mut best = (xs[peaks[0]], vals[peaks[0]]);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for &p in &peaks {
        let mut a = xs[p.saturating_sub(1)];
        let mut b = xs[(p + 1).min(GRID - 1)];
        let mut c = b - g * (b - a);
        let mut d = a + g * (b - a);
        let (mut fc, mut fd) = (f(c), f(d));
        while (b - a) > 1e-9 * (hi - lo).max(1e-9) {
            if fc > fd {
                b = d;
                d = c;
                fd = fc;
                c = b - g * (b - a);
                fc = f(c);
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + g * (b - a);
                fd = f(d);
            }
        }
        for (x, fx) in [(c, fc), (d, fd)] {
            if fx > best.1 {
                best = (x, fx);
            }
        }
    }
    best
}

/// The truth amplitude of a conductor (max over visible stations of the peak-to-trough over
/// the clip).
pub fn amplitude(sim: &Simulation, conductor: usize) -> Amplitude {
    amplitude_over(sim, conductor, &clip_times_s(sim))
}

/// The amplitude of a conductor over the times `times_s` (max over visible stations of the
/// peak-to-trough).
pub fn amplitude_over(sim: &Simulation, conductor: usize, times_s: &[f64]) -> Amplitude {
    let [lo, hi] = sim.visible_x_m(conductor);
    let (x, a) = maximise(lo, hi, |x| {
        peak_to_trough_over_m(sim, conductor, x, times_s)
    });
    Amplitude {
        amplitude_m: a,
        station_x_m: x,
    }
}

/// The lowest height any point of the conductor reaches over the clip, metres.
pub fn lowest_point_m(sim: &Simulation, conductor: usize) -> f64 {
    let l = sim.scene().span.length_m;
    let mut low = f64::INFINITY;
    for j in 0..=100 {
        let x = l * j as f64 / 100.0;
        for k in 0..sim.frame_count() {
            low = low.min(sim.conductor_world(conductor, sim.time_s(k), x).z);
        }
    }
    low
}

/// Stations visible for both conductors, `[lo, hi]`, if any.
pub fn common_visible_m(sim: &Simulation, a: usize, b: usize) -> Option<[f64; 2]> {
    let [a0, a1] = sim.visible_x_m(a);
    let [b0, b1] = sim.visible_x_m(b);
    let (lo, hi) = (a0.max(b0), a1.min(b1));
    (hi > lo).then_some([lo, hi])
}

/// The 3D distance between two conductors at the same station and time, metres.
pub fn distance_m(sim: &Simulation, a: usize, b: usize, t_s: f64, x_m: f64) -> f64 {
    (sim.conductor_world(a, t_s, x_m) - sim.conductor_world(b, t_s, x_m)).norm()
}

/// The minimum spacing of a pair over the clip's frames and their common visible stations
/// (`None` when no station is visible for both).
pub fn min_spacing(sim: &Simulation, a: usize, b: usize) -> Option<Spacing> {
    let [lo, hi] = common_visible_m(sim, a, b)?;
    let mut best = Spacing {
        min_spacing_m: f64::INFINITY,
        frame: 0,
        station_x_m: lo,
    };
    for k in 0..sim.frame_count() {
        let t = sim.time_s(k);
        let (x, neg) = maximise(lo, hi, |x| -distance_m(sim, a, b, t, x));
        if -neg < best.min_spacing_m {
            best = Spacing {
                min_spacing_m: -neg,
                frame: k,
                station_x_m: x,
            };
        }
    }
    Some(best)
}

/// The adjacent pairs of phase conductors (ground wires skipped), in scene order.
pub fn phase_pairs(sim: &Simulation) -> Vec<(usize, usize)> {
    let phases: Vec<usize> = (0..sim.conductor_count())
        .filter(|&i| !sim.scene().conductors[i].ground_wire)
        .collect();
    phases.windows(2).map(|w| (w[0], w[1])).collect()
}

/// Largest relative change of the vertical displacement shape within half a fundamental
/// period (see [`ConductorTruth::shape_change_half_cycle`]).
pub fn shape_change_half_cycle(sim: &Simulation, conductor: usize) -> f64 {
    let [lo, hi] = sim.visible_x_m(conductor);
    let xs: Vec<f64> = (0..41).map(|j| lo + (hi - lo) * j as f64 / 40.0).collect();
    let profile = |t: f64| -> Vec<f64> {
        xs.iter()
            .map(|&x| sim.displacement(conductor, x, t).dz_m)
            .collect()
    };
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let t_end = sim.time_s(sim.frame_count() - 1);
    let mut pairs = Vec::new();
    for k in 0..sim.frame_count() {
        let t = sim.time_s(k);
        let t2 = t + 0.5 / sim.model().frequency_at_hz(t);
        if t2 > t_end {
            break;
        }
        pairs.push((profile(t), profile(t2)));
    }
    let peak = pairs
        .iter()
        .map(|(u, v)| norm(u).min(norm(v)))
        .fold(0.0, f64::max);
    if peak <= 0.0 {
        return 0.0;
    }
    let mut worst: f64 = 0.0;
    for (u, v) in &pairs {
        let (nu, nv) = (norm(u), norm(v));
        // Near a zero crossing the shape is undefined; judge it where it moves.
        if nu < 0.2 * peak || nv < 0.2 * peak {
            continue;
        }
        let s = u.iter().zip(v).map(|(a, b)| a * b).sum::<f64>() / (nu * nu);
        let r = u
            .iter()
            .zip(v)
            .map(|(a, b)| (b - s * a).powi(2))
            .sum::<f64>()
            .sqrt();
        worst = worst.max(r / nv);
    }
    worst
}

/// Rounds to `decimals` decimal places, giving the double nearest to the short decimal (so it
/// prints short).
fn round_to(v: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (v * scale).round() / scale
}

/// A centreline with pixels rounded to 0.001 px and stations to 0.1 mm (truth.json size).
fn rounded(line: ProjectedCentreline) -> ProjectedCentreline {
    ProjectedCentreline {
        x_m: line.x_m.iter().map(|&x| round_to(x, 4)).collect(),
        points_px: line
            .points_px
            .iter()
            .map(|p| [round_to(p[0], 3), round_to(p[1], 3)])
            .collect(),
    }
}

/// Builds the whole truth of a simulation.
pub fn build(sim: &Simulation) -> Truth {
    let scene = sim.scene();
    let pose = sim.gimbal_pose();
    let target = sim.laser_target_m();
    let cam0 = sim.camera_at(0);
    let t_end = sim.time_s(sim.frame_count() - 1);
    let conductors = (0..sim.conductor_count())
        .map(|i| {
            let spec = &scene.conductors[i];
            let amp = amplitude(sim, i);
            let h = sim.model().dominant_mode(amp.station_x_m).harmonic as f64;
            let f = |t: f64| h * sim.model().frequency_at_hz(t);
            let rest = sim.rest_point(i, amp.station_x_m);
            let px = cam0.project(&rest).unwrap_or([f64::NAN, f64::NAN]);
            ConductorTruth {
                id: i,
                label: spec.label.clone(),
                ground_wire: spec.ground_wire,
                amplitude_m: amp.amplitude_m,
                amplitude_station_x_m: amp.station_x_m,
                amplitude_px_frame0: [round_to(px[0], 3), round_to(px[1], 3)],
                // The clip average of a linear drift is its mid-clip value.
                frequency_hz: f(0.5 * t_end),
                frequency_start_hz: f(0.0),
                frequency_end_hz: f(t_end),
                visible_x_m: sim.visible_x_m(i),
                diameter_m: spec.outer_diameter_m(),
                sag_m: sim.catenary(i).max_sag_m(),
                shape_change_half_cycle: shape_change_half_cycle(sim, i),
            }
        })
        .collect();
    let spacings = phase_pairs(sim)
        .into_iter()
        .filter_map(|(a, b)| {
            let s = min_spacing(sim, a, b)?;
            Some(SpacingTruth {
                a,
                b,
                min_spacing_m: s.min_spacing_m,
                time_s: sim.time_s(s.frame),
                frame: s.frame,
                station_x_m: s.station_x_m,
                static_spacing_m: (sim.rest_point(a, s.station_x_m)
                    - sim.rest_point(b, s.station_x_m))
                .norm(),
            })
        })
        .collect();
    let occlusions = crate::render::occluders::layouts(sim)
        .iter()
        .map(|o| OcclusionTruth {
            conductor: o.conductor,
            fraction: o.fraction,
            start_s: o.start_s,
            end_s: o.end_s,
            u_px: [o.u0_px, o.u1_px],
        })
        .collect();
    let frames = (0..sim.frame_count())
        .map(|k| FrameTruth {
            index: k,
            t_s: sim.time_s(k),
            centrelines: (0..sim.conductor_count())
                .map(|i| rounded(sim.true_centreline(i, k)))
                .collect(),
        })
        .collect();
    let ground = (target.x - pose.position_m.x).hypot(target.y - pose.position_m.y);
    Truth {
        format: TRUTH_FORMAT_TAG.to_string(),
        seed: scene.seed,
        scene: scene.to_value(),
        fps: scene.fps,
        frame_count: sim.frame_count(),
        camera: CameraTruth {
            position_m: pose.position_m.coords.into(),
            azimuth_deg: pose.azimuth_rad().to_degrees(),
            pitch_deg: pose.pitch_rad().to_degrees(),
            roll_deg: scene.camera.roll_deg,
            ground_distance_m: ground,
            side_offset_m: pose.position_m.x - target.x,
            gimbal_yaw_deg: sim.gimbal_yaw_deg(),
            span_azimuth_deg: scene.sensors.span_azimuth_deg,
        },
        laser_target: LaserTarget {
            conductor: scene.laser_target.conductor,
            station_x_m: scene.laser_target.station_x_m,
            point_m: target.coords.into(),
            range_m: (target - pose.position_m).norm(),
        },
        conductors,
        spacings,
        occlusions,
        frames,
    }
}
