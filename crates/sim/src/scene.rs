//! The scene description: every parameter of a simulated capture, and the seed.
//!
//! A [`Scene`] is plain data (serde). It is written into `truth.json` verbatim, read back by
//! `gallop simulate --scene FILE.json`, and edited with dotted `key=value` overrides
//! ([`Scene::apply_overrides`]), e.g. `camera.elevation_deg=45` or `conductors.1.sag_m=9`.
//! Every struct fills missing fields from its `Default`, so a scene file may be partial; it
//! is merged onto a preset (or the default scene) with [`merge_json`].
//!
//! Checking happens in [`Scene::validate`] (static checks of single values) and in
//! `Simulation::new` (checks that need the geometry: camera inside the span, conductor out of
//! view, conductor below ground); both name the parameter at fault by its dotted path.

use crate::SimError;
use serde::{Deserialize, Serialize};

/// Everything that defines a simulated capture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scene {
    /// Name of the scene (the preset's name, or the user's).
    pub name: String,
    /// Seed of every random choice (noise, snow, clutter, shake). Same seed, same bytes.
    pub seed: u64,
    /// Number of frames in the clip.
    pub frames: usize,
    /// Video frame rate, frames per second.
    pub fps: f64,
    /// The span between the two towers.
    pub span: SpanSpec,
    /// The conductors (phases and ground wires); conductor id = index.
    pub conductors: Vec<ConductorSpec>,
    /// The galloping motion shared by all conductors.
    pub gallop: GallopSpec,
    /// The camera, its lens and where it stands.
    pub camera: CameraSpec,
    /// What the laser rangefinder (and so the optical axis) is aimed at.
    pub laser_target: TargetSpec,
    /// Laser and gimbal sensor streams.
    pub sensors: SensorSpec,
    /// Tripod shake from wind.
    pub shake: ShakeSpec,
    /// Sky, light, optics and sensor noise.
    pub look: LookSpec,
    /// Snow and fog.
    pub weather: WeatherSpec,
    /// Line-like clutter: towers, ridge, bare trees.
    pub clutter: ClutterSpec,
    /// Objects that hide part of a conductor for a while.
    pub occluders: Vec<OccluderSpec>,
}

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

/// The camera: sensor, lens, and placement on the ground aimed at the laser target.
///
/// The camera stands on a tripod on the ground on the -y side of the line, looking at the
/// laser target point (at rest) with the given elevation; its horizontal distance follows
/// from the elevation and the target's height, and the yaw turns the viewing direction away
/// from the perpendicular to the span (positive: looking towards tower B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSpec {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Lens focal length, millimetres.
    pub focal_mm: f64,
    /// Pixel pitch, micrometres.
    pub pixel_um: f64,
    /// Brown-Conrady distortion `[k1, k2, p1, p2, k3]` (OpenCV).
    pub distortion: [f64; 5],
    /// Elevation of the optical axis above horizontal, degrees (10-70 typical).
    pub elevation_deg: f64,
    /// Azimuth of the optical axis relative to the perpendicular to the span, degrees
    /// (-45..45 typical; 0 looks straight across the span towards +y).
    pub yaw_deg: f64,
    /// Roll of the camera about its optical axis, degrees (a levelled gimbal has 0).
    pub roll_deg: f64,
    /// Height of the camera centre above the ground, metres.
    pub tripod_height_m: f64,
}

/// The laser target: a point of one conductor at rest, on the optical axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetSpec {
    /// Conductor id aimed at.
    pub conductor: usize,
    /// Span station aimed at, metres from tower A.
    pub station_x_m: f64,
}

/// The sensor streams written to `sensors.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSpec {
    /// Laser rangefinder rate, Hz.
    pub laser_rate_hz: f64,
    /// Laser range noise, standard deviation, metres.
    pub range_sigma_m: f64,
    /// Constant laser range bias, metres (accuracy class).
    pub range_bias_m: f64,
    /// Probability that a laser reading is missing (the beam missed the thin conductor).
    pub range_dropout: f64,
    /// Gimbal angle rate, Hz.
    pub gimbal_rate_hz: f64,
    /// Gimbal angle noise, standard deviation, arc-seconds.
    pub angle_sigma_arcsec: f64,
    /// Constant mounting bias of the reported pitch, degrees.
    pub pitch_bias_deg: f64,
    /// Constant mounting bias of the reported yaw, degrees.
    pub yaw_bias_deg: f64,
    /// Span direction (tower A -> tower B) in the gimbal's yaw frame, degrees: the gimbal's
    /// zero is not world north, so its yaw readings are offset from world azimuths.
    pub span_azimuth_deg: f64,
    /// Write `span_azimuth_deg` into `capture.json` (the site survey knows it); when false the
    /// pipeline must estimate it.
    pub reveal_span_azimuth: bool,
}

