//! Stage 1: an operator's tap becomes a sub-pixel conductor prompt by line-centre adsorption
//! (paper §3.3).
//!
//! A finger on a tablet lands within a few to twenty pixels of a conductor that is itself one
//! or two pixels wide. [`adsorb`] moves the tap onto the conductor's centre line:
//!
//! 1. **foreground** in a circle of radius R = 40 px around the tap: a multi-scale Hessian
//!    line measure ([`ridge::LineMeasure`], signal-to-noise per scale, blobs suppressed) above
//!    a threshold, split into 8-connected components; components shorter than a minimum
//!    length (snow flakes, noise) are dropped. Negative taps remove the straight structure
//!    they mark (pixels along its local direction, not the whole component, so a branch
//!    touching the conductor can be refused without losing the conductor);
//! 2. **P_init**: the foreground pixel nearest to the tap;
//! 3. **tangent** by principal component analysis of the foreground pixels around P_init
//!    (weighted by line strength), and the normal perpendicular to it;
//! 4. **P_center**: the line strength is scanned both ways along the normal from its peak,
//!    and the midpoint of the half-maximum crossings (interpolated, so sub-pixel) is the
//!    centre. For a symmetric cross-section this is the centre line exactly.
//!
//! [`adsorb_all`] does this for every tap of a session and refuses taps outside the image and
//! two taps on one conductor ([`same_conductor`], which follows the line from one adsorbed
//! point to the other with [`trace`]). A tap with no conductor within R is an error naming the
//! nearest line-like structure, if any, and how far it is.
//!
//! The crate also holds the thin-line primitives the tracker builds on ([`ridge`], [`trace`])
//! and small synthetic scenes for tests ([`synth`]).

pub mod ridge;
pub mod synth;
pub mod trace;

use gallop_capture::LumaImage;
use ridge::{LineMeasure, Polarity};
use trace::{look_at, Follower, LineLook, TraceConfig};

/// Settings of line-centre adsorption; [`Default`] gives the paper's R = 40 px.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AdsorbConfig {
    /// Search radius around the tap, px (paper: 40).
    pub radius_px: f64,
    /// Gaussian scales of the line measure, px (covers widths ~0.5-8 px).
    pub scales_px: Vec<f32>,
    /// Foreground threshold on the line measure, in noise standard deviations.
    pub foreground_snr: f32,
    /// Components whose extent along their main axis is shorter than this are not lines.
    pub min_length_px: f64,
    /// Half width of the strip a negative tap removes, px.
    pub negative_halfwidth_px: f64,
    /// Angle within which a pixel's direction must match a negative tap's structure to be
    /// removed with it, degrees.
    pub negative_angle_deg: f64,
    /// Radius of the neighbourhood of P_init used for the tangent, px.
    pub tangent_radius_px: f64,
    /// When no conductor is within R, how far to look for the nearest candidate, px.
    pub hint_radius_px: f64,
}

impl Default for AdsorbConfig {
    fn default() -> Self {
        AdsorbConfig {
            radius_px: 40.0,
            scales_px: vec![0.8, 1.3, 2.0, 3.2],
            foreground_snr: 5.0,
            min_length_px: 20.0,
            negative_halfwidth_px: 4.0,
            negative_angle_deg: 25.0,
            tangent_radius_px: 8.0,
            hint_radius_px: 160.0,
        }
    }
}

/// A tap moved onto a conductor's centre.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Adsorbed {
    /// Index of the tap in the session (click order).
    pub tap: usize,
    /// Where the operator tapped, `[u_px, v_px]`.
    pub tap_px: [f64; 2],
    /// The nearest foreground pixel (P_init).
    pub init_px: [f64; 2],
    /// The sub-pixel centre of the conductor's cross-section (P_center): the prompt.
    pub centre_px: [f64; 2],
    /// Unit tangent of the conductor at the centre, `[du, dv]` with `du >= 0`.
    pub tangent: [f64; 2],
    /// Dark or bright conductor.
    pub polarity: Polarity,
    /// Width of the cross-section at half the peak line strength, px (includes blur).
    pub width_px: f64,
    /// Line strength at the centre, in noise standard deviations.
    pub snr: f64,
    /// Distance from the tap to the centre, px.
    pub moved_px: f64,
}

