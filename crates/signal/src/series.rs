//! Displacement D(x, t): mapped centrelines resampled onto a fixed grid of span stations and a
//! uniform time base, with the static shape removed.
//!
//! - **Stations**: the span interval seen in most frames — from the 80th percentile of the
//!   frames' first station to the 20th percentile of their last — cut into equal steps. A
//!   station outside a frame's mapped centreline is missing on that frame, never extrapolated.
//! - **Uniform time**: frames may have been dropped (decoder, analysis rate, lost tracks), and
//!   an FFT needs equal steps; each station's samples are linearly interpolated onto
//!   `t0 + j / fs` with `fs` the median frame rate. Samples farther than
//!   [`MAX_GAP_FRAMES`] frame intervals from any real observation are flagged as gaps.
//! - **Static shape**: the mean over the clip at each station (or a centred moving average for
//!   clips whose mean position wanders), subtracted to leave the motion.

use gallop_geometry::SpanPoint;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::sync::Arc;

thread_local! {
    /// One planner per thread: planning an FFT (twiddle factors, algorithm choice) costs more
    /// than running it at these sizes, and the planner caches its plans by length.
    static PLANNER: RefCell<RealFftPlanner<f64>> = RefCell::new(RealFftPlanner::new());
}

/// A cached forward real FFT plan of length `n`.
pub(crate) fn forward_plan(n: usize) -> Arc<dyn RealToComplex<f64>> {
    PLANNER.with(|p| p.borrow_mut().plan_fft_forward(n))
}

/// A cached inverse real FFT plan of length `n`.
pub(crate) fn inverse_plan(n: usize) -> Arc<dyn ComplexToReal<f64>> {
    PLANNER.with(|p| p.borrow_mut().plan_fft_inverse(n))
}

/// A uniform sample farther than this many frame intervals from a real observation is a gap.
pub const MAX_GAP_FRAMES: f64 = 4.0;

/// How the static shape is taken out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StaticShape {
    /// The clip mean at each station.
    Mean,
    /// A centred moving average over `window_s` seconds (choose several galloping periods):
    /// removes a slowly wandering mean as well.
    MovingAverage {
        /// Averaging window, seconds.
        window_s: f64,
    },
}

/// The uniform time base shared by every conductor of a clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeGrid {
    /// First sample time, seconds.
    pub t0_s: f64,
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Number of samples.
    pub len: usize,
}

impl TimeGrid {
    /// The grid for a list of frame times: the median step, from the first to the last frame.
    /// `None` for fewer than two frames.
    pub fn for_frames(times_s: &[f64]) -> Option<TimeGrid> {
        if times_s.len() < 2 {
            return None;
        }
        let mut d: Vec<f64> = times_s.windows(2).map(|w| w[1] - w[0]).collect();
        d.sort_by(f64::total_cmp);
        let step = d[d.len() / 2];
        if step.is_nan() || step <= 0.0 {
            return None;
        }
        let span = times_s[times_s.len() - 1] - times_s[0];
        let len = (span / step + 1e-6).floor() as usize + 1;
        Some(TimeGrid {
            t0_s: times_s[0],
            fs_hz: 1.0 / step,
            len,
        })
    }

    /// Time of sample `j`.
    pub fn t(&self, j: usize) -> f64 {
        self.t0_s + j as f64 / self.fs_hz
    }

    /// Clip length covered, seconds (`len / fs`).
    pub fn duration_s(&self) -> f64 {
        self.len as f64 / self.fs_hz
    }
}

