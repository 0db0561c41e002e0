//! Image stabilisation: the tripod's shake, measured on the static background and removed from
//! the centrelines before they are mapped to metres.
//!
//! The first analysed frame is the reference; every later one is registered to it
//! (`gallop_imgproc::register`: the camera rotation, with a gain and an offset, fitted to the
//! whole static background at once, the conductors masked out, snow and birds down-weighted),
//! starting from the previous frame's rotation. Matching against the first frame, not the
//! previous one, keeps errors from accumulating.
//!
//! The rotations are relative to the first frame, which is itself shaken. The gimbal log
//! tells how the camera was turned on purpose (a slow pan), so the shake of frame `i` is
//! `S_i = R_i S_0 P_i^T` (`R_i` measured, `P_i` the gimbal's turn since frame 0), and `S_0`
//! is fixed by the shake having no mean over the clip (wind rocks the tripod about its rest
//! position). Every centreline point is then moved to where the unshaken camera, posed by the
//! gimbal, would have seen it.

use gallop_camera::{Intrinsics, Pose};
use gallop_capture::{Frame, Sensors};
use gallop_geometry::{derotate_px, mean_rotation, Stabilisation, StabilisationStatus};
use gallop_imgproc::register::{Pinhole, Reference};
use nalgebra::{Point3, Rotation3};

/// Settings of the stabilisation.
#[derive(Debug, Clone, PartialEq)]
pub struct StabiliseConfig {
    /// Measure and remove the shake (off: the centrelines are mapped as tracked).
    pub enabled: bool,
    /// A frame's rotation counts when the background fixes its tilt and pan to this standard
    /// error, pixels.
    pub max_sigma_px: f64,
    /// Share of the analysed frames that must be stabilised for the clip to count as
    /// stabilised; below it the shake is reported as not removed.
    pub min_frame_share: f64,
    /// Pixels kept clear across each conductor's line (besides half its width and how far it
    /// moved since the frame before).
    pub margin_px: f64,
}

impl Default for StabiliseConfig {
    fn default() -> Self {
        StabiliseConfig {
            enabled: true,
            max_sigma_px: 0.08,
            min_frame_share: 0.8,
            // A sample's reach on the reduced image, and 2 px for the wire's blurred edge: with
            // 6 px the wire's edge reached the samples beside it, and on a sky with little
            // texture of its own its galloping became the "shake" (table5-30 seed 2: +3.8 %
            // amplitude, marked ok).
            margin_px: gallop_imgproc::register::FOOTPRINT_PX + 2.0,
        }
    }
}

/// One analysed frame's measured rotation from the first frame.
#[derive(Debug, Clone)]
struct FrameRotation {
    rotation: Rotation3<f64>,
    /// Standard error of tilt and pan, pixels.
    sigma_px: f64,
}

/// The stabiliser of one run.
pub(crate) struct Stabiliser {
    cfg: StabiliseConfig,
    reference: Option<Reference>,
    last: Rotation3<f64>,
    /// Per analysed frame; `None` where the background did not fix the rotation.
    rotations: Vec<Option<FrameRotation>>,
}

fn pinhole(k: &Intrinsics) -> Pinhole {
    Pinhole {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    }
}

/// Whether `p` lies within `margin_px` (across) of any of the centrelines.
fn near_a_line(p: [f64; 2], lines: &[&[[f64; 2]]], margin_px: f64) -> bool {
    lines.iter().any(|pts| {
        let i = pts.partition_point(|q| q[0] < p[0]);
        if i == 0 || i >= pts.len() {
            return false;
        }
        let (a, b) = (pts[i - 1], pts[i]);
        let w = if b[0] > a[0] {
            (p[0] - a[0]) / (b[0] - a[0])
        } else {
            0.0
        };
        (a[1] + w * (b[1] - a[1]) - p[1]).abs() < margin_px
    })
}

