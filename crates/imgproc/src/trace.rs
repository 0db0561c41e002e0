//! Following a conductor along the image from one point on it.
//!
//! The tracker starts from a single adsorbed point and needs the whole visible conductor; the
//! duplicate-tap check needs to know whether two points lie on one line. Both walk column by
//! column from the seed: predict the next centre from a line fitted to the last accepted
//! centres, search a few rows around it with the [`column_response`] bar detector (averaged
//! over a few neighbouring columns along the predicted direction, which lifts a faint line out
//! of night-time noise), and accept the best row when its contrast is a fair share of the
//! seed's and clearly above the noise. Gaps (a snow flake, an occluder, a crossing) are
//! bridged by extrapolation, with a search window that widens as the gap grows, up to
//! `max_gap_cols`.

use crate::ridge::{column_response, pixel_noise, Bar, Polarity};
use gallop_capture::LumaImage;

/// Settings of the conductor follower.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceConfig {
    /// Half height of the search window around the predicted row, px.
    pub search_px: f64,
    /// Extra half height per column of gap, px (slope uncertainty).
    pub search_growth_px: f64,
    /// Longest run of columns without an acceptable centre before the trace stops.
    pub max_gap_cols: usize,
    /// Longest gap past which [`Follower::follow_both`] looks for the line's straight
    /// continuation when the trace stopped inside the image (a fitting on the wire); 0: it
    /// does not look.
    pub far_gap_cols: usize,
    /// Whether a way that stops inside the image may resume, past a far gap, as a line of
    /// the other polarity (see [`Follower::follow_both_flipping`]).
    pub flip_polarity: bool,
    /// Fewest columns averaged each side along the predicted direction.
    pub min_smooth_cols: u32,
    /// Most columns averaged each side (a faint line at night).
    pub max_smooth_cols: u32,
    /// Signal-to-noise the averaging aims for.
    pub target_snr: f64,
    /// Minimum contrast relative to the seed's.
    pub min_rel_contrast: f32,
    /// Minimum contrast in noise standard deviations of the (smoothed) response.
    pub min_snr: f32,
    /// Accepted centres used for the local direction.
    pub slope_window: usize,
    /// Candidates within this distance of an excluded point (a negative tap) are refused.
    pub exclude_radius_px: f64,
}

impl Default for TraceConfig {
    fn default() -> Self {
        TraceConfig {
            search_px: 2.5,
            search_growth_px: 0.15,
            max_gap_cols: 48,
            far_gap_cols: 0,
            flip_polarity: false,
            min_smooth_cols: 2,
            max_smooth_cols: 16,
            target_snr: 6.0,
            min_rel_contrast: 0.35,
            min_snr: 3.0,
            slope_window: 24,
            exclude_radius_px: 4.0,
        }
    }
}

/// What the follower knows about the conductor it follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineLook {
    /// Dark or bright.
    pub polarity: Polarity,
    /// Vertical extent across a column, px.
    pub width_px: f64,
    /// Bar response at the seed (luma units).
    pub contrast: f32,
    /// Noise of the smoothed bar response (luma units).
    pub noise: f32,
    /// Columns averaged each side along the line.
    pub smooth_cols: u32,
}

/// Estimates the look of the line of `polarity` through `seed` with tangent slope `slope`:
/// width from the best-matching bar, contrast as the mean bar response over 41 columns along
/// the line, noise from the frame's pixel noise (robust, see [`pixel_noise`]), and from
/// their ratio the number of columns to average so that the follower sees the line at
/// `target_snr` (2 each side in daylight, up to `max_smooth_cols` at night).
pub fn look_at(
    luma: &LumaImage,
    seed: [f64; 2],
    slope: f64,
    polarity: Polarity,
    cfg: &TraceConfig,
) -> Option<LineLook> {
    if !covers(luma, seed) {
        return None;
    }
    let mut best: Option<(f32, f64)> = None;
    for width in [1.0, 2.0, 3.0, 5.0, 7.0, 9.0] {
        let bar = Bar::for_width(width);
        let r = smoothed_at(luma, seed, slope, bar, polarity, 2, LOOK_HALF_COLS);
        // Wider bars win only when the line is that wide: weigh the contrast by
        // sqrt(bar rows), the matched-filter gain.
        let score = r * ((2 * bar.half_inner + 1) as f32).sqrt();
        if best.is_none_or(|b| score > b.0) {
            best = Some((score, width));
        }
    }
    let (_, width_px) = best?;
    look_with_width(luma, seed, slope, polarity, width_px, cfg)
}

