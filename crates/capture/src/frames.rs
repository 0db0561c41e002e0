//! Streaming the frames of a capture: numbered PNGs in `frames/`, or `video.mp4` decoded by
//! the `ffmpeg` command-line tool.
//!
//! Frames are yielded one at a time so memory stays flat in clip length. Frames the analysis
//! does not want (see [`FrameSource::keep`]) are skipped without decoding where the format
//! allows it: a PNG that is not analysed is never opened. [`FrameSource::prefetch`] moves the
//! decoding (and the luma plane every tracker reads) onto a thread of its own, a bounded queue
//! ahead of the consumer, so frame `n + 1` is decoded while frame `n` is tracked.
//!
//! Colour is always decoded: a PNG holds RGB only as RGB, and ffmpeg's own `gray` output is the
//! video's Y plane, which is not the Rec. 709 luma of its RGB that the tracker has always
//! measured on (on a 4 Mbit/s H.264 clip of `lianyungang` they differ by up to 2.4 code values,
//! so the figures would change).

pub use crate::probe::{probe_video, VideoProbe, FPS_TOLERANCE};
pub use crate::range::FrameRange;
use crate::range::RANGE_EPS_S;
use crate::timing::{frame_times, RepeatDetector, TimingNotes, TimingReport};
use crate::{meta::CaptureMeta, names, CaptureError, Frame, Pixels};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;
use std::time::Instant;

enum Backend {
    Pngs(Vec<PathBuf>),
    Video {
        path: PathBuf,
        child: Child,
        stdout: ChildStdout,
        frame_bytes: usize,
        /// Where frames that are not analysed are read to (and dropped), reused.
        skipped: Vec<u8>,
        /// Each frame's time from the first, from the timestamps (`None`: `i / fps`).
        times_s: Option<Vec<f64>>,
        /// Finds the frames that repeat the picture before them.
        repeats: RepeatDetector,
    },
}

/// The picture the last frame read showed: its time, and whether a frame showing it was
/// yielded (a duplicate of a yielded picture is not a new observation).
#[derive(Debug, Clone, Copy)]
struct Shown {
    t_s: f64,
    yielded: bool,
}

/// Which frames of the source to yield.
type Keep = Box<dyn FnMut(usize) -> bool + Send>;

/// An iterator over the frames of a capture, in order.
pub struct FrameSource {
    backend: Backend,
    camera: gallop_camera::Intrinsics,
    fps: f64,
    width: u32,
    height: u32,
    len_hint: Option<usize>,
    next: usize,
    keep: Keep,
    failed: bool,
    notes: TimingNotes,
    shown: Option<Shown>,
    /// The first frame of the range ([`FrameSource::range`]; 0 without one).
    first: usize,
    /// Frames from this source time on are not read (infinite without a range).
    until_s: f64,
}

impl std::fmt::Debug for FrameSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameSource")
            .field("next", &self.next)
            .field("fps", &self.fps)
            .finish()
    }
}

/// The path of frame `index` in a capture folder.
pub fn frame_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(names::FRAMES).join(format!("{index:06}.png"))
}

/// The path of the truth mask of frame `index` in a capture folder.
pub fn mask_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(names::MASKS).join(format!("{index:06}.png"))
}

