//! The `gallop` binary end to end: simulate a small capture, measure it, and every kind of bad
//! input a field user can give, each a clear error naming what is wrong (never a panic).

mod common;
use common::{exits, fails, ok, text};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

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
        // Made anew: a folder from an older gallop has no marker, and --force rightly refuses
        // to replace it.
        let _ = std::fs::remove_dir_all(&dir);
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

/// The operator states the orbits' axis ratio; the amplitude interval's lower end allows for
/// what such orbits add (nothing for purely vertical motion), and a ratio that is no ratio is
/// refused naming the flag.
#[test]
fn the_stated_orbit_ratio_sets_the_allowance_for_unseen_motion() {
    let cap = capture();
    let t = tap(cap);
    let allowance = |r: &str| {
        let out = tempfile::tempdir().unwrap();
        let mut args = measure_args(out.path().to_str().unwrap(), &t);
        args.extend([
            "--force",
            "--no-html",
            "--overlay-every",
            "0",
            "--orbit-axis-ratio",
            r,
        ]);
        ok(&args);
        let report = valid_report(out.path());
        let a = &report["details"]["conductors"][0]["amplitude"];
        (
            a["unobserved_motion_m"].as_f64().unwrap(),
            report["settings"]["pipeline"]["orbit_axis_ratio"]
                .as_f64()
                .unwrap(),
        )
    };
    assert_eq!(allowance("0"), (0.0, 0.0));
    let (default, stated) = allowance("0.3");
    assert!(default > 0.0 && stated == 0.3, "{default} m at {stated}");
    for bad in ["1.5", "-0.1", "NaN"] {
        let out = tempfile::tempdir().unwrap();
        let mut args = measure_args(out.path().to_str().unwrap(), &t);
        args.extend(["--force", "--orbit-axis-ratio", bad]);
        fails(&args, "--orbit-axis-ratio");
    }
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

/// `bench accuracy` runs end to end and its targets fail on values it could not measure (it
/// once stopped on the outer phases' pair the measurement gained, and passed its frequency
/// target with no frequency measured).
#[test]
fn bench_accuracy_prints_its_tables_and_fails_what_it_did_not_measure() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("acc.png");
    let run = |frames: &str| {
        ok(&[
            "bench",
            "accuracy",
            "--seeds",
            "2",
            "--frames",
            frames,
            "--replicates",
            "20",
            "--rows",
            "elevation 15",
            "--png",
            png.to_str().unwrap(),
        ])
    };
    let t = run("300");
    for line in [
        "amplitude error <= 0.05 m at elevation 15",
        "frequency error <= 0.01 Hz",
        "spacing error <= 0.2 m",
    ] {
        let l = t
            .lines()
            .find(|l| l.contains(line))
            .unwrap_or_else(|| panic!("{line}: {t}"));
        assert!(l.ends_with("PASS"), "{l}");
    }
    assert!(png.is_file());
    // 6 s of a 0.5 Hz gallop is three cycles: too few for an amplitude or a frequency.
    let t = run("150");
    let l = t
        .lines()
        .find(|l| l.contains("frequency error <= 0.01 Hz"))
        .unwrap();
    assert!(l.contains("not measured") && l.ends_with("FAIL"), "{l}");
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
    // A tap on the sky between clouds says where the nearest conductor is (A, 133 px up),
    // past the cloud edges nearer to it.
    fails(
        &["measure", c.to_str().unwrap(), "--click", "300,220"],
        "the nearest line-like structure is at (299.9, 87.",
    );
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

/// A folder inside a temporary one, used where the tests want a path with a parent of
/// their own (`.path()` like a `TempDir`).
struct HomeDir(PathBuf);

impl HomeDir {
    fn path(&self) -> &Path {
        &self.0
    }
}

/// The entries of a folder, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn measure_args<'a>(out: &'a str, tap: &'a str) -> Vec<&'a str> {
    vec![
        "measure",
        capture().to_str().unwrap(),
        "--click",
        tap,
        "--out",
        out,
    ]
}

#[test]
fn folders_gallop_did_not_write_are_refused_even_with_force() {
    let t = tap(capture());
    // A folder of our own above the user's, so its parent never holds this test's working
    // folder (a clone under /tmp would make /tmp "the folder you are in").
    let outer = tempfile::tempdir().unwrap();
    let home_dir = outer.path().join("home");
    std::fs::create_dir(&home_dir).unwrap();
    let home = HomeDir(home_dir);
    std::fs::write(home.path().join("thesis.txt"), "years of work").unwrap();
    let h = home.path().to_str().unwrap();
    // `--out .` in a folder of the user's.
    let o = Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(measure_args(".", &t))
        .arg("--force")
        .current_dir(home.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("--out .: is the current folder"),
        "{}",
        text(&o)
    );
    // The folder named, with --force.
    let mut a = measure_args(h, &t);
    a.push("--force");
    let msg = fails(&a, "no .gallop-output marker");
    assert!(msg.contains("even with --force"), "{msg}");
    assert_eq!(entries(home.path()), ["thesis.txt"]);
    // Its parent, which holds it, neither.
    let parent = home.path().parent().unwrap().to_str().unwrap();
    let mut a = measure_args(parent, &t);
    a.push("--force");
    fails(&a, "no .gallop-output marker");
    // And `demo`, which replaces its own folder unasked, not one of the user's.
    let o = Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(["demo", "--out", "."])
        .current_dir(home.path())
        .output()
        .unwrap();
    assert!(text(&o).contains("is the current folder"), "{}", text(&o));
    fails(&["demo", "--out", h], "no .gallop-output marker");
    assert_eq!(entries(home.path()), ["thesis.txt"]);
}

