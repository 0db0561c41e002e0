//! Occluders: a near object (a snow-laden branch hanging into view) that covers a set
//! fraction of one conductor's imaged length for a while.
//!
//! The covered columns are chosen on frame 0: the conductor's imaged extent in u is W, the
//! occluder covers `fraction * W` columns centred at `position` along it. It covers the
//! conductor's whole vertical range of motion in those columns, so while it is in place
//! exactly that fraction of the conductor is hidden (the label mask leaves it out). It drops
//! in from above the image during the half second before `start_s` and rises away during the
//! half second after `end_s`.

use crate::Simulation;

/// Time the occluder takes to move in or out, seconds.
pub const MOVE_S: f64 = 0.5;

/// Where an occluder sits in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OccluderLayout {
    /// Conductor id it hides.
    pub conductor: usize,
    /// Fraction of the conductor's imaged extent it covers.
    pub fraction: f64,
    /// First time it is fully in place, seconds.
    pub start_s: f64,
    /// Last time it is fully in place, seconds.
    pub end_s: f64,
    /// Left edge, pixels.
    pub u0_px: f64,
    /// Right edge, pixels.
    pub u1_px: f64,
    /// Top edge when in place, pixels.
    pub v0_px: f64,
    /// Bottom edge when in place, pixels.
    pub v1_px: f64,
}

impl OccluderLayout {
    /// Vertical offset of the occluder at `t_s` (0 when in place, negative = raised), pixels.
    pub fn offset_px(&self, t_s: f64) -> f64 {
        let travel = self.v1_px + 4.0;
        let f = if t_s < self.start_s {
            ((self.start_s - t_s) / MOVE_S).min(1.0)
        } else if t_s > self.end_s {
            ((t_s - self.end_s) / MOVE_S).min(1.0)
        } else {
            0.0
        };
        // Smoothstep so it starts and stops gently.
        -travel * f * f * (3.0 - 2.0 * f)
    }

    /// True when any of it is in the image at `t_s`.
    pub fn present(&self, t_s: f64) -> bool {
        t_s > self.start_s - MOVE_S && t_s < self.end_s + MOVE_S
    }
}

/// The layouts of a simulation's occluders.
pub fn layouts(sim: &Simulation) -> Vec<OccluderLayout> {
    sim.scene()
        .occluders
        .iter()
        .map(|spec| {
            let c = spec.conductor;
            let line = sim.true_centreline(c, 0);
            let (mut umin, mut umax) = (f64::INFINITY, f64::NEG_INFINITY);
            for p in &line.points_px {
                umin = umin.min(p[0]);
                umax = umax.max(p[0]);
            }
            let w = (umax - umin).max(1.0);
            let width = spec.fraction * w;
            let centre = (umin + spec.position * w).clamp(umin + width / 2.0, umax - width / 2.0);
            let (u0, u1) = (centre - width / 2.0, centre + width / 2.0);
            // The conductor's vertical range of motion in those columns over the clip.
            let (mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY);
            let step = (sim.frame_count() / 100).max(1);
            for k in (0..sim.frame_count())
                .step_by(step)
                .chain([sim.frame_count() - 1])
            {
                for p in sim.true_centreline(c, k).points_px {
                    if p[0] >= u0 - 2.0 && p[0] <= u1 + 2.0 {
                        vmin = vmin.min(p[1]);
                        vmax = vmax.max(p[1]);
                    }
                }
            }
            if !vmin.is_finite() {
                vmin = 0.0;
                vmax = sim.intrinsics().height as f64;
            }
            let pad = 12.0;
            OccluderLayout {
                conductor: c,
                fraction: spec.fraction,
                start_s: spec.start_s,
                end_s: spec.end_s,
                u0_px: u0,
                u1_px: u1,
                v0_px: vmin - pad,
                v1_px: vmax + pad,
            }
        })
        .collect()
}

/// How far the occluder's ragged edges wander from its nominal edges, pixels (zero-mean, so
/// the covered fraction is the asked one on average).
const EDGE_WIGGLE_PX: f32 = 3.0;

/// An occluder's look, precomputed once per clip in its in-place position: opacity and colour
/// over its bounding box. Per frame it only moves vertically by a whole number of pixels.
#[derive(Debug, Clone)]
pub struct Sprite {
    /// The layout it was made for.
    pub layout: OccluderLayout,
    /// Image column of the sprite's first column.
    pub u0: i64,
    /// Image row of the sprite's first row when in place.
    pub v0: i64,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Opacity per pixel, row-major.
    pub alpha: Vec<f32>,
    /// Colour per pixel, row-major.
    pub rgb: Vec<[f32; 3]>,
}

