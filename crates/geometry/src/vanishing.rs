//! The vanishing point of the conductors (paper §3.6.1 step 1) and the angles it gives.
//!
//! Every conductor lies in a vertical plane parallel to the span, and the phases of one span
//! (and its ground wires) are parallel, so their images converge on one vanishing point. The
//! paper clusters line features with Moghadam's statistical algorithm; any robust estimator
//! with a stated uncertainty will do, and this one works in 3D so that a vanishing point at
//! infinity (a camera that faces the span squarely) needs no special case:
//!
//! 1. each centreline is undistorted and fitted with a straight line by total least squares;
//!    the line and the camera centre span a plane whose unit normal `n` is the line's
//!    homogeneous coefficients in normalised image coordinates;
//! 2. the common 3D direction `d` minimises `sum rho(n_i . d)` over unit vectors: the smallest
//!    eigenvector of the weighted scatter of normals, re-weighted with Tukey's biweight on the
//!    residual (a robust M-estimate; lines that do not point at the cluster get weight 0);
//! 3. the uncertainty of `d` is a block bootstrap over frames plus, with three or more
//!    conductors, a delete-one-conductor jackknife (which sees the systematic differences
//!    between conductors that the frame bootstrap cannot).
//!
//! A sagging conductor's chord is not horizontal, so its vanishing point sits above or below
//! the horizon by about its chord slope. Every such direction still lies in the span's
//! vertical plane, so its *azimuth* is the span's azimuth exactly; the pitch the paper reads
//! from `v_v` carries the chord slope as an error (which the IPM iteration removes, see
//! [`crate::ipm`]).

use gallop_camera::{Intrinsics, Pose};
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A straight-line fit to one centreline on one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineObservation {
    /// Unit normal, in the camera frame, of the plane through the camera centre and the line.
    pub normal: Vector3<f64>,
    /// The conductor it came from.
    pub conductor: usize,
    /// The frame it came from.
    pub frame: usize,
    /// Extent of the fitted points along the line, in normalised image units (~radians).
    pub length: f64,
    /// RMS distance of the points from the line, normalised image units.
    pub rms: f64,
}

/// Fits a line to a distorted-pixel centreline (undistorted first). `None` for fewer than
/// five points or an extent under `min_extent_px` pixels.
pub fn fit_line(
    intrinsics: &Intrinsics,
    points_px: &[[f64; 2]],
    conductor: usize,
    frame: usize,
    min_extent_px: f64,
) -> Option<LineObservation> {
    if points_px.len() < 5 {
        return None;
    }
    let pts: Vec<[f64; 2]> = points_px.iter().map(|p| intrinsics.normalize(*p)).collect();
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // Principal direction of the 2x2 scatter.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (ey, ex) = theta.sin_cos();
    let (a, b) = (-ey, ex);
    let c = -(a * cx + b * cy);
    let along: Vec<f64> = pts
        .iter()
        .map(|p| (p[0] - cx) * ex + (p[1] - cy) * ey)
        .collect();
    let lo = along.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = along.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let length = hi - lo;
    let extent_px = length * intrinsics.fx.min(intrinsics.fy);
    if extent_px.is_nan() || extent_px < min_extent_px {
        return None;
    }
    let rms = (pts
        .iter()
        .map(|p| (a * p[0] + b * p[1] + c).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let normal = Vector3::new(a, b, c).normalize();
    normal
        .iter()
        .all(|v| v.is_finite())
        .then_some(LineObservation {
            normal,
            conductor,
            frame,
            length,
            rms,
        })
}

/// The estimated vanishing direction and its uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VanishingPoint {
    /// Unit direction in the camera frame (OpenCV axes) of the lines' common 3D direction,
    /// oriented towards the image right (`x > 0`; towards the scene when the lines are seen
    /// end-on).
    pub direction_cam: [f64; 3],
    /// The vanishing point in undistorted pixel coordinates; `None` when it lies at infinity
    /// (the direction is parallel to the image plane) or behind the camera.
    pub pixel: Option<[f64; 2]>,
    /// Covariance of `direction_cam` (3x3, rank 2: it lives in the tangent plane).
    pub covariance: [[f64; 3]; 3],
    /// Lines offered to the estimator.
    pub lines: usize,
    /// Lines whose final robust weight is > 0.
    pub inliers: usize,
    /// Conductors that contributed lines.
    pub conductors: usize,
    /// Robust scale of the residuals (sine of the angle between a line's plane and the
    /// direction), after the fit.
    pub residual_scale: f64,
}

/// Why no vanishing point could be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VanishingPointError {
    /// Too few usable lines.
    #[error("only {0} usable conductor line(s); at least 2 are needed")]
    TooFewLines(usize),
    /// The lines do not constrain a single direction (all in one plane through the camera).
    #[error("the conductor lines are (nearly) the same line, so they do not fix a direction; this needs two or more conductors (or a ground wire) or the span azimuth")]
    Degenerate,
}

