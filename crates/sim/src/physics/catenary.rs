//! The static shape of a conductor: a catenary between two attachment points.
//!
//! A flexible cable of uniform weight per length hangs as `z(x) = z_v + c (cosh((x - x_v)/c) - 1)`
//! with the catenary parameter `c = H / w` (horizontal tension over weight per metre). Line
//! engineers specify a span by its attachment heights and its **sag**, the largest vertical
//! distance between the chord (the straight line joining the attachments) and the cable; for
//! equal heights that is the mid-span sag. [`Catenary::from_sag`] finds the `c` and vertex
//! `x_v` that give the requested sag exactly.

use crate::SimError;

/// A catenary in the vertical plane of a span: height `z` as a function of the station `x`
/// (metres from tower A).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Catenary {
    /// Horizontal span, metres.
    pub span_m: f64,
    /// Attachment height at tower A (x = 0), metres.
    pub z_a_m: f64,
    /// Attachment height at tower B (x = span), metres.
    pub z_b_m: f64,
    /// Catenary parameter H / w, metres.
    pub c_m: f64,
    /// Station of the vertex (lowest point of the full curve; may lie outside the span), metres.
    pub x_vertex_m: f64,
    /// Height of the vertex, metres.
    pub z_vertex_m: f64,
}

impl Catenary {
    /// The catenary with attachments at heights `z_a_m`, `z_b_m` over a span `span_m` whose
    /// largest chord-to-cable vertical distance is `sag_m`.
    ///
    /// `field` names the parameter in errors (e.g. `conductors.0.sag_m`).
    pub fn from_sag(
        span_m: f64,
        z_a_m: f64,
        z_b_m: f64,
        sag_m: f64,
        field: &str,
    ) -> Result<Self, SimError> {
        if !(sag_m.is_finite() && sag_m > 0.0) {
            return Err(SimError::invalid(
                field,
                sag_m,
                "sag must be a finite number > 0",
            ));
        }
        if !(span_m.is_finite() && span_m > 0.0) {
            return Err(SimError::invalid("span.length_m", span_m, "must be > 0"));
        }
        if sag_m >= 0.25 * span_m {
            return Err(SimError::invalid(
                field,
                sag_m,
                "sag must be less than a quarter of the span",
            ));
        }
        // The sag falls monotonically as c grows (tighter cable); near the parabola limit
        // sag = L^2 / (8 c). Bisect in log(c) around that guess.
        let guess = span_m * span_m / (8.0 * sag_m);
        let (mut lo, mut hi) = ((guess / 50.0).max(span_m / 600.0), guess * 50.0);
        for _ in 0..200 {
            let mid = (lo * hi).sqrt();
            if Self::with_c(span_m, z_a_m, z_b_m, mid).max_sag_m() > sag_m {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi / lo - 1.0 < 1e-15 {
                break;
            }
        }
        let cat = Self::with_c(span_m, z_a_m, z_b_m, (lo * hi).sqrt());
        if !(cat.c_m.is_finite() && (cat.max_sag_m() - sag_m).abs() < 1e-6 * sag_m.max(1.0)) {
            return Err(SimError::invalid(
                field,
                sag_m,
                "no catenary through the attachments has this sag",
            ));
        }
        Ok(cat)
    }

    /// The catenary with parameter `c_m` through both attachments.
    pub fn with_c(span_m: f64, z_a_m: f64, z_b_m: f64, c_m: f64) -> Self {
        // z_b - z_a = c [cosh((L - x_v)/c) - cosh(x_v/c)] = 2 c sinh(L/2c) sinh((L/2 - x_v)/c).
        let h = z_b_m - z_a_m;
        let x_vertex_m =
            span_m / 2.0 - c_m * (h / (2.0 * c_m * (span_m / (2.0 * c_m)).sinh())).asinh();
        let z_vertex_m = z_a_m - c_m * ((x_vertex_m / c_m).cosh() - 1.0);
        Catenary {
            span_m,
            z_a_m,
            z_b_m,
            c_m,
            x_vertex_m,
            z_vertex_m,
        }
    }

    /// Height of the cable at station `x_m`, metres.
    pub fn z_m(&self, x_m: f64) -> f64 {
        self.z_vertex_m + self.c_m * (((x_m - self.x_vertex_m) / self.c_m).cosh() - 1.0)
    }

    /// Slope dz/dx at station `x_m`.
    pub fn slope(&self, x_m: f64) -> f64 {
        ((x_m - self.x_vertex_m) / self.c_m).sinh()
    }

    /// Height of the chord at station `x_m`, metres.
    pub fn chord_z_m(&self, x_m: f64) -> f64 {
        self.z_a_m + (self.z_b_m - self.z_a_m) * x_m / self.span_m
    }

    /// Vertical distance from the chord down to the cable at `x_m`, metres.
    pub fn sag_at_m(&self, x_m: f64) -> f64 {
        self.chord_z_m(x_m) - self.z_m(x_m)
    }

    /// Station of the largest sag: where the cable is parallel to the chord.
    pub fn max_sag_station_m(&self) -> f64 {
        self.x_vertex_m + self.c_m * ((self.z_b_m - self.z_a_m) / self.span_m).asinh()
    }

    /// The largest vertical distance between chord and cable, metres.
    pub fn max_sag_m(&self) -> f64 {
        self.sag_at_m(self.max_sag_station_m())
    }

    /// Lowest height of the cable within the span, metres.
    pub fn lowest_z_m(&self) -> f64 {
        if self.x_vertex_m <= 0.0 {
            self.z_a_m
        } else if self.x_vertex_m >= self.span_m {
            self.z_b_m
        } else {
            self.z_vertex_m
        }
    }

    /// Arc length of the cable from tower A to tower B, metres.
    pub fn length_m(&self) -> f64 {
        let s = |x: f64| self.c_m * ((x - self.x_vertex_m) / self.c_m).sinh();
        s(self.span_m) - s(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    #[test]
    fn level_span_sags_at_mid_span() {
        let c = Catenary::from_sag(300.0, 28.0, 28.0, 8.0, "sag").unwrap();
        assert_relative_eq!(c.z_m(0.0), 28.0, epsilon = 1e-9);
        assert_relative_eq!(c.z_m(300.0), 28.0, epsilon = 1e-9);
        assert_relative_eq!(c.z_m(150.0), 20.0, epsilon = 1e-6);
        assert_relative_eq!(c.x_vertex_m, 150.0, epsilon = 1e-9);
        // Parabolic approximation: c ~ L^2 / 8 s (within 1 % for a shallow span).
        assert_relative_eq!(c.c_m, 300.0 * 300.0 / 64.0, max_relative = 0.01);
        // Cable longer than the span by about 8 s^2 / 3 L.
        assert_relative_eq!(
            c.length_m() - 300.0,
            8.0 * 64.0 / 900.0,
            max_relative = 0.01
        );
    }

    #[test]
    fn sag_rejects_impossible_values() {
        for sag in [-1.0, 0.0, f64::NAN, 80.0] {
            let e = Catenary::from_sag(300.0, 28.0, 28.0, sag, "conductors.2.sag_m").unwrap_err();
            assert!(e.to_string().contains("conductors.2.sag_m"), "{e}");
        }
    }

    proptest! {
        // For any attachment heights the solved curve passes through both attachments, has the
        // asked sag at its widest point, and no station sags more (brute-force scan).
        #[test]
        fn inclined_span_has_the_asked_sag(
            span in 150.0f64..500.0, za in 10.0f64..60.0, dz in -20.0f64..20.0, frac in 0.005f64..0.08,
        ) {
            let sag = frac * span;
            let c = Catenary::from_sag(span, za, za + dz, sag, "sag").unwrap();
            prop_assert!((c.z_m(0.0) - za).abs() < 1e-7);
            prop_assert!((c.z_m(span) - (za + dz)).abs() < 1e-7);
            prop_assert!((c.max_sag_m() - sag).abs() < 1e-6 * sag);
            let brute = (0..=4000)
                .map(|i| c.sag_at_m(span * i as f64 / 4000.0))
                .fold(f64::MIN, f64::max);
            prop_assert!(brute <= sag + 1e-9 && brute > sag - 1e-4, "{brute} vs {sag}");
            // The slope really is the derivative.
            let x = span * 0.37;
            let num = (c.z_m(x + 1e-4) - c.z_m(x - 1e-4)) / 2e-4;
            prop_assert!((num - c.slope(x)).abs() < 1e-6);
        }
    }
}
