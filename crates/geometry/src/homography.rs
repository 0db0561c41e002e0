//! Plane-to-plane projective maps (3x3 homographies) on pixel or normalised coordinates.
//!
//! The IPM of the paper (§3.6.1 step 3) is such a map; it is also how a known planar scene is
//! checked in the tests. nalgebra provides the linear algebra; the small wrapper keeps the
//! homogeneous divide (and the point-at-infinity case) in one place.

use gallop_camera::Intrinsics;
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};

/// A homography `p' ~ H p` on homogeneous 2D points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography {
    /// The matrix, defined up to scale.
    pub matrix: Matrix3<f64>,
}

impl Homography {
    /// The identity map.
    pub fn identity() -> Self {
        Homography {
            matrix: Matrix3::identity(),
        }
    }

    /// The homography induced on pixels by turning a pinhole camera about its centre:
    /// `K R K^-1`, where `R` takes the original camera frame to the new one. A pure rotation
    /// keeps depth order, so this is the exact "virtual camera" map (no scene assumption).
    pub fn from_rotation(intrinsics: &Intrinsics, rotation: &Rotation3<f64>) -> Self {
        let k = camera_matrix(intrinsics);
        let k_inv = camera_matrix_inverse(intrinsics);
        Homography {
            matrix: k * rotation.matrix() * k_inv,
        }
    }

    /// Maps a point; `None` when it goes to infinity (on the map's vanishing line).
    pub fn apply(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let q = self.matrix * Vector3::new(p[0], p[1], 1.0);
        (q.z.abs() > 1e-12 * (q.x.abs() + q.y.abs()).max(1.0))
            .then(|| [q.x / q.z, q.y / q.z])
            .filter(|r| r[0].is_finite() && r[1].is_finite())
    }

    /// Maps a homogeneous point (kept homogeneous, so points at infinity are fine).
    pub fn apply_homogeneous(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.matrix * p
    }

    /// The inverse map, if the matrix is invertible.
    pub fn inverse(&self) -> Option<Self> {
        self.matrix
            .try_inverse()
            .map(|matrix| Homography { matrix })
    }

    /// `self` after `first`: `p -> self(first(p))`.
    pub fn after(&self, first: &Homography) -> Self {
        Homography {
            matrix: self.matrix * first.matrix,
        }
    }

    /// The same map scaled so that `H[2][2] = 1` (when that entry is not ~0), for comparing.
    pub fn normalized(&self) -> Self {
        let s = self.matrix[(2, 2)];
        if s.abs() > 1e-12 {
            Homography {
                matrix: self.matrix / s,
            }
        } else {
            let n = self.matrix.norm();
            Homography {
                matrix: self.matrix / n,
            }
        }
    }

    /// Direct linear transform from four or more point pairs `(from, to)`, with Hartley's
    /// normalisation (centroid to the origin, mean distance sqrt 2) so the SVD is well
    /// conditioned for pixel-sized coordinates. `None` for fewer than four pairs or a
    /// degenerate (collinear) set.
    pub fn from_correspondences(pairs: &[([f64; 2], [f64; 2])]) -> Option<Self> {
        if pairs.len() < 4 {
            return None;
        }
        let from: Vec<[f64; 2]> = pairs.iter().map(|p| p.0).collect();
        let to: Vec<[f64; 2]> = pairs.iter().map(|p| p.1).collect();
        let t_from = hartley(&from)?;
        let t_to = hartley(&to)?;
        let mut a = DMatrix::<f64>::zeros(2 * pairs.len(), 9);
        for (i, (p, q)) in pairs.iter().enumerate() {
            let p = t_from * Vector3::new(p[0], p[1], 1.0);
            let q = t_to * Vector3::new(q[0], q[1], 1.0);
            let (x, y, w) = (p.x, p.y, p.z);
            let (u, v, s) = (q.x, q.y, q.z);
            let r0 = [0.0, 0.0, 0.0, -s * x, -s * y, -s * w, v * x, v * y, v * w];
            let r1 = [s * x, s * y, s * w, 0.0, 0.0, 0.0, -u * x, -u * y, -u * w];
            for j in 0..9 {
                a[(2 * i, j)] = r0[j];
                a[(2 * i + 1, j)] = r1[j];
            }
        }
        // The null vector of A: the right singular vector of the smallest singular value.
        let ata = a.transpose() * &a;
        let eig = ata.symmetric_eigen();
        let (imin, _) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let h = eig.eigenvectors.column(imin);
        let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        // Degenerate configurations leave a second (near) null vector; reject them.
        let mut sorted: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        if sorted[1] <= 1e-10 * sorted[8].max(1e-300) {
            return None;
        }
        let m = t_to.try_inverse()? * hn * t_from;
        Some(Homography { matrix: m }.normalized())
    }
}

