//! The `gallop` binary end to end: simulate a small capture, measure it, and every kind of bad
//! input a field user can give, each a clear error naming what is wrong (never a panic).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn gallop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(args)
        .output()
        .expect("the gallop binary runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn ok(args: &[&str]) -> String {
    let o = gallop(args);
    assert!(o.status.success(), "gallop {args:?} failed:\n{}", text(&o));
    text(&o)
}

/// Runs gallop and checks its exit code; returns stdout and stderr.
fn exits(code: i32, args: &[&str]) -> String {
    let o = gallop(args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(code), "gallop {args:?}:\n{t}");
    assert!(!t.contains("panicked"), "gallop {args:?} panicked:\n{t}");
    t
}

fn fails(args: &[&str], needle: &str) -> String {
    let o = gallop(args);
    let t = text(&o);
    assert!(!o.status.success(), "gallop {args:?} should fail:\n{t}");
    assert!(!t.contains("panicked"), "gallop {args:?} panicked:\n{t}");
    assert!(
        t.contains(needle),
        "gallop {args:?}: expected `{needle}` in:\n{t}"
    );
    t
}

/// Reads `report.json` in `dir` and checks it against the repository's JSON Schema.
fn valid_report(dir: &Path) -> serde_json::Value {
    static SCHEMA: OnceLock<jsonschema::Validator> = OnceLock::new();
    let schema = SCHEMA.get_or_init(|| {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas/gallop-report-2.schema.json");
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        jsonschema::validator_for(&s).expect("the schema compiles")
    });
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let errors: Vec<String> = schema
        .iter_errors(&report)
        .map(|e| format!("{} at {}", e, e.instance_path))
        .collect();
    assert!(
        errors.is_empty(),
        "report.json breaks the schema:\n{}",
        errors.join("\n")
    );
    report
}

/// A 640x360 grey capture of the paper's 30-degree scene, 8 s (4 galloping cycles at 0.5 Hz),
/// shared by the tests (made once).
fn capture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // Cargo's scratch folder for integration tests: rewritten each run, never left in /tmp.
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli-capture");
        let d = dir.to_str().unwrap();
        ok(&[
            "simulate",
            "--preset",
            "table5-30",
            "--out",
            d,
            "--force",
            "--frames",
            "200",
            "--grey",
            "--set",
            "camera.width_px=640",
            "--set",
            "camera.height_px=360",
            "--set",
            "camera.pixel_um=11.72",
        ]);
        dir
    })
}

/// A tap 5 px below the truth centreline at mid-image.
fn tap(dir: &Path) -> String {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let pts = truth["frames"][0]["centrelines"][0]["points_px"]
        .as_array()
        .unwrap();
    let p = pts
        .iter()
        .min_by(|a, b| {
            let da = (a[0].as_f64().unwrap() - 320.0).abs();
            let db = (b[0].as_f64().unwrap() - 320.0).abs();
            da.total_cmp(&db)
        })
        .unwrap();
    format!(
        "{:.1},{:.1}",
        p[0].as_f64().unwrap(),
        p[1].as_f64().unwrap() + 5.0
    )
}

fn copy_capture(to: &Path) {
    let from = capture();
    std::fs::create_dir_all(to.join("frames")).unwrap();
    for f in ["capture.json", "sensors.csv", "truth.json"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    for e in std::fs::read_dir(from.join("frames")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join("frames").join(e.file_name())).unwrap();
    }
}

#[test]
fn measure_reports_amplitude_and_frequency_near_the_truth() {
    let cap = capture();
    let out = tempfile::tempdir().unwrap();
    let o = out.path().to_str().unwrap();
    ok(&[
        "measure",
        cap.to_str().unwrap(),
        "--click",
        &tap(cap),
        "--out",
        o,
        "--force",
    ]);
    let report = valid_report(out.path());
    assert_eq!(report["format"], "gallop-report/2");
    assert_eq!(report["conductors"][0]["quality"]["status"], "ok");
    assert_eq!(report["conductors"][0]["name"], "A");
    let c = &report["conductors"][0];
    let a = c["amplitude_m"].as_f64().expect("amplitude measured");
    let f = c["frequency_hz"].as_f64().expect("frequency measured");
    assert!((a - 2.0).abs() < 0.15, "amplitude {a}");
    assert!((f - 0.5).abs() < 0.02, "frequency {f}");
    let ci = c["amplitude_ci95_m"].as_array().unwrap();
    assert!(ci[0].as_f64().unwrap() <= a && a <= ci[1].as_f64().unwrap());
    assert_eq!(c["track"]["lost"], 0);
    for f in ["displacement.csv", "amplitude.png", "spectrum.png"] {
        assert!(out.path().join(f).is_file(), "{f} written");
    }
    let csv = std::fs::read_to_string(out.path().join("displacement.csv")).unwrap();
    assert!(csv.starts_with("t_s,D_A_m\n"));
    assert!(csv.lines().count() > 90);
    // No NaN anywhere in the report (JSON cannot hold NaN; serde would have written null).
    let raw = std::fs::read_to_string(out.path().join("report.json")).unwrap();
    assert!(!raw.contains("NaN"));
    assert!(
        std::fs::read_dir(out.path().join("overlay"))
            .unwrap()
            .count()
            > 5
    );
}

