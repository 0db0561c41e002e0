//! The runs behind the intervals: Monte-Carlo replicates (sensor draws and resampled
//! residuals), their reference (the smooth models alone) and the first-order sensitivities
//! (the measured series under a shifted sensor), each re-mapping the clip and re-estimating
//! frequency, amplitude and spacing.

use super::conductor::{map_all, profile_degree, scan_amplitude, Data, Smoother};
use super::config::MeasureConfig;
use super::frequency::{frequency_of, FreqInfo};
use crate::series::{self, Displacement, TimeGrid};
use crate::spacing;
use crate::uncertainty::{basic_interval, EffectiveSigmas, McSummary, NoiseModel};
use gallop_geometry::{ClipGeometry, ClipInput, Perturbation, SpanSource};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Narrowest half-width of a metre interval: the report's precision, 1 mm.
pub(super) const FLOOR_M: f64 = 1e-3;
/// Narrowest half-width of a frequency interval, Hz.
pub(super) const FLOOR_HZ: f64 = 1e-5;

/// Step of the range sensitivity, metres.
const H_RANGE_M: f64 = 1.0;
/// Step of the pitch sensitivity, radians.
const H_PITCH_RAD: f64 = 1e-3;

/// Everything a replicate needs about one conductor, fixed by the nominal analysis.
pub(super) struct Sub {
    pub(super) stations_x: Vec<f64>,
    /// The nominal stretch of span seen, which the stations span.
    pub(super) interval: [f64; 2],
    /// Positions of the reference stations in the subset.
    pub(super) refs: Vec<usize>,
    /// Residuals about the low-pass model at the subset stations.
    pub(super) residual: Vec<Vec<f64>>,
    /// Time indices eligible for resampling (not gaps at the first reference station).
    pub(super) pool: Vec<usize>,
    /// Factor restoring the share of white noise the smoother keeps out of the residuals.
    pub(super) scale: f64,
    pub(super) smoother: Smoother,
    pub(super) freq: Option<FreqInfo>,
}

impl Sub {
    /// What the replicates take from a conductor's nominal analysis.
    pub(super) fn new(d: &Data) -> Sub {
        let pos = |k: usize| d.subset.iter().position(|s| *s == k).expect("in subset");
        let fs = d.disp.grid.fs_hz;
        let residual: Vec<Vec<f64>> = d
            .subset
            .iter()
            .map(|&k| {
                d.disp.motion_m[k]
                    .iter()
                    .zip(&d.smooth[k])
                    .map(|(a, b)| a - b)
                    .collect()
            })
            .collect();
        let r0 = d.ref_idx[0];
        let mut pool: Vec<usize> = (0..d.disp.grid.len)
            .filter(|&j| !d.disp.gap[r0][j])
            .collect();
        if pool.is_empty() {
            pool = (0..d.disp.grid.len).collect();
        }
        let kept = d.smoother.kept(d.disp.grid.len, fs);
        Sub {
            stations_x: d.subset.iter().map(|&k| d.disp.stations_x_m[k]).collect(),
            interval: d.interval,
            refs: d.ref_idx.iter().map(|&k| pos(k)).collect(),
            residual,
            pool,
            scale: 1.0 / (1.0 - kept).sqrt(),
            smoother: d.smoother.clone(),
            freq: d.freq.as_ref().ok().cloned(),
        }
    }

    /// The stations for a run whose geometry mapped the centrelines to `mapped`.
    ///
    /// Why not the nominal ones: a sensor draw rescales the span coordinates (a longer range
    /// spreads the same image over more metres), so stations fixed in metres would look at
    /// other image columns in each replicate, and those at the ends of the stretch seen
    /// would fall outside it under a shorter range and drop out. Where the amplitude peaks
    /// near an end, that gave the replicates a long low tail which the basic interval turns
    /// into a long high one. The nominal estimate takes its stations across the stretch its
    /// own geometry sees; so does each run here, at the same shares of it.
    fn stations_on(&self, mapped: &[Option<Vec<gallop_geometry::SpanPoint>>]) -> Vec<f64> {
        let [lo, hi] = self.interval;
        match series::common_interval(mapped) {
            Some(iv) if iv != self.interval && hi > lo => self
                .stations_x
                .iter()
                .map(|x| iv[0] + (x - lo) * (iv[1] - iv[0]) / (hi - lo))
                .collect(),
            _ => self.stations_x.clone(),
        }
    }
}

