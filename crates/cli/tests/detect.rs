//! `gallop detect` and `gallop measure --auto` end to end (issue 16): the conductors found and
//! named, detect.json against its schema, `--auto` measuring what the truth's taps measure,
//! how --auto, --click and --reject combine, and bad input refused with a clear message.

mod common;
use common::{fails, json, ok, output, text};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn scratch(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// The lianyungang preset (three stacked phases, snow, trees), 300 frames: 12 s, the 3
/// galloping cycles of its 0.3 Hz a measurement needs.
fn lianyungang() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("detect-lianyungang");
        let _ = std::fs::remove_dir_all(&dir);
        let d = dir.to_str().unwrap();
        ok(&[
            "simulate",
            "--preset",
            "lianyungang",
            "--out",
            d,
            "--force",
            "--frames",
            "300",
            "--no-masks",
        ]);
        dir
    })
}

#[test]
fn detect_finds_the_three_phases_names_them_and_writes_valid_files() {
    let out = scratch("detect-out");
    let o = out.to_str().unwrap();
    let cap = lianyungang().to_str().unwrap();
    let printed = ok(&["detect", cap, "--out", o, "--force"]);
    assert!(printed.contains("3 phase conductor(s)"), "{printed}");
    let schema = json(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas/gallop-detect-1.schema.json"),
    );
    let v = jsonschema::validator_for(&schema).expect("the schema compiles");
    let d = json(&out.join("detect.json"));
    let errors: Vec<String> = v
        .iter_errors(&d)
        .map(|e| format!("{e} at {}", e.instance_path))
        .collect();
    assert!(
        errors.is_empty(),
        "detect.json breaks the schema:\n{}",
        errors.join("\n")
    );
    assert!(out.join("detect.png").is_file());
    // Each phase on its true frame-0 centreline, named top down.
    let truth = json(&lianyungang().join("truth.json"));
    let lines = truth["frames"][0]["centrelines"].as_array().unwrap();
    let phases: Vec<&serde_json::Value> = d["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["label"] == "phase")
        .collect();
    assert_eq!(phases.len(), 3);
    for (c, (line, name)) in phases.iter().zip(lines.iter().zip(["A", "B", "C"])) {
        assert_eq!(c["name"], name);
        let tap = [
            c["tap_px"][0].as_f64().unwrap(),
            c["tap_px"][1].as_f64().unwrap(),
        ];
        let near = line["points_px"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p[0].as_f64().unwrap() - tap[0]).hypot(p[1].as_f64().unwrap() - tap[1]))
            .fold(f64::INFINITY, f64::min);
        assert!(
            near < 6.0,
            "{name}'s tap {tap:?} is {near:.1} px from its truth line"
        );
    }
}