/// The numbered PNGs of `frames/`, checked to run 000000, 000001, ... without holes.
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>, CaptureError> {
    let folder = dir.join(names::FRAMES);
    let mut found: Vec<(usize, PathBuf)> = Vec::new();
    for entry in std::fs::read_dir(&folder).map_err(|e| CaptureError::io(&folder, e))? {
        let entry = entry.map_err(|e| CaptureError::io(&folder, e))?;
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let Some(stem) = name.strip_suffix(".png") else {
            continue;
        };
        let idx: usize = stem.parse().map_err(|_| {
            CaptureError::invalid(
                &path,
                None,
                "frame files must be named by number, 000000.png, 000001.png, ...",
            )
        })?;
        found.push((idx, path));
    }
    found.sort();
    if found.is_empty() {
        return Err(CaptureError::invalid(&folder, None, "holds no .png frames"));
    }
    // Before the hole check: `1.png` beside `000001.png` is one frame twice, and would
    // otherwise be reported as frame 2 missing.
    if let Some(pair) = found.windows(2).find(|w| w[0].0 == w[1].0) {
        let name = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        return Err(CaptureError::invalid(
            &folder,
            None,
            format!(
                "{} and {} are both frame {}: keep one of them",
                name(&pair[0].1),
                name(&pair[1].1),
                pair[0].0
            ),
        ));
    }
    for (expect, (idx, path)) in found.iter().enumerate() {
        if *idx != expect {
            return Err(CaptureError::invalid(
                path,
                None,
                format!("frame {expect:06}.png is missing (frames must be numbered without holes)"),
            ));
        }
    }
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

/// A capture's frame files, checked against `capture.json` when found.
#[derive(Debug, Clone)]
pub enum FrameFiles {
    /// `frames/000000.png, ...`, numbered without holes; the first one's size matches.
    Pngs(Vec<PathBuf>),
    /// `video.mp4`, whose size and frame rate match.
    Video {
        /// The file.
        path: PathBuf,
        /// What `ffprobe` found in it.
        probe: VideoProbe,
    },
}

impl FrameFiles {
    /// Finds `frames/` or, when there is none, `video.mp4`, and checks it against `meta`.
    pub fn open(dir: &Path, meta: &CaptureMeta) -> Result<Self, CaptureError> {
        if let Some(name) = &meta.video {
            // Named in capture.json: that file, whatever else the folder holds.
            let path = meta.video_path(dir);
            if !path.is_file() {
                return Err(CaptureError::invalid(
                    &path,
                    None,
                    format!("no such video file (capture.json video = \"{name}\")"),
                ));
            }
            let probe = probe_video(&path)?;
            probe.check(&path, meta)?;
            Ok(FrameFiles::Video { path, probe })
        } else if dir.join(names::FRAMES).is_dir() {
            let pngs = list_frames(dir)?;
            // The first frame's header is enough to catch a capture.json written for another
            // camera before anything runs; every frame is checked again as it is decoded.
            check_png_header(&pngs[0], &meta.camera)?;
            Ok(FrameFiles::Pngs(pngs))
        } else if dir.join(names::VIDEO).is_file() {
            let path = dir.join(names::VIDEO);
            let probe = probe_video(&path)?;
            probe.check(&path, meta)?;
            Ok(FrameFiles::Video { path, probe })
        } else {
            Err(CaptureError::invalid(
                dir,
                None,
                format!(
                    "has neither a `{}/` folder nor `{}`",
                    names::FRAMES,
                    names::VIDEO
                ),
            ))
        }
    }

    /// Each frame's time from the first as the frame source will give it, from the video's
    /// timestamps (`None`: the regular grid `i / fps`).
    pub fn source_times_s(&self, fps: f64) -> Option<Vec<f64>> {
        match self {
            FrameFiles::Pngs(_) => None,
            FrameFiles::Video { probe, .. } => {
                frame_times(&probe.stamps_s, fps, &mut TimingReport::default())
            }
        }
    }

    /// Number of frames: the PNGs, or the video's count from the probe when it has one.
    pub fn frame_count(&self) -> Option<usize> {
        match self {
            FrameFiles::Pngs(p) => Some(p.len()),
            FrameFiles::Video { probe, .. } => probe.frame_count,
        }
    }
}

/// "is 1280x600 but capture.json camera.height = 720", naming each field that differs.
pub(crate) fn size_mismatch(
    found: (u32, u32),
    camera: &gallop_camera::Intrinsics,
) -> Option<String> {
    let (w, h) = found;
    let mut fields = Vec::new();
    if w != camera.width {
        fields.push(format!("camera.width = {}", camera.width));
    }
    if h != camera.height {
        fields.push(format!("camera.height = {}", camera.height));
    }
    (!fields.is_empty()).then(|| format!("is {w}x{h} but capture.json {}", fields.join(", ")))
}

/// Reads only the PNG header and checks the image size against the camera's.
fn check_png_header(path: &Path, camera: &gallop_camera::Intrinsics) -> Result<(), CaptureError> {
    let dims = image::ImageReader::open(path)
        .map_err(|e| CaptureError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| CaptureError::io(path, e))?
        .into_dimensions()
        .map_err(|e| CaptureError::invalid(path, None, format!("cannot read the image: {e}")))?;
    match size_mismatch(dims, camera) {
        Some(m) => Err(CaptureError::invalid(path, None, format!("the frame {m}"))),
        None => Ok(()),
    }
}

/// Decodes one PNG frame, checking its size from the header before the pixels are allocated.
fn decode_png(path: &Path, camera: &gallop_camera::Intrinsics) -> Result<Pixels, CaptureError> {
    let bad =
        |e: image::ImageError| CaptureError::invalid(path, None, format!("cannot decode: {e}"));
    let decoder = image::ImageReader::open(path)
        .map_err(|e| CaptureError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| CaptureError::io(path, e))?
        .into_decoder()
        .map_err(bad)?;
    if let Some(m) = size_mismatch(image::ImageDecoder::dimensions(&decoder), camera) {
        return Err(CaptureError::invalid(path, None, format!("the frame {m}")));
    }
    let img = image::DynamicImage::from_decoder(decoder).map_err(bad)?;
    Ok(Pixels::from_dynamic(img))
}

impl FrameSource {
    /// Opens `frames/` or, when there is none, `video.mp4`, checked against `meta`.
    pub fn open(dir: &Path, meta: &CaptureMeta) -> Result<Self, CaptureError> {
        Self::from_files(FrameFiles::open(dir, meta)?, meta)
    }

    /// Opens the frame stream of files already found and checked by [`FrameFiles::open`].
    pub fn from_files(files: FrameFiles, meta: &CaptureMeta) -> Result<Self, CaptureError> {
        let (w, h) = (meta.camera.width, meta.camera.height);
        let len_hint = files.frame_count();
        let notes = TimingNotes::default();
        let backend = match files {
            FrameFiles::Pngs(p) => Backend::Pngs(p),
            FrameFiles::Video { path, probe } => {
                let mut report = TimingReport::default();
                let times_s = frame_times(&probe.stamps_s, meta.fps, &mut report);
                notes.update(|r| *r = report);
                open_video(&path, w, h, times_s)?
            }
        };
        Ok(FrameSource {
            backend,
            camera: meta.camera,
            fps: meta.fps,
            width: w,
            height: h,
            len_hint,
            next: 0,
            keep: Box::new(|_| true),
            failed: false,
            notes,
            shown: None,
            first: 0,
            until_s: f64::INFINITY,
        })
    }

    /// Yields only the frames of a time range: from the first frame at or after `from_s` up
    /// to, not including, the first at or after `to_s` (source time, seconds from the
    /// capture's first frame). [`FrameSource::keep`] then sees indexes counted from the
    /// range's first frame, so the analysed frames are those of a capture cut to the range.
    /// Frames before the range are still read (a video is decoded from its start: seeking
    /// would lose the frame count and the repeat check), but never yielded.
    pub fn range(mut self, range: FrameRange) -> Result<Self, String> {
        let times = match &self.backend {
            Backend::Video { times_s, .. } => times_s.clone(),
            Backend::Pngs(_) => None,
        };
        self.first = range.first_frame(times.as_deref(), self.len_hint, self.fps)?;
        self.until_s = range.to_s;
        Ok(self)
    }

    /// Frame `index`'s time in the source, seconds from the first frame, before decoding.
    fn source_time_s(&self, index: usize) -> f64 {
        match &self.backend {
            Backend::Video { times_s, .. } => stamped_time(times_s.as_deref(), index, self.fps),
            Backend::Pngs(_) => index as f64 / self.fps,
        }
    }

    /// What the video's timestamps and pictures say about its frames, shared with the
    /// source (complete once every frame has been read); for PNG frames, nothing.
    pub fn timing_notes(&self) -> TimingNotes {
        self.notes.clone()
    }

    /// Keeps the timing notes in `notes` (a handle the caller already holds) from now on,
    /// with what the timestamps have said so far.
    pub fn timing_into(mut self, notes: &TimingNotes) -> Self {
        let report = self.notes.report();
        notes.update(|r| *r = report);
        self.notes = notes.clone();
        self
    }

    /// Yields only the frames for which `keep(index)` is true (the analysis frame rate).
    pub fn keep(mut self, keep: impl FnMut(usize) -> bool + Send + 'static) -> Self {
        self.keep = Box::new(keep);
        self
    }

    /// Number of frames, when known without decoding: the PNGs of a frames folder, or the
    /// video's frame count from the probe.
    pub fn len_hint(&self) -> Option<usize> {
        self.len_hint
    }

    fn next_frame(&mut self) -> Option<Result<Frame, CaptureError>> {
        loop {
            let index = self.next;
            let wanted = match &self.backend {
                Backend::Pngs(p) if index >= p.len() => return None,
                _ if self.source_time_s(index) >= self.until_s - RANGE_EPS_S => return None,
                _ => index >= self.first && (self.keep)(index - self.first),
            };
            self.next += 1;
            let t_s = index as f64 / self.fps;
            match &mut self.backend {
                Backend::Pngs(paths) => {
                    if !wanted {
                        continue;
                    }
                    return Some(
                        decode_png(&paths[index], &self.camera)
                            .map(|pixels| Frame::new(index, t_s, pixels)),
                    );
                }
                Backend::Video {
                    path,
                    child,
                    stdout,
                    frame_bytes,
                    skipped,
                    times_s,
                    repeats,
                } => {
                    let mut fresh = Vec::new();
                    let buf = if wanted {
                        fresh.resize(*frame_bytes, 0u8);
                        &mut fresh
                    } else {
                        skipped.resize(*frame_bytes, 0u8);
                        skipped
                    };
                    match read_full(stdout, buf) {
                        Ok(false) => {
                            self.notes.update(|r| r.decoded = index);
                            return video_end(path, child);
                        }
                        Ok(true) => {}
                        Err(e) => return Some(Err(CaptureError::io(path, e))),
                    }
                    let stamp_s = stamped_time(times_s.as_deref(), index, self.fps);
                    let same_stamp = times_s.as_deref().is_some_and(|ts| {
                        index > 0 && index < ts.len() && ts[index] <= ts[index - 1]
                    });
                    // Every frame goes through the detector, analysed or not: a repeat of a
                    // frame that was skipped is still a repeat.
                    let repeat = repeats.repeats(buf, self.width as usize) || same_stamp;
                    let shown = match (repeat, self.shown) {
                        (true, Some(before)) => {
                            self.notes.update(|r| r.duplicated += 1);
                            before
                        }
                        _ => Shown {
                            t_s: stamp_s,
                            yielded: false,
                        },
                    };
                    let yield_it = wanted && !shown.yielded;
                    self.shown = Some(Shown {
                        t_s: shown.t_s,
                        yielded: shown.yielded || yield_it,
                    });
                    if !yield_it {
                        continue;
                    }
                    let img = image::RgbImage::from_raw(self.width, self.height, fresh)
                        .expect("buffer sized to the frame");
                    return Some(Ok(Frame::new(index, shown.t_s, Pixels::Rgb8(img))));
                }
            }
        }
    }
}

/// Frame `index`'s time from its timestamp, or `index / fps` without them; a frame past the
/// list (the decoder gave more than the container lists) one interval after the last.
fn stamped_time(times_s: Option<&[f64]>, index: usize, fps: f64) -> f64 {
    match times_s {
        Some(ts) if !ts.is_empty() => match ts.get(index) {
            Some(&t) => t,
            None => ts[ts.len() - 1] + (index + 1 - ts.len()) as f64 / fps,
        },
        _ => index as f64 / fps,
    }
}

impl Iterator for FrameSource {
    type Item = Result<Frame, CaptureError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let item = self.next_frame();
        if matches!(item, Some(Err(_))) {
            self.failed = true;
        }
        item
    }
}

