//! Track bookkeeping any backend's caller can keep: frames tracked and lost, the frame ranges
//! of each loss, re-acquisitions and how long they took.
//!
//! Backends report presence per frame (`SegmentOutput::present`); the pipeline feeds those
//! flags here, one conductor per log, and the report and the evaluation read the summary.

use std::ops::Range;

/// Presence history of one tracked object, kept as ranges (memory flat in clip length).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TrackLog {
    frames: usize,
    tracked: usize,
    lost_ranges: Vec<Range<usize>>,
    open_loss: Option<usize>,
    seen: bool,
    last_index: Option<usize>,
    /// Re-acquisitions: losses that ended with the object found again.
    reacquisitions: usize,
}

impl TrackLog {
    /// An empty log.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records frame `index` (video frame index; analysed frames need not be consecutive).
    pub fn push(&mut self, index: usize, present: bool) {
        self.frames += 1;
        if present {
            self.tracked += 1;
            if let Some(start) = self.open_loss.take() {
                self.lost_ranges.push(start..index);
                if self.seen {
                    self.reacquisitions += 1;
                }
            }
            self.seen = true;
        } else if self.open_loss.is_none() {
            self.open_loss = Some(index);
        }
        self.last_index = Some(index);
    }

    /// Analysed frames recorded.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Frames on which the object was present.
    pub fn tracked(&self) -> usize {
        self.tracked
    }

    /// Frames on which it was not.
    pub fn lost(&self) -> usize {
        self.frames - self.tracked
    }

    /// Video frame ranges `start..end` during which the object was lost (`end` = the frame it
    /// was found again, or one past the last recorded frame for a loss still open).
    pub fn lost_ranges(&self) -> Vec<Range<usize>> {
        let mut r = self.lost_ranges.clone();
        if let (Some(start), Some(last)) = (self.open_loss, self.last_index) {
            r.push(start..last + 1);
        }
        r
    }

    /// Times the object was found again after a loss.
    pub fn reacquisitions(&self) -> usize {
        self.reacquisitions
    }

    /// For each completed re-acquisition, how many video frames the loss lasted.
    pub fn recovery_frames(&self) -> Vec<usize> {
        self.lost_ranges
            .iter()
            .filter(|r| r.start > 0 || self.seen)
            .map(|r| r.end - r.start)
            .collect()
    }

    /// Whether the object was never lost after first being seen.
    pub fn continuous(&self) -> bool {
        self.lost_ranges().is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_reacquisitions() {
        let mut log = TrackLog::new();
        // Analysed every second frame; lost on frames 6..10 and from 16 to the end.
        for (k, idx) in (0..20).step_by(2).enumerate() {
            let present = !(3..5).contains(&k) && k < 8;
            log.push(idx, present);
        }
        assert_eq!(log.frames(), 10);
        assert_eq!(log.tracked(), 6);
        assert_eq!(log.lost_ranges(), vec![6..10, 16..19]);
        assert_eq!(log.reacquisitions(), 1);
        assert_eq!(log.recovery_frames(), vec![4]);
        assert!(!log.continuous());
    }
}
