//! The smooth model of a station's displacement: the fundamental and its harmonics with
//! slowly varying coefficients, fitted by least squares over the whole clip.
//!
//! `z(t) ≈ Σ_d P_d(τ) [c_d + Σ_h a_hd cos(h φ(t)) + b_hd sin(h φ(t))]`, with `P_d` Legendre
//! polynomials of the normalised time τ ∈ [-1, 1] (amplitude growth, slow changes of shape
//! and mean) and `φ(t) = 2π ∫ f(t) dt` the galloping phase (a drifting frequency included).
//!
//! It serves as the noise-free stand-in for the measured series: the Monte Carlo adds
//! resampled residuals to it, and the spacing minimum is searched on it. A global basis has
//! no edge effects (a low-pass FFT filter rings at the clip's ends), and it keeps only
//! `p / N` of white noise (about 0.1 for 28 coefficients over 250 samples) where a low-pass
//! band from 0 to the third harmonic keeps about 0.3.

use nalgebra::DMatrix;

/// A least-squares projector onto the model's basis for one time base.
#[derive(Debug, Clone)]
pub struct HarmonicModel {
    /// Basis, N x p.
    basis: DMatrix<f64>,
    /// `(A^T A)^-1 A^T`, p x N.
    pinv: DMatrix<f64>,
}

impl HarmonicModel {
    /// The model for phases `phase_rad[j]` at the samples, `harmonics` harmonics and
    /// polynomial degree `degree`. `None` when the basis is rank-deficient (too few samples).
    pub fn new(phase_rad: &[f64], harmonics: usize, degree: usize) -> Option<Self> {
        let n = phase_rad.len();
        let p = (2 * harmonics + 1) * (degree + 1);
        if n <= p + 2 {
            return None;
        }
        let mut a = DMatrix::<f64>::zeros(n, p);
        for (j, phi) in phase_rad.iter().enumerate() {
            let tau = if n > 1 {
                2.0 * j as f64 / (n - 1) as f64 - 1.0
            } else {
                0.0
            };
            let leg = legendre(tau, degree);
            let mut col = 0;
            for pd in &leg {
                a[(j, col)] = *pd;
                col += 1;
                for h in 1..=harmonics {
                    let (s, c) = (h as f64 * phi).sin_cos();
                    a[(j, col)] = pd * c;
                    a[(j, col + 1)] = pd * s;
                    col += 2;
                }
            }
        }
        let ata = a.transpose() * &a;
        let chol = ata.cholesky()?;
        let pinv = chol.solve(&a.transpose());
        Some(HarmonicModel { basis: a, pinv })
    }

    /// The fitted model of a series of the model's length.
    pub fn fit(&self, z: &[f64]) -> Vec<f64> {
        let coef = &self.pinv * nalgebra::DVector::from_column_slice(z);
        (&self.basis * coef).iter().copied().collect()
    }

    /// Number of coefficients.
    pub fn parameters(&self) -> usize {
        self.basis.ncols()
    }
}

/// `P_0..=P_degree` at `x` by the three-term recurrence.
pub(crate) fn legendre(x: f64, degree: usize) -> Vec<f64> {
    let mut p = Vec::with_capacity(degree + 1);
    p.push(1.0);
    if degree >= 1 {
        p.push(x);
    }
    for k in 2..=degree {
        let kf = k as f64;
        let v = ((2.0 * kf - 1.0) * x * p[k - 1] - (kf - 1.0) * p[k - 2]) / kf;
        p.push(v);
    }
    p
}

/// Phases `2π ∫ f dt` at samples `j / fs`, from a frequency given per time (trapezoid rule).
pub fn phases(n: usize, fs_hz: f64, frequency_at: &dyn Fn(f64) -> f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    let mut phi = 0.0;
    let mut prev = frequency_at(0.0);
    for j in 0..n {
        if j > 0 {
            let f = frequency_at(j as f64 / fs_hz);
            phi += std::f64::consts::TAU * 0.5 * (prev + f) / fs_hz;
            prev = f;
        }
        out.push(phi);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_growing_waveform_with_harmonics_exactly() {
        let fs = 12.5;
        let n = 250;
        let ph = phases(n, fs, &|_| 0.5);
        let z: Vec<f64> = (0..n)
            .map(|j| {
                let t = j as f64 / fs;
                (1.0 + 0.02 * t) * ph[j].sin() + 0.1 * (2.0 * ph[j] + 0.3).cos() + 0.05 * t
            })
            .collect();
        let m = HarmonicModel::new(&ph, 3, 3).unwrap();
        assert_eq!(m.parameters(), 28);
        let f = m.fit(&z);
        let err = z
            .iter()
            .zip(&f)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "{err}");
    }

    #[test]
    fn drifting_frequency_is_followed_through_the_phase() {
        let fs = 10.0;
        let n = 300;
        let f = |t: f64| 0.4 + 0.006 * t;
        let ph = phases(n, fs, &f);
        let z: Vec<f64> = ph.iter().map(|p| p.sin()).collect();
        let m = HarmonicModel::new(&ph, 1, 0).unwrap();
        let fit = m.fit(&z);
        let err = z
            .iter()
            .zip(&fit)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "{err}");
        // Without the drift in the phase a fixed-frequency model misses it badly.
        let fixed = phases(n, fs, &|_| 0.49);
        let m2 = HarmonicModel::new(&fixed, 1, 0).unwrap();
        let fit2 = m2.fit(&z);
        let err2 = z
            .iter()
            .zip(&fit2)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err2 > 0.5, "{err2}");
        assert!(HarmonicModel::new(&ph[..10], 3, 3).is_none());
    }
}
