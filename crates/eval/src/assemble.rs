//! From the clips' results to the tables and the targets with PASS/FAIL: one function
//! per table, in the order the targets are checked (which is the order they are printed).

use crate::clip::{eval_jobs, ClipEval, Progress, RunEval, Variant};
use crate::error::EvalError;
use crate::plan::{EvalRequest, Plan};
use crate::prompt::PromptAccuracy;
use crate::score::{ConductorEval, ParamError};
use crate::source::ClipSpec;
use crate::tables::{
    fmt_opt, mean, AblationBlock, AblationRow, ConditionRow, EvalReport, MethodRow, MethodsBlock,
    ParamRow, PromptRow, TargetCheck,
};
use gallop_contour::ContourConfig;
use gallop_signal::Status;
use std::collections::HashSet;
use std::fmt::Write;
use std::path::PathBuf;

/// Runs the plan and assembles the tables.
pub fn evaluate(req: &EvalRequest, progress: &Progress<'_>) -> Result<EvalReport, EvalError> {
    let plan = Plan::new(req)?;
    let results = eval_jobs(&plan.jobs, &req.options, progress);
    let mut clips = Vec::new();
    let mut failed_clips = Vec::new();
    for (job, r) in plan.jobs.iter().zip(results) {
        match r {
            Ok(c) => clips.push(c),
            Err(e) => failed_clips.push(format!("{}: {e}", job.clip)),
        }
    }
    Ok(assemble(&plan, req, clips, failed_clips))
}

fn is_close_range(preset: &str) -> bool {
    preset.starts_with("close-range")
}

fn clip_of<'a>(clips: &'a [ClipEval], name: &str, seed: u64) -> Option<&'a ClipEval> {
    clips.iter().find(|c| {
        matches!(&c.clip, ClipSpec::Preset { name: n, .. } if n == name) && c.seed == seed
    })
}

/// The targets, each (target, scope) checked once, in the order first checked.
#[derive(Default)]
struct Targets {
    checks: Vec<TargetCheck>,
    seen: HashSet<(String, String)>,
}

impl Targets {
    fn check(&mut self, target: &str, scope: String, value: String, pass: bool) {
        if self.seen.insert((target.to_string(), scope.clone())) {
            self.checks.push(TargetCheck {
                target: target.to_string(),
                scope,
                value,
                pass,
            });
        }
    }

    /// The mask, identity and jitter targets of the default backend on one clip (Table 3 and
    /// Table 4 share them).
    fn masks(&mut self, dkey: &str, preset: &str, seed: u64, c: &ClipEval) {
        let (occluded, crossing) = (preset.starts_with("occlusion"), preset == "crossing");
        let Some(r) = c.run(dkey) else {
            return;
        };
        let row = MethodRow::of("default", r);
        let scope = format!("{preset} seed {seed} (worst conductor)");
        if c.masks {
            let (want, what) = if occluded || crossing {
                (0.90, "tolerant IoU >= 0.90 (30 % occlusion, crossings)")
            } else {
                (0.95, "tolerant IoU >= 0.95 without occlusion")
            };
            let v = row.iou_tolerant_worst;
            self.check(
                what,
                scope.clone(),
                fmt_opt(v, 3),
                v.is_some_and(|v| v >= want),
            );
            if is_close_range(preset) {
                let v = row.iou_worst;
                self.check(
                    "raw IoU >= 0.95 on close-range (3-8 px conductors)",
                    scope.clone(),
                    fmt_opt(v, 3),
                    v.is_some_and(|v| v >= 0.95),
                );
            }
        }
        self.check(
            "0 ID switches per 500 frames",
            format!("{preset} seed {seed}"),
            format!("{:.1}", row.id_switches_per_500),
            row.id_switches_per_500 == 0.0 && r.error.is_none(),
        );
        if !occluded && !crossing {
            let v = row.jitter_worst_px;
            self.check(
                "static jitter <= 0.5 px",
                scope,
                fmt_opt(v, 3),
                v.is_some_and(|v| v <= 0.5),
            );
        }
    }