/// Options of the vanishing-point estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VanishingPointOptions {
    /// Bootstrap replicates for the uncertainty.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub seed: u64,
    /// Tukey biweight tuning constant, in robust standard deviations.
    pub tukey_c: f64,
}

impl Default for VanishingPointOptions {
    fn default() -> Self {
        VanishingPointOptions {
            bootstrap: 64,
            seed: 0x5eed_0f7a,
            tukey_c: 4.685,
        }
    }
}

/// Robust vanishing direction of a set of lines (see the module doc).
pub fn estimate(
    lines: &[LineObservation],
    intrinsics: &Intrinsics,
    opts: &VanishingPointOptions,
) -> Result<VanishingPoint, VanishingPointError> {
    if lines.len() < 2 {
        return Err(VanishingPointError::TooFewLines(lines.len()));
    }
    let all: Vec<usize> = (0..lines.len()).collect();
    let (d, weights, scale) = robust_direction(lines, &all, None, opts.tukey_c)?;
    let d = orient(d);

    // Block bootstrap over frames: lines of one frame move together (shared attitude noise,
    // galloping phase), so frames, not lines, are resampled.
    let mut frames: Vec<usize> = lines.iter().map(|l| l.frame).collect();
    frames.sort_unstable();
    frames.dedup();
    let mut by_frame: Vec<Vec<usize>> = vec![Vec::new(); frames.len()];
    for (i, l) in lines.iter().enumerate() {
        let f = frames.binary_search(&l.frame).expect("frame listed");
        by_frame[f].push(i);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut cov = Matrix3::zeros();
    let mut reps = 0usize;
    if frames.len() >= 3 {
        for _ in 0..opts.bootstrap {
            let mut idx = Vec::with_capacity(lines.len());
            for _ in 0..frames.len() {
                idx.extend_from_slice(&by_frame[rng.random_range(0..frames.len())]);
            }
            if let Ok((db, _, _)) = robust_direction(lines, &idx, Some(d), opts.tukey_c) {
                let db = if db.dot(&d) < 0.0 { -db } else { db };
                let e = db - d;
                cov += e * e.transpose();
                reps += 1;
            }
        }
        if reps > 1 {
            cov /= (reps - 1) as f64;
        }
    }
    // Delete-one-conductor jackknife.
    let mut conductors: Vec<usize> = lines.iter().map(|l| l.conductor).collect();
    conductors.sort_unstable();
    conductors.dedup();
    if conductors.len() >= 3 {
        let g = conductors.len() as f64;
        let mut jack = Matrix3::zeros();
        let mut ok = 0usize;
        for &c in &conductors {
            let idx: Vec<usize> = (0..lines.len())
                .filter(|&i| lines[i].conductor != c)
                .collect();
            if let Ok((dj, _, _)) = robust_direction(lines, &idx, Some(d), opts.tukey_c) {
                let dj = if dj.dot(&d) < 0.0 { -dj } else { dj };
                let e = dj - d;
                jack += e * e.transpose();
                ok += 1;
            }
        }
        if ok == conductors.len() {
            cov += jack * ((g - 1.0) / g);
        }
    }
    // Project onto the tangent plane (the unit constraint removes the radial part).
    let p = Matrix3::identity() - d * d.transpose();
    let cov = p * cov * p;
    let pixel = (d.z > 1e-9 * d.norm()).then(|| {
        [
            intrinsics.cx + intrinsics.fx * d.x / d.z,
            intrinsics.cy + intrinsics.fy * d.y / d.z,
        ]
    });
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = cov[(i, j)];
        }
    }
    Ok(VanishingPoint {
        direction_cam: [d.x, d.y, d.z],
        pixel,
        covariance: c,
        lines: lines.len(),
        inliers: weights.iter().filter(|w| **w > 0.0).count(),
        conductors: conductors.len(),
        residual_scale: scale,
    })
}