/// The pinhole matrix `K` of a set of intrinsics (distortion not included).
pub fn camera_matrix(k: &Intrinsics) -> Matrix3<f64> {
    Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0)
}

/// `K^-1`.
pub fn camera_matrix_inverse(k: &Intrinsics) -> Matrix3<f64> {
    Matrix3::new(
        1.0 / k.fx,
        0.0,
        -k.cx / k.fx,
        0.0,
        1.0 / k.fy,
        -k.cy / k.fy,
        0.0,
        0.0,
        1.0,
    )
}

/// Hartley normalisation matrix for a point set; `None` if all points coincide.
fn hartley(points: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let mean_d = points
        .iter()
        .map(|p| (p[0] - cx).hypot(p[1] - cy))
        .sum::<f64>()
        / n;
    if mean_d <= 1e-12 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_d;
    Some(Matrix3::new(
        s,
        0.0,
        -s * cx,
        0.0,
        s,
        -s * cy,
        0.0,
        0.0,
        1.0,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use gallop_camera::Distortion;

    #[test]
    fn dlt_recovers_a_known_homography() {
        let truth = Homography {
            matrix: Matrix3::new(1.2, 0.1, 30.0, -0.05, 0.9, 12.0, 2e-4, -1e-4, 1.0),
        };
        let pts = [
            [0.0, 0.0],
            [1279.0, 0.0],
            [1279.0, 719.0],
            [0.0, 719.0],
            [640.0, 360.0],
            [100.0, 500.0],
        ];
        let pairs: Vec<_> = pts.iter().map(|p| (*p, truth.apply(*p).unwrap())).collect();
        let h = Homography::from_correspondences(&pairs).unwrap();
        assert_relative_eq!(h.matrix, truth.normalized().matrix, epsilon = 1e-8);
        for p in pts {
            let a = h.apply(p).unwrap();
            let b = truth.apply(p).unwrap();
            assert!((a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6);
        }
        let back = h.inverse().unwrap().after(&h).normalized();
        assert_relative_eq!(back.matrix, Matrix3::identity(), epsilon = 1e-9);
    }

    #[test]
    fn dlt_rejects_degenerate_input() {
        let collinear: Vec<_> = (0..5)
            .map(|i| ([i as f64, 2.0 * i as f64], [i as f64, 0.0]))
            .collect();
        assert!(Homography::from_correspondences(&collinear).is_none());
        assert!(Homography::from_correspondences(&collinear[..3]).is_none());
    }

    #[test]
    fn rotation_homography_matches_reprojection() {
        let k = Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Distortion::default());
        let r = Rotation3::from_euler_angles(0.3, -0.2, 0.05);
        let h = Homography::from_rotation(&k, &r);
        // A world direction seen by the camera, then by the turned camera.
        let d = Vector3::new(0.1, -0.05, 1.0);
        let p0 = k.project_camera(&d).unwrap();
        let p1 = k.project_camera(&(r * d)).unwrap();
        let q = h.apply(p0).unwrap();
        assert!((q[0] - p1[0]).abs() < 1e-9 && (q[1] - p1[1]).abs() < 1e-9);
        // A direction that the turned camera sees parallel to its image plane (at infinity)
        // comes back as None.
        let side = r.inverse() * Vector3::new(1.0, 0.0, 0.0);
        let side = if side.z < 0.0 { -side } else { side };
        let p = k
            .project_camera(&side)
            .expect("in front of the original camera");
        assert!(h.apply(p).is_none());
    }
}
