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

    /// Planes from each conductor's offset from the laser conductor's plane, metres
    /// (+ = farther; as `--plane-offsets-m` takes them): the laser's own, the same plane for an
    /// offset under a micrometre (offsets computed from drawings or a truth carry rounding), a
    /// parallel plane otherwise.
    pub fn from_offsets(offsets_m: &[f64], laser: usize) -> Vec<PlaneSpec> {
        offsets_m
            .iter()
            .enumerate()
            .map(|(i, &offset_m)| {
                if i == laser {
                    PlaneSpec::Laser
                } else if offset_m.abs() < 1e-6 {
                    PlaneSpec::SameAsLaser
                } else {
                    PlaneSpec::OffsetFromLaser { offset_m }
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

/// Why the conductor planes cannot be placed: an inconsistent list of specs, or a plane that
/// would not lie in front of the camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlaneError {
    /// Not one spec per conductor.
    #[error("{specs} plane specs for {conductors} conductors (give one per conductor, or none for a vertical arrangement)")]
    SpecCount {
        /// Specs given.
        specs: usize,
        /// Conductors in the clip.
        conductors: usize,
    },
    /// The laser's conductor index is past the last conductor.
    #[error("laser conductor index {laser} but only {conductors} conductors")]
    LaserOutOfRange {
        /// The laser's conductor index.
        laser: usize,
        /// Conductors in the clip.
        conductors: usize,
    },
    /// The laser's conductor has another spec than [`PlaneSpec::Laser`].
    #[error("conductor {laser} is the laser's target, so its plane must be `laser`, not {spec:?}")]
    LaserNotLaser {
        /// The laser's conductor index.
        laser: usize,
        /// The spec it was given.
        spec: PlaneSpec,
    },
    /// Another conductor than the laser's is marked [`PlaneSpec::Laser`].
    #[error("conductor {conductor} is marked `laser` but the laser aims at conductor {laser}")]
    SecondLaser {
        /// The conductor marked `laser`.
        conductor: usize,
        /// The laser's conductor index.
        laser: usize,
    },
    /// A [`PlaneSpec::OffsetFromLaser`] offset is not finite.
    #[error("conductor {conductor}: offset_m = {offset_m} must be finite")]
    OffsetNotFinite {
        /// The conductor.
        conductor: usize,
        /// Its offset, metres.
        offset_m: f64,
    },
    /// A [`PlaneSpec::Range`] range is not a finite distance > 0.
    #[error("conductor {conductor}: range_m = {range_m} must be a finite distance > 0")]
    RangeNotPositive {
        /// The conductor.
        conductor: usize,
        /// Its range, metres.
        range_m: f64,
    },
    /// A [`PlaneSpec::Range`] pixel is not finite.
    #[error("conductor {conductor}: pixel_px {pixel_px:?} must be finite")]
    PixelNotFinite {
        /// The conductor.
        conductor: usize,
        /// Its pixel.
        pixel_px: [f64; 2],
    },
    /// The mean laser point lies behind the camera across the span.
    #[error("the laser point lies {behind_m:.2} m behind the camera across the span (the optical axis points away from the span plane; check span_azimuth_deg and yaw_deg)")]
    LaserBehindCamera {
        /// How far behind, metres.
        behind_m: f64,
    },
    /// A conductor's plane would not lie in front of the camera.
    #[error("conductor {conductor}: its plane would lie {distance_m:.2} m from the camera, not in front of it ({})", .spec.describe())]
    NotInFront {
        /// The conductor.
        conductor: usize,
        /// The plane's distance from the camera across the span, metres (<= 0).
        distance_m: f64,
        /// How the plane was placed.
        spec: PlaneSpec,
    },
}

/// Checks a list of specs against the number of conductors; the error says what is wrong.
pub(crate) fn check(specs: &[PlaneSpec], n: usize, laser: usize) -> Result<(), PlaneError> {
    if specs.len() != n {
        return Err(PlaneError::SpecCount {
            specs: specs.len(),
            conductors: n,
        });
    }
    if laser >= n {
        return Err(PlaneError::LaserOutOfRange {
            laser,
            conductors: n,
        });
    }
    if specs[laser] != PlaneSpec::Laser {
        return Err(PlaneError::LaserNotLaser {
            laser,
            spec: specs[laser],
        });
    }
    for (i, s) in specs.iter().enumerate() {
        match *s {
            PlaneSpec::Laser if i != laser => {
                return Err(PlaneError::SecondLaser {
                    conductor: i,
                    laser,
                })
            }
            PlaneSpec::OffsetFromLaser { offset_m } if !offset_m.is_finite() => {
                return Err(PlaneError::OffsetNotFinite {
                    conductor: i,
                    offset_m,
                })
            }
            PlaneSpec::Range { range_m, pixel_px } => {
                if !(range_m.is_finite() && range_m > 0.0) {
                    return Err(PlaneError::RangeNotPositive {
                        conductor: i,
                        range_m,
                    });
                }
                if !(pixel_px[0].is_finite() && pixel_px[1].is_finite()) {
                    return Err(PlaneError::PixelNotFinite {
                        conductor: i,
                        pixel_px,
                    });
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
        assert!(check(&h, 3, 1)
            .unwrap_err()
            .to_string()
            .contains("must be `laser`"));
        assert!(check(&h, 2, 0)
            .unwrap_err()
            .to_string()
            .contains("3 plane specs"));
        let bad = [
            PlaneSpec::Laser,
            PlaneSpec::Range {
                range_m: -1.0,
                pixel_px: [0.0, 0.0],
            },
        ];
        assert!(check(&bad, 2, 0)
            .unwrap_err()
            .to_string()
            .contains("range_m = -1"));
        let json = serde_json::to_string(&h[2]).unwrap();
        assert_eq!(json, r#"{"kind":"offset_from_laser","offset_m":15.0}"#);
        assert!(h[2].describe().contains("+15.000 m"));
    }
}
