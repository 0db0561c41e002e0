//! Stage 4b of the paper's pipeline: the metric centrelines of stage 4a become galloping
//! parameters with honest 95 % intervals.
//!
//! The pipeline calls one function, [`measure`], with the clip's plain data
//! ([`gallop_geometry::ClipInput`]) and a [`MeasureConfig`] (which holds the geometry's
//! [`gallop_geometry::GeometryConfig`]). It
//!
//! 1. solves the geometry ([`gallop_geometry::ClipGeometry`]) and maps every centreline into
//!    its conductor's span plane;
//! 2. builds the displacement D(x, t) on a grid of span stations and a uniform time base,
//!    interpolating dropped frames and removing the static shape (`series`);
//! 3. finds the dominant frequency with a Hann-windowed FFT refined below the bin width, its
//!    harmonics and the spectrum (`spectrum`), and warns when the analysis rate is too low
//!    (Nyquist);
//! 4. scans every station with a sliding multi-cycle window for the peak-to-trough amplitude,
//!    giving the maximum, where and when, and the along-span profile (`amplitude`);
//! 5. finds the minimum inter-phase spacing of each pair, when and where (`spacing`);
//! 6. runs the augmented Dickey-Fuller test (AIC lag, MacKinnon p-values; checked against
//!    statsmodels) and, when the series is not stationary, the frequency per sub-window
//!    ([`adf`]);
//! 7. propagates the sensor noise model and the fit residuals by Monte Carlo into 95 %
//!    intervals, and reports the paper's first-order budget beside them ([`uncertainty`]).
//!
//! The result, [`Measurement`], is plain serialisable data. Nothing in it is NaN: a quantity
//! that cannot be measured is a [`Quantity::NotMeasurable`] with a reason code and
//! a sentence (too few cycles, conductor lost in most frames, no dominant peak, ...). Errors
//! that stop the whole clip (no range reading, range <= 0, pitch beyond ±89°, inconsistent
//! input) are a [`MeasureError`] naming the value at fault.
//!
//! The steps' modules (`series`, `spectrum`, `amplitude`, `spacing`, and `measure`, which
//! drives them) are private; the types their settings and results use are re-exported here.

pub mod adf;
mod amplitude;
mod measure;
mod model;
mod quality;
mod quantity;
mod result;
mod series;
mod spacing;
mod spectrum;
pub mod uncertainty;

pub use amplitude::AmplitudeOptions;
pub use measure::{measure, MeasureConfig, MeasureError, SettingError};
pub use quality::{Finding, Quality, Status, CONDUCTOR_VALUES, PAIR_VALUES};
pub use quantity::{NotMeasurable, Quantity, Reason};
pub use result::*;
pub use series::StaticShape;
pub use spectrum::Harmonic;
