//! Where each conductor's vertical span plane is.
//!
//! Every conductor of a span hangs in its own vertical plane parallel to the span (galloping
//! moves it mostly within that plane). The laser range places the plane of the conductor it is
//! aimed at. The others need either their own range or an assumption, which is a parameter
//! here and is reported with the results: a monocular camera cannot see how far apart two
//! planes are, and a wrong assumption scales that conductor's metres by the ratio of the true
//! to the assumed distance.

use serde::{Deserialize, Serialize};

/// How one conductor's plane is placed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlaneSpec {
    /// The conductor the laser rangefinder is aimed at: its plane passes through the laser
    /// point (range along the optical axis). Exactly one conductor has this.
    Laser,
    /// Assumed in the same vertical plane as the laser conductor: phases in a vertical
    /// arrangement (one above the other).
    SameAsLaser,
    /// Assumed in a vertical plane parallel to the laser conductor's, `offset_m` farther from
    /// the camera (negative: nearer): a horizontal arrangement with a known or assumed phase
    /// spacing.
    OffsetFromLaser {
        /// Horizontal distance between the planes, perpendicular to the span, metres.
        offset_m: f64,
    },
    /// This conductor's own laser range, measured along the ray through `pixel_px`
    /// (distorted pixel coordinates, first frame's attitude) — e.g. the operator re-aimed the
    /// rangefinder at it before recording.
    Range {
        /// The range, metres.
        range_m: f64,
        /// Where the beam met the conductor in the image, `[u_px, v_px]`.
        pixel_px: [f64; 2],
    },
}

impl PlaneSpec {
    /// Planes for `n` conductors with the laser on `laser`, all others assumed in the laser
    /// conductor's plane (vertical arrangement).
    pub fn vertical_arrangement(n: usize, laser: usize) -> Vec<PlaneSpec> {
        (0..n)
            .map(|i| {
                if i == laser {
                    PlaneSpec::Laser
                } else {
                    PlaneSpec::SameAsLaser
                }
            })
            .collect()
    }

    /// Planes for `n` conductors side by side (horizontal arrangement), listed from the
    /// nearest to the camera to the farthest, `spacing_m` apart, the laser on `laser`.
    pub fn horizontal_arrangement(n: usize, laser: usize, spacing_m: f64) -> Vec<PlaneSpec> {
        (0..n)
            .map(|i| {
                if i == laser {
                    PlaneSpec::Laser
                } else {
                    PlaneSpec::OffsetFromLaser {
                        offset_m: (i as f64 - laser as f64) * spacing_m,
                    }
                }
            })
            .collect()
    }

    /// One line saying what is assumed, for the report.
    pub fn describe(&self) -> String {
        match self {
            PlaneSpec::Laser => "measured: the laser range places this plane".into(),
            PlaneSpec::SameAsLaser => {
                "assumed: same vertical plane as the laser conductor (vertical arrangement)".into()
            }
            PlaneSpec::OffsetFromLaser { offset_m } => format!(
                "assumed: vertical plane {offset_m:+.3} m from the laser conductor's (+ = farther from the camera)"
            ),
            PlaneSpec::Range { range_m, pixel_px } => format!(
                "measured: own range {range_m:.3} m along the ray through pixel ({:.1}, {:.1})",
                pixel_px[0], pixel_px[1]
            ),
        }
    }

    /// Whether the plane rests on an assumption rather than a measurement.
    pub fn is_assumption(&self) -> bool {
        matches!(
            self,
            PlaneSpec::SameAsLaser | PlaneSpec::OffsetFromLaser { .. }
        )
    }
}

/// Where a conductor's plane ended up, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlaneReport {
    /// The conductor index.
    pub conductor: usize,
    /// How it was placed.
    pub spec: PlaneSpec,
    /// Horizontal distance from the camera to the plane, perpendicular to the span, metres.
    pub distance_m: f64,
    /// The same, minus the laser conductor's, metres (+ = farther).
    pub offset_from_laser_m: f64,
    /// Human-readable statement of the measurement or assumption.
    pub basis: String,
}

/// Checks a list of specs against the number of conductors; the error says what is wrong.
pub(crate) fn check(specs: &[PlaneSpec], n: usize, laser: usize) -> Result<(), String> {
    if specs.len() != n {
        return Err(format!(
            "{} plane specs for {n} conductors (give one per conductor, or none for a vertical arrangement)",
            specs.len()
        ));
    }
    if laser >= n {
        return Err(format!(
            "laser conductor index {laser} but only {n} conductors"
        ));
    }
    if specs[laser] != PlaneSpec::Laser {
        return Err(format!(
            "conductor {laser} is the laser's target, so its plane must be `laser`, not {:?}",
            specs[laser]
        ));
    }
    for (i, s) in specs.iter().enumerate() {
        match *s {
            PlaneSpec::Laser if i != laser => {
                return Err(format!(
                    "conductor {i} is marked `laser` but the laser aims at conductor {laser}"
                ))
            }
            PlaneSpec::OffsetFromLaser { offset_m } if !offset_m.is_finite() => {
                return Err(format!(
                    "conductor {i}: offset_m = {offset_m} must be finite"
                ))
            }
            PlaneSpec::Range { range_m, pixel_px } => {
                if !(range_m.is_finite() && range_m > 0.0) {
                    return Err(format!(
                        "conductor {i}: range_m = {range_m} must be a finite distance > 0"
                    ));
                }
                if !(pixel_px[0].is_finite() && pixel_px[1].is_finite()) {
                    return Err(format!(
                        "conductor {i}: pixel_px {pixel_px:?} must be finite"
                    ));
                }
            }
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrangements_and_checks() {
        let v = PlaneSpec::vertical_arrangement(3, 1);
        assert_eq!(v[1], PlaneSpec::Laser);
        assert!(v[0].is_assumption() && !v[1].is_assumption());
        check(&v, 3, 1).unwrap();
        let h = PlaneSpec::horizontal_arrangement(3, 0, 7.5);
        assert_eq!(h[2], PlaneSpec::OffsetFromLaser { offset_m: 15.0 });
        assert!(check(&h, 3, 1).unwrap_err().contains("must be `laser`"));
        assert!(check(&h, 2, 0).unwrap_err().contains("3 plane specs"));
        let bad = [
            PlaneSpec::Laser,
            PlaneSpec::Range {
                range_m: -1.0,
                pixel_px: [0.0, 0.0],
            },
        ];
        assert!(check(&bad, 2, 0).unwrap_err().contains("range_m = -1"));
        let json = serde_json::to_string(&h[2]).unwrap();
        assert_eq!(json, r#"{"kind":"offset_from_laser","offset_m":15.0}"#);
        assert!(h[2].describe().contains("+15.000 m"));
    }
}