#[test]
fn force_replaces_a_gallop_folder_whole() {
    let t = tap(capture());
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("out");
    let o = out.to_str().unwrap();
    let mut a = measure_args(o, &t);
    a.extend(["--overlay-every", "1"]);
    ok(&a);
    assert!(out.join("overlay").is_dir());
    let marker = std::fs::read_to_string(out.join(".gallop-output")).unwrap();
    assert!(marker.contains("\"kind\": \"measure\""), "{marker}");
    // Without --force: refused, saying how.
    fails(&measure_args(o, &t), "pass --force to replace it");
    // With it: replaced whole, so no overlay of the first run stays.
    let mut a = measure_args(o, &t);
    a.extend(["--overlay-every", "0", "--force"]);
    ok(&a);
    assert_eq!(
        entries(&out),
        [
            ".gallop-output",
            "amplitude.png",
            "displacement.csv",
            "report.html",
            "report.json",
            "spectrum.png"
        ]
    );
    assert_eq!(entries(root.path()), ["out"]);
    // A file the user put in it is not gallop's to delete.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let mut a = measure_args(o, &t);
    a.push("--force");
    fails(&a, "`notes.txt`");
    assert!(out.join("notes.txt").is_file());
}

#[test]
fn a_failed_run_leaves_the_previous_output_and_nothing_in_the_way() {
    let t = tap(capture());
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("out");
    let o = out.to_str().unwrap();
    ok(&measure_args(o, &t));
    let before = std::fs::read(out.join("report.json")).unwrap();
    // Empty sky: fails on frame 0, after the overlay folder was made.
    let mut a = measure_args(o, "20,20");
    a.push("--force");
    fails(&a, "no conductor within 40 px");
    assert_eq!(std::fs::read(out.join("report.json")).unwrap(), before);
    assert_eq!(entries(root.path()), ["out"]);
    // Into a new folder: the failed run leaves nothing, so the corrected run needs no --force.
    let fresh = root.path().join("fresh");
    let f = fresh.to_str().unwrap();
    fails(&measure_args(f, "20,20"), "no conductor within 40 px");
    assert!(!fresh.exists());
    ok(&measure_args(f, &t));
    assert_eq!(entries(root.path()), ["fresh", "out"]);
}

#[test]
fn out_inside_the_capture_is_refused() {
    let t = tap(capture());
    // The capture inside a folder of our own: its parent must not hold the working folder.
    let outer = tempfile::tempdir().unwrap();
    let cap = HomeDir(outer.path().join("cap"));
    copy_capture(cap.path());
    let c = cap.path().to_str().unwrap();
    let frames = entries(&cap.path().join("frames"));
    for (out, why) in [
        (cap.path().join("frames"), "lies inside the capture folder"),
        (cap.path().to_path_buf(), "is the capture folder"),
        (cap.path().join("out"), "lies inside the capture folder"),
        (
            cap.path().parent().unwrap().to_path_buf(),
            "contains the capture folder",
        ),
    ] {
        fails(
            &[
                "measure",
                c,
                "--click",
                &t,
                "--out",
                out.to_str().unwrap(),
                "--force",
            ],
            why,
        );
    }
    // The capture is as it was, and still measures.
    assert_eq!(entries(&cap.path().join("frames")), frames);
    let out = tempfile::tempdir().unwrap();
    ok(&[
        "measure",
        c,
        "--click",
        &t,
        "--out",
        out.path().to_str().unwrap(),
        "--overlay-every",
        "0",
    ]);
}

/// Starts `gallop args` and sends it `signal` once `ready` holds (polled), then waits.
fn interrupt(
    args: &[&str],
    envs: &[(&str, &Path)],
    signal: &str,
    ready: impl Fn() -> bool,
) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gallop"));
    cmd.args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    for (k, v) in envs {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    let start = std::time::Instant::now();
    while !ready() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "gallop {args:?} ended before it could be interrupted"
        );
        assert!(
            start.elapsed().as_secs() < 120,
            "gallop {args:?}: never ready"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let killed = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    child.wait_with_output().unwrap()
}

/// The temporary folders gallop makes beside `out`.
fn temporaries(root: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().contains(".gallop-tmp-"))
        .collect()
}

