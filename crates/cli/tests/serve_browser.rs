//! The web terminal in a real browser (Debian's chromium through chromedriver, installed by
//! scripts/test): open the printed URL with its token, choose a capture, make a refused tap
//! and a negative tap (long press), tap the three conductors on the canvas at the truth's
//! pixels, choose the laser conductor, start, watch the live overlays arrive, and check that
//! every number the page shows is `gallop measure`'s with the same taps; a second browser on
//! the same run sees the same. A screenshot per step is kept under target/tmp/serve-browser/.

use fantoccini::actions::{InputSource, MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{simulate, with_out};

const TOKEN: &str = "browser-test-token-42";

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        // chromedriver's browsers are its children: a failed test never closes its sessions,
        // and killing the driver alone would leave them running.
        let _ = Command::new("pkill")
            .args(["-TERM", "-P", &self.0.id().to_string()])
            .status();
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A tap 3 px below each conductor's truth centreline at mid-image, top down.
fn truth_taps(dir: &Path) -> Vec<[f64; 2]> {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let mut taps: Vec<[f64; 2]> = truth["frames"][0]["centrelines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let p = c["points_px"]
                .as_array()
                .unwrap()
                .iter()
                .min_by(|a, b| {
                    let da = (a[0].as_f64().unwrap() - 640.0).abs();
                    let db = (b[0].as_f64().unwrap() - 640.0).abs();
                    da.total_cmp(&db)
                })
                .unwrap();
            [
                p[0].as_f64().unwrap().round(),
                p[1].as_f64().unwrap().round() + 3.0,
            ]
        })
        .collect();
    taps.sort_by(|a, b| a[1].total_cmp(&b[1]));
    taps
}

fn start_serve(data: &Path, extra: &[&str]) -> (Kill, u16) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(["serve", "--bind", "127.0.0.1:0", "--token", TOKEN, "--data"])
        .arg(data)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    let port = loop {
        line.clear();
        assert!(out.read_line(&mut line).unwrap() > 0, "gallop serve ended");
        if let Some(a) = line.trim().strip_prefix("gallop serve: listening on ") {
            break a.rsplit(':').next().unwrap().parse().unwrap();
        }
    };
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
    });
    (Kill(child), port)
}

fn start_chromedriver() -> (Kill, u16) {
    let port = free_port();
    let child = Command::new("chromedriver")
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver (Debian chromium-driver; scripts/test installs it)");
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "chromedriver did not listen"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    (Kill(child), port)
}

async fn browser(driver_port: u16, profile: &Path) -> Client {
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": "/usr/bin/chromium",
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--disable-dev-shm-usage", "--window-size=1280,1000",
                     format!("--user-data-dir={}", profile.display())],
        }),
    );
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{driver_port}"))
        .await
        .expect("a chromium session")
}

async fn shot(c: &Client, dir: &Path, name: &str) {
    let png = c.screenshot().await.unwrap();
    std::fs::write(dir.join(format!("{name}.png")), png).unwrap();
}

async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, vec![]).await.unwrap()
}

