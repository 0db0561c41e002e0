//! One JSON object per line, to stdout or a file, flushed after every message.

use crate::{Dropped, Envelope, Output, OutputHealth, TelemetryError};
use std::fs::{File, OpenOptions};
use std::io::{LineWriter, Write};
use std::path::Path;
use std::time::Duration;

/// Newline-delimited JSON: one [`Envelope`] per line.
pub struct Ndjson {
    name: String,
    out: Box<dyn Write + Send>,
    dropped: Dropped,
    last_error: Option<String>,
}

impl Ndjson {
    /// To standard output.
    pub fn stdout() -> Self {
        Ndjson::to_writer("ndjson:-", Box::new(LineWriter::new(std::io::stdout())))
    }

    /// Appended to `path` (created when missing).
    pub fn file(path: &Path) -> Result<Self, TelemetryError> {
        let file: File = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| TelemetryError::File {
                path: path.display().to_string(),
                source,
            })?;
        Ok(Ndjson::to_writer(
            format!("ndjson:{}", path.display()),
            Box::new(file),
        ))
    }

    /// To any writer (`name` is what [`OutputHealth::name`] shows).
    pub fn to_writer(name: impl Into<String>, out: Box<dyn Write + Send>) -> Self {
        Ndjson {
            name: name.into(),
            out,
            dropped: Dropped::default(),
            last_error: None,
        }
    }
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

    fn close(&mut self, _timeout: Duration) -> Result<(), TelemetryError> {
        self.out.flush().map_err(|e| TelemetryError::Output {
            output: self.name.clone(),
            message: format!("flushing failed: {e}"),
        })
    }
}
