//! `gallop bench serve`: the web terminal's targets, measured end to end against a real
//! `gallop serve` on loopback: a tap's prompt and traced line back within 200 ms, each
//! frame's overlay on the WebSocket within 150 ms of its analysis, and the live view within a
//! 2 Mbit/s link (overlays and the preview JPEGs the page fetches).

use anyhow::{bail, Context};
use futures_util::StreamExt;
use gallop_eval::perf::quantile;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Arguments of `gallop bench serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Simulator preset measured (its phases tapped at the truth's pixels).
    #[arg(long, default_value = "lianyungang")]
    pub preset: String,
    /// Frames of the simulated capture.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Tap previews timed (after one that decodes frame 0).
    #[arg(long, default_value_t = 20)]
    pub previews: usize,
    /// Budget for a tap's answer (95th percentile), milliseconds.
    #[arg(long, default_value_t = 200.0)]
    pub tap_budget_ms: f64,
    /// Budget for an overlay's arrival after its frame's analysis (95th percentile), ms.
    #[arg(long, default_value_t = 150.0)]
    pub overlay_budget_ms: f64,
    /// The tablet's link, Mbit/s.
    #[arg(long, default_value_t = 2.0)]
    pub link_mbit_s: f64,
}

struct Server(Child, u16);
impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_server(data: &Path) -> anyhow::Result<Server> {
    let mut child = Command::new(std::env::current_exe()?)
        .args(["serve", "--bind", "127.0.0.1:0", "--data"])
        .arg(data)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("starting gallop serve")?;
    let mut out = BufReader::new(child.stdout.take().context("no stdout")?);
    let mut line = String::new();
    loop {
        line.clear();
        if out.read_line(&mut line)? == 0 {
            bail!("gallop serve ended before listening");
        }
        if let Some(a) = line.trim().strip_prefix("gallop serve: listening on ") {
            let port = a.rsplit(':').next().unwrap_or("").parse()?;
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = out.read_to_string(&mut s);
            });
            return Ok(Server(child, port));
        }
    }
}

/// One HTTP/1.1 exchange on loopback: (status, body). Written by hand: the binary has no HTTP
/// client, and a dozen lines over a TcpStream time exactly what is asked.
fn http(port: u16, method: &str, path: &str, body: &str) -> anyhow::Result<(u16, Vec<u8>)> {
    let mut s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(60)))?;
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw)?;
    let end = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .context("no HTTP head")?;
    let head = String::from_utf8_lossy(&raw[..end]).to_string();
    let status = head.split(' ').nth(1).unwrap_or("0").parse()?;
    let mut body = raw[end + 4..].to_vec();
    if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        body = dechunk(&body);
    }
    Ok((status, body))
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = b.windows(2).position(|w| w == b"\r\n") {
        let n = std::str::from_utf8(&b[..eol])
            .ok()
            .and_then(|h| usize::from_str_radix(h.trim(), 16).ok())
            .unwrap_or(0);
        if n == 0 || b.len() < eol + 4 + n {
            break;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
        b = &b[eol + 4 + n..];
    }
    out
}

/// A tap 3 px below each conductor's truth centreline at mid-image.
fn truth_taps(dir: &Path) -> anyhow::Result<Vec<[f64; 2]>> {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json"))?)?;
    let width = truth["frames"][0]["centrelines"][0]["points_px"]
        .as_array()
        .and_then(|p| p.last())
        .and_then(|p| p[0].as_f64())
        .unwrap_or(1280.0);
    let mut taps = Vec::new();
    for c in truth["frames"][0]["centrelines"]
        .as_array()
        .context("truth")?
    {
        let pts = c["points_px"].as_array().context("truth points")?;
        let p = pts
            .iter()
            .filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?]))
            .min_by(|a, b| {
                (a[0] - width / 2.0)
                    .abs()
                    .total_cmp(&(b[0] - width / 2.0).abs())
            })
            .context("empty centreline")?;
        taps.push([p[0].round(), p[1].round() + 3.0]);
    }
    Ok(taps)
}

fn now_ms() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1e3)
        .unwrap_or(0.0)
}

/// What the WebSocket brought during one run.
#[derive(Default)]
struct Live {
    overlay_latency_ms: Vec<f64>,
    ws_bytes: usize,
    preview_bytes: usize,
    previews: usize,
    wall_s: f64,
    status: String,
}

async fn watch_run(port: u16, id: &str) -> anyhow::Result<Live> {
    let url = format!("ws://127.0.0.1:{port}/api/runs/{id}/live");
    let (mut ws, _) = tokio_tungstenite::connect_async(url.as_str())
        .await
        .context("connecting the live WebSocket")?;
    let mut live = Live::default();
    let t0 = Instant::now();
    let mut fetched = 0u64;
    while let Some(msg) = ws.next().await {
        let msg = msg?;
        let text = match msg {
            tokio_tungstenite::tungstenite::Message::Text(t) => t.to_string(),
            tokio_tungstenite::tungstenite::Message::Close(_) => break,
            _ => continue,
        };
        let arrived = now_ms();
        live.ws_bytes += text.len();
        let ev: serde_json::Value = serde_json::from_str(&text)?;
        match ev["type"].as_str() {
            Some("overlay") => {
                if let Some(t) = ev["analysed_unix_ms"].as_f64() {
                    live.overlay_latency_ms.push(arrived - t);
                }
            }
            // The page fetches each new preview frame; so does this.
            Some("preview") => {
                let seq = ev["seq"].as_u64().unwrap_or(0);
                if seq > fetched {
                    let path = format!("/api/runs/{id}/frame.jpg");
                    let (_, jpeg) =
                        tokio::task::spawn_blocking(move || http(port, "GET", &path, "")).await??;
                    live.preview_bytes += jpeg.len();
                    live.previews += 1;
                    fetched = seq;
                }
            }
            Some("state") if ev["status"] != "running" => {
                live.status = ev["status"].as_str().unwrap_or("").to_string();
                break;
            }
            _ => {}
        }
    }
    live.wall_s = t0.elapsed().as_secs_f64();
    Ok(live)
}

fn row(what: &str, value: String, budget: String, pass: bool) -> bool {
    outln!(
        "| {what:<46} | {value:>14} | {budget:>10} | {} |",
        if pass { "PASS" } else { "FAIL" }
    );
    pass
}

/// Runs the benchmark; fails when a target is missed.
pub fn run(args: Args) -> anyhow::Result<()> {
    let tmp = tempfile::tempdir()?;
    let data: PathBuf = tmp.path().join("data");
    let cap = data.join(&args.preset);
    let st = Command::new(std::env::current_exe()?)
        .args([
            "simulate",
            "--preset",
            &args.preset,
            "--no-masks",
            "--frames",
        ])
        .arg(args.frames.to_string())
        .arg("--out")
        .arg(&cap)
        .output()?;
    if !st.status.success() {
        bail!("simulate: {}", String::from_utf8_lossy(&st.stderr));
    }
    let taps = truth_taps(&cap)?;
    let server = start_server(&data)?;
    let port = server.1;
    let job = serde_json::json!({ "taps": taps });
    let preview_path = format!("/api/captures/{}/preview", args.preset);
    let t = Instant::now();
    let (st, body) = http(port, "POST", &preview_path, &job.to_string())?;
    if st != 200 {
        bail!("preview refused: {}", String::from_utf8_lossy(&body));
    }
    let cold_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut tap_ms = Vec::new();
    for _ in 0..args.previews {
        let t = Instant::now();
        let (st, _) = http(port, "POST", &preview_path, &job.to_string())?;
        if st != 200 {
            bail!("preview answered {st}");
        }
        tap_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let start = serde_json::json!({ "capture": args.preset, "job": job });
    let (st, body) = http(port, "POST", "/api/runs", &start.to_string())?;
    if st != 201 {
        bail!("run refused: {}", String::from_utf8_lossy(&body));
    }
    let state: serde_json::Value = serde_json::from_slice(&body)?;
    let id = state["id"].as_str().context("no run id")?.to_string();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let live = rt.block_on(watch_run(port, &id))?;
    drop(server);
    if live.status != "done" {
        bail!("the run ended {}", live.status);
    }
    let mbit_s = (live.ws_bytes + live.preview_bytes) as f64 * 8.0 / 1e6 / live.wall_s.max(1e-9);
    let q = |v: &[f64], p: f64| quantile(v, p);
    outln!(
        "gallop bench serve: {} ({} frames, {} conductors), {} previews, one run of {:.1} s",
        args.preset,
        args.frames,
        taps.len(),
        args.previews,
        live.wall_s
    );
    outln!(
        "| {:<46} | {:>14} | {:>10} | verdict |",
        "measure",
        "value",
        "budget"
    );
    outln!(
        "|{}|{}|{}|---------|",
        "-".repeat(46),
        "-".repeat(16),
        "-".repeat(12)
    );
    let mut ok = true;
    outln!(
        "| {:<46} | {:>11.1} ms | {:>10} |         |",
        "tap -> prompt + line, first (decodes frame 0)",
        cold_ms,
        ""
    );
    ok &= row(
        "tap -> prompt + line, p95",
        format!("{:.1} ms", q(&tap_ms, 0.95)),
        format!("{} ms", args.tap_budget_ms),
        q(&tap_ms, 0.95) <= args.tap_budget_ms,
    );
    outln!(
        "| {:<46} | {:>11.1} ms | {:>10} |         |",
        "tap -> prompt + line, median",
        q(&tap_ms, 0.5),
        ""
    );
    let lat = &live.overlay_latency_ms;
    ok &= row(
        &format!("overlay after analysis, p95 ({} overlays)", lat.len()),
        format!("{:.1} ms", q(lat, 0.95)),
        format!("{} ms", args.overlay_budget_ms),
        !lat.is_empty() && q(lat, 0.95) <= args.overlay_budget_ms,
    );
    outln!(
        "| {:<46} | {:>11.1} ms | {:>10} |         |",
        "overlay after analysis, max",
        lat.iter().copied().fold(0.0, f64::max),
        ""
    );
    ok &= row(
        &format!(
            "live view: overlays {:.0} kB + {} JPEGs {:.0} kB",
            live.ws_bytes as f64 / 1e3,
            live.previews,
            live.preview_bytes as f64 / 1e3
        ),
        format!("{mbit_s:.2} Mbit/s"),
        format!("{} Mbit/s", args.link_mbit_s),
        mbit_s <= args.link_mbit_s,
    );
    if !ok {
        bail!("a web terminal target was missed (see FAIL above)");
    }
    Ok(())
}
