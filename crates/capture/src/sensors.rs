//! `sensors.csv`: the laser range and gimbal angles, each at its own rate.
//!
//! Header `t_s,range_m,pitch_deg,yaw_deg` (any column order; extra columns are ignored). A row
//! may leave a cell empty when that sensor gave no reading at that time, so a 10 Hz laser and a
//! 50 Hz gimbal share one file. Each column is interpolated on its own; times farther than
//! [`Sensors::max_gap_s`] from a reading are flagged as gaps.

use crate::{num, quote, CaptureError};
use std::path::Path;

/// The column names of `sensors.csv`.
pub const COLUMNS: [&str; 4] = ["t_s", "range_m", "pitch_deg", "yaw_deg"];

/// Sensor times from this far on, seconds, are taken for absolute Unix time rather than time
/// from the first frame: 1e8 s is three years, longer than any clip, and every Unix time since
/// 1973 is beyond it. Caught when the file is read, before any tracking, since every frame
/// would otherwise fall outside the sensors' time span.
pub const UNIX_TIME_MIN_S: f64 = 1e8;

/// One sensor's samples, sorted by time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SensorTrack {
    /// Sample times, seconds from the first frame, strictly increasing.
    pub t_s: Vec<f64>,
    /// Sample values, in the unit of the track.
    pub value: Vec<f64>,
}

impl SensorTrack {
    /// Linear interpolation at `t_s`, clamped at the ends, with the distance to the nearest
    /// sample (0 at a sample). `None` when the track is empty.
    pub fn at(&self, t_s: f64) -> Option<(f64, f64)> {
        let n = self.t_s.len();
        if n == 0 {
            return None;
        }
        let i = self.t_s.partition_point(|&t| t <= t_s);
        Some(if i == 0 {
            (self.value[0], self.t_s[0] - t_s)
        } else if i == n {
            (self.value[n - 1], t_s - self.t_s[n - 1])
        } else {
            let (t0, t1) = (self.t_s[i - 1], self.t_s[i]);
            let w = (t_s - t0) / (t1 - t0);
            (
                self.value[i - 1] * (1.0 - w) + self.value[i] * w,
                (t_s - t0).min(t1 - t_s),
            )
        })
    }

    /// Median interval between samples, seconds (`None` with fewer than two samples).
    pub fn median_interval_s(&self) -> Option<f64> {
        let mut d: Vec<f64> = self.t_s.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        Some(d[d.len() / 2])
    }

    /// Sample standard deviation about a running mean of `half_window` samples each side: the
    /// sensor's short-term noise, which the uncertainty estimate uses when no spec is given.
    pub fn noise_std(&self, half_window: usize) -> Option<f64> {
        let n = self.value.len();
        if n < 2 * half_window + 2 {
            return None;
        }
        let mut ss = 0.0;
        let mut count = 0usize;
        for i in half_window..n - half_window {
            let w = &self.value[i - half_window..=i + half_window];
            let others = (w.iter().sum::<f64>() - self.value[i]) / (w.len() - 1) as f64;
            ss += (self.value[i] - others).powi(2);
            count += 1;
        }
        // Var(x - mean of m others) = sigma^2 (1 + 1/m).
        let m = (2 * half_window) as f64;
        Some((ss / count as f64 / (1.0 + 1.0 / m)).sqrt())
    }
}

/// The sensor state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorReading {
    /// Laser range along the optical axis to the aimed conductor, metres.
    pub range_m: f64,
    /// Gimbal pitch: elevation of the optical axis above horizontal, + up, radians.
    pub pitch_rad: f64,
    /// Gimbal yaw: azimuth of the optical axis, clockwise from above, in the gimbal's frame,
    /// radians.
    pub yaw_rad: f64,
    /// The range was interpolated across a gap (or extrapolated) wider than the allowed gap.
    pub range_gap: bool,
    /// The angles were interpolated across a gap wider than the allowed gap.
    pub angle_gap: bool,
}

