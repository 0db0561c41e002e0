//! Round trips through the whole geometry stage: a synthetic span is projected with
//! `gallop-camera` (distortion included), solved and mapped back.

use crate::*;
use gallop_camera::{Camera, Distortion, Intrinsics, Pose};
use gallop_capture::{SensorTrack, Sensors};
use nalgebra::Point3;
use proptest::prelude::*;

/// An imaged centreline and the true points behind it.
type Imaged = (Vec<[f64; 2]>, Vec<Point3<f64>>);

/// A camera at the origin looking at conductors hanging in vertical planes y = const.
struct Scene {
    camera: Camera,
    span_azimuth_deg: f64,
    yaw_deg: f64,
    /// Per conductor: plane y, height offset from the laser conductor at the laser station.
    conductors: Vec<(f64, f64)>,
    laser: Point3<f64>,
    sag_curvature: f64,
}

impl Scene {
    fn new(pitch_deg: f64, view_yaw_deg: f64, distance_m: f64, distortion: Distortion) -> Scene {
        let span_azimuth_deg = 37.0;
        let world_az = view_yaw_deg.to_radians();
        let pose = Pose::from_angles(Point3::origin(), world_az, pitch_deg.to_radians(), 0.0);
        let f = pose.forward();
        let laser = Point3::from(f * (distance_m / f.y));
        Scene {
            camera: Camera {
                intrinsics: Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, distortion),
                pose,
            },
            span_azimuth_deg,
            // world_azimuth = yaw - span_azimuth + 90 deg.
            yaw_deg: view_yaw_deg + span_azimuth_deg - 90.0,
            conductors: vec![(distance_m, 0.0)],
            laser,
            sag_curvature: 1.0 / 1200.0,
        }
    }

    /// The conductor's point at span station x (world) and vertical offset dz.
    fn point(&self, c: usize, x: f64, dz: f64) -> Point3<f64> {
        let (y, h) = self.conductors[c];
        // A parabola (catenary to second order) with its low point 20 m past the laser station.
        let z = self.laser.z
            + h
            + 0.5 * self.sag_curvature * ((x - self.laser.x - 20.0).powi(2) - 400.0);
        Point3::new(x, y, z + dz)
    }

    /// The imaged centreline (distorted pixels, inside the image) and the true points.
    fn image(&self, c: usize, dz: impl Fn(f64) -> f64) -> Imaged {
        let mut px = Vec::new();
        let mut pts = Vec::new();
        for i in 0..4000 {
            let x = self.laser.x - 400.0 + 0.2 * i as f64;
            let p = self.point(c, x, dz(x));
            if let Some(q) = self.camera.project(&p) {
                // Strong lenses fold far-off-axis rays back into the image; only points in
                // the lens' one-to-one field are imaged.
                let c = self.camera.pose.world_to_camera(&p);
                let n = self.camera.intrinsics.normalize(q);
                let folded = (n[0] - c.x / c.z).abs() + (n[1] - c.y / c.z).abs() > 1e-9;
                if self.camera.intrinsics.contains(q) && !folded {
                    px.push(q);
                    pts.push(p);
                }
            }
        }
        (px, pts)
    }

    fn sensors(&self, range_m: f64) -> Sensors {
        let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
        Sensors {
            range_m: SensorTrack {
                t_s: t.clone(),
                value: vec![range_m; t.len()],
            },
            pitch_deg: SensorTrack {
                t_s: t.clone(),
                value: vec![self.camera.pose.pitch_rad().to_degrees(); t.len()],
            },
            yaw_deg: SensorTrack {
                t_s: t.clone(),
                value: vec![self.yaw_deg; t.len()],
            },
        }
    }

    fn range(&self) -> f64 {
        self.laser.coords.norm()
    }
}

fn solve(
    scene: &Scene,
    centrelines: &[Vec<Option<Vec<[f64; 2]>>>],
    config: &GeometryConfig,
    sensors: &Sensors,
) -> Result<ClipGeometry, GeometryError> {
    let n = centrelines.first().map_or(0, |c| c.len());
    let times: Vec<f64> = (0..n).map(|i| i as f64 * 0.04).collect();
    ClipGeometry::solve(
        &ClipInput {
            frame_times_s: &times,
            centrelines,
            intrinsics: &scene.camera.intrinsics,
            sensors,
        },
        config,
    )
}

