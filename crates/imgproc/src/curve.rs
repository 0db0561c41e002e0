//! Smooth curves `v = f(u)` fitted by (robust) least squares.
//!
//! Conductors in gallop's images run across the frame (the camera looks at the span from the
//! side, with at most +-45 deg of yaw), so a centreline is a function of the image column `u`.
//! Two models are offered:
//! - [`CurveModel::Polynomial`]: the paper's "global high-order polynomial" (§3.5 step 4), in a
//!   Chebyshev basis on the normalised column so that orders up to ~10 stay well conditioned;
//! - [`CurveModel::Spline`]: a penalised uniform cubic B-spline (P-spline, Eilers & Marx 1996).
//!   A galloping conductor in two or three loops seen in perspective needs a polynomial of order
//!   ten or more to be followed to a tenth of a pixel, and such a polynomial swings wildly across
//!   an occluded gap; the P-spline follows the loops locally and bridges gaps with the smoothest
//!   (minimum second difference) curve. It is the default.
//!
//! Both reduce to a small weighted linear least-squares problem solved through its normal
//! equations (a few hundred to a few thousand samples, at most ~40 unknowns), so a fit costs
//! tens of microseconds — cheap enough to run several robust iterations per conductor per frame.

use crate::stats::robust_sigma;
use nalgebra::{DMatrix, DVector};

/// Which smooth curve family to fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CurveModel {
    /// A polynomial of the given order (degree) in `u`.
    Polynomial {
        /// Degree; 1 = straight line.
        order: usize,
    },
    /// A uniform cubic B-spline with `intervals` equal knot intervals and a second-difference
    /// penalty `smoothing` (relative to the data weight, so it does not depend on the number of
    /// samples; 1e-3 bridges gaps without flattening the curve).
    Spline {
        /// Number of knot intervals over the fitted range.
        intervals: usize,
        /// Relative weight of the roughness penalty.
        smoothing: f64,
    },
}

impl CurveModel {
    /// Number of unknown coefficients.
    pub fn n_coeffs(&self) -> usize {
        match *self {
            CurveModel::Polynomial { order } => order + 1,
            CurveModel::Spline { intervals, .. } => intervals.max(1) + 3,
        }
    }

    /// The fewest samples the model needs for a determined fit without the penalty.
    pub fn min_samples(&self) -> usize {
        match *self {
            CurveModel::Polynomial { order } => order + 2,
            // The penalty makes the spline solvable with few samples; require a handful so the
            // curve is supported by data at all.
            CurveModel::Spline { .. } => 6,
        }
    }

    /// Weighted least-squares fit of `v = f(u)` over the column range `range_u` (the curve is
    /// parameterised on that range and extrapolated beyond it). Returns `None` when there are too
    /// few samples with positive weight, the range is empty, or the system is singular.
    pub fn fit(&self, u: &[f64], v: &[f64], w: &[f64], range_u: [f64; 2]) -> Option<Curve> {
        debug_assert_eq!(u.len(), v.len());
        debug_assert_eq!(u.len(), w.len());
        let design = Design::new(*self, u, range_u)?;
        let coeffs = design.solve(v, w, self.min_samples())?;
        Some(Curve {
            basis: design.basis,
            coeffs,
        })
    }

