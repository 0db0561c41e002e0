//! What `gallop monitor` publishes, to NDJSON (stdout or a file) and to an MQTT 3.1.1 broker.
//!
//! # What a SCADA consumer gets
//!
//! Every message is one JSON object, the same on every output (schemas in
//! `schemas/telemetry/gallop-telemetry-1.<kind>.schema.json`):
//! `{"schema": "gallop-telemetry/1", "seq": 17, "time_utc": "2026-12-20T21:50:01.123Z",
//! "site": "...", "device": "...", "kind": "estimate", ...the payload's fields}`.
//!
//! - **Kinds**: `status` (online / degraded / offline, gallop's version, the source, the
//!   conductors), `estimate` (one window's amplitude, frequency and spacing with 95 %
//!   intervals and the self-checks' quality, `null` where not measurable), `alarm` (raised /
//!   cleared, with value, interval, threshold and a sentence for the engineer), and
//!   `displacement` (the decimated series at a conductor's amplitude station).
//! - **Topics** (MQTT): `gallop/<site>/<device>/status`, `.../estimate`, `.../alarm`,
//!   `.../displacement`, all QoS 1. `status` is retained, and the broker publishes the last
//!   will, a retained `status` with state `offline`, when the link drops without a clean
//!   disconnect. After a reconnect the telemetry publishes the current status again (as
//!   `degraded`, with the counts under `dropped`, if messages were dropped meanwhile).
//! - **`seq`** starts at 1 and increases by exactly 1 per message across every kind and topic
//!   of a device, and continues after a restart of gallop (from the MQTT queue directory's
//!   record, or the last line of an NDJSON file appended to; NDJSON to stdout starts at 1). A gap in `seq` is a lost message (counted in the drop figures); a repeated `seq`
//!   is a duplicate of the same message.
//! - **Delivery is at least once**: every MQTT message goes to an on-disk queue first and
//!   leaves it only when the broker acknowledges it (PUBACK); after an outage or a restart the
//!   queue is delivered in `seq` order, so a message sent before the outage but not yet
//!   acknowledged may arrive twice (same `seq`). A consumer drops messages whose `seq` it has
//!   already seen.
//! - **The queue's bound** (`--queue-mb`, 256 MiB by default): once reached, the oldest
//!   `displacement` messages are dropped first, then the oldest `estimate`s; `alarm` and
//!   `status` messages are never dropped (the queue then grows past its bound, and
//!   [`OutputHealth::over_bound`] says so). Every drop is counted per kind in
//!   [`Telemetry::health`] and reported in the next `degraded` status.
//!
//! [`Telemetry`] stamps each [`Payload`] into an [`Envelope`] with the device's one `seq`
//! counter and hands it to every [`Output`]; [`Telemetry::publish`] never waits for the
//! network.

mod defaults;
mod mqtt;
mod ndjson;
mod payload;
mod queue;

pub use defaults::{default_device, default_queue_dir};
pub use mqtt::{Mqtt, MqttConfig, DEFAULT_QUEUE_MB};
pub use ndjson::Ndjson;
pub use payload::{
    AlarmChange, AlarmEvent, AlarmKind, ConductorEstimate, Displacement, Dropped, Envelope,
    Estimate, Kind, PairEstimate, Payload, State, Status, Unit, Window, SCHEMA,
};

use std::time::{Duration, Instant, SystemTime};

/// What went wrong, for a person.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    /// A setting that cannot work (a malformed URL, a topic level with `/`).
    #[error("{0}")]
    Config(String),
    /// A file that cannot be read or written, named.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// An output failed to take a message (its health says more).
    #[error("{output}: {message}")]
    Output {
        /// The output's name.
        output: String,
        /// Why.
        message: String,
    },
}