/// One row to write: `None` leaves the cell empty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorRow {
    /// Time from the first frame, seconds.
    pub t_s: f64,
    /// Laser range, metres.
    pub range_m: Option<f64>,
    /// Gimbal pitch, degrees.
    pub pitch_deg: Option<f64>,
    /// Gimbal yaw, degrees.
    pub yaw_deg: Option<f64>,
}

/// All of `sensors.csv`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sensors {
    /// Laser range, metres.
    pub range_m: SensorTrack,
    /// Gimbal pitch, degrees.
    pub pitch_deg: SensorTrack,
    /// Gimbal yaw, degrees.
    pub yaw_deg: SensorTrack,
}

impl Sensors {
    /// Reads and checks `sensors.csv`; every error names the file, the line and the column.
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let text = crate::read_text(path)?;
        Self::parse(&text).map_err(|(line, msg)| CaptureError::invalid(path, line, msg))
    }

    /// Parses the text of `sensors.csv`; errors carry the 1-based line.
    pub fn parse(text: &str) -> Result<Self, (Option<usize>, String)> {
        // Spreadsheets save "CSV UTF-8" with a byte-order mark; left in, it is an invisible
        // part of the first column's name and `t_s` would be reported missing.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        if text.trim().is_empty() {
            return Err((
                None,
                format!(
                    "is empty; it needs the header `{}` and a row per reading",
                    COLUMNS.join(",")
                ),
            ));
        }
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(false)
            .from_reader(text.as_bytes());
        let header = rdr
            .headers()
            .map_err(|e| (Some(1), format!("cannot read the header: {e}")))?
            .clone();
        let mut col = [0usize; 4];
        for (k, name) in COLUMNS.iter().enumerate() {
            col[k] = header.iter().position(|h| h == *name).ok_or_else(|| {
                (
                    Some(1),
                    format!(
                        "missing column `{name}` (header is `{}`; expected `{}`)",
                        quote(&header.iter().collect::<Vec<_>>().join(",")),
                        COLUMNS.join(",")
                    ),
                )
            })?;
        }
        let mut s = Sensors::default();
        let mut last_t = f64::NEG_INFINITY;
        for rec in rdr.records() {
            let rec = rec.map_err(|e| {
                let line = e.position().map(|p| p.line() as usize);
                match e.kind() {
                    csv::ErrorKind::UnequalLengths {
                        expected_len, len, ..
                    } => (
                        line,
                        format!(
                            "row has {len} cell(s) but the header `{}` has {expected_len}",
                            quote(&header.iter().collect::<Vec<_>>().join(","))
                        ),
                    ),
                    _ => (line, e.to_string()),
                }
            })?;
            let line = rec.position().map(|p| p.line() as usize);
            let cell = |k: usize| -> Result<Option<f64>, (Option<usize>, String)> {
                let raw = rec.get(col[k]).unwrap_or("");
                if raw.is_empty() {
                    return Ok(None);
                }
                match raw.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(Some(v)),
                    _ => Err((
                        line,
                        format!(
                            "column `{}` holds `{}`, not a finite number",
                            COLUMNS[k],
                            quote(raw)
                        ),
                    )),
                }
            };
            let t = cell(0)?.ok_or((line, "column `t_s` is empty".to_string()))?;
            if t.abs() >= UNIX_TIME_MIN_S {
                let unit = if t.abs() >= 1e11 {
                    "milliseconds"
                } else {
                    "seconds"
                };
                return Err((
                    line,
                    format!(
                        "t_s = {} looks like Unix time ({unit} since 1970); t_s must be seconds from the first frame (subtract the first frame's time)",
                        num(t)
                    ),
                ));
            }
            if t <= last_t {
                return Err((
                    line,
                    format!(
                        "t_s = {} is not after the previous row's {}: rows must be sorted by time",
                        num(t),
                        num(last_t)
                    ),
                ));
            }
            last_t = t;
            if let Some(r) = cell(1)? {
                if r <= 0.0 {
                    return Err((line, format!("range_m = {} must be > 0", num(r))));
                }
                s.range_m.t_s.push(t);
                s.range_m.value.push(r);
            }
            if let Some(p) = cell(2)? {
                if p.abs() > 90.0 {
                    return Err((
                        line,
                        format!("pitch_deg = {} is outside -90..90 degrees", num(p)),
                    ));
                }
                s.pitch_deg.t_s.push(t);
                s.pitch_deg.value.push(p);
            }
            if let Some(y) = cell(3)? {
                s.yaw_deg.t_s.push(t);
                s.yaw_deg.value.push(y);
            }
        }
        for (name, track) in [
            ("range_m", &s.range_m),
            ("pitch_deg", &s.pitch_deg),
            ("yaw_deg", &s.yaw_deg),
        ] {
            if track.t_s.is_empty() {
                return Err((None, format!("column `{name}` has no readings")));
            }
        }
        Ok(s)
    }

    /// The tracks of rows sorted by time, as [`Sensors::parse`] reads them back from what
    /// [`Sensors::write`] writes (empty cells skipped), without the file's checks: for logs made
    /// in memory (the simulator's) that never go through a file.
    pub fn from_rows(rows: &[SensorRow]) -> Self {
        let mut s = Sensors::default();
        for r in rows {
            for (track, v) in [
                (&mut s.range_m, r.range_m),
                (&mut s.pitch_deg, r.pitch_deg),
                (&mut s.yaw_deg, r.yaw_deg),
            ] {
                if let Some(v) = v {
                    track.t_s.push(r.t_s);
                    track.value.push(v);
                }
            }
        }
        s
    }

    /// Writes `sensors.csv` from rows sorted by time.
    pub fn write(path: &Path, rows: &[SensorRow]) -> Result<(), CaptureError> {
        use std::fmt::Write;
        let mut out = COLUMNS.join(",");
        out.push('\n');
        let f = |v: Option<f64>| v.map(|x| format!("{x}")).unwrap_or_default();
        for r in rows {
            writeln!(
                out,
                "{},{},{},{}",
                r.t_s,
                f(r.range_m),
                f(r.pitch_deg),
                f(r.yaw_deg)
            )
            .expect("writing to a String");
        }
        std::fs::write(path, out).map_err(|e| CaptureError::io(path, e))
    }

    /// The widest gap a reading may be interpolated across before it is flagged: three median
    /// sample intervals, but at least 0.3 s (so one dropped 10 Hz laser reading is not a gap).
    pub fn max_gap_s(track: &SensorTrack) -> f64 {
        track
            .median_interval_s()
            .map(|d| (3.0 * d).max(0.3))
            .unwrap_or(0.3)
    }

    /// The interpolated sensor state at `t_s`.
    pub fn at(&self, t_s: f64) -> SensorReading {
        let flag = |track: &SensorTrack| -> (f64, bool) {
            let (v, dist) = track.at(t_s).expect("checked non-empty when read");
            // `dist` is the distance to the nearest sample; a gap of width g leaves g/2.
            (v, dist > Self::max_gap_s(track) / 2.0)
        };
        let (range_m, range_gap) = flag(&self.range_m);
        let (pitch, pg) = flag(&self.pitch_deg);
        let (yaw, yg) = flag(&self.yaw_deg);
        SensorReading {
            range_m,
            pitch_rad: pitch.to_radians(),
            yaw_rad: yaw.to_radians(),
            range_gap,
            angle_gap: pg || yg,
        }
    }

    /// Appends readings that arrive while a live run goes on (rows in time order, after what
    /// is held); returns how many readings were refused because they came at or before a
    /// track's last one (a sensor clock that stepped back, or a resent line).
    pub fn append(&mut self, rows: &[SensorRow]) -> usize {
        let mut refused = 0;
        for r in rows {
            for (track, v) in [
                (&mut self.range_m, r.range_m),
                (&mut self.pitch_deg, r.pitch_deg),
                (&mut self.yaw_deg, r.yaw_deg),
            ] {
                let Some(v) = v.filter(|v| v.is_finite()) else {
                    continue;
                };
                if !r.t_s.is_finite() || track.t_s.last().is_some_and(|&t| r.t_s <= t) {
                    refused += 1;
                    continue;
                }
                track.t_s.push(r.t_s);
                track.value.push(v);
            }
        }
        refused
    }

    /// Drops readings before `t_s`, keeping the last one before it on each track (so a time
    /// at `t_s` still interpolates): a live run's memory stays flat.
    pub fn forget_before(&mut self, t_s: f64) {
        for track in [&mut self.range_m, &mut self.pitch_deg, &mut self.yaw_deg] {
            let k = track.t_s.partition_point(|&t| t < t_s).saturating_sub(1);
            track.t_s.drain(..k);
            track.value.drain(..k);
        }
    }

    /// Whether every track holds a reading (a live run starts measuring only then).
    pub fn complete(&self) -> bool {
        !(self.range_m.t_s.is_empty()
            || self.pitch_deg.t_s.is_empty()
            || self.yaw_deg.t_s.is_empty())
    }

    /// The time of each track's last reading, seconds (`None` for an empty track): range,
    /// pitch, yaw.
    pub fn last_reading_s(&self) -> [Option<f64>; 3] {
        [&self.range_m, &self.pitch_deg, &self.yaw_deg].map(|t| t.t_s.last().copied())
    }

    /// Time ranges `[start, end]` where a track has no reading for longer than its allowed gap.
    pub fn gaps(track: &SensorTrack) -> Vec<(f64, f64)> {
        let g = Self::max_gap_s(track);
        track
            .t_s
            .windows(2)
            .filter(|w| w[1] - w[0] > g)
            .map(|w| (w[0], w[1]))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_in_memory_equal_the_written_file_read_back() {
        let rows = [
            SensorRow {
                t_s: 0.0,
                range_m: Some(100.25),
                pitch_deg: Some(30.0),
                yaw_deg: Some(10.0),
            },
            SensorRow {
                t_s: 0.04,
                range_m: None,
                pitch_deg: Some(30.5),
                yaw_deg: Some(10.1),
            },
            SensorRow {
                t_s: 0.1,
                range_m: Some(101.5),
                pitch_deg: None,
                yaw_deg: Some(10.2),
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sensors.csv");
        Sensors::write(&path, &rows).unwrap();
        let read = Sensors::read(&path).unwrap();
        assert_eq!(Sensors::from_rows(&rows), read);
        assert_eq!(read.range_m.t_s, vec![0.0, 0.1]);
    }

    #[test]
    fn interpolates_each_column_on_its_own() {
        let s = Sensors::parse(
            "t_s,range_m,pitch_deg,yaw_deg\n0,100,30,10\n0.05,,30.5,10\n0.1,102,31,10\n",
        )
        .unwrap();
        let r = s.at(0.05);
        assert!((r.range_m - 101.0).abs() < 1e-12);
        assert!((r.pitch_rad - 30.5f64.to_radians()).abs() < 1e-12);
        assert!(!r.range_gap && !r.angle_gap);
    }

    #[test]
    fn flags_gaps() {
        let mut text = String::from("t_s,range_m,pitch_deg,yaw_deg\n");
        for i in 0..50 {
            let t = i as f64 * 0.1;
            if (20..35).contains(&i) {
                text += &format!("{t},,30,0\n");
            } else {
                text += &format!("{t},100,30,0\n");
            }
        }
        let s = Sensors::parse(&text).unwrap();
        assert!(s.at(2.7).range_gap);
        assert!(!s.at(2.7).angle_gap);
        assert!(!s.at(1.0).range_gap);
        assert!(s.at(30.0).range_gap, "far past the last reading");
        assert_eq!(Sensors::gaps(&s.range_m).len(), 1);
    }

    #[test]
    fn errors_name_line_and_column() {
        let cases = [
            ("t_s,range_m,pitch_deg\n0,1,2\n", "yaw_deg"),
            (
                "t_s,range_m,pitch_deg,yaw_deg\n0,100,30,0\n0.1,NaN,30,0\n",
                "range_m",
            ),
            (
                "t_s,range_m,pitch_deg,yaw_deg\n0,100,30,0\n-1,100,30,0\n",
                "sorted",
            ),
            ("t_s,range_m,pitch_deg,yaw_deg\n0,-5,30,0\n", "range_m = -5"),
            ("t_s,range_m,pitch_deg,yaw_deg\n0,5,95,0\n", "pitch_deg"),
            ("t_s,range_m,pitch_deg,yaw_deg\n0,5,30\n", ""),
            (
                "t_s,range_m,pitch_deg,yaw_deg\n0,,30,0\n",
                "range_m` has no readings",
            ),
        ];
        for (text, needle) in cases {
            let (line, msg) = Sensors::parse(text).unwrap_err();
            assert!(msg.contains(needle), "{text:?}: {msg}");
            if needle == "range_m" || needle == "sorted" {
                assert_eq!(line, Some(3), "{msg}");
            }
        }
    }

    #[test]
    fn unix_times_are_caught_on_reading() {
        for (t, unit) in [
            ("1734700000.04", "seconds"),
            ("1734700000040", "milliseconds"),
        ] {
            let text = format!("t_s,range_m,pitch_deg,yaw_deg\n{t},100,30,0\n");
            let (line, msg) = Sensors::parse(&text).unwrap_err();
            assert_eq!(line, Some(2));
            assert!(
                msg.contains("looks like Unix time")
                    && msg.contains(unit)
                    && msg.contains("seconds from the first frame"),
                "{msg}"
            );
        }
    }

    #[test]
    fn spreadsheet_exports_are_read() {
        // A byte-order mark and CRLF line ends, as a spreadsheet's "CSV UTF-8" export writes.
        let text = "\u{feff}t_s,range_m,pitch_deg,yaw_deg\r\n0,100,30,0\r\n0.1,101,30,0\r\n";
        let s = Sensors::parse(text).unwrap();
        assert_eq!(s.range_m.value, vec![100.0, 101.0]);
        let (line, msg) =
            Sensors::parse("t_s,range_m,pitch_deg,yaw_deg\n0,1,2,3\n0.1,1,2\n").unwrap_err();
        assert_eq!(line, Some(3));
        assert!(msg.contains("row has 3 cell(s) but the header"), "{msg}");
    }

    #[test]
    fn write_read_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sensors.csv");
        let rows = [
            SensorRow {
                t_s: 0.0,
                range_m: Some(120.25),
                pitch_deg: Some(30.0),
                yaw_deg: Some(-4.5),
            },
            SensorRow {
                t_s: 0.04,
                range_m: None,
                pitch_deg: Some(30.0001),
                yaw_deg: Some(-4.5),
            },
        ];
        Sensors::write(&p, &rows).unwrap();
        let s = Sensors::read(&p).unwrap();
        assert_eq!(s.range_m.value, vec![120.25]);
        assert_eq!(s.pitch_deg.t_s, vec![0.0, 0.04]);
        let e = Sensors::read(&dir.path().join("nope.csv")).unwrap_err();
        assert!(e.to_string().contains("nope.csv"));
    }

    #[test]
    fn noise_std_recovers_white_noise() {
        // Deterministic pseudo-noise: a fixed sequence with known spread.
        let vals: Vec<f64> = (0..2000)
            .map(|i| 100.0 + if i % 2 == 0 { 0.3 } else { -0.3 })
            .collect();
        let t = SensorTrack {
            t_s: (0..2000).map(|i| i as f64 * 0.1).collect(),
            value: vals,
        };
        let s = t.noise_std(5).unwrap();
        assert!(s > 0.25 && s < 0.4, "{s}");
    }
}
