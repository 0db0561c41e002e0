//! The solved geometry of one clip: attitude per frame, span direction, conductor planes,
//! and the mapping of a centreline to metres.
//!
//! [`ClipGeometry::solve`] runs the steps in `solve`; the IPM-ELT set-up (angles from the
//! vanishing point, the pitch iteration) is `ipm_setup`, and the mappings of a centreline
//! are `map`. Placing the planes from the readings and a [`Perturbation`] is here, as every
//! perturbed copy repeats it.

mod config;
mod cross_check;
mod ipm_setup;
mod map;
mod report;
mod solve;

pub use config::{
    CentrelineTracks, ClipInput, GeometryConfig, Perturbation, MAX_PITCH_DEG,
    MAX_VP_AZIMUTH_SIGMA_DEG, MAX_VP_PITCH_SIGMA_DEG,
};
pub use cross_check::{radians_hint, SensorCheck};
pub use report::{GeometryReport, RangeSummary, SpanDirection, SpanPoint, SpanSource};

use crate::ipm::{self, IpmReport, PitchSource, YawSource};
use crate::planes::{PlaneError, PlaneReport, PlaneSpec};
use crate::{homography, GeometryError, Mapping};
use gallop_camera::{direction_from_angles, world_azimuth_rad, Intrinsics, Pose};
use nalgebra::{Point3, Rotation3, Vector3};

/// The IPM-ELT state that the perturbations may change.
#[derive(Debug, Clone, PartialEq)]
struct IpmState {
    /// Pitch and span direction (levelled frame) before perturbation.
    pitch_rad: f64,
    span_level: [f64; 2],
    report: IpmReport,
    /// Camera -> virtual camera.
    rotation: Rotation3<f64>,
}

/// The solved geometry of a clip; maps centrelines to span-plane metres.
#[derive(Debug, Clone)]
pub struct ClipGeometry {
    mapping: Mapping,
    intrinsics: Intrinsics,
    /// `[pitch_rad, yaw_rad]` per frame; `None` in a sensor gap.
    attitudes: Vec<Option<[f64; 2]>>,
    /// `[range_m, pitch_rad, yaw_rad]` per kept range reading.
    readings: Vec<[f64; 3]>,
    specs: Vec<PlaneSpec>,
    laser: usize,
    first_frame: usize,
    median_attitude: [f64; 2],
    span_azimuth_rad: f64,
    elt_sections: usize,
    ipm_base: Option<IpmState>,
    perturbation: Perturbation,
    // Derived from the above by `place`.
    laser_point: Vector3<f64>,
    plane_y: Vec<f64>,
    ipm: Option<IpmState>,
    report: GeometryReport,
}

impl ClipGeometry {
    /// The same geometry re-placed as if the sensors had read `p` more (ranges, pitch,
    /// azimuth). The vanishing point and the IPM's own angles are kept; only what comes from
    /// the sensors moves.
    pub fn perturbed(&self, p: &Perturbation) -> Result<Self, GeometryError> {
        let mut g = self.clone();
        g.perturbation = *p;
        g.place()?;
        Ok(g)
    }

    /// The perturbation this geometry carries.
    pub fn perturbation(&self) -> Perturbation {
        self.perturbation
    }

    /// What was decided, for the report.
    pub fn report(&self) -> &GeometryReport {
        &self.report
    }

    /// The mapping in use.
    pub fn mapping(&self) -> Mapping {
        self.mapping
    }

    /// The conductor the laser is aimed at.
    pub fn laser_conductor(&self) -> usize {
        self.laser
    }

    /// Number of conductors.
    pub fn conductors(&self) -> usize {
        self.plane_y.len()
    }

    /// Mean laser range after the perturbation, metres.
    pub fn range_m(&self) -> f64 {
        self.report.range.mean_m + self.perturbation.range_offset_m
    }

    /// Horizontal offset of conductor `c`'s plane from the laser conductor's, metres
    /// (+ = farther from the camera).
    pub fn plane_offset_m(&self, c: usize) -> f64 {
        self.plane_y[c] - self.laser_point.y
    }

    /// The camera pose on a frame (camera centre at the origin of the span frame); `None`
    /// when the frame has no usable attitude.
    pub fn pose(&self, frame: usize) -> Option<Pose> {
        let [pitch, yaw] = (*self.attitudes.get(frame)?)?;
        Some(self.pose_from(pitch, yaw))
    }

    fn pose_from(&self, pitch_rad: f64, yaw_rad: f64) -> Pose {
        let p = &self.perturbation;
        Pose::from_angles(
            Point3::origin(),
            world_azimuth_rad(yaw_rad, self.span_azimuth_rad) + p.azimuth_offset_rad,
            pitch_rad + p.pitch_offset_rad,
            0.0,
        )
    }