impl Adsorbed {
    /// Slope dv/du of the tangent (large for a steep conductor).
    pub fn slope(&self) -> f64 {
        self.tangent[1] / self.tangent[0].max(1e-9)
    }
}

/// Why a tap (or a set of taps) was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PromptError {
    /// The tap is not a finite number.
    #[error("tap {tap}: coordinates ({u_px}, {v_px}) are not finite numbers")]
    NotFinite {
        /// Tap index.
        tap: usize,
        /// Column.
        u_px: f64,
        /// Row.
        v_px: f64,
    },
    /// The tap lies outside the image.
    #[error(
        "tap {tap} at ({u_px:.1}, {v_px:.1}) is outside the {width}x{height} image \
         (u must be in 0..{width}, v in 0..{height})"
    )]
    OutsideImage {
        /// Tap index.
        tap: usize,
        /// Column.
        u_px: f64,
        /// Row.
        v_px: f64,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// No conductor within the search radius.
    #[error(
        "tap {tap} at ({u_px:.1}, {v_px:.1}): no conductor within {radius_px:.0} px{}",
        hint(nearest)
    )]
    NoConductor {
        /// Tap index.
        tap: usize,
        /// Column.
        u_px: f64,
        /// Row.
        v_px: f64,
        /// The search radius.
        radius_px: f64,
        /// The nearest line-like structure further out, and its distance, if there is one.
        nearest: Option<([f64; 2], f64)>,
    },
    /// Two taps landed on one conductor.
    #[error(
        "taps {first} and {second} are on the same conductor (centres ({:.1}, {:.1}) and \
         ({:.1}, {:.1})); tap each conductor once", a[0], a[1], b[0], b[1]
    )]
    SameConductor {
        /// The earlier tap.
        first: usize,
        /// The later tap.
        second: usize,
        /// Centre of the earlier tap.
        a: [f64; 2],
        /// Centre of the later tap.
        b: [f64; 2],
    },
    /// A setting is invalid.
    #[error("invalid adsorption settings: {0}")]
    Config(String),
}

fn hint(nearest: &Option<([f64; 2], f64)>) -> String {
    match nearest {
        Some((p, d)) => format!(
            "; the nearest line-like structure is at ({:.1}, {:.1}), {:.0} px away: tap closer to the conductor",
            p[0], p[1], d
        ),
        None => "; nothing line-like was found nearby either: check the frame (is a conductor visible?)".into(),
    }
}

impl AdsorbConfig {
    /// Checks the settings, naming the field at fault.
    pub fn validate(&self) -> Result<(), PromptError> {
        let bad = |m: String| Err(PromptError::Config(m));
        if !(self.radius_px.is_finite() && self.radius_px >= 3.0 && self.radius_px <= 400.0) {
            return bad(format!("radius_px = {} (must be 3..=400)", self.radius_px));
        }
        if self.scales_px.is_empty() || self.scales_px.iter().any(|s| !(*s > 0.0 && *s < 20.0)) {
            return bad(format!(
                "scales_px = {:?} (need at least one, each in (0, 20))",
                self.scales_px
            ));
        }
        if !(self.foreground_snr.is_finite() && self.foreground_snr > 0.0) {
            return bad(format!(
                "foreground_snr = {} (must be > 0)",
                self.foreground_snr
            ));
        }
        Ok(())
    }
}

