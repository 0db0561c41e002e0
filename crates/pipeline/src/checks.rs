//! The tracking stage's self-checks: is what was tracked a conductor, and did its centreline
//! stay on it? Their findings go into the same per-value [`Quality`] the signal stage fills,
//! so a report has one verdict per value whatever stage doubted it.

use crate::run::FrameResult;
use gallop_capture::Frame;
use gallop_imgproc::bundle::{bar_between, bundle_around};
use gallop_imgproc::support::{support, Support};
use gallop_prompt::Adsorbed;
use gallop_signal::{Measurement, Quality, Status};

/// Analysed frames between two support checks (the first frame is always checked): often
/// enough to see a centreline drift off its wire, cheap next to tracking.
const EVERY_FRAMES: usize = 10;
/// Least share of a centreline's points on a line, on average over the checked frames.
const MIN_ON_LINE: f64 = 0.8;
/// Longest stretch of a centreline off any line, as a share of its length, on the worst frame.
const MAX_GAP: f64 = 0.2;
/// Least share of the image width a conductor's first centreline spans: a span seen from its
/// side crosses most of the image, a branch or a dropper does not.
const MIN_EXTENT: f64 = 0.35;
/// Largest conductor diameter the laser range may imply, metres (a bundle's sub-conductor,
/// widened by blur, stays well below it).
const MAX_IMPLIED_DIAMETER_M: f64 = 0.5;
/// Smallest, metres: thinner than any conductor even before blur.
const MIN_IMPLIED_DIAMETER_M: f64 = 0.004;
/// Least height of the laser conductor above the camera, metres (clearances put phases 6 m
/// and more above the ground, a tripod holds the camera at 1-2 m).
const MIN_HEIGHT_M: f64 = 3.0;
/// Below this (metres) two phases would have flashed over: the taps are not on two conductors.
const MIN_PLAUSIBLE_SPACING_M: f64 = 0.3;

/// The rows of a bundle's sub-lines relative to its centreline `pts`, found around the
/// centreline's point nearest the tap's column, and a bar that fits between them. The tap's
/// adsorption measured the bundle relative to its own centre, which may sit off the bundle's
/// or see no bundle at all (suqian seed 1's lower phase: one 5 px bar across two sub-lines,
/// 5.5 px below the centre), while the tracker centres the bundle it finds itself; judged at
/// the tap's offsets, a centreline on the bundle read as off every line. The tap's own rows
/// and width when no bundle is centred on the centreline there (a single conductor).
fn sub_lines_around(frame: &Frame, pts: &[[f64; 2]], tap: &Adsorbed) -> (Vec<f64>, f64) {
    let own = (tap.sub_offsets.clone(), tap.width_px);
    let Some(centre) = pts.iter().min_by(|a, b| {
        (a[0] - tap.centre_px[0])
            .abs()
            .total_cmp(&(b[0] - tap.centre_px[0]).abs())
    }) else {
        return own;
    };
    match bundle_around(frame.luma(), *centre, tap.polarity) {
        Some(b) if b.sub_offsets.len() > 1 => {
            // Offsets are from the sub-line point `line_px`; the centreline's row there is
            // the centre's, carried along its slope.
            let centre_v = centre[1] + b.slope * (b.line_px[0] - centre[0]);
            let rows: Vec<f64> = b
                .sub_offsets
                .iter()
                .map(|o| o + b.line_px[1] - centre_v)
                .collect();
            // As the tracker's bar: one that fits between neighbouring sub-lines.
            let width_px = tap.width_px.min(bar_between(&rows));
            (rows, width_px)
        }
        _ => own,
    }
}

/// What the checks saw of one conductor over the frames judged.
#[derive(Debug, Clone, Default)]
pub struct TrackChecks {
    checked_frames: usize,
    on_line_sum: f64,
    worst_gap: f64,
    worst_gap_frame: usize,
    first_extent: Option<f64>,
    /// Analysed frames on which the occlusion stage moved pixels to or from another track,
    /// suppressed it as a duplicate, or it was lost.
    contested_frames: usize,
}

/// What the checks saw of one conductor on one analysed frame.
#[derive(Debug, Clone, Copy, Default)]
struct Seen {
    contested: bool,
    /// On a checked frame: the share of the centreline on a line and its longest gap.
    support: Option<(f64, f64)>,
}

