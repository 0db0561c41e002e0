//! Solving a clip's geometry, step by step: the input checks, the plane specs, the attitude
//! per frame, the laser readings and the span direction; then the planes are placed.

use super::{sample_curves, ClipGeometry};
use crate::planes::{self, PlaneSpec};
use crate::vanishing::{self, VanishingPoint};
use crate::{
    ClipInput, GeometryConfig, GeometryError, GeometryReport, Mapping, OptionError, Perturbation,
    RangeSummary, SpanDirection, SpanSource, VanishingPointUnusable, MAX_PITCH_DEG,
    MAX_VP_AZIMUTH_SIGMA_DEG,
};
use gallop_camera::world_azimuth_rad;
use gallop_capture::Sensors;
use gallop_imgproc::stats::median_in_place;
use nalgebra::Vector3;

impl ClipGeometry {
    /// Checks the input and solves the clip's geometry: attitude per frame, the span
    /// direction (given or from the vanishing point), the laser point from the mean range,
    /// each conductor's plane and, for ipm-elt, the IPM and ELT.
    pub fn solve(input: &ClipInput, config: &GeometryConfig) -> Result<Self, GeometryError> {
        check_input(input, config)?;
        let n_cond = input.centrelines.len();
        let mut warnings = Vec::new();
        let specs = plane_specs(config, n_cond, &mut warnings)?;
        let attitude = attitudes(input, &mut warnings)?;
        let median_attitude = attitude.median;
        let (readings, range) = laser_readings(input, &mut warnings)?;
        let span = span_direction(input, config, median_attitude, &mut warnings)?;
        let view_yaw_deg =
            vanishing::wrap_pi(world_azimuth_rad(median_attitude[1], span.azimuth_rad))
                .to_degrees();
        for (c, s) in specs.iter().enumerate() {
            if s.is_assumption() && n_cond > 1 && !config.planes.is_empty() {
                warnings.push(format!("conductor {c}: plane {}", s.describe()));
            }
        }

        let report = GeometryReport {
            mapping: config.mapping,
            span: SpanDirection {
                azimuth_deg: span.azimuth_rad.to_degrees(),
                source: span.source,
                sigma_deg: span.sigma_deg,
                view_yaw_deg,
            },
            range,
            pitch_deg: median_attitude[0].to_degrees(),
            yaw_deg: median_attitude[1].to_degrees(),
            laser_point_m: [0.0; 3],
            laser_conductor: config.laser_conductor,
            planes: Vec::new(),
            vanishing_point: span.vp.clone(),
            vanishing_point_error: span.vp_error,
            ipm: None,
            frames_without_attitude: attitude.unusable_frames,
            sensor_checks: span
                .vp
                .as_ref()
                .map(|vp| {
                    super::cross_check::cross_check(vp, median_attitude, config.span_azimuth_deg)
                })
                .unwrap_or_default(),
            warnings,
        };
        let mut geo = ClipGeometry {
            mapping: config.mapping,
            intrinsics: *input.intrinsics,
            attitudes: attitude.per_frame,
            readings,
            specs,
            laser: config.laser_conductor,
            first_frame: attitude.first_frame,
            median_attitude,
            span_azimuth_rad: span.azimuth_rad,
            elt_sections: config.elt_sections,
            ipm_base: None,
            perturbation: Perturbation::default(),
            laser_point: Vector3::zeros(),
            plane_y: vec![0.0; n_cond],
            ipm: None,
            report,
        };
        geo.place()?;
        if config.mapping == Mapping::IpmElt {
            geo.solve_ipm(input, span.vp.as_ref())?;
        }
        Ok(geo)
    }
}

/// The input's shape (conductors, frame times, track lengths, intrinsics) and the settings.
fn check_input(input: &ClipInput, config: &GeometryConfig) -> Result<(), GeometryError> {
    let n_frames = input.frame_times_s.len();
    let n_cond = input.centrelines.len();
    if n_cond == 0 {
        return Err(GeometryError::NoConductors);
    }
    for (i, t) in input.frame_times_s.iter().enumerate() {
        if !t.is_finite() || (i > 0 && *t <= input.frame_times_s[i - 1]) {
            return Err(GeometryError::BadFrameTimes { index: i, t_s: *t });
        }
    }
    for (c, track) in input.centrelines.iter().enumerate() {
        if track.len() != n_frames {
            return Err(GeometryError::FrameCountMismatch {
                conductor: c,
                got: track.len(),
                expected: n_frames,
            });
        }
    }
    input.intrinsics.validate()?;
    if config.elt_sections < 2 {
        return Err(OptionError::EltSections(config.elt_sections).into());
    }
    if config.vp_frames_per_conductor < 1 {
        return Err(OptionError::VpFramesPerConductor(config.vp_frames_per_conductor).into());
    }
    if let Some(a) = config.span_azimuth_deg {
        if !a.is_finite() {
            return Err(OptionError::SpanAzimuthDeg(a).into());
        }
    }
    Ok(())
}

