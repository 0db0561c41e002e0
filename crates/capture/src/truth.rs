//! `truth.json`: the simulator's exact answers for one capture (never needed by `measure`).
//!
//! Every quantity that `measure` is scored against is defined here, once:
//!
//! - **dz(x, t)**: the VERTICAL displacement of a conductor's centreline at span station `x`
//!   (metres from tower A along the span) and time `t`, from its static catenary.
//! - **visible stations**: the stations whose *rest* (static catenary) centreline point
//!   projects inside the image of the unshaken camera
//!   ([`ConductorTruth::visible_x_m`], one interval per conductor).
//! - **clip times**: the frame times `t_k = k / fps`, `k = 0 .. frame_count`.
//! - [`ConductorTruth::amplitude_m`] = max over visible stations x of
//!   `[max_k dz(x, t_k) - min_k dz(x, t_k)]`: the full (peak-to-trough) galloping amplitude
//!   at the most-moving visible point, [`ConductorTruth::amplitude_station_x_m`].
//! - [`ConductorTruth::frequency_hz`]: the dominant frequency of dz at that station (the
//!   frequency of the modal component with the largest vertical amplitude there, averaged
//!   over the clip when the frequency drifts); `frequency_start_hz` / `frequency_end_hz` are
//!   its instantaneous values at the first and last frame.
//! - [`SpacingTruth::min_spacing_m`]: for each pair of adjacent *phase* conductors in the
//!   scene's order (ground wires are skipped), the minimum over clip times and over the
//!   stations visible for both, of the 3D distance between the two centrelines at the same
//!   station x; with the time and station where it happens.
//! - [`FrameTruth::centrelines`]: per frame and conductor, the centreline as imaged (distorted
//!   pixel coordinates, true camera pose including tripod shake), at the stations whose point
//!   falls inside the image that frame, ordered by station x.
//!
//! Pixel coordinates use the capture's convention (integer = pixel centre).

use crate::CaptureError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag every `truth.json` carries.
pub const TRUTH_FORMAT_TAG: &str = "gallop-truth/1";

/// The content of `truth.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    /// Always [`TRUTH_FORMAT_TAG`].
    pub format: String,
    /// The random seed the capture was made with.
    pub seed: u64,
    /// Every scene parameter, exactly as the simulator used it (its `Scene`, serialised); a
    /// scene file that reproduces the capture with `gallop simulate --scene`.
    pub scene: serde_json::Value,
    /// Frame rate, frames per second.
    pub fps: f64,
    /// Number of frames in the clip.
    pub frame_count: usize,
    /// Where the camera really is (before tripod shake) and where it looks.
    pub camera: CameraTruth,
    /// What the laser rangefinder is aimed at.
    pub laser_target: LaserTarget,
    /// One entry per conductor, in the scene's order (conductor id = index).
    pub conductors: Vec<ConductorTruth>,
    /// One entry per adjacent pair of phase conductors.
    pub spacings: Vec<SpacingTruth>,
    /// Occluders that hide part of a conductor for a while.
    #[serde(default)]
    pub occlusions: Vec<OcclusionTruth>,
    /// Per frame, the projected centreline of every conductor.
    pub frames: Vec<FrameTruth>,
}

/// The true camera placement (the gimbal's pose, without tripod shake).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraTruth {
    /// Camera centre in world metres `[x, y, z]`.
    pub position_m: [f64; 3],
    /// World azimuth of the optical axis, degrees clockwise from +y (90 = along the span).
    pub azimuth_deg: f64,
    /// Elevation of the optical axis above horizontal, degrees.
    pub pitch_deg: f64,
    /// Roll about the optical axis, degrees.
    pub roll_deg: f64,
    /// Horizontal distance from the camera to the laser target point, metres.
    pub ground_distance_m: f64,
    /// Along-span (x) offset of the camera from the laser target station, metres.
    pub side_offset_m: f64,
    /// The gimbal's true yaw (in its own frame) without bias or noise, degrees.
    pub gimbal_yaw_deg: f64,
    /// Span azimuth in the gimbal's frame, degrees (also in `capture.json` when revealed).
    pub span_azimuth_deg: f64,
}

