//! The page's charts, inline SVG: amplitude-time and the spectrum (the same charts as
//! `amplitude.png` and `spectrum.png`), the along-span amplitude profile and spacing-time.

use super::{esc, num, HtmlInputs};
use crate::plot::{Chart, HLine, Series, PALETTE};
use crate::report::Report;
use std::fmt::Write;

/// The alarm threshold's colour on the charts.
const THRESHOLD_RGB: (u8, u8, u8) = (176, 0, 32);

/// The page's charts are wider than tall (the PNGs' 1000x600 would fill a tablet's screen).
const SIZE_PX: (u32, u32) = (1200, 560);

/// Writes `chart` as an inline `<svg>` with a caption, or says why it could not be drawn
/// (`nothing`: what is missing when it has no curve).
fn inline(out: &mut String, chart: &Chart, caption: &str, nothing: &str) {
    let chart = &Chart {
        size_px: SIZE_PX,
        ..chart.clone()
    };
    if chart.series.is_empty() {
        let _ = writeln!(
            out,
            "<p class=\"missing\">Nothing to draw: {} (the summary says why).</p>",
            esc(nothing)
        );
        return;
    }
    match chart.to_svg() {
        Ok(svg) => {
            // Inline SVG in HTML needs no namespace; dropping it keeps every URL-like string
            // off the page (nothing on it refers anywhere).
            let svg = svg.replacen(
                " xmlns=\"http://www.w3.org/2000/svg\"",
                " class=\"chart\" role=\"img\"",
                1,
            );
            let _ = writeln!(
                out,
                "<figure>{svg}<figcaption>{}</figcaption></figure>",
                esc(caption)
            );
        }
        Err(e) => {
            let _ = writeln!(
                out,
                "<p class=\"missing\">The chart could not be drawn: {}</p>",
                esc(&e)
            );
        }
    }
}

/// Amplitude-time: the displacement at each amplitude station and its envelope.
pub(super) fn amplitude(out: &mut String, inputs: &HtmlInputs<'_>) {
    inline(
        out,
        &inputs.report.amplitude_chart(),
        "Vertical displacement at each conductor's amplitude station over the clip (lines), \
         and each window's peak-to-trough as ±A/2 (dots); gaps are frames the conductor was \
         lost or bridged.",
        "no conductor has a displacement series in metres",
    );
}

/// The spectrum with each conductor's dominant peak.
pub(super) fn spectrum(out: &mut String, r: &Report) {
    inline(
        out,
        &r.spectrum_chart(),
        "Spectrum of the displacement at the amplitude station, as peak-to-trough amplitude; \
         red lines mark each conductor's dominant frequency.",
        "no conductor's frequency was measured",
    );
}

/// The along-span profile of each conductor's amplitude, its station marked, the amplitude
/// threshold drawn.
pub(super) fn profile(out: &mut String, inputs: &HtmlInputs<'_>) {
    let r = inputs.report;
    let mut c = Chart::new(
        "Galloping amplitude along the span (in the span plane)",
        "station x along the span from the laser's aim point (m)",
        "peak-to-trough amplitude (m)",
    );
    for (i, k) in r.details.conductors.iter().enumerate() {
        let Some(a) = k.amplitude.value() else {
            continue;
        };
        let color = PALETTE[i % PALETTE.len()];
        let name = r.name_of(k.conductor);
        c.series.push(Series {
            name: name.clone(),
            points: a.profile.iter().map(|p| (p.x_m, p.amplitude_m)).collect(),
            color,
            markers: false,
        });
        c.series.push(Series {
            name: format!("{name} amplitude station (x = {} m)", num(a.station.x_m, 1)),
            points: vec![(a.station.x_m, a.amplitude_m)],
            color,
            markers: true,
        });
    }
    if let Some(th) = inputs.thresholds.amplitude_m {
        c.hlines.push(HLine {
            y: th,
            label: format!("alarm threshold {} m", num(th, 2)),
            color: THRESHOLD_RGB,
        });
    }
    inline(
        out,
        &c,
        "Each conductor's peak-to-trough amplitude at each station it was seen at; the dot is \
         the station the amplitude is reported at. One camera sees the motion in the span's \
         vertical plane, not across it.",
        "no conductor's amplitude was measured",
    );
}

/// Spacing-time of each measured pair of neighbours at its minimum's station, the clearance
/// drawn (a pair with a conductor between them is farther apart than either neighbour pair and
/// would squash their curves; the table has its minimum).
pub(super) fn spacing(out: &mut String, inputs: &HtmlInputs<'_>) {
    let r = inputs.report;
    if r.details.pairs.is_empty() {
        out.push_str("<p>One conductor: no spacing to show.</p>\n");
        return;
    }
    let mut c = Chart::new(
        "Spacing between conductors at the station of each pair's minimum",
        "time (s)",
        "spacing (m)",
    );
    for (i, p) in r.details.pairs.iter().enumerate() {
        let Some(s) = p.spacing.value().filter(|_| p.adjacent) else {
            continue;
        };
        let color = PALETTE[(i + 3) % PALETTE.len()];
        let points = s
            .series
            .t_s
            .iter()
            .zip(&s.series.spacing_m)
            .map(|(&t, d)| (t, d.unwrap_or(f64::NAN)))
            .collect();
        let names = format!("{}-{}", r.name_of(p.a), r.name_of(p.b));
        c.series.push(Series {
            name: format!("{names} at x = {} m", num(s.station.x_m, 1)),
            points,
            color,
            markers: false,
        });
        c.series.push(Series {
            name: format!("{names} minimum {} m", num(s.min_spacing_m, 3)),
            points: vec![(s.time_s, s.min_spacing_m)],
            color,
            markers: true,
        });
    }
    if let Some(th) = inputs.thresholds.min_spacing_m {
        c.hlines.push(HLine {
            y: th,
            label: format!("clearance {} m", num(th, 2)),
            color: THRESHOLD_RGB,
        });
    }
    inline(
        out,
        &c,
        "Distance between neighbouring conductors' centrelines over the clip (smoothed as \
         the minimum is read), at the station of its minimum (dot); pairs that are not \
         neighbours, and a pair without a measured spacing, are in the summary only.",
        "no pair of neighbours has a measured spacing",
    );
}
