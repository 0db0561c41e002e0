//! `gallop bench accuracy`: pixels-to-metres accuracy, the paper's Table 5 and more.
//!
//! Every row is a simulator scene measured over many seeds with the simulator's *truth*
//! centrelines (so segmentation error is excluded), resampled to 200 points like the contour
//! stage's output, with optional Gaussian pixel noise, and the simulator's noisy sensor log
//! (laser 10 Hz σ 0.3 m, gimbal 0.3" with a mounting bias). Each scene has three phases so the
//! inter-phase spacing is measured too. For each seed the three mappings are run and compared
//! with `truth.json`'s definitions; the span-plane mapping (the default) also gives 95 %
//! intervals, whose coverage of the truth is counted. Targets are printed next to the
//! results with PASS/FAIL, and the amplitude error against elevation is drawn as a PNG (the
//! paper's Figure 6).
//!
//! Truth-only: no frame is rendered, so the bench takes a minute or two.

use anyhow::{bail, Context, Result};
use gallop_capture::Sensors;
use gallop_geometry::{CentrelineTracks, ClipInput, GeometryConfig, Mapping, PlaneSpec};
use gallop_report::plot::{Chart, Series, PALETTE};
use gallop_signal::uncertainty::NoiseModel;
use gallop_signal::{measure, MeasureConfig, Measurement};
use gallop_sim::scene::ConductorSpec;
use gallop_sim::{Scene, Simulation};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Arguments of `gallop bench accuracy`.
#[derive(clap::Args)]
pub struct Args {
    /// Seeds per row (the paper's Table 5 is one run; 20 give a mean and a coverage).
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// Frames per clip at the scene's 25 fps.
    #[arg(long, default_value_t = 500)]
    frames: usize,
    /// Analysis frame rate (frames are subsampled to it, as `gallop measure` does).
    #[arg(long, default_value_t = 12.5)]
    analysis_fps: f64,
    /// Gaussian noise added to the truth centrelines' v coordinate, pixels.
    #[arg(long, default_value_t = 0.3)]
    pixel_noise: f64,
    /// Monte-Carlo replicates for the span-plane intervals.
    #[arg(long, default_value_t = 100)]
    replicates: usize,
    /// Only rows whose name contains this text.
    #[arg(long)]
    rows: Option<String>,
    /// Where to draw the error-against-elevation chart.
    #[arg(long, default_value = "bench-accuracy.png")]
    png: PathBuf,
    /// Also write the per-row statistics as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// How the phases hang.
#[derive(Clone, Copy, PartialEq)]
enum Arrangement {
    /// One above the other, 4 m apart (a 110 kV double-circuit side).
    Vertical,
    /// Side by side, 5 m apart.
    Horizontal,
}

/// One row of the table.
#[derive(Clone)]
struct Row {
    name: &'static str,
    elevation_deg: f64,
    yaw_deg: f64,
    axis_ratio: f64,
    arrangement: Arrangement,
    reveal_span_azimuth: bool,
    /// In-plane galloping: the targets and the coverage apply.
    in_plane: bool,
    /// The paper's Table 5 (without IPM, with IPM + ELT), metres, where it has the row.
    paper: Option<(f64, f64)>,
}

fn rows() -> Vec<Row> {
    let base = Row {
        name: "",
        elevation_deg: 30.0,
        yaw_deg: 0.0,
        axis_ratio: 0.0,
        arrangement: Arrangement::Vertical,
        reveal_span_azimuth: true,
        in_plane: true,
        paper: None,
    };
    vec![
        Row {
            name: "elevation 15",
            elevation_deg: 15.0,
            paper: Some((0.12, 0.08)),
            ..base.clone()
        },
        Row {
            name: "elevation 30",
            elevation_deg: 30.0,
            paper: Some((0.31, 0.15)),
            ..base.clone()
        },
        Row {
            name: "elevation 45",
            elevation_deg: 45.0,
            paper: Some((0.58, 0.28)),
            ..base.clone()
        },
        Row {
            name: "elevation 60",
            elevation_deg: 60.0,
            paper: Some((0.94, 0.42)),
            ..base.clone()
        },
        Row {
            name: "yaw 30 (elev 30)",
            yaw_deg: 30.0,
            ..base.clone()
        },
        Row {
            name: "no span azimuth, VP (elev 30, yaw 20)",
            yaw_deg: 20.0,
            reveal_span_azimuth: false,
            ..base.clone()
        },
        Row {
            name: "horizontal phases (elev 30)",
            arrangement: Arrangement::Horizontal,
            ..base.clone()
        },
        Row {
            name: "elliptical 0.4 (elev 30)",
            axis_ratio: 0.4,
            in_plane: false,
            ..base.clone()
        },
        Row {
            name: "elliptical 0.4 (elev 60)",
            elevation_deg: 60.0,
            axis_ratio: 0.4,
            in_plane: false,
            ..base
        },
    ]
}

/// The paper's Table 5 condition (2.0 m, 0.5 Hz, clear weather) with three phases.
fn scene(row: &Row, seed: u64, frames: usize) -> Result<Scene> {
    let name = match row.elevation_deg as u32 {
        15 => "table5-15",
        45 => "table5-45",
        60 => "table5-60",
        _ => "table5-30",
    };
    let mut s = Scene::preset(name, seed)?;
    s.frames = frames;
    s.camera.elevation_deg = row.elevation_deg;
    s.camera.yaw_deg = row.yaw_deg;
    s.gallop.axis_ratio = row.axis_ratio;
    s.gallop.tilt_deg = 0.0;
    s.sensors.reveal_span_azimuth = row.reveal_span_azimuth;
    // Phase lags of 40° make adjacent phases approach each other (the spacing compresses).
    s.conductors = (0..3)
        .map(|k| {
            let (y, z) = match row.arrangement {
                Arrangement::Vertical => (0.0, 32.0 - 4.0 * k as f64),
                Arrangement::Horizontal => (-5.0 + 5.0 * k as f64, 24.0),
            };
            ConductorSpec {
                label: ["A", "B", "C"][k].into(),
                a_y_m: y,
                b_y_m: y,
                a_z_m: z,
                b_z_m: z,
                phase_lag_deg: 40.0 * k as f64,
                ..ConductorSpec::default()
            }
        })
        .collect();
    s.laser_target.conductor = 1;
    Ok(s)
}

/// SplitMix64 and Box-Muller: a seeded Gaussian for the pixel noise. Written out because the
/// CLI crate has no random-number dependency and this is all it needs.
struct Gauss(u64);

impl Gauss {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn sample(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// One seed of one row: truth and what each mapping measured.
struct Outcome {
    /// Per mapping (in [`Mapping::ALL`] order), per conductor: measured amplitude.
    amplitude: Vec<Vec<Option<f64>>>,
    amplitude_truth: Vec<f64>,
    /// Span-plane: per conductor (value, ci, truth).
    amp_ci: Vec<Option<[f64; 2]>>,
    frequency: Vec<Option<(f64, [f64; 2])>>,
    frequency_truth: Vec<f64>,
    spacing: Vec<Option<(f64, [f64; 2])>>,
    spacing_truth: Vec<f64>,
    /// ipm-elt: whether its pitch came from the vanishing point.
    ipm_vp_pitch: bool,
}

fn run_seed(row: &Row, seed: u64, args: &Args) -> Result<Outcome> {
    let scene = scene(row, seed, args.frames)?;
    let sim = Simulation::new(&scene).with_context(|| format!("row `{}` seed {seed}", row.name))?;
    let truth = sim.truth();
    let step = ((scene.fps / args.analysis_fps).round() as usize).max(1);
    let frames: Vec<usize> = (0..sim.frame_count()).step_by(step).collect();
    let times: Vec<f64> = frames.iter().map(|&f| sim.time_s(f)).collect();
    let mut noise = Gauss(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 0x5eed);
    let tracks: CentrelineTracks = (0..sim.conductor_count())
        .map(|c| {
            frames
                .iter()
                .map(|&f| {
                    sim.true_centreline_resampled_px(c, f, 200).map(|mut r| {
                        for q in &mut r {
                            q[1] += args.pixel_noise * noise.sample();
                        }
                        r
                    })
                })
                .collect()
        })
        .collect();
    let sensors = Sensors::from_rows(&sim.sensor_rows());
    let meta = sim.meta();
    let input = ClipInput {
        frame_times_s: &times,
        centrelines: &tracks,
        intrinsics: &meta.camera,
        sensors: &sensors,
    };
    let n = tracks.len();
    let laser = truth.laser_target.conductor;
    let planes = match row.arrangement {
        Arrangement::Vertical => PlaneSpec::vertical_arrangement(n, laser),
        Arrangement::Horizontal => PlaneSpec::horizontal_arrangement(n, laser, 5.0),
    };
    let spec = &scene.sensors;
    // The device's specification as a user would enter it: the laser's per-reading noise and
    // accuracy class, the gimbal's encoder noise and a mounting-bias tolerance that the
    // simulator's fixed biases (0.02°, -0.03°) fall within.
    let noise_model = NoiseModel {
        range_sigma_m: Some(spec.range_sigma_m),
        range_bias_sigma_m: 0.3,
        angle_sigma_deg: spec.angle_sigma_arcsec / 3600.0,
        angle_bias_sigma_deg: 0.05,
        span_azimuth_sigma_deg: 0.2,
        pixel_sigma_px: None,
        // A camera crystal's tolerance; the simulator's clock is exact, so the frequency
        // intervals are conservative here.
        clock_ppm: 50.0,
        unobserved_orbit_axis_ratio: NoiseModel::default().unobserved_orbit_axis_ratio,
    };
    let run = |mapping: Mapping, replicates: usize| -> Result<Measurement> {
        let cfg = MeasureConfig {
            geometry: GeometryConfig {
                mapping,
                span_azimuth_deg: meta.span_azimuth_deg,
                laser_conductor: laser,
                planes: planes.clone(),
                ..Default::default()
            },
            noise: noise_model,
            monte_carlo: replicates,
            seed,
            ..Default::default()
        };
        measure(&input, &cfg)
            .with_context(|| format!("row `{}` seed {seed} mapping {mapping}", row.name))
    };
    let mut amplitude = Vec::new();
    let mut main = None;
    let mut ipm_vp_pitch = false;
    for mapping in Mapping::ALL {
        let m = if mapping == Mapping::SpanPlane {
            run(mapping, args.replicates)?
        } else {
            // Only the value is compared for the other mappings: no Monte Carlo.
            run(mapping, 0)?
        };
        amplitude.push(
            m.conductors
                .iter()
                .map(|c| c.amplitude.value().map(|a| a.amplitude_m))
                .collect(),
        );
        if mapping == Mapping::IpmElt {
            ipm_vp_pitch = m
                .geometry
                .as_ref()
                .and_then(|g| g.ipm.as_ref())
                .is_some_and(|i| {
                    i.pitch_source == gallop_geometry::ipm::PitchSource::VanishingPoint
                });
        }
        if mapping == Mapping::SpanPlane {
            main = Some(m);
        }
    }
    let m = main.expect("span-plane ran");
    let spacing_truth: Vec<f64> = m
        .pairs
        .iter()
        .map(|p| {
            truth
                .spacings
                .iter()
                .find(|s| s.a == p.a && s.b == p.b)
                .map_or(f64::NAN, |s| s.min_spacing_m)
        })
        .collect();
    if spacing_truth.iter().any(|s| !s.is_finite()) {
        bail!(
            "row `{}`: the truth has no spacing for a measured pair",
            row.name
        );
    }
    Ok(Outcome {
        amplitude,
        amplitude_truth: truth.conductors.iter().map(|c| c.amplitude_m).collect(),
        amp_ci: m
            .conductors
            .iter()
            .map(|c| c.amplitude.value().map(|a| a.ci95_m))
            .collect(),
        frequency: m
            .conductors
            .iter()
            .map(|c| c.frequency.value().map(|f| (f.frequency_hz, f.ci95_hz)))
            .collect(),
        frequency_truth: truth.conductors.iter().map(|c| c.frequency_hz).collect(),
        spacing: m
            .pairs
            .iter()
            .map(|p| p.spacing.value().map(|s| (s.min_spacing_m, s.ci95_m)))
            .collect(),
        spacing_truth,
        ipm_vp_pitch,
    })
}

/// Errors and coverage of one quantity over a row.
#[derive(Default, Clone, Copy, Serialize)]
struct Stat {
    n: usize,
    missing: usize,
    sum_abs: f64,
    max_abs: f64,
    sum_signed: f64,
    covered: usize,
    with_ci: usize,
}

impl Stat {
    fn add(&mut self, value: Option<f64>, truth: f64, ci: Option<[f64; 2]>) {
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
    fn mean_abs(&self) -> f64 {
        self.sum_abs / self.n.max(1) as f64
    }
    fn bias(&self) -> f64 {
        self.sum_signed / self.n.max(1) as f64
    }
    fn coverage(&self) -> f64 {
        self.covered as f64 / self.with_ci.max(1) as f64
    }
    fn cell(&self) -> String {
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
    fn merge(&mut self, o: &Stat) {
        self.n += o.n;
        self.missing += o.missing;
        self.sum_abs += o.sum_abs;
        self.sum_signed += o.sum_signed;
        self.max_abs = self.max_abs.max(o.max_abs);
        self.covered += o.covered;
        self.with_ci += o.with_ci;
    }
}

#[derive(Serialize)]
struct RowStats {
    row: String,
    elevation_deg: f64,
    in_plane: bool,
    seeds: usize,
    /// Amplitude error per mapping (pixel, ipm-elt, span-plane).
    amplitude: [Stat; 3],
    /// Span-plane amplitude bias (mean signed error), metres.
    amplitude_bias_m: f64,
    frequency: Stat,
    spacing: Stat,
    ipm_vp_pitch_share: f64,
    paper_without_ipm_m: Option<f64>,
    paper_ipm_elt_m: Option<f64>,
}

fn pass(ok: bool) -> &'static str {
    if ok {
        "PASS"
    } else {
        "FAIL"
    }
}

/// Runs `gallop bench accuracy`.
pub fn run(args: Args) -> Result<()> {
    if args.seeds == 0
        || args.frames < 50
        || args.analysis_fps.is_nan()
        || args.analysis_fps <= 0.0
        || args.pixel_noise < 0.0
    {
        bail!("need --seeds >= 1, --frames >= 50, --analysis-fps > 0 and --pixel-noise >= 0");
    }
    let selected: Vec<Row> = rows()
        .into_iter()
        .filter(|r| {
            args.rows
                .as_ref()
                .is_none_or(|f| r.name.contains(f.as_str()))
        })
        .collect();
    if selected.is_empty() {
        bail!(
            "--rows {:?} matches no row; rows: {}",
            args.rows,
            rows().iter().map(|r| r.name).collect::<Vec<_>>().join(", ")
        );
    }
    let jobs: Vec<(usize, u64)> = (0..selected.len())
        .flat_map(|r| (0..args.seeds).map(move |s| (r, s + 1)))
        .collect();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    eprintln!(
        "gallop bench accuracy: {} rows x {} seeds, {} frames at 25 fps analysed at {} fps, {} px noise, {} replicates, {threads} threads",
        selected.len(),
        args.seeds,
        args.frames,
        args.analysis_fps,
        args.pixel_noise,
        args.replicates
    );
    let start = std::time::Instant::now();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<Outcome>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(r, seed)) = jobs.get(i) else { break };
                let out = run_seed(&selected[r], seed, &args);
                results.lock().expect("no poisoned lock")[i] = Some(out);
                let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                if d.is_multiple_of(10) || d == jobs.len() {
                    eprintln!(
                        "  {d}/{} runs, {:.0} s",
                        jobs.len(),
                        start.elapsed().as_secs_f64()
                    );
                }
            });
        }
    });
    let results = results.into_inner().expect("no poisoned lock");

    let mut stats: Vec<RowStats> = Vec::new();
    for (ri, row) in selected.iter().enumerate() {
        let mut amp = [Stat::default(); 3];
        let mut freq = Stat::default();
        let mut spacing = Stat::default();
        let mut vp = 0usize;
        let mut seeds = 0usize;
        for (i, (r, _)) in jobs.iter().enumerate() {
            if *r != ri {
                continue;
            }
            let o = match results[i].as_ref().expect("every job ran") {
                Ok(o) => o,
                Err(e) => bail!("{e:#}"),
            };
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
        stats.push(RowStats {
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
        });
    }
    print_tables(&args, &selected, &stats, start.elapsed().as_secs_f64());
    draw(&args, &stats)?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&stats)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        println!("per-row statistics: {}", path.display());
    }
    Ok(())
}

