//! The page parses as HTML5 without errors, refers to nothing outside itself, shows every name
//! and value as the report has them, marks what is suspect, lost or not measurable, escapes
//! names, and never prints NaN or inf.

use super::*;
use crate::report::AlarmThresholds;
use gallop_signal::Status;
use image::Rgb;
use scraper::{Html, Selector};

/// A real `report.json`: `gallop measure` on `gallop simulate --preset lianyungang --frames
/// 100` with the three conductors tapped (see tests/fixtures/README.md).
fn fixture() -> Report {
    serde_json::from_str(include_str!("../../tests/fixtures/lianyungang-report.json"))
        .expect("the fixture is a report.json")
}

const THRESHOLDS: AlarmThresholds = AlarmThresholds {
    amplitude_m: Some(1.0),
    min_spacing_m: Some(5.0),
};

fn page(r: &Report, with_frame: bool) -> String {
    let rgb = RgbImage::from_pixel(1280, 720, Rgb([120, 140, 160]));
    let lines = vec![Some(vec![[0.0, 80.0], [1279.0, 90.0]]), None];
    render(&HtmlInputs {
        report: r,
        frame0: with_frame.then_some(Frame0 {
            rgb: &rgb,
            centrelines_px: &lines,
        }),
        laser_aim_px: Some([640.0, 360.0]),
        thresholds: &THRESHOLDS,
    })
}

/// The page parsed; an HTML5 parse error fails the test.
fn parse(html: &str) -> Html {
    let doc = Html::parse_document(html);
    assert!(doc.errors.is_empty(), "HTML parse errors: {:?}", doc.errors);
    doc
}

fn sel(s: &str) -> Selector {
    Selector::parse(s).expect("a valid selector")
}

fn text(doc: &Html, s: &str) -> Vec<String> {
    doc.select(&sel(s))
        .map(|e| e.text().collect::<String>())
        .collect()
}

/// The page without its `data:` URIs (base64 may spell anything).
fn without_data(html: &str) -> String {
    let mut out = String::new();
    let mut rest = html;
    while let Some(i) = rest.find("data:") {
        out.push_str(&rest[..i]);
        let end = rest[i..].find('"').map_or(rest.len(), |e| i + e);
        rest = &rest[end..];
    }
    out + rest
}

/// Words on the page that spell a non-finite number.
fn non_finite_words(html: &str) -> Vec<String> {
    without_data(html)
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| ["nan", "inf", "infinity"].contains(&w.to_ascii_lowercase().as_str()))
        .map(str::to_string)
        .collect()
}

#[test]
fn a_valid_self_contained_page() {
    // The parser does report errors, so an empty list below means something.
    assert!(!Html::parse_document("<p><b>x</p></i>").errors.is_empty());
    let r = fixture();
    let html = page(&r, true);
    let doc = parse(&html);
    // Nothing refers outside the page: every src/href is a data: URI or a fragment, and there
    // is no URL, stylesheet link, script or CSS import anywhere.
    for e in doc.select(&sel("*")) {
        for (name, value) in e.value().attrs() {
            if name.ends_with("href") || name == "src" {
                assert!(
                    value.starts_with("data:") || value.starts_with('#'),
                    "{name}={value:.60}"
                );
            }
        }
    }
    let plain = without_data(&html);
    for bad in [
        "http:", "https:", "<link", "<script", "@import", "url(", "//",
    ] {
        assert!(!plain.contains(bad), "{bad} on the page");
    }
    assert!(non_finite_words(&html).is_empty());
    // Frame 0 is embedded with a mark per tap, prompt and station and the laser's aim.
    assert_eq!(
        doc.select(&sel("svg.frame image[href^=\"data:image/jpeg;base64,\"]"))
            .count(),
        1
    );
    assert_eq!(
        doc.select(&sel("svg.frame g.tap")).count(),
        r.conductors.len()
    );
    assert_eq!(
        doc.select(&sel("svg.frame circle.prompt")).count(),
        r.conductors.len()
    );
    let stations = r
        .conductors
        .iter()
        .filter(|c| c.amplitude_station_px.is_some())
        .count();
    assert!(stations > 0);
    assert_eq!(doc.select(&sel("svg.frame g.station")).count(), stations);
    assert_eq!(doc.select(&sel("svg.frame g.laser")).count(), 1);
    assert_eq!(doc.select(&sel("svg.frame polyline.centreline")).count(), 1);
    // Amplitude-time, spectrum, profile, spacing-time.
    for id in ["amplitude", "spectrum", "profile", "spacing"] {
        assert_eq!(
            doc.select(&sel(&format!("section#{id} svg.chart"))).count(),
            1,
            "{id}"
        );
    }
    // The clearance is drawn on the spacing chart, the amplitude threshold on the profile.
    assert!(text(&doc, "section#spacing svg.chart text")
        .iter()
        .any(|t| t.contains("clearance 5.00 m")));
    assert!(text(&doc, "section#profile svg.chart text")
        .iter()
        .any(|t| t.contains("alarm threshold 1.00 m")));
    // Settings and version.
    let meta = text(&doc, "section#settings table.meta td").join(" ");
    assert!(
        meta.contains(&r.version) && meta.contains(&r.format),
        "{meta}"
    );
    let settings = text(&doc, "table.settings tr");
    assert!(
        settings.contains(&"pipeline.laser_conductor1".to_string()),
        "{settings:?}"
    );
}