impl Drop for FrameSource {
    fn drop(&mut self) {
        if let Backend::Video { child, .. } = &mut self.backend {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// At the end of the decoded stream: `None` when ffmpeg finished cleanly, else its complaint.
fn video_end(path: &Path, child: &mut Child) -> Option<Result<Frame, CaptureError>> {
    let status = child.wait().ok()?;
    if status.success() {
        return None;
    }
    let mut msg = String::new();
    if let Some(mut err) = child.stderr.take() {
        let _ = err.read_to_string(&mut msg);
    }
    let msg = last_line(&msg, path);
    Some(Err(CaptureError::invalid(
        path,
        None,
        format!("ffmpeg could not decode the video ({status}): {msg}"),
    )))
}

/// The last non-empty line of an ffmpeg tool's complaint, without the file name it starts
/// with (the error names the file already).
pub(crate) fn last_line(stderr: &str, path: &Path) -> String {
    let line = stderr
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("no message");
    let prefix = format!("{}: ", path.display());
    line.strip_prefix(&prefix).unwrap_or(line).to_string()
}

/// Fills `buf`; `Ok(false)` at a clean end of stream before any byte.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<bool> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..])? {
            0 if got == 0 => return Ok(false),
            0 => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    "video ended in the middle of a frame",
                ))
            }
            n => got += n,
        }
    }
    Ok(true)
}

