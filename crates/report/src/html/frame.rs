//! Frame 0 as a JPEG in a `data:` URI, under an SVG layer drawn in the frame's own pixels:
//! each conductor's traced centreline, tap, adsorbed prompt, name and amplitude station, and
//! the laser's aim point. Text stays text (sharp on a tablet and in print, escaped).

use super::{color_of, esc, num, HtmlInputs};
use crate::report::{ConductorReport, Report};
use base64::Engine;
use image::RgbImage;
use std::fmt::Write;

/// Frames wider than this are scaled down before they are embedded (the annotations keep the
/// frame's own pixel coordinates): a 4K frame would triple the page for no visible gain on a
/// tablet.
pub const MAX_FRAME_WIDTH_PX: u32 = 1600;

/// JPEG quality of the embedded frame (as the overlays').
const JPEG_QUALITY: u8 = crate::overlay::JPEG_QUALITY;

/// The frame as a JPEG `data:` URI, scaled to at most [`MAX_FRAME_WIDTH_PX`] wide.
fn data_uri(rgb: &RgbImage) -> Result<String, String> {
    let (w, h) = rgb.dimensions();
    let scaled;
    let img = if w > MAX_FRAME_WIDTH_PX {
        let nh = ((h as u64 * MAX_FRAME_WIDTH_PX as u64) / w as u64).max(1) as u32;
        scaled = image::imageops::resize(
            rgb,
            MAX_FRAME_WIDTH_PX,
            nh,
            image::imageops::FilterType::Triangle,
        );
        &scaled
    } else {
        rgb
    };
    let (iw, ih) = img.dimensions();
    let (Ok(w16), Ok(h16)) = (u16::try_from(iw), u16::try_from(ih)) else {
        return Err(format!("a {iw}x{ih} frame is larger than a JPEG can hold"));
    };
    let mut bytes = Vec::with_capacity(iw as usize * ih as usize / 8);
    jpeg_encoder::Encoder::new(&mut bytes, JPEG_QUALITY)
        .encode(img.as_raw(), w16, h16, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| e.to_string())?;
    Ok(format!(
        "data:image/jpeg;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    ))
}

/// The annotated frame, or a sentence saying why there is none.
pub(super) fn write(out: &mut String, inputs: &HtmlInputs<'_>) {
    let Some(f) = inputs.frame0 else {
        out.push_str("<p class=\"missing\">Frame 0 was not available to this report.</p>\n");
        return;
    };
    let uri = match data_uri(f.rgb) {
        Ok(u) => u,
        Err(e) => {
            let _ = writeln!(
                out,
                "<p class=\"missing\">Frame 0 could not be embedded: {}</p>",
                esc(&e)
            );
            return;
        }
    };
    let (w, h) = f.rgb.dimensions();
    // Marks scale with the frame so they read the same on 720p and 4K.
    let unit = (w.max(h) as f64 / 1280.0).max(0.5);
    let _ = write!(
        out,
        "<figure><svg class=\"frame\" viewBox=\"0 0 {w} {h}\" role=\"img\" \
         aria-label=\"frame 0 with the conductors' taps, prompts and stations\">\
         <image href=\"{uri}\" x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\"/>\n\
         <g font-family=\"DejaVu Sans, Arial, sans-serif\" font-size=\"{fs}\" \
         stroke-linejoin=\"round\" paint-order=\"stroke\">\n",
        fs = num(18.0 * unit, 1)
    );
    let r = inputs.report;
    for (tap, line) in f.centrelines_px.iter().enumerate() {
        let Some(line) = line else { continue };
        let pts: Vec<String> = line
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .map(|p| format!("{:.1},{:.1}", p[0], p[1]))
            .collect();
        let _ = writeln!(
            out,
            "<polyline class=\"centreline\" points=\"{}\" fill=\"none\" stroke=\"{}\" \
             stroke-width=\"{}\" stroke-opacity=\"0.8\"/>",
            pts.join(" "),
            color_of(tap),
            num(2.0 * unit, 1)
        );
    }
    for c in &r.conductors {
        conductor_marks(out, c, unit);
    }
    if let Some(px) = inputs.laser_aim_px {
        laser_mark(out, r, px, unit);
    }
    out.push_str(
        "</g></svg>\n<figcaption>Ring: the operator's tap; dot: the prompt it snapped to; \
         line: the centreline traced on frame 0; diamond: where the amplitude was measured; \
         red cross: where the laser rangefinder aims (the optical axis).</figcaption></figure>\n",
    );
}

/// A conductor's tap, prompt, name and amplitude station.
fn conductor_marks(out: &mut String, c: &ConductorReport, unit: f64) {
    let col = color_of(c.tap);
    let [tu, tv] = c.track.click_px;
    let [pu, pv] = c.track.prompt_px;
    let s = 9.0 * unit;
    // The tap: a hollow ring (white under the colour, to show on any sky); the prompt: a
    // filled dot with a white rim.
    let _ = writeln!(
        out,
        "<g class=\"tap\" data-conductor=\"{name}\"><circle cx=\"{tu}\" cy=\"{tv}\" r=\"{s}\" \
         fill=\"none\" stroke=\"#fff\" stroke-width=\"{w4}\"/><circle cx=\"{tu}\" cy=\"{tv}\" \
         r=\"{s}\" fill=\"none\" stroke=\"{col}\" stroke-width=\"{w2}\"/>\
         <circle class=\"prompt\" cx=\"{pu}\" cy=\"{pv}\" r=\"{r4}\" fill=\"{col}\" \
         stroke=\"#fff\" stroke-width=\"{w1}\"/>\
         <text x=\"{lx}\" y=\"{ly}\" fill=\"{col}\" stroke=\"#fff\" stroke-width=\"{w4}\" \
         font-weight=\"bold\" font-size=\"{big}\">{name} (tap {tap})</text></g>",
        name = esc(&c.name),
        tap = c.tap,
        tu = num(tu, 1),
        tv = num(tv, 1),
        pu = num(pu, 1),
        pv = num(pv, 1),
        s = num(s, 1),
        r4 = num(4.0 * unit, 1),
        w1 = num(1.5 * unit, 1),
        w2 = num(2.5 * unit, 1),
        w4 = num(4.0 * unit, 1),
        lx = num(pu + 14.0 * unit, 1),
        ly = num(pv - 12.0 * unit, 1),
        big = num(24.0 * unit, 1),
    );
    if let Some([su, sv]) = c.amplitude_station_px {
        // A diamond at the station, labelled with its place along the span.
        let d = 10.0 * unit;
        let _ = writeln!(
            out,
            "<g class=\"station\" data-conductor=\"{name}\"><path d=\"M{x} {y0} L{x1} {y} L{x} {y1} \
             L{x0} {y} Z\" fill=\"none\" stroke=\"#fff\" stroke-width=\"{w4}\"/><path \
             d=\"M{x} {y0} L{x1} {y} L{x} {y1} L{x0} {y} Z\" fill=\"none\" stroke=\"{col}\" \
             stroke-width=\"{w2}\"/><text x=\"{x}\" y=\"{ty}\" text-anchor=\"middle\" \
             fill=\"{col}\" stroke=\"#fff\" stroke-width=\"{w4}\">{name}: amplitude station{at}</text></g>",
            name = esc(&c.name),
            x = num(su, 1),
            y = num(sv, 1),
            x0 = num(su - d, 1),
            x1 = num(su + d, 1),
            y0 = num(sv - d, 1),
            y1 = num(sv + d, 1),
            ty = num(sv + d + 20.0 * unit, 1),
            w2 = num(2.5 * unit, 1),
            w4 = num(4.0 * unit, 1),
            at = c
                .amplitude_station_x_m
                .map(|x| format!(" (x = {} m)", num(x, 1)))
                .unwrap_or_default(),
        );
    }
}

/// The laser's aim point, a red cross-hair, naming the conductor it is aimed at.
fn laser_mark(out: &mut String, r: &Report, [lu, lv]: [f64; 2], unit: f64) {
    let target = r
        .details
        .geometry
        .as_ref()
        .map(|g| format!(" at {}", esc(&r.name_of(g.laser_conductor))))
        .unwrap_or_default();
    let s = 16.0 * unit;
    let _ = writeln!(
        out,
        "<g class=\"laser\" stroke=\"#e00000\" stroke-width=\"{w2}\"><circle cx=\"{u}\" cy=\"{v}\" \
         r=\"{r}\" fill=\"none\"/><path d=\"M{a} {v} H{b} M{u} {c} V{d}\"/>\
         <text x=\"{tx}\" y=\"{ty}\" fill=\"#e00000\" stroke=\"#fff\" stroke-width=\"{w4}\">\
         laser aim{target}</text></g>",
        u = num(lu, 1),
        v = num(lv, 1),
        r = num(s * 0.6, 1),
        a = num(lu - s, 1),
        b = num(lu + s, 1),
        c = num(lv - s, 1),
        d = num(lv + s, 1),
        tx = num(lu + s + 4.0 * unit, 1),
        ty = num(lv + s, 1),
        w2 = num(2.0 * unit, 1),
        w4 = num(4.0 * unit, 1),
    );
}
