//! MQTT 3.1.1 through `rumqttc`, with the on-disk queue in front (see the crate doc).

mod worker;

use crate::queue::{DiskQueue, Pushed};
use crate::{Envelope, Kind, Output, OutputHealth, Payload, TelemetryError};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The queue's bound when none is given, MiB.
pub const DEFAULT_QUEUE_MB: u64 = 256;

/// The largest message accepted, bytes (a displacement series of ~200 000 samples).
const MAX_MESSAGE_BYTES: usize = 4 << 20;

/// Where and how to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct MqttConfig {
    /// `mqtt://host:port` or `mqtts://host:port`.
    pub url: String,
    /// PEM file of the CA that signed the broker's certificate (needed for `mqtts://`).
    pub ca_file: Option<PathBuf>,
    /// User name.
    pub user: Option<String>,
    /// File holding the password (its first line).
    pub password_file: Option<PathBuf>,
    /// The site (topic level).
    pub site: String,
    /// The device (topic level).
    pub device: String,
    /// The on-disk queue's directory (kept across restarts).
    pub queue_dir: PathBuf,
    /// The queue's bound, MiB (1 MiB at least).
    pub queue_mb: u64,
    /// The MQTT client id (fixed, so the broker keeps the session); `None`:
    /// `gallop-<site>-<device>`.
    pub client_id: Option<String>,
}

impl MqttConfig {
    /// A configuration with the defaults: no TLS, no credentials, [`DEFAULT_QUEUE_MB`].
    pub fn new(url: &str, site: &str, device: &str, queue_dir: &Path) -> Self {
        MqttConfig {
            url: url.into(),
            ca_file: None,
            user: None,
            password_file: None,
            site: site.into(),
            device: device.into(),
            queue_dir: queue_dir.to_path_buf(),
            queue_mb: DEFAULT_QUEUE_MB,
            client_id: None,
        }
    }
}

/// A broker address parsed from the URL.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Broker {
    pub tls: bool,
    pub host: String,
    pub port: u16,
}

/// Parses `mqtt://host:port` / `mqtts://host:port` (`[v6]:port` too). Written by hand: the
/// accepted form is this narrow one, and a general URL parser would accept paths, queries and
/// user info that mean nothing here.
pub(crate) fn parse_url(url: &str) -> Result<Broker, TelemetryError> {
    let wanted =
        "the form is mqtt://HOST:PORT or mqtts://HOST:PORT (e.g. mqtt://broker.local:1883)";
    let bad = |why: &str| TelemetryError::Config(format!("--mqtt `{url}`: {why}; {wanted}"));
    let (tls, rest) = if let Some(r) = url.strip_prefix("mqtt://") {
        (false, r)
    } else if let Some(r) = url.strip_prefix("mqtts://") {
        (true, r)
    } else {
        return Err(bad("the scheme must be mqtt:// or mqtts://"));
    };
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    if rest.contains(['/', '?', '#', '@']) {
        return Err(bad(
            "paths, queries and user names do not belong in it (use --mqtt-user)",
        ));
    }
    let (host, port) = match rest.strip_prefix('[') {
        Some(v6) => {
            let (host, port) = v6.split_once(']').ok_or_else(|| bad("`[` without `]`"))?;
            (host, port.strip_prefix(':'))
        }
        None => match rest.rsplit_once(':') {
            Some((h, p)) => (h, Some(p)),
            None => (rest, None),
        },
    };
    if host.is_empty() {
        return Err(bad("no host"));
    }
    let port = port.ok_or_else(|| bad("no port"))?;
    let port: u16 = port
        .parse()
        .ok()
        .filter(|&p| p > 0)
        .ok_or_else(|| bad(&format!("port `{port}` is not a number from 1 to 65535")))?;
    Ok(Broker {
        tls,
        host: host.into(),
        port,
    })
}

/// Checks `value` as one MQTT topic level.
pub(crate) fn check_topic_level(what: &str, value: &str) -> Result<(), TelemetryError> {
    if value.is_empty() {
        return Err(TelemetryError::Config(format!(
            "{what} is empty; it names an MQTT topic level (gallop/<site>/<device>/...)"
        )));
    }
    if let Some(c) = value
        .chars()
        .find(|c| matches!(c, '+' | '#' | '/') || c.is_control())
    {
        return Err(TelemetryError::Config(format!(
            "{what} `{value}` contains {c:?}; it names an MQTT topic level (gallop/<site>/<device>/...), which cannot hold `+`, `#`, `/` or control characters"
        )));
    }
    Ok(())
}

