//! The terminal output of every subcommand: [`outln!`] and [`out!`] for standard output,
//! [`errln!`] and [`err!`] for standard error, in place of `println!` and friends (clippy.toml forbids those
//! in this crate).
//!
//! `println!` panics when standard output is a closed pipe (`gallop measure ... | head -1`),
//! which would end a run before its report is written, or leave its temporary folder behind.
//! Here a failed write is remembered and later writes are skipped: the run still finishes its
//! files. A closed pipe then ends the command quietly (the reader went away on purpose); any
//! other failure (a full disk behind `> file`) is reported by [`check_stdout`] at the end.

use std::fmt;
use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// Set once a write to standard output failed; later writes are skipped.
static STDOUT_LOST: AtomicBool = AtomicBool::new(false);
/// The first failure, for [`check_stdout`].
static STDOUT_ERROR: Mutex<Option<io::Error>> = Mutex::new(None);

/// Writes `args` (and a newline) to standard output, never panicking. Used by [`outln!`] and
/// [`out!`].
pub fn stdout(args: fmt::Arguments<'_>, newline: bool) {
    if STDOUT_LOST.load(Ordering::Relaxed) {
        return;
    }
    let mut lock = io::stdout().lock();
    let written = lock.write_fmt(args).and_then(|()| {
        if newline {
            lock.write_all(b"\n")
        } else {
            Ok(())
        }
    });
    if let Err(e) = written {
        lost(e);
    }
}

/// Flushes standard output (the last `out!` without a newline), never panicking.
pub fn flush_stdout() {
    if !STDOUT_LOST.load(Ordering::Relaxed) {
        if let Err(e) = io::stdout().lock().flush() {
            lost(e);
        }
    }
}

fn lost(e: io::Error) {
    STDOUT_LOST.store(true, Ordering::Relaxed);
    let mut first = STDOUT_ERROR.lock().unwrap_or_else(|p| p.into_inner());
    first.get_or_insert(e);
}

/// Writes `args` and a newline to standard error, never panicking: when even standard error
/// is gone there is nowhere left to say so, and the files on disk are what matters.
pub fn stderr(args: fmt::Arguments<'_>, newline: bool) {
    let mut lock = io::stderr().lock();
    let _ = lock.write_fmt(args).and_then(|()| {
        if newline {
            lock.write_all(b"\n")
        } else {
            Ok(())
        }
    });
}

/// At the end of a command: `Err` when standard output failed for another reason than a
/// closed pipe (what was printed is incomplete and the user should hear of it).
pub fn check_stdout() -> Result<(), io::Error> {
    flush_stdout();
    let mut first = STDOUT_ERROR.lock().unwrap_or_else(|p| p.into_inner());
    match first.take() {
        Some(e) if e.kind() != io::ErrorKind::BrokenPipe => Err(e),
        _ => Ok(()),
    }
}

/// `println!` that never panics (see the [module](crate::out) documentation).
macro_rules! outln {
    () => {
        $crate::out::stdout(format_args!(""), true)
    };
    ($($arg:tt)*) => {
        $crate::out::stdout(format_args!($($arg)*), true)
    };
}

/// `print!` that never panics (see the [module](crate::out) documentation).
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::out::stdout(format_args!($($arg)*), false)
    };
}

/// `eprintln!` that never panics (see the [module](crate::out) documentation).
macro_rules! errln {
    () => {
        $crate::out::stderr(format_args!(""), true)
    };
    ($($arg:tt)*) => {
        $crate::out::stderr(format_args!($($arg)*), true)
    };
}

/// `eprint!` that never panics (see the [module](crate::out) documentation).
macro_rules! err {
    ($($arg:tt)*) => {
        $crate::out::stderr(format_args!($($arg)*), false)
    };
}