/// The laser rangefinder's aim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserTarget {
    /// Conductor id (index) the laser is aimed at.
    pub conductor: usize,
    /// Span station of the aimed point, metres from tower A.
    pub station_x_m: f64,
    /// The aimed point at rest (static catenary), world metres `[x, y, z]`.
    pub point_m: [f64; 3],
    /// True distance from the camera centre to that point, metres (the noise-free range).
    pub range_m: f64,
}

/// The exact answers for one conductor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConductorTruth {
    /// Conductor id = index in the scene (mask value = id + 1).
    pub id: usize,
    /// The scene's label for it (e.g. "A", "B", "C", "ground").
    pub label: String,
    /// `true` for a ground (shield) wire, which is not a phase.
    pub ground_wire: bool,
    /// Full peak-to-trough vertical galloping amplitude at the most-moving visible station,
    /// metres (see the module doc).
    pub amplitude_m: f64,
    /// The station of [`Self::amplitude_m`], metres from tower A.
    pub amplitude_station_x_m: f64,
    /// Where that station's rest point is imaged on frame 0, `[u_px, v_px]`.
    pub amplitude_px_frame0: [f64; 2],
    /// Dominant frequency of dz at the amplitude station, Hz (clip average when drifting).
    pub frequency_hz: f64,
    /// Instantaneous dominant frequency at the first frame, Hz.
    pub frequency_start_hz: f64,
    /// Instantaneous dominant frequency at the last frame, Hz.
    pub frequency_end_hz: f64,
    /// Visible stations `[x_min, x_max]`, metres (rest centreline inside the image).
    pub visible_x_m: [f64; 2],
    /// Outer diameter including ice, metres.
    pub diameter_m: f64,
    /// Static sag (largest vertical distance between chord and catenary), metres.
    pub sag_m: f64,
    /// Largest relative change of the displacement shape within half a galloping cycle, 0..1:
    /// max over t of the residual of the best scaled copy of dz(., t) fitted to
    /// dz(., t + T/2), relative to the norm of dz(., t + T/2). 0 for a single standing mode.
    pub shape_change_half_cycle: f64,
}

/// The minimum distance between two adjacent phase conductors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpacingTruth {
    /// First conductor id.
    pub a: usize,
    /// Second conductor id.
    pub b: usize,
    /// Minimum 3D distance between the centrelines at the same station, metres.
    pub min_spacing_m: f64,
    /// Clip time of the minimum, seconds.
    pub time_s: f64,
    /// Frame index of the minimum.
    pub frame: usize,
    /// Station of the minimum, metres from tower A.
    pub station_x_m: f64,
    /// Distance at rest (static catenaries) at that station, metres.
    pub static_spacing_m: f64,
}

/// An occluder hiding part of a conductor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionTruth {
    /// The conductor id it hides.
    pub conductor: usize,
    /// Fraction of the conductor's imaged length it covers while fully in place, 0..1.
    pub fraction: f64,
    /// First time it covers the conductor, seconds.
    pub start_s: f64,
    /// Last time it covers the conductor, seconds.
    pub end_s: f64,
    /// Image columns it covers, `[u_min, u_max]` pixels.
    pub u_px: [f64; 2],
}

/// The projected centrelines on one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameTruth {
    /// Frame index.
    pub index: usize,
    /// Frame time, seconds.
    pub t_s: f64,
    /// One centreline per conductor, by conductor id.
    pub centrelines: Vec<ProjectedCentreline>,
}

/// One conductor's centreline as imaged on one frame (only the part inside the image).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProjectedCentreline {
    /// Span stations of the points, metres from tower A, increasing.
    pub x_m: Vec<f64>,
    /// Distorted pixel coordinates `[u_px, v_px]` of the centreline at those stations.
    pub points_px: Vec<[f64; 2]>,
}

