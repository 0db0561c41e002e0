//! The conductor on the init (or correction) frame, from point prompts and without memory:
//! traces from the prompts, the bundle around them, the first curve, width and contrast.

use super::*;

impl LineTracker {
    /// Finds the conductor from point prompts on one frame, without memory.
    pub(super) fn detect(
        &mut self,
        luma: &LumaImage,
        positives: &[[f64; 2]],
        negatives: &[[f64; 2]],
    ) -> Result<(Found, f64), String> {
        let mut u = Vec::new();
        let mut v = Vec::new();
        let mut contrast = 0.0f32;
        let mut width = 1.0;
        for (k, p) in positives.iter().enumerate() {
            let (a, look, trace) = self.start_trace(luma, k, p, negatives)?;
            let follow = |look: &LineLook, from: [f64; 2]| {
                Follower {
                    luma,
                    look,
                    exclude: negatives,
                    cfg: &self.cfg.trace,
                }
                .follow_both(from, a.slope())
            };
            let mut pts = trace;
            // The traced line where the trace starts: on a (sub-)conductor by construction.
            let seed_line = pts
                .iter()
                .copied()
                .min_by(|x, y| {
                    (x[0] - a.line_px[0])
                        .abs()
                        .total_cmp(&(y[0] - a.line_px[0]).abs())
                })
                .unwrap_or(a.line_px);
            // The object is the bundle the tap landed on (one sub-conductor of it): the
            // traced line is moved to the bundle's centre, and the sub-lines are remembered
            // relative to it.
            let mut offsets = detect_bundle(luma, seed_line, a.slope(), look.polarity);
            let mut look = look;
            // Rows from the trace to the sub-line nearest it, where the trace runs between a
            // bundle's sub-lines rather than on one.
            let mut between: Option<f64> = None;
            if offsets.len() == 1 {
                // A bar as wide as a bundle's inner pair answers between them, at the bundle's
                // centre, and no sub-line is found beside it (suqian seed 15's lower phase:
                // a 9 px bar, tracked as one wide conductor that matched a sub-line's gap
                // above or below the bundle frame by frame, +61 % amplitude). A bundle
                // centred on the traced line is that line's: the trace is kept (a bar that
                // fits between the sub-lines follows them for a few columns only), and the
                // sub-lines are put relative to it.
                if let Some(b) = bundle_around(luma, seed_line, look.polarity)
                    .filter(|b| b.sub_offsets.len() > 1)
                {
                    let d = b.line_px[1] - seed_line[1];
                    offsets = b.sub_offsets.iter().map(|o| o + d).collect();
                    between = Some(d);
                }
            }
            // Two sub-lines that barely part in the image are one line to follow, as wide as
            // the pair. A 4-bundle seen along its diagonal shows two of its sub-conductors
            // almost on top of each other at its centre, and their apparent gap changes as
            // the bundle gallops (the view angle changes): `wide-fittings`' upper phase,
            // followed as a 2-bundle with rigid offsets 5.3 px apart, was lost at every
            // trough of its gallop, where the gap shrank to 4 px (39 of 125 frames, amplitude
            // -21 %).
            if offsets.len() == 2 && between.is_none() {
                let share = valley_share(
                    luma,
                    seed_line,
                    a.slope(),
                    look.polarity,
                    [offsets[0], offsets[1]],
                );
                if share.is_some_and(|s| s >= TOUCHING_SHARE) {
                    let gap = (offsets[1] - offsets[0]).abs();
                    let centre = [seed_line[0], seed_line[1] + 0.5 * (offsets[0] + offsets[1])];
                    if let Some(l) = look_with_width(
                        luma,
                        centre,
                        a.slope(),
                        a.polarity,
                        gap + look.width_px.min(gap),
                        &self.cfg.trace,
                    ) {
                        look = l;
                        pts = follow(&look, centre);
                        offsets = vec![0.0];
                    }
                }
            }
            if offsets.len() > 1 && between.is_none() {
                let sub_w = bar_between(&offsets);
                if look.width_px > sub_w {
                    // The first look's bar spanned two sub-lines: follow one with a bar that
                    // fits between its neighbours.
                    if let Some(l) = look_with_width(
                        luma,
                        seed_line,
                        a.slope(),
                        a.polarity,
                        sub_w,
                        &self.cfg.trace,
                    ) {
                        look = l;
                        pts = follow(&look, seed_line);
                    }
                }
            }
            let shift = offsets.iter().sum::<f64>() / offsets.len() as f64;
            let growth = if offsets.len() > 1 {
                // Measured from points on a sub-line.
                let d = between.unwrap_or(0.0);
                let on_sub: Points = pts.iter().map(|p| [p[0], p[1] + d]).collect();
                let sub_offsets: Vec<f64> = offsets.iter().map(|o| o - d).collect();
                bundle_growth(luma, &on_sub, seed_line[0], &sub_offsets, look.polarity)
            } else {
                0.0
            };
            if k == 0 {
                self.polarity = Polarities::one(look.polarity);
                self.far_gaps.clear();
                // A trace that stopped inside the image, not at its sides.
                let edge = self.cfg.trace.max_gap_cols as f64 + 1.0;
                let last_col = luma.width() as f64 - 1.0;
                let stops_inside = pts.first().is_some_and(|p| p[0] > edge)
                    || pts.last().is_some_and(|p| p[0] < last_col - edge);
                if offsets.len() == 1 && self.cfg.far_gap_cols > 0 && stops_inside {
                    // Past a fitting on the wire, and through the turn of a wire lit over
                    // part of its length (see `FAR_GAP_COLS`). Only then: a tap's answer in
                    // the web terminal runs this for every conductor tapped so far.
                    let far = TraceConfig {
                        far_gap_cols: self.cfg.far_gap_cols,
                        flip_polarity: true,
                        ..self.cfg.trace.clone()
                    };
                    let Followed {
                        points: further,
                        flip,
                        far_gaps,
                    } = Follower {
                        luma,
                        look: &look,
                        exclude: negatives,
                        cfg: &far,
                    }
                    .follow_both_flipping(seed_line, a.slope());
                    let span = |p: &Points| match (p.first(), p.last()) {
                        (Some(a), Some(b)) => b[0] - a[0],
                        _ => 0.0,
                    };
                    if let Some(f) = flip {
                        pts = further;
                        self.polarity = Polarities::turning(look.polarity, &f);
                        self.far_gaps = far_gaps;
                    } else if span(&further) > span(&pts) + self.cfg.trace.max_gap_cols as f64 {
                        pts = further;
                        self.far_gaps = far_gaps;
                    }
                }
                self.smooth_k = look.smooth_cols;
                self.sub_offsets = offsets.iter().map(|o| o - shift).collect();
                self.sub_u0 = seed_line[0];
                self.sub_growth_per_px = growth;
                contrast = look.contrast;
                width = look.width_px;
            }
            if offsets.len() > 1 && between.is_none() {
                pts = onto_seed_sub_line(&pts, seed_line[0], &offsets, |x| {
                    sub_scale(seed_line[0], growth, x)
                });
            }
            for p in pts {
                u.push(p[0]);
                v.push(p[1] + shift * sub_scale(seed_line[0], growth, p[0]));
            }
            if offsets.len() > 1 {
                // Further prompts may have landed on other sub-lines; the first one decides.
                break;
            }
        }
        self.first_found(luma, u, v, contrast, width)
    }