/// Whether `p` rounds to a pixel of `luma`.
fn covers(luma: &LumaImage, p: [f64; 2]) -> bool {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let (u, v) = (p[0].round() as i64, p[1].round() as i64);
    (0..w).contains(&u) && (0..h).contains(&v)
}

/// As [`look_at`] with the bar width given (a sub-conductor of a bundle, whose neighbours
/// would make the best-matching bar cover two of them).
pub fn look_with_width(
    luma: &LumaImage,
    seed: [f64; 2],
    slope: f64,
    polarity: Polarity,
    width_px: f64,
    cfg: &TraceConfig,
) -> Option<LineLook> {
    if !covers(luma, seed) {
        return None;
    }
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let (u, v) = (seed[0].round() as i64, seed[1].round() as i64);
    let bar = Bar::for_width(width_px);
    let contrast = smoothed_at(luma, seed, slope, bar, polarity, 2, LOOK_HALF_COLS);
    if contrast <= 0.0 {
        return None;
    }
    let region = [
        (u - 48).max(0),
        (v - 48).max(0),
        (u + 48).min(w - 1),
        (v + 48).min(h - 1),
    ];
    let per_col = pixel_noise(luma, region)
        * (1.0 / (2 * bar.half_inner + 1) as f32 + 1.0 / bar.side as f32).sqrt();
    let snr1 = (contrast / per_col.max(1e-7)) as f64;
    let need = ((cfg.target_snr / snr1.max(1e-3)).powi(2) - 1.0) / 2.0;
    let k = (need.ceil().max(0.0) as u32).clamp(cfg.min_smooth_cols, cfg.max_smooth_cols);
    Some(LineLook {
        polarity,
        width_px,
        contrast,
        noise: (per_col / ((2 * k + 1) as f32).sqrt()).max(1e-6),
        smooth_cols: k,
    })
}

/// Columns each side over which [`look_at`] averages the contrast.
const LOOK_HALF_COLS: u32 = 20;

/// The bar response at a sub-pixel point: per row within `+-search` of the point, the median
/// over `2 k + 1` columns along `slope` (a median, so that snow flakes in front of the line
/// in a few of the columns do not hide it), and the best of those rows.
fn smoothed_at(
    luma: &LumaImage,
    p: [f64; 2],
    slope: f64,
    bar: Bar,
    pol: Polarity,
    search: i64,
    k: u32,
) -> f32 {
    let mut scratch = Vec::new();
    let mut out = Vec::new();
    let u0 = p[0].round() as i64;
    let rows = (2 * search + 1) as usize;
    let mut cols: Vec<Vec<f32>> = vec![Vec::with_capacity(2 * k as usize + 1); rows];
    for du in -(k as i64)..=(k as i64) {
        let uu = u0 + du;
        if uu < 0 || uu >= luma.width() as i64 {
            continue;
        }
        let c = (p[1] + slope * du as f64).round() as i64;
        column_response(
            luma,
            uu as u32,
            c - search,
            c + search,
            bar,
            pol,
            &mut scratch,
            &mut out,
        );
        for (col, o) in cols.iter_mut().zip(&out) {
            col.push(*o);
        }
    }
    cols.iter_mut()
        .filter(|c| !c.is_empty())
        .filter_map(|c| crate::stats::upper_median_f32(c))
        .fold(f32::NEG_INFINITY, f32::max)
        .max(0.0)
}

/// A conductor follower over one frame: what it follows, what it must avoid, how.
#[derive(Debug, Clone, Copy)]
pub struct Follower<'a> {
    /// The frame's luma.
    pub luma: &'a LumaImage,
    /// The look of the line being followed.
    pub look: &'a LineLook,
    /// Points (negative taps) whose neighbourhood is refused.
    pub exclude: &'a [[f64; 2]],
    /// Settings.
    pub cfg: &'a TraceConfig,
}

