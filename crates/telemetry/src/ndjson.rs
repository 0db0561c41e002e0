//! One JSON object per line, to stdout or a file, flushed after every message.

use crate::{Dropped, Envelope, Output, OutputHealth, TelemetryError};
use std::fs::{File, OpenOptions};
use std::io::{LineWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::time::Duration;

/// Newline-delimited JSON: one [`Envelope`] per line.
pub struct Ndjson {
    name: String,
    out: Box<dyn Write + Send>,
    dropped: Dropped,
    last_error: Option<String>,
    /// The last `seq` of a file appended to (so the device's `seq` continues).
    last_seq: Option<u64>,
}

impl Ndjson {
    /// To standard output.
    pub fn stdout() -> Self {
        Ndjson::to_writer("ndjson:-", Box::new(LineWriter::new(std::io::stdout())))
    }

    /// Appended to `path` (created when missing); `seq` continues from its last line.
    pub fn file(path: &Path) -> Result<Self, TelemetryError> {
        let last_seq = last_seq_of(path);
        let file: File = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| TelemetryError::File {
                path: path.display().to_string(),
                source,
            })?;
        Ok(Ndjson {
            last_seq,
            ..Ndjson::to_writer(format!("ndjson:{}", path.display()), Box::new(file))
        })
    }

    /// To any writer (`name` is what [`OutputHealth::name`] shows).
    pub fn to_writer(name: impl Into<String>, out: Box<dyn Write + Send>) -> Self {
        Ndjson {
            name: name.into(),
            out,
            dropped: Dropped::default(),
            last_error: None,
            last_seq: None,
        }
    }
}

/// The `seq` of the last complete line of an existing NDJSON file (its last MiB is read: a
/// line is far shorter).
fn last_seq_of(path: &Path) -> Option<u64> {
    let mut f = File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    f.seek(SeekFrom::Start(len.saturating_sub(1 << 20))).ok()?;
    let mut tail = Vec::new();
    f.read_to_end(&mut tail).ok()?;
    tail.split(|&b| b == b'\n')
        .rev()
        .filter_map(|line| serde_json::from_slice::<serde_json::Value>(line).ok())
        .find_map(|v| v.get("seq").and_then(serde_json::Value::as_u64))
}

impl Output for Ndjson {
    fn send(&mut self, msg: &Envelope) -> Result<(), TelemetryError> {
        let mut line = msg.to_json();
        line.push(b'\n');
        // One write per line, then a flush: a reader never sees half a message.
        let written = self.out.write_all(&line).and_then(|_| self.out.flush());
        written.map_err(|e| {
            self.dropped.count(msg.kind());
            let message = format!("writing message {} failed: {e}", msg.seq);
            self.last_error = Some(message.clone());
            TelemetryError::Output {
                output: self.name.clone(),
                message,
            }
        })
    }

    fn health(&self) -> OutputHealth {
        OutputHealth {
            dropped: self.dropped,
            last_error: self.last_error.clone(),
            ..OutputHealth::new(self.name.clone(), true)
        }
    }

    fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }

    fn close(&mut self, _timeout: Duration) -> Result<(), TelemetryError> {
        self.out.flush().map_err(|e| TelemetryError::Output {
            output: self.name.clone(),
            message: format!("flushing failed: {e}"),
        })
    }
}
