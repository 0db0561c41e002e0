//! The solved geometry of one clip: attitude per frame, span direction, conductor planes,
//! and the mapping of a centreline to metres.

use crate::ipm::{self, IpmReport, PitchSource, YawSource};
use crate::planes::{self, PlaneReport, PlaneSpec};
use crate::vanishing::{self, VanishingPoint, VanishingPointOptions};
use crate::{homography, GeometryError, Mapping};
use gallop_camera::{direction_from_angles, world_azimuth_rad, Intrinsics, Pose};
use gallop_capture::Sensors;
use nalgebra::{Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Largest |pitch| the mapping accepts: beyond it the span plane is seen (almost) edge-on
/// and the optical axis' azimuth is ill-defined.
pub const MAX_PITCH_DEG: f64 = 89.0;

/// The vanishing point may replace `span_azimuth_deg` only when it fixes the span azimuth to
/// better than this (one standard deviation, degrees).
pub const MAX_VP_AZIMUTH_SIGMA_DEG: f64 = 10.0;

/// The paper's pitch formula is used only when the vanishing point fixes θ to better than
/// this (degrees); otherwise the IPM takes the gimbal pitch.
pub const MAX_VP_PITCH_SIGMA_DEG: f64 = 1.0;

/// `tracks[conductor][frame]`: each conductor's centreline per frame, distorted pixel
/// coordinates `[u_px, v_px]` ordered along the image x axis, `None` where it was lost.
pub type CentrelineTracks = Vec<Vec<Option<Vec<[f64; 2]>>>>;

/// The data one clip offers the geometry stage. Plain data, so the stage does not depend on
/// the tracker.
#[derive(Debug, Clone, Copy)]
pub struct ClipInput<'a> {
    /// Time of each analysed frame, seconds from the first frame, strictly increasing.
    pub frame_times_s: &'a [f64],
    /// `centrelines[conductor][frame]`: the conductor's centreline on that frame as distorted
    /// pixel coordinates `[u_px, v_px]` ordered along the image x axis (~200 points), or
    /// `None` where it was lost.
    pub centrelines: &'a [Vec<Option<Vec<[f64; 2]>>>],
    /// Camera intrinsics and distortion (`capture.json` `camera`).
    pub intrinsics: &'a Intrinsics,
    /// The laser and gimbal log (`sensors.csv`).
    pub sensors: &'a Sensors,
}

/// How to solve the geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryConfig {
    /// Which pixel-to-metre mapping.
    pub mapping: Mapping,
    /// The span direction in the gimbal's yaw frame (`capture.json` `span_azimuth_deg`);
    /// `None`: estimated from the vanishing point.
    pub span_azimuth_deg: Option<f64>,
    /// Index of the conductor the laser is aimed at.
    pub laser_conductor: usize,
    /// One plane spec per conductor; empty means "vertical arrangement" (all in the laser
    /// conductor's plane), which is then reported as an assumption.
    pub planes: Vec<PlaneSpec>,
    /// Sections of the equidistant linear transform (ipm-elt only).
    pub elt_sections: usize,
    /// Frames per conductor offered to the vanishing-point estimator (evenly spaced).
    pub vp_frames_per_conductor: usize,
    /// Vanishing-point estimator options.
    pub vanishing_point: VanishingPointOptions,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        GeometryConfig {
            mapping: Mapping::SpanPlane,
            span_azimuth_deg: None,
            laser_conductor: 0,
            planes: Vec::new(),
            elt_sections: 16,
            vp_frames_per_conductor: 60,
            vanishing_point: VanishingPointOptions::default(),
        }
    }
}

/// A small change of the sensor values, for uncertainty propagation (Monte Carlo and first
/// order): the solved geometry is re-placed as if the sensors had read this much more.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// Added to every laser range, metres.
    pub range_offset_m: f64,
    /// Added to every gimbal pitch, radians.
    pub pitch_offset_rad: f64,
    /// Added to the optical axis' azimuth relative to the span (gimbal yaw bias, or error of
    /// the span azimuth), radians.
    pub azimuth_offset_rad: f64,
}