fn amplitudes(dir: &Path) -> Vec<(String, f64)> {
    json(&dir.join("report.json"))["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["name"].as_str().unwrap().to_string(),
                c["amplitude_m"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn measure_auto_measures_what_the_truths_taps_measure() {
    let cap = lianyungang().to_str().unwrap();
    let (a, t) = (scratch("auto-m"), scratch("tap-m"));
    let common = [
        "--laser-conductor",
        "1",
        "--force",
        "--overlay-every",
        "0",
        "--monte-carlo",
        "20",
    ];
    let mut auto = vec!["measure", cap, "--auto", "--out", a.to_str().unwrap()];
    auto.extend(common);
    ok(&auto);
    let mut taps = vec![
        "measure",
        cap,
        "--click",
        "514,82",
        "--click",
        "513,356",
        "--click",
        "513,669",
        "--out",
        t.to_str().unwrap(),
    ];
    taps.extend(common);
    ok(&taps);
    let (x, y) = (amplitudes(&a), amplitudes(&t));
    assert_eq!(x.len(), 3);
    for ((na, va), (nt, vt)) in x.iter().zip(&y) {
        assert_eq!(na, nt);
        assert!(
            (va - vt).abs() <= 0.01,
            "{na}: --auto {va:.4} m, taps {vt:.4} m"
        );
    }
    // A click on a detected conductor selects it (no duplicate); --reject drops one.
    let c = scratch("auto-click");
    let mut sel = vec![
        "measure",
        cap,
        "--auto",
        "--click",
        "514,82",
        "--out",
        c.to_str().unwrap(),
    ];
    sel.extend(common);
    ok(&sel);
    assert_eq!(amplitudes(&c).len(), 3);
    let mut rej = vec![
        "measure",
        cap,
        "--auto",
        "--reject",
        "640,70",
        "--out",
        c.to_str().unwrap(),
    ];
    rej.extend(common);
    ok(&rej);
    let names: Vec<String> = amplitudes(&c).into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, ["A", "B"]);
    // A site profile's names and laser conductor count in the detected conductors' order.
    let site = scratch("auto-site").join("site.toml");
    std::fs::create_dir_all(site.parent().unwrap()).unwrap();
    std::fs::write(
        &site,
        "[conductors]\nlaser_conductor = 1\nnames = [\"L1\", \"L2\", \"L3\"]\n",
    )
    .unwrap();
    let mut prof = vec!["measure", cap, "--auto", "--site-profile"];
    prof.push(site.to_str().unwrap());
    prof.extend(["--out", c.to_str().unwrap()]);
    prof.extend(&common[2..]);
    ok(&prof);
    let y: Vec<(String, f64)> = y
        .iter()
        .map(|(n, v)| {
            (
                n.replace('A', "L1").replace('B', "L2").replace('C', "L3"),
                *v,
            )
        })
        .collect();
    for ((na, va), (nt, vt)) in amplitudes(&c).iter().zip(&y) {
        assert_eq!(na, nt);
        assert!((va - vt).abs() <= 0.01, "{na}: {va:.4} m, taps {vt:.4} m");
    }
}

#[test]
fn auto_combinations_and_bad_input_are_refused_clearly() {
    let cap = lianyungang().to_str().unwrap();
    let o = scratch("auto-bad");
    let o = o.to_str().unwrap();
    fails(
        &["detect", cap, "--motion-frames", "0", "--out", o, "--force"],
        "--motion-frames 0",
    );
    fails(
        &[
            "measure",
            cap,
            "--auto",
            "--motion-frames",
            "0",
            "--out",
            o,
            "--force",
        ],
        "--motion-frames 0",
    );
    fails(
        &[
            "measure", cap, "--auto", "--reject", "640,200", "--out", o, "--force",
        ],
        "no detected phase conductor within 20 px",
    );
    fails(
        &[
            "measure", cap, "--auto", "--reject", "640,70", "--click", "600,72", "--out", o,
            "--force",
        ],
        "that --reject removes",
    );
    fails(
        &["measure", cap, "--reject", "640,70", "--out", o, "--force"],
        "--auto",
    );
    // A site profile's per-tap fields are checked against what --auto found.
    let site = scratch("auto-bad-site").join("site.toml");
    std::fs::create_dir_all(site.parent().unwrap()).unwrap();
    std::fs::write(&site, "[conductors]\nnames = [\"L1\", \"L2\"]\n").unwrap();
    let s = site.to_str().unwrap();
    fails(
        &[
            "measure",
            cap,
            "--auto",
            "--site-profile",
            s,
            "--out",
            o,
            "--force",
        ],
        "site.toml: conductors.names: has 2 name(s) but 3 conductor(s) were found by --auto",
    );
    fails(
        &["monitor", cap, "--auto", "--site-profile", s],
        "site.toml: conductors.names: has 2 name(s) but 3 conductor(s) were found by --auto",
    );
    // A capture of empty sky: nothing to measure, said so.
    let sky = scratch("detect-sky");
    let _ = std::fs::remove_dir_all(&sky);
    ok(&[
        "simulate",
        "--preset",
        "table5-30",
        "--out",
        sky.to_str().unwrap(),
        "--force",
        "--frames",
        "30",
        "--no-masks",
        "--grey",
    ]);
    for f in std::fs::read_dir(sky.join("frames")).unwrap() {
        let p = f.unwrap().path();
        let (w, h) = image::image_dimensions(&p).unwrap();
        image::GrayImage::from_pixel(w, h, image::Luma([180]))
            .save(&p)
            .unwrap();
    }
    fails(
        &[
            "measure",
            sky.to_str().unwrap(),
            "--auto",
            "--out",
            o,
            "--force",
        ],
        "no phase conductor was detected",
    );
}

/// A short clip of `preset` (frame 0 and the 25 motion frames `gallop eval --detect` looks
/// at), with its truth.
fn short_capture(name: &str, preset: &str) -> PathBuf {
    let dir = scratch(name);
    let _ = std::fs::remove_dir_all(&dir);
    ok(&[
        "simulate",
        "--preset",
        preset,
        "--out",
        dir.to_str().unwrap(),
        "--force",
        "--frames",
        "60",
        "--no-masks",
    ]);
    dir
}

#[test]
fn eval_detect_scores_presets_and_captures_and_fails_a_target_with_strict() {
    // Two presets: one conductor on a clear sky, and three phases with a still line behind
    // them whose wires must not be taken for phases.
    let j = scratch("eval-detect.json");
    let printed = ok(&[
        "eval",
        "--detect",
        "--presets",
        "table5-30,clutter-far-line",
        "--json",
        j.to_str().unwrap(),
    ]);
    assert!(printed.contains("Targets (issue 16)"), "{printed}");
    assert!(
        printed.contains("PASS  >= 99 % of phase conductors found"),
        "{printed}"
    );
    let report = json(&j);
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (row, phases) in rows.iter().zip([1, 3]) {
        let s = &row["score"];
        assert_eq!(s["phases"], phases, "{row}");
        assert_eq!(s["found"], phases, "{row}");
        assert_eq!(s["false_conductors"].as_array().unwrap().len(), 0, "{row}");
        assert_eq!(s["misordered"], 0, "{row}");
    }
    // The far line is seen, and labelled not a conductor.
    let far: Vec<&serde_json::Value> = rows[1]["found"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["reason"].as_str().unwrap().contains("far behind"))
        .collect();
    assert!(!far.is_empty(), "{}", rows[1]);
    assert!(far.iter().all(|f| f["label"] == "not_conductor"));

    // A capture whose truth puts conductor 0 60 px lower than it is drawn: the detection is
    // then on no true conductor (a false one) and the true one is missed; --strict fails.
    let cap = short_capture("eval-detect-moved", "table5-30");
    let truth_path = cap.join("truth.json");
    let mut truth = json(&truth_path);
    for p in truth["frames"][0]["centrelines"][0]["points_px"]
        .as_array_mut()
        .unwrap()
    {
        let v = p[1].as_f64().unwrap();
        p[1] = serde_json::json!(v + 60.0);
    }
    std::fs::write(&truth_path, serde_json::to_string(&truth).unwrap()).unwrap();
    let c = cap.to_str().unwrap();
    let o = output(&["eval", "--detect", c]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("FAIL  >= 99 % of phase conductors found"), "{t}");
    assert!(
        t.contains("FAIL  <= 1 false conductor per 20 scenes"),
        "{t}"
    );
    let t = fails(
        &["eval", "--detect", c, "--strict"],
        "target check(s) failed",
    );
    assert!(t.contains("0 of 1 (0.0 %)"), "{t}");
    fails(
        &["eval", "--detect", "--presets", "table5-31"],
        "unknown preset `table5-31`",
    );
}