    /// The first trace of prompt `k` at `p`: from the prompt itself when it is a trusted
    /// point on a line (or at a bundle's centre), else from its adsorption; with the look the
    /// trace was followed with.
    pub(super) fn start_trace(
        &self,
        luma: &LumaImage,
        k: usize,
        p: &[f64; 2],
        negatives: &[[f64; 2]],
    ) -> Result<(Adsorbed, LineLook, Points), String> {
        // Start on a line: the prompt itself when it is on one, else its adsorption (for
        // a bundle, on the sub-conductor the adsorption found).
        let follow_from = |a: &Adsorbed, look: &LineLook| {
            Follower {
                luma,
                look,
                exclude: negatives,
                cfg: &self.cfg.trace,
            }
            .follow_both(a.line_px, a.slope())
        };
        // A trusted prompt must lead somewhere: a short trace means it was not on the
        // line after all (between the sub-conductors of a bundle, say); adsorb it then.
        // A prompt at a bundle's centre (the adsorbed prompt of a 500 kV phase) lies in
        // the sky between its sub-conductors: start on the sub-line nearest to it, with a
        // bar that fits between its neighbours.
        let centred = bundle_around(luma, *p, Polarity::Dark)
            .and_then(|b| {
                let a = on_point(k, *p, b.line_px, b.slope);
                look_with_width(
                    luma,
                    a.line_px,
                    a.slope(),
                    a.polarity,
                    bar_between(&b.sub_offsets),
                    &self.cfg.trace,
                )
                .map(|l| (a, l))
            })
            .map(|(a, l)| {
                let trace = follow_from(&a, &l);
                (a, l, trace)
            })
            .filter(|(_, _, trace)| trace.len() >= MIN_TRUSTED_TRACE);
        let trusted = centred.or_else(|| {
            on_line(luma, k, *p, &self.cfg.adsorb)
                .and_then(|a| look_of(luma, &a, a.line_px, &self.cfg.trace).map(|l| (a, l)))
                .map(|(a, l)| {
                    let trace = follow_from(&a, &l);
                    (a, l, trace)
                })
                .filter(|(_, _, trace)| trace.len() >= MIN_TRUSTED_TRACE)
        });
        // The trace that decided a trusted prompt is the trace: it is not followed twice.
        Ok(match trusted {
            Some(x) => x,
            None => {
                let a =
                    adsorb(luma, k, *p, negatives, &self.cfg.adsorb).map_err(|e| e.to_string())?;
                let Some(look) = look_of(luma, &a, a.line_px, &self.cfg.trace) else {
                    return Err(format!(
                        "no line contrast at ({:.1}, {:.1})",
                        a.line_px[0], a.line_px[1]
                    ));
                };
                let trace = follow_from(&a, &look);
                (a, look, trace)
            }
        })
    }

