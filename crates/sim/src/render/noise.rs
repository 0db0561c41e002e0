//! Procedural noise: lattice value noise and its fractal sum (clouds, ridge profile, branch
//! jitter, occluder texture), and the camera's sensor noise model.
//!
//! Value noise is hand-written: a dozen lines, and the static layers need it on a million
//! pixels once per clip, where a general noise crate's per-call dispatch would dominate.

use crate::rng::hash_u64;

/// Hash of an integer lattice point, in [0, 1).
#[inline]
fn lattice(ix: i32, iy: i32, seed: u64) -> f32 {
    let h = hash_u64(seed ^ ((ix as u32 as u64) << 32 | iy as u32 as u64));
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// Smooth value noise in [0, 1) at `(x, y)` (one lattice cell per unit).
pub fn value_noise(x: f32, y: f32, seed: u64) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (x - fx, y - fy);
    // Quintic fade: continuous second derivative, so no lattice-aligned creases in the sky.
    let sx = tx * tx * tx * (tx * (tx * 6.0 - 15.0) + 10.0);
    let sy = ty * ty * ty * (ty * (ty * 6.0 - 15.0) + 10.0);
    let a = lattice(ix, iy, seed);
    let b = lattice(ix + 1, iy, seed);
    let c = lattice(ix, iy + 1, seed);
    let d = lattice(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal (fBm) sum of `octaves` value-noise layers, each twice the frequency and
/// `gain` times the amplitude of the previous; normalised to [0, 1).
pub fn fbm(x: f32, y: f32, octaves: u32, gain: f32, seed: u64) -> f32 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * value_noise(x * f, y * f, seed.wrapping_add(o as u64 * 0x9e37));
        norm += amp;
        amp *= gain;
        f *= 2.03;
    }
    sum / norm
}

/// One-dimensional fBm (ridge profiles, branch jitter), in [0, 1).
pub fn fbm1(x: f32, octaves: u32, seed: u64) -> f32 {
    fbm(x, 0.5, octaves, 0.5, seed)
}

/// The sensor's response: exposure, auto-gain and noise.
///
/// A dark scene gives the sensor `exposure` times less light; the camera's auto-gain
/// `exposure^-1/2` brings half of it back, amplifying the noise with it: read noise and photon
/// noise (variance proportional to the collected signal).
#[derive(Debug, Clone)]
pub struct SensorModel {
    /// Light reaching the sensor relative to daylight.
    pub exposure: f32,
    /// Auto-gain applied after the sensor.
    pub gain: f32,
    /// Read noise, 0..1 units at unit gain.
    pub read_noise: f32,
    /// Photon noise factor.
    pub shot_noise: f32,
    /// Noise standard deviation (before gain) by mean sensor signal, in steps of
    /// 1/[`SIGMA_STEPS`]: a square root per pixel costs more than the rest of the noise.
    sigma_lut: Vec<f32>,
}

/// Resolution of the noise look-up table (its error is far below one 8-bit level).
const SIGMA_STEPS: f32 = 1024.0;

impl SensorModel {
    /// The model of a scene's look.
    pub fn new(exposure: f64, read_noise: f64, shot_noise: f64) -> Self {
        let (read, shot) = (read_noise as f32, shot_noise as f32);
        SensorModel {
            exposure: exposure as f32,
            gain: (exposure as f32).powf(-0.5),
            read_noise: read,
            shot_noise: shot,
            sigma_lut: (0..=2 * SIGMA_STEPS as usize)
                .map(|k| (read * read + shot * shot * k as f32 / SIGMA_STEPS).sqrt())
                .collect(),
        }
    }

    /// Output RGB (0..1, before quantisation) for scene radiance `rgb` and one standard normal
    /// draw `n`. The noise is luma noise (one draw for the three channels, as a demosaicked
    /// sensor's is mostly), its photon part set by the pixel's mean signal.
    #[inline]
    pub fn respond_rgb(&self, rgb: [f32; 3], n: f32) -> [f32; 3] {
        let mean = (rgb[0] + rgb[1] + rgb[2]) * (1.0 / 3.0) * self.exposure;
        let idx = ((mean.max(0.0) * SIGMA_STEPS) as usize).min(self.sigma_lut.len() - 1);
        let noise = self.sigma_lut[idx] * n;
        let e = self.exposure;
        [
            (rgb[0] * e + noise) * self.gain,
            (rgb[1] * e + noise) * self.gain,
            (rgb[2] * e + noise) * self.gain,
        ]
    }

    /// Output value (0..1, before quantisation) for scene radiance `radiance` and a standard
    /// normal draw `n`.
    #[inline]
    pub fn respond(&self, radiance: f32, n: f32) -> f32 {
        let signal = radiance * self.exposure;
        let var =
            self.read_noise * self.read_noise + self.shot_noise * self.shot_noise * signal.max(0.0);
        (signal + var.sqrt() * n) * self.gain
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_continuous_and_bounded() {
        let mut prev = value_noise(0.0, 0.3, 1);
        for k in 1..2000 {
            let v = value_noise(k as f32 * 0.001, 0.3, 1);
            assert!((0.0..1.0).contains(&v));
            assert!((v - prev).abs() < 0.01, "jump at {k}");
            prev = v;
        }
        let f = fbm(3.3, 1.7, 5, 0.5, 2);
        assert!((0.0..1.0).contains(&f));
        assert_ne!(fbm(3.3, 1.7, 5, 0.5, 2), fbm(3.3, 1.7, 5, 0.5, 3));
    }

    #[test]
    fn low_light_is_darker_and_noisier() {
        let day = SensorModel::new(1.0, 0.004, 0.01);
        let dusk = SensorModel::new(0.1, 0.004, 0.01);
        assert!((day.respond(0.5, 0.0) - 0.5).abs() < 1e-6);
        assert!(dusk.respond(0.5, 0.0) < 0.2);
        let spread = |m: &SensorModel| m.respond(0.5, 1.0) - m.respond(0.5, 0.0);
        // Relative to the signal, the dusk image is much noisier.
        assert!(
            spread(&dusk) / dusk.respond(0.5, 0.0) > 2.0 * spread(&day) / day.respond(0.5, 0.0)
        );
    }
}
