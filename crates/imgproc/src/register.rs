//! Direct registration of a frame to a reference frame under a small camera rotation: how far
//! the tripod's shake turned the camera, measured on the whole static background at once.
//!
//! Field backgrounds rarely have corners to follow: a winter sky holds soft clouds and blowing
//! snow, a treeline is a blur at 300 m. Every background pixel with any gradient still says a
//! little about the motion, so the rotation is fitted to all of them together (Gauss-Newton on
//! the brightness difference, Lucas-Kanade's idea applied to the whole image with a rotation
//! model), with a gain and an offset for exposure changes, on a 4x-reduced image (snowflakes
//! and sensor noise average out, sixteen times fewer pixels), with robust weights (what moves
//! on its own, a flake or a bird, is down-weighted) and the conductors masked out. The
//! precision follows from the fit's normal matrix and says whether the background could show
//! the shake at all (a clear sky cannot).
//!
//! Written by hand: image-registration crates fit translations or homographies between two
//! images; this fits three rotation angles of a known pinhole camera, which keeps the model
//! small and well conditioned.

use crate::LumaImage;
use nalgebra::{Matrix5, Rotation3, Vector3, Vector5};

/// Reduction factor of the registered images.
const SCALE: usize = 4;

/// How far from a sample's centre, in full-resolution pixels, a pixel can still move its value
/// or gradient: half a reduced pixel for the block, then one reduced pixel each for the 3x3
/// median, the central-difference gradient and the bilinear look-up in the registered frame.
/// A conductor nearer than this to a sample leaks its own motion into the fitted rotation.
pub const FOOTPRINT_PX: f64 = 3.5 * SCALE as f64;

/// Smallest brightness residual assumed (luma 0..1).
const NOISE_FLOOR: f64 = 0.002;

/// The camera's pinhole at full resolution (distortion is left out: a shake of a fraction of
/// a degree moves the background by pixels, and the distortion's change over pixels is far
/// below the fit's precision).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal lengths, pixels.
    pub fx: f64,
    /// Focal lengths, pixels.
    pub fy: f64,
    /// Principal point, pixels.
    pub cx: f64,
    /// Principal point, pixels.
    pub cy: f64,
}

/// The reference frame, reduced, with the samples the fit uses.
#[derive(Debug, Clone)]
pub struct Reference {
    pinhole: Pinhole,
    width: usize,
    height: usize,
    samples: Vec<Sample>,
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    /// Full-resolution pixel of the sample's centre.
    u_px: f64,
    v_px: f64,
    /// Normalised camera coordinates.
    x: f64,
    y: f64,
    value: f32,
    /// Gradient per full-resolution pixel.
    gu: f64,
    gv: f64,
}

/// One frame's registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// Takes the reference's rays to this frame's (`b = R a`).
    pub rotation: Rotation3<f64>,
    /// Brightness gain and offset of this frame against the reference.
    pub gain: f64,
    /// Brightness offset.
    pub offset: f64,
    /// Samples that took part (not masked, inside the frame).
    pub samples: usize,
    /// Robust standard deviation of the brightness residual.
    pub residual_sigma: f64,
    /// Standard error of the tilt, pan and roll angles, as pixels at the image centre (roll
    /// at the image corner): how well this frame's background fixes its rotation.
    pub sigma_px: [f64; 3],
}

/// A full-resolution predicate: `true` for pixels on something that moves by itself (the
/// conductors), which the fit must not use.
pub type Mask<'a> = &'a dyn Fn(f64, f64) -> bool;

fn reduce(luma: &LumaImage) -> (Vec<f32>, usize, usize) {
    let (w, h) = (luma.width() as usize, luma.height() as usize);
    let (rw, rh) = (w / SCALE, h / SCALE);
    let src = luma.as_raw();
    let mut out = vec![0f32; rw * rh];
    let k = 1.0 / (SCALE * SCALE) as f32;
    // Rows are summed whole first (a loop the compiler vectorises), then in groups of four.
    let mut acc = vec![0f32; rw * SCALE];
    for j in 0..rh {
        acc.fill(0.0);
        for dy in 0..SCALE {
            let row = &src[(j * SCALE + dy) * w..][..rw * SCALE];
            for (a, &x) in acc.iter_mut().zip(row) {
                *a += x;
            }
        }
        for (o, c) in out[j * rw..][..rw].iter_mut().zip(acc.chunks_exact(SCALE)) {
            *o = c.iter().sum::<f32>() * k;
        }
    }
    (median3(&out, rw, rh), rw, rh)
}

