//! `gallop serve`'s API and its defences, over raw HTTP (a client library would normalise
//! the `..` and `%2e%2e` paths these tests must send as written): the token, every path
//! parameter against traversal and symlinks, the upload limit, and a run's result equal to
//! `gallop measure`'s.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const TOKEN: &str = "test-token-0123456789";

mod common;
use common::{gallop, scratch, with_out};

/// A small capture (table5-30 at 640x360, 4 s), made once.
fn small_capture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("serve-api-capture");
        let st = gallop()
            .args([
                "simulate",
                "--preset",
                "table5-30",
                "--force",
                "--frames",
                "100",
            ])
            .args([
                "--no-masks",
                "--set",
                "camera.width_px=640",
                "--set",
                "camera.height_px=360",
            ])
            .args(["--set", "camera.pixel_um=11.72", "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        dir
    })
}

/// A running `gallop serve`; stopped on drop.
struct Server {
    child: Child,
    port: u16,
    data: PathBuf,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &p);
        } else {
            std::fs::copy(e.path(), p).unwrap();
        }
    }
}

/// Starts a server on a free loopback port over a data folder holding the small capture as
/// `cap`, and a capture outside it reachable only through the symlink `escape`.
fn serve(name: &str, extra: &[&str]) -> Server {
    let root = scratch(name);
    let data = root.join("data");
    copy_dir(small_capture(), &data.join("cap"));
    copy_dir(small_capture(), &root.join("outside"));
    std::os::unix::fs::symlink(root.join("outside"), data.join("escape")).unwrap();
    let mut child = gallop()
        .args(["serve", "--bind", "127.0.0.1:0", "--data"])
        .arg(&data)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    let port = loop {
        line.clear();
        if out.read_line(&mut line).unwrap() == 0 {
            let mut err = String::new();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            panic!("gallop serve ended: {err}");
        }
        if let Some(addr) = line.trim().strip_prefix("gallop serve: listening on ") {
            break addr.rsplit(':').next().unwrap().parse().unwrap();
        }
    };
    // Keep reading its output so a full pipe never blocks it.
    std::thread::spawn(move || {
        let mut sink = String::new();
        let _ = out.read_to_string(&mut sink);
    });
    Server { child, port, data }
}

/// One HTTP/1.1 exchange, the path sent exactly as given: (status, headers, body).
fn http(
    port: u16,
    method: &str,
    path: &str,
    headers: &[&str],
    body: &[u8],
) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n");
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    if !headers.iter().any(|h| h.starts_with("Content-Length")) {
        req.push_str(&format!("Content-Length: {}\r\n", body.len()));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    // A server may answer (413) before reading the whole body and close: not an error here.
    let _ = s.write_all(body);
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let text_end = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("no HTTP head");
    let head = String::from_utf8_lossy(&raw[..text_end]).to_string();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    let mut body = raw[text_end + 4..].to_vec();
    if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        body = dechunk(&body);
    }
    (status, head, body)
}

/// A POST whose body is written on another thread in chunks (no declared length) while the
/// answer is read: the server may refuse it part way through.
fn post_chunked(port: u16, path: &str, headers: &[&str], body: Vec<u8>) -> u16 {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let mut req = format!("POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nTransfer-Encoding: chunked\r\n");
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    let mut w = s.try_clone().unwrap();
    let writer = std::thread::spawn(move || {
        for part in body.chunks(64 << 10) {
            if w.write_all(format!("{:x}\r\n", part.len()).as_bytes())
                .is_err()
                || w.write_all(part).is_err()
                || w.write_all(b"\r\n").is_err()
            {
                return;
            }
        }
        let _ = w.write_all(b"0\r\n\r\n");
    });
    let mut head = Vec::new();
    let mut byte = [0u8; 1];
    while !head.ends_with(b"\r\n\r\n") && s.read(&mut byte).unwrap_or(0) == 1 {
        head.push(byte[0]);
    }
    let _ = s.shutdown(std::net::Shutdown::Both);
    let _ = writer.join();
    String::from_utf8_lossy(&head)
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap()
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(eol) = b.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let n = usize::from_str_radix(std::str::from_utf8(&b[..eol]).unwrap().trim(), 16).unwrap();
        if n == 0 {
            return out;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
        b = &b[eol + 4 + n..];
    }
}

fn auth() -> String {
    format!("Authorization: Bearer {TOKEN}")
}