    /// The conductor on the init frame from its traced centres `u`, `v` (several traces,
    /// unordered): the robust curve, its columns, its width (from the edges for a wide single
    /// conductor) and the contrast tracking will compare with.
    pub(super) fn first_found(
        &mut self,
        luma: &LumaImage,
        u: Vec<f64>,
        v: Vec<f64>,
        contrast: f32,
        width: f64,
    ) -> Result<(Found, f64), String> {
        // Merge several traces: order by column.
        let mut idx: Vec<usize> = (0..u.len()).collect();
        idx.sort_by(|&a, &b| u[a].total_cmp(&u[b]));
        let u: Vec<f64> = idx.iter().map(|&i| u[i]).collect();
        let v: Vec<f64> = idx.iter().map(|&i| v[i]).collect();
        if u.len() < 12 {
            return Err(format!(
                "the conductor could be followed over {} columns only",
                u.len()
            ));
        }
        let range = [u[0], u[u.len() - 1].max(u[0] + 1.0)];
        let (curve, inl) = self
            .cfg
            .fit
            .fit_robust(&u, &v, range, 3.0, 0.5, 6)
            .ok_or_else(|| "the followed centres do not fit a smooth curve".to_string())?;
        let mut cols: Vec<(u32, f64)> = Vec::with_capacity(u.len());
        for i in 0..u.len() {
            if inl[i] && cols.last().is_none_or(|c| c.0 != u[i] as u32) {
                cols.push((u[i] as u32, v[i]));
            }
        }
        let n = cols.len();
        let tight = self.sub_offsets_tightest(range[0], range[1]);
        let sub_offsets = self.sub_offsets.clone();
        let (sub_u0, sub_growth) = (self.sub_u0, self.sub_growth_per_px);
        let sub_scale_at = move |u| sub_scale(sub_u0, sub_growth, u);
        let subs = SubRows {
            offsets: &sub_offsets,
            scale: &sub_scale_at,
            width_at: &|_| width,
        };
        let eq = measure_width(
            luma,
            &curve,
            &cols,
            self.polarity,
            width,
            self.cfg.blur_px,
            subs,
            None,
        );
        let mut w = eq.width_px;
        self.width_u0 = eq.u_mid;
        self.width_growth_per_px = eq.growth_per_px;
        // A wide single conductor (close range) is measured again from its edges, column by
        // column: raw IoU on a 4-8 px line is decided by where its edges are painted.
        let mut width_samples = Vec::new();
        self.width_profile = None;
        if self.sub_offsets.len() == 1 && w >= EDGE_MIN_WIDTH_PX {
            let blur = self.cfg.blur_px;
            let table = self
                .half_depth
                .take()
                .filter(|t| t.blur_px == blur)
                .unwrap_or_else(|| HalfDepthTable::new(blur));
            let eq_w = w;
            let edges = measure_width(
                luma,
                &curve,
                &cols,
                self.polarity,
                w,
                blur,
                SubRows {
                    width_at: &|_| eq_w,
                    ..subs
                },
                Some(&table),
            );
            if edges.samples.len() >= MIN_WIDTH_SAMPLES {
                w = edges.width_px;
                self.width_profile = WidthProfile::fit(edges.samples.iter());
                width_samples = edges.samples;
            }
            self.half_depth = Some(table);
        } else {
            self.half_depth = None;
        }
        // The remembered contrast is measured with the response tracking will use, so that
        // the first frame's threshold compares like with like.
        let tracked = tracking_contrast(luma, &curve, &cols, tracking_bar(w, &tight), self);
        Ok((
            Found {
                curve,
                cols,
                contrast: tracked.unwrap_or(contrast),
                expected_cols: n,
                width_samples,
            },
            w,
        ))
    }
}

