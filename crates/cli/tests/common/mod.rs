//! Helpers the CLI's integration tests share (each test file is its own crate and uses a
//! part of them, hence `dead_code` allowed).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub fn gallop() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gallop"))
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
