//! The hardware on a conductor, drawn as tubes (polylines with a physical diameter) through
//! the same optical line profile as the conductor: clamps, dropper loops, spacer dampers,
//! Stockbridge dampers, aircraft-warning spheres, and birds perched on the wire.
//!
//! Each fitting hangs at its span station and moves with the conductor (its points are the
//! conductor's galloping position there plus fixed offsets). On a bundle, a spacer damper
//! joins the sub-conductors; the other kinds sit on the first sub-conductor. Fittings are not
//! in the label mask ([`super::conductors`]): they are what adsorption and tracking must not
//! take for the conductor.

use super::conductors::{bundle_offsets, end_colours, fogged, LineDraw};
use super::Rgb;
use crate::scene::{FittingKind, FittingSpec};
use crate::Simulation;
use gallop_camera::Camera;
use nalgebra::{Point3, Vector3};

/// Orange paint of a warning sphere (linear RGB), when the scene gives no colour.
const SPHERE_RGB: Rgb = [0.85, 0.28, 0.04];

/// A bird's feathers (linear RGB), when the scene gives no colour.
const BIRD_RGB: Rgb = [0.09, 0.07, 0.05];

/// How far below the wire a Stockbridge damper's messenger cable hangs, metres.
const STOCKBRIDGE_DROP_M: f64 = 0.12;

/// Half the distance between a dropper's two clamps on the wire, metres.
const DROPPER_HALF_WIDTH_M: f64 = 0.3;

/// One tube of a fitting in world metres: its points and diameter.
struct Tube {
    points: Vec<Point3<f64>>,
    diameter_m: f64,
}

/// The lines of every fitting on conductor `c` at time `t_s`, drawn at `distance_m` (just
/// nearer than the conductor, so over it).
pub fn draws(sim: &Simulation, cam: &Camera, c: usize, t_s: f64, distance_m: f64) -> Vec<LineDraw> {
    let spec = &sim.scene().conductors[c];
    let span_m = sim.scene().span.length_m;
    let (rgb_a, rgb_b) = end_colours(sim, c);
    let mut out = Vec::new();
    for fit in &spec.fittings {
        let f = spec.colour_tint(fit.station_x_m, span_m) as f32;
        let metal = [
            rgb_a[0] + (rgb_b[0] - rgb_a[0]) * f,
            rgb_a[1] + (rgb_b[1] - rgb_a[1]) * f,
            rgb_a[2] + (rgb_b[2] - rgb_a[2]) * f,
        ];
        let rgb = match (fit.rgb, fit.kind) {
            (Some(rgb), _) => rgb.map(|v| v as f32),
            (None, FittingKind::WarningSphere) => SPHERE_RGB,
            (None, FittingKind::Bird) => BIRD_RGB,
            (None, _) => metal,
        };
        let rgb = fogged(sim, rgb, distance_m);
        for tube in tubes(sim, c, t_s, fit) {
            if let Some(line) = project(cam, &tube, c, rgb, distance_m) {
                out.push(line);
            }
        }
    }
    out
}