    /// The parameter targets of one clip's rows.
    fn params(&mut self, preset: &str, seed: u64, rows: &[ParamRow]) {
        for row in rows {
            let scope = format!("{preset} seed {seed} {}", row.what);
            if preset.starts_with("table5-") {
                if let Some(a) = &row.amplitude_m {
                    self.check(
                        "amplitude error <= 0.1 m (table5-15/30/45)",
                        scope.clone(),
                        fmt_opt(a.error, 3),
                        a.error.is_some_and(|e| e.abs() <= 0.1),
                    );
                }
                if let Some(f) = &row.frequency_hz {
                    self.check(
                        "frequency error <= 0.02 Hz (table5-15/30/45)",
                        scope.clone(),
                        fmt_opt(f.error, 4),
                        f.error.is_some_and(|e| e.abs() <= 0.02),
                    );
                }
            }
            if ["huaian", "lianyungang", "suqian"].contains(&preset) {
                if let Some(a) = &row.amplitude_m {
                    self.check(
                        "amplitude within 5 % (huaian, lianyungang, suqian)",
                        scope.clone(),
                        fmt_opt(a.rel_error.map(|r| 100.0 * r), 1) + " %",
                        a.rel_error.is_some_and(|e| e <= 0.05),
                    );
                }
                if let Some(sp) = &row.min_spacing_m {
                    self.check(
                        "spacing within 5 % (huaian, lianyungang, suqian)",
                        scope.clone(),
                        fmt_opt(sp.rel_error.map(|r| 100.0 * r), 1) + " %",
                        sp.rel_error.is_some_and(|e| e <= 0.05),
                    );
                }
            }
        }
    }
}

/// The median of |error| / interval half-width, beside what a calibrated interval gives
/// (0.674 σ / 1.96 σ = 0.34). A count of misses over 20 seeds is coarse, and the values of
/// one clip share its instrument errors: 20 of 20 held happens to a calibrated interval a
/// third of the time, while this median tells an interval twice too wide (0.17) from one
/// that is right.
fn calibration(values: &[&ParamError]) -> String {
    let mut r: Vec<f64> = values
        .iter()
        .filter_map(|v| {
            let ([lo, hi], e) = (v.ci95?, v.error?);
            (hi > lo).then(|| e.abs() / (0.5 * (hi - lo)))
        })
        .collect();
    if r.is_empty() {
        return String::new();
    }
    r.sort_by(f64::total_cmp);
    let n = r.len();
    let median = if n % 2 == 1 {
        r[n / 2]
    } else {
        0.5 * (r[n / 2 - 1] + r[n / 2])
    };
    format!("; median |error| / half-width {median:.2} (0.34 calibrated)")
}

/// Issue 12's band for the share of 95 % intervals that hold the truth: not narrower (an
/// interval that misses too often is overconfident) and not inflated far beyond.
pub const COVERAGE_BAND: [f64; 2] = [0.93, 0.99];

impl Targets {
    /// Issue 12's coverage target: per preset and quantity, the share of the intervals
    /// (over every seed and conductor or pair) that hold the truth lies in [`COVERAGE_BAND`].
    fn coverage(&mut self, presets: &[String], rows: &[ParamRow]) {
        type Pick = fn(&ParamRow) -> Option<&ParamError>;
        let quantities: [(&str, Pick); 3] = [
            ("amplitude", |r| r.amplitude_m.as_ref()),
            ("frequency", |r| r.frequency_hz.as_ref()),
            ("spacing", |r| r.min_spacing_m.as_ref()),
        ];
        for p in presets {
            for (what, pick) in quantities {
                let values: Vec<&ParamError> = rows
                    .iter()
                    .filter(|r| &r.preset == p)
                    .filter_map(pick)
                    .collect();
                if values.is_empty() {
                    continue;
                }
                let judged: Vec<bool> = values.iter().filter_map(|v| v.covered).collect();
                let held = judged.iter().filter(|c| **c).count();
                // A miss the self-checks passed is a wrong value given as right.
                let ok_misses = values
                    .iter()
                    .filter(|v| v.covered == Some(false) && v.quality == Some(Status::Ok))
                    .count();
                let unmeasured = values.len() - judged.len();
                let share = held as f64 / judged.len().max(1) as f64;
                let seeds: HashSet<u64> = rows
                    .iter()
                    .filter(|r| &r.preset == p)
                    .map(|r| r.seed)
                    .collect();
                self.check(
                    "95 % intervals hold the truth in 93-99 % (issue 12)",
                    format!("{p} {what}, {} seed(s)", seeds.len()),
                    format!(
                        "{held} of {} ({:.1} %){}",
                        judged.len(),
                        100.0 * share,
                        if unmeasured > 0 {
                            format!(", {unmeasured} not measurable")
                        } else {
                            String::new()
                        }
                    ) + &format!("; misses marked ok: {ok_misses}")
                        + &calibration(&values),
                    !judged.is_empty() && (COVERAGE_BAND[0]..=COVERAGE_BAND[1]).contains(&share),
                );
            }
        }
    }