/// A point in a conductor's span plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpanPoint {
    /// Along the span (tower A -> B), metres from the laser's aim point.
    pub x_m: f64,
    /// Height above the camera centre, metres.
    pub z_m: f64,
}

/// Where the span direction came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpanSource {
    /// `span_azimuth_deg` of `capture.json`.
    Given,
    /// Estimated from the conductors' vanishing point (tower A taken on the image left).
    VanishingPoint,
}

/// The span direction used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpanDirection {
    /// Span azimuth in the gimbal's yaw frame, degrees.
    pub azimuth_deg: f64,
    /// Where it came from.
    pub source: SpanSource,
    /// Its standard deviation when estimated, degrees.
    pub sigma_deg: Option<f64>,
    /// Azimuth of the optical axis from the perpendicular to the span, degrees (0 = the
    /// camera faces the span squarely; + = turned towards tower B).
    pub view_yaw_deg: f64,
}

/// The laser ranges used to place the planes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeSummary {
    /// Mean of the kept readings, metres.
    pub mean_m: f64,
    /// Readings kept (within the clip, attitude known, not outliers).
    pub readings: usize,
    /// Readings rejected as outliers (more than 5 robust standard deviations off).
    pub rejected: usize,
    /// Short-term noise of the readings (standard deviation), metres, when there are enough.
    pub noise_sigma_m: Option<f64>,
    /// Smallest kept reading, metres.
    pub min_m: f64,
    /// Largest kept reading, metres.
    pub max_m: f64,
    /// Gaps in the range log within the clip, `[start_s, end_s]`.
    pub gaps_s: Vec<[f64; 2]>,
}

/// Everything the geometry stage decided, for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeometryReport {
    /// The mapping.
    pub mapping: Mapping,
    /// The span direction.
    pub span: SpanDirection,
    /// The laser ranges.
    pub range: RangeSummary,
    /// Clip-median gimbal pitch, degrees.
    pub pitch_deg: f64,
    /// Clip-median gimbal yaw, degrees.
    pub yaw_deg: f64,
    /// The laser's aim point, metres, in the camera-centred span frame (x along the span,
    /// y across towards the span, z up).
    pub laser_point_m: [f64; 3],
    /// The conductor the laser is aimed at.
    pub laser_conductor: usize,
    /// One entry per conductor.
    pub planes: Vec<PlaneReport>,
    /// The vanishing point, when it was estimated.
    pub vanishing_point: Option<VanishingPoint>,
    /// Why the vanishing point could not be estimated, when it was tried and failed.
    pub vanishing_point_error: Option<String>,
    /// What the IPM-ELT used (ipm-elt only).
    pub ipm: Option<IpmReport>,
    /// Frames whose gimbal attitude fell in a sensor gap or beyond ±89° (not mapped).
    pub frames_without_attitude: usize,
    /// Things the user should know (assumptions, gaps, fallbacks).
    pub warnings: Vec<String>,
}

/// The IPM-ELT state that the perturbations may change.
#[derive(Debug, Clone, PartialEq)]
struct IpmState {
    /// Pitch and span direction (levelled frame) before perturbation.
    pitch_rad: f64,
    span_level: [f64; 2],
    report: IpmReport,
    /// Camera -> virtual camera.
    rotation: Rotation3<f64>,
}