/// 3x3 median: a snowflake or a speck of noise, one or two reduced pixels, disappears, while
/// an edge (a branch, a cloud's rim) stays where it is. Each column of three is sorted once
/// and the median of the nine is the median of (the largest low, the median middle, the
/// smallest high) of three neighbouring columns: branch-free min/max over whole rows, which
/// the compiler vectorises.
fn median3(img: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = img.to_vec();
    if w < 3 || h < 3 {
        return out;
    }
    let (mut lo, mut md, mut hi) = (vec![0f32; w], vec![0f32; w], vec![0f32; w]);
    for j in 1..h - 1 {
        let (up, mid, down) = (
            &img[(j - 1) * w..][..w],
            &img[j * w..][..w],
            &img[(j + 1) * w..][..w],
        );
        for i in 0..w {
            let (a, b, c) = (up[i], mid[i], down[i]);
            lo[i] = a.min(b).min(c);
            hi[i] = a.max(b).max(c);
            md[i] = med3(a, b, c);
        }
        let o = &mut out[j * w..][..w];
        for i in 1..w - 1 {
            let l = lo[i - 1].max(lo[i]).max(lo[i + 1]);
            let m = med3(md[i - 1], md[i], md[i + 1]);
            let u = hi[i - 1].min(hi[i]).min(hi[i + 1]);
            o[i] = med3(l, m, u);
        }
    }
    out
}

fn med3(a: f32, b: f32, c: f32) -> f32 {
    a.min(b).max(a.max(b).min(c))
}

/// The reduced pixel `(i, j)`'s centre at full resolution.
fn centre(i: usize) -> f64 {
    (i * SCALE) as f64 + (SCALE as f64 - 1.0) / 2.0
}