/// Columns a trace from a trusted prompt must reach for the prompt to be kept as it is.
pub(super) const MIN_TRUSTED_TRACE: usize = 60;

/// The prompt as it is, when it already lies on a line (the pipeline hands over adsorbed
/// centres): its direction and polarity from the strongest line-measure response within a
/// row of it over +-12 columns. Adsorbing an adsorbed centre again could move it to
/// a stronger line nearby, so the full adsorption is only the fallback for a raw tap (and
/// for a prompt the follower then finds no line at).
pub(super) fn on_line(
    luma: &LumaImage,
    tap: usize,
    p: [f64; 2],
    cfg: &AdsorbConfig,
) -> Option<Adsorbed> {
    // Dark only: a bright conductor is rare enough to go through the full adsorption, which
    // looks for dark lines first as the session's adsorption did.
    let m = LineMeasure::compute_for(luma, p, 12, &cfg.measure, &[Polarity::Dark]);
    let (pu, pv) = (p[0].round() as i64, p[1].round() as i64);
    let best = (-12..=12)
        .flat_map(|du| (-1..=1).map(move |dv| (du, dv)))
        .filter_map(|(du, dv)| m.index(pu + du, pv + dv))
        .max_by(|&a, &b| m.snr[0][a].total_cmp(&m.snr[0][b]))?;
    // The prompt is trusted to be on a conductor: a lower bar than for finding one.
    if m.snr[0][best] < 0.6 * cfg.foreground_snr {
        return None;
    }
    let s = m.slope[0][best] as f64;
    let n = (1.0 + s * s).sqrt();
    Some(Adsorbed {
        tap,
        tap_px: p,
        init_px: p,
        centre_px: p,
        line_px: p,
        sub_offsets: vec![0.0],
        tangent: [1.0 / n, s / n],
        polarity: Polarity::Dark,
        width_px: m.width[0][best] as f64,
        // Not measured: the prompt is taken as it is.
        edge_px: 0.0,
        snr: m.snr[0][best] as f64,
        moved_px: 0.0,
    })
}

/// A prompt at `centre` that starts on the line point `line_px` of slope `slope` (dark).
pub(super) fn on_point(tap: usize, centre: [f64; 2], line_px: [f64; 2], slope: f64) -> Adsorbed {
    let n = (1.0 + slope * slope).sqrt();
    Adsorbed {
        tap,
        tap_px: centre,
        init_px: centre,
        centre_px: centre,
        line_px,
        sub_offsets: vec![0.0],
        tangent: [1.0 / n, slope / n],
        polarity: Polarity::Dark,
        width_px: 1.0,
        // Not measured: the prompt is taken as it is.
        edge_px: 0.0,
        snr: 0.0,
        moved_px: 0.0,
    }
}

