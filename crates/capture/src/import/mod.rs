//! `gallop import`: a real recording (any container and codec the ffmpeg tool reads) and its
//! sensor log or constant readings into a capture folder that `gallop measure` reads.
//!
//! The video is probed with `ffprobe` (frame rate, size, frame count, timestamps and the
//! container's `creation_time`); the sensor log is converted to `sensors.csv` from the site's
//! own columns and units ([`columns`]) and then read back through the same checks as every
//! capture's; the intrinsics come from an OpenCV calibration file or from the lens's focal
//! length and the pixel pitch. The capture is then opened as `measure` opens it, and its first
//! frame (and, on request, the frame a time range starts on) written as PNG for choosing taps.

pub mod columns;

use crate::frames::{probe_video, VideoProbe, FPS_TOLERANCE};
use crate::meta::{format_utc, parse_utc, FPS_RANGE};
use crate::sensors::{SensorRow, Sensors};
use crate::{names, num, Capture, CaptureError, CaptureMeta, FrameRange, Pixels};
use columns::ColumnMap;
use gallop_camera::{Distortion, Intrinsics};
use std::path::{Path, PathBuf};

/// Where the range and attitude come from.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorInput {
    /// A log file with its own columns and units.
    Log {
        /// The file.
        path: PathBuf,
        /// Its columns (boxed: four names and units beside a three-number variant).
        columns: Box<ColumnMap>,
        /// Seconds added to every time once relative to the video's start.
        offset_s: f64,
    },
    /// One reading for the whole recording (a fixed tripod, a range measured once).
    Constant {
        /// Laser range, metres.
        range_m: f64,
        /// Pitch, degrees.
        pitch_deg: f64,
        /// Yaw, degrees.
        yaw_deg: f64,
    },
}

/// Where the intrinsics come from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraInput {
    /// An OpenCV calibration file.
    Calibration(PathBuf),
    /// The lens's focal length and the sensor's pixel pitch (principal point at the centre,
    /// no distortion).
    Sensor {
        /// Focal length, millimetres.
        focal_mm: f64,
        /// Pixel pitch, micrometres.
        pixel_um: f64,
    },
}

/// Everything `import` is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportRequest {
    /// The recording.
    pub video: PathBuf,
    /// The sensors.
    pub sensors: SensorInput,
    /// The camera.
    pub camera: CameraInput,
    /// capture.json's span azimuth, degrees.
    pub span_azimuth_deg: Option<f64>,
    /// The recording's start, RFC 3339, when the container's `creation_time` is missing or
    /// wrong.
    pub start_utc: Option<String>,
    /// Symlink the video instead of copying it.
    pub link: bool,
    /// Also write the frame a range starting here would start on (seconds from frame 0).
    pub frame_at_s: Option<f64>,
}

/// A frame written as PNG for choosing taps.
#[derive(Debug, Clone, PartialEq)]
pub struct Still {
    /// The file's name in the capture folder (`frame0.png`, `frame250.png`).
    pub name: String,
    /// The frame's index.
    pub index: usize,
    /// Its time, seconds from frame 0.
    pub t_s: f64,
    /// Width and height, pixels.
    pub size_px: (u32, u32),
}

/// What an import wrote and found.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// capture.json as written.
    pub meta: CaptureMeta,
    /// The video's frames, when known.
    pub frames: Option<usize>,
    /// The last frame's time, seconds.
    pub duration_s: f64,
    /// The rows of sensors.csv.
    pub sensor_rows: usize,
    /// Where the start time came from (`--start-utc`, `creation_time`), when known.
    pub start_from: Option<&'static str>,
    /// The PNGs written for choosing taps.
    pub stills: Vec<Still>,
    /// What the user should know (assumed intrinsics, a log that does not cover the video).
    pub warnings: Vec<String>,
}

/// Names a video may not have inside a capture: the capture's own files.
const RESERVED: [&str; 5] = [
    names::META,
    names::SENSORS,
    names::TRUTH,
    "frame0.png",
    ".gallop-output",
];