/// The solved geometry of a clip; maps centrelines to span-plane metres.
#[derive(Debug, Clone)]
pub struct ClipGeometry {
    mapping: Mapping,
    intrinsics: Intrinsics,
    /// `[pitch_rad, yaw_rad]` per frame; `None` in a sensor gap.
    attitudes: Vec<Option<[f64; 2]>>,
    /// `[range_m, pitch_rad, yaw_rad]` per kept range reading.
    readings: Vec<[f64; 3]>,
    specs: Vec<PlaneSpec>,
    laser: usize,
    first_frame: usize,
    median_attitude: [f64; 2],
    span_azimuth_rad: f64,
    elt_sections: usize,
    ipm_base: Option<IpmState>,
    perturbation: Perturbation,
    // Derived from the above by `place`.
    laser_point: Vector3<f64>,
    plane_y: Vec<f64>,
    ipm: Option<IpmState>,
    report: GeometryReport,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

impl ClipGeometry {
    /// Checks the input and solves the clip's geometry: attitude per frame, the span
    /// direction (given or from the vanishing point), the laser point from the mean range,
    /// each conductor's plane and, for ipm-elt, the IPM and ELT.
    pub fn solve(input: &ClipInput, config: &GeometryConfig) -> Result<Self, GeometryError> {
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
            return Err(GeometryError::BadOption {
                field: "elt_sections",
                value: config.elt_sections.to_string(),
                message: "needs at least 2 sections".into(),
            });
        }
        if config.vp_frames_per_conductor < 1 {
            return Err(GeometryError::BadOption {
                field: "vp_frames_per_conductor",
                value: "0".into(),
                message: "needs at least 1 frame".into(),
            });
        }
        if let Some(a) = config.span_azimuth_deg {
            if !a.is_finite() {
                return Err(GeometryError::BadOption {
                    field: "span_azimuth_deg",
                    value: a.to_string(),
                    message: "must be finite".into(),
                });
            }
        }
        let mut warnings = Vec::new();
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

        // Attitude per frame. The gimbal holds still during a recording, but its log is used
        // frame by frame so a slow pan is followed; a frame inside an angle gap is not mapped.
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
        let med_pitch = median(&mut pitches);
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
        let median_attitude = [med_pitch, median(&mut yaws)];

        // Laser readings within the clip.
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
        let med_r = median(&mut rs);
        let mut dev: Vec<f64> = kept.iter().map(|k| (k[0] - med_r).abs()).collect();
        let mad = 1.4826 * median(&mut dev);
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

        // Vanishing point: the paper's IPM always needs it; span-plane needs it only without
        // a span azimuth.
        let need_vp = config.mapping == Mapping::IpmElt || config.span_azimuth_deg.is_none();
        let (vp, vp_error) = if need_vp {
            let lines = collect_lines(input, config.vp_frames_per_conductor);
            match vanishing::estimate(&lines, input.intrinsics, &config.vanishing_point) {
                Ok(v) => (Some(v), None),
                Err(e) => (None, Some(e.to_string())),
            }
        } else {
            (None, None)
        };
        let (span_azimuth_rad, span_source, span_sigma) = match config.span_azimuth_deg {
            Some(a) => (a.to_radians(), SpanSource::Given, None),
            None => {
                let v = vp.as_ref().ok_or_else(|| {
                    GeometryError::VanishingPoint(vp_error.clone().unwrap_or_default())
                })?;
                let (az, sig) = v.span_azimuth_rad(median_attitude[0], median_attitude[1]);
                if sig.to_degrees() > MAX_VP_AZIMUTH_SIGMA_DEG {
                    return Err(GeometryError::VanishingPoint(format!(
                        "it fixes the span azimuth only to ±{:.1}° (1σ, limit {MAX_VP_AZIMUTH_SIGMA_DEG}°); the conductor lines are too alike (one conductor, or phases whose lines nearly coincide)",
                        sig.to_degrees()
                    )));
                }
                warnings.push(format!(
                    "span_azimuth_deg not given: estimated from the vanishing point as {:.2}° ± {:.2}° (tower A taken on the image left)",
                    az.to_degrees(),
                    sig.to_degrees()
                ));
                (az, SpanSource::VanishingPoint, Some(sig.to_degrees()))
            }
        };
        let view_yaw_deg =
            vanishing::wrap_pi(world_azimuth_rad(median_attitude[1], span_azimuth_rad))
                .to_degrees();
        for (c, s) in specs.iter().enumerate() {
            if s.is_assumption() && n_cond > 1 && !config.planes.is_empty() {
                warnings.push(format!("conductor {c}: plane {}", s.describe()));
            }
        }

