//! Galloping as a sum of standing modes with elliptical trajectories.
//!
//! Each mode `m` has a shape `sin(loops_m pi x / L)` along the span (single-loop, two-loop, ...)
//! and oscillates at `harmonic_m` times the fundamental frequency. In the plane across the
//! conductor, a point moves on an ellipse (Den Hartog galloping of an iced conductor traces a
//! tilted ellipse, mostly vertical): major semi-axis along the direction tilted `tilt` from
//! vertical towards +y, minor semi-axis `axis_ratio` times smaller, a quarter period out of phase.
//!
//! The fundamental phase is `theta(t) = 2 pi (f0 t + drift t^2 / 2)` (a linear frequency drift
//! makes non-stationary galloping) and the amplitude envelope `1 + growth t`. Each conductor
//! lags the reference motion by its own phase, so two phases do not move together and their
//! spacing compresses and stretches; each has its own metre scale, chosen by the simulation so
//! that its truth amplitude is exactly the asked figure.

use crate::scene::{GallopSpec, ModeSpec};
use std::f64::consts::PI;

/// The shared galloping motion of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct GallopModel {
    /// Span length, metres.
    pub span_m: f64,
    /// Fundamental frequency at t = 0, Hz.
    pub frequency_hz: f64,
    /// Frequency drift, Hz/s.
    pub drift_hz_per_s: f64,
    /// Amplitude growth, fraction per second.
    pub growth_per_s: f64,
    /// Minor/major axis ratio of the trajectory ellipse.
    pub axis_ratio: f64,
    /// Tilt of the major axis from vertical towards +y, radians.
    pub tilt_rad: f64,
    /// The modes.
    pub modes: Vec<ModeSpec>,
}

/// One conductor's share of the motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConductorMotion {
    /// Major semi-axis, metres, of a mode of weight 1 at shape maximum.
    pub scale_m: f64,
    /// Phase lag behind the reference motion, radians of the fundamental.
    pub lag_rad: f64,
}

/// A displacement from the rest position: lateral (world y) and vertical (world z), metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Displacement {
    /// Horizontal, across the span (world y), metres.
    pub dy_m: f64,
    /// Vertical (world z), metres.
    pub dz_m: f64,
}

impl GallopModel {
    /// The model of a scene's galloping over a span.
    pub fn new(spec: &GallopSpec, span_m: f64) -> Self {
        GallopModel {
            span_m,
            frequency_hz: spec.frequency_hz,
            drift_hz_per_s: spec.drift_hz_per_s,
            growth_per_s: spec.growth_per_s,
            axis_ratio: spec.axis_ratio,
            tilt_rad: spec.tilt_deg.to_radians(),
            modes: spec.modes.clone(),
        }
    }

    /// Fundamental phase at `t_s`, radians.
    pub fn theta_rad(&self, t_s: f64) -> f64 {
        2.0 * PI * (self.frequency_hz * t_s + 0.5 * self.drift_hz_per_s * t_s * t_s)
    }

    /// Instantaneous fundamental frequency at `t_s`, Hz.
    pub fn frequency_at_hz(&self, t_s: f64) -> f64 {
        self.frequency_hz + self.drift_hz_per_s * t_s
    }

    /// Amplitude envelope at `t_s` (1 at t = 0).
    pub fn envelope(&self, t_s: f64) -> f64 {
        (1.0 + self.growth_per_s * t_s).max(0.0)
    }

    /// Shape of mode `m` at station `x_m`.
    pub fn shape(&self, mode: &ModeSpec, x_m: f64) -> f64 {
        (mode.loops as f64 * PI * x_m / self.span_m).sin()
    }

    /// Displacement of a conductor at station `x_m` and time `t_s`.
    pub fn displacement(&self, motion: &ConductorMotion, x_m: f64, t_s: f64) -> Displacement {
        let theta = self.theta_rad(t_s) - motion.lag_rad;
        let a = motion.scale_m * self.envelope(t_s);
        let (mut major, mut minor) = (0.0, 0.0);
        for mode in &self.modes {
            let s = a * mode.weight * self.shape(mode, x_m);
            let psi = mode.harmonic as f64 * theta + mode.phase_deg.to_radians();
            let (sp, cp) = psi.sin_cos();
            major += s * cp;
            minor += s * self.axis_ratio * sp;
        }
        let (st, ct) = self.tilt_rad.sin_cos();
        Displacement {
            dy_m: major * st + minor * ct,
            dz_m: major * ct - minor * st,
        }
    }

    /// Amplitude of the vertical motion of mode `mode` at station `x_m` for unit scale: the
    /// semi-amplitude of `dz` contributed by that mode, metres.
    pub fn vertical_semi_amplitude(&self, mode: &ModeSpec, x_m: f64) -> f64 {
        // dz = s (cos psi cos tau - r sin psi sin tau): amplitude s sqrt(cos^2 tau + r^2 sin^2 tau).
        let (st, ct) = self.tilt_rad.sin_cos();
        (mode.weight * self.shape(mode, x_m)).abs()
            * (ct * ct + (self.axis_ratio * st).powi(2)).sqrt()
    }