/// Imports `req` into the (empty) folder `dir`.
pub fn import_into(dir: &Path, req: &ImportRequest) -> Result<Imported, CaptureError> {
    let video = &req.video;
    if !video.is_file() {
        return Err(CaptureError::invalid(video, None, "no such video file"));
    }
    let name = video
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !RESERVED.contains(&n.as_str()) && !n.starts_with("frame"))
        .ok_or_else(|| {
            CaptureError::invalid(
                video,
                None,
                "a capture's own files have this name: rename the video (e.g. recording.mp4)",
            )
        })?;
    let probe = probe_video(video)?;
    let mut warnings = Vec::new();
    let fps = nominal_fps(&probe).ok_or_else(|| {
        CaptureError::invalid(
            video,
            None,
            format!(
                "ffprobe gives no usable frame rate (r_frame_rate {}, avg_frame_rate {}, no timestamps)",
                probe.r_frame_rate, probe.avg_frame_rate
            ),
        )
    })?;
    let camera = intrinsics(&req.camera, &probe, &mut warnings)?;
    let (start_utc, start_from) = start_time(req, &probe, &mut warnings)?;
    let mut meta = CaptureMeta::new(fps, camera, req.span_azimuth_deg);
    meta.video = Some(name.clone());
    meta.start_utc = start_utc;
    meta.validate()
        .map_err(|m| CaptureError::invalid(video, None, format!("as a capture: {m}")))?;
    probe.check(video, &meta)?;
    let times = crate::frames::FrameFiles::Video {
        path: video.clone(),
        probe: probe.clone(),
    }
    .source_times_s(fps);
    let count = times.as_ref().map(Vec::len).or(probe.frame_count);
    let duration_s = match (&times, count) {
        (Some(t), _) => t.last().copied().unwrap_or(0.0),
        (None, Some(n)) => n.saturating_sub(1) as f64 / fps,
        (None, None) => 0.0,
    };
    let rows = sensor_rows(&req.sensors, meta.start_time(), duration_s)?;
    place_video(video, &dir.join(&name), req.link)?;
    meta.write(&dir.join(names::META))?;
    let sensors_path = dir.join(names::SENSORS);
    Sensors::write(&sensors_path, &rows)?;
    // Read back through the checks every capture gets, and the coverage measure will see.
    let sensors = Sensors::read(&sensors_path)?;
    warnings.extend(coverage_warning(&sensors, duration_s));
    warnings.extend(range_warning(&sensors));
    let capture = Capture::open(dir)?;
    let mut stills = vec![write_still(&capture, None)?];
    if let Some(a) = req.frame_at_s {
        let r = FrameRange::new(a, f64::INFINITY)
            .map_err(|m| CaptureError::invalid(video, None, format!("--frame-at-s: {m}")))?;
        stills.push(write_still(&capture, Some(r))?);
    }
    Ok(Imported {
        meta,
        frames: count,
        duration_s,
        sensor_rows: rows.len(),
        start_from,
        stills,
        warnings,
    })
}

/// The video's nominal rate: the timestamps' own rate (right for clips with dropped frames or
/// a jittered clock), snapped to the stream's stated rate when they agree (25, not 24.9998).
fn nominal_fps(probe: &VideoProbe) -> Option<f64> {
    let (lo, hi) = FPS_RANGE;
    let ok = |r: &f64| (lo..=hi).contains(r);
    let stated = probe.rates_fps();
    match probe.timestamp_rate_fps().filter(ok) {
        Some(ts) => Some(
            stated
                .into_iter()
                .find(|r| ((r - ts) / r).abs() <= FPS_TOLERANCE)
                .unwrap_or(ts),
        ),
        None => stated.into_iter().find(ok),
    }
}

/// The intrinsics from a calibration file (checked against the video's size), or from the
/// focal length and pixel pitch (with a warning of what is assumed).
fn intrinsics(
    input: &CameraInput,
    probe: &VideoProbe,
    warnings: &mut Vec<String>,
) -> Result<Intrinsics, CaptureError> {
    let (w, h) = (probe.width_px, probe.height_px);
    match input {
        CameraInput::Calibration(path) => {
            let cal = gallop_camera::calibration::read_opencv(path)
                .map_err(|e| CaptureError::invalid(path, None, e.to_string()))?;
            let mut k = cal.intrinsics;
            if cal.has_image_size && (k.width, k.height) != (w, h) {
                return Err(CaptureError::invalid(
                    path,
                    None,
                    format!(
                        "calibrated for {}x{} images but the video is {w}x{h}",
                        k.width, k.height
                    ),
                ));
            }
            k.width = w;
            k.height = h;
            k.validate()
                .map_err(|e| CaptureError::invalid(path, None, e.to_string()))?;
            Ok(k)
        }
        CameraInput::Sensor { focal_mm, pixel_um } => {
            for (what, v) in [("--focal-mm", focal_mm), ("--pixel-um", pixel_um)] {
                if !(v.is_finite() && *v > 0.0) {
                    return Err(CaptureError::invalid(
                        &probe_path_hint(),
                        None,
                        format!("{what} = {} must be a number > 0", num(*v)),
                    ));
                }
            }
            warnings.push(format!(
                "camera from focal length {focal_mm} mm and pixel pitch {pixel_um} um: principal point assumed at the image centre and no lens distortion (a calibration, --calibration FILE, removes both assumptions)"
            ));
            Ok(Intrinsics::from_sensor(
                w,
                h,
                *focal_mm,
                pixel_um * 1e-3,
                Distortion::default(),
            ))
        }
    }
}

/// The "file" a command-line value's error names.
fn probe_path_hint() -> PathBuf {
    PathBuf::from("command line")
}