#[test]
fn sigint_and_sigterm_remove_the_temporary_folder() {
    let t = tap(capture());
    for (signal, code) in [("-INT", 130), ("-TERM", 143)] {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let o = out.to_str().unwrap();
        let mut a = measure_args(o, &t);
        // Every frame analysed and drawn: seconds of work to land in.
        a.extend(["--analysis-fps", "25", "--overlay-every", "1"]);
        let done = interrupt(&a, &[], signal, || {
            temporaries(root.path())
                .first()
                .and_then(|d| std::fs::read_dir(d.join("overlay")).ok())
                .is_some_and(|mut r| r.next().is_some())
        });
        assert_eq!(done.status.code(), Some(code), "{}", text(&done));
        assert!(!text(&done).contains("panicked"), "{}", text(&done));
        assert_eq!(entries(root.path()), Vec::<String>::new(), "{signal}");
    }
}

#[test]
fn an_interrupted_demo_leaves_neither_output_nor_simulated_capture() {
    let root = tempfile::tempdir().unwrap();
    // The demo's capture goes to the temporary folder, here one of the test's own.
    let tmp = tempfile::tempdir().unwrap();
    let out = root.path().join("demo");
    let done = interrupt(
        &["demo", "--frames", "150", "--out", out.to_str().unwrap()],
        &[("TMPDIR", tmp.path())],
        "-INT",
        // Interrupted while the capture is being simulated.
        || {
            std::fs::read_dir(tmp.path()).unwrap().flatten().any(|d| {
                std::fs::read_dir(d.path().join("frames")).is_ok_and(|mut f| f.next().is_some())
            })
        },
    );
    assert_eq!(done.status.code(), Some(130), "{}", text(&done));
    assert_eq!(entries(tmp.path()), Vec::<String>::new());
    assert_eq!(entries(root.path()), Vec::<String>::new());
}

/// Runs `gallop args` with its standard output a pipe closed before it writes.
fn closed_stdout(args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    child.wait_with_output().unwrap()
}

#[test]
fn a_closed_stdout_neither_panics_nor_loses_the_files() {
    let t = tap(capture());
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("m");
    let o = closed_stdout(&measure_args(out.to_str().unwrap(), &t));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.is_empty(), "quiet: {err}");
    assert!(out.join("report.json").is_file());

    let o = closed_stdout(&["simulate", "--print-scene"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    let demo = root.path().join("demo");
    let o = closed_stdout(&["demo", "--frames", "60", "--out", demo.to_str().unwrap()]);
    // 60 frames hold too few cycles: measured, not measurable, exit 3 (not a panic's 101).
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(demo.join("report.json").is_file());
}

#[test]
fn negative_tap_coordinates_reach_stage_one() {
    let t = tap(capture());
    let out = tempfile::tempdir().unwrap();
    let o = out.path().to_str().unwrap();
    let msg = fails(
        &[
            "measure",
            capture().to_str().unwrap(),
            "--click",
            "-5,-5",
            "--out",
            o,
        ],
        "tap 0 at (-5.0, -5.0) is outside the 640x360 image",
    );
    assert!(!msg.contains("unexpected argument"), "{msg}");
    fails(
        &[
            "measure",
            capture().to_str().unwrap(),
            "--click",
            &t,
            "--negative",
            "-3,4",
            "--out",
            o,
        ],
        "(-3.0, 4.0) is outside",
    );
}

/// Rewrites one column of a copied capture's sensors.csv.
fn edit_sensors(dir: &Path, column: usize, f: impl Fn(f64) -> f64) {
    let path = dir.join("sensors.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        if i > 0 {
            if let Ok(v) = cells[column].parse::<f64>() {
                cells[column] = format!("{}", f(v));
            }
        }
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    std::fs::write(path, out).unwrap();
}

/// A log in the wrong unit still measures, but every metric value says why it is suspect, and
/// the exit code is 3.
#[test]
fn sensors_in_the_wrong_unit_make_the_metric_values_suspect() {
    for (column, f, code) in [
        (
            1,
            (|v: f64| v * 1000.0) as fn(f64) -> f64,
            "range_implausible",
        ),
        (2, |v: f64| v.to_radians(), "pitch_implausible"),
    ] {
        let cap = tempfile::tempdir().unwrap();
        copy_capture(cap.path());
        edit_sensors(cap.path(), column, f);
        let out = tempfile::tempdir().unwrap();
        let o = out.path().join("m");
        exits(
            3,
            &[
                "measure",
                cap.path().to_str().unwrap(),
                "--click",
                &tap(capture()),
                "--overlay-every",
                "0",
                "--out",
                o.to_str().unwrap(),
            ],
        );
        let r = valid_report(&o);
        let q = &r["conductors"][0]["quality"];
        assert_eq!(q["values"]["amplitude_m"], "suspect", "{code}: {q}");
        assert_eq!(q["values"]["frequency_hz"], "ok", "{code}: {q}");
        assert!(
            q["reasons"]
                .as_array()
                .unwrap()
                .iter()
                .any(|f| f["code"] == code),
            "{code}: {q}"
        );
    }
}
