//! The three mappings of a centreline into its span plane, and the local scale and pixel
//! look-ups the uncertainty and the report need.

use super::{pixel_at, ClipGeometry};
use crate::{ipm, Mapping, SpanPoint};
use gallop_camera::Pose;
use nalgebra::Vector3;

impl ClipGeometry {
    /// Maps one centreline (distorted pixels) of conductor `c` on frame `frame` into its span
    /// plane. Points whose ray misses the plane are dropped; `None` when the frame has no
    /// attitude or fewer than two points map.
    pub fn map(&self, c: usize, frame: usize, points_px: &[[f64; 2]]) -> Option<Vec<SpanPoint>> {
        let pose = self.pose(frame)?;
        let y_c = *self.plane_y.get(c)?;
        let out: Vec<SpanPoint> = match self.mapping {
            Mapping::SpanPlane => {
                // The camera-to-world rotation once per frame, and the 3x3 product written
                // out: this loop runs for every point of every frame of every Monte-Carlo
                // replicate, and nalgebra's generic product is several times slower here.
                let m = pose.world_to_camera.matrix();
                let r = [
                    [m[(0, 0)], m[(1, 0)], m[(2, 0)]],
                    [m[(0, 1)], m[(1, 1)], m[(2, 1)]],
                    [m[(0, 2)], m[(1, 2)], m[(2, 2)]],
                ];
                let mut out = Vec::with_capacity(points_px.len());
                for p in points_px {
                    let [x, y] = self.intrinsics.normalize(*p);
                    let d = Vector3::new(
                        r[0][0] * x + r[0][1] * y + r[0][2],
                        r[1][0] * x + r[1][1] * y + r[1][2],
                        r[2][0] * x + r[2][1] * y + r[2][2],
                    );
                    out.extend(self.plane_point(&d, y_c));
                }
                out
            }
            Mapping::Pixel => {
                let f = pose.forward();
                if f.y <= 1e-6 {
                    return None;
                }
                // Distance along the optical axis to the conductor's plane: the laser range
                // for the laser conductor.
                let z_axis = y_c / f.y;
                let axis_height = z_axis * f.z;
                let axis_x = z_axis * f.x - self.laser_point.x;
                points_px
                    .iter()
                    .map(|p| {
                        let n = self.intrinsics.normalize(*p);
                        SpanPoint {
                            x_m: axis_x + n[0] * z_axis,
                            z_m: axis_height - n[1] * z_axis,
                        }
                    })
                    .collect()
            }
            Mapping::IpmElt => self.elt_map(&pose, y_c, points_px)?,
        };
        (out.len() >= 2).then_some(out)
    }

    pub(super) fn span_plane_point(
        &self,
        pose: &Pose,
        y_c: f64,
        px: [f64; 2],
    ) -> Option<SpanPoint> {
        self.plane_point(
            &pose.camera_to_world_dir(&self.intrinsics.unproject(px)),
            y_c,
        )
    }

    /// Where a world-frame ray direction from the camera meets the plane `y = y_c`.
    fn plane_point(&self, d: &Vector3<f64>, y_c: f64) -> Option<SpanPoint> {
        if d.y <= 1e-9 * d.norm() {
            return None;
        }
        let s = y_c / d.y;
        let q = d * s;
        (q.x.is_finite() && q.z.is_finite()).then(|| SpanPoint {
            x_m: q.x - self.laser_point.x,
            z_m: q.z,
        })
    }

    /// IPM (+ yaw compensation) then the equidistant linear transform, see [`crate::ipm`].
    fn elt_map(&self, pose: &Pose, y_c: f64, points_px: &[[f64; 2]]) -> Option<Vec<SpanPoint>> {
        let st = self.ipm.as_ref()?;
        let r = &st.rotation;
        // Virtual (IPM) normalised coordinates of each point.
        let mut xs = Vec::with_capacity(points_px.len());
        let mut ys = Vec::with_capacity(points_px.len());
        let mut px = Vec::with_capacity(points_px.len());
        for p in points_px {
            let v = r * self.intrinsics.unproject(*p);
            if v.z > 1e-9 {
                xs.push(v.x / v.z);
                ys.push(v.y / v.z);
                px.push(*p);
            }
        }
        if xs.len() < 2 {
            return None;
        }
        let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let k = self.elt_sections;
        // Section depths: where the section's conductor pixel meets the span plane placed by
        // the laser range and the gimbal attitude, as a depth of the virtual camera.
        let mut centres = Vec::with_capacity(k);
        let mut depths = Vec::with_capacity(k);
        for s in 0..k {
            let xk = lo + (hi - lo) * (s as f64 + 0.5) / k as f64;
            let Some(pk) = pixel_at(&xs, &px, xk) else {
                continue;
            };
            let d = pose.camera_to_world_dir(&self.intrinsics.unproject(pk));
            if d.y <= 1e-9 * d.norm() {
                continue;
            }
            let q = d * (y_c / d.y);
            let depth = (r * (pose.world_to_camera * q)).z;
            if depth > 0.0 && depth.is_finite() {
                centres.push(xk);
                depths.push(depth);
            }
        }
        if centres.is_empty() {
            return None;
        }
        let laser_virtual = r * (pose.world_to_camera * self.laser_point);
        Some(
            xs.iter()
                .zip(&ys)
                .map(|(x, y)| {
                    let s = ipm::interp_clamped(&centres, &depths, *x);
                    SpanPoint {
                        x_m: x * s - laser_virtual.x,
                        z_m: -y * s,
                    }
                })
                .collect(),
        )
    }

    /// Metres of height per pixel of image v at a pixel of conductor `c` on `frame` (the
    /// local vertical scale, for first-order propagation): the exact span-plane derivative,
    /// or `range / f_y` for the pixel mapping.
    pub fn vertical_scale_m_per_px(&self, c: usize, frame: usize, px: [f64; 2]) -> Option<f64> {
        let pose = self.pose(frame)?;
        let y_c = *self.plane_y.get(c)?;
        match self.mapping {
            Mapping::Pixel => {
                let f = pose.forward();
                (f.y > 1e-6).then(|| y_c / f.y / self.intrinsics.fy)
            }
            _ => {
                let a = self.span_plane_point(&pose, y_c, [px[0], px[1] - 0.5])?;
                let b = self.span_plane_point(&pose, y_c, [px[0], px[1] + 0.5])?;
                Some((a.z_m - b.z_m).abs())
            }
        }
    }

    /// The pixel of a centreline at span station `x_m` (as mapped on that frame), by linear
    /// interpolation between the two points that bracket it.
    pub fn pixel_at_station(
        &self,
        c: usize,
        frame: usize,
        points_px: &[[f64; 2]],
        x_m: f64,
    ) -> Option<[f64; 2]> {
        let mapped = self.map(c, frame, points_px)?;
        // `map` drops points whose ray misses; rebuild the pairs for the span-plane case.
        if mapped.len() != points_px.len() {
            return None;
        }
        let xs: Vec<f64> = mapped.iter().map(|p| p.x_m).collect();
        pixel_at(&xs, points_px, x_m)
    }
}
