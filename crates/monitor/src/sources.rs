//! The frame sources a monitor reads: a capture folder (stored, or still being written), and
//! anything the ffmpeg tool opens (an `rtsp://` or `http://` stream, a V4L2 device, a video
//! file), reconnecting when a stream drops.

use crate::feed::{LiveSource, SourceError, SourceStats};
use gallop_capture::{frames::frame_path, Capture, Frame, Pixels};
use gallop_pipeline::analysed;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

/// A stored capture folder's analysed frames, through the same reader as `gallop measure`.
pub struct CaptureFrames {
    frames: gallop_capture::frames::FrameSource,
    dir: PathBuf,
}

impl CaptureFrames {
    /// The analysed frames of `capture` at `analysis_fps`.
    pub fn open(capture: &Capture, analysis_fps: f64) -> Result<Self, SourceError> {
        let fps = capture.meta.fps;
        let afps = analysis_fps.min(fps);
        let frames = capture.frames()?.keep(move |i| analysed(i, fps, afps));
        Ok(CaptureFrames {
            frames,
            dir: capture.dir.clone(),
        })
    }
}

impl LiveSource for CaptureFrames {
    fn describe(&self) -> String {
        self.dir.display().to_string()
    }
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        self.frames.next().map(|r| r.map_err(SourceError::from))
    }
    fn is_live(&self) -> bool {
        false
    }
}

/// A capture folder still being written (`frames/NNNNNN.png` appearing): each analysed frame is
/// read once its file is complete; the stream ends when no new frame has come for `idle`.
pub struct FollowedFolder {
    dir: PathBuf,
    fps: f64,
    analysis_fps: f64,
    next: usize,
    idle: Duration,
}

impl FollowedFolder {
    /// Follows `dir`, whose frames come at `fps`, analysed at `analysis_fps`.
    pub fn new(dir: &Path, fps: f64, analysis_fps: f64, idle: Duration) -> Self {
        FollowedFolder {
            dir: dir.to_path_buf(),
            fps,
            analysis_fps: analysis_fps.min(fps),
            next: 0,
            idle,
        }
    }

