//! How a traced line moves over the first analysed frames.
//!
//! A galloping conductor moves as one curve: its displacement is a smooth function of the
//! column (a loop or two of a standing wave across the span). A tree's branches sway each on
//! its own, and a tower, a building or a ridge stands still. A few columns along the line are
//! followed from frame to frame (the best bar response within a few pixels of where the line
//! was, averaged over neighbouring columns along it); their displacements, fitted across the
//! columns by a parabola at each frame, tell a coherent motion (small residual) from a local
//! one, and a line whose columns are lost (it was a chance alignment) from a real one.

use gallop_imgproc::ridge::{column_response, Bar};
use gallop_imgproc::trace::LineLook;
use gallop_imgproc::LumaImage;
use serde::Serialize;

/// Settings of the motion check.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionConfig {
    /// Columns followed along each line.
    pub samples: usize,
    /// Rows searched around the previous position each frame, px.
    pub search_px: i64,
    /// Below this peak-to-peak displacement a line is still, px.
    pub still_px: f64,
    /// Residual of the across-column fit above this share of the displacement (and above
    /// `min_rough_px`) is a local, incoherent motion.
    pub max_rough_share: f64,
    /// Residuals below this are coherent whatever the displacement, px.
    pub min_rough_px: f64,
    /// Share of lost sample-frames above which the line is not followed through the frames...
    pub max_lost_share: f64,
    /// ...unless it is at most this share and the frames where it was found fit one curve
    /// to under `min_rough_px`: a conductor behind heavy snow.
    pub max_lost_share_smooth: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            samples: 9,
            search_px: 16,
            still_px: 1.0,
            max_rough_share: 0.35,
            min_rough_px: 1.0,
            max_lost_share: 0.3,
            max_lost_share_smooth: 0.5,
        }
    }
}

/// What the motion says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MotionVerdict {
    /// No motion frames were given.
    #[default]
    NotLooked,
    /// It does not move (a tower, a building; or a conductor on a calm day).
    Still,
    /// It moves as one smooth curve: a conductor.
    Coherent,
    /// Parts of it move on their own, or it cannot be followed: not a conductor.
    Incoherent,
}

/// The motion measured along one line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Motion {
    /// The verdict.
    pub verdict: MotionVerdict,
    /// Largest peak-to-peak displacement of a sample column, px.
    pub range_px: f64,
    /// RMS residual of the across-column parabola, px.
    pub rough_px: f64,
    /// Share of sample-frames where the line was not found.
    pub lost_share: f64,
}

/// The motion of the line `line` (ordered by u) through `frames`; `looks` holds its look from
/// each column on (`(u_from, look)` in order of `u_from`, the first from the line's start: a
/// line joined across a change of polarity has two).
pub fn measure(
    line: &[[f64; 2]],
    looks: &[(f64, LineLook)],
    frames: &[&LumaImage],
    cfg: &MotionConfig,
) -> Motion {
    if frames.is_empty() || looks.is_empty() || line.len() < cfg.samples.max(3) {
        return Motion::default();
    }
    let look_at = |u: f64| {
        let i = looks.partition_point(|l| l.0 <= u).max(1);
        &looks[i - 1].1
    };
    let n = cfg.samples.max(3);
    let picks: Vec<[f64; 2]> = (0..n)
        .map(|k| line[((k as f64 + 0.5) / n as f64 * line.len() as f64) as usize])
        .collect();
    let slope = |k: usize| {
        let i = ((k as f64 + 0.5) / n as f64 * line.len() as f64) as usize;
        slope_at(line, i)
    };
    // disp[k][t]: displacement of sample k on frame t (None: lost).
    let mut disp: Vec<Vec<Option<f64>>> = Vec::with_capacity(n);
    let mut out_of_frame = 0usize;
    for (k, p) in picks.iter().enumerate() {
        let (d, out) = follow_sample(*p, slope(k), look_at(p[0]), frames, cfg);
        out_of_frame += out;
        disp.push(d);
    }
    summarise(&picks, &disp, out_of_frame, cfg)
}