        let report = GeometryReport {
            mapping: config.mapping,
            span: SpanDirection {
                azimuth_deg: span_azimuth_rad.to_degrees(),
                source: span_source,
                sigma_deg: span_sigma,
                view_yaw_deg,
            },
            range,
            pitch_deg: median_attitude[0].to_degrees(),
            yaw_deg: median_attitude[1].to_degrees(),
            laser_point_m: [0.0; 3],
            laser_conductor: config.laser_conductor,
            planes: Vec::new(),
            vanishing_point: vp.clone(),
            vanishing_point_error: vp_error,
            ipm: None,
            frames_without_attitude,
            warnings,
        };
        let mut geo = ClipGeometry {
            mapping: config.mapping,
            intrinsics: *input.intrinsics,
            attitudes,
            readings,
            specs,
            laser: config.laser_conductor,
            first_frame,
            median_attitude,
            span_azimuth_rad,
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
            geo.solve_ipm(input, vp.as_ref())?;
        }
        Ok(geo)
    }

    /// The same geometry re-placed as if the sensors had read `p` more (ranges, pitch,
    /// azimuth). The vanishing point and the IPM's own angles are kept; only what comes from
    /// the sensors moves.
    pub fn perturbed(&self, p: &Perturbation) -> Result<Self, GeometryError> {
        let mut g = self.clone();
        g.perturbation = *p;
        g.place()?;
        Ok(g)
    }

    /// The perturbation this geometry carries.
    pub fn perturbation(&self) -> Perturbation {
        self.perturbation
    }

    /// What was decided, for the report.
    pub fn report(&self) -> &GeometryReport {
        &self.report
    }

    /// The mapping in use.
    pub fn mapping(&self) -> Mapping {
        self.mapping
    }

    /// The conductor the laser is aimed at.
    pub fn laser_conductor(&self) -> usize {
        self.laser
    }

    /// Number of conductors.
    pub fn conductors(&self) -> usize {
        self.plane_y.len()
    }

    /// Mean laser range after the perturbation, metres.
    pub fn range_m(&self) -> f64 {
        self.report.range.mean_m + self.perturbation.range_offset_m
    }

    /// Horizontal offset of conductor `c`'s plane from the laser conductor's, metres
    /// (+ = farther from the camera).
    pub fn plane_offset_m(&self, c: usize) -> f64 {
        self.plane_y[c] - self.laser_point.y
    }

    /// The camera pose on a frame (camera centre at the origin of the span frame); `None`
    /// when the frame has no usable attitude.
    pub fn pose(&self, frame: usize) -> Option<Pose> {
        let [pitch, yaw] = (*self.attitudes.get(frame)?)?;
        Some(self.pose_from(pitch, yaw))
    }

    fn pose_from(&self, pitch_rad: f64, yaw_rad: f64) -> Pose {
        let p = &self.perturbation;
        Pose::from_angles(
            Point3::origin(),
            world_azimuth_rad(yaw_rad, self.span_azimuth_rad) + p.azimuth_offset_rad,
            pitch_rad + p.pitch_offset_rad,
            0.0,
        )
    }

