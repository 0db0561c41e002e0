//! Ground-truth galloping simulator: the video, sensors and exact answers every later stage
//! of gallop is tested and benchmarked on (the paper's Unity "two towers, one span" scene,
//! §4.1.2, rebuilt in Rust).
//!
//! A [`Scene`] (plain serde data: every parameter and the seed; see [`presets`]) becomes a
//! [`Simulation`] with [`Simulation::new`], which checks the scene (naming the parameter at
//! fault), hangs the conductors as catenaries ([`physics::catenary`]), places the camera on
//! the ground aimed at the laser target ([`placement`]) and scales the galloping modes
//! ([`physics::modes`]) so the truth amplitude is exactly the scene's figure. Then:
//!
//! - **truth without pixels**: [`Simulation::conductor_world`] (3D centreline at a station and
//!   time), [`Simulation::camera_at`] (true pose incl. tripod shake),
//!   [`Simulation::true_centreline_px`] (projected, distorted), [`Simulation::sensor_rows`]
//!   (noisy laser and gimbal, as in `sensors.csv`), [`Simulation::truth`] (what `truth.json`
//!   holds, [`gallop_capture::truth::Truth`]);
//! - **pixels**: [`Simulation::render`] draws a frame and optionally its label mask
//!   ([`render`]);
//! - **a capture folder**: [`write_capture`] writes `capture.json`, `sensors.csv`,
//!   `frames/`, `masks/` and `truth.json`.
//!
//! World frame (as everywhere in gallop, see `gallop_camera`): x along the span from tower A
//! (x = 0) to tower B (x = L), y horizontal across it, z up; the camera stands on the -y side.

mod encode;
pub mod error;
pub mod physics;
pub mod placement;
pub mod presets;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sensors;
pub mod shake;
pub mod timing;
pub mod truth;
pub mod write;

pub use error::SimError;
pub use presets::preset_names;
pub use scene::Scene;
pub use write::{write_capture, WriteOptions};

use gallop_camera::{Camera, Intrinsics, Pose};
use gallop_capture::sensors::SensorRow;
use gallop_capture::truth::{ProjectedCentreline, Truth};
use gallop_capture::CaptureMeta;
use image::{GrayImage, RgbImage};
use nalgebra::{Point3, Vector3};
use physics::{Catenary, ConductorMotion, Displacement, GallopModel};
use std::sync::OnceLock;

/// Number of span stations at which truth centrelines are sampled per conductor.
pub const CENTRELINE_STATIONS: usize = 201;

/// One conductor's solved state.
#[derive(Debug, Clone)]
struct ConductorState {
    catenary: Catenary,
    motion: ConductorMotion,
    visible_x_m: [f64; 2],
    stations_x_m: Vec<f64>,
}

/// A checked scene, ready to give truth, sensors and frames.
#[derive(Debug)]
pub struct Simulation {
    scene: Scene,
    intrinsics: Intrinsics,
    pose: Pose,
    model: GallopModel,
    conductors: Vec<ConductorState>,
    shake: shake::Shake,
    target_m: Point3<f64>,
    timing: timing::FrameTiming,
    render_cache: OnceLock<render::StaticLayers>,
}

