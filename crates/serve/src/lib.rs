//! `gallop serve`: the operator's terminal.
//!
//! The edge box on the tripod runs this server; the operator's tablet opens it in a browser
//! over the box's Wi-Fi. Everything the page needs is in the binary (no CDN, no network beyond
//! the tablet's link). The page is one client of a JSON API under `/api` (automation is
//! another; every route is listed in the README):
//!
//! - `captures`: the capture folders under `--data`, frame N as JPEG ([`api::captures`]);
//! - `preview`: the taps on frame 0 -> the adsorbed prompts and the line each conductor's
//!   tracker will follow, through the same [`gallop_pipeline::Run`] a measurement uses
//!   ([`api::preview`]);
//! - `uploads`: a recording with its sensor log and calibration, streamed to disk under a size
//!   limit and imported as `gallop import` does ([`api::upload`]);
//! - `live`: the live sources the box was started with (its camera, `sim:` presets): a
//!   current frame to tap on and the tap preview on it ([`api::live`]);
//! - `runs`: start and stop a measurement of a capture or a live monitor of a source, a
//!   WebSocket of per-frame overlays (polylines in image pixels, not re-encoded frames),
//!   progress, rolling estimates, alarms and the result, and the report files ([`runs`],
//!   [`api::runs`]).
//!
//! The measurement itself is not here: an [`Engine`] the binary provides runs exactly
//! `gallop measure` (same argument parsing, same defaults, same files), or `gallop monitor`
//! for a live source, so a number on the tablet is the number the command prints with the
//! same taps.
//!
//! Security: binding to anything but loopback needs a token ([`auth`]), checked on every
//! request and WebSocket; every path parameter is checked against `--data` ([`data`]); no
//! shell command is ever built (the engine gets an argument vector).

pub mod api;
mod assets;
pub mod auth;
pub mod data;
pub mod job;
mod qr;
pub mod redact;
pub mod runs;

pub use job::{Job, LiveSettings, Settings, UploadForm};
pub use redact::redact;

use anyhow::{bail, Context};
use gallop_capture::{CaptureMeta, Frame};
use gallop_monitor::MonitorSink;
use gallop_pipeline::{FrameSink, RunConfig, Taps};
use gallop_report::report::Report;
use serde::Serialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What the terminal asks of the binary: `gallop measure`'s and `gallop import`'s own code.
pub trait Engine: Send + Sync + 'static {
    /// The run's settings, segmenter and taps for `job` on a capture described by `meta`,
    /// as `gallop measure` would build them (the tap preview runs frame 0 through them).
    fn setup(
        &self,
        job: &Job,
        capture: &Path,
        meta: &CaptureMeta,
    ) -> anyhow::Result<(RunConfig, Box<dyn gallop_segment::SegmenterFactory>, Taps)>;

    /// Measures `job` on the capture folder `capture`, writing `gallop measure`'s files into
    /// `out`; `sink` sees every analysed frame (it stops the run by returning an error) and
    /// `progress` gets `(frames read, frames expected if known)`.
    fn measure(
        &self,
        job: &Job,
        capture: &Path,
        out: &Path,
        sink: &mut dyn FrameSink,
        progress: &mut dyn FnMut(usize, Option<usize>),
    ) -> anyhow::Result<Report>;

    /// Imports an uploaded recording (files already on disk in `upload_dir`) into the new
    /// capture folder `out`, as `gallop import` does.
    fn import(&self, form: &UploadForm, upload_dir: &Path, out: &Path) -> anyhow::Result<()>;

    /// Finds the conductors on the capture `capture` by themselves, as `gallop detect` does:
    /// a JSON list of detections (`name`, `label`, `tap_px`, `width_px`, `confidence`, ...),
    /// offered to the operator as suggestions.
    fn detect(&self, capture: &Path) -> anyhow::Result<serde_json::Value>;

    /// The live sources this box offers (from `gallop serve --live`).
    fn live_sources(&self) -> Vec<LiveSourceInfo>;

    /// The camera of live source `name` and its current frame, to tap on (the monitor's
    /// stage 1 snaps the taps onto the conductors of its own first frame, as
    /// `gallop monitor --click` does).
    fn live_snapshot(&self, name: &str, job: &Job) -> anyhow::Result<(CaptureMeta, Frame)>;

    /// Finds the conductors on live source `name` by themselves, as `gallop detect` does on
    /// a capture: on its next frame and a second of motion after it. Returns that frame (the
    /// new snapshot the suggestions are drawn on) with the detections.
    fn live_detect(
        &self,
        name: &str,
        job: &Job,
    ) -> anyhow::Result<(CaptureMeta, Frame, serde_json::Value)>;

    /// Monitors `job` on live source `name` as `gallop monitor` does, until the source ends
    /// or `stop` says so; `sink` sees every frame, estimate, alarm and note. The last
    /// estimate's report files (`gallop monitor --out`) go into `out`; `None` when no estimate
    /// was made.
    fn monitor(
        &self,
        job: &Job,
        name: &str,
        settings: &LiveSettings,
        out: &Path,
        sink: &mut dyn MonitorSink,
        stop: &dyn Fn() -> bool,
    ) -> anyhow::Result<Option<Report>>;

    /// The command line (`gallop measure` or `gallop monitor`) that gives the same result
    /// (shown to the operator, kept with the run): arguments, never a shell string.
    fn command_line(&self, job: &Job, source: &Source) -> Vec<String>;
}

