//! P_center: the tangent by PCA and the cross-section along the normal, walked to its
//! half-maximum crossings.

use super::pick::{pca, Pick};
use super::{AdsorbConfig, Adsorbed};
use crate::ridge::{self, LineMeasure, Polarity};
use crate::LumaImage;

/// Tangent by PCA around P_init, then the half-maximum cross-section along the normal.
pub(super) fn refine(
    luma: &LumaImage,
    m: &LineMeasure,
    tap: usize,
    tap_px: [f64; 2],
    p: Pick,
    cfg: &AdsorbConfig,
) -> Adsorbed {
    let pi = m.pixel(p.k);
    let init = [pi[0] as f64, pi[1] as f64];
    let pol = p.pol;
    // P_init lies on a ridge (see `is_ridge`); a pixel either side may hold the peak.
    let w0 = m.width[pol][p.k] as f64;
    let reach = 4.0 + 1.5 * w0;
    let mut core = p.k;
    for dv in -1..=1 {
        if let Some(k) = m.index(pi[0], pi[1] + dv) {
            if m.strength[pol][k] > m.strength[pol][core] {
                core = k;
            }
        }
    }
    let pc = m.pixel(core);
    let peak_strength = m.strength[pol][core] as f64;
    let slope_core = m.slope[pol][core] as f64;
    // Tangent by PCA of the ridge core around it: strength above half the peak and a
    // direction close to the core's (so a crossing line does not join in).
    let r = cfg.tangent_radius_px;
    let rr = r.ceil() as i64;
    let mut pts = Vec::new();
    let mut ws = Vec::new();
    for dv in -rr..=rr {
        for du in -rr..=rr {
            if ((du * du + dv * dv) as f64) > r * r {
                continue;
            }
            if let Some(k) = m.index(pc[0] + du, pc[1] + dv) {
                let st = m.strength[pol][k] as f64;
                if st >= 0.5 * peak_strength && (m.slope[pol][k] as f64 - slope_core).abs() <= 0.2 {
                    pts.push([(pc[0] + du) as f64, (pc[1] + dv) as f64]);
                    ws.push(st);
                }
            }
        }
    }
    let tangent = if pts.len() >= 5 {
        pca(&pts, Some(&ws)).0
    } else {
        let a = slope_core.atan();
        [a.cos(), a.sin()]
    };
    let polarity = if pol == 0 {
        Polarity::Dark
    } else {
        Polarity::Bright
    };
    let origin = [pc[0] as f64, pc[1] as f64];
    // No clear cross-section (a soft band, not a line): report it as infinitely wide so that
    // the caller sets it aside.
    let cs = cross_section(
        luma,
        origin,
        tangent,
        polarity,
        reach,
        m.pixel_noise,
        cfg,
        false,
    )
    .unwrap_or(CrossSection {
        centre: origin,
        width_px: f64::INFINITY,
        edge_px: f64::INFINITY,
    });
    let (mut cs, mut tangent) = (cs, tangent);
    if cs.width_px > TWO_POINT_MIN_WIDTH_PX && cs.width_px.is_finite() {
        // Twice: the first pair of sections, along a tangent a few degrees off, already
        // gives it to a fraction of a degree; the second confirms it.
        for _ in 0..2 {
            (cs, tangent) =
                two_point_tangent(luma, cs, tangent, polarity, reach, m.pixel_noise, cfg);
        }
    }
    let (centre, width_px) = (cs.centre, cs.width_px);
    Adsorbed {
        tap,
        tap_px,
        init_px: init,
        centre_px: centre,
        line_px: centre,
        sub_offsets: vec![0.0],
        tangent,
        polarity,
        width_px,
        edge_px: cs.edge_px,
        snr: m.snr[pol][core] as f64,
        moved_px: (centre[0] - tap_px[0]).hypot(centre[1] - tap_px[1]),
    }
}

/// Whether the cross-section of adsorbed `a` falls away from its peak on both sides (not the
/// band of sky beside a line of the other polarity, see [`ONE_SIDED`]).
pub(super) fn two_sided(
    luma: &LumaImage,
    a: &Adsorbed,
    pixel_noise: f32,
    cfg: &AdsorbConfig,
) -> bool {
    let reach = 4.0 + 1.5 * a.width_px.min(cfg.max_wide_width_px);
    cross_section(
        luma,
        a.line_px,
        a.tangent,
        a.polarity,
        reach,
        pixel_noise,
        cfg,
        true,
    )
    .is_some()
}

