//! `gallop eval`'s tables as text, as it prints them.

use crate::prompt::PromptAccuracy;
use crate::score::ParamError;
use crate::tables::{fmt_opt, EvalReport, MethodRow, ParamRow};
use std::fmt::Write;

fn pct(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |x| format!("{:.1}", 100.0 * x))
}

fn pair(a: Option<f64>, b: Option<f64>, digits: usize) -> String {
    format!("{}/{}", fmt_opt(a, digits), fmt_opt(b, digits))
}

fn method_header(out: &mut String, first: &str) {
    let _ = writeln!(
        out,
        "{:<34} {:>11} {:>11} {:>11} {:>11} {:>9} {:>9} {:>9} {:>8} {:>7}",
        first,
        "IoU raw/tol",
        "worst tol",
        "prec r/t",
        "recall r/t",
        "IDsw/500",
        "jitter px",
        "cl. px",
        "tracked%",
        "s"
    );
}

fn method_line(out: &mut String, r: &MethodRow) {
    let _ = writeln!(
        out,
        "{:<34} {:>11} {:>11} {:>11} {:>11} {:>9.1} {:>9} {:>9} {:>8} {:>7.1}{}",
        r.method,
        pair(r.iou, r.iou_tolerant, 3),
        fmt_opt(r.iou_tolerant_worst, 3),
        pair(r.precision, r.precision_tolerant, 2),
        pair(r.recall, r.recall_tolerant, 2),
        r.id_switches_per_500,
        fmt_opt(r.jitter_px, 3),
        fmt_opt(r.centreline_px, 2),
        pct(r.tracked),
        r.seconds,
        r.error
            .as_ref()
            .map(|e| format!("  (stopped: {e})"))
            .unwrap_or_default()
    );
}

fn param_cell(p: &Option<ParamError>, digits: usize) -> [String; 4] {
    match p {
        None => ["".into(), "".into(), "".into(), "".into()],
        Some(p) => [
            format!("{:.digits$}", p.truth),
            match (p.measured, p.ci95) {
                (Some(m), Some([a, b])) => format!("{m:.digits$} [{a:.digits$},{b:.digits$}]"),
                _ => "not measurable".into(),
            },
            p.error
                .map(|e| format!("{e:+.digits$} ({:.1}%)", 100.0 * p.rel_error.unwrap_or(0.0)))
                .unwrap_or_default(),
            // `?`: the run's self-checks marked the value suspect.
            p.covered.map_or("".into(), |c| {
                let suspect = p.quality == Some(gallop_signal::Status::Suspect);
                format!(
                    "{}{}",
                    if c { "yes" } else { "no" },
                    if suspect { "?" } else { "" }
                )
            }),
        ],
    }
}

fn param_table(out: &mut String, rows: &[ParamRow]) {
    let _ = writeln!(
        out,
        "{:<14} {:>4} {:<6} {:>6} {:>22} {:>16} {:>4} | {:>6} {:>24} {:>16} {:>4}",
        "preset",
        "seed",
        "what",
        "true",
        "amplitude m [95 %]",
        "error",
        "cov",
        "true",
        "frequency Hz / spacing m",
        "error",
        "cov"
    );
    for r in rows {
        let a = param_cell(&r.amplitude_m, 3);
        let f = if r.min_spacing_m.is_some() {
            param_cell(&r.min_spacing_m, 3)
        } else {
            param_cell(&r.frequency_hz, 4)
        };
        let _ = writeln!(
            out,
            "{:<14} {:>4} {:<6} {:>6} {:>22} {:>16} {:>4} | {:>6} {:>24} {:>16} {:>4}",
            r.preset, r.seed, r.what, a[0], a[1], a[2], a[3], f[0], f[1], f[2], f[3]
        );
        for (name, q) in [
            ("amplitude", &r.amplitude_m),
            ("frequency", &r.frequency_hz),
            ("spacing", &r.min_spacing_m),
        ] {
            if let Some(reason) = q.as_ref().and_then(|q| q.reason.as_ref()) {
                let _ = writeln!(out, "{:>28} {name}: {reason}", "");
            }
        }
    }
}

