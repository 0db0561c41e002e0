//! The whole of stage 4b for one clip: geometry, displacement, frequency, amplitude,
//! stationarity, spacing, and their uncertainty.

use crate::adf::adfuller;
use crate::amplitude::{self, AmplitudeOptions, AmplitudeScan};
use crate::model::{self, HarmonicModel};
use crate::quantity::{NotMeasurable, Quantity, Reason};
use crate::result::*;
use crate::series::{self, Displacement, StaticShape, TimeGrid};
use crate::spacing;
use crate::spectrum::{self, Peak, PeakError};
use crate::uncertainty::{basic_interval, EffectiveSigmas, FirstOrder, McSummary, NoiseModel};
use gallop_geometry::{
    ClipGeometry, ClipInput, GeometryConfig, GeometryError, Perturbation, SpanPoint, SpanSource,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;

/// Settings of stage 4b (and the geometry it runs first).
#[derive(Debug, Clone, PartialEq)]
pub struct MeasureConfig {
    /// The geometry stage's settings (mapping, span azimuth, laser conductor, planes).
    pub geometry: GeometryConfig,
    /// Span stations per conductor.
    pub stations: usize,
    /// How the static shape is removed.
    pub static_shape: StaticShape,
    /// The galloping band searched for the dominant peak, Hz.
    pub band_hz: [f64; 2],
    /// Least peak/median power ratio for a dominant peak.
    pub min_prominence: f64,
    /// Fewest galloping cycles in the clip for frequency, amplitude and stationarity.
    pub min_cycles: f64,
    /// Least share of frames with a mapped centreline for a conductor to be measured.
    pub min_tracked_fraction: f64,
    /// The sliding-window amplitude model.
    pub amplitude: AmplitudeOptions,
    /// Highest harmonic order listed.
    pub report_harmonics: u32,
    /// Significance level of the ADF test.
    pub adf_alpha: f64,
    /// Sub-windows for the frequency-drift analysis.
    pub drift_windows: usize,
    /// List the sub-window frequencies even when the ADF test finds the series stationary.
    pub always_drift_windows: bool,
    /// Pairs whose spacing is measured; `None`: each conductor with the next one.
    pub pairs: Option<Vec<[usize; 2]>>,
    /// The sensors' noise.
    pub noise: NoiseModel,
    /// Monte-Carlo replicates: at least 20, or 0 for first-order intervals only (much faster;
    /// the frequency interval is then the Cramér-Rao bound of a tone in the residual noise).
    pub monte_carlo: usize,
    /// Stations per conductor in each Monte-Carlo replicate (a subset, for speed; it always
    /// holds the nominal amplitude station).
    pub mc_stations: usize,
    /// Seed of the replicates.
    pub seed: u64,
    /// Points of the spectrum series.
    pub spectrum_points: usize,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        MeasureConfig {
            geometry: GeometryConfig::default(),
            stations: 200,
            static_shape: StaticShape::Mean,
            band_hz: [0.05, 5.0],
            min_prominence: 20.0,
            min_cycles: 3.0,
            min_tracked_fraction: 0.5,
            amplitude: AmplitudeOptions::default(),
            report_harmonics: 5,
            adf_alpha: 0.05,
            drift_windows: 4,
            always_drift_windows: false,
            pairs: None,
            noise: NoiseModel::default(),
            monte_carlo: 200,
            mc_stations: 40,
            seed: 1,
            spectrum_points: 600,
        }
    }
}

/// Why a clip cannot be measured at all (per-quantity failures are
/// [`Quantity::NotMeasurable`] instead).
#[derive(Debug, thiserror::Error)]
pub enum MeasureError {
    /// The geometry could not be solved.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// Too few frames for any analysis.
    #[error("the clip has {0} frame(s); at least 16 are needed")]
    TooFewFrames(usize),
    /// A setting is out of range.
    #[error("setting {field} = {value}: {message}")]
    BadOption {
        /// Its name.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        message: String,
    },
}

fn bad(field: &'static str, value: impl ToString, message: &str) -> MeasureError {
    MeasureError::BadOption {
        field,
        value: value.to_string(),
        message: message.into(),
    }
}

