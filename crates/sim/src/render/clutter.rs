//! Clutter that looks like lines: bare trees beyond the line and the lattice towers.
//!
//! Both are static, drawn once per clip into coverage buffers of the gimbal's view (with the
//! static layer's margin) and composited over the sky. They sit behind the conductors: the
//! trees stand beyond the line corridor, the towers at the span's ends.

use super::canvas::Coverage;
use super::noise::fbm1;
use crate::rng;
use crate::Simulation;
use gallop_camera::Camera;
use nalgebra::Point3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Bare trees rising from below the bottom edge, as coverage (the caller colours them), and
/// into `snow` (when given) the snow lying on their branches.
pub fn draw_trees(
    sim: &Simulation,
    cov: &mut Coverage,
    mut snow: Option<&mut Coverage>,
    margin: f32,
    blur_px: f32,
) {
    let scene = sim.scene();
    let (w, h) = (
        sim.intrinsics().width as f32,
        sim.intrinsics().height as f32,
    );
    let mut r = rng::stream(scene.seed, "trees");
    for k in 0..scene.clutter.trees {
        // Spread the trees over the width, away from the exact centre.
        let slot = (k as f32 + 0.2 + 0.6 * r.random::<f32>()) / scene.clutter.trees as f32;
        let base = [margin + slot * w, margin + h + 10.0];
        let height = scene.clutter.tree_height_frac as f32 * h * (0.65 + 0.35 * r.random::<f32>());
        let trunk_w = (height * 0.035).clamp(2.0, 14.0);
        let lean = 0.1 * (r.random::<f32>() - 0.5);
        let mut layers = Layers {
            wood: &mut *cov,
            snow: snow
                .as_deref_mut()
                .map(|s| (s, scene.clutter.tree_snow as f32)),
        };
        branch(
            &mut layers,
            &mut r,
            base,
            -std::f32::consts::FRAC_PI_2 + lean,
            height * 0.38,
            trunk_w,
            0,
            blur_px,
        );
    }
}

/// Where a tree is drawn: its wood, and the snow on it with the layer's thickness as a share
/// of the branch's.
struct Layers<'a> {
    wood: &'a mut Coverage,
    snow: Option<(&'a mut Coverage, f32)>,
}

impl Layers<'_> {
    /// A piece of branch; the snow (no random draw, so a tree is the same with or without it)
    /// lies on its upper side where it is not steep.
    fn segment(&mut self, p: [f32; 2], q: [f32; 2], w0: f32, w1: f32, blur_px: f32) {
        self.wood.segment(p, q, w0, w1, blur_px, 1.0);
        let Some((snow, share)) = self.snow.as_mut() else {
            return;
        };
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let len = dx.hypot(dy).max(1e-6);
        // |sin| of the branch's angle from horizontal: snow slides off steep branches.
        let steep = (dy / len).abs();
        if steep > 0.8 {
            return;
        }
        let t0 = *share * w0 * (1.0 - steep);
        let t1 = *share * w1 * (1.0 - steep);
        // Up the image, on the branch's top edge.
        let lift = |w: f32, t: f32| 0.5 * (w + t);
        let a = [p[0], p[1] - lift(w0, t0)];
        let b = [q[0], q[1] - lift(w1, t1)];
        snow.segment(a, b, t0, t1, blur_px, 1.0);
    }
}

/// One branch and, recursively, its children (a simple L-system with random angles).
#[allow(clippy::too_many_arguments)]
fn branch(
    cov: &mut Layers<'_>,
    r: &mut ChaCha8Rng,
    start: [f32; 2],
    angle: f32,
    length: f32,
    width: f32,
    depth: u32,
    blur_px: f32,
) {
    // Draw it as a few jittered pieces: real branches are not straight.
    let pieces = 4;
    let seed = r.random::<u64>();
    let mut p = start;
    for i in 0..pieces {
        let f = (i + 1) as f32 / pieces as f32;
        let bend = 0.25 * (fbm1(f * 3.0, 2, seed) - 0.5);
        let a = angle + bend;
        let step = length / pieces as f32;
        let q = [p[0] + step * a.cos(), p[1] + step * a.sin()];
        let w0 = width * (1.0 - 0.3 * (i as f32 / pieces as f32));
        let w1 = width * (1.0 - 0.3 * f);
        cov.segment(p, q, w0, w1, blur_px);
        p = q;
    }
    if depth >= 6 || width < 0.25 {
        return;
    }
    let children = if depth < 2 { 3 } else { 2 };
    for c in 0..children {
        let spread = 0.35 + 0.45 * r.random::<f32>();
        let side = if c % 2 == 0 { 1.0 } else { -1.0 };
        let a = angle + side * spread + 0.15 * (r.random::<f32>() - 0.5);
        // Children leave from along the upper part of the parent.
        let along = 0.55 + 0.45 * r.random::<f32>();
        let from = [
            start[0] + (p[0] - start[0]) * along,
            start[1] + (p[1] - start[1]) * along,
        ];
        let child_len = length * (0.62 + 0.2 * r.random::<f32>());
        branch(cov, r, from, a, child_len, width * 0.62, depth + 1, blur_px);
    }
    // The main stem continues upwards.
    if depth < 3 {
        let turn = 0.1 * (r.random::<f32>() - 0.5);
        branch(
            cov,
            r,
            p,
            angle + turn,
            length * 0.7,
            width * 0.72,
            depth + 1,
            blur_px,
        );
    }
}

/// A 3D member of a tower: two end points and a width, metres.
#[derive(Debug, Clone, Copy)]
struct Member {
    a: Point3<f64>,
    b: Point3<f64>,
    width_m: f64,
}