/// One conductor's displacement on the station grid and the uniform time base.
#[derive(Debug, Clone, PartialEq)]
pub struct Displacement {
    /// Span stations, metres from the laser's aim point.
    pub stations_x_m: Vec<f64>,
    /// The time base.
    pub grid: TimeGrid,
    /// `motion_m[k][j]`: vertical displacement from the static shape at station k, sample j.
    pub motion_m: Vec<Vec<f64>>,
    /// Static height of each station above the camera, metres.
    pub static_z_m: Vec<f64>,
    /// `gap[k][j]`: sample j of station k was interpolated across a gap.
    pub gap: Vec<Vec<bool>>,
    /// `outside_share[k]`: share of the frames the conductor was mapped on where station k lay
    /// beyond its mapped centreline. Near the stations' ends the line's visible end wanders
    /// across a station with the galloping, so such a station misses the same phase of every
    /// cycle; the bridges are short enough not to be gaps, but they cut the peaks off.
    pub outside_share: Vec<f64>,
}

/// Largest share of a conductor's mapped frames a station may lie beyond its centreline on and
/// still count as seen throughout: a frame or two whose centreline stops short (an occluded
/// end) bridge one frame each, while a station the line's visible end wanders across misses
/// a run of frames every cycle (huaian: a fifth of the frames at the end station, 6 % nine
/// stations in).
pub const MAX_OUTSIDE_SHARE: f64 = 0.02;

impl Displacement {
    /// Whether station `k` lay on the mapped centreline on all but [`MAX_OUTSIDE_SHARE`] of
    /// the frames the conductor was mapped on: a station the line's visible end wanders
    /// across is not, and its series has lost its crests (or troughs).
    pub fn on_line_throughout(&self, k: usize) -> bool {
        self.outside_share[k] <= MAX_OUTSIDE_SHARE
    }
}

/// Heights of one mapped centreline at the stations (`None` outside its extent).
pub fn heights_at(points: &[SpanPoint], stations: &[f64]) -> Vec<Option<f64>> {
    let mut p: Vec<SpanPoint> = points.to_vec();
    if !p.windows(2).all(|w| w[0].x_m <= w[1].x_m) {
        p.sort_by(|a, b| a.x_m.total_cmp(&b.x_m));
    }
    let xs: Vec<f64> = p.iter().map(|q| q.x_m).collect();
    stations
        .iter()
        .map(|&x| {
            if p.len() < 2 || x < xs[0] || x > xs[xs.len() - 1] {
                return None;
            }
            let i = xs.partition_point(|&v| v < x).clamp(1, xs.len() - 1);
            let (a, b) = (p[i - 1], p[i]);
            let w = if b.x_m > a.x_m {
                (x - a.x_m) / (b.x_m - a.x_m)
            } else {
                0.0
            };
            Some(a.z_m + w * (b.z_m - a.z_m))
        })
        .collect()
}

/// The station interval seen in most frames: `[p80 of first stations, p20 of last]`.
pub fn common_interval(frames: &[Option<Vec<SpanPoint>>]) -> Option<[f64; 2]> {
    let mut lo: Vec<f64> = Vec::new();
    let mut hi: Vec<f64> = Vec::new();
    for f in frames.iter().flatten() {
        let a = f.iter().map(|p| p.x_m).fold(f64::INFINITY, f64::min);
        let b = f.iter().map(|p| p.x_m).fold(f64::NEG_INFINITY, f64::max);
        if a.is_finite() && b.is_finite() && b > a {
            lo.push(a);
            hi.push(b);
        }
    }
    if lo.is_empty() {
        return None;
    }
    lo.sort_by(f64::total_cmp);
    hi.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    let (a, b) = (q(&lo, 0.8), q(&hi, 0.2));
    (b > a).then_some([a, b])
}

/// `n` equally spaced stations over an interval (the end points included).
pub fn stations(interval: [f64; 2], n: usize) -> Vec<f64> {
    let n = n.max(2);
    (0..n)
        .map(|k| interval[0] + (interval[1] - interval[0]) * k as f64 / (n - 1) as f64)
        .collect()
}