/// Moves tap `tap_px` (index `tap` in the session) onto the nearest conductor centre in
/// `luma`, avoiding the structures marked by `negatives`.
pub fn adsorb(
    luma: &LumaImage,
    tap: usize,
    tap_px: [f64; 2],
    negatives: &[[f64; 2]],
    cfg: &AdsorbConfig,
) -> Result<Adsorbed, PromptError> {
    cfg.validate()?;
    check_inside(luma, tap, tap_px)?;
    let half = (cfg.radius_px + 4.0 * cfg.scales_px.iter().cloned().fold(0.0, f32::max) as f64)
        .ceil() as u32;
    let m = LineMeasure::compute(luma, tap_px, half, &cfg.scales_px);
    match pick(&m, tap_px, negatives, cfg.radius_px, cfg) {
        Some(p) => Ok(refine(&m, tap, tap_px, p, cfg)),
        None => {
            let hm = LineMeasure::compute(
                luma,
                tap_px,
                cfg.hint_radius_px.ceil() as u32,
                &cfg.scales_px,
            );
            let nearest = pick(&hm, tap_px, negatives, cfg.hint_radius_px, cfg).map(|p| {
                let c = refine(&hm, tap, tap_px, p, cfg).centre_px;
                (c, (c[0] - tap_px[0]).hypot(c[1] - tap_px[1]))
            });
            Err(PromptError::NoConductor {
                tap,
                u_px: tap_px[0],
                v_px: tap_px[1],
                radius_px: cfg.radius_px,
                nearest,
            })
        }
    }
}

/// Adsorbs every tap of a session (click order) and checks them together: each must lie in
/// the image and find a conductor, and no two may land on the same conductor.
pub fn adsorb_all(
    luma: &LumaImage,
    taps_px: &[[f64; 2]],
    negatives: &[[f64; 2]],
    cfg: &AdsorbConfig,
) -> Result<Vec<Adsorbed>, PromptError> {
    for (i, &t) in taps_px.iter().enumerate() {
        check_inside(luma, i, t)?;
    }
    let mut out: Vec<Adsorbed> = Vec::with_capacity(taps_px.len());
    for (i, &t) in taps_px.iter().enumerate() {
        out.push(adsorb(luma, i, t, negatives, cfg)?);
    }
    for j in 1..out.len() {
        for i in 0..j {
            if same_conductor(luma, &out[i], &out[j]) {
                return Err(PromptError::SameConductor {
                    first: i,
                    second: j,
                    a: out[i].centre_px,
                    b: out[j].centre_px,
                });
            }
        }
    }
    Ok(out)
}

fn check_inside(luma: &LumaImage, tap: usize, p: [f64; 2]) -> Result<(), PromptError> {
    if !(p[0].is_finite() && p[1].is_finite()) {
        return Err(PromptError::NotFinite {
            tap,
            u_px: p[0],
            v_px: p[1],
        });
    }
    let (w, h) = luma.dimensions();
    // Pixel-centre convention: pixel 0 covers -0.5..0.5.
    if p[0] < -0.5 || p[1] < -0.5 || p[0] > w as f64 - 0.5 || p[1] > h as f64 - 0.5 {
        return Err(PromptError::OutsideImage {
            tap,
            u_px: p[0],
            v_px: p[1],
            width: w,
            height: h,
        });
    }
    Ok(())
}

/// The chosen foreground pixel: window index and polarity.
#[derive(Debug, Clone, Copy)]
struct Pick {
    k: usize,
    pol: usize,
}

