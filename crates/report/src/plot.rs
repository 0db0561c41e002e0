//! Line charts as PNG (plotters, bitmap backend, embedded font).

use crate::ReportError;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font as plotters' "sans-serif"; idempotent.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded file is a valid TTF; a failure here is a build defect, not user input.
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            panic!("embedded DejaVuSans.ttf failed to load");
        }
    });
}

/// One curve of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points `(x, y)`; non-finite points are skipped (a gap in the line).
    pub points: Vec<(f64, f64)>,
    /// RGB colour.
    pub color: (u8, u8, u8),
    /// Draw markers at the points instead of a line.
    pub markers: bool,
}

/// A labelled vertical marker line (e.g. a spectral peak).
#[derive(Debug, Clone)]
pub struct VLine {
    /// Where, in x units.
    pub x: f64,
    /// Its label.
    pub label: String,
}

/// A labelled horizontal line (e.g. a clearance or an alarm threshold).
#[derive(Debug, Clone)]
pub struct HLine {
    /// Where, in y units.
    pub y: f64,
    /// Its label.
    pub label: String,
    /// RGB colour.
    pub color: (u8, u8, u8),
}

/// A line chart.
#[derive(Debug, Clone)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// X axis label with unit.
    pub x_label: String,
    /// Y axis label with unit.
    pub y_label: String,
    /// The curves.
    pub series: Vec<Series>,
    /// Vertical marker lines.
    pub vlines: Vec<VLine>,
    /// Horizontal lines across the plot (the automatic y range takes them in).
    pub hlines: Vec<HLine>,
    /// Fixed x range; the data's range when `None`.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; the data's range (with a margin) when `None`.
    pub y_range: Option<(f64, f64)>,
    /// Image size in pixels.
    pub size_px: (u32, u32),
}