/// The line's slope around its point `i` (over 5 points each side).
fn slope_at(line: &[[f64; 2]], i: usize) -> f64 {
    let (a, b) = (line[i.saturating_sub(5)], line[(i + 5).min(line.len() - 1)]);
    if b[0] > a[0] {
        (b[1] - a[1]) / (b[0] - a[0])
    } else {
        0.0
    }
}

/// The displacement of the line at its point `p` (slope `slope`) on each frame (`None`:
/// lost, or out of the frame), and the number of frames after it swung out of the frame.
fn follow_sample(
    p: [f64; 2],
    slope: f64,
    look: &LineLook,
    frames: &[&LumaImage],
    cfg: &MotionConfig,
) -> (Vec<Option<f64>>, usize) {
    let bar = Bar::for_width(look.width_px);
    let threshold = 0.2 * look.contrast;
    // A wide line is near: it moves more pixels per frame, and lines are as far apart.
    let search = cfg.search_px.max((1.5 * look.width_px).ceil() as i64);
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut disp = Vec::with_capacity(frames.len());
    let mut v = p[1];
    // Rows per frame, averaged over the last finds (the tripod shakes the rows by pixels
    // from frame to frame): a conductor galloping at 0.5 Hz moves ten
    // pixels and more between analysed frames, more than the search reaches, but its
    // speed changes little from one frame to the next.
    let mut speed = 0.0f64;
    let mut last_found = true;
    for f in frames {
        // A line swinging out of the frame is not lost: that sample stops there.
        let h = f.height() as f64;
        if v < EDGE_PX || v > h - 1.0 - EDGE_PX {
            let gone = frames.len() - disp.len();
            disp.resize(frames.len(), None);
            return (disp, gone);
        }
        let predicted = v + speed;
        let found = best_row(
            f,
            p[0],
            predicted,
            slope,
            bar,
            look,
            search,
            &mut scratch,
            &mut out,
        );
        match found {
            Some((row, r)) if r >= threshold => {
                if last_found {
                    speed = 0.5 * (speed + row - v);
                }
                v = row;
                last_found = true;
                disp.push(Some(row - p[1]));
            }
            _ => {
                // Lost: the next frame is searched where the speed would take it.
                v = predicted;
                last_found = false;
                disp.push(None);
            }
        }
    }
    (disp, 0)
}

/// How two lines move relative to each other: at up to `cfg.samples` columns they share,
/// each followed through `frames`, the RMS of the difference of their displacements (the
/// median over the columns) and the largest displacement, px; `None` when they share too few columns or are lost too often.
/// The sub-conductors of a bundle move as one (the difference is noise); two phases gallop
/// with a phase lag and amplitudes of their own.
pub fn relative_motion_px(
    a: (&[[f64; 2]], &LineLook),
    b: (&[[f64; 2]], &LineLook),
    frames: &[&LumaImage],
    cfg: &MotionConfig,
) -> Option<(f64, f64)> {
    let (lo, hi) = (
        a.0.first()?[0].max(b.0.first()?[0]),
        a.0.last()?[0].min(b.0.last()?[0]),
    );
    if hi - lo < 30.0 || frames.is_empty() {
        return None;
    }
    let n = cfg.samples.max(3);
    let (mut per_sample, mut range) = (Vec::with_capacity(n), 0.0f64);
    for k in 0..n {
        let u = lo + (hi - lo) * (k as f64 + 0.5) / n as f64;
        let mut ds = Vec::with_capacity(2);
        for (line, look) in [a, b] {
            let i = line.partition_point(|p| p[0] < u).min(line.len() - 1);
            let (d, _) = follow_sample(line[i], slope_at(line, i), look, frames, cfg);
            ds.push(d);
        }
        let (mut ss, mut m) = (0.0f64, 0usize);
        for (x, y) in ds[0].iter().zip(&ds[1]) {
            if let (Some(x), Some(y)) = (x, y) {
                ss += (x - y).powi(2);
                m += 1;
                range = range.max(x.abs()).max(y.abs());
            }
        }
        if m * 2 >= frames.len() {
            per_sample.push((ss / m as f64).sqrt());
        }
    }
    // The median over the columns: a fitting on one of the lines (a spacer, a damper) loses
    // or misleads the sample there, not the others.
    (per_sample.len() * 2 > n).then(|| {
        (
            gallop_imgproc::stats::median_in_place(&mut per_sample),
            range,
        )
    })
}