fn print_tables(args: &Args, rows: &[Row], stats: &[RowStats], seconds: f64) {
    println!(
        "gallop bench accuracy — {} seeds per row, 3 phases per scene, {} frames at 25 fps analysed at {} fps, truth centrelines + {} px noise, simulated sensors (laser σ 0.3 m at 10 Hz, gimbal 0.3\" + mounting bias), {} Monte-Carlo replicates ({seconds:.0} s)",
        args.seeds, args.frames, args.analysis_fps, args.pixel_noise, args.replicates
    );
    println!();
    println!("Amplitude error |A - A_true| (m), mean / max over seeds x phases; true A = 2.0 m peak-to-trough, 0.5 Hz");
    println!(
        "{:<40} {:>16} {:>16} {:>16} | {:>9} {:>9} {:>8}",
        "row", "pixel", "ipm-elt", "span-plane", "paper px", "paper IPM", "VP pitch"
    );
    for s in stats {
        let paper = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
        println!(
            "{:<40} {:>16} {:>16} {:>16} | {:>9} {:>9} {:>7.0}%",
            s.row,
            s.amplitude[0].cell(),
            s.amplitude[1].cell(),
            s.amplitude[2].cell(),
            paper(s.paper_without_ipm_m),
            paper(s.paper_ipm_elt_m),
            100.0 * s.ipm_vp_pitch_share
        );
    }
    println!("(paper px / paper IPM: the paper's Table 5, without IPM / with IPM + ELT; VP pitch: share of seeds where ipm-elt's IPM took its pitch from the vanishing point rather than the gimbal)");
    println!();
    println!("Span-plane (default): frequency, spacing and 95 % interval coverage");
    println!(
        "{:<40} {:>12} {:>22} {:>18} {:>7} {:>7} {:>7}",
        "row", "A bias (m)", "f err (Hz) mean/max", "spacing err (m)", "cov A", "cov f", "cov s"
    );
    for s in stats {
        println!(
            "{:<40} {:>+12.4} {:>22} {:>18} {:>6.0}% {:>6.0}% {:>6.0}%",
            s.row,
            s.amplitude_bias_m,
            {
                let f = &s.frequency;
                if f.n == 0 {
                    "n/a".to_string()
                } else {
                    format!("{:.6} / {:.6}", f.mean_abs(), f.max_abs)
                }
            },
            s.spacing.cell(),
            100.0 * s.amplitude[2].coverage(),
            100.0 * s.frequency.coverage(),
            100.0 * s.spacing.coverage()
        );
    }
    // Out-of-plane leakage: a horizontal motion dy towards the camera moves the point along the
    // ray; pinned to the plane, it reads as a vertical motion of -tan(β) dy (β: the ray's
    // elevation). A quadrature ellipse of axis ratio r gives sqrt(1 + (r tan β)^2).
    for (row, s) in rows.iter().zip(stats) {
        if row.axis_ratio > 0.0 {
            let predicted =
                (1.0 + (row.axis_ratio * row.elevation_deg.to_radians().tan()).powi(2)).sqrt();
            println!(
                "  {}: measured/true amplitude {:.3}; out-of-plane leakage predicts sqrt(1 + ({} tan {}°)²) = {:.3}",
                s.row,
                1.0 + s.amplitude_bias_m / 2.0,
                row.axis_ratio,
                row.elevation_deg,
                predicted
            );
        }
    }
    println!();
    println!("Targets (span-plane, in-plane galloping rows):");
    let in_plane: Vec<&RowStats> = stats.iter().filter(|s| s.in_plane).collect();
    for s in stats.iter().filter(|s| s.row.starts_with("elevation")) {
        let e = s.amplitude[2].mean_abs();
        println!(
            "  amplitude error <= 0.05 m at {}: mean {:.3} m (max {:.3})  {}",
            s.row,
            e,
            s.amplitude[2].max_abs,
            pass(e <= 0.05 && s.amplitude[2].missing == 0)
        );
    }
    let worst = |f: &dyn Fn(&RowStats) -> f64| in_plane.iter().map(|s| f(s)).fold(0.0, f64::max);
    let fe = worst(&|s| s.frequency.mean_abs());
    println!(
        "  frequency error <= 0.01 Hz (worst row mean): {fe:.6} Hz  {}",
        pass(fe <= 0.01)
    );
    let se = worst(&|s| s.spacing.mean_abs());
    println!(
        "  spacing error <= 0.2 m (worst row mean): {se:.3} m  {}",
        pass(se <= 0.2)
    );
    let mut pooled = [Stat::default(); 3];
    for s in &in_plane {
        pooled[0].merge(&s.amplitude[2]);
        pooled[1].merge(&s.frequency);
        pooled[2].merge(&s.spacing);
    }
    for (name, p) in ["amplitude", "frequency", "spacing"].iter().zip(&pooled) {
        println!(
            "  95 % coverage >= 93 % ({name}, pooled over {} in-plane intervals): {:.1} %  {}",
            p.with_ci,
            100.0 * p.coverage(),
            pass(p.coverage() >= 0.93 && p.with_ci > 0)
        );
    }
    println!("  (a row of 20 seeds x 3 phases has 60 intervals: one miss moves its coverage by 1.7 points; the pooled figure is the test)");
}