    /// Waits for frame `i`'s file; a writer that renames a finished file into place gives a
    /// whole PNG at once, one that writes in place is retried until it decodes.
    fn wait_for(&self, i: usize) -> Option<Result<Frame, SourceError>> {
        let path = frame_path(&self.dir, i);
        let next_path = frame_path(&self.dir, i + 1);
        let since = Instant::now();
        loop {
            if path.exists() {
                match image::open(&path) {
                    Ok(img) => {
                        let t_s = i as f64 / self.fps;
                        return Some(Ok(Frame::new(i, t_s, Pixels::from_dynamic(img))));
                    }
                    // Half written: the next frame's file means this one will not grow.
                    Err(e) if next_path.exists() => {
                        return Some(Err(SourceError::Stream(format!("{}: {e}", path.display()))))
                    }
                    Err(_) => {}
                }
            }
            if since.elapsed() >= self.idle {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl LiveSource for FollowedFolder {
    fn describe(&self) -> String {
        format!("{} (followed)", self.dir.display())
    }
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        while !analysed(self.next, self.fps, self.analysis_fps) {
            self.next += 1;
        }
        let i = self.next;
        self.next += 1;
        self.wait_for(i)
    }
    /// The recorder keeps every frame on disk: a monitor that falls behind catches up
    /// rather than dropping any.
    fn is_live(&self) -> bool {
        false
    }
}

/// How a stream is retried when it drops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reconnect {
    /// Retry at all (a plain file ends instead).
    pub enabled: bool,
    /// First wait, seconds; doubled on each failure up to `max_wait_s`.
    pub first_wait_s: f64,
    /// Longest wait between tries, seconds.
    pub max_wait_s: f64,
    /// Give up after this long without a frame, seconds (`None`: never, for a field box).
    pub give_up_after_s: Option<f64>,
}

impl Default for Reconnect {
    fn default() -> Self {
        Reconnect {
            enabled: true,
            first_wait_s: 1.0,
            max_wait_s: 30.0,
            give_up_after_s: None,
        }
    }
}

/// Anything the ffmpeg tool opens, decoded to RGB at a known size. Frames are timed by the
/// stream's own presentation timestamps (ffmpeg's `showinfo` filter reports each frame's on
/// stderr): arrival times would be wrong, since a stream delivers its buffer in a burst when
/// it connects (an HTTP stream played in 12 s of content arrived in under 7 s, and read by the
/// clock the galloping frequency came out 1.9 times too high). A camera's timestamps restart
/// when it reconnects, so each connection continues from the last frame's time plus the wall
/// time of the outage. The analysed frames are those at the analysis ticks.
pub struct FfmpegStream {
    url: String,
    width: u32,
    height: u32,
    fps: f64,
    analysis_fps: f64,
    reconnect: Reconnect,
    realtime_clock: bool,
    child: Option<(Child, ChildStdout, Receiver<f64>)>,
    start: Option<Instant>,
    read: usize,
    /// This connection's first timestamp and the source time it maps to.
    base: Option<(f64, f64)>,
    /// The last frame's source time and when it arrived.
    last: Option<(f64, Instant)>,
    last_tick: Option<i64>,
    stats: SourceStats,
    buf: Vec<u8>,
}

impl FfmpegStream {
    /// A stream at `url` (or a device, or a file) of `width` x `height` pixels and nominal
    /// `fps`. `realtime_clock`: the stream comes at the world's rate (a camera; frames are
    /// then numbered by their time, and a monitor that falls behind drops some); without, a
    /// file read as fast as it decodes (numbered by their count, none dropped).
    pub fn new(
        url: &str,
        size: [u32; 2],
        fps: f64,
        analysis_fps: f64,
        reconnect: Reconnect,
        realtime_clock: bool,
    ) -> Self {
        FfmpegStream {
            url: url.to_string(),
            width: size[0],
            height: size[1],
            fps,
            analysis_fps: analysis_fps.min(fps),
            reconnect,
            realtime_clock,
            child: None,
            start: None,
            read: 0,
            base: None,
            last: None,
            last_tick: None,
            stats: SourceStats::default(),
            buf: vec![0; size[0] as usize * size[1] as usize * 3],
        }
    }

    fn spawn(&self) -> Result<(Child, ChildStdout, Receiver<f64>), SourceError> {
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-v", "info", "-nostats", "-nostdin"]);
        if self.url.starts_with("rtsp://") {
            cmd.args(["-rtsp_transport", "tcp"]);
        }
        if self.url.starts_with("/dev/video") {
            cmd.args(["-f", "v4l2"]);
        }
        let mut child = cmd
            .args(["-i", &self.url, "-vf", "showinfo", "-f", "rawvideo"])
            .args(["-pix_fmt", "rgb24", "-s"])
            .arg(format!("{}x{}", self.width, self.height))
            .arg("-")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                SourceError::Stream(format!(
                    "cannot start `ffmpeg` to read {} ({e}); install ffmpeg",
                    self.url
                ))
            })?;
        let out = child.stdout.take().expect("stdout was piped");
        let err = child.stderr.take().expect("stderr was piped");
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines() {
                let Ok(line) = line else { break };
                if let Some(t) = pts_time(&line) {
                    if tx.send(t).is_err() {
                        break;
                    }
                }
            }
        });
        Ok((child, out, rx))
    }

    /// Reads one whole frame from the running ffmpeg; `None` when the stream ended or broke.
    fn read_one(&mut self) -> Option<()> {
        let (_, out, _) = self.child.as_mut()?;
        let mut got = 0;
        while got < self.buf.len() {
            match out.read(&mut self.buf[got..]) {
                Ok(0) | Err(_) => return None,
                Ok(n) => got += n,
            }
        }
        Some(())
    }

    fn close(&mut self) {
        self.base = None;
        if let Some((mut child, _, _)) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// Opens (or reopens) the stream, waiting between tries; an error once it gives up.
    fn connect(&mut self) -> Result<(), SourceError> {
        let mut wait_s = self.reconnect.first_wait_s;
        let since = Instant::now();
        loop {
            match self.spawn() {
                Ok(c) => {
                    self.child = Some(c);
                    if self.read_one().is_some() {
                        return Ok(());
                    }
                    self.close();
                }
                Err(e) => return Err(e),
            }
            let out_of_time = self
                .reconnect
                .give_up_after_s
                .is_some_and(|g| since.elapsed().as_secs_f64() >= g);
            if !self.reconnect.enabled || out_of_time {
                return Err(SourceError::Stream(format!(
                    "{}: no frames (the stream cannot be opened or has ended); check the address, the camera and the network",
                    self.url
                )));
            }
            std::thread::sleep(Duration::from_secs_f64(wait_s));
            wait_s = (wait_s * 2.0).min(self.reconnect.max_wait_s);
        }
    }

    /// This frame's source time: its timestamp from the connection's first, after the last
    /// connection's frames (and the outage between); `read / fps` if ffmpeg gave none.
    fn frame_time(&mut self) -> f64 {
        let now = Instant::now();
        let pts = self
            .child
            .as_ref()
            .and_then(|(_, _, rx)| rx.recv_timeout(Duration::from_secs(2)).ok());
        let t = match (pts, self.base) {
            (Some(p), Some((p0, t0))) => t0 + (p - p0),
            (Some(p), None) => {
                let t0 = self.last.map_or(0.0, |(t, at)| {
                    t + (now - at).as_secs_f64().max(1.0 / self.fps)
                });
                self.base = Some((p, t0));
                t0
            }
            (None, _) => self.last.map_or(0.0, |(t, _)| t + 1.0 / self.fps),
        };
        self.last = Some((t, now));
        t
    }

    fn frame(&self, t_s: f64) -> Frame {
        let img = image::RgbImage::from_raw(self.width, self.height, self.buf.clone())
            .expect("the buffer holds exactly one frame");
        let index = if self.realtime_clock {
            (t_s * self.fps).round() as usize
        } else {
            self.read - 1
        };
        Frame::new(index, t_s, Pixels::Rgb8(img))
    }
}

impl LiveSource for FfmpegStream {
    fn describe(&self) -> String {
        self.url.clone()
    }
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        loop {
            let ok = if self.child.is_none() {
                if self.start.is_some() {
                    if !self.reconnect.enabled {
                        return None;
                    }
                    self.stats.reconnects += 1;
                }
                match self.connect() {
                    Ok(()) => true,
                    Err(e) => return Some(Err(e)),
                }
            } else {
                self.read_one().is_some()
            };
            if !ok {
                self.close();
                continue;
            }
            self.read += 1;
            self.start.get_or_insert_with(Instant::now);
            let t_s = self.frame_time();
            let tick = (t_s * self.analysis_fps + 1e-9).floor() as i64;
            if self.last_tick == Some(tick) {
                continue;
            }
            self.last_tick = Some(tick);
            return Some(Ok(self.frame(t_s)));
        }
    }
    fn is_live(&self) -> bool {
        self.realtime_clock
    }
    fn stats(&self) -> SourceStats {
        self.stats
    }
}

/// The `pts_time:` of a `showinfo` line.
fn pts_time(line: &str) -> Option<f64> {
    let rest = &line[line.find("pts_time:")? + "pts_time:".len()..];
    rest.split_whitespace()
        .next()?
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite())
}

impl Drop for FfmpegStream {
    fn drop(&mut self) {
        self.close();
    }
}
