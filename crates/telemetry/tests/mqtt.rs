//! MQTT against a real mosquitto per test.

mod common;

use common::*;
use gallop_telemetry::*;
use std::collections::BTreeSet;
use std::time::Duration;

const T: Duration = Duration::from_secs(15);

fn telemetry(url: &str, dir: &std::path::Path) -> Telemetry {
    Telemetry::new("testsite", "dev1", vec![Box::new(mqtt(url, dir))]).unwrap()
}

fn connected(t: &Telemetry, connects: u64) -> bool {
    let h = &t.health()[0];
    h.connected && h.connects >= connects
}

#[test]
fn every_topic_round_trips_status_is_retained_and_the_last_will_says_offline() {
    let broker = Broker::start();
    let proxy = Proxy::to(broker.port);
    let sub = Subscriber::start(broker.port, "watcher", false);
    let dir = tempfile::tempdir().unwrap();
    let mut t = telemetry(&proxy.url(), dir.path());
    let seqs = [
        t.publish(status(State::Online)).unwrap(),
        t.publish(estimate(0.0)).unwrap(),
        t.publish(alarm(3.0)).unwrap(),
        t.publish(displacement(0.0, 300)).unwrap(),
    ];
    assert_eq!(seqs, [1, 2, 3, 4]);
    assert!(sub.wait(T, |m| m.len() >= 4), "got {:?}", sub.messages());
    let got = sub.messages();
    for (m, kind) in got
        .iter()
        .zip(["status", "estimate", "alarm", "displacement"])
    {
        assert_eq!(m.topic, format!("gallop/testsite/dev1/{kind}"));
        assert_eq!(m.kind(), kind);
        assert_eq!(m.json["site"], "testsite");
        assert_valid(&m.json);
    }
    assert_eq!(
        got.iter().map(Received::seq).collect::<Vec<_>>(),
        [1, 2, 3, 4]
    );
    let d = &got[3].json["d_m"];
    assert!(d[7].is_null() && d[8].is_number(), "lost samples are null");

    // A consumer that connects later gets the status at once: retained.
    let late = Subscriber::start(broker.port, "late", false);
    assert!(late.wait(T, |m| !m.is_empty()));
    let first = &late.messages()[0];
    assert!(first.retain && first.kind() == "status" && first.json["state"] == "online");

    // The link dies without a DISCONNECT: the broker publishes the will.
    assert!(wait_for(T, || connected(&t, 1)));
    proxy.cut();
    assert!(
        sub.wait(T, |m| m
            .iter()
            .any(|r| r.kind() == "status" && r.json["state"] == "offline")),
        "no last will: {:?}",
        sub.messages()
    );
    let will = sub
        .messages()
        .into_iter()
        .find(|r| r.json["state"] == "offline")
        .unwrap();
    assert_valid(&will.json);
    assert_eq!(will.seq(), 0, "the will is outside the device's sequence");
    assert_eq!(
        will.json["source"], "rtsp://camera/stream",
        "the will is the last status"
    );

    // Reconnected, the next publish restores the retained status (a new seq).
    assert!(wait_for(T, || connected(&t, 2)), "{:?}", t.health());
    assert_eq!(t.publish(estimate(10.0)).unwrap(), 5);
    assert!(sub.wait(T, |m| m.iter().any(|r| r.seq() == 6)));
    let again = sub.messages().into_iter().find(|r| r.seq() == 6).unwrap();
    assert_eq!(
        (again.kind(), &again.json["state"]),
        ("status", &"online".into())
    );
    assert_valid(&again.json);

    let report = t.close(Duration::from_secs(5)).unwrap();
    assert!(report.everything_delivered(), "{report:?}");
    assert!(sub.wait(T, |m| m
        .iter()
        .any(|r| r.seq() == 7 && r.json["state"] == "offline")));
    // A clean close: no will after the offline status.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        sub.messages().iter().filter(|r| r.seq() == 0).count(),
        1,
        "a clean disconnect sends no will"
    );
    sub.messages().iter().for_each(|r| assert_valid(&r.json));
}