/// A sample's peak is at least this share of the line's bar response on frame 0.
const PEAK_SHARE: f32 = 0.35;

/// Rows from the top or bottom edge where a followed sample stops, px.
const EDGE_PX: f64 = 10.0;

/// Columns each side of a sample averaged along the line's slope: as for the seeds, a
/// conductor runs straight over 25 columns, and flakes and noise average out over them (over
/// 9, a sample behind heavy snow hops between flakes by tens of pixels).
const ALONG_COLS: i64 = 12;

/// The row near `v` with the strongest bar response at column `u` (averaged over
/// `ALONG_COLS` columns each side along `slope`), and that response.
#[allow(clippy::too_many_arguments)]
fn best_row(
    f: &LumaImage,
    u: f64,
    v: f64,
    slope: f64,
    bar: Bar,
    look: &LineLook,
    search: i64,
    scratch: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> Option<(f64, f32)> {
    let w = f.width() as i64;
    let c = v.round() as i64;
    let mut acc = vec![0.0f32; (2 * search + 1) as usize];
    let mut n = 0.0;
    for du in -ALONG_COLS..=ALONG_COLS {
        let uu = u.round() as i64 + du;
        if uu < 0 || uu >= w {
            continue;
        }
        let shift = (slope * du as f64).round() as i64;
        column_response(
            f,
            uu as u32,
            c - search + shift,
            c + search + shift,
            bar,
            look.polarity,
            scratch,
            out,
        );
        for (a, o) in acc.iter_mut().zip(out.iter()) {
            *a += o;
        }
        n += 1.0;
    }
    if n == 0.0 {
        return None;
    }
    // The peak nearest the predicted row among those at least `PEAK_SHARE` as strong as this
    // line is: another line within the search (a crossing conductor, the next phase close by, a
    // bundle's other sub-conductor, a near phase passing a faint far wire) may be stronger,
    // but it is farther from where this one should be.
    let centre = search as usize;
    let is_peak =
        |i: usize| (i == 0 || acc[i] >= acc[i - 1]) && (i + 1 == acc.len() || acc[i] >= acc[i + 1]);
    // None such is lost: not the strongest peak instead, which is another line's.
    let strong = PEAK_SHARE * look.contrast * n;
    let i = (0..acc.len())
        .filter(|&i| is_peak(i) && acc[i] >= strong)
        .min_by_key(|&i| i.abs_diff(centre))?;
    Some(((c - search + i as i64) as f64, acc[i] / n))
}

/// The verdict from the sample displacements.
fn summarise(
    picks: &[[f64; 2]],
    disp: &[Vec<Option<f64>>],
    out_of_frame: usize,
    cfg: &MotionConfig,
) -> Motion {
    let frames = disp.first().map_or(0, Vec::len);
    let total = (disp.len() * frames).saturating_sub(out_of_frame).max(1);
    let lost = disp
        .iter()
        .flatten()
        .filter(|d| d.is_none())
        .count()
        .saturating_sub(out_of_frame);
    let range_px = disp
        .iter()
        .map(|d| {
            let vals = d.iter().flatten().copied().chain(std::iter::once(0.0));
            let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| {
                (a.0.min(x), a.1.max(x))
            });
            hi - lo
        })
        .fold(0.0, f64::max);
    // Per frame: the displacements across the columns fitted by a parabola.
    let (u_lo, u_hi) = (picks[0][0], picks[picks.len() - 1][0]);
    let span = (u_hi - u_lo).max(1.0);
    let (mut ss, mut m, mut fitted) = (0.0, 0usize, 0usize);
    for t in 0..frames {
        let pts: Vec<[f64; 2]> = picks
            .iter()
            .zip(disp)
            .filter_map(|(p, d)| d[t].map(|x| [(p[0] - u_lo) / span, x]))
            .collect();
        if pts.len() < 5 {
            continue;
        }
        if let Some(res) = parabola_residuals(&pts) {
            ss += res.iter().map(|r| r * r).sum::<f64>();
            m += res.len();
            fitted += 1;
        }
    }
    let rough_px = if m > 0 { (ss / m as f64).sqrt() } else { 0.0 };
    let lost_share = lost as f64 / total as f64;
    // Heavy snow hides a thin conductor on a third of the sample-frames; where it is seen it
    // still moves as one curve to a fraction of a pixel, as nothing found by chance does (a
    // cloud's texture, a branch) over most of the frames.
    let hidden_but_smooth = lost_share <= cfg.max_lost_share_smooth
        && 2 * fitted >= frames
        && rough_px <= cfg.min_rough_px
        && range_px >= cfg.still_px;
    let verdict = if lost_share > cfg.max_lost_share && !hidden_but_smooth {
        MotionVerdict::Incoherent
    } else if range_px < cfg.still_px {
        MotionVerdict::Still
    } else if rough_px > cfg.min_rough_px.max(cfg.max_rough_share * range_px) {
        MotionVerdict::Incoherent
    } else {
        MotionVerdict::Coherent
    };
    Motion {
        verdict,
        range_px,
        rough_px,
        lost_share,
    }
}

