//! `report.json`, `displacement.csv`, `amplitude.png` and `spectrum.png` of `gallop measure`.
//!
//! The report leads with the figures a grid engineer asks for, per conductor and per pair in
//! spatial order (nearest plane first, then top down; conductors named `A`, `B`, ... or as the
//! operator named them), flat and with units in the names. Every conductor and pair carries a
//! [`Quality`]: each value `ok`, `suspect` (reported, with the reason) or `not_measurable`
//! (`null`, with the reason). The full stage-4 result
//! ([`Measurement`]: geometry decisions, spectra, stationarity, uncertainty budget) follows
//! under `details`.

use crate::plot::{Chart, Series, VLine, PALETTE};
use crate::ReportError;
use gallop_signal::{Measurement, Quality, Status};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The format tag of `report.json`.
pub const REPORT_FORMAT: &str = "gallop-report/2";

/// Tracking figures of one conductor (stages 1-3), filled in by the pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackInfo {
    /// Where the operator tapped, `[u_px, v_px]`.
    pub click_px: [f64; 2],
    /// The adsorbed prompt (P_center), `[u_px, v_px]`.
    pub prompt_px: [f64; 2],
    /// Analysed frames.
    pub frames: usize,
    /// Frames on which the segmenter found the conductor.
    pub tracked: usize,
    /// Frames on which it did not.
    pub lost: usize,
    /// Video frame ranges `[first, end)` of each loss.
    pub lost_frames: Vec<[usize; 2]>,
    /// Losses after which the conductor was found again.
    pub reacquisitions: usize,
    /// Frames with a usable fitted centreline.
    pub centreline_frames: usize,
}

/// One conductor's headline figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConductorReport {
    /// Its name (`A`, `B`, ... in spatial order, `G` for a ground wire, or `--names`).
    pub name: String,
    /// Its tap, 0-based in click order (how `--laser-conductor` and `--plane-offsets-m`
    /// refer to it).
    pub tap: usize,
    /// Whether the operator marked it as the ground (earth) wire.
    pub ground_wire: bool,
    /// Full (peak-to-trough) galloping amplitude, metres.
    pub amplitude_m: Option<f64>,
    /// Its 95 % interval `[lo, hi]`, metres.
    pub amplitude_ci95_m: Option<[f64; 2]>,
    /// Where on the first frame the amplitude occurs, `[u_px, v_px]`.
    pub amplitude_station_px: Option<[f64; 2]>,
    /// Where along the span, metres from the laser's aim point.
    pub amplitude_station_x_m: Option<f64>,
    /// Dominant galloping frequency, Hz.
    pub frequency_hz: Option<f64>,
    /// Its 95 % interval `[lo, hi]`, Hz.
    pub frequency_ci95_hz: Option<[f64; 2]>,
    /// Whether the ADF test found the displacement stationary (null when not tested).
    pub stationary: Option<bool>,
    /// Tracking.
    pub track: TrackInfo,
    /// The self-checks' verdict on each value above, with the reasons.
    pub quality: Quality,
}

/// One pair's headline figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairReport {
    /// The two conductors' names, in spatial order.
    pub conductors: [String; 2],
    /// Their taps (click order).
    pub taps: [usize; 2],
    /// Whether they are spatial neighbours (no conductor between them).
    pub adjacent: bool,
    /// Minimum inter-phase spacing over the clip and the span, metres.
    pub min_spacing_m: Option<f64>,
    /// Its 95 % interval `[lo, hi]`, metres.
    pub min_spacing_ci95_m: Option<[f64; 2]>,
    /// When it occurs, seconds from the first frame.
    pub min_spacing_time_s: Option<f64>,
    /// Where along the span, metres from the laser's aim point.
    pub min_spacing_station_x_m: Option<f64>,
    /// What the spacing rests on (measured or assumed planes).
    pub basis: Option<String>,
    /// The self-checks' verdict on `min_spacing_m`.
    pub quality: Quality,
}

/// The smallest spacing over all pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinSpacing {
    /// The pair's names.
    pub conductors: [String; 2],
    /// Minimum spacing, metres.
    pub min_spacing_m: f64,
    /// Its 95 % interval, metres.
    pub min_spacing_ci95_m: [f64; 2],
    /// When, seconds from the first frame.
    pub time_s: f64,
    /// That pair's `min_spacing_m` status.
    pub status: Status,
}