impl Follower<'_> {
    /// Follows the line from `seed` (slope `slope`) in direction `dir` (+1 = increasing u,
    /// -1 = decreasing) until it is lost, the image ends, or column `until_u` is reached.
    /// Returns the accepted centres `[u, v]` in stepping order (the seed itself not included).
    pub fn follow(
        &self,
        seed: [f64; 2],
        slope: f64,
        dir: i64,
        until_u: Option<i64>,
    ) -> Vec<[f64; 2]> {
        let Follower {
            luma,
            look,
            exclude,
            cfg,
        } = *self;
        let width = luma.width() as i64;
        let bar = Bar::for_width(look.width_px);
        let threshold = (cfg.min_rel_contrast * look.contrast).max(cfg.min_snr * look.noise);
        let mut accepted: Vec<[f64; 2]> = Vec::new();
        let mut recent: std::collections::VecDeque<[f64; 2]> = std::collections::VecDeque::new();
        recent.push_back(seed);
        let mut slope = slope;
        let mut last = seed;
        let mut u = seed[0].round() as i64;
        let mut gap = 0usize;
        let k = look.smooth_cols as i64;
        let mut scratch = Vec::new();
        let mut out = Vec::new();
        loop {
            u += dir;
            if u < 0 || u >= width || until_u.is_some_and(|t| (u - t) * dir > 0) {
                break;
            }
            let pred = last[1] + slope * (u as f64 - last[0]);
            let r = (cfg.search_px + cfg.search_growth_px * gap as f64).ceil() as i64;
            let c = pred.round() as i64;
            let (acc, n) = band_along(
                luma,
                [u, c, r, k],
                slope,
                bar,
                look.polarity,
                &mut scratch,
                &mut out,
            );
            let mut best: Option<(usize, f32)> = None;
            for (i, &a) in acc.iter().enumerate() {
                // A mild preference for the predicted row, so that of two lines in the window
                // (a crossing) the one continuing this line wins unless the other is much stronger.
                let d = (i as f64 - r as f64) / (r as f64 + 1.0);
                let a = a / n * (1.0 - 0.3 * d * d) as f32;
                let v = (c - r + i as i64) as f64;
                let excluded = exclude
                    .iter()
                    .any(|e| (e[0] - u as f64).hypot(e[1] - v) <= cfg.exclude_radius_px);
                if excluded {
                    continue;
                }
                if best.is_none_or(|b| a > b.1) {
                    best = Some((i, a));
                }
            }
            let accepted_here = match best {
                Some((i, a)) if a >= threshold => {
                    // Parabolic sub-pixel peak.
                    let off = if i > 0 && i + 1 < acc.len() {
                        let (l, m, rr) = (acc[i - 1], acc[i], acc[i + 1]);
                        let den = l - 2.0 * m + rr;
                        if den < 0.0 {
                            (0.5 * (l - rr) / den).clamp(-0.5, 0.5) as f64
                        } else {
                            0.0
                        }
                    } else {
                        0.0
                    };
                    Some([u as f64, (c - r + i as i64) as f64 + off])
                }
                _ => None,
            };
            match accepted_here {
                Some(p) => {
                    gap = 0;
                    accepted.push(p);
                    last = p;
                    recent.push_back(p);
                    if recent.len() > cfg.slope_window {
                        recent.pop_front();
                    }
                    if recent.len() >= 6 {
                        slope = ls_slope(recent.iter());
                    }
                }
                None => {
                    gap += 1;
                    if gap > cfg.max_gap_cols {
                        break;
                    }
                }
            }
        }
        accepted
    }

    /// Follows the line through `seed` both ways across the whole image: the centres `[u, v]`
    /// ordered by u, the seed included. Each way is checked for a crossing taken the wrong
    /// way ([`Self::follow_untangled`]).
    ///
    /// With `far_gap_cols` set, a way that stopped inside the image is resumed where the line
    /// shows again beyond the gap ([`Self::reappears_beyond`]), up to [`FAR_RESUMES`] times.
    pub fn follow_both(&self, seed: [f64; 2], slope: f64) -> Vec<[f64; 2]> {
        self.follow_both_flipping(seed, slope).points
    }

    /// As [`Self::follow_both`]; with `flip_polarity` set, a way that stopped inside the
    /// image and shows no continuation of its own polarity is resumed, once, where its
    /// straight continuation shows as a line of the other polarity: a wire lit by
    /// floodlights or a low sun over part of its length is brighter than the sky there and
    /// darker beyond, and where it turns it matches the sky and cannot be seen. The other
    /// polarity must answer clearly ([`FLIP_CONTRAST_SHARE`] of the seed's contrast, twice the
    /// follower's noise margin) on `FAR_RUN_COLS` columns in a row.
    pub fn follow_both_flipping(&self, seed: [f64; 2], slope: f64) -> Followed {
        let mut left = self.follow_untangled(seed, slope, -1);
        let mut right = self.follow_untangled(seed, slope, 1);
        let mut flip = None;
        let mut far_gaps = Vec::new();
        if self.cfg.far_gap_cols > self.cfg.max_gap_cols {
            for (pts, dir) in [(&mut left, -1), (&mut right, 1)] {
                let mut flipped_look: Option<LineLook> = None;
                for _ in 0..FAR_RESUMES {
                    let mut way = vec![[seed[0].round(), seed[1]]];
                    way.extend_from_slice(pts);
                    let current = flipped_look.unwrap_or(*self.look);
                    let f = Follower {
                        look: &current,
                        ..*self
                    };
                    let resumed = match f.reappears_beyond(&way, dir) {
                        Some(r) => Some((r, None)),
                        None if self.cfg.flip_polarity && flip.is_none() => f
                            .reappears_flipped(&way, dir)
                            .map(|(p, s, look)| ((p, s), Some(look))),
                        None => None,
                    };
                    let Some(((p, s), new_look)) = resumed else {
                        break;
                    };
                    if let Some(end) = way.last() {
                        far_gaps.push([end[0].min(p[0]), end[0].max(p[0])]);
                    }
                    if let (Some(look), Some(end)) = (new_look, way.last()) {
                        flip = Some(Flip {
                            u_px: 0.5 * (end[0] + p[0]),
                            look,
                            dir,
                        });
                        flipped_look = Some(look);
                    }
                    let current = flipped_look.unwrap_or(*self.look);
                    let f = Follower {
                        look: &current,
                        ..*self
                    };
                    pts.push(p);
                    pts.extend(f.follow(p, s, dir, None));
                }
            }
        }
        left.reverse();
        left.push([seed[0].round(), seed[1]]);
        left.extend(right);
        far_gaps.sort_by(|a, b| a[0].total_cmp(&b[0]));
        Followed {
            points: left,
            flip,
            far_gaps,
        }
    }
}