/// Residuals of the least-squares parabola through `pts` (x in 0..1), by the normal
/// equations: a 3x3 system is not worth a linear-algebra dependency.
fn parabola_residuals(pts: &[[f64; 2]]) -> Option<Vec<f64>> {
    let mut s = [0.0f64; 5];
    let mut t = [0.0f64; 3];
    for p in pts {
        let mut xk = 1.0;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += xk;
            if k < 3 {
                t[k] += xk * p[1];
            }
            xk *= p[0];
        }
    }
    let m = [[s[0], s[1], s[2]], [s[1], s[2], s[3]], [s[2], s[3], s[4]]];
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-12 {
        return None;
    }
    let mut c = [0.0; 3];
    for (j, cj) in c.iter_mut().enumerate() {
        let mut mj = m;
        for (r, row) in mj.iter_mut().enumerate() {
            row[j] = t[r];
        }
        *cj = det(&mj) / d;
    }
    Some(
        pts.iter()
            .map(|p| p[1] - (c[0] + c[1] * p[0] + c[2] * p[0] * p[0]))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nine samples across the frame, 25 frames of a one-loop gallop of up to 30 px; sample
    /// `k` on frame `t` is hidden when `hidden(k, t)`, and `jitter(k, t)` px is added to it.
    fn displacements(
        hidden: impl Fn(usize, usize) -> bool,
        jitter: impl Fn(usize, usize) -> f64,
    ) -> (Vec<[f64; 2]>, Vec<Vec<Option<f64>>>) {
        let picks: Vec<[f64; 2]> = (0..9).map(|k| [100.0 + 125.0 * k as f64, 300.0]).collect();
        let disp = (0..9)
            .map(|k| {
                let x = k as f64 / 8.0;
                (0..25)
                    .map(|t| {
                        let d = 30.0 * (0.25 * t as f64).sin() * 4.0 * x * (1.0 - x);
                        (!hidden(k, t)).then(|| d + jitter(k, t))
                    })
                    .collect()
            })
            .collect();
        (picks, disp)
    }

    #[test]
    fn a_conductor_hidden_by_snow_on_two_frames_in_five_still_moves_as_one_curve() {
        let cfg = MotionConfig::default();
        let snow = |k: usize, t: usize| (3 * k + t) % 5 < 2;
        let (picks, disp) = displacements(snow, |_, _| 0.0);
        let m = summarise(&picks, &disp, 0, &cfg);
        assert!((m.lost_share - 0.4).abs() < 0.02, "{m:?}");
        assert_eq!(m.verdict, MotionVerdict::Coherent, "{m:?}");
        // Found as often but hopping by pixels from frame to frame: not one curve.
        let hops = |k: usize, t: usize| if (k + t).is_multiple_of(2) { 4.0 } else { -4.0 };
        let (picks, disp) = displacements(snow, hops);
        assert_eq!(
            summarise(&picks, &disp, 0, &cfg).verdict,
            MotionVerdict::Incoherent
        );
        // Smooth where found, but lost on three frames in five: not followed.
        let (picks, disp) = displacements(|k, t| (3 * k + t) % 5 < 3, |_, _| 0.0);
        assert_eq!(
            summarise(&picks, &disp, 0, &cfg).verdict,
            MotionVerdict::Incoherent
        );
    }
}
