//! A time range of a capture (`gallop measure --from-s A --to-s B`): which frames it holds,
//! and the sensor readings measured with them.

use crate::{num, Sensors};

/// Slack on frame times when comparing them with a range's ends, seconds: a frame at 2.0 s
/// computed as 50 / 25 = 1.9999999999999998 is "at 2 s".
pub(crate) const RANGE_EPS_S: f64 = 1e-9;

/// A time range of a capture, source time in seconds from its first frame: the frames from
/// the first at or after `from_s` up to, not including, the first at or after `to_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRange {
    /// Start, seconds from the capture's first frame (>= 0).
    pub from_s: f64,
    /// End, seconds (> `from_s`; infinite: to the end of the capture).
    pub to_s: f64,
}

impl FrameRange {
    /// A range, checked: both ends numbers, `from_s` >= 0 and before `to_s`.
    pub fn new(from_s: f64, to_s: f64) -> Result<Self, String> {
        if !from_s.is_finite() || from_s < 0.0 {
            return Err(format!(
                "the range starts at {} s: it must be a time >= 0 s from the capture's first frame",
                num(from_s)
            ));
        }
        if to_s.is_nan() || to_s <= from_s {
            return Err(format!(
                "the range ends at {} s, not after its start at {} s",
                num(to_s),
                num(from_s)
            ));
        }
        Ok(FrameRange { from_s, to_s })
    }

    /// The index of the range's first frame, from the frames' times (`None`: `i / fps`) and
    /// their count where known; an error when the capture ends before `from_s` or no frame
    /// falls inside the range.
    pub fn first_frame(
        &self,
        times_s: Option<&[f64]>,
        count: Option<usize>,
        fps: f64,
    ) -> Result<usize, String> {
        let at = |i: usize| match times_s {
            Some(ts) => ts.get(i).copied(),
            None => Some(i as f64 / fps),
        };
        let n = match (times_s, count) {
            (Some(ts), _) => Some(ts.len()),
            (None, c) => c,
        };
        let first = match times_s {
            Some(ts) => ts.partition_point(|&t| t < self.from_s - RANGE_EPS_S),
            None => ((self.from_s - RANGE_EPS_S) * fps).ceil().max(0.0) as usize,
        };
        if let Some(n) = n.filter(|&n| n > 0) {
            let last_s = at(n - 1).unwrap_or(0.0);
            if first >= n {
                return Err(format!(
                    "the range starts at {} s, after the clip's last frame (frame {} at {:.3} s)",
                    num(self.from_s),
                    n - 1,
                    last_s
                ));
            }
        }
        if let Some(t) = at(first).filter(|&t| t >= self.to_s - RANGE_EPS_S) {
            return Err(format!(
                "no frame lies in {}-{} s (the first frame after its start is at {t:.3} s)",
                num(self.from_s),
                num(self.to_s)
            ));
        }
        Ok(first)
    }
}

impl Sensors {
    /// The readings a range is measured with: each track's samples inside `from_s..=to_s`
    /// and the nearest one on each side of it (so the range's ends interpolate as in the
    /// whole log). The sensor noise, gaps and coverage are then those of the range, as for a
    /// capture cut to it.
    pub fn window(&self, from_s: f64, to_s: f64) -> Sensors {
        let cut = |track: &crate::SensorTrack| {
            let t = &track.t_s;
            let a = t.partition_point(|&x| x < from_s).saturating_sub(1);
            let b = (t.partition_point(|&x| x <= to_s) + 1).min(t.len());
            crate::SensorTrack {
                t_s: t[a..b].to_vec(),
                value: track.value[a..b].to_vec(),
            }
        };
        Sensors {
            range_m: cut(&self.range_m),
            pitch_deg: cut(&self.pitch_deg),
            yaw_deg: cut(&self.yaw_deg),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_checked() {
        assert!(FrameRange::new(1.0, 2.0).is_ok());
        assert!(FrameRange::new(1.0, f64::INFINITY).is_ok());
        let e = FrameRange::new(-1.0, 2.0).unwrap_err();
        assert!(e.contains("starts at -1 s") && e.contains(">= 0"), "{e}");
        let e = FrameRange::new(3.0, 2.0).unwrap_err();
        assert!(e.contains("ends at 2 s, not after its start at 3 s"), "{e}");
        assert!(FrameRange::new(2.0, 2.0).is_err());
        assert!(FrameRange::new(f64::NAN, 2.0).is_err());
    }

    #[test]
    fn the_first_frame_is_the_first_at_or_after_the_start() {
        let r = FrameRange::new(2.0, 4.0).unwrap();
        assert_eq!(r.first_frame(None, Some(100), 25.0), Ok(50));
        let r = FrameRange::new(2.01, 4.0).unwrap();
        assert_eq!(r.first_frame(None, Some(100), 25.0), Ok(51));
        let ts = [0.0, 0.04, 0.12, 0.16];
        let r = FrameRange::new(0.05, 1.0).unwrap();
        assert_eq!(r.first_frame(Some(&ts), None, 25.0), Ok(2));
        let e = FrameRange::new(5.0, 6.0)
            .unwrap()
            .first_frame(None, Some(100), 25.0)
            .unwrap_err();
        assert!(
            e.contains("starts at 5 s, after the clip's last frame (frame 99 at 3.960 s)"),
            "{e}"
        );
        let e = FrameRange::new(0.13, 0.15)
            .unwrap()
            .first_frame(Some(&ts), None, 25.0)
            .unwrap_err();
        assert!(e.contains("no frame lies in 0.13-0.15 s"), "{e}");
    }

    #[test]
    fn the_window_keeps_one_reading_beyond_each_end() {
        let s = Sensors::parse(
            "t_s,range_m,pitch_deg,yaw_deg\n0,100,30,0\n1,101,,0\n2,102,31,0\n3,103,,0\n4,104,32,0\n",
        )
        .unwrap();
        let w = s.window(1.5, 2.5);
        assert_eq!(w.range_m.t_s, vec![1.0, 2.0, 3.0]);
        assert_eq!(w.range_m.value, vec![101.0, 102.0, 103.0]);
        assert_eq!(w.pitch_deg.t_s, vec![0.0, 2.0, 4.0]);
        assert_eq!(s.window(-5.0, 50.0), s);
        assert_eq!(s.window(2.0, 2.0).range_m.t_s, vec![1.0, 2.0, 3.0]);
    }
}