fn distortion() -> Distortion {
    Distortion {
        k1: -0.12,
        k2: 0.05,
        p1: 3e-4,
        p2: -2e-4,
        k3: 0.0,
    }
}

/// Height of a mapped curve at station x (linear interpolation).
fn z_at(m: &[SpanPoint], x: f64) -> f64 {
    let i = m.iter().position(|p| p.x_m >= x).unwrap();
    let (a, b) = (m[i - 1], m[i]);
    a.z_m + (b.z_m - a.z_m) * (x - a.x_m) / (b.x_m - a.x_m)
}

fn max_error(scene: &Scene, mapped: &[SpanPoint], truth: &[Point3<f64>]) -> f64 {
    assert_eq!(mapped.len(), truth.len());
    mapped
        .iter()
        .zip(truth)
        .map(|(m, t)| ((m.x_m - (t.x - scene.laser.x)).powi(2) + (m.z_m - t.z).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

#[test]
fn span_plane_round_trip_is_exact() {
    for (pitch, yaw) in [(15.0, 0.0), (30.0, 0.0), (45.0, 20.0), (60.0, -30.0)] {
        let scene = Scene::new(pitch, yaw, 140.0, distortion());
        let (px, truth) = scene.image(0, |x| 0.7 * (x * 0.01).sin());
        assert!(
            px.len() > 100,
            "{pitch}/{yaw}: only {} points in view",
            px.len()
        );
        let tracks = vec![vec![Some(px.clone()); 3]];
        let cfg = GeometryConfig {
            span_azimuth_deg: Some(scene.span_azimuth_deg),
            ..Default::default()
        };
        let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
        let mapped = geo.map(0, 1, &px).unwrap();
        let e = max_error(&scene, &mapped, &truth);
        assert!(e < 1e-6, "pitch {pitch} yaw {yaw}: max error {e} m");
        assert!((geo.report().span.view_yaw_deg - yaw).abs() < 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    // Project with gallop-camera, map back with the span-plane mapping, compare.
    #[test]
    fn span_plane_round_trip_property(
        pitch in 8.0f64..72.0, yaw in -45.0f64..45.0, dist in 60.0f64..350.0,
        k1 in -0.25f64..0.25, k2 in -0.08f64..0.08, p1 in -0.002f64..0.002, p2 in -0.002f64..0.002,
        amp in 0.0f64..3.0,
    ) {
        let scene = Scene::new(pitch, yaw, dist, Distortion { k1, k2, p1, p2, k3: 0.0 });
        let (px, truth) = scene.image(0, |x| amp * (x * 0.02).cos());
        prop_assume!(px.len() > 20);
        let tracks = vec![vec![Some(px.clone())]];
        let cfg = GeometryConfig { span_azimuth_deg: Some(scene.span_azimuth_deg), ..Default::default() };
        let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
        let mapped = geo.map(0, 0, &px).unwrap();
        let e = max_error(&scene, &mapped, &truth);
        prop_assert!(e < 1e-5 * dist.max(100.0) / 100.0, "error {} m", e);
    }
}

#[test]
fn pixel_mapping_under_reads_by_the_cosine_of_elevation() {
    for pitch in [15.0f64, 30.0, 45.0, 60.0] {
        let scene = Scene::new(pitch, 0.0, 140.0, Distortion::default());
        let (a, _) = scene.image(0, |_| 0.0);
        let (b, _) = scene.image(0, |_| 1.0);
        let tracks = vec![vec![Some(a.clone()), Some(b.clone())]];
        let cfg = GeometryConfig {
            mapping: Mapping::Pixel,
            span_azimuth_deg: Some(scene.span_azimuth_deg),
            ..Default::default()
        };
        let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
        let dz = z_at(&geo.map(0, 1, &b).unwrap(), 0.0) - z_at(&geo.map(0, 0, &a).unwrap(), 0.0);
        let want = pitch.to_radians().cos();
        assert!(
            (dz - want).abs() < 0.02 * want,
            "pitch {pitch}: {dz} vs cos = {want}"
        );
    }
}

/// Three phases one above the other (vertical arrangement), images of several frames.
fn three_phase(scene: &mut Scene, frames: usize) -> (CentrelineTracks, Vec<Vec<Vec<Point3<f64>>>>) {
    scene.conductors = vec![
        (scene.conductors[0].0, 0.0),
        (scene.conductors[0].0, 7.0),
        (scene.conductors[0].0, -7.0),
    ];
    let mut tracks = vec![Vec::new(); 3];
    let mut truth = vec![Vec::new(); 3];
    for f in 0..frames {
        for c in 0..3 {
            let phase = f as f64 * 0.4 + c as f64;
            let (px, pts) = scene.image(c, |x| {
                1.0 * phase.sin() * (0.01 * (x - scene.laser.x)).cos()
            });
            tracks[c].push(Some(px));
            truth[c].push(pts);
        }
    }
    (tracks, truth)
}

#[test]
fn ipm_elt_recovers_the_span_in_both_views() {
    for (pitch, yaw) in [(30.0, 0.0), (30.0, 30.0), (50.0, 25.0)] {
        let mut scene = Scene::new(pitch, yaw, 150.0, distortion());
        let (tracks, truth) = three_phase(&mut scene, 12);
        let cfg = GeometryConfig {
            mapping: Mapping::IpmElt,
            span_azimuth_deg: Some(scene.span_azimuth_deg),
            ..Default::default()
        };
        let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
        let rep = geo.report().ipm.clone().unwrap();
        if yaw == 0.0 {
            assert_eq!(rep.pitch_source, ipm::PitchSource::Gimbal);
        } else {
            assert_eq!(
                rep.pitch_source,
                ipm::PitchSource::VanishingPoint,
                "{rep:?}"
            );
            // The paper's raw θ is off by the chord slope; the iteration removes most of it
            // (what is left comes from the phases' chords not being exactly parallel).
            let raw = (rep.paper_pitch_deg.unwrap() - pitch).abs();
            let fixed = (rep.pitch_deg - pitch).abs();
            assert!(
                fixed < 0.3 && fixed < raw / 3.0,
                "raw {raw}° fixed {fixed}°: {rep:?}"
            );
        }
        // Vertical displacement between two frames at the laser station: the quantity the
        // amplitude is built from.
        let f0 = geo.map(0, 0, tracks[0][0].as_ref().unwrap()).unwrap();
        let f5 = geo.map(0, 5, tracks[0][5].as_ref().unwrap()).unwrap();
        let at = |m: &[SpanPoint], pts: &[Point3<f64>]| {
            let i = m.iter().position(|p| p.x_m >= 0.0).unwrap();
            (m[i].z_m, pts[i].z)
        };
        let (z0, t0) = at(&f0, &truth[0][0]);
        let (z5, t5) = at(&f5, &truth[0][5]);
        let err = ((z5 - z0) - (t5 - t0)).abs();
        assert!(
            err < 0.01,
            "pitch {pitch} yaw {yaw}: displacement error {err} m"
        );
        // The IPM homography levels the camera: it maps the horizon's VP onto the virtual
        // horizon row c_y (or infinity when the VP is at infinity).
        let h = Homography {
            matrix: nalgebra::Matrix3::from_fn(|i, j| rep.homography[i][j]),
        };
        if let Some(vp) = geo.report().vanishing_point.as_ref().and_then(|v| v.pixel) {
            let q = h.apply_homogeneous(&nalgebra::Vector3::new(vp[0], vp[1], 1.0));
            // The chord's VP is off the horizon by its slope, so allow a few pixels.
            assert!(
                q.z.abs() < 1e-6 * q.norm()
                    || ((q.y / q.z) - scene.camera.intrinsics.cy).abs() < 30.0
            );
        }
    }
}

#[test]
fn vanishing_point_replaces_a_missing_span_azimuth() {
    let mut scene = Scene::new(35.0, 25.0, 150.0, distortion());
    let (tracks, truth) = three_phase(&mut scene, 30);
    let cfg = GeometryConfig::default();
    let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
    let span = &geo.report().span;
    assert_eq!(span.source, SpanSource::VanishingPoint);
    let err =
        vanishing::wrap_pi((span.azimuth_deg - scene.span_azimuth_deg).to_radians()).to_degrees();
    assert!(
        err.abs() < 0.2,
        "azimuth error {err}° (sigma {:?})",
        span.sigma_deg
    );
    let mapped = geo.map(1, 3, tracks[1][3].as_ref().unwrap()).unwrap();
    let e = max_error(&scene, &mapped, &truth[1][3]);
    assert!(e < 0.5, "max point error {e} m");
}

#[test]
fn one_conductor_cannot_replace_the_span_azimuth() {
    let scene = Scene::new(30.0, 20.0, 150.0, distortion());
    // A still conductor: every frame gives the same line, which fixes no direction.
    let tracks = vec![vec![Some(scene.image(0, |_| 0.0).0); 10]];
    let e = solve(
        &scene,
        &tracks,
        &GeometryConfig::default(),
        &scene.sensors(scene.range()),
    )
    .unwrap_err();
    assert!(matches!(e, GeometryError::VanishingPoint(_)), "{e}");
    assert!(e.to_string().contains("span_azimuth_deg"), "{e}");
}

#[test]
fn planes_of_other_conductors() {
    let mut scene = Scene::new(30.0, 10.0, 150.0, Distortion::default());
    scene.conductors = vec![(150.0, 0.0), (157.0, 1.0), (143.0, -1.0)];
    let imgs: Vec<Imaged> = (0..3).map(|c| scene.image(c, |_| 0.0)).collect();
    let tracks: CentrelineTracks = imgs.iter().map(|(p, _)| vec![Some(p.clone())]).collect();
    // Conductor 2's own range: along the ray through one of its pixels.
    let (px2, pts2) = &imgs[2];
    let k = px2.len() / 2;
    let cfg = GeometryConfig {
        span_azimuth_deg: Some(scene.span_azimuth_deg),
        planes: vec![
            PlaneSpec::Laser,
            PlaneSpec::OffsetFromLaser { offset_m: 7.0 },
            PlaneSpec::Range {
                range_m: pts2[k].coords.norm(),
                pixel_px: px2[k],
            },
        ],
        ..Default::default()
    };
    let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
    for (c, (px, pts)) in imgs.iter().enumerate() {
        let m = geo.map(c, 0, px).unwrap();
        assert!(max_error(&scene, &m, pts) < 1e-6, "conductor {c}");
    }
    assert!((geo.plane_offset_m(1) - 7.0).abs() < 1e-9);
    assert!((geo.plane_offset_m(2) + 7.0).abs() < 1e-6);
    assert!(geo.report().planes[1].basis.contains("assumed"));
    // A wrong assumption scales that conductor by the ratio of distances: here the same-plane
    // assumption for conductor 1 (really 7 m farther) shrinks its metres by 150/157.
    let cfg2 = GeometryConfig {
        planes: Vec::new(),
        ..cfg
    };
    let geo2 = solve(&scene, &tracks, &cfg2, &scene.sensors(scene.range())).unwrap();
    let m = geo2.map(1, 0, &imgs[1].0).unwrap();
    let ratio = m[0].z_m / imgs[1].1[0].z;
    assert!((ratio - 150.0 / 157.0).abs() < 1e-6, "{ratio}");
    assert!(geo2
        .report()
        .warnings
        .iter()
        .any(|w| w.contains("vertical arrangement")));
}

#[test]
fn perturbations_move_the_plane() {
    let scene = Scene::new(40.0, 0.0, 150.0, Distortion::default());
    let (a, _) = scene.image(0, |_| 0.0);
    let (b, _) = scene.image(0, |_| 2.0);
    let tracks = vec![vec![Some(a.clone()), Some(b.clone())]];
    let cfg = GeometryConfig {
        span_azimuth_deg: Some(scene.span_azimuth_deg),
        ..Default::default()
    };
    let geo = solve(&scene, &tracks, &cfg, &scene.sensors(scene.range())).unwrap();
    let amp = |g: &ClipGeometry| {
        z_at(&g.map(0, 1, &b).unwrap(), 0.0) - z_at(&g.map(0, 0, &a).unwrap(), 0.0)
    };
    assert!((amp(&geo) - 2.0).abs() < 1e-6);
    let r = scene.range();
    let p = geo
        .perturbed(&Perturbation {
            range_offset_m: 1.0,
            ..Default::default()
        })
        .unwrap();
    assert!((amp(&p) / 2.0 - (r + 1.0) / r).abs() < 1e-6, "{}", amp(&p));
    let q = geo
        .perturbed(&Perturbation {
            pitch_offset_rad: 1e-3,
            ..Default::default()
        })
        .unwrap();
    assert!((amp(&q) - 2.0).abs() > 1e-6 && (amp(&q) - 2.0).abs() < 0.02);
    let scale = geo.vertical_scale_m_per_px(0, 0, a[40]).unwrap();
    // ~ range / f / cos(elevation) for a point near the axis.
    let expect = r / scene.camera.intrinsics.fy / 40f64.to_radians().cos();
    assert!((scale / expect - 1.0).abs() < 0.05, "{scale} vs {expect}");
}

#[test]
fn bad_inputs_are_named() {
    let scene = Scene::new(30.0, 0.0, 150.0, Distortion::default());
    let (a, _) = scene.image(0, |_| 0.0);
    let tracks = vec![vec![Some(a.clone()); 4]];
    let cfg = GeometryConfig {
        span_azimuth_deg: Some(scene.span_azimuth_deg),
        ..Default::default()
    };
    let mut s = scene.sensors(scene.range());
    s.range_m.value[3] = -2.0;
    let e = solve(&scene, &tracks, &cfg, &s).unwrap_err();
    assert!(e.to_string().contains("range_m = -2"), "{e}");
    let mut s = scene.sensors(scene.range());
    s.range_m.t_s = vec![100.0];
    s.range_m.value = vec![150.0];
    let e = solve(&scene, &tracks, &cfg, &s).unwrap_err();
    assert!(matches!(e, GeometryError::NoRangeSamples { .. }), "{e}");
    let mut s = scene.sensors(scene.range());
    s.pitch_deg.value.iter_mut().for_each(|v| *v = 89.5);
    let e = solve(&scene, &tracks, &cfg, &s).unwrap_err();
    assert!(e.to_string().contains("pitch_deg = 89.5"), "{e}");
    let short = vec![vec![Some(a.clone()); 3], vec![None; 2]];
    let e = solve(&scene, &short, &cfg, &scene.sensors(scene.range())).unwrap_err();
    assert!(
        e.to_string()
            .contains("conductor 1: 2 centreline entries for 3"),
        "{e}"
    );
    let e = solve(&scene, &[], &cfg, &scene.sensors(scene.range())).unwrap_err();
    assert_eq!(e, GeometryError::NoConductors);
    let bad = GeometryConfig {
        laser_conductor: 3,
        ..cfg.clone()
    };
    let e = solve(&scene, &tracks, &bad, &scene.sensors(scene.range())).unwrap_err();
    assert!(e.to_string().contains("laser conductor index 3"), "{e}");
    // Facing away from the span: the laser point lies behind the camera.
    let away = GeometryConfig {
        span_azimuth_deg: Some(scene.span_azimuth_deg + 180.0),
        ..cfg
    };
    let e = solve(&scene, &tracks, &away, &scene.sensors(scene.range())).unwrap_err();
    assert!(e.to_string().contains("behind the camera"), "{e}");
}

#[test]
fn angle_gaps_drop_frames() {
    let scene = Scene::new(30.0, 0.0, 150.0, Distortion::default());
    let (a, _) = scene.image(0, |_| 0.0);
    let n = 100;
    let tracks = vec![vec![Some(a.clone()); n]];
    let times: Vec<f64> = (0..n).map(|i| i as f64 * 0.04).collect();
    let mut s = scene.sensors(scene.range());
    // Angles only up to 1 s, then from 3 s: a 2 s gap.
    for tr in [&mut s.pitch_deg, &mut s.yaw_deg] {
        let keep: Vec<usize> = (0..tr.t_s.len())
            .filter(|&i| tr.t_s[i] <= 1.0 || tr.t_s[i] >= 3.0)
            .collect();
        tr.t_s = keep.iter().map(|&i| tr.t_s[i]).collect();
        tr.value = keep.iter().map(|&i| tr.value[i]).collect();
    }
    let geo = ClipGeometry::solve(
        &ClipInput {
            frame_times_s: &times,
            centrelines: &tracks,
            intrinsics: &scene.camera.intrinsics,
            sensors: &s,
        },
        &GeometryConfig {
            span_azimuth_deg: Some(scene.span_azimuth_deg),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(geo.report().frames_without_attitude > 20);
    assert!(geo.map(0, 50, &a).is_none());
    assert!(geo.map(0, 10, &a).is_some());
}
