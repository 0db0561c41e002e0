//! The site profile, `site.toml`: what a crew states once about a site (camera, span,
//! conductors, alarm thresholds, the sensor log's columns, names for telemetry), read by
//! `gallop import`, `measure`, `monitor` and `serve` with `--site FILE`. A flag given on the
//! command line wins over the profile.
//!
//! Every table refuses keys it does not know, so a misspelt key is an error naming it, the
//! line and the file, not a setting silently left at its default. `docs/site.example.toml`
//! documents every field.

use crate::CaptureError;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A whole `site.toml`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteProfile {
    /// The site's name (telemetry topics `gallop/<site>/<device>/...`).
    #[serde(default)]
    pub site: Option<String>,
    /// This device's name at the site (telemetry).
    #[serde(default)]
    pub device: Option<String>,
    /// Span direction (tower A -> tower B) in the gimbal's yaw frame, degrees clockwise from
    /// the gimbal's zero, from the site survey (capture.json's `span_azimuth_deg`).
    #[serde(default)]
    pub span_azimuth_deg: Option<f64>,
    /// The camera.
    #[serde(default)]
    pub camera: CameraProfile,
    /// The conductors: arrangement, plane offsets, names, laser and ground wire.
    #[serde(default)]
    pub conductors: ConductorProfile,
    /// Alarm thresholds, for `measure` and the live monitor.
    #[serde(default)]
    pub alarms: AlarmProfile,
    /// The sensor log's columns and clock, for `import`.
    #[serde(default)]
    pub sensors: SensorProfile,
    /// The file the profile was read from (set by [`SiteProfile::read`]).
    #[serde(skip)]
    pub path: PathBuf,
}

/// `[camera]`: either a calibration file, or the lens's focal length and the pixel pitch.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraProfile {
    /// Lens focal length, millimetres (with `pixel_um`).
    #[serde(default)]
    pub focal_mm: Option<f64>,
    /// Sensor pixel pitch, micrometres (with `focal_mm`).
    #[serde(default)]
    pub pixel_um: Option<f64>,
    /// An OpenCV calibration file (YAML/XML), relative to the profile's folder.
    #[serde(default)]
    pub calibration: Option<PathBuf>,
}

/// How the phases' planes lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SiteArrangement {
    /// One above the other: all in the laser conductor's plane.
    Vertical,
    /// Side by side, `phase_spacing_m` apart, nearest to farthest.
    Horizontal,
}

/// `[conductors]`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConductorProfile {
    /// `"vertical"` or `"horizontal"`.
    #[serde(default)]
    pub arrangement: Option<SiteArrangement>,
    /// Distance between adjacent phases' planes for a horizontal arrangement, metres.
    #[serde(default)]
    pub phase_spacing_m: Option<f64>,
    /// Each conductor's plane offset from the laser conductor's, metres, one per tap.
    #[serde(default)]
    pub plane_offsets_m: Option<Vec<f64>>,
    /// The tap (0-based, click order) the laser rangefinder is aimed at.
    #[serde(default)]
    pub laser_conductor: Option<usize>,
    /// The conductors' names, one per tap in click order.
    #[serde(default)]
    pub names: Option<Vec<String>>,
    /// The tap (0-based) that is the ground (earth) wire.
    #[serde(default)]
    pub ground_wire: Option<usize>,
}

/// `[alarms]`: thresholds for `measure`'s report and the live monitor's alarms.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlarmProfile {
    /// Alarm when a conductor's amplitude exceeds this, metres.
    #[serde(default)]
    pub amplitude_m: Option<f64>,
    /// Alarm when a pair's minimum spacing falls below this clearance, metres.
    #[serde(default)]
    pub min_spacing_m: Option<f64>,
    /// Alarm when the galloping frequency lies in this band, `[low, high]` Hz (monitor;
    /// off unless given).
    #[serde(default)]
    pub frequency_band_hz: Option<[f64; 2]>,
    /// Consecutive estimates past a threshold that raise an alarm (monitor; default 2).
    #[serde(default)]
    pub raise_after: Option<usize>,
    /// How far back inside its threshold a value must be to count towards clearing, as a
    /// fraction of the threshold (monitor; default 0.05).
    #[serde(default)]
    pub clear_margin: Option<f64>,
    /// How long a value must stay back inside before the alarm clears, seconds (monitor;
    /// default 30).
    #[serde(default)]
    pub clear_hold_s: Option<f64>,
}

/// `[sensors]`: how `import` reads the site's sensor log.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorProfile {
    /// The log's columns and units, as `--columns` takes them:
    /// `"t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg"`.
    #[serde(default)]
    pub columns: Option<String>,
    /// Seconds added to every sensor time after it is made relative to the video's start
    /// (`--sensor-offset-s`): a known skew between the logger's and the camera's clocks.
    #[serde(default)]
    pub offset_s: Option<f64>,
}