    /// Recomputes the laser point, the planes and the IPM rotation from the readings and the
    /// perturbation.
    fn place(&mut self) -> Result<(), GeometryError> {
        let p = self.perturbation;
        let mut sum = Vector3::zeros();
        for [r, pitch, yaw] in &self.readings {
            let az = world_azimuth_rad(*yaw, self.span_azimuth_rad) + p.azimuth_offset_rad;
            let f = direction_from_angles(az, pitch + p.pitch_offset_rad);
            sum += f * (r + p.range_offset_m);
        }
        let laser = sum / self.readings.len() as f64;
        if laser.y <= 0.0 {
            return Err(GeometryError::BadPlanes(format!(
                "the laser point lies {:.2} m behind the camera across the span (the optical axis points away from the span plane; check span_azimuth_deg and yaw_deg)",
                -laser.y
            )));
        }
        self.laser_point = laser;
        let first_pose = self
            .pose(self.first_frame)
            .expect("first frame has attitude");
        let mut reports = Vec::with_capacity(self.specs.len());
        for (c, spec) in self.specs.iter().enumerate() {
            let y = match *spec {
                PlaneSpec::Laser | PlaneSpec::SameAsLaser => laser.y,
                PlaneSpec::OffsetFromLaser { offset_m } => laser.y + offset_m,
                PlaneSpec::Range { range_m, pixel_px } => {
                    let d_cam = self.intrinsics.unproject(pixel_px).normalize();
                    let d = first_pose.camera_to_world_dir(&d_cam);
                    d.y * (range_m + p.range_offset_m)
                }
            };
            if y <= 0.0 {
                return Err(GeometryError::BadPlanes(format!(
                    "conductor {c}: its plane would lie {:.2} m from the camera, not in front of it ({})",
                    y,
                    spec.describe()
                )));
            }
            self.plane_y[c] = y;
            reports.push(PlaneReport {
                conductor: c,
                spec: *spec,
                distance_m: y,
                offset_from_laser_m: y - laser.y,
                basis: spec.describe(),
            });
        }
        self.report.planes = reports;
        self.report.laser_point_m = [laser.x, laser.y, laser.z];
        if let Some(base) = &self.ipm_base {
            let mut st = base.clone();
            // The IPM's own angles come from the image; only what it took from the gimbal
            // moves with the gimbal.
            if st.report.pitch_source == PitchSource::Gimbal {
                st.pitch_rad += p.pitch_offset_rad;
            }
            if st.report.yaw_source == YawSource::SpanAzimuth {
                let (s, c) = (-p.azimuth_offset_rad).sin_cos();
                let [x, z] = st.span_level;
                st.span_level = [x * c - z * s, x * s + z * c];
            }
            st.rotation = ipm::yaw_rotation(st.span_level) * ipm::level_rotation(st.pitch_rad);
            st.report.pitch_deg = st.pitch_rad.to_degrees();
            st.report.homography = homography_of(&self.intrinsics, &st.rotation);
            self.report.ipm = Some(st.report.clone());
            self.ipm = Some(st);
        }
        Ok(())
    }

    /// The paper's IPM-ELT set-up: angles from the vanishing point, fallbacks, iteration.
    fn solve_ipm(
        &mut self,
        input: &ClipInput,
        vp: Option<&VanishingPoint>,
    ) -> Result<(), GeometryError> {
        let gimbal_pitch = self.median_attitude[0];
        let angles = vp.map(|v| v.paper_angles());
        let vp_pitch_ok = angles.is_some_and(|a| {
            a.pitch_sigma_rad.to_degrees() < MAX_VP_PITCH_SIGMA_DEG
                && a.yaw_rad.abs() < 85f64.to_radians()
        });
        let (mut pitch, pitch_source) = if vp_pitch_ok {
            (
                angles.expect("checked").pitch_rad,
                PitchSource::VanishingPoint,
            )
        } else {
            (gimbal_pitch, PitchSource::Gimbal)
        };
        let span_from_ptz = || {
            let pose = self.pose_from(self.median_attitude[0], self.median_attitude[1]);
            let d = pose.world_to_camera * Vector3::x();
            ipm::span_level_from_direction(&d, gimbal_pitch)
        };
        let (mut span_level, yaw_source) =
            match vp.and_then(|v| ipm::span_level_from_direction(&v.direction(), pitch)) {
                Some(s) => (s, YawSource::VanishingPoint),
                None => (
                    span_from_ptz().ok_or_else(|| {
                        GeometryError::VanishingPoint(
                        "the camera looks along the span; the IPM's yaw compensation is undefined"
                            .into(),
                    )
                    })?,
                    YawSource::SpanAzimuth,
                ),
            };
        if pitch_source == PitchSource::Gimbal {
            self.report.warnings.push(
                "ipm-elt: the vanishing point does not fix the pitch (it lies at or near infinity: the camera faces the span squarely), so the IPM uses the gimbal pitch"
                    .into(),
            );
        }
        let mut report = IpmReport {
            paper_pitch_deg: angles.map(|a| a.pitch_rad.to_degrees()),
            paper_pitch_sigma_deg: angles.map(|a| a.pitch_sigma_rad.to_degrees()),
            paper_yaw_deg: angles.map(|a| a.yaw_rad.to_degrees()),
            paper_yaw_sigma_deg: angles.map(|a| a.yaw_sigma_rad.to_degrees()),
            pitch_deg: pitch.to_degrees(),
            pitch_source,
            yaw_source,
            span_angle_deg: span_level[0].atan2(span_level[1]).to_degrees(),
            sections: self.elt_sections,
            iterations: 1,
            homography: [[0.0; 3]; 3],
        };
        let set = |geo: &mut ClipGeometry, pitch: f64, span_level: [f64; 2], report: &IpmReport| {
            let rotation = ipm::yaw_rotation(span_level) * ipm::level_rotation(pitch);
            geo.ipm_base = Some(IpmState {
                pitch_rad: pitch,
                span_level,
                report: report.clone(),
                rotation,
            });
            geo.place()
        };
        set(self, pitch, span_level, &report)?;
        if pitch_source == PitchSource::VanishingPoint {
            let d = vp.expect("VP pitch implies a VP").direction();
            let start = pitch;
            let sample = sample_curves(input, 8);
            for it in 2..=8 {
                let slope = self.median_chord_slope(&sample);
                let Some(slope) = slope else { break };
                let Some(next) = ipm::pitch_for_slope(&d, slope, start) else {
                    break;
                };
                let change = (next - pitch).abs();
                pitch = next;
                span_level = ipm::span_level_from_direction(&d, pitch).unwrap_or(span_level);
                report.pitch_deg = pitch.to_degrees();
                report.span_angle_deg = span_level[0].atan2(span_level[1]).to_degrees();
                report.iterations = it;
                set(self, pitch, span_level, &report)?;
                if change < 1e-9 {
                    break;
                }
            }
        }
        Ok(())
    }

