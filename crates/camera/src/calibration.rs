//! OpenCV calibration files (`cv::FileStorage`, YAML or XML) with `camera_matrix` and
//! `distortion_coefficients`, as written by OpenCV's `calibration` sample and most tools.
//!
//! Written by hand: OpenCV's YAML is YAML 1.0 with `%YAML:1.0` and `!!opencv-matrix` tags that
//! general YAML crates reject, and only three entries are needed, so a small reader that knows
//! this layout is simpler than bending a full YAML/XML parser to it.

use crate::intrinsics::num;
use crate::{Distortion, Intrinsics};
use std::path::Path;

/// What went wrong reading a calibration file.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    // The I/O error is part of the message and deliberately not its `source()`: error chains
    // printed in full (`{:#}`) would otherwise say "(os error 2)" twice.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file lacks an entry or has one in a shape that cannot be used.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong, naming the entry.
        message: String,
    },
}

/// Intrinsics read from an OpenCV calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Focal lengths, principal point and distortion. Width and height are those of the file's
    /// `image_width`/`image_height`, or 0 when the file does not say.
    pub intrinsics: Intrinsics,
    /// Whether the file gave the image size.
    pub has_image_size: bool,
}

/// Reads an OpenCV `.yml`/`.yaml`/`.xml` calibration file.
pub fn read_opencv(path: &Path) -> Result<Calibration, CalibrationError> {
    let text = std::fs::read_to_string(path).map_err(|error| CalibrationError::Io {
        path: path.display().to_string(),
        error,
    })?;
    parse_opencv(&text).map_err(|message| CalibrationError::Invalid {
        path: path.display().to_string(),
        message,
    })
}

/// Parses the text of an OpenCV calibration file (YAML or XML, told apart by its first `<`).
pub fn parse_opencv(text: &str) -> Result<Calibration, String> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let xml = text.trim_start().starts_with('<');
    let get = |key: &str| -> Option<String> {
        if xml {
            xml_entry(text, key)
        } else {
            yaml_entry(text, key)
        }
    };
    let matrix = |key: &str| -> Result<Vec<f64>, String> {
        let body = get(key).ok_or_else(|| format!("no entry `{key}`"))?;
        let data = if xml {
            xml_entry(&body, "data").ok_or_else(|| format!("`{key}` has no <data>"))?
        } else {
            yaml_data(&body).ok_or_else(|| format!("`{key}` has no `data: [...]`"))?
        };
        data.split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("`{key}` data holds `{}`, not a finite number", cut(s)))
            })
            .collect()
    };
    let k = matrix("camera_matrix")?;
    if k.len() != 9 {
        return Err(format!(
            "`camera_matrix` has {} values, a 3x3 matrix has 9",
            k.len()
        ));
    }
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(
            "`camera_matrix` is not of the form [fx 0 cx; 0 fy cy; 0 0 1] (skew is not supported)"
                .into(),
        );
    }
    // Checked here, where the entry can be named, rather than later as capture.json's
    // `camera.fx`, a field this file does not have.
    for (name, v) in [("fx", k[0]), ("fy", k[4])] {
        if v <= 0.0 {
            return Err(format!(
                "`camera_matrix` has {name} = {}; a focal length must be > 0 pixels",
                num(&v)
            ));
        }
    }
    let d = match get("distortion_coefficients") {
        Some(_) => matrix("distortion_coefficients")?,
        None => vec![0.0; 5],
    };
    if d.len() < 4 {
        return Err(format!(
            "`distortion_coefficients` has {} values; need k1 k2 p1 p2 [k3]",
            d.len()
        ));
    }
    if d.iter().skip(5).any(|c| *c != 0.0) {
        return Err("`distortion_coefficients` uses the rational/thin-prism model (k4..); only k1 k2 p1 p2 k3 are supported".into());
    }
    let size = |key: &str| -> Result<Option<u32>, String> {
        match get(key) {
            None => Ok(None),
            Some(s) => s
                .trim()
                .parse::<u32>()
                .map(Some)
                .map_err(|_| format!("`{key}` = `{}` is not a whole number", cut(s.trim()))),
        }
    };
    let (w, h) = (size("image_width")?, size("image_height")?);
    let intrinsics = Intrinsics {
        width: w.unwrap_or(0),
        height: h.unwrap_or(0),
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion: Distortion {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d.get(4).copied().unwrap_or(0.0),
        },
    };
    Ok(Calibration {
        intrinsics,
        has_image_size: w.is_some() && h.is_some(),
    })
}