impl MeasureConfig {
    fn validate(&self, conductors: usize) -> Result<(), MeasureError> {
        if self.stations < 4 {
            return Err(bad("stations", self.stations, "need at least 4"));
        }
        let [lo, hi] = self.band_hz;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
            return Err(bad("band_hz", format!("{lo}..{hi}"), "need 0 < low < high"));
        }
        if !(self.min_prominence.is_finite() && self.min_prominence >= 1.0) {
            return Err(bad("min_prominence", self.min_prominence, "need >= 1"));
        }
        if !(self.min_cycles.is_finite() && self.min_cycles >= 1.0) {
            return Err(bad("min_cycles", self.min_cycles, "need >= 1"));
        }
        if !(0.0..=1.0).contains(&self.min_tracked_fraction) {
            return Err(bad(
                "min_tracked_fraction",
                self.min_tracked_fraction,
                "need 0..1",
            ));
        }
        let a = &self.amplitude;
        if !(a.window_cycles.is_finite() && a.window_cycles >= 1.0) {
            return Err(bad("amplitude.window_cycles", a.window_cycles, "need >= 1"));
        }
        if !(1..=8).contains(&a.harmonics) {
            return Err(bad("amplitude.harmonics", a.harmonics, "need 1..8"));
        }
        if !(0.0..1.0).contains(&a.max_gap_fraction) {
            return Err(bad(
                "amplitude.max_gap_fraction",
                a.max_gap_fraction,
                "need 0..1",
            ));
        }
        if !(self.adf_alpha > 0.0 && self.adf_alpha < 1.0) {
            return Err(bad("adf_alpha", self.adf_alpha, "need 0 < alpha < 1"));
        }
        if self.drift_windows < 2 {
            return Err(bad("drift_windows", self.drift_windows, "need at least 2"));
        }
        if (1..20).contains(&self.monte_carlo) {
            return Err(bad(
                "monte_carlo",
                self.monte_carlo,
                "need at least 20 replicates for a 95 % interval (or 0 for first-order intervals)",
            ));
        }
        if self.mc_stations < 4 {
            return Err(bad("mc_stations", self.mc_stations, "need at least 4"));
        }
        self.noise.validate().map_err(|m| bad("noise", "", &m))?;
        if let Some(p) = &self.pairs {
            for [a, b] in p {
                if *a >= conductors || *b >= conductors || a == b {
                    return Err(bad(
                        "pairs",
                        format!("[{a}, {b}]"),
                        &format!("need two different conductors below {conductors}"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Narrowest half-width of a metre interval: the report's precision, 1 mm.
const FLOOR_M: f64 = 1e-3;
/// Narrowest half-width of a frequency interval, Hz.
const FLOOR_HZ: f64 = 1e-5;

/// Stations whose series are used for the frequency: the most-moving ones.
const REFERENCE_STATIONS: usize = 8;

/// The nominal frequency analysis of one conductor.
#[derive(Debug, Clone)]
struct FreqInfo {
    peak: Peak,
    /// Sub-window frequencies (always computed; used by the amplitude model when drifting).
    windows: Vec<WindowFrequency>,
    drifting: bool,
}

impl FreqInfo {
    /// The frequency at time `t` (s from the grid start), scaled by `scale` (a replicate's
    /// fundamental over the nominal one).
    fn at(&self, t: f64, scale: f64) -> f64 {
        if !self.drifting || self.windows.len() < 2 {
            return self.peak.frequency_hz * scale;
        }
        let c: Vec<f64> = self
            .windows
            .iter()
            .map(|w| 0.5 * (w.start_s + w.end_s))
            .collect();
        let f: Vec<f64> = self.windows.iter().map(|w| w.frequency_hz).collect();
        let i = c.partition_point(|&v| v < t);
        let v = if i == 0 {
            f[0]
        } else if i == c.len() {
            f[c.len() - 1]
        } else {
            f[i - 1] + (t - c[i - 1]) / (c[i] - c[i - 1]) * (f[i] - f[i - 1])
        };
        v * scale
    }
}

/// How a station's series is smoothed into its noise-free stand-in.
#[derive(Debug, Clone)]
enum Smoother {
    /// The harmonic model (see [`crate::model`]), when the frequency is known.
    Model(Arc<HarmonicModel>),
    /// A zero-phase low-pass, when it is not.
    LowPass { cutoff_hz: f64 },
}

impl Smoother {
    fn for_conductor(
        freq: &Result<FreqInfo, NotMeasurable>,
        grid: &TimeGrid,
        harmonics: usize,
    ) -> Smoother {
        let fs = grid.fs_hz;
        if let Ok(fi) = freq {
            let cycles = fi.peak.frequency_hz * grid.duration_s();
            // Slow changes (growth, modulation) need more polynomial terms in longer clips.
            let degree = ((cycles / 8.0).round() as usize).clamp(3, 10);
            // Harmonics above Nyquist cannot be fitted.
            let h = (1..=harmonics)
                .take_while(|h| *h as f64 * fi.peak.frequency_hz < 0.45 * fs)
                .count()
                .max(1);
            let ph = model::phases(grid.len, fs, &|t| fi.at(t, 1.0));
            if let Some(m) = HarmonicModel::new(&ph, h, degree) {
                return Smoother::Model(Arc::new(m));
            }
        }
        Smoother::LowPass {
            cutoff_hz: cutoff(freq, harmonics, fs),
        }
    }

    fn apply(&self, z: &[f64], fs: f64) -> Vec<f64> {
        match self {
            Smoother::Model(m) => m.fit(z),
            Smoother::LowPass { cutoff_hz } => series::lowpass(z, fs, *cutoff_hz),
        }
    }

    /// Share of white noise the smoothed series keeps.
    fn kept(&self, n: usize, fs: f64) -> f64 {
        match self {
            Smoother::Model(m) => m.parameters() as f64 / n.max(1) as f64,
            // The taper passes about 1.125 x the cutoff.
            Smoother::LowPass { cutoff_hz } => 2.0 * 1.125 * cutoff_hz / fs,
        }
        .min(0.9)
    }
}

/// Degree of the along-span smoothing of the amplitude profile.
fn profile_degree(stations: usize) -> usize {
    (stations / 10).clamp(1, 4)
}

/// Nominal analysis of one conductor with a usable series.
#[derive(Debug, Clone)]
struct Data {
    disp: Displacement,
    ref_idx: Vec<usize>,
    freq: Result<FreqInfo, NotMeasurable>,
    smoother: Smoother,
    smooth: Vec<Vec<f64>>,
    amp: Option<(AmplitudeScan, f64, usize, usize)>,
    /// Monte-Carlo station subset (indices into `disp`'s stations).
    subset: Vec<usize>,
}

struct Conductor {
    mapped: Vec<Option<Vec<SpanPoint>>>,
    mapped_count: usize,
    data: Result<Data, NotMeasurable>,
}

fn map_all(geo: &ClipGeometry, input: &ClipInput, c: usize) -> Vec<Option<Vec<SpanPoint>>> {
    input.centrelines[c]
        .iter()
        .enumerate()
        .map(|(f, pts)| pts.as_ref().and_then(|p| geo.map(c, f, p)))
        .collect()
}

fn variance(x: &[f64]) -> f64 {
    let n = x.len().max(1) as f64;
    let m = x.iter().sum::<f64>() / n;
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n
}

/// Low-pass cutoff: the fundamental and `harmonics` harmonics, or 3 Hz without a frequency.
fn cutoff(freq: &Result<FreqInfo, NotMeasurable>, harmonics: usize, fs: f64) -> f64 {
    let f = match freq {
        Ok(fi) => {
            let fmax = fi
                .windows
                .iter()
                .map(|w| w.frequency_hz)
                .fold(fi.peak.frequency_hz, f64::max);
            (harmonics as f64 + 0.5) * fmax
        }
        Err(_) => 3.0,
    };
    f.min(0.45 * fs)
}

fn peak_error(e: PeakError, fs: f64) -> NotMeasurable {
    match e {
        PeakError::EmptyBand { band_hz } => NotMeasurable {
            code: Reason::FrameRateTooLow,
            reason: format!(
                "the analysis rate {fs:.2} fps and the clip length leave no searchable galloping band ({:.3}..{:.3} Hz)",
                band_hz[0], band_hz[1]
            ),
        },
        PeakError::NotProminent {
            frequency_hz,
            prominence,
        } => NotMeasurable {
            code: Reason::NoDominantPeak,
            reason: format!(
                "the strongest spectral peak ({frequency_hz:.3} Hz) is only {prominence:.1}x the band's median power; the conductor hardly moves or its motion is noise"
            ),
        },
    }
}

/// Dominant frequency of the reference stations over a sample range.
fn frequency_of(
    d: &Displacement,
    refs: &[usize],
    range: std::ops::Range<usize>,
    cfg: &MeasureConfig,
) -> Result<Peak, PeakError> {
    let series: Vec<&[f64]> = refs
        .iter()
        .map(|&k| &d.motion_m[k][range.clone()])
        .collect();
    spectrum::dominant(&series, d.grid.fs_hz, cfg.band_hz, cfg.min_prominence)
}

fn analyse_frequency(
    d: &Displacement,
    refs: &[usize],
    cfg: &MeasureConfig,
) -> Result<FreqInfo, NotMeasurable> {
    let n = d.grid.len;
    let fs = d.grid.fs_hz;
    let peak = frequency_of(d, refs, 0..n, cfg).map_err(|e| peak_error(e, fs))?;
    let cycles = peak.frequency_hz * d.grid.duration_s();
    if cycles < cfg.min_cycles {
        return Err(NotMeasurable {
            code: Reason::TooFewCycles,
            reason: format!(
                "{cycles:.1} cycles of the {:.3} Hz peak in the {:.1} s clip; at least {} are needed",
                peak.frequency_hz,
                d.grid.duration_s(),
                cfg.min_cycles
            ),
        });
    }
    // Sub-windows: each at least `min_cycles` long, overlapping by half.
    let min_len = (cfg.min_cycles * fs / peak.frequency_hz).ceil() as usize;
    let len = (2 * n / (cfg.drift_windows + 1)).max(min_len).min(n);
    let step = (len / 2).max(1);
    let mut windows = Vec::new();
    let mut s = 0;
    while s + len <= n {
        if let Ok(p) = frequency_of(d, refs, s..s + len, cfg) {
            windows.push(WindowFrequency {
                start_s: s as f64 / fs,
                end_s: (s + len) as f64 / fs,
                frequency_hz: p.frequency_hz,
            });
        }
        if s + len == n {
            break;
        }
        s = (s + step).min(n - len);
    }
    // A drift shows as a spread of the window frequencies well beyond their noise.
    let spread = windows
        .iter()
        .map(|w| (w.frequency_hz - peak.frequency_hz).abs())
        .fold(0.0, f64::max);
    let drifting = windows.len() >= 2 && spread > 0.02 * peak.frequency_hz;
    Ok(FreqInfo {
        peak,
        windows,
        drifting,
    })
}

fn scan_amplitude(
    d: &Displacement,
    stations: &[usize],
    freq: &FreqInfo,
    scale: f64,
    opts: &AmplitudeOptions,
) -> AmplitudeScan {
    let fs = d.grid.fs_hz;
    let w = amplitude::windows(d.grid.len, fs, &|t| freq.at(t, scale), opts);
    amplitude::scan(d, stations, &w, opts)
}

impl Conductor {
    fn analyse(
        mapped: Vec<Option<Vec<SpanPoint>>>,
        times: &[f64],
        grid: &TimeGrid,
        cfg: &MeasureConfig,
    ) -> Conductor {
        let frames = mapped.len();
        let mapped_count = mapped.iter().filter(|m| m.is_some()).count();
        let frac = mapped_count as f64 / frames.max(1) as f64;
        if frac < cfg.min_tracked_fraction {
            return Conductor {
                mapped,
                mapped_count,
                data: Err(NotMeasurable {
                    code: Reason::MostlyLost,
                    reason: format!(
                        "a centreline was mapped on {mapped_count} of {frames} frames ({:.0} %); at least {:.0} % are needed",
                        100.0 * frac,
                        100.0 * cfg.min_tracked_fraction
                    ),
                }),
            };
        }
        let Some(interval) = series::common_interval(&mapped) else {
            return Conductor {
                mapped,
                mapped_count,
                data: Err(NotMeasurable {
                    code: Reason::NoCommonStations,
                    reason: "no stretch of the span is seen in most frames".into(),
                }),
            };
        };
        let stations = series::stations(interval, cfg.stations);
        let disp = series::build(&mapped, times, &stations, grid, cfg.static_shape);
        let mut by_var: Vec<(usize, f64)> = disp
            .motion_m
            .iter()
            .enumerate()
            .map(|(k, m)| (k, variance(m)))
            .collect();
        by_var.sort_by(|a, b| b.1.total_cmp(&a.1));
        if by_var[0].1 <= 0.0 {
            return Conductor {
                mapped,
                mapped_count,
                data: Err(NotMeasurable {
                    code: Reason::ConstantSeries,
                    reason: "the conductor's mapped position does not change over the clip".into(),
                }),
            };
        }
        let ref_idx: Vec<usize> = by_var
            .iter()
            .take(REFERENCE_STATIONS)
            .map(|(k, _)| *k)
            .collect();
        let freq = analyse_frequency(&disp, &ref_idx, cfg);
        let fs = grid.fs_hz;
        let smoother = Smoother::for_conductor(&freq, grid, cfg.amplitude.harmonics);
        let smooth: Vec<Vec<f64>> = disp
            .motion_m
            .iter()
            .map(|m| smoother.apply(m, fs))
            .collect();
        let all: Vec<usize> = (0..stations.len()).collect();
        let amp = freq.as_ref().ok().and_then(|fi| {
            let scan = scan_amplitude(&disp, &all, fi, 1.0, &cfg.amplitude)
                .smoothed(&disp.stations_x_m, profile_degree(all.len()));
            scan.maximum().map(|(a, k, w)| (scan, a, k, w))
        });
        // The replicates' station subset: evenly spaced, plus the amplitude and reference
        // stations so their nominal values are reproduced exactly.
        let m = cfg.mc_stations.min(stations.len());
        let mut subset: Vec<usize> = (0..m)
            .map(|i| i * (stations.len() - 1) / (m - 1).max(1))
            .chain(ref_idx.iter().copied())
            .chain(amp.as_ref().map(|a| a.2))
            .collect();
        subset.sort_unstable();
        subset.dedup();
        Conductor {
            mapped,
            mapped_count,
            data: Ok(Data {
                disp,
                ref_idx,
                freq,
                smoother,
                smooth,
                amp,
                subset,
            }),
        }
    }
}

/// Everything a replicate needs about one conductor, fixed by the nominal analysis.
struct Sub {
    stations_x: Vec<f64>,
    /// Positions of the reference stations in the subset.
    refs: Vec<usize>,
    /// Residuals about the low-pass model at the subset stations.
    residual: Vec<Vec<f64>>,
    /// Time indices eligible for resampling (not gaps at the first reference station).
    pool: Vec<usize>,
    /// Factor restoring the share of white noise the smoother keeps out of the residuals.
    scale: f64,
    smoother: Smoother,
    freq: Option<FreqInfo>,
}

impl Sub {
    fn new(d: &Data) -> Sub {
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
            refs: d.ref_idx.iter().map(|&k| pos(k)).collect(),
            residual,
            pool,
            scale: 1.0 / (1.0 - kept).sqrt(),
            smoother: d.smoother.clone(),
            freq: d.freq.as_ref().ok().cloned(),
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
struct Ctx<'a> {
    input: &'a ClipInput<'a>,
    grid: &'a TimeGrid,
    cfg: &'a MeasureConfig,
    subs: &'a [Option<Sub>],
    pairs: &'a [[usize; 2]],
}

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
    let mut d = series::build(
        &mapped,
        input.frame_times_s,
        &sub.stations_x,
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
struct Run {
    frequency: Vec<Option<f64>>,
    amplitude: Vec<Option<f64>>,
    spacing: Vec<Option<f64>>,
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
fn effective_sigmas(geo: &ClipGeometry, noise: &NoiseModel, frames: usize) -> EffectiveSigmas {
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

fn lost_spans(mapped: &[Option<Vec<SpanPoint>>], times: &[f64]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    for (f, m) in mapped.iter().enumerate() {
        match (m.is_none(), start) {
            (true, None) => start = Some(f),
            (false, Some(s)) => {
                out.push([times[s], times[f - 1]]);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push([times[s], times[mapped.len() - 1]]);
    }
    out
}

/// Measures amplitude, frequency, stationarity and spacing of every conductor of a clip,
/// with 95 % intervals. The pipeline calls this once per clip.
///
/// When the sensors leave no metric scale (no range reading in the clip, a range <= 0, a
/// pitch beyond ±89°) the frequencies and the stationarity are still measured from the motion
/// in pixels, and amplitudes and spacings are not measurable with that reason; every other
/// geometry failure is an error.
pub fn measure(input: &ClipInput, cfg: &MeasureConfig) -> Result<Measurement, MeasureError> {
    cfg.validate(input.centrelines.len())?;
    let geo = match ClipGeometry::solve(input, &cfg.geometry) {
        Ok(g) => g,
        Err(e) => {
            let code = match e {
                GeometryError::NoRangeSamples { .. } => Reason::NoRangeSamples,
                GeometryError::RangeNotPositive { .. } => Reason::RangeNotPositive,
                GeometryError::PitchOutOfRange { .. } => Reason::PitchOutOfRange,
                _ => return Err(e.into()),
            };
            return scale_free(input, cfg, code, e.to_string());
        }
    };
    let times = input.frame_times_s;
    let grid = TimeGrid::for_frames(times)
        .filter(|g| g.len >= 16)
        .ok_or(MeasureError::TooFewFrames(times.len()))?;
    let fs = grid.fs_hz;
    let mut warnings = geo.report().warnings.clone();
    if fs / 2.0 < cfg.band_hz[1] {
        warnings.push(format!(
            "the analysis rate {fs:.2} fps resolves frequencies only up to {:.2} Hz (Nyquist); galloping faster than that (the band reaches {} Hz) would alias to a lower frequency",
            fs / 2.0,
            cfg.band_hz[1]
        ));
    }
    let n_cond = input.centrelines.len();
    let conductors: Vec<Conductor> = (0..n_cond)
        .into_par_iter()
        .map(|c| Conductor::analyse(map_all(&geo, input, c), times, &grid, cfg))
        .collect();
    let pairs: Vec<[usize; 2]> = cfg
        .pairs
        .clone()
        .unwrap_or_else(|| (1..n_cond).map(|c| [c - 1, c]).collect());
    let sigmas = effective_sigmas(&geo, &cfg.noise, times.len());
    let subs: Vec<Option<Sub>> = conductors
        .iter()
        .map(|c| c.data.as_ref().ok().map(Sub::new))
        .collect();
    let ctx = Ctx {
        input,
        grid: &grid,
        cfg,
        subs: &subs,
        pairs: &pairs,
    };

    // Monte Carlo.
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
                    let mut out = run(&g, &ctx, RunKind::Replicate(Box::new(rng)));
                    // A frame clock off by ε scales every frequency by 1 + ε.
                    for f in out.frequency.iter_mut().flatten() {
                        *f *= 1.0 + draw.clock;
                    }
                    out
                }
                Err(_) => Run {
                    frequency: vec![None; n_cond],
                    amplitude: vec![None; n_cond],
                    spacing: vec![None; pairs.len()],
                },
            }
        })
        .collect();
    // The same estimator on the measured data (the replicates' reference) and the
    // first-order sensitivities.
    let none = || Run {
        frequency: vec![None; n_cond],
        amplitude: vec![None; n_cond],
        spacing: vec![None; pairs.len()],
    };
    let reference = if cfg.monte_carlo > 0 {
        run(&geo, &ctx, RunKind::Reference)
    } else {
        none()
    };
    let h_range = 1.0;
    let h_pitch = 1e-3;
    let sens = |p: Perturbation| -> Run {
        match geo.perturbed(&p) {
            Ok(g) => run(&g, &ctx, RunKind::Sensitivity),
            Err(_) => none(),
        }
    };
    let [rp, rm, pp, pm] = [
        Perturbation {
            range_offset_m: h_range,
            ..Default::default()
        },
        Perturbation {
            range_offset_m: -h_range,
            ..Default::default()
        },
        Perturbation {
            pitch_offset_rad: h_pitch,
            ..Default::default()
        },
        Perturbation {
            pitch_offset_rad: -h_pitch,
            ..Default::default()
        },
    ]
    .map(sens);
    let deriv = |plus: Option<f64>, minus: Option<f64>, h: f64| match (plus, minus) {
        (Some(a), Some(b)) => (a - b) / (2.0 * h),
        _ => 0.0,
    };

    // The 95 % interval of one quantity: Monte Carlo when it ran, else ±1.96 σ first order.
    let interval = |est: f64,
                    reference: Option<f64>,
                    get: &dyn Fn(&Run) -> Option<f64>,
                    floor: f64,
                    sigma_first: f64|
     -> Result<([f64; 2], Option<McSummary>), String> {
        if cfg.monte_carlo == 0 {
            let h = (1.96 * sigma_first).max(floor);
            return Ok(([est - h, est + h], None));
        }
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
    };

    let mut pixel_jitter_px = Vec::with_capacity(n_cond);
    let mut results = Vec::with_capacity(n_cond);
    for (c, cond) in conductors.iter().enumerate() {
        let plane = Some(geo.report().planes[c].clone());
        let track = TrackSummary {
            frames: times.len(),
            mapped: cond.mapped_count,
            mapped_fraction: cond.mapped_count as f64 / times.len() as f64,
            lost_s: lost_spans(&cond.mapped, times),
        };
        let first_frame = cond.mapped.iter().position(|m| m.is_some());
        let station_of = |x: f64| Station {
            x_m: x,
            pixel_first_frame: first_frame.and_then(|f| {
                input.centrelines[c][f]
                    .as_ref()
                    .and_then(|p| geo.pixel_at_station(c, f, p, x))
            }),
        };
        let d = match &cond.data {
            Err(nm) => {
                pixel_jitter_px.push(None);
                results.push(ConductorResult {
                    conductor: c,
                    plane,
                    track,
                    stations: None,
                    amplitude: Quantity::NotMeasurable(nm.clone()),
                    frequency: Quantity::NotMeasurable(nm.clone()),
                    stationarity: Quantity::NotMeasurable(nm.clone()),
                    displacement: None,
                });
                continue;
            }
            Ok(d) => d,
        };
        let stations = Some(StationGrid {
            first_x_m: d.disp.stations_x_m[0],
            last_x_m: *d.disp.stations_x_m.last().expect("stations"),
            count: d.disp.stations_x_m.len(),
        });
        let k_amp = d.amp.as_ref().map_or(d.ref_idx[0], |a| a.2);
        let x_amp = d.disp.stations_x_m[k_amp];
        // Jitter in pixels at the amplitude station: residual scatter over the local scale.
        let scale_px = first_frame.and_then(|f| {
            let px = station_of(x_amp).pixel_first_frame?;
            geo.vertical_scale_m_per_px(c, f, px)
        });
        let sub = subs[c].as_ref().expect("data implies sub");
        let kpos = d
            .subset
            .iter()
            .position(|s| *s == k_amp)
            .expect("in subset");
        let res = &sub.residual[kpos];
        let res_sigma_m = (variance(res)).sqrt() * sub.scale;
        let jitter_px = scale_px.map(|s| res_sigma_m / s);
        pixel_jitter_px.push(jitter_px);
        let sigma_px = cfg.noise.pixel_sigma_px.or(jitter_px).unwrap_or(0.0);

        let frequency = match &d.freq {
            Err(nm) => Quantity::NotMeasurable(nm.clone()),
            Ok(fi) => {
                let f0 = fi.peak.frequency_hz;
                let series = &d.disp.motion_m[k_amp];
                // Cramér-Rao bound of a tone's frequency in white noise (one station), for
                // the first-order interval: σ_f = √12 σ / (a N^1.5) · fs / 2π.
                let tone = spectrum::tone_amplitude(series, &spectrum::hann(series.len()), fs, f0)
                    .max(1e-12);
                let n = series.len() as f64;
                let crlb =
                    12f64.sqrt() * res_sigma_m / (tone * n.powf(1.5)) * fs / std::f64::consts::TAU;
                let sigma_f = crlb.hypot(f0 * cfg.noise.clock_ppm * 1e-6);
                match interval(
                    f0,
                    reference.frequency[c],
                    &|r| r.frequency[c],
                    FLOOR_HZ,
                    sigma_f,
                ) {
                    Err(why) => Quantity::not(Reason::NoDominantPeak, why),
                    Ok((ci, mc)) => {
                        let (sf, sa) = spectrum::amplitude_spectrum(
                            series,
                            fs,
                            cfg.band_hz[1].min(fs / 2.0),
                            cfg.spectrum_points,
                        );
                        if f0 > 0.4 * fs {
                            warnings.push(format!(
                                "conductor {c}: the peak at {f0:.3} Hz is above 0.4 x the analysis rate ({fs:.2} fps), fewer than 2.5 samples per cycle: the rate is too low for it (Nyquist {:.2} Hz) and it may be an alias; analyse at a higher rate",
                                fs / 2.0
                            ));
                        } else if (cfg.amplitude.harmonics as f64) * f0 > fs / 2.0 {
                            warnings.push(format!(
                                "conductor {c}: harmonic {} of {f0:.3} Hz lies above the Nyquist frequency {:.2} Hz; the waveform's shape (and so the amplitude) is under-sampled",
                                cfg.amplitude.harmonics,
                                fs / 2.0
                            ));
                        }
                        Quantity::Measured(Frequency {
                            frequency_hz: f0,
                            ci95_hz: ci,
                            bin_width_hz: fs / grid.len as f64,
                            cycles: f0 * grid.duration_s(),
                            prominence: fi.peak.prominence,
                            nyquist_hz: fs / 2.0,
                            harmonics: spectrum::harmonics(series, fs, f0, cfg.report_harmonics),
                            spectrum: SpectrumSeries {
                                station_x_m: x_amp,
                                frequency_hz: sf,
                                amplitude_m: sa,
                            },
                            monte_carlo: mc,
                        })
                    }
                }
            }
        };

        let amplitude = match (&d.freq, &d.amp) {
            (Err(nm), _) => Quantity::NotMeasurable(match nm.code {
                Reason::TooFewCycles | Reason::MostlyLost => nm.clone(),
                _ => NotMeasurable {
                    code: Reason::NeedsFrequency,
                    reason: format!("the sliding-window amplitude needs the galloping frequency, which is not measurable: {}", nm.reason),
                },
            }),
            (Ok(_), None) => Quantity::not(
                Reason::MostlyLost,
                "every sliding window has too many tracking gaps",
            ),
            (Ok(_), Some((scan, a, k, w))) => {
                let first_order = FirstOrder::new(
                    deriv(rp.amplitude[c], rm.amplitude[c], h_range),
                    deriv(pp.amplitude[c], pm.amplitude[c], h_pitch),
                    scale_px.unwrap_or(0.0),
                    sigmas.range_m,
                    sigmas.pitch_deg,
                    sigma_px,
                );
                match interval(*a, reference.amplitude[c], &|r| r.amplitude[c], FLOOR_M, first_order.total) {
                    Err(why) => Quantity::not(Reason::NoDominantPeak, why),
                    Ok((ci, mc)) => {
                        let maxima = scan.station_maxima();
                        let profile = maxima
                            .iter()
                            .zip(&scan.stations)
                            .filter_map(|(m, k)| {
                                m.map(|(a, _)| ProfilePoint {
                                    x_m: d.disp.stations_x_m[*k],
                                    amplitude_m: a,
                                })
                            })
                            .collect();
                        let win = scan.windows[*w];
                        let envelope = scan.windows
                            .iter()
                            .zip(&scan.per_window[*k])
                            .filter_map(|(wi, a)| {
                                a.map(|a| EnvelopePoint {
                                    t_s: grid.t(wi.start) + wi.len as f64 / 2.0 / fs,
                                    amplitude_m: a,
                                })
                            })
                            .collect();
                        Quantity::Measured(Amplitude {
                            amplitude_m: *a,
                            ci95_m: [ci[0].max(0.0), ci[1]],
                            station: station_of(d.disp.stations_x_m[*k]),
                            time_s: grid.t(win.start) + win.len as f64 / 2.0 / fs,
                            window_s: win.len as f64 / fs,
                            profile,
                            envelope,
                            first_order,
                            monte_carlo: mc,
                        })
                    }
                }
            }
        };

        let stationarity = match &d.freq {
            Err(nm) if nm.code == Reason::TooFewCycles => Quantity::NotMeasurable(nm.clone()),
            _ => match adfuller(&d.disp.motion_m[k_amp]) {
                Err(e) => Quantity::not(Reason::SeriesTooShort, format!("ADF test: {e}")),
                Ok(adf) => {
                    let stationary = adf.p_value <= cfg.adf_alpha;
                    let windows = match &d.freq {
                        Ok(fi) if !stationary || cfg.always_drift_windows => fi.windows.clone(),
                        _ => Vec::new(),
                    };
                    if !stationary {
                        warnings.push(format!(
                            "conductor {c}: the displacement is not stationary (ADF p = {:.3} > {}); see the per-window frequencies",
                            adf.p_value, cfg.adf_alpha
                        ));
                    }
                    Quantity::Measured(Stationarity {
                        adf,
                        station_x_m: x_amp,
                        stationary,
                        alpha: cfg.adf_alpha,
                        windows,
                    })
                }
            },
        };
        if let Ok(fi) = &d.freq {
            if fi.drifting {
                warnings.push(format!(
                    "conductor {c}: the frequency drifts over the clip ({:.3} -> {:.3} Hz in the sub-windows); the amplitude windows follow it",
                    fi.windows.first().map_or(0.0, |w| w.frequency_hz),
                    fi.windows.last().map_or(0.0, |w| w.frequency_hz)
                ));
            }
        }

        let displacement = Some(DisplacementSeries {
            station_x_m: x_amp,
            t_s: (0..grid.len).map(|j| grid.t(j)).collect(),
            displacement_m: d.disp.motion_m[k_amp].clone(),
            smoothed_m: d.smooth[k_amp].clone(),
            gap: d.disp.gap[k_amp].clone(),
        });
        results.push(ConductorResult {
            conductor: c,
            plane,
            track,
            stations,
            amplitude,
            frequency,
            stationarity,
            displacement,
        });
    }

    // Pairs.
    let mut pair_results = Vec::with_capacity(pairs.len());
    for (i, &[a, b]) in pairs.iter().enumerate() {
        let spacing = match (&conductors[a].data, &conductors[b].data) {
            (Err(nm), _) | (_, Err(nm)) => Quantity::not(
                nm.code,
                format!(
                    "conductor {}: {}",
                    if conductors[a].data.is_err() { a } else { b },
                    nm.reason
                ),
            ),
            (Ok(da), Ok(db)) => {
                let off = geo.plane_offset_m(b) - geo.plane_offset_m(a);
                match spacing::common_stations(&da.disp, &db.disp, 2 * cfg.mc_stations.max(50)) {
                    None => Quantity::not(
                        Reason::NoCommonStations,
                        format!("conductors {a} and {b} share no span station seen in most frames"),
                    ),
                    Some(st) => {
                        match spacing::minimum(&da.disp, &da.smooth, &db.disp, &db.smooth, off, &st)
                        {
                            None => Quantity::not(
                                Reason::MostlyLost,
                                format!(
                                "conductors {a} and {b} are never both tracked at a shared station"
                            ),
                            ),
                            Some(m) => {
                                let scale = pixel_scale_for_pair(&results, a, b);
                                let sigma_px = cfg
                                    .noise
                                    .pixel_sigma_px
                                    .or_else(|| {
                                        pixel_jitter_px[a]
                                            .zip(pixel_jitter_px[b])
                                            .map(|(x, y)| x.max(y))
                                    })
                                    .unwrap_or(0.0);
                                let first_order = FirstOrder::new(
                                    deriv(rp.spacing[i], rm.spacing[i], h_range),
                                    deriv(pp.spacing[i], pm.spacing[i], h_pitch),
                                    std::f64::consts::SQRT_2 * scale,
                                    sigmas.range_m,
                                    sigmas.pitch_deg,
                                    sigma_px,
                                );
                                match interval(
                                    m.spacing_m,
                                    reference.spacing[i],
                                    &|r| r.spacing[i],
                                    FLOOR_M,
                                    first_order.total,
                                ) {
                                    Err(why) => Quantity::not(Reason::MostlyLost, why),
                                    Ok((ci, mc)) => {
                                        // Side-by-side phases: their across-span motion moves
                                        // along the camera's rays and is not observed, yet it
                                        // changes the distance between the planes. Bound it by
                                        // an orbit of the noise model's axis ratio on each
                                        // conductor's measured vertical amplitude, projected on
                                        // the direction between the two (|Δy| / spacing).
                                        let ratio = cfg.noise.unobserved_orbit_axis_ratio;
                                        let ci = if off.abs() > 1e-6 && ratio > 0.0 {
                                            let half = |c: usize| {
                                                results[c]
                                                    .amplitude
                                                    .value()
                                                    .map_or(0.0, |x| 0.5 * x.amplitude_m)
                                            };
                                            let e = ratio
                                                * (half(a) + half(b))
                                                * (off.abs() / m.spacing_m.max(off.abs()));
                                            warnings.push(format!(
                                                "spacing {a}-{b}: the phases lie side by side ({:.2} m between their planes, {}); their across-span motion is not seen by one camera, so the interval allows ±{:.2} m for it (orbits up to axis ratio {ratio}, noise.unobserved_orbit_axis_ratio)",
                                                off.abs(),
                                                geo.report().planes[b].basis,
                                                e
                                            ));
                                            [ci[0] - e, ci[1] + e]
                                        } else {
                                            ci
                                        };
                                        let first =
                                            conductors[a].mapped.iter().position(|m| m.is_some());
                                        let px = first.and_then(|f| {
                                            input.centrelines[a][f]
                                                .as_ref()
                                                .and_then(|p| geo.pixel_at_station(a, f, p, m.x_m))
                                        });
                                        let rep = geo.report();
                                        Quantity::Measured(Spacing {
                                            min_spacing_m: m.spacing_m,
                                            ci95_m: [ci[0].max(0.0), ci[1]],
                                            time_s: grid.t(m.sample),
                                            station: Station {
                                                x_m: m.x_m,
                                                pixel_first_frame: px,
                                            },
                                            static_spacing_m: m.static_m,
                                            plane_offset_m: off,
                                            basis: format!(
                                                "conductor {a}: {}; conductor {b}: {}",
                                                rep.planes[a].basis, rep.planes[b].basis
                                            ),
                                            first_order,
                                            monte_carlo: mc,
                                        })
                                    }
                                }
                            }
                        }
                    }
                }
            }
        };
        pair_results.push(PairResult { a, b, spacing });
    }

    Ok(Measurement {
        mapping: geo.mapping(),
        geometry: Some(geo.report().clone()),
        analysis_fps: fs,
        duration_s: grid.duration_s(),
        conductors: results,
        pairs: pair_results,
        uncertainty: UncertaintyReport {
            noise: cfg.noise,
            effective: sigmas,
            pixel_jitter_px,
            replicates: cfg.monte_carlo,
            seed: cfg.seed,
            method: if cfg.monte_carlo > 0 {
                "Monte Carlo over the sensor noise model (range, pitch, azimuth re-solved exactly) and resampled fit residuals; basic bootstrap 95 % intervals".into()
            } else {
                "first order only (Monte Carlo off): ±1.96 σ of the paper's §5.2 budget; frequency: Cramér-Rao bound of a tone in the residual noise".into()
            },
        },
        warnings,
    })
}

/// Metres per pixel of the pair's first conductor at its amplitude station (for the
/// first-order pixel term of a spacing), from its first-order budget.
fn pixel_scale_for_pair(results: &[ConductorResult], a: usize, b: usize) -> f64 {
    let scale = |c: usize| {
        results[c].amplitude.value().and_then(|amp| {
            let f = amp.first_order;
            (f.sigma_pixel_px > 0.0).then(|| f.pixel / f.sigma_pixel_px)
        })
    };
    scale(a).or(scale(b)).unwrap_or(0.0)
}

/// Frequencies and stationarity from the undistorted pixel motion, when no metric scale
/// exists (see [`measure`]). The frequency interval is the Cramér-Rao one (no sensor model
/// applies); amplitudes and spacings are not measurable for `code`.
fn scale_free(
    input: &ClipInput,
    cfg: &MeasureConfig,
    code: Reason,
    why: String,
) -> Result<Measurement, MeasureError> {
    if let Err(e) = input.intrinsics.validate() {
        return Err(GeometryError::Intrinsics(e).into());
    }
    let times = input.frame_times_s;
    let grid = TimeGrid::for_frames(times)
        .filter(|g| g.len >= 16)
        .ok_or(MeasureError::TooFewFrames(times.len()))?;
    let fs = grid.fs_hz;
    let n_cond = input.centrelines.len();
    for (c, t) in input.centrelines.iter().enumerate() {
        if t.len() != times.len() {
            return Err(GeometryError::FrameCountMismatch {
                conductor: c,
                got: t.len(),
                expected: times.len(),
            }
            .into());
        }
    }
    let why = format!("no metric scale: {why}");
    let mut warnings = vec![format!(
        "{why}; frequencies and stationarity are measured from the motion in pixels, amplitudes and spacings are not measurable"
    )];
    let mut results = Vec::with_capacity(n_cond);
    for c in 0..n_cond {
        // Undistorted pixels as (x, z): the frequency does not depend on the scale.
        let mapped: Vec<Option<Vec<SpanPoint>>> = input.centrelines[c]
            .iter()
            .map(|p| {
                p.as_ref().filter(|p| p.len() >= 2).map(|p| {
                    p.iter()
                        .map(|q| {
                            let u = input.intrinsics.undistort_pixel(*q);
                            SpanPoint {
                                x_m: u[0],
                                z_m: -u[1],
                            }
                        })
                        .collect()
                })
            })
            .collect();
        let cond = Conductor::analyse(mapped, times, &grid, cfg);
        let track = TrackSummary {
            frames: times.len(),
            mapped: cond.mapped_count,
            mapped_fraction: cond.mapped_count as f64 / times.len() as f64,
            lost_s: lost_spans(&cond.mapped, times),
        };
        let not = |q: &str| Quantity::not(code, format!("{q}: {why}"));
        let (frequency, stationarity) = match &cond.data {
            Err(nm) => (
                Quantity::NotMeasurable(nm.clone()),
                Quantity::NotMeasurable(nm.clone()),
            ),
            Ok(d) => {
                let k = d.ref_idx[0];
                let series = &d.disp.motion_m[k];
                let frequency = match &d.freq {
                    Err(nm) => Quantity::NotMeasurable(nm.clone()),
                    Ok(fi) => {
                        let f0 = fi.peak.frequency_hz;
                        let res: Vec<f64> = series
                            .iter()
                            .zip(&d.smooth[k])
                            .map(|(a, b)| a - b)
                            .collect();
                        let tone =
                            spectrum::tone_amplitude(series, &spectrum::hann(series.len()), fs, f0)
                                .max(1e-12);
                        let n = series.len() as f64;
                        let crlb = 12f64.sqrt() * variance(&res).sqrt() / (tone * n.powf(1.5)) * fs
                            / std::f64::consts::TAU;
                        let sigma_f = crlb.hypot(f0 * cfg.noise.clock_ppm * 1e-6);
                        let h = (1.96 * sigma_f).max(FLOOR_HZ);
                        Quantity::Measured(Frequency {
                            frequency_hz: f0,
                            ci95_hz: [f0 - h, f0 + h],
                            bin_width_hz: fs / grid.len as f64,
                            cycles: f0 * grid.duration_s(),
                            prominence: fi.peak.prominence,
                            nyquist_hz: fs / 2.0,
                            harmonics: Vec::new(),
                            spectrum: SpectrumSeries {
                                station_x_m: 0.0,
                                frequency_hz: Vec::new(),
                                amplitude_m: Vec::new(),
                            },
                            monte_carlo: None,
                        })
                    }
                };
                let stationarity = match &d.freq {
                    Err(nm) if nm.code == Reason::TooFewCycles => {
                        Quantity::NotMeasurable(nm.clone())
                    }
                    _ => match adfuller(series) {
                        Err(e) => Quantity::not(Reason::SeriesTooShort, format!("ADF test: {e}")),
                        Ok(adf) => {
                            let stationary = adf.p_value <= cfg.adf_alpha;
                            let windows = match &d.freq {
                                Ok(fi) if !stationary || cfg.always_drift_windows => {
                                    fi.windows.clone()
                                }
                                _ => Vec::new(),
                            };
                            Quantity::Measured(Stationarity {
                                adf,
                                station_x_m: 0.0,
                                stationary,
                                alpha: cfg.adf_alpha,
                                windows,
                            })
                        }
                    },
                };
                (frequency, stationarity)
            }
        };
        results.push(ConductorResult {
            conductor: c,
            plane: None,
            track,
            stations: None,
            amplitude: not("amplitude"),
            frequency,
            stationarity,
            displacement: None,
        });
    }
    let pairs: Vec<[usize; 2]> = cfg
        .pairs
        .clone()
        .unwrap_or_else(|| (1..n_cond).map(|c| [c - 1, c]).collect());
    let pair_results = pairs
        .iter()
        .map(|&[a, b]| PairResult {
            a,
            b,
            spacing: Quantity::not(code, format!("spacing: {why}")),
        })
        .collect();
    if fs / 2.0 < cfg.band_hz[1] {
        warnings.push(format!(
            "the analysis rate {fs:.2} fps resolves frequencies only up to {:.2} Hz (Nyquist)",
            fs / 2.0
        ));
    }
    Ok(Measurement {
        mapping: cfg.geometry.mapping,
        geometry: None,
        analysis_fps: fs,
        duration_s: grid.duration_s(),
        conductors: results,
        pairs: pair_results,
        uncertainty: UncertaintyReport {
            noise: cfg.noise,
            effective: EffectiveSigmas {
                range_reading_m: 0.0,
                range_reading_source: "none: no usable range".into(),
                range_readings: 0,
                range_m: 0.0,
                pitch_deg: 0.0,
                azimuth_deg: 0.0,
                clock_ppm: cfg.noise.clock_ppm,
            },
            pixel_jitter_px: vec![None; n_cond],
            replicates: 0,
            seed: cfg.seed,
            method: "no metric scale: frequency intervals from the Cramér-Rao bound of a tone in the residual noise".into(),
        },
        warnings,
    })
}
