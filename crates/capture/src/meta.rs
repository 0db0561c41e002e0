//! `capture.json`: what the capture is and which camera took it.

use crate::{num, quote, CaptureError};
use gallop_camera::{Distortion, Intrinsics};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Component, Path, PathBuf};
use time::format_description::well_known::Rfc3339;
use time::OffsetDateTime;

/// The format tag every `capture.json` carries.
pub const FORMAT_TAG: &str = "gallop-capture/1";

/// Frame rates `capture.json` may give, frames per second: a field camera films at 10-240 fps;
/// anything outside this is a typo or a unit mix-up (a period in seconds, a rate in mHz), and
/// a value like 1e9 would make every clip one frame long.
pub const FPS_RANGE: (f64, f64) = (1.0, 1000.0);

/// Image sizes `capture.json` may give, pixels (each of width and height). Every frame buffer
/// is sized from these, so they are bounded before anything is allocated: 16384 px is beyond
/// 8K video, and 16384 x 16384 RGB is 805 MB per frame.
pub const IMAGE_SIZE_RANGE_PX: (u32, u32) = (16, 16384);

/// The fields of `capture.json`'s `camera` object.
const CAMERA_FIELDS: [&str; 7] = ["width", "height", "fx", "fy", "cx", "cy", "distortion"];

/// The content of `capture.json`.
///
/// Unknown top-level fields are kept out of the way (ignored) so a field device may add its
/// own; every known field is checked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureMeta {
    /// Always [`FORMAT_TAG`].
    pub format: String,
    /// Native frame rate of the video, frames per second.
    pub fps: f64,
    /// Camera intrinsics and distortion.
    pub camera: Intrinsics,
    /// Span direction (tower A -> tower B) in the gimbal's yaw frame, degrees clockwise from
    /// the gimbal's zero, when the site survey knows it. When absent the pipeline estimates it
    /// from the vanishing point of the conductors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub span_azimuth_deg: Option<f64>,
    /// The video file, when the frames are a video: a path relative to the capture folder
    /// that stays inside it (no `..`), or an absolute path (a recording archived elsewhere).
    /// `None`: `video.mp4` (the captures written before this field existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
    /// When the recording started, RFC 3339 (e.g. `2026-01-12T08:30:00Z`), when known: the
    /// origin that absolute sensor times and telemetry are aligned to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_utc: Option<String>,
}

impl CaptureMeta {
    /// Metadata for a camera at a frame rate, with the current format tag.
    pub fn new(fps: f64, camera: Intrinsics, span_azimuth_deg: Option<f64>) -> Self {
        CaptureMeta {
            format: FORMAT_TAG.to_string(),
            fps,
            camera,
            span_azimuth_deg,
            video: None,
            start_utc: None,
        }
    }

    /// The video file of a capture in `dir`: [`CaptureMeta::video`] resolved against the
    /// folder, or `dir/video.mp4` when it is not given. Whether it exists is not checked here.
    pub fn video_path(&self, dir: &Path) -> PathBuf {
        match &self.video {
            Some(name) => dir.join(name),
            None => dir.join(crate::names::VIDEO),
        }
    }

    /// [`CaptureMeta::start_utc`] as a time (checked when read, so `None` only when absent).
    pub fn start_time(&self) -> Option<OffsetDateTime> {
        self.start_utc.as_deref().and_then(|s| parse_utc(s).ok())
    }

