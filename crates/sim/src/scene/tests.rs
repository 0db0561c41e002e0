use super::*;

#[test]
fn default_scene_is_valid_and_round_trips() {
    let s = Scene::default();
    s.validate().unwrap();
    let back = Scene::from_value(s.to_value(), "test").unwrap();
    assert_eq!(back, s);
}

#[test]
fn overrides_edit_the_tree() {
    let s = Scene::default()
        .with_overrides(&[
            "camera.elevation_deg=45".into(),
            "conductors.0.sag_m = 9.5".into(),
            "name=my scene".into(),
            "conductors.1.a_z_m=20".into(),
            "gallop.modes=[{\"loops\":2,\"harmonic\":1,\"weight\":1}]".into(),
        ])
        .unwrap();
    assert_eq!(s.camera.elevation_deg, 45.0);
    assert_eq!(s.conductors[0].sag_m, 9.5);
    assert_eq!(s.conductors.len(), 2);
    assert_eq!(s.conductors[1].a_z_m, 20.0);
    assert_eq!(s.conductors[1].sag_m, 9.5, "appended copies the last");
    assert_eq!(s.name, "my scene");
    assert_eq!(s.gallop.modes[0].loops, 2);
    assert_eq!(s.gallop.modes[0].phase_deg, 0.0, "missing fields default");
}

#[test]
fn bad_overrides_are_named() {
    let s = Scene::default();
    let e = s
        .with_overrides(&["camera.elevation=45".into()])
        .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("camera.elevation") && msg.contains("elevation_deg"),
        "{msg}"
    );
    let e = s
        .with_overrides(&["conductors.5.sag_m=1".into()])
        .unwrap_err();
    assert!(e.to_string().contains("past its end"), "{e}");
    let e = s
        .with_overrides(&["camera.elevation_deg".into()])
        .unwrap_err();
    assert!(e.to_string().contains("key=value"), "{e}");
    let e = s
        .with_overrides(&["camera.elevation_deg=steep".into()])
        .unwrap_err();
    assert!(e.to_string().contains("elevation_deg"), "{e}");
    let e = s.with_overrides(&["fps.x=1".into()]).unwrap_err();
    assert!(e.to_string().contains("not a group"), "{e}");
}

#[test]
fn validation_names_the_parameter() {
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["conductors.0.sag_m=-2"], "conductors.0.sag_m"),
        (vec!["conductors.0.sag_m=100"], "quarter of the span"),
        (vec!["fps=0"], "fps"),
        (vec!["frames=0"], "frames"),
        (vec!["gallop.frequency_hz=20"], "half the frame rate"),
        (vec!["gallop.modes.0.loops=4"], "gallop.modes.0.loops"),
        (vec!["gallop.axis_ratio=1.5"], "gallop.axis_ratio"),
        (vec!["gallop.drift_hz_per_s=-0.1"], "gallop.drift_hz_per_s"),
        (vec!["camera.elevation_deg=89"], "camera.elevation_deg"),
        (vec!["laser_target.conductor=3"], "laser_target.conductor"),
        (
            vec!["laser_target.station_x_m=400"],
            "laser_target.station_x_m",
        ),
        (vec!["occluders.0.conductor=0"], "occluders"),
        (vec!["conductors.0.diameter_m=0"], "conductors.0.diameter_m"),
        (vec!["look.sky_zenith_rgb=[2,0,0]"], "look.sky_zenith_rgb.0"),
        // Issue 13's weather and camera effects.
        (vec!["camera.readout_ms=50"], "camera.readout_ms"),
        (
            vec!["camera.focus.magnification=0.2"],
            "camera.focus.magnification",
        ),
        (vec!["camera.focus.period_s=0"], "camera.focus.period_s"),
        (vec!["camera.drift.pan_deg=5"], "camera.drift.pan_deg"),
        (vec!["look.glare.radius=0"], "look.glare.radius"),
        (vec!["look.glare.bloom=-1"], "look.glare.bloom"),
        (
            vec![r#"look.exposure_changes=[{"t_s":5},{"t_s":1}]"#],
            "time order",
        ),
        (
            vec![r#"look.exposure_changes=[{"t_s":1,"wb_rgb":[1,9,1]}]"#],
            "look.exposure_changes.0.wb_rgb.1",
        ),
        (vec!["weather.rain.opacity=2"], "weather.rain.opacity"),
        (vec!["weather.rain.width_px=0"], "weather.rain.width_px"),
    ];
    for (sets, needle) in cases {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let r = Scene::default()
            .with_overrides(&sets)
            .and_then(|s| s.validate());
        let msg = r.expect_err(needle).to_string();
        assert!(msg.contains(needle), "{sets:?}: {msg}");
    }
}

