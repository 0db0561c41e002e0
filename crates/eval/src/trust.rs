//! The trust table of `gallop eval --trust`: nominal runs on clean presets and off-nominal runs
//! built from what field crews get wrong (taps on trees or in the wrong order, logs in the
//! wrong unit, a wrong span azimuth, a flipped yaw, sensors covering part of the clip). Each
//! case is simulated to disk, damaged as a crew would damage it, and measured through the
//! same path as `gallop measure` (capture reader, [`gallop_pipeline::measure_capture`], the
//! report); every value is then classed against the truth:
//!
//! - **ok, right**: status ok and within the tolerance (amplitude max(0.05 m, 3 %), frequency
//!   0.01 Hz, spacing 0.2 m);
//! - **ok, WRONG**: status ok but outside the tolerance: a silently wrong number, the defect;
//! - **flagged**: suspect or not measurable, with the reason codes;
//! - a run that ends in an error (a tap refused, say) gives no number at all, which is fine.
//!
//! Targets: no value ok and wrong anywhere; on the nominal cases at least 95 % of the values ok.

use crate::operator::{Operator, Sighting};
use gallop_capture::truth::Truth;
use gallop_capture::{names, Capture};
use gallop_pipeline::{measure_capture, report_of, RunConfig};
use gallop_report::report::{AlarmThresholds, Report};
use gallop_segment::{LineConfig, LineFactory};
use gallop_signal::Status;
use gallop_sim::{write_capture, Scene, Simulation, WriteOptions};
use serde::Serialize;
use std::path::Path;

/// How a case damages the capture or the taps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Damage {
    /// None: the nominal run.
    None,
    /// None done here: the preset itself shakes the camera.
    Shaken,
    /// `range_m` multiplied (1000: millimetres, 100: centimetres).
    RangeScale(f64),
    /// `pitch_deg` written in radians.
    PitchRadians,
    /// `yaw_deg` with its sign flipped.
    YawFlipped,
    /// `span_azimuth_deg` off by this many degrees.
    AzimuthOff(f64),
    /// `sensors.csv` keeps only the first share of the clip.
    SensorsFirst(f64),
    /// The taps in reverse order (spatial outputs must not change).
    TapsReversed,
    /// An extra tap at this pixel (on a tree, the sky, ...), after the operator's.
    ExtraTap([f64; 2]),
    /// Only this tap, instead of the operator's (a tap next to a tree or a cloud edge).
    OnlyTap([f64; 2]),
    /// A second tap on the operator's first conductor, 3 px along it.
    TwoOnOne,
}

/// One case of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    /// A short name.
    pub name: String,
    /// Simulator preset.
    pub preset: String,
    /// Clip length, frames.
    pub frames: usize,
    /// What is damaged.
    pub damage: Damage,
}

impl Case {
    fn new(name: &str, preset: &str, frames: usize, damage: Damage) -> Self {
        Case {
            name: name.into(),
            preset: preset.into(),
            frames,
            damage,
        }
    }

    /// Whether it is a nominal case (the no-cry-wolf target counts these).
    pub fn nominal(&self) -> bool {
        self.damage == Damage::None
    }
}

/// The default cases: the clean presets nominally, a shaking camera, and the misuses
/// on lianyungang and huaian.
pub fn default_cases() -> Vec<Case> {
    let n = 400;
    let mut c: Vec<Case> = ["lianyungang", "huaian", "table5-30", "night", "close-range"]
        .iter()
        .map(|p| Case::new(&format!("{p} nominal"), p, n, Damage::None))
        .collect();
    let l = "lianyungang";
    c.extend([
        // The tripod rocks in the wind (0.03 deg RMS): not a clean scene.
        Case::new("camera shake (suqian)", "suqian", n, Damage::Shaken),
        Case::new("range in mm", l, n, Damage::RangeScale(1000.0)),
        Case::new("range in cm", l, n, Damage::RangeScale(100.0)),
        Case::new("pitch in radians", l, n, Damage::PitchRadians),
        Case::new("yaw sign flipped", l, n, Damage::YawFlipped),
        Case::new("span azimuth +10 deg", l, n, Damage::AzimuthOff(10.0)),
        Case::new("span azimuth -20 deg", l, n, Damage::AzimuthOff(-20.0)),
        Case::new("sensors cover 70 %", l, n, Damage::SensorsFirst(0.7)),
        Case::new("taps in reverse order", l, n, Damage::TapsReversed),
        Case::new("two taps on one conductor", l, n, Damage::TwoOnOne),
        Case::new(
            "tap near a tree",
            "huaian",
            250,
            Damage::OnlyTap([1000.0, 554.0]),
        ),
        Case::new(
            "extra tap on a tree",
            "huaian",
            250,
            Damage::ExtraTap([950.0, 620.0]),
        ),
        Case::new(
            "extra tap on the sky",
            l,
            n,
            Damage::ExtraTap([300.0, 220.0]),
        ),
    ]);
    c
}