    /// Reads and checks `capture.json`.
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let text = crate::read_text(path)?;
        Self::parse(&text).map_err(|(line, msg)| CaptureError::invalid(path, line, msg))
    }

    /// Parses and checks the text of `capture.json`; the error carries the 1-based line where
    /// the JSON itself is broken, and otherwise names the field and its value.
    pub fn parse(text: &str) -> Result<Self, (Option<usize>, String)> {
        // Spreadsheet and Windows editors save UTF-8 with a byte-order mark, which JSON forbids
        // and which is invisible in the file: take it as the text it marks.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        if text.trim().is_empty() {
            return Err((
                None,
                format!("is empty; it must hold {{\"format\": \"{FORMAT_TAG}\", \"fps\": ..., \"camera\": {{...}}}}"),
            ));
        }
        let value: Value = serde_json::from_str(text).map_err(|e| {
            // serde_json ends its message with "at line L column C"; the line is the error's.
            let msg = e.to_string();
            let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
            (
                Some(e.line()),
                format!("{msg} (column {}): not valid JSON", e.column()),
            )
        })?;
        let Some(top) = value.as_object() else {
            return Err((
                None,
                format!(
                    "holds {}, not a JSON object {{\"format\": \"{FORMAT_TAG}\", ...}}",
                    kind(&value)
                ),
            ));
        };
        // The tag first, so a file of another format says so rather than "missing field fps".
        match top.get("format") {
            Some(Value::String(tag)) if tag == FORMAT_TAG => {}
            Some(Value::String(other)) => {
                return Err((
                    None,
                    format!(
                        "format is \"{}\"; this gallop reads \"{FORMAT_TAG}\"",
                        quote(other)
                    ),
                ))
            }
            Some(other) => {
                return Err((
                    None,
                    format!(
                        "format = {other} is {}, not the string \"{FORMAT_TAG}\"",
                        kind(other)
                    ),
                ))
            }
            None => {
                return Err((
                    None,
                    format!("no \"format\": \"{FORMAT_TAG}\" field; is this a gallop capture?"),
                ))
            }
        }
        // Read field by field rather than through serde: serde's "invalid type: string, expected
        // f64" does not say which of the eight numbers it was.
        let fps = number(top.get("fps"), "fps", "frames per second")?;
        let camera = match top.get("camera") {
            Some(Value::Object(c)) => c,
            Some(other) => {
                return Err((
                    None,
                    format!("camera = {} is {}, not an object {{\"width\": ..., \"height\": ..., \"fx\": ...}}", short(other), kind(other)),
                ))
            }
            None => return Err((None, "no \"camera\" field (the camera's width, height, fx, fy, cx, cy and distortion)".into())),
        };
        if let Some(unknown) = camera.keys().find(|k| !CAMERA_FIELDS.contains(&k.as_str())) {
            return Err((
                None,
                format!(
                    "camera.{} is not a camera field (they are {})",
                    quote(unknown),
                    CAMERA_FIELDS.join(", ")
                ),
            ));
        }
        let width = whole_px(camera.get("width"), "camera.width")?;
        let height = whole_px(camera.get("height"), "camera.height")?;
        let fx = number(camera.get("fx"), "camera.fx", "pixels")?;
        let fy = number(camera.get("fy"), "camera.fy", "pixels")?;
        let cx = number(camera.get("cx"), "camera.cx", "pixels")?;
        let cy = number(camera.get("cy"), "camera.cy", "pixels")?;
        let distortion = match camera.get("distortion") {
            None | Some(Value::Null) => Distortion::default(),
            Some(Value::Array(items)) if items.len() == 5 => {
                let mut c = [0.0; 5];
                for (k, (slot, item)) in c.iter_mut().zip(items).enumerate() {
                    *slot = number(Some(item), &format!("camera.distortion[{k}]"), "")?;
                }
                Distortion::from(c)
            }
            Some(other) => {
                return Err((
                    None,
                    format!(
                        "camera.distortion = {} must be an array of 5 numbers [k1, k2, p1, p2, k3]",
                        short(other)
                    ),
                ))
            }
        };
        let span_azimuth_deg = match top.get("span_azimuth_deg") {
            None | Some(Value::Null) => None,
            v => Some(number(v, "span_azimuth_deg", "degrees")?),
        };
        let video = match top.get("video") {
            None | Some(Value::Null) => None,
            Some(Value::String(v)) => Some(v.clone()),
            Some(other) => {
                return Err((
                    None,
                    format!(
                        "video = {} is {}, not a file name (e.g. \"recording.mkv\")",
                        short(other),
                        kind(other)
                    ),
                ))
            }
        };
        let start_utc = match top.get("start_utc") {
            None | Some(Value::Null) => None,
            Some(Value::String(v)) => Some(v.clone()),
            Some(other) => {
                return Err((
                    None,
                    format!(
                    "start_utc = {} is {}, not an RFC 3339 time (e.g. \"2026-01-12T08:30:00Z\")",
                    short(other),
                    kind(other)
                ),
                ))
            }
        };
        let meta = CaptureMeta {
            video,
            start_utc,
            format: FORMAT_TAG.to_string(),
            fps,
            camera: Intrinsics {
                width,
                height,
                fx,
                fy,
                cx,
                cy,
                distortion,
            },
            span_azimuth_deg,
        };
        meta.validate().map_err(|m| (None, m))?;
        Ok(meta)
    }

    /// Checks values serde cannot: a plausible fps, an image size within bounds, usable
    /// intrinsics, a finite azimuth.
    pub fn validate(&self) -> Result<(), String> {
        let (lo, hi) = FPS_RANGE;
        if !(self.fps.is_finite() && (lo..=hi).contains(&self.fps)) {
            return Err(format!(
                "fps = {} is not a frame rate: it must be {lo}..={hi} frames per second",
                num(self.fps)
            ));
        }
        let (lo, hi) = IMAGE_SIZE_RANGE_PX;
        for (field, px) in [("width", self.camera.width), ("height", self.camera.height)] {
            if !(lo..=hi).contains(&px) {
                return Err(format!(
                    "camera.{field} = {px} is outside {lo}..={hi} pixels"
                ));
            }
        }
        self.camera.validate().map_err(|e| e.to_string())?;
        if let Some(a) = self.span_azimuth_deg {
            if !a.is_finite() {
                return Err(format!("span_azimuth_deg = {a} must be finite"));
            }
        }
        if let Some(v) = &self.video {
            check_video_name(v)?;
        }
        if let Some(t) = &self.start_utc {
            parse_utc(t).map_err(|e| format!("start_utc = \"{}\": {e}", quote(t)))?;
        }
        Ok(())
    }

    /// Writes `capture.json` (pretty-printed).
    pub fn write(&self, path: &Path) -> Result<(), CaptureError> {
        let text = serde_json::to_string_pretty(self).expect("metadata serialises");
        std::fs::write(path, text + "\n").map_err(|e| CaptureError::io(path, e))
    }
}