#[test]
fn every_name_and_value_as_the_report_has_it() {
    let r = fixture();
    let doc = parse(&page(&r, true));
    assert_eq!(
        text(&doc, "table.conductors b.name"),
        r.conductors
            .iter()
            .map(|c| c.name.clone())
            .collect::<Vec<_>>(),
        "in spatial order"
    );
    let cell = |row: &str, value: &str| {
        text(&doc, &format!("tr[{row}] td[data-value=\"{value}\"]"))
            .pop()
            .unwrap_or_else(|| panic!("no {value} cell in {row}"))
    };
    let mut measured = 0;
    for c in &r.conductors {
        let row = format!("data-conductor=\"{}\"", c.name);
        let a = cell(&row, "amplitude_m");
        match (c.amplitude_m, c.amplitude_ci95_m) {
            (Some(v), Some([lo, hi])) => {
                measured += 1;
                assert!(a.starts_with(&format!("{v:.3} m")), "{a}");
                assert!(a.contains(&format!("95 %: {lo:.3} – {hi:.3} m")), "{a}");
            }
            _ => assert!(a.contains("not measurable"), "{a}"),
        }
        let f = cell(&row, "frequency_hz");
        match c.frequency_hz {
            Some(v) => assert!(f.starts_with(&format!("{v:.5} Hz")), "{f}"),
            None => assert!(f.contains("not measurable"), "{f}"),
        }
        let tap = text(&doc, &format!("tr[{row}] td")).remove(0);
        assert!(
            tap.contains(&format!(
                "tap {} snapped to ({:.1}, {:.1})",
                c.tap, c.track.prompt_px[0], c.track.prompt_px[1]
            )),
            "{tap}"
        );
    }
    assert!(measured >= 2, "the fixture measures amplitudes");
    for p in &r.pairs {
        let row = format!("data-pair=\"{}-{}\"", p.conductors[0], p.conductors[1]);
        let s = cell(&row, "min_spacing_m");
        match p.min_spacing_m {
            Some(v) => assert!(s.starts_with(&format!("{v:.3} m")), "{s}"),
            None => assert!(s.contains("not measurable"), "{s}"),
        }
    }
    for w in &r.warnings {
        assert!(text(&doc, "ul.warnings li").contains(w), "{w}");
    }
    // The pairs' basis (tap indices in `report.json`) names the conductors, as the warnings do.
    let basis = text(&doc, "table.pairs tr[data-pair=\"A-B\"] td")
        .pop()
        .unwrap();
    assert!(
        basis.starts_with("conductor A (tap 0): assumed") && basis.contains("conductor B (tap 1)"),
        "{basis}"
    );
}

#[test]
fn suspect_lost_and_unmeasurable_values_say_so() {
    let mut r = fixture();
    let (v0, v2) = (
        r.conductors[0].amplitude_m.expect("measured"),
        r.conductors[2].frequency_hz.expect("measured"),
    );
    r.conductors[0].quality.flag(
        "amplitude_m",
        Status::Suspect,
        "test_check",
        "the test says so",
    );
    let c = &mut r.conductors[1];
    c.amplitude_m = None;
    c.amplitude_ci95_m = None;
    c.track.tracked = 0;
    c.quality.flag(
        "amplitude_m",
        Status::NotMeasurable,
        "mostly_lost",
        "lost on every frame",
    );
    // A non-finite number (never in a report, by contract) still prints as words.
    r.conductors[2].frequency_hz = Some(f64::NAN);
    let html = page(&r, true);
    let doc = parse(&html);
    let row = |k: usize| format!("tr[data-conductor=\"{}\"]", r.conductors[k].name);
    let sus = text(
        &doc,
        &format!("{} td.suspect[data-value=\"amplitude_m\"]", row(0)),
    );
    assert_eq!(sus.len(), 1);
    assert!(sus[0].contains(&format!("{v0:.3} m")) && sus[0].contains("SUSPECT"));
    assert!(text(&doc, "ul.reasons li")
        .iter()
        .any(|l| l.contains("the test says so") && l.contains("test_check")));
    assert_eq!(doc.select(&sel(&format!("{}.lost", row(1)))).count(), 1);
    assert!(text(&doc, &row(1))[0].contains("LOST"));
    let nm = text(
        &doc,
        &format!("{} td.not_measurable[data-value=\"amplitude_m\"]", row(1)),
    );
    assert_eq!(nm.len(), 1);
    assert!(nm[0].contains("not measurable") && nm[0].contains("lost on every frame"));
    let f = text(&doc, &format!("{} td[data-value=\"frequency_hz\"]", row(2)));
    assert!(!f[0].contains(&format!("{v2:.5}")) && f[0].contains("not a finite number"));
    assert!(
        non_finite_words(&html).is_empty(),
        "{:?}",
        non_finite_words(&html)
    );
}

