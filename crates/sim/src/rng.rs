//! Deterministic random streams.
//!
//! Every random choice draws from a stream named by its purpose ("shake", "laser", "snow",
//! ...) and the scene seed, so adding a random choice in one place never shifts the numbers
//! another place sees, and the same seed always gives the same bytes. Per-pixel noise uses
//! the stateless [`hash_u64`] (a counter-based generator): any row can be rendered on any
//! thread in any order and gets the same values.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The random stream `name` of a scene with `seed`.
pub fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    let mut h = 0xcbf2_9ce4_8422_2325u64; // FNV-1a of the name, mixed with the seed
    for b in name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    ChaCha8Rng::seed_from_u64(hash_u64(seed ^ h))
}

/// One constant error of a scene: a normal draw of standard deviation `sigma` from the
/// stream `name`, or exactly 0 when `sigma` is 0 (so a spread left off leaves every value as
/// it was, not merely close).
pub fn constant_error(seed: u64, name: &str, sigma: f64) -> f64 {
    use rand_distr::{Distribution, StandardNormal};
    if sigma > 0.0 {
        let n: f64 = StandardNormal.sample(&mut stream(seed, name));
        sigma * n
    } else {
        0.0
    }
}

/// SplitMix64's finaliser: a fast, well-mixed 64-bit hash. Hand-written because it is three
/// multiplies and shifts and must be inlined into the per-pixel loop; counter-based noise from
/// it passes the usual avalanche tests (Steele et al., 2014).
#[inline]
pub fn hash_u64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform number in [0, 1) from a hash.
#[inline]
pub fn unit_f32(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// A fast, stateless, per-row stream of approximately normal numbers: the sum of four
/// uniforms (Irwin-Hall, variance matched), good to the 3-sigma tails that sensor noise needs
/// and four times cheaper than Box-Muller.
#[derive(Debug, Clone, Copy)]
pub struct RowNoise {
    state: u64,
}

impl RowNoise {
    /// The stream for (`seed`, `frame`, `row`).
    pub fn new(seed: u64, frame: usize, row: usize) -> Self {
        RowNoise {
            state: hash_u64(seed ^ hash_u64((frame as u64) << 20 ^ row as u64 ^ 0x5eed)),
        }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// An approximately standard-normal number.
    #[inline]
    pub fn normal(&mut self) -> f32 {
        let r = self.next_u64();
        // Four 16-bit uniforms; their sum has mean 2 and variance 4/12.
        let s = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
        (s as f32 * (1.0 / 65536.0) - 2.0) * 1.732_050_8
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(5, "snow").random();
        let b: u64 = stream(5, "snow").random();
        let c: u64 = stream(5, "shake").random();
        let d: u64 = stream(6, "snow").random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn row_noise_is_standard_normal() {
        let mut n = RowNoise::new(1, 2, 3);
        let v: Vec<f32> = (0..200_000).map(|_| n.normal()).collect();
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        let mut m = RowNoise::new(1, 2, 3);
        assert_eq!(m.normal(), v[0]);
        assert_ne!(RowNoise::new(1, 2, 4).normal(), v[0]);
    }
}
