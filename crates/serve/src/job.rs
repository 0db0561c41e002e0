//! What the operator asks for: taps, names and settings (a run or a preview), and an upload.
//!
//! These arrive as JSON from the page or a script. They are checked here, before the engine
//! sees them, so a bad field is refused with its name; the engine then builds the same
//! argument vector `gallop measure` parses, so no value reaches a shell and every default is
//! `gallop measure`'s own.

use serde::{Deserialize, Serialize};

/// The most conductors one run tracks (a double-circuit tower with ground wires is 8).
pub const MAX_CONDUCTORS: usize = 16;

/// Taps, names and settings of a measurement.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    /// One tap per conductor on frame 0, `[u_px, v_px]`, in tap order.
    pub taps: Vec<[f64; 2]>,
    /// Taps on things that are not conductors (corrections of a wrong pick).
    #[serde(default)]
    pub negatives: Vec<[f64; 2]>,
    /// The conductors' names in tap order (empty: A, B, C... in spatial order).
    #[serde(default)]
    pub names: Vec<String>,
    /// The tap that is the ground (earth) wire.
    #[serde(default)]
    pub ground_wire: Option<usize>,
    /// Settings of stages 1-4 and the alarms (unset: `gallop measure`'s defaults, or the
    /// site profile's).
    #[serde(default)]
    pub settings: Settings,
}

/// The settings the terminal exposes; each maps to the `gallop measure` flag of that name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// `--analysis-fps`.
    pub analysis_fps: Option<f64>,
    /// `--mapping`: `pixel`, `ipm-elt` or `span-plane`.
    pub mapping: Option<String>,
    /// `--memory`: recent frames the tracker remembers.
    pub memory: Option<usize>,
    /// `--arrangement`: `vertical` or `horizontal`.
    pub arrangement: Option<String>,
    /// `--phase-spacing-m` (horizontal arrangement).
    pub phase_spacing_m: Option<f64>,
    /// `--laser-conductor`: the tap the rangefinder is aimed at.
    pub laser_conductor: Option<usize>,
    /// `--plane-offsets-m`, one per tap.
    #[serde(default)]
    pub plane_offsets_m: Vec<f64>,
    /// `--alarm-amplitude-m`.
    pub alarm_amplitude_m: Option<f64>,
    /// `--alarm-spacing-m`.
    pub alarm_spacing_m: Option<f64>,
    /// `--calibration`: a file name inside the capture folder.
    pub calibration: Option<String>,
    /// `--site-profile`: a file name inside the data folder.
    pub site_profile: Option<String>,
}

impl Job {
    /// Checks every field a user could get wrong; the message names the field and value.
    pub fn validate(&self) -> Result<(), String> {
        if self.taps.is_empty() {
            return Err("taps: tap at least one conductor".into());
        }
        if self.taps.len() > MAX_CONDUCTORS {
            return Err(format!(
                "taps: {} conductors, at most {MAX_CONDUCTORS}",
                self.taps.len()
            ));
        }
        for (what, points) in [("taps", &self.taps), ("negatives", &self.negatives)] {
            if points.len() > 4 * MAX_CONDUCTORS {
                return Err(format!("{what}: {} points is too many", points.len()));
            }
            for (i, p) in points.iter().enumerate() {
                if !(p[0].is_finite() && p[1].is_finite()) {
                    return Err(format!("{what}[{i}] = {p:?} is not a pixel position"));
                }
            }
        }
        if !self.names.is_empty() && self.names.len() != self.taps.len() {
            return Err(format!(
                "names: {} names for {} taps (one per tap, or none)",
                self.names.len(),
                self.taps.len()
            ));
        }
        for n in &self.names {
            check_name(n)?;
        }
        if let Some(g) = self.ground_wire {
            if g >= self.taps.len() {
                return Err(format!("ground_wire = {g}: only {} taps", self.taps.len()));
            }
        }
        self.settings.validate(self.taps.len())
    }
}

