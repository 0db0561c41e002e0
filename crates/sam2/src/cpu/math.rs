//! The scalar arithmetic of the element-wise kernels: `exp`, `erf` and exact GELU in f32, as
//! PyTorch's CPU kernels compute them (see the folder's doc), each also in a form with fused
//! multiply-adds for the `avx512_dispatch!` builds.

/// `a * b + c`, as one fused multiply-add when `FMA` (only inside the `avx512_dispatch!`
/// builds, which enable the instruction; elsewhere `mul_add` would be a libm call per element).
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `exp(x)` for f32 in about 1 ulp (Cephes `expf`), saturating below -87.3 (to ~1e-38) and above
/// 88; its polynomial in fused multiply-adds when `FMA` (see [`madd`]).
#[inline(always)]
pub(crate) fn exp_f32_with<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding and subtracting it rounds to nearest
                                     // max/min rather than clamp: the same result here, and it vectorises (clamp's NaN
                                     // handling does not).
    #[allow(clippy::manual_clamp)]
    let x = x.max(-87.3).min(88.0);
    let n = madd::<FMA>(x, LOG2E, MAGIC) - MAGIC;
    let r = madd::<FMA>(-n, C2, madd::<FMA>(-n, C1, x));
    let mut p = 1.987_569_1e-4_f32;
    p = madd::<FMA>(p, r, 1.398_199_9e-3);
    p = madd::<FMA>(p, r, 8.333_452e-3);
    p = madd::<FMA>(p, r, 4.166_579_6e-2);
    p = madd::<FMA>(p, r, 1.666_666_5e-1);
    p = madd::<FMA>(p, r, 0.5); // Cephes: 5.0000001201e-1, which rounds to 0.5 in f32
    let e = madd::<FMA>(p * r, r, r) + 1.0;
    // 2^n from its exponent bits, n + 127 in 1..=254 after the clamp. The integer n + 127 is
    // read from the mantissa of (n + 127) + 2^23 instead of a float-to-int conversion, which
    // keeps the whole function in plain SIMD lanes.
    let biased = ((n + 127.0) + 8_388_608.0)
        .to_bits()
        .wrapping_sub(0x4B00_0000);
    e * f32::from_bits(biased << 23)
}

/// `erf(x)` as PyTorch's vectorised CPU path computes it (Abramowitz–Stegun 7.1.26), in fused
/// multiply-adds when `FMA` (see [`madd`]).
#[inline(always)]
pub(crate) fn erf_f32_with<const FMA: bool>(x: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A1: f32 = 0.254_829_6;
    const A2: f32 = -0.284_496_74;
    const A3: f32 = 1.421_413_7;
    const A4: f32 = -1.453_152;
    const A5: f32 = 1.061_405_4;
    let a = x.abs();
    let t = 1.0 / madd::<FMA>(P, a, 1.0);
    let r = madd::<FMA>(
        madd::<FMA>(madd::<FMA>(madd::<FMA>(A5, t, A4), t, A3), t, A2),
        t,
        A1,
    );
    // exp(-x^2) capped below at exp(-80): beyond |x| = 3.9 the f32 result is exactly +-1
    // either way, and the cap keeps `r t exp` out of the subnormal range (slow on x86).
    let y = 1.0 - r * t * exp_f32_with::<FMA>((-x * x).max(-80.0));
    if x < 0.0 {
        -y
    } else {
        y
    }
}

/// Exact-erf GELU, `x * 0.5 * (1 + erf(x / sqrt 2))`, in fused multiply-adds when `FMA` (see
/// [`madd`]).
#[inline(always)]
pub(crate) fn gelu_f32_with<const FMA: bool>(x: f32) -> f32 {
    x * 0.5 * (1.0 + erf_f32_with::<FMA>(x * std::f32::consts::FRAC_1_SQRT_2))
}

#[cfg(test)]
mod tests {
    use super::*;

    // The plain forms (what the kernels compute without FMA).
    fn exp_f32(x: f32) -> f32 {
        exp_f32_with::<false>(x)
    }

    fn erf_f32(x: f32) -> f32 {
        erf_f32_with::<false>(x)
    }

    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        let mut worst = 0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            let (a, b) = (exp_f32(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            // The fused form of the dispatched kernels.
            let a = exp_f32_with::<true>(x);
            worst = worst.max(((a - b) / b).abs());
            x += 0.0137;
        }
        assert!(worst < 2.5e-7, "relative error {worst}");
        assert_eq!(exp_f32(-200.0).min(1e-37), exp_f32(-200.0));
        assert!(exp_f32(0.0) == 1.0);
    }

    #[test]
    fn erf_approximation_is_within_its_published_bound() {
        // Abramowitz–Stegun 7.1.26: |error| <= 1.5e-7 (plus f32 rounding).
        let mut x = -5.0f64;
        while x < 5.0 {
            let exact = libm_erf(x);
            for got in [erf_f32(x as f32), erf_f32_with::<true>(x as f32)] {
                let got = got as f64;
                assert!(
                    (got - exact).abs() < 4e-7,
                    "erf({x}) = {got}, exact {exact}"
                );
            }
            x += 0.01;
        }
    }

    // erf by its Taylor series / continued fraction in f64, good to ~1e-12 on [-5, 5].
    fn libm_erf(x: f64) -> f64 {
        if x.abs() < 2.5 {
            let mut term = x;
            let mut sum = x;
            let mut n = 0.0;
            loop {
                n += 1.0;
                term *= -x * x / n;
                let add = term / (2.0 * n + 1.0);
                sum += add;
                if add.abs() < 1e-17 {
                    break;
                }
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // erfc continued fraction (Lentz), then erf = 1 - erfc.
            let a = x.abs();
            let mut f = 0.0;
            for k in (1..60).rev() {
                f = (k as f64 / 2.0) / (a + f);
            }
            let erfc = (-a * a).exp() / (std::f64::consts::PI.sqrt() * (a + f));
            (1.0 - erfc).copysign(x)
        }
    }
}
