//! The sensor streams of `sensors.csv`: laser range at its rate, gimbal pitch and yaw at theirs.
//!
//! - **Range**: the co-axial laser measures along the (shaken) optical axis to the vertical
//!   plane of the aimed conductor at rest. Galloping moves the conductor within that plane
//!   (mostly), so the range is the stable depth of the target, as a field rangefinder aimed at
//!   a galloping line reports; plus a constant bias, Gaussian noise and random dropouts.
//! - **Angles**: the gimbal's encoders report its pose, its slow drift included (not the
//!   tripod shake, which rocks the encoders' base too), plus a constant mounting bias and
//!   Gaussian noise. Yaw is in the gimbal's own frame: `yaw = world_azimuth + span_azimuth -
//!   90 deg`, the inverse of [`gallop_camera::world_azimuth_rad`].

use crate::Simulation;
use gallop_capture::sensors::SensorRow;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Wraps an angle in degrees into (-180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let w = a.rem_euclid(360.0);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}

/// The gimbal's noise-free yaw reading for a world azimuth of the optical axis, degrees.
pub fn gimbal_yaw_deg(world_azimuth_deg: f64, span_azimuth_deg: f64) -> f64 {
    wrap_deg(world_azimuth_deg + span_azimuth_deg - 90.0)
}

/// The constant errors of one recording's sensors: the scene's fixed biases plus the per-seed
/// draws of their spreads (all 0 unless the scene asks for them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorBiases {
    /// Laser range bias, metres.
    pub range_m: f64,
    /// Gimbal pitch bias, degrees.
    pub pitch_deg: f64,
    /// Gimbal yaw bias, degrees.
    pub yaw_deg: f64,
    /// The surveyed span azimuth's error (written minus true), degrees.
    pub span_azimuth_deg: f64,
}

impl SensorBiases {
    /// The biases of `scene`'s sensors. Each spread draws from its own stream, so turning one
    /// on leaves the others' values where they were.
    pub fn of(scene: &crate::Scene) -> Self {
        let s = &scene.sensors;
        let draw = |name: &str, sigma: f64| crate::rng::constant_error(scene.seed, name, sigma);
        SensorBiases {
            range_m: s.range_bias_m + draw("laser-bias", s.range_bias_sigma_m),
            pitch_deg: s.pitch_bias_deg + draw("pitch-bias", s.angle_bias_sigma_deg),
            yaw_deg: s.yaw_bias_deg + draw("yaw-bias", s.angle_bias_sigma_deg),
            span_azimuth_deg: draw("span-survey", s.span_azimuth_survey_sigma_deg),
        }
    }
}

/// The noisy sensor rows of a simulation, sorted by time; rows where only one sensor has a
/// reading leave the other cells empty.
pub fn sensor_rows(sim: &Simulation) -> Vec<SensorRow> {
    let scene = sim.scene();
    let spec = &scene.sensors;
    // The log is stamped by the recorder's clock, as the video is: it runs to the last
    // frame's stamp, and each reading is of the true time of its stamp.
    let timing = sim.timing();
    let t_end = timing.stamp_s.last().copied().unwrap_or(0.0);
    let seed = scene.seed;
    let bias = SensorBiases::of(scene);

    let mut laser_rng = crate::rng::stream(seed, "laser");
    let mut laser: Vec<(f64, Option<f64>)> = Vec::new();
    let mut k = 0usize;
    loop {
        let t = k as f64 / spec.laser_rate_hz;
        if t > t_end + 1e-9 {
            break;
        }
        let dropped = laser_rng.random::<f64>() < spec.range_dropout;
        let n: f64 = StandardNormal.sample(&mut laser_rng);
        let value = (!dropped).then(|| {
            let r = sim.true_range_m(timing.true_time_s(t)) + bias.range_m + spec.range_sigma_m * n;
            (r * 1000.0).round() / 1000.0
        });
        laser.push((t, value));
        k += 1;
    }

    let mut gimbal_rng = crate::rng::stream(seed, "gimbal");
    let drifts = scene.camera.drift.is_on();
    let pitch_yaw_at = |t: f64| {
        if drifts {
            let pose = sim.gimbal_pose_at(t);
            (pose.pitch_rad().to_degrees(), sim.gimbal_yaw_deg_at(t))
        } else {
            (
                sim.gimbal_pose().pitch_rad().to_degrees(),
                sim.gimbal_yaw_deg(),
            )
        }
    };
    let sigma_deg = spec.angle_sigma_arcsec / 3600.0;
    let mut gimbal: Vec<(f64, f64, f64)> = Vec::new();
    let mut j = 0usize;
    loop {
        let t = j as f64 / spec.gimbal_rate_hz;
        if t > t_end + 1e-9 {
            break;
        }
        let (pitch_true, yaw_true) = pitch_yaw_at(timing.true_time_s(t));
        let np: f64 = StandardNormal.sample(&mut gimbal_rng);
        let ny: f64 = StandardNormal.sample(&mut gimbal_rng);
        gimbal.push((
            t,
            pitch_true + bias.pitch_deg + sigma_deg * np,
            wrap_deg(yaw_true + bias.yaw_deg + sigma_deg * ny),
        ));
        j += 1;
    }

    // Merge the two time bases (k / rate is correctly rounded, so equal times are equal floats).
    let mut rows = Vec::with_capacity(laser.len() + gimbal.len());
    let (mut a, mut b) = (0, 0);
    while a < laser.len() || b < gimbal.len() {
        let ta = laser.get(a).map_or(f64::INFINITY, |l| l.0);
        let tb = gimbal.get(b).map_or(f64::INFINITY, |g| g.0);
        let t = ta.min(tb);
        let mut row = SensorRow {
            t_s: t,
            range_m: None,
            pitch_deg: None,
            yaw_deg: None,
        };
        if ta == t {
            row.range_m = laser[a].1;
            a += 1;
        }
        if tb == t {
            row.pitch_deg = Some(gimbal[b].1);
            row.yaw_deg = Some(gimbal[b].2);
            b += 1;
        }
        if row.range_m.is_some() || row.pitch_deg.is_some() {
            rows.push(row);
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_and_yaw_convention() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        // Looking along the span (world azimuth 90) reads the span azimuth.
        assert_eq!(gimbal_yaw_deg(90.0, 37.0), 37.0);
        let yaw = gimbal_yaw_deg(12.0, 112.0);
        let world = gallop_camera::world_azimuth_rad(yaw.to_radians(), 112f64.to_radians());
        assert!((world.to_degrees() - 12.0).abs() < 1e-9);
    }
}