impl Simulation {
    /// Checks a scene and solves its geometry. Errors name the parameter at fault: negative or
    /// huge sag, a camera standing inside the line corridor, a conductor out of view, a
    /// conductor that would hit the ground, frequencies above Nyquist, ...
    pub fn new(scene: &Scene) -> Result<Self, SimError> {
        scene.validate()?;
        let scene = scene.clone();
        let span_m = scene.span.length_m;
        let mut conductors = Vec::with_capacity(scene.conductors.len());
        for (i, c) in scene.conductors.iter().enumerate() {
            let catenary = Catenary::from_sag(
                span_m,
                c.a_z_m,
                c.b_z_m,
                c.sag_m,
                &format!("conductors.{i}.sag_m"),
            )?;
            let clearance_m = catenary.lowest_z_m() - scene.span.ground_z_m;
            if clearance_m < 2.0 {
                return Err(SimError::invalid(
                    format!("conductors.{i}.sag_m"),
                    c.sag_m,
                    format!(
                        "the conductor's lowest point would be {clearance_m:.1} m above the ground; raise its attachments (a_z_m, b_z_m) or reduce the sag"
                    ),
                ));
            }
            conductors.push(ConductorState {
                catenary,
                motion: ConductorMotion {
                    scale_m: 0.0,
                    lag_rad: c.phase_lag_deg.to_radians(),
                },
                visible_x_m: [0.0, 0.0],
                stations_x_m: Vec::new(),
            });
        }
        let intrinsics = placement::intrinsics(&scene);
        let t = &scene.laser_target;
        let rest = |i: usize, x: f64| -> Point3<f64> {
            let c = &scene.conductors[i];
            let y = c.a_y_m + (c.b_y_m - c.a_y_m) * x / span_m;
            Point3::new(x, y, conductors[i].catenary.z_m(x))
        };
        let target_m = rest(t.conductor, t.station_x_m);
        let pose = placement::place_camera(&scene, &target_m, |x| {
            (0..scene.conductors.len())
                .map(|i| rest(i, x).y)
                .fold(f64::INFINITY, f64::min)
        })?;
        let camera = Camera { intrinsics, pose };
        let mut visible = Vec::new();
        for i in 0..conductors.len() {
            visible.push(visible_range(&camera, span_m, |x| rest(i, x)).ok_or_else(|| {
                SimError::invalid(
                    format!("conductors.{i}"),
                    format!("\"{}\"", scene.conductors[i].label),
                    "the conductor is out of view of the camera (less than 40 px of it would be in the image); aim the camera at it (laser_target, camera.elevation_deg, camera.yaw_deg) or move it",
                )
            })?);
        }
        for (state, vis) in conductors.iter_mut().zip(visible) {
            state.visible_x_m = vis;
            let w = vis[1] - vis[0];
            let lo = (vis[0] - 0.15 * w).max(0.0);
            let hi = (vis[1] + 0.15 * w).min(span_m);
            state.stations_x_m = (0..CENTRELINE_STATIONS)
                .map(|k| lo + (hi - lo) * k as f64 / (CENTRELINE_STATIONS - 1) as f64)
                .collect();
        }
        let model = GallopModel::new(&scene.gallop, span_m);
        let mut sim = Simulation {
            shake: shake::Shake::new(&scene.shake, scene.seed),
            timing: timing::FrameTiming::new(&scene),
            scene,
            intrinsics,
            pose,
            model,
            conductors,
            target_m,
            render_cache: OnceLock::new(),
        };
        // Scale each conductor's modes so its truth amplitude is exactly the asked figure (dz
        // is linear in the scale, so one measurement at unit scale fixes it). A clip shorter
        // than one galloping period is scaled as if it lasted a period: it then sees less than
        // the full amplitude, as a camera would, instead of an exaggerated motion.
        let period_s = 1.0 / sim.scene.gallop.frequency_hz;
        let scale_times: Vec<f64> = if sim.scene.duration_s() >= period_s {
            truth::clip_times_s(&sim)
        } else {
            let n = (period_s * sim.scene.fps).ceil() as usize + 1;
            (0..n).map(|k| k as f64 / sim.scene.fps).collect()
        };
        for i in 0..sim.conductors.len() {
            let want_m = sim.scene.gallop.amplitude_m * sim.scene.conductors[i].amplitude_scale;
            sim.conductors[i].motion.scale_m = 1.0;
            let unit = truth::amplitude_over(&sim, i, &scale_times).amplitude_m;
            if want_m > 0.0 && unit < 1e-9 {
                return Err(SimError::invalid(
                    "gallop.modes",
                    format!("{} modes", sim.scene.gallop.modes.len()),
                    format!(
                        "the modes do not move the visible part of conductor {i} (it lies on a node); add a mode with another number of loops or aim elsewhere"
                    ),
                ));
            }
            sim.conductors[i].motion.scale_m = if want_m > 0.0 { want_m / unit } else { 0.0 };
        }
        for i in 0..sim.conductors.len() {
            let lowest = truth::lowest_point_m(&sim, i);
            let clearance = lowest - sim.scene.span.ground_z_m;
            if clearance < 1.0 {
                return Err(SimError::invalid(
                    "gallop.amplitude_m",
                    sim.scene.gallop.amplitude_m,
                    format!(
                        "conductor {i} would gallop down to {clearance:.1} m above the ground; reduce the amplitude or the sag"
                    ),
                ));
            }
        }
        Ok(sim)
    }

