//! The augmented Dickey-Fuller unit-root test (paper §3.6.3: segments with p > 0.05 are
//! split into sub-windows), as statsmodels' `adfuller(x, regression="c", autolag="AIC")`
//! computes it, so the two can be checked against each other (`tools/adf-reference/`).
//!
//! - Regression: `Δx_t = α + γ x_{t-1} + Σ_{i=1..p} φ_i Δx_{t-i} + e_t`; the statistic is the
//!   t-ratio of γ.
//! - Lag p by AIC over `0..=maxlag`, all candidates fitted on the same rows (those the largest
//!   lag leaves), `maxlag = ceil(12 (n/100)^{1/4})` capped at `n/2 - 2` (Schwert's rule, as
//!   statsmodels); the chosen lag is then refitted on every row it allows.
//! - p-value: MacKinnon (1994) response surface; critical values: MacKinnon (2010).
//!
//! The coefficient tables are MacKinnon's published values as statsmodels
//! (`statsmodels/tsa/adfvalues.py`, BSD-3-Clause) holds them, for the constant-only case.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use statrs::function::erf::erfc;

/// The outcome of the test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdfResult {
    /// The ADF statistic (t-ratio of the lagged level).
    pub statistic: f64,
    /// MacKinnon's approximate p-value.
    pub p_value: f64,
    /// Lags of the differenced series in the regression (chosen by AIC).
    pub used_lag: usize,
    /// Observations in the final regression.
    pub nobs: usize,
    /// Critical values at 1 %, 5 % and 10 %.
    pub critical_values: [f64; 3],
    /// AIC of the chosen lag (in the common-sample comparison).
    pub aic: f64,
}

/// Why the test cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdfError {
    /// The series is constant.
    #[error("the series is constant")]
    Constant,
    /// Too few samples for the regression.
    #[error("{0} samples are too few for the ADF regression")]
    TooShort(usize),
    /// A value is not finite.
    #[error("sample {0} is not finite")]
    NotFinite(usize),
}

/// Runs the test with a constant (statsmodels `regression="c"`) and AIC lag selection.
pub fn adfuller(x: &[f64]) -> Result<AdfResult, AdfError> {
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(AdfError::NotFinite(i));
    }
    let n = x.len();
    let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = x.iter().copied().fold(f64::INFINITY, f64::min);
    if n > 0 && max == min {
        return Err(AdfError::Constant);
    }
    let ntrend = 1usize;
    let schwert = (12.0 * (n as f64 / 100.0).powf(0.25)).ceil() as i64;
    let cap = (n / 2) as i64 - ntrend as i64 - 1;
    let maxlag = schwert.min(cap);
    if maxlag < 0 || n < 4 {
        return Err(AdfError::TooShort(n));
    }
    let maxlag = maxlag as usize;
    let dx: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();

    // Lag selection on the common sample.
    let mut best: Option<(f64, usize)> = None;
    for lag in 0..=maxlag {
        let Some(fit) = regress(x, &dx, lag, maxlag) else {
            continue;
        };
        let k = lag + 2;
        let aic = -2.0 * fit.llf + 2.0 * k as f64;
        // statsmodels takes min over (aic, column count): ties go to the shorter lag.
        if best.is_none_or(|(b, _)| aic < b) {
            best = Some((aic, lag));
        }
    }
    let (aic, lag) = best.ok_or(AdfError::TooShort(n))?;
    let fit = regress(x, &dx, lag, lag).ok_or(AdfError::TooShort(n))?;
    let nobs = fit.nobs;
    Ok(AdfResult {
        statistic: fit.t_level,
        p_value: mackinnon_p(fit.t_level),
        used_lag: lag,
        nobs,
        critical_values: mackinnon_crit(nobs),
        aic,
    })
}

struct Fit {
    t_level: f64,
    llf: f64,
    nobs: usize,
}

