//! The background thread: one small tokio runtime driving `rumqttc`'s event loop.
//!
//! Each connection attempt gets a fresh `AsyncClient` + `EventLoop`, so the on-disk queue is
//! the only record of what is unacknowledged: after a drop, everything not acknowledged is
//! handed again from the queue in `seq` order (rumqttc's own in-memory resend list dies with
//! the old event loop). Two tasks share the connection: `drive` polls the event loop (acks,
//! errors) and `feed` hands queued messages to the client, at most [`WINDOW`] unacknowledged.

use super::{Broker, Shared};
use crate::{Kind, State, Status, TelemetryError, SCHEMA};
use rumqttc::{
    AsyncClient, ConnectReturnCode, ConnectionError, Event, EventLoop, LastWill, MqttOptions,
    Outgoing, Packet, QoS, TlsConfiguration, Transport,
};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

/// Messages with the broker, unacknowledged, at a time.
const WINDOW: usize = 32;
/// Reconnect delays: from the first, doubling to the last.
const BACKOFF_FIRST: Duration = Duration::from_millis(100);
const BACKOFF_MAX: Duration = Duration::from_secs(2);

/// What a connection needs besides the broker's address.
pub(crate) struct Options {
    pub client_id: String,
    pub credentials: Option<(String, String)>,
    pub tls: Option<Arc<rustls::ClientConfig>>,
    pub site: String,
    pub device: String,
    pub max_packet_bytes: usize,
}

/// A rustls client configuration trusting the CA certificates in `pem` (read from `path`).
pub(crate) fn tls_config(
    path: &Path,
    pem: &[u8],
) -> Result<Arc<rustls::ClientConfig>, TelemetryError> {
    use rustls::pki_types::{pem::PemObject, CertificateDer};
    let bad = |why: String| TelemetryError::Config(format!("--mqtt-ca {}: {why}", path.display()));
    let mut roots = rustls::RootCertStore::empty();
    for cert in CertificateDer::pem_slice_iter(pem) {
        let cert = cert.map_err(|e| bad(format!("not a PEM certificate file ({e})")))?;
        roots
            .add(cert)
            .map_err(|e| bad(format!("a certificate is not usable ({e})")))?;
    }
    if roots.is_empty() {
        return Err(bad("holds no PEM certificate".into()));
    }
    // ring, not aws-lc-rs: it builds with a plain C compiler in seconds on every machine
    // this runs on (aws-lc needs minutes and cmake); its only lack, post-quantum key
    // exchange, no field broker (mosquitto 2.0 on OpenSSL 3.0) offers.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| bad(format!("TLS setup failed ({e})")))?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(Arc::new(config))
}

/// The thread's body.
pub(crate) fn run_thread(shared: Arc<Shared>, options: Options) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build();
    match rt {
        Ok(rt) => rt.block_on(run(shared, options)),
        Err(e) => shared.lock().last_error = Some(format!("cannot start the MQTT runtime: {e}")),
    }
}

enum Outcome {
    /// Disconnected on purpose.
    Closed,
    /// The link failed (or never came up), for a person.
    Failed(String),
}

async fn run(shared: Arc<Shared>, options: Options) {
    let mut backoff = BACKOFF_FIRST;
    loop {
        if shared.lock().abort {
            return;
        }
        let (client, eventloop) = AsyncClient::new(mqtt_options(&shared, &options), WINDOW);
        let feeder = tokio::spawn(feed(shared.clone(), client));
        let outcome = tokio::select! {
            o = drive(&shared, eventloop) => o,
            _ = aborted_while_down(&shared) => Outcome::Closed,
        };
        feeder.abort();
        let Some(was_connected) = after_link(&shared, outcome) else {
            return;
        };
        if was_connected {
            backoff = BACKOFF_FIRST;
        }
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = aborted_while_down(&shared) => return,
        }
        backoff = (backoff * 2).min(BACKOFF_MAX);
    }
}

/// Resets the per-connection state after a link ended; `None` when the worker should stop,
/// else whether the link had come up.
fn after_link(shared: &Shared, outcome: Outcome) -> Option<bool> {
    let mut inner = shared.lock();
    let was_connected = inner.connected;
    inner.connected = false;
    inner.awaiting_pkid.clear();
    inner.inflight.clear();
    inner.queue.unhand_all();
    match outcome {
        Outcome::Closed => return None,
        Outcome::Failed(why) => inner.last_error = Some(why),
    }
    (!inner.abort).then_some(was_connected)
}