/// An alarm threshold crossed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    /// `amplitude` or `spacing`.
    pub kind: String,
    /// The conductor or pair it concerns, by name.
    pub conductors: Vec<String>,
    /// The measured value, metres.
    pub value_m: f64,
    /// The threshold, metres.
    pub threshold_m: f64,
    /// Whether even the favourable end of the 95 % interval crosses the threshold and the
    /// value passed its self-checks.
    pub certain: bool,
    /// The status of the value it rests on (an alarm on a suspect value is still raised).
    pub value_status: Status,
    /// A sentence for the operator.
    pub message: String,
}

/// Alarm thresholds (none by default).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct AlarmThresholds {
    /// Alarm when a conductor's amplitude exceeds this, metres.
    pub amplitude_m: Option<f64>,
    /// Alarm when a pair's minimum spacing falls below this (the clearance), metres.
    pub min_spacing_m: Option<f64>,
}

/// The whole `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Always [`REPORT_FORMAT`].
    pub format: String,
    /// gallop's version.
    pub version: String,
    /// The capture folder measured.
    pub capture: String,
    /// Segmentation backend (`line`, `sam2`).
    pub segmenter: String,
    /// Pixel-to-metre mapping (`pixel`, `ipm-elt`, `span-plane`).
    pub mapping: String,
    /// The settings of the run, as given.
    pub settings: serde_json::Value,
    /// The worst status over every conductor and pair.
    pub status: Status,
    /// Per conductor, in spatial order (nearest plane first, then top down).
    pub conductors: Vec<ConductorReport>,
    /// Every pair, in spatial order, neighbours first.
    pub pairs: Vec<PairReport>,
    /// The smallest measured spacing over all pairs (none without a measured pair).
    pub min_spacing: Option<MinSpacing>,
    /// Thresholds crossed.
    pub alarms: Vec<Alarm>,
    /// Things the user should know (assumptions, Nyquist, gaps, lost conductors).
    pub warnings: Vec<String>,
    /// What the camera-shake removal measured and did (`None` for runs made without it).
    pub stabilisation: Option<gallop_geometry::Stabilisation>,
    /// The full stage-4 result (conductors in click order there).
    pub details: Measurement,
}

/// Names and roles of the tapped conductors, in click order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Naming {
    /// One name per tap, in click order.
    pub names: Vec<String>,
    /// The tap the operator marked as the ground wire.
    pub ground_wire: Option<usize>,
}

impl Naming {
    /// Names for taps in spatial `order` (tap indices, nearest plane first, then top down):
    /// `given` in click order when the operator named them, else `A`, `B`, ... in spatial
    /// order and `G` for the ground wire.
    pub fn assign(
        order: &[usize],
        given: Option<&[String]>,
        ground_wire: Option<usize>,
    ) -> Result<Naming, String> {
        let n = order.len();
        if let Some(g) = ground_wire {
            if g >= n {
                return Err(format!(
                    "--ground-wire {g}: only {n} conductor(s) were tapped (taps count from 0)"
                ));
            }
        }
        let names = match given {
            Some(given) => {
                if given.len() != n {
                    return Err(format!(
                        "--names lists {} name(s) but {n} conductor(s) were tapped; give one per tap, in click order",
                        given.len()
                    ));
                }
                for (i, a) in given.iter().enumerate() {
                    if a.trim().is_empty() {
                        return Err(format!("--names: name {i} is empty"));
                    }
                    if given[..i].contains(a) {
                        return Err(format!("--names: `{a}` is given twice"));
                    }
                }
                given.to_vec()
            }
            None => {
                let mut names = vec![String::new(); n];
                let mut letter = 0u8;
                for &tap in order {
                    names[tap] = if Some(tap) == ground_wire {
                        "G".into()
                    } else {
                        let name = letter_name(letter);
                        letter = letter.saturating_add(1);
                        name
                    };
                }
                names
            }
        };
        Ok(Naming { names, ground_wire })
    }

    /// The name of tap `tap` (its index when unnamed).
    pub fn of(&self, tap: usize) -> String {
        self.names
            .get(tap)
            .cloned()
            .unwrap_or_else(|| format!("tap {tap}"))
    }
}

