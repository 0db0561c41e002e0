//! Stage 1: an operator's tap becomes a sub-pixel conductor prompt by line-centre adsorption
//! (paper §3.3).
//!
//! A finger on a tablet lands within a few to twenty pixels of a conductor that is itself one
//! or two pixels wide. [`adsorb`] moves the tap onto the conductor's centre line:
//!
//! 1. **foreground** in a circle of radius R = 40 px around the tap: an oriented, multi-width
//!    line measure ([`ridge::LineMeasure`]: a bar detector averaged along digital lines of
//!    every slope up to 1, as signal-to-noise against the frame's robustly estimated pixel
//!    noise) above a threshold, split into 8-connected components; components shorter than a
//!    minimum length (snow flakes, noise) are dropped. Dark conductors are looked for first,
//!    bright ones only when none is near; a faint line (night) gets a second look with a
//!    three times longer segment. Negative taps remove the straight structure they mark (a
//!    strip along its direction, not the whole component, so a branch touching the
//!    conductor can be refused without losing the conductor);
//! 2. **P_init**: the foreground pixel nearest to the tap among those on a crest of the
//!    measure (the line's centre, not the edge of its response);
//! 3. **tangent** by principal component analysis of the crest pixels around P_init
//!    (weighted by line strength, keeping those of a similar direction, so a crossing line
//!    does not join in), and the normal perpendicular to it;
//! 4. **P_center**: the luma profile along the normal (the median over 41 px along the
//!    tangent, so snow flakes do not move it) is walked both ways from its peak to each
//!    side's background; the midpoint of the half-maximum crossings (interpolated, so
//!    sub-pixel) is the centre. For a symmetric cross-section this is the centre line
//!    exactly. A pick wider than 11 px, or with edges softer than the optics allow (a cloud
//!    band), is set aside and the next nearest taken.
//!
//! [`adsorb_all`] does this for every tap of a session and refuses taps outside the image and
//! two taps on one conductor ([`same_conductor`], which follows the line from one adsorbed
//! point to the other with [`trace`]). A tap with no conductor within R is an error naming the
//! nearest line-like structure, if any, and how far it is.
//!
//! The crate also holds the thin-line primitives the tracker builds on ([`ridge`], [`trace`])
//! and small synthetic scenes for tests ([`synth`]). A tap on one sub-conductor of a bundle
//! (500 kV lines) is moved to the bundle's centre ([`bundle`]).

pub mod bundle;
pub mod ridge;
pub mod synth;
pub mod trace;

use gallop_capture::LumaImage;
use ridge::{LineMeasure, MeasureConfig, Polarity};
use trace::{look_at, Follower, LineLook, TraceConfig};

/// Settings of line-centre adsorption; [`Default`] gives the paper's R = 40 px.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AdsorbConfig {
    /// Search radius around the tap, px (paper: 40).
    pub radius_px: f64,
    /// The oriented line measure (widths, slopes, averaging length).
    pub measure: MeasureConfig,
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
    /// Picks whose cross-section (full width at half maximum) is wider than this are not
    /// conductors (a dark cloud band, a trunk), px.
    pub max_width_px: f64,
    /// Picks whose cross-section edges are softer than this are not conductors (cloud
    /// bands): a conductor's edges are as sharp as the optics, about a pixel, px.
    pub max_edge_px: f64,
}

impl Default for AdsorbConfig {
    fn default() -> Self {
        AdsorbConfig {
            radius_px: 40.0,
            measure: MeasureConfig::default(),
            foreground_snr: 5.0,
            min_length_px: 20.0,
            negative_halfwidth_px: 4.0,
            negative_angle_deg: 25.0,
            tangent_radius_px: 12.0,
            hint_radius_px: 160.0,
            max_width_px: 11.0,
            max_edge_px: 2.5,
        }
    }
}