fn open_video(
    path: &Path,
    width: u32,
    height: u32,
    times_s: Option<Vec<f64>>,
) -> Result<Backend, CaptureError> {
    // The ffmpeg CLI rather than linked libav: no build-time dependencies, and decoding is not
    // the bottleneck (the frames are analysed at 10-15 fps).
    let mut child = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args([
            // Every decoded frame once, as the stream has it: by default ffmpeg makes a
            // rawvideo output constant-rate, repeating frames into the gaps of a video with
            // dropped frames (which the timestamps would then no longer match).
            "-vsync",
            "passthrough",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            // The probe has checked that the video is this size; `-s` stays so that a stream
            // which changes size mid-way is scaled rather than misaligning every later frame.
            "-s",
            &format!("{width}x{height}"),
            "-",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            CaptureError::invalid(
                path,
                None,
                format!("cannot start `ffmpeg` to decode the video ({e}); install ffmpeg or provide frames/ as PNGs"),
            )
        })?;
    let stdout = child.stdout.take().expect("stdout was piped");
    Ok(Backend::Video {
        path: path.to_path_buf(),
        child,
        stdout,
        frame_bytes: width as usize * height as usize * 3,
        skipped: Vec::new(),
        times_s,
        repeats: RepeatDetector::default(),
    })
}