    /// Issue 13's stabilisation targets: each shaken clip's amplitude within 1 % + 0.02 m of
    /// the same scene filmed by a still camera (`shake-still`, same seed and conductor), and
    /// `suqian` and `tripod-shake` within 1 % of the truth.
    fn shake(&mut self, rows: &[ParamRow]) {
        let amp = |r: &ParamRow| r.amplitude_m.as_ref().and_then(|a| a.measured);
        for row in rows {
            let scope = format!("{} seed {} {}", row.preset, row.seed, row.what);
            if row.preset.starts_with("shake-0") {
                let still = rows
                    .iter()
                    .find(|r| r.preset == "shake-still" && r.seed == row.seed && r.what == row.what)
                    .and_then(amp);
                if let (Some(a), Some(still)) = (amp(row), still) {
                    self.check(
                        "shaken amplitude within 1 % + 0.02 m of the still camera's (issue 13)",
                        scope.clone(),
                        format!("{:+.3} m (allowed {:.3})", a - still, 0.01 * still + 0.02),
                        (a - still).abs() <= 0.01 * still + 0.02,
                    );
                }
            }
            if ["suqian", "tripod-shake"].contains(&row.preset.as_str()) {
                if let Some(a) = &row.amplitude_m {
                    self.check(
                        "amplitude within 1 % (suqian, tripod-shake; issue 13)",
                        scope,
                        fmt_opt(a.rel_error.map(|r| 100.0 * r), 1) + " %",
                        a.rel_error.is_some_and(|e| e <= 0.01),
                    );
                }
            }
        }
    }
}

fn param_rows(preset: &str, c: &ClipEval, key: &str) -> Vec<ParamRow> {
    let Some(r) = c.run(key) else {
        return Vec::new();
    };
    let mut rows: Vec<ParamRow> = r
        .conductors
        .iter()
        .map(|k| ParamRow {
            preset: preset.to_string(),
            seed: c.seed,
            what: k.label.clone(),
            amplitude_m: Some(k.amplitude_m.clone()),
            frequency_hz: Some(k.frequency_hz.clone()),
            min_spacing_m: None,
        })
        .collect();
    for p in &r.pairs {
        let label = |id: usize| {
            r.conductors
                .iter()
                .find(|k| k.conductor == id)
                .map_or(id.to_string(), |k| k.label.clone())
        };
        rows.push(ParamRow {
            preset: preset.to_string(),
            seed: c.seed,
            what: format!("{}-{}", label(p.conductors[0]), label(p.conductors[1])),
            amplitude_m: None,
            frequency_hz: None,
            min_spacing_m: Some(p.min_spacing_m.clone()),
        });
    }
    rows
}

/// A clip's Table 3 block: one row per method it ran.
fn methods_block(clip: String, c: &ClipEval, methods: &[Variant]) -> MethodsBlock {
    MethodsBlock {
        clip,
        seed: c.seed,
        frames: c.analysed_frames,
        conductors: c.runs.first().map_or(0, |r| r.conductors.len()),
        rows: methods
            .iter()
            .filter_map(|m| c.run(&m.key()).map(|r| MethodRow::of(&m.name, r)))
            .collect(),
    }
}