/// The recording's start: `--start-utc`, else the container's `creation_time` (an
/// unreadable one is a warning, not an error: it is only needed for absolute sensor times).
fn start_time(
    req: &ImportRequest,
    probe: &VideoProbe,
    warnings: &mut Vec<String>,
) -> Result<(Option<String>, Option<&'static str>), CaptureError> {
    if let Some(s) = &req.start_utc {
        let t = parse_utc(s).map_err(|e| {
            CaptureError::invalid(&probe_path_hint(), None, format!("--start-utc {s}: {e}"))
        })?;
        return Ok((Some(format_utc(t)), Some("--start-utc")));
    }
    match &probe.creation_time {
        Some(c) => match parse_utc(c) {
            Ok(t) => Ok((Some(format_utc(t)), Some("the container's creation_time"))),
            Err(e) => {
                warnings.push(format!(
                    "{}: creation_time `{c}` is not usable ({e}); the start time is unknown",
                    req.video.display()
                ));
                Ok((None, None))
            }
        },
        None => Ok((None, None)),
    }
}

/// The rows of sensors.csv: the converted log, or the constant readings at the first and the
/// last frame.
fn sensor_rows(
    input: &SensorInput,
    start: Option<time::OffsetDateTime>,
    duration_s: f64,
) -> Result<Vec<SensorRow>, CaptureError> {
    match input {
        SensorInput::Log {
            path,
            columns,
            offset_s,
        } => {
            let text = crate::read_text(path)?;
            Ok(columns::convert_log(path, &text, columns, start, *offset_s)?.rows)
        }
        SensorInput::Constant {
            range_m,
            pitch_deg,
            yaw_deg,
        } => {
            let row = |t_s| SensorRow {
                t_s,
                range_m: Some(*range_m),
                pitch_deg: Some(*pitch_deg),
                yaw_deg: Some(*yaw_deg),
            };
            let mut rows = vec![row(0.0)];
            if duration_s > 0.0 {
                rows.push(row(duration_s));
            }
            Ok(rows)
        }
    }
}

/// The warning when the log does not cover the video: measure measures over the covered
/// frames only (gallop_signal's sensor cover), which it says again then.
fn coverage_warning(s: &Sensors, duration_s: f64) -> Option<String> {
    let mut parts = Vec::new();
    for (name, track) in [
        ("range_m", &s.range_m),
        ("pitch_deg", &s.pitch_deg),
        ("yaw_deg", &s.yaw_deg),
    ] {
        let slack = Sensors::max_gap_s(track) / 2.0;
        let (a, b) = (track.t_s[0], track.t_s[track.t_s.len() - 1]);
        if a > slack || b < duration_s - slack {
            parts.push(format!("{name} {a:.2}-{b:.2} s"));
        }
    }
    (!parts.is_empty()).then(|| {
        format!(
            "the sensor log does not cover the 0.00-{duration_s:.2} s video ({}): measure will measure over the frames the gimbal readings cover only; frames outside the log cannot be mapped to metres (check --sensor-offset-s or the start time)",
            parts.join(", ")
        )
    })
}

/// A laser range that is no distance to a power line is most likely a unit mix-up; measure's
/// own checks (the conductors against the vanishing point) catch it again.
fn range_warning(s: &Sensors) -> Option<String> {
    let mut v = s.range_m.value.clone();
    v.sort_by(f64::total_cmp);
    let median = v[v.len() / 2];
    (!(2.0..=5000.0).contains(&median)).then(|| {
        format!(
            "the laser range's median is {} m, no distance to a power line: is the range column's unit right (e.g. --columns range=NAME:mm)?",
            num(median)
        )
    })
}

/// Copies the video into the capture, or links it (to its absolute path, so the link
/// survives the output folder being renamed into place).
fn place_video(from: &Path, to: &Path, link: bool) -> Result<(), CaptureError> {
    if link {
        let abs = from.canonicalize().map_err(|e| CaptureError::io(from, e))?;
        #[cfg(unix)]
        return std::os::unix::fs::symlink(&abs, to).map_err(|e| CaptureError::io(to, e));
        #[cfg(not(unix))]
        return Err(CaptureError::invalid(
            to,
            None,
            format!(
                "--link needs a Unix file system here; copy {} instead",
                abs.display()
            ),
        ));
    }
    std::fs::copy(from, to)
        .map(|_| ())
        .map_err(|e| CaptureError::io(to, e))
}

/// Writes the first frame of the capture (or of a range) as PNG, as measure decodes it.
fn write_still(capture: &Capture, range: Option<FrameRange>) -> Result<Still, CaptureError> {
    let c = match range {
        Some(r) => capture.clone().range(r)?,
        None => capture.clone(),
    };
    let frame = c.frames()?.next().ok_or_else(|| {
        CaptureError::invalid(&capture.dir, None, "the video decodes to no frame")
    })??;
    let name = format!("frame{}.png", frame.index);
    let path = capture.dir.join(&name);
    let saved = match frame.pixels() {
        Pixels::Gray8(i) => i.save(&path),
        Pixels::Gray16(i) => i.save(&path),
        Pixels::Rgb8(i) => i.save(&path),
        Pixels::Rgb16(i) => i.save(&path),
    };
    saved
        .map_err(|e| CaptureError::invalid(&path, None, format!("cannot write the frame: {e}")))?;
    Ok(Still {
        name,
        index: frame.index,
        t_s: frame.t_s,
        size_px: frame.pixels().dimensions(),
    })
}