/// How one value came out.
#[derive(Debug, Clone, Serialize)]
pub struct ValueOutcome {
    /// `A amplitude_m`, `A-B min_spacing_m`, ...
    pub value: String,
    /// Measured value (none when not measurable).
    pub measured: Option<f64>,
    /// The truth.
    pub truth: f64,
    /// Its status.
    pub status: Status,
    /// Whether it is within the tolerance.
    pub right: bool,
    /// The reason codes behind a status other than ok.
    pub codes: Vec<String>,
}

/// One case's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct CaseOutcome {
    /// The case.
    pub case: Case,
    /// The run's error, when it ended in one (no number reported).
    pub error: Option<String>,
    /// Every value with a truth.
    pub values: Vec<ValueOutcome>,
}

impl CaseOutcome {
    /// Values reported ok but outside the tolerance.
    pub fn silently_wrong(&self) -> usize {
        self.values
            .iter()
            .filter(|v| v.status == Status::Ok && !v.right)
            .count()
    }

    /// Values reported ok.
    pub fn ok(&self) -> usize {
        self.values
            .iter()
            .filter(|v| v.status == Status::Ok)
            .count()
    }
}

/// Whether `measured` is within the tolerance of `truth` for `kind`.
pub fn within_tolerance(kind: &str, measured: f64, truth: f64) -> bool {
    let err = (measured - truth).abs();
    match kind {
        "amplitude_m" => err <= (0.03 * truth.abs()).max(0.05),
        "frequency_hz" => err <= 0.01,
        _ => err <= 0.2,
    }
}

/// Runs one case in a scratch folder under `scratch`.
pub fn run_case(case: &Case, scratch: &Path, seed: u64) -> Result<CaseOutcome, String> {
    let scene = Scene::compose(Some(&case.preset), None, Some(seed), Some(case.frames), &[])
        .map_err(|e| e.to_string())?;
    let sim = Simulation::new(&scene).map_err(|e| e.to_string())?;
    let dir = scratch.join(case.name.replace(' ', "-"));
    let opts = WriteOptions {
        overwrite: true,
        masks: false,
        ..WriteOptions::default()
    };
    write_capture(&sim, &dir, &opts, &mut |_, _| {}).map_err(|e| e.to_string())?;
    damage_files(&dir, case.damage)?;
    let op = Operator::demo(6.0).taps(&Sighting::of_simulation(&sim));
    let mut taps = op.taps.clone();
    let mut ids = op.conductors.clone();
    let mut laser = op.laser_tap.unwrap_or(0);
    let mut offsets = op.plane_offsets_m.clone();
    match case.damage {
        Damage::TapsReversed => {
            taps.clicks_px.reverse();
            ids.reverse();
            offsets.reverse();
            laser = taps.clicks_px.len() - 1 - laser;
        }
        Damage::ExtraTap(p) => {
            taps.clicks_px.push(p);
            ids.push(usize::MAX);
            offsets.push(0.0);
        }
        Damage::OnlyTap(p) => {
            taps.clicks_px = vec![p];
            // The tap meant the nearest true conductor on frame 0.
            let near = op
                .conductors
                .iter()
                .zip(&op.on_line_px)
                .min_by(|a, b| {
                    let d = |q: &[f64; 2]| (q[1] - p[1]).abs();
                    d(a.1).total_cmp(&d(b.1))
                })
                .map(|(&id, _)| id)
                .unwrap_or(0);
            ids = vec![near];
            offsets = vec![0.0];
            laser = 0;
        }
        Damage::TwoOnOne => {
            let p = taps.clicks_px[0];
            taps.clicks_px.insert(1, [p[0] + 3.0, p[1]]);
            ids.insert(1, ids[0]);
            offsets.insert(1, offsets[0]);
            if laser >= 1 {
                laser += 1;
            }
        }
        _ => {}
    }
    let capture = Capture::open(&dir).map_err(|e| e.to_string())?;
    let truth = Truth::read(&dir.join(names::TRUTH)).map_err(|e| e.to_string())?;
    let mut config = RunConfig::default();
    let g = &mut config.measure.geometry;
    g.laser_conductor = laser;
    g.span_azimuth_deg = capture.meta.span_azimuth_deg;
    g.planes = gallop_geometry::PlaneSpec::from_offsets(&offsets, laser);
    let factory = Box::new(LineFactory::new(LineConfig::default()));
    let outcome = measure_capture(&capture, factory, taps, config, &mut [], &mut |_, _| {});
    let _ = std::fs::remove_dir_all(&dir);
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            return Ok(CaseOutcome {
                case: case.clone(),
                error: Some(e.to_string()),
                values: Vec::new(),
            })
        }
    };
    let report = report_of(
        &outcome,
        &dir,
        serde_json::Value::Null,
        &AlarmThresholds::default(),
    );
    Ok(CaseOutcome {
        case: case.clone(),
        error: None,
        values: score(&report, &truth, &ids),
    })
}