impl Stabiliser {
    pub(crate) fn new(cfg: StabiliseConfig) -> Self {
        Stabiliser {
            cfg,
            reference: None,
            last: Rotation3::identity(),
            rotations: Vec::new(),
        }
    }

    /// Makes the first frame the reference, its conductors' lines (`lines`, `margin_px`
    /// across) masked out.
    pub(crate) fn start(
        &mut self,
        frame: &Frame,
        intrinsics: &Intrinsics,
        lines: &[&[[f64; 2]]],
        margin_px: f64,
    ) {
        if !self.cfg.enabled {
            return;
        }
        let mask = |u: f64, v: f64| near_a_line([u, v], lines, margin_px);
        self.reference = Some(Reference::new(frame.luma(), pinhole(intrinsics), &mask));
        self.rotations.push(Some(FrameRotation {
            rotation: Rotation3::identity(),
            sigma_px: 0.0,
        }));
    }

    /// Measures the rotation of `frame` from the first, the conductors' current lines masked.
    pub(crate) fn track(&mut self, frame: &Frame, lines: &[&[[f64; 2]]], margin_px: f64) {
        let Some(reference) = &self.reference else {
            return;
        };
        let mask = |u: f64, v: f64| near_a_line([u, v], lines, margin_px);
        let fit = reference
            .register(frame.luma(), &self.last, &mask)
            .map(|r| FrameRotation {
                rotation: r.rotation,
                sigma_px: r.sigma_px[0].max(r.sigma_px[1]),
            })
            .filter(|r| r.sigma_px <= self.cfg.max_sigma_px);
        if let Some(f) = &fit {
            self.last = f.rotation;
        }
        self.rotations.push(fit);
    }

    /// Forgets the rotations of the first `frames` analysed frames (a live run's window has
    /// moved past them; the reference stays).
    pub(crate) fn forget(&mut self, frames: usize) {
        self.rotations.drain(..frames.min(self.rotations.len()));
    }

    /// What stage 4 needs of the shake from the `from`-th analysed frame held on (a copy, so
    /// a window can be measured while tracking goes on).
    pub(crate) fn record_from(&self, from: usize) -> ShakeRecord {
        ShakeRecord {
            cfg: self.cfg.clone(),
            samples: self.reference.as_ref().map_or(0, |r| r.len()),
            rotations: self.rotations[from.min(self.rotations.len())..].to_vec(),
        }
    }
}

/// The measured rotations of a stretch of analysed frames.
#[derive(Debug, Clone)]
pub(crate) struct ShakeRecord {
    cfg: StabiliseConfig,
    /// Background samples of the reference.
    samples: usize,
    rotations: Vec<Option<FrameRotation>>,
}

