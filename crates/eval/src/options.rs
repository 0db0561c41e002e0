//! Settings of the evaluation itself (not of the runs it scores).

use serde::Serialize;

/// Settings of the evaluation itself.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalOptions {
    /// Mask matching tolerance, px (1: the tolerant IoU).
    pub tol_px: u32,
    /// Prompt-accuracy taps per conductor (0: skip the trial).
    pub prompt_taps: usize,
    /// Largest prompt-accuracy miss, px.
    pub prompt_max_miss_px: f64,
    /// A P_center this close to the truth is a hit, px.
    pub prompt_within_px: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            tol_px: 1,
            prompt_taps: 50,
            prompt_max_miss_px: 20.0,
            prompt_within_px: 5.0,
        }
    }
}