#[test]
fn a_broker_restart_mid_stream_loses_nothing() {
    let mut broker = Broker::start();
    let sub = Subscriber::start(broker.port, "scada", true);
    let dir = tempfile::tempdir().unwrap();
    let mut t = telemetry(&broker.url(), dir.path());
    assert!(wait_for(T, || connected(&t, 1)));
    let n = 300u64;
    for i in 0..n {
        if i == 100 {
            broker.stop();
        }
        if i == 200 {
            assert!(t.health()[0].queued_messages > 0, "{:?}", t.health());
            broker.restart();
        }
        let p = match i % 10 {
            0 => alarm(i as f64),
            1..=4 => estimate(i as f64),
            _ => displacement(i as f64, 100),
        };
        assert_eq!(t.publish(p).unwrap(), i + 1, "publish keeps accepting");
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        sub.wait(Duration::from_secs(30), |m| {
            m.iter()
                .map(Received::seq)
                .filter(|&s| s > 0)
                .collect::<BTreeSet<_>>()
                .len() as u64
                >= n
        }),
        "missing: {:?}",
        missing(&sub.messages(), n)
    );
    let got = sub.messages();
    let mut first_seen = Vec::new();
    let mut seen = BTreeSet::new();
    // Seq 0 is the broker's last will (mosquitto publishes it for the session it restored
    // from its persistence while gallop is not yet back): not part of the sequence.
    for r in got.iter().filter(|r| r.seq() > 0) {
        if seen.insert(r.seq()) {
            first_seen.push(r.seq());
        }
    }
    assert_eq!(
        first_seen,
        (1..=n).collect::<Vec<_>>(),
        "in order of first delivery"
    );
    for r in &got {
        assert_valid(&r.json);
    }
    assert!(wait_for(T, || t.health()[0].queued_messages == 0));
    assert_eq!(t.health()[0].dropped.total(), 0);
    assert!(t.health()[0].connects >= 2);
}

fn missing(got: &[Received], n: u64) -> Vec<u64> {
    let seen: BTreeSet<u64> = got.iter().map(Received::seq).collect();
    (1..=n).filter(|s| !seen.contains(s)).collect()
}

#[test]
fn at_the_bound_displacement_goes_first_alarms_stay_and_drops_are_counted() {
    let port = free_port();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&format!("mqtt://127.0.0.1:{port}"), dir.path());
    cfg.queue_mb = 1;
    let mut t = Telemetry::new(
        "testsite",
        "dev1",
        vec![Box::new(Mqtt::connect(cfg).unwrap())],
    )
    .unwrap();
    t.publish(status(State::Online)).unwrap();
    let mut alarms = Vec::new();
    let mut displacements = Vec::new();
    for i in 0..150 {
        displacements.push(t.publish(displacement(i as f64, 1500)).unwrap());
        if i % 5 == 0 {
            alarms.push(t.publish(alarm(i as f64)).unwrap());
        }
        if i % 3 == 0 {
            t.publish(estimate(i as f64)).unwrap();
        }
    }
    let h = t.health()[0].clone();
    assert!(h.dropped.displacement > 0, "{h:?}");
    assert_eq!((h.dropped.alarm, h.dropped.status), (0, 0), "{h:?}");
    assert_eq!(
        h.dropped.estimate, 0,
        "estimates go only after every displacement: {h:?}"
    );
    assert!(h.queued_bytes <= 1 << 20, "{h:?}");
    assert!(
        !h.connected
            && h.last_error
                .as_deref()
                .unwrap_or("")
                .contains("connection refused")
    );

    // The broker comes up: what is left is delivered, every alarm among it.
    let broker = Broker::start_on(port, "allow_anonymous true\n");
    let sub = Subscriber::start(broker.port, "scada", false);
    let queued = h.queued_messages;
    assert!(wait_for(T, || t.health()[0].connected));
    t.publish(alarm(999.0)).unwrap();
    assert!(
        sub.wait(T, |m| m.len() as u64 > queued),
        "{} of {queued}",
        sub.messages().len()
    );
    let got = sub.messages();
    got.iter().for_each(|r| assert_valid(&r.json));
    let seqs: BTreeSet<u64> = got.iter().map(Received::seq).collect();
    assert!(
        alarms.iter().all(|a| seqs.contains(a)),
        "every alarm delivered"
    );
    let kept: Vec<u64> = displacements
        .iter()
        .copied()
        .filter(|d| seqs.contains(d))
        .collect();
    let newest = &displacements[displacements.len() - kept.len()..];
    assert_eq!(kept, newest, "the oldest displacements went");
    // The link is back: a degraded status reports the drops.
    assert!(sub.wait(T, |m| m.iter().any(|r| r.json["state"] == "degraded")));
    let degraded = sub
        .messages()
        .into_iter()
        .find(|r| r.json["state"] == "degraded")
        .unwrap();
    assert_valid(&degraded.json);
    assert_eq!(
        degraded.json["dropped"]["displacement"].as_u64().unwrap(),
        h.dropped.displacement
    );
    assert!(degraded.json["detail"]
        .as_str()
        .unwrap()
        .contains("dropped"));
}