    /// The scene this simulation was built from.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// `capture.json`'s content: frame rate, intrinsics and (when the scene reveals it) the
    /// span azimuth in the gimbal's frame, as surveyed (off by the survey's error).
    pub fn meta(&self) -> CaptureMeta {
        let s = &self.scene.sensors;
        let surveyed = s.span_azimuth_deg + sensors::SensorBiases::of(&self.scene).span_azimuth_deg;
        CaptureMeta::new(
            self.scene.fps,
            self.intrinsics,
            s.reveal_span_azimuth.then_some(surveyed),
        )
    }

    /// Number of frames in the clip.
    pub fn frame_count(&self) -> usize {
        self.scene.frames
    }

    /// Time the picture of frame `frame` was taken, seconds from the first frame: `frame /
    /// fps` for a clean recording, later after dropped frames, off its slot with jitter, and
    /// the repeated frame's time on a duplicated frame (see [`timing`]). Past the clip's end,
    /// `frame / fps`.
    pub fn time_s(&self, frame: usize) -> f64 {
        self.or_nominal(&self.timing.picture_time_s, frame)
    }

    /// The timestamp the camera puts on frame `frame`, seconds from the first frame, on its
    /// own clock (what a reader of the recording sees; [`Simulation::time_s`] is the true
    /// time of the picture). Past the clip's end, `frame / fps`.
    pub fn stamp_s(&self, frame: usize) -> f64 {
        self.or_nominal(&self.timing.stamp_s, frame)
    }

    /// `times[frame]`, or `frame / fps` past the clip's end.
    fn or_nominal(&self, times: &[f64], frame: usize) -> f64 {
        times
            .get(frame)
            .copied()
            .unwrap_or(frame as f64 / self.scene.fps)
    }

    /// The timing of every frame: picture times, video timestamps, repeated pictures.
    pub fn timing(&self) -> &timing::FrameTiming {
        &self.timing
    }

    /// Whether frame `frame` repeats an earlier frame's picture (a duplicated frame).
    pub fn repeats(&self, frame: usize) -> bool {
        self.timing
            .picture_of
            .get(frame)
            .is_some_and(|&p| p != frame)
    }

    /// The camera's intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The gimbal's pose at the first frame: where the camera is aimed, without tripod shake
    /// (and without the gimbal's drift, see [`Self::gimbal_pose_at`]).
    pub fn gimbal_pose(&self) -> Pose {
        self.pose
    }

    /// The true camera of frame `frame`, tripod shake included.
    pub fn camera_at(&self, frame: usize) -> Camera {
        self.camera_at_time(self.time_s(frame))
    }

    /// The true camera at time `t_s`: the gimbal's pose (with its drift), tripod shake and
    /// focus breathing's change of scale included.
    pub fn camera_at_time(&self, t_s: f64) -> Camera {
        let gimbal = self.gimbal_pose_at(t_s);
        let pose = if self.shake.is_still() {
            gimbal
        } else {
            gimbal.perturbed(&self.shake.rotation(t_s))
        };
        let mut intrinsics = self.intrinsics;
        if self.scene.camera.focus.magnification != 0.0 {
            // Breathing changes the focal length: the image scales about the principal point.
            let scale = 1.0 + self.scene.camera.focus.magnification * self.focus_phase(t_s);
            intrinsics.fx *= scale;
            intrinsics.fy *= scale;
        }
        Camera { intrinsics, pose }
    }