/// Checks `capture.json`'s `video`: a relative path must stay inside the capture folder, so a
/// capture copied elsewhere does not silently read some other folder's file; an absolute
/// path is taken as meant (a recording archived on another disk).
fn check_video_name(v: &str) -> Result<(), String> {
    let path = Path::new(v);
    if v.trim().is_empty() {
        return Err("video = \"\" is empty: name the video file, e.g. \"video.mp4\"".into());
    }
    if path.is_absolute() {
        return Ok(());
    }
    if path.components().any(|c| c == Component::ParentDir) {
        return Err(format!(
            "video = \"{}\" leaves the capture folder (`..`): give a name inside it, or an absolute path",
            quote(v)
        ));
    }
    Ok(())
}

/// Parses an RFC 3339 time (`2026-01-12T08:30:00Z`, `2026-01-12T09:30:00.250+01:00`); the
/// error says what the form is.
pub fn parse_utc(text: &str) -> Result<OffsetDateTime, String> {
    OffsetDateTime::parse(text.trim(), &Rfc3339)
        .map_err(|e| format!("not an RFC 3339 time such as 2026-01-12T08:30:00Z ({e})"))
}

/// Writes a time as RFC 3339 in UTC.
pub fn format_utc(t: OffsetDateTime) -> String {
    t.to_offset(time::UtcOffset::UTC)
        .format(&Rfc3339)
        .unwrap_or_else(|_| t.unix_timestamp().to_string())
}

/// What a JSON value is, for messages.
fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// A value as it stands in the file, cut short for a message.
fn short(v: &Value) -> String {
    quote(&v.to_string())
}

