//! The line and its motion: the span, the conductors hanging in it and the galloping modes.

use serde::{Deserialize, Serialize};

/// The span: two towers at x = 0 (tower A) and x = `length_m` (tower B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpanSpec {
    /// Horizontal distance between the towers, metres.
    pub length_m: f64,
    /// Height of the (flat) ground, metres (world z).
    pub ground_z_m: f64,
}

/// One conductor strung from tower A to tower B, hanging as a catenary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConductorSpec {
    /// Short label ("A", "B", "C", "ground").
    pub label: String,
    /// A ground (shield) wire rather than a phase: not part of the inter-phase spacings.
    pub ground_wire: bool,
    /// Lateral position of the attachment at tower A, metres (world y).
    pub a_y_m: f64,
    /// Height of the attachment at tower A, metres (world z).
    pub a_z_m: f64,
    /// Lateral position of the attachment at tower B, metres (world y).
    pub b_y_m: f64,
    /// Height of the attachment at tower B, metres (world z).
    pub b_z_m: f64,
    /// Static sag: the largest vertical distance between the chord and the catenary, metres.
    pub sag_m: f64,
    /// Bare conductor diameter, metres.
    pub diameter_m: f64,
    /// Radial ice thickness, metres (the outer diameter is `diameter_m + 2 ice_thickness_m`).
    pub ice_thickness_m: f64,
    /// Sub-conductors in the bundle (1 = single conductor; 2 or 4 on 500 kV lines). The
    /// centreline is the bundle's centre; sub-conductors are drawn around it.
    pub bundle_count: u32,
    /// Distance between adjacent sub-conductors of a bundle, metres.
    pub bundle_spacing_m: f64,
    /// This conductor's truth amplitude as a multiple of `gallop.amplitude_m`.
    pub amplitude_scale: f64,
    /// Phase lag of this conductor's galloping behind the reference motion, degrees (of the
    /// fundamental). Different lags between phases make their spacing compress and stretch.
    pub phase_lag_deg: f64,
    /// Colour of this conductor (linear RGB) at tower A, instead of `look.conductor_rgb`: a
    /// floodlit or sun-lit wire brighter than the sky behind it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rgb: Option<[f64; 3]>,
    /// Colour of this conductor towards tower B; along `rgb_ramp_x_m` the colour goes linearly
    /// with the span station from `rgb` to this (a wire lit near one end, backlit by a low sun
    /// further on: bright on dark along part of it, dark on bright along the rest). None: the
    /// same as `rgb` all along.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rgb_b: Option<[f64; 3]>,
    /// Span stations `[from, to]` (metres from tower A) over which the colour goes from `rgb`
    /// to `rgb_b`; None: the whole span, tower A to tower B.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rgb_ramp_x_m: Option<[f64; 2]>,
    /// Hardware on the conductor (clamps, droppers, dampers, warning spheres), each at a span
    /// station, moving with it. They are drawn but are not the conductor: the truth mask and
    /// centreline are the conductor's alone.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fittings: Vec<FittingSpec>,
}

/// What a fitting is; each is drawn with the typical shape and size of its kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FittingKind {
    /// A suspension or repair clamp: a sleeve about 2.5 times the wire's diameter, `size_m`
    /// long (default 0.3 m), with a lug below it.
    Clamp,
    /// A dropper (jumper) loop hanging below the wire between two clamps 0.6 m apart,
    /// `size_m` deep (default 3 m), as thick as the wire.
    Dropper,
    /// A spacer damper of a bundle: arms from the bundle's centre to each sub-conductor and a
    /// frame between them (`bundle_count` 2 or 4 only); `size_m` is the arms' thickness
    /// (default 0.05 m).
    SpacerDamper,
    /// A Stockbridge damper: a messenger cable `size_m` long (default 0.6 m) hanging 0.12 m
    /// below the wire from a clamp, with a weight at each end.
    StockbridgeDamper,
    /// An aircraft-warning sphere threaded on the wire, `size_m` in diameter (default 0.7 m).
    WarningSphere,
    /// A bird perched on the wire: a body `size_m` long (default 0.3 m) sitting on top of it
    /// and a head at its front end (dark brown unless the scene gives a colour).
    Bird,
}

/// One fitting on a conductor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FittingSpec {
    /// What it is.
    pub kind: FittingKind,
    /// Span station of its centre, metres from tower A.
    pub station_x_m: f64,
    /// Its main dimension, metres (see [`FittingKind`]); 0 = the kind's typical size.
    pub size_m: f64,
    /// Its colour (linear RGB); None = the conductor's colour there (grey metal), or orange for
    /// a warning sphere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rgb: Option<[f64; 3]>,
}

impl Default for FittingSpec {
    fn default() -> Self {
        FittingSpec {
            kind: FittingKind::Clamp,
            station_x_m: 150.0,
            size_m: 0.0,
            rgb: None,
        }
    }
}