/// `text` with every "conductor N" / "conductors N and M" (N a tap index) naming the
/// conductor instead: "conductor 1" becomes "conductor A (tap 1)".
fn named(text: &str, names: &[String]) -> String {
    let mut out = String::with_capacity(text.len() + 16);
    let mut rest = text;
    while let Some(i) = rest.find("conductor") {
        let (head, tail) = rest.split_at(i);
        out.push_str(head);
        let word = if tail.starts_with("conductors ") {
            "conductors "
        } else if tail.starts_with("conductor ") {
            "conductor "
        } else {
            out.push_str("conductor");
            rest = &tail["conductor".len()..];
            continue;
        };
        out.push_str(word);
        let mut t = &tail[word.len()..];
        loop {
            let digits = t.bytes().take_while(u8::is_ascii_digit).count();
            let tap = t[..digits]
                .parse::<usize>()
                .ok()
                .filter(|&k| k < names.len());
            match tap {
                Some(k) => {
                    out.push_str(&format!("{} (tap {k})", names[k]));
                    t = &t[digits..];
                }
                None => break,
            }
            if word == "conductors " && t.starts_with(" and ") {
                out.push_str(" and ");
                t = &t[5..];
            } else {
                break;
            }
        }
        rest = t;
    }
    out.push_str(rest);
    out
}

/// `A`..`F`, skipping `G` (the ground wire's), then `H`..`Z`, then `P27`, `P28`, ...
fn letter_name(k: u8) -> String {
    let letters: Vec<char> = ('A'..='Z').filter(|&c| c != 'G').collect();
    match letters.get(k as usize) {
        Some(c) => c.to_string(),
        None => format!("P{}", k as usize + 1),
    }
}

impl Report {
    /// Assembles the report from the measurement (conductors in click order), the tracking
    /// figures (one `TrackInfo` per conductor, click order) and the conductors' names.
    pub fn new(
        capture: &str,
        segmenter: &str,
        settings: serde_json::Value,
        measurement: Measurement,
        tracks: Vec<TrackInfo>,
        naming: &Naming,
        thresholds: &AlarmThresholds,
    ) -> Self {
        let mut by_tap: Vec<Option<ConductorReport>> = measurement
            .conductors
            .iter()
            .zip(tracks)
            .map(|(c, track)| {
                let a = c.amplitude.value();
                let f = c.frequency.value();
                Some(ConductorReport {
                    name: naming.of(c.conductor),
                    tap: c.conductor,
                    ground_wire: naming.ground_wire == Some(c.conductor),
                    amplitude_m: a.map(|a| a.amplitude_m),
                    amplitude_ci95_m: a.map(|a| a.ci95_m),
                    amplitude_station_px: a.and_then(|a| a.station.pixel_first_frame),
                    amplitude_station_x_m: a.map(|a| a.station.x_m),
                    frequency_hz: f.map(|f| f.frequency_hz),
                    frequency_ci95_hz: f.map(|f| f.ci95_hz),
                    stationary: c.stationarity.value().map(|s| s.stationary),
                    track,
                    quality: c.quality.clone(),
                })
            })
            .collect();
        // Outputs follow space; a tap missing from the order (never, but cheap) goes last.
        let mut conductors: Vec<ConductorReport> = measurement
            .order
            .iter()
            .filter_map(|&t| by_tap.get_mut(t).and_then(Option::take))
            .collect();
        conductors.extend(by_tap.into_iter().flatten());
        let pos = |tap: usize| measurement.order.iter().position(|&t| t == tap);
        let mut pairs: Vec<PairReport> = measurement
            .pairs
            .iter()
            .map(|p| {
                let (a, b) = if pos(p.a) <= pos(p.b) {
                    (p.a, p.b)
                } else {
                    (p.b, p.a)
                };
                let s = p.spacing.value();
                PairReport {
                    conductors: [naming.of(a), naming.of(b)],
                    taps: [a, b],
                    adjacent: p.adjacent,
                    min_spacing_m: s.map(|s| s.min_spacing_m),
                    min_spacing_ci95_m: s.map(|s| s.ci95_m),
                    min_spacing_time_s: s.map(|s| s.time_s),
                    min_spacing_station_x_m: s.map(|s| s.station.x_m),
                    basis: s.map(|s| s.basis.clone()),
                    quality: p.quality.clone(),
                }
            })
            .collect();
        let min_spacing = pairs
            .iter()
            .filter_map(|p| {
                Some(MinSpacing {
                    conductors: p.conductors.clone(),
                    min_spacing_m: p.min_spacing_m?,
                    min_spacing_ci95_m: p.min_spacing_ci95_m?,
                    time_s: p.min_spacing_time_s?,
                    status: p.quality.of("min_spacing_m"),
                })
            })
            .min_by(|x, y| x.min_spacing_m.total_cmp(&y.min_spacing_m));
        let alarms = alarms(&conductors, &pairs, thresholds);
        // The stages speak of taps by index; the report speaks of conductors by name.
        let name = |t: &str| named(t, &naming.names);
        let mut warnings: Vec<String> = measurement.warnings.iter().map(|w| name(w)).collect();
        for q in conductors
            .iter_mut()
            .map(|c| &mut c.quality)
            .chain(pairs.iter_mut().map(|p| &mut p.quality))
        {
            for r in &mut q.reasons {
                r.message = name(&r.message);
            }
        }
        for c in &conductors {
            if c.track.tracked == 0 {
                warnings.push(format!(
                    "conductor {} was lost on every analysed frame; nothing is reported for it",
                    c.name
                ));
            }
        }
        let status = conductors
            .iter()
            .map(|c| c.quality.status)
            .chain(pairs.iter().map(|p| p.quality.status))
            .max()
            .unwrap_or(Status::Ok);
        Report {
            format: REPORT_FORMAT.into(),
            version: env!("CARGO_PKG_VERSION").into(),
            capture: capture.into(),
            segmenter: segmenter.into(),
            mapping: measurement.mapping.name().into(),
            settings,
            status,
            conductors,
            pairs,
            min_spacing,
            alarms,
            warnings,
            stabilisation: None,
            details: measurement,
        }
    }

