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