/// The tracking checks of every conductor of a run: a record per analysed frame, so a live
/// run judges its window (a branch that crossed a wire an hour ago does not flag it now).
#[derive(Debug, Clone, Default)]
pub struct Checks {
    /// Per analysed frame held: its video index and what each conductor showed.
    records: Vec<(usize, Vec<Seen>)>,
    /// Each conductor's extent on the first frame it was checked on (the tap's own verdict).
    first_extent: Vec<Option<f64>>,
    /// Each conductor's sub-lines, rows from its centreline, and the bar width to look for
    /// them with, found on the first frame it was checked on (see [`sub_lines_around`]).
    sub_lines: Vec<Option<(Vec<f64>, f64)>>,
    analysed: usize,
}

impl Checks {
    /// Looks at one analysed frame's result.
    pub fn frame(&mut self, frame: &Frame, prompts: &[Adsorbed], result: &FrameResult) {
        let centrelines: Vec<Option<&[[f64; 2]]>> = result
            .conductors
            .iter()
            .map(|cf| cf.centreline.as_ref().map(|cl| cl.points_px.as_slice()))
            .collect();
        if self.first_extent.len() < centrelines.len() {
            self.first_extent.resize(centrelines.len(), None);
        }
        if self.sub_lines.len() < centrelines.len() {
            self.sub_lines.resize(centrelines.len(), None);
        }
        let mut seen: Vec<Seen> = result
            .conductors
            .iter()
            .map(|cf| {
                let o = &cf.occlusion;
                Seen {
                    contested: o.gained_px > 0
                        || o.lost_px > 0
                        || o.duplicate
                        || cf.centreline.is_none(),
                    support: None,
                }
            })
            .collect();
        let k = self.analysed;
        self.analysed += 1;
        if k.is_multiple_of(EVERY_FRAMES) {
            let width = frame.luma().width() as f64;
            for ((((c, pts), p), extent), subs) in seen
                .iter_mut()
                .zip(&centrelines)
                .zip(prompts)
                .zip(self.first_extent.iter_mut())
                .zip(self.sub_lines.iter_mut())
            {
                let Some(pts) = pts else { continue };
                if extent.is_none() && pts.len() >= 2 {
                    *extent = Some((pts[pts.len() - 1][0] - pts[0][0]).abs() / width);
                }
                let (subs, width_px) = subs.get_or_insert_with(|| sub_lines_around(frame, pts, p));
                let s: Support = support(frame.luma(), pts, subs, p.polarity, *width_px, 2.0, 4.0);
                if s.points > 0 {
                    c.support = Some((s.on_line_fraction, s.longest_gap_fraction));
                }
            }
        }
        self.records.push((frame.index, seen));
    }

    /// The checks of the frames from the `k`-th held on (a window of a live run).
    pub fn window(&self, k: usize) -> Checks {
        Checks {
            records: self.records[k.min(self.records.len())..].to_vec(),
            first_extent: self.first_extent.clone(),
            sub_lines: self.sub_lines.clone(),
            analysed: self.analysed,
        }
    }

    /// Forgets the first `k` frames' records.
    pub fn forget(&mut self, k: usize) {
        self.records.drain(..k.min(self.records.len()));
    }

    /// Each conductor's findings over the frames held, in frame order (so the sums are
    /// those a single pass over the run makes).
    fn conductors(&self) -> Vec<TrackChecks> {
        let mut out: Vec<TrackChecks> = self
            .first_extent
            .iter()
            .map(|&first_extent| TrackChecks {
                first_extent,
                ..TrackChecks::default()
            })
            .collect();
        for (index, seen) in &self.records {
            for (c, s) in out.iter_mut().zip(seen) {
                c.contested_frames += usize::from(s.contested);
                let Some((on_line, gap)) = s.support else {
                    continue;
                };
                c.checked_frames += 1;
                c.on_line_sum += on_line;
                if gap > c.worst_gap {
                    c.worst_gap = gap;
                    c.worst_gap_frame = *index;
                }
            }
        }
        out
    }

