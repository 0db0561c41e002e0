//! Never-panic harness for the capture readers: mutated `capture.json`, `sensors.csv`, frames
//! and videos go through `Capture::open` and every frame is decoded. Each case must end in a
//! capture that reads fully or in an error that names the file, and the field or column where
//! there is one; a panic or an abort fails the test with the smallest input that caused it.
//!
//! Deterministic: a fixed seed, a fixed number of cases per property, no failure files. The
//! images are 32x24 so a case costs about a millisecond (the video cases, which start ffprobe
//! and ffmpeg, tens of milliseconds: there are few of them).

use gallop_capture::{names, Capture};
use image::{DynamicImage, ImageBuffer, ImageFormat, Luma, LumaA, Rgb, Rgba};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed};
use serde_json::{json, Value};
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const W: u32 = 32;
const H: u32 = 24;
const FRAMES: usize = 3;

fn config(cases: u32) -> Config {
    Config {
        cases,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(20_261_220),
        ..Config::default()
    }
}

// ---------------------------------------------------------------- the clean capture

fn base_meta() -> Value {
    json!({
        "format": "gallop-capture/1",
        "fps": 25.0,
        "camera": {
            "width": W, "height": H, "fx": 400.0, "fy": 400.0, "cx": 15.5, "cy": 11.5,
            "distortion": [0.0, 0.0, 0.0, 0.0, 0.0]
        },
        "span_azimuth_deg": 112.0
    })
}

/// The sensor log as a table: header and rows of cells.
fn base_sensors() -> (Vec<String>, Vec<Vec<String>>) {
    let header = ["t_s", "range_m", "pitch_deg", "yaw_deg"]
        .map(String::from)
        .to_vec();
    let rows = (0..6)
        .map(|i| {
            let t = i as f64 * 0.04;
            let range = if i % 2 == 0 {
                format!("{}", 100.0 + t)
            } else {
                String::new()
            };
            vec![
                format!("{t}"),
                range,
                format!("{}", 30.0 + t),
                "12.5".into(),
            ]
        })
        .collect();
    (header, rows)
}

fn csv_text(header: &[String], rows: &[Vec<String>]) -> String {
    let mut out = header.join(",") + "\n";
    for r in rows {
        out += &(r.join(",") + "\n");
    }
    out
}

fn png(img: DynamicImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png).unwrap();
    out.into_inner()
}

fn good_png(k: usize) -> Vec<u8> {
    png(DynamicImage::ImageRgb8(ImageBuffer::from_fn(
        W,
        H,
        |x, y| Rgb([(x * 8) as u8, (y * 10) as u8, (k * 60) as u8]),
    )))
}

/// Writes a capture folder: capture.json and sensors.csv as bytes, and frame files by name.
fn write_capture(
    dir: &Path,
    meta: &[u8],
    sensors: &[u8],
    frames: &[(String, FrameBytes)],
) -> PathBuf {
    let cap = dir.join("cap");
    std::fs::create_dir_all(cap.join(names::FRAMES)).unwrap();
    std::fs::write(cap.join(names::META), meta).unwrap();
    std::fs::write(cap.join(names::SENSORS), sensors).unwrap();
    for (name, f) in frames {
        let p = cap.join(names::FRAMES).join(name);
        match f {
            FrameBytes::File(b) => std::fs::write(p, b).unwrap(),
            FrameBytes::Folder => std::fs::create_dir_all(p).unwrap(),
        }
    }
    cap
}

fn good_frames() -> Vec<(String, FrameBytes)> {
    (0..FRAMES)
        .map(|k| (format!("{k:06}.png"), FrameBytes::File(good_png(k))))
        .collect()
}