/// Every value of `report` with a truth (`ids[tap]`: the scene conductor each tap is on).
fn score(report: &Report, truth: &Truth, ids: &[usize]) -> Vec<ValueOutcome> {
    let mut out = Vec::new();
    let codes = |q: &gallop_signal::Quality, v: &str| -> Vec<String> {
        q.reasons_for(v).map(|r| r.code.clone()).collect()
    };
    for c in &report.conductors {
        let Some(t) = ids.get(c.tap).and_then(|&id| truth.conductors.get(id)) else {
            // A tap on no conductor: any ok value it has is wrong by definition.
            for (v, m) in [
                ("amplitude_m", c.amplitude_m),
                ("frequency_hz", c.frequency_hz),
            ] {
                let status = c.quality.of(v);
                out.push(ValueOutcome {
                    value: format!("{} {v} (not a conductor)", c.name),
                    measured: m,
                    truth: f64::NAN,
                    status,
                    right: false,
                    codes: codes(&c.quality, v),
                });
            }
            continue;
        };
        for (v, m, tv) in [
            ("amplitude_m", c.amplitude_m, t.amplitude_m),
            ("frequency_hz", c.frequency_hz, t.frequency_hz),
        ] {
            out.push(ValueOutcome {
                value: format!("{} {v}", c.name),
                measured: m,
                truth: tv,
                status: c.quality.of(v),
                right: m.is_some_and(|m| within_tolerance(v, m, tv)),
                codes: codes(&c.quality, v),
            });
        }
    }
    for p in &report.pairs {
        let (Some(&a), Some(&b)) = (ids.get(p.taps[0]), ids.get(p.taps[1])) else {
            continue;
        };
        let Some(s) = truth.spacing(a, b) else {
            continue;
        };
        let v = "min_spacing_m";
        out.push(ValueOutcome {
            value: format!("{}-{} {v}", p.conductors[0], p.conductors[1]),
            measured: p.min_spacing_m,
            truth: s.min_spacing_m,
            status: p.quality.of(v),
            right: p
                .min_spacing_m
                .is_some_and(|m| within_tolerance(v, m, s.min_spacing_m)),
            codes: codes(&p.quality, v),
        });
    }
    out
}

