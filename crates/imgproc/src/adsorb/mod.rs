//! Line-centre adsorption (paper §3.3): a point near a thin line moves onto its centre.
//!
//! A finger on a tablet lands within a few to twenty pixels of a conductor that is itself one
//! or two pixels wide. [`adsorb`] moves the tap onto the conductor's centre line:
//!
//! 1. **foreground** in a circle of radius R = 40 px around the tap: an oriented, multi-width
//!    line measure ([`crate::ridge::LineMeasure`]: a bar detector averaged along digital lines of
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
//! 5. **wide conductors** (close range, telephoto: 8-36 px): inside a wire wider than the
//!    widest thin bar both flanks of the bar are dark and it sees no line, so a second pass
//!    with 14-28 px bars looks for them (both polarities, the nearer wins), and for any pick
//!    wider than 8 px the tangent comes from two cross-sections along it (the PCA of a wide
//!    bar's plateau says little about direction). The tap's conductor is the thin or the
//!    wide pick whose *body* is nearer to the tap, so a tap on a 30 px wire stays on it
//!    whatever thin fitting hangs beside the finger; a thin line touching a wide one along
//!    its edge is that edge (or its ghost) and gives way to it.
//!
//! Stage 1 (`gallop-prompt`) runs this for each operator tap; the line tracker runs it when a
//! prompt it is handed does not lie on a line.

mod pick;
mod section;
#[cfg(test)]
mod tests;

use crate::ridge::{LineMeasure, MeasureConfig, Polarity};
use crate::trace::{look_at, look_with_width, Follower, LineLook, TraceConfig};
use crate::{bundle, LumaImage};
use pick::pick;
use section::refine;

/// The 97 x 97 px region around `p`, clipped to the frame: where the pixel noise is taken.
fn around(luma: &LumaImage, p: [f64; 2]) -> [i64; 4] {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let (u, v) = (p[0].round() as i64, p[1].round() as i64);
    [
        (u - 48).max(0),
        (v - 48).max(0),
        (u + 48).min(w - 1),
        (v + 48).min(h - 1),
    ]
}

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
    /// The wide pass's line measure: bars for conductors wider than `max_width_px` (close
    /// range, telephoto), inside which the thin bars see no line.
    pub wide_measure: MeasureConfig,
    /// The widest conductor the wide pass takes, px (a 30 px wire and its blur).
    pub max_wide_width_px: f64,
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
            wide_measure: MeasureConfig {
                widths_px: vec![14.0, 20.0, 28.0],
                ..MeasureConfig::default()
            },
            max_wide_width_px: 36.0,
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

/// Why one tap could not be adsorbed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdsorbError {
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
        hint(nearest, *radius_px)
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
    /// A setting is invalid.
    #[error("invalid adsorption settings: {0}")]
    Config(crate::InvalidSetting),
}

fn hint(nearest: &Option<([f64; 2], f64)>, radius_px: f64) -> String {
    match nearest {
        // The coarse look for a hint accepts what the full line measure did not (a wide or
        // faint structure); saying it lies "further out" would contradict the radius.
        Some((p, d)) if *d <= radius_px => format!(
            "; a line-like structure at ({:.1}, {:.1}), {:.0} px away, is too faint, short or wide to be taken for a conductor at full resolution: tap exactly on the conductor where it is clearest, away from fittings and clutter",
            p[0], p[1], d
        ),
        Some((p, d)) => format!(
            "; the nearest line-like structure is at ({:.1}, {:.1}), {:.0} px away: tap closer to the conductor",
            p[0], p[1], d
        ),
        None => "; nothing line-like was found nearby either: check the frame (is a conductor visible?)".into(),
    }
}

