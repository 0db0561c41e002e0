//! When each frame of a video was taken: its presentation timestamp, or `i / fps`.
//!
//! A field recorder does not always deliver one new picture every `1 / fps`. It loses frames
//! (a gap in the timestamps), stamps them with a wandering clock (variable frame rate), or
//! fills a slot it had no picture for with the last one again (a duplicated frame: the same
//! picture at its own timestamp). Timing the frames by their index would then shift every
//! frame after a gap and bias the frequency; a repeated picture would count as a second
//! observation at the wrong time and smooth the motion. So:
//!
//! - the frames of a video are timed by their presentation timestamps (read by `ffprobe`
//!   from the container, no decoding) whenever these depart from `i / fps` by more than
//!   [`STAMP_TOLERANCE_FRAMES`]; otherwise by `i / fps` exactly, as before;
//! - a frame whose picture repeats the one before (or whose timestamp equals the one before)
//!   is a duplicate: it is not yielded when the picture it repeats was, and otherwise carries
//!   the time that picture was first shown;
//! - [`TimingReport`] counts what was found, and [`TimingReport::warning`] says it in the
//!   report.
//!
//! PNG frames carry no timestamps and are timed `i / fps`.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// Timestamps within this many frame intervals of `i / fps` are the regular grid (an mp4's
/// clock ticks round them by microseconds); beyond it the frames are timed by them.
pub const STAMP_TOLERANCE_FRAMES: f64 = 0.05;

/// An interval between two frames more than this many frame intervals off a whole number of
/// intervals is irregular (variable frame rate).
pub const IRREGULAR_FRAMES: f64 = 0.25;

/// What a video's timestamps and pictures said about its frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TimingReport {
    /// The nominal frame rate the grid is built on (capture.json's), frames per second.
    pub fps: f64,
    /// Timestamps the container lists.
    pub timestamps: usize,
    /// Frames the decoder delivered (when decoding has ended; else so far).
    pub decoded: usize,
    /// Whether the frames are timed by their timestamps (rather than `i / fps`).
    pub from_timestamps: bool,
    /// Largest distance of a timestamp from `i / fps`, seconds.
    pub max_offset_s: f64,
    /// Frames missing from the nominal grid: the gaps in the timestamps, in frame intervals
    /// less one.
    pub dropped: usize,
    /// Intervals off a whole number of frame intervals by more than [`IRREGULAR_FRAMES`].
    pub irregular: usize,
    /// Frames that repeat the picture (or the timestamp) of the frame before.
    pub duplicated: usize,
}

impl TimingReport {
    /// The report's sentence about the frame timing, when it departs from `i / fps` or
    /// pictures repeat; `None` for a clean constant-rate video.
    pub fn warning(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.from_timestamps {
            let mut faults = Vec::new();
            if self.dropped > 0 {
                faults.push(format!(
                    "{} frame(s) dropped (gaps in the timestamps)",
                    self.dropped
                ));
            }
            if self.irregular > 0 {
                faults.push(format!(
                    "{} irregular interval(s) (variable frame rate: off the {} fps grid by over a quarter frame)",
                    self.irregular,
                    self.fps
                ));
            }
            let faults = if faults.is_empty() {
                String::new()
            } else {
                format!(": {}", faults.join(", "))
            };
            parts.push(format!(
                "frames timed by the video's presentation timestamps, which depart from frame / fps by up to {:.1} ms{faults}",
                self.max_offset_s * 1e3
            ));
        }
        if self.duplicated > 0 {
            parts.push(format!(
                "{} duplicated frame(s) (the picture of the frame before again): analysed once, at the time the picture was first shown",
                self.duplicated
            ));
        }
        if self.decoded > 0 && self.timestamps > 0 && self.decoded != self.timestamps {
            parts.push(format!(
                "the decoder gave {} frames but the container lists {} timestamps: frames past the list are timed from the last one at {} fps",
                self.decoded, self.timestamps, self.fps
            ));
        }
        (!parts.is_empty()).then(|| format!("video timing: {}", parts.join("; ")))
    }
}

