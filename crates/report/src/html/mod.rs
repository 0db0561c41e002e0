//! `report.html`: one self-contained page of a finished run, for the field engineer and for
//! print.
//!
//! Everything is inline: the charts are SVG drawn by plotters, frame 0 is a JPEG in a `data:`
//! URI under an SVG layer of annotations, the CSS is in a `<style>` element, and there is no
//! script. Every string that comes from the user (conductor names, paths, settings) is escaped.
//! Values follow the terminal summary's rounding; a suspect value says so beside the number, a
//! value that could not be measured shows its reason instead of a number, and a conductor that
//! was lost is marked lost.
//!
//! [`render`] makes the page from [`HtmlInputs`] (what `gallop measure` and the web terminal
//! both have once a run is finished); [`write_html`] writes it to a file.

mod charts;
mod frame;
mod notes;
mod summary;

use crate::report::{AlarmThresholds, Report};
use crate::ReportError;
use image::RgbImage;
use std::fmt::Write;
use std::path::Path;

pub use frame::MAX_FRAME_WIDTH_PX;

/// Frame 0 of the run and what was traced on it.
#[derive(Debug, Clone, Copy)]
pub struct Frame0<'a> {
    /// The frame, as decoded.
    pub rgb: &'a RgbImage,
    /// Each conductor's fitted centreline on it, pixels, in click order (`None` where none was
    /// fitted; shorter than the conductors when the caller has none).
    pub centrelines_px: &'a [Option<Vec<[f64; 2]>>],
}

/// What the page is made from.
#[derive(Debug, Clone, Copy)]
pub struct HtmlInputs<'a> {
    /// The run's report (as written to `report.json`).
    pub report: &'a Report,
    /// Frame 0 with its centrelines; the page says the frame is missing when `None`.
    pub frame0: Option<Frame0<'a>>,
    /// Where the laser rangefinder's beam meets frame 0, pixels: the principal point for a
    /// rangefinder boresighted on the optical axis (`None`: not drawn).
    pub laser_aim_px: Option<[f64; 2]>,
    /// The alarm thresholds of the run, drawn as lines on the charts.
    pub thresholds: &'a AlarmThresholds,
}

/// The whole page. Never fails: a chart or image that cannot be drawn is replaced by a
/// sentence saying why, on the page.
pub fn render(inputs: &HtmlInputs<'_>) -> String {
    let r = inputs.report;
    let mut out = String::with_capacity(512 * 1024);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>gallop report: {}</title>\n<style>{}</style>\n</head>\n<body>\n",
        esc(&r.capture),
        CSS
    );
    let _ = writeln!(
        out,
        "<header><h1>Galloping report</h1><p class=\"sub\">{} &middot; {} conductor(s) &middot; \
         segmenter {} &middot; mapping {} &middot; overall {}</p></header>",
        esc(&r.capture),
        r.conductors.len(),
        esc(&r.segmenter),
        esc(&r.mapping),
        summary::badge(r.status)
    );
    notes::alarm_banner(&mut out, r);
    section(&mut out, "summary", "Summary", |o| summary::write(o, r));
    section(
        &mut out,
        "frame0",
        "Frame 0: taps, prompts, stations",
        |o| frame::write(o, inputs),
    );
    section(&mut out, "amplitude", "Amplitude over time", |o| {
        charts::amplitude(o, inputs)
    });
    section(&mut out, "spectrum", "Spectrum", |o| charts::spectrum(o, r));
    section(&mut out, "profile", "Amplitude along the span", |o| {
        charts::profile(o, inputs)
    });
    section(&mut out, "spacing", "Spacing over time", |o| {
        charts::spacing(o, inputs)
    });
    section(&mut out, "notes", "Alarms, assumptions and warnings", |o| {
        notes::write(o, r)
    });
    section(&mut out, "settings", "Settings and version", |o| {
        notes::settings(o, r)
    });
    out.push_str("</body>\n</html>\n");
    out
}

/// Renders the page and writes it to `path`.
pub fn write_html(path: &Path, inputs: &HtmlInputs<'_>) -> Result<(), ReportError> {
    std::fs::write(path, render(inputs)).map_err(|e| ReportError::write(path, e))
}

fn section(out: &mut String, id: &str, title: &str, body: impl FnOnce(&mut String)) {
    let _ = write!(out, "<section id=\"{id}\">\n<h2>{title}</h2>\n");
    body(out);
    out.push_str("</section>\n");
}

/// `s` with the five characters that mean something in HTML (text or a quoted attribute)
/// replaced by entities.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `v` with `digits` decimals, or words where it is not a finite number (the report's
/// numbers are finite by contract; the page never shows `NaN` or `inf`).
fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "(not a finite number)".into()
    }
}

/// The conductor's colour on the frame and the charts (click order, as the overlays).
fn color_of(tap: usize) -> String {
    let (r, g, b) = crate::plot::PALETTE[tap % crate::plot::PALETTE.len()];
    format!("#{r:02x}{g:02x}{b:02x}")
}

/// Big type and strong contrast for a tablet outdoors; one column under 900 px; charts and
/// the frame scale to the width; print keeps the status colours and starts no heading at a
/// page's foot.
const CSS: &str = "
:root{--ok:#1b7f3b;--sus:#a85d00;--nm:#b00020;--ink:#111;--mute:#555;--line:#ccc}
*{box-sizing:border-box}
body{font-family:'DejaVu Sans',Arial,Helvetica,sans-serif;color:var(--ink);background:#fff;margin:0 auto;padding:12px 18px;max-width:1280px;font-size:17px;line-height:1.4}
h1{font-size:28px;margin:4px 0}h2{font-size:22px;margin:18px 0 8px;border-bottom:2px solid var(--ink)}
.sub{color:var(--mute);margin:0 0 8px}
section{margin-bottom:14px;break-inside:avoid-page}
table{border-collapse:collapse;width:100%;margin:6px 0}
th,td{border:1px solid var(--line);padding:6px 8px;text-align:left;vertical-align:top}
th{background:#eee}
td.v{white-space:nowrap;font-variant-numeric:tabular-nums}
.ci{display:block;color:var(--mute);font-size:14px}
.badge{display:inline-block;padding:1px 8px;border-radius:4px;font-weight:bold;font-size:14px;color:#fff}
.b-ok{background:var(--ok)}.b-suspect{background:var(--sus)}.b-not_measurable,.b-lost{background:var(--nm)}
td.suspect{background:#fff3e0}td.not_measurable,tr.lost td{background:#fde7ea}
.nm{color:var(--nm);font-weight:bold}
.swatch{display:inline-block;width:14px;height:14px;border-radius:3px;margin-right:6px;vertical-align:middle}
.reasons{margin:2px 0 8px 0;padding-left:22px;font-size:15px}
.alarm{border:3px solid var(--nm);background:#fde7ea;padding:8px 12px;margin:8px 0;font-weight:bold}
.alarm.uncertain{border-color:var(--sus);background:#fff3e0}
figure{margin:6px 0}figcaption{color:var(--mute);font-size:15px}
svg.chart,svg.frame{width:100%;height:auto;display:block}
table.meta th,table.settings th{width:32%;font-weight:normal}
table.settings{font-size:14px}table.settings td,table.settings th{padding:3px 8px}
code{word-break:break-all}
.missing{color:var(--nm)}
@media print{body{max-width:none;font-size:12px}.alarm,td.suspect,td.not_measurable,tr.lost td,th,table.settings{-webkit-print-color-adjust:exact;print-color-adjust:exact}h2{break-after:avoid}}
";

#[cfg(test)]
mod tests;