/// The conductor's cross-section through `origin` along the normal of `tangent` (with
/// `check_sides`, or for a wide bar, refused when it falls on one side only): the luma
/// profile (the median along the tangent over the measure's segment length), its peak near
/// the origin, each side's background where the profile stops falling away from it; the
/// midpoint of the half-maximum crossings (linearly interpolated, so sub-pixel) is the
/// centre, their distance the width. A blurred conductor's profile is symmetric about its
/// centre line, so the midpoint is exact up to noise.
#[allow(clippy::too_many_arguments)]
pub(super) fn cross_section(
    luma: &LumaImage,
    origin: [f64; 2],
    tangent: [f64; 2],
    polarity: Polarity,
    reach: f64,
    pixel_noise: f32,
    cfg: &AdsorbConfig,
    check_sides: bool,
) -> Option<CrossSection> {
    let normal = [-tangent[1], tangent[0]];
    let step = 0.25;
    let span = reach + 4.0;
    let n = (span / step) as i64;
    let k_len = cfg.measure.half_length as i64;
    let sign = polarity.sign() as f64;
    // The median along the tangent, not the mean: snow flakes in front of the conductor are
    // bright outliers that would drag the profile (and its half-maximum crossings) about.
    let mut along = Vec::with_capacity((2 * k_len + 1) as usize);
    let prof: Vec<f64> = (-n..=n)
        .map(|i| {
            let s = i as f64 * step;
            along.clear();
            for k in -k_len..=k_len {
                let t = k as f64;
                let u = origin[0] + s * normal[0] + t * tangent[0];
                let v = origin[1] + s * normal[1] + t * tangent[1];
                along.push(ridge::luma_at(luma, u, v) as f64);
            }
            crate::stats::upper_median(&mut along).unwrap_or(0.0)
        })
        .collect();
    let m = prof.len();
    // The line as a peak: d = darkness (or brightness) relative to nothing yet, lightly
    // smoothed (3 samples, 0.75 px) so that noise does not end the walks below too early.
    let raw_d: Vec<f64> = prof.iter().map(|&x| -sign * x).collect();
    let d: Vec<f64> = (0..m)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(m - 1));
            raw_d[a..=b].iter().sum::<f64>() / (b - a + 1) as f64
        })
        .collect();
    let mid = m / 2;
    // The origin is the crest of the line measure: on the line, or (where a wide bar won,
    // covering the line and some clutter) within half that bar of it. A neighbouring dark
    // band further out must not take over.
    let lim = (((2.0 + 0.5 * (reach - 4.0) / 1.5) / step) as usize).min(mid);
    let (i_peak, &d_peak) = d[mid - lim..=mid + lim]
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.total_cmp(y.1))?;
    let i_peak = i_peak + mid - lim;
    // Each side's background is where the profile stops falling away from the peak: the
    // sky just beside the conductor, not a cloud band or another line further out, which a
    // background fitted to the profile's ends would mix in.
    // The profile's noise (a median of n has 1.25x the noise of a mean of n).
    let noise = 1.25 * pixel_noise as f64 / ((2 * k_len + 1) as f64).sqrt();
    // Walk on while the profile keeps falling, through wiggles smaller than twice the noise,
    // and no further than the line's reach.
    let max_walk = ((reach + 2.0) / step) as i64;
    let wide_core = reach > 4.0 + 1.5 * cfg.max_width_px;
    // Nor past where the edge has flattened out: beyond a conductor's edge (as steep as the
    // optics) a gentle gradient of the sky (a cloud darkening towards the horizon) would
    // otherwise be walked down too and taken for a soft edge.
    let px = (1.0 / step) as i64;
    let foot = |dir: i64| -> usize {
        let mut lowest = i_peak;
        let mut i = i_peak as i64;
        let mut steepest = 0.0f64;
        for _ in 0..max_walk {
            let j = i + dir;
            if j < 0 || j >= m as i64 {
                break;
            }
            let dj = d[j as usize];
            // Across the flat core of a wide conductor (a bar wider than the thin pass's
            // widest) the profile wanders within its noise: it has not started to fall yet.
            let on_core = wide_core && d_peak - d[lowest] < PLATEAU_NOISES * noise;
            if dj > d[lowest] + 2.0 * noise && !on_core {
                break;
            }
            let back = j - dir * px;
            if back >= 0 && (back as usize) < m {
                let fall = d[back as usize] - dj;
                steepest = steepest.max(fall);
                if steepest >= 6.0 * noise && fall < FLAT_EDGE * steepest {
                    break;
                }
            }
            if dj < d[lowest] {
                lowest = j as usize;
            }
            i = j;
        }
        lowest
    };
    let (f_lo, f_hi) = (foot(-1), foot(1));
    let rise = (d_peak - d[f_lo]).min(d_peak - d[f_hi]);
    if rise < 3.0 * noise {
        return None;
    }
    // A wide bar beside a conductor sees a band of the other polarity: the sky next to it,
    // lifted by the detrending. Its cross-section falls on the conductor's side only; a
    // conductor's falls on both.
    let fall = (d_peak - d[f_lo]).max(d_peak - d[f_hi]);
    if (wide_core || check_sides) && rise < ONE_SIDED * fall {
        return None;
    }
    // Crossing of the level `frac` (0..1 between that side's background and the peak) on
    // each side.
    let cross = |dir: i64, foot: usize, frac: f64| -> f64 {
        let level = d[foot] + frac * (d_peak - d[foot]);
        let mut i = i_peak as i64;
        while i != foot as i64 {
            let j = i + dir;
            let (di, dj) = (d[i as usize], d[j as usize]);
            if dj < level {
                let f = (di - level) / (di - dj).max(1e-12);
                return (i as f64 + dir as f64 * f - mid as f64) * step;
            }
            i = j;
        }
        (foot as f64 - mid as f64) * step
    };
    let (lo, hi) = (cross(-1, f_lo, 0.5), cross(1, f_hi, 0.5));
    // Edge width: from a quarter to three quarters of the way up, the wider side. The optics
    // make a conductor's edges about a pixel wide whatever its width; a cloud band's are soft.
    let edge = |dir: i64, foot: usize| (cross(dir, foot, 0.25) - cross(dir, foot, 0.75)).abs();
    let edge_px = edge(-1, f_lo).max(edge(1, f_hi));
    let s_mid = 0.5 * (lo + hi);
    Some(CrossSection {
        centre: [origin[0] + s_mid * normal[0], origin[1] + s_mid * normal[1]],
        width_px: hi - lo,
        edge_px,
    })
}