/// One replicate's (or reference run's) series and estimates for one conductor.
struct RepConductor {
    disp: Displacement,
    smooth: Vec<Vec<f64>>,
    frequency_hz: Option<f64>,
    amplitude_m: Option<f64>,
}

/// How a run treats the series' noise.
enum Noise<'a> {
    /// Keep the measured series as they are (sensitivity runs).
    AsMeasured,
    /// Use the smooth model alone: the bootstrap's "truth", which the replicates' values
    /// are compared with.
    ModelOnly,
    /// The smooth model plus resampled residuals: a replicate.
    Resample(&'a mut ChaCha8Rng),
}

/// What every run of a clip shares.
pub(super) struct Ctx<'a> {
    pub(super) input: &'a ClipInput<'a>,
    pub(super) grid: &'a TimeGrid,
    pub(super) cfg: &'a MeasureConfig,
    pub(super) subs: &'a [Option<Sub>],
    pub(super) pairs: &'a [[usize; 2]],
}

/// One run of conductor `c`: re-mapped on `geo`, its noise treated as `noise`, frequency
/// re-estimated unless `fixed_frequency`, and the amplitude.
fn run_conductor(
    geo: &ClipGeometry,
    ctx: &Ctx,
    c: usize,
    noise: Noise,
    fixed_frequency: bool,
) -> RepConductor {
    let (input, grid, cfg) = (ctx.input, ctx.grid, ctx.cfg);
    let sub = ctx.subs[c]
        .as_ref()
        .expect("runs only conductors with data");
    let mapped = map_all(geo, input, c);
    let stations = sub.stations_on(&mapped);
    let mut d = series::build(
        &mapped,
        input.frame_times_s,
        &stations,
        grid,
        cfg.static_shape,
    );
    let fs = grid.fs_hz;
    match noise {
        Noise::AsMeasured => {}
        Noise::ModelOnly => {
            for m in d.motion_m.iter_mut() {
                *m = sub.smoother.apply(m, fs);
            }
        }
        Noise::Resample(rng) => {
            let idx: Vec<usize> = (0..grid.len)
                .map(|_| sub.pool[rng.random_range(0..sub.pool.len())])
                .collect();
            for (k, m) in d.motion_m.iter_mut().enumerate() {
                let smooth = sub.smoother.apply(m, fs);
                for (j, v) in m.iter_mut().enumerate() {
                    *v = smooth[j] + sub.scale * sub.residual[k][idx[j]];
                }
            }
        }
    }
    let smooth: Vec<Vec<f64>> = d
        .motion_m
        .iter()
        .map(|m| sub.smoother.apply(m, fs))
        .collect();
    let (frequency_hz, amplitude_m) = match &sub.freq {
        None => (None, None),
        Some(fi) => {
            let f = if fixed_frequency {
                Some(fi.peak.frequency_hz)
            } else {
                frequency_of(&d, &sub.refs, 0..grid.len, cfg)
                    .ok()
                    .map(|p| p.frequency_hz)
            };
            let a = f.and_then(|f| {
                let all: Vec<usize> = (0..sub.stations_x.len()).collect();
                scan_amplitude(&d, &all, fi, f / fi.peak.frequency_hz, &cfg.amplitude)
                    .smoothed(&d.stations_x_m, profile_degree(all.len()))
                    .maximum()
                    .map(|m| m.0)
            });
            (f, a)
        }
    };
    RepConductor {
        disp: d,
        smooth,
        frequency_hz,
        amplitude_m,
    }
}

/// All conductors and pairs of one run.
pub(super) struct Run {
    pub(super) frequency: Vec<Option<f64>>,
    pub(super) amplitude: Vec<Option<f64>>,
    pub(super) spacing: Vec<Option<f64>>,
}

impl Run {
    /// A run that gave nothing (its geometry could not be re-placed).
    fn none(conductors: usize, pairs: usize) -> Run {
        Run {
            frequency: vec![None; conductors],
            amplitude: vec![None; conductors],
            spacing: vec![None; pairs],
        }
    }
}

