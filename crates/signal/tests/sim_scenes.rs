//! End to end on simulator scenes (truth centrelines with pixel noise, the simulator's noisy
//! sensors): measured values against truth.json's definitions.

mod common;

use gallop_geometry::{GeometryConfig, Mapping, PlaneSpec, SpanSource};
use gallop_signal::uncertainty::NoiseModel;
use gallop_signal::{measure, MeasureConfig, Measurement, Reason};
use gallop_sim::Scene;

fn config(clip: &common::Clip, mapping: Mapping, planes: Vec<PlaneSpec>) -> MeasureConfig {
    MeasureConfig {
        geometry: GeometryConfig {
            mapping,
            span_azimuth_deg: clip.span_azimuth_deg,
            laser_conductor: 1,
            planes,
            ..Default::default()
        },
        noise: NoiseModel {
            range_sigma_m: Some(0.3),
            ..Default::default()
        },
        monte_carlo: 40,
        ..Default::default()
    }
}

fn amplitude(m: &Measurement, c: usize) -> f64 {
    m.conductors[c]
        .amplitude
        .value()
        .expect("amplitude measured")
        .amplitude_m
}

#[test]
fn span_plane_meets_the_targets_from_15_to_60_degrees() {
    for elev in [15.0, 60.0] {
        let scene = common::three_phases(elev, 0.0, 0.0, false, 7);
        let (sim, clip) = common::clip(&scene, 2, 0.3, 7);
        let truth = sim.truth();
        let mut cfg = config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::vertical_arrangement(3, 1),
        );
        // In-plane galloping, stated (the default allows for orbits up to 0.3, which at 60°
        // may read 13 % large; see the elliptical test).
        cfg.noise.unobserved_orbit_axis_ratio = 0.0;
        let m = measure(&clip.input(), &cfg).unwrap();
        for c in 0..3 {
            let a = m.conductors[c].amplitude.value().unwrap();
            let t = &truth.conductors[c];
            assert!(
                (a.amplitude_m - t.amplitude_m).abs() < 0.05,
                "elev {elev} conductor {c}: {} vs {}",
                a.amplitude_m,
                t.amplitude_m
            );
            assert!(a.ci95_m[0] <= a.amplitude_m && a.amplitude_m <= a.ci95_m[1]);
            let half = 0.5 * (a.ci95_m[1] - a.ci95_m[0]);
            assert!(half > 0.003 && half < 0.2, "interval half-width {half}");
            let f = m.conductors[c].frequency.value().unwrap();
            assert!(
                (f.frequency_hz - t.frequency_hz).abs() < 0.01,
                "{}",
                f.frequency_hz
            );
            assert!(
                f.ci95_hz[1] - f.ci95_hz[0] < f.bin_width_hz,
                "sub-bin interval"
            );
            // The station of the maximum is near where the truth has it (a flat-topped mode:
            // within a few metres).
            let x = a.station.x_m + truth.laser_target.station_x_m;
            assert!(
                (x - t.amplitude_station_x_m).abs() < 15.0,
                "station {x} vs {}",
                t.amplitude_station_x_m
            );
            assert!(a.station.pixel_first_frame.is_some());
            assert!(!a.profile.is_empty() && !a.envelope.is_empty());
        }
        // Every pair is measured; the truth lists the adjacent ones.
        for p in m.pairs.iter().filter(|p| p.adjacent) {
            let s = p.spacing.value().unwrap();
            let t = truth.spacing(p.a, p.b).unwrap();
            assert!(
                (s.min_spacing_m - t.min_spacing_m).abs() < 0.2,
                "spacing {} vs {}",
                s.min_spacing_m,
                t.min_spacing_m
            );
            assert!(s.basis.contains("assumed"));
        }
    }
}