    /// The gimbal's pose at `t_s`: where it is aimed, its drift included, without tripod
    /// shake (what its encoders report).
    pub fn gimbal_pose_at(&self, t_s: f64) -> Pose {
        let cam = &self.scene.camera;
        let duration_s = self.scene.duration_s();
        if !cam.drift.is_on() || duration_s <= 0.0 {
            return self.pose;
        }
        let f = t_s / duration_s;
        Pose::from_angles(
            self.pose.position_m,
            (cam.yaw_deg + cam.drift.pan_deg * f).to_radians(),
            (cam.elevation_deg + cam.drift.tilt_deg * f).to_radians(),
            cam.roll_deg.to_radians(),
        )
    }

    /// How far focus breathing has gone at `t_s`, 0..1: `(1 - cos(2 pi t / period)) / 2`.
    pub fn focus_phase(&self, t_s: f64) -> f64 {
        let period_s = self.scene.camera.focus.period_s;
        0.5 * (1.0 - (std::f64::consts::TAU * t_s / period_s).cos())
    }

    /// The extra defocus blur at `t_s`, Gaussian standard deviation in pixels.
    pub fn defocus_px(&self, t_s: f64) -> f64 {
        let d = self.scene.camera.focus.defocus_px;
        if d > 0.0 {
            d * self.focus_phase(t_s)
        } else {
            0.0
        }
    }

    /// The rolling shutter's readout time from the top row to the bottom one, seconds (0 =
    /// global shutter).
    pub fn readout_s(&self) -> f64 {
        self.scene.camera.readout_ms / 1000.0
    }

    /// When image row `v` (pixel centres at integer rows) of a frame taken at `frame_t_s` is
    /// exposed: the frame's time is its top row's, the bottom row comes `readout_s` later.
    pub fn row_time_s(&self, frame_t_s: f64, v: f64) -> f64 {
        let rows = (self.intrinsics.height.max(2) - 1) as f64;
        frame_t_s + self.readout_s() * v / rows
    }

    /// Where the world point `point(t)` (a point that moves with time) is imaged on the frame
    /// taken at `frame_t_s`: with a global shutter the true camera's projection at that
    /// time; with a rolling shutter the pixel whose row was exposed at the time the point was
    /// there, `v = proj_v(point(t(v)))` (solved by fixed-point iteration: within one readout
    /// a point moves a few pixels at most, so each step shrinks the error by a factor of a
    /// hundred or more).
    pub fn imaged_px(
        &self,
        frame_t_s: f64,
        point: impl Fn(f64) -> Point3<f64>,
    ) -> Option<[f64; 2]> {
        let mut px = self.camera_at_time(frame_t_s).project(&point(frame_t_s))?;
        if self.readout_s() > 0.0 {
            for _ in 0..6 {
                let t = self.row_time_s(frame_t_s, px[1]);
                let next = self.camera_at_time(t).project(&point(t))?;
                let moved = (next[1] - px[1]).abs();
                px = next;
                if moved < 1e-9 {
                    break;
                }
            }
        }
        Some(px)
    }

    /// Number of conductors.
    pub fn conductor_count(&self) -> usize {
        self.conductors.len()
    }

    /// The shared galloping model.
    pub fn model(&self) -> &GallopModel {
        &self.model
    }

    /// The static catenary of a conductor.
    pub fn catenary(&self, conductor: usize) -> &Catenary {
        &self.conductors[conductor].catenary
    }

    /// A conductor's share of the galloping (its metre scale and phase lag).
    pub fn motion(&self, conductor: usize) -> &ConductorMotion {
        &self.conductors[conductor].motion
    }

    /// Rest (static catenary) centreline point of a conductor at station `x_m`.
    pub fn rest_point(&self, conductor: usize, x_m: f64) -> Point3<f64> {
        let c = &self.scene.conductors[conductor];
        let y = c.a_y_m + (c.b_y_m - c.a_y_m) * x_m / self.scene.span.length_m;
        Point3::new(x_m, y, self.conductors[conductor].catenary.z_m(x_m))
    }

    /// Galloping displacement of a conductor at station `x_m` and time `t_s`.
    pub fn displacement(&self, conductor: usize, x_m: f64, t_s: f64) -> Displacement {
        self.model
            .displacement(&self.conductors[conductor].motion, x_m, t_s)
    }

