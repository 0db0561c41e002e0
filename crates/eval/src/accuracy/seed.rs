//! One seed of one row: the truth centrelines with pixel noise, the simulated sensors, and
//! what each mapping measures from them.

use super::error::AccuracyError;
use super::rows::{scene, Row, Settings};
use crate::operator::{Operator, Sighting, TapPlace, Tapped};
use gallop_capture::Sensors;
use gallop_geometry::{CentrelineTracks, ClipInput, GeometryConfig, Mapping, PlaneSpec};
use gallop_pipeline::analysed;
use gallop_signal::uncertainty::NoiseModel;
use gallop_signal::{measure, MeasureConfig, Measurement};
use gallop_sim::Simulation;

/// SplitMix64 and Box-Muller: a seeded Gaussian for the pixel noise. Written out rather than
/// taken from `rand_distr`: the bench's figures are pinned to this exact stream.
struct Gauss(u64);

impl Gauss {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn sample(&mut self) -> f64 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// One seed of one row: truth and what each mapping measured.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedOutcome {
    /// Per mapping (in [`Mapping::ALL`] order), per conductor: measured amplitude.
    pub amplitude: Vec<Vec<Option<f64>>>,
    /// Per conductor: the true amplitude, metres.
    pub amplitude_truth: Vec<f64>,
    /// Span-plane: per conductor, the amplitude's 95 % interval.
    pub amp_ci: Vec<Option<[f64; 2]>>,
    /// Span-plane: per conductor, the frequency and its 95 % interval, Hz.
    pub frequency: Vec<Option<(f64, [f64; 2])>>,
    /// Per conductor: the true frequency, Hz.
    pub frequency_truth: Vec<f64>,
    /// Span-plane: per measured pair, the minimum spacing and its 95 % interval, metres.
    pub spacing: Vec<Option<(f64, [f64; 2])>>,
    /// Per measured pair: the true minimum spacing, metres.
    pub spacing_truth: Vec<f64>,
    /// ipm-elt: whether its pitch came from the vanishing point.
    pub ipm_vp_pitch: bool,
}

/// The operator of this bench: it only says which conductor the laser is on and where the
/// planes are (the centrelines are the truth's), for every conductor the truth tracks hold.
const OPERATOR: Operator = Operator {
    tapped: Tapped::Every,
    place: TapPlace::Column {
        u_frac: 0.5,
        v_margin_px: None,
        below_px: 0.0,
    },
};

/// The device's specification as a user would enter it: the laser's per-reading noise and
/// accuracy class, the gimbal's encoder noise and a mounting-bias tolerance that the
/// simulator's fixed biases (0.02°, -0.03°) fall within; and the line's orbit shape.
fn noise_model(sim: &Simulation) -> NoiseModel {
    let spec = &sim.scene().sensors;
    NoiseModel {
        range_sigma_m: Some(spec.range_sigma_m),
        range_bias_sigma_m: 0.3,
        angle_sigma_deg: spec.angle_sigma_arcsec / 3600.0,
        angle_bias_sigma_deg: 0.05,
        span_azimuth_sigma_deg: 0.2,
        pixel_sigma_px: None,
        // A camera crystal's tolerance; the simulator's clock is exact, so the frequency
        // intervals are conservative here.
        clock_ppm: 50.0,
        // The scene's orbit shape, stated as the planes are: the in-plane rows then allow
        // nothing for it and the elliptical rows what their orbits can add.
        unobserved_orbit_axis_ratio: sim.scene().gallop.axis_ratio,
    }
}

/// The truth centrelines of the analysed frames, resampled to 200 points like the contour
/// stage's output, with seeded Gaussian noise on v; and the frames' times.
fn noisy_tracks(sim: &Simulation, seed: u64, s: &Settings) -> (CentrelineTracks, Vec<f64>) {
    let fps = sim.scene().fps;
    let frames: Vec<usize> = (0..sim.frame_count())
        .filter(|&i| analysed(i, fps, s.analysis_fps))
        .collect();
    let times: Vec<f64> = frames.iter().map(|&f| sim.time_s(f)).collect();
    let mut noise = Gauss(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 0x5eed);
    let tracks: CentrelineTracks = (0..sim.conductor_count())
        .map(|c| {
            frames
                .iter()
                .map(|&f| {
                    sim.true_centreline_resampled_px(c, f, 200).map(|mut r| {
                        for q in &mut r {
                            q[1] += s.pixel_noise * noise.sample();
                        }
                        r
                    })
                })
                .collect()
        })
        .collect();
    (tracks, times)
}