/// How the spread of a bundle's sub-lines (`offsets`, measured at column `u0`) grows along
/// the traced line `pts`, per column relative to it: a bundle's imaged spread is inversely
/// proportional to its distance, which changes along the span (a square bundle seen
/// obliquely spans 17.5 px at one side of suqian's frame and 14 at the other, so fixed
/// offsets put the outer sub-lines 2 px off there). The bundle is measured again at points
/// along the trace; the median of the relative growth per column over those that find the
/// same number of sub-lines at least 150 columns away is taken (0 when fewer than three do).
pub(super) fn bundle_growth(
    luma: &LumaImage,
    pts: &[[f64; 2]],
    u0: f64,
    offsets: &[f64],
    polarity: Polarity,
) -> f64 {
    let spread0 = offsets[offsets.len() - 1] - offsets[0];
    if pts.len() < 40 || spread0 <= 0.0 {
        return 0.0;
    }
    let mut rates = Vec::new();
    for q in 0..=12 {
        let i = (q * (pts.len() - 1)) / 12;
        let p = pts[i];
        if (p[0] - u0).abs() < 150.0 {
            continue;
        }
        let (a, b) = (pts[i.saturating_sub(15)], pts[(i + 15).min(pts.len() - 1)]);
        let slope = (b[1] - a[1]) / (b[0] - a[0]).max(1.0);
        let o = detect_bundle(luma, p, slope, polarity);
        if o.len() == offsets.len() {
            let spread = o[o.len() - 1] - o[0];
            rates.push((spread / spread0 - 1.0) / (p[0] - u0));
        }
    }
    if rates.len() < 3 {
        return 0.0;
    }
    gallop_imgproc::stats::median_in_place(&mut rates)
}

/// Points at each end of a run of the trace whose straight line is carried to the next run
/// (after the `HOP_END_SKIP` next to the junction).
const HOP_SLOPE_POINTS: usize = 30;
const HOP_END_SKIP: usize = 2;

/// A step between neighbouring points of this share of the sub-lines' smallest gap off the
/// run's line (or a jump of more than `HOP_RUN_GAP_COLS` columns) ends a run; a step between
/// runs matched to a gap between sub-lines to within `HOP_MATCH_SHARE` of it is a hop.
const HOP_MIN_SHARE: f64 = 0.5;
const HOP_MATCH_SHARE: f64 = 0.3;
const HOP_RUN_GAP_COLS: f64 = 3.0;

/// Points before a step whose straight line predicts the next row.
const HOP_BREAK_POINTS: usize = 12;

/// Runs shorter than this are left out: the follower's points between two sub-lines, where
/// it was taking one up again.
const HOP_MIN_RUN: usize = 5;