/// What the worker thread and the caller share.
pub(crate) struct Shared {
    pub inner: Mutex<Inner>,
    pub wake: tokio::sync::Notify,
    pub broker: Broker,
    pub prefix: String,
}

/// The state behind [`Shared`]'s lock.
pub(crate) struct Inner {
    pub queue: DiskQueue,
    pub connected: bool,
    pub connects: u64,
    pub last_error: Option<String>,
    /// Deliver what is queued, then disconnect.
    pub closing: bool,
    /// Disconnect now.
    pub abort: bool,
    /// The last status published, for the last will of the next connection.
    pub status: Option<Envelope>,
    /// Handed to the client, waiting for its packet id (the client assigns them in order).
    pub awaiting_pkid: std::collections::VecDeque<(Kind, u64)>,
    /// Sent, waiting for PUBACK, by packet id.
    pub inflight: std::collections::HashMap<u16, (Kind, u64)>,
}

impl Shared {
    pub fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves plain data; keep going with it.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn topic(&self, kind: Kind) -> String {
        format!("{}/{}", self.prefix, kind.name())
    }
}

/// Publishes to an MQTT broker through the on-disk queue (see the crate doc).
pub struct Mqtt {
    name: String,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

fn read_file(what: &str, path: &Path) -> Result<Vec<u8>, TelemetryError> {
    std::fs::read(path).map_err(|e| {
        TelemetryError::Config(format!("{what} {}: cannot be read: {e}", path.display()))
    })
}

impl Mqtt {
    /// Checks the configuration, opens the queue and starts connecting in the background.
    /// A malformed URL, a missing CA or password file or an unusable queue directory is an
    /// error now; a refused connection or a wrong password is not: it shows in
    /// [`Output::health`], messages queue, and the worker keeps trying.
    pub fn connect(cfg: MqttConfig) -> Result<Self, TelemetryError> {
        let broker = parse_url(&cfg.url)?;
        check_topic_level("--site", &cfg.site)?;
        check_topic_level("--device", &cfg.device)?;
        let tls = match (&cfg.ca_file, broker.tls) {
            (Some(ca), true) => Some(worker::tls_config(ca, &read_file("--mqtt-ca", ca)?)?),
            (None, true) => {
                return Err(TelemetryError::Config(format!(
                    "--mqtt `{}` is TLS (mqtts://): give the broker's CA certificate with --mqtt-ca FILE (PEM)",
                    cfg.url
                )))
            }
            (Some(ca), false) => {
                return Err(TelemetryError::Config(format!(
                    "--mqtt-ca {} is given but --mqtt `{}` is not TLS; use mqtts://",
                    ca.display(),
                    cfg.url
                )))
            }
            (None, false) => None,
        };
        let password = match &cfg.password_file {
            Some(p) => {
                let text = read_file("--mqtt-password-file", p)?;
                let text = String::from_utf8_lossy(&text);
                Some(text.lines().next().unwrap_or("").to_string())
            }
            None => None,
        };
        let credentials = match (&cfg.user, password) {
            (Some(u), p) => Some((u.clone(), p.unwrap_or_default())),
            (None, Some(_)) => {
                return Err(TelemetryError::Config(
                    "--mqtt-password-file is given without --mqtt-user".into(),
                ))
            }
            (None, None) => None,
        };
        let client_id = cfg
            .client_id
            .clone()
            .unwrap_or_else(|| format!("gallop-{}-{}", cfg.site, cfg.device));
        let queue = DiskQueue::open(&cfg.queue_dir, cfg.queue_mb.max(1) << 20)?;
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                queue,
                connected: false,
                connects: 0,
                last_error: None,
                closing: false,
                abort: false,
                status: None,
                awaiting_pkid: Default::default(),
                inflight: Default::default(),
            }),
            wake: tokio::sync::Notify::new(),
            broker: broker.clone(),
            prefix: format!("gallop/{}/{}", cfg.site, cfg.device),
        });
        let options = worker::Options {
            client_id,
            credentials,
            tls,
            site: cfg.site.clone(),
            device: cfg.device.clone(),
            max_packet_bytes: MAX_MESSAGE_BYTES + 1024,
        };
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("gallop-mqtt".into())
            .spawn(move || worker::run_thread(s, options))
            .map_err(|e| TelemetryError::Config(format!("cannot start the MQTT thread: {e}")))?;
        Ok(Mqtt {
            name: cfg.url.clone(),
            shared,
            thread: Some(thread),
        })
    }

    /// Stops the worker: at once when `abort`, else after the queue drained or `deadline`.
    fn stop(&mut self, deadline: Instant) -> Result<(), TelemetryError> {
        let Some(thread) = self.thread.take() else {
            return Ok(());
        };
        self.shared.lock().closing = true;
        self.shared.wake.notify_one();
        let wait = |until: Instant| {
            while !thread.is_finished() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            thread.is_finished()
        };
        if !wait(deadline) {
            self.shared.lock().abort = true;
            self.shared.wake.notify_one();
        }
        // Aborting takes a DISCONNECT or the end of a connection attempt (~5 s at most).
        let stopped = wait(Instant::now() + Duration::from_secs(6));
        let q = self.shared.lock();
        let seq = q.queue.write_last_seq();
        drop(q);
        if !stopped {
            return Err(TelemetryError::Output {
                output: self.name.clone(),
                message: "the MQTT connection did not stop in time".into(),
            });
        }
        let _ = thread.join();
        seq
    }
}