/// Foreground, negative-tap removal, components, length filter, nearest pixel within `radius`.
fn pick(
    m: &LineMeasure,
    tap: [f64; 2],
    negatives: &[[f64; 2]],
    radius: f64,
    cfg: &AdsorbConfig,
) -> Option<Pick> {
    let (w, h) = (m.size[0] as usize, m.size[1] as usize);
    let n = w * h;
    let mut best: Option<(f64, Pick)> = None;
    for pol in 0..2 {
        let mut fg = vec![false; n];
        for (k, f) in fg.iter_mut().enumerate() {
            *f = m.snr[pol][k] >= cfg.foreground_snr;
        }
        for neg in negatives {
            remove_negative(m, pol, &mut fg, *neg, cfg);
        }
        // 8-connected components (a small window: a plain flood fill is enough).
        let mut label = vec![u32::MAX; n];
        let mut next = 0u32;
        let mut stack = Vec::new();
        for start in 0..n {
            if !fg[start] || label[start] != u32::MAX {
                continue;
            }
            let mut members = Vec::new();
            label[start] = next;
            stack.push(start);
            while let Some(k) = stack.pop() {
                members.push(k);
                let (x, y) = ((k % w) as i64, (k / w) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                            continue;
                        }
                        let kk = (yy as usize) * w + xx as usize;
                        if fg[kk] && label[kk] == u32::MAX {
                            label[kk] = next;
                            stack.push(kk);
                        }
                    }
                }
            }
            next += 1;
            if principal_extent(m, &members) < cfg.min_length_px {
                continue;
            }
            for &k in &members {
                let p = m.pixel(k);
                let d = (p[0] as f64 - tap[0]).hypot(p[1] as f64 - tap[1]);
                // Ties (equidistant pixels) go to the stronger line.
                let key = d - 1e-3 * m.snr[pol][k] as f64;
                if d <= radius && best.is_none_or(|b| key < b.0) {
                    best = Some((key, Pick { k, pol }));
                }
            }
        }
    }
    best.map(|b| b.1)
}

/// Length of a component along its principal axis, px.
fn principal_extent(m: &LineMeasure, members: &[usize]) -> f64 {
    if members.len() < 2 {
        return members.len() as f64;
    }
    let pts: Vec<[f64; 2]> = members
        .iter()
        .map(|&k| {
            let p = m.pixel(k);
            [p[0] as f64, p[1] as f64]
        })
        .collect();
    let (dir, mean) = pca(&pts, None);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        let s = (p[0] - mean[0]) * dir[0] + (p[1] - mean[1]) * dir[1];
        lo = lo.min(s);
        hi = hi.max(s);
    }
    hi - lo + 1.0
}

/// Principal direction (unit, `du >= 0`) and mean of weighted points.
fn pca(pts: &[[f64; 2]], weights: Option<&[f64]>) -> ([f64; 2], [f64; 2]) {
    let mut sw = 0.0;
    let (mut mu, mut mv) = (0.0, 0.0);
    for (i, p) in pts.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        sw += w;
        mu += w * p[0];
        mv += w * p[1];
    }
    if sw <= 0.0 {
        return ([1.0, 0.0], [0.0, 0.0]);
    }
    mu /= sw;
    mv /= sw;
    let (mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0);
    for (i, p) in pts.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        let (a, b) = (p[0] - mu, p[1] - mv);
        suu += w * a * a;
        svv += w * b * b;
        suv += w * a * b;
    }
    let theta = 0.5 * (2.0 * suv).atan2(suu - svv);
    let mut d = [theta.cos(), theta.sin()];
    if d[0] < 0.0 {
        d = [-d[0], -d[1]];
    }
    (d, [mu, mv])
}

/// Removes from `fg` the straight structure marked by a negative tap: the foreground pixels in
/// a strip along the local direction at the nearest foreground pixel to the tap, whose own
/// direction agrees with it.
fn remove_negative(
    m: &LineMeasure,
    pol: usize,
    fg: &mut [bool],
    neg: [f64; 2],
    cfg: &AdsorbConfig,
) {
    let mut nearest: Option<(f64, usize)> = None;
    for (k, &f) in fg.iter().enumerate() {
        if !f {
            continue;
        }
        let p = m.pixel(k);
        let d = (p[0] as f64 - neg[0]).hypot(p[1] as f64 - neg[1]);
        if d <= 2.0 * cfg.tangent_radius_px && nearest.is_none_or(|b| d < b.0) {
            nearest = Some((d, k));
        }
    }
    let Some((_, k0)) = nearest else {
        return;
    };
    let p0 = m.pixel(k0);
    let a0 = m.angle[pol][k0] as f64;
    let (t, nrm) = ([a0.cos(), a0.sin()], [-a0.sin(), a0.cos()]);
    let max_angle = cfg.negative_angle_deg.to_radians();
    for (k, f) in fg.iter_mut().enumerate() {
        if !*f {
            continue;
        }
        let p = m.pixel(k);
        let (du, dv) = ((p[0] - p0[0]) as f64, (p[1] - p0[1]) as f64);
        let across = (du * nrm[0] + dv * nrm[1]).abs();
        let _along = du * t[0] + dv * t[1];
        let mut da = (m.angle[pol][k] as f64 - a0).abs();
        if da > std::f64::consts::FRAC_PI_2 {
            da = std::f64::consts::PI - da;
        }
        if across <= cfg.negative_halfwidth_px && da <= max_angle {
            *f = false;
        }
    }
}