/// Builds one conductor's displacement from its mapped frames.
pub fn build(
    frames: &[Option<Vec<SpanPoint>>],
    frame_times_s: &[f64],
    stations_x_m: &[f64],
    grid: &TimeGrid,
    shape: StaticShape,
) -> Displacement {
    let k_n = stations_x_m.len();
    // Observations per station: (t, z).
    let mut obs: Vec<Vec<(f64, f64)>> = vec![Vec::new(); k_n];
    for (f, pts) in frames.iter().enumerate() {
        let Some(pts) = pts else { continue };
        for (k, z) in heights_at(pts, stations_x_m).into_iter().enumerate() {
            if let Some(z) = z {
                obs[k].push((frame_times_s[f], z));
            }
        }
    }
    let mapped = frames.iter().flatten().count().max(1) as f64;
    let outside_share = obs.iter().map(|o| 1.0 - o.len() as f64 / mapped).collect();
    let max_gap = MAX_GAP_FRAMES / grid.fs_hz;
    let mut motion = Vec::with_capacity(k_n);
    let mut gaps = Vec::with_capacity(k_n);
    let mut statics = Vec::with_capacity(k_n);
    for o in &obs {
        let (z, gap) = resample(o, grid, max_gap);
        let (m, s) = remove_static(&z, &gap, grid.fs_hz, shape);
        motion.push(m);
        gaps.push(gap);
        statics.push(s);
    }
    Displacement {
        stations_x_m: stations_x_m.to_vec(),
        grid: *grid,
        motion_m: motion,
        static_z_m: statics,
        gap: gaps,
        outside_share,
    }
}

/// Linear interpolation of `(t, z)` samples onto the grid; samples beyond `max_gap_s` from an
/// observation are flagged (and held at the nearest value at the ends).
fn resample(obs: &[(f64, f64)], grid: &TimeGrid, max_gap_s: f64) -> (Vec<f64>, Vec<bool>) {
    let n = grid.len;
    if obs.is_empty() {
        return (vec![0.0; n], vec![true; n]);
    }
    let mut z = Vec::with_capacity(n);
    let mut gap = Vec::with_capacity(n);
    let mut i = 0usize;
    for j in 0..n {
        let t = grid.t(j);
        while i + 1 < obs.len() && obs[i + 1].0 <= t {
            i += 1;
        }
        let (t0, z0) = obs[i];
        if t <= t0 || i + 1 == obs.len() {
            z.push(z0);
            gap.push((t - t0).abs() > max_gap_s);
        } else {
            let (t1, z1) = obs[i + 1];
            let w = (t - t0) / (t1 - t0);
            z.push(z0 + w * (z1 - z0));
            gap.push((t - t0).min(t1 - t) > max_gap_s);
        }
    }
    (z, gap)
}

fn remove_static(z: &[f64], gap: &[bool], fs: f64, shape: StaticShape) -> (Vec<f64>, f64) {
    let good: Vec<f64> = z
        .iter()
        .zip(gap)
        .filter(|(_, g)| !**g)
        .map(|(v, _)| *v)
        .collect();
    let src = if good.is_empty() { z } else { &good[..] };
    let mean = src.iter().sum::<f64>() / src.len().max(1) as f64;
    match shape {
        StaticShape::Mean => (z.iter().map(|v| v - mean).collect(), mean),
        StaticShape::MovingAverage { window_s } => {
            let half = ((window_s * fs) / 2.0).round().max(1.0) as usize;
            let n = z.len();
            let mut prefix = vec![0.0; n + 1];
            for j in 0..n {
                prefix[j + 1] = prefix[j] + z[j];
            }
            let m = (0..n)
                .map(|j| {
                    let a = j.saturating_sub(half);
                    let b = (j + half + 1).min(n);
                    z[j] - (prefix[b] - prefix[a]) / (b - a) as f64
                })
                .collect();
            (m, mean)
        }
    }
}

/// Removes the least-squares straight line from a series (before an FFT, so a slow drift of
/// the mean does not leak into the lowest bins).
pub fn detrend(x: &[f64]) -> Vec<f64> {
    let n = x.len() as f64;
    if x.len() < 2 {
        return x.to_vec();
    }
    let tm = (n - 1.0) / 2.0;
    let xm = x.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (j, v) in x.iter().enumerate() {
        let dt = j as f64 - tm;
        sxy += dt * (v - xm);
        sxx += dt * dt;
    }
    let b = sxy / sxx;
    x.iter()
        .enumerate()
        .map(|(j, v)| v - xm - b * (j as f64 - tm))
        .collect()
}