/// A conductor's name: what a report, a plot and an alarm show, so short and printable; a
/// comma would split `--names`.
fn check_name(n: &str) -> Result<(), String> {
    let ok = !n.trim().is_empty()
        && n.chars().count() <= 24
        && n.chars().all(|c| !c.is_control() && c != ',');
    if ok {
        Ok(())
    } else {
        Err(format!(
            "names: {n:?} must be 1-24 printable characters without a comma"
        ))
    }
}

impl Settings {
    fn validate(&self, taps: usize) -> Result<(), String> {
        let positive = |name: &str, v: Option<f64>| match v {
            Some(v) if !(v.is_finite() && v > 0.0) => {
                Err(format!("settings.{name} = {v} must be a number > 0"))
            }
            _ => Ok(()),
        };
        positive("analysis_fps", self.analysis_fps)?;
        positive("phase_spacing_m", self.phase_spacing_m)?;
        positive("alarm_amplitude_m", self.alarm_amplitude_m)?;
        positive("alarm_spacing_m", self.alarm_spacing_m)?;
        if let Some(m) = &self.mapping {
            if !["pixel", "ipm-elt", "span-plane"].contains(&m.as_str()) {
                return Err(format!(
                    "settings.mapping = {m:?}: one of pixel, ipm-elt, span-plane"
                ));
            }
        }
        if let Some(a) = &self.arrangement {
            if !["vertical", "horizontal"].contains(&a.as_str()) {
                return Err(format!(
                    "settings.arrangement = {a:?}: vertical or horizontal"
                ));
            }
        }
        if let Some(m) = self.memory {
            if !(1..=64).contains(&m) {
                return Err(format!("settings.memory = {m}: 1 to 64 frames"));
            }
        }
        if let Some(l) = self.laser_conductor {
            if l >= taps {
                return Err(format!(
                    "settings.laser_conductor = {l}: only {taps} taps (0-based, tap order)"
                ));
            }
        }
        if !self.plane_offsets_m.is_empty() {
            if self.plane_offsets_m.len() != taps {
                return Err(format!(
                    "settings.plane_offsets_m: {} values for {taps} taps",
                    self.plane_offsets_m.len()
                ));
            }
            if let Some(v) = self.plane_offsets_m.iter().find(|v| !v.is_finite()) {
                return Err(format!("settings.plane_offsets_m: {v} is not a number"));
            }
        }
        for (name, f) in [
            ("calibration", &self.calibration),
            ("site_profile", &self.site_profile),
        ] {
            if let Some(f) = f {
                crate::data::check_component(f).map_err(|m| format!("settings.{name}: {m}"))?;
            }
        }
        Ok(())
    }
}

/// How a live run estimates; each maps to the `gallop monitor` flag of that name (unset:
/// its defaults).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveSettings {
    /// `--every-s`: source time between rolling estimates, seconds.
    pub every_s: Option<f64>,
    /// `--window-s`: the last seconds each estimate covers.
    pub window_s: Option<f64>,
    /// `--seconds`: the length of a `sim:` source, seconds of video.
    pub seconds: Option<f64>,
    /// `--speed`: play a `sim:` source this many times faster than real time.
    pub speed: Option<f64>,
}