/// The trace `pts` (ordered by u, on the sub-line at offset 0 of `offsets` at column `u0`)
/// moved back onto that sub-line where the follower hopped to a neighbour. Where a bundle's
/// sub-lines are hidden for a few columns (a spacer, a flake) the follower takes up whichever
/// sub-line it meets again; the centre, put at a fixed shift from the followed line, then
/// steps by a sub-line's gap for the rest of the trace (suqian's 4-bundles: 5.4 px over the
/// last quarter of frame 0, which is the memory's anchor, and +3 % amplitude there).
///
/// The trace is cut into runs where it steps off its own line or jumps columns; each run is
/// on one sub-line. From the seed's run outwards both ways, the next run's line at the
/// junction is compared with the last one's (both straight over `HOP_SLOPE_POINTS`), and a
/// step that matches a gap between two sub-lines moves it to that sub-line; each point is
/// then moved by its sub-line's offset. `scale(u)` is the bundle's spread along the image.
pub(super) fn onto_seed_sub_line(
    pts: &[[f64; 2]],
    u0: f64,
    offsets: &[f64],
    scale: impl Fn(f64) -> f64,
) -> Points {
    let gap = min_gap(offsets);
    let Some(seed_sub) = (0..offsets.len())
        .min_by(|&a, &b| offsets[a].abs().total_cmp(&offsets[b].abs()))
        .filter(|_| pts.len() >= 2 && gap.is_finite() && gap > 0.0)
    else {
        return pts.to_vec();
    };
    // Runs as index ranges.
    let mut runs: Vec<std::ops::Range<usize>> = Vec::new();
    let mut start = 0;
    for i in 1..=pts.len() {
        let breaks = i == pts.len() || {
            let (p, q) = (pts[i - 1], pts[i]);
            let run = &pts[start.max(i.saturating_sub(HOP_BREAK_POINTS))..i];
            let predicted = line_at(run, q[0]).unwrap_or(p[1]);
            q[0] - p[0] > HOP_RUN_GAP_COLS
                || (q[1] - predicted).abs() >= HOP_MIN_SHARE * gap * scale(q[0])
        };
        if breaks {
            runs.push(start..i);
            start = i;
        }
    }
    let Some(seed_run) = runs
        .iter()
        .position(|r| pts[r.end - 1][0] >= u0)
        .or(runs.len().checked_sub(1))
    else {
        return pts.to_vec();
    };
    // The sub-line of each kept run (None: too short, left out).
    let mut sub: Vec<Option<usize>> = vec![None; runs.len()];
    sub[seed_run] = Some(seed_sub);
    let off = |k: usize, u: f64| (offsets[k] - offsets[seed_sub]) * scale(u);
    for way in [1i64, -1] {
        let mut cur = seed_run;
        let mut r = seed_run as i64 + way;
        while (0..runs.len() as i64).contains(&r) {
            let next = r as usize;
            r += way;
            if runs[next].len() < HOP_MIN_RUN {
                continue;
            }
            let (a, b) = (&pts[runs[cur].clone()], &pts[runs[next].clone()]);
            // The ends that face each other.
            let (a_end, b_end) = (facing(a, way < 0), facing(b, way > 0));
            let u_mid = 0.5
                * (a_end[if way > 0 { a_end.len() - 1 } else { 0 }][0]
                    + b_end[if way > 0 { 0 } else { b_end.len() - 1 }][0]);
            let c = sub[cur].unwrap_or(seed_sub);
            let (Some(va), Some(vb)) = (line_at(a_end, u_mid), line_at(b_end, u_mid)) else {
                continue;
            };
            let target = off(c, u_mid) + (vb - va);
            let k = (0..offsets.len())
                .min_by(|&x, &y| {
                    (off(x, u_mid) - target)
                        .abs()
                        .total_cmp(&(off(y, u_mid) - target).abs())
                })
                .filter(|&k| (off(k, u_mid) - target).abs() <= HOP_MATCH_SHARE * gap * scale(u_mid))
                .unwrap_or(c);
            sub[next] = Some(k);
            cur = next;
        }
    }
    runs.iter()
        .zip(&sub)
        .filter_map(|(r, s)| s.map(|k| (r, k)))
        .flat_map(|(r, k)| {
            pts[r.clone()]
                .iter()
                .map(move |p| [p[0], p[1] - off(k, p[0])])
        })
        .collect()
}

/// The up to `HOP_SLOPE_POINTS` points of `run` at its start (or end) that face a junction,
/// without the `HOP_END_SKIP` next to it, where the follower lost or took up the line.
fn facing(run: &[[f64; 2]], at_start: bool) -> &[[f64; 2]] {
    let skip = if run.len() >= 2 * HOP_END_SKIP + HOP_MIN_RUN {
        HOP_END_SKIP
    } else {
        0
    };
    let kept = if at_start {
        &run[skip..]
    } else {
        &run[..run.len() - skip]
    };
    let n = kept.len().min(HOP_SLOPE_POINTS);
    if at_start {
        &kept[..n]
    } else {
        &kept[kept.len() - n..]
    }
}

/// The row at column `u` of the least-squares straight line through `pts` (the last point's
/// row when fewer than 3; `None` when empty).
fn line_at(pts: &[[f64; 2]], u: f64) -> Option<f64> {
    let last = *pts.last()?;
    if pts.len() < 3 {
        return Some(last[1]);
    }
    let (v0, slope) = gallop_imgproc::trace::fit_line(pts);
    Some(v0 + slope * u)
}

/// Share of the sub-lines' darkness the sky between two of them keeps (see
/// [`valley_share`]) from which they are one line to follow: `detect_bundle` parts two lines
/// whose valley keeps at most half of it; `wide-fittings`' touching pair keeps 0.29, a pair
/// of 3 px wires with a wire's width of sky between them 0.07 (`imgproc::bundle`'s tests).
const TOUCHING_SHARE: f64 = 0.2;
