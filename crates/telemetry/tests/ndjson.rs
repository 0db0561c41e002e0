//! NDJSON output, the envelope, the schemas and `Estimate::from_report`.

mod common;

use common::*;
use gallop_telemetry::*;
use serde_json::Value;
use std::time::Duration;

#[test]
fn ndjson_lines_parse_validate_and_seq_counts_across_kinds() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.ndjson");
    let mut t = Telemetry::new(
        "site-7",
        "cam-2",
        vec![Box::new(Ndjson::file(&path).unwrap())],
    )
    .unwrap();
    let payloads = [
        status(State::Online),
        estimate(0.0),
        alarm(4.0),
        displacement(0.0, 120),
        estimate(10.0),
    ];
    for p in payloads {
        t.publish(p).unwrap();
    }
    assert!(t.health()[0].connected && t.health()[0].dropped.total() == 0);
    let report = t.close(Duration::from_secs(1)).unwrap();
    assert!(report.everything_delivered());
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let kinds: Vec<&str> = lines.iter().map(|l| l["kind"].as_str().unwrap()).collect();
    assert_eq!(
        kinds,
        [
            "status",
            "estimate",
            "alarm",
            "displacement",
            "estimate",
            "status"
        ]
    );
    for (i, l) in lines.iter().enumerate() {
        assert_valid(l);
        assert_eq!(l["seq"], i as u64 + 1);
        assert_eq!(
            (l["site"].as_str(), l["device"].as_str()),
            (Some("site-7"), Some("cam-2"))
        );
        assert_eq!(l["schema"], SCHEMA);
        let time = l["time_utc"].as_str().unwrap();
        assert!(humantime::parse_rfc3339(time).is_ok(), "{time}");
    }
    assert_eq!(lines[5]["state"], "offline", "close publishes offline");
    assert_eq!(lines[1]["conductors"][1]["amplitude_m"], Value::Null);
    // Each line reads back into the same envelope.
    let back: Envelope = serde_json::from_value(lines[2].clone()).unwrap();
    assert_eq!(back.payload, alarm(4.0));

    // A restart appending to the same file continues the sequence.
    let mut t = Telemetry::new(
        "site-7",
        "cam-2",
        vec![Box::new(Ndjson::file(&path).unwrap())],
    )
    .unwrap();
    assert_eq!(t.publish(status(State::Online)).unwrap(), 7);
}

#[test]
fn the_schemas_reject_what_is_wrong() {
    let env = |p: Payload| {
        serde_json::to_value(Envelope {
            schema: SCHEMA.into(),
            seq: 3,
            time_utc: "2026-12-20T21:50:01.123Z".into(),
            site: "s".into(),
            device: "d".into(),
            payload: p,
        })
        .unwrap()
    };
    let good = env(alarm(1.0));
    assert_valid(&good);
    let mut bad = good.clone();
    bad["unit"] = "ft".into();
    assert!(!schema_errors(&bad).is_empty());
    let mut bad = good.clone();
    bad["seq"] = 0.into();
    assert!(!schema_errors(&bad).is_empty(), "seq 0 is only the will's");
    let mut bad = env(estimate(0.0));
    bad["conductors"][0]["amplitude_m"] = "1.2".into();
    assert!(!schema_errors(&bad).is_empty());
    let mut bad = env(status(State::Degraded));
    bad["site"] = "a/b".into();
    assert!(!schema_errors(&bad).is_empty());
}

#[test]
fn an_estimate_from_a_report_keeps_names_order_values_nulls_and_quality() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/demo-report.json");
    let report: gallop_report::report::Report =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let window = Window {
        from_s: 0.0,
        to_s: 6.0,
        frames: 75,
    };
    let e = Estimate::from_report(&report, window);
    let names: Vec<&str> = e.conductors.iter().map(|c| c.name.as_str()).collect();
    let want: Vec<&str> = report.conductors.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, want);
    assert_eq!(e.status, report.status);
    for (c, r) in e.conductors.iter().zip(&report.conductors) {
        assert_eq!(c.amplitude_m, r.amplitude_m);
        assert_eq!(c.frequency_ci95_hz, r.frequency_ci95_hz);
        assert_eq!(
            (c.tracked_frames, c.frames),
            (r.track.tracked, r.track.frames)
        );
        assert_eq!(c.quality, r.quality);
    }
    for (p, r) in e.pairs.iter().zip(&report.pairs) {
        assert_eq!(
            (&p.conductors, p.min_spacing_m),
            (&r.conductors, r.min_spacing_m)
        );
    }
    assert_eq!(e.min_spacing, report.min_spacing);
    assert!(e.pairs.iter().any(|p| p.min_spacing_m.is_some()));
    assert!(
        e.conductors.iter().any(|c| c.frequency_hz.is_none()),
        "nulls survive"
    );

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.ndjson");
    let mut t = Telemetry::new("s", "d", vec![Box::new(Ndjson::file(&path).unwrap())]).unwrap();
    t.publish(Payload::Estimate(e.clone())).unwrap();
    drop(t);
    let line: Value = serde_json::from_str(
        std::fs::read_to_string(&path)
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_valid(&line);
    let back: Envelope = serde_json::from_value(line).unwrap();
    assert_eq!(back.payload, Payload::Estimate(e));
}

/// A writer that always fails, as a closed pipe does.
struct Broken;

impl std::io::Write for Broken {
    fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
        Err(std::io::Error::from(std::io::ErrorKind::BrokenPipe))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_failing_output_is_counted_and_does_not_stop_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ok.ndjson");
    let outputs: Vec<Box<dyn Output>> = vec![
        Box::new(Ndjson::to_writer("ndjson:broken", Box::new(Broken))),
        Box::new(Ndjson::file(&path).unwrap()),
    ];
    let mut t = Telemetry::new("s", "d", outputs).unwrap();
    let e = t.publish(alarm(1.0)).unwrap_err().to_string();
    assert!(
        e.contains("ndjson:broken") && e.contains("message 1"),
        "{e}"
    );
    let h = t.health();
    assert_eq!(h[0].dropped.alarm, 1);
    assert!(h[0].last_error.is_some());
    assert_eq!(h[1].dropped.total(), 0);
    assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 1);

    // With a status to report: one degraded status names the drops, not one per message.
    assert!(t.publish(status(State::Online)).is_err());
    for i in 0..3 {
        assert!(t.publish(alarm(i as f64)).is_err());
    }
    let lines: Vec<Value> = std::fs::read_to_string(&path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let states: Vec<&str> = lines.iter().filter_map(|l| l["state"].as_str()).collect();
    assert_eq!(states, ["online", "degraded"], "{lines:?}");
    assert_eq!(lines.len(), 6);
    let degraded = lines.iter().find(|l| l["state"] == "degraded").unwrap();
    assert_valid(degraded);
    assert_eq!(degraded["dropped"]["alarm"], 1);
    assert_eq!(t.health()[0].dropped.total(), 6);
}

#[test]
fn site_and_device_must_be_topic_levels() {
    for (site, device) in [("", "d"), ("s", "a+b"), ("s/t", "d"), ("s", "#")] {
        let e = Telemetry::new(site, device, vec![])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("topic level"), "{e}");
    }
}