/// One plane spec per conductor: the configured ones, or the vertical arrangement (reported
/// as an assumption).
fn plane_specs(
    config: &GeometryConfig,
    n_cond: usize,
    warnings: &mut Vec<String>,
) -> Result<Vec<PlaneSpec>, GeometryError> {
    let specs = if config.planes.is_empty() {
        if n_cond > 1 {
            warnings.push(format!(
                "conductors other than {} are assumed to hang in the laser conductor's vertical plane (vertical arrangement); give a plane per conductor otherwise",
                config.laser_conductor
            ));
        }
        PlaneSpec::vertical_arrangement(n_cond, config.laser_conductor)
    } else {
        config.planes.clone()
    };
    planes::check(&specs, n_cond, config.laser_conductor).map_err(GeometryError::BadPlanes)?;
    Ok(specs)
}

/// The gimbal attitude of every frame.
struct Attitudes {
    /// `[pitch_rad, yaw_rad]` per frame; `None` in a sensor gap or beyond ±89°.
    per_frame: Vec<Option<[f64; 2]>>,
    /// The first frame with an attitude.
    first_frame: usize,
    /// Clip-median `[pitch_rad, yaw_rad]`.
    median: [f64; 2],
    /// Frames without a usable attitude.
    unusable_frames: usize,
}

/// Attitude per frame. The gimbal holds still during a recording, but its log is used frame
/// by frame so a slow pan is followed; a frame inside an angle gap is not mapped.
fn attitudes(input: &ClipInput, warnings: &mut Vec<String>) -> Result<Attitudes, GeometryError> {
    let n_frames = input.frame_times_s.len();
    let mut pitches: Vec<f64> = Vec::new();
    let mut raw: Vec<Option<[f64; 2]>> = Vec::with_capacity(n_frames);
    for &t in input.frame_times_s {
        let r = input.sensors.at(t);
        if r.angle_gap || !r.pitch_rad.is_finite() || !r.yaw_rad.is_finite() {
            raw.push(None);
        } else {
            pitches.push(r.pitch_rad);
            raw.push(Some([r.pitch_rad, r.yaw_rad]));
        }
    }
    if pitches.is_empty() {
        return Err(GeometryError::NoAttitude);
    }
    let med_pitch = median_in_place(&mut pitches);
    if med_pitch.to_degrees().abs() > MAX_PITCH_DEG {
        return Err(GeometryError::PitchOutOfRange {
            pitch_deg: med_pitch.to_degrees(),
        });
    }
    let limit = MAX_PITCH_DEG.to_radians();
    let attitudes: Vec<Option<[f64; 2]>> = raw
        .into_iter()
        .map(|a| a.filter(|a| a[0].abs() <= limit))
        .collect();
    let frames_without_attitude = attitudes.iter().filter(|a| a.is_none()).count();
    if frames_without_attitude > 0 {
        warnings.push(format!(
            "{frames_without_attitude} of {n_frames} frames have no usable gimbal attitude (sensor gap or |pitch| > {MAX_PITCH_DEG}°) and are not mapped"
        ));
    }
    let first_frame = attitudes
        .iter()
        .position(|a| a.is_some())
        .ok_or(GeometryError::NoAttitude)?;
    let mut yaws: Vec<f64> = attitudes.iter().flatten().map(|a| a[1]).collect();
    let median_attitude = [med_pitch, median_in_place(&mut yaws)];
    Ok(Attitudes {
        per_frame: attitudes,
        first_frame,
        median: median_attitude,
        unusable_frames: frames_without_attitude,
    })
}