impl Truth {
    /// Reads and checks `truth.json`.
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let text = std::fs::read_to_string(path).map_err(|e| CaptureError::io(path, e))?;
        Self::parse(&text).map_err(|(line, msg)| CaptureError::invalid(path, line, msg))
    }

    /// Parses and checks the text of `truth.json`; the error carries the 1-based line where
    /// the JSON is broken or a value is wrong.
    pub fn parse(text: &str) -> Result<Self, (Option<usize>, String)> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| (Some(e.line()), e.to_string()))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(TRUTH_FORMAT_TAG) => {}
            Some(other) => {
                return Err((
                    None,
                    format!("format is \"{other}\"; this gallop reads \"{TRUTH_FORMAT_TAG}\""),
                ))
            }
            None => {
                return Err((
                    None,
                    format!(
                        "no \"format\": \"{TRUTH_FORMAT_TAG}\" field; is this a gallop truth file?"
                    ),
                ))
            }
        }
        // Re-parse from text (not from the Value) so serde's error carries the line.
        let truth: Truth =
            serde_json::from_str(text).map_err(|e| (Some(e.line()), e.to_string()))?;
        truth.validate().map_err(|m| (None, m))?;
        Ok(truth)
    }

    /// Checks what serde cannot: ids and counts agree, every number is finite.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: String, v: f64| -> Result<(), String> {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} = {v} must be finite"))
            }
        };
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(format!("fps = {} must be a number > 0", self.fps));
        }
        let n = self.conductors.len();
        if n == 0 {
            return Err("conductors is empty".into());
        }
        for (i, c) in self.conductors.iter().enumerate() {
            if c.id != i {
                return Err(format!(
                    "conductors[{i}].id = {} must equal its index",
                    c.id
                ));
            }
            for (name, v) in [
                ("amplitude_m", c.amplitude_m),
                ("amplitude_station_x_m", c.amplitude_station_x_m),
                ("frequency_hz", c.frequency_hz),
                ("frequency_start_hz", c.frequency_start_hz),
                ("frequency_end_hz", c.frequency_end_hz),
                ("diameter_m", c.diameter_m),
                ("sag_m", c.sag_m),
                ("shape_change_half_cycle", c.shape_change_half_cycle),
            ] {
                finite(format!("conductors[{i}].{name}"), v)?;
            }
        }
        if self.laser_target.conductor >= n {
            return Err(format!(
                "laser_target.conductor = {} but there are {n} conductors",
                self.laser_target.conductor
            ));
        }
        for (k, s) in self.spacings.iter().enumerate() {
            if s.a >= n || s.b >= n {
                return Err(format!(
                    "spacings[{k}] names conductors {} and {} but there are {n}",
                    s.a, s.b
                ));
            }
            finite(format!("spacings[{k}].min_spacing_m"), s.min_spacing_m)?;
        }
        if self.frames.len() != self.frame_count {
            return Err(format!(
                "frames holds {} entries but frame_count = {}",
                self.frames.len(),
                self.frame_count
            ));
        }
        for (k, f) in self.frames.iter().enumerate() {
            if f.index != k {
                return Err(format!(
                    "frames[{k}].index = {} must equal its position",
                    f.index
                ));
            }
            if f.centrelines.len() != n {
                return Err(format!(
                    "frames[{k}] has {} centrelines for {n} conductors",
                    f.centrelines.len()
                ));
            }
            for (c, line) in f.centrelines.iter().enumerate() {
                if line.x_m.len() != line.points_px.len() {
                    return Err(format!(
                        "frames[{k}].centrelines[{c}]: {} stations but {} points",
                        line.x_m.len(),
                        line.points_px.len()
                    ));
                }
                if line.x_m.windows(2).any(|w| w[1] <= w[0]) {
                    return Err(format!("frames[{k}].centrelines[{c}].x_m must increase"));
                }
                if line
                    .points_px
                    .iter()
                    .flatten()
                    .chain(line.x_m.iter())
                    .any(|v| !v.is_finite())
                {
                    return Err(format!(
                        "frames[{k}].centrelines[{c}] holds a non-finite number"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Writes `truth.json` (compact: the per-frame centrelines make it large).
    pub fn write(&self, path: &Path) -> Result<(), CaptureError> {
        let text = serde_json::to_string(self).map_err(|e| {
            CaptureError::invalid(path, None, format!("cannot serialise the truth: {e}"))
        })?;
        std::fs::write(path, text + "\n").map_err(|e| CaptureError::io(path, e))
    }

    /// The truth of one conductor by id.
    pub fn conductor(&self, id: usize) -> Option<&ConductorTruth> {
        self.conductors.get(id)
    }

    /// The spacing truth of the pair `(a, b)` in either order.
    pub fn spacing(&self, a: usize, b: usize) -> Option<&SpacingTruth> {
        self.spacings
            .iter()
            .find(|s| (s.a, s.b) == (a, b) || (s.a, s.b) == (b, a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Truth {
        Truth {
            format: TRUTH_FORMAT_TAG.into(),
            seed: 7,
            scene: serde_json::json!({"name": "test"}),
            fps: 25.0,
            frame_count: 2,
            camera: CameraTruth {
                position_m: [150.0, -80.0, 1.5],
                azimuth_deg: 0.0,
                pitch_deg: 15.0,
                roll_deg: 0.0,
                ground_distance_m: 80.0,
                side_offset_m: 0.0,
                gimbal_yaw_deg: 10.0,
                span_azimuth_deg: 100.0,
            },
            laser_target: LaserTarget {
                conductor: 0,
                station_x_m: 150.0,
                point_m: [150.0, 0.0, 22.9],
                range_m: 82.8,
            },
            conductors: vec![
                ConductorTruth {
                    id: 0,
                    label: "A".into(),
                    ground_wire: false,
                    amplitude_m: 2.0,
                    amplitude_station_x_m: 150.0,
                    amplitude_px_frame0: [639.5, 359.5],
                    frequency_hz: 0.5,
                    frequency_start_hz: 0.5,
                    frequency_end_hz: 0.5,
                    visible_x_m: [100.0, 200.0],
                    diameter_m: 0.03,
                    sag_m: 8.0,
                    shape_change_half_cycle: 0.0,
                };
                2
            ],
            spacings: vec![SpacingTruth {
                a: 0,
                b: 1,
                min_spacing_m: 4.0,
                time_s: 0.04,
                frame: 1,
                station_x_m: 150.0,
                static_spacing_m: 5.0,
            }],
            occlusions: vec![],
            frames: (0..2)
                .map(|k| FrameTruth {
                    index: k,
                    t_s: k as f64 / 25.0,
                    centrelines: vec![
                        ProjectedCentreline {
                            x_m: vec![100.0, 150.0],
                            points_px: vec![[0.0, 300.0], [639.5, 359.5]],
                        };
                        2
                    ],
                })
                .collect(),
        }
    }

    fn fix_ids(mut t: Truth) -> Truth {
        t.conductors[1].id = 1;
        t
    }

    #[test]
    fn round_trip() {
        let t = fix_ids(sample());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("truth.json");
        t.write(&p).unwrap();
        let back = Truth::read(&p).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.spacing(1, 0).unwrap().min_spacing_m, 4.0);
        assert_eq!(back.conductor(1).unwrap().id, 1);
    }

    #[test]
    fn bad_files_are_named() {
        // Ids must match positions.
        let msg = sample().validate().unwrap_err();
        assert!(msg.contains("conductors[1].id"), "{msg}");

        let good = serde_json::to_string_pretty(&fix_ids(sample())).unwrap();
        let (_, msg) = Truth::parse(&good.replace(TRUTH_FORMAT_TAG, "gallop-truth/0")).unwrap_err();
        assert!(msg.contains("gallop-truth/0"), "{msg}");

        let (line, msg) = Truth::parse(&good.replace("\"fps\"", "\"fpz\"")).unwrap_err();
        assert!(msg.contains("fpz") || msg.contains("fps"), "{msg}");
        assert!(line.is_some());

        let mut t = fix_ids(sample());
        t.frames.pop();
        assert!(t.validate().unwrap_err().contains("frame_count"));

        let mut t = fix_ids(sample());
        t.frames[1].centrelines[0].x_m = vec![150.0, 100.0];
        assert!(t.validate().unwrap_err().contains("x_m must increase"));

        let mut t = fix_ids(sample());
        t.conductors[0].amplitude_m = f64::NAN;
        assert!(t
            .validate()
            .unwrap_err()
            .contains("conductors[0].amplitude_m"));

        let mut t = fix_ids(sample());
        t.spacings[0].b = 5;
        assert!(t.validate().unwrap_err().contains("spacings[0]"));

        let e = Truth::read(Path::new("/nonexistent/truth.json")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/truth.json"));
    }
}