impl Chart {
    /// An empty 1000x600 chart with the given title and axis labels.
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            vlines: Vec::new(),
            hlines: Vec::new(),
            x_range: None,
            y_range: None,
            size_px: (1000, 600),
        }
    }

    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let finite = || {
            self.series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
        };
        let span = |it: &mut dyn Iterator<Item = f64>| {
            it.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
        };
        let fix = |(lo, hi): (f64, f64), margin: f64| {
            if !lo.is_finite() {
                return (0.0, 1.0);
            }
            let pad = if hi > lo { (hi - lo) * margin } else { 0.5 };
            (lo - pad, hi + pad)
        };
        let x = self
            .x_range
            .unwrap_or_else(|| fix(span(&mut finite().map(|p| p.0)), 0.0));
        let y = self.y_range.unwrap_or_else(|| {
            let hlines = self.hlines.iter().map(|h| h.y).filter(|y| y.is_finite());
            let (lo, hi) = fix(span(&mut finite().map(|p| p.1).chain(hlines)), 0.08);
            // Headroom above the data for the legend, so it never hides a curve.
            let rows = self.series.len() as f64;
            if rows > 1.0 {
                (lo, hi + (hi - lo) * (0.06 * rows).min(0.6))
            } else {
                (lo, hi)
            }
        });
        (x, y)
    }

    /// Draws the chart into a PNG file.
    pub fn write_png(&self, path: &Path) -> Result<(), ReportError> {
        register_font();
        let (w, h) = self.size_px;
        // Drawn into a buffer and encoded by the workspace's `image`: plotters' own encoder
        // would pull in a second, older `image` (and its PNG stack) just to write the file.
        let mut rgb = vec![0u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, self.size_px).into_drawing_area();
            self.draw(&root)
                .and_then(|()| root.present().map_err(|e| e.to_string()))
                .map_err(|e| ReportError::write(path, e))?;
        }
        let img = image::RgbImage::from_raw(w, h, rgb)
            .ok_or_else(|| ReportError::write(path, "chart buffer has the wrong size"))?;
        img.save_with_format(path, image::ImageFormat::Png)
            .map_err(|e| ReportError::write(path, e))
    }

    /// The chart as an SVG document (text as text, so it stays sharp in print); the error is
    /// plotters' message.
    pub fn to_svg(&self) -> Result<String, String> {
        register_font();
        let mut out = String::new();
        {
            let root = SVGBackend::with_string(&mut out, self.size_px).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(|e| e.to_string())?;
        }
        Ok(out)
    }

    /// Draws the chart on any plotters backend.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let err = |e: &dyn std::fmt::Display| e.to_string();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let ((x0, x1), (y0, y1)) = self.ranges();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
        for s in &self.series {
            let color = RGBColor(s.color.0, s.color.1, s.color.2);
            let style = ShapeStyle::from(&color).stroke_width(2);
            // Split at non-finite points so a lost stretch shows as a gap, not a straight line.
            let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    runs.last_mut().expect("non-empty").push((x, y));
                } else if !runs.last().expect("non-empty").is_empty() {
                    runs.push(Vec::new());
                }
            }
            let mut first = true;
            for run in runs.into_iter().filter(|r| !r.is_empty()) {
                let anno = if s.markers {
                    chart
                        .draw_series(run.iter().map(|&p| Circle::new(p, 4, style.filled())))
                        .map_err(|e| err(&e))?
                } else {
                    chart
                        .draw_series(LineSeries::new(run, style))
                        .map_err(|e| err(&e))?
                };
                if first {
                    anno.label(s.name.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                    });
                    first = false;
                }
            }
        }
        for h in &self.hlines {
            let color = RGBColor(h.color.0, h.color.1, h.color.2);
            chart
                .draw_series(LineSeries::new(
                    vec![(x0, h.y), (x1, h.y)],
                    ShapeStyle::from(&color).stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    h.label.clone(),
                    (x0 + (x1 - x0) * 0.01, h.y),
                    ("sans-serif", 16).into_font().color(&color),
                )))
                .map_err(|e| err(&e))?;
        }
        for v in &self.vlines {
            chart
                .draw_series(LineSeries::new(
                    vec![(v.x, y0), (v.x, y1)],
                    ShapeStyle::from(&RED).stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    v.label.clone(),
                    (v.x, y1 - (y1 - y0) * 0.04),
                    ("sans-serif", 16).into_font().color(&RED),
                )))
                .map_err(|e| err(&e))?;
        }
        if self.series.len() > 1 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 15))
                .draw()
                .map_err(|e| err(&e))?;
        }
        Ok(())
    }
}

/// A palette of distinguishable colours, one per conductor or method.
pub const PALETTE: [(u8, u8, u8); 6] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_chart_with_gaps_and_markers() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.png");
        let mut c = Chart::new("Displacement", "t (s)", "D (m)");
        let mut pts: Vec<(f64, f64)> = (0..200)
            .map(|i| (i as f64 * 0.1, (i as f64 * 0.3).sin()))
            .collect();
        pts[50].1 = f64::NAN;
        c.series.push(Series {
            name: "phase A".into(),
            points: pts,
            color: PALETTE[0],
            markers: false,
        });
        c.series.push(Series {
            name: "peaks".into(),
            points: vec![(5.0, 1.0)],
            color: PALETTE[1],
            markers: true,
        });
        c.vlines.push(VLine {
            x: 3.0,
            label: "0.30 Hz".into(),
        });
        c.write_png(&path).unwrap();
        if let Ok(keep) = std::env::var("GALLOP_KEEP_PLOT") {
            std::fs::copy(&path, keep).unwrap();
        }
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1000, 600));
        // Something besides white was drawn: the curve's colour appears.
        let blue = img
            .pixels()
            .filter(|p| p.0 == [PALETTE[0].0, PALETTE[0].1, PALETTE[0].2])
            .count();
        assert!(blue > 100, "{blue}");
    }

    #[test]
    fn unwritable_path_is_an_error() {
        let c = Chart::new("x", "x", "y");
        let e = c
            .write_png(Path::new("/nonexistent/dir/c.png"))
            .unwrap_err();
        assert!(e.to_string().contains("/nonexistent/dir/c.png"));
    }
}
