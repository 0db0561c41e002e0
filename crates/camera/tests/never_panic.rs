//! Never-panic harness for OpenCV calibration files: YAML and XML with odd matrices, bad
//! numbers, missing or repeated entries and cut-off text go through `read_opencv`, which must
//! return a calibration or an error naming the file and the entry, and never panic.
//!
//! Deterministic: a fixed seed, a fixed number of cases, no failure files.

use gallop_camera::calibration::{parse_opencv, read_opencv};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed};

/// Cases per property; each is a few microseconds of parsing.
const CASES: u32 = 1500;

fn config() -> Config {
    Config {
        cases: CASES,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(20_261_221),
        ..Config::default()
    }
}

/// One folder for all cases (each overwrites its file), in memory (`/dev/shm`) where the
/// machine has it: on a disk busy with builds, writing the file costs far more than parsing it.
fn scratch() -> &'static tempfile::TempDir {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        tempfile::Builder::new()
            .prefix("gallop-np")
            .tempdir_in("/dev/shm")
            .or_else(|_| tempfile::tempdir())
            .unwrap()
    })
}

/// The entries a calibration file has; an error must name one of them.
const ENTRIES: [&str; 4] = [
    "camera_matrix",
    "distortion_coefficients",
    "image_width",
    "image_height",
];

/// A number as a calibration tool may write it, or something that is not one.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => (-1e4f64..1e4).prop_map(|v| format!("{v}")),
        2 => (-1e4f64..1e4).prop_map(|v| format!("{v:e}")),
        1 => Just("0.".to_string()),
        1 => Just("1.".to_string()),
        1 => Just("-0".to_string()),
        1 => prop::sample::select(vec![
            "nan", ".NaN", "inf", "-inf", ".Inf", "1e999", "-1e999", "1e-999", "abc", "1,5",
            "0x10", "1/2", "--1", "+", "e5", "\u{fffd}", "١٢", "1_000",
        ])
        .prop_map(str::to_string),
        1 => any::<f64>().prop_map(|v| format!("{v}")),
    ]
}

/// A matrix entry: `count` values and a rows/cols header that may or may not agree.
#[derive(Debug, Clone)]
struct Matrix {
    rows: String,
    cols: String,
    data: Vec<String>,
    /// Values separated by commas (YAML) or also newlines inside the brackets.
    newlines: bool,
}

fn matrix(len: std::ops::Range<usize>) -> impl Strategy<Value = Matrix> {
    (
        prop::collection::vec(token(), len),
        prop::sample::select(vec!["3", "1", "5", "0", "-1", "x", ""]),
        prop::sample::select(vec!["3", "1", "5", "0", "8", "y", ""]),
        any::<bool>(),
    )
        .prop_map(|(data, rows, cols, newlines)| Matrix {
            rows: rows.into(),
            cols: cols.into(),
            data,
            newlines,
        })
}

/// A pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1] with plausible or odd values.
fn camera_matrix() -> impl Strategy<Value = Matrix> {
    prop_oneof![
        3 => (token(), token(), token(), token()).prop_map(|(fx, cx, fy, cy)| Matrix {
            rows: "3".into(),
            cols: "3".into(),
            data: [fx.as_str(), "0.", cx.as_str(), "0.", fy.as_str(), cy.as_str(), "0.", "0.", "1."]
                .map(str::to_string)
                .to_vec(),
            newlines: false,
        }),
        1 => matrix(0usize..14),
    ]
}