/// Opens the capture and decodes every frame: the number of frames, or the error's text.
fn read_all(dir: &Path) -> Result<usize, String> {
    let cap = Capture::open(dir).map_err(|e| e.to_string())?;
    let mut n = 0;
    for f in cap.frames().map_err(|e| e.to_string())? {
        let f = f.map_err(|e| e.to_string())?;
        assert_eq!(
            (f.width(), f.height()),
            (W, H),
            "a frame of the wrong size got through"
        );
        assert_eq!(f.luma().len(), (W * H) as usize);
        n += 1;
    }
    if let Some(count) = cap.frame_count() {
        assert_eq!(count, n, "frame_count() disagrees with the frames decoded");
    }
    Ok(n)
}

// ---------------------------------------------------------------- capture.json

/// A JSON value a hand-edited or foreign file may hold.
fn json_value() -> impl Strategy<Value = Value> {
    let special = prop::sample::select(vec![
        json!(0),
        json!(-0.0),
        json!(-1),
        json!(1),
        json!(15),
        json!(16),
        json!(16384),
        json!(16385),
        json!(W),
        json!(H),
        json!(25),
        json!(1000),
        json!(1000.0001),
        json!(0.5),
        json!(31.5),
        json!(1e9),
        json!(1_000_000_000u64),
        json!(4_294_967_296u64),
        json!(u64::MAX),
        json!(i64::MIN),
        json!(1e308),
        json!(-1e308),
        json!(1e-300),
        json!("25"),
        json!(""),
        json!("NaN"),
        json!("x".repeat(500)),
        Value::Null,
        json!(true),
        json!([]),
        json!([1, 2, 3, 4, 5]),
        json!([0, 0, "x", 0, 0]),
        json!([1e308, -1e308, 0, 0, 0]),
        json!({}),
        json!({"width": 32}),
    ]);
    prop_oneof![
        4 => special,
        2 => any::<i64>().prop_map(Value::from),
        2 => any::<f64>()
            .prop_filter("JSON numbers are finite", |v| v.is_finite())
            .prop_map(Value::from),
        1 => "[a-z0-9 .]{0,12}".prop_map(Value::from),
    ]
}

/// Where a mutation lands in capture.json, and what an error about it must name.
const FIELDS: [(&str, &str); 14] = [
    ("format", "format"),
    ("fps", "fps"),
    ("camera", "camera"),
    ("camera.width", "camera.width"),
    ("camera.height", "camera.height"),
    ("camera.fx", "camera.fx"),
    ("camera.fy", "camera.fy"),
    ("camera.cx", "camera.cx"),
    ("camera.cy", "camera.cy"),
    ("camera.distortion", "camera.distortion"),
    ("camera.distortion.2", "camera.distortion"),
    ("span_azimuth_deg", "span_azimuth_deg"),
    ("camera.lens", "camera.lens"),
    ("site", ""),
];

#[derive(Debug, Clone)]
enum MetaEdit {
    Remove(usize),
    Set(usize, Value),
}

/// Damage done to a file's text after it is written out.
#[derive(Debug, Clone)]
enum TextDamage {
    None,
    /// Cut at a fraction of its length.
    Cut(f64),
    /// A byte-order mark first and CRLF line ends (a Windows editor's save).
    BomCrlf,
    /// Bytes that are not UTF-8 at a fraction of its length.
    NotUtf8(f64),
    /// The text replaced.
    Replace(&'static str, &'static str),
    /// Nothing at all.
    Empty,
}

fn text_damage(
    replacements: Vec<(&'static str, &'static str)>,
) -> impl Strategy<Value = TextDamage> {
    prop_oneof![
        8 => Just(TextDamage::None),
        2 => (0.0f64..1.0).prop_map(TextDamage::Cut),
        1 => Just(TextDamage::BomCrlf),
        1 => (0.0f64..1.0).prop_map(TextDamage::NotUtf8),
        2 => prop::sample::select(replacements).prop_map(|(a, b)| TextDamage::Replace(a, b)),
        1 => Just(TextDamage::Empty),
    ]
}