/// Rewrites the capture's files as the damage says.
fn damage_files(dir: &Path, damage: Damage) -> Result<(), String> {
    let edit_csv = |f: &dyn Fn(&mut Vec<String>, f64, f64)| -> Result<(), String> {
        let path = dir.join(names::SENSORS);
        let text = std::fs::read_to_string(&path).map_err(|e| e.to_string())?;
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let t_end = lines
            .iter()
            .skip(1)
            .filter_map(|l| l.split(',').next()?.parse::<f64>().ok())
            .fold(0.0, f64::max);
        for line in lines.iter_mut().skip(1) {
            let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
            let t = cells[0].parse::<f64>().unwrap_or(0.0);
            f(&mut cells, t, t_end);
            *line = cells.join(",");
        }
        lines.retain(|l| !l.is_empty());
        std::fs::write(&path, lines.join("\n") + "\n").map_err(|e| e.to_string())
    };
    let scale = |cell: &mut String, f: &dyn Fn(f64) -> f64| {
        if let Ok(v) = cell.parse::<f64>() {
            *cell = format!("{}", f(v));
        }
    };
    match damage {
        Damage::RangeScale(k) => edit_csv(&|c, _, _| scale(&mut c[1], &|v| v * k)),
        Damage::PitchRadians => edit_csv(&|c, _, _| scale(&mut c[2], &|v| v.to_radians())),
        Damage::YawFlipped => edit_csv(&|c, _, _| scale(&mut c[3], &|v| -v)),
        Damage::SensorsFirst(share) => edit_csv(&|c, t, end| {
            if t > share * end {
                c.clear();
            }
        }),
        Damage::AzimuthOff(d) => {
            let path = dir.join(names::META);
            let text = std::fs::read_to_string(&path).map_err(|e| e.to_string())?;
            let mut meta: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| e.to_string())?;
            if let Some(a) = meta["span_azimuth_deg"].as_f64() {
                meta["span_azimuth_deg"] = serde_json::json!(a + d);
            }
            std::fs::write(&path, meta.to_string()).map_err(|e| e.to_string())
        }
        _ => Ok(()),
    }
}

/// The table, with the targets.
pub fn to_text(outcomes: &[CaseOutcome]) -> String {
    use std::fmt::Write;
    let mut s = String::from(
        "Trust: every value against the truth (tolerance: amplitude max(0.05 m, 3 %), frequency 0.01 Hz, spacing 0.2 m)\n",
    );
    let _ = writeln!(
        s,
        "{:<28} {:>6} {:>9} {:>7} {:>8}  flagged with",
        "case", "values", "ok right", "ok WRONG", "flagged"
    );
    let (mut wrong, mut nominal_ok, mut nominal_all) = (0, 0, 0);
    for o in outcomes {
        let n = o.values.len();
        let ok_right = o
            .values
            .iter()
            .filter(|v| v.status == Status::Ok && v.right)
            .count();
        let bad = o.silently_wrong();
        wrong += bad;
        if o.case.nominal() {
            nominal_ok += o.ok();
            nominal_all += n;
        }
        let mut codes: Vec<String> = o.values.iter().flat_map(|v| v.codes.clone()).collect();
        codes.sort();
        codes.dedup();
        let flagged = o.values.iter().filter(|v| v.status != Status::Ok).count();
        let tail = match &o.error {
            Some(e) => format!("refused: {}", e.chars().take(90).collect::<String>()),
            None => codes.join(", "),
        };
        let _ = writeln!(
            s,
            "{:<28} {:>6} {:>9} {:>7} {:>8}  {}",
            o.case.name, n, ok_right, bad, flagged, tail
        );
        for v in o
            .values
            .iter()
            .filter(|v| v.status == Status::Ok && !v.right)
        {
            let _ = writeln!(
                s,
                "    WRONG: {} = {:?} against {:.4}",
                v.value, v.measured, v.truth
            );
        }
    }
    let share = if nominal_all > 0 {
        100.0 * nominal_ok as f64 / nominal_all as f64
    } else {
        0.0
    };
    let _ = writeln!(
        s,
        "targets: values ok but wrong: {wrong} (0 allowed) {}; nominal values ok: {share:.1} % (>= 95 %) {}",
        if wrong == 0 { "PASS" } else { "FAIL" },
        if share >= 95.0 { "PASS" } else { "FAIL" }
    );
    s
}

/// Whether the table meets its targets.
pub fn passes(outcomes: &[CaseOutcome]) -> bool {
    let wrong: usize = outcomes.iter().map(CaseOutcome::silently_wrong).sum();
    let (ok, all) = outcomes
        .iter()
        .filter(|o| o.case.nominal())
        .fold((0, 0), |(a, b), o| (a + o.ok(), b + o.values.len()));
    wrong == 0 && all > 0 && ok as f64 >= 0.95 * all as f64
}