/// Conductors wider than this (px) get their tangent from two cross-sections along it: the
/// ridge of a wide bar is a plateau several pixels across, whose principal axis within the
/// tangent radius says little about the direction.
const TWO_POINT_MIN_WIDTH_PX: f64 = 8.0;

/// The tangent through the centres of two cross-sections a multiple of `2 + 1.5 w` px either
/// side of `cs` along `tangent` (no such section on one side: that side and `cs`), and the
/// cross-section at the centre across it; `cs` and `tangent` when neither side has a
/// cross-section of about the same width.
fn two_point_tangent(
    luma: &LumaImage,
    cs: CrossSection,
    tangent: [f64; 2],
    polarity: Polarity,
    reach: f64,
    pixel_noise: f32,
    cfg: &AdsorbConfig,
) -> (CrossSection, [f64; 2]) {
    let step = (cfg.measure.half_length as f64).max(2.0 + 1.5 * cs.width_px);
    // Each side, the nearest of four stations whose cross-section is the conductor's (a
    // clamp or a dropper's leg at the first makes it wider).
    let side = |sign: f64| {
        (1..=4).find_map(|k| {
            let at = sign * step * k as f64;
            let o = [
                cs.centre[0] + at * tangent[0],
                cs.centre[1] + at * tangent[1],
            ];
            cross_section(luma, o, tangent, polarity, reach, pixel_noise, cfg, false)
                .filter(|s| (s.width_px - cs.width_px).abs() <= 0.25 * cs.width_px + 1.0)
                .map(|s| s.centre)
        })
    };
    let (a, b) = match (side(-1.0), side(1.0)) {
        (Some(a), Some(b)) => (a, b),
        (Some(a), None) => (a, cs.centre),
        (None, Some(b)) => (cs.centre, b),
        (None, None) => return (cs, tangent),
    };
    let (du, dv) = (b[0] - a[0], b[1] - a[1]);
    let n = du.hypot(dv);
    if n < 1.0 {
        return (cs, tangent);
    }
    let t = if du >= 0.0 {
        [du / n, dv / n]
    } else {
        [-du / n, -dv / n]
    };
    match cross_section(luma, cs.centre, t, polarity, reach, pixel_noise, cfg, false) {
        Some(c) => (c, t),
        None => (cs, tangent),
    }
}

/// A wide pick whose cross-section falls on one side by less than this share of the other
/// side's fall is the band beside a conductor, not one.
const ONE_SIDED: f64 = 0.35;

/// How far (in profile noises) a wide conductor's profile must have fallen from its peak
/// before a rise ends the walk to its background.
const PLATEAU_NOISES: f64 = 8.0;

/// Fall per pixel, as a share of the steepest seen, below which an edge has ended.
pub(super) const FLAT_EDGE: f64 = 0.25;

/// A measured cross-section.
#[derive(Debug, Clone, Copy)]
pub(super) struct CrossSection {
    pub(super) centre: [f64; 2],
    pub(super) width_px: f64,
    pub(super) edge_px: f64,
}
