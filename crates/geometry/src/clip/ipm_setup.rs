//! The paper's IPM-ELT set-up: the IPM's angles from the vanishing point (or the gimbal),
//! and the pitch iterated until the conductors' chords in the span plane agree with it.

use super::{sample_curves, ClipGeometry, IpmState};
use crate::ipm::{self, IpmReport, PitchSource, YawSource};
use crate::vanishing::VanishingPoint;
use crate::{ClipInput, GeometryError, SpanPoint, VanishingPointUnusable, MAX_VP_PITCH_SIGMA_DEG};
use gallop_imgproc::stats::median_in_place;
use nalgebra::Vector3;

impl ClipGeometry {
    /// The paper's IPM-ELT set-up: angles from the vanishing point, fallbacks, iteration.
    pub(super) fn solve_ipm(
        &mut self,
        input: &ClipInput,
        vp: Option<&VanishingPoint>,
    ) -> Result<(), GeometryError> {
        let gimbal_pitch = self.median_attitude[0];
        let angles = vp.map(|v| v.paper_angles());
        let vp_pitch_ok = angles.is_some_and(|a| {
            a.pitch_sigma_rad.to_degrees() < MAX_VP_PITCH_SIGMA_DEG
                && a.yaw_rad.abs() < 85f64.to_radians()
        });
        let (mut pitch, pitch_source) = if vp_pitch_ok {
            (
                angles.expect("checked").pitch_rad,
                PitchSource::VanishingPoint,
            )
        } else {
            (gimbal_pitch, PitchSource::Gimbal)
        };
        let span_from_ptz = || {
            let pose = self.pose_from(self.median_attitude[0], self.median_attitude[1]);
            let d = pose.world_to_camera * Vector3::x();
            ipm::span_level_from_direction(&d, gimbal_pitch)
        };
        let (mut span_level, yaw_source) =
            match vp.and_then(|v| ipm::span_level_from_direction(&v.direction(), pitch)) {
                Some(s) => (s, YawSource::VanishingPoint),
                None => (
                    span_from_ptz().ok_or(GeometryError::VanishingPoint(
                        VanishingPointUnusable::LooksAlongSpan,
                    ))?,
                    YawSource::SpanAzimuth,
                ),
            };
        if pitch_source == PitchSource::Gimbal {
            self.report.warnings.push(
                "ipm-elt: the vanishing point does not fix the pitch (it lies at or near infinity: the camera faces the span squarely), so the IPM uses the gimbal pitch"
                    .into(),
            );
        }
        let mut report = IpmReport {
            paper_pitch_deg: angles.map(|a| a.pitch_rad.to_degrees()),
            paper_pitch_sigma_deg: angles.map(|a| a.pitch_sigma_rad.to_degrees()),
            paper_yaw_deg: angles.map(|a| a.yaw_rad.to_degrees()),
            paper_yaw_sigma_deg: angles.map(|a| a.yaw_sigma_rad.to_degrees()),
            pitch_deg: pitch.to_degrees(),
            pitch_source,
            yaw_source,
            span_angle_deg: span_level[0].atan2(span_level[1]).to_degrees(),
            sections: self.elt_sections,
            iterations: 1,
            homography: [[0.0; 3]; 3],
        };
        let set = |geo: &mut ClipGeometry, pitch: f64, span_level: [f64; 2], report: &IpmReport| {
            let rotation = ipm::yaw_rotation(span_level) * ipm::level_rotation(pitch);
            geo.ipm_base = Some(IpmState {
                pitch_rad: pitch,
                span_level,
                report: report.clone(),
                rotation,
            });
            geo.place()
        };
        set(self, pitch, span_level, &report)?;
        if pitch_source == PitchSource::VanishingPoint {
            let d = vp.expect("VP pitch implies a VP").direction();
            let start = pitch;
            let sample = sample_curves(input, 8);
            for it in 2..=8 {
                let slope = self.median_chord_slope(&sample);
                let Some(slope) = slope else { break };
                let Some(next) = ipm::pitch_for_slope(&d, slope, start) else {
                    break;
                };
                let change = (next - pitch).abs();
                pitch = next;
                span_level = ipm::span_level_from_direction(&d, pitch).unwrap_or(span_level);
                report.pitch_deg = pitch.to_degrees();
                report.span_angle_deg = span_level[0].atan2(span_level[1]).to_degrees();
                report.iterations = it;
                set(self, pitch, span_level, &report)?;
                if change < 1e-9 {
                    break;
                }
            }
        }
        Ok(())
    }

    /// Median over sampled curves of the least-squares chord slope dz/dx of the conductors
    /// in the span plane that the laser range and the gimbal place (the ELT's metric frame).
    /// It must not be measured in the IPM's own frame: there a pitch error tilts the chord and
    /// the vanishing direction alike, and the slope would say nothing about the pitch.
    fn median_chord_slope(&self, sample: &[(usize, usize, &[[f64; 2]])]) -> Option<f64> {
        let mut slopes: Vec<f64> = sample
            .iter()
            .filter_map(|(c, f, pts)| {
                let pose = self.pose(*f)?;
                let y_c = *self.plane_y.get(*c)?;
                let m: Vec<SpanPoint> = pts
                    .iter()
                    .filter_map(|p| self.span_plane_point(&pose, y_c, *p))
                    .collect();
                if m.len() < 2 {
                    return None;
                }
                let n = m.len() as f64;
                let mx = m.iter().map(|p| p.x_m).sum::<f64>() / n;
                let mz = m.iter().map(|p| p.z_m).sum::<f64>() / n;
                let sxx: f64 = m.iter().map(|p| (p.x_m - mx).powi(2)).sum();
                let sxz: f64 = m.iter().map(|p| (p.x_m - mx) * (p.z_m - mz)).sum();
                (sxx > 0.0).then(|| sxz / sxx)
            })
            .collect();
        (!slopes.is_empty()).then(|| median_in_place(&mut slopes))
    }
}