/// Which kind of run.
enum RunKind {
    /// A Monte-Carlo replicate with its own random stream.
    Replicate(Box<ChaCha8Rng>),
    /// The smooth models alone (the replicates' reference).
    Reference,
    /// The measured series under a sensor perturbation, frequency held (sensitivities).
    Sensitivity,
}

/// One run over every conductor with data and every pair, on the geometry `geo`.
fn run(geo: &ClipGeometry, ctx: &Ctx, mut kind: RunKind) -> Run {
    let fixed_frequency = matches!(kind, RunKind::Sensitivity);
    let cfg = ctx.cfg;
    let reps: Vec<Option<RepConductor>> = ctx
        .subs
        .iter()
        .enumerate()
        .map(|(c, s)| {
            s.as_ref().map(|_| {
                let noise = match &mut kind {
                    RunKind::Replicate(r) => Noise::Resample(r.as_mut()),
                    RunKind::Reference => Noise::ModelOnly,
                    RunKind::Sensitivity => Noise::AsMeasured,
                };
                run_conductor(geo, ctx, c, noise, fixed_frequency)
            })
        })
        .collect();
    let spacing = ctx
        .pairs
        .iter()
        .map(|[a, b]| {
            let (ra, rb) = (reps[*a].as_ref()?, reps[*b].as_ref()?);
            let st = spacing::common_stations(&ra.disp, &rb.disp, cfg.mc_stations)?;
            let off = geo.plane_offset_m(*b) - geo.plane_offset_m(*a);
            spacing::minimum(&ra.disp, &ra.smooth, &rb.disp, &rb.smooth, off, &st)
                .map(|m| m.spacing_m)
        })
        .collect();
    Run {
        frequency: reps
            .iter()
            .map(|r| r.as_ref().and_then(|r| r.frequency_hz))
            .collect(),
        amplitude: reps
            .iter()
            .map(|r| r.as_ref().and_then(|r| r.amplitude_m))
            .collect(),
        spacing,
    }
}

/// Resolves the noise model against the clip.
pub(super) fn effective_sigmas(
    geo: &ClipGeometry,
    noise: &NoiseModel,
    frames: usize,
) -> EffectiveSigmas {
    let rep = geo.report();
    let (reading, source) = match (noise.range_sigma_m, rep.range.noise_sigma_m) {
        (Some(s), _) => (s, "model"),
        (None, Some(s)) => (s, "readings"),
        // The paper's σ_Z for a laser of accuracy class < 1 m.
        (None, None) => (1.0, "paper default"),
    };
    let n = rep.range.readings.max(1) as f64;
    let range_m = (noise.range_bias_sigma_m.powi(2) + reading * reading / n).sqrt();
    let frames = frames.max(1) as f64;
    let pitch_deg =
        (noise.angle_bias_sigma_deg.powi(2) + noise.angle_sigma_deg.powi(2) / frames).sqrt();
    let azimuth_deg = match rep.span.source {
        SpanSource::Given => (noise.angle_bias_sigma_deg.powi(2)
            + noise.angle_sigma_deg.powi(2) / frames
            + noise.span_azimuth_sigma_deg.powi(2))
        .sqrt(),
        SpanSource::VanishingPoint => rep.span.sigma_deg.unwrap_or(0.0),
    };
    EffectiveSigmas {
        range_reading_m: reading,
        range_reading_source: source.to_string(),
        range_readings: rep.range.readings,
        range_m,
        pitch_deg,
        azimuth_deg,
        clock_ppm: noise.clock_ppm,
    }
}

/// Every run the intervals of a clip need.
pub(super) struct Propagation {
    /// Monte-Carlo replicates asked for (0: first-order intervals only).
    monte_carlo: usize,
    replicates: Vec<Run>,
    /// The same estimator on the smooth models (the replicates' reference).
    pub(super) reference: Run,
    /// The measured series with the range `+h`, `-h` and the pitch `+h`, `-h`.
    sensitivities: [Run; 4],
}