    /// Median over sampled curves of the least-squares chord slope dz/dx of the conductors
    /// in the span plane that the laser range and the gimbal place (the ELT's metric frame).
    /// It must not be measured in the IPM's own frame: there a pitch error tilts the chord and
    /// the vanishing direction alike, and the slope would say nothing about the pitch.
    fn median_chord_slope(&self, sample: &[(usize, usize, &[[f64; 2]])]) -> Option<f64> {
        let mut slopes: Vec<f64> = sample
            .iter()
            .filter_map(|(c, f, pts)| {
                let pose = self.pose(*f)?;
                let y_c = *self.plane_y.get(*c)?;
                let m: Vec<SpanPoint> = pts
                    .iter()
                    .filter_map(|p| self.span_plane_point(&pose, y_c, *p))
                    .collect();
                if m.len() < 2 {
                    return None;
                }
                let n = m.len() as f64;
                let mx = m.iter().map(|p| p.x_m).sum::<f64>() / n;
                let mz = m.iter().map(|p| p.z_m).sum::<f64>() / n;
                let sxx: f64 = m.iter().map(|p| (p.x_m - mx).powi(2)).sum();
                let sxz: f64 = m.iter().map(|p| (p.x_m - mx) * (p.z_m - mz)).sum();
                (sxx > 0.0).then(|| sxz / sxx)
            })
            .collect();
        (!slopes.is_empty()).then(|| median(&mut slopes))
    }