#[test]
fn compose_layers_preset_file_and_overrides() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("s.json");
    std::fs::write(
        &file,
        r#"{"camera": {"elevation_deg": 40}, "seed": 3, "frames": 9}"#,
    )
    .unwrap();
    let s = Scene::compose(
        Some("table5-15"),
        Some(&file),
        Some(7),
        None,
        &["camera.yaw_deg=5".into()],
    )
    .unwrap();
    assert_eq!(s.camera.elevation_deg, 40.0, "file over preset");
    assert_eq!(s.seed, 7, "--seed over file");
    assert_eq!(s.frames, 9);
    assert_eq!(s.camera.yaw_deg, 5.0);
    assert_eq!(s.name, "table5-15");
    std::fs::write(&file, r#"{"camera": {"elevaton_deg": 40}}"#).unwrap();
    let e = Scene::compose(None, Some(&file), None, None, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("s.json") && e.contains("elevaton_deg"), "{e}");
    std::fs::write(&file, "{\n\"seed\": }").unwrap();
    let e = Scene::compose(None, Some(&file), None, None, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("s.json:2"), "{e}");
    let e = Scene::compose(None, None, None, Some(0), &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("frames"), "{e}");
}

#[test]
fn partial_files_merge_onto_a_base() {
    let mut base = Scene::default().to_value();
    merge_json(
        &mut base,
        serde_json::json!({"camera": {"elevation_deg": 60.0}, "seed": 9}),
    );
    let s = Scene::from_value(base, "f.json").unwrap();
    assert_eq!(s.camera.elevation_deg, 60.0);
    assert_eq!(s.camera.focal_mm, 12.0);
    assert_eq!(s.seed, 9);
    let e = Scene::from_value(serde_json::json!({"camra": {}}), "f.json").unwrap_err();
    assert!(e.to_string().contains("f.json") && e.to_string().contains("camra"));
}

#[test]
fn the_new_effects_are_settable_and_left_out_while_off() {
    let s = Scene::default()
        .with_overrides(&[
            "weather.rain.drops=1200".into(),
            "camera.readout_ms=30".into(),
            "camera.drift.pan_deg=0.5".into(),
            "look.glare.bloom=0.4".into(),
            r#"look.exposure_changes=[{"t_s":2,"gain":1.3}]"#.into(),
        ])
        .unwrap();
    s.validate().unwrap();
    assert_eq!(s.weather.rain.drops, 1200);
    assert_eq!(s.camera.readout_ms, 30.0);
    assert_eq!(
        s.look.exposure_changes[0].wb_rgb, [1.0; 3],
        "missing fields default"
    );
    let tree = s.to_value();
    for key in [
        "/weather/rain",
        "/camera/readout_ms",
        "/camera/drift",
        "/look/glare",
    ] {
        assert!(tree.pointer(key).is_some(), "{key}");
    }
    // The focus is still off, so it is left out, and the default scene has none of them.
    assert!(tree.pointer("/camera/focus").is_none());
    let plain = Scene::default().to_value();
    assert!(plain.pointer("/weather/rain").is_none() && plain.pointer("/look/glare").is_none());
    assert_eq!(Scene::from_value(tree, "t").unwrap(), s);
}
