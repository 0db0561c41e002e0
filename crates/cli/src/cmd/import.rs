//! `gallop import`: a real recording and its sensor log into a capture folder (the work is
//! in `gallop_capture::import`; this parses the arguments, applies the site profile and
//! prints what to do next).

use super::out_dir::{OutDir, Replace, Request};
use anyhow::bail;
use gallop_capture::import::columns::ColumnMap;
use gallop_capture::import::{import_into, CameraInput, ImportRequest, Imported, SensorInput};
use gallop_capture::site::SiteProfile;
use std::path::{Path, PathBuf};

/// Arguments of `gallop import`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Sensor log: a CSV with a header (comma, semicolon or tab separated); \
--columns names its columns and units, e.g. --columns t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg \
(units: t s|ms, range m|cm|mm, angles deg|rad; a key left out is gallop's own t_s, range_m, \
pitch_deg, yaw_deg). Times are seconds from the recording's start, or absolute (RFC 3339 or Unix \
time), aligned with the video's start time (its creation_time, or --start-utc); \
--sensor-offset-s is added to every time after that."
)]
pub struct Args {
    /// The recording (any container and codec the ffmpeg tool reads: mp4, mov, mkv, avi, ts;
    /// H.264, H.265, MJPEG, ...).
    #[arg(long, value_name = "FILE")]
    pub video: PathBuf,
    /// The sensor log (laser range, gimbal pitch and yaw over time).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["range_m", "pitch_deg", "yaw_deg"])]
    pub sensors: Option<PathBuf>,
    /// The log's columns and units (see below; default gallop's own t_s,range_m,pitch_deg,yaw_deg).
    #[arg(long, value_name = "SPEC", requires = "sensors")]
    pub columns: Option<String>,
    /// Seconds added to every sensor time (a known skew between the logger's and the camera's
    /// clocks).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub sensor_offset_s: Option<f64>,
    /// A constant laser range instead of a log, metres (with --pitch-deg and --yaw-deg).
    #[arg(long, requires_all = ["pitch_deg", "yaw_deg"])]
    pub range_m: Option<f64>,
    /// A constant gimbal pitch, degrees above horizontal (with --range-m and --yaw-deg).
    #[arg(long, requires_all = ["range_m", "yaw_deg"], allow_hyphen_values = true)]
    pub pitch_deg: Option<f64>,
    /// A constant gimbal yaw, degrees (with --range-m and --pitch-deg).
    #[arg(long, requires_all = ["range_m", "pitch_deg"], allow_hyphen_values = true)]
    pub yaw_deg: Option<f64>,
    /// OpenCV calibration file (YAML/XML with camera_matrix, distortion_coefficients).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["focal_mm", "pixel_um"])]
    pub calibration: Option<PathBuf>,
    /// The lens's focal length, millimetres (with --pixel-um; from the camera's data sheet).
    #[arg(long, requires = "pixel_um")]
    pub focal_mm: Option<f64>,
    /// The sensor's pixel pitch, micrometres (with --focal-mm; from the camera's data sheet).
    #[arg(long, requires = "focal_mm")]
    pub pixel_um: Option<f64>,
    /// Span direction (tower A -> tower B) in the gimbal's yaw frame, degrees.
    #[arg(long, allow_hyphen_values = true)]
    pub span_azimuth_deg: Option<f64>,
    /// The recording's start, RFC 3339 (e.g. 2026-01-12T08:30:00Z), when the container's
    /// creation_time is missing or wrong.
    #[arg(long, value_name = "TIME")]
    pub start_utc: Option<String>,
    /// The capture folder to write (default: VIDEO's name with `-capture`, here).
    #[arg(long, value_name = "CAPTURE")]
    pub out: Option<PathBuf>,
    /// Replace an earlier gallop folder in --out (only one gallop wrote).
    #[arg(long)]
    pub force: bool,
    /// Symlink the video into the capture instead of copying it.
    #[arg(long)]
    pub link: bool,
    /// Also write the frame a `measure --from-s A` range starts on (frameN.png), to tap on.
    #[arg(long, value_name = "A")]
    pub frame_at_s: Option<f64>,
    /// The site profile (camera, span azimuth, the sensor log's columns); a flag given here
    /// wins over it.
    #[arg(long, value_name = "FILE")]
    pub site_profile: Option<PathBuf>,
}

/// What to do without intrinsics.
const NEED_CAMERA: &str = "no camera intrinsics: give --calibration FILE (an OpenCV calibration) or --focal-mm F --pixel-um P (the lens's focal length and the sensor's pixel pitch, from the camera's data sheet; e.g. --focal-mm 12 --pixel-um 5.86), or put them in the site profile's [camera]";

