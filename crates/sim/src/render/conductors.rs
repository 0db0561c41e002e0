//! The conductors on one frame: projected polylines with their imaged width, drawn with the
//! optical line profile, and the label mask.
//!
//! **Width**: a conductor of outer diameter D (ice included) at distance r subtends
//! `fx D / r` pixels. Bundled conductors are drawn as their sub-conductors around the
//! centreline (2: side by side; 4: a square), each with its own width.
//!
//! **Label mask rule**: a pixel belongs to conductor c (value c + 1) when its centre lies
//! within `max(w / 2, 0.5)` px of the centreline of c (of any sub-conductor of a bundle),
//! where w is the imaged width there: a line thinner than a pixel still gets a connected,
//! about one-pixel-wide trace along its true centreline, and a thick one its full width.
//! Where two conductors overlap the nearer one wins; where an occluder hides the conductor
//! (its opacity > 0.5) the pixel is 0. Snowflakes do not clear labels (the line is still
//! there, seen through a flake). **Fittings** ([`super::fittings`]: clamps, droppers,
//! dampers, warning spheres) are not in any conductor's label: they are drawn over the
//! conductor, which keeps its label where it runs through them (as under a snowflake).
//!
//! **Colour**: `look.conductor_rgb`, or the conductor's own `rgb`, going linearly to its
//! `rgb_b` along `rgb_ramp_x_m` when given (part of one wire bright on dark, the rest dark on bright).

use super::canvas::{line_coverage, line_reach_px, segment_distance};
use super::occluders::Sprite;
use super::{Rgb, StaticLayers};
use crate::Simulation;
use gallop_camera::Camera;
use image::GrayImage;
use nalgebra::Vector3;

/// One (sub-)conductor as drawn on a frame.
#[derive(Debug, Clone)]
pub struct LineDraw {
    /// Conductor id.
    pub conductor: usize,
    /// Median distance from the camera, metres (draw order: far first).
    pub distance_m: f64,
    /// Colour after fog (at tint 0).
    pub rgb: Rgb,
    /// Colour after fog at tint 1.
    pub rgb_end: Rgb,
    /// Tint (0 = `rgb`, 1 = `rgb_end`) at each point; empty: `rgb` all along.
    pub tints: Vec<f32>,
    /// Distorted pixel coordinates of the polyline.
    pub points: Vec<[f32; 2]>,
    /// Imaged width at each point, pixels.
    pub widths_px: Vec<f32>,
    /// Whether it is the conductor itself (in the label mask), not a fitting on it.
    pub labelled: bool,
}

impl LineDraw {
    /// Bounding box of segment `i` (points i, i+1) grown by `reach`: (x0, y0, x1, y1).
    pub fn segment_bbox(&self, i: usize, reach: f32) -> (f32, f32, f32, f32) {
        let (a, b) = (self.points[i], self.points[i + 1]);
        (
            a[0].min(b[0]) - reach,
            a[1].min(b[1]) - reach,
            a[0].max(b[0]) + reach,
            a[1].max(b[1]) + reach,
        )
    }
}

/// Offsets of a bundle's sub-conductors from its centre in the (y, z) plane, metres.
pub fn bundle_offsets(count: u32, spacing_m: f64) -> Vec<(f64, f64)> {
    let h = 0.5 * spacing_m;
    match count {
        2 => vec![(-h, 0.0), (h, 0.0)],
        4 => vec![(-h, -h), (h, -h), (h, h), (-h, h)],
        _ => vec![(0.0, 0.0)],
    }
}

/// The stations at which conductor lines are drawn: the visible range widened by a quarter
/// each side, dense enough that the polyline's segments are a few pixels long.
pub fn draw_stations(sim: &Simulation, conductor: usize) -> Vec<f64> {
    let [lo, hi] = sim.visible_x_m(conductor);
    let span = sim.scene().span.length_m;
    let w = hi - lo;
    let (a, b) = ((lo - 0.25 * w).max(0.0), (hi + 0.25 * w).min(span));
    let cam = sim.camera_at(0);
    let pa = cam.project(&sim.rest_point(conductor, lo));
    let pb = cam.project(&sim.rest_point(conductor, hi));
    let len_px = match (pa, pb) {
        (Some(p), Some(q)) => (p[0] - q[0]).hypot(p[1] - q[1]),
        _ => 2000.0,
    };
    let n = ((len_px * (b - a) / w.max(1e-9)) / 3.0).clamp(64.0, 2000.0) as usize;
    (0..=n).map(|k| a + (b - a) * k as f64 / n as f64).collect()
}