    /// Adds the findings to `m`'s conductors (click order) and pairs; `prompts` give each
    /// conductor's width for the range's plausibility, `fx_px` the focal length.
    pub fn apply(&self, m: &mut Measurement, prompts: &[Adsorbed], fx_px: f64) {
        if let Some(g) = &m.geometry {
            let range_m = g.range.mean_m;
            let height_m = g.laser_point_m[2];
            let pitch_deg = g.pitch_deg;
            let laser = g.laser_conductor;
            let mut flags: Vec<(&str, String)> = Vec::new();
            if let Some(p) = prompts.get(laser) {
                // The imaged width includes the optics' blur (a pixel or two), so the implied
                // diameter is an upper bound of the real one; units are off by 10-1000x.
                let implied_m = p.width_px * range_m / fx_px;
                if implied_m > MAX_IMPLIED_DIAMETER_M {
                    flags.push((
                        "range_implausible",
                        format!(
                            "the laser range of {range_m:.1} m makes the {:.1} px wide conductor {implied_m:.2} m thick (conductors are 10-50 mm, bundles at most about 0.5 m): is range_m in sensors.csv in millimetres or centimetres?",
                            p.width_px
                        ),
                    ));
                } else if implied_m < MIN_IMPLIED_DIAMETER_M {
                    flags.push((
                        "range_implausible",
                        format!(
                            "the laser range of {range_m:.3} m makes the {:.1} px wide conductor {:.1} mm thick (conductors are 10-50 mm): is range_m in sensors.csv in kilometres, or aimed at something near?",
                            p.width_px,
                            implied_m * 1e3
                        ),
                    ));
                }
            }
            if height_m.abs() < MIN_HEIGHT_M {
                let hint = gallop_geometry::radians_hint(pitch_deg);
                flags.push((
                    "pitch_implausible",
                    format!(
                        "with the gimbal pitch of {pitch_deg:.2} deg the laser conductor is {height_m:.2} m above the camera (overhead conductors are at least {MIN_HEIGHT_M} m above a tripod): the pitch in sensors.csv is probably wrong (units, sign or the gimbal's zero){hint}"
                    ),
                ));
            }
            for (code, message) in &flags {
                m.flag_metric(code, message);
            }
        }
        let conductors = self.conductors();
        for (r, c) in m.conductors.iter_mut().zip(&conductors) {
            flag_conductor(&mut r.quality, c);
        }
        // A tap on a branch or a tree does not only give a wrong line: the occlusion stage
        // shares pixels between it and the real conductors it touches.
        let not_conductors: Vec<usize> = conductors
            .iter()
            .enumerate()
            .filter(|(_, c)| c.not_conductor_like() || c.off_ridge())
            .map(|(i, _)| i)
            .collect();
        if !not_conductors.is_empty() {
            let list = not_conductors
                .iter()
                .map(|c| format!("conductor {c}"))
                .collect::<Vec<_>>()
                .join(", ");
            for (r, c) in m.conductors.iter_mut().zip(&conductors) {
                if not_conductors.contains(&r.conductor) || c.contested_frames == 0 {
                    continue;
                }
                r.quality.flag_all(
                    "disturbed_by_non_conductor",
                    format!(
                        "on {} analysed frames this conductor's mask was shared with another track or lost, and {list} is probably not a conductor: its pixels may have been taken for this one; measure again without that tap",
                        c.contested_frames
                    ),
                );
            }
        }
        let tracks: Vec<(usize, &Quality)> = m
            .conductors
            .iter()
            .map(|r| (r.conductor, &r.quality))
            .collect();
        let tainted = suspect_tracks(&tracks);
        for p in &mut m.pairs {
            taint_pair(&tainted, p.a, p.b, &mut p.quality);
        }
        for p in &mut m.pairs {
            if let Some(s) = p.spacing.value() {
                if s.min_spacing_m < MIN_PLAUSIBLE_SPACING_M {
                    p.quality.flag(
                        "min_spacing_m",
                        Status::Suspect,
                        "conductors_touch",
                        format!(
                            "the two tracked lines come within {:.3} m: phases that close would have flashed over, so one tap is probably not on a conductor (a branch, a dropper) or both are on the same one; check the taps",
                            s.min_spacing_m
                        ),
                    );
                }
            }
        }
    }
}

/// Findings on a conductor that say its track may not be the conductor at all.
const TRACK_CODES: [&str; 3] = [
    "not_conductor_like",
    "off_ridge",
    "disturbed_by_non_conductor",
];

/// The code for a conductor that shows no galloping while another in the span does.
const NO_GALLOP: &str = "no_galloping_seen";

/// The conductors whose track is suspect, with the first such finding's code. Besides the
/// track findings: the phases of a span gallop together, so a conductor whose frequency is
/// not measurable while another's is has a track that did not follow its conductor (huaian
/// seed 9: C's line slid at 0.025 Hz while A and B galloped at 0.370 Hz, and B-C read 6.199 m
/// for 8.054, marked ok). When none gallops (a calm day) no one is singled out.
fn suspect_tracks(tracks: &[(usize, &Quality)]) -> Vec<(usize, &'static str)> {
    let measurable = |q: &Quality| q.of("frequency_hz") != Status::NotMeasurable;
    let any_gallops = tracks.iter().any(|(_, q)| measurable(q));
    tracks
        .iter()
        .filter_map(|(c, q)| {
            TRACK_CODES
                .iter()
                .copied()
                .find(|code| q.reasons.iter().any(|f| f.code == *code))
                .or_else(|| (any_gallops && !measurable(q)).then_some(NO_GALLOP))
                .map(|code| (*c, code))
        })
        .collect()
}

