//! `gallop monitor` publishing to a real broker (mosquitto, started on a free loopback port)
//! and to NDJSON at once: every message valid against its schema, one `seq` across all kinds
//! without a gap, the same messages on both, the retained status offline at the end.

#[path = "../../telemetry/tests/common/mod.rs"]
mod common;

use common::{assert_valid, Broker, Subscriber};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn a_monitor_publishes_estimates_alarms_displacement_and_status() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("monitor-telemetry");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cap = dir.join("cap");
    let g = env!("CARGO_BIN_EXE_gallop");
    let sim = Command::new(g)
        .args([
            "simulate",
            "--preset",
            "lianyungang",
            "--frames",
            "250",
            "--no-masks",
        ])
        .arg("--out")
        .arg(&cap)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let broker = Broker::start();
    let sub = Subscriber::start(broker.port, "monitor-test-sub", false);
    let ndjson = dir.join("t.ndjson");
    let o = Command::new(g)
        .arg("monitor")
        .arg(&cap)
        .args([
            "--click", "514,82", "--click", "513,356", "--click", "513,669",
        ])
        .args(["--laser-conductor", "1", "--monte-carlo", "0"])
        .args([
            "--alarm-spacing-m",
            "9.7",
            "--site",
            "span12",
            "--device",
            "cam1",
        ])
        .args(["--mqtt", &broker.url()])
        .arg("--queue-dir")
        .arg(dir.join("queue"))
        .arg("--ndjson")
        .arg(&ndjson)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(o.status.code(), Some(4), "an alarm was raised:\n{text}");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&ndjson)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    for m in &lines {
        assert_valid(m);
        assert_eq!(
            (m["site"].as_str(), m["device"].as_str()),
            (Some("span12"), Some("cam1"))
        );
    }
    let seqs: Vec<u64> = lines.iter().map(|m| m["seq"].as_u64().unwrap()).collect();
    assert_eq!(
        seqs,
        (1..=lines.len() as u64).collect::<Vec<_>>(),
        "one seq, no gap"
    );
    let kind = |k: &str| lines.iter().filter(|m| m["kind"] == k).count();
    assert!(kind("estimate") >= 4, "{text}");
    assert_eq!(kind("alarm"), 2, "A-B and B-C under 9.7 m:\n{text}");
    assert!(kind("displacement") >= 3, "{text}");
    assert_eq!(lines.last().unwrap()["state"], "offline");
    // Everything reached the broker too (QoS 1: at least once; the same seq numbers).
    assert!(
        sub.wait(Duration::from_secs(10), |got| {
            let mut s: Vec<u64> = got.iter().map(|r| r.seq()).filter(|&s| s > 0).collect();
            s.sort();
            s.dedup();
            s == seqs
        }),
        "the broker did not deliver every seq: got {:?}",
        sub.messages().iter().map(|r| r.seq()).collect::<Vec<_>>()
    );
    for r in sub.messages() {
        assert_valid(&r.json);
        assert!(r.topic.starts_with("gallop/span12/cam1/"), "{}", r.topic);
        assert!(
            r.topic.ends_with(r.kind()),
            "{} carries a {}",
            r.topic,
            r.kind()
        );
    }
    let est = lines.iter().find(|m| m["kind"] == "estimate").unwrap();
    assert_eq!(est["conductors"].as_array().unwrap().len(), 3);
}
