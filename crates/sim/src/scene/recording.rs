//! The recording: the camera and where it stands, what the laser is aimed at, the sensor
//! streams, tripod shake, the look of the sky and the sensor, weather, clutter and occluders,
//! and how the frames are stored (PNG, or a compressed video with its timing faults).

use serde::{Deserialize, Serialize};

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
    /// Rolling-shutter readout time from the top row to the bottom row, milliseconds (0 = a
    /// global shutter). Row v (pixel centres at integer v) is exposed at
    /// `t_frame + readout_ms / 1000 * v / (height_px - 1)`: the frame's time is its top row's.
    pub readout_ms: f64,
    /// Slow focus breathing: the image scale and the defocus blur wander during the clip.
    pub focus: FocusSpec,
    /// Slow drift of the gimbal over the clip (the gimbal's own turning, which its encoders
    /// see and `sensors.csv` records, unlike tripod shake).
    pub drift: GimbalDriftSpec,
}

/// Focus breathing: the lens refocuses slowly (an autofocus hunting in fog or a lens warming
/// up), its focal length and so the image scale change by a few tenths of a percent about the
/// principal point, and the image goes a little out of focus. Both follow
/// `p(t) = (1 - cos(2 pi t / period_s)) / 2`, 0 at the start of the clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FocusSpec {
    /// Peak relative change of the focal length (image scale), e.g. 0.004 = 0.4 % (0 = none;
    /// negative shrinks the image).
    pub magnification: f64,
    /// Peak extra defocus blur, Gaussian standard deviation in pixels (0 = always sharp).
    pub defocus_px: f64,
    /// Period of the refocusing cycle, seconds.
    pub period_s: f64,
}

impl Default for FocusSpec {
    fn default() -> Self {
        FocusSpec {
            magnification: 0.0,
            defocus_px: 0.0,
            period_s: 20.0,
        }
    }
}

impl FocusSpec {
    /// Whether the focus breathes at all.
    pub fn is_on(&self) -> bool {
        self.magnification != 0.0 || self.defocus_px > 0.0
    }
}

/// A slow, steady turn of the gimbal over the clip: pan (azimuth) and tilt (pitch) grow
/// linearly from 0 at the first frame to the given totals at the last.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GimbalDriftSpec {
    /// Total pan over the clip, degrees (+ clockwise seen from above, as azimuths).
    pub pan_deg: f64,
    /// Total tilt over the clip, degrees (+ up).
    pub tilt_deg: f64,
}

impl GimbalDriftSpec {
    /// Whether the gimbal drifts at all.
    pub fn is_on(&self) -> bool {
        self.pan_deg != 0.0 || self.tilt_deg != 0.0
    }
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
    /// The laser's accuracy class as a spread: a constant bias drawn per seed (normal, this
    /// standard deviation, metres) is added to `range_bias_m`. 0 (the default) leaves the bias
    /// fixed; `gallop eval --intervals` draws it with what the measurement allows for
    /// (`noise.range_bias_sigma_m`), so the intervals meet the error they claim to cover.
    pub range_bias_sigma_m: f64,
    /// The gimbal's mounting tolerance as a spread: pitch and yaw biases drawn per seed
    /// (normal, this standard deviation, degrees, each) are added to the fixed ones.
    pub angle_bias_sigma_deg: f64,
    /// The site survey's error: the `span_azimuth_deg` written into `capture.json` is off the
    /// true one by a draw per seed (normal, this standard deviation, degrees).
    pub span_azimuth_survey_sigma_deg: f64,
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
    /// Glare of a low sun near the image: bloom and veiling glare added to the image.
    pub glare: GlareSpec,
    /// Auto-exposure and white-balance changes during the clip, in time order.
    pub exposure_changes: Vec<ExposureChange>,
}