impl Sprite {
    /// The sprite of a layout.
    pub fn new(layout: &OccluderLayout, seed: u64) -> Self {
        let m = 2.0 * EDGE_WIGGLE_PX as f64 + 1.0;
        let u0 = (layout.u0_px - m).floor() as i64;
        let u1 = (layout.u1_px + m).ceil() as i64;
        let v0 = (layout.v0_px - 3.0 * m).floor() as i64;
        let v1 = (layout.v1_px + 3.0 * m).ceil() as i64;
        let (width, height) = ((u1 - u0 + 1) as usize, (v1 - v0 + 1) as usize);
        let mut alpha = Vec::with_capacity(width * height);
        let mut rgb = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let (u, v) = ((u0 + x as i64) as f32, (v0 + y as i64) as f32);
                alpha.push(shape_alpha(layout, u, v, seed));
                rgb.push(texture(u, v, seed));
            }
        }
        Sprite {
            layout: *layout,
            u0,
            v0,
            width,
            height,
            alpha,
            rgb,
        }
    }

    /// Whole-pixel vertical offset at `t_s` (0 when in place), and whether it is in view.
    pub fn offset_px(&self, t_s: f64) -> Option<i64> {
        self.layout
            .present(t_s)
            .then(|| self.layout.offset_px(t_s).round() as i64)
    }

    /// Opacity at image pixel `(x, y)` with vertical offset `off`.
    #[inline]
    pub fn alpha_at(&self, x: i64, y: i64, off: i64) -> f32 {
        let (sx, sy) = (x - self.u0, y - off - self.v0);
        if sx < 0 || sy < 0 || sx >= self.width as i64 || sy >= self.height as i64 {
            0.0
        } else {
            self.alpha[sy as usize * self.width + sx as usize]
        }
    }

    /// Colour at image pixel `(x, y)` with vertical offset `off` (inside the sprite).
    #[inline]
    pub fn rgb_at(&self, x: i64, y: i64, off: i64) -> [f32; 3] {
        let (sx, sy) = (x - self.u0, y - off - self.v0);
        self.rgb[sy as usize * self.width + sx as usize]
    }
}

/// Opacity (0..1) of the occluder in place at pixel `(u, v)`: a rectangle with ragged edges.
fn shape_alpha(o: &OccluderLayout, u: f32, v: f32, seed: u64) -> f32 {
    use super::noise::fbm1;
    let wig = |x: f32, s: u64| EDGE_WIGGLE_PX * (2.0 * fbm1(x * 0.09, 3, seed ^ s) - 1.0) * 2.0;
    let left = o.u0_px as f32 + wig(v, 1);
    let right = o.u1_px as f32 + wig(v, 2);
    let top = o.v0_px as f32 + 3.0 * wig(u, 3);
    let bottom = o.v1_px as f32 + 3.0 * wig(u, 4);
    // Signed distance to a rectangle with rounded corners; the radius is no larger than the
    // padding above and below the conductor's range of motion, so the covered columns stay
    // fully covered.
    let r = CORNER_RADIUS_PX;
    let (cu, cv) = (0.5 * (left + right), 0.5 * (top + bottom));
    let qx = (u - cu).abs() - (0.5 * (right - left) - r);
    let qy = (v - cv).abs() - (0.5 * (bottom - top) - r);
    let sd = qx.max(0.0).hypot(qy.max(0.0)) + qx.max(qy).min(0.0) - r;
    (0.5 - sd).clamp(0.0, 1.0)
}

/// Corner radius of an occluder, pixels (at most the padding of its layout).
const CORNER_RADIUS_PX: f32 = 10.0;

/// Colour of the occluder at pixel `(u, v)`: dark evergreen needles with snow on them.
fn texture(u: f32, v: f32, seed: u64) -> [f32; 3] {
    use super::noise::fbm;
    let n = fbm(u * 0.045, v * 0.06, 5, 0.6, seed ^ 0x0cc1);
    let snow = ((n - 0.58) / 0.08).clamp(0.0, 1.0);
    let grain = 0.8 + 0.4 * super::noise::value_noise(u * 0.7, v * 0.35, seed ^ 0x9a1);
    let dark = [0.10 * grain, 0.12 * grain, 0.10 * grain];
    let white = [0.80, 0.81, 0.84];
    [
        dark[0] + (white[0] - dark[0]) * snow,
        dark[1] + (white[1] - dark[1]) * snow,
        dark[2] + (white[2] - dark[2]) * snow,
    ]
}