#[test]
fn pixel_mapping_reads_low_by_the_cosine_and_ipm_elt_corrects_it() {
    let scene = common::three_phases(45.0, 0.0, 0.0, false, 3);
    let (_, clip) = common::clip(&scene, 2, 0.3, 3);
    let planes = PlaneSpec::vertical_arrangement(3, 1);
    let px = measure(
        &clip.input(),
        &config(&clip, Mapping::Pixel, planes.clone()),
    )
    .unwrap();
    // First-order intervals only (the fast mode): no Monte Carlo behind them.
    let mut fast = config(&clip, Mapping::IpmElt, planes);
    fast.monte_carlo = 0;
    let ipm = measure(&clip.input(), &fast).unwrap();
    let a = ipm.conductors[1].amplitude.value().unwrap();
    assert!(a.monte_carlo.is_none() && a.ci95_m[0] < a.amplitude_m && a.amplitude_m < a.ci95_m[1]);
    assert!((a.ci95_m[1] - a.amplitude_m - 1.96 * a.first_order.total).abs() < 1e-9);
    assert!(a.first_order.range > 0.0 && a.first_order.pixel > 0.0);
    let f = ipm.conductors[1].frequency.value().unwrap();
    assert!(
        f.monte_carlo.is_none()
            && f.ci95_hz[1] > f.frequency_hz
            && f.ci95_hz[1] - f.frequency_hz < 0.01
    );
    let want = 2.0 * 45f64.to_radians().cos();
    assert!(
        (amplitude(&px, 1) - want).abs() < 0.05 * want,
        "pixel {} vs 2 cos 45° = {want}",
        amplitude(&px, 1)
    );
    assert!(
        (amplitude(&ipm, 1) - 2.0).abs() < 0.05,
        "ipm-elt {}",
        amplitude(&ipm, 1)
    );
    let rep = ipm.geometry.as_ref().unwrap().ipm.as_ref().unwrap();
    assert_eq!(rep.sections, 16);
}

#[test]
fn vanishing_point_replaces_the_span_azimuth() {
    let mut scene = common::three_phases(30.0, 20.0, 0.0, false, 5);
    scene.sensors.reveal_span_azimuth = false;
    let (sim, clip) = common::clip(&scene, 2, 0.3, 5);
    assert!(clip.span_azimuth_deg.is_none());
    let m = measure(
        &clip.input(),
        &config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::vertical_arrangement(3, 1),
        ),
    )
    .unwrap();
    let span = &m.geometry.as_ref().unwrap().span;
    assert_eq!(span.source, SpanSource::VanishingPoint);
    let err = span.azimuth_deg - scene.sensors.span_azimuth_deg;
    let sigma = span.sigma_deg.unwrap();
    assert!(
        err.abs() < 1.0 && err.abs() < 4.0 * sigma,
        "azimuth error {err}° (σ {sigma}°)"
    );
    let truth = sim.truth();
    assert!((amplitude(&m, 1) - truth.conductors[1].amplitude_m).abs() < 0.05);
    assert!(m.warnings.iter().any(|w| w.contains("vanishing point")));
}