/// Tripod shake: a small random rotation of the camera (whole-image motion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShakeSpec {
    /// RMS rotation about each of the pan and tilt axes, degrees (roll gets a third).
    pub rms_deg: f64,
    /// Highest frequency in the shake, Hz (it is a sum of sinusoids up to this).
    pub bandwidth_hz: f64,
}

/// Sky, light, optics and sensor noise. Colours are linear RGB in 0..1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LookSpec {
    /// Sky colour at the zenith.
    pub sky_zenith_rgb: [f64; 3],
    /// Sky colour at the horizon.
    pub sky_horizon_rgb: [f64; 3],
    /// Fraction of the sky covered by clouds, 0..1.
    pub cloud_cover: f64,
    /// Brightness of clouds relative to the sky: < 1 darker (overcast), > 1 brighter.
    pub cloud_brightness: f64,
    /// Colour of the conductors (and towers) as seen against the sky.
    pub conductor_rgb: [f64; 3],
    /// Scene exposure: 1 = daylight; small values are dusk or night (then the gain amplifies
    /// the sensor noise).
    pub exposure: f64,
    /// Sensor read noise at unit gain, standard deviation in 0..1 output units.
    pub read_noise: f64,
    /// Photon (shot) noise factor: variance = shot_noise^2 * signal at unit gain.
    pub shot_noise: f64,
    /// Optical blur (lens PSF + demosaicing), Gaussian standard deviation, pixels.
    pub psf_sigma_px: f64,
    /// Darkening of the image corners, 0 = none.
    pub vignetting: f64,
}

/// Snow and fog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WeatherSpec {
    /// Number of snowflakes in view at any time (0 = no snow).
    pub snow_flakes: usize,
    /// Diameter of the nearest (largest) flakes, pixels.
    pub snow_size_px: f64,
    /// Fall speed of the nearest flakes across the image, pixels per second.
    pub snow_fall_px_s: f64,
    /// Horizontal drift of the nearest flakes from wind, pixels per second (+ right).
    pub snow_drift_px_s: f64,
    /// Meteorological visibility in fog or falling snow, metres (0 = clear air): contrast
    /// decays as exp(-3.912 d / visibility) with distance d.
    pub visibility_m: f64,
}

/// Clutter that looks like lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClutterSpec {
    /// Draw the two lattice towers (where they are in view).
    pub towers: bool,
    /// Draw a distant ridge line where the horizon is in view.
    pub ridge: bool,
    /// Height of the ridge above the horizon, degrees.
    pub ridge_height_deg: f64,
    /// Number of bare trees rising into the bottom of the image.
    pub trees: usize,
    /// Height of the tallest tree as a fraction of the image height.
    pub tree_height_frac: f64,
}

/// An object that covers part of a conductor for a while (a near branch cluster).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OccluderSpec {
    /// Conductor id it hides.
    pub conductor: usize,
    /// Fraction of the conductor's imaged length (its extent in image columns) it covers, 0..1.
    pub fraction: f64,
    /// Where along the conductor's imaged length its centre lies, 0 (left) .. 1 (right).
    pub position: f64,
    /// Time it starts covering, seconds.
    pub start_s: f64,
    /// Time it stops covering, seconds.
    pub end_s: f64,
}