/// Text from the file as a message quotes it, cut short after 40 characters.
fn cut(text: &str) -> String {
    match text.char_indices().nth(40) {
        Some((i, _)) => format!("{}...", &text[..i]),
        None => text.to_string(),
    }
}

/// The text after `key:` up to the next top-level key (a line starting without indentation).
fn yaml_entry(text: &str, key: &str) -> Option<String> {
    let mut lines = text.lines();
    let mut out = String::new();
    for line in lines.by_ref() {
        if let Some(rest) = line.strip_prefix(key).and_then(|r| r.strip_prefix(':')) {
            out.push_str(rest);
            out.push('\n');
            break;
        }
    }
    if out.is_empty() {
        return None;
    }
    for line in lines {
        if !line.starts_with([' ', '\t']) && !line.trim().is_empty() {
            break;
        }
        out.push_str(line);
        out.push('\n');
    }
    Some(out.replace("!!opencv-matrix", ""))
}

/// The inside of `data: [ ... ]`, which may span lines.
fn yaml_data(body: &str) -> Option<String> {
    let start = body.find("data:")?;
    let rest = &body[start + 5..];
    let open = rest.find('[')?;
    let close = rest.find(']')?;
    (close > open).then(|| rest[open + 1..close].to_string())
}

/// The inside of `<key ...>...</key>`.
fn xml_entry(text: &str, key: &str) -> Option<String> {
    let open = format!("<{key}");
    let mut from = 0;
    while let Some(i) = text[from..].find(&open) {
        let i = from + i;
        let after = &text[i + open.len()..];
        // `<key>` or `<key attr=...>`, not `<key_longer>`.
        if after.starts_with('>') || after.starts_with(char::is_whitespace) {
            let body_start = i + open.len() + after.find('>')? + 1;
            let close = format!("</{key}>");
            let end = body_start + text[body_start..].find(&close)?;
            return Some(text[body_start..end].to_string());
        }
        from = i + open.len();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "%YAML:1.0\n---\ncalibration_time: \"2026\"\nimage_width: 1280\nimage_height: 720\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 2.0477e+03, 0., 6.395e+02, 0.,\n       2.0480e+03, 3.595e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n   data: [ -1.2e-01, 3.0e-02, 1.0e-04, -2.0e-04, 0. ]\navg_reprojection_error: 0.31\n";

    const XML: &str = r#"<?xml version="1.0"?>
<opencv_storage>
<image_width>1280</image_width>
<image_height>720</image_height>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    2047.7 0. 639.5 0. 2048.0 359.5 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.12 0.03 1e-4 -2e-4 0.</data></distortion_coefficients>
</opencv_storage>
"#;

    #[test]
    fn reads_yaml_and_xml_alike() {
        let y = parse_opencv(YAML).unwrap();
        let x = parse_opencv(XML).unwrap();
        for c in [&y, &x] {
            assert!(c.has_image_size);
            assert_eq!(c.intrinsics.width, 1280);
            assert_eq!(c.intrinsics.cx, 639.5);
            assert_eq!(c.intrinsics.fy, 2048.0);
            assert_eq!(c.intrinsics.distortion.k1, -0.12);
            assert_eq!(c.intrinsics.distortion.p2, -2e-4);
        }
    }

    #[test]
    fn errors_name_the_entry() {
        let e = parse_opencv("%YAML:1.0\nimage_width: 10\n").unwrap_err();
        assert!(e.contains("camera_matrix"), "{e}");
        let bad = YAML.replace("2.0480e+03", "abc");
        assert!(parse_opencv(&bad).unwrap_err().contains("abc"));
        let rational = XML.replace(
            "-0.12 0.03 1e-4 -2e-4 0.",
            "-0.12 0.03 1e-4 -2e-4 0. 0.5 0 0",
        );
        assert!(parse_opencv(&rational).unwrap_err().contains("rational"));
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = read_opencv(Path::new("/nonexistent/calib.yml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/calib.yml"));
        assert!(std::error::Error::source(&e).is_none());
        assert_eq!(e.to_string().matches("os error").count(), 1, "{e}");
    }

    #[test]
    fn a_focal_length_that_is_not_positive_names_the_entry() {
        let bad = XML.replace("2047.7 0.", "-2047.7 0.");
        let e = parse_opencv(&bad).unwrap_err();
        assert!(e.contains("`camera_matrix` has fx = -2047.7"), "{e}");
    }
}