    /// The centreline point of a conductor at span station `x_m` (metres from tower A) and
    /// time `t_s`, world metres.
    pub fn conductor_world(&self, conductor: usize, t_s: f64, x_m: f64) -> Point3<f64> {
        let d = self.displacement(conductor, x_m, t_s);
        self.rest_point(conductor, x_m) + Vector3::new(0.0, d.dy_m, d.dz_m)
    }

    /// Stations `[x_min, x_max]` whose rest point is inside the unshaken camera's image.
    pub fn visible_x_m(&self, conductor: usize) -> [f64; 2] {
        self.conductors[conductor].visible_x_m
    }

    /// The stations at which truth centrelines are sampled for a conductor (the visible range
    /// widened by 15 % each side, within the span).
    pub fn centreline_stations_m(&self, conductor: usize) -> &[f64] {
        &self.conductors[conductor].stations_x_m
    }

    /// The conductor's centreline as imaged on `frame` (distorted pixels, true pose), at the
    /// stations whose point lies inside the image, ordered by station.
    /// With a rolling shutter each point is where the conductor was when its row was exposed
    /// ([`Self::imaged_px`]).
    pub fn true_centreline(&self, conductor: usize, frame: usize) -> ProjectedCentreline {
        let cam = self.camera_at(frame);
        let t = self.time_s(frame);
        let rolling = self.readout_s() > 0.0;
        let mut out = ProjectedCentreline::default();
        for &x in &self.conductors[conductor].stations_x_m {
            let px = if rolling {
                self.imaged_px(t, |tp| self.conductor_world(conductor, tp, x))
            } else {
                cam.project(&self.conductor_world(conductor, t, x))
            };
            if let Some(px) = px {
                if self.intrinsics.contains(px) {
                    out.x_m.push(x);
                    out.points_px.push(px);
                }
            }
        }
        out
    }

    /// The pixel points of [`Self::true_centreline`].
    pub fn true_centreline_px(&self, conductor: usize, frame: usize) -> Vec<[f64; 2]> {
        self.true_centreline(conductor, frame).points_px
    }

    /// [`Self::true_centreline_px`] in the form the contour stage delivers centrelines: `n`
    /// (>= 2) points uniform in u from the first visible column to the last. `None` when
    /// fewer than 10 points are visible, where the contour stage reports no centreline either.
    pub fn true_centreline_resampled_px(
        &self,
        conductor: usize,
        frame: usize,
        n: usize,
    ) -> Option<Vec<[f64; 2]>> {
        let p = self.true_centreline_px(conductor, frame);
        (p.len() >= 10 && n >= 2).then(|| resample_u(&p, n))
    }

    /// The laser target at rest, world metres.
    pub fn laser_target_m(&self) -> Point3<f64> {
        self.target_m
    }

    /// The noise-free laser range at `t_s`: along the true (shaken) optical axis to the aimed
    /// conductor's vertical plane at rest, metres.
    pub fn true_range_m(&self, t_s: f64) -> f64 {
        let cam = self.camera_at_time(t_s);
        let c = &self.scene.conductors[self.scene.laser_target.conductor];
        let normal = Vector3::new(-(c.b_y_m - c.a_y_m) / self.scene.span.length_m, 1.0, 0.0);
        let offset = normal.dot(&self.target_m.coords);
        let ray = gallop_camera::Ray {
            origin_m: cam.pose.position_m,
            direction: cam.pose.forward(),
        };
        match ray.intersect_plane(&normal, offset) {
            Some(p) => (p - ray.origin_m).norm(),
            None => (self.target_m - ray.origin_m).norm(),
        }
    }

    /// The gimbal's noise-free yaw reading (its own frame) at the first frame, degrees.
    pub fn gimbal_yaw_deg(&self) -> f64 {
        sensors::gimbal_yaw_deg(
            self.pose.azimuth_rad().to_degrees(),
            self.scene.sensors.span_azimuth_deg,
        )
    }