/// Low-sun glare: light scattered inside the lens from a sun just outside (or at the edge of)
/// the view, added to every pixel's radiance before the sensor: a bright Gaussian bloom
/// around the sun and a broad veiling glare falling off as `1 / (1 + (r / (3 R))^2)`. Both add
/// the same light to the conductor and to the sky behind it, so they lower the contrast
/// there, and where sky plus glare passes full scale the sensor clips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GlareSpec {
    /// Peak radiance the bloom adds at its centre, in the units of the sky's (0 = no bloom).
    pub bloom: f64,
    /// Radiance the veiling glare adds at the bloom's centre (0 = none).
    pub veil: f64,
    /// Centre of the glare as fractions of the image width and height (outside 0..1: the sun
    /// is beyond that edge).
    pub centre: [f64; 2],
    /// Gaussian radius R of the bloom, as a fraction of the image width.
    pub radius: f64,
    /// Colour of the glare (warm low sun), linear RGB multipliers of the radiances above.
    pub rgb: [f64; 3],
}

impl Default for GlareSpec {
    fn default() -> Self {
        GlareSpec {
            bloom: 0.0,
            veil: 0.0,
            centre: [0.0, 0.4],
            radius: 0.15,
            rgb: [1.0, 0.93, 0.8],
        }
    }
}

impl GlareSpec {
    /// Whether there is any glare.
    pub fn is_on(&self) -> bool {
        self.bloom > 0.0 || self.veil > 0.0
    }
}

/// One auto-exposure or white-balance change: from `t_s` for `ramp_s` the exposure factor
/// and the white-balance gains go linearly from their values before (1 at the start of the
/// clip) to these. A jump (`ramp_s` = 0) lands between two frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExposureChange {
    /// When the change starts, seconds from the first frame.
    pub t_s: f64,
    /// How long it takes, seconds (0 = a step).
    pub ramp_s: f64,
    /// Exposure factor reached, relative to `look.exposure` (scales all the light the sensor
    /// collects, so the noise follows physically).
    pub gain: f64,
    /// White-balance gains reached, red, green, blue.
    pub wb_rgb: [f64; 3],
}

impl Default for ExposureChange {
    fn default() -> Self {
        ExposureChange {
            t_s: 0.0,
            ramp_s: 0.0,
            gain: 1.0,
            wb_rgb: [1.0; 3],
        }
    }
}

/// The exposure factor and white-balance gains of `changes` at `t_s` (1 and [1, 1, 1] before
/// the first change), per channel: `gain * wb`.
pub fn exposure_factors_at(changes: &[ExposureChange], t_s: f64) -> [f64; 3] {
    let (mut gain, mut wb) = (1.0, [1.0; 3]);
    for c in changes {
        if t_s <= c.t_s {
            break;
        }
        let f = if c.ramp_s > 0.0 {
            ((t_s - c.t_s) / c.ramp_s).min(1.0)
        } else {
            1.0
        };
        gain += (c.gain - gain) * f;
        for (w, target) in wb.iter_mut().zip(c.wb_rgb) {
            *w += (target - *w) * f;
        }
    }
    [gain * wb[0], gain * wb[1], gain * wb[2]]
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
    /// Falling rain: thin, fast, motion-blurred streaks in front of everything.
    pub rain: RainSpec,
}

/// Rain: drops close to the lens fall fast enough that each is a long, thin, faint streak
/// within one exposure (half a frame interval), nearly vertical, slanted by the wind. Nearer
/// drops are faster, wider and more opaque; a drop refracts the bright sky, so its streak is
/// lighter than a conductor and a little lighter than the sky.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RainSpec {
    /// Number of drops in view at any time (0 = no rain).
    pub drops: usize,
    /// Speed of the nearest drops across the image, pixels per second.
    pub fall_px_s: f64,
    /// Slant of the fall from vertical, degrees (+: falling towards the right).
    pub slant_deg: f64,
    /// Width of the nearest streaks, pixels (Gaussian profile, sigma = width / 2).
    pub width_px: f64,
    /// Peak opacity of the nearest streaks, 0..1.
    pub opacity: f64,
}