impl Default for Scene {
    /// The paper's benchmark condition (Table 7): one conductor, 2.0 m at 0.5 Hz, 30 deg
    /// elevation, clear weather.
    fn default() -> Self {
        Scene {
            name: "default".into(),
            seed: 1,
            frames: 500,
            fps: 25.0,
            span: SpanSpec::default(),
            conductors: vec![ConductorSpec::default()],
            gallop: GallopSpec::default(),
            camera: CameraSpec::default(),
            laser_target: TargetSpec::default(),
            sensors: SensorSpec::default(),
            shake: ShakeSpec::default(),
            look: LookSpec::default(),
            weather: WeatherSpec::default(),
            clutter: ClutterSpec::default(),
            occluders: Vec::new(),
        }
    }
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

impl Default for CameraSpec {
    /// The paper's device: 1280x720, 12 mm lens, 5.86 um pixels, at 30 deg elevation.
    fn default() -> Self {
        CameraSpec {
            width_px: 1280,
            height_px: 720,
            focal_mm: 12.0,
            pixel_um: 5.86,
            distortion: [0.0; 5],
            elevation_deg: 30.0,
            yaw_deg: 0.0,
            roll_deg: 0.0,
            tripod_height_m: 1.5,
        }
    }
}

impl Default for TargetSpec {
    fn default() -> Self {
        TargetSpec {
            conductor: 0,
            station_x_m: 150.0,
        }
    }
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            laser_rate_hz: 10.0,
            range_sigma_m: 0.3,
            range_bias_m: 0.0,
            range_dropout: 0.0,
            gimbal_rate_hz: 25.0,
            angle_sigma_arcsec: 0.3,
            pitch_bias_deg: 0.02,
            yaw_bias_deg: -0.03,
            span_azimuth_deg: 112.0,
            reveal_span_azimuth: true,
        }
    }
}

impl Default for ShakeSpec {
    fn default() -> Self {
        ShakeSpec {
            rms_deg: 0.0,
            bandwidth_hz: 3.0,
        }
    }
}

impl Default for LookSpec {
    fn default() -> Self {
        LookSpec {
            sky_zenith_rgb: [0.36, 0.52, 0.78],
            sky_horizon_rgb: [0.78, 0.84, 0.90],
            cloud_cover: 0.3,
            cloud_brightness: 1.15,
            conductor_rgb: [0.10, 0.10, 0.11],
            exposure: 1.0,
            read_noise: 0.004,
            shot_noise: 0.01,
            psf_sigma_px: 0.7,
            vignetting: 0.15,
        }
    }
}

impl Default for WeatherSpec {
    fn default() -> Self {
        WeatherSpec {
            snow_flakes: 0,
            snow_size_px: 5.0,
            snow_fall_px_s: 260.0,
            snow_drift_px_s: 60.0,
            visibility_m: 0.0,
        }
    }
}

impl Default for ClutterSpec {
    fn default() -> Self {
        ClutterSpec {
            towers: true,
            ridge: true,
            ridge_height_deg: 4.0,
            trees: 0,
            tree_height_frac: 0.35,
        }
    }
}

impl Default for OccluderSpec {
    fn default() -> Self {
        OccluderSpec {
            conductor: 0,
            fraction: 0.2,
            position: 0.5,
            start_s: 4.0,
            end_s: 12.0,
        }
    }
}

impl ConductorSpec {
    /// Outer diameter including ice, metres.
    pub fn outer_diameter_m(&self) -> f64 {
        self.diameter_m + 2.0 * self.ice_thickness_m
    }
}