/// Tangent by PCA around P_init, then the half-maximum cross-section along the normal.
fn refine(m: &LineMeasure, tap: usize, tap_px: [f64; 2], p: Pick, cfg: &AdsorbConfig) -> Adsorbed {
    let pi = m.pixel(p.k);
    let init = [pi[0] as f64, pi[1] as f64];
    let r = cfg.tangent_radius_px;
    let mut pts = Vec::new();
    let mut ws = Vec::new();
    let thr = cfg.foreground_snr;
    let ri = r.ceil() as i64;
    for dv in -ri..=ri {
        for du in -ri..=ri {
            if ((du * du + dv * dv) as f64) > r * r {
                continue;
            }
            if let Some(k) = m.index(pi[0] + du, pi[1] + dv) {
                let s = m.snr[p.pol][k];
                if s >= thr {
                    pts.push([(pi[0] + du) as f64, (pi[1] + dv) as f64]);
                    ws.push(s as f64);
                }
            }
        }
    }
    let tangent = if pts.len() >= 3 {
        pca(&pts, Some(&ws)).0
    } else {
        let a = m.angle[p.pol][p.k] as f64;
        let d = [a.cos(), a.sin()];
        if d[0] < 0.0 {
            [-d[0], -d[1]]
        } else {
            d
        }
    };
    let normal = [-tangent[1], tangent[0]];
    // Peak of the line strength along the normal near P_init, then half-max crossings.
    let step = 0.125;
    let reach = 3.0 + 3.0 * m.scale[p.pol][p.k] as f64;
    let n_steps = (reach / step) as i64;
    let at = |s: f64| m.snr_at(p.pol, init[0] + s * normal[0], init[1] + s * normal[1]);
    let mut s_peak = 0.0;
    let mut peak = at(0.0);
    for i in -n_steps / 2..=n_steps / 2 {
        let s = i as f64 * step;
        let val = at(s);
        if val > peak {
            peak = val;
            s_peak = s;
        }
    }
    let half = 0.5 * peak;
    let crossing = |dir: f64| -> f64 {
        let mut prev = peak;
        let mut s = s_peak;
        for _ in 0..n_steps {
            let next = s + dir * step;
            let val = at(next);
            if val < half {
                // Linear interpolation between the two samples around the half level.
                let f = if prev > val {
                    (prev - half) / (prev - val)
                } else {
                    0.5
                };
                return s + dir * step * f;
            }
            prev = val;
            s = next;
        }
        s
    };
    let (s_lo, s_hi) = (crossing(-1.0), crossing(1.0));
    let s_mid = 0.5 * (s_lo + s_hi);
    let centre = [init[0] + s_mid * normal[0], init[1] + s_mid * normal[1]];
    Adsorbed {
        tap,
        tap_px,
        init_px: init,
        centre_px: centre,
        tangent,
        polarity: if p.pol == 0 {
            Polarity::Dark
        } else {
            Polarity::Bright
        },
        width_px: s_hi - s_lo,
        snr: peak,
        moved_px: (centre[0] - tap_px[0]).hypot(centre[1] - tap_px[1]),
    }
}