impl AdsorbConfig {
    /// Checks the settings, naming the field at fault.
    pub fn validate(&self) -> Result<(), AdsorbError> {
        let bad = |m: crate::InvalidSetting| Err(AdsorbError::Config(m));
        if !(self.radius_px.is_finite() && self.radius_px >= 3.0 && self.radius_px <= 400.0) {
            return bad(crate::InvalidSetting::new(
                "radius_px",
                self.radius_px,
                "must be 3..=400",
            ));
        }
        let max_w = crate::ridge::MAX_BAR_WIDTH_PX;
        for (name, m) in [
            ("measure.widths_px", &self.measure),
            ("wide_measure.widths_px", &self.wide_measure),
        ] {
            if m.widths_px.is_empty() || m.widths_px.iter().any(|w| !(*w > 0.0 && *w <= max_w)) {
                return bad(crate::InvalidSetting::new(
                    name,
                    format!("{:?}", m.widths_px),
                    "need at least one, each in (0, 40]",
                ));
            }
        }
        if !(self.max_wide_width_px.is_finite()
            && self.max_wide_width_px >= self.max_width_px
            && self.max_wide_width_px <= 2.0 * max_w)
        {
            return bad(crate::InvalidSetting::new(
                "max_wide_width_px",
                self.max_wide_width_px,
                "must be at least max_width_px and at most 80",
            ));
        }
        let m = &self.measure;
        if !(m.max_slope.is_finite() && (0.0..=4.0).contains(&m.max_slope)) {
            return bad(crate::InvalidSetting::new(
                "measure.max_slope",
                m.max_slope,
                "must be 0..=4",
            ));
        }
        if !(1..=100).contains(&m.half_length) {
            return bad(crate::InvalidSetting::new(
                "measure.half_length",
                m.half_length,
                "must be 1..=100",
            ));
        }
        if !(self.foreground_snr.is_finite() && self.foreground_snr > 0.0) {
            return bad(crate::InvalidSetting::new(
                "foreground_snr",
                self.foreground_snr,
                "must be > 0",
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
) -> Result<Adsorbed, AdsorbError> {
    cfg.validate()?;
    check_inside(luma, tap, tap_px)?;
    // A margin beyond R so that the cross-section of a line at the edge of the circle is whole.
    let half = (cfg.radius_px + 8.0).ceil() as u32;
    let pass = |measure, p| {
        find(
            luma,
            tap,
            tap_px,
            negatives,
            half,
            cfg.radius_px,
            measure,
            cfg,
            p,
        )
    };
    let thin = pass(&cfg.measure, Pass::Thin);
    let wide = pass(&cfg.wide_measure, Pass::Wide);
    // Against a thin dark pick (dark first, see `find`), a wide bright one must be clearly
    // wider than the thin pass takes: a band of sky 11 px wide between a conductor and a
    // cloud is not a wire.
    let wide = wide.filter(|w| {
        thin.as_ref().is_none_or(|t| {
            t.polarity == w.polarity
                || w.polarity == Polarity::Dark
                || w.width_px > cfg.max_width_px + OPPOSITE_MARGIN_PX
        })
    });
    // A thin pick of the other polarity touching the wide one may be the band of sky beside
    // it (lifted by the detrending): kept only if its cross-section falls on both sides.
    let thin = thin.filter(|t| {
        wide.as_ref()
            .is_none_or(|w| w.polarity == t.polarity || !touching(w, t))
            || section::two_sided(
                luma,
                t,
                crate::ridge::pixel_noise(luma, around(luma, t.centre_px)),
                cfg,
            )
    });
    if let Some(a) = nearer_structure(thin, wide) {
        return Ok(a);
    }
    // Nothing within R: look further (coarser, it is only a hint) to say where to tap.
    let coarse = MeasureConfig {
        widths_px: vec![1.0, 3.5, 9.0, 20.0],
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
        Pass::Hint,
    )
    .map(|a| (a.centre_px, a.moved_px));
    Err(AdsorbError::NoConductor {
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
    pass: Pass,
) -> Option<Adsorbed> {
    let (min_width, max_width) = match pass {
        Pass::Thin => (0.0, cfg.max_width_px),
        // Overlapping the thin pass's widths: a 10 px wire measures 10-12 px across.
        Pass::Wide => (WIDE_MIN_WIDTH_PX, cfg.max_wide_width_px),
        Pass::Hint => (0.0, cfg.max_wide_width_px),
    };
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
    // A wide conductor stands out of any noise; the faint and snow retries are for thin ones.
    let variants = match pass {
        Pass::Wide => vec![measure],
        Pass::Thin | Pass::Hint => vec![measure, &long, &short],
    };
    let look = |pol: usize, polarity: Polarity| {
        variants.iter().find_map(|&mc| {
            let m = LineMeasure::compute_for(luma, tap_px, half, mc, &[polarity]);
            find_in(
                luma,
                &m,
                pol,
                tap,
                tap_px,
                negatives,
                radius,
                cfg,
                [min_width, max_width],
                if pass == Pass::Hint {
                    MAX_HINT_REJECTIONS
                } else {
                    MAX_WIDE_REJECTIONS
                },
            )
        })
    };
    match pass {
        // Dark first (see above) among thin lines.
        Pass::Thin | Pass::Hint => look(0, Polarity::Dark).or_else(|| look(1, Polarity::Bright)),
        // A wide structure of one polarity borders on a band of the other (the sky between
        // a lit wire and the image edge is a "dark band" to the bars): the nearer body wins.
        Pass::Wide => nearer_structure(look(0, Polarity::Dark), look(1, Polarity::Bright)),
    }
}

/// The adsorbed tap among the lines of polarity `pol` of measure `m` whose cross-section is
/// `widths` wide (exclusive, inclusive), px; see [`find`].
#[allow(clippy::too_many_arguments)]
fn find_in(
    luma: &LumaImage,
    m: &LineMeasure,
    pol: usize,
    tap: usize,
    tap_px: [f64; 2],
    negatives: &[[f64; 2]],
    radius: f64,
    cfg: &AdsorbConfig,
    [min_width, max_width]: [f64; 2],
    max_rejections: usize,
) -> Option<Adsorbed> {
    // The structures the negative taps mark, as lines (centre and tangent).
    let mut excluded: Vec<Excluded> = negatives
        .iter()
        .filter_map(|&n| {
            let p = pick(m, pol, n, &[], 2.0 * cfg.tangent_radius_px, cfg)?;
            let a = refine(luma, m, tap, n, p, cfg);
            Some(Excluded {
                centre: a.centre_px,
                tangent: a.tangent,
                half_width_px: cfg.negative_halfwidth_px,
            })
        })
        .collect();
    // The first pick that looks like a conductor across but cannot be followed along (a
    // branch, a cloud's texture): taken only if nothing longer is near.
    let mut short: Option<Adsorbed> = None;
    for _ in 0..max_rejections {
        let Some(p) = pick(m, pol, tap_px, &excluded, radius, cfg) else {
            break;
        };
        let a = refine(luma, m, tap, tap_px, p, cfg);
        if a.width_px <= max_width && a.width_px > min_width && a.edge_px <= cfg.max_edge_px {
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
        // A wide band (or, to the wide pass, a thin line): set aside all of its width.
        let band = m.width[pol][p.k] as f64;
        excluded.push(Excluded {
            centre: a.centre_px,
            tangent: a.tangent,
            half_width_px: cfg.negative_halfwidth_px.max(0.5 * band + 3.0),
        });
    }
    short.map(|a| with_bundle(luma, a))
}

/// How much wider than `max_width_px` a wide bright pick must be to win over a thin dark
/// pick, px.
const OPPOSITE_MARGIN_PX: f64 = 2.0;

/// The narrowest conductor the wide pass takes, px.
const WIDE_MIN_WIDTH_PX: f64 = 8.0;

/// Which structures a search looks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// Conductors up to `max_width_px` (the paper's 1-8 px).
    Thin,
    /// Conductors from `max_width_px` to `max_wide_width_px` (close range, telephoto).
    Wide,
    /// Anything line-like, for the hint of a refusal.
    Hint,
}

/// The tap's conductor among two picks (the thin and the wide pass's, or a wide pass's two
/// polarities): the one whose body (not its centre) is nearer to the tap. A tap on a 30 px
/// wire lies on it, whatever thin fitting (a damper's messenger, a dropper) hangs a few
/// pixels beside the finger; `first` keeps its pick unless the other is clearly nearer.
///
/// A narrower line of the same polarity touching a wider one along it (within a few pixels
/// of its edge) is not a conductor of its own but the wider one's edge: the wider one is
/// taken then. Of two touching lines of opposite polarity (a line and the band of sky beside
/// it, lifted by the detrending) the dark one is, as in [`find`].
fn nearer_structure(first: Option<Adsorbed>, other: Option<Adsorbed>) -> Option<Adsorbed> {
    let body = |a: &Adsorbed| (a.moved_px - 0.5 * a.width_px).max(0.0);
    match (first, other) {
        (Some(f), Some(o)) => {
            let (wide, thin) = if o.width_px > f.width_px {
                (&o, &f)
            } else {
                (&f, &o)
            };
            let touching = touching(wide, thin);
            let take_other = if touching && wide.polarity == thin.polarity {
                o.width_px > f.width_px
            } else if touching {
                // A band of one polarity beside a line of the other: dark first (see
                // `find`), the usual conductor against the sky.
                o.polarity == Polarity::Dark
            } else {
                body(&o) + 1.0 < body(&f)
            };
            Some(if take_other { o } else { f })
        }
        (f, o) => f.or(o),
    }
}

/// Whether `thin` runs along `wide` within a few pixels of its edge.
fn touching(wide: &Adsorbed, thin: &Adsorbed) -> bool {
    let n = [-wide.tangent[1], wide.tangent[0]];
    let across = ((thin.centre_px[0] - wide.centre_px[0]) * n[0]
        + (thin.centre_px[1] - wide.centre_px[1]) * n[1])
        .abs();
    across <= 0.5 * wide.width_px + thin.width_px + TOUCHING_PX
}

/// Gap between a wide line's edge and a thin line beside it below which they touch, px.
const TOUCHING_PX: f64 = 4.0;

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
    let Some(look) = look_of(luma, a, a.centre_px, &cfg) else {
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

/// The look of the line adsorbed as `a`, at `at` (its centre, or for a bundle the
/// sub-conductor's `line_px`), for a follower: a wide conductor is looked at with a bar of
/// its measured width ([`look_at`] tries the thin widths only, where snow's texture cannot
/// pass for a wide line).
pub fn look_of(
    luma: &LumaImage,
    a: &Adsorbed,
    at: [f64; 2],
    cfg: &TraceConfig,
) -> Option<LineLook> {
    if a.width_px > WIDE_MIN_WIDTH_PX && a.width_px.is_finite() {
        look_with_width(luma, at, a.slope(), a.polarity, a.width_px, cfg)
    } else {
        look_at(luma, at, a.slope(), a.polarity, cfg)
    }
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
pub(super) struct Excluded {
    pub(super) centre: [f64; 2],
    pub(super) tangent: [f64; 2],
    pub(super) half_width_px: f64,
}

/// Moves an adsorbed sub-conductor to the centre of its bundle, if it is one.
fn with_bundle(luma: &LumaImage, mut a: Adsorbed) -> Adsorbed {
    // A tap on a bundle's centre, where a crew taps a 500 kV phase, lies in the sky between
    // its sub-lines: the line found next to it carries a tangent taken across the bundle,
    // and the cross-section along it is smeared into sub-lines that are not there (suqian
    // seed 1's upper phase: the centre put 5.6 px high, and no tracker could follow from
    // it). The bundle centred on the tap, found over every slope, is the one tapped when
    // what was adsorbed lies across it (one of its sub-lines, or a bar over two of them): a
    // tap in the sky beside a single wire can be the centre of noise that looks like a
    // bundle, with the wire far outside it.
    let has_adsorbed_line = |b: &bundle::CentredBundle| {
        let row = |o: f64| b.line_px[1] + o + b.slope * (a.centre_px[0] - b.line_px[0]);
        let lo = b.sub_offsets.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = b
            .sub_offsets
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        b.sub_offsets.len() > 1
            && (row(lo) - SAME_SUB_LINE_PX..=row(hi) + SAME_SUB_LINE_PX).contains(&a.centre_px[1])
    };
    if let Some(b) = bundle::bundle_around(luma, a.tap_px, a.polarity).filter(has_adsorbed_line) {
        let mean = b.sub_offsets.iter().sum::<f64>() / b.sub_offsets.len() as f64;
        let n = b.slope.hypot(1.0);
        a.line_px = b.line_px;
        a.centre_px = [b.line_px[0], b.line_px[1] + mean];
        a.tangent = [1.0 / n, b.slope / n];
        a.sub_offsets = b.sub_offsets.iter().map(|o| o - mean).collect();
        a.moved_px = (a.centre_px[0] - a.tap_px[0]).hypot(a.centre_px[1] - a.tap_px[1]);
        return a;
    }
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

/// What was adsorbed lies across a bundle when it is within this of its outer rows, px.
const SAME_SUB_LINE_PX: f64 = 1.5;

/// How many too-wide picks one tap may set aside before giving up.
const MAX_WIDE_REJECTIONS: usize = 6;

/// The same for the hint of a failed tap, which searches four times as far: a tap on the sky
/// has a dozen cloud edges nearer than the conductor it should point to.
const MAX_HINT_REJECTIONS: usize = 24;

/// Refuses a tap that is not a finite point inside the image (pixel-centre convention: pixel
/// 0 covers -0.5..0.5).
pub fn check_inside(luma: &LumaImage, tap: usize, p: [f64; 2]) -> Result<(), AdsorbError> {
    if !(p[0].is_finite() && p[1].is_finite()) {
        return Err(AdsorbError::NotFinite {
            tap,
            u_px: p[0],
            v_px: p[1],
        });
    }
    let (w, h) = luma.dimensions();
    // Pixel-centre convention: pixel 0 covers -0.5..0.5.
    if p[0] < -0.5 || p[1] < -0.5 || p[0] > w as f64 - 0.5 || p[1] > h as f64 - 0.5 {
        return Err(AdsorbError::OutsideImage {
            tap,
            u_px: p[0],
            v_px: p[1],
            width: w,
            height: h,
        });
    }
    Ok(())
}
