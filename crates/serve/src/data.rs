//! The data folder: capture folders by name, and nothing outside it.
//!
//! Every path the API takes is one name (a capture folder, a file in it), checked twice:
//! first its text (one component of safe characters, so `..`, `%2e%2e` once decoded, `/etc`
//! and `C:` never reach the file system), then, once joined, its canonical form must still be
//! inside the data folder (a symlink pointing out is refused as if it were not there).

use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Where the runs' output folders live inside the data folder (hidden from the captures).
const RUNS: &str = ".gallop-runs";
/// Where uploads are received before they are imported.
const UPLOADS: &str = ".gallop-uploads";

/// Checks that `name` is one safe path component: 1-64 of `A-Z a-z 0-9 . _ -`, not starting
/// with a dot.
pub fn check_component(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{name:?} is not a plain name (1-64 letters, digits, '.', '_' or '-', not starting \
             with '.')"
        ))
    }
}

/// The data folder of `gallop serve --data`.
#[derive(Debug, Clone)]
pub struct DataDir {
    root: PathBuf,
}

/// One capture folder as the list shows it.
#[derive(Debug, Clone, Serialize)]
pub struct CaptureEntry {
    /// The folder's name under the data folder.
    pub name: String,
    /// Frame size, px.
    pub width_px: u32,
    /// Frame size, px.
    pub height_px: u32,
    /// Frame rate, frames per second.
    pub fps: f64,
    /// Frames, when known.
    pub frames: Option<usize>,
    /// Length, seconds, when known.
    pub duration_s: Option<f64>,
    /// When the capture.json cannot be read: why (the capture is listed so the operator
    /// sees it, but cannot be opened).
    pub error: Option<String>,
}

impl DataDir {
    /// Opens the data folder (its canonical path is the fence every other path must stay in).
    pub fn open(root: &Path) -> anyhow::Result<Self> {
        let root = root
            .canonicalize()
            .with_context(|| format!("--data {}", root.display()))?;
        Ok(DataDir { root })
    }

    /// The data folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The folder the runs write into, created if needed.
    pub fn runs_dir(&self) -> anyhow::Result<PathBuf> {
        let p = self.root.join(RUNS);
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        Ok(p)
    }

    /// The folder uploads are received in, created if needed.
    pub fn uploads_dir(&self) -> anyhow::Result<PathBuf> {
        let p = self.root.join(UPLOADS);
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        Ok(p)
    }

    /// The capture folder `name`, if it is a plain name of an existing folder inside the data
    /// folder (after following links) holding a capture.json.
    pub fn capture(&self, name: &str) -> Result<PathBuf, String> {
        let p = self.inside(name)?;
        if !p.join("capture.json").is_file() {
            return Err(format!("no capture named {name:?}"));
        }
        Ok(p)
    }

    /// A file inside the capture folder `capture` (e.g. a calibration file), checked like it.
    pub fn capture_file(&self, capture: &Path, name: &str) -> Result<PathBuf, String> {
        check_component(name)?;
        let p = capture.join(name);
        let c = p
            .canonicalize()
            .map_err(|_| format!("no file {name:?} in the capture"))?;
        if !c.starts_with(&self.root) || !c.is_file() {
            return Err(format!("no file {name:?} in the capture"));
        }
        Ok(c)
    }

    /// A file directly in the data folder (a site profile), checked like a capture.
    pub fn data_file(&self, name: &str) -> Result<PathBuf, String> {
        let p = self.inside(name)?;
        if !p.is_file() {
            return Err(format!("no file {name:?} in the data folder"));
        }
        Ok(p)
    }

    /// Replaces the file names of a job's settings (a calibration file in the capture, a site
    /// profile in the data folder) with their checked full paths, for the engine.
    pub fn resolve_files(&self, job: &mut crate::Job, capture: &Path) -> Result<(), String> {
        let s = &mut job.settings;
        if let Some(name) = s.calibration.take() {
            let p = self
                .capture_file(capture, &name)
                .map_err(|m| format!("settings.calibration: {m}"))?;
            s.calibration = Some(p.display().to_string());
        }
        if let Some(name) = s.site_profile.take() {
            let p = self
                .data_file(&name)
                .map_err(|m| format!("settings.site_profile: {m}"))?;
            s.site_profile = Some(p.display().to_string());
        }
        Ok(())
    }

    /// Whether a new capture may be made under `name` (plain, and nothing there yet).
    pub fn new_capture(&self, name: &str) -> Result<PathBuf, String> {
        check_component(name)?;
        let p = self.root.join(name);
        if p.symlink_metadata().is_ok() {
            return Err(format!("a capture named {name:?} exists already"));
        }
        Ok(p)
    }

    fn inside(&self, name: &str) -> Result<PathBuf, String> {
        check_component(name)?;
        let missing = || format!("no capture named {name:?}");
        let c = self.root.join(name).canonicalize().map_err(|_| missing())?;
        if !c.starts_with(&self.root) || c == self.root {
            return Err(missing());
        }
        Ok(c)
    }

    /// Every capture folder directly under the data folder, by name.
    pub fn list(&self) -> Vec<CaptureEntry> {
        let Ok(rd) = std::fs::read_dir(&self.root) else {
            return Vec::new();
        };
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|n| check_component(n).is_ok())
            .collect();
        names.sort();
        names
            .into_iter()
            .filter_map(|n| {
                let dir = self.capture(&n).ok()?;
                Some(entry(n, &dir))
            })
            .collect()
    }
}

fn entry(name: String, dir: &Path) -> CaptureEntry {
    match gallop_capture::Capture::open(dir) {
        Ok(c) => {
            let frames = c.frame_count();
            CaptureEntry {
                name,
                width_px: c.meta.camera.width,
                height_px: c.meta.camera.height,
                fps: c.meta.fps,
                frames,
                duration_s: frames.map(|n| n as f64 / c.meta.fps),
                error: None,
            }
        }
        Err(e) => CaptureEntry {
            name,
            width_px: 0,
            height_px: 0,
            fps: 0.0,
            frames: None,
            duration_s: None,
            error: Some(e.to_string()),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_names_inside_the_folder_are_reachable() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("data");
        std::fs::create_dir_all(root.join("cap")).unwrap();
        std::fs::write(root.join("cap/capture.json"), "{}").unwrap();
        let outside = tmp.path().join("outside");
        std::fs::create_dir_all(&outside).unwrap();
        std::fs::write(outside.join("capture.json"), "{}").unwrap();
        #[cfg(unix)]
        std::os::unix::fs::symlink(&outside, root.join("link")).unwrap();
        let d = DataDir::open(&root).unwrap();
        assert!(d.capture("cap").is_ok());
        for bad in [
            "..",
            "../outside",
            "/etc",
            "%2e%2e",
            ".gallop-runs",
            "",
            "a/b",
            "link",
        ] {
            assert!(d.capture(bad).is_err(), "{bad} was let through");
        }
        let cap = d.capture("cap").unwrap();
        assert!(d.capture_file(&cap, "capture.json").is_ok());
        assert!(d.capture_file(&cap, "../cap/capture.json").is_err());
        assert!(d.new_capture("cap").is_err());
        assert!(d.new_capture("new-one").is_ok());
    }
}