/// A tap moved onto a conductor's centre.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Adsorbed {
    /// Index of the tap in the session (click order).
    pub tap: usize,
    /// Where the operator tapped, `[u_px, v_px]`.
    pub tap_px: [f64; 2],
    /// The nearest foreground pixel (P_init).
    pub init_px: [f64; 2],
    /// The sub-pixel centre of the conductor's cross-section (P_center): the prompt. For a
    /// bundle, the centre of the bundle.
    pub centre_px: [f64; 2],
    /// A point on the line itself: `centre_px`, or for a bundle the centre of the
    /// sub-conductor the tap landed on (where a line follower can start).
    pub line_px: [f64; 2],
    /// Rows of the sub-conductors relative to `centre_px` along the column (`[0.0]` for a
    /// single conductor).
    pub sub_offsets: Vec<f64>,
    /// Unit tangent of the conductor at the centre, `[du, dv]` with `du >= 0`.
    pub tangent: [f64; 2],
    /// Dark or bright conductor.
    pub polarity: Polarity,
    /// Full width at half maximum of the cross-section's luma profile, px (the optics' blur
    /// included).
    pub width_px: f64,
    /// Width of the cross-section's edges (a quarter to three quarters of the way up), px:
    /// about a pixel for a conductor, whatever its width.
    pub edge_px: f64,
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
        let m = &self.measure;
        if m.widths_px.is_empty() || m.widths_px.iter().any(|w| !(*w > 0.0 && *w <= 24.0)) {
            return bad(format!(
                "measure.widths_px = {:?} (need at least one, each in (0, 24])",
                m.widths_px
            ));
        }
        if !(m.max_slope.is_finite() && (0.0..=4.0).contains(&m.max_slope)) {
            return bad(format!(
                "measure.max_slope = {} (must be 0..=4)",
                m.max_slope
            ));
        }
        if !(1..=100).contains(&m.half_length) {
            return bad(format!(
                "measure.half_length = {} (must be 1..=100)",
                m.half_length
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
    // A margin beyond R so that the cross-section of a line at the edge of the circle is whole.
    let half = (cfg.radius_px + 8.0).ceil() as u32;
    if let Some(a) = find(
        luma,
        tap,
        tap_px,
        negatives,
        half,
        cfg.radius_px,
        &cfg.measure,
        cfg,
    ) {
        return Ok(a);
    }
    // Nothing within R: look further (coarser, it is only a hint) to say where to tap.
    let coarse = MeasureConfig {
        widths_px: vec![1.0, 3.5, 9.0],
        half_length: cfg.measure.half_length.min(12),
        ..cfg.measure.clone()
    };
    let hint_half = cfg.hint_radius_px.ceil() as u32;
    let nearest = find(
        luma,
        tap,
        tap_px,
        negatives,
        hint_half,
        cfg.hint_radius_px,
        &coarse,
        cfg,
    )
    .map(|a| (a.centre_px, a.moved_px));
    Err(PromptError::NoConductor {
        tap,
        u_px: tap_px[0],
        v_px: tap_px[1],
        radius_px: cfg.radius_px,
        nearest,
    })
}

/// How much longer the segment of the faint-line retry is.
const FAINT_LENGTH_FACTOR: u32 = 3;

/// The adsorbed tap, dark conductors first: overhead conductors against the sky are darker
/// than it in almost every scene (day, snow, fog, night sky glow), while wispy clouds and lit
/// snow make bright streaks that look like lines; a bright conductor is only looked for when
/// no dark one is within reach. A pick wider than `max_width_px` or with edges softer than
/// `max_edge_px` (a dark cloud band, a trunk) is set aside like a negative tap and the next
/// nearest is taken.
#[allow(clippy::too_many_arguments)]
fn find(
    luma: &LumaImage,
    tap: usize,
    tap_px: [f64; 2],
    negatives: &[[f64; 2]],
    half: u32,
    radius: f64,
    measure: &MeasureConfig,
    cfg: &AdsorbConfig,
) -> Option<Adsorbed> {
    // A faint line (night, fog) needs a longer segment to stand out of the noise; it is
    // tried only when the usual one finds nothing, since it also sees more of the clutter.
    let long = MeasureConfig {
        half_length: measure.half_length * FAINT_LENGTH_FACTOR,
        ..measure.clone()
    };
    // And where snow hides the line here and there, a shorter segment sees the clear bits.
    let short = MeasureConfig {
        half_length: (measure.half_length * 3 / 5).max(4),
        ..measure.clone()
    };
    for (pol, polarity) in [(0usize, Polarity::Dark), (1usize, Polarity::Bright)] {
        for mc in [measure, &long, &short] {
            let m = LineMeasure::compute_for(luma, tap_px, half, mc, &[polarity]);
            // The structures the negative taps mark, as lines (centre and tangent).
            let mut excluded: Vec<Excluded> = negatives
                .iter()
                .filter_map(|&n| {
                    let p = pick(&m, pol, n, &[], 2.0 * cfg.tangent_radius_px, cfg)?;
                    let a = refine(luma, &m, tap, n, p, cfg);
                    Some(Excluded {
                        centre: a.centre_px,
                        tangent: a.tangent,
                        half_width_px: cfg.negative_halfwidth_px,
                    })
                })
                .collect();
            // The first pick that looks like a conductor across but cannot be followed
            // along (a branch, a cloud's texture): taken only if nothing longer is near.
            let mut short: Option<Adsorbed> = None;
            for _ in 0..MAX_WIDE_REJECTIONS {
                let Some(p) = pick(&m, pol, tap_px, &excluded, radius, cfg) else {
                    break;
                };
                let a = refine(luma, &m, tap, tap_px, p, cfg);
                if a.width_px <= cfg.max_width_px && a.edge_px <= cfg.max_edge_px {
                    if followed_cols(luma, &a) >= MIN_FOLLOWED_COLS {
                        return Some(with_bundle(luma, a));
                    }
                    excluded.push(Excluded {
                        centre: a.centre_px,
                        tangent: a.tangent,
                        half_width_px: cfg.negative_halfwidth_px,
                    });
                    short.get_or_insert(a);
                    continue;
                }
                // A wide band: set aside all of its width.
                let band = m.width[pol][p.k] as f64;
                excluded.push(Excluded {
                    centre: a.centre_px,
                    tangent: a.tangent,
                    half_width_px: cfg.negative_halfwidth_px.max(0.5 * band + 3.0),
                });
            }
            if let Some(a) = short {
                return Some(with_bundle(luma, a));
            }
        }
    }
    None
}

/// A conductor crosses the frame: followed from a pick, it goes on for hundreds of columns,
/// where a tree branch, a cloud's texture or a streak of snow nearer to the tap ends within
/// a few dozen. A pick that cannot be followed this far is passed over for the next nearest.
const MIN_FOLLOWED_COLS: usize = 120;

/// ...and over those columns a conductor is one smooth curve: a parabola fits the followed
/// centres to a few tenths of a pixel (under a pixel through a tree crown in front of it),
/// where a follower hopping from branch to branch strays by several, px.
const MAX_FOLLOWED_RMS_PX: f64 = 1.5;

/// Columns the line through an adsorbed point can be followed over as one smooth curve
/// (both ways, gaps bridged as the tracker bridges them), counting up to a little past
/// `MIN_FOLLOWED_COLS`; 0 when the followed centres are not one smooth curve.
fn followed_cols(luma: &LumaImage, a: &Adsorbed) -> usize {
    if a.slope().abs() > 1.5 {
        // The column follower does not apply to a steep line; no conductor runs so steeply.
        return 0;
    }
    let cfg = TraceConfig::default();
    let Some(look) = look_at(luma, a.centre_px, a.slope(), a.polarity, &cfg) else {
        return 0;
    };
    let f = Follower {
        luma,
        look: &look,
        exclude: &[],
        cfg: &cfg,
    };
    let u0 = a.centre_px[0].round() as i64;
    let mut pts = vec![a.centre_px];
    for dir in [-1i64, 1] {
        let target = u0 + dir * MIN_FOLLOWED_COLS as i64;
        pts.extend(f.follow(a.centre_px, a.slope(), dir, Some(target)));
    }
    if quadratic_rms_px(&pts) > MAX_FOLLOWED_RMS_PX {
        // Not one smooth line: the follower hopped along the branches of a tree crown.
        return 0;
    }
    pts.len()
}

/// RMS residual of the least-squares parabola v(u) through `pts`, px.
fn quadratic_rms_px(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len() as f64;
    if pts.len() < 4 {
        return f64::INFINITY;
    }
    let mu = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    // Normal equations of v = c0 + c1 x + c2 x^2 (x = u - mean, scaled), solved by Cramer's
    // rule: a 3x3 system is not worth a linear-algebra dependency.
    let sc = pts.iter().map(|p| (p[0] - mu).abs()).fold(1.0, f64::max);
    let (mut s, mut t) = ([0.0f64; 5], [0.0f64; 3]);
    for p in pts {
        let x = (p[0] - mu) / sc;
        let mut xk = 1.0;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += xk;
            if k < 3 {
                t[k] += xk * p[1];
            }
            xk *= x;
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
        return f64::INFINITY;
    }
    let mut c = [0.0; 3];
    for (j, cj) in c.iter_mut().enumerate() {
        let mut mj = m;
        for (r, row) in mj.iter_mut().enumerate() {
            row[j] = t[r];
        }
        *cj = det(&mj) / d;
    }
    let ss: f64 = pts
        .iter()
        .map(|p| {
            let x = (p[0] - mu) / sc;
            (p[1] - (c[0] + c[1] * x + c[2] * x * x)).powi(2)
        })
        .sum();
    (ss / n).sqrt()
}

/// A structure set aside: the strip of `half_width_px` along `tangent` through `centre`.
#[derive(Debug, Clone, Copy)]
struct Excluded {
    centre: [f64; 2],
    tangent: [f64; 2],
    half_width_px: f64,
}

/// Moves an adsorbed sub-conductor to the centre of its bundle, if it is one.
fn with_bundle(luma: &LumaImage, mut a: Adsorbed) -> Adsorbed {
    let offsets = bundle::detect_bundle(luma, a.centre_px, a.slope(), a.polarity);
    if offsets.len() > 1 {
        let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
        a.line_px = a.centre_px;
        a.centre_px = [a.centre_px[0], a.centre_px[1] + mean];
        a.sub_offsets = offsets.iter().map(|o| o - mean).collect();
        a.moved_px = (a.centre_px[0] - a.tap_px[0]).hypot(a.centre_px[1] - a.tap_px[1]);
    }
    a
}

/// How many too-wide picks one tap may set aside before giving up.
const MAX_WIDE_REJECTIONS: usize = 6;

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
    pol: usize,
    tap: [f64; 2],
    excluded: &[Excluded],
    radius: f64,
    cfg: &AdsorbConfig,
) -> Option<Pick> {
    let (w, h) = (m.size[0] as usize, m.size[1] as usize);
    let n = w * h;
    let mut best: Option<(f64, Pick)> = None;
    {
        let mut fg = vec![false; n];
        for (k, f) in fg.iter_mut().enumerate() {
            *f = m.snr[pol][k] >= cfg.foreground_snr;
        }
        for e in excluded {
            remove_structure(m, pol, &mut fg, e, cfg);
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
                if !is_ridge(m, pol, k) {
                    continue;
                }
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

/// Whether window pixel `k` is on the crest of a line: its (uncapped) strength is not below
/// that of its two neighbours across the line. The foreground band of a line is several
/// pixels wide (the bar widths, the blur); its crest is one pixel, on the centre line, and
/// P_init is taken there so that the cross-section starts on the right line, not between it
/// and a neighbour. Lines run across the image (|slope| <= 1.5), so "across" is the column
/// for |slope| <= 1 and the row beyond.
fn is_ridge(m: &LineMeasure, pol: usize, k: usize) -> bool {
    let p = m.pixel(k);
    let s = m.strength[pol][k];
    let (du, dv) = if m.slope[pol][k].abs() <= 1.0 {
        (0, 1)
    } else {
        (1, 0)
    };
    let side = |sign: i64| {
        m.index(p[0] + sign * du, p[1] + sign * dv)
            .map_or(0.0, |j| m.strength[pol][j])
    };
    s >= side(-1) && s >= side(1)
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

/// Removes from `fg` the straight structure through `centre` along unit `tangent` (marked by
/// a negative tap, or set aside as too wide): the foreground pixels within a strip along it
/// whose own direction agrees with it, so a line crossing it (the conductor under a branch)
/// keeps its pixels.
fn remove_structure(
    m: &LineMeasure,
    pol: usize,
    fg: &mut [bool],
    e: &Excluded,
    cfg: &AdsorbConfig,
) {
    let (centre, tangent) = (e.centre, e.tangent);
    let nrm = [-tangent[1], tangent[0]];
    let a0 = tangent[1].atan2(tangent[0]);
    let max_angle = cfg.negative_angle_deg.to_radians();
    for (k, f) in fg.iter_mut().enumerate() {
        if !*f {
            continue;
        }
        let p = m.pixel(k);
        let (du, dv) = (p[0] as f64 - centre[0], p[1] as f64 - centre[1]);
        let across = (du * nrm[0] + dv * nrm[1]).abs();
        let mut da = ((m.slope[pol][k] as f64).atan() - a0).abs() % std::f64::consts::PI;
        if da > std::f64::consts::FRAC_PI_2 {
            da = std::f64::consts::PI - da;
        }
        let near = du.hypot(dv) <= 2.0;
        if near || (across <= e.half_width_px && da <= max_angle) {
            *f = false;
        }
    }
}

/// Tangent by PCA around P_init, then the half-maximum cross-section along the normal.
fn refine(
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
    let cs = cross_section(luma, origin, tangent, polarity, reach, m.pixel_noise, cfg).unwrap_or(
        CrossSection {
            centre: origin,
            width_px: f64::INFINITY,
            edge_px: f64::INFINITY,
        },
    );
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

/// The conductor's cross-section through `origin` along the normal of `tangent`: the luma
/// profile (the median along the tangent over the measure's segment length), its peak near
/// the origin, each side's background where the profile stops falling away from it; the
/// midpoint of the half-maximum crossings (linearly interpolated, so sub-pixel) is the
/// centre, their distance the width. A blurred conductor's profile is symmetric about its
/// centre line, so the midpoint is exact up to noise.
fn cross_section(
    luma: &LumaImage,
    origin: [f64; 2],
    tangent: [f64; 2],
    polarity: Polarity,
    reach: f64,
    pixel_noise: f32,
    cfg: &AdsorbConfig,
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
            let mid = along.len() / 2;
            along.select_nth_unstable_by(mid, f64::total_cmp);
            along[mid]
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
            if dj > d[lowest] + 2.0 * noise {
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

/// Fall per pixel, as a share of the steepest seen, below which an edge has ended.
const FLAT_EDGE: f64 = 0.25;

/// A measured cross-section.
#[derive(Debug, Clone, Copy)]
struct CrossSection {
    centre: [f64; 2],
    width_px: f64,
    edge_px: f64,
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
        let Some(look): Option<LineLook> = look_at(luma, x.centre_px, x.slope(), x.polarity, &cfg)
        else {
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
        assert!(
            (a.centre_px[1] - cond.v_at(a.centre_px[0])).abs() < 0.4,
            "{a:?} vs {}",
            cond.v_at(a.centre_px[0])
        );
    }

    #[test]
    fn a_tap_on_a_bundle_lands_on_its_centre() {
        // Four sub-conductors 5 px apart: the prompt is the bundle's centre.
        let ls = [0.0, 5.0, 10.0, 15.0].map(|o| Line::straight(0.04, 80.0 + o, 0.9));
        let img = draw_scene(320, 200, &ls, 0.01, 0.7, 13);
        let a = adsorb(&img, 0, [160.0, ls[3].v_at(160.0) + 9.0], &[], &cfg()).unwrap();
        let centre = ls[0].v_at(a.centre_px[0]) + 7.5;
        assert!((a.centre_px[1] - centre).abs() < 0.5, "{a:?}");
        assert_eq!(a.sub_offsets.len(), 4);
        assert!((a.line_px[1] - ls[3].v_at(a.line_px[0])).abs() < 0.5);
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
    fn a_short_branch_is_passed_over_and_a_negative_tap_corrects_a_wire_pick() {
        // A branch nearer to the tap than the conductor ends within a few dozen columns: the
        // conductor, which crosses the frame, is taken.
        let cond = Line::straight(0.0, 100.0, 1.0);
        let mut branch = Line::straight(1.2, 70.0 - 1.2 * 100.0, 2.0);
        branch.u_range = [75.0, 130.0];
        let img = draw_scene(240, 200, &[cond, branch], 0.01, 0.7, 8);
        let tap = [103.0, 85.0];
        let a = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
        assert!((a.centre_px[1] - 100.0).abs() < 0.5, "{a:?}");
        // A stay wire across the frame, through the tap, is a line like the conductor: it is
        // taken, and one negative tap on it gives the conductor.
        let wire = Line::straight(0.5, 85.0 - 0.5 * 103.0, 1.0);
        let img = draw_scene(240, 200, &[cond, wire], 0.01, 0.7, 8);
        let wrong = adsorb(&img, 0, tap, &[], &cfg()).unwrap();
        assert!(
            (wrong.centre_px[1] - wire.v_at(wrong.centre_px[0])).abs() < 1.0,
            "{wrong:?}"
        );
        let right = adsorb(&img, 0, tap, &[wrong.centre_px], &cfg()).unwrap();
        assert!(
            (right.centre_px[1] - 100.0).abs() < 0.5,
            "{wrong:?} then {right:?}"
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
                assert!((p[1] - 150.0).abs() < 1.0 && (*d - 90.0).abs() < 3.0);
            }
            e => panic!("unexpected {e:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("no conductor within 40 px") && msg.contains("px away"),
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