impl FittingKind {
    /// The main dimension (see each kind) when the scene gives none, metres.
    pub fn typical_size_m(self) -> f64 {
        match self {
            FittingKind::Clamp => 0.3,
            FittingKind::Dropper => 3.0,
            FittingKind::SpacerDamper => 0.05,
            FittingKind::StockbridgeDamper => 0.6,
            FittingKind::WarningSphere => 0.7,
            FittingKind::Bird => 0.3,
        }
    }
}

impl FittingSpec {
    /// The fitting's main dimension, metres (`size_m`, or the kind's typical size).
    pub fn size_or_typical_m(&self) -> f64 {
        if self.size_m > 0.0 {
            self.size_m
        } else {
            self.kind.typical_size_m()
        }
    }
}

/// One galloping mode: a standing wave with `loops` half-waves along the span, oscillating at
/// `harmonic` times the fundamental galloping frequency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModeSpec {
    /// Number of loops (half-waves) along the span: 1 = single-loop, 2 = two-loop, up to 3.
    pub loops: u32,
    /// Temporal harmonic of the fundamental frequency, 1..=3.
    pub harmonic: u32,
    /// Relative amplitude of this mode (the sum is scaled to the truth amplitude).
    pub weight: f64,
    /// Phase of this mode, degrees.
    pub phase_deg: f64,
}

/// The galloping motion: a sum of modes with an elliptical trajectory in the plane across
/// the conductor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GallopSpec {
    /// Truth amplitude (full, peak-to-trough, vertical, at the most-moving visible station) of
    /// a conductor with `amplitude_scale` 1, metres. The modal amplitudes are scaled so that
    /// truth.json reports exactly this.
    pub amplitude_m: f64,
    /// Fundamental galloping frequency at t = 0, Hz.
    pub frequency_hz: f64,
    /// The modes (1 to 3).
    pub modes: Vec<ModeSpec>,
    /// Minor / major axis of the elliptical trajectory, 0 (a line) to 0.5 typical.
    pub axis_ratio: f64,
    /// Tilt of the ellipse's major axis from vertical towards +y, degrees.
    pub tilt_deg: f64,
    /// Linear frequency drift, Hz per second (non-stationary galloping; 0 = steady).
    pub drift_hz_per_s: f64,
    /// Linear amplitude growth, fraction of the initial amplitude per second (0 = steady).
    pub growth_per_s: f64,
}

impl Default for SpanSpec {
    fn default() -> Self {
        SpanSpec {
            length_m: 300.0,
            ground_z_m: 0.0,
        }
    }
}

impl Default for ConductorSpec {
    /// An LGJ-240/30 ACSR phase (21.6 mm) with 10 mm radial ice, 28 m attachments, 8 m sag.
    fn default() -> Self {
        ConductorSpec {
            label: "A".into(),
            ground_wire: false,
            a_y_m: 0.0,
            a_z_m: 28.0,
            b_y_m: 0.0,
            b_z_m: 28.0,
            sag_m: 8.0,
            diameter_m: 0.0216,
            ice_thickness_m: 0.010,
            bundle_count: 1,
            bundle_spacing_m: 0.45,
            amplitude_scale: 1.0,
            phase_lag_deg: 0.0,
            rgb: None,
            rgb_b: None,
            rgb_ramp_x_m: None,
            fittings: Vec::new(),
        }
    }
}

impl Default for ModeSpec {
    fn default() -> Self {
        ModeSpec {
            loops: 1,
            harmonic: 1,
            weight: 1.0,
            phase_deg: 0.0,
        }
    }
}

impl Default for GallopSpec {
    fn default() -> Self {
        GallopSpec {
            amplitude_m: 2.0,
            frequency_hz: 0.5,
            modes: vec![ModeSpec::default()],
            // In-plane by default, as the paper's simulator and its Table 5: a single camera cannot
            // see across-span motion, so elliptical galloping is an explicit choice (see the
            // `elliptical` preset and the README on out-of-plane leakage).
            axis_ratio: 0.0,
            tilt_deg: 0.0,
            drift_hz_per_s: 0.0,
            growth_per_s: 0.0,
        }
    }
}

impl ConductorSpec {
    /// How far (0 = `rgb`, 1 = `rgb_b`) the colour at station `x_m` is along its ramp, for a
    /// span of `span_m`.
    pub fn colour_tint(&self, x_m: f64, span_m: f64) -> f64 {
        let [a, b] = self.rgb_ramp_x_m.unwrap_or([0.0, span_m]);
        if b > a {
            ((x_m - a) / (b - a)).clamp(0.0, 1.0)
        } else if x_m < a {
            0.0
        } else {
            1.0
        }
    }

    /// Outer diameter including ice, metres.
    pub fn outer_diameter_m(&self) -> f64 {
        self.diameter_m + 2.0 * self.ice_thickness_m
    }
}