fn json(body: &[u8]) -> serde_json::Value {
    serde_json::from_slice(body)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(body)))
}

#[test]
fn a_non_loopback_bind_without_a_token_is_refused_at_start() {
    let out = gallop()
        .args(["serve", "--bind", "0.0.0.0:0", "--data", "."])
        .env_remove("GALLOP_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--bind 0.0.0.0:0") && err.contains("--token"),
        "{err}"
    );
    let out = gallop()
        .args([
            "serve",
            "--bind",
            "0.0.0.0:0",
            "--data",
            ".",
            "--token",
            "short",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--token: 12-128"));
}

#[test]
fn every_request_needs_the_token() {
    let s = serve("serve-token", &["--token", TOKEN]);
    let p = s.port;
    for path in [
        "/",
        "/api/captures",
        "/api/captures/cap/frames/0.jpg",
        "/assets/app.js",
        "/nowhere",
    ] {
        assert_eq!(
            http(p, "GET", path, &[], b"").0,
            401,
            "{path} without a token"
        );
        assert_eq!(
            http(
                p,
                "GET",
                path,
                &["Authorization: Bearer wrong-token-0123456"],
                b""
            )
            .0,
            401,
            "{path} with a wrong token"
        );
    }
    // The WebSocket too (a browser cannot set its headers: the cookie carries it).
    let ws = [
        "Upgrade: websocket",
        "Connection: Upgrade",
        "Sec-WebSocket-Version: 13",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
    ];
    assert_eq!(http(p, "GET", "/api/runs/x/live", &ws, b"").0, 401);
    assert_eq!(http(p, "GET", "/api/captures", &[&auth()], b"").0, 200);
    // The printed URL's ?token= sets an HTTP-only cookie that works from then on.
    let (st, head, _) = http(p, "GET", &format!("/?token={TOKEN}"), &[], b"");
    assert_eq!(st, 200);
    assert!(
        head.contains(&format!("gallop_token={TOKEN}; Path=/; HttpOnly")),
        "{head}"
    );
    let cookie = format!("Cookie: gallop_token={TOKEN}");
    assert_eq!(http(p, "GET", "/api/captures", &[&cookie], b"").0, 200);
    assert_eq!(
        http(
            p,
            "GET",
            "/api/captures",
            &["Cookie: gallop_token=nope"],
            b""
        )
        .0,
        401
    );
}

#[test]
fn no_path_parameter_leaves_the_data_folder() {
    let s = serve("serve-traversal", &[]);
    let p = s.port;
    let (st, _, body) = http(p, "GET", "/api/captures", &[], b"");
    assert_eq!(st, 200);
    let names: Vec<String> = json(&body)["captures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["cap"], "the symlink out of --data is not listed");
    assert_eq!(
        http(p, "GET", "/api/captures/cap/frames/0.jpg", &[], b"").0,
        200
    );
    for bad in [
        "/api/captures/../frames/0.jpg",
        "/api/captures/%2e%2e/frames/0.jpg",
        "/api/captures/..%2f..%2fetc/frames/0.jpg",
        "/api/captures/%2fetc",
        "/api/captures/%2Ftmp%2Fserve-traversal%2Foutside",
        "/api/captures/escape",
        "/api/captures/escape/frames/0.jpg",
        "/api/captures/.gallop-runs",
        "/api/captures/cap/frames/..%2f..%2fcapture.json",
        "/api/runs/..%2fcap/files/report.json",
        "/api/runs/x/files/..%2f..%2fcap%2fcapture.json",
        "/assets/..%2f..%2fCargo.toml",
    ] {
        let (st, _, body) = http(p, "GET", bad, &[], b"");
        assert!(
            st == 404 || st == 400,
            "{bad}: {st} {}",
            String::from_utf8_lossy(&body)
        );
        assert!(
            !String::from_utf8_lossy(&body).contains("\"fps\""),
            "{bad} leaked a capture"
        );
    }
    // A job naming a calibration or site profile outside is refused by field.
    let job =
        r#"{"taps": [[320, 180]], "settings": {"calibration": "../../outside/capture.json"}}"#;
    let (st, _, body) = http(
        p,
        "POST",
        "/api/captures/cap/preview",
        &["Content-Type: application/json"],
        job.as_bytes(),
    );
    assert_eq!(st, 400);
    assert!(String::from_utf8_lossy(&body).contains("settings.calibration"));
    let job = r#"{"taps": [[320, 180]], "settings": {"site_profile": "escape"}}"#;
    let (st, _, _) = http(
        p,
        "POST",
        "/api/captures/cap/preview",
        &["Content-Type: application/json"],
        job.as_bytes(),
    );
    assert_eq!(st, 400);
    drop(s);
}

fn multipart(fields: &[(&str, Option<&str>, &[u8])]) -> (String, Vec<u8>) {
    let boundary = "gallopboundary7MA4YWxkTrZu0gW";
    let mut b = Vec::new();
    for (name, file, data) in fields {
        b.extend_from_slice(format!("--{boundary}\r\n").as_bytes());
        match file {
            Some(f) => b.extend_from_slice(
                format!("Content-Disposition: form-data; name=\"{name}\"; filename=\"{f}\"\r\nContent-Type: application/octet-stream\r\n\r\n").as_bytes(),
            ),
            None => b.extend_from_slice(format!("Content-Disposition: form-data; name=\"{name}\"\r\n\r\n").as_bytes()),
        }
        b.extend_from_slice(data);
        b.extend_from_slice(b"\r\n");
    }
    b.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    (
        format!("Content-Type: multipart/form-data; boundary={boundary}"),
        b,
    )
}

fn uploads_left(data: &Path) -> Vec<String> {
    std::fs::read_dir(data.join(".gallop-uploads"))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn uploads_are_limited_imported_and_leave_nothing_when_refused() {
    // 2 MB: the 3 MiB body below is over it, the 1.2 MB recording under it.
    let s = serve("serve-upload", &["--max-upload-mb", "2"]);
    let p = s.port;
    // Over the limit, declared: 413 before the body is read.
    let big = vec![7u8; 3 << 20];
    let (ct, body) = multipart(&[("name", None, b"big"), ("video", Some("big.mp4"), &big)]);
    let len = format!("Content-Length: {}", body.len());
    let (st, _, msg) = http(p, "POST", "/api/uploads", &[&ct, &len], b"");
    assert_eq!(st, 413, "{}", String::from_utf8_lossy(&msg));
    // Over the limit, undeclared (streamed): 413 once it passes the limit.
    assert_eq!(post_chunked(p, "/api/uploads", &[&ct], body), 413);
    std::thread::sleep(Duration::from_millis(300));
    assert!(!s.data.join("big").exists());
    assert!(
        uploads_left(&s.data).is_empty(),
        "{:?}",
        uploads_left(&s.data)
    );
    // A bad name, a missing video, an unknown field: 400 naming it, nothing left.
    let (ct, body) = multipart(&[("name", None, b"../evil"), ("video", Some("v.mp4"), b"x")]);
    let (st, _, msg) = http(p, "POST", "/api/uploads", &[&ct], &body);
    assert_eq!(st, 400);
    assert!(
        String::from_utf8_lossy(&msg).contains("name:"),
        "{}",
        String::from_utf8_lossy(&msg)
    );
    let (ct, body) = multipart(&[("name", None, b"x"), ("shell", None, b"rm -rf /")]);
    let (st, _, msg) = http(p, "POST", "/api/uploads", &[&ct], &body);
    assert_eq!(st, 400);
    assert!(
        String::from_utf8_lossy(&msg).contains("\\\"shell\\\""),
        "{}",
        String::from_utf8_lossy(&msg)
    );
    // A real recording: the small capture's frames as H.264, constant sensors, a lens.
    let video = s.data.parent().unwrap().join("rec.mp4");
    let enc = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", "25", "-i"])
        .arg(small_capture().join("frames/%06d.png"))
        .args([
            "-c:v", "libx264", "-preset", "veryfast", "-pix_fmt", "yuv420p", "-crf", "18",
        ])
        .arg(&video)
        .status()
        .unwrap();
    assert!(enc.success());
    let bytes = std::fs::read(&video).unwrap();
    assert!(
        bytes.len() < 1_900_000,
        "the test recording grew to {} bytes, near the 2 MB limit",
        bytes.len()
    );
    let (ct, body) = multipart(&[
        ("name", None, b"field-1"),
        ("video", Some("rec.mp4"), &bytes),
        ("range_m", None, b"120"),
        ("pitch_deg", None, b"30"),
        ("yaw_deg", None, b"0"),
        ("focal_mm", None, b"8"),
        ("pixel_um", None, b"5.86"),
    ]);
    let (st, _, msg) = http(p, "POST", "/api/uploads", &[&ct], &body);
    assert_eq!(st, 201, "{}", String::from_utf8_lossy(&msg));
    assert_eq!(json(&msg)["capture"], "field-1");
    assert!(s.data.join("field-1/capture.json").is_file());
    assert!(uploads_left(&s.data).is_empty());
    let (_, _, list) = http(p, "GET", "/api/captures", &[], b"");
    let list = json(&list);
    let c = list["captures"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "field-1")
        .unwrap();
    assert_eq!(
        (c["width_px"].as_u64(), c["frames"].as_u64()),
        (Some(640), Some(100))
    );
    // The same name again is refused.
    let (st, _, _) = http(p, "POST", "/api/uploads", &[&ct], &body);
    assert_eq!(st, 400);
}

/// The frame-0 tap of table5-30 at 640x360: a point on its one conductor (from the truth).
fn truth_tap(dir: &Path) -> [f64; 2] {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let pts = truth["frames"][0]["centrelines"][0]["points_px"]
        .as_array()
        .unwrap();
    let p = &pts[pts.len() / 2];
    [
        p[0].as_f64().unwrap().round(),
        p[1].as_f64().unwrap().round() + 2.0,
    ]
}

#[test]
fn a_run_gives_measures_report_and_refuses_bad_jobs() {
    let s = serve("serve-run", &[]);
    let p = s.port;
    let tap = truth_tap(small_capture());
    let ctj = "Content-Type: application/json";
    // A tap off every conductor: 422 naming the tap.
    let (st, _, msg) = http(
        p,
        "POST",
        "/api/captures/cap/preview",
        &[ctj],
        br#"{"taps": [[5, 5]]}"#,
    );
    assert_eq!(st, 422, "{}", String::from_utf8_lossy(&msg));
    assert!(String::from_utf8_lossy(&msg).contains("tap 0"));
    let (st, _, msg) = http(
        p,
        "POST",
        "/api/runs",
        &[ctj],
        br#"{"capture": "cap", "job": {"taps": [[1, 2]], "names": ["A", "B"]}}"#,
    );
    assert_eq!(st, 400);
    assert!(String::from_utf8_lossy(&msg).contains("names: 2 names for 1 taps"));
    // The preview snaps the tap onto the wire and traces it across the image.
    let job = format!(
        r#"{{"taps": [[{}, {}]], "names": ["$(touch PWNED)"]}}"#,
        tap[0], tap[1]
    );
    let (st, _, body) = http(
        p,
        "POST",
        "/api/captures/cap/preview",
        &[ctj],
        job.as_bytes(),
    );
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&body));
    let pv = json(&body);
    let c = &pv["conductors"][0];
    assert_eq!(c["name"], "$(touch PWNED)");
    assert!(c["moved_px"].as_f64().unwrap() < 4.0, "{c}");
    let line = c["line_px"].as_array().unwrap();
    let span = line.last().unwrap()[0].as_f64().unwrap() - line[0][0].as_f64().unwrap();
    assert!(span > 400.0, "traced {span} px of 640");
    // The run: same report as `gallop measure` with the same taps and names.
    let body = format!(r#"{{"capture": "cap", "job": {job}}}"#);
    let (st, _, started) = http(p, "POST", "/api/runs", &[ctj], body.as_bytes());
    assert_eq!(st, 201, "{}", String::from_utf8_lossy(&started));
    let id = json(&started)["id"].as_str().unwrap().to_string();
    let state = wait_for_end(p, &id, Duration::from_secs(300));
    assert_eq!(state["status"], "done", "{state}");
    assert!(state["analysed"].as_u64().unwrap() >= 49);
    let (st, _, report) = http(
        p,
        "GET",
        &format!("/api/runs/{id}/files/report.json"),
        &[],
        b"",
    );
    assert_eq!(st, 200);
    let served = json(&report);
    let out = s.data.parent().unwrap().join("measured");
    let m = gallop()
        .arg("measure")
        .arg(small_capture())
        .args([
            "--click",
            &format!("{},{}", tap[0], tap[1]),
            "--names",
            "$(touch PWNED)",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    // Its exit code says how good the result is; the report is what is compared.
    assert!(
        out.join("report.json").is_file(),
        "{}",
        String::from_utf8_lossy(&m.stderr)
    );
    let measured: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for key in [
        "status",
        "conductors",
        "pairs",
        "min_spacing",
        "alarms",
        "warnings",
    ] {
        assert_eq!(served[key], measured[key], "{key} differs");
    }
    assert!(!Path::new("PWNED").exists() && !s.data.join("PWNED").exists());
    // The command line shown for it is measure's.
    let line: Vec<String> = serde_json::from_value(state["command_line"].clone()).unwrap();
    assert_eq!(&line[..2], ["gallop", "measure"]);
    assert!(line.contains(&"--click".to_string()));
    // A run stopped by the operator ends as stopped, saying so.
    let (st, _, started) = http(p, "POST", "/api/runs", &[ctj], body.as_bytes());
    assert_eq!(st, 201);
    let id2 = json(&started)["id"].as_str().unwrap().to_string();
    assert_eq!(
        http(p, "POST", &format!("/api/runs/{id2}/stop"), &[], b"").0,
        200
    );
    let t0 = Instant::now();
    let stopped = loop {
        let (_, _, b) = http(p, "GET", &format!("/api/runs/{id2}"), &[], b"");
        let st = json(&b);
        if st["status"] != "running" {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the stop was not heard"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(stopped["status"], "stopped", "{stopped}");
    assert!(stopped["error"]
        .as_str()
        .unwrap()
        .contains("stopped by the operator"));
    // Only the report files are served from the run's folder.
    assert_eq!(
        http(
            p,
            "GET",
            &format!("/api/runs/{id}/files/displacement.csv"),
            &[],
            b""
        )
        .0,
        200
    );
    assert_eq!(
        http(
            p,
            "GET",
            &format!("/api/runs/{id}/files/.gallop-output"),
            &[],
            b""
        )
        .0,
        404
    );
}

/// Polls a run until it is no longer running.
fn wait_for_end(p: u16, id: &str, limit: Duration) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let (_, _, b) = http(p, "GET", &format!("/api/runs/{id}"), &[], b"");
        let st = json(&b);
        if st["status"] != "running" {
            return st;
        }
        assert!(t0.elapsed() < limit, "run {id} did not end: {st}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The three lianyungang phases, tapped as `gallop demo` taps them.
const LIANYUNGANG_TAPS: &str = "[[514, 82], [513, 356], [513, 669]]";

#[test]
fn a_live_source_is_tapped_on_its_snapshot_and_monitored_as_gallop_monitor_does() {
    let s = serve("serve-live", &["--live", "sim:lianyungang"]);
    let p = s.port;
    let ctj = "Content-Type: application/json";
    let (st, _, b) = http(p, "GET", "/api/live", &[], b"");
    assert_eq!(st, 200);
    assert_eq!(json(&b)["sources"][0]["name"], "sim:lianyungang");
    // Only what the box was started with is opened: no other preset, no path, no URL.
    for bad in [
        "/api/live/sim:huaian",
        "/api/live/rtsp:%2f%2f10.0.0.1%2fs",
        "/api/live/..%2fcap",
        "/api/live/%2fdev%2fvideo0/frame.jpg",
    ] {
        assert_eq!(http(p, "GET", bad, &[], b"").0, 404, "{bad}");
    }
    let (st, _, b) = http(p, "GET", "/api/live/sim:lianyungang", &[], b"");
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&b));
    let info = json(&b);
    assert_eq!(
        (info["width_px"].as_u64(), info["frame"].as_u64()),
        (Some(1280), Some(0))
    );
    let (st, h, jpeg) = http(p, "GET", "/api/live/sim:lianyungang/frame.jpg", &[], b"");
    assert_eq!(st, 200);
    assert!(h.contains("image/jpeg") && jpeg.starts_with(&[0xff, 0xd8]));
    // The detector on the source: the three phases, on a new snapshot.
    let (st, _, b) = http(p, "GET", "/api/live/sim:lianyungang/detect", &[], b"");
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&b));
    let found = json(&b);
    let phases = found["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["label"] == "phase")
        .count();
    assert_eq!(phases, 3, "{found}");
    // Taps on the snapshot: snapped and named top down; one in the sky is refused.
    let job = format!(
        r#"{{"taps": {LIANYUNGANG_TAPS}, "settings": {{"laser_conductor": 1, "alarm_amplitude_m": 1.5}}}}"#
    );
    let (st, _, b) = http(
        p,
        "POST",
        "/api/live/sim:lianyungang/preview",
        &[ctj],
        job.as_bytes(),
    );
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&b));
    let names: Vec<String> = json(&b)["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["A", "B", "C"]);
    let (st, _, b) = http(
        p,
        "POST",
        "/api/live/sim:lianyungang/preview",
        &[ctj],
        br#"{"taps": [[640, 230]]}"#,
    );
    assert_eq!(st, 422, "{}", String::from_utf8_lossy(&b));
    // Bad starts name the field.
    for (body, needle) in [
        (
            format!(
                r#"{{"live": "sim:lianyungang", "job": {job}, "monitor": {{"every_s": 5, "window_s": 2}}}}"#
            ),
            "monitor.window_s",
        ),
        (
            format!(r#"{{"live": "sim:lianyungang", "capture": "cap", "job": {job}}}"#),
            "one of capture",
        ),
        (
            format!(r#"{{"capture": "cap", "job": {job}, "monitor": {{"every_s": 2}}}}"#),
            "monitor:",
        ),
        (
            format!(
                r#"{{"live": "sim:lianyungang", "job": {job}, "monitor": {{"every_s": 2, "shell": 1}}}}"#
            ),
            "unknown field",
        ),
    ] {
        let (st, _, b) = http(p, "POST", "/api/runs", &[ctj], body.as_bytes());
        let msg = String::from_utf8_lossy(&b);
        assert!(
            (400..=422).contains(&st) && msg.contains(needle),
            "{st} {msg}"
        );
    }
    // The run: rolling estimates, alarms, and the last estimate's report as its result (a
    // 12 s window holds 3.6 cycles of the 0.3 Hz gallop; 3 are needed).
    let monitor = r#"{"every_s": 2, "window_s": 12, "seconds": 16}"#;
    let body = format!(r#"{{"live": "sim:lianyungang", "job": {job}, "monitor": {monitor}}}"#);
    let (st, _, b) = http(p, "POST", "/api/runs", &[ctj], body.as_bytes());
    assert_eq!(st, 201, "{}", String::from_utf8_lossy(&b));
    let id = json(&b)["id"].as_str().unwrap().to_string();
    // One monitor per source.
    let (st, _, b) = http(p, "POST", "/api/runs", &[ctj], body.as_bytes());
    assert_eq!(st, 409, "{}", String::from_utf8_lossy(&b));
    let state = wait_for_end(p, &id, Duration::from_secs(120));
    assert_eq!(state["status"], "done", "{state}");
    assert!(state["live"].as_bool().unwrap());
    let m = &state["monitor"];
    assert!(m["estimates"].as_u64().unwrap() >= 5, "{m}");
    assert_eq!(
        m["history"].as_array().unwrap().len() as u64,
        m["estimates"].as_u64().unwrap()
    );
    let latest = &m["latest"];
    let active: Vec<&str> = m["active_alarms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["conductors"][0].as_str().unwrap())
        .collect();
    assert_eq!(active, ["A", "B", "C"], "amplitudes over 1.5 m alarm: {m}");
    for d in m["displacement"].as_array().unwrap() {
        let t = d["t_s"].as_array().unwrap();
        let span = t.last().unwrap().as_f64().unwrap() - t[0].as_f64().unwrap();
        assert!(span <= 12.0 + 1e-9 && span > 10.0, "{span}");
    }
    let (st, _, report) = http(
        p,
        "GET",
        &format!("/api/runs/{id}/files/report.json"),
        &[],
        b"",
    );
    assert_eq!(st, 200);
    let served = json(&report);
    for (c, r) in latest["conductors"]
        .as_array()
        .unwrap()
        .iter()
        .zip(served["conductors"].as_array().unwrap())
    {
        assert_eq!(c["name"], r["name"]);
        assert_eq!(c["amplitude_m"], r["amplitude_m"]);
        assert_eq!(c["frequency_hz"], r["frequency_hz"]);
    }
    assert_eq!(
        http(
            p,
            "GET",
            &format!("/api/runs/{id}/files/report.html"),
            &[],
            b""
        )
        .0,
        200
    );
    // ... and that report is `gallop monitor`'s with the command line the run shows (the
    // simulator as fast as it renders: the same frames when the live run dropped none).
    let line: Vec<String> = serde_json::from_value(state["command_line"].clone()).unwrap();
    assert_eq!(&line[..3], ["gallop", "monitor", "sim:lianyungang"]);
    let out = s.data.parent().unwrap().join("monitored");
    let argv = with_out(&line, &out);
    let run = gallop().args(&argv).arg("--fast").output().unwrap();
    assert!(
        out.join("report.json").is_file(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let cli: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    if m["dropped"] == 0 {
        for key in ["status", "conductors", "pairs", "min_spacing", "alarms"] {
            assert_eq!(served[key], cli[key], "{key} differs from gallop monitor's");
        }
    } else {
        // Said, not failed: under load a live source drops frames by design.
        let _ = writeln!(
            std::io::stderr(),
            "the live run dropped {} frames: not compared with gallop monitor --fast",
            m["dropped"]
        );
    }
}

/// One HTTPS exchange with a client trusting only `root`: the status line and the body, or
/// the TLS error.
fn https(
    port: u16,
    path: &str,
    headers: &[&str],
    root: &rcgen::Certificate,
) -> Result<(u16, String), String> {
    use std::sync::Arc;
    let mut roots = rustls::RootCertStore::empty();
    roots.add(root.der().clone()).unwrap();
    // ring, as the server uses (see serve's lib.rs); its lack of post-quantum key exchange
    // is what the deprecation is about, and is irrelevant to a loopback test.
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    let config = rustls::ClientConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let conn = rustls::ClientConnection::new(Arc::new(config), name).unwrap();
    let sock = TcpStream::connect(("127.0.0.1", port)).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let mut tls = rustls::StreamOwned::new(conn, sock);
    let mut req = format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    req.push_str("\r\n");
    tls.write_all(req.as_bytes()).map_err(|e| e.to_string())?;
    let mut buf = Vec::new();
    // A server closing without close_notify ends the read with an error after the response.
    if let Err(e) = tls.read_to_end(&mut buf) {
        if buf.is_empty() {
            return Err(e.to_string());
        }
    }
    let text = String::from_utf8_lossy(&buf).into_owned();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("not HTTP: {text:?}"))?;
    Ok((status, text))
}

#[test]
fn tls_serves_https_with_the_token_and_nothing_in_the_clear() {
    let key = rcgen::KeyPair::generate().unwrap();
    let params = rcgen::CertificateParams::new(vec!["localhost".to_string()]).unwrap();
    let cert = params.self_signed(&key).unwrap();
    let dir = scratch("serve-tls-keys");
    let (cert_pem, key_pem) = (dir.join("box.pem"), dir.join("box.key"));
    std::fs::write(&cert_pem, cert.pem()).unwrap();
    std::fs::write(&key_pem, key.serialize_pem()).unwrap();
    let s = serve(
        "serve-tls",
        &[
            "--token",
            TOKEN,
            "--tls-cert",
            cert_pem.to_str().unwrap(),
            "--tls-key",
            key_pem.to_str().unwrap(),
        ],
    );
    let (st, body) = https(s.port, "/api/health", &[&auth()], &cert).unwrap();
    assert_eq!(st, 200, "{body}");
    assert!(body.contains("\"status\":\"ok\""), "{body}");
    assert_eq!(https(s.port, "/api/captures", &[], &cert).unwrap().0, 401);
    // A client that does not trust this certificate gets no connection at all.
    let other_key = rcgen::KeyPair::generate().unwrap();
    let other = rcgen::CertificateParams::new(vec!["localhost".to_string()])
        .unwrap()
        .self_signed(&other_key)
        .unwrap();
    let e = https(s.port, "/api/health", &[&auth()], &other).unwrap_err();
    assert!(e.to_lowercase().contains("certificate"), "{e}");
    // Plain HTTP to the https port gets no HTTP answer.
    let mut plain = TcpStream::connect(("127.0.0.1", s.port)).unwrap();
    plain
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    plain
        .write_all(
            format!(
                "GET /api/health HTTP/1.1\r\nHost: x\r\n{}\r\nConnection: close\r\n\r\n",
                auth()
            )
            .as_bytes(),
        )
        .unwrap();
    let mut buf = Vec::new();
    let _ = plain.read_to_end(&mut buf);
    assert!(!String::from_utf8_lossy(&buf).contains("\"status\":\"ok\""));
    assert!(!buf.starts_with(b"HTTP/1.1 200"));
}