    /// `text` with every "conductor N" (N a tap index) naming the conductor, as the report's
    /// warnings and reasons do: for the texts of `details`, which speak of taps.
    pub fn with_names(&self, text: &str) -> String {
        let names: Vec<String> = (0..self.conductors.len())
            .map(|t| self.name_of(t))
            .collect();
        named(text, &names)
    }

    /// The name of tap `tap`.
    pub fn name_of(&self, tap: usize) -> String {
        self.conductors
            .iter()
            .find(|c| c.tap == tap)
            .map(|c| c.name.clone())
            .unwrap_or_else(|| format!("tap {tap}"))
    }

    /// Writes `report.json`, `displacement.csv`, `amplitude.png` and `spectrum.png` into `dir`.
    pub fn write_all(&self, dir: &Path) -> Result<(), ReportError> {
        let json = serde_json::to_string_pretty(self).map_err(|e| ReportError::write(dir, e))?;
        let p = dir.join("report.json");
        std::fs::write(&p, json + "\n").map_err(|e| ReportError::write(&p, e))?;
        self.write_displacement_csv(&dir.join("displacement.csv"))?;
        self.amplitude_chart()
            .write_png(&dir.join("amplitude.png"))?;
        self.spectrum_chart().write_png(&dir.join("spectrum.png"))?;
        Ok(())
    }

    /// `displacement.csv`: `t_s` and, per conductor, the vertical displacement at its
    /// amplitude station (`D<i>_m`); empty cells where a conductor has no series or the
    /// sample was bridged across a gap.
    pub fn write_displacement_csv(&self, path: &Path) -> Result<(), ReportError> {
        use std::fmt::Write;
        let series: Vec<_> = self
            .details
            .conductors
            .iter()
            .map(|c| c.displacement.as_ref())
            .collect();
        // All series share the uniform time base; take the longest as the clock.
        let clock = series
            .iter()
            .flatten()
            .max_by_key(|s| s.t_s.len())
            .map(|s| s.t_s.clone())
            .unwrap_or_default();
        let mut out = String::from("t_s");
        for c in &self.details.conductors {
            let _ = write!(out, ",D_{}_m", self.name_of(c.conductor));
        }
        out.push('\n');
        for (k, t) in clock.iter().enumerate() {
            let _ = write!(out, "{t:.4}");
            for s in &series {
                match s {
                    Some(s) if k < s.t_s.len() && !s.gap[k] => {
                        let _ = write!(out, ",{:.5}", s.displacement_m[k]);
                    }
                    _ => out.push(','),
                }
            }
            out.push('\n');
        }
        std::fs::write(path, out).map_err(|e| ReportError::write(path, e))
    }

