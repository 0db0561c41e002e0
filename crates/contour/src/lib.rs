//! Stage 3: masks become fitted conductor centrelines (paper §3.5).
//!
//! A segmentation backend hands over a binary mask per conductor and frame; its edges carry
//! burrs, holes and stray blobs, and a few pixels of error there become centimetres of fake
//! galloping after mapping. [`fit_centreline`] turns a mask into a [`Centreline`]: 200 points
//! ordered along the image x axis, in distorted pixel coordinates (geometry undistorts them).
//! The paper's three-level scheme, "local grouping -> anomaly elimination -> global
//! optimisation", is followed step by step:
//!
//! 1. **clean-up**: connected components (8-connected, on column runs: `gallop_imgproc::columns`) smaller
//!    than a floor are dropped; gaps across the conductor are closed (holes, and the sky
//!    between the sub-conductors of a bundle, whose centreline is the bundle's centre);
//! 2. **skeleton points**: one point per column run, at the run's centre or, when the frame's
//!    luma is given, at the intensity-weighted centre of the conductor's cross-section
//!    ([`subpixel`]), which takes static jitter from ~0.3 px (mask quantisation) to a few
//!    hundredths;
//! 3. **local grouping**: K equal sub-intervals along u, each fitted with a low-order
//!    polynomial, points off their group's fit by more than z robust sigmas dropped;
//! 4. **Z-score rejection**: the groups' fit residual, curvature and offset from a robust
//!    global fit are Z-scored across groups; a group with |z| > threshold on any is removed;
//! 5. **global fit** of the remaining points ([`CurveModel`]: a penalised cubic spline by
//!    default, the paper's high-order polynomial as an option), a last point-level rejection
//!    against it, and 200 points resampled uniformly in u over the supported range.
//!
//! Z-scores are robust by default (median and 1.4826 x MAD instead of mean and standard
//! deviation): with K = 10 groups the classic score of a single outlier can never exceed
//! (K - 1)/sqrt(K) = 2.85, so the paper's |z| > 3 rule could not fire at all; the robust score
//! is not diluted by the outlier itself. [`ZScore::Classic`] keeps the paper's form for the
//! ablation.
//!
//! Every setting is in [`ContourConfig`], whose defaults are the paper's (K = 12 within its
//! 10-20, |z| > 3, quadratic local fits, 200 points).

//!
//! Modules: [`fit()`] and its variants run the scheme ([`fit_columns_with_prior`] is the entry
//! the core uses, with the occlusion stage's columns and prior); `subpixel` holds step 2's
//! cross-section centre. The curve models, mask columns and robust statistics are shared
//! thin-line primitives (`gallop-imgproc`).
#![deny(missing_docs)]

mod centreline;
mod config;
mod fit;
mod subpixel;

pub use centreline::{Centreline, ContourFailure};
pub use config::{ContourConfig, ZScore};
pub use fit::{fit, fit_centreline, fit_columns, fit_columns_with_prior};
pub use gallop_imgproc::columns::MaskColumns;
pub use gallop_imgproc::curve::{Curve, CurveModel};
pub use gallop_imgproc::InvalidSetting;
