//! `gallop bench accuracy`: pixels-to-metres accuracy, the paper's Table 5 and more.
//!
//! Every row is a simulator scene measured over many seeds with the simulator's *truth*
//! centrelines (so segmentation error is excluded), resampled to 200 points like the contour
//! stage's output, with optional Gaussian pixel noise, and the simulator's noisy sensor log
//! (laser 10 Hz σ 0.3 m, gimbal 0.3" with a mounting bias). Each scene has three phases so the
//! inter-phase spacing is measured too; the laser conductor and the phases' planes are the
//! simulated operator's ([`crate::Operator`]). For each seed the three mappings are run and
//! compared with `truth.json`'s definitions; the span-plane mapping (the default) also gives
//! 95 % intervals, whose coverage of the truth is counted ([`Stat`]). [`tables_text`] prints
//! the results with the targets and PASS/FAIL.
//!
//! Truth-only: no frame is rendered, so the bench takes a minute or two.

mod error;
mod rows;
mod seed;
mod stats;
mod text;

pub use error::AccuracyError;
pub use rows::{rows, Arrangement, Row, Settings};
pub use seed::SeedOutcome;
pub use stats::{RowStats, Stat};
pub use text::tables_text;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Measures every seed (1..=`settings.seeds`) of every row on `threads` worker threads and
/// gives each row's statistics, in row order; `progress(done, total)` hears of each finished
/// seed. The first seed that failed, in row and seed order, is the error.
pub fn run(
    settings: &Settings,
    rows: &[Row],
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<RowStats>, AccuracyError> {
    let jobs: Vec<(usize, u64)> = (0..rows.len())
        .flat_map(|r| (0..settings.seeds).map(move |s| (r, s + 1)))
        .collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<SeedOutcome, AccuracyError>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(r, seed)) = jobs.get(i) else { break };
                let out = seed::run_seed(&rows[r], seed, settings);
                results.lock().expect("no poisoned lock")[i] = Some(out);
                let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                progress(d, jobs.len());
            });
        }
    });
    let results: Vec<Result<SeedOutcome, AccuracyError>> = results
        .into_inner()
        .expect("no poisoned lock")
        .into_iter()
        .map(|r| r.expect("every job ran"))
        .collect::<Vec<_>>();
    let mut by_row: Vec<Vec<SeedOutcome>> = rows.iter().map(|_| Vec::new()).collect();
    for ((r, _), out) in jobs.iter().zip(results) {
        by_row[*r].push(out?);
    }
    Ok(rows
        .iter()
        .zip(&by_row)
        .map(|(row, outs)| stats::row_stats(row, outs.iter()))
        .collect())
}
