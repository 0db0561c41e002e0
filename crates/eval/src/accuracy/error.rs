//! Why a seed of `gallop bench accuracy` could not be measured.

use gallop_geometry::Mapping;
use gallop_signal::MeasureError;
use gallop_sim::SimError;

/// Why a seed of a row could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum AccuracyError {
    /// The row's scene could not be composed.
    #[error(transparent)]
    Scene(#[from] SimError),
    /// The row's scene could not be simulated.
    #[error("row `{row}` seed {seed}")]
    Sim {
        /// The row.
        row: &'static str,
        /// The seed.
        seed: u64,
        /// Why.
        source: SimError,
    },
    /// A conductor (or the laser target) was not in view on frame 0.
    #[error("row `{row}`: conductors {conductors:?} are not in view on frame 0")]
    NotInView {
        /// The row.
        row: &'static str,
        /// The conductors out of view.
        conductors: Vec<usize>,
    },
    /// A mapping could not measure.
    #[error("row `{row}` seed {seed} mapping {mapping}")]
    Measure {
        /// The row.
        row: &'static str,
        /// The seed.
        seed: u64,
        /// The mapping.
        mapping: Mapping,
        /// Why.
        source: MeasureError,
    },
    /// A measured pair the truth has no spacing for.
    #[error("row `{row}`: the truth has no spacing for a measured pair")]
    NoSpacingTruth {
        /// The row.
        row: &'static str,
    },
}