    /// Maps one centreline (distorted pixels) of conductor `c` on frame `frame` into its span
    /// plane. Points whose ray misses the plane are dropped; `None` when the frame has no
    /// attitude or fewer than two points map.
    pub fn map(&self, c: usize, frame: usize, points_px: &[[f64; 2]]) -> Option<Vec<SpanPoint>> {
        let pose = self.pose(frame)?;
        let y_c = *self.plane_y.get(c)?;
        let out: Vec<SpanPoint> = match self.mapping {
            Mapping::SpanPlane => {
                // The camera-to-world rotation once per frame, and the 3x3 product written
                // out: this loop runs for every point of every frame of every Monte-Carlo
                // replicate, and nalgebra's generic product is several times slower here.
                let m = pose.world_to_camera.matrix();
                let r = [
                    [m[(0, 0)], m[(1, 0)], m[(2, 0)]],
                    [m[(0, 1)], m[(1, 1)], m[(2, 1)]],
                    [m[(0, 2)], m[(1, 2)], m[(2, 2)]],
                ];
                let mut out = Vec::with_capacity(points_px.len());
                for p in points_px {
                    let [x, y] = self.intrinsics.normalize(*p);
                    let d = Vector3::new(
                        r[0][0] * x + r[0][1] * y + r[0][2],
                        r[1][0] * x + r[1][1] * y + r[1][2],
                        r[2][0] * x + r[2][1] * y + r[2][2],
                    );
                    out.extend(self.plane_point(&d, y_c));
                }
                out
            }
            Mapping::Pixel => {
                let f = pose.forward();
                if f.y <= 1e-6 {
                    return None;
                }
                // Distance along the optical axis to the conductor's plane: the laser range
                // for the laser conductor.
                let z_axis = y_c / f.y;
                let axis_height = z_axis * f.z;
                let axis_x = z_axis * f.x - self.laser_point.x;
                points_px
                    .iter()
                    .map(|p| {
                        let n = self.intrinsics.normalize(*p);
                        SpanPoint {
                            x_m: axis_x + n[0] * z_axis,
                            z_m: axis_height - n[1] * z_axis,
                        }
                    })
                    .collect()
            }
            Mapping::IpmElt => self.elt_map(&pose, y_c, points_px)?,
        };
        (out.len() >= 2).then_some(out)
    }

    fn span_plane_point(&self, pose: &Pose, y_c: f64, px: [f64; 2]) -> Option<SpanPoint> {
        self.plane_point(
            &pose.camera_to_world_dir(&self.intrinsics.unproject(px)),
            y_c,
        )
    }

    /// Where a world-frame ray direction from the camera meets the plane `y = y_c`.
    fn plane_point(&self, d: &Vector3<f64>, y_c: f64) -> Option<SpanPoint> {
        if d.y <= 1e-9 * d.norm() {
            return None;
        }
        let s = y_c / d.y;
        let q = d * s;
        (q.x.is_finite() && q.z.is_finite()).then(|| SpanPoint {
            x_m: q.x - self.laser_point.x,
            z_m: q.z,
        })
    }

    /// IPM (+ yaw compensation) then the equidistant linear transform, see [`crate::ipm`].
    fn elt_map(&self, pose: &Pose, y_c: f64, points_px: &[[f64; 2]]) -> Option<Vec<SpanPoint>> {
        let st = self.ipm.as_ref()?;
        let r = &st.rotation;
        // Virtual (IPM) normalised coordinates of each point.
        let mut xs = Vec::with_capacity(points_px.len());
        let mut ys = Vec::with_capacity(points_px.len());
        let mut px = Vec::with_capacity(points_px.len());
        for p in points_px {
            let v = r * self.intrinsics.unproject(*p);
            if v.z > 1e-9 {
                xs.push(v.x / v.z);
                ys.push(v.y / v.z);
                px.push(*p);
            }
        }
        if xs.len() < 2 {
            return None;
        }
        let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let k = self.elt_sections;
        // Section depths: where the section's conductor pixel meets the span plane placed by
        // the laser range and the gimbal attitude, as a depth of the virtual camera.
        let mut centres = Vec::with_capacity(k);
        let mut depths = Vec::with_capacity(k);
        for s in 0..k {
            let xk = lo + (hi - lo) * (s as f64 + 0.5) / k as f64;
            let Some(pk) = pixel_at(&xs, &px, xk) else {
                continue;
            };
            let d = pose.camera_to_world_dir(&self.intrinsics.unproject(pk));
            if d.y <= 1e-9 * d.norm() {
                continue;
            }
            let q = d * (y_c / d.y);
            let depth = (r * (pose.world_to_camera * q)).z;
            if depth > 0.0 && depth.is_finite() {
                centres.push(xk);
                depths.push(depth);
            }
        }
        if centres.is_empty() {
            return None;
        }
        let laser_virtual = r * (pose.world_to_camera * self.laser_point);
        Some(
            xs.iter()
                .zip(&ys)
                .map(|(x, y)| {
                    let s = ipm::interp_clamped(&centres, &depths, *x);
                    SpanPoint {
                        x_m: x * s - laser_virtual.x,
                        z_m: -y * s,
                    }
                })
                .collect(),
        )
    }

