//! Temporary files and folders that SIGINT and SIGTERM remove before gallop exits.
//!
//! Every command writes into temporary folders (an output folder before it is renamed into
//! place, demo's simulated capture, a benchmark's work folder) and registers each here for as
//! long as it exists. On SIGINT or SIGTERM a thread of its own removes them and exits with
//! 128 + the signal (130, 143), as a shell reports a process killed by it. The lock it takes
//! is the one [`exclusive`] holds while a finished output is renamed into place, so a signal
//! lands either before the rename (the old output stays, the new one is removed) or after it
//! (the new output is complete), never halfway.

use signal_hook::consts::{SIGINT, SIGTERM};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// The registered temporary paths.
static TEMPS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Set by the signal handler itself (async-signal-safe), before the cleanup thread wakes.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

fn temps() -> MutexGuard<'static, Vec<PathBuf>> {
    // A panic while holding the lock leaves a list that is still valid.
    TEMPS.lock().unwrap_or_else(|p| p.into_inner())
}

/// Installs the SIGINT and SIGTERM handlers and their cleanup thread.
pub fn install() -> std::io::Result<()> {
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register(sig, &INTERRUPTED)?;
    }
    std::thread::Builder::new()
        .name("gallop-signals".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                // Held until the process is gone: no rename into place starts after this.
                let held = temps();
                for p in held.iter() {
                    remove(p);
                }
                std::process::exit(128 + sig);
            }
        })?;
    Ok(())
}

/// Whether SIGINT or SIGTERM arrived: the cleanup thread is then removing the temporary
/// files and will exit the process.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Called by `main` before it returns: after a signal, whatever the command returned (often
/// an error caused by the removal under its feet, or by a child such as ffmpeg that got the
/// same SIGINT) gives way to the cleanup thread's exit code.
pub fn wait_if_interrupted() {
    if interrupted() {
        // The cleanup thread exits the process; the timeout only guards against a handler
        // that never ran.
        std::thread::sleep(Duration::from_secs(30));
    }
}

/// Removes a file or a folder with all it holds. Other threads may still be writing into it
/// (the overlay writer, the simulator's render threads), so a folder is removed again until
/// it is gone.
pub fn remove(path: &Path) {
    for _ in 0..50 {
        match std::fs::symlink_metadata(path) {
            Err(_) => return,
            Ok(m) if m.is_dir() => {
                let _ = std::fs::remove_dir_all(path);
            }
            Ok(_) => {
                let _ = std::fs::remove_file(path);
            }
        }
        if std::fs::symlink_metadata(path).is_err() {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A registered temporary path; dropping it unregisters the path (it does not remove it).
#[derive(Debug)]
pub struct Registered {
    path: PathBuf,
}

impl Registered {
    /// The path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Registered {
    fn drop(&mut self) {
        let mut t = temps();
        if let Some(i) = t.iter().rposition(|p| *p == self.path) {
            t.remove(i);
        }
    }
}

/// Registers `path` for removal on SIGINT and SIGTERM, for the life of the returned guard.
pub fn register(path: &Path) -> Registered {
    temps().push(path.to_path_buf());
    Registered {
        path: path.to_path_buf(),
    }
}

/// Runs `f` (renames into place) where no signal's cleanup can interleave with it.
pub fn exclusive<R>(f: impl FnOnce() -> R) -> R {
    let _held = temps();
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registration_lasts_as_long_as_its_guard() {
        let a = Path::new("/nonexistent/gallop-cleanup-a");
        let g = register(a);
        assert!(temps().iter().any(|p| p == a));
        assert_eq!(g.path(), a);
        drop(g);
        assert!(!temps().iter().any(|p| p == a));
    }

    #[test]
    fn remove_takes_files_and_folders_and_ignores_missing_ones() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("f");
        std::fs::write(&f, "x").unwrap();
        let sub = d.path().join("sub/deeper");
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::write(sub.join("g"), "y").unwrap();
        remove(&f);
        remove(&d.path().join("sub"));
        remove(&d.path().join("missing"));
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    }
}