#[test]
fn the_queue_survives_a_restart_of_the_publisher_and_seq_continues() {
    let port = free_port();
    let url = format!("mqtt://127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    {
        let mut t = telemetry(&url, dir.path());
        t.publish(status(State::Online)).unwrap();
        for i in 0..9 {
            t.publish(estimate(i as f64)).unwrap();
        }
        assert_eq!(t.health()[0].queued_messages, 10);
        // Dropped without close, as a crash or kill would leave it.
    }
    let broker = Broker::start_on(port, "allow_anonymous true\n");
    let sub = Subscriber::start(broker.port, "scada", false);
    let mut t = telemetry(&url, dir.path());
    assert_eq!(
        t.publish(alarm(1.0)).unwrap(),
        11,
        "seq continues from the queue"
    );
    assert!(sub.wait(T, |m| m.len() >= 11), "{:?}", sub.messages());
    let seqs: Vec<u64> = sub.messages().iter().map(Received::seq).collect();
    assert_eq!(seqs, (1..=11).collect::<Vec<_>>());
    sub.messages().iter().for_each(|r| assert_valid(&r.json));
    let report = t.close(Duration::from_secs(5)).unwrap();
    assert!(report.everything_delivered(), "{report:?}");

    // The queue is empty now; seq still continues (from last_seq).
    let mut t = telemetry(&url, dir.path());
    assert_eq!(t.publish(status(State::Online)).unwrap(), 13);
    t.close(Duration::from_secs(5)).unwrap();
}

#[test]
fn bad_urls_and_missing_files_are_errors_that_name_the_value() {
    let dir = tempfile::tempdir().unwrap();
    for url in ["mqtt://", "http://x:1883", "mqtt://broker", "broker:1883"] {
        let e = Mqtt::connect(config(url, dir.path()))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(url) && e.contains("mqtt://HOST:PORT"), "{e}");
    }
    let e = Mqtt::connect(config("mqtts://127.0.0.1:8883", dir.path()))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--mqtt-ca"), "{e}");
    let mut cfg = config("mqtts://127.0.0.1:8883", dir.path());
    cfg.ca_file = Some(dir.path().join("no-such-ca.pem"));
    let e = Mqtt::connect(cfg).err().unwrap().to_string();
    assert!(e.contains("no-such-ca.pem"), "{e}");
    let mut cfg = config("mqtt://127.0.0.1:1883", dir.path());
    cfg.user = Some("gallop".into());
    cfg.password_file = Some(dir.path().join("no-such-password"));
    let e = Mqtt::connect(cfg).err().unwrap().to_string();
    assert!(
        e.contains("no-such-password") && e.contains("--mqtt-password-file"),
        "{e}"
    );
    let mut cfg = config("mqtt://127.0.0.1:1883", dir.path());
    cfg.device = "a/b".into();
    let e = Mqtt::connect(cfg).err().unwrap().to_string();
    assert!(e.contains("--device") && e.contains("a/b"), "{e}");
}

#[test]
fn a_refused_connection_shows_in_health_and_publish_keeps_accepting() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = telemetry(&format!("mqtt://127.0.0.1:{}", free_port()), dir.path());
    for i in 0..5 {
        t.publish(estimate(i as f64)).unwrap();
    }
    assert!(wait_for(T, || t.health()[0].last_error.is_some()));
    let h = t.health()[0].clone();
    assert!(!h.connected);
    assert!(h.last_error.unwrap().contains("connection refused"));
    assert_eq!(h.queued_messages, 5);
    let report = t.close(Duration::from_millis(200)).unwrap();
    assert!(!report.everything_delivered());
    assert_eq!(
        report.outputs[0].queued_messages, 6,
        "left for the next start"
    );
}