/// One output's state, for the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputHealth {
    /// `ndjson:-`, `ndjson:<file>` or the broker URL.
    pub name: String,
    /// Whether the output can deliver now (a file is always connected; MQTT after the
    /// broker's CONNACK).
    pub connected: bool,
    /// How many times the link was established (1 after the first connect; more after
    /// reconnects).
    pub connects: u64,
    /// Messages waiting for delivery (the MQTT queue).
    pub queued_messages: u64,
    /// Their bytes.
    pub queued_bytes: u64,
    /// Whether the queue holds more than its bound (only alarms and status left to drop,
    /// which are never dropped).
    pub over_bound: bool,
    /// Messages dropped so far, per kind.
    pub dropped: Dropped,
    /// The last error (a refused connection, a wrong password, a failed write), for a person.
    pub last_error: Option<String>,
}

impl OutputHealth {
    /// A health with nothing queued, dropped or wrong.
    pub fn new(name: impl Into<String>, connected: bool) -> Self {
        OutputHealth {
            name: name.into(),
            connected,
            connects: u64::from(connected),
            queued_messages: 0,
            queued_bytes: 0,
            over_bound: false,
            dropped: Dropped::default(),
            last_error: None,
        }
    }
}

/// What [`Telemetry::close`] could and could not deliver.
#[derive(Debug, Clone, PartialEq)]
pub struct CloseReport {
    /// Each output's health after closing (`queued_messages`: left in the on-disk queue,
    /// delivered at the next start).
    pub outputs: Vec<OutputHealth>,
    /// Errors met while closing, one sentence each.
    pub errors: Vec<String>,
}

impl CloseReport {
    /// Whether every message reached every output.
    pub fn everything_delivered(&self) -> bool {
        self.errors.is_empty() && self.outputs.iter().all(|o| o.queued_messages == 0)
    }
}

/// Somewhere messages go.
pub trait Output: Send {
    /// Takes one message; never waits for the network.
    fn send(&mut self, msg: &Envelope) -> Result<(), TelemetryError>;
    /// Its state now.
    fn health(&self) -> OutputHealth;
    /// Delivers what it can within `timeout`, then stops.
    fn close(&mut self, timeout: Duration) -> Result<(), TelemetryError>;
    /// The last `seq` this output holds from an earlier run (the MQTT queue), so that the
    /// device's `seq` continues after a restart.
    fn last_seq(&self) -> Option<u64> {
        None
    }
}

/// Fans each message out to every output, with one `seq` counter per device.
pub struct Telemetry {
    site: String,
    device: String,
    outputs: Vec<Box<dyn Output>>,
    next_seq: u64,
    /// The last status published by the caller: republished after a reconnect.
    last_status: Option<Status>,
    /// Per output: the `connects` and drop total already answered with a status.
    seen: Vec<(u64, u64)>,
    /// When a status last answered new drops.
    last_drop_status: Option<Instant>,
}

/// How often new drops alone bring a `degraded` status.
const DROP_STATUS_EVERY: Duration = Duration::from_secs(60);

impl Telemetry {
    /// Telemetry for `device` at `site` (both checked as MQTT topic levels: not empty, no
    /// `+`, `#` or `/`). `seq` continues from the outputs' [`Output::last_seq`].
    pub fn new(
        site: &str,
        device: &str,
        outputs: Vec<Box<dyn Output>>,
    ) -> Result<Self, TelemetryError> {
        mqtt::check_topic_level("--site", site)?;
        mqtt::check_topic_level("--device", device)?;
        let last = outputs.iter().filter_map(|o| o.last_seq()).max();
        let seen = outputs
            .iter()
            .map(|o| {
                let h = o.health();
                (h.connects.max(1), h.dropped.total())
            })
            .collect();
        Ok(Telemetry {
            site: site.into(),
            device: device.into(),
            outputs,
            next_seq: last.unwrap_or(0) + 1,
            last_status: None,
            seen,
            last_drop_status: None,
        })
    }

    /// Stamps `p` with the next `seq` and the time, and hands it to every output. Returns its
    /// `seq`. An output that fails keeps its error in [`Telemetry::health`]; the others still
    /// get the message, and the first failure is returned.
    pub fn publish(&mut self, p: Payload) -> Result<u64, TelemetryError> {
        if let Payload::Status(s) = &p {
            self.last_status = Some(s.clone());
        }
        let sent = self.send(p);
        // Also when an output just failed: that is a drop to report on the others.
        let answered = self.answer_reconnects();
        let seq = sent?;
        answered.map(|_| seq)
    }