/// One frame from the decoding thread, with the time it took.
struct Decoded {
    item: Result<Frame, CaptureError>,
    decode_s: f64,
}

/// The frames of a [`FrameSource`], decoded ahead on their own thread (see
/// [`FrameSource::prefetch`]); in order, with the same items and errors.
///
/// Dropping it stops the thread: the decoder notices at its next frame, and an ffmpeg child is
/// killed with the source.
#[derive(Debug)]
pub struct Prefetch {
    rx: Option<Receiver<Decoded>>,
    thread: Option<JoinHandle<()>>,
    len_hint: Option<usize>,
    decode_s: f64,
}

impl FrameSource {
    /// Decodes on a thread of its own, up to `depth` frames (at least 1) ahead of the consumer,
    /// computing each frame's luma plane there too; memory stays bounded by the queue.
    pub fn prefetch(self, depth: usize) -> Prefetch {
        let len_hint = self.len_hint();
        let (tx, rx) = sync_channel(depth.max(1));
        let mut source = self;
        let thread = std::thread::Builder::new()
            .name("gallop-decode".into())
            .spawn(move || loop {
                let t0 = Instant::now();
                let Some(item) = source.next() else { break };
                if let Ok(frame) = &item {
                    // Every tracker reads it first; done here, it is off the tracking thread.
                    frame.luma();
                }
                let decode_s = t0.elapsed().as_secs_f64();
                // A closed queue means the consumer is gone: stop decoding.
                if tx.send(Decoded { item, decode_s }).is_err() {
                    break;
                }
            })
            .expect("the OS starts a thread for the frame decoder");
        Prefetch {
            rx: Some(rx),
            thread: Some(thread),
            len_hint,
            decode_s: 0.0,
        }
    }
}

impl Prefetch {
    /// Number of frames, when known without decoding (see [`FrameSource::len_hint`]).
    pub fn len_hint(&self) -> Option<usize> {
        self.len_hint
    }

    /// Time the decoding thread spent on the frames received so far (skipped frames and the
    /// luma plane included), seconds.
    pub fn decode_s(&self) -> f64 {
        self.decode_s
    }

