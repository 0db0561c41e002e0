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
    },
}

/// Which frames of the source to yield.
type Keep = Box<dyn FnMut(usize) -> bool + Send>;

/// An iterator over the frames of a capture, in order.
pub struct FrameSource {
    backend: Backend,
    fps: f64,
    width: u32,
    height: u32,
    next: usize,
    keep: Keep,
    failed: bool,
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

impl FrameSource {
    /// Opens `frames/` or, when there is none, `video.mp4`.
    pub fn open(dir: &Path, meta: &CaptureMeta) -> Result<Self, CaptureError> {
        let (w, h) = (meta.camera.width, meta.camera.height);
        let backend = if dir.join(names::FRAMES).is_dir() {
            Backend::Pngs(list_frames(dir)?)
        } else if dir.join(names::VIDEO).is_file() {
            open_video(&dir.join(names::VIDEO), w, h)?
        } else {
            return Err(CaptureError::invalid(
                dir,
                None,
                format!(
                    "has neither a `{}/` folder nor `{}`",
                    names::FRAMES,
                    names::VIDEO
                ),
            ));
        };
        Ok(FrameSource {
            backend,
            fps: meta.fps,
            width: w,
            height: h,
            next: 0,
            keep: Box::new(|_| true),
            failed: false,
        })
    }

    /// Yields only the frames for which `keep(index)` is true (the analysis frame rate).
    pub fn keep(mut self, keep: impl FnMut(usize) -> bool + Send + 'static) -> Self {
        self.keep = Box::new(keep);
        self
    }

    /// Number of frames, when known without decoding (a frames folder).
    pub fn len_hint(&self) -> Option<usize> {
        match &self.backend {
            Backend::Pngs(p) => Some(p.len()),
            Backend::Video { .. } => None,
        }
    }

    fn check_size(&self, path: &Path, pixels: &Pixels) -> Result<(), CaptureError> {
        let (w, h) = pixels.dimensions();
        if (w, h) != (self.width, self.height) {
            return Err(CaptureError::invalid(
                path,
                None,
                format!(
                    "frame is {w}x{h} but capture.json says the camera is {}x{}",
                    self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    fn next_frame(&mut self) -> Option<Result<Frame, CaptureError>> {
        loop {
            let index = self.next;
            let wanted = match &self.backend {
                Backend::Pngs(p) if index >= p.len() => return None,
                _ => (self.keep)(index),
            };
            self.next += 1;
            let t_s = index as f64 / self.fps;
            match &mut self.backend {
                Backend::Pngs(paths) => {
                    if !wanted {
                        continue;
                    }
                    let path = paths[index].clone();
                    let img = match image::open(&path) {
                        Ok(i) => i,
                        Err(e) => {
                            return Some(Err(CaptureError::invalid(
                                &path,
                                None,
                                format!("cannot decode: {e}"),
                            )))
                        }
                    };
                    let pixels = Pixels::from_dynamic(img);
                    if let Err(e) = self.check_size(&path, &pixels) {
                        return Some(Err(e));
                    }
                    return Some(Ok(Frame::new(index, t_s, pixels)));
                }
                Backend::Video {
                    path,
                    child,
                    stdout,
                    frame_bytes,
                    skipped,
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
                        Ok(false) => return video_end(path, child),
                        Ok(true) => {}
                        Err(e) => return Some(Err(CaptureError::io(path, e))),
                    }
                    if !wanted {
                        continue;
                    }
                    let buf = fresh;
                    let img = image::RgbImage::from_raw(self.width, self.height, buf)
                        .expect("buffer sized to the frame");
                    return Some(Ok(Frame::new(index, t_s, Pixels::Rgb8(img))));
                }
            }
        }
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
    let msg = msg
        .lines()
        .last()
        .unwrap_or("no message")
        .trim()
        .to_string();
    Some(Err(CaptureError::invalid(
        path,
        None,
        format!("ffmpeg could not decode the video ({status}): {msg}"),
    )))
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

fn open_video(path: &Path, width: u32, height: u32) -> Result<Backend, CaptureError> {
    // The ffmpeg CLI rather than linked libav: no build-time dependencies, and decoding is not
    // the bottleneck (the frames are analysed at 10-15 fps).
    let mut child = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args([
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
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
    /// Number of frames, when known without decoding (a frames folder).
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

        let dir = tempfile::tempdir().unwrap();
        let mut meta = write_capture(dir.path(), 1);
        meta.camera.width = 9;
        let e = FrameSource::open(dir.path(), &meta)
            .unwrap()
            .next()
            .unwrap()
            .unwrap_err();
        assert!(e.to_string().contains("8x4"), "{e}");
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
        assert_eq!(src.len_hint(), None);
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
        let mut src = FrameSource::open(dir.path(), &meta).unwrap();
        // ffmpeg rejects the file: its complaint comes back, naming the file.
        let e = src.next().unwrap().unwrap_err().to_string();
        assert!(e.contains("video.mp4") && e.contains("ffmpeg"), "{e}");
        assert!(src.next().is_none());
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