impl Output for Mqtt {
    fn send(&mut self, msg: &Envelope) -> Result<(), TelemetryError> {
        let json = msg.to_json();
        let mut inner = self.shared.lock();
        if json.len() > MAX_MESSAGE_BYTES {
            inner.queue.dropped.count(msg.kind());
            let message = format!(
                "message {} ({}) is {} bytes, more than the {MAX_MESSAGE_BYTES} an MQTT message may have here; dropped",
                msg.seq,
                msg.kind(),
                json.len()
            );
            inner.last_error = Some(message.clone());
            return Err(TelemetryError::Output {
                output: self.name.clone(),
                message,
            });
        }
        let pushed = inner.queue.push(msg.kind(), msg.seq, &json);
        if let Payload::Status(_) = msg.payload {
            inner.status = Some(msg.clone());
        }
        drop(inner);
        self.shared.wake.notify_one();
        match pushed {
            Ok(Pushed::Queued | Pushed::Dropped) => Ok(()),
            Err(e) => {
                self.shared.lock().last_error = Some(e.to_string());
                Err(e)
            }
        }
    }

    fn health(&self) -> OutputHealth {
        let inner = self.shared.lock();
        let last_error = inner
            .last_error
            .clone()
            .or_else(|| inner.queue.notes.last().cloned());
        OutputHealth {
            name: self.name.clone(),
            connected: inner.connected,
            connects: inner.connects,
            queued_messages: inner.queue.messages(),
            queued_bytes: inner.queue.bytes(),
            over_bound: inner.queue.over_bound(),
            dropped: inner.queue.dropped,
            last_error,
        }
    }

    fn close(&mut self, timeout: Duration) -> Result<(), TelemetryError> {
        self.stop(Instant::now() + timeout)
    }

    fn last_seq(&self) -> Option<u64> {
        Some(self.shared.lock().queue.last_seq()).filter(|&s| s > 0)
    }
}

impl Drop for Mqtt {
    fn drop(&mut self) {
        // Not closed: disconnect now; what is queued stays on disk for the next start.
        let _ = self.stop(Instant::now());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls() {
        let b = parse_url("mqtt://broker.local:1883").unwrap();
        assert_eq!(
            (b.tls, b.host.as_str(), b.port),
            (false, "broker.local", 1883)
        );
        let b = parse_url("mqtts://[::1]:8883/").unwrap();
        assert_eq!((b.tls, b.host.as_str(), b.port), (true, "::1", 8883));
        for bad in [
            "mqtt://",
            "http://x:1",
            "mqtt://x",
            "mqtt://x:0",
            "mqtt://x:99999",
            "x:1",
        ] {
            let e = parse_url(bad).unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("mqtt://HOST:PORT"), "{e}");
        }
        assert!(parse_url("mqtt://x")
            .unwrap_err()
            .to_string()
            .contains("no port"));
    }

    #[test]
    fn topic_levels() {
        assert!(check_topic_level("--site", "line-7").is_ok());
        for bad in ["", "a/b", "a+", "#"] {
            let e = check_topic_level("--site", bad).unwrap_err().to_string();
            assert!(e.contains("--site") && e.contains("topic level"), "{e}");
        }
    }
}