/// A conductor's colour (before fog) at its two ends: tower A, tower B.
pub fn end_colours(sim: &Simulation, conductor: usize) -> (Rgb, Rgb) {
    let scene = sim.scene();
    let spec = &scene.conductors[conductor];
    let a = spec.rgb.unwrap_or(scene.look.conductor_rgb);
    let b = spec.rgb_b.unwrap_or(a);
    (a.map(|v| v as f32), b.map(|v| v as f32))
}

/// `rgb` seen through the fog of `distance_m`.
pub fn fogged(sim: &Simulation, rgb: Rgb, distance_m: f64) -> Rgb {
    let scene = sim.scene();
    let horizon = scene.look.sky_horizon_rgb.map(|v| v as f32);
    let fog = super::weather::fog_fraction(scene, distance_m);
    [
        rgb[0] + (horizon[0] - rgb[0]) * fog,
        rgb[1] + (horizon[1] - rgb[1]) * fog,
        rgb[2] + (horizon[2] - rgb[2]) * fog,
    ]
}

/// Every (sub-)conductor line of a frame seen by `cam` at `t_s`, and the fittings on them,
/// far first (a conductor's fittings just after it). Under a rolling shutter each point of a
/// line is where its row saw it ([`Simulation::imaged_px`]); fittings are drawn as at `t_s`.
pub fn lines(sim: &Simulation, layers: &StaticLayers, cam: &Camera, t_s: f64) -> Vec<LineDraw> {
    let scene = sim.scene();
    let fx = cam.intrinsics.fx;
    let span_m = scene.span.length_m;
    let rolling = sim.readout_s() > 0.0;
    let mut out = Vec::new();
    for c in 0..sim.conductor_count() {
        let spec = &scene.conductors[c];
        let d_m = spec.outer_diameter_m();
        let (rgb_a, rgb_b) = end_colours(sim, c);
        let graded = rgb_a != rgb_b;
        let mut nearest_m = f64::INFINITY;
        for (oy, oz) in bundle_offsets(spec.bundle_count, spec.bundle_spacing_m) {
            let mut points = Vec::new();
            let mut widths_px = Vec::new();
            let mut tints = Vec::new();
            let mut dists = Vec::new();
            let offset = Vector3::new(0.0, oy, oz);
            for &x in &layers.draw_stations[c] {
                let p = sim.conductor_world(c, t_s, x) + offset;
                let px = if rolling {
                    sim.imaged_px(t_s, |tp| sim.conductor_world(c, tp, x) + offset)
                } else {
                    cam.project(&p)
                };
                if let Some(px) = px {
                    let r = (p - cam.pose.position_m).norm();
                    points.push([px[0] as f32, px[1] as f32]);
                    widths_px.push((fx * d_m / r) as f32);
                    if graded {
                        tints.push(spec.colour_tint(x, span_m) as f32);
                    }
                    dists.push(r);
                }
            }
            if points.len() < 2 {
                continue;
            }
            let mut sorted = dists.clone();
            sorted.sort_by(f64::total_cmp);
            let distance_m = sorted[sorted.len() / 2];
            nearest_m = nearest_m.min(distance_m);
            out.push(LineDraw {
                conductor: c,
                distance_m,
                rgb: fogged(sim, rgb_a, distance_m),
                rgb_end: fogged(sim, rgb_b, distance_m),
                tints,
                points,
                widths_px,
                labelled: true,
            });
        }
        if nearest_m.is_finite() {
            // Just nearer than the conductor, so they are drawn over it.
            out.extend(super::fittings::draws(sim, cam, c, t_s, nearest_m - 1e-3));
        }
    }
    out.sort_by(|a, b| b.distance_m.total_cmp(&a.distance_m));
    out
}

