//! When each frame of a simulated recording was taken, and what its timestamp says.
//!
//! A field recorder does not always deliver one new picture every `1 / fps`: it loses capture
//! instants (dropped frames: a gap of two intervals in the timestamps), fills a slot it had no
//! picture for with the last one (duplicated frames: the same picture at its own regular
//! timestamp) and stamps frames with a wandering clock (variable frame rate). The scene's
//! [`RecordingSpec`] says which; this module turns it into two exact lists per frame: the
//! time the picture was taken (what `truth.json` and the renderer use) and the timestamp the
//! video carries (what the encoder writes). They differ on duplicated frames, and by the
//! camera clock's rate error (`recording.clock_sigma_ppm`, drawn per seed) everywhere: the
//! picture times are true times, the stamps the camera's.

use crate::rng;
use crate::scene::{RecordingSpec, Scene};
use rand::Rng;

/// The timing of every frame of a clip.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTiming {
    /// Time the picture of frame `i` was taken, seconds from the first frame.
    pub picture_time_s: Vec<f64>,
    /// Presentation timestamp of frame `i` in the video, seconds from the first frame.
    pub stamp_s: Vec<f64>,
    /// The frame whose picture frame `i` shows: `i`, or an earlier frame it repeats.
    pub picture_of: Vec<usize>,
    /// How fast the camera's clock runs, parts per million: a stamp is `(1 + ε)` times the
    /// true time since the first frame.
    pub clock_error_ppm: f64,
}

impl FrameTiming {
    /// The timing the scene's recording asks for: `i / fps` for a clean recording.
    pub fn new(scene: &Scene) -> Self {
        let r: &RecordingSpec = &scene.recording;
        let n = scene.frames;
        let period_s = 1.0 / scene.fps;
        let mut jitter = rng::stream(scene.seed, "recording-jitter");
        let mut stamp_s = Vec::with_capacity(n);
        let mut slot = 0usize;
        for i in 0..n {
            // Capture slot k is lost when (k + 1) is a multiple of drop_every.
            while r.drop_every > 0 && (slot + 1).is_multiple_of(r.drop_every) {
                slot += 1;
            }
            // The first frame is exact: times are counted from it, by the reader too.
            let j_s = if i == 0 || r.jitter_ms <= 0.0 {
                0.0
            } else {
                jitter.random_range(-r.jitter_ms..=r.jitter_ms) * 1e-3
            };
            stamp_s.push(slot as f64 * period_s + j_s);
            slot += 1;
        }
        let mut picture_of: Vec<usize> = (0..n).collect();
        if r.duplicate_every > 0 {
            for i in (r.duplicate_every - 1..n).step_by(r.duplicate_every) {
                if i > 0 {
                    picture_of[i] = picture_of[i - 1];
                }
            }
        }
        let clock_error_ppm = rng::constant_error(scene.seed, "camera-clock", r.clock_sigma_ppm);
        let mut t = FrameTiming {
            picture_time_s: Vec::new(),
            stamp_s,
            picture_of,
            clock_error_ppm,
        };
        t.picture_time_s = t
            .picture_of
            .iter()
            .map(|&p| t.true_time_s(t.stamp_s[p]))
            .collect();
        t
    }

    /// The true time of a stamp on the recorder's clock (the video's and the sensor log's).
    pub fn true_time_s(&self, stamp_s: f64) -> f64 {
        stamp_s / (1.0 + self.clock_error_ppm * 1e-6)
    }

    /// Whether every frame shows its own picture at exactly `i / fps`.
    pub fn is_regular(&self, fps: f64) -> bool {
        self.picture_of.iter().enumerate().all(|(i, &p)| i == p)
            && self
                .stamp_s
                .iter()
                .enumerate()
                .all(|(i, &t)| (t - i as f64 / fps).abs() < 1e-12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(drop: usize, dup: usize, jitter_ms: f64) -> Scene {
        let mut s = Scene {
            frames: 12,
            ..Scene::default()
        };
        s.recording.drop_every = drop;
        s.recording.duplicate_every = dup;
        s.recording.jitter_ms = jitter_ms;
        s.recording.clock_sigma_ppm = 0.0;
        s
    }

    #[test]
    fn a_camera_clock_off_by_parts_per_million_stretches_the_picture_times_only() {
        let mut s = scene(0, 0, 0.0);
        s.recording.clock_sigma_ppm = 50.0;
        let errors: Vec<f64> = (1..=400)
            .map(|seed| {
                s.seed = seed;
                let t = FrameTiming::new(&s);
                assert!(t.is_regular(25.0), "the stamps stay i / fps");
                let e = t.clock_error_ppm;
                let want = t.stamp_s[11] / (1.0 + e * 1e-6);
                assert_eq!(t.true_time_s(t.stamp_s[11]), t.picture_time_s[11]);
                assert!((t.picture_time_s[11] - want).abs() < 1e-15);
                assert_eq!(t, FrameTiming::new(&s), "deterministic");
                e
            })
            .collect();
        let sd = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((42.0..58.0).contains(&sd), "{sd} ppm");
        assert!(errors.iter().any(|e| *e > 0.0) && errors.iter().any(|e| *e < 0.0));
    }

    #[test]
    fn a_clean_recording_is_i_over_fps() {
        let t = FrameTiming::new(&scene(0, 0, 0.0));
        assert!(t.is_regular(25.0));
        assert_eq!(t.stamp_s[5], 5.0 / 25.0);
        assert_eq!(t.picture_time_s, t.stamp_s);
    }

    #[test]
    fn drops_leave_gaps_and_duplicates_repeat_the_picture() {
        let t = FrameTiming::new(&scene(4, 0, 0.0));
        // Slots 3, 7, 11 are lost.
        let slots: Vec<f64> = t.stamp_s.iter().map(|s| (s * 25.0).round()).collect();
        assert_eq!(&slots[..6], &[0.0, 1.0, 2.0, 4.0, 5.0, 6.0]);
        assert!(!t.is_regular(25.0));

        let t = FrameTiming::new(&scene(0, 3, 0.0));
        assert_eq!(&t.picture_of[..7], &[0, 1, 1, 3, 4, 4, 6]);
        assert_eq!(t.picture_time_s[2], t.stamp_s[1]);
        assert_eq!(t.stamp_s[2], 2.0 / 25.0);
    }

    #[test]
    fn jitter_stays_within_its_bound_and_the_first_frame_is_exact() {
        let t = FrameTiming::new(&scene(0, 0, 6.0));
        assert_eq!(t.stamp_s[0], 0.0);
        let off: Vec<f64> = (0..12).map(|i| t.stamp_s[i] - i as f64 / 25.0).collect();
        assert!(off.iter().all(|o| o.abs() <= 6e-3 + 1e-12), "{off:?}");
        assert!(off.iter().any(|o| o.abs() > 1e-3), "{off:?}");
        assert_eq!(t, FrameTiming::new(&scene(0, 0, 6.0)), "deterministic");
    }
}