    /// The mode that dominates the vertical motion at `x_m` (largest vertical amplitude).
    pub fn dominant_mode(&self, x_m: f64) -> &ModeSpec {
        self.modes
            .iter()
            .max_by(|a, b| {
                self.vertical_semi_amplitude(a, x_m)
                    .total_cmp(&self.vertical_semi_amplitude(b, x_m))
            })
            .expect("a model has at least one mode")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn model(modes: Vec<ModeSpec>) -> GallopModel {
        GallopModel::new(
            &GallopSpec {
                modes,
                axis_ratio: 0.4,
                tilt_deg: 0.0,
                ..GallopSpec::default()
            },
            300.0,
        )
    }

    #[test]
    fn single_loop_is_a_half_sine_with_fixed_ends() {
        let m = model(vec![ModeSpec::default()]);
        let motion = ConductorMotion {
            scale_m: 1.0,
            lag_rad: 0.0,
        };
        for t in [0.0, 0.3, 1.1] {
            assert!(m.displacement(&motion, 0.0, t).dz_m.abs() < 1e-12);
            assert!(m.displacement(&motion, 300.0, t).dz_m.abs() < 1e-12);
            let mid = m.displacement(&motion, 150.0, t).dz_m;
            let quarter = m.displacement(&motion, 75.0, t).dz_m;
            assert_relative_eq!(quarter, mid * (PI / 4.0).sin(), epsilon = 1e-12);
        }
        // At t = 0 the major axis (vertical) is at its peak, the minor (lateral) at zero.
        assert_relative_eq!(
            m.displacement(&motion, 150.0, 0.0).dz_m,
            1.0,
            epsilon = 1e-12
        );
        // A quarter period later the lateral motion peaks at axis_ratio.
        let q = m.displacement(&motion, 150.0, 0.5);
        assert_relative_eq!(q.dy_m, 0.4, epsilon = 1e-12);
        assert!(q.dz_m.abs() < 1e-12);
    }

    #[test]
    fn two_loop_has_a_node_at_mid_span_and_opposite_loops() {
        let m = model(vec![ModeSpec {
            loops: 2,
            ..ModeSpec::default()
        }]);
        let motion = ConductorMotion {
            scale_m: 1.0,
            lag_rad: 0.0,
        };
        assert!(m.displacement(&motion, 150.0, 0.0).dz_m.abs() < 1e-12);
        let left = m.displacement(&motion, 75.0, 0.0).dz_m;
        let right = m.displacement(&motion, 225.0, 0.0).dz_m;
        assert_relative_eq!(left, 1.0, epsilon = 1e-12);
        assert_relative_eq!(right, -1.0, epsilon = 1e-12);
    }

    #[test]
    fn trajectory_is_the_tilted_ellipse() {
        let mut m = model(vec![ModeSpec::default()]);
        m.tilt_rad = 0.3;
        let motion = ConductorMotion {
            scale_m: 2.0,
            lag_rad: 0.7,
        };
        for k in 0..50 {
            let t = k as f64 * 0.037;
            let d = m.displacement(&motion, 150.0, t);
            // Rotate back into the ellipse's axes; (major/a)^2 + (minor/b)^2 = 1.
            let (s, c) = m.tilt_rad.sin_cos();
            let major = d.dz_m * c + d.dy_m * s;
            let minor = -d.dz_m * s + d.dy_m * c;
            assert_relative_eq!(
                (major / 2.0).powi(2) + (minor / 0.8).powi(2),
                1.0,
                epsilon = 1e-9
            );
        }
        // Vertical semi-amplitude formula agrees with a scan.
        let peak = (0..2000)
            .map(|k| m.displacement(&motion, 150.0, k as f64 * 0.001).dz_m.abs())
            .fold(0.0, f64::max);
        assert_relative_eq!(
            peak,
            2.0 * m.vertical_semi_amplitude(&m.modes[0], 150.0),
            max_relative = 1e-4
        );
    }

    #[test]
    fn lag_delays_the_motion_and_drift_bends_the_phase() {
        let mut m = model(vec![ModeSpec::default()]);
        let lead = ConductorMotion {
            scale_m: 1.0,
            lag_rad: 0.0,
        };
        let lag = ConductorMotion {
            scale_m: 1.0,
            lag_rad: PI / 2.0,
        };
        // Lagging by a quarter period at 0.5 Hz = 0.5 s.
        assert_relative_eq!(
            m.displacement(&lag, 100.0, 1.5).dz_m,
            m.displacement(&lead, 100.0, 1.0).dz_m,
            epsilon = 1e-12
        );
        m.drift_hz_per_s = 0.01;
        assert_relative_eq!(m.frequency_at_hz(10.0), 0.6, epsilon = 1e-12);
        let dt = 1e-6;
        let inst = (m.theta_rad(10.0 + dt) - m.theta_rad(10.0 - dt)) / (2.0 * dt) / (2.0 * PI);
        assert_relative_eq!(inst, 0.6, epsilon = 1e-6);
        m.growth_per_s = 0.05;
        assert_relative_eq!(m.envelope(10.0), 1.5, epsilon = 1e-12);
    }
}
