//! `capture.json`: what the capture is and which camera took it.

use crate::CaptureError;
use gallop_camera::Intrinsics;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag every `capture.json` carries.
pub const FORMAT_TAG: &str = "gallop-capture/1";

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
}

impl CaptureMeta {
    /// Metadata for a camera at a frame rate, with the current format tag.
    pub fn new(fps: f64, camera: Intrinsics, span_azimuth_deg: Option<f64>) -> Self {
        CaptureMeta {
            format: FORMAT_TAG.to_string(),
            fps,
            camera,
            span_azimuth_deg,
        }
    }

    /// Reads and checks `capture.json`.
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let text = std::fs::read_to_string(path).map_err(|e| CaptureError::io(path, e))?;
        Self::parse(&text).map_err(|(line, msg)| CaptureError::invalid(path, line, msg))
    }

    /// Parses and checks the text of `capture.json`; the error carries the 1-based line where
    /// the JSON itself is broken.
    pub fn parse(text: &str) -> Result<Self, (Option<usize>, String)> {
        // The tag first, so a file of another format says so rather than "missing field fps".
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| (Some(e.line()), e.to_string()))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT_TAG) => {}
            Some(other) => {
                return Err((
                    None,
                    format!("format is \"{other}\"; this gallop reads \"{FORMAT_TAG}\""),
                ))
            }
            None => {
                return Err((
                    None,
                    format!("no \"format\": \"{FORMAT_TAG}\" field; is this a gallop capture?"),
                ))
            }
        }
        let meta: CaptureMeta = serde_json::from_value(value).map_err(|e| (None, e.to_string()))?;
        meta.validate().map_err(|m| (None, m))?;
        Ok(meta)
    }

    /// Checks values serde cannot: positive fps, usable intrinsics, a finite azimuth.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(format!("fps = {} must be a number > 0", self.fps));
        }
        self.camera.validate().map_err(|e| e.to_string())?;
        if let Some(a) = self.span_azimuth_deg {
            if !a.is_finite() {
                return Err(format!("span_azimuth_deg = {a} must be finite"));
            }
        }
        Ok(())
    }

    /// Writes `capture.json` (pretty-printed).
    pub fn write(&self, path: &Path) -> Result<(), CaptureError> {
        let text = serde_json::to_string_pretty(self).expect("metadata serialises");
        std::fs::write(path, text + "\n").map_err(|e| CaptureError::io(path, e))
    }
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

    #[test]
    fn missing_file_names_the_path() {
        let e = CaptureMeta::read(Path::new("/nonexistent/capture.json")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/capture.json"));
    }
}