#[test]
fn a_wrong_password_says_not_authorised_and_the_right_one_delivers() {
    let port = free_port();
    let dir = tempfile::tempdir().unwrap();
    let passwd = dir.path().join("passwd");
    let made = std::process::Command::new("mosquitto_passwd")
        .args(["-b", "-c"])
        .arg(&passwd)
        .args(["gallop", "s3cret"])
        .status()
        .unwrap();
    assert!(made.success());
    let broker = Broker::start_on(
        port,
        &format!(
            "allow_anonymous false\npassword_file {}\n",
            passwd.display()
        ),
    );
    let url = broker.url();
    let wrong = dir.path().join("wrong");
    std::fs::write(&wrong, "guess\n").unwrap();
    let right = dir.path().join("right");
    std::fs::write(&right, "s3cret\n").unwrap();

    let mut cfg = config(&url, &dir.path().join("a"));
    cfg.user = Some("gallop".into());
    cfg.password_file = Some(wrong);
    let mut t = Telemetry::new(
        "testsite",
        "dev1",
        vec![Box::new(Mqtt::connect(cfg).unwrap())],
    )
    .unwrap();
    t.publish(alarm(1.0)).unwrap();
    assert!(wait_for(T, || t.health()[0].last_error.is_some()));
    let e = t.health()[0].last_error.clone().unwrap();
    assert!(
        e.contains("not authorised: check --mqtt-user and --mqtt-password-file"),
        "{e}"
    );
    assert_eq!(t.publish(alarm(2.0)).unwrap(), 2, "publish keeps accepting");
    assert!(!t.health()[0].connected);
    drop(t);

    let mut cfg = config(&url, &dir.path().join("b"));
    cfg.user = Some("gallop".into());
    cfg.password_file = Some(right);
    let mut t = Telemetry::new(
        "testsite",
        "dev1",
        vec![Box::new(Mqtt::connect(cfg).unwrap())],
    )
    .unwrap();
    t.publish(alarm(1.0)).unwrap();
    let report = t.close(Duration::from_secs(5)).unwrap();
    assert!(report.everything_delivered(), "{report:?}");
    assert_eq!(report.outputs[0].connects, 1);
}

#[test]
fn mqtts_delivers_with_the_ca_and_fails_clearly_without_trust() {
    // Test certificates valid to 2126 (tests/fixtures: a CA and a server certificate for
    // 127.0.0.1 it signed; the CA's key is not kept).
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let port = free_port();
    let broker = Broker::start_on(
        port,
        &format!(
            "allow_anonymous true\ncafile {0}/ca.pem\ncertfile {0}/server.pem\nkeyfile {0}/server.key\n",
            fixtures.display()
        ),
    );
    let url = format!("mqtts://127.0.0.1:{}", broker.port);
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&url, &dir.path().join("a"));
    cfg.ca_file = Some(fixtures.join("ca.pem"));
    let mut t = Telemetry::new(
        "testsite",
        "dev1",
        vec![Box::new(Mqtt::connect(cfg).unwrap())],
    )
    .unwrap();
    t.publish(alarm(1.0)).unwrap();
    let report = t.close(Duration::from_secs(5)).unwrap();
    assert!(report.everything_delivered(), "{report:?}");

    // A CA that did not sign the broker's certificate: the handshake fails, said so.
    let other_ca = dir.path().join("other-ca.pem");
    std::fs::write(&other_ca, include_str!("fixtures/server.pem")).unwrap();
    let mut cfg = config(&url, &dir.path().join("b"));
    cfg.ca_file = Some(other_ca);
    let mut t = Telemetry::new(
        "testsite",
        "dev1",
        vec![Box::new(Mqtt::connect(cfg).unwrap())],
    )
    .unwrap();
    t.publish(alarm(1.0)).unwrap();
    assert!(wait_for(T, || t.health()[0].last_error.is_some()));
    let e = t.health()[0].last_error.clone().unwrap();
    assert!(e.contains("TLS") || e.contains("certificate"), "{e}");
    assert!(!t.health()[0].connected);

    // A file that is not PEM is refused at once.
    let junk = dir.path().join("junk.pem");
    std::fs::write(&junk, "not a certificate\n").unwrap();
    let mut cfg = config(&url, &dir.path().join("c"));
    cfg.ca_file = Some(junk);
    let e = Mqtt::connect(cfg).err().unwrap().to_string();
    assert!(e.contains("junk.pem") && e.contains("--mqtt-ca"), "{e}");
}
