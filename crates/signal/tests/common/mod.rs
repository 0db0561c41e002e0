//! Simulator scenes as plain stage-4 input: truth centrelines (resampled to 200 points like
//! the contour stage's output, optionally with pixel noise) and the noisy sensor log.

use gallop_camera::Intrinsics;
use gallop_capture::Sensors;
use gallop_geometry::{CentrelineTracks, ClipInput};
use gallop_sim::{Scene, Simulation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// One clip's data, owned.
pub struct Clip {
    pub times: Vec<f64>,
    pub tracks: CentrelineTracks,
    pub intrinsics: Intrinsics,
    pub sensors: Sensors,
    pub span_azimuth_deg: Option<f64>,
}

impl Clip {
    pub fn input(&self) -> ClipInput<'_> {
        ClipInput {
            frame_times_s: &self.times,
            centrelines: &self.tracks,
            intrinsics: &self.intrinsics,
            sensors: &self.sensors,
        }
    }
}

/// A clip from a scene: every `every`-th frame, truth centrelines with `noise_px` Gaussian
/// noise on v.
pub fn clip(scene: &Scene, every: usize, noise_px: f64, seed: u64) -> (Simulation, Clip) {
    let sim = Simulation::new(scene).expect("valid scene");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_px.max(1e-300)).unwrap();
    let frames: Vec<usize> = (0..sim.frame_count()).step_by(every).collect();
    let times: Vec<f64> = frames.iter().map(|&f| sim.time_s(f)).collect();
    let tracks = (0..sim.conductor_count())
        .map(|c| {
            frames
                .iter()
                .map(|&f| {
                    sim.true_centreline_resampled_px(c, f, 200).map(|mut r| {
                        if noise_px > 0.0 {
                            for q in &mut r {
                                q[1] += noise.sample(&mut rng);
                            }
                        }
                        r
                    })
                })
                .collect()
        })
        .collect();
    let meta = sim.meta();
    let clip = Clip {
        times,
        tracks,
        intrinsics: *sim.intrinsics(),
        sensors: Sensors::from_rows(&sim.sensor_rows()),
        span_azimuth_deg: meta.span_azimuth_deg,
    };
    (sim, clip)
}

/// The paper's Table 5 condition (2.0 m, 0.5 Hz) with three phases 4 m apart, one above the
/// other (or side by side, 5 m apart), the laser on the middle one; in-plane galloping unless
/// `axis_ratio` > 0.
pub fn three_phases(
    elevation_deg: f64,
    yaw_deg: f64,
    axis_ratio: f64,
    horizontal: bool,
    seed: u64,
) -> Scene {
    let mut s = Scene::preset("table5-30", seed).unwrap();
    s.camera.elevation_deg = elevation_deg;
    s.camera.yaw_deg = yaw_deg;
    s.gallop.axis_ratio = axis_ratio;
    s.gallop.tilt_deg = 0.0;
    s.conductors = (0..3)
        .map(|k| {
            let (y, z) = if horizontal {
                (-5.0 + 5.0 * k as f64, 24.0)
            } else {
                (0.0, 32.0 - 4.0 * k as f64)
            };
            gallop_sim::scene::ConductorSpec {
                label: ["A", "B", "C"][k].into(),
                a_y_m: y,
                b_y_m: y,
                a_z_m: z,
                b_z_m: z,
                phase_lag_deg: 40.0 * k as f64,
                ..Default::default()
            }
        })
        .collect();
    s.laser_target.conductor = 1;
    s
}