impl Default for RainSpec {
    fn default() -> Self {
        RainSpec {
            drops: 0,
            fall_px_s: 5000.0,
            slant_deg: 6.0,
            width_px: 1.6,
            opacity: 0.3,
        }
    }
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
    /// Snow lying on the trees' branches, 0 (none) to 1 (a layer as thick as the branch):
    /// bright lines on the upper side of every branch that is not steep.
    #[serde(skip_serializing_if = "is_zero")]
    pub tree_snow: f64,
    /// A second line behind this one (another circuit's span), not galloping: thin, far
    /// wires that are not phases of the measured line.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub far_line: Option<FarLineSpec>,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The wires of a second, farther line: parallel to the span, `behind_m` farther from the
/// camera, strung between towers at the same stations (those towers are not drawn), one above
/// the other. Each hangs as a parabola of `sag_m` (a catenary to well under a pixel at these
/// sags) and does not move: the detector must tell it from the line being measured, and the
/// truth does not list it (it is not a conductor to measure).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FarLineSpec {
    /// How much farther from the camera than the span's own plane (y = 0), metres.
    pub behind_m: f64,
    /// Number of wires.
    pub wires: usize,
    /// Attachment height of the lowest wire, metres (world z).
    pub lowest_z_m: f64,
    /// Vertical distance between wires, metres.
    pub spacing_m: f64,
    /// Sag of each wire, metres.
    pub sag_m: f64,
    /// Wire diameter, metres.
    pub diameter_m: f64,
}

impl Default for FarLineSpec {
    fn default() -> Self {
        FarLineSpec {
            behind_m: 150.0,
            wires: 3,
            lowest_z_m: 20.0,
            spacing_m: 6.0,
            sag_m: 8.0,
            diameter_m: 0.0216,
        }
    }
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

/// How the frames are stored: lossless PNGs, or a video encoded by the ffmpeg tool as a field
/// camera records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VideoCodec {
    /// `frames/000000.png, ...`: every pixel as rendered, times `i / fps`.
    Png,
    /// `video.mp4`, H.264 (libx264) at `bitrate_mbps`.
    H264,
    /// `video.mp4`, H.265 / HEVC (libx265) at `bitrate_mbps`.
    H265,
}

/// The recording's storage and timing: codec and bitrate, and the faults of a field recorder
/// (frames it lost, frames it repeated, timestamps that wander). The timing faults need a video
/// codec: PNG frames carry no timestamps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingSpec {
    /// How the frames are stored.
    pub codec: VideoCodec,
    /// Target bitrate of a video codec, Mbit/s (field cameras record 720p at 2-8).
    pub bitrate_mbps: f64,
    /// Every `drop_every`-th capture instant is lost (0 = none): the next frame comes two
    /// frame intervals after the last, and its timestamp says so.
    pub drop_every: usize,
    /// Every `duplicate_every`-th frame repeats the picture before it (0 = none), at its own
    /// regular timestamp: the recorder filled a slot the sensor did not deliver.
    pub duplicate_every: usize,
    /// Timestamp jitter, milliseconds: each frame is taken and stamped up to this far (uniform)
    /// before or after its nominal slot (0 = a constant frame rate; at most a quarter frame).
    pub jitter_ms: f64,
    /// The camera's frame clock is off by a constant rate error drawn per seed (normal, this
    /// standard deviation, parts per million): a crystal running fast by ε stamps `i / fps`
    /// on a picture taken at `i / (fps (1 + ε))`, and every frequency reads off by ε. Camera
    /// crystals hold ±20-100 ppm, and the measurement allows for 50 (`noise.clock_ppm`).
    /// 0 (the default): an exact clock, so every other figure is free of it; `gallop eval
    /// --intervals` draws it at 50 ppm to try the frequency intervals against it.
    pub clock_sigma_ppm: f64,
}

impl Default for RecordingSpec {
    fn default() -> Self {
        RecordingSpec {
            codec: VideoCodec::Png,
            bitrate_mbps: 4.0,
            drop_every: 0,
            duplicate_every: 0,
            jitter_ms: 0.0,
            clock_sigma_ppm: 0.0,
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
            readout_ms: 0.0,
            focus: FocusSpec::default(),
            drift: GimbalDriftSpec::default(),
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
            range_bias_sigma_m: 0.0,
            angle_bias_sigma_deg: 0.0,
            span_azimuth_survey_sigma_deg: 0.0,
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
            glare: GlareSpec::default(),
            exposure_changes: Vec::new(),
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
            rain: RainSpec::default(),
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
            tree_snow: 0.0,
            far_line: None,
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
