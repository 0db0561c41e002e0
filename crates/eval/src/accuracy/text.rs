//! `gallop bench accuracy`'s tables and targets as text.

use super::rows::{Row, Settings};
use super::stats::{RowStats, Stat};
use std::fmt::Write;

fn pass(ok: bool) -> &'static str {
    if ok {
        "PASS"
    } else {
        "FAIL"
    }
}

/// The tables of `gallop bench accuracy` as it prints them, targets with PASS/FAIL
/// included; `seconds` is the run's wall time, printed in the heading.
pub fn tables_text(settings: &Settings, rows: &[Row], stats: &[RowStats], seconds: f64) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "gallop bench accuracy — {} seeds per row, 3 phases per scene, {} frames at 25 fps analysed at {} fps, truth centrelines + {} px noise, simulated sensors (laser σ 0.3 m at 10 Hz, gimbal 0.3\" + mounting bias), {} Monte-Carlo replicates ({seconds:.0} s)",
        settings.seeds, settings.frames, settings.analysis_fps, settings.pixel_noise, settings.replicates
    );
    let _ = writeln!(out,);
    let _ = writeln!(out, "Amplitude error |A - A_true| (m), mean / max over seeds x phases; true A = 2.0 m peak-to-trough, 0.5 Hz");
    let _ = writeln!(
        out,
        "{:<40} {:>16} {:>16} {:>16} | {:>9} {:>9} {:>8}",
        "row", "pixel", "ipm-elt", "span-plane", "paper px", "paper IPM", "VP pitch"
    );
    for s in stats {
        let paper = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
        let _ = writeln!(
            out,
            "{:<40} {:>16} {:>16} {:>16} | {:>9} {:>9} {:>7.0}%",
            s.row,
            s.amplitude[0].cell(),
            s.amplitude[1].cell(),
            s.amplitude[2].cell(),
            paper(s.paper_without_ipm_m),
            paper(s.paper_ipm_elt_m),
            100.0 * s.ipm_vp_pitch_share
        );
    }
    let _ = writeln!(out, "(paper px / paper IPM: the paper's Table 5, without IPM / with IPM + ELT; VP pitch: share of seeds where ipm-elt's IPM took its pitch from the vanishing point rather than the gimbal)");
    let _ = writeln!(out,);
    let _ = writeln!(
        out,
        "Span-plane (default): frequency, spacing and 95 % interval coverage"
    );
    let _ = writeln!(
        out,
        "{:<40} {:>12} {:>22} {:>18} {:>7} {:>7} {:>7}",
        "row", "A bias (m)", "f err (Hz) mean/max", "spacing err (m)", "cov A", "cov f", "cov s"
    );
    for s in stats {
        let _ = writeln!(
            out,
            "{:<40} {:>+12.4} {:>22} {:>18} {:>6.0}% {:>6.0}% {:>6.0}%",
            s.row,
            s.amplitude_bias_m,
            {
                let f = &s.frequency;
                if f.n == 0 {
                    "n/a".to_string()
                } else {
                    format!("{:.6} / {:.6}", f.mean_abs(), f.max_abs)
                }
            },
            s.spacing.cell(),
            100.0 * s.amplitude[2].coverage(),
            100.0 * s.frequency.coverage(),
            100.0 * s.spacing.coverage()
        );
    }
    // Out-of-plane leakage: a horizontal motion dy towards the camera moves the point along the
    // ray; pinned to the plane, it reads as a vertical motion of -tan(β) dy (β: the ray's
    // elevation). A quadrature ellipse of axis ratio r gives sqrt(1 + (r tan β)^2).
    for (row, s) in rows.iter().zip(stats) {
        if row.axis_ratio > 0.0 {
            let predicted =
                (1.0 + (row.axis_ratio * row.elevation_deg.to_radians().tan()).powi(2)).sqrt();
            let _ = writeln!(
                out,
                "  {}: measured/true amplitude {:.3}; out-of-plane leakage predicts sqrt(1 + ({} tan {}°)²) = {:.3}",
                s.row,
                1.0 + s.amplitude_bias_m / 2.0,
                row.axis_ratio,
                row.elevation_deg,
                predicted
            );
        }
    }
    let _ = writeln!(out,);
    let _ = writeln!(out, "Targets (span-plane, in-plane galloping rows):");
    let in_plane: Vec<&RowStats> = stats.iter().filter(|s| s.in_plane).collect();
    for s in stats.iter().filter(|s| s.row.starts_with("elevation")) {
        let e = s.amplitude[2].mean_abs();
        let not = s.amplitude[2].missing;
        let _ = writeln!(
            out,
            "  amplitude error <= 0.05 m at {}: mean {:.3} m (max {:.3}){}  {}",
            s.row,
            e,
            s.amplitude[2].max_abs,
            if not > 0 {
                format!(" ({not} not measured)")
            } else {
                String::new()
            },
            pass(e <= 0.05 && not == 0)
        );
    }
    let worst = |f: &dyn Fn(&RowStats) -> f64| in_plane.iter().map(|s| f(s)).fold(0.0, f64::max);
    // A value not measured is a failure, not a row left out of the mean.
    let missing = |f: &dyn Fn(&RowStats) -> usize| in_plane.iter().map(|s| f(s)).sum::<usize>();
    let note = |n: usize| {
        if n > 0 {
            format!(" ({n} not measured)")
        } else {
            String::new()
        }
    };
    let fe = worst(&|s| s.frequency.mean_abs());
    let fm = missing(&|s| s.frequency.missing);
    let _ = writeln!(
        out,
        "  frequency error <= 0.01 Hz (worst row mean): {fe:.6} Hz{}  {}",
        note(fm),
        pass(fe <= 0.01 && fm == 0 && !in_plane.is_empty())
    );
    let se = worst(&|s| s.spacing.mean_abs());
    let sm = missing(&|s| s.spacing.missing);
    let _ = writeln!(
        out,
        "  spacing error <= 0.2 m (worst row mean): {se:.3} m{}  {}",
        note(sm),
        pass(se <= 0.2 && sm == 0 && !in_plane.is_empty())
    );
    let mut pooled = [Stat::default(); 3];
    for s in &in_plane {
        pooled[0].merge(&s.amplitude[2]);
        pooled[1].merge(&s.frequency);
        pooled[2].merge(&s.spacing);
    }
    for (name, p) in ["amplitude", "frequency", "spacing"].iter().zip(&pooled) {
        let _ = writeln!(
            out,
            "  95 % coverage >= 93 % ({name}, pooled over {} in-plane intervals): {:.1} %  {}",
            p.with_ci,
            100.0 * p.coverage(),
            pass(p.coverage() >= 0.93 && p.with_ci > 0)
        );
    }
    let _ = writeln!(out, "  (a row of 20 seeds x 3 phases has 60 intervals: one miss moves its coverage by 1.7 points; the pooled figure is the test)");
    out
}