/// What [`Follower::follow_both_flipping`] followed.
#[derive(Debug, Clone, PartialEq)]
pub struct Followed {
    /// The centres `[u, v]` ordered by u, the seed included.
    pub points: Vec<[f64; 2]>,
    /// Where a way turned to the other polarity.
    pub flip: Option<Flip>,
    /// The far gaps resumed past, ordered by u: from the column of a way's last centre
    /// before the gap to that of its first after it.
    pub far_gaps: Vec<[f64; 2]>,
}

/// Where a way of [`Follower::follow_both_flipping`] turned to the other polarity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flip {
    /// Column of the turn: half way between the last point of the seed's polarity and the
    /// first of the other, px.
    pub u_px: f64,
    /// The line's look beyond the turn.
    pub look: LineLook,
    /// The way it turned on: -1 towards smaller u, +1 towards larger.
    pub dir: i64,
}

/// Share of the seed's contrast the other polarity must show beyond a far gap.
pub const FLIP_CONTRAST_SHARE: f32 = 0.2;

/// Most gaps one way of [`Follower::follow_both`] is resumed past.
pub const FAR_RESUMES: usize = 3;
/// Points at the end of a trace whose straight line is searched beyond a far gap.
const FAR_FIT_POINTS: usize = 40;
/// Columns in a row on which the line must answer beyond a far gap.
const FAR_RUN_COLS: usize = 8;
/// Half height of the search window beyond a far gap: the follower's, plus this share of
/// the gap in px (the fitted slope's uncertainty), at most [`FAR_MAX_HALF_PX`].
const FAR_GROWTH: f64 = 0.01;
const FAR_MAX_HALF_PX: f64 = 6.0;
/// Rows of the run beyond a far gap may step this far from each other, px.
const FAR_RUN_TOL_PX: f64 = 1.5;