fn bilinear(img: &[f32], w: usize, h: usize, x: f64, y: f64) -> Option<f32> {
    if !(x >= 0.0 && y >= 0.0 && x < (w - 1) as f64 && y < (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let p = &img[y0 * w + x0..];
    let top = p[0] + fx * (p[1] - p[0]);
    let bot = p[w] + fx * (p[w + 1] - p[w]);
    Some(top + fy * (bot - top))
}

impl Reference {
    /// The reference frame `luma`, sampled on every other reduced pixel away from the border
    /// and from `mask`.
    pub fn new(luma: &LumaImage, pinhole: Pinhole, mask: Mask) -> Self {
        let (img, w, h) = reduce(luma);
        let mut samples: Vec<Sample> = Vec::new();
        let border = 3;
        for j in (border..h.saturating_sub(border)).step_by(2) {
            for i in (border..w.saturating_sub(border)).step_by(2) {
                let (u, v) = (centre(i), centre(j));
                if mask(u, v) {
                    continue;
                }
                let at = |a: usize, b: usize| img[b * w + a] as f64;
                let gu = (at(i + 1, j) - at(i - 1, j)) / (2.0 * SCALE as f64);
                let gv = (at(i, j + 1) - at(i, j - 1)) / (2.0 * SCALE as f64);
                samples.push(Sample {
                    u_px: u,
                    v_px: v,
                    x: (u - pinhole.cx) / pinhole.fx,
                    y: (v - pinhole.cy) / pinhole.fy,
                    value: img[j * w + i],
                    gu,
                    gv,
                });
            }
        }
        Reference {
            pinhole,
            width: w,
            height: h,
            samples,
        }
    }

    /// Samples the fit can use.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there is nothing to register on.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Registers `luma` to the reference, starting from `start` (the previous frame's
    /// rotation: shake changes little between analysed frames). `mask` is this frame's.
    /// `None` when too few samples remain.
    pub fn register(
        &self,
        luma: &LumaImage,
        start: &Rotation3<f64>,
        mask: Mask,
    ) -> Option<Registration> {
        let (img, w, h) = reduce(luma);
        if (w, h) != (self.width, self.height) {
            return None;
        }
        let k = self.pinhole;
        let live: Vec<&Sample> = self
            .samples
            .iter()
            .filter(|s| !mask(s.u_px, s.v_px))
            .collect();
        if live.len() < 100 {
            return None;
        }
        let mut rot = *start;
        let (mut gain, mut offset) = (1.0, 0.0);
        let mut sigma = f64::INFINITY;
        let mut normal = Matrix5::zeros();
        let mut used = 0;
        let mut residuals: Vec<f64> = Vec::with_capacity(live.len());
        // Weighted mean square residual of the last pass: what the covariance scales with
        // (the robust spread alone ignores the flakes' share, which still moves the fit).
        let mut weighted_ms = 0.0;
        for iteration in 0..12 {
            let mut h_m = Matrix5::zeros();
            let mut g_v = Vector5::zeros();
            let (mut wr2, mut wsum) = (0.0, 0.0);
            residuals.clear();
            used = 0;
            // Huber weights from the previous iteration's spread, once the fit is close: while
            // it is still misaligned the informative (steep) pixels have the large residuals,
            // and weighting them down would only slow it.
            let huber = if iteration >= 2 {
                2.5 * sigma
            } else {
                f64::INFINITY
            };
            let m = rot.matrix();
            for s in &live {
                let a = Vector3::new(s.x, s.y, 1.0);
                let b = m * a;
                if b.z <= 1e-6 {
                    continue;
                }
                let (xb, yb) = (b.x / b.z, b.y / b.z);
                let (u, v) = (k.fx * xb + k.cx, k.fy * yb + k.cy);
                let (ri, rj) = (
                    (u - (SCALE as f64 - 1.0) / 2.0) / SCALE as f64,
                    (v - (SCALE as f64 - 1.0) / 2.0) / SCALE as f64,
                );
                let Some(cur) = bilinear(&img, w, h, ri, rj) else {
                    continue;
                };
                let r = cur as f64 - (gain * s.value as f64 + offset);
                residuals.push(r);
                used += 1;
                // d(u, v)/d(omega) of a small extra rotation (x, y the point's current
                // normalised position), chained with the reference's gradient.
                let (x, y) = (xb, yb);
                let du = [-x * y * k.fx, (1.0 + x * x) * k.fx, -y * k.fx];
                let dv = [-(1.0 + y * y) * k.fy, x * y * k.fy, x * k.fy];
                let j = Vector5::new(
                    s.gu * du[0] + s.gv * dv[0],
                    s.gu * du[1] + s.gv * dv[1],
                    s.gu * du[2] + s.gv * dv[2],
                    -(s.value as f64),
                    -1.0,
                );
                let wgt = if huber.is_finite() && r.abs() > huber {
                    huber / r.abs()
                } else {
                    1.0
                };
                wr2 += wgt * r * r;
                wsum += wgt;
                // The normal matrix is symmetric: its upper triangle is enough (mirrored below).
                for a in 0..5 {
                    let wa = wgt * j[a];
                    for b in a..5 {
                        h_m[(a, b)] += wa * j[b];
                    }
                }
                g_v += wgt * r * j;
            }
            if used < 100 {
                return None;
            }
            // The sensor's noise floor (about half an 8-bit level after the reduction): an image
            // registered to itself knows its position no better than its noise allows.
            sigma = robust_sigma(&mut residuals).max(NOISE_FLOOR);
            h_m.fill_lower_triangle_with_upper_triangle();
            normal = h_m;
            weighted_ms = wr2 / wsum.max(1e-12);
            let step = h_m.cholesky()?.solve(&(-g_v));
            let omega = Vector3::new(step[0], step[1], step[2]);
            rot = Rotation3::new(omega) * rot;
            gain += step[3];
            offset += step[4];
            // Steps of a few thousandths of a pixel are far below the fit's precision.
            if iteration >= 2 && omega.norm() * k.fx.max(k.fy) < 3e-3 {
                break;
            }
        }
        let cov = normal.try_inverse()?;
        let sigma = weighted_ms.sqrt().max(sigma);
        let corner = (k.cx.hypot(k.cy)).max(1.0);
        let px = [
            sigma * cov[(0, 0)].max(0.0).sqrt() * k.fy,
            sigma * cov[(1, 1)].max(0.0).sqrt() * k.fx,
            sigma * cov[(2, 2)].max(0.0).sqrt() * corner,
        ];
        Some(Registration {
            rotation: rot,
            gain,
            offset,
            samples: used,
            residual_sigma: sigma,
            sigma_px: px,
        })
    }
}

/// 1.4826 x the median absolute value (the residuals have zero median once the fit is done).
fn robust_sigma(r: &mut [f64]) -> f64 {
    if r.is_empty() {
        return 0.0;
    }
    r.iter_mut().for_each(|x| *x = x.abs());
    let mid = r.len() / 2;
    let (_, m, _) = r.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    1.4826 * *m
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Pinhole = Pinhole {
        fx: 1000.0,
        fy: 1000.0,
        cx: 319.5,
        cy: 239.5,
    };

    /// A soft, cloud-like background seen by a camera turned by `r`, with moving "flakes".
    fn view(r: &Rotation3<f64>, flakes: u64, exposure: f32) -> LumaImage {
        let (w, h) = (640u32, 480u32);
        let inv = r.inverse();
        LumaImage::from_fn(w, h, |u, v| {
            let b = Vector3::new((u as f64 - K.cx) / K.fx, (v as f64 - K.cy) / K.fy, 1.0);
            let a = inv * b;
            let (x, y) = (a.x / a.z * K.fx, a.y / a.z * K.fy);
            let cloud = 0.5
                + 0.08 * (x / 37.0).sin() * (y / 23.0).cos()
                + 0.05 * ((x + 2.0 * y) / 61.0).sin();
            let mut l = cloud as f32;
            // Snowflakes (3x3 px, one per ~900 px, different in every frame) that do not
            // follow the rotation, and sensor noise.
            let hash = |a: u64, b: u64, c: u64| {
                let mut z = a.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                    ^ c.wrapping_mul(0x1656_67B1_9E37_79F9);
                z ^= z >> 29;
                z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z ^ (z >> 32)
            };
            if hash((u / 3) as u64, (v / 3) as u64, flakes) % 100 == 0 {
                l += 0.25;
            }
            l += ((hash(u as u64, v as u64, flakes + 77) % 1000) as f32 / 1000.0 - 0.5) * 0.02;
            image::Luma([l * exposure])
        })
    }

    #[test]
    fn a_shaken_soft_background_gives_its_rotation_back() {
        let none = |_: f64, _: f64| false;
        let reference = Reference::new(&view(&Rotation3::identity(), 0, 1.0), K, &none);
        for (k, omega) in [[0.002, -0.003, 0.0005], [-0.0035, 0.001, -0.001]]
            .iter()
            .enumerate()
        {
            let truth = Rotation3::new(Vector3::from(*omega));
            let frame = view(&truth, k as u64 + 1, 0.9);
            let reg = reference
                .register(&frame, &Rotation3::identity(), &none)
                .expect("a fit");
            // Tilt and pan as pixels at the centre, roll as pixels at the corner.
            let d = reg.rotation.scaled_axis() - truth.scaled_axis();
            let err = [d.x * K.fy, d.y * K.fx, d.z * K.cx.hypot(K.cy)];
            assert!(
                err.iter()
                    .zip(reg.sigma_px)
                    .all(|(e, s)| e.abs() < 0.1 && e.abs() < 4.0 * s),
                "rotation off by {err:?} px ({reg:?})"
            );
            assert!((reg.gain - 0.9).abs() < 0.02, "{reg:?}");
            assert!(reg.sigma_px.iter().all(|&s| s < 0.05), "{reg:?}");
        }
    }

    #[test]
    fn a_flat_sky_cannot_show_the_shake() {
        let flat = LumaImage::from_fn(640, 480, |_, v| image::Luma([0.6 + 0.0002 * v as f32]));
        let none = |_: f64, _: f64| false;
        let reference = Reference::new(&flat, K, &none);
        let reg = reference.register(&flat, &Rotation3::identity(), &none);
        // Either no fit, or one that says it knows nothing about the pan.
        if let Some(r) = reg {
            assert!(r.sigma_px[1] > 1.0 || !r.sigma_px[1].is_finite(), "{r:?}");
        }
    }

    #[test]
    fn the_fast_median_is_the_median() {
        let (w, h) = (23, 17);
        let mut r = 12345u64;
        let img: Vec<f32> = (0..w * h)
            .map(|_| {
                r = r
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((r >> 40) % 7) as f32
            })
            .collect();
        let fast = median3(&img, w, h);
        for j in 1..h - 1 {
            for i in 1..w - 1 {
                let mut v: Vec<f32> = (0..9)
                    .map(|k| img[(j + k / 3 - 1) * w + i + k % 3 - 1])
                    .collect();
                v.sort_by(f32::total_cmp);
                assert_eq!(fast[j * w + i], v[4], "at ({i}, {j})");
            }
        }
    }

    #[test]
    fn masked_pixels_do_not_take_part() {
        let img = view(&Rotation3::identity(), 0, 1.0);
        let all = Reference::new(&img, K, &|_, _| false);
        let half = Reference::new(&img, K, &|u, _| u < 320.0);
        assert!(half.len() * 2 <= all.len() + 200 && !half.is_empty());
        assert!(Reference::new(&img, K, &|_, _| true).is_empty());
    }
}