/// IRLS with Tukey's biweight. Returns the direction, the final weights and robust scale.
fn robust_direction(
    lines: &[LineObservation],
    idx: &[usize],
    start: Option<Vector3<f64>>,
    tukey_c: f64,
) -> Result<(Vector3<f64>, Vec<f64>, f64), VanishingPointError> {
    if idx.len() < 2 {
        return Err(VanishingPointError::TooFewLines(idx.len()));
    }
    let mut w = vec![1.0; idx.len()];
    let (ls, gap) = smallest_eigenvector(lines, idx, &w);
    if gap < 1e-10 {
        return Err(VanishingPointError::Degenerate);
    }
    // IRLS only finds the nearest minimum, and the least-squares start can be dragged far
    // off by a few wrong lines; the least-median-of-squares candidate is safe up to half
    // outliers. Bootstrap replicates start from the full-data answer instead.
    let mut d = match start {
        Some(s) => s,
        None => lmeds_start(lines, idx).unwrap_or(ls),
    };
    let mut scale = 0.0;
    for _ in 0..30 {
        let r: Vec<f64> = idx.iter().map(|&i| lines[i].normal.dot(&d)).collect();
        let mut abs: Vec<f64> = r.iter().map(|v| v.abs()).collect();
        abs.sort_by(f64::total_cmp);
        // Floor: one micro-radian, far below any real image noise, keeps exact data finite.
        scale = (1.4826 * abs[abs.len() / 2]).max(1e-6);
        for (wi, ri) in w.iter_mut().zip(&r) {
            let u = ri / (tukey_c * scale);
            *wi = if u.abs() < 1.0 {
                (1.0 - u * u).powi(2)
            } else {
                0.0
            };
        }
        if w.iter().filter(|v| **v > 0.0).count() < 2 {
            return Err(VanishingPointError::TooFewLines(
                w.iter().filter(|v| **v > 0.0).count(),
            ));
        }
        let (dn, gap) = smallest_eigenvector(lines, idx, &w);
        if gap < 1e-10 {
            return Err(VanishingPointError::Degenerate);
        }
        let dn = if dn.dot(&d) < 0.0 { -dn } else { dn };
        let change = (dn - d).norm();
        d = dn;
        if change < 1e-12 {
            break;
        }
    }
    Ok((d, w, scale))
}

