//! Never-panic harness for `measure` itself: small captures with mutated sensors, cameras,
//! span azimuths and taps go through the capture reader and the whole streaming core
//! (`measure_capture`: adsorption, tracking, contours, geometry, signal, self-checks) and the
//! report. Each case ends in a report whose every number is finite, or in an error with a
//! message; a panic fails the test with the smallest input that caused it.
//!
//! Deterministic: a fixed seed, a fixed number of cases, no failure files. Frames are 96x64 and
//! clips 40 frames, so a case costs tens of milliseconds.

use gallop_capture::{names, Capture};
use gallop_pipeline::{measure_capture, report_of, RunConfig, Taps};
use gallop_report::report::AlarmThresholds;
use gallop_segment::{LineConfig, LineFactory};
use image::{GrayImage, Luma};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed};
use std::path::Path;

const W: u32 = 96;
const H: u32 = 64;
const FRAMES: usize = 40;

/// A dark wire across a bright sky, galloping 3 px at 1 Hz.
fn frame(k: usize) -> GrayImage {
    let t = k as f64 / 25.0;
    GrayImage::from_fn(W, H, |u, v| {
        let x = u as f64 / W as f64;
        let centre = 20.0
            + 12.0 * (x - 0.5).powi(2)
            + 3.0 * (2.0 * std::f64::consts::PI * t).sin() * (std::f64::consts::PI * x).sin();
        let d = (v as f64 - centre).abs();
        Luma([if d < 1.0 { 90 } else { 200 }])
    })
}

fn write(dir: &Path, fx: f64, sensors: &str, azimuth: Option<f64>) {
    std::fs::create_dir_all(dir.join(names::FRAMES)).unwrap();
    let az = azimuth
        .map(|a| format!(", \"span_azimuth_deg\": {a}"))
        .unwrap_or_default();
    let meta = format!(
        "{{\"format\": \"gallop-capture/1\", \"fps\": 25.0, \"camera\": {{\"width\": {W}, \"height\": {H}, \"fx\": {fx}, \"fy\": {fx}, \"cx\": 47.5, \"cy\": 31.5, \"distortion\": [0, 0, 0, 0, 0]}}{az}}}"
    );
    std::fs::write(dir.join(names::META), meta).unwrap();
    std::fs::write(dir.join(names::SENSORS), sensors).unwrap();
    for k in 0..FRAMES {
        frame(k)
            .save(dir.join(names::FRAMES).join(format!("{k:06}.png")))
            .unwrap();
    }
}

/// A sensor reading: mostly one a site could give (so the cases reach the run), sometimes
/// one at or past a limit.
fn number(plausible: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => plausible,
        1 => Just(0.0),
        1 => Just(89.99),
        1 => Just(-89.5),
        1 => Just(1e6),
        1 => Just(1e-9),
    ]
}

/// A tap: mostly near the wire, sometimes anywhere (off the image included).
fn tap() -> impl Strategy<Value = (f64, f64)> {
    prop_oneof![
        3 => (0.0f64..96.0, 15.0f64..30.0),
        1 => (-10.0f64..110.0, -10.0f64..80.0),
    ]
}

#[test]
fn measure_never_panics_on_odd_sensors_cameras_and_taps() {
    let mut runner = proptest::test_runner::TestRunner::new(Config {
        cases: 200,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(20_261_220),
        ..Config::default()
    });
    let case = (
        prop_oneof![4 => Just(120.0f64), 1 => 30.0f64..2000.0],
        proptest::collection::vec(
            (
                number(5.0..500.0),
                number(-30.0..85.0),
                number(-180.0..180.0),
            ),
            2..6,
        ),
        prop_oneof![3 => Just(None), 1 => (-400.0f64..400.0).prop_map(Some)],
        tap(),
        prop::option::weighted(0.25, tap()),
    );
    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
    // How far the cases got: refused on open, refused by the run, measured.
    let counts = [
        AtomicUsize::new(0),
        AtomicUsize::new(0),
        AtomicUsize::new(0),
    ];
    runner
        .run(&case, |(fx, rows, azimuth, first, second)| {
            let taps: Vec<(f64, f64)> = std::iter::once(first).chain(second).collect();
            let dir = tempfile::tempdir().unwrap();
            let mut csv = String::from("t_s,range_m,pitch_deg,yaw_deg\n");
            // The log spans the clip (1.56 s), however many rows it has.
            let dt = 1.6 / rows.len().max(2) as f64;
            for (i, (r, p, y)) in rows.iter().enumerate() {
                csv += &format!("{},{r},{p},{y}\n", i as f64 * dt);
            }
            write(dir.path(), fx, &csv, azimuth);
            let capture = match Capture::open(dir.path()) {
                Ok(c) => c,
                Err(e) => {
                    counts[0].fetch_add(1, Relaxed);
                    prop_assert!(!e.to_string().is_empty());
                    return Ok(());
                }
            };
            let mut config = RunConfig::default();
            config.measure.monte_carlo = 0;
            config.measure.geometry.span_azimuth_deg = capture.meta.span_azimuth_deg;
            let taps = Taps {
                clicks_px: taps.iter().map(|&(u, v)| [u, v]).collect(),
                negatives_px: Vec::new(),
            };
            let factory = Box::new(LineFactory::new(LineConfig::default()));
            match measure_capture(&capture, factory, taps, config, &mut [], &mut |_, _| {}) {
                Ok(outcome) => {
                    counts[2].fetch_add(1, Relaxed);
                    let report = report_of(
                        &outcome,
                        dir.path(),
                        serde_json::Value::Null,
                        &AlarmThresholds::default(),
                    );
                    // serde_json writes a non-finite number as null: none may be there but
                    // where the schema allows it, so check the numbers directly.
                    for c in &report.conductors {
                        for v in [c.amplitude_m, c.frequency_hz].into_iter().flatten() {
                            prop_assert!(v.is_finite(), "{v}");
                        }
                    }
                    for p in &report.pairs {
                        if let Some(v) = p.min_spacing_m {
                            prop_assert!(v.is_finite(), "{v}");
                        }
                    }
                }
                Err(e) => {
                    counts[1].fetch_add(1, Relaxed);
                    prop_assert!(!e.to_string().is_empty(), "an error without a message");
                }
            }
            Ok(())
        })
        .unwrap();
    let [open, run, measured] = counts.map(|c| c.into_inner());
    eprintln!("refused on open {open}, refused by the run {run}, measured {measured}");
    // A harness whose cases all stop at the door tests nothing behind it.
    assert!(measured >= 10 && run >= 10, "{open} / {run} / {measured}");
}