/// The request, from the flags and, where they say nothing, the site profile.
fn request(args: &Args, site: Option<&SiteProfile>) -> anyhow::Result<ImportRequest> {
    let cam = site.map(|s| &s.camera);
    let camera = match (&args.calibration, args.focal_mm, args.pixel_um) {
        (Some(c), _, _) => CameraInput::Calibration(c.clone()),
        (None, Some(focal_mm), Some(pixel_um)) => CameraInput::Sensor { focal_mm, pixel_um },
        _ => match (site.and_then(SiteProfile::calibration_path), cam) {
            (Some(c), _) => CameraInput::Calibration(c),
            (None, Some(c)) if c.focal_mm.is_some() && c.pixel_um.is_some() => {
                CameraInput::Sensor {
                    focal_mm: c.focal_mm.unwrap_or_default(),
                    pixel_um: c.pixel_um.unwrap_or_default(),
                }
            }
            _ => bail!(NEED_CAMERA),
        },
    };
    let profile_sensors = site.map(|s| &s.sensors);
    let offset_s = args
        .sensor_offset_s
        .or(profile_sensors.and_then(|s| s.offset_s))
        .unwrap_or(0.0);
    if !offset_s.is_finite() {
        bail!("--sensor-offset-s {offset_s} must be a finite number of seconds");
    }
    let sensors = match (&args.sensors, args.range_m, args.pitch_deg, args.yaw_deg) {
        (Some(path), ..) => {
            let spec = args
                .columns
                .clone()
                .or(profile_sensors.and_then(|s| s.columns.clone()));
            let columns = match &spec {
                Some(s) => ColumnMap::parse(s).map_err(|m| {
                    let from = if args.columns.is_some() {
                        "--columns".to_string()
                    } else {
                        format!("{}: sensors.columns", site.map(|s| s.path.display().to_string()).unwrap_or_default())
                    };
                    anyhow::anyhow!("{from} {s}: {m}")
                })?,
                None => ColumnMap::default(),
            };
            SensorInput::Log {
                path: path.clone(),
                columns: Box::new(columns),
                offset_s,
            }
        }
        (None, Some(range_m), Some(pitch_deg), Some(yaw_deg)) => {
            if !(range_m.is_finite() && range_m > 0.0) {
                bail!("--range-m {range_m} must be a distance > 0 metres");
            }
            if !(pitch_deg.is_finite() && pitch_deg.abs() <= 90.0 && yaw_deg.is_finite()) {
                bail!("--pitch-deg {pitch_deg} --yaw-deg {yaw_deg}: the pitch must be -90..90 degrees and the yaw finite");
            }
            SensorInput::Constant {
                range_m,
                pitch_deg,
                yaw_deg,
            }
        }
        _ => bail!(
            "no sensors: give --sensors FILE (the laser range and gimbal angles over time) or a constant reading with --range-m R --pitch-deg P --yaw-deg Y"
        ),
    };
    Ok(ImportRequest {
        video: args.video.clone(),
        sensors,
        camera,
        span_azimuth_deg: args
            .span_azimuth_deg
            .or(site.and_then(|s| s.span_azimuth_deg)),
        start_utc: args.start_utc.clone(),
        link: args.link,
        frame_at_s: args.frame_at_s,
    })
}

/// The default capture folder: the video's name with `-capture`, in the current folder.
fn default_out(video: &Path) -> PathBuf {
    let stem = video
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    PathBuf::from(format!("{stem}-capture"))
}

/// Imports as `gallop import` does, into a temporary folder renamed into place at the end
/// (nothing half-written is left at `--out`); returns the folder and what was imported.
pub fn import_to_dir(args: &Args) -> anyhow::Result<(PathBuf, Imported)> {
    let site = super::site::load(args.site_profile.as_deref())?;
    let req = request(args, site.as_ref())?;
    let out_path = args.out.clone().unwrap_or_else(|| default_out(&args.video));
    let out = OutDir::create(&Request {
        option: "--out",
        path: &out_path,
        kind: "import",
        replace: Replace::force(args.force),
        keep_clear_of: vec![("the video", &args.video)],
    })?;
    let imported = import_into(out.path(), &req)?;
    Ok((out.commit()?, imported))
}

/// Runs `gallop import`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (dir, imported) = import_to_dir(&args)?;
    let m = &imported.meta;
    outln!(
        "wrote {}: {} frames at {} fps, {}x{}, {:.2} s{}; {} sensor row(s)",
        dir.display(),
        imported
            .frames
            .map_or("an unknown number of".to_string(), |n| n.to_string()),
        m.fps,
        m.camera.width,
        m.camera.height,
        imported.duration_s,
        match (&m.start_utc, imported.start_from) {
            (Some(t), Some(from)) => format!(", started {t} (from {from})"),
            _ => ", start time unknown".to_string(),
        },
        imported.sensor_rows
    );
    for w in &imported.warnings {
        errln!("warning: {w}");
    }
    for s in &imported.stills {
        outln!(
            "frame {} (t = {:.3} s), {}x{} px, for choosing taps: {}",
            s.index,
            s.t_s,
            s.size_px.0,
            s.size_px.1,
            dir.join(&s.name).display()
        );
    }
    let range = imported
        .stills
        .get(1)
        .zip(args.frame_at_s)
        .map(|(_, a)| format!(" --from-s {a}"))
        .unwrap_or_default();
    outln!(
        "next: gallop measure {}{range} --click U,V [--click U,V ...]{} (a tap on each conductor in that image, pixels from its top-left corner)",
        dir.display(),
        args.site_profile
            .as_ref()
            .map(|s| format!(" --site-profile {}", s.display()))
            .unwrap_or_default()
    );
    Ok(())
}