/// What a run measures.
#[derive(Debug, Clone, Copy)]
pub enum Source<'a> {
    /// A capture folder (`gallop measure`).
    Capture(&'a Path),
    /// A live source by name, with the monitor's settings (`gallop monitor`).
    Live {
        /// The source's name, as [`Engine::live_sources`] lists it.
        name: &'a str,
        /// How it estimates.
        settings: &'a LiveSettings,
    },
}

/// A live source the terminal offers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveSourceInfo {
    /// Its name in the API (`camera`, `sim:PRESET`).
    pub name: String,
    /// `camera` (a stream or device, real time, until stopped) or `simulator`.
    pub kind: String,
    /// What the operator reads (never a URL's credentials).
    pub label: String,
}

/// How the server is started.
#[derive(Debug, Clone)]
pub struct Config {
    /// Address to listen on.
    pub bind: SocketAddr,
    /// The access token; required unless `bind` is a loopback address.
    pub token: Option<String>,
    /// The folder holding the capture folders (uploads are imported into it; runs are kept
    /// under its `.gallop-runs/`).
    pub data: PathBuf,
    /// The largest upload accepted, bytes.
    pub max_upload_bytes: u64,
    /// TLS certificate and key (PEM), when the tablet's link should be encrypted.
    pub tls: Option<(PathBuf, PathBuf)>,
}

impl Config {
    /// Checks the configuration before anything listens: a non-loopback address without a
    /// token is refused, the data folder must exist, the token must be usable in a URL.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !self.bind.ip().is_loopback() && self.token.is_none() {
            bail!(
                "--bind {}: serving beyond this machine needs --token T (every request and \
                 WebSocket must carry it); bind 127.0.0.1 to serve only this machine",
                self.bind
            );
        }
        if let Some(t) = &self.token {
            auth::check_token_shape(t)?;
        }
        if !self.data.is_dir() {
            bail!("--data {}: not a folder", self.data.display());
        }
        if self.max_upload_bytes == 0 {
            bail!("--max-upload-mb must be at least 1");
        }
        Ok(())
    }
}

/// The shared state every request sees.
pub struct AppState {
    /// The capture folders and the runs' folders.
    pub data: data::DataDir,
    /// `gallop measure` and `gallop import`.
    pub engine: Arc<dyn Engine>,
    /// The runs started since the server started.
    pub runs: runs::Runs,
    /// The access token, if any.
    pub token: Option<String>,
    /// The largest upload accepted, bytes.
    pub max_upload_bytes: u64,
    /// Captures kept open with frame 0 decoded, for the tap preview.
    pub frames: api::captures::FrameCache,
    /// The frame each live source was last snapped at (what its taps are placed on).
    pub snapshots: api::live::Snapshots,
}

/// Starts the server and serves until the process is stopped. Prints the URL to open (with
/// the token, and as a QR code for the tablet's camera).
pub fn serve(config: Config, engine: Arc<dyn Engine>) -> anyhow::Result<()> {
    config.validate()?;
    let data = data::DataDir::open(&config.data)?;
    let state = Arc::new(AppState {
        runs: runs::Runs::new(data.runs_dir()?),
        data,
        engine,
        token: config.token.clone(),
        max_upload_bytes: config.max_upload_bytes,
        frames: Default::default(),
        snapshots: Default::default(),
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the server's runtime")?;
    rt.block_on(async move {
        let app = api::router(state);
        let std_listener = std::net::TcpListener::bind(config.bind)
            .with_context(|| format!("--bind {}: cannot listen", config.bind))?;
        std_listener.set_nonblocking(true)?;
        let addr = std_listener.local_addr()?;
        let scheme = if config.tls.is_some() {
            "https"
        } else {
            "http"
        };
        announce(scheme, addr, config.token.as_deref());
        match &config.tls {
            Some((cert, key)) => {
                // ring, as the telemetry's MQTT client uses (see there why not aws-lc); the
                // axum-server acceptor takes the process default.
                #[allow(deprecated)]
                let _ = rustls::crypto::ring::default_provider().install_default();
                let tls = axum_server::tls_rustls::RustlsConfig::from_pem_file(cert, key)
                    .await
                    .with_context(|| {
                        format!(
                            "--tls-cert {} --tls-key {}: cannot load",
                            cert.display(),
                            key.display()
                        )
                    })?;
                axum_server::from_tcp_rustls(std_listener, tls)
                    .serve(app.into_make_service())
                    .await?;
            }
            None => {
                let listener = tokio::net::TcpListener::from_std(std_listener)?;
                axum::serve(listener, app).await?;
            }
        }
        anyhow::Ok(())
    })
}

/// Prints where to point the tablet; the `listening` line is what scripts and tests wait for.
fn announce(scheme: &str, addr: SocketAddr, token: Option<&str>) {
    let host = if addr.ip().is_unspecified() {
        "THIS-BOX-ADDRESS".to_string()
    } else {
        addr.ip().to_string()
    };
    let url = match token {
        Some(t) => format!("{scheme}://{host}:{}/?token={t}", addr.port()),
        None => format!("{scheme}://{host}:{}/", addr.port()),
    };
    println!("gallop serve: listening on {addr}");
    println!("open {url}");
    if token.is_some() {
        if let Some(code) = qr::render(&url) {
            println!("{code}");
        }
    }
}