    /// Waits for the decoding thread; a panic there is raised here rather than read as the
    /// end of the clip.
    fn join(&mut self) {
        self.rx = None;
        if let Some(thread) = self.thread.take() {
            if let Err(panic) = thread.join() {
                std::panic::resume_unwind(panic);
            }
        }
    }
}

impl Iterator for Prefetch {
    type Item = Result<Frame, CaptureError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.rx.as_ref()?.recv() {
            Ok(d) => {
                self.decode_s += d.decode_s;
                Some(d.item)
            }
            Err(_) => {
                self.join();
                None
            }
        }
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // Closing the queue first unblocks a decoder waiting to send.
        self.rx = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::probe_video_with;
    use gallop_camera::{Distortion, Intrinsics};

    fn write_capture(dir: &Path, n: usize) -> CaptureMeta {
        let meta = CaptureMeta::new(
            25.0,
            Intrinsics::from_sensor(8, 4, 12.0, 5.86e-3, Distortion::default()),
            None,
        );
        std::fs::create_dir_all(dir.join(names::FRAMES)).unwrap();
        for i in 0..n {
            image::GrayImage::from_pixel(8, 4, image::Luma([i as u8]))
                .save(frame_path(dir, i))
                .unwrap();
        }
        meta
    }

    #[test]
    fn streams_pngs_with_times_and_skips() {
        let dir = tempfile::tempdir().unwrap();
        let meta = write_capture(dir.path(), 5);
        let src = FrameSource::open(dir.path(), &meta).unwrap();
        assert_eq!(src.len_hint(), Some(5));
        let frames: Vec<Frame> = src.keep(|i| i % 2 == 0).map(|f| f.unwrap()).collect();
        assert_eq!(
            frames.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 2, 4]
        );
        assert!((frames[1].t_s - 0.08).abs() < 1e-12);
        assert!((frames[2].luma().get_pixel(0, 0).0[0] - 4.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn missing_and_bad_frames_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let meta = write_capture(dir.path(), 3);
        std::fs::remove_file(frame_path(dir.path(), 1)).unwrap();
        let e = FrameSource::open(dir.path(), &meta).unwrap_err();
        assert!(e.to_string().contains("000001.png"), "{e}");

        let dir = tempfile::tempdir().unwrap();
        let meta = write_capture(dir.path(), 2);
        std::fs::write(frame_path(dir.path(), 1), b"not a png").unwrap();
        let mut src = FrameSource::open(dir.path(), &meta).unwrap();
        assert!(src.next().unwrap().is_ok());
        let e = src.next().unwrap().unwrap_err();
        assert!(e.to_string().contains("000001.png"), "{e}");
        assert!(src.next().is_none(), "a source stops after an error");

        // A capture.json for another camera is caught on open, from the first frame's header,
        // and any later frame of another size when it is decoded.
        let dir = tempfile::tempdir().unwrap();
        let mut meta = write_capture(dir.path(), 2);
        meta.camera.width = 9;
        let e = FrameSource::open(dir.path(), &meta)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("000000.png") && e.contains("is 8x4 but capture.json camera.width = 9"),
            "{e}"
        );
        meta.camera.width = 8;
        image::GrayImage::new(8, 5)
            .save(frame_path(dir.path(), 1))
            .unwrap();
        let mut src = FrameSource::open(dir.path(), &meta).unwrap();
        assert!(src.next().unwrap().is_ok());
        let e = src.next().unwrap().unwrap_err().to_string();
        assert!(
            e.contains("000001.png") && e.contains("is 8x5 but capture.json camera.height = 4"),
            "{e}"
        );
    }

    #[test]
    fn a_frame_number_given_twice_is_named_as_such() {
        for other in ["1.png", "0001.png"] {
            let dir = tempfile::tempdir().unwrap();
            write_capture(dir.path(), 3);
            std::fs::copy(
                frame_path(dir.path(), 1),
                dir.path().join(names::FRAMES).join(other),
            )
            .unwrap();
            let e = list_frames(dir.path()).unwrap_err().to_string();
            assert!(
                e.contains(other) && e.contains("000001.png") && e.contains("both frame 1"),
                "{e}"
            );
            assert!(!e.contains("missing"), "{e}");
        }
    }