/// The laser conductor and one plane per conductor, as the operator gives them.
fn laser_and_planes(row: &Row, sim: &Simulation) -> Result<(usize, Vec<PlaneSpec>), AccuracyError> {
    let op = OPERATOR.taps(&Sighting::of_simulation(sim));
    match op.laser_tap {
        Some(laser) if op.untapped.is_empty() => Ok((laser, op.planes)),
        _ => Err(AccuracyError::NotInView {
            row: row.name,
            conductors: op.untapped,
        }),
    }
}

/// Measures one seed of one row with the three mappings.
pub(super) fn run_seed(row: &Row, seed: u64, s: &Settings) -> Result<SeedOutcome, AccuracyError> {
    let scene = scene(row, seed, s.frames)?;
    let sim = Simulation::new(&scene).map_err(|source| AccuracyError::Sim {
        row: row.name,
        seed,
        source,
    })?;
    let truth = sim.truth();
    let (tracks, times) = noisy_tracks(&sim, seed, s);
    let sensors = Sensors::from_rows(&sim.sensor_rows());
    let meta = sim.meta();
    let input = ClipInput {
        frame_times_s: &times,
        centrelines: &tracks,
        intrinsics: &meta.camera,
        sensors: &sensors,
    };
    let (laser, planes) = laser_and_planes(row, &sim)?;
    let noise_model = noise_model(&sim);
    let run = |mapping: Mapping, replicates: usize| -> Result<Measurement, AccuracyError> {
        let cfg = MeasureConfig {
            geometry: GeometryConfig {
                mapping,
                span_azimuth_deg: meta.span_azimuth_deg,
                laser_conductor: laser,
                planes: planes.clone(),
                ..Default::default()
            },
            noise: noise_model,
            monte_carlo: replicates,
            seed,
            ..Default::default()
        };
        measure(&input, &cfg).map_err(|source| AccuracyError::Measure {
            row: row.name,
            seed,
            mapping,
            source,
        })
    };
    let mut amplitude = Vec::new();
    let mut main = None;
    let mut ipm_vp_pitch = false;
    for mapping in Mapping::ALL {
        let m = if mapping == Mapping::SpanPlane {
            run(mapping, s.replicates)?
        } else {
            // Only the value is compared for the other mappings: no Monte Carlo.
            run(mapping, 0)?
        };
        amplitude.push(
            m.conductors
                .iter()
                .map(|c| c.amplitude.value().map(|a| a.amplitude_m))
                .collect(),
        );
        if mapping == Mapping::IpmElt {
            ipm_vp_pitch = m
                .geometry
                .as_ref()
                .and_then(|g| g.ipm.as_ref())
                .is_some_and(|i| {
                    i.pitch_source == gallop_geometry::ipm::PitchSource::VanishingPoint
                });
        }
        if mapping == Mapping::SpanPlane {
            main = Some(m);
        }
    }
    let m = main.expect("span-plane ran");
    // The truth lists the adjacent pairs; the outer phases' spacing is not a target.
    let adjacent: Vec<_> = m.pairs.iter().filter(|p| p.adjacent).collect();
    let spacing_truth: Vec<f64> = adjacent
        .iter()
        .map(|p| {
            truth
                .spacings
                .iter()
                .find(|s| s.a == p.a && s.b == p.b)
                .map_or(f64::NAN, |s| s.min_spacing_m)
        })
        .collect();
    if spacing_truth.iter().any(|s| !s.is_finite()) {
        return Err(AccuracyError::NoSpacingTruth { row: row.name });
    }
    Ok(SeedOutcome {
        amplitude,
        amplitude_truth: truth.conductors.iter().map(|c| c.amplitude_m).collect(),
        amp_ci: m
            .conductors
            .iter()
            .map(|c| c.amplitude.value().map(|a| a.ci95_m))
            .collect(),
        frequency: m
            .conductors
            .iter()
            .map(|c| c.frequency.value().map(|f| (f.frequency_hz, f.ci95_hz)))
            .collect(),
        frequency_truth: truth.conductors.iter().map(|c| c.frequency_hz).collect(),
        spacing: adjacent
            .iter()
            .map(|p| p.spacing.value().map(|s| (s.min_spacing_m, s.ci95_m)))
            .collect(),
        spacing_truth,
        ipm_vp_pitch,
    })
}