/// The members of the tower at station `x_tower_m`: four legs narrowing upwards, panel struts
/// and cross-bracing on every face, a cross-arm truss and insulator string for each conductor.
fn tower_members(sim: &Simulation, x_tower_m: f64) -> Vec<Member> {
    let scene = sim.scene();
    let ground = scene.span.ground_z_m;
    let at_a = x_tower_m < 0.5 * scene.span.length_m;
    let attach: Vec<(f64, f64)> = scene
        .conductors
        .iter()
        .map(|c| {
            if at_a {
                (c.a_y_m, c.a_z_m)
            } else {
                (c.b_y_m, c.b_z_m)
            }
        })
        .collect();
    let ys = attach.iter().map(|a| a.0);
    let (ymin, ymax) = ys
        .clone()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
            (lo.min(y), hi.max(y))
        });
    let zmax = attach.iter().map(|a| a.1).fold(f64::NEG_INFINITY, f64::max);
    // Phases hung in a vertical line hang from arms on one side of the body.
    let yc = if ymax - ymin < 2.0 {
        ymin + 4.5
    } else {
        0.5 * (ymin + ymax)
    };
    let top = zmax + 2.5;
    let half = |z: f64| 3.2 - 2.2 * ((z - ground) / (top - ground)).clamp(0.0, 1.0);
    let corner =
        |z: f64, sx: f64, sy: f64| Point3::new(x_tower_m + sx * half(z), yc + sy * half(z), z);
    let mut m = Vec::new();
    let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
    for &(sx, sy) in &corners {
        m.push(Member {
            a: corner(ground, sx, sy),
            b: corner(top, sx, sy),
            width_m: 0.3,
        });
    }
    let panels = ((top - ground) / 4.0).ceil().max(1.0) as usize;
    for p in 0..=panels {
        let z0 = ground + (top - ground) * p as f64 / panels as f64;
        for f in 0..4 {
            let (a, b) = (corners[f], corners[(f + 1) % 4]);
            m.push(Member {
                a: corner(z0, a.0, a.1),
                b: corner(z0, b.0, b.1),
                width_m: 0.12,
            });
            if p < panels {
                let z1 = ground + (top - ground) * (p + 1) as f64 / panels as f64;
                m.push(Member {
                    a: corner(z0, a.0, a.1),
                    b: corner(z1, b.0, b.1),
                    width_m: 0.1,
                });
                m.push(Member {
                    a: corner(z1, a.0, a.1),
                    b: corner(z0, b.0, b.1),
                    width_m: 0.1,
                });
            }
        }
    }
    for &(y, z) in &attach {
        let arm_z = z + 2.2;
        let edge = if y < yc { -half(arm_z) } else { half(arm_z) };
        let root = Point3::new(x_tower_m, yc + edge, arm_z);
        let tip = Point3::new(x_tower_m, y, arm_z);
        if (y - (yc + edge)).abs() > 0.3 && (y - yc).abs() > half(arm_z) {
            let low_root = Point3::new(x_tower_m, yc + edge, arm_z - 1.4);
            m.push(Member {
                a: root,
                b: tip,
                width_m: 0.18,
            });
            m.push(Member {
                a: low_root,
                b: tip,
                width_m: 0.15,
            });
            let n = ((y - root.y).abs() / 1.5).ceil().max(1.0) as usize;
            for k in 0..n {
                let f0 = k as f64 / n as f64;
                let f1 = (k + 1) as f64 / n as f64;
                let top0 = root + (tip - root) * f0;
                let low1 = low_root + (tip - low_root) * f1;
                m.push(Member {
                    a: top0,
                    b: low1,
                    width_m: 0.08,
                });
            }
        }
        // The insulator string.
        m.push(Member {
            a: tip,
            b: Point3::new(x_tower_m, y, z),
            width_m: 0.22,
        });
    }
    m
}

/// The towers at x = 0 and x = L, as coverage, for the gimbal's camera. Returns the distance
/// to the nearer tower (for its fog), or `None` when neither is in view.
pub fn draw_towers(sim: &Simulation, cov: &mut Coverage, margin: f32, blur_px: f32) -> Option<f64> {
    let cam: Camera = Camera {
        intrinsics: *sim.intrinsics(),
        pose: sim.gimbal_pose(),
    };
    let (w, h) = (cam.intrinsics.width as f64, cam.intrinsics.height as f64);
    let mut nearest: Option<f64> = None;
    for x in [0.0, sim.scene().span.length_m] {
        let mut drew = false;
        for member in tower_members(sim, x) {
            let pieces = 8;
            let mut prev: Option<([f64; 2], f64)> = None;
            for i in 0..=pieces {
                let p = member.a + (member.b - member.a) * (i as f64 / pieces as f64);
                let depth = cam.pose.world_to_camera(&p).z;
                let proj = if depth > 0.5 { cam.project(&p) } else { None };
                let cur = proj.map(|px| {
                    (
                        px,
                        cam.intrinsics.fx * member.width_m / (p - cam.pose.position_m).norm(),
                    )
                });
                if let (Some((a, wa)), Some((b, wb))) = (prev, cur) {
                    let inside = |q: [f64; 2]| {
                        q[0] > -50.0 && q[1] > -50.0 && q[0] < w + 50.0 && q[1] < h + 50.0
                    };
                    if inside(a) || inside(b) {
                        let off = |q: [f64; 2]| [q[0] as f32 + margin, q[1] as f32 + margin];
                        cov.segment(off(a), off(b), wa as f32, wb as f32, blur_px, 1.0);
                        drew = true;
                    }
                }
                prev = cur;
            }
        }
        if drew {
            let d = (Point3::new(x, 0.0, 15.0) - cam.pose.position_m).norm();
            nearest = Some(nearest.map_or(d, |n: f64| n.min(d)));
        }
    }
    nearest
}
