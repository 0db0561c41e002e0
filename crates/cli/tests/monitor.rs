//! `gallop monitor` end to end: on a stored capture its last estimate is `gallop measure`'s
//! result; alarms are raised with hysteresis; a folder still being written is followed; a
//! live source that outruns the monitor drops frames and says how many; bad sources and
//! settings are named.

mod common;
use common::{exits, output, text};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{OnceLock, RwLock, RwLockReadGuard};

/// The stream test is timed by the stream: beside the other monitors on two cores it falls
/// behind and drops frames, so it runs alone (it takes this lock to write; the other
/// monitoring tests share it to read).
static REAL_TIME: RwLock<()> = RwLock::new(());

fn beside_others() -> RwLockReadGuard<'static, ()> {
    REAL_TIME.read().unwrap_or_else(|e| e.into_inner())
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// lianyungang's three stacked phases, 12 s (3.6 cycles at 0.3 Hz); made once.
fn capture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("monitor-capture");
        let d = dir.to_str().unwrap();
        let args = [
            "simulate",
            "--preset",
            "lianyungang",
            "--out",
            d,
            "--frames",
            "300",
        ];
        exits(0, &args);
        dir
    })
}

/// A tap 3 px below each conductor's truth centreline at mid-image, in truth order.
fn taps(dir: &Path) -> Vec<String> {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    truth["frames"][0]["centrelines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let pts = c["points_px"].as_array().unwrap();
            let p = pts
                .iter()
                .min_by(|a, b| {
                    let da = (a[0].as_f64().unwrap() - 640.0).abs();
                    let db = (b[0].as_f64().unwrap() - 640.0).abs();
                    da.total_cmp(&db)
                })
                .unwrap();
            format!(
                "{:.1},{:.1}",
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap() + 3.0
            )
        })
        .collect()
}