fn at_boundary(text: &str, frac: f64) -> usize {
    let mut i = ((text.len() as f64) * frac) as usize;
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn damage(text: String, d: &TextDamage) -> Vec<u8> {
    match d {
        TextDamage::None => text.into_bytes(),
        TextDamage::Cut(f) => text.as_bytes()[..at_boundary(&text, *f)].to_vec(),
        TextDamage::BomCrlf => format!("\u{feff}{}", text.replace('\n', "\r\n")).into_bytes(),
        TextDamage::NotUtf8(f) => {
            let i = at_boundary(&text, *f);
            let mut b = text.as_bytes()[..i].to_vec();
            b.extend_from_slice(&[0xe9, 0xff, 0x80]);
            b.extend_from_slice(&text.as_bytes()[i..]);
            b
        }
        TextDamage::Replace(a, b) => text.replacen(a, b, 1).into_bytes(),
        TextDamage::Empty => Vec::new(),
    }
}

/// Sets (or with `None` removes) the value at a dotted path; a path through a value that is
/// no longer an object or array (an earlier edit replaced it) is left alone.
fn set_path(v: &mut Value, path: &str, new: Option<Value>) {
    let parts: Vec<&str> = path.split('.').collect();
    let mut cur = v;
    for p in &parts[..parts.len() - 1] {
        let next = match p.parse::<usize>() {
            Ok(i) => cur.get_mut(i),
            Err(_) => cur.get_mut(*p),
        };
        match next {
            Some(n) => cur = n,
            None => return,
        }
    }
    let last = parts[parts.len() - 1];
    match (last.parse::<usize>(), cur) {
        (Ok(i), Value::Array(a)) if i < a.len() => match new {
            Some(n) => a[i] = n,
            None => {
                a.remove(i);
            }
        },
        (Err(_), Value::Object(o)) => match new {
            Some(n) => {
                o.insert(last.to_string(), n);
            }
            None => {
                o.remove(last);
            }
        },
        _ => {}
    }
}

/// A folder for one case: in memory (`/dev/shm`) where the machine has it, since a case
/// writes and removes a dozen files and on a disk busy with builds that costs ten times the
/// reading; the system's temporary folder otherwise.
fn scratch() -> tempfile::TempDir {
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        if let Ok(dir) = tempfile::Builder::new().prefix("gallop-np").tempdir_in(shm) {
            return dir;
        }
    }
    tempfile::tempdir().unwrap()
}

proptest! {
    #![proptest_config(config(3000))]

    /// capture.json with fields removed, retyped or set to huge, negative, fractional and
    /// out-of-range values, and its text cut, re-encoded or made invalid JSON.
    #[test]
    fn capture_json_reads_or_names_the_field(
        edits in prop::collection::vec(
            prop_oneof![
                1 => (0..FIELDS.len()).prop_map(MetaEdit::Remove),
                4 => (0..FIELDS.len(), json_value()).prop_map(|(f, v)| MetaEdit::Set(f, v)),
            ],
            0..3,
        ),
        text in text_damage(vec![
            ("25.0", "NaN"), ("25.0", "Infinity"), ("25.0", "1e999"), ("400.0", "-inf"),
            ("\"fps\"", "\"FPS\""), ("\"camera\"", "\"Camera\""), ("{", "["), ("112.0", "112,0"),
            ("gallop-capture/1", "gallop-capture/2"), (":", ""),
        ]),
    ) {
        let mut meta = base_meta();
        let mut touched = Vec::new();
        for e in &edits {
            match e {
                MetaEdit::Remove(f) => { set_path(&mut meta, FIELDS[*f].0, None); touched.push(*f) }
                MetaEdit::Set(f, v) => { set_path(&mut meta, FIELDS[*f].0, Some(v.clone())); touched.push(*f) }
            }
        }
        let bytes = damage(serde_json::to_string_pretty(&meta).unwrap(), &text);
        let (header, rows) = base_sensors();
        let dir = scratch();
        let cap = write_capture(dir.path(), &bytes, csv_text(&header, &rows).as_bytes(), &good_frames());
        if let Err(msg) = read_all(&cap) {
            let names_file = msg.contains("capture.json") || msg.contains("000000.png");
            prop_assert!(names_file, "names no file: {msg}");
            prop_assert!(msg.len() < 400, "too long: {msg}");
            if matches!(text, TextDamage::None) {
                // With the text intact the error is about one of the fields edited.
                let named = touched.iter().any(|&f| {
                    let field = FIELDS[f].1;
                    // An edit of `camera` itself may leave any of its fields wrong.
                    !field.is_empty() && msg.contains(field)
                        || field == "camera" && msg.contains("camera.")
                });
                prop_assert!(named, "names no edited field ({touched:?}): {msg}");
            }
        }
    }
}