    fn send(&mut self, p: Payload) -> Result<u64, TelemetryError> {
        let seq = self.next_seq;
        self.next_seq += 1;
        let env = Envelope {
            schema: SCHEMA.into(),
            seq,
            time_utc: humantime::format_rfc3339_millis(SystemTime::now()).to_string(),
            site: self.site.clone(),
            device: self.device.clone(),
            payload: p,
        };
        let mut first_error = None;
        for o in &mut self.outputs {
            if let Err(e) = o.send(&env) {
                first_error.get_or_insert(e);
            }
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(seq),
        }
    }

    /// After an output reconnects, or drops messages, publishes the current status again
    /// (`degraded` with the drop counts when something was dropped), so that the retained
    /// status replaces the broker's `offline` last will and the consumer learns of the loss.
    fn answer_reconnects(&mut self) -> Result<(), TelemetryError> {
        let Some(status) = self.last_status.clone() else {
            return Ok(());
        };
        // New drops alone are answered at most once a minute: an output that keeps failing
        // (a closed pipe) must not double every message with a status.
        let drops_due = self
            .last_drop_status
            .is_none_or(|t| t.elapsed() >= DROP_STATUS_EVERY);
        let mut dropped = Dropped::default();
        let mut due = false;
        let mut for_drops = false;
        for (o, seen) in self.outputs.iter().zip(&mut self.seen) {
            let h = o.health();
            let total = h.dropped.total();
            let reconnected = h.connects > seen.0;
            let new_drops = total > seen.1 && drops_due;
            if h.connected && (reconnected || new_drops) {
                due = true;
                for_drops |= !reconnected;
                *seen = (h.connects, total);
            }
            dropped = dropped.max(&h.dropped);
        }
        if !due {
            return Ok(());
        }
        if for_drops {
            self.last_drop_status = Some(Instant::now());
        }
        let status = if dropped.total() > 0 {
            Status {
                state: State::Degraded,
                detail: Some(drop_sentence(&dropped)),
                dropped: Some(dropped),
                ..status
            }
        } else {
            status
        };
        self.send(Payload::Status(status)).map(|_| ())
    }

    /// Each output's state.
    pub fn health(&self) -> Vec<OutputHealth> {
        self.outputs.iter().map(|o| o.health()).collect()
    }

    /// Publishes a status `offline` (from the last status published, or a bare one), then
    /// delivers what each output can within `timeout` and closes it. What MQTT could not
    /// deliver stays in its on-disk queue for the next start.
    pub fn close(mut self, timeout: Duration) -> Result<CloseReport, TelemetryError> {
        let deadline = Instant::now() + timeout;
        let offline = match self.last_status.take() {
            Some(s) => Status {
                state: State::Offline,
                detail: Some("gallop monitor stopped".into()),
                dropped: None,
                ..s
            },
            None => Status {
                state: State::Offline,
                version: env!("CARGO_PKG_VERSION").into(),
                source: String::new(),
                conductors: Vec::new(),
                detail: Some("gallop monitor stopped".into()),
                dropped: None,
            },
        };
        let mut errors = Vec::new();
        if let Err(e) = self.send(Payload::Status(offline)) {
            errors.push(e.to_string());
        }
        for o in &mut self.outputs {
            let left = deadline.saturating_duration_since(Instant::now());
            if let Err(e) = o.close(left) {
                errors.push(e.to_string());
            }
        }
        Ok(CloseReport {
            outputs: self.health(),
            errors,
        })
    }
}

/// "12 displacement and 3 estimate messages were dropped ..." for a status's detail.
fn drop_sentence(d: &Dropped) -> String {
    let parts: Vec<String> = Kind::ALL
        .iter()
        .filter(|&&k| d.of(k) > 0)
        .map(|&k| format!("{} {k}", d.of(k)))
        .collect();
    format!(
        "{} message(s) were dropped so far ({}): the broker was unreachable and the on-disk queue reached its bound, or an output failed",
        d.total(),
        parts.join(", ")
    )
}