/// A shared view of a frame source's [`TimingReport`]: the decoding may run on a thread of its
/// own, and the report is complete once the frames have all been read.
#[derive(Debug, Clone, Default)]
pub struct TimingNotes(Arc<Mutex<TimingReport>>);

impl TimingNotes {
    /// What has been found so far.
    pub fn report(&self) -> TimingReport {
        self.lock().clone()
    }

    /// [`TimingReport::warning`] of what has been found so far.
    pub fn warning(&self) -> Option<String> {
        self.lock().warning()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, TimingReport> {
        // A panic elsewhere while holding it leaves counts, which are still readable.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn update(&self, f: impl FnOnce(&mut TimingReport)) {
        f(&mut self.lock());
    }
}

/// The times of a video's frames from its sorted presentation timestamps (seconds, any
/// origin): `None` for the regular grid `i / fps`, else each frame's time from the first.
pub(crate) fn frame_times(
    stamps_s: &[f64],
    fps: f64,
    report: &mut TimingReport,
) -> Option<Vec<f64>> {
    report.fps = fps;
    report.timestamps = stamps_s.len();
    let &t0 = stamps_s.first()?;
    let period_s = 1.0 / fps;
    let rel: Vec<f64> = stamps_s.iter().map(|t| t - t0).collect();
    report.max_offset_s = rel
        .iter()
        .enumerate()
        .map(|(i, t)| (t - i as f64 * period_s).abs())
        .fold(0.0, f64::max);
    for w in rel.windows(2) {
        let steps = (w[1] - w[0]) / period_s;
        let whole = steps.round();
        if whole >= 2.0 {
            report.dropped += whole as usize - 1;
        }
        if (steps - whole).abs() > IRREGULAR_FRAMES {
            report.irregular += 1;
        }
    }
    let equal = rel.windows(2).any(|w| w[1] <= w[0]);
    report.from_timestamps = equal || report.max_offset_s > STAMP_TOLERANCE_FRAMES * period_s;
    report.from_timestamps.then_some(rel)
}

/// Pixels of each row compared to find a repeated frame: the first [`BLOCK_PX`] of every
/// [`BLOCK_STEP`] x [`BLOCK_PX`] (a quarter of the cost of the whole frame, in runs long
/// enough to copy fast; a repeat is identical everywhere). Every row, because a thin, nearly
/// horizontal wire lies between sampled rows and its motion would go unseen.
const BLOCK_PX: usize = 16;
/// See [`BLOCK_PX`].
const BLOCK_STEP: usize = 4;
/// A value differing by more than this many code values has changed (the re-encoding of a
/// repeated picture moves most values by 0-2 codes; a new picture moves a moving wire's edges
/// by tens, and sensor noise by a few).
const CHANGED_CODES: u8 = 8;
/// Frames whose changed fraction sets what a new picture looks like.
const HISTORY: usize = 25;

/// Finds frames that repeat the picture before them, by the fraction of sampled values that
/// changed by more than [`CHANGED_CODES`]. A repeat a field encoder codes changes nothing
/// (measured: 0 of the values, H.264 720p at 4 Mbit/s and 360p at 2 Mbit/s), while a new
/// picture of a moving wire changes 0.4-2 % (down to 23 % of the clip's median at a turning
/// point). So a repeat changes at most 1e-4 of the values and under a twentieth of the median
/// of the last [`HISTORY`] new pictures: nearly exact, since a frame the decoder gives twice
/// carries no new observation whatever the recorder did, while calling a slow new picture a
/// repeat would lose it; and relative to the clip, so a still scene whose frames all look
/// alike is not taken for a string of duplicates. The first three frames, with no history
/// yet, are never called duplicates by their picture. (An encoder refining a repeated picture
/// at high quality, x264 at CRF 18 on a 128x64 frame, changes 2e-3: that is missed, and the
/// frame keeps its own timestamp.)
///
/// Hand-written: the decoded frames are at hand and this is one pass over a quarter of their
/// pixels; no crate does this comparison.
#[derive(Debug, Default)]
pub(crate) struct RepeatDetector {
    previous: Vec<u8>,
    sample: Vec<u8>,
    history: VecDeque<f64>,
}

impl RepeatDetector {
    /// Whether `rgb` (a `width_px`-wide RGB8 frame) repeats the frame before it.
    pub(crate) fn repeats(&mut self, rgb: &[u8], width_px: usize) -> bool {
        let row = (width_px * 3).max(1);
        self.sample.clear();
        for r in rgb.chunks_exact(row) {
            for block in r.chunks(3 * BLOCK_PX * BLOCK_STEP) {
                self.sample
                    .extend_from_slice(&block[..block.len().min(3 * BLOCK_PX)]);
            }
        }
        let repeat = if self.previous.len() == self.sample.len() && !self.sample.is_empty() {
            let changed = self
                .sample
                .iter()
                .zip(&self.previous)
                // A sum of 0/1 rather than a filter: it vectorises.
                .map(|(a, b)| usize::from(a.abs_diff(*b) > CHANGED_CODES))
                .sum::<usize>() as f64
                / self.sample.len() as f64;
            let repeat =
                self.history.len() >= 3 && changed <= 1e-4 && changed < 0.05 * self.median();
            if !repeat {
                if self.history.len() == HISTORY {
                    self.history.pop_front();
                }
                self.history.push_back(changed);
            }
            repeat
        } else {
            false
        };
        std::mem::swap(&mut self.previous, &mut self.sample);
        repeat
    }

