//! The sensors against the image: the conductors' vanishing point fixes the span's direction
//! in the camera frame, so it checks the gimbal attitude and a given span azimuth without any
//! other input. A disagreement does not change the geometry (the sensors are what the
//! mapping uses); it marks the values that rest on them suspect, naming the likely cause.

use crate::vanishing::{wrap_pi, VanishingPoint};
use gallop_camera::Pose;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// Least disagreement flagged, degrees, beyond three standard deviations of the vanishing
/// point: mounting tolerances and the span's own slope stay under it.
const AZIMUTH_TOLERANCE_DEG: f64 = 3.0;
/// Steepest span chord accepted, degrees: towers of unequal height on hilly ground.
const MAX_SPAN_SLOPE_DEG: f64 = 12.0;

/// `; pitch_deg reads 0.280, which as radians is 16.0 deg: ...` when a pitch in degrees is
/// small enough to be radians written by mistake (under pi/2, not zero), else nothing.
pub fn radians_hint(pitch_deg: f64) -> String {
    if pitch_deg.abs() < 1.6 && pitch_deg != 0.0 {
        format!(
            "; pitch_deg reads {pitch_deg:.3}, which as radians is {:.1} deg: is the gimbal log in radians?",
            pitch_deg.to_degrees()
        )
    } else {
        String::new()
    }
}

/// A disagreement between the sensors and the image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorCheck {
    /// Machine-readable code: `span_azimuth_disagrees`, `pitch_disagrees`.
    pub code: String,
    /// For a person, with both values and the likely cause.
    pub message: String,
}

/// Compares the vanishing point's span direction with the gimbal's median attitude
/// (`[pitch, yaw]`, radians) and, when given, `span_azimuth_deg`.
pub(super) fn cross_check(
    vp: &VanishingPoint,
    median_attitude: [f64; 2],
    span_azimuth_deg: Option<f64>,
) -> Vec<SensorCheck> {
    let mut out = Vec::new();
    let [pitch, yaw] = median_attitude;
    let pose = Pose::from_angles(Point3::origin(), yaw, pitch, 0.0);
    let d = pose.camera_to_world_dir(&vp.direction());
    // The span is level to within its slope: with the gimbal pitch right the conductors'
    // direction has no large vertical component in the world.
    let slope_deg = d.z.clamp(-1.0, 1.0).asin().to_degrees();
    let pitch_sigma_deg = vp.paper_angles().pitch_sigma_rad.to_degrees();
    if slope_deg.abs() > MAX_SPAN_SLOPE_DEG + 3.0 * pitch_sigma_deg {
        let deg = pitch.to_degrees();
        let hint = radians_hint(deg);
        out.push(SensorCheck {
            code: "pitch_disagrees".into(),
            message: format!(
                "with the gimbal pitch of {deg:.2} deg the conductors' vanishing point puts the span at a slope of {slope_deg:.1} deg (spans slope at most about {MAX_SPAN_SLOPE_DEG} deg): the pitch in sensors.csv is probably wrong (units, sign, or the gimbal's zero){hint}"
            ),
        });
    }
    if let Some(given) = span_azimuth_deg {
        let (az, sigma) = vp.span_azimuth_rad(pitch, yaw);
        let (az_deg, sigma_deg) = (az.to_degrees(), sigma.to_degrees());
        let off = wrap_pi((az_deg - given).to_radians()).to_degrees();
        // The VP's orientation puts tower A on the image left; the other end is as good.
        let off = if off.abs() > 90.0 {
            off - 180f64.copysign(off)
        } else {
            off
        };
        if off.abs() > AZIMUTH_TOLERANCE_DEG + 3.0 * sigma_deg {
            out.push(SensorCheck {
                code: "span_azimuth_disagrees".into(),
                message: format!(
                    "capture.json's span_azimuth_deg is {given:.2} deg but the conductors' vanishing point with the gimbal yaw of {:.2} deg gives {:.2} +- {sigma_deg:.2} deg ({off:+.1} deg apart): the span azimuth or the yaw (its sign, its zero) is wrong; check both, or measure with --ignore-span-azimuth to use the vanishing point",
                    yaw.to_degrees(),
                    wrap_pi((given + off).to_radians()).to_degrees()
                ),
            });
        }
    }
    out
}
