//! Tripod shake: wind rocks the tripod, turning the camera by a small, smooth random rotation
//! that shows as whole-image motion. The gimbal encoders turn with their base and do not see
//! it, so the reported angles do not include it.
//!
//! Modelled as a sum of sinusoids per axis with random frequencies up to the bandwidth and
//! random phases (a band-limited random process that can be evaluated at any time, so any
//! frame can be rendered on its own).

use crate::rng;
use crate::scene::ShakeSpec;
use nalgebra::{Rotation3, Vector3};
use rand::Rng;
use std::f64::consts::TAU;

const TERMS: usize = 6;

/// A tripod-shake process.
#[derive(Debug, Clone, PartialEq)]
pub struct Shake {
    /// Per camera axis (x = tilt, y = pan, z = roll): (amplitude rad, frequency Hz, phase rad).
    terms: [[(f64, f64, f64); TERMS]; 3],
}

impl Shake {
    /// The shake of a scene with `seed`.
    pub fn new(spec: &ShakeSpec, seed: u64) -> Self {
        let mut r = rng::stream(seed, "shake");
        let mut terms = [[(0.0, 0.0, 0.0); TERMS]; 3];
        for (axis, row) in terms.iter_mut().enumerate() {
            let rms = spec.rms_deg.to_radians() * if axis == 2 { 1.0 / 3.0 } else { 1.0 };
            let mut weights = [0.0; TERMS];
            for (k, term) in row.iter_mut().enumerate() {
                // Spread the frequencies over the band, lower ones stronger (wind gusts).
                let lo = spec.bandwidth_hz * k as f64 / TERMS as f64;
                let f = (lo + r.random::<f64>() * spec.bandwidth_hz / TERMS as f64).max(0.05);
                weights[k] = 1.0 / (1.0 + f);
                *term = (0.0, f, r.random::<f64>() * TAU);
            }
            // RMS of a sum of sinusoids = sqrt(sum a^2 / 2).
            let norm = (weights.iter().map(|w| w * w).sum::<f64>() / 2.0).sqrt();
            for (term, w) in row.iter_mut().zip(weights) {
                term.0 = if norm > 0.0 { rms * w / norm } else { 0.0 };
            }
        }
        Shake { terms }
    }

    /// The small rotation angles about the camera's x, y, z axes at `t_s`, radians.
    pub fn angles_rad(&self, t_s: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for (axis, row) in self.terms.iter().enumerate() {
            v[axis] = row
                .iter()
                .map(|(a, f, p)| a * (TAU * f * t_s + p).sin())
                .sum();
        }
        v
    }

    /// The rotation (in the camera frame) at `t_s`.
    pub fn rotation(&self, t_s: f64) -> Rotation3<f64> {
        Rotation3::new(self.angles_rad(t_s))
    }

    /// True when the shake is exactly zero.
    pub fn is_still(&self) -> bool {
        self.terms.iter().flatten().all(|t| t.0 == 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_matches_the_spec() {
        let s = Shake::new(
            &ShakeSpec {
                rms_deg: 0.1,
                bandwidth_hz: 3.0,
            },
            3,
        );
        let n = 20_000;
        let ms: f64 = (0..n)
            .map(|k| s.angles_rad(k as f64 * 0.01).x.powi(2))
            .sum::<f64>()
            / n as f64;
        let rms_deg = ms.sqrt().to_degrees();
        assert!((rms_deg - 0.1).abs() < 0.02, "{rms_deg}");
        assert!(Shake::new(&ShakeSpec::default(), 3).is_still());
    }
}