#[test]
fn horizontal_phases_use_the_stated_plane_offsets() {
    let scene = common::three_phases(30.0, 0.0, 0.0, true, 2);
    let (sim, clip) = common::clip(&scene, 2, 0.3, 2);
    let truth = sim.truth();
    let right = measure(
        &clip.input(),
        &config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::horizontal_arrangement(3, 1, 5.0),
        ),
    )
    .unwrap();
    for p in &right.pairs {
        let s = p.spacing.value().unwrap();
        let Some(t) = truth.spacing(p.a, p.b) else {
            // Every pair is measured; the truth lists the adjacent ones.
            assert!(!p.adjacent, "the truth has every adjacent pair");
            continue;
        };
        assert!(
            (s.min_spacing_m - t.min_spacing_m).abs() < 0.2,
            "{} vs {}",
            s.min_spacing_m,
            t.min_spacing_m
        );
        assert!((s.plane_offset_m - 5.0).abs() < 1e-6);
    }
    // Side by side, the across-span motion no camera sees widens each spacing interval by the
    // noise model's bound (axis ratio x half amplitudes, projected on the offset direction),
    // with a warning naming the assumption; an axis ratio of 0 (purely vertical motion) does not.
    let mut vertical_cfg = config(
        &clip,
        Mapping::SpanPlane,
        PlaneSpec::horizontal_arrangement(3, 1, 5.0),
    );
    vertical_cfg.noise.unobserved_orbit_axis_ratio = 0.0;
    let vertical = measure(&clip.input(), &vertical_cfg).unwrap();
    let ratio = NoiseModel::default().unobserved_orbit_axis_ratio;
    // Neighbours' planes are 5 m apart (the pair of the outer phases, 10 m, is left out).
    for (p, q) in right
        .pairs
        .iter()
        .zip(&vertical.pairs)
        .filter(|(p, _)| p.adjacent)
    {
        let (s, s0) = (p.spacing.value().unwrap(), q.spacing.value().unwrap());
        let half = |c: usize| 0.5 * amplitude(&right, c);
        let bound = ratio * (half(p.a) + half(p.b)) * 5.0 / s.min_spacing_m.max(5.0);
        let widened = (s.ci95_m[1] - s.ci95_m[0]) - (s0.ci95_m[1] - s0.ci95_m[0]);
        assert!(bound > 0.1, "{bound}");
        assert_eq!(s0.unobserved_motion_m, 0.0);
        assert!(
            (widened - 2.0 * s.unobserved_motion_m).abs() < 1e-9,
            "{widened} vs 2 x {}",
            s.unobserved_motion_m
        );
        // Beside the planes' distance, the heights read in planes at 5 m different distances
        // lean a little differently with the motion towards the camera.
        let leak = s.unobserved_motion_m - bound;
        assert!((0.0..0.2 * bound).contains(&leak), "{leak} beside {bound}");
    }
    let names = |m: &Measurement| {
        m.warnings
            .iter()
            .any(|w| w.contains("noise.unobserved_orbit_axis_ratio"))
    };
    assert!(names(&right) && !names(&vertical));
    for c in 0..3 {
        assert!(
            (amplitude(&right, c) - truth.conductors[c].amplitude_m).abs() < 0.06,
            "conductor {c}"
        );
    }
    // The wrong assumption (all in one plane) is visible in the nearer/farther phases' scale.
    let wrong = measure(
        &clip.input(),
        &config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::vertical_arrangement(3, 1),
        ),
    )
    .unwrap();
    let near = amplitude(&wrong, 0) / truth.conductors[0].amplitude_m;
    assert!(
        near > 1.03,
        "the nearer phase pushed back to the laser plane reads large: {near}"
    );
}

#[test]
fn elliptical_galloping_leaks_out_of_plane_motion() {
    let scene = common::three_phases(60.0, 0.0, 0.4, false, 4);
    let (sim, clip) = common::clip(&scene, 2, 0.3, 4);
    let truth = sim.truth();
    let m = measure(
        &clip.input(),
        &config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::vertical_arrangement(3, 1),
        ),
    )
    .unwrap();
    let ratio = amplitude(&m, 1) / truth.conductors[1].amplitude_m;
    // A horizontal motion dy reads as a vertical -tan(β) dy; in quadrature with an axis ratio
    // r the peak-to-trough grows by sqrt(1 + (r tan β)²) ≈ 1.22 at 60°.
    let predicted = (1.0 + (0.4 * 60f64.to_radians().tan()).powi(2)).sqrt();
    assert!(
        (ratio - predicted).abs() < 0.04,
        "measured {ratio}, predicted {predicted}"
    );
    // The interval moves its lower end by what an orbit of the stated ratio can add: with the
    // scene's 0.4 stated it holds the truth; the default's 0.3 allows less than this orbit
    // adds, and in-plane motion stated allows nothing.
    let allowed = |r: f64| {
        let mut cfg = config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::vertical_arrangement(3, 1),
        );
        cfg.noise.unobserved_orbit_axis_ratio = r;
        let m = measure(&clip.input(), &cfg).unwrap();
        let a = m.conductors[1].amplitude.value().unwrap().clone();
        a
    };
    let t = truth.conductors[1].amplitude_m;
    let stated = allowed(0.4);
    assert!(
        stated.ci95_m[0] <= t && t <= stated.ci95_m[1],
        "{:?} for {t}",
        stated.ci95_m
    );
    let default = allowed(NoiseModel::default().unobserved_orbit_axis_ratio);
    assert!(
        default.unobserved_motion_m > 0.1
            && default.unobserved_motion_m < stated.unobserved_motion_m,
        "{} m, {} m at 0.4",
        default.unobserved_motion_m,
        stated.unobserved_motion_m
    );
    assert_eq!(allowed(0.0).unobserved_motion_m, 0.0);
}

