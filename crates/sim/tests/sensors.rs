//! The sensor streams: rates, noise, bias and the gimbal's yaw frame.

use gallop_camera::world_azimuth_rad;
use gallop_sim::{Scene, SimError, Simulation};

fn stats(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
    (m, var.sqrt())
}

#[test]
fn rates_noise_and_bias_are_as_specified() {
    let mut scene = Scene::preset("lianyungang", 5).unwrap();
    scene.frames = 2500; // 100 s: 1000 laser readings, 2500 gimbal readings
    scene.sensors.range_bias_m = 0.4;
    let sim = Simulation::new(&scene).unwrap();
    let rows = sim.sensor_rows();
    let ranges: Vec<f64> = rows.iter().filter_map(|r| r.range_m).collect();
    let pitches: Vec<f64> = rows.iter().filter_map(|r| r.pitch_deg).collect();
    let yaws: Vec<f64> = rows.iter().filter_map(|r| r.yaw_deg).collect();
    assert_eq!(ranges.len(), 1000);
    assert_eq!(pitches.len(), 2500);
    assert!(rows.windows(2).all(|w| w[1].t_s > w[0].t_s));
    let truth = sim.truth();
    let (m, sd) = stats(&ranges);
    assert!((m - (truth.laser_target.range_m + 0.4)).abs() < 0.05, "{m}");
    assert!((sd - 0.3).abs() < 0.03, "{sd}");
    let (m, sd) = stats(&pitches);
    assert!((m - (truth.camera.pitch_deg + 0.02)).abs() < 1e-5, "{m}");
    assert!((sd * 3600.0 - 0.3).abs() < 0.03, "{}", sd * 3600.0);
    // Yaw is in the gimbal's frame: with the capture's span azimuth it gives the world azimuth
    // (up to the mounting bias).
    let (m, _) = stats(&yaws);
    let span_az = sim.meta().span_azimuth_deg.unwrap();
    let world = world_azimuth_rad(m.to_radians(), span_az.to_radians()).to_degrees();
    assert!(
        (world - (truth.camera.azimuth_deg - 0.03)).abs() < 1e-5,
        "{world}"
    );
    assert!((m - truth.camera.gimbal_yaw_deg - (-0.03)).abs() < 1e-5);
}

#[test]
fn drawn_biases_spread_as_specified_and_reach_the_readings_and_the_survey() {
    use gallop_sim::sensors::SensorBiases;
    let spread = |seed: u64| {
        let mut scene = Scene::preset("table5-30", seed).unwrap();
        scene.sensors.range_bias_m = 0.1;
        scene.sensors.range_bias_sigma_m = 0.3;
        scene.sensors.angle_bias_sigma_deg = 0.05;
        scene.sensors.span_azimuth_survey_sigma_deg = 0.2;
        scene
    };
    let draws: Vec<SensorBiases> = (1..=400).map(|s| SensorBiases::of(&spread(s))).collect();
    let col = |f: fn(&SensorBiases) -> f64| draws.iter().map(f).collect::<Vec<f64>>();
    // 400 draws: the sample SD is within ~7 % of the spread (3.5 standard errors).
    for (values, mean, sd) in [
        (col(|b| b.range_m), 0.1, 0.3),
        (col(|b| b.pitch_deg), 0.02, 0.05),
        (col(|b| b.yaw_deg), -0.03, 0.05),
        (col(|b| b.span_azimuth_deg), 0.0, 0.2),
    ] {
        let (m, s) = stats(&values);
        assert!((m - mean).abs() < 3.5 * sd / 20.0, "{m} vs {mean}");
        assert!((s / sd - 1.0).abs() < 0.125, "{s} vs {sd}");
    }
    // Pitch and yaw are drawn independently.
    let (p, y) = (col(|b| b.pitch_deg), col(|b| b.yaw_deg));
    let r = p
        .iter()
        .zip(&y)
        .map(|(a, b)| (a - 0.02) * (b + 0.03))
        .sum::<f64>()
        / (400.0 * 0.05 * 0.05);
    assert!(r.abs() < 0.2, "{r}");
    // Without spreads the biases are the scene's fixed ones (the other tables' clips).
    let fixed = SensorBiases::of(&Scene::preset("table5-30", 3).unwrap());
    assert_eq!(
        (
            fixed.range_m,
            fixed.pitch_deg,
            fixed.yaw_deg,
            fixed.span_azimuth_deg
        ),
        (0.0, 0.02, -0.03, 0.0)
    );
    // One seed's draw reaches the laser readings and capture.json's surveyed azimuth.
    let mut scene = spread(7);
    scene.frames = 2500;
    let b = SensorBiases::of(&scene);
    // (this seed's draw is far enough from the fixed 0.1 m to tell them apart)
    assert!((b.range_m - 0.1).abs() > 0.05, "{b:?}");
    let sim = Simulation::new(&scene).unwrap();
    let ranges: Vec<f64> = sim.sensor_rows().iter().filter_map(|r| r.range_m).collect();
    let (m, _) = stats(&ranges);
    // 1000 readings of 0.3 m noise: the mean is good to 0.01 m.
    assert!(
        (m - (sim.truth().laser_target.range_m + b.range_m)).abs() < 0.03,
        "{m}"
    );
    let surveyed = sim.meta().span_azimuth_deg.unwrap();
    assert!((surveyed - (scene.sensors.span_azimuth_deg + b.span_azimuth_deg)).abs() < 1e-9);
}

#[test]
fn dropouts_leave_gaps_and_hidden_azimuth_is_absent() {
    let mut scene = Scene::preset("huaian", 5).unwrap();
    scene.sensors.range_dropout = 0.3;
    scene.sensors.reveal_span_azimuth = false;
    let sim = Simulation::new(&scene).unwrap();
    let rows = sim.sensor_rows();
    let n = rows.iter().filter(|r| r.range_m.is_some()).count();
    // 200 laser slots in 20 s, 30 % dropped.
    assert!((110..170).contains(&n), "{n}");
    assert!(sim.meta().span_azimuth_deg.is_none());
    // The rows the capture writer would write read back through the capture reader.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sensors.csv");
    gallop_capture::Sensors::write(&p, &rows).unwrap();
    let back = gallop_capture::Sensors::read(&p).unwrap();
    assert_eq!(back.range_m.value.len(), n);
    let reading = back.at(3.3);
    assert!((reading.pitch_rad.to_degrees() - sim.truth().camera.pitch_deg).abs() < 0.03);
}

#[test]
fn impossible_scenes_name_the_parameter() {
    let base = Scene::preset("table5-30", 1).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        // The camera would stand under the line.
        (vec!["camera.elevation_deg=84"], "camera.elevation_deg"),
        // Aim at the conductor but put another far out of the picture.
        (
            vec![
                "conductors.1.a_z_m=200",
                "conductors.1.b_z_m=200",
                "conductors.1.a_y_m=0",
            ],
            "conductors.1",
        ),
        (vec!["conductors.0.sag_m=-1"], "conductors.0.sag_m"),
        (vec!["conductors.0.sag_m=27"], "above the ground"),
        (vec!["gallop.amplitude_m=60"], "gallop.amplitude_m"),
        (
            vec!["laser_target.station_x_m=0"],
            "laser_target.station_x_m",
        ),
    ];
    for (sets, needle) in cases {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let scene = base.with_overrides(&sets).unwrap();
        let err: SimError = Simulation::new(&scene).expect_err(needle);
        let msg = err.to_string();
        assert!(msg.contains(needle), "{sets:?}: {msg}");
    }
}
