//! Live frame sources and the feed that paces them into the run.
//!
//! A [`LiveSource`] yields the analysed frames of a stream in order. The [`Feed`] reads it on a
//! thread of its own into a short queue: from a live source (a camera, a stream, a file or the
//! simulator played in real time) a frame that finds the queue full is dropped and counted,
//! so a monitor that falls behind loses frames, says how many, and never grows its memory;
//! from a file read as fast as it decodes nothing is dropped (the reader waits).

use gallop_capture::Frame;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Why a source stopped.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The capture folder or its frames could not be read.
    #[error(transparent)]
    Capture(#[from] gallop_capture::CaptureError),
    /// A stream could not be opened or read, after every retry.
    #[error("{0}")]
    Stream(String),
}

/// What a source has ridden over so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceStats {
    /// Times the stream was lost and opened again.
    pub reconnects: u64,
}

/// A stream of analysed frames, in order (index and time from the stream's start).
pub trait LiveSource: Send {
    /// What the source is, for messages (`rtsp://...`, a folder, `sim:PRESET`).
    fn describe(&self) -> String;
    /// The next analysed frame; `None` at the end of the stream. An error is one the source
    /// could not ride over (a stream retries before it gives up).
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>>;
    /// Whether frames come at the rate of the world (a camera, a stream, a paced file), so
    /// that a monitor which falls behind must drop some.
    fn is_live(&self) -> bool;
    /// What it has ridden over.
    fn stats(&self) -> SourceStats {
        SourceStats::default()
    }
}

/// Plays a source's frames at their own times (a file or the simulator `--realtime`), sped up
/// by `speed` (accelerated time for a benchmark).
pub struct Paced<S> {
    inner: S,
    speed: f64,
    start: Option<(Instant, f64)>,
}

impl<S: LiveSource> Paced<S> {
    /// `inner` played `speed` times faster than real time.
    pub fn new(inner: S, speed: f64) -> Self {
        Paced {
            inner,
            speed: if speed.is_finite() && speed > 0.0 {
                speed
            } else {
                1.0
            },
            start: None,
        }
    }
}

impl<S: LiveSource> LiveSource for Paced<S> {
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        let f = self.inner.next_frame()?;
        if let Ok(frame) = &f {
            let (t0, s0) = *self.start.get_or_insert((Instant::now(), frame.t_s));
            let due = t0 + Duration::from_secs_f64(((frame.t_s - s0) / self.speed).max(0.0));
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        Some(f)
    }
    fn is_live(&self) -> bool {
        true
    }
    fn stats(&self) -> SourceStats {
        self.inner.stats()
    }
}

/// Counters the feed shares with its reader thread.
#[derive(Debug, Default)]
struct Counters {
    read: AtomicU64,
    dropped: AtomicU64,
    reconnects: AtomicU64,
}

/// What came out of the feed so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FeedStats {
    /// Analysed frames the source gave.
    pub read: u64,
    /// Of those, dropped because the monitor was behind.
    pub dropped: u64,
    /// Reconnections of the source.
    pub reconnects: u64,
}

/// One item from the feed.
pub enum Next {
    /// A frame to track.
    Frame(Box<Frame>),
    /// Nothing within the wait: the loop may do other work (sensors, a due estimate).
    Idle,
    /// The stream ended.
    End,
    /// The source failed.
    Failed(SourceError),
}

/// A source read on its own thread into a short queue.
pub struct Feed {
    rx: Receiver<Result<Frame, SourceError>>,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    describe: String,
    /// Frames taken and given back (`put_back`), served before the queue.
    returned: Mutex<VecDeque<Frame>>,
}