/// Draws `line` into a band's coverage buffer (rows `y0..y0 + rows`, width `w`), keeping the
/// maximum coverage per pixel, and (for a graded line) the tint there in `tint`; returns the
/// touched column range per row.
#[allow(clippy::too_many_arguments)]
pub fn raster_band(
    line: &LineDraw,
    blur_px: f32,
    cov: &mut [f32],
    tint: &mut [f32],
    w: usize,
    y0: usize,
    rows: usize,
    touched: &mut [(usize, usize)],
) {
    let (band_top, band_bottom) = (y0 as f32, (y0 + rows) as f32 - 1.0);
    for i in 0..line.points.len() - 1 {
        let (wa, wb) = (line.widths_px[i], line.widths_px[i + 1]);
        let reach = line_reach_px(wa.max(wb), blur_px);
        let (bx0, by0, bx1, by1) = line.segment_bbox(i, reach);
        if by1 < band_top || by0 > band_bottom || bx1 < 0.0 || bx0 > w as f32 - 1.0 {
            continue;
        }
        let (a, b) = (line.points[i], line.points[i + 1]);
        let (ta, tb) = match line.tints.as_slice() {
            [] => (0.0, 0.0),
            t => (t[i], t[i + 1]),
        };
        let ya = by0.max(band_top).ceil() as usize;
        let yb = by1.min(band_bottom).floor() as usize;
        let xa = bx0.max(0.0).ceil() as usize;
        let xb = (bx1.min(w as f32 - 1.0)).floor() as usize;
        for y in ya..=yb {
            let r = y - y0;
            let row = &mut cov[r * w..(r + 1) * w];
            let tint_row = &mut tint[r * w..(r + 1) * w];
            let mut hit = false;
            for (x, (cell, tc)) in row
                .iter_mut()
                .zip(tint_row.iter_mut())
                .enumerate()
                .take(xb + 1)
                .skip(xa)
            {
                let (d, t) = segment_distance([x as f32, y as f32], a, b);
                if d > reach {
                    continue;
                }
                let c = line_coverage(d, wa + (wb - wa) * t, blur_px);
                if c > *cell {
                    *cell = c;
                    *tc = ta + (tb - ta) * t;
                    hit = true;
                }
            }
            if hit {
                let t = &mut touched[r];
                t.0 = t.0.min(xa);
                t.1 = t.1.max(xb);
            }
        }
    }
}

/// Writes the label mask of a frame (see the module doc for the rule).
pub fn labels(lines: &[LineDraw], occluders: &[(&Sprite, i64)], out: &mut GrayImage) {
    let (w, h) = (out.width() as usize, out.height() as usize);
    out.fill(0);
    let buf: &mut [u8] = out.as_mut();
    // Far first, so the nearer conductor wins where they overlap.
    for line in lines.iter().filter(|l| l.labelled) {
        let value = (line.conductor + 1).min(255) as u8;
        for i in 0..line.points.len() - 1 {
            let (wa, wb) = (line.widths_px[i], line.widths_px[i + 1]);
            let reach = (0.5 * wa.max(wb)).max(0.5) + 0.5;
            let (bx0, by0, bx1, by1) = line.segment_bbox(i, reach);
            if by1 < 0.0 || bx1 < 0.0 || by0 > h as f32 - 1.0 || bx0 > w as f32 - 1.0 {
                continue;
            }
            let (a, b) = (line.points[i], line.points[i + 1]);
            for y in by0.max(0.0).ceil() as usize..=by1.min(h as f32 - 1.0).floor() as usize {
                for x in bx0.max(0.0).ceil() as usize..=bx1.min(w as f32 - 1.0).floor() as usize {
                    let (d, t) = segment_distance([x as f32, y as f32], a, b);
                    if d <= (0.5 * (wa + (wb - wa) * t)).max(0.5) {
                        buf[y * w + x] = value;
                    }
                }
            }
        }
    }
    for &(o, off) in occluders {
        let ya = (o.v0 + off).max(0);
        let yb = (o.v0 + off + o.height as i64 - 1).min(h as i64 - 1);
        let xa = o.u0.max(0);
        let xb = (o.u0 + o.width as i64 - 1).min(w as i64 - 1);
        for y in ya..=yb {
            for x in xa..=xb {
                if o.alpha_at(x, y, off) > 0.5 {
                    buf[y as usize * w + x as usize] = 0;
                }
            }
        }
    }
}
