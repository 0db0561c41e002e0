//! Coverage of the 95 % frequency intervals over seeds, on simulator presets fed as stage-4
//! input (truth centrelines with tracker-like noise: white per point plus a slowly wandering
//! offset of the whole line, AR(1), as a tracker's correlated errors). Run on demand:
//! `cargo test --release -p gallop-signal --test freq_coverage -- --ignored --nocapture`
//! (`COVERAGE_SEEDS`, `COVERAGE_PRESETS`, `COVERAGE_FPS` change the defaults).

#[allow(dead_code)] // the scene builders the other tests use
mod common;

use gallop_geometry::{GeometryConfig, PlaneSpec};
use gallop_signal::uncertainty::NoiseModel;
use gallop_signal::{measure, MeasureConfig};
use gallop_sim::{Scene, Simulation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The pipeline's analysed-frame rule (`gallop_pipeline::analysed`), repeated here: the
/// signal crate does not depend on the pipeline.
fn analysed(i: usize, fps: f64, analysis_fps: f64) -> bool {
    if analysis_fps >= fps {
        return true;
    }
    let tick = |k: usize| (k as f64 * analysis_fps / fps + 1e-9).floor() as i64;
    i == 0 || tick(i) != tick(i - 1)
}

/// A clip of `scene` analysed at 12.5 fps, each centreline with white noise `white_px` per
/// point and an AR(1) offset of the whole line (`walk_px` standard deviation, correlation
/// `rho` per analysed frame).
fn tracker_clip(
    scene: &Scene,
    white_px: f64,
    walk_px: f64,
    rho: f64,
    seed: u64,
) -> (Simulation, common::Clip) {
    let (sim, mut clip) = common::clip(scene, 1, 0.0, seed);
    let fps = scene.fps;
    let keep: Vec<usize> = (0..clip.times.len())
        .filter(|&i| analysed(i, fps, 12.5))
        .collect();
    clip.times = keep.iter().map(|&i| clip.times[i]).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xabcdef);
    let white = Normal::new(0.0, white_px.max(1e-300)).unwrap();
    let innov = Normal::new(0.0, (walk_px * (1.0 - rho * rho).sqrt()).max(1e-300)).unwrap();
    for track in clip.tracks.iter_mut() {
        let kept: Vec<_> = keep.iter().map(|&i| track[i].clone()).collect();
        *track = kept;
        let mut off = 0.0;
        for line in track.iter_mut().flatten() {
            off = rho * off + innov.sample(&mut rng);
            for q in line.iter_mut() {
                q[1] += off + white.sample(&mut rng);
            }
        }
    }
    (sim, clip)
}

fn env_or(name: &str, default: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| default.to_string())
}

#[test]
#[ignore = "slow: coverage over many seeds, run on demand"]
fn frequency_interval_coverage_over_seeds() {
    let seeds: u64 = env_or("COVERAGE_SEEDS", "20").parse().unwrap();
    let fps: f64 = env_or("COVERAGE_FPS", "25").parse().unwrap();
    let frames: usize = env_or("COVERAGE_FRAMES", "300").parse().unwrap();
    for preset in env_or("COVERAGE_PRESETS", "lianyungang,huaian,table5-30").split(',') {
        let (mut hits, mut total, mut halves, mut errs) = (0, 0, Vec::new(), Vec::new());
        // The interval before the budget, approximately: the raw estimate ± 1.96 σ of the
        // replicates.
        let (mut old_hits, mut old_halves) = (0, Vec::new());
        for seed in 1..=seeds {
            let mut scene = Scene::preset(preset, seed).unwrap();
            scene.fps = fps;
            scene.frames = frames * fps.round() as usize / 25;
            let (sim, clip) = tracker_clip(&scene, 0.3, 0.3, 0.95, seed);
            let truth = sim.truth();
            let n = sim.conductor_count();
            let cfg = MeasureConfig {
                geometry: GeometryConfig {
                    span_azimuth_deg: clip.span_azimuth_deg,
                    laser_conductor: scene.laser_target.conductor,
                    planes: PlaneSpec::vertical_arrangement(n, scene.laser_target.conductor),
                    ..Default::default()
                },
                noise: NoiseModel::default(),
                monte_carlo: 50,
                seed,
                ..Default::default()
            };
            let m = measure(&clip.input(), &cfg).unwrap();
            for c in 0..n {
                let Some(f) = m.conductors[c].frequency.value() else {
                    continue;
                };
                let t = truth.conductors[c].frequency_hz;
                total += 1;
                if f.ci95_hz[0] <= t && t <= f.ci95_hz[1] {
                    hits += 1;
                }
                halves.push(0.5 * (f.ci95_hz[1] - f.ci95_hz[0]));
                let raw = f.frequency_hz + f.budget.map_or(0.0, |b| b.bias_hz);
                let old_h = f.monte_carlo.map_or(0.0, |mc| 1.96 * mc.sigma).max(1e-5);
                if (raw - t).abs() <= old_h {
                    old_hits += 1;
                }
                old_halves.push(old_h);
                errs.push(f.frequency_hz - t);
                println!(
                    "{preset} seed {seed} c{c}: {:.5} [{:.5}, {:.5}] truth {t:.5} err {:+.5} budget {:?}",
                    f.frequency_hz, f.ci95_hz[0], f.ci95_hz[1], f.frequency_hz - t, f.budget
                );
            }
        }
        halves.sort_by(f64::total_cmp);
        old_halves.sort_by(f64::total_cmp);
        println!(
            "OLD {preset} @ {fps} fps: {old_hits}/{total}, median half-width {:.5} Hz",
            old_halves
                .get(old_halves.len() / 2)
                .copied()
                .unwrap_or(f64::NAN)
        );
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
        println!(
            "COVERAGE {preset} @ {fps} fps: {hits}/{total} = {:.1} %, median half-width {:.5} Hz, rms error {rms:.5} Hz",
            100.0 * hits as f64 / total.max(1) as f64,
            halves.get(halves.len() / 2).copied().unwrap_or(f64::NAN)
        );
    }
}