impl Scene {
    /// The scene as a JSON tree (what truth.json's `scene` holds).
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a scene serialises")
    }

    /// A scene from a JSON tree; missing fields take their defaults, unknown ones are errors.
    pub fn from_value(value: serde_json::Value, source_name: &str) -> Result<Self, SimError> {
        serde_json::from_value(value).map_err(|e| SimError::SceneFormat {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })
    }

    /// Applies dotted `key=value` overrides (`camera.elevation_deg=45`, `conductors.0.sag_m=9`,
    /// `weather.snow_flakes=3000`, `gallop.modes.0.weight=0.5`) and returns the new scene.
    ///
    /// The value is read as JSON when it parses as JSON (numbers, `true`, `[1,2,3]`,
    /// `{"loops":2}`), else as a string. A key must name an existing parameter (array
    /// elements by index; index = length appends a default element, copied from the last).
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self, SimError> {
        let mut tree = self.to_value();
        for item in overrides {
            apply_override(&mut tree, item)?;
        }
        Scene::from_value(tree, "scene after overrides")
    }

    /// Checks every single value for range and finiteness, naming the first bad parameter.
    /// Geometric checks (camera placement, visibility) are done by `Simulation::new`.
    pub fn validate(&self) -> Result<(), SimError> {
        let mut c = Checker::default();
        c.positive("fps", self.fps);
        if self.frames == 0 {
            c.fail("frames", 0, "a clip needs at least one frame");
        }
        c.positive("span.length_m", self.span.length_m);
        c.finite("span.ground_z_m", self.span.ground_z_m);
        if self.conductors.is_empty() {
            c.fail("conductors", "[]", "a scene needs at least one conductor");
        }
        for (i, k) in self.conductors.iter().enumerate() {
            let p = |f: &str| format!("conductors.{i}.{f}");
            c.finite(&p("a_y_m"), k.a_y_m);
            c.finite(&p("a_z_m"), k.a_z_m);
            c.finite(&p("b_y_m"), k.b_y_m);
            c.finite(&p("b_z_m"), k.b_z_m);
            c.positive(&p("sag_m"), k.sag_m);
            if k.sag_m.is_finite() && k.sag_m >= 0.25 * self.span.length_m {
                c.fail(
                    &p("sag_m"),
                    k.sag_m,
                    format!(
                        "must be less than a quarter of the span ({} m)",
                        0.25 * self.span.length_m
                    ),
                );
            }
            c.positive(&p("diameter_m"), k.diameter_m);
            c.non_negative(&p("ice_thickness_m"), k.ice_thickness_m);
            if ![1, 2, 4].contains(&k.bundle_count) {
                c.fail(&p("bundle_count"), k.bundle_count, "must be 1, 2 or 4");
            }
            c.range(&p("bundle_spacing_m"), k.bundle_spacing_m, 0.1, 1.0);
            c.non_negative(&p("amplitude_scale"), k.amplitude_scale);
            c.finite(&p("phase_lag_deg"), k.phase_lag_deg);
        }
        let g = &self.gallop;
        c.non_negative("gallop.amplitude_m", g.amplitude_m);
        c.positive("gallop.frequency_hz", g.frequency_hz);
        if g.modes.is_empty() || g.modes.len() > 3 {
            c.fail(
                "gallop.modes",
                format!("{} modes", g.modes.len()),
                "give 1 to 3 modes",
            );
        }
        for (m, mode) in g.modes.iter().enumerate() {
            if !(1..=3).contains(&mode.loops) {
                c.fail(
                    &format!("gallop.modes.{m}.loops"),
                    mode.loops,
                    "must be 1, 2 or 3",
                );
            }
            if !(1..=3).contains(&mode.harmonic) {
                c.fail(
                    &format!("gallop.modes.{m}.harmonic"),
                    mode.harmonic,
                    "must be 1, 2 or 3",
                );
            }
            c.non_negative(&format!("gallop.modes.{m}.weight"), mode.weight);
            c.finite(&format!("gallop.modes.{m}.phase_deg"), mode.phase_deg);
        }
        if g.amplitude_m > 0.0 && g.modes.iter().all(|m| m.weight == 0.0) {
            c.fail(
                "gallop.modes",
                "all weights 0",
                "at least one mode needs a weight > 0 for a non-zero amplitude",
            );
        }
        c.range("gallop.axis_ratio", g.axis_ratio, 0.0, 1.0);
        c.range("gallop.tilt_deg", g.tilt_deg, -90.0, 90.0);
        c.finite("gallop.drift_hz_per_s", g.drift_hz_per_s);
        c.finite("gallop.growth_per_s", g.growth_per_s);
        let duration_s = self.frames.saturating_sub(1) as f64 / self.fps;
        if c.ok() {
            let end_hz = g.frequency_hz + g.drift_hz_per_s * duration_s;
            if end_hz <= 0.0 {
                c.fail(
                    "gallop.drift_hz_per_s",
                    g.drift_hz_per_s,
                    format!("the frequency would fall to {end_hz:.3} Hz by the end of the clip"),
                );
            }
            let top_harmonic = g.modes.iter().map(|m| m.harmonic).max().unwrap_or(1) as f64;
            let top_hz = top_harmonic * g.frequency_hz.max(end_hz);
            if top_hz >= self.fps / 2.0 {
                c.fail(
                    "gallop.frequency_hz",
                    g.frequency_hz,
                    format!(
                        "its highest harmonic ({top_hz:.2} Hz) must stay below half the frame rate ({} Hz)",
                        self.fps / 2.0
                    ),
                );
            }
            if 1.0 + g.growth_per_s * duration_s < 0.0 {
                c.fail(
                    "gallop.growth_per_s",
                    g.growth_per_s,
                    "the amplitude would shrink below zero within the clip",
                );
            }
        }
        let cam = &self.camera;
        if cam.width_px < 16 || cam.height_px < 16 {
            c.fail(
                "camera.width_px",
                format!("{}x{}", cam.width_px, cam.height_px),
                "the image must be at least 16x16 pixels",
            );
        }
        c.positive("camera.focal_mm", cam.focal_mm);
        c.positive("camera.pixel_um", cam.pixel_um);
        for (k, d) in cam.distortion.iter().enumerate() {
            c.finite(&format!("camera.distortion.{k}"), *d);
        }
        c.range("camera.elevation_deg", cam.elevation_deg, 2.0, 85.0);
        c.range("camera.yaw_deg", cam.yaw_deg, -75.0, 75.0);
        c.range("camera.roll_deg", cam.roll_deg, -45.0, 45.0);
        c.non_negative("camera.tripod_height_m", cam.tripod_height_m);
        if self.laser_target.conductor >= self.conductors.len() {
            c.fail(
                "laser_target.conductor",
                self.laser_target.conductor,
                format!("there are {} conductors", self.conductors.len()),
            );
        }
        let x = self.laser_target.station_x_m;
        if !(x.is_finite() && x > 0.0 && x < self.span.length_m) {
            c.fail(
                "laser_target.station_x_m",
                x,
                format!("must lie inside the span, 0 < x < {} m", self.span.length_m),
            );
        }
        let s = &self.sensors;
        c.positive("sensors.laser_rate_hz", s.laser_rate_hz);
        c.non_negative("sensors.range_sigma_m", s.range_sigma_m);
        c.finite("sensors.range_bias_m", s.range_bias_m);
        c.range("sensors.range_dropout", s.range_dropout, 0.0, 0.9);
        c.positive("sensors.gimbal_rate_hz", s.gimbal_rate_hz);
        c.non_negative("sensors.angle_sigma_arcsec", s.angle_sigma_arcsec);
        c.range("sensors.pitch_bias_deg", s.pitch_bias_deg, -5.0, 5.0);
        c.range("sensors.yaw_bias_deg", s.yaw_bias_deg, -5.0, 5.0);
        c.range(
            "sensors.span_azimuth_deg",
            s.span_azimuth_deg,
            -360.0,
            360.0,
        );
        c.range("shake.rms_deg", self.shake.rms_deg, 0.0, 2.0);
        c.positive("shake.bandwidth_hz", self.shake.bandwidth_hz);
        let l = &self.look;
        for (name, rgb) in [
            ("look.sky_zenith_rgb", l.sky_zenith_rgb),
            ("look.sky_horizon_rgb", l.sky_horizon_rgb),
            ("look.conductor_rgb", l.conductor_rgb),
        ] {
            for (k, v) in rgb.iter().enumerate() {
                c.range(&format!("{name}.{k}"), *v, 0.0, 1.0);
            }
        }
        c.range("look.cloud_cover", l.cloud_cover, 0.0, 1.0);
        c.range("look.cloud_brightness", l.cloud_brightness, 0.2, 2.0);
        c.range("look.exposure", l.exposure, 0.001, 4.0);
        c.range("look.read_noise", l.read_noise, 0.0, 0.5);
        c.range("look.shot_noise", l.shot_noise, 0.0, 0.5);
        c.range("look.psf_sigma_px", l.psf_sigma_px, 0.3, 5.0);
        c.range("look.vignetting", l.vignetting, 0.0, 0.9);
        let w = &self.weather;
        if w.snow_flakes > 200_000 {
            c.fail("weather.snow_flakes", w.snow_flakes, "at most 200000");
        }
        c.range("weather.snow_size_px", w.snow_size_px, 0.5, 40.0);
        c.range("weather.snow_fall_px_s", w.snow_fall_px_s, 0.0, 5000.0);
        c.range(
            "weather.snow_drift_px_s",
            w.snow_drift_px_s,
            -5000.0,
            5000.0,
        );
        c.non_negative("weather.visibility_m", w.visibility_m);
        c.range(
            "clutter.ridge_height_deg",
            self.clutter.ridge_height_deg,
            0.0,
            30.0,
        );
        if self.clutter.trees > 50 {
            c.fail("clutter.trees", self.clutter.trees, "at most 50");
        }
        c.range(
            "clutter.tree_height_frac",
            self.clutter.tree_height_frac,
            0.0,
            1.0,
        );
        for (k, o) in self.occluders.iter().enumerate() {
            if o.conductor >= self.conductors.len() {
                c.fail(
                    &format!("occluders.{k}.conductor"),
                    o.conductor,
                    format!("there are {} conductors", self.conductors.len()),
                );
            }
            c.range(&format!("occluders.{k}.fraction"), o.fraction, 0.01, 0.9);
            c.range(&format!("occluders.{k}.position"), o.position, 0.0, 1.0);
            c.finite(&format!("occluders.{k}.start_s"), o.start_s);
            c.finite(&format!("occluders.{k}.end_s"), o.end_s);
            if o.end_s <= o.start_s {
                c.fail(
                    &format!("occluders.{k}.end_s"),
                    o.end_s,
                    format!("must be after start_s = {}", o.start_s),
                );
            }
        }
        c.finish()
    }

    /// The scene `gallop simulate` runs: a preset (or the default scene), then a partial scene
    /// file merged onto it, then `seed` and `frames`, then the `key=value` overrides, each
    /// later step winning.
    pub fn compose(
        preset: Option<&str>,
        scene_file: Option<&std::path::Path>,
        seed: Option<u64>,
        frames: Option<usize>,
        overrides: &[String],
    ) -> Result<Scene, SimError> {
        let base = match preset {
            Some(name) => Scene::preset(name, seed.unwrap_or(1))?,
            None => Scene::default(),
        };
        let mut tree = base.to_value();
        if let Some(path) = scene_file {
            let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            let patch: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| SimError::SceneFormat {
                    source_name: format!("{}:{}", path.display(), e.line()),
                    message: e.to_string(),
                })?;
            if !patch.is_object() {
                return Err(SimError::SceneFormat {
                    source_name: path.display().to_string(),
                    message: "a scene file holds one JSON object {...}".into(),
                });
            }
            merge_json(&mut tree, patch);
            // Check the file's names and types here, so an error names the file.
            Scene::from_value(tree.clone(), &path.display().to_string())?;
        }
        let mut all: Vec<String> = Vec::new();
        if let Some(seed) = seed {
            all.push(format!("seed={seed}"));
        }
        if let Some(frames) = frames {
            all.push(format!("frames={frames}"));
        }
        all.extend(overrides.iter().cloned());
        let scene = Scene::from_value(tree, "scene")?.with_overrides(&all)?;
        scene.validate()?;
        Ok(scene)
    }

    /// Duration from the first to the last frame, seconds.
    pub fn duration_s(&self) -> f64 {
        self.frames.saturating_sub(1) as f64 / self.fps
    }
}