    /// Recomputes the laser point, the planes and the IPM rotation from the readings and the
    /// perturbation.
    fn place(&mut self) -> Result<(), GeometryError> {
        let p = self.perturbation;
        let mut sum = Vector3::zeros();
        for [r, pitch, yaw] in &self.readings {
            let az = world_azimuth_rad(*yaw, self.span_azimuth_rad) + p.azimuth_offset_rad;
            let f = direction_from_angles(az, pitch + p.pitch_offset_rad);
            sum += f * (r + p.range_offset_m);
        }
        let laser = sum / self.readings.len() as f64;
        if laser.y <= 0.0 {
            return Err(PlaneError::LaserBehindCamera { behind_m: -laser.y }.into());
        }
        self.laser_point = laser;
        let first_pose = self
            .pose(self.first_frame)
            .expect("first frame has attitude");
        let mut reports = Vec::with_capacity(self.specs.len());
        for (c, spec) in self.specs.iter().enumerate() {
            let y = match *spec {
                PlaneSpec::Laser | PlaneSpec::SameAsLaser => laser.y,
                PlaneSpec::OffsetFromLaser { offset_m } => laser.y + offset_m,
                PlaneSpec::Range { range_m, pixel_px } => {
                    let d_cam = self.intrinsics.unproject(pixel_px).normalize();
                    let d = first_pose.camera_to_world_dir(&d_cam);
                    d.y * (range_m + p.range_offset_m)
                }
            };
            if y <= 0.0 {
                return Err(PlaneError::NotInFront {
                    conductor: c,
                    distance_m: y,
                    spec: *spec,
                }
                .into());
            }
            self.plane_y[c] = y;
            reports.push(PlaneReport {
                conductor: c,
                spec: *spec,
                distance_m: y,
                offset_from_laser_m: y - laser.y,
                basis: spec.describe(),
            });
        }
        self.report.planes = reports;
        self.report.laser_point_m = [laser.x, laser.y, laser.z];
        if let Some(base) = &self.ipm_base {
            let mut st = base.clone();
            // The IPM's own angles come from the image; only what it took from the gimbal
            // moves with the gimbal.
            if st.report.pitch_source == PitchSource::Gimbal {
                st.pitch_rad += p.pitch_offset_rad;
            }
            if st.report.yaw_source == YawSource::SpanAzimuth {
                let (s, c) = (-p.azimuth_offset_rad).sin_cos();
                let [x, z] = st.span_level;
                st.span_level = [x * c - z * s, x * s + z * c];
            }
            st.rotation = ipm::yaw_rotation(st.span_level) * ipm::level_rotation(st.pitch_rad);
            st.report.pitch_deg = st.pitch_rad.to_degrees();
            st.report.homography = homography_of(&self.intrinsics, &st.rotation);
            self.report.ipm = Some(st.report.clone());
            self.ipm = Some(st);
        }
        Ok(())
    }
}

/// The pixel where the (not necessarily monotone) sequence `xs` first crosses `x`.
fn pixel_at(xs: &[f64], px: &[[f64; 2]], x: f64) -> Option<[f64; 2]> {
    for i in 1..xs.len() {
        let (a, b) = (xs[i - 1], xs[i]);
        if (a <= x && x <= b) || (b <= x && x <= a) {
            let w = if b != a { (x - a) / (b - a) } else { 0.0 };
            return Some([
                px[i - 1][0] + w * (px[i][0] - px[i - 1][0]),
                px[i - 1][1] + w * (px[i][1] - px[i - 1][1]),
            ]);
        }
    }
    None
}

fn homography_of(k: &Intrinsics, r: &Rotation3<f64>) -> [[f64; 3]; 3] {
    let h = homography::Homography::from_rotation(k, r)
        .normalized()
        .matrix;
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = h[(i, j)];
        }
    }
    out
}

/// Evenly spaced tracked frames of every conductor: `(conductor, frame, points)`.
fn sample_curves<'a>(
    input: &ClipInput<'a>,
    per_conductor: usize,
) -> Vec<(usize, usize, &'a [[f64; 2]])> {
    let mut out = Vec::new();
    for (c, track) in input.centrelines.iter().enumerate() {
        let tracked: Vec<usize> = (0..track.len()).filter(|&f| track[f].is_some()).collect();
        if tracked.is_empty() {
            continue;
        }
        let n = per_conductor.min(tracked.len());
        for k in 0..n {
            let f = tracked[k * tracked.len() / n];
            if let Some(p) = &track[f] {
                out.push((c, f, p.as_slice()));
            }
        }
    }
    out
}
