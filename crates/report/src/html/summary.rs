//! The summary tables: one row per conductor and per pair, in spatial order, each value with
//! its interval and quality, rounded as the terminal summary prints them.

use super::{color_of, esc, num};
use crate::report::{ConductorReport, PairReport, Report};
use gallop_signal::{Quality, Status};
use std::fmt::Write;

/// A status as a coloured badge.
pub(super) fn badge(s: Status) -> String {
    format!(
        "<span class=\"badge b-{}\">{}</span>",
        s.name(),
        s.name().replace('_', " ")
    )
}

/// One value's cell: the number and its interval, `SUSPECT` beside a suspect one, or `not
/// measurable` and the reason instead of a number.
fn value_cell(
    q: &Quality,
    value: &str,
    v: Option<f64>,
    ci: Option<[f64; 2]>,
    unit: &str,
    digits: usize,
) -> String {
    let status = q.of(value);
    let reasons = || {
        q.reasons_for(value)
            .map(|f| esc(&f.message))
            .collect::<Vec<_>>()
            .join("; ")
    };
    match v {
        Some(v) if status != Status::NotMeasurable => {
            let mut s = format!(
                "<td class=\"v {}\" data-value=\"{value}\">{} {unit}",
                status.name(),
                num(v, digits)
            );
            if status == Status::Suspect {
                s.push_str(" <span class=\"badge b-suspect\">SUSPECT</span>");
            }
            if let Some([a, b]) = ci {
                let _ = write!(
                    s,
                    "<span class=\"ci\">95 %: {} &ndash; {} {unit}</span>",
                    num(a, digits),
                    num(b, digits)
                );
            }
            s + "</td>"
        }
        _ => {
            let why = reasons();
            format!(
                "<td class=\"not_measurable\" data-value=\"{value}\"><span class=\"nm\">not measurable</span>{}</td>",
                if why.is_empty() {
                    String::new()
                } else {
                    format!("<span class=\"ci\">{why}</span>")
                }
            )
        }
    }
}

/// Both summary tables, the overall minimum spacing and each row's reasons.
pub(super) fn write(out: &mut String, r: &Report) {
    out.push_str(
        "<table class=\"conductors\">\n<tr><th>conductor</th><th>status</th><th>amplitude \
         (peak-to-trough)</th><th>frequency</th><th>stationary</th><th>station</th><th>tracked</th></tr>\n",
    );
    for c in &r.conductors {
        conductor_row(out, c);
    }
    out.push_str("</table>\n");
    for c in &r.conductors {
        reasons(out, &format!("conductor {}", c.name), &c.quality);
    }
    if !r.pairs.is_empty() {
        out.push_str(
            "<table class=\"pairs\">\n<tr><th>pair</th><th>status</th><th>minimum spacing</th>\
             <th>when</th><th>where</th><th>basis</th></tr>\n",
        );
        for p in &r.pairs {
            pair_row(out, r, p);
        }
        out.push_str("</table>\n");
        for p in &r.pairs {
            reasons(
                out,
                &format!("pair {}-{}", p.conductors[0], p.conductors[1]),
                &p.quality,
            );
        }
    }
    if let (Some(m), true) = (&r.min_spacing, r.pairs.len() > 1) {
        let _ = writeln!(
            out,
            "<p class=\"minspacing\">Minimum spacing over all pairs: <b>{}-{} {} m</b> \
             [95 %: {}, {}] at t = {} s {}</p>",
            esc(&m.conductors[0]),
            esc(&m.conductors[1]),
            num(m.min_spacing_m, 3),
            num(m.min_spacing_ci95_m[0], 3),
            num(m.min_spacing_ci95_m[1], 3),
            num(m.time_s, 2),
            badge(m.status)
        );
    }
}