/// Table 3 per clip and its summary over clips (per method).
fn table3(
    clips: &[ClipEval],
    presets: &[String],
    methods: &[Variant],
    seeds: &[u64],
) -> (Vec<MethodsBlock>, Vec<MethodRow>) {
    let mut table3 = Vec::new();
    for p in presets {
        for &s in seeds {
            if let Some(c) = clip_of(clips, p, s) {
                table3.push(methods_block(p.clone(), c, methods));
            }
        }
    }
    let mut summary = Vec::new();
    for m in methods {
        let rows: Vec<&MethodRow> = table3
            .iter()
            .flat_map(|b| b.rows.iter().filter(|r| r.method == m.name))
            .collect();
        if !rows.is_empty() {
            summary.push(MethodRow::average(&m.name, &rows));
        }
    }
    (table3, summary)
}

/// Table 4, checking each row's targets as it goes.
fn table4(
    clips: &[ClipEval],
    conditions: &[(String, String)],
    seeds: &[u64],
    dkey: &str,
    targets: &mut Targets,
) -> Vec<ConditionRow> {
    let mut table4 = Vec::new();
    for (cond, p) in conditions {
        for &s in seeds {
            let Some(c) = clip_of(clips, p, s) else {
                continue;
            };
            let Some(r) = c.run(dkey) else {
                continue;
            };
            targets.masks(dkey, p, s, c);
            table4.push(ConditionRow {
                condition: cond.clone(),
                preset: p.clone(),
                seed: s,
                scores: MethodRow::of("line (default)", r),
                recovery_frames: r
                    .conductors
                    .iter()
                    .flat_map(|k| k.recovery_frames.iter().copied())
                    .collect(),
            });
        }
    }
    table4
}

/// The parameter table, checking its targets.
fn params(
    clips: &[ClipEval],
    presets: &[String],
    seeds: &[u64],
    dkey: &str,
    targets: &mut Targets,
) -> Vec<ParamRow> {
    let mut params = Vec::new();
    for p in presets {
        for &s in seeds {
            let Some(c) = clip_of(clips, p, s) else {
                continue;
            };
            let rows = param_rows(p, c, dkey);
            targets.params(p, s, &rows);
            params.extend(rows);
        }
    }
    targets.shake(&params);
    params
}

/// Prompt accuracy over every clip that ran the trial (once per clip), and its target unless
/// this is the ablation.
fn prompt_rows(clips: &[ClipEval], check: bool, targets: &mut Targets) -> Vec<PromptRow> {
    let mut prompt = Vec::new();
    let mut all = PromptAccuracy::default();
    for c in clips {
        if let Some(a) = &c.prompt {
            all.merge(a);
            prompt.push(PromptRow {
                clip: c.clip.name(),
                seed: c.seed,
                accuracy: a.clone(),
            });
        }
    }
    if all.taps > 0 && check {
        let v = all.share().unwrap_or(0.0);
        targets.check(
            "prompt accuracy >= 98 % (taps up to 20 px off)",
            format!("{} taps on {} clips", all.taps, prompt.len()),
            format!("{:.1} %", 100.0 * v),
            v >= 0.98,
        );
    }
    prompt
}

/// The capture table and its parameter rows.
fn captures(
    clips: &[ClipEval],
    dirs: &[PathBuf],
    methods: &[Variant],
    dkey: &str,
) -> (Vec<MethodsBlock>, Vec<ParamRow>) {
    let mut captures = Vec::new();
    let mut capture_params = Vec::new();
    for dir in dirs {
        let Some(c) = clips
            .iter()
            .find(|c| matches!(&c.clip, ClipSpec::Capture { dir: d } if d == dir))
        else {
            continue;
        };
        captures.push(methods_block(dir.display().to_string(), c, methods));
        capture_params.extend(param_rows(&dir.display().to_string(), c, dkey));
    }
    (captures, capture_params)
}