#[test]
fn a_clip_shorter_than_three_cycles_is_not_measurable_with_the_reason() {
    let cap = capture();
    let out = tempfile::tempdir().unwrap();
    // 3 s of a 0.5 Hz gallop: 1.5 cycles.
    let short = tempfile::tempdir().unwrap();
    copy_capture(short.path());
    for i in 75..200 {
        std::fs::remove_file(short.path().join(format!("frames/{i:06}.png"))).unwrap();
    }
    exits(
        3,
        &[
            "measure",
            short.path().to_str().unwrap(),
            "--click",
            &tap(cap),
            "--out",
            out.path().to_str().unwrap(),
            "--force",
            "--overlay-every",
            "0",
        ],
    );
    let report = valid_report(out.path());
    let c = &report["conductors"][0];
    assert!(c["frequency_hz"].is_null());
    assert_eq!(c["quality"]["values"]["frequency_hz"], "not_measurable");
    assert_eq!(c["quality"]["status"], "not_measurable");
    let reasons = c["quality"]["reasons"].as_array().unwrap();
    assert!(
        reasons
            .iter()
            .any(|r| r["code"] == "too_few_cycles" && r["value"] == "frequency_hz"),
        "{reasons:?}"
    );
}

#[test]
fn bad_taps_are_refused_with_the_reason() {
    let cap = capture();
    let c = cap.to_str().unwrap();
    let out = tempfile::tempdir().unwrap();
    let o = out.path().to_str().unwrap();
    fails(
        &["measure", c, "--click", "900,100", "--out", o, "--force"],
        "outside",
    );
    fails(
        &["measure", c, "--click", "nonsense", "--out", o],
        "not a point",
    );
    // Empty sky in the top-left corner, far from the conductor.
    fails(
        &["measure", c, "--click", "20,20", "--out", o, "--force"],
        "no conductor within 40 px",
    );
    let t = tap(cap);
    fails(
        &[
            "measure", c, "--click", &t, "--click", &t, "--out", o, "--force",
        ],
        "same conductor",
    );
    fails(
        &[
            "measure",
            c,
            "--click",
            &t,
            "--laser-conductor",
            "3",
            "--out",
            o,
            "--force",
        ],
        "laser conductor",
    );
    fails(
        &[
            "measure",
            c,
            "--click",
            &t,
            "--segmenter",
            "sam2",
            "--out",
            o,
            "--force",
        ],
        "--checkpoint",
    );
}

#[test]
fn bad_captures_name_the_file() {
    let out = tempfile::tempdir().unwrap();
    let o = out.path().to_str().unwrap();
    let bad = tempfile::tempdir().unwrap();
    copy_capture(bad.path());
    let b = bad.path().to_str().unwrap();
    let t = tap(capture());

    let meta = std::fs::read_to_string(bad.path().join("capture.json")).unwrap();
    std::fs::write(
        bad.path().join("capture.json"),
        meta.replace("gallop-capture/1", "gallop-capture/7"),
    )
    .unwrap();
    fails(
        &["measure", b, "--click", &t, "--out", o, "--force"],
        "capture.json",
    );
    std::fs::write(bad.path().join("capture.json"), &meta).unwrap();

    let sensors = std::fs::read_to_string(bad.path().join("sensors.csv")).unwrap();
    let mut lines: Vec<&str> = sensors.lines().collect();
    lines[5] = "0.2,NaN,30,0";
    std::fs::write(bad.path().join("sensors.csv"), lines.join("\n")).unwrap();
    fails(
        &["measure", b, "--click", &t, "--out", o, "--force"],
        "sensors.csv:6",
    );
    std::fs::write(bad.path().join("sensors.csv"), &sensors).unwrap();

    std::fs::remove_file(bad.path().join("frames/000003.png")).unwrap();
    fails(
        &["measure", b, "--click", &t, "--out", o, "--force"],
        "000003.png",
    );
    fails(
        &["measure", "/nonexistent/capture", "--click", &t, "--out", o],
        "/nonexistent/capture",
    );
}

#[test]
fn measure_refuses_a_non_empty_out_folder() {
    let out = tempfile::tempdir().unwrap();
    std::fs::write(out.path().join("keep.txt"), "x").unwrap();
    fails(
        &[
            "measure",
            capture().to_str().unwrap(),
            "--click",
            &tap(capture()),
            "--out",
            out.path().to_str().unwrap(),
        ],
        "not empty",
    );
}