/// The direction common to two lines' planes (`n_i x n_j`) that has the least median
/// residual over all lines; pairs are taken all, or a deterministic sample of 3000.
fn lmeds_start(lines: &[LineObservation], idx: &[usize]) -> Option<Vector3<f64>> {
    let m = idx.len();
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    if m * (m - 1) / 2 <= 3000 {
        for a in 0..m {
            for b in a + 1..m {
                pairs.push((a, b));
            }
        }
    } else {
        let mut rng = ChaCha8Rng::seed_from_u64(m as u64);
        for _ in 0..3000 {
            let a = rng.random_range(0..m);
            let b = rng.random_range(0..m);
            if a != b {
                pairs.push((a, b));
            }
        }
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut r = vec![0.0; m];
    for (a, b) in pairs {
        let c = lines[idx[a]].normal.cross(&lines[idx[b]].normal);
        let norm = c.norm();
        // Two (nearly) identical planes give no direction.
        if norm < 1e-9 {
            continue;
        }
        let c = c / norm;
        for (k, &i) in idx.iter().enumerate() {
            r[k] = lines[i].normal.dot(&c).abs();
        }
        r.sort_by(f64::total_cmp);
        let med = r[m / 2];
        if best.is_none_or(|(bm, _)| med < bm) {
            best = Some((med, c));
        }
    }
    best.map(|(_, c)| c)
}

/// Smallest eigenvector of `sum w n n^T` and the relative gap between the two smallest
/// eigenvalues and the largest (small gap = the lines do not fix a direction).
fn smallest_eigenvector(
    lines: &[LineObservation],
    idx: &[usize],
    w: &[f64],
) -> (Vector3<f64>, f64) {
    let mut m = Matrix3::zeros();
    for (k, &i) in idx.iter().enumerate() {
        let n = lines[i].normal;
        m += n * n.transpose() * w[k];
    }
    let eig = SymmetricEigen::new(m);
    let mut order = [0usize, 1, 2];
    order.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
    let d = eig.eigenvectors.column(order[0]).into_owned().normalize();
    let l_max = eig.eigenvalues[order[2]].max(1e-300);
    (d, eig.eigenvalues[order[1]] / l_max)
}

/// Towards the image right, or into the scene for a direction seen end-on.
fn orient(d: Vector3<f64>) -> Vector3<f64> {
    let flip = if d.x.abs() > 1e-3 * d.norm() {
        d.x < 0.0
    } else {
        d.z < 0.0
    };
    if flip {
        -d
    } else {
        d
    }
}

impl VanishingPoint {
    /// The direction as a vector.
    pub fn direction(&self) -> Vector3<f64> {
        Vector3::from(self.direction_cam)
    }

    /// The covariance as a matrix.
    pub fn covariance_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.covariance[i][j])
    }

    /// The paper's angles (§3.6.1 step 2): pitch `θ = arctan((v_v - c_y) / f_y)` and yaw
    /// `γ = arctan((u_v - c_x) / f_x · cos θ)`, from the homogeneous direction so a point at
    /// infinity gives γ = ±90° (and an undefined θ, shown by its standard deviation).
    pub fn paper_angles(&self) -> PaperAngles {
        let f = |d: &Vector3<f64>| -> [f64; 2] {
            // The formulas treat the VP as a line direction: pick the orientation with z >= 0.
            let d = if d.z < 0.0 { -d } else { *d };
            let theta = d.y.atan2(d.z);
            let gamma = (d.x * theta.cos()).atan2(d.z);
            [theta, gamma]
        };
        let d = self.direction();
        let [theta, gamma] = f(&d);
        let sig = propagate(&d, &self.covariance_matrix(), |v| {
            let [t, g] = f(v);
            [wrap_pi(t - theta), wrap_pi(g - gamma)]
        });
        PaperAngles {
            pitch_rad: theta,
            yaw_rad: gamma,
            pitch_sigma_rad: sig[0],
            yaw_sigma_rad: sig[1],
        }
    }

    /// The span azimuth in the gimbal's frame (what `span_azimuth_deg` would say), from the
    /// direction and the camera attitude (`pitch`, gimbal `yaw`, level roll), with its
    /// standard deviation from the direction's covariance. The direction is oriented to the
    /// image right, so tower A is taken on the image left.
    pub fn span_azimuth_rad(&self, pitch_rad: f64, yaw_rad: f64) -> (f64, f64) {
        let pose = Pose::from_angles(Point3::origin(), yaw_rad, pitch_rad, 0.0);
        let az = |v: &Vector3<f64>| {
            let g = pose.camera_to_world_dir(v);
            g.x.atan2(g.y)
        };
        let d = self.direction();
        let a = az(&d);
        let s = propagate(&d, &self.covariance_matrix(), |v| [wrap_pi(az(v) - a), 0.0]);
        (a, s[0])
    }
}

/// The vanishing point's pitch and yaw by the paper's formulas.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperAngles {
    /// θ, radians (+ = camera looks up).
    pub pitch_rad: f64,
    /// γ, radians: angle between the optical axis and the conductors' direction, seen from
    /// above (90° when the camera faces the span squarely).
    pub yaw_rad: f64,
    /// Standard deviation of θ from the direction's covariance.
    pub pitch_sigma_rad: f64,
    /// Standard deviation of γ.
    pub yaw_sigma_rad: f64,
}