/// Whether two adsorbed taps lie on the same conductor: nearly the same point and direction,
/// or the line followed from one reaches the other's column within a few pixels of it with a
/// similar direction.
pub fn same_conductor(luma: &LumaImage, a: &Adsorbed, b: &Adsorbed) -> bool {
    let angle = |x: &Adsorbed, y: &Adsorbed| {
        (x.tangent[0] * y.tangent[1] - x.tangent[1] * y.tangent[0])
            .abs()
            .asin()
            .to_degrees()
    };
    let d = (a.centre_px[0] - b.centre_px[0]).hypot(a.centre_px[1] - b.centre_px[1]);
    let tol = 3.0f64.max(a.width_px.max(b.width_px));
    if d <= tol {
        // Two conductors crossing meet at a point too; only a similar direction makes them one.
        return angle(a, b) < 10.0;
    }
    let cfg = TraceConfig::default();
    let reaches = |x: &Adsorbed, y: &Adsorbed| -> bool {
        if x.tangent[0] < 0.3 {
            // A steep line: the column follower does not apply; fall back to the straight
            // line through x along its tangent.
            let (du, dv) = (
                y.centre_px[0] - x.centre_px[0],
                y.centre_px[1] - x.centre_px[1],
            );
            let off = (du * -x.tangent[1] + dv * x.tangent[0]).abs();
            return off <= tol && angle(x, y) < 10.0;
        }
        let Some(look): Option<LineLook> = look_at(luma, x.centre_px, x.slope(), &cfg) else {
            return false;
        };
        let dir = if y.centre_px[0] >= x.centre_px[0] {
            1
        } else {
            -1
        };
        let target = y.centre_px[0].round() as i64;
        let follower = Follower {
            luma,
            look: &look,
            exclude: &[],
            cfg: &cfg,
        };
        let pts = follower.follow(x.centre_px, x.slope(), dir, Some(target));
        match pts.last() {
            Some(p) if (p[0] - target as f64).abs() < 0.5 => {
                (p[1] - y.centre_px[1]).abs() <= tol && angle(x, y) < 15.0
            }
            _ => false,
        }
    };
    reaches(a, b) || reaches(b, a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use synth::{blob, draw_scene, Line};

    fn cfg() -> AdsorbConfig {
        AdsorbConfig::default()
    }

    #[test]
    fn taps_up_to_20_px_off_land_on_the_centre() {
        let mut cond = Line::straight(0.1, 80.0, 1.0);
        cond.poly[2] = 1e-4;
        let img = draw_scene(320, 200, &[cond], 0.015, 0.75, 5);
        for (du, dv) in [
            (0.0, 0.0),
            (0.0, 12.0),
            (5.0, -20.0),
            (-3.0, 15.5),
            (0.0, -8.0),
        ] {
            let u = 160.0 + du;
            let tap = [u, cond.v_at(u) + dv];
            let a = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
            let err = (a.centre_px[1] - cond.v_at(a.centre_px[0])).abs();
            assert!(
                err < 0.3,
                "tap {tap:?}: centre {:?} is {err} px off",
                a.centre_px
            );
            assert!((a.slope() - cond.slope_at(a.centre_px[0])).abs() < 0.05);
            assert_eq!(a.polarity, Polarity::Dark);
        }
    }

    #[test]
    fn a_bright_line_at_night_is_found() {
        let mut cond = Line::straight(-0.05, 60.0, 2.0);
        cond.contrast = -0.8; // brighter than the dark sky
        let img = draw_scene(200, 120, &[cond], 0.02, 0.15, 6);
        let a = adsorb(&img, 0, [100.0, 70.0], &[], &cfg()).unwrap();
        assert_eq!(a.polarity, Polarity::Bright);
        assert!((a.centre_px[1] - cond.v_at(a.centre_px[0])).abs() < 0.4);
    }

    #[test]
    fn snow_flakes_are_not_conductors() {
        let cond = Line::straight(0.0, 100.0, 1.0);
        let mut img = draw_scene(200, 200, &[cond], 0.01, 0.7, 7);
        // Flakes between the tap and the conductor, nearer to the tap.
        for (u, v) in [(100.0, 82.0), (85.0, 90.0), (113.0, 72.0), (96.0, 68.0)] {
            blob(&mut img, [u, v], 1.5, 0.25);
            blob(&mut img, [u + 20.0, v - 4.0], 1.0, -0.3);
        }
        let a = adsorb(&img, 0, [100.0, 78.0], &[], &cfg()).unwrap();
        assert!((a.centre_px[1] - 100.0).abs() < 0.5, "{:?}", a.centre_px);
    }

    #[test]
    fn a_negative_tap_corrects_a_branch_pick_in_one_round() {
        let cond = Line::straight(0.0, 100.0, 1.0);
        let mut branch = Line::straight(1.2, 70.0 - 1.2 * 100.0, 1.5);
        branch.u_range = [90.0, 130.0];
        let img = draw_scene(240, 200, &[cond, branch], 0.01, 0.7, 8);
        let tap = [103.0, 85.0];
        let wrong = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
        assert!((wrong.centre_px[1] - branch.v_at(wrong.centre_px[0])).abs() < 1.0);
        let right = adsorb(&img, 0, tap, &[wrong.centre_px], &cfg()).unwrap();
        assert!(
            (right.centre_px[1] - 100.0).abs() < 0.5,
            "{:?}",
            right.centre_px
        );
    }

    #[test]
    fn far_taps_say_where_the_conductor_is() {
        let cond = Line::straight(0.0, 150.0, 1.0);
        let img = draw_scene(200, 200, &[cond], 0.01, 0.7, 9);
        let err = adsorb(&img, 3, [100.0, 60.0], &[], &cfg()).unwrap_err();
        match &err {
            PromptError::NoConductor {
                tap: 3,
                nearest: Some((p, d)),
                ..
            } => {
                assert!((p[1] - 150.0).abs() < 1.0 && (*d - 90.0).abs() < 2.0);
            }
            e => panic!("unexpected {e:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("no conductor within 40 px") && msg.contains("90 px away"),
            "{msg}"
        );
        let blank = draw_scene(100, 100, &[], 0.01, 0.7, 10);
        let msg = adsorb(&blank, 0, [50.0, 50.0], &[], &cfg())
            .unwrap_err()
            .to_string();
        assert!(msg.contains("nothing line-like"), "{msg}");
    }

    #[test]
    fn session_checks_outside_and_duplicate_taps() {
        let c1 = Line::straight(0.02, 60.0, 1.0);
        let c2 = Line::straight(-0.02, 140.0, 1.0);
        let img = draw_scene(400, 200, &[c1, c2], 0.01, 0.7, 11);
        let ok = adsorb_all(&img, &[[100.0, 65.0], [300.0, 130.0]], &[], &cfg()).unwrap();
        assert_eq!(ok.len(), 2);
        let out = adsorb_all(&img, &[[100.0, 65.0], [400.0, 10.0]], &[], &cfg()).unwrap_err();
        assert!(
            matches!(out, PromptError::OutsideImage { tap: 1, .. }),
            "{out}"
        );
        assert!(out.to_string().contains("outside the 400x200 image"));
        let nan = adsorb_all(&img, &[[f64::NAN, 65.0]], &[], &cfg()).unwrap_err();
        assert!(matches!(nan, PromptError::NotFinite { tap: 0, .. }));
        let dup = adsorb_all(&img, &[[50.0, 63.0], [350.0, 70.0]], &[], &cfg()).unwrap_err();
        assert!(
            matches!(
                dup,
                PromptError::SameConductor {
                    first: 0,
                    second: 1,
                    ..
                }
            ),
            "{dup}"
        );
    }

    #[test]
    fn crossing_conductors_tapped_near_the_crossing_are_two() {
        let c1 = Line::straight(0.3, 40.0, 1.0);
        let c2 = Line::straight(-0.3, 160.0, 1.0);
        // They cross at u = 200, v = 100.
        let img = draw_scene(400, 200, &[c1, c2], 0.01, 0.7, 12);
        let taps = [[180.0, c1.v_at(180.0) - 3.0], [220.0, c2.v_at(220.0) - 3.0]];
        let a = adsorb_all(&img, &taps, &[], &cfg()).unwrap();
        assert!((a[0].slope() - 0.3).abs() < 0.05 && (a[1].slope() + 0.3).abs() < 0.05);
    }
}
