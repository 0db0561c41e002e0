//! End-to-end checks of the evaluation on short clips (the full tables come from
//! `gallop eval`, not from tests).

use crate::clip::{eval_clip, Backend, Variant};
use crate::error::{EvalError, RequestError, TruthError};
use crate::operator::TapError;
use crate::options::EvalOptions;
use crate::plan::{ablation_variants, EvalRequest, Plan};
use crate::source::{ClipSpec, OpenClip};
use gallop_pipeline::RunConfig;
use gallop_segment::LineConfig;

fn default_variant() -> Variant {
    Variant {
        name: "line (default)".into(),
        backend: Backend::Line(LineConfig::default()),
        config: RunConfig::default(),
        tap_error: TapError::Random { max_px: 10.0 },
    }
}

fn preset(name: &str, frames: usize) -> ClipSpec {
    ClipSpec::Preset {
        name: name.into(),
        seed: 1,
        frames: Some(frames),
        sets: Vec::new(),
    }
}

#[test]
fn a_short_clip_scores_within_sane_bounds() {
    let single = Variant {
        name: "single".into(),
        backend: Backend::Line(LineConfig::single_frame()),
        ..default_variant()
    };
    let opts = EvalOptions {
        prompt_taps: 10,
        ..EvalOptions::default()
    };
    let e = eval_clip(
        &preset("table5-30", 40),
        &[default_variant(), single],
        &opts,
    )
    .unwrap();
    // 25 -> 12.5 fps: every second frame.
    assert_eq!((e.video_frames, e.analysed_frames), (40, 20));
    assert!(e.masks);
    let p = e.prompt.as_ref().unwrap();
    assert_eq!(p.taps, 10);
    assert!(p.hits >= 9, "prompt hits {}/10", p.hits);
    assert_eq!(e.runs.len(), 2);
    for r in &e.runs {
        assert!(r.error.is_none(), "{}: {:?}", r.variant, r.error);
        assert_eq!(r.conductors.len(), 1);
        let c = &r.conductors[0];
        assert_eq!((c.frames, c.visible_frames), (20, 20));
        let tol = c.iou_tolerant.unwrap();
        let raw = c.iou.unwrap();
        assert!(
            (0.0..=1.0).contains(&tol),
            "{}: tolerant IoU {tol}",
            r.variant
        );
        assert!(raw <= tol + 1e-12, "raw {raw} > tolerant {tol}");
        assert_eq!(c.id_switches, 0);
        if r.variant == "single" {
            // Without memory every frame restarts from the frame-0 taps; the conductor
            // gallops about 110 px here, out of the 40 px adsorption radius, so the
            // baseline loses it for part of the clip: the lost frames are counted and cost
            // IoU (a lost frame scores 0).
            assert!(!c.track_success && !c.lost_ranges.is_empty());
            assert!(c.tracked_visible_frames < c.visible_frames);
            assert!(tol < 0.95);
            continue;
        }
        // The 2.3 px conductor of table5-30 on a clear sky: the tracker holds it.
        assert!(c.track_success, "{}: lost {:?}", r.variant, c.lost_ranges);
        assert!(tol > 0.9, "tolerant IoU {tol}");
        assert!(c.centreline_distance_px.unwrap() < 1.0);
        assert!(c.jitter_px.unwrap() < 0.5);
        // 40 frames (1.6 s) hold less than one 0.5 Hz cycle: amplitude is not measurable,
        // and says why instead of giving a number.
        assert!(c.amplitude_m.measured.is_none());
        assert!(c
            .amplitude_m
            .reason
            .as_deref()
            .is_some_and(|r| !r.is_empty()));
        assert!(c.amplitude_m.truth > 0.0);
    }
}

#[test]
fn a_capture_folder_scores_exactly_like_the_same_preset_in_memory() {
    let spec = preset("crossing", 8);
    let ClipSpec::Preset {
        name, seed, frames, ..
    } = &spec
    else {
        unreachable!()
    };
    let scene = gallop_sim::Scene::compose(Some(name), None, Some(*seed), *frames, &[]).unwrap();
    let sim = gallop_sim::Simulation::new(&scene).unwrap();
    let dir = tempfile::tempdir().unwrap();
    gallop_sim::write_capture(
        &sim,
        dir.path(),
        &gallop_sim::WriteOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    let opts = EvalOptions {
        prompt_taps: 4,
        ..EvalOptions::default()
    };
    let v = [default_variant()];
    let mem = eval_clip(&spec, &v, &opts).unwrap();
    let disk = eval_clip(
        &ClipSpec::Capture {
            dir: dir.path().to_path_buf(),
        },
        &v,
        &opts,
    )
    .unwrap();
    assert_eq!(mem.analysed_frames, 4);
    assert_eq!(mem.analysed_frames, disk.analysed_frames);
    assert_eq!(mem.prompt, disk.prompt);
    let (a, b) = (&mem.runs[0], &disk.runs[0]);
    assert_eq!(a.conductors.len(), 2);
    assert_eq!(a.conductors, b.conductors);
    assert_eq!(a.pairs, b.pairs);
    assert!(a.conductors.iter().all(|c| c.iou_tolerant.is_some()));
}

#[test]
fn a_capture_without_truth_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let err = eval_clip(
        &ClipSpec::Capture {
            dir: dir.path().join("nope"),
        },
        &[default_variant()],
        &EvalOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("nope"), "{err}");
}

