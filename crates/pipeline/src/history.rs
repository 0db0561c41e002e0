//! What a run keeps of each analysed frame for stage 4: its time, its video index, and per
//! conductor whether it was present and its centreline (200 points, never the frame).
//!
//! `measure` keeps the whole clip; a live run (`gallop monitor`) forgets what has left its
//! longest window, so its memory stays flat however long it runs, and measures any suffix
//! (the last `--window-s`) with the same stage 4 as `measure`.

use gallop_segment::TrackLog;

/// One centreline per conductor per frame (`None`: lost, or no usable mask).
pub(crate) type Lines = Vec<Vec<Option<Vec<[f64; 2]>>>>;

/// The per-frame record of a run.
#[derive(Debug, Clone, Default)]
pub(crate) struct History {
    /// Frame times, seconds.
    pub times_s: Vec<f64>,
    /// Video frame indices.
    pub indices: Vec<usize>,
    /// Per conductor, per frame: what the tracker said.
    pub present: Vec<Vec<bool>>,
    /// Per conductor, per frame.
    pub centrelines: Lines,
    /// Frames forgotten from the front since the run started.
    pub forgotten: usize,
}

impl History {
    /// An empty record for `conductors` conductors.
    pub fn new(conductors: usize) -> Self {
        History {
            present: vec![Vec::new(); conductors],
            centrelines: vec![Vec::new(); conductors],
            ..History::default()
        }
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.times_s.len()
    }

    /// The first frame held at or after `t_s` (the start of a window).
    pub fn first_at(&self, t_s: f64) -> usize {
        self.times_s.partition_point(|&t| t < t_s)
    }

    /// Drops the first `k` frames; returns how many went.
    pub fn forget(&mut self, k: usize) -> usize {
        let k = k.min(self.len());
        self.times_s.drain(..k);
        self.indices.drain(..k);
        for p in &mut self.present {
            p.drain(..k);
        }
        for c in &mut self.centrelines {
            c.drain(..k);
        }
        self.forgotten += k;
        k
    }

    /// The centrelines from frame `k` on (a copy: stabilisation moves them in place).
    pub fn lines_from(&self, k: usize) -> Lines {
        self.centrelines.iter().map(|c| c[k..].to_vec()).collect()
    }

    /// Each conductor's presence log over the frames from `k` on, as the trackers' own logs
    /// would have it had the run started there.
    pub fn logs_from(&self, k: usize) -> Vec<TrackLog> {
        self.present
            .iter()
            .map(|p| {
                let mut log = TrackLog::new();
                for (&i, &present) in self.indices[k..].iter().zip(&p[k..]) {
                    log.push(i, present);
                }
                log
            })
            .collect()
    }

    /// Per conductor: frames from `k` on that had a usable centreline.
    pub fn centreline_frames_from(&self, k: usize) -> Vec<usize> {
        self.centrelines
            .iter()
            .map(|c| c[k..].iter().filter(|x| x.is_some()).count())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(n: usize) -> History {
        let mut h = History::new(2);
        for i in 0..n {
            h.times_s.push(i as f64 * 0.08);
            h.indices.push(2 * i);
            for c in 0..2 {
                let here = (i + c) % 5 != 0;
                h.present[c].push(here);
                h.centrelines[c].push(here.then(|| vec![[i as f64, c as f64]]));
            }
        }
        h
    }

    #[test]
    fn a_window_is_the_suffix_of_the_record() {
        let h = filled(50);
        let k = h.first_at(1.0);
        assert_eq!(
            k, 13,
            "0.08 s frames: the 13th is the first at 1.0 s or later"
        );
        let lines = h.lines_from(k);
        assert_eq!(lines[0].len(), 37);
        assert_eq!(lines[1][0], h.centrelines[1][13]);
        let logs = h.logs_from(k);
        assert_eq!(logs[0].frames(), 37);
        assert_eq!(
            logs[0].tracked(),
            h.present[0][13..].iter().filter(|&&p| p).count()
        );
        assert_eq!(
            h.centreline_frames_from(k)[1],
            h.centrelines[1][13..].iter().flatten().count()
        );
    }

    #[test]
    fn forgetting_keeps_the_rest_aligned() {
        let mut h = filled(50);
        assert_eq!(h.forget(20), 20);
        assert_eq!(h.len(), 30);
        assert_eq!(h.forgotten, 20);
        assert_eq!(h.indices[0], 40);
        assert_eq!(h.present[1].len(), 30);
        assert_eq!(h.centrelines[0][0], filled(50).centrelines[0][20]);
        assert_eq!(h.forget(100), 30);
        assert_eq!(h.len(), 0);
    }

    #[test]
    fn logs_from_the_start_match_a_tracker_log() {
        let h = filled(30);
        let mut direct = TrackLog::new();
        for (&i, &p) in h.indices.iter().zip(&h.present[0]) {
            direct.push(i, p);
        }
        let rebuilt = &h.logs_from(0)[0];
        assert_eq!(rebuilt.frames(), direct.frames());
        assert_eq!(rebuilt.lost_ranges(), direct.lost_ranges());
        assert_eq!(rebuilt.reacquisitions(), direct.reacquisitions());
    }
}