// ---------------------------------------------------------------- sensors.csv

/// A cell a sensor log or a hand edit may hold.
fn cell() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-200.0f64..200.0).prop_map(|v| format!("{v}")),
        3 => prop::sample::select(vec![
            "", " ", "NaN", "nan", "inf", "-inf", "1e400", "abc", "0", "-0", "-5", "95", "-90",
            "1e9", "1734700000.04", "1734700000040", "100m", "30°", "\"5\"", "\"1,5\"", "0x10",
            "1_0", "١٢", "\u{feff}3",
        ])
        .prop_map(String::from),
        1 => any::<f64>().prop_map(|v| format!("{v}")),
    ]
}

#[derive(Debug, Clone)]
enum CsvEdit {
    Cell(usize, usize, String),
    DropCell(usize),
    SwapRows(usize, usize),
    DuplicateRow(usize),
    DeleteRow(usize),
    DeleteAllRows,
    DeleteColumn(usize),
    RenameColumn(usize, &'static str),
    ExtraColumn,
    BlankLine(usize),
    /// Absolute Unix time instead of time from the first frame.
    EpochTimes,
    /// Milliseconds instead of seconds.
    MillisecondTimes,
}

fn csv_edit() -> impl Strategy<Value = CsvEdit> {
    prop_oneof![
        6 => (0usize..8, 0usize..5, cell()).prop_map(|(r, c, v)| CsvEdit::Cell(r, c, v)),
        1 => (0usize..8).prop_map(CsvEdit::DropCell),
        1 => (0usize..8, 0usize..8).prop_map(|(a, b)| CsvEdit::SwapRows(a, b)),
        1 => (0usize..8).prop_map(CsvEdit::DuplicateRow),
        1 => (0usize..8).prop_map(CsvEdit::DeleteRow),
        1 => Just(CsvEdit::DeleteAllRows),
        1 => (0usize..4).prop_map(CsvEdit::DeleteColumn),
        1 => (0usize..4, prop::sample::select(vec![
            "range_mm", "range (m)", "T_S", " t_s ", "pitch_rad", "yaw", "", "t_s",
        ])).prop_map(|(c, n)| CsvEdit::RenameColumn(c, n)),
        1 => Just(CsvEdit::ExtraColumn),
        1 => (0usize..8).prop_map(CsvEdit::BlankLine),
        1 => Just(CsvEdit::EpochTimes),
        1 => Just(CsvEdit::MillisecondTimes),
    ]
}

fn edit_csv(header: &mut Vec<String>, rows: &mut Vec<Vec<String>>, e: &CsvEdit) {
    let n = rows.len();
    match e {
        CsvEdit::Cell(r, c, v) if n > 0 => {
            let row = &mut rows[r % n];
            if !row.is_empty() {
                let k = c % row.len();
                row[k] = v.clone();
            }
        }
        CsvEdit::DropCell(r) if n > 0 => {
            rows[r % n].pop();
        }
        CsvEdit::SwapRows(a, b) if n > 0 => rows.swap(a % n, b % n),
        CsvEdit::DuplicateRow(r) if n > 0 => {
            let row = rows[r % n].clone();
            rows.insert(r % n, row);
        }
        CsvEdit::DeleteRow(r) if n > 0 => {
            rows.remove(r % n);
        }
        CsvEdit::DeleteAllRows => rows.clear(),
        CsvEdit::DeleteColumn(c) if !header.is_empty() => {
            let k = c % header.len();
            header.remove(k);
            for r in rows.iter_mut() {
                if k < r.len() {
                    r.remove(k);
                }
            }
        }
        CsvEdit::RenameColumn(c, name) if !header.is_empty() => {
            let k = c % header.len();
            header[k] = name.to_string();
        }
        CsvEdit::ExtraColumn => {
            header.push("laser_status".into());
            for r in rows.iter_mut() {
                r.push("ok".into());
            }
        }
        CsvEdit::BlankLine(r) => {
            let at = r % (n + 1);
            rows.insert(at, Vec::new());
        }
        CsvEdit::EpochTimes | CsvEdit::MillisecondTimes => {
            for r in rows.iter_mut() {
                if let Some(t) = r
                    .first_mut()
                    .and_then(|c| c.parse::<f64>().ok().map(|v| (c, v)))
                {
                    let (c, v) = t;
                    *c = match e {
                        CsvEdit::EpochTimes => format!("{}", 1_734_700_000.0 + v),
                        _ => format!("{}", v * 1000.0),
                    };
                }
            }
        }
        _ => {}
    }
}

/// The names an error about sensors.csv may point at.
const CSV_POINTERS: [&str; 8] = [
    "t_s",
    "range_m",
    "pitch_deg",
    "yaw_deg",
    "header",
    "row",
    "UTF-8",
    "column",
];

proptest! {
    #![proptest_config(config(3000))]

    /// sensors.csv with cells changed to text, units, NaN, epoch times, rows swapped, dropped
    /// or duplicated, columns renamed or removed, and the text cut or re-encoded.
    #[test]
    fn sensors_csv_reads_or_names_the_column(
        edits in prop::collection::vec(csv_edit(), 0..4),
        text in text_damage(vec![
            ("t_s", "\"t_s"), (",", ";"), (",", "\t"), ("\n", "\r"), ("range_m", "range_m,range_m"),
            ("0.04", "0,04"), ("12.5", "12.5\"x\""),
        ]),
    ) {
        let (mut header, mut rows) = base_sensors();
        for e in &edits {
            edit_csv(&mut header, &mut rows, e);
        }
        let bytes = damage(csv_text(&header, &rows), &text);
        let dir = scratch();
        let meta = serde_json::to_vec(&base_meta()).unwrap();
        let cap = write_capture(dir.path(), &meta, &bytes, &good_frames());
        match read_all(&cap) {
            Ok(_) => {
                let s = Capture::open(&cap).unwrap().sensors;
                for track in [&s.range_m, &s.pitch_deg, &s.yaw_deg] {
                    prop_assert!(!track.t_s.is_empty());
                    prop_assert!(track.t_s.windows(2).all(|w| w[0] < w[1]), "{track:?}");
                    prop_assert!(track.value.iter().chain(&track.t_s).all(|v| v.is_finite()));
                    prop_assert!(track.t_s.iter().all(|t| t.abs() < 1e8), "Unix time got through: {track:?}");
                }
                prop_assert!(s.range_m.value.iter().all(|&r| r > 0.0));
                prop_assert!(s.pitch_deg.value.iter().all(|p| p.abs() <= 90.0));
                for t in [-1.0, 0.0, 0.05, 1e6, f64::NAN] {
                    let _ = s.at(t);
                }
            }
            Err(msg) => {
                prop_assert!(msg.contains("sensors.csv"), "names no file: {msg}");
                prop_assert!(
                    CSV_POINTERS.iter().any(|p| msg.contains(p)),
                    "names no column, row or header: {msg}"
                );
                prop_assert!(msg.len() < 400, "too long: {msg}");
                if edits.iter().any(|e| matches!(e, CsvEdit::EpochTimes))
                    && msg.contains("t_s = 17347")
                {
                    prop_assert!(msg.contains("Unix time"), "{msg}");
                }
            }
        }
    }
}

// ---------------------------------------------------------------- frames

#[derive(Debug, Clone)]
enum FrameBytes {
    File(Vec<u8>),
    Folder,
}

/// What one frame file is turned into.
#[derive(Debug, Clone)]
enum FrameKind {
    Good,
    Grey8,
    Grey16,
    GreyAlpha8,
    Rgba8,
    Rgb16,
    Rgba16,
    Size(u32, u32),
    /// The PNG cut at a fraction of its length.
    Truncated(f64),
    Empty,
    Garbage(Vec<u8>),
    /// A valid PNG whose header claims another size (an allocation bomb when trusted).
    Header(u32, u32),
    /// A byte of the PNG flipped (CRC and zlib errors).
    Flip(f64, u8),
    Folder,
}

fn frame_kind() -> impl Strategy<Value = FrameKind> {
    prop_oneof![
        6 => Just(FrameKind::Good),
        1 => Just(FrameKind::Grey8),
        1 => Just(FrameKind::Grey16),
        1 => Just(FrameKind::GreyAlpha8),
        1 => Just(FrameKind::Rgba8),
        1 => Just(FrameKind::Rgb16),
        1 => Just(FrameKind::Rgba16),
        2 => (1u32..48, 1u32..40).prop_map(|(w, h)| FrameKind::Size(w, h)),
        2 => (0.0f64..1.0).prop_map(FrameKind::Truncated),
        1 => Just(FrameKind::Empty),
        1 => prop::collection::vec(any::<u8>(), 0..64).prop_map(FrameKind::Garbage),
        2 => prop::sample::select(vec![
            (0, 0), (1, 1), (W, 0), (100_000, 100_000), (u32::MAX, u32::MAX), (0x7fff_ffff, 1),
            (W, H + 1), (H, W),
        ])
        .prop_map(|(w, h)| FrameKind::Header(w, h)),
        2 => (0.0f64..1.0, 1u8..=255).prop_map(|(f, x)| FrameKind::Flip(f, x)),
        1 => Just(FrameKind::Folder),
    ]
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn frame_bytes(k: usize, kind: &FrameKind) -> FrameBytes {
    let rgb = || ImageBuffer::from_fn(W, H, |x, y| Rgb([(x * 8) as u8, (y * 10) as u8, k as u8]));
    let b = match kind {
        FrameKind::Good => good_png(k),
        FrameKind::Grey8 => png(DynamicImage::ImageLuma8(ImageBuffer::from_fn(
            W,
            H,
            |x, _| Luma([x as u8]),
        ))),
        FrameKind::Grey16 => png(DynamicImage::ImageLuma16(ImageBuffer::from_fn(
            W,
            H,
            |x, _| Luma([x as u16 * 2000]),
        ))),
        FrameKind::GreyAlpha8 => png(DynamicImage::ImageLumaA8(ImageBuffer::from_fn(
            W,
            H,
            |x, _| LumaA([x as u8, 128]),
        ))),
        FrameKind::Rgba8 => png(DynamicImage::ImageRgba8(ImageBuffer::from_fn(
            W,
            H,
            |x, y| Rgba([x as u8, y as u8, 0, 200]),
        ))),
        FrameKind::Rgb16 => png(DynamicImage::ImageRgb16(
            DynamicImage::ImageRgb8(rgb()).into_rgb16(),
        )),
        FrameKind::Rgba16 => png(DynamicImage::ImageRgba16(
            DynamicImage::ImageRgb8(rgb()).into_rgba16(),
        )),
        FrameKind::Size(w, h) => png(DynamicImage::ImageRgb8(ImageBuffer::from_pixel(
            *w,
            *h,
            Rgb([9, 9, 9]),
        ))),
        FrameKind::Truncated(f) => {
            let b = good_png(k);
            b[..(b.len() as f64 * f) as usize].to_vec()
        }
        FrameKind::Empty => Vec::new(),
        FrameKind::Garbage(g) => g.clone(),
        FrameKind::Header(w, h) => {
            let mut b = good_png(k);
            b[16..20].copy_from_slice(&w.to_be_bytes());
            b[20..24].copy_from_slice(&h.to_be_bytes());
            let crc = crc32(&b[12..29]);
            b[29..33].copy_from_slice(&crc.to_be_bytes());
            b
        }
        FrameKind::Flip(f, x) => {
            let mut b = good_png(k);
            let i = ((b.len() - 1) as f64 * f) as usize;
            b[i] ^= x;
            b
        }
        FrameKind::Folder => return FrameBytes::Folder,
    };
    FrameBytes::File(b)
}

/// What is done to the frames folder's names.
#[derive(Debug, Clone)]
enum NameEdit {
    None,
    /// A frame removed (a hole).
    Remove(usize),
    /// A second file for a frame number, under another spelling.
    Duplicate(usize, &'static str),
    /// A file whose name is not a frame number.
    Stray(&'static str),
    /// No frames at all.
    RemoveAll,
}

fn name_edit() -> impl Strategy<Value = NameEdit> {
    prop_oneof![
        6 => Just(NameEdit::None),
        1 => (0..FRAMES).prop_map(NameEdit::Remove),
        2 => (0..FRAMES, prop::sample::select(vec!["{}.png", "{:04}.png", "+{}.png", "{:08}.png"]))
            .prop_map(|(k, f)| NameEdit::Duplicate(k, f)),
        2 => prop::sample::select(vec![
            "frame1.png", ".png", "-1.png", "1.5.png", "99999999999999999999999.png", "notes.txt",
            "000003.PNG", "._000001.png", "000003.png",
        ])
        .prop_map(NameEdit::Stray),
        1 => Just(NameEdit::RemoveAll),
    ]
}

proptest! {
    #![proptest_config(config(2000))]

    /// Frames in every PNG layout, of the wrong size, truncated, empty, garbage, with a header
    /// that lies about the size, corrupted, or a folder; frame names with holes, duplicates and
    /// strays. Every frame that decodes is the camera's size; every error names the frame file
    /// or the folder, and a size error names the camera field.
    #[test]
    fn frames_decode_or_name_the_file(
        kinds in prop::collection::vec(frame_kind(), FRAMES),
        names in name_edit(),
    ) {
        let mut frames: Vec<(String, FrameBytes)> = kinds
            .iter()
            .enumerate()
            .map(|(k, kind)| (format!("{k:06}.png"), frame_bytes(k, kind)))
            .collect();
        match &names {
            NameEdit::None => {}
            NameEdit::Remove(k) => { frames.remove(*k); }
            NameEdit::Duplicate(k, f) => {
                let name = match *f {
                    "{}.png" => format!("{k}.png"),
                    "{:04}.png" => format!("{k:04}.png"),
                    "+{}.png" => format!("+{k}.png"),
                    _ => format!("{k:08}.png"),
                };
                frames.push((name, FrameBytes::File(good_png(*k))));
            }
            NameEdit::Stray(n) => frames.push((n.to_string(), FrameBytes::File(good_png(0)))),
            NameEdit::RemoveAll => frames.clear(),
        }
        let dir = scratch();
        let meta = serde_json::to_vec(&base_meta()).unwrap();
        let (header, rows) = base_sensors();
        let cap = write_capture(dir.path(), &meta, csv_text(&header, &rows).as_bytes(), &frames);
        match read_all(&cap) {
            Ok(n) => prop_assert!(n >= 1),
            Err(msg) => {
                prop_assert!(msg.contains("frames"), "names no frame file or folder: {msg}");
                prop_assert!(msg.len() < 400, "too long: {msg}");
                if msg.contains(" but capture.json") {
                    prop_assert!(msg.contains("camera.width") || msg.contains("camera.height"), "{msg}");
                }
            }
        }
    }
}

// ---------------------------------------------------------------- video.mp4

/// A 32x24 H.264 clip of the good frames at 25 fps, made once.
fn base_video() -> &'static [u8] {
    static VIDEO: OnceLock<Vec<u8>> = OnceLock::new();
    VIDEO.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        for k in 0..FRAMES {
            std::fs::write(dir.path().join(format!("{k:06}.png")), good_png(k)).unwrap();
        }
        let out = dir.path().join("v.mp4");
        let status = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-framerate", "25", "-i"])
            .arg(dir.path().join("%06d.png"))
            .args([
                "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p",
            ])
            .arg(&out)
            .status()
            .expect("ffmpeg must be installed for the video tests (scripts/test installs it)");
        assert!(status.success());
        std::fs::read(out).unwrap()
    })
}

#[derive(Debug, Clone)]
enum VideoDamage {
    None,
    Truncated(f64),
    Garbage,
    Empty,
    Flip(f64, u8),
}

proptest! {
    // Each case starts ffprobe and ffmpeg (~50 ms): few cases.
    #![proptest_config(config(40))]

    /// video.mp4 against a capture.json whose fps and size may disagree with it, and a file
    /// that may be cut, empty, garbage or corrupted. A video that reads gives exactly the
    /// frames the probe counted, each the camera's size; a mismatch names both values.
    #[test]
    fn videos_decode_or_name_the_mismatch(
        fps in prop::sample::select(vec![25.0f64, 25.0, 25.0, 25.04, 24.9, 29.97, 30.0, 1e9, 0.0]),
        size in prop::sample::select(vec![(W, H), (W, H), (W, H), (W + 2, H), (W, 600), (H, W), (1_000_000_000, H)]),
        damage in prop_oneof![
            5 => Just(VideoDamage::None),
            1 => (0.0f64..1.0).prop_map(VideoDamage::Truncated),
            1 => Just(VideoDamage::Garbage),
            1 => Just(VideoDamage::Empty),
            1 => (0.0f64..1.0, 1u8..=255).prop_map(|(f, x)| VideoDamage::Flip(f, x)),
        ],
    ) {
        let mut meta = base_meta();
        meta["fps"] = json!(fps);
        meta["camera"]["width"] = json!(size.0);
        meta["camera"]["height"] = json!(size.1);
        let mut video = base_video().to_vec();
        match damage {
            VideoDamage::None => {}
            VideoDamage::Truncated(f) => video.truncate((video.len() as f64 * f) as usize),
            VideoDamage::Garbage => video = b"not a video at all".to_vec(),
            VideoDamage::Empty => video.clear(),
            VideoDamage::Flip(f, x) => {
                let i = ((video.len() - 1) as f64 * f) as usize;
                video[i] ^= x;
            }
        }
        let dir = scratch();
        let (header, rows) = base_sensors();
        let cap = write_capture(dir.path(), &serde_json::to_vec(&meta).unwrap(), csv_text(&header, &rows).as_bytes(), &[]);
        std::fs::remove_dir(cap.join(names::FRAMES)).unwrap();
        std::fs::write(cap.join(names::VIDEO), &video).unwrap();
        let result = read_all(&cap);
        let clean = matches!(damage, VideoDamage::None);
        let matching = ((fps - 25.0) / 25.0).abs() < 2e-3 && size == (W, H);
        match result {
            Ok(n) => {
                prop_assert!(matching, "a mismatch got through: fps {fps}, size {size:?}");
                if clean {
                    prop_assert_eq!(n, FRAMES);
                }
            }
            Err(msg) => {
                prop_assert!(msg.contains("video.mp4") || msg.contains("capture.json"), "names no file: {msg}");
                prop_assert!(msg.len() < 400, "too long: {msg}");
                prop_assert!(!(clean && matching), "a good video failed: {msg}");
                if clean && msg.contains("video.mp4") {
                    prop_assert!(msg.contains("camera.") || msg.contains("fps = "), "{msg}");
                }
            }
        }
    }
}