impl EvalReport {
    /// The tables as text, as `gallop eval` prints them.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        if !self.table3.is_empty() {
            self.table3_text(&mut out);
        }
        if !self.table4.is_empty() {
            self.table4_text(&mut out);
        }
        if !self.params.is_empty() {
            self.params_text(&mut out);
        }
        if !self.prompt.is_empty() {
            self.prompt_text(&mut out);
        }
        if !self.captures.is_empty() {
            self.captures_text(&mut out);
        }
        self.ablation_text(&mut out);
        if !self.targets.is_empty() {
            self.targets_text(&mut out);
        }
        let failures = self.failure_cases();
        if !failures.is_empty() {
            let _ = writeln!(out, "\nFailing cases (default backend)");
            for f in failures {
                let _ = writeln!(out, "  {f}");
            }
        }
        for f in &self.failed_clips {
            let _ = writeln!(out, "\nclip not evaluated: {f}");
        }
        out
    }

    /// Table 3 per clip and its summary.
    fn table3_text(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "Table 3: methods (IoU raw/1-px-tolerant, mean over conductors; 'worst tol' = the worst conductor's tolerant IoU)"
        );
        for b in &self.table3 {
            let _ = writeln!(
                out,
                "\n{} (seed {}), {} analysed frames, {} conductor(s)",
                b.clip, b.seed, b.frames, b.conductors
            );
            method_header(out, "method");
            for r in &b.rows {
                method_line(out, r);
            }
        }
        let _ = writeln!(out, "\nTable 3, mean over {} clip(s)", self.table3.len());
        method_header(out, "method");
        for r in &self.table3_summary {
            method_line(out, r);
        }
    }

    /// Table 4.
    fn table4_text(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "\nTable 4: conditions (line backend, default settings)"
        );
        let _ = writeln!(
            out,
            "{:<20} {:<18} {:>4} {:>9} {:>9} {:>9} {:>9} {:>12} {:>9} {:>9} {:>10}",
            "condition",
            "preset",
            "seed",
            "tol IoU",
            "worst tol",
            "raw IoU",
            "worst raw",
            "success",
            "tracked%",
            "IDsw/500",
            "recovery"
        );
        for r in &self.table4 {
            let s = &r.scores;
            let rec = if r.recovery_frames.is_empty() {
                "-".to_string()
            } else {
                r.recovery_frames
                    .iter()
                    .map(|x| x.map_or("never".into(), |v| v.to_string()))
                    .collect::<Vec<_>>()
                    .join(",")
            };
            let _ = writeln!(
                out,
                "{:<20} {:<18} {:>4} {:>9} {:>9} {:>9} {:>9} {:>12} {:>9} {:>9.1} {:>10}",
                r.condition,
                r.preset,
                r.seed,
                fmt_opt(s.iou_tolerant, 3),
                fmt_opt(s.iou_tolerant_worst, 3),
                fmt_opt(s.iou, 3),
                fmt_opt(s.iou_worst, 3),
                format!(
                    "{}/{} ({:.0}%)",
                    s.track_success[0],
                    s.track_success[1],
                    100.0 * s.track_success[0] as f64 / s.track_success[1].max(1) as f64
                ),
                pct(s.tracked),
                s.id_switches_per_500,
                rec
            );
        }
    }

    /// The parameter table.
    fn params_text(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "\nParameters against the truth (line backend; error = measured - true; cov = the 95 % interval holds the truth)"
        );
        param_table(out, &self.params);
    }

    /// Prompt accuracy per clip and over all, and the first misses.
    fn prompt_text(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "\nPrompt accuracy: P_center within {} px of the true centreline, taps 0-{} px off along the normal",
            self.options.prompt_within_px, self.options.prompt_max_miss_px
        );
        let bands = self.prompt[0].accuracy.bands.clone();
        let mut head = format!("{:<20} {:>4} {:>6} {:>8}", "clip", "seed", "taps", "hit %");
        for b in &bands {
            let _ = write!(head, " {:>9}", format!("{:.0}-{:.0}px", b.lo_px, b.hi_px));
        }
        let _ = writeln!(out, "{head}");
        let mut all = PromptAccuracy::default();
        for r in &self.prompt {
            all.merge(&r.accuracy);
            prompt_line(out, &r.clip, &r.seed.to_string(), &r.accuracy);
        }
        prompt_line(out, "all", "", &all);
        for m in all.misses.iter().take(8) {
            let _ = writeln!(
                out,
                "  miss: conductor {} tap ({:.1}, {:.1}) {:+.1} px off -> {}",
                m.conductor,
                m.tap_px[0],
                m.tap_px[1],
                m.miss_px,
                match (&m.centre_px, &m.error) {
                    (Some(c), _) => format!(
                        "P_center ({:.1}, {:.1}), {:.1} px from the truth",
                        c[0], c[1], m.distance_px
                    ),
                    (None, Some(e)) => format!("refused: {e}"),
                    (None, None) => "refused".into(),
                }
            );
        }
    }

    /// The capture table and its parameters.
    fn captures_text(&self, out: &mut String) {
        let _ = writeln!(out, "\nCaptures");
        for b in &self.captures {
            let _ = writeln!(
                out,
                "\n{} (seed {}), {} analysed frames, {} conductor(s)",
                b.clip, b.seed, b.frames, b.conductors
            );
            method_header(out, "method");
            for r in &b.rows {
                method_line(out, r);
            }
        }
        if !self.capture_params.is_empty() {
            let _ = writeln!(out);
            param_table(out, &self.capture_params);
        }
    }

    /// The ablation, one block per preset.
    fn ablation_text(&self, out: &mut String) {
        for b in &self.ablation {
            let _ = writeln!(
                out,
                "\nAblation on {} (seeds {:?}; amplitude error = mean |measured - true| over conductors)",
                b.preset, b.seeds
            );
            let _ = writeln!(
                out,
                "{:<40} {:>10} {:>8} {:>10} {:>10} {:>9} {:>9} {:>9}",
                "row",
                "amp err m",
                "amp err%",
                "freq err",
                "success",
                "tracked%",
                "tol IoU",
                "jitter"
            );
            for r in &b.rows {
                let _ = writeln!(
                    out,
                    "{:<40} {:>10} {:>8} {:>10} {:>10} {:>9} {:>9} {:>9}{}{}",
                    r.row,
                    fmt_opt(r.amplitude_error_m, 3),
                    fmt_opt(r.amplitude_rel_error.map(|x| 100.0 * x), 1),
                    fmt_opt(r.frequency_error_hz, 4),
                    format!("{}/{}", r.track_success[0], r.track_success[1]),
                    pct(r.tracked),
                    fmt_opt(r.iou_tolerant, 3),
                    fmt_opt(r.jitter_px, 3),
                    if r.not_measured > 0 {
                        format!("  ({} not measurable)", r.not_measured)
                    } else {
                        String::new()
                    },
                    if r.errors.is_empty() {
                        String::new()
                    } else {
                        format!("  (stopped: {})", r.errors.join("; "))
                    }
                );
            }
            for f in &b.findings {
                let _ = writeln!(out, "  {f}");
            }
        }
    }

    /// The targets with PASS/FAIL.
    fn targets_text(&self, out: &mut String) {
        let pass = self.targets.iter().filter(|t| t.pass).count();
        let _ = writeln!(
            out,
            "\nTargets (issue 4): {pass} of {} checks pass",
            self.targets.len()
        );
        for t in &self.targets {
            let _ = writeln!(
                out,
                "  {}  {:<52} {:<42} {}",
                if t.pass { "PASS" } else { "FAIL" },
                t.target,
                t.scope,
                t.value
            );
        }
    }

    /// Concrete failures of the default backend: lost frames and frames on another conductor,
    /// per clip and conductor, as frame ranges.
    pub fn failure_cases(&self) -> Vec<String> {
        let mut out = Vec::new();
        for c in &self.clips {
            for r in c
                .runs
                .iter()
                .filter(|r| r.variant == "line (default)" || r.variant == "default")
            {
                for k in &r.conductors {
                    let ranges = |v: &[[usize; 2]]| {
                        v.iter()
                            .map(|r| format!("{}-{}", r[0], r[1]))
                            .collect::<Vec<_>>()
                            .join(", ")
                    };
                    if !k.lost_ranges.is_empty() {
                        out.push(format!(
                            "{} seed {}: conductor {} ({}) lost while visible on {} of {} analysed frames, video frames {}",
                            c.clip.name(),
                            c.seed,
                            k.conductor,
                            k.label,
                            k.visible_frames - k.tracked_visible_frames,
                            k.visible_frames,
                            ranges(&k.lost_ranges)
                        ));
                    }
                    if !k.other_ranges.is_empty() {
                        out.push(format!(
                            "{} seed {}: conductor {} ({}) followed another conductor on {} frames, video frames {} ({} ID switches)",
                            c.clip.name(),
                            c.seed,
                            k.conductor,
                            k.label,
                            k.frames_on_other,
                            ranges(&k.other_ranges),
                            k.id_switches
                        ));
                    }
                }
                if let Some(e) = &r.error {
                    out.push(format!(
                        "{} seed {}: run stopped: {e}",
                        c.clip.name(),
                        c.seed
                    ));
                }
            }
        }
        out
    }
}

fn prompt_line(out: &mut String, clip: &str, seed: &str, a: &PromptAccuracy) {
    let mut line = format!(
        "{:<20} {:>4} {:>6} {:>8}",
        clip,
        seed,
        a.taps,
        pct(a.share())
    );
    for b in &a.bands {
        let _ = write!(
            line,
            " {:>9}",
            pct((b.taps > 0).then(|| b.hits as f64 / b.taps as f64))
        );
    }
    let _ = writeln!(out, "{line}");
}