#[test]
fn frequency_drift_is_followed_by_the_sub_windows() {
    let scene = Scene::preset("drift", 1).unwrap();
    let (sim, clip) = common::clip(&scene, 2, 0.3, 1);
    let truth = sim.truth();
    let mut cfg = config(
        &clip,
        Mapping::SpanPlane,
        PlaneSpec::vertical_arrangement(clip.tracks.len(), 0),
    );
    cfg.geometry.laser_conductor = truth.laser_target.conductor;
    cfg.geometry.planes =
        PlaneSpec::vertical_arrangement(clip.tracks.len(), truth.laser_target.conductor);
    cfg.always_drift_windows = true;
    let m = measure(&clip.input(), &cfg).unwrap();
    let c = truth.laser_target.conductor;
    let st = m.conductors[c].stationarity.value().unwrap();
    let t = &truth.conductors[c];
    let (first, last) = (st.windows.first().unwrap(), st.windows.last().unwrap());
    assert!(st.windows.len() >= 3);
    assert!(first.frequency_hz < last.frequency_hz);
    // Each window's frequency is its mid-time instantaneous frequency, roughly.
    let inst = |t_s: f64| {
        t.frequency_start_hz + (t.frequency_end_hz - t.frequency_start_hz) * t_s / m.duration_s
    };
    for w in &st.windows {
        let mid = 0.5 * (w.start_s + w.end_s);
        assert!(
            (w.frequency_hz - inst(mid)).abs() < 0.03,
            "{w:?} vs {}",
            inst(mid)
        );
    }
    assert!(m.warnings.iter().any(|w| w.contains("drifts")));
}

#[test]
fn short_clips_and_lost_conductors_are_not_measurable() {
    let mut scene = common::three_phases(30.0, 0.0, 0.0, false, 6);
    scene.frames = 100; // 4 s at 0.5 Hz: two cycles
    let (_, mut clip) = common::clip(&scene, 1, 0.3, 6);
    // Conductor 2 lost on 70 % of the frames.
    for (f, c) in clip.tracks[2].iter_mut().enumerate() {
        if f % 10 < 7 {
            *c = None;
        }
    }
    let m = measure(
        &clip.input(),
        &config(
            &clip,
            Mapping::SpanPlane,
            PlaneSpec::vertical_arrangement(3, 1),
        ),
    )
    .unwrap();
    let f = m.conductors[1].frequency.reason().expect("too few cycles");
    assert_eq!(f.code, Reason::TooFewCycles);
    assert!(f.reason.contains("cycles"), "{}", f.reason);
    assert_eq!(
        m.conductors[1].amplitude.reason().unwrap().code,
        Reason::TooFewCycles
    );
    assert_eq!(
        m.conductors[2].amplitude.reason().unwrap().code,
        Reason::MostlyLost
    );
    assert!(m.conductors[2]
        .amplitude
        .reason()
        .unwrap()
        .reason
        .contains("30 %"));
    // The spacing needs no cycles; the pair with the lost conductor is not measurable.
    assert!(m.pairs[0].spacing.is_measured());
    assert_eq!(
        m.pairs[1].spacing.reason().unwrap().code,
        Reason::MostlyLost
    );
    // Never a NaN anywhere in the report.
    let json = serde_json::to_value(&m).unwrap();
    fn finite(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
            serde_json::Value::Array(a) => a.iter().all(finite),
            serde_json::Value::Object(o) => o.values().all(finite),
            _ => true,
        }
    }
    assert!(finite(&json));
    assert!(!serde_json::to_string(&m).unwrap().contains("NaN"));
}