    fn median(&self) -> f64 {
        let mut v: Vec<f64> = self.history.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_regular_grid_keeps_i_over_fps() {
        let stamps: Vec<f64> = (0..10).map(|i| 1.5 + i as f64 * 0.04 + 1e-6).collect();
        let mut r = TimingReport::default();
        assert!(frame_times(&stamps, 25.0, &mut r).is_none());
        assert!(!r.from_timestamps && r.dropped == 0 && r.irregular == 0);
        assert!(r.warning().is_none());
    }

    #[test]
    fn gaps_and_jitter_time_the_frames_and_are_counted() {
        // Frame 3 lost (a gap of two intervals), frame 6 stamped 15 ms late.
        let mut stamps: Vec<f64> = [0, 1, 2, 4, 5, 6, 7, 8]
            .iter()
            .map(|&k| k as f64 * 0.04)
            .collect();
        stamps[5] += 0.015;
        let mut r = TimingReport::default();
        let t = frame_times(&stamps, 25.0, &mut r).unwrap();
        assert!((t[3] - 0.16).abs() < 1e-12);
        assert_eq!(r.dropped, 1);
        assert_eq!(
            r.irregular, 2,
            "the intervals into and out of the late frame"
        );
        let w = r.warning().unwrap();
        assert!(
            w.contains("1 frame(s) dropped") && w.contains("2 irregular"),
            "{w}"
        );
    }

    #[test]
    fn a_repeated_picture_is_found_and_a_still_scene_is_not() {
        let (w, h) = (16usize, 16usize);
        let frame = |k: u8| -> Vec<u8> {
            (0..w * h * 3)
                .map(|i| ((i as u32 * 7 + k as u32 * 31) % 251) as u8)
                .collect()
        };
        let mut d = RepeatDetector::default();
        let found: Vec<bool> = [0u8, 1, 2, 3, 3, 4, 5, 5]
            .iter()
            .map(|&k| d.repeats(&frame(k), w))
            .collect();
        assert_eq!(
            found,
            [false, false, false, false, true, false, false, true]
        );

        let mut d = RepeatDetector::default();
        assert!(
            (0..10).all(|_| !d.repeats(&frame(0), w)),
            "a still scene has no duplicates"
        );
    }
}