/// The laser readings within the clip that place the planes (attitude known, outliers
/// rejected) as `[range_m, pitch_rad, yaw_rad]`, and their summary.
fn laser_readings(
    input: &ClipInput,
    warnings: &mut Vec<String>,
) -> Result<(Vec<[f64; 3]>, RangeSummary), GeometryError> {
    let limit = MAX_PITCH_DEG.to_radians();
    let t0 = input.frame_times_s.first().copied().unwrap_or(0.0);
    let t1 = input.frame_times_s.last().copied().unwrap_or(0.0);
    let track = &input.sensors.range_m;
    let g = Sensors::max_gap_s(track);
    let mut kept: Vec<[f64; 3]> = Vec::new();
    let mut kept_t: Vec<f64> = Vec::new();
    for (t, r) in track.t_s.iter().zip(&track.value) {
        if *t < t0 - g || *t > t1 + g {
            continue;
        }
        if !(r.is_finite() && *r > 0.0) {
            return Err(GeometryError::RangeNotPositive {
                range_m: *r,
                t_s: *t,
            });
        }
        let a = input.sensors.at(*t);
        if a.angle_gap || a.pitch_rad.abs() > limit {
            continue;
        }
        kept.push([*r, a.pitch_rad, a.yaw_rad]);
        kept_t.push(*t);
    }
    if kept.is_empty() {
        return Err(GeometryError::NoRangeSamples { t0_s: t0, t1_s: t1 });
    }
    // Outliers (a beam that missed the conductor and hit the background) would move the
    // plane; 5 robust standard deviations keeps every honest reading.
    let mut rs: Vec<f64> = kept.iter().map(|k| k[0]).collect();
    let med_r = median_in_place(&mut rs);
    let mut dev: Vec<f64> = kept.iter().map(|k| (k[0] - med_r).abs()).collect();
    let mad = 1.4826 * median_in_place(&mut dev);
    let before = kept.len();
    let keep_mask: Vec<bool> = kept
        .iter()
        .map(|k| mad <= 0.0 || (k[0] - med_r).abs() <= 5.0 * mad)
        .collect();
    let readings: Vec<[f64; 3]> = kept
        .iter()
        .zip(&keep_mask)
        .filter(|(_, m)| **m)
        .map(|(k, _)| *k)
        .collect();
    let kept_values: Vec<f64> = readings.iter().map(|k| k[0]).collect();
    let kept_times: Vec<f64> = kept_t
        .iter()
        .zip(&keep_mask)
        .filter(|(_, m)| **m)
        .map(|(t, _)| *t)
        .collect();
    let noise_sigma_m = gallop_capture::SensorTrack {
        t_s: kept_times,
        value: kept_values.clone(),
    }
    .noise_std(5);
    let gaps_s: Vec<[f64; 2]> = Sensors::gaps(track)
        .into_iter()
        .filter(|(a, b)| *b >= t0 && *a <= t1)
        .map(|(a, b)| [a, b])
        .collect();
    if !gaps_s.is_empty() {
        warnings.push(format!(
            "the laser range log has {} gap(s) during the clip; the plane is placed from the {} readings around them",
            gaps_s.len(),
            readings.len()
        ));
    }
    let range = RangeSummary {
        mean_m: kept_values.iter().sum::<f64>() / kept_values.len() as f64,
        readings: readings.len(),
        rejected: before - readings.len(),
        noise_sigma_m,
        min_m: kept_values.iter().copied().fold(f64::INFINITY, f64::min),
        max_m: kept_values
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
        gaps_s,
    };
    Ok((readings, range))
}

/// The span direction and the vanishing point tried for it.
struct Span {
    azimuth_rad: f64,
    source: SpanSource,
    /// Standard deviation when estimated, degrees.
    sigma_deg: Option<f64>,
    vp: Option<VanishingPoint>,
    /// Why the vanishing point failed, when it was tried.
    vp_error: Option<String>,
}

/// The span direction: given, or from the vanishing point. The paper's IPM always needs the
/// vanishing point; span-plane needs it only without a span azimuth.
fn span_direction(
    input: &ClipInput,
    config: &GeometryConfig,
    median_attitude: [f64; 2],
    warnings: &mut Vec<String>,
) -> Result<Span, GeometryError> {
    // Two or more conductors fix a vanishing point: always worth one, to check the sensors.
    let need_vp = config.mapping == Mapping::IpmElt
        || config.span_azimuth_deg.is_none()
        || input.centrelines.len() >= 2;
    let vp = need_vp.then(|| {
        let lines = collect_lines(input, config.vp_frames_per_conductor);
        vanishing::estimate(&lines, input.intrinsics, &config.vanishing_point)
    });
    let (azimuth_rad, source, sigma_deg) = match config.span_azimuth_deg {
        Some(a) => (a.to_radians(), SpanSource::Given, None),
        None => {
            let v = match vp
                .as_ref()
                .expect("the vanishing point is tried when span_azimuth_deg is absent")
            {
                Ok(v) => v,
                Err(e) => {
                    return Err(GeometryError::VanishingPoint(
                        VanishingPointUnusable::Estimate(e.clone()),
                    ))
                }
            };
            let (az, sig) = v.span_azimuth_rad(median_attitude[0], median_attitude[1]);
            if sig.to_degrees() > MAX_VP_AZIMUTH_SIGMA_DEG {
                return Err(GeometryError::VanishingPoint(
                    VanishingPointUnusable::Imprecise {
                        sigma_deg: sig.to_degrees(),
                    },
                ));
            }
            warnings.push(format!(
                "span_azimuth_deg not given: estimated from the vanishing point as {:.2}° ± {:.2}° (tower A taken on the image left)",
                az.to_degrees(),
                sig.to_degrees()
            ));
            (az, SpanSource::VanishingPoint, Some(sig.to_degrees()))
        }
    };
    let (vp, vp_error) = match vp {
        Some(Ok(v)) => (Some(v), None),
        Some(Err(e)) => (None, Some(e.to_string())),
        None => (None, None),
    };
    Ok(Span {
        azimuth_rad,
        source,
        sigma_deg,
        vp,
        vp_error,
    })
}

/// Line fits of evenly spaced frames of every conductor, for the vanishing point.
fn collect_lines(input: &ClipInput, per_conductor: usize) -> Vec<vanishing::LineObservation> {
    sample_curves(input, per_conductor)
        .into_iter()
        .filter_map(|(c, f, pts)| vanishing::fit_line(input.intrinsics, pts, c, f, 40.0))
        .collect()
}