impl Follower<'_> {
    /// Where the line that `way` followed (seed first, in stepping order `dir`) shows again
    /// beyond the gap it stopped at, and its slope there: a clamp, a sleeve or a spacer on
    /// the wire is wider than the wire, so the wire's bar does not answer over it, and it
    /// can be longer than `max_gap_cols` (`wide-fittings`' clamp: 115 px). The straight
    /// line through the way's last points is searched, from where the follower gave up to
    /// `far_gap_cols` columns past its last point, in a window that stays narrow (a slope
    /// fitted over tens of columns holds across a fitting; a wide window would take another
    /// line), and the line must answer there on `FAR_RUN_COLS` columns in a row, at rows that
    /// agree, with the contrast the follower asks for. `None` when the way reached
    /// the image's edge or nothing answers.
    pub fn reappears_beyond(&self, way: &[[f64; 2]], dir: i64) -> Option<([f64; 2], f64)> {
        let look = self.look;
        let threshold =
            (self.cfg.min_rel_contrast * look.contrast).max(self.cfg.min_snr * look.noise);
        self.reappears(way, dir, look.polarity, threshold)
    }

    /// As [`Self::reappears_beyond`] for a line of the other polarity, with its look there.
    fn reappears_flipped(&self, way: &[[f64; 2]], dir: i64) -> Option<([f64; 2], f64, LineLook)> {
        let look = self.look;
        let other = look.polarity.opposite();
        let threshold =
            (FLIP_CONTRAST_SHARE * look.contrast).max(2.0 * self.cfg.min_snr * look.noise);
        let (p, s) = self.reappears(way, dir, other, threshold)?;
        // Its look is taken where the columns it averages lie past the turn.
        let du = dir as f64 * (LOOK_HALF_COLS + FAR_RUN_COLS as u32) as f64;
        let q = [p[0] + du, p[1] + s * du];
        let flipped = look_at(self.luma, q, s, other, self.cfg)?;
        (flipped.contrast >= threshold).then_some((p, s, flipped))
    }

    fn reappears(
        &self,
        way: &[[f64; 2]],
        dir: i64,
        polarity: Polarity,
        threshold: f32,
    ) -> Option<([f64; 2], f64)> {
        let Follower {
            luma,
            look,
            exclude,
            cfg,
        } = *self;
        let width = luma.width() as i64;
        let last = *way.last()?;
        let end = last[0].round() as i64;
        if way.len() < FAR_RUN_COLS || end + dir * (cfg.max_gap_cols as i64 + 1) < 0 {
            return None;
        }
        let tail = &way[way.len().saturating_sub(FAR_FIT_POINTS)..];
        let (v0, slope) = fit_line(tail);
        let bar = Bar::for_width(look.width_px);
        let k = look.smooth_cols as i64;
        let (mut scratch, mut out) = (Vec::new(), Vec::new());
        let mut run: Vec<[f64; 2]> = Vec::new();
        for step in 1..=cfg.far_gap_cols as i64 {
            let u = end + dir * step;
            if u < 0 || u >= width {
                return None;
            }
            let pred = v0 + slope * u as f64;
            let r = (cfg.search_px + FAR_GROWTH * step as f64)
                .min(FAR_MAX_HALF_PX)
                .ceil() as i64;
            let c = pred.round() as i64;
            let (acc, n) = band_along(
                luma,
                [u, c, r, k],
                slope,
                bar,
                polarity,
                &mut scratch,
                &mut out,
            );
            let best = acc
                .iter()
                .enumerate()
                .filter(|(i, _)| {
                    let v = (c - r + *i as i64) as f64;
                    !exclude
                        .iter()
                        .any(|e| (e[0] - u as f64).hypot(e[1] - v) <= cfg.exclude_radius_px)
                })
                .max_by(|a, b| a.1.total_cmp(b.1));
            // The best row must be a peak inside the window: at its edge it is the flank of
            // something beside the line's continuation.
            let hit = best
                .filter(|(i, _)| *i > 0 && *i < acc.len() - 1)
                .and_then(|(i, a)| {
                    let v = (c - r + i as i64) as f64;
                    let steady = run.last().is_none_or(|q| {
                        (v - q[1] - slope * (u as f64 - q[0])).abs() <= FAR_RUN_TOL_PX
                    });
                    (*a / n.max(1.0) >= threshold && steady).then_some([u as f64, v])
                });
            match hit {
                Some(p) => {
                    run.push(p);
                    if run.len() >= FAR_RUN_COLS {
                        return Some((run[0], slope));
                    }
                }
                None => run.clear(),
            }
        }
        None
    }

    /// As [`Self::follow`] to the image's edge, but where another line crosses at a shallow
    /// angle the two are one blur for tens of columns and the follower may come out on the
    /// wrong one. Following back from where it ended tells: if that leads to another row at
    /// the seed's column, one of the two ways switched. The separation between them on the
    /// seed's side, fitted by a straight line, gives the crossing column and the angle; the
    /// way that switched is the one that bends there (a conductor keeps its direction). If
    /// it was the way out, the trace is kept up to where the lines merge and resumed beyond
    /// the merge on the other side, at the row the separation line predicts for it.
    pub fn follow_untangled(&self, seed: [f64; 2], slope: f64, dir: i64) -> Vec<[f64; 2]> {
        let fwd = self.follow(seed, slope, dir, None);
        if fwd.len() < 60 {
            return fwd;
        }
        let tail = &fwd[fwd.len() - 30..];
        let end = fwd[fwd.len() - 1];
        let back = self.follow(
            end,
            ls_slope(tail.iter()),
            -dir,
            Some(seed[0].round() as i64),
        );
        // Rows of both traces by column.
        let u0 = seed[0].round() as i64;
        let index = |pts: &[[f64; 2]]| -> std::collections::BTreeMap<i64, f64> {
            pts.iter().map(|p| (p[0] as i64, p[1])).collect()
        };
        let (fm, bm) = (index(&fwd), index(&back));
        let b_seed = bm
            .range(u0 - 3..=u0 + 3)
            .map(|(_, v)| *v)
            .min_by(|a, b| (a - seed[1]).abs().total_cmp(&(b - seed[1]).abs()));
        match b_seed {
            Some(b) if (b - seed[1]).abs() > 3.0 => {}
            // Consistent, or the way back got lost: nothing to untangle.
            _ => return fwd,
        }
        // Separation d(u) = fwd - back where they are clearly apart, on the seed's side.
        let (mut us, mut ds) = (Vec::new(), Vec::new());
        for (&u, &vf) in &fm {
            if let Some(&vb) = bm.get(&u) {
                let d = vf - vb;
                if d.abs() > 3.0 {
                    us.push(u as f64);
                    ds.push(d);
                }
            }
        }
        if us.len() < 20 {
            return fwd;
        }
        let (alpha, beta) = ls_line(&us, &ds);
        if beta.abs() < 1e-3 {
            return fwd;
        }
        let u_cross = -alpha / beta;
        if (u_cross - seed[0]) * dir as f64 <= 0.0 {
            return fwd;
        }
        // Lines closer than 3 px are one blur: the merged zone's half width.
        let half_zone = (3.0 / beta.abs()).clamp(8.0, 250.0);
        // Which way switched? A conductor keeps its direction through the crossing; the
        // trace that changed lines bends there by the angle between them.
        let kink = |m: &std::collections::BTreeMap<i64, f64>| -> Option<f64> {
            let window = |from: f64, to: f64| -> Option<f64> {
                let (lo, hi) = (from.min(to).round() as i64, from.max(to).round() as i64);
                let pts: Vec<[f64; 2]> = m.range(lo..=hi).map(|(&u, &v)| [u as f64, v]).collect();
                (pts.len() >= 20).then(|| ls_slope(pts.iter()))
            };
            let d = dir as f64;
            let before = window(u_cross - d * (half_zone + 80.0), u_cross - d * half_zone)?;
            let after = window(u_cross + d * half_zone, u_cross + d * (half_zone + 80.0))?;
            Some((after - before).abs())
        };
        match (kink(&fm), kink(&bm)) {
            (Some(kf), Some(kb)) if kf <= kb => return fwd,
            (Some(_), Some(_)) => {}
            // Cannot tell: keep what was followed.
            _ => return fwd,
        }
        let keep_until = u_cross - dir as f64 * half_zone;
        let mut out: Vec<[f64; 2]> = fwd
            .iter()
            .copied()
            .filter(|p| (keep_until - p[0]) * dir as f64 >= 0.0)
            .collect();
        // Resume where the lines are twice as far apart as the blur that merges them.
        let u_restart = (u_cross + dir as f64 * (2.0 * half_zone + 10.0)).round() as i64;
        let Some(&vb) = bm.get(&u_restart) else {
            return out;
        };
        let v_restart = vb + alpha + beta * u_restart as f64;
        let b_slope = {
            let near: Vec<[f64; 2]> = back
                .iter()
                .copied()
                .filter(|p| (p[0] - u_restart as f64).abs() <= 15.0)
                .collect();
            if near.len() >= 6 {
                ls_slope(near.iter())
            } else {
                slope
            }
        };
        let resumed = self.follow([u_restart as f64, v_restart], b_slope + beta, dir, None);
        if resumed.first().is_some_and(|p| {
            (p[1] - (v_restart + (b_slope + beta) * (p[0] - u_restart as f64))).abs() <= 3.0
        }) {
            out.extend(resumed);
        }
        out
    }
}

