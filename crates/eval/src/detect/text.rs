//! The detection table as text.

use super::DetectReport;
use std::fmt::Write;

impl DetectReport {
    /// The table: one line per scene, the totals, and the targets with PASS/FAIL.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "Automatic detection (issue 16): frame 0 and {} motion frames per scene; a match is a centreline within {:.0} px of the truth over {:.0} % of both",
            self.rows.first().map_or(gallop_detect::DEFAULT_MOTION_FRAMES, |r| r.motion_frames),
            super::score::MATCH_PX,
            100.0 * super::score::MATCH_SHARE
        );
        let _ = writeln!(
            out,
            "{:<22} {:>4} {:>6} {:>5} {:>6} {:>5} {:>5} {:>9} {:>6} {:>7}  notes",
            "scene",
            "seed",
            "phases",
            "found",
            "missed",
            "false",
            "gw",
            "labels",
            "order",
            "time s"
        );
        for r in &self.rows {
            let s = &r.score;
            let mut notes = Vec::new();
            if !s.missed.is_empty() {
                notes.push(format!("missed {}", s.missed.join(", ")));
            }
            if !s.false_conductors.is_empty() {
                notes.push(format!(
                    "false at {}",
                    s.false_conductors
                        .iter()
                        .map(|p| format!("({:.0}, {:.0})", p[0], p[1]))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            if r.image_size != [1280, 720] {
                notes.push(format!("{}x{}", r.image_size[0], r.image_size[1]));
            }
            let _ = writeln!(
                out,
                "{:<22} {:>4} {:>6} {:>5} {:>6} {:>5} {:>5} {:>9} {:>6} {:>7.2}  {}",
                r.scene,
                r.seed,
                s.phases,
                s.found,
                s.missed.len(),
                s.false_conductors.len(),
                format!("{}/{}", s.ground_wires_found, s.ground_wires),
                format!("{}/{}", s.labels_right, s.detections),
                s.misordered,
                r.detect_s,
                notes.join("; ")
            );
        }
        for (scene, why) in &self.failed {
            let _ = writeln!(out, "{scene:<22} FAILED: {why}");
        }
        let sum = |f: &dyn Fn(&super::DetectRow) -> usize| self.rows.iter().map(f).sum::<usize>();
        let mut times: Vec<f64> = self.rows.iter().map(|r| r.detect_s).collect();
        times.sort_by(f64::total_cmp);
        let _ = writeln!(
            out,
            "{:<22} {:>4} {:>6} {:>5} {:>6} {:>5} {:>5} {:>9} {:>6} {:>7}  median {:.2} s",
            "total",
            "",
            sum(&|r| r.score.phases),
            sum(&|r| r.score.found),
            sum(&|r| r.score.missed.len()),
            sum(&|r| r.score.false_conductors.len()),
            format!(
                "{}/{}",
                sum(&|r| r.score.ground_wires_found),
                sum(&|r| r.score.ground_wires)
            ),
            format!(
                "{}/{}",
                sum(&|r| r.score.labels_right),
                sum(&|r| r.score.detections)
            ),
            sum(&|r| r.score.misordered),
            times.last().map_or("-".into(), |t| format!("{t:.2}")),
            times.get(times.len() / 2).copied().unwrap_or(f64::NAN)
        );
        let _ = writeln!(
            out,
            "(gw: ground wires labelled ground_wire / in the truth; labels: detections labelled as the truth says / all detections; order: found phases named out of their spatial order; total time: the slowest)"
        );
        let pass = self.targets.iter().filter(|t| t.pass).count();
        let _ = writeln!(
            out,
            "\nTargets (issue 16): {pass} of {} checks pass",
            self.targets.len()
        );
        for t in &self.targets {
            let _ = writeln!(
                out,
                "  {}  {:<44} {:<24} {}",
                if t.pass { "PASS" } else { "FAIL" },
                t.target,
                t.scope,
                t.value
            );
        }
        out
    }
}