/// First-order standard deviations of two functions of a unit direction, by central
/// differences along the two tangent axes of the covariance.
fn propagate(
    d: &Vector3<f64>,
    cov: &Matrix3<f64>,
    f: impl Fn(&Vector3<f64>) -> [f64; 2],
) -> [f64; 2] {
    let eig = SymmetricEigen::new(*cov);
    let mut var = [0.0; 2];
    for k in 0..3 {
        let lambda = eig.eigenvalues[k].max(0.0);
        if lambda <= 0.0 {
            continue;
        }
        let e = eig.eigenvectors.column(k).into_owned();
        let h = lambda.sqrt().clamp(1e-9, 1e-2);
        let plus = f(&(d + e * h).normalize());
        let minus = f(&(d - e * h).normalize());
        for i in 0..2 {
            let g = (plus[i] - minus[i]) / (2.0 * h);
            var[i] += g * g * lambda;
        }
    }
    [var[0].sqrt(), var[1].sqrt()]
}

/// Wraps an angle difference into -π..π.
pub(crate) fn wrap_pi(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut x = a % tau;
    if x > std::f64::consts::PI {
        x -= tau;
    } else if x < -std::f64::consts::PI {
        x += tau;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_camera::{Camera, Distortion};

    fn camera(pitch_deg: f64, azimuth_deg: f64) -> Camera {
        Camera {
            intrinsics: Intrinsics::from_sensor(
                1280,
                720,
                12.0,
                5.86e-3,
                Distortion {
                    k1: -0.08,
                    k2: 0.02,
                    p1: 1e-4,
                    p2: -2e-4,
                    k3: 0.0,
                },
            ),
            pose: Pose::from_angles(
                Point3::origin(),
                azimuth_deg.to_radians(),
                pitch_deg.to_radians(),
                0.0,
            ),
        }
    }

    /// Straight horizontal lines along world +x at the given (y, z) offsets, imaged.
    fn lines_along_x(
        cam: &Camera,
        offsets: &[(f64, f64)],
        x0: f64,
        x1: f64,
    ) -> Vec<LineObservation> {
        offsets
            .iter()
            .enumerate()
            .filter_map(|(c, &(y, z))| {
                let pts: Vec<[f64; 2]> = (0..100)
                    .filter_map(|i| {
                        let x = x0 + (x1 - x0) * i as f64 / 99.0;
                        cam.project(&Point3::new(x, y, z))
                            .filter(|p| cam.intrinsics.contains(*p))
                    })
                    .collect();
                fit_line(&cam.intrinsics, &pts, c, 0, 40.0)
            })
            .collect()
    }

    #[test]
    fn known_vanishing_point_of_parallel_lines() {
        // Camera yawed 30° off the perpendicular, pitched up 30°: the VP of +x is finite.
        let cam = camera(30.0, 30.0);
        let offsets = [
            (150.0, 80.0),
            (150.0, 88.0),
            (150.0, 96.0),
            (158.0, 80.0),
            (142.0, 90.0),
        ];
        let lines = lines_along_x(&cam, &offsets, -40.0, 40.0);
        assert_eq!(lines.len(), 5);
        let vp = estimate(&lines, &cam.intrinsics, &VanishingPointOptions::default()).unwrap();
        let truth = cam.pose.world_to_camera * Vector3::x();
        let truth = if truth.x < 0.0 { -truth } else { truth };
        assert!(
            (vp.direction() - truth).norm() < 1e-7,
            "{:?} vs {truth:?}",
            vp.direction_cam
        );
        let px = vp.pixel.expect("finite VP");
        let want = cam.intrinsics.project_camera(&truth).unwrap();
        // Undistorted VP vs the ideal pinhole projection of the direction.
        let want_ideal = cam.intrinsics.undistort_pixel(want);
        assert!(
            (px[0] - want_ideal[0]).abs() < 1e-3,
            "{px:?} {want_ideal:?}"
        );
        // Paper angles: θ is the camera pitch, γ the angle between axis and span (60° here).
        let a = vp.paper_angles();
        assert!((a.pitch_rad - 30f64.to_radians()).abs() < 1e-6, "{a:?}");
        assert!((a.yaw_rad - 60f64.to_radians()).abs() < 1e-6, "{a:?}");
        // Span azimuth in the gimbal frame: a camera at world azimuth 30° with the span at
        // world 90° sees the span at gimbal azimuth 90° if the gimbal's zero is world north.
        let (az, _) = vp.span_azimuth_rad(30f64.to_radians(), 30f64.to_radians());
        assert!(
            (az - 90f64.to_radians()).abs() < 1e-6,
            "{}",
            az.to_degrees()
        );
    }

    #[test]
    fn perpendicular_view_gives_vp_at_infinity() {
        let cam = camera(40.0, 0.0);
        let lines = lines_along_x(
            &cam,
            &[(120.0, 90.0), (120.0, 100.0), (126.0, 95.0)],
            -30.0,
            30.0,
        );
        let vp = estimate(&lines, &cam.intrinsics, &VanishingPointOptions::default()).unwrap();
        assert!(vp.pixel.is_none() || vp.pixel.unwrap()[0].abs() > 1e6);
        let a = vp.paper_angles();
        assert!((a.yaw_rad.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        let (az, _) = vp.span_azimuth_rad(40f64.to_radians(), 0.0);
        assert!((wrap_pi(az - std::f64::consts::FRAC_PI_2)).abs() < 1e-6);
    }

    #[test]
    fn outlier_lines_are_rejected() {
        let cam = camera(25.0, 20.0);
        let mut lines = lines_along_x(
            &cam,
            &[
                (150.0, 70.0),
                (150.0, 76.0),
                (150.0, 82.0),
                (156.0, 70.0),
                (144.0, 76.0),
                (150.0, 88.0),
            ],
            -40.0,
            40.0,
        );
        // A branch-like line in another direction.
        let pts: Vec<[f64; 2]> = (0..50)
            .map(|i| [300.0 + 8.0 * i as f64, 600.0 - 5.0 * i as f64])
            .collect();
        lines.push(fit_line(&cam.intrinsics, &pts, 9, 0, 40.0).unwrap());
        let vp = estimate(&lines, &cam.intrinsics, &VanishingPointOptions::default()).unwrap();
        let truth = cam.pose.world_to_camera * Vector3::x();
        assert!((vp.direction() - truth).norm() < 1e-6);
        assert_eq!(vp.inliers, lines.len() - 1);
    }

    #[test]
    fn noisy_lines_give_an_honest_uncertainty() {
        // Over many noisy repeats the azimuth error should be within ~2 sigma most of the time.
        let cam = camera(30.0, 15.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut within = 0;
        let trials = 40;
        for trial in 0..trials {
            let mut lines = Vec::new();
            for frame in 0..20 {
                for (c, &(y, z)) in [(150.0, 80.0), (150.0, 88.0), (150.0, 96.0)]
                    .iter()
                    .enumerate()
                {
                    let pts: Vec<[f64; 2]> = (0..200)
                        .filter_map(|i| {
                            let x = -40.0 + 80.0 * i as f64 / 199.0;
                            cam.project(&Point3::new(x, y, z)).map(|p| {
                                [
                                    p[0] + rng.random_range(-0.5..0.5),
                                    p[1] + rng.random_range(-0.5..0.5),
                                ]
                            })
                        })
                        .collect();
                    lines.extend(fit_line(&cam.intrinsics, &pts, c, frame, 40.0));
                }
            }
            let opts = VanishingPointOptions {
                seed: trial,
                ..Default::default()
            };
            let vp = estimate(&lines, &cam.intrinsics, &opts).unwrap();
            let (az, sig) = vp.span_azimuth_rad(30f64.to_radians(), 15f64.to_radians());
            assert!(sig > 0.0 && sig < 0.05, "sigma {sig}");
            if wrap_pi(az - std::f64::consts::FRAC_PI_2).abs() < 1.96 * sig {
                within += 1;
            }
        }
        assert!(
            within >= trials * 8 / 10,
            "{within}/{trials} inside the 95 % interval"
        );
    }

    #[test]
    fn one_line_is_not_enough() {
        let cam = camera(30.0, 0.0);
        let lines = lines_along_x(&cam, &[(150.0, 80.0)], -30.0, 30.0);
        assert!(matches!(
            estimate(&lines, &cam.intrinsics, &VanishingPointOptions::default()),
            Err(VanishingPointError::TooFewLines(1))
        ));
        let twice = vec![lines[0], lines[0]];
        assert!(matches!(
            estimate(&twice, &cam.intrinsics, &VanishingPointOptions::default()),
            Err(VanishingPointError::Degenerate)
        ));
    }
}
