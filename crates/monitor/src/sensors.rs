//! Live sensor readings: a `sensors.csv` being appended (followed), or lines in its format
//! over UDP (one datagram per line or several) or TCP (a client connects and writes lines).
//!
//! A line is `t_s,range_m,pitch_deg,yaw_deg` in that order, or in the order of a header line
//! (`t_s,...`) sent first; a cell may be empty when that sensor has no new reading. `t_s` is
//! seconds from the start of the stream, or Unix time (seconds since 1970, at least
//! [`gallop_capture::sensors::UNIX_TIME_MIN_S`]), which is moved onto the stream's clock by its
//! start time. A bad line is counted and its reason kept; it never stops the monitor.

use gallop_capture::sensors::{SensorRow, COLUMNS, UNIX_TIME_MIN_S};
use gallop_capture::Sensors;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::path::PathBuf;

/// Lines that could not be read, and why the last one failed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LineErrors {
    /// Lines refused.
    pub refused: u64,
    /// The reason for the last one, with the line.
    pub last: Option<String>,
}

/// Parses sensor lines in a fixed or announced column order.
#[derive(Debug, Clone)]
pub struct LineParser {
    /// Where each of t_s, range_m, pitch_deg, yaw_deg sits in a line.
    columns: [usize; 4],
    /// The stream's start as Unix time, seconds (to move absolute times onto its clock).
    start_unix_s: Option<f64>,
    errors: LineErrors,
}

impl LineParser {
    /// A parser for lines in `sensors.csv`'s column order; `start_unix_s` is the stream's
    /// first frame as Unix time, when known.
    pub fn new(start_unix_s: Option<f64>) -> Self {
        LineParser {
            columns: [0, 1, 2, 3],
            start_unix_s,
            errors: LineErrors::default(),
        }
    }

    /// The lines refused so far.
    pub fn errors(&self) -> &LineErrors {
        &self.errors
    }

    fn refuse(&mut self, line: &str, why: String) {
        self.errors.refused += 1;
        self.errors.last = Some(format!("`{}`: {why}", line.trim()));
    }

    /// Reads one line: a reading, or `None` for a header, a blank or a refused line.
    pub fn line(&mut self, line: &str) -> Option<SensorRow> {
        let line = line.trim().trim_start_matches('\u{feff}');
        if line.is_empty() || line.starts_with('#') {
            return None;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.first().is_some_and(|c| *c == COLUMNS[0]) {
            return match header(&cells) {
                Ok(c) => {
                    self.columns = c;
                    None
                }
                Err(why) => {
                    self.refuse(line, why);
                    None
                }
            };
        }
        match self.row(&cells) {
            Ok(r) => Some(r),
            Err(why) => {
                self.refuse(line, why);
                None
            }
        }
    }

    fn row(&self, cells: &[&str]) -> Result<SensorRow, String> {
        let cell = |k: usize| -> Result<Option<f64>, String> {
            let raw = cells.get(self.columns[k]).copied().unwrap_or("");
            if raw.is_empty() {
                return Ok(None);
            }
            raw.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .map(Some)
                .ok_or_else(|| format!("{} = `{raw}` is not a finite number", COLUMNS[k]))
        };
        let mut t = cell(0)?.ok_or("t_s is empty")?;
        if t >= UNIX_TIME_MIN_S {
            let Some(start) = self.start_unix_s else {
                return Err(format!(
                    "t_s = {t} is Unix time but the stream's start time is not known: send seconds from the start"
                ));
            };
            t -= start;
        }
        let range_m = cell(1)?;
        if let Some(r) = range_m.filter(|&r| r <= 0.0) {
            return Err(format!("range_m = {r} must be > 0"));
        }
        let pitch_deg = cell(2)?;
        if let Some(p) = pitch_deg.filter(|p| p.abs() > 90.0) {
            return Err(format!("pitch_deg = {p} is outside -90..90 degrees"));
        }
        Ok(SensorRow {
            t_s: t,
            range_m,
            pitch_deg,
            yaw_deg: cell(3)?,
        })
    }
}

fn header(cells: &[&str]) -> Result<[usize; 4], String> {
    let mut c = [0usize; 4];
    for (k, name) in COLUMNS.iter().enumerate() {
        c[k] = cells.iter().position(|h| h == name).ok_or_else(|| {
            format!(
                "a header without `{name}` (expected `{}`)",
                COLUMNS.join(",")
            )
        })?;
    }
    Ok(c)
}

/// Where live sensor readings come from.
pub trait SensorSource: Send {
    /// What it is, for messages.
    fn describe(&self) -> String;
    /// The readings that arrived since the last call, up to source time `now_s` (a stored
    /// log releases its rows as the frames reach them); never blocks.
    fn poll(&mut self, now_s: f64) -> Vec<SensorRow>;
    /// The lines refused so far.
    fn errors(&self) -> LineErrors;
}

/// A stored log (a capture's `sensors.csv`, the simulator's), released as time reaches it.
pub struct StoredLog {
    rows: Vec<SensorRow>,
    next: usize,
    what: String,
}

impl StoredLog {
    /// Rows sorted by time.
    pub fn new(rows: Vec<SensorRow>, what: &str) -> Self {
        StoredLog {
            rows,
            next: 0,
            what: what.to_string(),
        }
    }