/// One ablation row over the runs of a variant on a preset's seeds.
fn ablation_row(v: &Variant, runs: &[&ClipEval]) -> AblationRow {
    let key = v.key();
    let rs: Vec<&RunEval> = runs.iter().filter_map(|c| c.run(&key)).collect();
    let cs: Vec<&ConductorEval> = rs.iter().flat_map(|r| r.conductors.iter()).collect();
    let vis: usize = cs.iter().map(|x| x.visible_frames).sum();
    let tr: usize = cs.iter().map(|x| x.tracked_visible_frames).sum();
    AblationRow {
        row: v.name.clone(),
        amplitude_error_m: mean(cs.iter().map(|x| x.amplitude_m.error.map(f64::abs))),
        amplitude_rel_error: mean(cs.iter().map(|x| x.amplitude_m.rel_error)),
        frequency_error_hz: mean(cs.iter().map(|x| x.frequency_hz.error.map(f64::abs))),
        not_measured: cs
            .iter()
            .filter(|x| x.amplitude_m.measured.is_none())
            .count(),
        track_success: [cs.iter().filter(|x| x.track_success).count(), cs.len()],
        tracked: (vis > 0).then(|| tr as f64 / vis as f64),
        iou_tolerant: mean(cs.iter().map(|x| x.iou_tolerant)),
        jitter_px: mean(cs.iter().map(|x| x.jitter_px)),
        errors: rs.iter().filter_map(|r| r.error.clone()).collect(),
    }
}

/// The ablation, one block per preset over its seeds.
fn ablation(
    clips: &[ClipEval],
    presets: &[String],
    rows: &[Variant],
    seeds: &[u64],
) -> Vec<AblationBlock> {
    let mut ablation = Vec::new();
    for p in presets {
        let runs: Vec<&ClipEval> = seeds.iter().filter_map(|&s| clip_of(clips, p, s)).collect();
        if runs.is_empty() {
            continue;
        }
        let table_rows: Vec<AblationRow> = rows.iter().map(|v| ablation_row(v, &runs)).collect();
        let findings = ablation_findings(&table_rows);
        ablation.push(AblationBlock {
            preset: p.clone(),
            seeds: runs.iter().map(|c| c.seed).collect(),
            rows: table_rows,
            findings,
        });
    }
    ablation
}

fn assemble(
    plan: &Plan,
    req: &EvalRequest,
    clips: Vec<ClipEval>,
    failed_clips: Vec<String>,
) -> EvalReport {
    let dkey = plan.default.key();
    let mut targets = Targets::default();
    let seeds: Vec<u64> = (1..=req.seeds.max(1)).collect();
    let (table3, table3_summary) = match &plan.methods {
        Some((presets, methods)) => table3(&clips, presets, methods, &seeds),
        None => (Vec::new(), Vec::new()),
    };
    // Targets on the default backend, per clip (Table 3 and Table 4 share them).
    for b in &table3 {
        if let Some(c) = clip_of(&clips, &b.clip, b.seed) {
            targets.masks(&dkey, &b.clip, b.seed, c);
        }
    }
    let table4 = match &plan.conditions {
        Some(conds) => table4(&clips, conds, &seeds, &dkey, &mut targets),
        None => Vec::new(),
    };
    let params = match &plan.params {
        Some(presets) => {
            let rows = params(&clips, presets, &seeds, &dkey, &mut targets);
            if req.intervals {
                targets.coverage(presets, &rows);
            }
            rows
        }
        None => Vec::new(),
    };
    let prompt = prompt_rows(&clips, plan.ablation.is_none(), &mut targets);
    let (captures, capture_params) = match &plan.captures {
        Some((dirs, methods)) => captures(&clips, dirs, methods, &dkey),
        None => (Vec::new(), Vec::new()),
    };
    let ablation = match &plan.ablation {
        Some((presets, rows)) => ablation(&clips, presets, rows, &seeds),
        None => Vec::new(),
    };
    EvalReport {
        version: env!("CARGO_PKG_VERSION").to_string(),
        options: req.options.clone(),
        tap_miss_px: req.tap_miss_px,
        table3,
        table3_summary,
        table4,
        params,
        prompt,
        captures,
        capture_params,
        ablation,
        targets: targets.checks,
        failed_clips,
        clips,
    }
}