/// OLS of `Δx_t` on `[1, x_{t-1}, Δx_{t-1..t-lag}]` over the rows `t` that `start_lag` lags
/// allow (so different lags can share a sample).
fn regress(x: &[f64], dx: &[f64], lag: usize, start_lag: usize) -> Option<Fit> {
    let rows = dx.len().checked_sub(start_lag)?;
    let k = lag + 2;
    if rows <= k {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(rows, k);
    let mut y = DVector::<f64>::zeros(rows);
    for r in 0..rows {
        let i = start_lag + r; // index into dx: Δx_i = x[i+1] - x[i]
        y[r] = dx[i];
        a[(r, 0)] = 1.0;
        a[(r, 1)] = x[i];
        for l in 1..=lag {
            a[(r, 1 + l)] = dx[i - l];
        }
    }
    // QR keeps the near-collinear lag columns of a smooth series well conditioned.
    let qr = a.clone().qr();
    let r = qr.r();
    let qty = qr.q().transpose() * &y;
    let beta = r.solve_upper_triangular(&qty)?;
    let resid = &y - &a * &beta;
    let ssr = resid.norm_squared();
    let nf = rows as f64;
    let sigma2 = ssr / (nf - k as f64);
    // Var(beta) = sigma^2 (R^T R)^-1; only the level's entry is needed.
    let r_inv = r.try_inverse()?;
    let var_level = sigma2 * r_inv.row(1).norm_squared();
    if var_level.is_nan() || var_level <= 0.0 || !var_level.is_finite() {
        return None;
    }
    let llf = -nf / 2.0 * ((2.0 * std::f64::consts::PI).ln() + (ssr / nf).ln() + 1.0);
    Some(Fit {
        t_level: beta[1] / var_level.sqrt(),
        llf,
        nobs: rows,
    })
}

/// Standard normal CDF.
fn norm_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

/// MacKinnon (1994) approximate p-value of an ADF t-statistic, constant-only regression,
/// one I(1) series.
pub fn mackinnon_p(stat: f64) -> f64 {
    const TAU_MAX: f64 = 2.74;
    const TAU_MIN: f64 = -18.83;
    const TAU_STAR: f64 = -1.61;
    const SMALL: [f64; 3] = [2.1659, 1.4412, 3.8269e-2];
    const LARGE: [f64; 4] = [1.7339, 9.3202e-1, -1.2745e-1, -1.0368e-2];
    if stat > TAU_MAX {
        return 1.0;
    }
    if stat < TAU_MIN {
        return 0.0;
    }
    let poly = |c: &[f64]| c.iter().rev().fold(0.0, |acc, ci| acc * stat + ci);
    if stat <= TAU_STAR {
        norm_cdf(poly(&SMALL))
    } else {
        norm_cdf(poly(&LARGE))
    }
}

/// MacKinnon (2010) critical values at 1 %, 5 %, 10 % for `nobs` observations.
pub fn mackinnon_crit(nobs: usize) -> [f64; 3] {
    const C: [[f64; 4]; 3] = [
        [-3.43035, -6.5393, -16.786, -79.433],
        [-2.86154, -2.8903, -4.234, -40.040],
        [-2.56677, -1.5384, -2.809, 0.0],
    ];
    let u = 1.0 / nobs as f64;
    let mut out = [0.0; 3];
    for (o, c) in out.iter_mut().zip(C) {
        *o = c[0] + u * (c[1] + u * (c[2] + u * c[3]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn p_value_table_matches_known_points() {
        // Known values of statsmodels' mackinnonp (regression "c").
        assert!(
            (mackinnon_p(-2.86) - 0.0501).abs() < 0.002,
            "{}",
            mackinnon_p(-2.86)
        );
        assert!((mackinnon_p(-3.43) - 0.0100).abs() < 0.001);
        assert_eq!(mackinnon_p(3.0), 1.0);
        assert_eq!(mackinnon_p(-25.0), 0.0);
        // Monotone and continuous at the switch point.
        let a = mackinnon_p(TAU_STAR_TEST - 1e-9);
        let b = mackinnon_p(TAU_STAR_TEST + 1e-9);
        assert!((a - b).abs() < 0.01, "{a} {b}");
        let crit = mackinnon_crit(500);
        assert!((crit[1] - (-2.8673)).abs() < 1e-3, "{crit:?}");
    }
    const TAU_STAR_TEST: f64 = -1.61;

    #[test]
    fn random_walk_has_a_unit_root_and_white_noise_does_not() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut walk = vec![0.0f64];
        let mut noise = Vec::new();
        for _ in 0..499 {
            let e: f64 = StandardNormal.sample(&mut rng);
            walk.push(walk.last().unwrap() + e);
            noise.push(e);
        }
        noise.push(0.0);
        let w = adfuller(&walk).unwrap();
        assert!(w.p_value > 0.05, "random walk p = {}", w.p_value);
        let n = adfuller(&noise).unwrap();
        assert!(n.p_value < 0.001, "white noise p = {}", n.p_value);
        assert!(n.statistic < n.critical_values[0]);
    }

    #[test]
    fn bad_series_are_refused() {
        assert_eq!(adfuller(&[1.0; 50]), Err(AdfError::Constant));
        assert!(matches!(
            adfuller(&[1.0, 2.0, 1.5]),
            Err(AdfError::TooShort(3))
        ));
        assert_eq!(adfuller(&[1.0, f64::NAN, 2.0]), Err(AdfError::NotFinite(1)));
    }
}