    /// The amplitude-time chart: the displacement at each conductor's amplitude station and
    /// its sliding-window peak-to-trough envelope.
    pub fn amplitude_chart(&self) -> Chart {
        let mut c = Chart::new(
            "Galloping displacement at the amplitude station",
            "time (s)",
            "vertical displacement D (m)",
        );
        for (i, r) in self.details.conductors.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            if let Some(d) = &r.displacement {
                let pts = d
                    .t_s
                    .iter()
                    .zip(&d.displacement_m)
                    .zip(&d.gap)
                    .map(|((&t, &v), &g)| (t, if g { f64::NAN } else { v }))
                    .collect();
                let name = self.name_of(r.conductor);
                let label = match r.amplitude.value() {
                    Some(a) => format!(
                        "{name} (A = {:.2} m peak-to-trough at x = {:.0} m)",
                        a.amplitude_m, a.station.x_m
                    ),
                    None => name,
                };
                c.series.push(Series {
                    name: label,
                    points: pts,
                    color,
                    markers: false,
                });
            }
            if let Some(a) = r.amplitude.value() {
                // Each window's peak-to-trough drawn as +-A/2 about zero: the envelope that the
                // amplitude is read from.
                let mut pts: Vec<(f64, f64)> = a
                    .envelope
                    .iter()
                    .map(|e| (e.t_s, e.amplitude_m / 2.0))
                    .collect();
                pts.extend(a.envelope.iter().map(|e| (e.t_s, -e.amplitude_m / 2.0)));
                c.series.push(Series {
                    name: format!(
                        "{} window peak-to-trough (+-A/2)",
                        self.name_of(r.conductor)
                    ),
                    points: pts,
                    color,
                    markers: true,
                });
            }
        }
        c
    }

    /// The spectrum chart with each conductor's dominant peak marked, in peak-to-trough
    /// metres: the convention of every amplitude gallop reports.
    pub fn spectrum_chart(&self) -> Chart {
        let mut c = Chart::new(
            "Spectrum of the displacement (Hann window), as peak-to-trough amplitude",
            "frequency (Hz)",
            "peak-to-trough amplitude (m)",
        );
        let mut f_max: f64 = 0.0;
        for (i, r) in self.details.conductors.iter().enumerate() {
            if let Some(f) = r.frequency.value() {
                c.series.push(Series {
                    name: self.name_of(r.conductor),
                    points: f
                        .spectrum
                        .frequency_hz
                        .iter()
                        .copied()
                        // The spectrum holds sinusoid amplitudes (half peak-to-trough): a
                        // clean tone's peak then reads as the amplitude reported beside it.
                        .zip(f.spectrum.amplitude_m.iter().map(|a| 2.0 * a))
                        .collect(),
                    color: PALETTE[i % PALETTE.len()],
                    markers: false,
                });
                c.vlines.push(VLine {
                    x: f.frequency_hz,
                    label: format!("{:.3} Hz", f.frequency_hz),
                });
                f_max = f_max.max(f.frequency_hz);
            }
        }
        if f_max > 0.0 {
            // Up to the fifth harmonic of the fastest conductor, where the content ends.
            let hi = c
                .series
                .iter()
                .flat_map(|s| s.points.last().map(|p| p.0))
                .fold(0.0, f64::max);
            c.x_range = Some((0.0, (f_max * 5.5).min(hi.max(f_max * 1.5))));
        }
        c
    }
}