fn draw(args: &Args, stats: &[RowStats]) -> Result<()> {
    let elev: Vec<&RowStats> = stats
        .iter()
        .filter(|s| s.row.starts_with("elevation"))
        .collect();
    if elev.is_empty() {
        return Ok(());
    }
    let mut chart = Chart::new(
        "Galloping amplitude error vs camera elevation (true 2.0 m)",
        "camera elevation (deg)",
        "mean |amplitude error| (m)",
    );
    for (i, name) in [
        "pixel (no perspective correction)",
        "ipm-elt (paper's method)",
        "span-plane (exact geometry)",
    ]
    .iter()
    .enumerate()
    {
        chart.series.push(Series {
            name: (*name).into(),
            points: elev
                .iter()
                .map(|s| (s.elevation_deg, s.amplitude[i].mean_abs()))
                .collect(),
            color: PALETTE[i],
            // ipm-elt as points: where it agrees with span-plane its line would hide under it.
            markers: i == 1,
        });
    }
    for (i, (name, f)) in [
        (
            "paper: without IPM",
            (|s: &RowStats| s.paper_without_ipm_m) as fn(&RowStats) -> Option<f64>,
        ),
        ("paper: IPM + ELT", |s: &RowStats| s.paper_ipm_elt_m),
    ]
    .into_iter()
    .enumerate()
    {
        chart.series.push(Series {
            name: name.into(),
            points: elev
                .iter()
                .filter_map(|s| f(s).map(|v| (s.elevation_deg, v)))
                .collect(),
            color: PALETTE[3 + i],
            markers: true,
        });
    }
    chart.x_range = Some((10.0, 65.0));
    chart
        .write_png(&args.png)
        .with_context(|| format!("drawing {}", args.png.display()))?;
    println!("chart: {}", args.png.display());
    Ok(())
}