    /// Iteratively reweighted fit with Tukey's biweight: samples further than `z_threshold`
    /// robust standard deviations (1.4826 x MAD, at least `min_sigma_px`) from the curve get no
    /// weight. Stops after `iterations` reweightings or when the curve moves by less than a
    /// hundredth of a pixel. Returns the curve and the inlier flags of the last iteration.
    pub fn fit_robust(
        &self,
        u: &[f64],
        v: &[f64],
        range_u: [f64; 2],
        z_threshold: f64,
        min_sigma_px: f64,
        iterations: usize,
    ) -> Option<(Curve, Vec<bool>)> {
        let design = Design::new(*self, u, range_u)?;
        let n = u.len();
        let mut w = vec![1.0; n];
        let mut coeffs = design.solve(v, &w, self.min_samples())?;
        let mut resid = vec![0.0; n];
        let mut fitted = vec![0.0; n];
        design.eval_into(&coeffs, &mut fitted);
        for _ in 0..iterations {
            for i in 0..n {
                resid[i] = v[i] - fitted[i];
            }
            let sigma = robust_sigma(&resid).max(min_sigma_px);
            let c = z_threshold * sigma;
            for i in 0..n {
                let r = resid[i] / c;
                w[i] = if r.abs() < 1.0 {
                    let t = 1.0 - r * r;
                    t * t
                } else {
                    0.0
                };
            }
            let Some(next) = design.solve(v, &w, self.min_samples()) else {
                break;
            };
            coeffs = next;
            let mut moved: f64 = 0.0;
            for (i, f) in fitted.iter_mut().enumerate() {
                let nf = design.eval_at(i, &coeffs);
                moved = moved.max((nf - *f).abs());
                *f = nf;
            }
            if moved < 0.01 {
                break;
            }
        }
        for i in 0..n {
            resid[i] = v[i] - fitted[i];
        }
        let sigma = robust_sigma(&resid).max(min_sigma_px);
        let inliers = resid
            .iter()
            .map(|r| r.abs() <= z_threshold * sigma)
            .collect();
        Some((
            Curve {
                basis: design.basis,
                coeffs,
            },
            inliers,
        ))
    }
}

/// The basis rows of a set of samples, computed once and reused by every iteration of a
/// robust fit (the rows do not change, only the weights).
struct Design {
    basis: Basis,
    /// Row width (4 for a spline, order + 1 for a polynomial).
    stride: usize,
    /// First coefficient of each sample's row.
    start: Vec<u32>,
    /// Row values, `stride` per sample.
    vals: Vec<f64>,
}

impl Design {
    fn new(model: CurveModel, u: &[f64], range_u: [f64; 2]) -> Option<Self> {
        let [u_min, u_max] = range_u;
        if u_max - u_min <= 1e-9 || u_max.is_nan() || u_min.is_nan() {
            return None;
        }
        let basis = Basis::new(model, u_min, u_max);
        let stride = match model {
            CurveModel::Polynomial { order } => order + 1,
            CurveModel::Spline { .. } => 4,
        };
        if basis.n() > MAX_COEFFS {
            return None;
        }
        let mut start = Vec::with_capacity(u.len());
        let mut vals = Vec::with_capacity(u.len() * stride);
        let mut row = [0.0f64; MAX_COEFFS];
        for &x in u {
            let (s, len) = basis.row(x, &mut row);
            start.push(s as u32);
            vals.extend_from_slice(&row[..len]);
        }
        Some(Design {
            basis,
            stride,
            start,
            vals,
        })
    }

    #[inline]
    fn eval_at(&self, i: usize, coeffs: &[f64]) -> f64 {
        let s = self.start[i] as usize;
        let r = &self.vals[i * self.stride..(i + 1) * self.stride];
        r.iter()
            .zip(&coeffs[s..s + self.stride])
            .map(|(a, b)| a * b)
            .sum()
    }