/// Waits until `script` returns true.
async fn until(c: &Client, script: &str, what: &str, limit_s: u64) {
    let t0 = Instant::now();
    loop {
        if js(c, script).await == Value::Bool(true) {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(limit_s),
            "timed out waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A tap (or a long press) on the setup canvas at image pixel `p`.
async fn tap(c: &Client, p: [f64; 2], hold_ms: u64) {
    let r = js(
        c,
        "const c = document.getElementById('setup-canvas'); const r = c.getBoundingClientRect(); \
         return [r.left, r.top, r.width / c.width, r.height / c.height];",
    )
    .await;
    let f = |i: usize| r[i].as_f64().unwrap();
    let (x, y) = (f(0) + p[0] * f(2), f(1) + p[1] * f(3));
    let mut m = MouseActions::new("finger".into())
        .then(PointerAction::MoveTo {
            duration: None,
            x,
            y,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        });
    if hold_ms > 0 {
        m = m.then(PointerAction::Pause {
            duration: Duration::from_millis(hold_ms),
        });
    }
    m = m.then(PointerAction::Up {
        button: MOUSE_BUTTON_LEFT,
    });
    c.perform_actions(m).await.unwrap();
    c.release_actions().await.unwrap();
}

/// Taps each of `taps` on the setup canvas, waiting for each one's snapped prompt and traced
/// line.
async fn tap_each(c: &Client, taps: &[[f64; 2]]) {
    for (k, t) in taps.iter().enumerate() {
        tap(c, *t, 0).await;
        let ready = format!(
            "return S.preview !== null && S.preview.conductors.length === {} && \
             S.preview.conductors.every((p) => p.line_px && p.line_px.length > 10)",
            k + 1
        );
        until(c, &ready, "the preview of a tap", 30).await;
    }
}

/// "Find conductors": the three lianyungang phases suggested as A, B, C (a screenshot
/// `name`), then taken back with Clear.
async fn suggest_and_clear(c: &Client, shots: &Path, name: &str) {
    click(c, "#find").await;
    until(
        c,
        "return S.taps.length === 3 && S.preview !== null && S.preview.conductors.length === 3",
        "the suggested conductors",
        120,
    )
    .await;
    assert_eq!(
        js(c, "return S.preview.conductors.map((p) => p.name)").await,
        json!(["A", "B", "C"])
    );
    shot(c, shots, name).await;
    click(c, "#clear").await;
    until(c, "return S.taps.length === 0", "the cleared taps", 30).await;
}

/// Clicks the element `css`.
async fn click(c: &Client, css: &str) {
    c.find(Locator::Css(css))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

/// The result table as the page shows it: per conductor, name -> (amplitude, frequency).
async fn shown(c: &Client) -> Value {
    shown_in(c, "#summary").await
}

/// The table `table` as the page shows it: per conductor, name -> (amplitude, frequency,
/// status), and each pair's spacing.
async fn shown_in(c: &Client, table: &str) -> Value {
    let script = "const out = {}; for (const tr of document.querySelectorAll('TABLE tr[data-conductor]')) { \
           const v = (f) => tr.querySelector(`td[data-field=${f}]`).firstChild.textContent; \
           out[tr.dataset.conductor] = [v('amplitude_m'), v('frequency_hz'), v('status')]; } \
         if ('TABLE' === '#summary') for (const tr of document.querySelectorAll('tr[data-pair]')) { \
           out['pair ' + tr.dataset.pair] = [tr.querySelector('td[data-field=min_spacing_m]').firstChild.textContent]; } \
         return out;";
    js(c, &script.replace("TABLE", table)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_field_flow_in_a_browser_gives_measures_numbers() {
    let root = tmp("serve-browser");
    let shots = root.join("screenshots");
    std::fs::create_dir_all(&shots).unwrap();
    let data = root.join("data");
    let cap = data.join("lianyungang");
    simulate("lianyungang", 300, &[], &cap);
    let taps = truth_taps(&cap);
    let (_serve, port) = start_serve(&data, &[]);
    let (_driver, dport) = start_chromedriver();
    let c = browser(dport, &root.join("profile-1")).await;
    let base = format!("http://127.0.0.1:{port}");

    // The printed URL with its token; the page then works from the cookie.
    c.goto(&format!("{base}/?token={TOKEN}")).await.unwrap();
    until(
        &c,
        "return !!document.querySelector('[data-capture=lianyungang]')",
        "the capture list",
        60,
    )
    .await;
    shot(&c, &shots, "1-captures").await;
    c.find(Locator::Css("[data-capture=lianyungang]"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &c,
        "return document.getElementById('setup-canvas').width === 1280",
        "frame 0",
        60,
    )
    .await;

    // Suggestions: "Find conductors" taps the three phases by itself; Clear takes them back.
    suggest_and_clear(&c, &shots, "2a-suggested").await;

    // A tap in the sky between two phases is refused, and said so; nothing is added.
    tap(&c, [640.0, 230.0], 0).await;
    until(
        &c,
        "return !document.getElementById('toast').hidden",
        "the refusal",
        30,
    )
    .await;
    let toast = js(&c, "return document.getElementById('toast').textContent").await;
    assert!(toast.as_str().unwrap().contains("Tap refused"), "{toast}");
    assert_eq!(js(&c, "return S.taps.length").await, json!(0));
    shot(&c, &shots, "2-refused-tap").await;

    // A long press marks a negative point: the line-like structure below the middle phase
    // (a tap there alone would be taken for a conductor) is not one.
    tap(&c, [640.0, 500.0], 900).await;
    assert_eq!(js(&c, "return S.negatives.length").await, json!(1));

    // The three phases, top down; each tap's snapped prompt and traced line appear.
    tap_each(&c, &taps).await;
    let names = js(&c, "return S.preview.conductors.map((p) => p.name)").await;
    assert_eq!(names, json!(["A", "B", "C"]));
    // The rangefinder is aimed at the middle phase.
    c.find(Locator::Css("#conductors li[data-tap='1'] button"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &c,
        "return S.laser === 1 && !document.getElementById('start').disabled && \
         document.querySelector(\"#conductors li[data-tap='1'] button\").classList.contains('primary')",
        "laser on B",
        30,
    )
    .await;
    shot(&c, &shots, "3-taps").await;

    c.find(Locator::Id("start"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    until(
        &c,
        "return location.hash.startsWith('#/run/')",
        "the run view",
        30,
    )
    .await;
    until(
        &c,
        "return Number(document.getElementById('live-canvas').dataset.overlays || 0) >= 5",
        "live overlays",
        120,
    )
    .await;
    shot(&c, &shots, "4-live").await;
    until(
        &c,
        "return !document.getElementById('result').hidden",
        "the result",
        600,
    )
    .await;
    js(
        &c,
        "document.getElementById('result').scrollIntoView(); return true",
    )
    .await;
    shot(&c, &shots, "5-result").await;
    let page = shown(&c).await;
    let id = js(&c, "return S.run.id")
        .await
        .as_str()
        .unwrap()
        .to_string();

    // `gallop measure` with the very arguments the run used (the page's taps in image pixels).
    let line: Vec<String> =
        serde_json::from_value(js(&c, "return S.run.command_line").await).unwrap();
    assert!(line.windows(2).any(|w| w[0] == "--negative"), "{line:?}");
    assert!(
        line.windows(2).any(|w| w == ["--laser-conductor", "1"]),
        "{line:?}"
    );
    let out = root.join("measured");
    let args = with_out(&line, &out);
    let m = Command::new(env!("CARGO_BIN_EXE_gallop"))
        .args(&args)
        .output()
        .unwrap();
    assert!(
        out.join("report.json").is_file(),
        "{}",
        String::from_utf8_lossy(&m.stderr)
    );
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let f = |v: &Value, d: usize| match v.as_f64() {
        Some(x) => format!("{x:.d$}"),
        None => "not measurable".to_string(),
    };
    let mut expected = serde_json::Map::new();
    for cd in r["conductors"].as_array().unwrap() {
        expected.insert(
            cd["name"].as_str().unwrap().into(),
            json!([
                f(&cd["amplitude_m"], 3),
                f(&cd["frequency_hz"], 5),
                cd["quality"]["status"]
            ]),
        );
    }
    for p in r["pairs"].as_array().unwrap() {
        let pair = format!(
            "pair {}-{}",
            p["conductors"][0].as_str().unwrap(),
            p["conductors"][1].as_str().unwrap()
        );
        expected.insert(pair, json!([f(&p["min_spacing_m"], 3)]));
    }
    assert_eq!(
        page,
        Value::Object(expected),
        "the page against gallop measure"
    );
    // Something was measured (not a table of "not measurable").
    assert!(
        page["B"][0].as_str().unwrap().parse::<f64>().is_ok(),
        "{page}"
    );

    // A second browser on the same run sees the same state and numbers.
    let c2 = browser(dport, &root.join("profile-2")).await;
    c2.goto(&format!("{base}/?token={TOKEN}#/run/{id}"))
        .await
        .unwrap();
    until(
        &c2,
        "return !document.getElementById('result').hidden",
        "the result in browser 2",
        120,
    )
    .await;
    assert_eq!(shown(&c2).await, page);
    shot(&c2, &shots, "6-second-browser").await;
    // Without the token a fresh browser gets nothing.
    let c3 = browser(dport, &root.join("profile-3")).await;
    c3.goto(&format!("{base}/")).await.unwrap();
    let body = js(&c3, "return document.body.innerText").await;
    assert!(body.as_str().unwrap().contains("401"), "{body}");
    for cl in [c, c2, c3] {
        cl.close().await.unwrap();
    }
}

/// A live source in the browser: the simulator as the box's camera, tapped on its snapshot,
/// monitored with an amplitude alarm; the dashboard's rolling estimate, the alarm banner and
/// then, once stopped, the result are the run's own report.json.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_source_in_the_browser_shows_rolling_estimates_and_raises_the_alarm() {
    let root = tmp("serve-browser-live");
    let shots = root.join("screenshots");
    std::fs::create_dir_all(&shots).unwrap();
    let data = root.join("data");
    std::fs::create_dir_all(&data).unwrap();
    // The simulator's frame 0 and its truth, for where the taps go.
    let first = root.join("frame0");
    simulate("lianyungang", 1, &[], &first);
    let taps = truth_taps(&first);
    let (_serve, port) = start_serve(&data, &["--live", "sim:lianyungang"]);
    let (_driver, dport) = start_chromedriver();
    let c = browser(dport, &root.join("profile")).await;
    let base = format!("http://127.0.0.1:{port}");
    c.goto(&format!("{base}/?token={TOKEN}")).await.unwrap();
    until(
        &c,
        "return !!document.querySelector('[data-live=\"sim:lianyungang\"]')",
        "the live source",
        60,
    )
    .await;
    shot(&c, &shots, "1-sources").await;
    click(&c, "[data-live=\"sim:lianyungang\"]").await;
    until(
        &c,
        "return document.getElementById('setup-canvas').width === 1280",
        "the snapshot",
        60,
    )
    .await;
    // Suggestions on a live source: found on a new snapshot and a second of motion after it.
    suggest_and_clear(&c, &shots, "1b-suggested").await;
    tap_each(&c, &taps).await;
    assert_eq!(
        js(&c, "return S.preview.conductors.map((p) => p.name)").await,
        json!(["A", "B", "C"])
    );
    click(&c, "#conductors li[data-tap='1'] button").await;
    // Touch controls only: an amplitude alarm at 1.5 m, a 20 s window, 30 s of simulation.
    for _ in 0..3 {
        click(&c, "[data-setting=alarm_amplitude_m] .plus").await;
    }
    for _ in 0..2 {
        click(&c, "[data-setting=window_s] .minus").await;
    }
    click(&c, "[data-setting=seconds] .minus").await;
    assert_eq!(
        js(
            &c,
            "return [S.settings.alarm_amplitude_m, S.monitor.window_s, S.monitor.seconds, S.laser]"
        )
        .await,
        json!([1.5, 20, 30, 1])
    );
    shot(&c, &shots, "2-taps").await;
    click(&c, "#start").await;
    until(
        &c,
        "return location.hash.startsWith('#/run/') && !document.getElementById('dash').hidden",
        "the live view",
        30,
    )
    .await;
    until(
        &c,
        "return Number(document.getElementById('live-canvas').dataset.overlays || 0) >= 5",
        "live overlays",
        60,
    )
    .await;
    // The gallop is 2.2-2.3 m: past 1.5 m in two estimates in a row, the alarm is raised.
    until(&c, "return !document.getElementById('alarm').hidden && S.run.monitor.active_alarms.length === 3", "the alarm banner", 90).await;
    let banner = js(&c, "return document.getElementById('alarm').textContent").await;
    assert!(
        banner
            .as_str()
            .unwrap()
            .contains("ALARM amplitude: conductor B"),
        "{banner}"
    );
    // The dashboard's spectrum: each conductor's, peaking at the 0.3 Hz gallop.
    let peaks = js(
        &c,
        "return S.run.monitor.spectrum.map((s) => s.frequency_hz[s.amplitude_m.indexOf(Math.max(...s.amplitude_m))])",
    )
    .await;
    let peaks = peaks.as_array().unwrap();
    assert_eq!(peaks.len(), 3, "{peaks:?}");
    assert!(
        peaks
            .iter()
            .all(|f| (f.as_f64().unwrap() - 0.3).abs() < 0.06),
        "{peaks:?}"
    );
    let live = shown_in(&c, "#live-summary").await;
    assert!(
        live["B"][0].as_str().unwrap().parse::<f64>().unwrap() > 1.5,
        "{live}"
    );
    shot(&c, &shots, "3-dashboard").await;
    js(
        &c,
        "document.getElementById('dash').scrollIntoView(); return true",
    )
    .await;
    shot(&c, &shots, "3b-dashboard-panel").await;
    // Stop: the last estimate becomes the result.
    click(&c, "#stop").await;
    until(
        &c,
        "return !document.getElementById('result').hidden",
        "the result",
        120,
    )
    .await;
    js(
        &c,
        "document.getElementById('result').scrollIntoView(); return true",
    )
    .await;
    shot(&c, &shots, "4-result").await;
    let id = js(&c, "return S.run.id")
        .await
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(js(&c, "return S.run.status").await, json!("done"));
    let line: Vec<String> =
        serde_json::from_value(js(&c, "return S.run.command_line").await).unwrap();
    assert_eq!(&line[..3], ["gallop", "monitor", "sim:lianyungang"]);
    for w in [
        ["--window-s", "20"],
        ["--seconds", "30"],
        ["--alarm-amplitude-m", "1.5"],
        ["--laser-conductor", "1"],
    ] {
        assert!(line.windows(2).any(|x| x == w), "{w:?} in {line:?}");
    }
    // The run's report.json, fetched as the page fetched it.
    let report = js(
        &c,
        &format!("return fetch('/api/runs/{id}/files/report.json').then((r) => r.json())"),
    )
    .await;
    let f = |v: &Value, d: usize| match v.as_f64() {
        Some(x) => format!("{x:.d$}"),
        None => "not measurable".to_string(),
    };
    let mut expected = serde_json::Map::new();
    for cd in report["conductors"].as_array().unwrap() {
        expected.insert(
            cd["name"].as_str().unwrap().into(),
            json!([
                f(&cd["amplitude_m"], 3),
                f(&cd["frequency_hz"], 5),
                cd["quality"]["status"]
            ]),
        );
    }
    let result = shown_in(&c, "#summary").await;
    let conductors: serde_json::Map<String, Value> = result
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| !k.starts_with("pair "))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    assert_eq!(
        Value::Object(conductors),
        Value::Object(expected.clone()),
        "the result against report.json"
    );
    // The dashboard's last estimate is that same report.
    assert_eq!(
        shown_in(&c, "#live-summary").await,
        Value::Object(expected),
        "the last estimate against report.json"
    );
    assert!(
        report["alarms"].as_array().unwrap().len() >= 3,
        "{}",
        report["alarms"]
    );
    c.close().await.unwrap();
}

/// Types `text` into the form field `name`.
async fn fill(c: &Client, name: &str, text: &str) {
    c.find(Locator::Css(&format!("#upload-form input[name={name}]")))
        .await
        .unwrap()
        .send_keys(text)
        .await
        .unwrap();
}

/// Opens the upload form, gives it `video` and the text `fields`, (a screenshot into
/// `shots`) and submits it.
async fn upload(c: &Client, video: &Path, fields: &[(&str, &str)], shots: Option<&Path>) {
    click(c, "#upload-box summary").await;
    c.find(Locator::Css("#upload-form input[name=video]"))
        .await
        .unwrap()
        .send_keys(video.to_str().unwrap())
        .await
        .unwrap();
    for (name, v) in fields {
        fill(c, name, v).await;
    }
    if let Some(dir) = shots {
        shot(c, dir, "1-form").await;
    }
    click(c, "#upload-form button[type=submit]").await;
}

/// The upload form in a browser: a field recording (H.264) with a constant attitude and a lens
/// instead of a calibration, imported as `gallop import` does and opened for tapping; the
/// same name again is refused, and said so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_uploaded_through_the_form_is_imported_and_opened() {
    let root = tmp("serve-browser-upload");
    let shots = root.join("screenshots");
    std::fs::create_dir_all(&shots).unwrap();
    let data = root.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let sim = root.join("sim");
    simulate(
        "table5-30",
        50,
        &[
            "--set",
            "camera.width_px=640",
            "--set",
            "camera.height_px=360",
        ],
        &sim,
    );
    let video = root.join("field recording.mp4");
    let enc = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", "25", "-i"])
        .arg(sim.join("frames/%06d.png"))
        .args([
            "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p", "-b:v", "2M",
        ])
        .arg(&video)
        .status()
        .unwrap();
    assert!(enc.success());
    let (_serve, port) = start_serve(&data, &[]);
    let (_driver, dport) = start_chromedriver();
    let c = browser(dport, &root.join("profile")).await;
    c.goto(&format!("http://127.0.0.1:{port}/?token={TOKEN}"))
        .await
        .unwrap();
    until(
        &c,
        "return !!document.getElementById('upload-box')",
        "the home page",
        60,
    )
    .await;
    let fields = [
        ("name", "field-1"),
        ("range_m", "120"),
        ("pitch_deg", "30"),
        ("yaw_deg", "0"),
        ("focal_mm", "8"),
        ("pixel_um", "5.86"),
    ];
    upload(&c, &video, &fields, Some(&shots)).await;
    until(
        &c,
        "return location.hash === '#/capture/field-1' && document.getElementById('setup-canvas').width === 640",
        "the imported capture's frame 0",
        120,
    )
    .await;
    shot(&c, &shots, "2-imported").await;
    assert!(data.join("field-1/capture.json").is_file());
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("field-1/capture.json")).unwrap())
            .unwrap();
    assert_eq!(meta["fps"], json!(25.0));
    // The same name again: refused, with the reason on the page; nothing is replaced.
    c.goto(&format!("http://127.0.0.1:{port}/#/"))
        .await
        .unwrap();
    until(
        &c,
        "return !!document.querySelector('[data-capture=field-1]')",
        "the capture list",
        60,
    )
    .await;
    upload(&c, &video, &fields[..2], None).await;
    until(
        &c,
        "return !document.getElementById('toast').hidden && document.getElementById('toast').textContent.includes('upload refused')",
        "the refusal",
        60,
    )
    .await;
    let toast = js(&c, "return document.getElementById('toast').textContent").await;
    assert!(
        toast.as_str().unwrap().contains("exists already"),
        "{toast}"
    );
    shot(&c, &shots, "3-refused").await;
    c.close().await.unwrap();
}