impl Feed {
    /// Starts reading `source`, holding at most `depth` frames ahead of the monitor.
    pub fn start(mut source: Box<dyn LiveSource>, depth: usize) -> Self {
        let (tx, rx) = sync_channel(depth.max(1));
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let describe = source.describe();
        let (c, s) = (counters.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let live = source.is_live();
            while !s.load(Ordering::Relaxed) {
                let Some(item) = source.next_frame() else {
                    break;
                };
                c.reconnects
                    .store(source.stats().reconnects, Ordering::Relaxed);
                let failed = item.is_err();
                c.read.fetch_add(u64::from(!failed), Ordering::Relaxed);
                if live && !failed {
                    match tx.try_send(item) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => {
                            c.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(TrySendError::Disconnected(_)) => break,
                    }
                } else if tx.send(item).is_err() || failed {
                    break;
                }
            }
        });
        Feed {
            rx,
            counters,
            stop,
            thread: Some(thread),
            describe,
            returned: Mutex::new(VecDeque::new()),
        }
    }

    /// Gives `frames` (taken from this feed, in order) back: the next calls to `next` return
    /// them first. The detector of `gallop monitor --auto` reads a source's first second
    /// before the run can start, and the run must still begin on the frame detected on.
    pub fn put_back(&self, frames: Vec<Frame>) {
        let mut q = self.returned.lock().unwrap_or_else(|e| e.into_inner());
        for f in frames.into_iter().rev() {
            q.push_front(f);
        }
    }

    /// The next frame, waiting at most `wait`.
    pub fn next(&self, wait: Duration) -> Next {
        let returned = self
            .returned
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .pop_front();
        if let Some(f) = returned {
            return Next::Frame(Box::new(f));
        }
        match self.rx.recv_timeout(wait) {
            Ok(Ok(f)) => Next::Frame(Box::new(f)),
            Ok(Err(e)) => Next::Failed(e),
            Err(RecvTimeoutError::Timeout) => Next::Idle,
            Err(RecvTimeoutError::Disconnected) => Next::End,
        }
    }

    /// What the source is.
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// Frames read and dropped so far.
    pub fn stats(&self) -> FeedStats {
        FeedStats {
            read: self.counters.read.load(Ordering::Relaxed),
            dropped: self.counters.dropped.load(Ordering::Relaxed),
            reconnects: self.counters.reconnects.load(Ordering::Relaxed),
        }
    }
}

impl Drop for Feed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Unblock a reader waiting on a full queue.
        while self.rx.try_recv().is_ok() {}
        if let Some(t) = self.thread.take() {
            // A reader blocked inside its source (a silent stream) is left to end with the
            // process rather than hang the monitor's exit.
            if t.is_finished() {
                let _ = t.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_capture::Pixels;

    /// Frames at 12.5 fps, as fast as asked.
    struct Counting {
        n: usize,
        next: usize,
        live: bool,
    }

    impl LiveSource for Counting {
        fn describe(&self) -> String {
            "counting".into()
        }
        fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
            (self.next < self.n).then(|| {
                let i = self.next;
                self.next += 1;
                let img = image::RgbImage::new(8, 8);
                Ok(Frame::new(2 * i, i as f64 * 0.08, Pixels::Rgb8(img)))
            })
        }
        fn is_live(&self) -> bool {
            self.live
        }
    }

    fn drain(feed: &Feed, slow: Duration) -> Vec<usize> {
        let mut got = Vec::new();
        loop {
            match feed.next(Duration::from_secs(5)) {
                Next::Frame(f) => {
                    got.push(f.index);
                    std::thread::sleep(slow);
                }
                Next::End => return got,
                Next::Idle => panic!("the source stalled"),
                Next::Failed(e) => panic!("{e}"),
            }
        }
    }

    #[test]
    fn a_file_read_as_fast_as_it_decodes_loses_nothing() {
        let feed = Feed::start(
            Box::new(Counting {
                n: 40,
                next: 0,
                live: false,
            }),
            2,
        );
        let got = drain(&feed, Duration::from_millis(2));
        assert_eq!(got, (0..40).map(|i| 2 * i).collect::<Vec<_>>());
        assert_eq!(feed.stats().dropped, 0);
    }

    #[test]
    fn frames_put_back_come_first_and_in_order() {
        let feed = Feed::start(
            Box::new(Counting {
                n: 10,
                next: 0,
                live: false,
            }),
            2,
        );
        let mut taken = Vec::new();
        for _ in 0..3 {
            match feed.next(Duration::from_secs(5)) {
                Next::Frame(f) => taken.push(*f),
                _ => panic!("the source stalled"),
            }
        }
        feed.put_back(taken);
        let got = drain(&feed, Duration::ZERO);
        assert_eq!(got, (0..10).map(|i| 2 * i).collect::<Vec<_>>());
    }

    #[test]
    fn a_live_source_that_outruns_the_monitor_drops_and_counts() {
        let source = Paced::new(
            Counting {
                n: 60,
                next: 0,
                live: true,
            },
            8.0, // a frame every 10 ms
        );
        let feed = Feed::start(Box::new(source), 2);
        let got = drain(&feed, Duration::from_millis(30));
        let s = feed.stats();
        assert_eq!(s.read, 60);
        assert!(s.dropped > 10, "{s:?}");
        assert_eq!(
            got.len() as u64 + s.dropped,
            60,
            "every frame seen or counted"
        );
        assert!(got.windows(2).all(|w| w[0] < w[1]), "still in order");
    }
}
