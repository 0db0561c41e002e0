//! Helpers the CLI's integration tests share (each test file is its own crate and uses a
//! part of them, hence `dead_code` allowed).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub fn gallop() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gallop"))
}

/// Runs the binary under test with `args`.
pub fn output(args: &[&str]) -> Output {
    gallop()
        .args(args)
        .output()
        .expect("the gallop binary runs")
}

/// stdout then stderr.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Runs gallop, fails the test unless it succeeded; returns stdout and stderr.
pub fn ok(args: &[&str]) -> String {
    let o = output(args);
    assert!(o.status.success(), "gallop {args:?} failed:\n{}", text(&o));
    text(&o)
}

/// Runs gallop and checks its exit code (and that it did not panic); returns stdout and
/// stderr.
pub fn exits(code: i32, args: &[&str]) -> String {
    let o = output(args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(code), "gallop {args:?}:\n{t}");
    assert!(!t.contains("panicked"), "gallop {args:?} panicked:\n{t}");
    t
}

/// Runs gallop, which must fail (without a panic) saying `needle`; returns what it said.
pub fn fails(args: &[&str], needle: &str) -> String {
    let o = output(args);
    let t = text(&o);
    assert!(!o.status.success(), "gallop {args:?} should fail:\n{t}");
    assert!(!t.contains("panicked"), "gallop {args:?} panicked:\n{t}");
    assert!(
        t.contains(needle),
        "gallop {args:?}: expected `{needle}` in:\n{t}"
    );
    t
}

/// A JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Runs `cmd` and fails the test with its stderr unless it succeeded.
pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `gallop simulate --preset PRESET --frames N --no-masks EXTRA... --out OUT`.
pub fn simulate(preset: &str, frames: usize, extra: &[&str], out: &Path) {
    run_ok(
        gallop()
            .args([
                "simulate",
                "--preset",
                preset,
                "--frames",
                &frames.to_string(),
            ])
            .arg("--no-masks")
            .args(extra)
            .arg("--out")
            .arg(out),
    );
}

/// A command line the terminal shows (`gallop CMD ... --out OUT ...`) with OUT made `out`,
/// without the leading `gallop`.
pub fn with_out(line: &[String], out: &Path) -> Vec<String> {
    line[1..]
        .iter()
        .map(|a| {
            if a == "OUT" {
                out.display().to_string()
            } else {
                a.clone()
            }
        })
        .collect()
}

/// A fresh folder under the tests' temporary folder.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