impl LiveSettings {
    /// Checks the ranges; `sim` says whether the source is the simulator (only it has a
    /// length and a speed).
    pub fn validate(&self, sim: bool) -> Result<(), String> {
        let range = |name: &str, v: Option<f64>, lo: f64, hi: f64| match v {
            Some(v) if !(v.is_finite() && (lo..=hi).contains(&v)) => {
                Err(format!("monitor.{name} = {v}: a number from {lo} to {hi}"))
            }
            _ => Ok(()),
        };
        range("every_s", self.every_s, 0.5, 600.0)?;
        range("window_s", self.window_s, 2.0, 3600.0)?;
        range("seconds", self.seconds, 1.0, 7.0 * 86400.0)?;
        range("speed", self.speed, 0.1, 10.0)?;
        if let (Some(e), Some(w)) = (self.every_s, self.window_s) {
            if w < e {
                return Err(format!(
                    "monitor.window_s = {w} is shorter than monitor.every_s = {e}"
                ));
            }
        }
        if !sim {
            for (name, v) in [("seconds", self.seconds), ("speed", self.speed)] {
                if v.is_some() {
                    return Err(format!(
                        "monitor.{name}: only a sim: source has a length and a speed; a camera runs until stopped, in real time"
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The text fields of an upload; the files (`video`, `sensors`, `calibration`,
/// `site_profile`) are saved beside it under their field names.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UploadForm {
    /// The new capture folder's name under `--data`.
    pub name: String,
    /// The video's original file name (its extension tells ffmpeg's probe nothing it needs,
    /// but is kept for the operator).
    pub video_file: Option<String>,
    /// Whether a sensor log was uploaded.
    pub has_sensors: bool,
    /// Whether an OpenCV calibration file was uploaded.
    pub has_calibration: bool,
    /// Whether a site profile was uploaded.
    pub has_site_profile: bool,
    /// `gallop import --columns` for the sensor log.
    pub columns: Option<String>,
    /// `gallop import --sensor-offset-s`.
    pub sensor_offset_s: Option<f64>,
    /// A constant range instead of a log, metres.
    pub range_m: Option<f64>,
    /// A constant pitch instead of a log, degrees.
    pub pitch_deg: Option<f64>,
    /// A constant yaw instead of a log, degrees.
    pub yaw_deg: Option<f64>,
    /// Lens focal length, mm (without a calibration file).
    pub focal_mm: Option<f64>,
    /// Pixel pitch, micrometres (without a calibration file).
    pub pixel_um: Option<f64>,
}

impl UploadForm {
    /// Sets one text field from the multipart form; unknown fields are refused by name.
    pub fn set(&mut self, field: &str, value: &str) -> Result<(), String> {
        let num = |v: &str| -> Result<Option<f64>, String> {
            if v.trim().is_empty() {
                return Ok(None);
            }
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .map(Some)
                .ok_or_else(|| format!("{field} = {v:?} is not a number"))
        };
        match field {
            "name" => self.name = value.trim().to_string(),
            "columns" => self.columns = Some(value.to_string()).filter(|s| !s.trim().is_empty()),
            "sensor_offset_s" => self.sensor_offset_s = num(value)?,
            "range_m" => self.range_m = num(value)?,
            "pitch_deg" => self.pitch_deg = num(value)?,
            "yaw_deg" => self.yaw_deg = num(value)?,
            "focal_mm" => self.focal_mm = num(value)?,
            "pixel_um" => self.pixel_um = num(value)?,
            other => return Err(format!("unknown upload field {other:?}")),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_are_checked_field_by_field() {
        let ok = Job {
            taps: vec![[10.0, 20.0], [10.0, 90.0]],
            ..Job::default()
        };
        assert!(ok.validate().is_ok());
        let bad = |j: Job, needle: &str| {
            let e = j.validate().unwrap_err();
            assert!(e.contains(needle), "{e}");
        };
        bad(Job::default(), "taps");
        bad(
            Job {
                names: vec!["A".into()],
                ..ok.clone()
            },
            "names: 1 names for 2 taps",
        );
        bad(
            Job {
                names: vec!["A,B".into(), "C".into()],
                ..ok.clone()
            },
            "without a comma",
        );
        bad(
            Job {
                taps: vec![[f64::NAN, 1.0]],
                ..ok.clone()
            },
            "taps[0]",
        );
        let mut s = ok.clone();
        s.settings.laser_conductor = Some(2);
        bad(s, "settings.laser_conductor = 2");
        let mut s = ok.clone();
        s.settings.calibration = Some("../../etc/passwd".into());
        bad(s, "settings.calibration");
        let mut s = ok.clone();
        s.settings.mapping = Some("metres".into());
        bad(s, "settings.mapping");
        let e: Result<Job, _> = serde_json::from_str(r#"{"taps": [[1,2]], "shell": "rm -rf /"}"#);
        assert!(e.unwrap_err().to_string().contains("unknown field `shell`"));
    }
}