impl ShakeRecord {
    /// Removes the shake from every frame's centreline (in place) and says what was done.
    /// `times_s` are the analysed frames' times; frames whose rotation is unknown lose their
    /// centrelines when the rest are stabilised (their shake would stay in the motion).
    pub(crate) fn apply(
        &self,
        intrinsics: &Intrinsics,
        sensors: &Sensors,
        times_s: &[f64],
        centrelines: &mut [Vec<Option<Vec<[f64; 2]>>>],
    ) -> Stabilisation {
        let rotations = &self.rotations[..];
        let frames = times_s.len();
        let mut report = Stabilisation {
            status: StabilisationStatus::Off,
            samples: self.samples,
            frames_stabilised: 0,
            frames,
            shake_rms_deg: 0.0,
            shake_max_deg: 0.0,
            precision_px: 0.0,
            message: "stabilisation off: the centrelines are mapped as tracked".into(),
        };
        if !self.cfg.enabled {
            return report;
        }
        let measured: Vec<&FrameRotation> = rotations.iter().flatten().collect();
        report.frames_stabilised = measured.len();
        // The reference frame's own zero error is not a measurement.
        let mut sig: Vec<f64> = measured
            .iter()
            .map(|r| r.sigma_px)
            .filter(|&s| s > 0.0)
            .collect();
        sig.sort_by(f64::total_cmp);
        report.precision_px = sig.get(sig.len() / 2).copied().unwrap_or(0.0);
        if frames < 2 || (measured.len() as f64) < self.cfg.min_frame_share * frames as f64 {
            report.status = StabilisationStatus::NoBackground;
            report.message = format!(
                "too little static background to measure camera shake (its rotation fixed to {:.2} px on {} of {frames} frames): shake, if any, stays in the motion; frame a treeline, a building or a tower with the conductors",
                self.cfg.max_sigma_px,
                sig.len() + usize::from(frames < 2),
            );
            return report;
        }
        let gimbal = gimbal_turns(sensors, times_s);
        let shakes = shakes(rotations, &gimbal);
        let deg = |r: &Rotation3<f64>| {
            let v = r.scaled_axis();
            v.x.hypot(v.y).to_degrees()
        };
        let known: Vec<f64> = shakes.iter().flatten().map(deg).collect();
        report.shake_rms_deg =
            (known.iter().map(|d| d * d).sum::<f64>() / known.len() as f64).sqrt();
        report.shake_max_deg = known.iter().copied().fold(0.0, f64::max);
        for per_frame in centrelines.iter_mut() {
            for (line, shake) in per_frame.iter_mut().zip(&shakes) {
                let Some(pts) = line.as_ref() else { continue };
                *line = shake.as_ref().and_then(|s| {
                    pts.iter()
                        .map(|&p| derotate_px(intrinsics, s, p))
                        .collect::<Option<Vec<_>>>()
                });
            }
        }
        report.status = StabilisationStatus::Applied;
        let dropped = frames - measured.len();
        report.message = format!(
            "camera shake removed: {:.3} deg RMS ({:.3} deg at most), measured on the background to {:.3} px per frame{}",
            report.shake_rms_deg,
            report.shake_max_deg,
            report.precision_px,
            if dropped > 0 {
                format!("; {dropped} frames where the background did not fix it are left out")
            } else {
                String::new()
            }
        );
        report
    }
}

/// The gimbal's turn since the first analysed frame, per frame (`G_i G_0^T`, identity where
/// the log has no attitude).
fn gimbal_turns(sensors: &Sensors, times_s: &[f64]) -> Vec<Rotation3<f64>> {
    let pose = |t: f64| {
        let r = sensors.at(t);
        (!r.angle_gap && r.pitch_rad.is_finite() && r.yaw_rad.is_finite()).then(|| {
            // The span azimuth only turns the world about the vertical, which cancels in the
            // relative turn.
            Pose::from_angles(Point3::origin(), r.yaw_rad, r.pitch_rad, 0.0).world_to_camera
        })
    };
    let g0 = times_s.first().and_then(|&t| pose(t));
    times_s
        .iter()
        .map(|&t| match (pose(t), g0) {
            (Some(g), Some(g0)) => g * g0.inverse(),
            _ => Rotation3::identity(),
        })
        .collect()
}

/// Each frame's shake `S_i = R_i S_0 P_i^T`, with `S_0` chosen so that the shakes have no
/// mean (a few fixed-point steps: the rotations are small, so they nearly commute).
fn shakes(
    rotations: &[Option<FrameRotation>],
    gimbal: &[Rotation3<f64>],
) -> Vec<Option<Rotation3<f64>>> {
    let mut s0 = Rotation3::identity();
    let each = |s0: &Rotation3<f64>| -> Vec<Option<Rotation3<f64>>> {
        rotations
            .iter()
            .zip(gimbal)
            .map(|(r, p)| r.as_ref().map(|r| r.rotation * s0 * p.inverse()))
            .collect()
    };
    for _ in 0..4 {
        let s: Vec<Rotation3<f64>> = each(&s0).into_iter().flatten().collect();
        let m = mean_rotation(&s);
        s0 = m.inverse() * s0;
    }
    each(&s0)
}
