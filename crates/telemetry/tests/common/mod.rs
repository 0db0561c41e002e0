//! Shared by the telemetry tests: a mosquitto per test, a cuttable TCP proxy, a subscriber,
//! sample payloads and the schema check.
#![allow(dead_code, missing_docs)]

use gallop_signal::Quality;
use gallop_telemetry::*;
use rumqttc::{Client, Event, MqttOptions, Packet, QoS};
use serde_json::Value;
use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// A loopback port nothing listens on (bound, then released).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Polls `f` every 10 ms until it is true or `timeout` passes; returns whether it became true.
pub fn wait_for(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + timeout;
    loop {
        if f() {
            return true;
        }
        if Instant::now() > until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// One mosquitto on its own port, config and persistence directory; killed on drop.
pub struct Broker {
    pub port: u16,
    pub dir: tempfile::TempDir,
    child: Option<Child>,
}

impl Broker {
    /// Anonymous access allowed, persistence on.
    pub fn start() -> Broker {
        Broker::start_on(free_port(), "allow_anonymous true\n")
    }

    /// On `port`, with `extra` config lines.
    pub fn start_on(port: u16, extra: &str) -> Broker {
        let dir = tempfile::tempdir().unwrap();
        let conf = format!(
            "listener {port} 127.0.0.1\npersistence true\npersistence_location {}/\n\
             user root\nlog_dest file {}/broker.log\n{extra}",
            dir.path().display(),
            dir.path().display()
        );
        std::fs::write(dir.path().join("mosquitto.conf"), conf).unwrap();
        let mut b = Broker {
            port,
            dir,
            child: None,
        };
        b.restart();
        b
    }

    /// Starts it again (same port, config and persistence).
    pub fn restart(&mut self) {
        assert!(self.child.is_none(), "already running");
        // Debian installs it in /usr/sbin, which a non-root PATH may lack.
        let exe = if Path::new("/usr/sbin/mosquitto").exists() {
            "/usr/sbin/mosquitto"
        } else {
            "mosquitto"
        };
        let child = Command::new(exe)
            .arg("-c")
            .arg(self.dir.path().join("mosquitto.conf"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("mosquitto is installed (scripts/test installs it)");
        self.child = Some(child);
        let port = self.port;
        assert!(
            wait_for(Duration::from_secs(10), || TcpStream::connect((
                "127.0.0.1",
                port
            ))
            .is_ok()),
            "mosquitto did not listen on {port}"
        );
    }

    /// Stops it with SIGTERM (mosquitto saves its persistence), waiting for the exit.
    pub fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .arg("-TERM")
                .arg(c.id().to_string())
                .status();
            let gone = wait_for(Duration::from_secs(10), || {
                matches!(c.try_wait(), Ok(Some(_)))
            });
            if !gone {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }

    pub fn url(&self) -> String {
        format!("mqtt://127.0.0.1:{}", self.port)
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A TCP proxy in front of a broker whose connections can be cut without an MQTT
/// DISCONNECT (what a dead link looks like to the broker).
pub struct Proxy {
    pub port: u16,
    streams: Arc<Mutex<Vec<TcpStream>>>,
    stop: Arc<AtomicBool>,
}

impl Proxy {
    pub fn to(broker_port: u16) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let streams: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (streams.clone(), stop.clone());
        std::thread::spawn(move || {
            for client in listener.incoming() {
                if st.load(Ordering::SeqCst) {
                    return;
                }
                let Ok(client) = client else { continue };
                let Ok(server) = TcpStream::connect(("127.0.0.1", broker_port)) else {
                    continue;
                };
                let mut list = s.lock().unwrap();
                list.push(client.try_clone().unwrap());
                list.push(server.try_clone().unwrap());
                drop(list);
                pipe(client.try_clone().unwrap(), server.try_clone().unwrap());
                pipe(server, client);
            }
        });
        Proxy {
            port,
            streams,
            stop,
        }
    }

    pub fn url(&self) -> String {
        format!("mqtt://127.0.0.1:{}", self.port)
    }

    /// Cuts every connection through it (both ends see the socket close).
    pub fn cut(&self) {
        for s in self.streams.lock().unwrap().drain(..) {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.cut();
        let _ = TcpStream::connect(("127.0.0.1", self.port));
    }
}

fn pipe(mut from: TcpStream, mut to: TcpStream) {
    std::thread::spawn(move || {
        let mut buf = [0u8; 16384];
        loop {
            match from.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if to.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
            }
        }
        let _ = to.shutdown(Shutdown::Both);
    });
}

/// One received message.
#[derive(Debug, Clone)]
pub struct Received {
    pub topic: String,
    pub retain: bool,
    pub json: Value,
}

impl Received {
    pub fn seq(&self) -> u64 {
        self.json["seq"].as_u64().unwrap()
    }
    pub fn kind(&self) -> &str {
        self.json["kind"].as_str().unwrap()
    }
}

/// A subscriber to `gallop/#` at QoS 1 on its own thread (persistent session under `id`
/// when `persistent`, so it gets what the broker kept for it across a broker restart).
pub struct Subscriber {
    pub got: Arc<Mutex<Vec<Received>>>,
    pub subscribed: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
}

impl Subscriber {
    pub fn start(port: u16, id: &str, persistent: bool) -> Subscriber {
        let mut o = MqttOptions::new(id, "127.0.0.1", port);
        o.set_clean_session(!persistent);
        o.set_keep_alive(Duration::from_secs(5));
        o.set_max_packet_size(8 << 20, 8 << 20);
        let (client, mut conn) = Client::new(o, 100);
        let got: Arc<Mutex<Vec<Received>>> = Arc::default();
        let subscribed = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (g, sub, st) = (got.clone(), subscribed.clone(), stop.clone());
        std::thread::spawn(move || {
            while !st.load(Ordering::SeqCst) {
                match conn.recv_timeout(Duration::from_millis(50)) {
                    Ok(Ok(Event::Incoming(Packet::ConnAck(_)))) => {
                        let _ = client.try_subscribe("gallop/#", QoS::AtLeastOnce);
                    }
                    Ok(Ok(Event::Incoming(Packet::SubAck(_)))) => sub.store(true, Ordering::SeqCst),
                    Ok(Ok(Event::Incoming(Packet::Publish(p)))) => {
                        let json = serde_json::from_slice(&p.payload).unwrap();
                        g.lock().unwrap().push(Received {
                            topic: p.topic.clone(),
                            retain: p.retain,
                            json,
                        });
                    }
                    Ok(Ok(_)) => {}
                    Ok(Err(_)) => std::thread::sleep(Duration::from_millis(50)),
                    Err(_) => {}
                }
            }
            let _ = client.try_disconnect();
        });
        let s = Subscriber {
            got,
            subscribed,
            stop,
        };
        assert!(
            wait_for(Duration::from_secs(10), || s
                .subscribed
                .load(Ordering::SeqCst)),
            "the subscriber did not subscribe"
        );
        s
    }

    pub fn messages(&self) -> Vec<Received> {
        self.got.lock().unwrap().clone()
    }

    /// Waits until `f` holds on what was received.
    pub fn wait(&self, timeout: Duration, f: impl Fn(&[Received]) -> bool) -> bool {
        wait_for(timeout, || f(&self.got.lock().unwrap()))
    }
}

impl Drop for Subscriber {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// Checks one message against its kind's schema; returns the errors.
pub fn schema_errors(msg: &Value) -> Vec<String> {
    static SCHEMAS: OnceLock<HashMap<String, jsonschema::Validator>> = OnceLock::new();
    let schemas = SCHEMAS.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../schemas/telemetry");
        Kind::ALL
            .iter()
            .map(|k| {
                let path = dir.join(format!("gallop-telemetry-1.{}.schema.json", k.name()));
                let s: Value =
                    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
                (
                    k.name().to_string(),
                    jsonschema::validator_for(&s).expect("the schema compiles"),
                )
            })
            .collect()
    });
    let Some(kind) = msg["kind"].as_str() else {
        return vec![format!("no kind in {msg}")];
    };
    let Some(schema) = schemas.get(kind) else {
        return vec![format!("unknown kind {kind}")];
    };
    schema
        .iter_errors(msg)
        .map(|e| format!("{kind}: {e} at {}", e.instance_path))
        .collect()
}

pub fn assert_valid(msg: &Value) {
    let errors = schema_errors(msg);
    assert!(
        errors.is_empty(),
        "{msg}\nbreaks its schema:\n{}",
        errors.join("\n")
    );
}

pub fn status(state: State) -> Payload {
    Payload::Status(Status {
        state,
        version: "0.1.0".into(),
        source: "rtsp://camera/stream".into(),
        conductors: vec!["A".into(), "B".into()],
        detail: None,
        dropped: None,
    })
}

pub fn estimate(t_s: f64) -> Payload {
    let quality = Quality::new(&gallop_signal::CONDUCTOR_VALUES);
    let mut lost = Quality::new(&gallop_signal::CONDUCTOR_VALUES);
    lost.flag(
        "amplitude_m",
        gallop_signal::Status::NotMeasurable,
        "lost",
        "conductor B was lost on every frame",
    );
    Payload::Estimate(Estimate {
        window: Window {
            from_s: t_s,
            to_s: t_s + 10.0,
            frames: 125,
        },
        status: gallop_signal::Status::NotMeasurable,
        conductors: vec![
            ConductorEstimate {
                name: "A".into(),
                ground_wire: false,
                amplitude_m: Some(1.2),
                amplitude_ci95_m: Some([1.1, 1.3]),
                frequency_hz: Some(0.31),
                frequency_ci95_hz: Some([0.3, 0.32]),
                tracked_frames: 125,
                frames: 125,
                quality,
            },
            ConductorEstimate {
                name: "B".into(),
                ground_wire: false,
                amplitude_m: None,
                amplitude_ci95_m: None,
                frequency_hz: None,
                frequency_ci95_hz: None,
                tracked_frames: 0,
                frames: 125,
                quality: lost,
            },
        ],
        pairs: vec![PairEstimate {
            conductors: ["A".into(), "B".into()],
            adjacent: true,
            min_spacing_m: None,
            min_spacing_ci95_m: None,
            quality: Quality::new(&gallop_signal::PAIR_VALUES),
        }],
        min_spacing: None,
        warnings: vec!["a warning".into()],
    })
}

pub fn alarm(t_s: f64) -> Payload {
    Payload::Alarm(AlarmEvent {
        event: AlarmChange::Raised,
        alarm: AlarmKind::Amplitude,
        conductors: vec!["A".into()],
        value: Some(1.2),
        ci95: Some([1.1, 1.3]),
        threshold: Some(1.0),
        unit: Some(Unit::M),
        t_s,
        frame: Some((t_s * 25.0) as u64),
        message: "conductor A gallops 1.2 m peak to peak, above the 1.0 m alarm".into(),
    })
}

/// A displacement series of `samples` samples (a few lost ones among them).
pub fn displacement(t0_s: f64, samples: usize) -> Payload {
    Payload::Displacement(Displacement {
        conductor: "A".into(),
        station_x_m: 42.5,
        t0_s,
        dt_s: 0.08,
        d_m: (0..samples)
            .map(|i| {
                if i % 50 == 7 {
                    f64::NAN
                } else {
                    0.6 * (i as f64 * 0.15).sin()
                }
            })
            .collect(),
    })
}

/// MQTT output to `url` with its queue in `dir`.
pub fn mqtt(url: &str, dir: &Path) -> Mqtt {
    Mqtt::connect(config(url, dir)).unwrap()
}

pub fn config(url: &str, dir: &Path) -> MqttConfig {
    MqttConfig::new(url, "testsite", "dev1", &dir.join("queue"))
}

pub fn queue_dir(dir: &Path) -> PathBuf {
    dir.join("queue")
}