/// Resolves once an abort is asked for and no connection is up to disconnect cleanly.
async fn aborted_while_down(shared: &Shared) {
    loop {
        {
            let inner = shared.lock();
            if inner.abort && !inner.connected {
                return;
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn mqtt_options(shared: &Shared, o: &Options) -> MqttOptions {
    let Broker { host, port, .. } = &shared.broker;
    let mut m = MqttOptions::new(o.client_id.clone(), host.clone(), *port);
    // A persistent session under a fixed id: the broker keeps it across outages.
    m.set_clean_session(false);
    m.set_keep_alive(Duration::from_secs(10));
    m.set_inflight(WINDOW as u16 + 1);
    m.set_max_packet_size(o.max_packet_bytes, o.max_packet_bytes);
    if let Some((user, password)) = &o.credentials {
        m.set_credentials(user.clone(), password.clone());
    }
    if let Some(tls) = &o.tls {
        m.set_transport(Transport::tls_with_config(TlsConfiguration::Rustls(
            tls.clone(),
        )));
    }
    m.set_last_will(LastWill::new(
        shared.topic(Kind::Status),
        last_will(shared, o),
        QoS::AtLeastOnce,
        true,
    ));
    m
}

/// The last will: the last status published, `offline`, with `seq` 0 (the broker publishes
/// it, not the device: it is outside the device's sequence).
fn last_will(shared: &Shared, o: &Options) -> Vec<u8> {
    let inner = shared.lock();
    let mut status = match inner.status.as_ref().map(|e| &e.payload) {
        Some(crate::Payload::Status(s)) => s.clone(),
        _ => Status {
            state: State::Offline,
            version: env!("CARGO_PKG_VERSION").into(),
            source: String::new(),
            conductors: Vec::new(),
            detail: None,
            dropped: None,
        },
    };
    status.state = State::Offline;
    status.dropped = None;
    status.detail =
        Some("the broker lost the link to gallop (no clean disconnect): its last will".into());
    crate::Envelope {
        schema: SCHEMA.into(),
        seq: 0,
        time_utc: humantime::format_rfc3339_millis(SystemTime::now()).to_string(),
        site: o.site.clone(),
        device: o.device.clone(),
        payload: crate::Payload::Status(status),
    }
    .to_json()
}

/// Polls the event loop until the link fails or is closed.
async fn drive(shared: &Shared, mut eventloop: EventLoop) -> Outcome {
    loop {
        let event = eventloop.poll().await;
        let mut inner = shared.lock();
        match event {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                inner.connected = true;
                inner.connects += 1;
                inner.last_error = None;
            }
            Ok(Event::Outgoing(Outgoing::Publish(pkid))) => {
                if let Some(m) = inner.awaiting_pkid.pop_front() {
                    inner.inflight.insert(pkid, m);
                }
                continue;
            }
            Ok(Event::Incoming(Packet::PubAck(ack))) => {
                if let Some((kind, seq)) = inner.inflight.remove(&ack.pkid) {
                    if let Err(e) = inner.queue.ack(kind, seq) {
                        inner.last_error = Some(e.to_string());
                    }
                }
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => return Outcome::Closed,
            Ok(_) => continue,
            Err(e) => return Outcome::Failed(describe(&shared.broker, &e)),
        }
        drop(inner);
        shared.wake.notify_one();
    }
}

/// Hands queued messages to the client while the window allows; disconnects when closing
/// and everything is delivered, or when aborting.
async fn feed(shared: Arc<Shared>, client: AsyncClient) {
    loop {
        let mut batch = Vec::new();
        let disconnect = {
            let mut inner = shared.lock();
            let disconnect =
                inner.connected && (inner.abort || (inner.closing && inner.queue.messages() == 0));
            while inner.connected && !disconnect {
                if inner.awaiting_pkid.len() + inner.inflight.len() >= WINDOW {
                    break;
                }
                match inner.queue.next_unsent() {
                    Ok(Some(m)) => {
                        inner.awaiting_pkid.push_back((m.kind, m.seq));
                        batch.push(m);
                    }
                    Ok(None) => break,
                    Err(e) => {
                        inner.last_error = Some(e.to_string());
                        break;
                    }
                }
            }
            disconnect
        };
        if disconnect {
            let _ = client.disconnect().await;
            return;
        }
        for m in batch {
            let retain = m.kind == Kind::Status;
            let sent = client
                .publish(shared.topic(m.kind), QoS::AtLeastOnce, retain, m.json)
                .await;
            if sent.is_err() {
                return;
            }
        }
        shared.wake.notified().await;
    }
}

/// A connection failure in the words the operator needs.
fn describe(broker: &Broker, e: &ConnectionError) -> String {
    let at = format!("{}:{}", broker.host, broker.port);
    match e {
        ConnectionError::Io(io) if io.kind() == std::io::ErrorKind::ConnectionRefused => {
            format!("connection refused by {at}: is the broker running and listening there? (messages are queued)")
        }
        ConnectionError::ConnectionRefused(
            ConnectReturnCode::NotAuthorized | ConnectReturnCode::BadUserNamePassword,
        ) => format!(
            "not authorised: check --mqtt-user and --mqtt-password-file (the broker at {at} refused the login; messages are queued)"
        ),
        ConnectionError::ConnectionRefused(code) => {
            format!("the broker at {at} refused the connection ({code:?}); messages are queued")
        }
        ConnectionError::Tls(e) => format!(
            "TLS with {at} failed ({e}): check that --mqtt-ca is the CA that signed the broker's certificate and that it names this host; messages are queued"
        ),
        ConnectionError::NetworkTimeout => {
            format!("no answer from {at} (timed out); messages are queued")
        }
        other => format!("link to {at} lost: {other}; messages are queued, reconnecting"),
    }
}