/// One entry of the file, or a stray line.
#[derive(Debug, Clone)]
enum Entry {
    Matrix(&'static str, Matrix),
    Scalar(&'static str, String),
    Junk(String),
}

fn entries() -> impl Strategy<Value = Vec<Entry>> {
    let entry = prop_oneof![
        3 => camera_matrix().prop_map(|m| Entry::Matrix("camera_matrix", m)),
        3 => matrix(0usize..10).prop_map(|m| Entry::Matrix("distortion_coefficients", m)),
        2 => token().prop_map(|t| Entry::Scalar("image_width", t)),
        2 => token().prop_map(|t| Entry::Scalar("image_height", t)),
        1 => prop::sample::select(vec![
            "image_width", "camera_matrix", "distortion_coefficients", "data",
        ])
        .prop_map(|k| Entry::Scalar(k, String::new())),
        1 => "[ -~]{0,30}".prop_map(Entry::Junk),
        1 => prop::sample::select(vec![
            "<camera_matrix>", "</data>", "data: [", "]", "<data>", "camera_matrix:",
            "<camera_matrix type_id=\"opencv-matrix\"><data>1 0 2", "<!-- x -->", "\t",
        ])
        .prop_map(|s| Entry::Junk(s.to_string())),
    ];
    prop::collection::vec(entry, 0..7)
}

fn yaml(entries: &[Entry]) -> String {
    let mut out = String::from("%YAML:1.0\n---\n");
    for e in entries {
        match e {
            Entry::Matrix(key, m) => {
                let sep = if m.newlines { ",\n      " } else { ", " };
                out += &format!(
                    "{key}: !!opencv-matrix\n   rows: {}\n   cols: {}\n   dt: d\n   data: [ {} ]\n",
                    m.rows,
                    m.cols,
                    m.data.join(sep)
                );
            }
            Entry::Scalar(key, v) => out += &format!("{key}: {v}\n"),
            Entry::Junk(s) => out += &format!("{s}\n"),
        }
    }
    out
}

fn xml(entries: &[Entry]) -> String {
    let mut out = String::from("<?xml version=\"1.0\"?>\n<opencv_storage>\n");
    for e in entries {
        match e {
            Entry::Matrix(key, m) => {
                let sep = if m.newlines { "\n    " } else { " " };
                out += &format!(
                    "<{key} type_id=\"opencv-matrix\">\n  <rows>{}</rows>\n  <cols>{}</cols>\n  <dt>d</dt>\n  <data>\n    {}</data></{key}>\n",
                    m.rows,
                    m.cols,
                    m.data.join(sep)
                );
            }
            Entry::Scalar(key, v) => out += &format!("<{key}>{v}</{key}>\n"),
            Entry::Junk(s) => out += &format!("{s}\n"),
        }
    }
    out + "</opencv_storage>\n"
}

/// How the text is damaged after it is built.
#[derive(Debug, Clone)]
enum Damage {
    None,
    /// Cut at a fraction of its length (at a character boundary).
    Cut(f64),
    /// A byte-order mark first, and CRLF line ends.
    BomCrlf,
    /// Bytes that are not UTF-8 at a fraction of its length.
    NotUtf8(f64),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        6 => Just(Damage::None),
        2 => (0.0f64..1.0).prop_map(Damage::Cut),
        1 => Just(Damage::BomCrlf),
        1 => (0.0f64..1.0).prop_map(Damage::NotUtf8),
    ]
}

fn at_boundary(text: &str, frac: f64) -> usize {
    let mut i = ((text.len() as f64) * frac) as usize;
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply(text: String, damage: &Damage) -> Vec<u8> {
    match damage {
        Damage::None => text.into_bytes(),
        Damage::Cut(f) => text.as_bytes()[..at_boundary(&text, *f)].to_vec(),
        Damage::BomCrlf => format!("\u{feff}{}", text.replace('\n', "\r\n")).into_bytes(),
        Damage::NotUtf8(f) => {
            let i = at_boundary(&text, *f);
            let mut b = text.as_bytes()[..i].to_vec();
            b.extend_from_slice(&[0xff, 0xfe, 0x80]);
            b.extend_from_slice(&text.as_bytes()[i..]);
            b
        }
    }
}

proptest! {
    #![proptest_config(config())]

    /// A file that reads gives usable intrinsics; one that does not names the file and the
    /// entry at fault (or says it is not text).
    #[test]
    fn calibration_files_read_or_say_why(
        entries in entries(),
        as_xml in any::<bool>(),
        damage in damage(),
    ) {
        let text = if as_xml { xml(&entries) } else { yaml(&entries) };
        let bytes = apply(text, &damage);
        let path = scratch().path().join(if as_xml { "calib.xml" } else { "calib.yml" });
        std::fs::write(&path, &bytes).unwrap();
        match read_opencv(&path) {
            Ok(cal) => {
                let k = cal.intrinsics;
                prop_assert!(k.fx > 0.0 && k.fy > 0.0, "{k:?}");
                for v in [k.fx, k.fy, k.cx, k.cy, k.distortion.k1, k.distortion.k2,
                          k.distortion.p1, k.distortion.p2, k.distortion.k3] {
                    prop_assert!(v.is_finite(), "{k:?}");
                }
            }
            Err(e) => {
                let msg = e.to_string();
                let name = path.display().to_string();
                prop_assert!(msg.starts_with(&name), "does not name the file: {msg}");
                let names_entry = ENTRIES.iter().any(|k| msg.contains(k));
                let not_text = std::str::from_utf8(&bytes).is_err();
                prop_assert!(names_entry || not_text, "names no entry: {msg}");
                prop_assert!(msg.len() < 400, "too long: {msg}");
            }
        }
    }

    /// Arbitrary text, not shaped like a calibration file at all, never panics the parser.
    #[test]
    fn any_text_parses_or_fails(text in "(?s).{0,300}") {
        let _ = parse_opencv(&text);
        let xmlish = format!("<camera_matrix>{text}<data>{text}</data></camera_matrix>");
        let _ = parse_opencv(&xmlish);
    }
}