    /// Encodes the PNG frames of `dir` into `video.mp4` (lossless, so values survive) and
    /// removes `frames/`.
    fn encode_video(dir: &Path) {
        let status = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-framerate", "25", "-i"])
            .arg(dir.join("frames/%06d.png"))
            .args(["-c:v", "libx264rgb", "-qp", "0", "-pix_fmt", "rgb24"])
            .arg(dir.join(names::VIDEO))
            .status()
            .expect("ffmpeg must be installed for the video tests (scripts/test installs it)");
        assert!(status.success());
        std::fs::remove_dir_all(dir.join(names::FRAMES)).unwrap();
    }

    #[test]
    fn streams_a_video_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut meta = write_capture(dir.path(), 6);
        meta.camera.width = 16;
        meta.camera.height = 8;
        for i in 0..6 {
            image::RgbImage::from_fn(16, 8, |x, _| image::Rgb([(i * 40) as u8, x as u8 * 10, 7]))
                .save(frame_path(dir.path(), i))
                .unwrap();
        }
        encode_video(dir.path());
        let src = FrameSource::open(dir.path(), &meta).unwrap();
        assert_eq!(src.len_hint(), Some(6));
        let frames: Vec<Frame> = src.keep(|i| i != 1).map(|f| f.unwrap()).collect();
        assert_eq!(
            frames.iter().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 2, 3, 4, 5]
        );
        let px = frames[1].rgb8().get_pixel(3, 2).0;
        assert_eq!(px, [80, 30, 7]);
        assert!((frames[4].t_s - 0.2).abs() < 1e-12);
    }

    /// A frame's index, time bits, luma bits and RGB bytes.
    type Contents = (usize, u64, Vec<u32>, Vec<u8>);

    /// The frames of `src`, or the error's text.
    fn contents(
        src: impl Iterator<Item = Result<Frame, CaptureError>>,
    ) -> Vec<Result<Contents, String>> {
        src.map(|f| {
            f.map(|f| {
                let luma = f.luma().as_raw().iter().map(|v| v.to_bits()).collect();
                (f.index, f.t_s.to_bits(), luma, f.rgb8().as_raw().clone())
            })
            .map_err(|e| e.to_string())
        })
        .collect()
    }

    #[test]
    fn prefetching_yields_the_same_frames_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let mut meta = write_capture(dir.path(), 7);
        meta.camera.width = 16;
        meta.camera.height = 8;
        for i in 0..7u32 {
            image::RgbImage::from_fn(16, 8, |x, y| {
                image::Rgb([(i * 30 + x) as u8, (y * 20) as u8, (x * y) as u8])
            })
            .save(frame_path(dir.path(), i as usize))
            .unwrap();
        }
        let keep = |i: usize| i % 3 != 1;
        let plain = contents(FrameSource::open(dir.path(), &meta).unwrap().keep(keep));
        let ahead = FrameSource::open(dir.path(), &meta)
            .unwrap()
            .keep(keep)
            .prefetch(2);
        assert_eq!(ahead.len_hint(), Some(7));
        let ahead = contents(ahead);
        assert_eq!(plain.len(), 5);
        assert_eq!(plain, ahead);

        // An error travels through the queue, and the source stops after it.
        std::fs::write(frame_path(dir.path(), 3), b"not a png").unwrap();
        let plain = contents(FrameSource::open(dir.path(), &meta).unwrap());
        let ahead = contents(FrameSource::open(dir.path(), &meta).unwrap().prefetch(1));
        assert_eq!(plain.len(), 4);
        assert!(plain[3].as_ref().unwrap_err().contains("000003.png"));
        assert_eq!(plain, ahead);

        // Dropping the consumer early stops the decoder (the drop joins it).
        let mut early = FrameSource::open(dir.path(), &meta).unwrap().prefetch(1);
        assert!(early.next().unwrap().is_ok());
        drop(early);

        // A video, with skipped frames read past.
        std::fs::remove_file(frame_path(dir.path(), 3)).unwrap();
        image::RgbImage::from_pixel(16, 8, image::Rgb([9, 99, 199]))
            .save(frame_path(dir.path(), 3))
            .unwrap();
        encode_video(dir.path());
        let plain = contents(FrameSource::open(dir.path(), &meta).unwrap().keep(keep));
        let ahead = contents(
            FrameSource::open(dir.path(), &meta)
                .unwrap()
                .keep(keep)
                .prefetch(3),
        );
        assert_eq!(plain.len(), 5);
        assert_eq!(plain, ahead);
    }

    #[test]
    fn a_broken_video_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let meta = write_capture(dir.path(), 1);
        std::fs::remove_dir_all(dir.path().join(names::FRAMES)).unwrap();
        std::fs::write(dir.path().join(names::VIDEO), b"not a video").unwrap();
        // The probe rejects the file on open: ffprobe's complaint comes back, naming the file.
        let e = FrameSource::open(dir.path(), &meta)
            .unwrap_err()
            .to_string();
        assert!(e.contains("video.mp4") && e.contains("ffprobe"), "{e}");
    }

    #[test]
    fn a_missing_ffprobe_says_to_install_ffmpeg() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(names::VIDEO);
        std::fs::write(&path, b"not a video").unwrap();
        let e = probe_video_with("gallop-no-such-ffprobe", &path)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("video.mp4") && e.contains("install ffmpeg"),
            "{e}"
        );
    }

    #[test]
    fn the_video_is_checked_against_capture_json() {
        let dir = tempfile::tempdir().unwrap();
        let mut meta = write_capture(dir.path(), 4);
        meta.camera.width = 16;
        meta.camera.height = 8;
        for i in 0..4 {
            image::RgbImage::from_pixel(16, 8, image::Rgb([i * 50, 0, 0]))
                .save(frame_path(dir.path(), i as usize))
                .unwrap();
        }
        encode_video(dir.path());
        let files = FrameFiles::open(dir.path(), &meta).unwrap();
        assert_eq!(files.frame_count(), Some(4));
        let src = FrameSource::from_files(files, &meta).unwrap();
        assert_eq!(
            src.len_hint(),
            Some(4),
            "the progress total is known before decoding"
        );

        let mut m = meta.clone();
        m.camera.height = 10;
        let e = FrameSource::open(dir.path(), &m).unwrap_err().to_string();
        assert!(
            e.contains("video.mp4")
                && e.contains("the video is 16x8 but capture.json camera.height = 10"),
            "{e}"
        );
        let mut m = meta.clone();
        m.fps = 29.97;
        let e = FrameSource::open(dir.path(), &m).unwrap_err().to_string();
        assert!(
            e.contains("video.mp4") && e.contains("runs at 25 fps") && e.contains("fps = 29.97"),
            "{e}"
        );
        // Within the tolerance the rates are one.
        let mut m = meta.clone();
        m.fps = 25.02;
        assert!(FrameSource::open(dir.path(), &m).is_ok());
    }

    #[test]
    fn probe_output_is_read_with_rotation_and_counts() {
        let p = VideoProbe::parse(
            r#"{"streams":[{"width":1280,"height":720,"r_frame_rate":"30000/1001",
                "avg_frame_rate":"0/0","nb_read_packets":"300",
                "side_data_list":[{"rotation":-90}]}]}"#,
        )
        .unwrap();
        assert_eq!((p.width_px, p.height_px), (720, 1280));
        assert_eq!(p.frame_count, Some(300));
        assert_eq!(p.rates_fps().len(), 1);
        assert!((p.rates_fps()[0] - 29.97003).abs() < 1e-4);
        let e = VideoProbe::parse(r#"{"streams":[]}"#).unwrap_err();
        assert!(e.contains("no video stream"), "{e}");
        let e = VideoProbe::parse(r#"{"streams":[{"width":0,"height":720}]}"#).unwrap_err();
        assert!(e.contains("width"), "{e}");
    }

    #[test]
    fn no_frames_at_all_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let meta = write_capture(dir.path(), 0);
        std::fs::remove_dir(dir.path().join(names::FRAMES)).unwrap();
        let e = FrameSource::open(dir.path(), &meta).unwrap_err();
        assert!(e.to_string().contains("video.mp4"), "{e}");
    }
}