#[test]
fn every_subcommand_has_help() {
    for sub in ["simulate", "measure", "eval", "demo", "bench", "sam2"] {
        let t = ok(&[sub, "--help"]);
        assert!(t.contains("Usage"), "{sub}: {t}");
    }
}

/// The case: three stacked phases, C raised to 4.6 m below B, tapped B, A, C.
#[test]
fn pairs_and_names_follow_space_whatever_the_click_order() {
    let cap = tempfile::tempdir().unwrap();
    let c = cap.path().join("close");
    ok(&[
        "simulate",
        "--preset",
        "lianyungang",
        "--out",
        c.to_str().unwrap(),
        "--frames",
        "100",
        "--no-masks",
        "--set",
        "conductors.2.a_z_m=25",
        "--set",
        "conductors.2.b_z_m=25",
    ]);
    let out = tempfile::tempdir().unwrap();
    let o = out.path().join("m");
    let json = out.path().join("summary.json");
    // An alarm (4) wins over the too-short clip's not-measurable amplitudes (3).
    let t = exits(
        4,
        &[
            "measure",
            c.to_str().unwrap(),
            "--click",
            "509,350",
            "--click",
            "514,76",
            "--click",
            "507,500",
            "--alarm-spacing-m",
            "7",
            "--overlay-every",
            "0",
            "--out",
            o.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ],
    );
    let r = valid_report(&o);
    let names: Vec<&str> = r["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["A", "B", "C"], "top down");
    let taps: Vec<u64> = r["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["tap"].as_u64().unwrap())
        .collect();
    assert_eq!(taps, [1, 0, 2], "A was tapped second");
    let pairs = r["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 3);
    assert_eq!(pairs[0]["conductors"], serde_json::json!(["A", "B"]));
    assert_eq!(pairs[1]["conductors"], serde_json::json!(["B", "C"]));
    assert_eq!(pairs[2]["adjacent"], false);
    let bc = pairs[1]["min_spacing_m"].as_f64().unwrap();
    assert!((bc - 4.609).abs() < 0.1, "B-C {bc}");
    assert_eq!(
        r["min_spacing"]["conductors"],
        serde_json::json!(["B", "C"])
    );
    let alarms = r["alarms"].as_array().unwrap();
    assert_eq!(alarms.len(), 1, "{alarms:?}");
    assert_eq!(alarms[0]["conductors"], serde_json::json!(["B", "C"]));
    assert!(t.contains("ALARM: conductors B and C"), "{t}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["exit_code"], 4);
    assert_eq!(s["conductors"][0]["name"], "A");
    assert_eq!(
        s["min_spacing"]["conductors"],
        serde_json::json!(["B", "C"])
    );

    // Names given in click order follow their taps; the ground-wire mark names it G.
    let o2 = out.path().join("n");
    exits(
        4,
        &[
            "measure",
            c.to_str().unwrap(),
            "--click",
            "509,350",
            "--click",
            "514,76",
            "--click",
            "507,500",
            "--names",
            "mid,top,low",
            "--alarm-spacing-m",
            "7",
            "--overlay-every",
            "0",
            "--out",
            o2.to_str().unwrap(),
        ],
    );
    let r = valid_report(&o2);
    assert_eq!(r["conductors"][0]["name"], "top");
    assert_eq!(
        r["min_spacing"]["conductors"],
        serde_json::json!(["mid", "low"])
    );
    fails(
        &[
            "measure",
            c.to_str().unwrap(),
            "--click",
            "509,350",
            "--names",
            "a,b",
            "--out",
            out.path().join("x").to_str().unwrap(),
        ],
        "--names lists 2 name(s) but 1 conductor(s) were tapped",
    );
    let o3 = out.path().join("g");
    exits(
        4,
        &[
            "measure",
            c.to_str().unwrap(),
            "--click",
            "509,350",
            "--click",
            "514,76",
            "--click",
            "507,500",
            "--ground-wire",
            "1",
            "--alarm-spacing-m",
            "7",
            "--overlay-every",
            "0",
            "--out",
            o3.to_str().unwrap(),
        ],
    );
    let r = valid_report(&o3);
    let names: Vec<&str> = r["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["G", "A", "B"]);
    assert_eq!(r["conductors"][0]["ground_wire"], true);
}

#[test]
fn help_lists_the_exit_codes() {
    for args in [&["--help"][..], &["measure", "--help"], &["demo", "--help"]] {
        let t = ok(args);
        for line in [
            "0  everything measured",
            "3  measured, but some value",
            "4  an alarm",
        ] {
            assert!(t.contains(line), "{args:?}: {line}");
        }
    }
    // A usage error is 2 (clap's own).
    exits(2, &["measure", "--no-such-option"]);
}