/// A spacing is only as good as the two tracks it is measured between: a pair with a
/// conductor whose track left the wire, is no conductor, or was disturbed by one is suspect
/// too (huaian seed 15: C tracked a tree, and B-C read 7.275 m for 8.054, marked ok).
fn taint_pair(tainted: &[(usize, &'static str)], a: usize, b: usize, q: &mut Quality) {
    for &(c, code) in tainted.iter().filter(|(c, _)| *c == a || *c == b) {
        q.flag(
            "min_spacing_m",
            Status::Suspect,
            code,
            if code == NO_GALLOP {
                format!(
                    "conductor {c} shows no galloping while the span's other conductors do (see that conductor): its track probably did not follow it, and the spacing is measured to that track"
                )
            } else {
                format!(
                    "conductor {c}'s track is suspect ({code}, see that conductor): the spacing is measured to a line that may not be the conductor"
                )
            },
        );
    }
}

impl TrackChecks {
    fn not_conductor_like(&self) -> bool {
        self.first_extent.is_some_and(|e| e < MIN_EXTENT)
    }

    fn on_line(&self) -> f64 {
        self.on_line_sum / self.checked_frames.max(1) as f64
    }

    fn off_ridge(&self) -> bool {
        self.checked_frames > 0 && (self.on_line() < MIN_ON_LINE || self.worst_gap > MAX_GAP)
    }
}

fn flag_conductor(q: &mut Quality, c: &TrackChecks) {
    if let Some(e) = c.first_extent {
        if e < MIN_EXTENT {
            q.flag_all(
                "not_conductor_like",
                format!(
                    "the tracked line spans only {:.0} % of the image width on the first frame (a conductor seen from the side of its span crosses at least {:.0} %): it may be a branch, a dropper or a fitting; tap the conductor itself, or add a --negative tap on what was picked",
                    100.0 * e,
                    100.0 * MIN_EXTENT
                ),
            );
        }
    }
    if c.checked_frames == 0 {
        return;
    }
    let on = c.on_line_sum / c.checked_frames as f64;
    if on < MIN_ON_LINE || c.worst_gap > MAX_GAP {
        q.flag_all(
            "off_ridge",
            format!(
                "the centreline is on a thin line along only {:.0} % of its length on average (at least {:.0} % expected), and on frame {} it leaves every line for {:.0} % of its length: it followed something else (a cloud edge, a branch, a shadow); see the overlays, then tap the conductor where it is clearest or add a --negative tap on what was followed",
                100.0 * on,
                100.0 * MIN_ON_LINE,
                c.worst_gap_frame,
                100.0 * c.worst_gap
            ),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 40 frames of one conductor: its centreline left the wire on frames 0-19 (a branch
    /// crossing it), and stayed on it after.
    fn checks() -> Checks {
        let records = (0..40)
            .map(|i| {
                let off = i < 20;
                let support =
                    (i % EVERY_FRAMES == 0).then_some(if off { (0.5, 0.4) } else { (0.98, 0.01) });
                (
                    2 * i,
                    vec![Seen {
                        contested: off,
                        support,
                    }],
                )
            })
            .collect();
        Checks {
            records,
            first_extent: vec![Some(0.9)],
            analysed: 40,
            ..Default::default()
        }
    }

    #[test]
    fn a_pair_with_a_suspect_track_is_suspect_and_says_whose() {
        let mut off = Quality::new(&["amplitude_m"]);
        off.flag_all("off_ridge", "left the wire");
        let mut noisy = Quality::new(&["amplitude_m"]);
        noisy.flag("amplitude_m", Status::Suspect, "motion_noise", "noisy");
        let fine = Quality::new(&["amplitude_m"]);
        let tainted = suspect_tracks(&[(0, &fine), (1, &noisy), (2, &off)]);
        // Motion noise is the amplitude's problem, not the track's.
        assert_eq!(tainted, vec![(2, "off_ridge")]);
        // A conductor that shows no galloping while the others gallop; on a calm day, none.
        let mut still = Quality::new(&["frequency_hz"]);
        still.flag(
            "frequency_hz",
            Status::NotMeasurable,
            "too_few_cycles",
            "0.5 cycles",
        );
        assert_eq!(
            suspect_tracks(&[(0, &fine), (1, &still)]),
            vec![(1, NO_GALLOP)]
        );
        assert!(suspect_tracks(&[(0, &still), (1, &still)]).is_empty());
        let mut ab = Quality::new(&["min_spacing_m"]);
        taint_pair(&tainted, 0, 1, &mut ab);
        assert_eq!(ab.of("min_spacing_m"), Status::Ok);
        let mut bc = Quality::new(&["min_spacing_m"]);
        taint_pair(&tainted, 1, 2, &mut bc);
        assert_eq!(bc.of("min_spacing_m"), Status::Suspect);
        assert!(bc.reasons[0].message.contains("conductor 2"), "{bc:?}");
    }

    #[test]
    fn the_whole_run_remembers_what_a_later_window_has_forgotten() {
        let all = checks().conductors().remove(0);
        assert!(all.off_ridge(), "{all:?}");
        assert_eq!((all.checked_frames, all.contested_frames), (4, 20));
        assert_eq!(all.worst_gap_frame, 0);
        let late = checks().window(20).conductors().remove(0);
        assert!(!late.off_ridge(), "{late:?}");
        assert_eq!((late.checked_frames, late.contested_frames), (2, 0));
        let mut c = checks();
        c.forget(20);
        assert_eq!(c.conductors().remove(0).checked_frames, 2);
        assert!(!late.not_conductor_like(), "the tap's extent is kept");
    }
}

#[cfg(test)]
mod bundle_tests {
    use super::*;
    use gallop_capture::LumaImage;
    use gallop_imgproc::ridge::Polarity;
    use gallop_imgproc::synth::frame_from_luma;

    #[test]
    fn a_bundle_centreline_is_judged_at_the_sub_lines_found_around_it() {
        // A 4-bundle, sub-lines 2 px wide at rows 40, 46, 52, 58 (centre 49), on a plain sky
        // with a little noise. The tap's adsorption saw one wide bar across the two lower
        // sub-lines, 6 px below the centre, and no bundle; the centreline runs at the
        // bundle's centre, as the tracker puts it.
        let luma = LumaImage::from_fn(400, 100, |u, v| {
            let on = [40u32, 46, 52, 58].iter().any(|&r| v == r || v == r + 1);
            let noise = ((u * 7919 + v * 104_729) % 17) as f32 / 17.0 * 0.01;
            image::Luma([if on { 0.35 } else { 0.6 } + noise])
        });
        let frame = frame_from_luma(0, 0.0, &luma);
        let tap = Adsorbed {
            tap: 0,
            tap_px: [200.0, 55.0],
            init_px: [200.0, 55.0],
            centre_px: [200.0, 55.5],
            line_px: [200.0, 55.5],
            sub_offsets: vec![0.0],
            tangent: [1.0, 0.0],
            polarity: Polarity::Dark,
            width_px: 5.0,
            edge_px: 0.0,
            snr: 10.0,
            moved_px: 0.0,
        };
        let pts: Vec<[f64; 2]> = (0..400).map(|u| [u as f64, 49.5]).collect();
        let (rows, width) = sub_lines_around(&frame, &pts, &tap);
        assert_eq!(rows.len(), 4, "{rows:?}");
        for (r, want) in rows.iter().zip([-9.0, -3.0, 3.0, 9.0]) {
            assert!((r - want).abs() < 1.0, "{rows:?}");
        }
        assert!(width <= 4.0, "a bar between the sub-lines: {width}");
        let judged = support(frame.luma(), &pts, &rows, Polarity::Dark, width, 2.0, 4.0);
        assert!(judged.on_line_fraction > 0.95, "{judged:?}");
        // At the tap's own offsets and width, the same centreline was off every line.
        let at_tap = support(
            frame.luma(),
            &pts,
            &tap.sub_offsets,
            Polarity::Dark,
            5.0,
            2.0,
            4.0,
        );
        assert!(at_tap.on_line_fraction < 0.5, "{at_tap:?}");
        // A single conductor keeps the tap's own.
        let single = LumaImage::from_fn(400, 100, |_, v| {
            image::Luma([if v == 49 || v == 50 { 0.35 } else { 0.6 }])
        });
        let one = sub_lines_around(&frame_from_luma(0, 0.0, &single), &pts, &tap);
        assert_eq!(one, (vec![0.0], 5.0));
    }
}