/// The bar responses at rows `c - r..=c + r` of column `u` summed over the `2k + 1` columns
/// around it along `slope` (those on the image), and how many were summed: the follower's
/// smoothing, which lifts a faint line out of the noise. `[u, c, r, k]` in px.
fn band_along(
    luma: &LumaImage,
    [u, c, r, k]: [i64; 4],
    slope: f64,
    bar: Bar,
    polarity: Polarity,
    scratch: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> (Vec<f32>, f32) {
    let width = luma.width() as i64;
    let mut acc = vec![0.0f32; (2 * r + 1) as usize];
    let mut n = 0.0f32;
    for du in -k..=k {
        let uu = u + du;
        if uu < 0 || uu >= width {
            continue;
        }
        let shift = (slope * du as f64).round() as i64;
        column_response(
            luma,
            uu as u32,
            c - r + shift,
            c + r + shift,
            bar,
            polarity,
            scratch,
            out,
        );
        for (a, o) in acc.iter_mut().zip(out.iter()) {
            *a += o;
        }
        n += 1.0;
    }
    (acc, n)
}

/// Least-squares line `y = a + b x`: `(a, b)`.
fn ls_line(x: &[f64], y: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxx += (a - mx) * (a - mx);
        sxy += (a - mx) * (b - my);
    }
    let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (my - b * mx, b)
}