    fn eval_into(&self, coeffs: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.eval_at(i, coeffs);
        }
    }

    /// Weighted normal equations (plus the spline's roughness penalty), solved by Cholesky.
    fn solve(&self, v: &[f64], w: &[f64], min_samples: usize) -> Option<Vec<f64>> {
        let used = w.iter().filter(|&&x| x > 0.0).count();
        if used < min_samples {
            return None;
        }
        let m = self.basis.n();
        let k = self.stride;
        // Flat row-major buffer; each sample adds the upper triangle of its outer product.
        let mut ata = vec![0.0f64; m * m];
        let mut atb = vec![0.0f64; m];
        let mut w_sum = 0.0;
        for (i, (&wi, &vi)) in w.iter().zip(v).enumerate() {
            if wi <= 0.0 {
                continue;
            }
            w_sum += wi;
            let start = self.start[i] as usize;
            let row = &self.vals[i * k..(i + 1) * k];
            for a in 0..k {
                let ra = row[a] * wi;
                atb[start + a] += ra * vi;
                let base = (start + a) * m + start;
                for b in a..k {
                    ata[base + b] += ra * row[b];
                }
            }
        }
        for a in 0..m {
            for b in 0..a {
                ata[a * m + b] = ata[b * m + a];
            }
        }
        if let CurveModel::Spline { smoothing, .. } = self.basis.model {
            // Second-difference penalty D'D, scaled to the data weight per coefficient.
            let lambda = smoothing.max(0.0) * w_sum / m as f64;
            let d = [1.0, -2.0, 1.0];
            for c in 0..m.saturating_sub(2) {
                for a in 0..3 {
                    for b in 0..3 {
                        ata[(c + a) * m + c + b] += lambda * d[a] * d[b];
                    }
                }
            }
        }
        // A whisper of ridge keeps the system positive definite when a spline interval has no
        // data and the smoothing is zero; it is far below any data term.
        let ridge = 1e-9 * (w_sum / m as f64).max(1e-12);
        for a in 0..m {
            ata[a * m + a] += ridge;
        }
        let chol = DMatrix::from_row_slice(m, m, &ata).cholesky()?;
        let c = chol.solve(&DVector::from_vec(atb));
        if c.iter().any(|x| !x.is_finite()) {
            return None;
        }
        Some(c.iter().copied().collect())
    }
}

/// A fitted curve `v = f(u)`.
#[derive(Debug, Clone)]
pub struct Curve {
    basis: Basis,
    coeffs: Vec<f64>,
}

impl Curve {
    /// The curve at column `u` (continued along the end tangent outside the fitted range).
    #[inline]
    pub fn eval(&self, u: f64) -> f64 {
        self.eval_deriv(u, 0)
    }

    /// The slope `dv/du` at column `u`.
    #[inline]
    pub fn slope(&self, u: f64) -> f64 {
        self.eval_deriv(u, 1)
    }

    /// The second derivative `d2v/du2` at column `u`.
    #[inline]
    pub fn second_derivative(&self, u: f64) -> f64 {
        self.eval_deriv(u, 2)
    }

    fn eval_deriv(&self, u: f64, deriv: usize) -> f64 {
        // Beyond the fitted range the curve continues straight along its end tangent: a
        // cubic or a high-order polynomial extrapolated far swings away, and predictions
        // beyond a conductor's seen extent (where it is being re-found) need to stay sane.
        let (a, b) = (self.basis.u_min, self.basis.u_max);
        if u < a || u > b {
            let e = if u < a { a } else { b };
            return match deriv {
                0 => self.eval_inner(e, 0) + self.eval_inner(e, 1) * (u - e),
                1 => self.eval_inner(e, 1),
                _ => 0.0,
            };
        }
        self.eval_inner(u, deriv)
    }

    fn eval_inner(&self, u: f64, deriv: usize) -> f64 {
        let mut row = [0.0; MAX_COEFFS];
        let (start, len) = self.basis.deriv_row(u, deriv, &mut row);
        let c = &self.coeffs[start..start + len];
        row[..len].iter().zip(c).map(|(a, b)| a * b).sum()
    }

    /// The signed curvature `v'' / (1 + v'^2)^(3/2)` at `u`, in 1/px.
    pub fn curvature(&self, u: f64) -> f64 {
        let s = self.slope(u);
        self.second_derivative(u) / (1.0 + s * s).powf(1.5)
    }

    /// The column range the curve was parameterised on.
    pub fn range_u(&self) -> [f64; 2] {
        [self.basis.u_min, self.basis.u_max]
    }
}

/// The most coefficients a model may have (polynomial order 20, spline 60 intervals).
pub const MAX_COEFFS: usize = 64;

#[derive(Debug, Clone)]
struct Basis {
    model: CurveModel,
    u_min: f64,
    u_max: f64,
}

impl Basis {
    fn new(model: CurveModel, u_min: f64, u_max: f64) -> Self {
        Basis {
            model,
            u_min,
            u_max,
        }
    }

    fn n(&self) -> usize {
        self.model.n_coeffs()
    }