fn conductor_row(out: &mut String, c: &ConductorReport) {
    let q = &c.quality;
    let lost = c.track.tracked == 0;
    let status = if lost {
        "<span class=\"badge b-lost\">LOST</span> ".to_string() + &badge(q.status)
    } else {
        badge(q.status)
    };
    let stationary = match (c.stationary, q.of("stationary")) {
        (Some(s), st) if st != Status::NotMeasurable => format!(
            "<td class=\"v {}\" data-value=\"stationary\">{}{}</td>",
            st.name(),
            if s { "yes" } else { "no" },
            if st == Status::Suspect {
                " <span class=\"badge b-suspect\">SUSPECT</span>"
            } else {
                ""
            }
        ),
        _ => value_cell(q, "stationary", None, None, "", 0),
    };
    let station = match c.amplitude_station_x_m {
        Some(x) => format!("x = {} m", num(x, 1)),
        None => "&ndash;".into(),
    };
    let losses = if c.track.lost_frames.is_empty() {
        String::new()
    } else {
        let ranges: Vec<String> = c
            .track
            .lost_frames
            .iter()
            .map(|[a, b]| format!("{a}&ndash;{}", b.saturating_sub(1)))
            .collect();
        format!(
            "<span class=\"ci\">lost on frames {}</span>",
            ranges.join(", ")
        )
    };
    let _ = writeln!(
        out,
        "<tr class=\"{}\" data-conductor=\"{}\"><td><span class=\"swatch\" style=\"background:{}\"></span>\
         <b class=\"name\">{}</b>{}<span class=\"ci\">tap {} snapped to ({}, {})</span></td>\
         <td>{status}</td>{}{}{stationary}<td class=\"v\">{station}</td>\
         <td class=\"v\">{}/{} frames{losses}</td></tr>",
        if lost { "lost" } else { "" },
        esc(&c.name),
        color_of(c.tap),
        esc(&c.name),
        if c.ground_wire { " (ground wire)" } else { "" },
        c.tap,
        num(c.track.prompt_px[0], 1),
        num(c.track.prompt_px[1], 1),
        value_cell(q, "amplitude_m", c.amplitude_m, c.amplitude_ci95_m, "m", 3),
        value_cell(
            q,
            "frequency_hz",
            c.frequency_hz,
            c.frequency_ci95_hz,
            "Hz",
            5
        ),
        c.track.tracked,
        c.track.frames,
    );
}

fn pair_row(out: &mut String, r: &Report, p: &PairReport) {
    let when = p
        .min_spacing_time_s
        .map(|t| format!("t = {} s", num(t, 2)))
        .unwrap_or_else(|| "&ndash;".into());
    let at = p
        .min_spacing_station_x_m
        .map(|x| format!("x = {} m", num(x, 1)))
        .unwrap_or_else(|| "&ndash;".into());
    let _ = writeln!(
        out,
        "<tr data-pair=\"{}-{}\"><td><b>{}-{}</b>{}</td><td>{}</td>{}<td class=\"v\">{when}</td>\
         <td class=\"v\">{at}</td><td>{}</td></tr>",
        esc(&p.conductors[0]),
        esc(&p.conductors[1]),
        esc(&p.conductors[0]),
        esc(&p.conductors[1]),
        if p.adjacent { "" } else { " (not adjacent)" },
        badge(p.quality.status),
        value_cell(
            &p.quality,
            "min_spacing_m",
            p.min_spacing_m,
            p.min_spacing_ci95_m,
            "m",
            3
        ),
        p.basis
            .as_deref()
            .map(|b| esc(&r.with_names(b)))
            .unwrap_or_default(),
    );
}

/// The reasons behind a quality, a cause shared by several values once (as the terminal
/// prints them).
fn reasons(out: &mut String, who: &str, q: &Quality) {
    if q.reasons.is_empty() {
        return;
    }
    let _ = write!(
        out,
        "<p class=\"who\">{}:</p><ul class=\"reasons\">",
        esc(who)
    );
    for (values, f) in q.grouped_reasons() {
        let _ = write!(
            out,
            "<li>{} {} <code>{}</code>: {}</li>",
            esc(&values.join(", ")),
            badge(f.status),
            esc(&f.code),
            esc(&f.message)
        );
    }
    out.push_str("</ul>\n");
}