/// Collects the first failed check.
#[derive(Default)]
struct Checker {
    first: Option<SimError>,
}

impl Checker {
    fn ok(&self) -> bool {
        self.first.is_none()
    }

    fn fail(&mut self, field: &str, value: impl std::fmt::Display, message: impl Into<String>) {
        if self.first.is_none() {
            self.first = Some(SimError::invalid(field, value, message));
        }
    }

    fn finite(&mut self, field: &str, v: f64) {
        if !v.is_finite() {
            self.fail(field, v, "must be a finite number");
        }
    }

    fn positive(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.fail(field, v, "must be a finite number > 0");
        }
    }

    fn non_negative(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.fail(field, v, "must be a finite number >= 0");
        }
    }

    fn range(&mut self, field: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v >= lo && v <= hi) {
            self.fail(field, v, format!("must lie in {lo} ..= {hi}"));
        }
    }

    fn finish(self) -> Result<(), SimError> {
        self.first.map_or(Ok(()), Err)
    }
}

/// Merges `patch` onto `base`: objects merge key by key (recursively), everything else
/// (numbers, strings, arrays) replaces. This is how a partial scene file is laid over a preset.
pub fn merge_json(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Applies one `dotted.key=value` override to a scene tree.
fn apply_override(tree: &mut serde_json::Value, item: &str) -> Result<(), SimError> {
    let (key, raw) = item.split_once('=').ok_or_else(|| SimError::Override {
        key: item.to_string(),
        message: "expected key=value, e.g. camera.elevation_deg=45".into(),
    })?;
    let key = key.trim();
    let raw = raw.trim();
    let parsed: serde_json::Value =
        serde_json::from_str(raw).unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
    let value = parsed;
    let err = |message: String| SimError::Override {
        key: key.to_string(),
        message,
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(err("empty part in the dotted key".into()));
    }
    let mut node = tree;
    for (depth, part) in parts.iter().enumerate() {
        let last = depth + 1 == parts.len();
        let here = parts[..depth].join(".");
        node = match node {
            serde_json::Value::Object(map) => {
                if !map.contains_key(*part) {
                    let mut known: Vec<&String> = map.keys().collect();
                    known.sort();
                    let known: Vec<&str> = known.iter().map(|s| s.as_str()).collect();
                    return Err(err(format!(
                        "no parameter `{part}`{}; it has: {}",
                        if here.is_empty() {
                            String::new()
                        } else {
                            format!(" in `{here}`")
                        },
                        known.join(", ")
                    )));
                }
                map.get_mut(*part).expect("checked")
            }
            serde_json::Value::Array(items) => {
                let idx: usize = part.parse().map_err(|_| {
                    err(format!(
                        "`{here}` is a list; index it by number, not `{part}`"
                    ))
                })?;
                if idx == items.len() {
                    // Appending copies the last element so the new one is complete.
                    let template = items.last().cloned().ok_or_else(|| {
                        err(format!("`{here}` is empty; give the whole list instead"))
                    })?;
                    items.push(template);
                } else if idx > items.len() {
                    return Err(err(format!(
                        "`{here}` has {} elements; index {idx} is past its end",
                        items.len()
                    )));
                }
                &mut items[idx]
            }
            _ => {
                return Err(err(format!(
                    "`{here}` is a value, not a group of parameters"
                )))
            }
        };
        if last {
            let kind = |v: &serde_json::Value| match v {
                serde_json::Value::Null => "nothing",
                serde_json::Value::Bool(_) => "true or false",
                serde_json::Value::Number(_) => "a number",
                serde_json::Value::String(_) => "text",
                serde_json::Value::Array(_) => "a list [..]",
                serde_json::Value::Object(_) => "a group {..}",
            };
            // Text parameters take the raw text even when it looks like a number ("name=2024").
            let value = if node.is_string() {
                serde_json::Value::String(raw.to_string())
            } else {
                value
            };
            if !node.is_null() && kind(node) != kind(&value) {
                return Err(err(format!(
                    "expects {} (now {node}), not `{raw}`",
                    kind(node)
                )));
            }
            *node = value;
            return Ok(());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_is_valid_and_round_trips() {
        let s = Scene::default();
        s.validate().unwrap();
        let back = Scene::from_value(s.to_value(), "test").unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn overrides_edit_the_tree() {
        let s = Scene::default()
            .with_overrides(&[
                "camera.elevation_deg=45".into(),
                "conductors.0.sag_m = 9.5".into(),
                "name=my scene".into(),
                "conductors.1.a_z_m=20".into(),
                "gallop.modes=[{\"loops\":2,\"harmonic\":1,\"weight\":1}]".into(),
            ])
            .unwrap();
        assert_eq!(s.camera.elevation_deg, 45.0);
        assert_eq!(s.conductors[0].sag_m, 9.5);
        assert_eq!(s.conductors.len(), 2);
        assert_eq!(s.conductors[1].a_z_m, 20.0);
        assert_eq!(s.conductors[1].sag_m, 9.5, "appended copies the last");
        assert_eq!(s.name, "my scene");
        assert_eq!(s.gallop.modes[0].loops, 2);
        assert_eq!(s.gallop.modes[0].phase_deg, 0.0, "missing fields default");
    }

    #[test]
    fn bad_overrides_are_named() {
        let s = Scene::default();
        let e = s
            .with_overrides(&["camera.elevation=45".into()])
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("camera.elevation") && msg.contains("elevation_deg"),
            "{msg}"
        );
        let e = s
            .with_overrides(&["conductors.5.sag_m=1".into()])
            .unwrap_err();
        assert!(e.to_string().contains("past its end"), "{e}");
        let e = s
            .with_overrides(&["camera.elevation_deg".into()])
            .unwrap_err();
        assert!(e.to_string().contains("key=value"), "{e}");
        let e = s
            .with_overrides(&["camera.elevation_deg=steep".into()])
            .unwrap_err();
        assert!(e.to_string().contains("elevation_deg"), "{e}");
        let e = s.with_overrides(&["fps.x=1".into()]).unwrap_err();
        assert!(e.to_string().contains("not a group"), "{e}");
    }

    #[test]
    fn validation_names_the_parameter() {
        let cases: Vec<(Vec<&str>, &str)> = vec![
            (vec!["conductors.0.sag_m=-2"], "conductors.0.sag_m"),
            (vec!["conductors.0.sag_m=100"], "quarter of the span"),
            (vec!["fps=0"], "fps"),
            (vec!["frames=0"], "frames"),
            (vec!["gallop.frequency_hz=20"], "half the frame rate"),
            (vec!["gallop.modes.0.loops=4"], "gallop.modes.0.loops"),
            (vec!["gallop.axis_ratio=1.5"], "gallop.axis_ratio"),
            (vec!["gallop.drift_hz_per_s=-0.1"], "gallop.drift_hz_per_s"),
            (vec!["camera.elevation_deg=89"], "camera.elevation_deg"),
            (vec!["laser_target.conductor=3"], "laser_target.conductor"),
            (
                vec!["laser_target.station_x_m=400"],
                "laser_target.station_x_m",
            ),
            (vec!["occluders.0.conductor=0"], "occluders"),
            (vec!["conductors.0.diameter_m=0"], "conductors.0.diameter_m"),
            (vec!["look.sky_zenith_rgb=[2,0,0]"], "look.sky_zenith_rgb.0"),
        ];
        for (sets, needle) in cases {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            let r = Scene::default()
                .with_overrides(&sets)
                .and_then(|s| s.validate());
            let msg = r.expect_err(needle).to_string();
            assert!(msg.contains(needle), "{sets:?}: {msg}");
        }
    }

    #[test]
    fn compose_layers_preset_file_and_overrides() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("s.json");
        std::fs::write(
            &file,
            r#"{"camera": {"elevation_deg": 40}, "seed": 3, "frames": 9}"#,
        )
        .unwrap();
        let s = Scene::compose(
            Some("table5-15"),
            Some(&file),
            Some(7),
            None,
            &["camera.yaw_deg=5".into()],
        )
        .unwrap();
        assert_eq!(s.camera.elevation_deg, 40.0, "file over preset");
        assert_eq!(s.seed, 7, "--seed over file");
        assert_eq!(s.frames, 9);
        assert_eq!(s.camera.yaw_deg, 5.0);
        assert_eq!(s.name, "table5-15");
        std::fs::write(&file, r#"{"camera": {"elevaton_deg": 40}}"#).unwrap();
        let e = Scene::compose(None, Some(&file), None, None, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.json") && e.contains("elevaton_deg"), "{e}");
        std::fs::write(&file, "{\n\"seed\": }").unwrap();
        let e = Scene::compose(None, Some(&file), None, None, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.json:2"), "{e}");
        let e = Scene::compose(None, None, None, Some(0), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("frames"), "{e}");
    }

    #[test]
    fn partial_files_merge_onto_a_base() {
        let mut base = Scene::default().to_value();
        merge_json(
            &mut base,
            serde_json::json!({"camera": {"elevation_deg": 60.0}, "seed": 9}),
        );
        let s = Scene::from_value(base, "f.json").unwrap();
        assert_eq!(s.camera.elevation_deg, 60.0);
        assert_eq!(s.camera.focal_mm, 12.0);
        assert_eq!(s.seed, 9);
        let e = Scene::from_value(serde_json::json!({"camra": {}}), "f.json").unwrap_err();
        assert!(e.to_string().contains("f.json") && e.to_string().contains("camra"));
    }
}