#[test]
fn a_hostile_name_shows_as_text() {
    let mut r = fixture();
    let evil = "<script>alert('x')</script>&\"";
    r.conductors[0].name = evil.into();
    r.pairs[0].conductors[0] = evil.into();
    r.warnings.push(format!("conductor {evil} was odd"));
    let html = page(&r, true);
    assert!(
        !html.contains("<script"),
        "markup from a name reached the page"
    );
    let doc = parse(&html);
    assert_eq!(text(&doc, "table.conductors b.name")[0], evil);
    assert!(text(&doc, "ul.warnings li")
        .iter()
        .any(|w| w == &format!("conductor {evil} was odd")));
    // The charts' legends (plotters escapes its text) and the frame's labels carry it too.
    assert!(text(&doc, "svg.frame text")
        .iter()
        .any(|t| t.starts_with(evil)));
    assert!(text(&doc, "section#amplitude svg.chart text")
        .iter()
        .any(|t| t.contains(evil)));
}

#[test]
fn without_a_frame_or_a_writable_path() {
    let r = fixture();
    let html = page(&r, false);
    let doc = parse(&html);
    assert!(text(&doc, "section#frame0 p.missing")[0].contains("not available"));
    assert_eq!(doc.select(&sel("svg.frame")).count(), 0);
    let dir = tempfile::tempdir().unwrap();
    let inputs = HtmlInputs {
        report: &r,
        frame0: None,
        laser_aim_px: None,
        thresholds: &AlarmThresholds::default(),
    };
    let path = dir.path().join("report.html");
    write_html(&path, &inputs).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), render(&inputs));
    let e = write_html(&dir.path().join("no/such/report.html"), &inputs).unwrap_err();
    assert!(e.to_string().contains("no/such/report.html"), "{e}");
}

#[test]
fn a_large_frame_is_scaled_down_and_the_marks_keep_its_pixels() {
    let r = fixture();
    let rgb = RgbImage::from_pixel(3840, 2160, Rgb([90, 90, 90]));
    let html = render(&HtmlInputs {
        report: &r,
        frame0: Some(Frame0 {
            rgb: &rgb,
            centrelines_px: &[],
        }),
        laser_aim_px: None,
        thresholds: &AlarmThresholds::default(),
    });
    let doc = parse(&html);
    let svg = doc.select(&sel("svg.frame")).next().expect("the frame");
    assert_eq!(svg.value().attr("viewBox"), Some("0 0 3840 2160"));
    let uri = doc
        .select(&sel("svg.frame image"))
        .next()
        .and_then(|e| e.value().attr("href"))
        .expect("an image");
    use base64::Engine;
    let jpeg = base64::engine::general_purpose::STANDARD
        .decode(uri.trim_start_matches("data:image/jpeg;base64,"))
        .expect("base64");
    // The image crate is built without a JPEG decoder: read the JPEG's frame header.
    assert_eq!(sof_size(&jpeg), (MAX_FRAME_WIDTH_PX, 900));
}

/// Width and height from a baseline JPEG's start-of-frame marker.
fn sof_size(jpeg: &[u8]) -> (u32, u32) {
    let i = jpeg
        .windows(2)
        .position(|w| w == [0xFF, 0xC0])
        .expect("an SOF0 marker");
    let be = |k: usize| u32::from(jpeg[k]) << 8 | u32::from(jpeg[k + 1]);
    (be(i + 7), be(i + 5))
}

#[test]
fn a_chart_with_nothing_measured_says_so() {
    use gallop_signal::{Quantity, Reason};
    let mut r = fixture();
    for c in &mut r.details.conductors {
        c.frequency = Quantity::not(Reason::TooFewCycles, "1.7 cycles");
        c.amplitude = Quantity::not(Reason::TooFewCycles, "1.7 cycles");
    }
    for p in &mut r.details.pairs {
        p.spacing = Quantity::not(Reason::NoCommonStations, "none shared");
    }
    let doc = parse(&page(&r, true));
    for (id, why) in [
        ("spectrum", "no conductor's frequency was measured"),
        ("profile", "no conductor's amplitude was measured"),
        ("spacing", "no pair of neighbours has a measured spacing"),
    ] {
        assert_eq!(
            doc.select(&sel(&format!("section#{id} svg"))).count(),
            0,
            "{id}"
        );
        let p = text(&doc, &format!("section#{id} p.missing"));
        assert_eq!(
            p,
            [format!("Nothing to draw: {why} (the summary says why).")],
            "{id}"
        );
    }
    // The displacement series are still there: amplitude-time is drawn.
    assert_eq!(doc.select(&sel("section#amplitude svg.chart")).count(), 1);
}
