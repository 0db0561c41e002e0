//! `gallop measure` writes report.html beside report.json: a page that parses as HTML5, refers
//! to nothing outside itself, and shows each conductor's name and values as report.json and
//! the terminal summary have them, a hostile name as text.

use scraper::{Html, Selector};
use std::path::Path;
use std::process::Command;

fn sel(s: &str) -> Selector {
    Selector::parse(s).expect("a valid selector")
}

fn texts(doc: &Html, s: &str) -> Vec<String> {
    doc.select(&sel(s))
        .map(|e| e.text().collect::<String>())
        .collect()
}

fn gallop(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(args)
        .output()
        .expect("the gallop binary runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        !text.contains("panicked"),
        "gallop {args:?} panicked:\n{text}"
    );
    (o.status.code(), text)
}

const EVIL: &str = "<script>alert(1)</script>";

#[test]
fn measure_writes_report_html_that_matches_report_json() {
    let root = tempfile::tempdir().unwrap();
    let cap = root.path().join("cap");
    let c = cap.to_str().unwrap();
    // 12 s (3.6 cycles at 0.3 Hz) at 640x360: a few seconds to simulate and measure.
    let (code, t) = gallop(&[
        "simulate",
        "--preset",
        "lianyungang",
        "--out",
        c,
        "--frames",
        "300",
        "--no-masks",
        "--grey",
        "--set",
        "camera.width_px=640",
        "--set",
        "camera.height_px=360",
        "--set",
        "camera.pixel_um=11.72",
    ]);
    assert_eq!(code, Some(0), "{t}");
    let out = root.path().join("m");
    let o = out.to_str().unwrap();
    let names = format!("{EVIL},L2,L3");
    let (code, summary) = gallop(&[
        "measure",
        c,
        "--click",
        "320,36",
        "--click",
        "320,174",
        "--click",
        "320,332",
        "--laser-conductor",
        "1",
        "--names",
        &names,
        "--alarm-spacing-m",
        "9.7",
        "--overlay-every",
        "0",
        "--out",
        o,
    ]);
    assert!(matches!(code, Some(0..=4)), "{summary}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        !html.contains("<script"),
        "a name's markup reached the page"
    );
    let doc = Html::parse_document(&html);
    assert!(doc.errors.is_empty(), "{:?}", doc.errors);
    for e in doc.select(&sel("[src], [href]")) {
        for a in ["src", "href"] {
            if let Some(v) = e.value().attr(a) {
                assert!(v.starts_with("data:") || v.starts_with('#'), "{a}={v:.60}");
            }
        }
    }
    assert!(!html.contains("http:") && !html.contains("https:") && !html.contains("<link"));

    let conductors = report["conductors"].as_array().unwrap();
    let shown: Vec<String> = texts(&doc, "table.conductors b.name");
    let want: Vec<&str> = conductors
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(shown, want);
    assert!(want.contains(&EVIL));
    let mut measured = 0;
    for c in conductors {
        let name = c["name"].as_str().unwrap();
        let row = doc
            .select(&sel("table.conductors tr[data-conductor]"))
            .find(|r| r.value().attr("data-conductor") == Some(name))
            .unwrap_or_else(|| panic!("no row for {name}"));
        let cell = |v: &str| {
            row.select(&sel(&format!("td[data-value=\"{v}\"]")))
                .next()
                .map(|e| e.text().collect::<String>())
                .unwrap_or_else(|| panic!("no {v} of {name}"))
        };
        let a = cell("amplitude_m");
        match c["amplitude_m"].as_f64() {
            Some(v) => {
                measured += 1;
                let ci = c["amplitude_ci95_m"].as_array().unwrap();
                let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
                // As the terminal prints it, and as the page does.
                assert!(
                    summary.contains(&format!("amplitude {v:.3} m [95 %: {lo:.3}, {hi:.3}]")),
                    "{summary}"
                );
                assert!(a.starts_with(&format!("{v:.3} m")), "{a}");
                assert!(a.contains(&format!("{lo:.3} – {hi:.3} m")), "{a}");
                let suspect = c["quality"]["values"]["amplitude_m"] == "suspect";
                assert_eq!(a.contains("SUSPECT"), suspect, "{a}");
            }
            None => assert!(a.contains("not measurable"), "{a}"),
        }
        let f = cell("frequency_hz");
        match c["frequency_hz"].as_f64() {
            Some(v) => {
                assert!(
                    summary.contains(&format!("frequency {v:.5} Hz")),
                    "{summary}"
                );
                assert!(f.starts_with(&format!("{v:.5} Hz")), "{f}");
            }
            None => assert!(f.contains("not measurable"), "{f}"),
        }
    }
    assert!(measured > 0, "the clip measures an amplitude:\n{summary}");
    for p in report["pairs"].as_array().unwrap() {
        let key = format!(
            "{}-{}",
            p["conductors"][0].as_str().unwrap(),
            p["conductors"][1].as_str().unwrap()
        );
        let row = doc
            .select(&sel("table.pairs tr[data-pair]"))
            .find(|r| r.value().attr("data-pair") == Some(key.as_str()))
            .unwrap_or_else(|| panic!("no row for pair {key}"));
        let s: String = row
            .select(&sel("td[data-value=\"min_spacing_m\"]"))
            .next()
            .unwrap()
            .text()
            .collect();
        match p["min_spacing_m"].as_f64() {
            Some(v) => assert!(s.starts_with(&format!("{v:.3} m")), "{s}"),
            None => assert!(s.contains("not measurable"), "{s}"),
        }
    }
    // The annotated frame 0 (a mark per tap, the laser's aim) and the four charts.
    assert_eq!(
        doc.select(&sel("svg.frame image[href^=\"data:image/jpeg;base64,\"]"))
            .count(),
        1
    );
    assert_eq!(doc.select(&sel("svg.frame g.tap")).count(), 3);
    assert_eq!(doc.select(&sel("svg.frame g.laser")).count(), 1);
    assert_eq!(doc.select(&sel("svg.frame polyline.centreline")).count(), 3);
    for id in ["amplitude", "spectrum", "profile", "spacing"] {
        let n = doc.select(&sel(&format!("section#{id} svg.chart"))).count();
        assert_eq!(n, 1, "{id}");
    }
    keep_for_review(&out.join("report.html"));

    // --no-html: none written.
    let (_, t) = gallop(&[
        "measure",
        c,
        "--click",
        "320,36",
        "--click",
        "320,174",
        "--click",
        "320,332",
        "--laser-conductor",
        "1",
        "--overlay-every",
        "0",
        "--no-html",
        "--force",
        "--out",
        o,
    ]);
    assert!(out.join("report.json").is_file(), "{t}");
    assert!(!out.join("report.html").exists());
}

/// Copies the page under target/ for a person to open.
fn keep_for_review(page: &Path) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-html");
    if std::fs::create_dir_all(&dir).is_ok() {
        let _ = std::fs::copy(page, dir.join("report.html"));
    }
}