/// Zero-phase low-pass: FFT of the series extended by odd reflection at both ends
/// (`2 x̄_0 - x_k` before the start with `x̄_0` the start of a quadratic fitted to the
/// first samples, likewise after the end: value and slope stay continuous,
/// so the filter does not ring at the clip's ends as it would after a plain mirror, which
/// leaves a kink), bins above `cutoff_hz` removed with a raised-cosine taper up to
/// `1.25 cutoff_hz`.
pub fn lowpass(x: &[f64], fs_hz: f64, cutoff_hz: f64) -> Vec<f64> {
    let n = x.len();
    if n < 4 || cutoff_hz >= fs_hz / 2.0 {
        return x.to_vec();
    }
    let pad = n / 2;
    let m = (n + 2 * pad).next_multiple_of(2);
    // Reflect about a quadratic fitted to the samples at each end, not about the end sample
    // itself, whose noise would otherwise shift the whole extension (a line would be biased
    // by the waveform's curvature there).
    let span = ((fs_hz / cutoff_hz).ceil() as usize).clamp(5, n);
    let line_end = |seg: &[f64]| -> f64 {
        let k = seg.len();
        let a = nalgebra::DMatrix::from_fn(k, 3, |j, c| {
            let t = j as f64 / (k - 1) as f64 - 1.0;
            t.powi(c as i32)
        });
        let y = nalgebra::DVector::from_column_slice(seg);
        match (a.transpose() * &a).cholesky() {
            // The fit's value at t = 0, the segment's last sample.
            Some(ch) => ch.solve(&(a.transpose() * y))[0],
            None => seg[k - 1],
        }
    };
    let rev: Vec<f64> = x[..span].iter().rev().copied().collect();
    let first = line_end(&rev);
    let last = line_end(&x[n - span..]);
    let mut buf = Vec::with_capacity(m);
    for k in (1..=pad).rev() {
        buf.push(2.0 * first - x[k.min(n - 1)]);
    }
    buf.extend_from_slice(x);
    for k in 1..=(m - n - pad) {
        buf.push(2.0 * last - x[(n - 1).saturating_sub(k)]);
    }
    let fwd = forward_plan(m);
    let inv = inverse_plan(m);
    let mut spec = fwd.make_output_vec();
    fwd.process(&mut buf, &mut spec)
        .expect("sizes from the plan");
    let df = fs_hz / m as f64;
    for (i, c) in spec.iter_mut().enumerate() {
        let f = i as f64 * df;
        let w = if f <= cutoff_hz {
            1.0
        } else if f >= 1.25 * cutoff_hz {
            0.0
        } else {
            let u = (f - cutoff_hz) / (0.25 * cutoff_hz);
            0.5 * (1.0 + (std::f64::consts::PI * u).cos())
        };
        *c *= w / m as f64;
    }
    // The imaginary parts of DC and Nyquist must be zero for the inverse.
    spec[0].im = 0.0;
    if let Some(last) = spec.last_mut() {
        last.im = 0.0;
    }
    let mut out = inv.make_output_vec();
    inv.process(&mut spec, &mut out)
        .expect("sizes from the plan");
    out[pad..pad + n].to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_from_frames_with_drops() {
        let mut t: Vec<f64> = (0..100).map(|i| i as f64 * 0.08).collect();
        t.remove(50);
        t.remove(20);
        let g = TimeGrid::for_frames(&t).unwrap();
        assert!((g.fs_hz - 12.5).abs() < 1e-9);
        assert_eq!(g.len, 100);
        assert!((g.t(99) - 7.92).abs() < 1e-9);
    }

    #[test]
    fn dropped_frames_are_interpolated_and_long_gaps_flagged() {
        let times: Vec<f64> = (0..200).map(|i| i as f64 * 0.04).collect();
        let stations = [0.0, 1.0];
        let frames: Vec<Option<Vec<SpanPoint>>> = times
            .iter()
            .enumerate()
            .map(|(i, t)| {
                // Drop every 7th frame and a 1 s block.
                (i % 7 != 3 && !(100..125).contains(&i)).then(|| {
                    vec![
                        SpanPoint {
                            x_m: -1.0,
                            z_m: 10.0 + (t * 3.0).sin(),
                        },
                        SpanPoint {
                            x_m: 2.0,
                            z_m: 10.0 + (t * 3.0).sin(),
                        },
                    ]
                })
            })
            .collect();
        let grid = TimeGrid::for_frames(&times).unwrap();
        let d = build(&frames, &times, &stations, &grid, StaticShape::Mean);
        assert_eq!(d.motion_m[0].len(), 200);
        // A single dropped frame is not a gap and is interpolated closely.
        assert!(!d.gap[0][3]);
        let z3 = d.motion_m[0][3] + d.static_z_m[0];
        assert!((z3 - (10.0 + (0.12f64 * 3.0).sin())).abs() < 0.01);
        // The middle of the 1 s block is a gap.
        assert!(d.gap[0][112]);
        assert!(!d.gap[0][90]);
    }

    #[test]
    fn heights_need_both_neighbours() {
        let pts = [
            SpanPoint { x_m: 2.0, z_m: 4.0 },
            SpanPoint { x_m: 0.0, z_m: 0.0 },
        ];
        let h = heights_at(&pts, &[-1.0, 0.5, 2.0, 3.0]);
        assert_eq!(h, vec![None, Some(1.0), Some(4.0), None]);
    }

    #[test]
    fn common_interval_ignores_rare_frames() {
        let f = |a: f64, b: f64| {
            Some(vec![
                SpanPoint { x_m: a, z_m: 0.0 },
                SpanPoint { x_m: b, z_m: 0.0 },
            ])
        };
        let mut frames = vec![f(-10.0, 10.0); 9];
        frames.push(f(5.0, 6.0));
        frames.push(None);
        let iv = common_interval(&frames).unwrap();
        assert_eq!(iv, [-10.0, 10.0]);
        assert_eq!(stations(iv, 5), vec![-10.0, -5.0, 0.0, 5.0, 10.0]);
    }

    #[test]
    fn lowpass_keeps_the_band_and_removes_noise() {
        let fs = 25.0;
        let x: Vec<f64> = (0..500)
            .map(|j| {
                let t = j as f64 / fs;
                (2.0 * std::f64::consts::PI * 0.5 * t).sin()
                    + 0.3 * (2.0 * std::f64::consts::PI * 6.0 * t).sin()
            })
            .collect();
        let y = lowpass(&x, fs, 2.0);
        // Up to the ends: the odd extension keeps the filter from ringing there; within a
        // few samples of the ends the strong 6 Hz tone still leaks through the reflection
        // (this filter is only the fallback when no galloping frequency is known).
        for (j, yj) in y.iter().enumerate() {
            let t = j as f64 / fs;
            let want = (2.0 * std::f64::consts::PI * 0.5 * t).sin();
            let tol = if (25..475).contains(&j) { 0.01 } else { 0.15 };
            assert!((yj - want).abs() < tol, "{j}: {yj} vs {want}");
        }
        let d = detrend(&(0..10).map(|j| 3.0 + 2.0 * j as f64).collect::<Vec<_>>());
        assert!(d.iter().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn moving_average_removes_a_wandering_mean() {
        let fs = 10.0;
        let z: Vec<f64> = (0..400)
            .map(|j| 0.05 * j as f64 + (j as f64 * 0.6).sin())
            .collect();
        let (m, _) = remove_static(
            &z,
            &vec![false; 400],
            fs,
            StaticShape::MovingAverage { window_s: 10.5 },
        );
        let peak = m[50..350].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(peak < 1.1, "{peak}");
    }
}