#[test]
fn dropped_frames_and_determinism() {
    let scene = common::three_phases(30.0, 10.0, 0.0, false, 8);
    let (sim, mut clip) = common::clip(&scene, 2, 0.3, 8);
    // Drop every 9th frame outright (not just its centrelines): irregular frame times.
    let keep: Vec<usize> = (0..clip.times.len()).filter(|i| i % 9 != 4).collect();
    clip.times = keep.iter().map(|&i| clip.times[i]).collect();
    for t in &mut clip.tracks {
        *t = keep.iter().map(|&i| t[i].clone()).collect();
    }
    let cfg = config(
        &clip,
        Mapping::SpanPlane,
        PlaneSpec::vertical_arrangement(3, 1),
    );
    let a = measure(&clip.input(), &cfg).unwrap();
    let b = measure(&clip.input(), &cfg).unwrap();
    assert_eq!(a, b, "same input, same seed, same result");
    let truth = sim.truth();
    assert!((amplitude(&a, 1) - truth.conductors[1].amplitude_m).abs() < 0.05);
    assert!((a.analysis_fps - 12.5).abs() < 1e-9);
}

#[test]
fn without_a_metric_scale_only_the_frequency_is_measured() {
    let scene = common::three_phases(30.0, 0.0, 0.0, false, 9);
    let (sim, mut clip) = common::clip(&scene, 2, 0.0, 9);
    let truth = sim.truth();
    clip.sensors
        .pitch_deg
        .value
        .iter_mut()
        .for_each(|p| *p = 89.6);
    let m = measure(
        &clip.input(),
        &config(&clip, Mapping::SpanPlane, Vec::new()),
    )
    .unwrap();
    let a = m.conductors[1].amplitude.reason().unwrap();
    assert_eq!(a.code, Reason::PitchOutOfRange);
    assert!(a.reason.contains("pitch_deg = 89.6"), "{}", a.reason);
    let f = m.conductors[1]
        .frequency
        .value()
        .expect("frequency needs no scale");
    assert!((f.frequency_hz - truth.conductors[1].frequency_hz).abs() < 0.01);
    assert!(f.ci95_hz[0] < f.frequency_hz && f.frequency_hz < f.ci95_hz[1]);
    assert!(m.conductors[1].stationarity.is_measured());
    assert_eq!(
        m.pairs[0].spacing.reason().unwrap().code,
        Reason::PitchOutOfRange
    );
    assert!(m.geometry.is_none());

    let (_, mut clip) = common::clip(&scene, 2, 0.0, 9);
    clip.sensors.range_m.t_s = vec![1000.0];
    clip.sensors.range_m.value = vec![150.0];
    let m = measure(
        &clip.input(),
        &config(&clip, Mapping::SpanPlane, Vec::new()),
    )
    .unwrap();
    let a = m.conductors[0].amplitude.reason().unwrap();
    assert_eq!(a.code, Reason::NoRangeSamples);
    assert!(a.reason.contains("no range_m reading"), "{}", a.reason);
    clip.sensors.range_m.t_s = vec![1.0];
    clip.sensors.range_m.value = vec![-3.0];
    let m = measure(
        &clip.input(),
        &config(&clip, Mapping::SpanPlane, Vec::new()),
    )
    .unwrap();
    assert_eq!(
        m.conductors[2].amplitude.reason().unwrap().code,
        Reason::RangeNotPositive
    );
    let json = serde_json::to_string(&m).unwrap();
    assert!(json.contains("\"code\":\"range_not_positive\""), "{json}");

    // Settings and inconsistent input are still errors.
    let mut cfg = config(&clip, Mapping::SpanPlane, Vec::new());
    cfg.monte_carlo = 5;
    let e = measure(&clip.input(), &cfg).unwrap_err();
    assert!(e.to_string().contains("monte_carlo = 5"), "{e}");
    let cfg = config(&clip, Mapping::SpanPlane, vec![PlaneSpec::Laser]);
    let e = measure(&clip.input(), &cfg).unwrap_err();
    assert!(
        e.to_string().contains("1 plane specs for 3 conductors"),
        "{e}"
    );
}

