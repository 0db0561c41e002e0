//! `--ndjson`, `--mqtt` and their settings: where `gallop monitor` publishes.

use anyhow::Context;
use gallop_telemetry::{Mqtt, MqttConfig, Ndjson, Output, Telemetry, DEFAULT_QUEUE_MB};
use serde::Serialize;
use std::path::PathBuf;

/// Telemetry outputs (see the README's "Telemetry (NDJSON, MQTT)").
#[derive(Debug, Clone, clap::Args, Serialize)]
pub struct TelemetryArgs {
    /// Write every message as one JSON line to FILE (`-`: standard output).
    #[arg(long, value_name = "FILE")]
    pub ndjson: Option<PathBuf>,
    /// Publish to an MQTT broker, `mqtt://HOST:PORT` or `mqtts://HOST:PORT`; topics
    /// `gallop/<site>/<device>/{status,estimate,alarm,displacement}`, QoS 1.
    #[arg(long, value_name = "URL")]
    pub mqtt: Option<String>,
    /// The CA certificate (PEM) that signed the broker's certificate (for `mqtts://`).
    #[arg(long, value_name = "FILE", requires = "mqtt")]
    pub mqtt_ca: Option<PathBuf>,
    /// The MQTT user name.
    #[arg(long, value_name = "USER", requires = "mqtt")]
    pub mqtt_user: Option<String>,
    /// A file whose first line is the MQTT password (never on the command line).
    #[arg(long, value_name = "FILE", requires = "mqtt_user")]
    pub mqtt_password_file: Option<PathBuf>,
    /// The site's name (an MQTT topic level: no `/`, `+`, `#`).
    #[arg(long, value_name = "NAME", default_value = "site")]
    pub site: String,
    /// This device's name (an MQTT topic level; default: the host name).
    #[arg(long, value_name = "NAME", default_value_t = gallop_telemetry::default_device())]
    pub device: String,
    /// Bound of the on-disk MQTT queue, MiB; beyond it the oldest displacement, then
    /// estimate messages are dropped (alarms and status never).
    #[arg(long, value_name = "N", default_value_t = DEFAULT_QUEUE_MB,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub queue_mb: u64,
    /// Where the MQTT queue is kept across restarts (default: `gallop-queue-<site>-<device>`
    /// under the platform's state or cache directory).
    #[arg(long, value_name = "DIR", requires = "mqtt")]
    pub queue_dir: Option<PathBuf>,
}

impl TelemetryArgs {
    /// The queue directory in use.
    pub fn queue_dir(&self) -> PathBuf {
        self.queue_dir
            .clone()
            .unwrap_or_else(|| gallop_telemetry::default_queue_dir(&self.site, &self.device))
    }

    /// The outputs asked for, started (MQTT connects in the background: a refused connection
    /// or a wrong password shows in `health()`, not here); `None` without `--ndjson` and
    /// `--mqtt`.
    pub fn open(&self) -> anyhow::Result<Option<Telemetry>> {
        let mut outputs: Vec<Box<dyn Output>> = Vec::new();
        if let Some(path) = &self.ndjson {
            if path.as_os_str() == "-" {
                outputs.push(Box::new(Ndjson::stdout()));
            } else {
                let out = Ndjson::file(path).context("--ndjson")?;
                outputs.push(Box::new(out));
            }
        }
        if let Some(url) = &self.mqtt {
            let config = MqttConfig {
                url: url.clone(),
                ca_file: self.mqtt_ca.clone(),
                user: self.mqtt_user.clone(),
                password_file: self.mqtt_password_file.clone(),
                site: self.site.clone(),
                device: self.device.clone(),
                queue_dir: self.queue_dir(),
                queue_mb: self.queue_mb,
                client_id: None,
            };
            outputs.push(Box::new(Mqtt::connect(config)?));
        }
        if outputs.is_empty() {
            return Ok(None);
        }
        Ok(Some(Telemetry::new(&self.site, &self.device, outputs)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        t: TelemetryArgs,
    }

    fn parse(args: &[&str]) -> Result<TelemetryArgs, clap::Error> {
        Cli::try_parse_from(std::iter::once("gallop").chain(args.iter().copied())).map(|c| c.t)
    }

    #[test]
    fn nothing_asked_is_no_telemetry() {
        let a = parse(&[]).unwrap();
        assert_eq!((a.site.as_str(), a.queue_mb), ("site", 256));
        assert!(!a.device.is_empty());
        assert!(a.open().unwrap().is_none());
    }

    #[test]
    fn ndjson_to_a_file_publishes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.ndjson");
        let a = parse(&["--ndjson", path.to_str().unwrap(), "--device", "cam1"]).unwrap();
        let mut t = a.open().unwrap().unwrap();
        let seq = t
            .publish(gallop_telemetry::Payload::Status(
                gallop_telemetry::Status {
                    state: gallop_telemetry::State::Online,
                    version: "0".into(),
                    source: "x".into(),
                    conductors: vec![],
                    detail: None,
                    dropped: None,
                },
            ))
            .unwrap();
        assert_eq!(seq, 1);
        let line = std::fs::read_to_string(&path).unwrap();
        assert!(line.contains(r#""device":"cam1""#), "{line}");
    }

    #[test]
    fn bad_settings_are_refused_with_the_value_named() {
        let e = parse(&["--mqtt", "http://x:1"])
            .unwrap()
            .open()
            .err()
            .unwrap();
        assert!(format!("{e:#}").contains("http://x:1"), "{e:#}");
        let e = parse(&["--ndjson", "-", "--site", "a/b"])
            .unwrap()
            .open()
            .err()
            .unwrap();
        assert!(format!("{e:#}").contains("--site `a/b`"), "{e:#}");
        assert!(
            parse(&["--mqtt-ca", "ca.pem"]).is_err(),
            "--mqtt-ca needs --mqtt"
        );
        assert!(parse(&["--queue-mb", "0"]).is_err());
    }
}