/// A required number; `unit` completes "must be a number of ...".
fn number(v: Option<&Value>, field: &str, unit: &str) -> Result<f64, (Option<usize>, String)> {
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" ({unit})")
    };
    match v {
        Some(Value::Number(n)) => n
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| (None, format!("{field} = {n} is not a finite number{unit}"))),
        Some(other) => Err((
            None,
            format!(
                "{field} = {} is {}, not a number{unit}",
                short(other),
                kind(other)
            ),
        )),
        None => Err((None, format!("no {field} field; it must be a number{unit}"))),
    }
}

/// A required whole number of pixels, bounded so it never sizes an absurd allocation.
fn whole_px(v: Option<&Value>, field: &str) -> Result<u32, (Option<usize>, String)> {
    let x = number(v, field, "pixels")?;
    let (lo, hi) = IMAGE_SIZE_RANGE_PX;
    if x.fract() != 0.0 {
        return Err((
            None,
            format!("{field} = {} is not a whole number of pixels", num(x)),
        ));
    }
    if !(lo as f64..=hi as f64).contains(&x) {
        return Err((
            None,
            format!("{field} = {} is outside {lo}..={hi} pixels", num(x)),
        ));
    }
    Ok(x as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_camera::Distortion;

    fn meta() -> CaptureMeta {
        CaptureMeta::new(
            25.0,
            Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Distortion::default()),
            Some(12.5),
        )
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("capture.json");
        meta().write(&p).unwrap();
        assert_eq!(CaptureMeta::read(&p).unwrap(), meta());
    }

    #[test]
    fn wrong_tag_is_named() {
        let text = serde_json::to_string(&meta())
            .unwrap()
            .replace(FORMAT_TAG, "gallop-capture/9");
        let (_, msg) = CaptureMeta::parse(&text).unwrap_err();
        assert!(msg.contains("gallop-capture/9"), "{msg}");
        let (_, msg) = CaptureMeta::parse(r#"{"fps": 25}"#).unwrap_err();
        assert!(msg.contains("format"), "{msg}");
    }

    #[test]
    fn bad_values_are_named() {
        let mut m = meta();
        m.fps = 0.0;
        assert!(m.validate().unwrap_err().contains("fps"));
        let text = serde_json::to_string(&meta())
            .unwrap()
            .replace("\"fx\"", "\"fq\"");
        let (_, msg) = CaptureMeta::parse(&text).unwrap_err();
        assert!(msg.contains("fx") || msg.contains("fq"), "{msg}");
        let (line, _) = CaptureMeta::parse("{\n\"format\": \n").unwrap_err();
        assert!(line.is_some());
    }

    /// capture.json's text with `field` (a top-level or `camera.` key) set to `json`.
    fn with(field: &str, json: &str) -> String {
        let mut v = serde_json::to_value(meta()).unwrap();
        let new: Value = serde_json::from_str(json).unwrap();
        match field.strip_prefix("camera.") {
            Some(f) => v["camera"][f] = new,
            None => v[field] = new,
        }
        v.to_string()
    }

    #[test]
    fn implausible_frame_rates_name_fps() {
        for (json, shown) in [
            ("1e9", "fps = 1000000000 "),
            ("0", "fps = 0 "),
            ("-25", "fps = -25 "),
            ("0.04", "fps = 0.04 "),
        ] {
            let (_, msg) = CaptureMeta::parse(&with("fps", json)).unwrap_err();
            assert!(
                msg.contains(shown) && msg.contains("1..=1000"),
                "{json}: {msg}"
            );
        }
        let (_, msg) = CaptureMeta::parse(&with("fps", "\"25\"")).unwrap_err();
        assert!(
            msg.contains("fps = \"25\" is a string, not a number"),
            "{msg}"
        );
        // JSON has no NaN: the syntax error gives the line.
        let text = with("fps", "12345").replace("12345", "NaN");
        assert!(CaptureMeta::parse(&text).unwrap_err().0.is_some());
    }

    #[test]
    fn image_sizes_are_bounded_before_anything_is_allocated() {
        for (field, json, needle) in [
            (
                "camera.width",
                "1e9",
                "camera.width = 1000000000 is outside 16..=16384 pixels",
            ),
            (
                "camera.width",
                "1000000000",
                "camera.width = 1000000000 is outside",
            ),
            ("camera.height", "0", "camera.height = 0 is outside"),
            ("camera.height", "-720", "camera.height = -720 is outside"),
            (
                "camera.width",
                "1280.5",
                "camera.width = 1280.5 is not a whole number",
            ),
            (
                "camera.width",
                "null",
                "camera.width = null is null, not a number",
            ),
        ] {
            let (_, msg) = CaptureMeta::parse(&with(field, json)).unwrap_err();
            assert!(msg.contains(needle), "{field} = {json}: {msg}");
        }
        assert!(CaptureMeta::parse(&with("camera.width", "1280.0")).is_ok());
    }

    #[test]
    fn every_field_error_names_the_field() {
        for field in [
            "camera.fx",
            "camera.fy",
            "camera.cx",
            "camera.cy",
            "span_azimuth_deg",
        ] {
            let (_, msg) = CaptureMeta::parse(&with(field, "[1]")).unwrap_err();
            assert!(msg.contains(field), "{field}: {msg}");
        }
        let (_, msg) = CaptureMeta::parse(&with("camera.distortion", "[1, 2]")).unwrap_err();
        assert!(msg.contains("camera.distortion"), "{msg}");
        let (_, msg) =
            CaptureMeta::parse(&with("camera.distortion", "[0, 0, \"x\", 0, 0]")).unwrap_err();
        assert!(msg.contains("camera.distortion[2]"), "{msg}");
        let (_, msg) = CaptureMeta::parse(&with("camera", "7")).unwrap_err();
        assert!(msg.contains("camera = 7 is a number"), "{msg}");
        let (_, msg) = CaptureMeta::parse("[1, 2]").unwrap_err();
        assert!(msg.contains("an array"), "{msg}");
        assert!(CaptureMeta::parse(&with("span_azimuth_deg", "null")).is_ok());
    }

    #[test]
    fn video_and_start_time_are_optional_and_checked() {
        // Captures written before the fields existed read as before.
        let m = CaptureMeta::parse(&serde_json::to_string(&meta()).unwrap()).unwrap();
        assert_eq!(m.video, None);
        assert_eq!(m.video_path(Path::new("/c")), Path::new("/c/video.mp4"));
        let m = CaptureMeta::parse(&with("video", "\"clips/rec 1.mkv\"")).unwrap();
        assert_eq!(
            m.video_path(Path::new("/c")),
            Path::new("/c/clips/rec 1.mkv")
        );
        assert!(CaptureMeta::parse(&with("video", "\"/archive/rec.mov\"")).is_ok());
        let (_, msg) = CaptureMeta::parse(&with("video", "\"../other/rec.mkv\"")).unwrap_err();
        assert!(
            msg.contains("video = \"../other/rec.mkv\" leaves the capture folder"),
            "{msg}"
        );
        let (_, msg) = CaptureMeta::parse(&with("video", "3")).unwrap_err();
        assert!(msg.contains("video = 3 is a number"), "{msg}");
        let m = CaptureMeta::parse(&with("start_utc", "\"2026-01-12T09:30:00.5+01:00\"")).unwrap();
        let t = m.start_time().unwrap();
        assert_eq!(format_utc(t), "2026-01-12T08:30:00.5Z");
        let (_, msg) = CaptureMeta::parse(&with("start_utc", "\"12/01/2026 08:30\"")).unwrap_err();
        assert!(
            msg.contains("start_utc = \"12/01/2026 08:30\"") && msg.contains("RFC 3339"),
            "{msg}"
        );
        // Written and read back.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("capture.json");
        let mut m = meta();
        m.video = Some("rec.ts".into());
        m.start_utc = Some("2026-01-12T08:30:00Z".into());
        m.write(&p).unwrap();
        assert_eq!(CaptureMeta::read(&p).unwrap(), m);
    }

    #[test]
    fn a_byte_order_mark_is_read_past() {
        let text = format!("\u{feff}{}", serde_json::to_string(&meta()).unwrap());
        assert_eq!(CaptureMeta::parse(&text).unwrap(), meta());
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = CaptureMeta::read(Path::new("/nonexistent/capture.json")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/capture.json"));
    }
}