    /// The rows of a checked log.
    pub fn of(sensors: &Sensors, what: &str) -> Self {
        Self::new(rows_of(sensors), what)
    }
}

/// A log's tracks as rows (each reading its own row).
pub fn rows_of(s: &Sensors) -> Vec<SensorRow> {
    let mut rows: Vec<SensorRow> = Vec::new();
    let none = |t_s| SensorRow {
        t_s,
        range_m: None,
        pitch_deg: None,
        yaw_deg: None,
    };
    for (k, track) in [&s.range_m, &s.pitch_deg, &s.yaw_deg].iter().enumerate() {
        for (&t, &v) in track.t_s.iter().zip(&track.value) {
            let mut r = none(t);
            *[&mut r.range_m, &mut r.pitch_deg, &mut r.yaw_deg][k] = Some(v);
            rows.push(r);
        }
    }
    rows.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    rows
}

impl SensorSource for StoredLog {
    fn describe(&self) -> String {
        self.what.clone()
    }
    fn poll(&mut self, now_s: f64) -> Vec<SensorRow> {
        // A little ahead of the frames: interpolating at a frame needs the reading after it.
        let until = now_s + 1.0;
        let k = self.rows[self.next..].partition_point(|r| r.t_s <= until);
        let out = self.rows[self.next..self.next + k].to_vec();
        self.next += k;
        out
    }
    fn errors(&self) -> LineErrors {
        LineErrors::default()
    }
}

/// A `sensors.csv` another program appends to: the new whole lines at each poll.
pub struct FollowedFile {
    path: PathBuf,
    offset: u64,
    partial: String,
    parser: LineParser,
    missing: bool,
}

impl FollowedFile {
    /// Follows `path` (it may not exist yet).
    pub fn new(path: PathBuf, start_unix_s: Option<f64>) -> Self {
        FollowedFile {
            path,
            offset: 0,
            partial: String::new(),
            parser: LineParser::new(start_unix_s),
            missing: false,
        }
    }
}

impl SensorSource for FollowedFile {
    fn describe(&self) -> String {
        format!("{} (followed)", self.path.display())
    }
    fn poll(&mut self, _now_s: f64) -> Vec<SensorRow> {
        let Ok(mut f) = std::fs::File::open(&self.path) else {
            self.missing = true;
            return Vec::new();
        };
        self.missing = false;
        let len = f.metadata().map(|m| m.len()).unwrap_or(0);
        if len < self.offset {
            // Truncated or replaced: read it again from the start.
            self.offset = 0;
            self.partial.clear();
        }
        if f.seek(SeekFrom::Start(self.offset)).is_err() {
            return Vec::new();
        }
        let mut text = String::new();
        let Ok(n) = f.take(len - self.offset).read_to_string(&mut text) else {
            return Vec::new();
        };
        self.offset += n as u64;
        self.partial.push_str(&text);
        let Some(cut) = self.partial.rfind('\n') else {
            return Vec::new();
        };
        let whole: String = self.partial.drain(..=cut).collect();
        whole.lines().filter_map(|l| self.parser.line(l)).collect()
    }
    fn errors(&self) -> LineErrors {
        let mut e = self.parser.errors().clone();
        if self.missing && e.last.is_none() {
            e.last = Some(format!("{} does not exist (yet)", self.path.display()));
        }
        e
    }
}

/// Lines over UDP, bound to a local address.
pub struct UdpLines {
    socket: UdpSocket,
    parser: LineParser,
    buf: Vec<u8>,
}

impl UdpLines {
    /// Binds `addr` (`127.0.0.1:9000`, `0.0.0.0:9000`).
    pub fn bind(addr: &str, start_unix_s: Option<f64>) -> Result<Self, String> {
        let socket = UdpSocket::bind(addr)
            .map_err(|e| format!("cannot listen for sensor lines on udp://{addr}: {e}"))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| format!("udp://{addr}: {e}"))?;
        Ok(UdpLines {
            socket,
            parser: LineParser::new(start_unix_s),
            buf: vec![0; 65536],
        })
    }