    /// The gimbal's noise-free yaw reading at `t_s` (its drift included), degrees.
    pub fn gimbal_yaw_deg_at(&self, t_s: f64) -> f64 {
        sensors::gimbal_yaw_deg(
            self.gimbal_pose_at(t_s).azimuth_rad().to_degrees(),
            self.scene.sensors.span_azimuth_deg,
        )
    }

    /// The noisy sensor rows, as written to `sensors.csv`.
    pub fn sensor_rows(&self) -> Vec<SensorRow> {
        sensors::sensor_rows(self)
    }

    /// Everything `truth.json` holds (see [`gallop_capture::truth`] for the definitions).
    pub fn truth(&self) -> Truth {
        truth::build(self)
    }

    /// Renders frame `frame` into `rgb` (reallocated to the camera's size if needed) and, when
    /// given, its label mask (pixel value = conductor id + 1, 0 = none; the rule that turns a
    /// sub-pixel line into mask pixels is in [`render::conductors`]). The static layers are
    /// built on the first call (tens of milliseconds) and reused.
    pub fn render(&self, frame: usize, rgb: &mut RgbImage, labels: Option<&mut GrayImage>) {
        let layers = self.static_layers();
        // A duplicated frame is its original, noise included.
        let shown = self.timing.picture_of.get(frame).copied().unwrap_or(frame);
        render::render_frame(self, layers, shown, rgb, labels);
    }

    /// The per-clip static layers of the renderer (built on first use).
    pub fn static_layers(&self) -> &render::StaticLayers {
        self.render_cache
            .get_or_init(|| render::StaticLayers::new(self))
    }
}

/// The longest run of stations whose point is inside the image, `[x_min, x_max]`, if it
/// spans at least 40 px.
fn visible_range(
    camera: &Camera,
    span_m: f64,
    point: impl Fn(f64) -> Point3<f64>,
) -> Option<[f64; 2]> {
    const N: usize = 2001;
    let inside = |x: f64| {
        camera
            .project(&point(x))
            .is_some_and(|px| camera.intrinsics.contains(px))
    };
    let xs: Vec<f64> = (0..N).map(|k| span_m * k as f64 / (N - 1) as f64).collect();
    let flags: Vec<bool> = xs.iter().map(|&x| inside(x)).collect();
    let (mut best, mut run_start) = (None::<(usize, usize)>, None::<usize>);
    for (k, on) in flags.iter().copied().chain([false]).enumerate() {
        match (on, run_start) {
            (true, None) => run_start = Some(k),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| k - 1 - s > b - a) {
                    best = Some((s, k - 1));
                }
                run_start = None;
            }
            _ => {}
        }
    }
    let (a, b) = best?;
    // Refine each end between the last inside and first outside sample.
    let refine = |mut lo_in: f64, mut hi_out: f64| {
        for _ in 0..40 {
            let mid = 0.5 * (lo_in + hi_out);
            if inside(mid) {
                lo_in = mid;
            } else {
                hi_out = mid;
            }
        }
        lo_in
    };
    let x0 = if a == 0 {
        0.0
    } else {
        refine(xs[a], xs[a - 1])
    };
    let x1 = if b == N - 1 {
        span_m
    } else {
        refine(xs[b], xs[b + 1])
    };
    let p0 = camera.project(&point(x0))?;
    let p1 = camera.project(&point(x1))?;
    let len_px = (p1[0] - p0[0]).hypot(p1[1] - p0[1]);
    (len_px >= 40.0 && x1 > x0).then_some([x0, x1])
}

/// `n` points uniform in u along a polyline ordered by u, linear between its points.
fn resample_u(pts: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let (u0, u1) = (pts[0][0], pts[pts.len() - 1][0]);
    let mut out = Vec::with_capacity(n);
    let mut i = 1;
    for k in 0..n {
        let u = u0 + (u1 - u0) * k as f64 / (n - 1) as f64;
        while i < pts.len() - 1 && pts[i][0] < u {
            i += 1;
        }
        let (a, b) = (pts[i - 1], pts[i]);
        let w = if b[0] > a[0] {
            (u - a[0]) / (b[0] - a[0])
        } else {
            0.0
        };
        out.push([u, a[1] + w * (b[1] - a[1])]);
    }
    out
}