/// For each family of rows (memory N, Z threshold, K), the value with the smallest amplitude
/// error and the one with the highest tolerant IoU, against the default.
fn ablation_findings(rows: &[AblationRow]) -> Vec<String> {
    let families = [
        ("memory N = ", "memory N", "6"),
        ("Z threshold ", "Z threshold", "3"),
        (
            "K = ",
            "K",
            &*format!("{}", ContourConfig::default().groups),
        ),
    ];
    let mut out = Vec::new();
    for (prefix, name, default) in families {
        let fam: Vec<(&str, &AblationRow)> = rows
            .iter()
            .filter_map(|r| r.row.strip_prefix(prefix).map(|v| (v, r)))
            .collect();
        if fam.is_empty() {
            continue;
        }
        let best_amp = fam
            .iter()
            .filter(|(_, r)| r.amplitude_error_m.is_some())
            .min_by(|a, b| a.1.amplitude_error_m.total_cmp_opt(&b.1.amplitude_error_m));
        let best_iou = fam
            .iter()
            .filter(|(_, r)| r.iou_tolerant.is_some())
            .max_by(|a, b| a.1.iou_tolerant.total_cmp_opt(&b.1.iou_tolerant));
        let mut s = format!("{name} (default {default}):");
        if let Some((v, r)) = best_amp {
            let _ = write!(
                s,
                " smallest amplitude error at {v} ({:.3} m)",
                r.amplitude_error_m.unwrap_or(f64::NAN)
            );
        }
        if let Some((v, r)) = best_iou {
            let _ = write!(
                s,
                "; highest tolerant IoU at {v} ({:.3})",
                r.iou_tolerant.unwrap_or(f64::NAN)
            );
        }
        out.push(s);
    }
    out
}

trait CmpOpt {
    fn total_cmp_opt(&self, other: &Self) -> std::cmp::Ordering;
}

impl CmpOpt for Option<f64> {
    fn total_cmp_opt(&self, other: &Self) -> std::cmp::Ordering {
        self.unwrap_or(f64::INFINITY)
            .total_cmp(&other.unwrap_or(f64::INFINITY))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` amplitude rows of preset `p` (three per seed), the first `held` holding the truth,
    /// each `error` off in an interval of half-width 0.1.
    fn rows(p: &str, n: usize, held: usize, error: f64) -> Vec<ParamRow> {
        (0..n)
            .map(|i| ParamRow {
                preset: p.into(),
                seed: 1 + (i / 3) as u64,
                what: ["A", "B", "C"][i % 3].into(),
                amplitude_m: Some(ParamError {
                    truth: 2.0,
                    measured: Some(2.0 + error),
                    ci95: Some([1.9 + error, 2.1 + error]),
                    error: Some(error),
                    rel_error: Some(error / 2.0),
                    covered: Some(i < held),
                    reason: None,
                    quality: Some(Status::Ok),
                }),
                frequency_hz: None,
                min_spacing_m: None,
            })
            .collect()
    }

    #[test]
    fn coverage_must_be_neither_narrow_nor_inflated() {
        let mut t = Targets::default();
        let mut all = rows("right", 60, 57, 0.034);
        all.extend(rows("wide", 60, 60, 0.017));
        all.extend(rows("narrow", 60, 50, 0.07));
        let presets: Vec<String> = ["right", "wide", "narrow"].map(String::from).to_vec();
        t.coverage(&presets, &all);
        let got: Vec<(&str, &str, bool)> = t
            .checks
            .iter()
            .map(|c| (c.scope.as_str(), c.value.as_str(), c.pass))
            .collect();
        assert_eq!(
            got,
            [
                (
                    "right amplitude, 20 seed(s)",
                    "57 of 60 (95.0 %); misses marked ok: 3; median |error| / half-width 0.34 (0.34 calibrated)",
                    true
                ),
                (
                    "wide amplitude, 20 seed(s)",
                    "60 of 60 (100.0 %); misses marked ok: 0; median |error| / half-width 0.17 (0.34 calibrated)",
                    false
                ),
                (
                    "narrow amplitude, 20 seed(s)",
                    "50 of 60 (83.3 %); misses marked ok: 10; median |error| / half-width 0.70 (0.34 calibrated)",
                    false
                ),
            ]
        );
    }
}