    /// The address bound (the port, when 0 was asked).
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.socket.local_addr().ok()
    }
}

impl SensorSource for UdpLines {
    fn describe(&self) -> String {
        self.local_addr()
            .map_or("udp".into(), |a| format!("udp://{a}"))
    }
    fn poll(&mut self, _now_s: f64) -> Vec<SensorRow> {
        let mut out = Vec::new();
        while let Ok(n) = self.socket.recv(&mut self.buf) {
            let text = String::from_utf8_lossy(&self.buf[..n]).into_owned();
            out.extend(text.lines().filter_map(|l| self.parser.line(l)));
        }
        out
    }
    fn errors(&self) -> LineErrors {
        self.parser.errors().clone()
    }
}

/// Lines over TCP: a listener on a local address; each client's lines are read as they come.
pub struct TcpLines {
    listener: TcpListener,
    clients: Vec<(BufReader<TcpStream>, String)>,
    parser: LineParser,
}

impl TcpLines {
    /// Listens on `addr`.
    pub fn bind(addr: &str, start_unix_s: Option<f64>) -> Result<Self, String> {
        let listener = TcpListener::bind(addr)
            .map_err(|e| format!("cannot listen for sensor lines on tcp://{addr}: {e}"))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| format!("tcp://{addr}: {e}"))?;
        Ok(TcpLines {
            listener,
            clients: Vec::new(),
            parser: LineParser::new(start_unix_s),
        })
    }

    /// The address bound.
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.listener.local_addr().ok()
    }
}