#[test]
fn a_range_error_widens_the_amplitude_interval_equally_both_ways() {
    // One conductor whose only sizeable error is the laser's: the amplitude scales with the
    // range, so its interval is 1.96 A σ_R / R each way. Replicates that kept their stations
    // fixed in metres lost the end stations under a shorter range, read low there, and the
    // basic interval came out about a third as wide below as above.
    let scene = Scene::preset("table5-30", 5).unwrap();
    let (sim, clip) = common::clip(&scene, 2, 0.05, 5);
    let mut cfg = config(
        &clip,
        Mapping::SpanPlane,
        PlaneSpec::vertical_arrangement(1, 0),
    );
    cfg.geometry.laser_conductor = 0;
    cfg.noise = NoiseModel {
        range_sigma_m: Some(0.0),
        range_bias_sigma_m: 0.3,
        angle_sigma_deg: 0.0,
        angle_bias_sigma_deg: 0.0,
        span_azimuth_sigma_deg: 0.0,
        clock_ppm: 0.0,
        unobserved_orbit_axis_ratio: 0.0,
        ..NoiseModel::default()
    };
    cfg.monte_carlo = 200;
    let m = measure(&clip.input(), &cfg).unwrap();
    let a = m.conductors[0].amplitude.value().unwrap();
    let want = 1.96 * a.amplitude_m * 0.3 / sim.truth().laser_target.range_m;
    let (below, above) = (a.amplitude_m - a.ci95_m[0], a.ci95_m[1] - a.amplitude_m);
    for (side, h) in [("below", below), ("above", above)] {
        assert!(
            (0.75 * want..1.3 * want).contains(&h),
            "{side}: {h:.4} m, want {want:.4} m ({:?} around {:.4})",
            a.ci95_m,
            a.amplitude_m
        );
    }
}

#[test]
fn the_spacing_minimum_is_not_read_where_the_lines_visible_end_wanders() {
    // On huaian the stations' outer ends lie beyond the line's visible end on a fifth of the
    // frames, the same phase of each cycle; bridged, those series lost their peaks and the
    // minimum was read there: 7.88 m at the end station for 7.99 m. What is left is the
    // across-span motion one camera reads as height (-0.02 m here, none without it).
    let scene = Scene::preset("huaian", 1).unwrap();
    let (sim, clip) = common::clip(&scene, 2, 0.0, 1);
    let truth = sim.truth();
    let cfg = config(
        &clip,
        Mapping::SpanPlane,
        PlaneSpec::vertical_arrangement(sim.conductor_count(), 1),
    );
    let mut cfg = cfg;
    // The scene's orbits, stated: the interval then allows for what is left.
    cfg.noise.unobserved_orbit_axis_ratio = scene.gallop.axis_ratio;
    let m = measure(&clip.input(), &cfg).unwrap();
    let mut checked = 0;
    for p in m.pairs.iter().filter(|p| p.adjacent) {
        let Some(t) = truth.spacing(p.a, p.b) else {
            continue;
        };
        let s = p.spacing.value().unwrap();
        assert!(
            (s.min_spacing_m - t.min_spacing_m).abs() < 0.05,
            "spacing {}-{}: {:.3} m at station {:.1} m, truth {:.3} m",
            p.a,
            p.b,
            s.min_spacing_m,
            s.station.x_m,
            t.min_spacing_m
        );
        // What is left is the orbits' motion towards the camera, read as height by planes
        // seen at different elevations, and the interval's allowance for it predicts it.
        let short = t.min_spacing_m - s.min_spacing_m;
        assert!(
            s.unobserved_motion_m > 0.01 && short < s.unobserved_motion_m + 0.005,
            "spacing {}-{}: {short:.4} m short, {:.4} m allowed",
            p.a,
            p.b,
            s.unobserved_motion_m
        );
        assert!(s.ci95_m[0] <= t.min_spacing_m && t.min_spacing_m <= s.ci95_m[1]);
        checked += 1;
    }
    assert!(checked >= 2, "{checked} pairs checked");
}
