//! Alarms (a banner at the top and a list), the assumptions the values rest on, the
//! warnings, and the run's settings and version.

use super::{esc, num};
use crate::report::Report;
use std::fmt::Write;

/// A banner per alarm, at the top of the page, where nobody can miss it.
pub(super) fn alarm_banner(out: &mut String, r: &Report) {
    for a in &r.alarms {
        let _ = writeln!(
            out,
            "<div class=\"alarm{}\" role=\"alert\">ALARM{}: {}</div>",
            if a.certain { "" } else { " uncertain" },
            if a.certain { "" } else { " (uncertain)" },
            esc(&a.message)
        );
    }
}

/// Alarms, assumptions and warnings.
pub(super) fn write(out: &mut String, r: &Report) {
    out.push_str("<h3>Alarms</h3>\n");
    if r.alarms.is_empty() {
        out.push_str("<p>No alarm threshold was crossed (or none was set).</p>\n");
    } else {
        out.push_str("<ul class=\"alarms\">");
        for a in &r.alarms {
            let _ = write!(
                out,
                "<li><b>{}</b> ({}): {} m against {} m, {}; value {}. {}</li>",
                esc(&a.kind),
                esc(&a.conductors.join(", ")),
                num(a.value_m, 3),
                num(a.threshold_m, 3),
                if a.certain { "certain" } else { "not certain" },
                a.value_status,
                esc(&a.message)
            );
        }
        out.push_str("</ul>\n");
    }
    out.push_str("<h3>Assumptions</h3>\n<ul class=\"assumptions\">");
    match &r.details.geometry {
        Some(g) => {
            for p in &g.planes {
                let _ = write!(
                    out,
                    "<li>plane of conductor {}: {}</li>",
                    esc(&r.name_of(p.conductor)),
                    esc(&p.basis)
                );
            }
            let _ = write!(
                out,
                "<li>laser range {} m on conductor {}; gimbal pitch {}&deg;, yaw {}&deg; \
                 (clip medians)</li>",
                num(g.range.mean_m, 2),
                esc(&r.name_of(g.laser_conductor)),
                num(g.pitch_deg, 2),
                num(g.yaw_deg, 2)
            );
        }
        None => out.push_str(
            "<li>no metric scale: the sensors gave none, so only frequencies and \
             stationarity are measured</li>",
        ),
    }
    if let Some(s) = &r.stabilisation {
        let _ = write!(out, "<li>stabilisation: {}</li>", esc(&s.message));
    }
    let _ = writeln!(
        out,
        "<li>intervals: {}</li></ul>",
        esc(&r.details.uncertainty.method)
    );
    out.push_str("<h3>Warnings</h3>\n");
    if r.warnings.is_empty() {
        out.push_str("<p>None.</p>\n");
    } else {
        out.push_str("<ul class=\"warnings\">");
        for w in &r.warnings {
            let _ = write!(out, "<li>{}</li>", esc(w));
        }
        out.push_str("</ul>\n");
    }
}

/// The settings of the run as given, and what made the report.
pub(super) fn settings(out: &mut String, r: &Report) {
    let _ = writeln!(
        out,
        "<table class=\"meta\"><tr><th>gallop</th><td>{}</td></tr><tr><th>report format</th>\
         <td>{}</td></tr><tr><th>capture</th><td>{}</td></tr><tr><th>segmenter</th><td>{}</td>\
         </tr><tr><th>mapping</th><td>{}</td></tr><tr><th>analysis rate</th><td>{} fps</td></tr>\
         <tr><th>clip analysed</th><td>{} s</td></tr></table>",
        esc(&r.version),
        esc(&r.format),
        esc(&r.capture),
        esc(&r.segmenter),
        esc(&r.mapping),
        num(r.details.analysis_fps, 2),
        num(r.details.duration_s, 2),
    );
    out.push_str("<p>Settings as given:</p><table class=\"settings\">");
    let mut rows = Vec::new();
    flatten("", &r.settings, &mut rows);
    for (key, value) in rows {
        let _ = write!(
            out,
            "<tr><th>{}</th><td><code>{}</code></td></tr>",
            esc(&key),
            esc(&value)
        );
    }
    out.push_str("</table>\n");
}

/// One `(dotted.key, compact JSON)` row per setting: objects are opened, everything else
/// (numbers, lists, null) is shown as the JSON has it.
fn flatten(prefix: &str, v: &serde_json::Value, rows: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(map) if !map.is_empty() => {
            for (k, x) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, rows);
            }
        }
        other => rows.push((prefix.to_string(), other.to_string())),
    }
}