/// The least-squares straight line through `pts` (`[u, v]`, at least one): the row at
/// `u = 0` and the slope dv/du (0 when all share one column).
pub fn fit_line(pts: &[[f64; 2]]) -> (f64, f64) {
    let n = pts.len().max(1) as f64;
    let (mu, mv) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let slope = ls_slope(pts.iter());
    (mv - slope * mu, slope)
}

/// Least-squares slope dv/du of a set of points.
fn ls_slope<'a>(pts: impl Iterator<Item = &'a [f64; 2]> + Clone) -> f64 {
    let n = pts.clone().count() as f64;
    let (su, sv) = pts
        .clone()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
    let (mu, mv) = (su / n, sv / n);
    let (mut suu, mut suv) = (0.0, 0.0);
    for p in pts {
        suu += (p[0] - mu) * (p[0] - mu);
        suv += (p[0] - mu) * (p[1] - mv);
    }
    if suu > 0.0 {
        suv / suu
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{blob, draw_scene, Line};

    #[test]
    fn a_wire_lit_over_part_of_its_length_is_followed_through_its_turn_to_dark() {
        // Bright on the sky up to u = 290, unseen over 60 columns (it matches the sky), dark
        // from u = 350.
        let lit = Line {
            u_range: [0.0, 290.0],
            contrast: -0.5,
            ..Line::straight(0.03, 70.0, 3.0)
        };
        let unlit = Line {
            u_range: [350.0, 640.0],
            contrast: 0.5,
            ..lit
        };
        let img = draw_scene(640, 160, &[lit, unlit], 0.01, 0.5, 6);
        let seed = [100.0, lit.v_at(100.0)];
        let slope = lit.slope_at(100.0);
        let cfg = TraceConfig {
            far_gap_cols: 320,
            flip_polarity: true,
            ..TraceConfig::default()
        };
        let look = look_at(&img, seed, slope, Polarity::Bright, &cfg).unwrap();
        let f = Follower {
            luma: &img,
            look: &look,
            exclude: &[],
            cfg: &cfg,
        };
        let Followed {
            points: pts,
            flip,
            far_gaps,
        } = f.follow_both_flipping(seed, slope);
        let flip = flip.expect("the turn is found");
        assert_eq!(far_gaps.len(), 1, "{far_gaps:?}");
        assert!(
            far_gaps[0][0] >= 285.0 && far_gaps[0][1] <= 356.0,
            "{far_gaps:?}"
        );
        assert_eq!(flip.look.polarity, Polarity::Dark);
        assert_eq!(flip.dir, 1);
        assert!((290.0..=350.0).contains(&flip.u_px), "{flip:?}");
        assert!(pts.last().unwrap()[0] >= 638.0, "{:?}", pts.last());
        for p in &pts {
            assert!((p[1] - lit.v_at(p[0])).abs() < 1.0, "{p:?} off the wire");
        }
        // Without the setting, the trace ends at the turn; so does the plain follower.
        let plain = TraceConfig {
            flip_polarity: false,
            ..cfg.clone()
        };
        let f = Follower { cfg: &plain, ..f };
        let followed = f.follow_both_flipping(seed, slope);
        assert!(followed.flip.is_none() && followed.points.last().unwrap()[0] < 300.0);
    }

    #[test]
    fn a_trace_resumes_past_a_sleeve_on_the_wire_but_not_onto_another_line() {
        // A 6 px wire with a flat dark sleeve on it, 120 px long and 30 px thick (the bar of
        // a 6 px wire does not answer over it), and beyond a gap another wire 9 px lower.
        let wire = Line::straight(0.04, 60.0, 6.0);
        let mut img = draw_scene(640, 160, &[wire], 0.01, 0.8, 4);
        for u in 200..320u32 {
            let c = wire.v_at(u as f64);
            for v in (c - 15.0).round() as u32..=(c + 15.0).round() as u32 {
                img.put_pixel(u, v, image::Luma([0.25]));
            }
        }
        let seed = [100.0, wire.v_at(100.0)];
        let slope = wire.slope_at(100.0);
        let near = TraceConfig::default();
        let far = TraceConfig {
            far_gap_cols: 320,
            ..TraceConfig::default()
        };
        let look = look_at(&img, seed, slope, Polarity::Dark, &near).unwrap();
        let trace = |cfg: &TraceConfig, img: &LumaImage| {
            Follower {
                luma: img,
                look: &look,
                exclude: &[],
                cfg,
            }
            .follow_both(seed, slope)
        };
        let short = trace(&near, &img);
        assert!(short.last().unwrap()[0] < 220.0, "{:?}", short.last());
        let long = trace(&far, &img);
        assert!(long.last().unwrap()[0] >= 638.0, "{:?}", long.last());
        for p in long.iter().filter(|p| p[0] < 195.0 || p[0] > 325.0) {
            assert!((p[1] - wire.v_at(p[0])).abs() < 1.0, "{p:?} off the wire");
        }
        // The wire ends at u = 200; another one starts at 330, 9 px lower.
        let ends = Line {
            u_range: [0.0, 200.0],
            ..wire
        };
        let other = Line {
            u_range: [330.0, 640.0],
            ..Line::straight(0.04, 69.0, 6.0)
        };
        let img = draw_scene(640, 160, &[ends, other], 0.01, 0.8, 4);
        let pts = trace(&far, &img);
        assert!(pts.last().unwrap()[0] < 220.0, "{:?}", pts.last());
    }

    #[test]
    fn follows_a_sagging_line_across_gaps_and_past_a_crossing() {
        let mut cond = Line::straight(0.05, 60.0, 1.2);
        cond.poly[2] = 2e-4;
        let crossing = Line::straight(-0.4, 200.0, 1.2);
        let mut img = draw_scene(400, 160, &[cond, crossing], 0.01, 0.8, 3);
        // An occluder: 20 columns brightened to sky.
        for u in 150..170 {
            for v in 0..160 {
                img.put_pixel(u, v, image::Luma([0.8]));
            }
        }
        blob(&mut img, [120.0, cond.v_at(120.0)], 2.0, 0.3);
        let seed = [50.0, cond.v_at(50.0)];
        let cfg = TraceConfig::default();
        let look = look_at(&img, seed, cond.slope_at(50.0), Polarity::Dark, &cfg).unwrap();
        assert_eq!(look.polarity, Polarity::Dark);
        let f = Follower {
            luma: &img,
            look: &look,
            exclude: &[],
            cfg: &cfg,
        };
        let pts = f.follow_both(seed, cond.slope_at(50.0));
        assert!(pts.first().unwrap()[0] <= 1.0 && pts.last().unwrap()[0] >= 398.0);
        // The lines cross at u = 277: within a few columns of it the two cross-sections
        // overlap and the bar response of the pair peaks between them.
        for p in &pts {
            let tol = if (p[0] - 277.0).abs() <= 6.0 {
                2.5
            } else {
                1.0
            };
            assert!(
                (p[1] - cond.v_at(p[0])).abs() < tol,
                "{p:?} off the conductor"
            );
        }
    }

    #[test]
    fn comes_out_of_a_shallow_crossing_on_its_own_line() {
        // Two lines crossing at u = 300 with slopes differing by 0.06: for +-50 columns they
        // are within 3 px, one blur, and within +-80 their bar responses overlap. The
        // follower must not come out on the other one.
        let a = Line::straight(0.03, 40.0, 1.2);
        let b = Line::straight(-0.03, 40.0 + 0.06 * 300.0, 1.2);
        let img = draw_scene(640, 120, &[a, b], 0.01, 0.7, 5);
        let cfg = TraceConfig::default();
        let seed = [100.0, a.v_at(100.0)];
        let look = look_at(&img, seed, 0.03, Polarity::Dark, &cfg).unwrap();
        let f = Follower {
            luma: &img,
            look: &look,
            exclude: &[],
            cfg: &cfg,
        };
        let pts = f.follow_both(seed, 0.03);
        assert!(
            pts.last().unwrap()[0] > 600.0,
            "reached {}",
            pts.last().unwrap()[0]
        );
        for p in &pts {
            let tol = if (p[0] - 300.0).abs() < 80.0 {
                2.5
            } else {
                1.0
            };
            assert!((p[1] - a.v_at(p[0])).abs() < tol, "{p:?} is off line a");
        }
        // Beyond the crossing it is on a, not on b.
        let far: Vec<&[f64; 2]> = pts.iter().filter(|p| p[0] > 450.0).collect();
        assert!(far.len() > 100);
        assert!(far.iter().all(|p| (p[1] - b.v_at(p[0])).abs() > 4.0));
    }

    #[test]
    fn stops_where_the_line_ends() {
        let mut cond = Line::straight(0.0, 50.0, 1.0);
        cond.u_range = [0.0, 200.0];
        let img = draw_scene(400, 100, &[cond], 0.01, 0.8, 4);
        let cfg = TraceConfig::default();
        let look = look_at(&img, [100.0, 50.0], 0.0, Polarity::Dark, &cfg).unwrap();
        let f = Follower {
            luma: &img,
            look: &look,
            exclude: &[],
            cfg: &cfg,
        };
        let pts = f.follow_both([100.0, 50.0], 0.0);
        let end = pts.last().unwrap()[0];
        assert!((195.0..=205.0).contains(&end), "ended at {end}");
    }
}
