use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Brown-Conrady lens distortion in OpenCV's convention and order (`k1, k2, p1, p2, k3`),
/// applied to normalised image coordinates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 5]", into = "[f64; 5]")]
pub struct Distortion {
    /// Radial, r^2 term.
    pub k1: f64,
    /// Radial, r^4 term.
    pub k2: f64,
    /// Tangential (decentring), first coefficient.
    pub p1: f64,
    /// Tangential (decentring), second coefficient.
    pub p2: f64,
    /// Radial, r^6 term.
    pub k3: f64,
}

impl From<[f64; 5]> for Distortion {
    fn from(c: [f64; 5]) -> Self {
        Distortion {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
            k3: c[4],
        }
    }
}

impl From<Distortion> for [f64; 5] {
    fn from(d: Distortion) -> Self {
        [d.k1, d.k2, d.p1, d.p2, d.k3]
    }
}

impl Distortion {
    /// True when every coefficient is zero (an ideal pinhole).
    pub fn is_zero(&self) -> bool {
        <[f64; 5]>::from(*self).iter().all(|c| *c == 0.0)
    }

    /// Distorts an ideal normalised point `(x, y) = (X/Z, Y/Z)`.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Inverts [`Distortion::apply`]: the ideal normalised point that distorts to `(xd, yd)`.
    ///
    /// Newton's method on the 2x2 Jacobian, started from the distorted point. OpenCV's
    /// `undistortPoints` uses a fixed-point iteration that stops after a few steps and leaves
    /// ~1e-3 px errors at the corners of strong lenses; measurement wants the exact inverse.
    pub fn remove(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_zero() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.apply(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-15 && ey.abs() < 1e-15 {
                break;
            }
            let [[a, b], [c, d]] = self.jacobian(x, y);
            let det = a * d - b * c;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (d * ex - b * ey) / det;
            y -= (-c * ex + a * ey) / det;
        }
        (x, y)
    }

    /// d(xd, yd) / d(x, y).
    fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r2)
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let dxd_dx = radial + x * dr * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
        let dxd_dy = x * dr * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
        let dyd_dx = y * dr * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
        let dyd_dy = radial + y * dr * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
        [[dxd_dx, dxd_dy], [dyd_dx, dyd_dy]]
    }
}

/// The camera's pinhole matrix, image size and distortion; the `camera` object of
/// `capture.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along u, in pixels.
    pub fx: f64,
    /// Focal length along v, in pixels.
    pub fy: f64,
    /// Principal point u, in pixels.
    pub cx: f64,
    /// Principal point v, in pixels.
    pub cy: f64,
    /// Lens distortion `[k1, k2, p1, p2, k3]`.
    #[serde(default)]
    pub distortion: Distortion,
}