impl SensorSource for TcpLines {
    fn describe(&self) -> String {
        self.local_addr()
            .map_or("tcp".into(), |a| format!("tcp://{a}"))
    }
    fn poll(&mut self, _now_s: f64) -> Vec<SensorRow> {
        while let Ok((s, _)) = self.listener.accept() {
            if s.set_nonblocking(true).is_ok() {
                self.clients.push((BufReader::new(s), String::new()));
            }
        }
        let mut out = Vec::new();
        let parser = &mut self.parser;
        self.clients.retain_mut(|(r, partial)| loop {
            match r.read_line(partial) {
                Ok(0) => return false,
                Ok(_) if partial.ends_with('\n') => {
                    let line = std::mem::take(partial);
                    out.extend(parser.line(&line));
                }
                Ok(_) => return true,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return true,
                Err(_) => return false,
            }
        });
        out
    }
    fn errors(&self) -> LineErrors {
        self.parser.errors().clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_in_either_order_with_empty_cells() {
        let mut p = LineParser::new(None);
        let r = p.line("1.5,85.2,20.1,3.0").unwrap();
        assert_eq!((r.t_s, r.range_m, r.yaw_deg), (1.5, Some(85.2), Some(3.0)));
        assert!(p.line("t_s,yaw_deg,pitch_deg,range_m").is_none());
        let r = p.line("2.0,4.0,,86").unwrap();
        assert_eq!(
            (r.yaw_deg, r.pitch_deg, r.range_m),
            (Some(4.0), None, Some(86.0))
        );
    }

    #[test]
    fn bad_lines_are_counted_with_their_reason() {
        let mut p = LineParser::new(None);
        assert!(p.line("1.0,-3,20,0").is_none());
        assert!(p.line("1.0,85,120,0").is_none());
        assert!(p.line("x,85,20,0").is_none());
        assert!(p.line("1734567890.0,85,20,0").is_none());
        let e = p.errors();
        assert_eq!(e.refused, 4);
        assert!(e.last.as_ref().unwrap().contains("Unix time"), "{e:?}");
        let mut p = LineParser::new(Some(1_734_567_000.0));
        assert_eq!(p.line("1734567890.5,85,20,0").unwrap().t_s, 890.5);
    }

    #[test]
    fn a_followed_file_gives_whole_lines_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sensors.csv");
        let mut f = FollowedFile::new(path.clone(), None);
        assert!(f.poll(0.0).is_empty());
        assert!(f.errors().last.unwrap().contains("does not exist"));
        std::fs::write(
            &path,
            "t_s,range_m,pitch_deg,yaw_deg\n0.0,85,20,0\n0.1,85.1",
        )
        .unwrap();
        let rows = f.poll(0.0);
        assert_eq!(rows.len(), 1, "the half-written line waits");
        use std::io::Write;
        let mut a = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        write!(a, ",20,0\n0.2,85.2,20,0\n").unwrap();
        let rows = f.poll(0.0);
        assert_eq!(
            rows.iter().map(|r| r.t_s).collect::<Vec<_>>(),
            vec![0.1, 0.2]
        );
        assert!(f.poll(0.0).is_empty());
    }

    #[test]
    fn udp_and_tcp_lines_arrive() {
        let mut u = UdpLines::bind("127.0.0.1:0", None).unwrap();
        let addr = u.local_addr().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"0.0,85,20,0\n0.1,85,20,0\n", addr).unwrap();
        let mut got = Vec::new();
        for _ in 0..100 {
            got.extend(u.poll(0.0));
            if got.len() == 2 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(got.len(), 2);

        let mut t = TcpLines::bind("127.0.0.1:0", None).unwrap();
        let mut c = TcpStream::connect(t.local_addr().unwrap()).unwrap();
        use std::io::Write;
        c.write_all(b"t_s,range_m,pitch_deg,yaw_deg\n0.0,85,20,0\n0.1,85")
            .unwrap();
        c.flush().unwrap();
        let mut got = Vec::new();
        for _ in 0..100 {
            got.extend(t.poll(0.0));
            if !got.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(got.len(), 1, "the unfinished line waits");
    }

    #[test]
    fn a_stored_log_is_released_as_time_reaches_it() {
        let rows: Vec<SensorRow> = (0..100)
            .map(|i| SensorRow {
                t_s: i as f64 * 0.1,
                range_m: Some(85.0),
                pitch_deg: Some(20.0),
                yaw_deg: Some(0.0),
            })
            .collect();
        let mut s = StoredLog::new(rows, "log");
        assert_eq!(s.poll(0.0).len(), 11, "up to a second ahead");
        assert_eq!(s.poll(2.0).len(), 20);
        assert_eq!(s.poll(100.0).len(), 69);
    }
}