/// The tubes of one fitting (see [`FittingKind`] for the shapes).
fn tubes(sim: &Simulation, c: usize, t_s: f64, fit: &FittingSpec) -> Vec<Tube> {
    let spec = &sim.scene().conductors[c];
    let span_m = sim.scene().span.length_m;
    let d_m = spec.outer_diameter_m();
    let size = fit.size_or_typical_m();
    let offsets = bundle_offsets(spec.bundle_count, spec.bundle_spacing_m);
    let (oy, oz) = offsets[0];
    // A point of the (first sub-)conductor at station x, moved down by `drop_m`.
    let on_wire = |x: f64, drop_m: f64| {
        sim.conductor_world(c, t_s, x.clamp(0.0, span_m)) + Vector3::new(0.0, oy, oz - drop_m)
    };
    let x0 = fit.station_x_m;
    let along = |from: f64, to: f64, drop_m: f64, n: usize| -> Vec<Point3<f64>> {
        (0..=n)
            .map(|k| on_wire(from + (to - from) * k as f64 / n as f64, drop_m))
            .collect()
    };
    match fit.kind {
        FittingKind::Clamp => vec![
            Tube {
                points: along(x0 - 0.5 * size, x0 + 0.5 * size, 0.0, 4),
                diameter_m: 2.5 * d_m,
            },
            Tube {
                points: vec![on_wire(x0, 0.0), on_wire(x0, 1.25 * d_m + 0.06)],
                diameter_m: 0.04,
            },
        ],
        FittingKind::Dropper => {
            // A half-ellipse below the wire between its two clamps: the legs leave the wire
            // vertically, the bottom of the loop runs along it `size` lower.
            let n = 32;
            let points = (0..=n)
                .map(|k| {
                    let th = std::f64::consts::PI * k as f64 / n as f64;
                    on_wire(x0 - DROPPER_HALF_WIDTH_M * th.cos(), size * th.sin())
                })
                .collect();
            vec![Tube {
                points,
                diameter_m: d_m,
            }]
        }
        FittingKind::SpacerDamper => {
            let centre = sim.conductor_world(c, t_s, x0.clamp(0.0, span_m));
            let at = |(y, z): (f64, f64)| centre + Vector3::new(0.0, y, z);
            let mut tubes: Vec<Tube> = offsets
                .iter()
                .map(|&o| Tube {
                    points: vec![centre, at(o)],
                    diameter_m: size,
                })
                .collect();
            let mut frame: Vec<Point3<f64>> = offsets.iter().map(|&o| at(o)).collect();
            if offsets.len() > 2 {
                frame.push(frame[0]);
            }
            tubes.push(Tube {
                points: frame,
                diameter_m: 0.6 * size,
            });
            tubes
        }
        FittingKind::StockbridgeDamper => {
            let half = 0.5 * size;
            let weight = |xc: f64| Tube {
                points: along(xc - 0.08, xc + 0.08, STOCKBRIDGE_DROP_M, 2),
                diameter_m: 0.07,
            };
            vec![
                Tube {
                    points: vec![on_wire(x0, 0.0), on_wire(x0, STOCKBRIDGE_DROP_M)],
                    diameter_m: 0.03,
                },
                Tube {
                    points: along(x0 - half, x0 + half, STOCKBRIDGE_DROP_M, 4),
                    diameter_m: 0.012,
                },
                weight(x0 - half + 0.08),
                weight(x0 + half - 0.08),
            ]
        }
        FittingKind::WarningSphere => {
            // A segment far shorter than a pixel, drawn with round ends: a disc.
            let p = on_wire(x0, 0.0);
            vec![Tube {
                points: vec![p, p + Vector3::new(1e-4, 0.0, 0.0)],
                diameter_m: size,
            }]
        }
        FittingKind::Bird => {
            // The body a rounded tube lying on the wire, the head a disc above its front end
            // (a negative drop is above the wire).
            let body_d = 0.4 * size;
            let lift = 0.5 * (d_m + body_d);
            let head = on_wire(x0 + 0.45 * size, -(lift + 0.3 * size));
            vec![
                Tube {
                    points: along(x0 - 0.5 * size, x0 + 0.4 * size, -lift, 3),
                    diameter_m: body_d,
                },
                Tube {
                    points: vec![head, head + Vector3::new(1e-4, 0.0, 0.0)],
                    diameter_m: 0.28 * size,
                },
            ]
        }
    }
}

/// A tube projected by `cam`: its polyline and imaged widths, or None when fewer than two of
/// its points are in front of the camera.
fn project(cam: &Camera, tube: &Tube, c: usize, rgb: Rgb, distance_m: f64) -> Option<LineDraw> {
    let fx = cam.intrinsics.fx;
    let mut points = Vec::new();
    let mut widths_px = Vec::new();
    for p in &tube.points {
        if let Some(px) = cam.project(p) {
            let r = (p - cam.pose.position_m).norm();
            points.push([px[0] as f32, px[1] as f32]);
            widths_px.push((fx * tube.diameter_m / r) as f32);
        }
    }
    (points.len() >= 2).then(|| LineDraw {
        conductor: c,
        distance_m,
        rgb,
        rgb_end: rgb,
        tints: Vec::new(),
        points,
        widths_px,
        labelled: false,
    })
}