fn job_args(dir: &Path) -> Vec<String> {
    let mut a = Vec::new();
    for t in taps(dir) {
        a.push("--click".to_string());
        a.push(t);
    }
    a.extend(["--laser-conductor", "1", "--monte-carlo", "40"].map(String::from));
    a
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The values a grid engineer reads: per conductor and pair, value and interval.
fn values(r: &serde_json::Value) -> Vec<(String, serde_json::Value)> {
    let mut v = Vec::new();
    for c in r["conductors"].as_array().unwrap() {
        for k in [
            "amplitude_m",
            "amplitude_ci95_m",
            "frequency_hz",
            "frequency_ci95_hz",
        ] {
            v.push((format!("{} {k}", c["name"]), c[k].clone()));
        }
        v.push((
            format!("{} status", c["name"]),
            c["quality"]["status"].clone(),
        ));
    }
    for p in r["pairs"].as_array().unwrap() {
        for k in ["min_spacing_m", "min_spacing_ci95_m"] {
            v.push((format!("{} {k}", p["conductors"]), p[k].clone()));
        }
    }
    v
}

#[test]
fn on_a_stored_capture_the_last_estimate_is_what_measure_gives() {
    let _shared = beside_others();
    let cap = capture();
    let job = job_args(cap);
    let measured = scratch("monitor-measure");
    let mut args = vec!["measure", cap.to_str().unwrap(), "--out"];
    args.push(measured.to_str().unwrap());
    args.extend(["--overlay-every", "0", "--alarm-spacing-m", "9.7"]);
    args.extend(job.iter().map(String::as_str));
    let m = exits(4, &args);
    assert!(m.contains("ALARM"), "{m}");

    let out = scratch("monitor-last");
    let mut args = vec!["monitor", cap.to_str().unwrap(), "--window-s", "60"];
    args.extend(["--every-s", "2", "--alarm-spacing-m", "9.7", "--out"]);
    args.push(out.to_str().unwrap());
    args.extend(job.iter().map(String::as_str));
    let t = exits(4, &args);
    let lines: Vec<&str> = t.lines().filter(|l| l.starts_with('[')).collect();
    assert!(lines.len() >= 5, "an estimate every 2 s of 12 s:\n{t}");
    assert!(
        t.contains("0 dropped"),
        "a stored capture loses no frame:\n{t}"
    );
    // Both pairs stay near 9.59 m, under the 9.7 m clearance: each raised once, on the
    // second estimate (two in a row past it), never cleared.
    let raised: Vec<&str> = t
        .lines()
        .filter(|l| l.starts_with("ALARM spacing"))
        .collect();
    assert_eq!(raised.len(), 2, "{t}");
    assert!(
        raised[0].contains("A and B") && raised[1].contains("B and C"),
        "{t}"
    );
    assert!(raised.iter().all(|l| l.contains("t = 4.0 s")), "{t}");
    assert!(!t.contains("cleared"), "{t}");
    assert_eq!(values(&report(&out)), values(&report(&measured)));
}

/// `--auto` detects on the feed's first frames and gives them back to the run: on a stored
/// capture its taps, so its last estimate, are `measure --auto`'s; a --click on a detected
/// conductor selects it rather than adding a fourth.
#[test]
fn monitor_auto_finds_the_conductors_as_measure_auto_does() {
    let _shared = beside_others();
    let cap = capture();
    let c = cap.to_str().unwrap();
    let job = ["--auto", "--laser-conductor", "1", "--monte-carlo", "40"];
    let measured = scratch("monitor-auto-measure");
    let mut args = vec!["measure", c, "--overlay-every", "0", "--out"];
    args.push(measured.to_str().unwrap());
    args.extend(job);
    exits(0, &args);

    let out = scratch("monitor-auto-last");
    let mut args = vec!["monitor", c, "--window-s", "60", "--every-s", "6", "--out"];
    args.push(out.to_str().unwrap());
    args.extend(job);
    let tap_b = taps(cap)[1].clone();
    args.extend(["--click", tap_b.as_str()]);
    let t = exits(0, &args);
    assert!(
        t.contains("--auto: monitoring 3 conductor(s)") && t.contains("25 motion frame(s)"),
        "{t}"
    );
    assert!(
        t.contains("150 analysed frame(s) read, 0 dropped"),
        "the detection frames are measured too:\n{t}"
    );
    let m = report(&measured);
    assert_eq!(m["conductors"].as_array().unwrap().len(), 3);
    assert_eq!(values(&report(&out)), values(&m));
}

#[test]
fn a_folder_still_being_written_is_followed_to_its_last_frame() {
    let _shared = beside_others();
    let cap = capture();
    let live = scratch("monitor-followed");
    std::fs::create_dir_all(live.join("frames")).unwrap();
    for f in ["capture.json", "sensors.csv"] {
        std::fs::copy(cap.join(f), live.join(f)).unwrap();
    }
    let frames: Vec<PathBuf> = {
        let mut v: Vec<PathBuf> = std::fs::read_dir(cap.join("frames"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    };
    let n = frames.len();
    let dest = live.join("frames");
    // A recorder writing 250 fps: each file written beside, then renamed into place.
    let writer = std::thread::spawn(move || {
        for f in frames {
            let name = f.file_name().unwrap();
            let tmp = dest.join(format!(".{}", name.to_string_lossy()));
            std::fs::copy(&f, &tmp).unwrap();
            std::fs::rename(&tmp, dest.join(name)).unwrap();
            std::thread::sleep(std::time::Duration::from_millis(4));
        }
    });
    let mut args = vec![
        "monitor",
        live.to_str().unwrap(),
        "--follow",
        "--idle-s",
        "3",
        "--window-s",
        "60",
    ];
    let job = job_args(cap);
    args.extend(job.iter().map(String::as_str));
    let t = exits(0, &args);
    writer.join().unwrap();
    assert!(
        t.contains(&format!("{} analysed frame(s) read, 0 dropped", n / 2)),
        "every analysed frame of {n}:\n{t}"
    );
}

#[test]
fn a_live_source_that_outruns_the_monitor_drops_frames_and_says_how_many() {
    let _shared = beside_others();
    let cap = capture();
    let mut args = vec![
        "monitor",
        cap.to_str().unwrap(),
        "--realtime",
        "--speed",
        "40",
        "--window-s",
        "60",
        "--out",
    ];
    let out = scratch("monitor-outrun");
    args.push(out.to_str().unwrap());
    let job = job_args(cap);
    args.extend(job.iter().map(String::as_str));
    let o = output(&args);
    let t = text(&o);
    assert!(!t.contains("panicked"), "{t}");
    let end = t
        .lines()
        .find(|l| l.starts_with("monitor ended"))
        .unwrap_or_else(|| panic!("no end line:\n{t}"));
    // "... 150 analysed frame(s) read, D dropped, ..."
    let num_before = |what: &str| -> u64 {
        let i = end.find(what).unwrap();
        end[..i].split_whitespace().last().unwrap().parse().unwrap()
    };
    assert_eq!(num_before(" analysed frame(s) read"), 150, "{end}");
    let dropped = num_before(" dropped");
    assert!(dropped > 15, "at 40x real time: {end}");
    // More than a tenth of the window missing: every amplitude and spacing still given is
    // suspect, saying why.
    let r = report(&out);
    let values = r["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (&c["quality"], "amplitude_m"))
        .chain(
            r["pairs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| (&p["quality"], "min_spacing_m")),
        );
    for (q, value) in values {
        if q["values"][value] == "not_measurable" {
            continue;
        }
        assert_eq!(q["values"][value], "suspect", "{q}");
        let why = q["reasons"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["code"] == "frames_dropped" && r["value"] == value)
            .unwrap_or_else(|| panic!("{q}"));
        assert!(
            why["message"]
                .as_str()
                .unwrap()
                .contains("fell behind its source"),
            "{why}"
        );
    }
}

#[test]
fn bad_sources_and_settings_are_named() {
    let cap = capture();
    let c = cap.to_str().unwrap();
    let tap = ["--click", "640,100"];
    let run = |extra: &[&str], needle: &str| {
        let mut a = vec!["monitor"];
        a.extend_from_slice(extra);
        a.extend_from_slice(&tap);
        let t = exits(1, &a);
        assert!(
            t.contains(needle),
            "gallop {a:?}: expected `{needle}` in:\n{t}"
        );
    };
    run(&["rtsp://127.0.0.1:9/cam"], "needs --camera");
    let camera = format!("{c}/capture.json");
    run(
        &["rtsp://127.0.0.1:9/cam", "--camera", &camera],
        "needs --sensors",
    );
    run(&[c, "--every-s", "0"], "--every-s = 0");
    run(&[c, "--window-s", "1"], "shorter than --every-s");
    run(&[c, "--sensors", "ftp://x:1"], "udp://ADDR:PORT");
    run(&["sim:no-such-preset"], "no-such-preset");
    run(&[c, "--alarm-frequency-hz", "0.5,0.2"], "band");
}

/// A free loopback TCP port.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn an_http_stream_is_measured_live_and_its_end_is_said() {
    let cap = capture();
    let _alone = REAL_TIME.write().unwrap_or_else(|e| e.into_inner());
    let work = scratch("monitor-http");
    std::fs::create_dir_all(&work).unwrap();
    let video = work.join("in.mp4");
    let enc = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(cap.join("frames/%06d.png"))
        .args([
            "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p", "-b:v", "4M",
        ])
        .arg(&video)
        .status()
        .expect("ffmpeg runs");
    assert!(enc.success());
    let port = free_port();
    let url = format!("http://127.0.0.1:{port}/s.ts");
    // The ffmpeg tool serves the clip once, in real time, to one client.
    let mut server = Command::new("ffmpeg")
        .args(["-v", "error", "-re", "-i"])
        .arg(&video)
        .args(["-c", "copy", "-f", "mpegts", "-listen", "1", &url])
        .spawn()
        .expect("ffmpeg serves");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let camera = cap.join("capture.json");
    let sensors = cap.join("sensors.csv");
    let mut args = vec![
        "monitor".to_string(),
        url.clone(),
        "--camera".into(),
        camera.to_string_lossy().into(),
        "--sensors".into(),
        sensors.to_string_lossy().into(),
        "--give-up-s".into(),
        "2".into(),
        "--window-s".into(),
        "60".into(),
    ];
    args.extend(job_args(cap));
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = output(&a);
    let _ = server.kill();
    let _ = server.wait();
    let t = text(&o);
    assert!(!t.contains("panicked"), "{t}");
    let estimates: Vec<&str> = t.lines().filter(|l| l.starts_with('[')).collect();
    assert!(
        estimates.len() >= 4,
        "estimates every 2 s of a 12 s stream:\n{t}"
    );
    // Timed by the stream's timestamps, not by arrival (a stream bursts its buffer when it
    // connects): the true 0.3 Hz.
    let last = estimates.last().unwrap();
    assert!(last.contains("0.300 Hz"), "{t}");
    // The amplitude is right, or (a slow machine fell behind the stream and a crest may be
    // among the dropped frames) it is marked suspect: never a wrong value given as ok.
    let right = last.contains("A 2.1") && !last.contains("A 2.1?");
    let flagged = last.contains("? m") && last.contains("suspect") && !last.contains(" 0 dropped");
    assert!(right || flagged, "{t}");
    // The stream ended and could not be reopened: said, with the address.
    assert!(t.contains(&url) && t.contains("no frames"), "{t}");
    assert!(t.contains("reconnect"), "{t}");
}
