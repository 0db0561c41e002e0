//! `gallop import` on real files made by the ffmpeg tool from a simulated capture, with its
//! sensor log rewritten in another logger's terms (other column names, mm and rad, absolute
//! times, semicolons); `measure --from-s/--to-s` against a capture cut to the range; and
//! `--site-profile`.

mod common;
use common::{ok, output};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn refused(args: &[&str], needles: &[&str]) {
    let o = output(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "gallop {args:?}:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(
            err.contains(n),
            "gallop {args:?}: expected `{n}` in:\n{err}"
        );
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The tap on the one conductor of the capture below (its truth centreline at the image
/// centre, 156 px down).
const TAP: &str = "320,156";

/// A 640x360 capture of one conductor galloping at 0.5 Hz, 300 frames (12 s), PNG frames.
fn capture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("import-sim");
        ok(&[
            "simulate",
            "--preset",
            "table5-30",
            "--out",
            s(&dir),
            "--force",
            "--frames",
            "300",
            "--no-masks",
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

/// The recording's start written into the containers.
const START: &str = "2026-01-12T08:30:00Z";

/// Encodes the capture's frames into `file` with the codec arguments.
fn encode(file: &Path, codec: &[&str]) {
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(capture().join("frames/%06d.png"))
        .args(codec)
        .args(["-metadata", &format!("creation_time={START}")])
        .arg(file)
        .output()
        .expect("ffmpeg runs (scripts/test installs it)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The simulator's sensors.csv as another logger writes it: `time;dist;tilt;pan` with
/// absolute RFC 3339 times, the range in mm, the pitch in radians.
fn foreign_log(path: &Path) {
    let text = std::fs::read_to_string(capture().join("sensors.csv")).unwrap();
    let mut out = String::from("time;dist;tilt;pan\n");
    for line in text.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let t: f64 = c[0].parse().unwrap();
        let us = (t * 1e6).round() as u64;
        let time = format!(
            "2026-01-12T08:30:{:02}.{:06}Z",
            us / 1_000_000,
            us % 1_000_000
        );
        let mm = |v: &str| {
            v.parse::<f64>()
                .map(|x| format!("{}", x * 1000.0))
                .unwrap_or_default()
        };
        let rad = |v: &str| {
            v.parse::<f64>()
                .map(|x| format!("{}", x.to_radians()))
                .unwrap_or_default()
        };
        out += &format!("{time};{};{};{}\n", mm(c[1]), rad(c[2]), c[3]);
    }
    std::fs::write(path, out).unwrap();
}

/// amplitude, its interval and frequency of conductor 0 in a report.
fn figures(out: &Path) -> Vec<f64> {
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let c = &r["conductors"][0];
    let f = |v: &serde_json::Value| v.as_f64().expect("a measured value");
    vec![
        f(&c["amplitude_m"]),
        f(&c["amplitude_ci95_m"][0]),
        f(&c["amplitude_ci95_m"][1]),
        f(&c["frequency_hz"]),
    ]
}

fn measure(capture: &Path, out: &Path, extra: &[&str]) -> Vec<f64> {
    let mut args = vec![
        "measure",
        s(capture),
        "--click",
        TAP,
        "--out",
        s(out),
        "--overlay-every",
        "0",
        "--force",
    ];
    args.extend_from_slice(extra);
    ok(&args);
    figures(out)
}

fn close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    for (x, y) in a.iter().zip(b) {
        assert!(
            (x - y).abs() <= tol * x.abs().max(1.0),
            "{what}: {a:?} vs {b:?}"
        );
    }
}

const H264: &[&str] = &[
    "-c:v", "libx264", "-preset", "veryfast", "-crf", "12", "-pix_fmt", "yuv420p",
];
const H265: &[&str] = &[
    "-c:v",
    "libx265",
    // The encoder's fastest settings: a default H.265 encode of these 300 frames took a
    // minute of the test run; the stream is no less H.265 for it.
    "-preset",
    "ultrafast",
    "-crf",
    "14",
    "-pix_fmt",
    "yuv420p",
    "-x265-params",
    "log-level=error",
];
const MJPEG: &[&str] = &["-c:v", "mjpeg", "-q:v", "2", "-pix_fmt", "yuvj420p"];

#[test]
fn an_imported_recording_measures_as_the_capture_encoded_the_same_way() {
    let work = tempfile::tempdir().unwrap();
    let log = work.path().join("logger.csv");
    foreign_log(&log);
    let png = measure(capture(), &work.path().join("m-png"), &[]);
    // (file, codec, whether the container keeps creation_time: AVI and MPEG-TS do not, and
    // the start is given with --start-utc)
    for (name, codec, stamped) in [
        ("rec.mkv", H264, true),
        ("rec.mov", H265, true),
        ("rec.avi", MJPEG, false),
        ("rec.ts", H264, false),
    ] {
        let video = work.path().join(name);
        encode(&video, codec);
        // The reference: the simulator's own capture.json and sensors.csv, the same encode.
        let reference = work.path().join(format!("ref-{name}"));
        std::fs::create_dir(&reference).unwrap();
        std::fs::copy(capture().join("sensors.csv"), reference.join("sensors.csv")).unwrap();
        std::fs::copy(&video, reference.join(name)).unwrap();
        let mut meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(capture().join("capture.json")).unwrap())
                .unwrap();
        meta["video"] = name.into();
        std::fs::write(reference.join("capture.json"), meta.to_string()).unwrap();
        let cap = work.path().join(format!("cap-{name}"));
        let start = ["--start-utc", START];
        let start: &[&str] = if stamped { &[] } else { &start };
        let said = ok(&[
            &[
                "import",
                "--video",
                s(&video),
                "--sensors",
                s(&log),
                "--columns",
                "t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg",
                "--focal-mm",
                "12",
                "--pixel-um",
                "11.72",
                "--span-azimuth-deg",
                "112",
                "--out",
                s(&cap),
            ][..],
            start,
        ]
        .concat());
        assert!(said.contains("300 frames at 25 fps, 640x360"), "{said}");
        assert!(
            said.contains(&format!(
                "started {START} (from {})",
                if stamped {
                    "the container's creation_time"
                } else {
                    "--start-utc"
                }
            )),
            "{said}"
        );
        assert!(
            said.contains("principal point assumed at the image centre and no lens distortion"),
            "{said}"
        );
        assert!(
            said.contains("frame0.png") && said.contains("next: gallop measure"),
            "{said}"
        );
        assert!(cap.join(name).is_file() && cap.join("frame0.png").is_file());
        let imported = measure(&cap, &work.path().join(format!("m-cap-{name}")), &[]);
        let encoded = measure(&reference, &work.path().join(format!("m-ref-{name}")), &[]);
        // Same video, same sensors (mm and rad back to m and deg to the last digits), same
        // camera: the same figures.
        close(&imported, &encoded, 1e-9, name);
        // What the codec costs against the lossless frames (measured: well under 1 %).
        close(&imported, &png, 1e-2, name);
    }
}

#[test]
fn linked_video_constant_sensors_and_the_frame_of_a_range() {
    let work = tempfile::tempdir().unwrap();
    let video = work.path().join("clip.mp4");
    encode(
        &video,
        &["-c:v", "libx264", "-crf", "12", "-pix_fmt", "yuv420p"],
    );
    let cap = work.path().join("cap");
    let said = ok(&[
        "import",
        "--video",
        s(&video),
        "--range-m",
        "36.5",
        "--pitch-deg",
        "30",
        "--yaw-deg",
        "22",
        "--focal-mm",
        "12",
        "--pixel-um",
        "11.72",
        "--link",
        "--frame-at-s",
        "2",
        "--out",
        s(&cap),
    ]);
    assert!(std::fs::symlink_metadata(cap.join("clip.mp4"))
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(
        said.contains("frame 50 (t = 2.000 s), 640x360 px"),
        "{said}"
    );
    assert!(cap.join("frame50.png").is_file(), "{said}");
    assert!(said.contains("--from-s 2"), "{said}");
    let sensors = std::fs::read_to_string(cap.join("sensors.csv")).unwrap();
    assert_eq!(
        sensors,
        "t_s,range_m,pitch_deg,yaw_deg\n0,36.5,30,22\n11.96,36.5,30,22\n"
    );
    // Into a folder it wrote, only with --force; never into someone else's.
    refused(
        &[
            "import",
            "--video",
            s(&video),
            "--range-m",
            "36.5",
            "--pitch-deg",
            "30",
            "--yaw-deg",
            "22",
            "--focal-mm",
            "12",
            "--pixel-um",
            "11.72",
            "--out",
            s(&cap),
        ],
        &["--out"],
    );
}

#[test]
fn import_refuses_what_it_cannot_use_and_says_why() {
    let work = tempfile::tempdir().unwrap();
    let video = work.path().join("clip.mkv");
    encode(
        &video,
        &[
            "-c:v",
            "libx264",
            "-crf",
            "20",
            "-pix_fmt",
            "yuv420p",
            "-frames:v",
            "30",
        ],
    );
    let out = work.path().join("out");
    let base = ["import", "--video", s(&video), "--out", s(&out)];
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        [base, extra].concat()
    }
    refused(
        &with(
            &base,
            &["--range-m", "36", "--pitch-deg", "30", "--yaw-deg", "0"],
        ),
        &[
            "no camera intrinsics",
            "--focal-mm F --pixel-um P",
            "data sheet",
            "--calibration FILE",
        ],
    );
    refused(
        &with(&base, &["--focal-mm", "12", "--pixel-um", "5"]),
        &["no sensors", "--range-m R --pitch-deg P --yaw-deg Y"],
    );
    let log = work.path().join("log.csv");
    std::fs::write(&log, "time,dist,tilt,pan\n0,36000,0.5,0\n0.5,36k,0.5,0\n").unwrap();
    refused(
        &with(
            &base,
            &[
                "--focal-mm",
                "12",
                "--pixel-um",
                "5",
                "--sensors",
                s(&log),
                "--columns",
                "t=time,range=dist:mm,pitch=tilt:rad,yaw=pan",
            ],
        ),
        &["log.csv:3: column `dist` holds `36k`, not a finite number (mm)"],
    );
    refused(
        &with(
            &base,
            &[
                "--focal-mm",
                "12",
                "--pixel-um",
                "5",
                "--sensors",
                s(&log),
                "--columns",
                "t=time,range=dist:km",
            ],
        ),
        &["--columns", "unit `km` of `range` is not one of m, cm, mm"],
    );
    let site = work.path().join("site.toml");
    std::fs::write(&site, "[camera]\nfocal_mm = 12\npixel_mm = 5\n").unwrap();
    refused(
        &with(
            &base,
            &[
                "--site-profile",
                s(&site),
                "--range-m",
                "36",
                "--pitch-deg",
                "30",
                "--yaw-deg",
                "0",
            ],
        ),
        &["site.toml:3", "pixel_mm"],
    );
    // An absolute log an hour off the video's start: imported, with measure's warning.
    std::fs::write(
        &log,
        "time,dist,tilt,pan\n2026-01-12T09:30:00Z,36000,0.5,0\n",
    )
    .unwrap();
    let o = output(&with(
        &base,
        &[
            "--focal-mm",
            "12",
            "--pixel-um",
            "5",
            "--sensors",
            s(&log),
            "--columns",
            "t=time,range=dist:mm,pitch=tilt:rad,yaw=pan",
        ],
    ));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("the sensor log does not cover the 0.00-1.16 s video"),
        "{err}"
    );
}

/// Rows of sensors.csv with each column windowed as `Sensors::window` does, times shifted.
fn cut_sensors(text: &str, from_s: f64, to_s: f64, shift_s: f64) -> String {
    let rows: Vec<Vec<String>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let t: Vec<f64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
    let mut keep = vec![[false; 3]; rows.len()];
    for c in 0..3 {
        let have: Vec<usize> = (0..rows.len())
            .filter(|&i| !rows[i][c + 1].is_empty())
            .collect();
        let a = have
            .iter()
            .position(|&i| t[i] >= from_s)
            .unwrap_or(have.len())
            .saturating_sub(1);
        let b = (have.iter().position(|&i| t[i] > to_s).unwrap_or(have.len()) + 1).min(have.len());
        for &i in &have[a..b] {
            keep[i][c] = true;
        }
    }
    let mut out = String::from("t_s,range_m,pitch_deg,yaw_deg\n");
    for (i, r) in rows.iter().enumerate() {
        if keep[i].iter().any(|&k| k) {
            let cell = |c: usize| {
                if keep[i][c] {
                    r[c + 1].clone()
                } else {
                    String::new()
                }
            };
            out += &format!("{},{},{},{}\n", t[i] - shift_s, cell(0), cell(1), cell(2));
        }
    }
    out
}

#[test]
fn a_range_measures_as_a_capture_cut_to_it() {
    let work = tempfile::tempdir().unwrap();
    let (from_s, to_s) = (2.0, 11.0);
    // Frames 50..275 (2.00-10.96 s), renumbered from 0; the sensors over the range.
    let cut = work.path().join("cut");
    std::fs::create_dir_all(cut.join("frames")).unwrap();
    for (k, i) in (50..275).enumerate() {
        std::fs::copy(
            capture().join(format!("frames/{i:06}.png")),
            cut.join(format!("frames/{k:06}.png")),
        )
        .unwrap();
    }
    std::fs::copy(capture().join("capture.json"), cut.join("capture.json")).unwrap();
    let text = std::fs::read_to_string(capture().join("sensors.csv")).unwrap();
    std::fs::write(
        cut.join("sensors.csv"),
        cut_sensors(&text, from_s, to_s, from_s),
    )
    .unwrap();
    let ranged = measure(
        capture(),
        &work.path().join("m-range"),
        &["--from-s", "2", "--to-s", "11"],
    );
    let whole = measure(&cut, &work.path().join("m-cut"), &[]);
    close(&ranged, &whole, 1e-9, "range vs cut");
    let r: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.path().join("m-range/report.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        r["conductors"][0]["track"]["frames"], 113,
        "{}",
        r["conductors"][0]["track"]
    );
    // The range's errors.
    let m = |a: &str, b: &str| {
        vec![
            "measure",
            s(capture()),
            "--click",
            TAP,
            "--out",
            "unused-out",
            "--from-s",
            a,
            "--to-s",
            b,
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>()
    };
    for (a, b, needle) in [
        (
            "5",
            "3",
            "the range ends at 3 s, not after its start at 5 s",
        ),
        (
            "-1",
            "3",
            "the range starts at -1 s: it must be a time >= 0 s",
        ),
        (
            "50",
            "60",
            "the range starts at 50 s, after the clip's last frame (frame 299 at 11.960 s)",
        ),
    ] {
        let args = m(a, b);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, &[needle]);
    }
}

#[test]
fn measure_reads_the_site_profile_and_the_command_line_wins() {
    let work = tempfile::tempdir().unwrap();
    let site = work.path().join("site.toml");
    std::fs::write(
        &site,
        "[conductors]\nnames = [\"L1\"]\n[alarms]\namplitude_m = 0.5\n",
    )
    .unwrap();
    let out = work.path().join("m");
    let base = [
        "measure",
        s(capture()),
        "--click",
        TAP,
        "--out",
        s(&out),
        "--overlay-every",
        "0",
        "--force",
        "--site-profile",
        s(&site),
    ];
    let said = String::from_utf8_lossy(&output(&base).stdout).into_owned();
    assert!(said.contains("L1: ") && said.contains("ALARM"), "{said}");
    let said = String::from_utf8_lossy(
        &output(&[&base[..], &["--names", "top", "--alarm-amplitude-m", "9"]].concat()).stdout,
    )
    .into_owned();
    assert!(said.contains("top: ") && !said.contains("ALARM"), "{said}");
    std::fs::write(&site, "[conductors]\nnames = [\"L1\", \"L2\"]\n").unwrap();
    refused(
        &base,
        &["site.toml: conductors.names: has 2 name(s) but 1 conductor(s) were tapped"],
    );
}