fn alarms(conductors: &[ConductorReport], pairs: &[PairReport], t: &AlarmThresholds) -> Vec<Alarm> {
    let mut out = Vec::new();
    let hedge = |status: Status| match status {
        Status::Ok => String::new(),
        _ => " (uncertain: the value is suspect, see its quality)".to_string(),
    };
    if let Some(th) = t.amplitude_m {
        for c in conductors {
            if let (Some(a), Some(ci)) = (c.amplitude_m, c.amplitude_ci95_m) {
                if a > th || ci[1] > th {
                    let status = c.quality.of("amplitude_m");
                    out.push(Alarm {
                        kind: "amplitude".into(),
                        conductors: vec![c.name.clone()],
                        value_m: a,
                        threshold_m: th,
                        certain: ci[0] > th && status == Status::Ok,
                        value_status: status,
                        message: format!(
                            "conductor {} gallops {a:.2} m peak-to-trough (95 % {:.2}-{:.2} m), threshold {th:.2} m{}",
                            c.name,
                            ci[0],
                            ci[1],
                            hedge(status)
                        ),
                    });
                }
            }
        }
    }
    if let Some(th) = t.min_spacing_m {
        for p in pairs {
            if let (Some(s), Some(ci)) = (p.min_spacing_m, p.min_spacing_ci95_m) {
                if s < th || ci[0] < th {
                    let status = p.quality.of("min_spacing_m");
                    out.push(Alarm {
                        kind: "spacing".into(),
                        conductors: p.conductors.to_vec(),
                        value_m: s,
                        threshold_m: th,
                        certain: ci[1] < th && status == Status::Ok,
                        value_status: status,
                        message: format!(
                            "conductors {} and {} come within {s:.2} m (95 % {:.2}-{:.2} m), clearance {th:.2} m{}",
                            p.conductors[0],
                            p.conductors[1],
                            ci[0],
                            ci[1],
                            hedge(status)
                        ),
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conductor(a: f64, ci: [f64; 2]) -> ConductorReport {
        ConductorReport {
            name: "A".into(),
            tap: 0,
            ground_wire: false,
            amplitude_m: Some(a),
            amplitude_ci95_m: Some(ci),
            amplitude_station_px: None,
            amplitude_station_x_m: Some(10.0),
            frequency_hz: Some(0.3),
            frequency_ci95_hz: Some([0.29, 0.31]),
            stationary: Some(true),
            track: TrackInfo {
                click_px: [0.0, 0.0],
                prompt_px: [0.0, 0.0],
                frames: 10,
                tracked: 10,
                lost: 0,
                lost_frames: vec![],
                reacquisitions: 0,
                centreline_frames: 10,
            },
            quality: Quality::new(&gallop_signal::CONDUCTOR_VALUES),
        }
    }

    fn pair(s: f64, ci: [f64; 2]) -> PairReport {
        PairReport {
            conductors: ["A".into(), "B".into()],
            taps: [0, 1],
            adjacent: true,
            min_spacing_m: Some(s),
            min_spacing_ci95_m: Some(ci),
            min_spacing_time_s: Some(1.0),
            min_spacing_station_x_m: Some(0.0),
            basis: None,
            quality: Quality::new(&gallop_signal::PAIR_VALUES),
        }
    }

    #[test]
    fn messages_name_the_conductors() {
        let names = ["B".to_string(), "A".to_string(), "C".to_string()];
        assert_eq!(
            named("conductor 1: plane assumed; conductors 0 and 2 share no station", &names),
            "conductor A (tap 1): plane assumed; conductors B (tap 0) and C (tap 2) share no station"
        );
        assert_eq!(
            named("conductor 7 and conductors", &names),
            "conductor 7 and conductors"
        );
        assert_eq!(
            named("the conductor's plane", &names),
            "the conductor's plane"
        );
        let order = [1, 0, 2];
        let n = Naming::assign(&order, None, None).unwrap();
        assert_eq!(n.names, ["B", "A", "C"]);
        let g = Naming::assign(&order, None, Some(1)).unwrap();
        assert_eq!(g.names, ["A", "G", "B"]);
        assert!(Naming::assign(&order, None, Some(3)).is_err());
        let dup = ["x".to_string(), "x".to_string(), "y".to_string()];
        assert!(Naming::assign(&order, Some(&dup), None)
            .unwrap_err()
            .contains("twice"));
    }

    #[test]
    fn alarms_follow_thresholds_and_intervals() {
        let t = AlarmThresholds {
            amplitude_m: Some(2.0),
            min_spacing_m: Some(5.0),
        };
        // Clearly over, borderline (interval straddles), clearly under.
        let c = [
            conductor(2.5, [2.3, 2.7]),
            conductor(1.9, [1.7, 2.1]),
            conductor(1.0, [0.9, 1.1]),
        ];
        let p = [pair(4.0, [3.8, 4.2]), pair(8.0, [7.5, 8.5])];
        let a = alarms(&c, &p, &t);
        assert_eq!(a.len(), 3, "{a:?}");
        assert!(a[0].certain && a[0].kind == "amplitude");
        assert!(!a[1].certain);
        assert!(a[2].kind == "spacing" && a[2].certain);
        assert!(alarms(&c, &p, &AlarmThresholds::default()).is_empty());
    }
}
