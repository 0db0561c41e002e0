//! The scene description: every parameter of a simulated capture, and the seed.
//!
//! A [`Scene`] is plain data (serde). It is written into `truth.json` verbatim, read back by
//! `gallop simulate --scene FILE.json`, and edited with dotted `key=value` overrides
//! ([`Scene::with_overrides`]), e.g. `camera.elevation_deg=45` or `conductors.1.sag_m=9`.
//! Every struct fills missing fields from its `Default`, so a scene file may be partial; it
//! is merged onto a preset (or the default scene) with [`merge_json`].
//!
//! Checking happens in [`Scene::validate`] (static checks of single values) and in
//! `Simulation::new` (checks that need the geometry: camera inside the span, conductor out of
//! view, conductor below ground); both name the parameter at fault by its dotted path.
//!
//! The parts of a scene are grouped by what they describe: the line and its motion
//! ([`SpanSpec`], [`ConductorSpec`], [`GallopSpec`], [`ModeSpec`]) and the recording
//! ([`CameraSpec`], [`TargetSpec`], [`SensorSpec`], [`ShakeSpec`], [`LookSpec`],
//! [`WeatherSpec`], [`ClutterSpec`], [`OccluderSpec`], [`RecordingSpec`]).

mod line;
mod overrides;
mod recording;
mod validate;

#[cfg(test)]
mod tests;

pub use line::{ConductorSpec, FittingKind, FittingSpec, GallopSpec, ModeSpec, SpanSpec};
pub use overrides::merge_json;
pub use recording::{
    exposure_factors_at, CameraSpec, ClutterSpec, ExposureChange, FarLineSpec, FocusSpec,
    GimbalDriftSpec, GlareSpec, LookSpec, OccluderSpec, RainSpec, RecordingSpec, SensorSpec,
    ShakeSpec, TargetSpec, VideoCodec, WeatherSpec,
};

use crate::SimError;
use overrides::apply_override;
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
    /// How the frames are stored (PNG or compressed video) and the recorder's timing faults.
    pub recording: RecordingSpec,
}

/// Parameter groups added after the first scenes (issue 13's camera and weather effects): left
/// out of [`Scene::to_value`] while they hold their default, off, value.
pub const OFF_BY_DEFAULT: &[&str] = &[
    "camera.readout_ms",
    "camera.focus",
    "camera.drift",
    "look.glare",
    "look.exposure_changes",
    "weather.rain",
];

/// A JSON pointer (`/camera/focus`) for a dotted path.
fn pointer(dotted: &str) -> String {
    format!("/{}", dotted.replace('.', "/"))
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
            recording: RecordingSpec::default(),
        }
    }
}

impl Scene {
    /// The scene as a JSON tree (what truth.json's `scene` holds). The groups of
    /// [`OFF_BY_DEFAULT`] are left out while they are off, so the scenes made before they
    /// existed write the same truth.json byte for byte.
    pub fn to_value(&self) -> serde_json::Value {
        let mut tree = self.to_full_value();
        let defaults = Scene::default().to_full_value();
        for path in OFF_BY_DEFAULT {
            let (parent, key) = path.rsplit_once('.').expect("dotted");
            let off = defaults.pointer(&pointer(parent)).and_then(|p| p.get(key));
            if let Some(serde_json::Value::Object(map)) = tree.pointer_mut(&pointer(parent)) {
                if map.get(key) == off {
                    map.remove(key);
                }
            }
        }
        tree
    }

    /// The scene as a JSON tree with every parameter, off or not (what `--set` edits).
    pub fn to_full_value(&self) -> serde_json::Value {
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
        let mut tree = self.to_full_value();
        for item in overrides {
            apply_override(&mut tree, item)?;
        }
        Scene::from_value(tree, "scene after overrides")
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
            let text = std::fs::read_to_string(path).map_err(|cause| SimError::Io {
                path: path.to_path_buf(),
                cause,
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