    /// Normalised parameter: t in [-1, 1] over the range (polynomial).
    fn t_poly(&self, u: f64) -> f64 {
        2.0 * (u - self.u_min) / (self.u_max - self.u_min) - 1.0
    }

    /// Spline interval index and local parameter in [0, 1] (beyond the ends: extrapolated).
    fn spline_local(&self, u: f64, intervals: usize) -> (usize, f64, f64) {
        let h = (self.u_max - self.u_min) / intervals as f64;
        let x = (u - self.u_min) / h;
        let j = (x.floor().max(0.0) as usize).min(intervals - 1);
        (j, x - j as f64, h)
    }

    /// Basis values at `u`: writes the non-zero entries into `out` and returns where they start
    /// in the coefficient vector and how many there are.
    fn row(&self, u: f64, out: &mut [f64]) -> (usize, usize) {
        self.deriv_row(u, 0, out)
    }

    fn deriv_row(&self, u: f64, deriv: usize, out: &mut [f64]) -> (usize, usize) {
        match self.model {
            CurveModel::Polynomial { order } => {
                let t = self.t_poly(u);
                let dt_du = 2.0 / (self.u_max - self.u_min);
                chebyshev(t, order, deriv, out);
                let scale = dt_du.powi(deriv as i32);
                for v in out.iter_mut().take(order + 1) {
                    *v *= scale;
                }
                (0, order + 1)
            }
            CurveModel::Spline { intervals, .. } => {
                let intervals = intervals.max(1);
                let (j, t, h) = self.spline_local(u, intervals);
                let (t2, t3) = (t * t, t * t * t);
                let vals = match deriv {
                    0 => [
                        (1.0 - t).powi(3) / 6.0,
                        (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
                        (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
                        t3 / 6.0,
                    ],
                    1 => [
                        -(1.0 - t).powi(2) / 2.0 / h,
                        (3.0 * t2 - 4.0 * t) / 2.0 / h,
                        (-3.0 * t2 + 2.0 * t + 1.0) / 2.0 / h,
                        t2 / 2.0 / h,
                    ],
                    _ => [
                        (1.0 - t) / (h * h),
                        (3.0 * t - 2.0) / (h * h),
                        (-3.0 * t + 1.0) / (h * h),
                        t / (h * h),
                    ],
                };
                out[..4].copy_from_slice(&vals);
                (j, 4)
            }
        }
    }
}

/// Chebyshev polynomials T_0..T_order at t (deriv 0), or their first / second derivatives.
fn chebyshev(t: f64, order: usize, deriv: usize, out: &mut [f64]) {
    // T_k and its derivatives by the three-term recurrence T_{k+1} = 2t T_k - T_{k-1},
    // differentiated: T'_{k+1} = 2 T_k + 2t T'_k - T'_{k-1}, T''_{k+1} = 4 T'_k + 2t T''_k - T''_{k-1}.
    let n = order + 1;
    let (mut t0, mut t1) = (1.0, t);
    let (mut d0, mut d1) = (0.0, 1.0);
    let (mut s0, mut s1) = (0.0, 0.0);
    for (k, slot) in out.iter_mut().enumerate().take(n) {
        let val = match k {
            0 => [1.0, 0.0, 0.0],
            1 => [t, 1.0, 0.0],
            _ => {
                let t2 = 2.0 * t * t1 - t0;
                let d2 = 2.0 * t1 + 2.0 * t * d1 - d0;
                let s2 = 4.0 * d1 + 2.0 * t * s1 - s0;
                t0 = t1;
                t1 = t2;
                d0 = d1;
                d1 = d2;
                s0 = s1;
                s1 = s2;
                [t2, d2, s2]
            }
        };
        *slot = val[deriv.min(2)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(f: impl Fn(f64) -> f64, n: usize) -> (Vec<f64>, Vec<f64>) {
        let u: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let v = u.iter().map(|&x| f(x)).collect();
        (u, v)
    }

    #[test]
    fn polynomial_reproduces_a_cubic_and_its_derivatives() {
        let f = |x: f64| 300.0 + 0.1 * x - 2e-4 * x * x + 1e-7 * x * x * x;
        let (u, v) = samples(f, 1000);
        let w = vec![1.0; u.len()];
        let c = CurveModel::Polynomial { order: 3 }
            .fit(&u, &v, &w, [0.0, 999.0])
            .unwrap();
        for x in [0.0, 123.4, 500.0, 999.0] {
            assert!((c.eval(x) - f(x)).abs() < 1e-6, "value at {x}");
            let slope = 0.1 - 4e-4 * x + 3e-7 * x * x;
            assert!((c.slope(x) - slope).abs() < 1e-8, "slope at {x}");
            let second = -4e-4 + 6e-7 * x;
            assert!((c.second_derivative(x) - second).abs() < 1e-9);
        }
    }

    #[test]
    fn spline_follows_three_loops_to_a_tenth_of_a_pixel() {
        // A three-loop galloping shape of 40 px on a sag parabola across 1280 columns.
        let f = |x: f64| {
            let s = x / 1279.0;
            400.0 + 80.0 * s * (1.0 - s) + 20.0 * (3.0 * std::f64::consts::PI * s).sin()
        };
        let (u, v) = samples(f, 1280);
        let w = vec![1.0; u.len()];
        let model = CurveModel::Spline {
            intervals: 12,
            smoothing: 1e-3,
        };
        let c = model.fit(&u, &v, &w, [0.0, 1279.0]).unwrap();
        let worst = u
            .iter()
            .map(|&x| (c.eval(x) - f(x)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.1, "worst spline error {worst} px");
        // The same order-6 polynomial cannot: that is why the spline is the default.
        let p = CurveModel::Polynomial { order: 6 }
            .fit(&u, &v, &w, [0.0, 1279.0])
            .unwrap();
        let worst_p = u
            .iter()
            .map(|&x| (p.eval(x) - f(x)).abs())
            .fold(0.0, f64::max);
        assert!(worst_p > 5.0 * worst, "poly {worst_p} vs spline {worst}");
    }

    #[test]
    fn spline_bridges_a_gap_smoothly() {
        let f = |x: f64| 200.0 + 0.05 * x + 1e-4 * (x - 640.0).powi(2);
        let (u, v) = samples(f, 1280);
        // A third of the columns occluded, as an occluder would.
        let w: Vec<f64> = u
            .iter()
            .map(|&x| {
                if (400.0..800.0).contains(&x) {
                    0.0
                } else {
                    1.0
                }
            })
            .collect();
        let model = CurveModel::Spline {
            intervals: 12,
            smoothing: 1e-3,
        };
        let c = model.fit(&u, &v, &w, [0.0, 1279.0]).unwrap();
        let worst = (400..800)
            .map(|x| (c.eval(x as f64) - f(x as f64)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1.0, "bridge error {worst} px");
    }

    #[test]
    fn robust_fit_ignores_an_attached_branch() {
        let f = |x: f64| 300.0 + 0.02 * x;
        let (u, mut v) = samples(f, 600);
        for (i, vi) in v.iter_mut().enumerate().skip(200).take(60) {
            *vi += 15.0 + 0.3 * (i - 200) as f64; // a branch leaving the conductor
        }
        let model = CurveModel::Spline {
            intervals: 10,
            smoothing: 1e-3,
        };
        let (c, inl) = model
            .fit_robust(&u, &v, [0.0, 599.0], 3.0, 0.1, 10)
            .unwrap();
        assert!((c.eval(230.0) - f(230.0)).abs() < 0.2);
        assert!(!inl[230] && inl[100]);
    }

    #[test]
    fn too_few_samples_or_empty_range_give_none() {
        let model = CurveModel::Polynomial { order: 3 };
        assert!(model
            .fit(&[1.0, 2.0], &[1.0, 2.0], &[1.0, 1.0], [0.0, 3.0])
            .is_none());
        assert!(model
            .fit(&[1.0; 10], &[1.0; 10], &[1.0; 10], [1.0, 1.0])
            .is_none());
    }
}