impl Propagation {
    /// Runs the replicates (in parallel, each with its own seeded stream), the reference and
    /// the four sensitivity runs.
    pub(super) fn new(geo: &ClipGeometry, ctx: &Ctx, sigmas: &EffectiveSigmas) -> Propagation {
        let cfg = ctx.cfg;
        let (n_cond, n_pairs) = (ctx.subs.len(), ctx.pairs.len());
        let replicates: Vec<Run> = (0..cfg.monte_carlo)
            .into_par_iter()
            .map(|r| {
                let mut rng = ChaCha8Rng::seed_from_u64(
                    cfg.seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(r as u64 + 1)),
                );
                let draw = sigmas.draw(&mut rng);
                let p = Perturbation {
                    range_offset_m: draw.range_m,
                    pitch_offset_rad: draw.pitch_rad,
                    azimuth_offset_rad: draw.azimuth_rad,
                };
                match geo.perturbed(&p) {
                    Ok(g) => {
                        let mut out = run(&g, ctx, RunKind::Replicate(Box::new(rng)));
                        // A frame clock off by ε scales every frequency by 1 + ε.
                        for f in out.frequency.iter_mut().flatten() {
                            *f *= 1.0 + draw.clock;
                        }
                        out
                    }
                    Err(_) => Run::none(n_cond, n_pairs),
                }
            })
            .collect();
        let reference = if cfg.monte_carlo > 0 {
            run(geo, ctx, RunKind::Reference)
        } else {
            Run::none(n_cond, n_pairs)
        };
        let sens = |p: Perturbation| -> Run {
            match geo.perturbed(&p) {
                Ok(g) => run(&g, ctx, RunKind::Sensitivity),
                Err(_) => Run::none(n_cond, n_pairs),
            }
        };
        let sensitivities = [
            Perturbation {
                range_offset_m: H_RANGE_M,
                ..Default::default()
            },
            Perturbation {
                range_offset_m: -H_RANGE_M,
                ..Default::default()
            },
            Perturbation {
                pitch_offset_rad: H_PITCH_RAD,
                ..Default::default()
            },
            Perturbation {
                pitch_offset_rad: -H_PITCH_RAD,
                ..Default::default()
            },
        ]
        .map(sens);
        Propagation {
            monte_carlo: cfg.monte_carlo,
            replicates,
            reference,
            sensitivities,
        }
    }

    /// ∂q/∂range of the quantity `get` picks, by central differences (0 when a side failed).
    pub(super) fn d_range(&self, get: &dyn Fn(&Run) -> Option<f64>) -> f64 {
        let [rp, rm, _, _] = &self.sensitivities;
        deriv(get(rp), get(rm), H_RANGE_M)
    }

    /// ∂q/∂pitch of the quantity `get` picks, by central differences (0 when a side failed).
    pub(super) fn d_pitch(&self, get: &dyn Fn(&Run) -> Option<f64>) -> f64 {
        let [_, _, pp, pm] = &self.sensitivities;
        deriv(get(pp), get(pm), H_PITCH_RAD)
    }

    /// The 95 % interval of one quantity: Monte Carlo when it ran, else ±1.96 σ first order.
    pub(super) fn interval(
        &self,
        est: f64,
        reference: Option<f64>,
        get: &dyn Fn(&Run) -> Option<f64>,
        floor: f64,
        sigma_first: f64,
    ) -> Result<([f64; 2], Option<McSummary>), String> {
        if self.monte_carlo == 0 {
            let h = (1.96 * sigma_first).max(floor);
            return Ok(([est - h, est + h], None));
        }
        let replicates = &self.replicates;
        let v: Vec<f64> = replicates.iter().filter_map(get).collect();
        let failed = replicates.len() - v.len();
        basic_interval(est, reference.unwrap_or(est), &v, failed, floor)
            .map(|(ci, mc)| (ci, Some(mc)))
            .ok_or_else(|| {
                format!(
                    "only {} of {} Monte-Carlo replicates gave a value",
                    v.len(),
                    replicates.len()
                )
            })
    }
}

/// Central difference `(plus - minus) / 2h`; 0 when a side failed.
fn deriv(plus: Option<f64>, minus: Option<f64>, h: f64) -> f64 {
    match (plus, minus) {
        (Some(a), Some(b)) => (a - b) / (2.0 * h),
        _ => 0.0,
    }
}