#[test]
fn a_capture_folder_without_truth_json_says_so_by_kind() {
    // A capture `gallop measure` reads but `gallop eval` cannot score: the caller can tell
    // it from a bad capture and suggest `gallop simulate`.
    let scene = gallop_sim::Scene::compose(Some("crossing"), None, Some(1), Some(2), &[]).unwrap();
    let sim = gallop_sim::Simulation::new(&scene).unwrap();
    let dir = tempfile::tempdir().unwrap();
    gallop_sim::write_capture(
        &sim,
        dir.path(),
        &gallop_sim::WriteOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    std::fs::remove_file(dir.path().join(gallop_capture::names::TRUTH)).unwrap();
    let err = eval_clip(
        &ClipSpec::Capture {
            dir: dir.path().to_path_buf(),
        },
        &[default_variant()],
        &EvalOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(&err, EvalError::Truth(TruthError::Missing { dir: d }) if d == dir.path()),
        "{err:?}"
    );
}

#[test]
fn plans_share_clips_and_runs_and_check_names() {
    let req = EvalRequest {
        presets: Some(vec!["lianyungang".into(), "occlusion-30".into()]),
        ..EvalRequest::default()
    };
    let plan = Plan::new(&req).unwrap();
    // Table 3, Table 4 and the parameter table share the two clips.
    assert_eq!(plan.jobs.len(), 2);
    let conditions = plan.conditions.as_ref().unwrap();
    assert_eq!(conditions.len(), 2);
    let err = Plan::new(&EvalRequest {
        presets: Some(vec!["lianyungan".into()]),
        ..EvalRequest::default()
    })
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("lianyungan") && err.contains("lianyungang"),
        "{err}"
    );
    assert!(matches!(
        Plan::new(&EvalRequest {
            seeds: 0,
            ..EvalRequest::default()
        }),
        Err(EvalError::Request(RequestError::NoSeeds))
    ));
    // The preset-only tables refuse capture folders rather than leave them out unscored.
    for (intervals, ablation, option) in [(true, false, "--intervals"), (false, true, "--ablation")]
    {
        let err = Plan::new(&EvalRequest {
            intervals,
            ablation,
            captures: vec!["field/span-7".into()],
            ..EvalRequest::default()
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains(option) && err.contains("field/span-7"),
            "{err}"
        );
    }
    // The coverage run: the parameter table alone, on the default variant only.
    let plan = Plan::new(&EvalRequest {
        presets: Some(vec!["lianyungang".into()]),
        intervals: true,
        ..EvalRequest::default()
    })
    .unwrap();
    assert!(plan.methods.is_none() && plan.conditions.is_none());
    assert_eq!(
        plan.params.as_deref(),
        Some(&["lianyungang".to_string()][..])
    );
    assert_eq!(plan.jobs.len(), 1);
    assert_eq!(plan.jobs[0].variants.len(), 1);
    // ... with the camera clock off by what the frequency interval allows for, which the
    // other tables leave exact; and it reaches the simulated recording.
    let ClipSpec::Preset { sets, .. } = &plan.jobs[0].clip else {
        panic!("{:?}", plan.jobs[0].clip)
    };
    assert_eq!(sets, &crate::plan::instrument_error_sets());
    let clip = OpenClip::open(&plan.jobs[0].clip).unwrap();
    let noise = gallop_signal::uncertainty::NoiseModel::default();
    assert_eq!(clip.scene.recording.clock_sigma_ppm, noise.clock_ppm);
    let sensors = &clip.scene.sensors;
    assert_eq!(sensors.range_bias_sigma_m, noise.range_bias_sigma_m);
    assert_eq!(sensors.angle_bias_sigma_deg, noise.angle_bias_sigma_deg);
    assert_eq!(
        sensors.span_azimuth_survey_sigma_deg,
        noise.span_azimuth_sigma_deg
    );
    assert_eq!((sensors.pitch_bias_deg, sensors.yaw_bias_deg), (0.0, 0.0));
    let plain = Plan::new(&EvalRequest {
        presets: Some(vec!["lianyungang".into()]),
        ..EvalRequest::default()
    })
    .unwrap();
    assert!(plain
        .jobs
        .iter()
        .all(|j| matches!(&j.clip, ClipSpec::Preset { sets, .. } if sets.is_empty())));
    // Ablation rows equal to the default (N = 6, Z = 3) are one run.
    let rows = ablation_variants(&EvalRequest::default());
    let keys: std::collections::HashSet<String> = rows.iter().map(|v| v.key()).collect();
    assert_eq!(rows.len(), 23);
    assert_eq!(keys.len(), 21);
}

#[test]
fn a_clip_reports_its_start_and_every_analysed_frame() {
    use crate::clip::{eval_clip_observed, EvalProgress};
    use std::sync::Mutex;
    let seen = Mutex::new(Vec::new());
    let opts = EvalOptions {
        prompt_taps: 0,
        ..EvalOptions::default()
    };
    eval_clip_observed(
        &preset("table5-30", 12),
        &[default_variant()],
        &opts,
        &|p| {
            let e = match p {
                EvalProgress::Started { frames, .. } => (0, frames),
                EvalProgress::Frame { done, frames, .. } => (done, frames),
                other => panic!("a clip alone reports no {other:?}"),
            };
            seen.lock().unwrap().push(e);
        },
    )
    .unwrap();
    // 12 frames at 25 fps analysed at 12.5 fps: 6, announced first, then one by one.
    let want: Vec<(usize, usize)> = (0..=6).map(|d| (d, 6)).collect();
    assert_eq!(seen.into_inner().unwrap(), want);
}