impl SiteProfile {
    /// Reads and checks a profile; every error names the file (and, for TOML, the line and
    /// the key).
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let text = crate::read_text(path)?;
        let mut p = Self::parse(&text).map_err(|(line, m)| CaptureError::invalid(path, line, m))?;
        p.path = path.to_path_buf();
        Ok(p)
    }

    /// Parses and checks the text of a profile; errors carry the 1-based line where TOML
    /// says it.
    pub fn parse(text: &str) -> Result<Self, (Option<usize>, String)> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let p: SiteProfile = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            (line, e.message().to_string())
        })?;
        p.validate().map_err(|m| (None, m))?;
        Ok(p)
    }

    /// Checks what TOML's types cannot: positive lengths, a camera given one way only, a
    /// frequency band in order.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("camera.focal_mm", self.camera.focal_mm),
            ("camera.pixel_um", self.camera.pixel_um),
            (
                "conductors.phase_spacing_m",
                self.conductors.phase_spacing_m,
            ),
            ("alarms.amplitude_m", self.alarms.amplitude_m),
            ("alarms.min_spacing_m", self.alarms.min_spacing_m),
            ("alarms.clear_hold_s", self.alarms.clear_hold_s),
        ];
        for (field, v) in positive {
            if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(format!("{field} = {v} must be a number > 0"));
            }
        }
        let c = &self.camera;
        if c.calibration.is_some() && (c.focal_mm.is_some() || c.pixel_um.is_some()) {
            return Err(
                "camera: give either calibration or focal_mm and pixel_um, not both".into(),
            );
        }
        if c.focal_mm.is_some() != c.pixel_um.is_some() {
            return Err("camera: focal_mm and pixel_um go together (the focal length in pixels is their ratio)".into());
        }
        if let Some(a) = self.span_azimuth_deg.filter(|a| !a.is_finite()) {
            return Err(format!("span_azimuth_deg = {a} must be finite"));
        }
        if let Some([lo, hi]) = self.alarms.frequency_band_hz {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi) {
                return Err(format!(
                    "alarms.frequency_band_hz = [{lo}, {hi}] must be [low, high] Hz with 0 <= low < high"
                ));
            }
        }
        if let Some(m) = self.alarms.clear_margin.filter(|m| !(0.0..1.0).contains(m)) {
            return Err(format!(
                "alarms.clear_margin = {m} must be a fraction 0..1 of the threshold"
            ));
        }
        if self.alarms.raise_after == Some(0) {
            return Err("alarms.raise_after = 0 must be at least 1 estimate".into());
        }
        if let Some(o) = self.conductors.plane_offsets_m.as_ref() {
            if let Some(v) = o.iter().find(|v| !v.is_finite()) {
                return Err(format!(
                    "conductors.plane_offsets_m holds {v}, not a finite number of metres"
                ));
            }
        }
        if let Some(names) = &self.conductors.names {
            if let Some(n) = names.iter().find(|n| n.trim().is_empty()) {
                return Err(format!("conductors.names holds an empty name ({n:?})"));
            }
        }
        if let Some(v) = self.sensors.offset_s.filter(|v| !v.is_finite()) {
            return Err(format!("sensors.offset_s = {v} must be finite"));
        }
        Ok(())
    }

    /// The calibration file, resolved against the profile's folder.
    pub fn calibration_path(&self) -> Option<PathBuf> {
        let c = self.camera.calibration.as_ref()?;
        let base = self.path.parent().unwrap_or(Path::new(""));
        Some(base.join(c))
    }

    /// An error about a field of this profile that does not fit what else was given (the
    /// taps, the capture), naming the file and the field.
    pub fn misfit(&self, field: &str, message: impl std::fmt::Display) -> CaptureError {
        CaptureError::invalid(&self.path, None, format!("{field}: {message}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/site.example.toml");
        let p = SiteProfile::read(&path).unwrap();
        assert_eq!(p.site.as_deref(), Some("lianyungang-12"));
        assert_eq!(p.conductors.names.as_ref().map(Vec::len), Some(3));
        assert!(p.camera.focal_mm.is_some() && p.alarms.amplitude_m.is_some());
        assert!(p.sensors.columns.as_deref().unwrap().contains("range="));
    }

    #[test]
    fn a_misspelt_key_is_named_with_its_line() {
        let (line, msg) =
            SiteProfile::parse("site = \"x\"\n[alarms]\namplitude_m = 1\nspacing_m = 2\n")
                .unwrap_err();
        assert_eq!(line, Some(4), "{msg}");
        assert!(msg.contains("spacing_m"), "{msg}");
        let (_, msg) = SiteProfile::parse("sight = \"x\"\n").unwrap_err();
        assert!(msg.contains("sight"), "{msg}");
        let (_, msg) =
            SiteProfile::parse("[conductors]\narrangement = \"diagonal\"\n").unwrap_err();
        assert!(msg.contains("diagonal"), "{msg}");
    }

    #[test]
    fn values_are_checked_naming_the_field() {
        for (text, needle) in [
            (
                "[camera]\nfocal_mm = 12\n",
                "focal_mm and pixel_um go together",
            ),
            (
                "[camera]\nfocal_mm = 12\npixel_um = 3\ncalibration = \"c.yml\"\n",
                "not both",
            ),
            (
                "[camera]\nfocal_mm = -12\npixel_um = 3\n",
                "camera.focal_mm = -12",
            ),
            (
                "[alarms]\nfrequency_band_hz = [2, 1]\n",
                "frequency_band_hz",
            ),
            ("[alarms]\nclear_margin = 5\n", "clear_margin = 5"),
            ("[alarms]\nmin_spacing_m = 0\n", "alarms.min_spacing_m = 0"),
        ] {
            let (_, msg) = SiteProfile::parse(text).unwrap_err();
            assert!(msg.contains(needle), "{text}: {msg}");
        }
    }

    #[test]
    fn the_calibration_is_relative_to_the_profile() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("site.toml");
        std::fs::write(&path, "[camera]\ncalibration = \"cal/cam.yml\"\n").unwrap();
        let p = SiteProfile::read(&path).unwrap();
        assert_eq!(
            p.calibration_path().unwrap(),
            dir.path().join("cal/cam.yml")
        );
        let e = p.misfit(
            "conductors.names",
            "has 2 names but 3 conductors were tapped",
        );
        assert!(
            e.to_string().contains("site.toml: conductors.names: has 2"),
            "{e}"
        );
    }
}