    /// Metres of height per pixel of image v at a pixel of conductor `c` on `frame` (the
    /// local vertical scale, for first-order propagation): the exact span-plane derivative,
    /// or `range / f_y` for the pixel mapping.
    pub fn vertical_scale_m_per_px(&self, c: usize, frame: usize, px: [f64; 2]) -> Option<f64> {
        let pose = self.pose(frame)?;
        let y_c = *self.plane_y.get(c)?;
        match self.mapping {
            Mapping::Pixel => {
                let f = pose.forward();
                (f.y > 1e-6).then(|| y_c / f.y / self.intrinsics.fy)
            }
            _ => {
                let a = self.span_plane_point(&pose, y_c, [px[0], px[1] - 0.5])?;
                let b = self.span_plane_point(&pose, y_c, [px[0], px[1] + 0.5])?;
                Some((a.z_m - b.z_m).abs())
            }
        }
    }

    /// The pixel of a centreline at span station `x_m` (as mapped on that frame), by linear
    /// interpolation between the two points that bracket it.
    pub fn pixel_at_station(
        &self,
        c: usize,
        frame: usize,
        points_px: &[[f64; 2]],
        x_m: f64,
    ) -> Option<[f64; 2]> {
        let mapped = self.map(c, frame, points_px)?;
        // `map` drops points whose ray misses; rebuild the pairs for the span-plane case.
        if mapped.len() != points_px.len() {
            return None;
        }
        let xs: Vec<f64> = mapped.iter().map(|p| p.x_m).collect();
        pixel_at(&xs, points_px, x_m)
    }
}

/// The pixel where the (not necessarily monotone) sequence `xs` first crosses `x`.
fn pixel_at(xs: &[f64], px: &[[f64; 2]], x: f64) -> Option<[f64; 2]> {
    for i in 1..xs.len() {
        let (a, b) = (xs[i - 1], xs[i]);
        if (a <= x && x <= b) || (b <= x && x <= a) {
            let w = if b != a { (x - a) / (b - a) } else { 0.0 };
            return Some([
                px[i - 1][0] + w * (px[i][0] - px[i - 1][0]),
                px[i - 1][1] + w * (px[i][1] - px[i - 1][1]),
            ]);
        }
    }
    None
}

fn homography_of(k: &Intrinsics, r: &Rotation3<f64>) -> [[f64; 3]; 3] {
    let h = homography::Homography::from_rotation(k, r)
        .normalized()
        .matrix;
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = h[(i, j)];
        }
    }
    out
}

/// Evenly spaced tracked frames of every conductor: `(conductor, frame, points)`.
fn sample_curves<'a>(
    input: &ClipInput<'a>,
    per_conductor: usize,
) -> Vec<(usize, usize, &'a [[f64; 2]])> {
    let mut out = Vec::new();
    for (c, track) in input.centrelines.iter().enumerate() {
        let tracked: Vec<usize> = (0..track.len()).filter(|&f| track[f].is_some()).collect();
        if tracked.is_empty() {
            continue;
        }
        let n = per_conductor.min(tracked.len());
        for k in 0..n {
            let f = tracked[k * tracked.len() / n];
            if let Some(p) = &track[f] {
                out.push((c, f, p.as_slice()));
            }
        }
    }
    out
}

/// Line fits of evenly spaced frames of every conductor, for the vanishing point.
fn collect_lines(input: &ClipInput, per_conductor: usize) -> Vec<vanishing::LineObservation> {
    sample_curves(input, per_conductor)
        .into_iter()
        .filter_map(|(c, f, pts)| vanishing::fit_line(input.intrinsics, pts, c, f, 40.0))
        .collect()
}