/// Why a set of intrinsics cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntrinsicsError {
    /// A value that must be finite and positive is not.
    #[error("camera.{field} = {} must be a finite number > 0", num(.value))]
    NotPositive {
        /// The field's name in `capture.json`.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A value that must be finite is not.
    #[error("camera.{field} = {value} must be finite")]
    NotFinite {
        /// The field's name in `capture.json`.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A finite value no real camera has.
    #[error("camera.{field} = {} is not plausible: {rule}", num(.value))]
    Implausible {
        /// The field's name in `capture.json`.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What a real camera has, and what the value probably is instead.
        rule: String,
    },
}

/// Largest radial distortion accepted at the image corners, as a share of the radius: wide
/// zooms reach about 30 %, anything beyond this model's reach is a fisheye or a typo.
const MAX_CORNER_DISTORTION: f64 = 0.5;

/// A number as a message shows it: exponent form for huge or tiny magnitudes (Rust's `{}`
/// writes -1e300 with 300 zeros).
pub(crate) fn num(v: &f64) -> String {
    let a = v.abs();
    if a.is_finite() && a != 0.0 && !(1e-6..1e15).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl Intrinsics {
    /// Intrinsics of an ideal sensor: focal length and square pixel pitch in millimetres,
    /// principal point at the image centre (pixel-centre convention).
    pub fn from_sensor(
        width: u32,
        height: u32,
        focal_mm: f64,
        pixel_mm: f64,
        distortion: Distortion,
    ) -> Self {
        let f = focal_mm / pixel_mm;
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion,
        }
    }

    /// Checks that every value is usable; names the first bad field.
    pub fn validate(&self) -> Result<(), IntrinsicsError> {
        for (field, value) in [
            ("width", self.width as f64),
            ("height", self.height as f64),
            ("fx", self.fx),
            ("fy", self.fy),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(IntrinsicsError::NotPositive { field, value });
            }
        }
        let d = self.distortion;
        for (field, value) in [
            ("cx", self.cx),
            ("cy", self.cy),
            ("distortion[0] (k1)", d.k1),
            ("distortion[1] (k2)", d.k2),
            ("distortion[2] (p1)", d.p1),
            ("distortion[3] (p2)", d.p2),
            ("distortion[4] (k3)", d.k3),
        ] {
            if !value.is_finite() {
                return Err(IntrinsicsError::NotFinite { field, value });
            }
        }
        self.check_plausible()
    }

    /// The checks beyond finiteness: a principal point inside the image, a field of view a
    /// lens can have, square-ish pixels, and a distortion that maps the image monotonically
    /// and moves its corners by less than half their radius.
    fn check_plausible(&self) -> Result<(), IntrinsicsError> {
        let (w, h) = (self.width as f64, self.height as f64);
        for (field, value, size, side) in
            [("cx", self.cx, w, "width"), ("cy", self.cy, h, "height")]
        {
            if !(0.0..=size).contains(&value) {
                return Err(IntrinsicsError::Implausible {
                    field,
                    value,
                    rule: format!(
                        "the principal point lies inside the image (0..camera.{side} = {size} px; usually near {:.0})",
                        size / 2.0
                    ),
                });
            }
        }
        let fov_deg = 2.0 * (w / (2.0 * self.fx)).atan().to_degrees();
        if !(0.5..=150.0).contains(&fov_deg) {
            return Err(IntrinsicsError::Implausible {
                field: "fx",
                value: self.fx,
                rule: format!(
                    "it gives a horizontal field of view of {fov_deg:.2} deg over camera.width = {} px (lenses give 0.5-150 deg); fx is in pixels, not millimetres",
                    num(&w)
                ),
            });
        }
        let aspect = self.fy / self.fx;
        if !(0.5..=2.0).contains(&aspect) {
            return Err(IntrinsicsError::Implausible {
                field: "fy",
                value: self.fy,
                rule: format!(
                    "fy / fx = {} with camera.fx = {}; pixels are square to within a few per cent on field cameras",
                    num(&((aspect * 1e3).round() / 1e3)),
                    num(&self.fx)
                ),
            });
        }
        let d = self.distortion;
        if !d.is_zero() {
            // The farthest image point from the principal point, in normalised coordinates.
            let r_max = ((self.cx.max(w - self.cx) / self.fx).powi(2)
                + (self.cy.max(h - self.cy) / self.fy).powi(2))
            .sqrt();
            let mut last = 0.0;
            for k in 1..=64 {
                let r = r_max * k as f64 / 64.0;
                let (xd, yd) = d.apply(r / 2f64.sqrt(), r / 2f64.sqrt());
                let rd = xd.hypot(yd);
                let change = (rd / r - 1.0).abs();
                // NaN (overflowing coefficients) fails both comparisons too.
                let monotonic = rd > last;
                let moderate = change <= MAX_CORNER_DISTORTION;
                if !monotonic || !moderate {
                    return Err(IntrinsicsError::Implausible {
                        field: "distortion",
                        value: d.k1,
                        rule: format!(
                            "[k1, k2, p1, p2, k3] = [{}, {}, {}, {}, {}] {} at {:.0} % of the way to the image corner (OpenCV's model, radial terms of a few tenths at most)",
                            num(&d.k1),
                            num(&d.k2),
                            num(&d.p1),
                            num(&d.p2),
                            num(&d.k3),
                            if !monotonic || !change.is_finite() {
                                "folds the image back on itself".to_string()
                            } else if change > 10.0 {
                                "moves points many times their radius".to_string()
                            } else {
                                format!("moves points by {:.0} % of their radius", 100.0 * change)
                            },
                            100.0 * k as f64 / 64.0
                        ),
                    });
                }
                last = rd;
            }
        }
        Ok(())
    }

    /// True when a pixel lies inside the image (pixel-centre convention: -0.5 .. width-0.5).
    pub fn contains(&self, px: [f64; 2]) -> bool {
        px[0] >= -0.5
            && px[1] >= -0.5
            && px[0] < self.width as f64 - 0.5
            && px[1] < self.height as f64 - 0.5
    }

    /// Projects a point in the camera frame to distorted pixels; `None` if not in front.
    pub fn project_camera(&self, p_cam: &Vector3<f64>) -> Option<[f64; 2]> {
        if p_cam.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distortion.apply(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// Ideal (undistorted) normalised coordinates of a distorted pixel.
    pub fn normalize(&self, px: [f64; 2]) -> [f64; 2] {
        let xd = (px[0] - self.cx) / self.fx;
        let yd = (px[1] - self.cy) / self.fy;
        let (x, y) = self.distortion.remove(xd, yd);
        [x, y]
    }

    /// Removes lens distortion from a pixel: where an ideal pinhole would have imaged it.
    pub fn undistort_pixel(&self, px: [f64; 2]) -> [f64; 2] {
        let [x, y] = self.normalize(px);
        [self.fx * x + self.cx, self.fy * y + self.cy]
    }

    /// Applies lens distortion to an ideal pinhole pixel.
    pub fn distort_pixel(&self, px: [f64; 2]) -> [f64; 2] {
        let (xd, yd) = self
            .distortion
            .apply((px[0] - self.cx) / self.fx, (px[1] - self.cy) / self.fy);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// Direction in the camera frame (z = 1) of the ray through a distorted pixel.
    pub fn unproject(&self, px: [f64; 2]) -> Vector3<f64> {
        let [x, y] = self.normalize(px);
        Vector3::new(x, y, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn paper_device_focal_length() {
        let k = Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Distortion::default());
        assert!((k.fx - 2047.78).abs() < 0.01);
        assert_eq!(k.cx, 639.5);
    }

    #[test]
    fn implausible_cameras_are_refused_naming_the_field() {
        let good = Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Distortion::default());
        let mut k = good;
        k.cx = -5000.0;
        let e = k.validate().unwrap_err().to_string();
        assert!(
            e.contains("camera.cx = -5000") && e.contains("inside the image"),
            "{e}"
        );
        let mut k = good;
        k.fx = 12.0;
        k.fy = 12.0;
        let e = k.validate().unwrap_err().to_string();
        assert!(
            e.contains("camera.fx") && e.contains("not millimetres"),
            "{e}"
        );
        let mut k = good;
        k.distortion = Distortion {
            k1: 5.0,
            k2: 5.0,
            p1: 0.0,
            p2: 0.0,
            k3: 5.0,
        };
        let e = k.validate().unwrap_err().to_string();
        assert!(e.contains("camera.distortion"), "{e}");
        // A real wide zoom's barrel distortion passes.
        let mut k = good;
        k.fx = 700.0;
        k.fy = 700.0;
        k.distortion.k1 = -0.3;
        k.distortion.k2 = 0.1;
        k.validate().unwrap();
        // A lens whose model folds back inside the image is refused.
        k.distortion.k1 = -1.5;
        k.distortion.k2 = 0.0;
        assert!(k.validate().unwrap_err().to_string().contains("folds"));
    }

    #[test]
    fn validate_names_the_field() {
        let mut k = Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Distortion::default());
        k.fy = -3.0;
        let err = k.validate().unwrap_err().to_string();
        assert!(err.contains("camera.fy"), "{err}");
        k.fy = 100.0;
        k.distortion.p2 = f64::NAN;
        assert!(k.validate().unwrap_err().to_string().contains("p2"));
    }

    #[test]
    fn json_distortion_is_an_array() {
        let k: Intrinsics = serde_json::from_str(
            r#"{"width":1280,"height":720,"fx":2000,"fy":2000,"cx":640,"cy":360,
                "distortion":[-0.1,0.01,0.001,-0.002,0.0]}"#,
        )
        .unwrap();
        assert_eq!(k.distortion.k1, -0.1);
        assert_eq!(k.distortion.p2, -0.002);
        let back = serde_json::to_value(k).unwrap();
        assert_eq!(back["distortion"][2], 0.001);
    }

    proptest! {
        #[test]
        fn distortion_round_trip(
            u in 0.0f64..1280.0, v in 0.0f64..720.0,
            k1 in -0.4f64..0.4, k2 in -0.2f64..0.2, p1 in -0.01f64..0.01, p2 in -0.01f64..0.01,
            k3 in -0.05f64..0.05,
        ) {
            let k = Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3,
                Distortion { k1, k2, p1, p2, k3 });
            let ideal = k.undistort_pixel([u, v]);
            let back = k.distort_pixel(ideal);
            prop_assert!((back[0] - u).abs() < 1e-8 && (back[1] - v).abs() < 1e-8,
                "{u},{v} -> {ideal:?} -> {back:?}");
        }
    }
}
