//! The conductor's width: the equivalent width of its response (thin lines), or its edges
//! column by column (wide single conductors) with the optics' blur removed, and the width
//! profile along the image.

use super::*;

/// A single conductor at least this wide (px, at init) has its width measured from its
/// edges and painted from the width profile ([`WidthProfile`]); thinner lines keep the
/// equivalent width, whose integral is steadier where the edges are blurred into each other.
pub(super) const EDGE_MIN_WIDTH_PX: f64 = 3.0;

/// The widest conductor the tracker paints, px (the widest bar of the line measure: a 30 px
/// telephoto or close-range conductor and its blur).
pub(super) const MAX_WIDTH_PX: f64 = gallop_imgproc::ridge::MAX_BAR_WIDTH_PX;

/// Edge width samples taken per frame, at most.
pub(super) const WIDTH_SAMPLES_PER_FRAME: usize = 64;

/// Most width samples the profile is fitted to (the memory's are thinned evenly).
pub(super) const MAX_PROFILE_SAMPLES: usize = 256;

/// Fewest edge width samples for a frame's width, or the memory's profile, to count.
pub(super) const MIN_WIDTH_SAMPLES: usize = 12;

/// A bundle's sub-line rows relative to its centre (`[0.0]` for a single conductor) and
/// their relative spread by column.
#[derive(Clone, Copy)]
pub(super) struct SubRows<'a> {
    pub(super) offsets: &'a [f64],
    pub(super) scale: &'a dyn Fn(f64) -> f64,
    /// The conductor's imaged width by column, px.
    pub(super) width_at: &'a dyn Fn(f64) -> f64,
}

/// A conductor's width as measured on one frame.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct WidthMeasure {
    /// Median width, px.
    pub(super) width_px: f64,
    /// Its relative growth per column ([`width_growth`]; 0 from edges).
    pub(super) growth_per_px: f64,
    /// Mean column of the sample (where the median holds).
    pub(super) u_mid: f64,
    /// Per sampled column `[u_px, width_px]`, from edges only.
    pub(super) samples: Vec<[f64; 2]>,
}

/// The conductor's physical width across its direction, px, median over a sample of the
/// supported columns. Without `edges`: the equivalent width (integrated contrast over peak
/// contrast) of its luma profile along a column, brought to the normal (divided by
/// sqrt(1 + slope^2)) and de-blurred, with its relative growth per column. With `edges`
/// (a single conductor): from the two edges in each column ([`column_edge_width`]), each
/// column's de-blurred width kept as a sample. Returns `prior` (and no growth) when it
/// cannot be measured.
#[allow(clippy::too_many_arguments)]
pub(super) fn measure_width(
    luma: &LumaImage,
    curve: &Curve,
    cols: &[(u32, f64)],
    polarity: Polarities,
    prior: f64,
    blur_px: f64,
    subs: SubRows,
    edges: Option<&HalfDepthTable>,
) -> WidthMeasure {
    if let Some(table) = edges {
        return measure_edge_widths(luma, curve, cols, polarity, prior, table, subs.width_at);
    }
    let SubRows { offsets, scale, .. } = subs;
    let h = luma.height() as i64;
    // One sub-line of a bundle is measured, with its neighbours kept out of the window
    // (where they are closest together).
    let tightest = match (cols.first(), cols.last()) {
        (Some(a), Some(b)) => scale(a.0 as f64).min(scale(b.0 as f64)),
        _ => 1.0,
    };
    let spacing = min_gap(offsets) * tightest;
    let cap = if spacing.is_finite() {
        ((spacing / 2.0).floor() as i64).max(3)
    } else {
        18
    };
    let reach = ((prior / 2.0 + 2.5 * blur_px).ceil() as i64 + 3)
        .min(18)
        .min(cap);
    let off = offsets.first().copied().unwrap_or(0.0);
    let mut eqs = Vec::new();
    let mut us = Vec::new();
    let step = (cols.len() / 64).max(1);
    for &(u, _) in cols.iter().step_by(step) {
        let c = (curve.eval(u as f64) + off * scale(u as f64)).round() as i64;
        if c - reach < 0 || c + reach >= h {
            continue;
        }
        let sign = polarity.at(u as f64).sign();
        let at = |v: i64| luma.get_pixel(u, v as u32).0[0];
        let bg_a = 0.5 * (at(c - reach) + at(c - reach + 1));
        let bg_b = 0.5 * (at(c + reach) + at(c + reach - 1));
        let (mut sum, mut peak) = (0.0f32, 0.0f32);
        for v in (c - reach + 2)..=(c + reach - 2) {
            let t = (v - (c - reach)) as f32 / (2 * reach) as f32;
            let bg = bg_a + (bg_b - bg_a) * t;
            let x = (sign * (bg - at(v))).max(0.0);
            sum += x;
            peak = peak.max(x);
        }
        if peak > 0.0 {
            let slope = curve.slope(u as f64);
            eqs.push((sum / peak) as f64 / (1.0 + slope * slope).sqrt());
            us.push(u as f64);
        }
    }
    let u_mid = if us.is_empty() {
        0.0
    } else {
        us.iter().sum::<f64>() / us.len() as f64
    };
    let unmeasured = WidthMeasure {
        width_px: prior,
        growth_per_px: 0.0,
        u_mid,
        samples: Vec::new(),
    };
    if eqs.len() < 3 {
        return unmeasured;
    }
    let growth = width_growth(&us, &eqs, blur_px);
    let eq = gallop_imgproc::stats::median_in_place(&mut eqs);
    if eq.is_finite() {
        WidthMeasure {
            width_px: deblurred_width(eq, blur_px).clamp(0.0, MAX_WIDTH_PX),
            growth_per_px: growth,
            ..unmeasured
        }
    } else {
        unmeasured
    }
}

/// [`measure_width`] from edges: up to [`WIDTH_SAMPLES_PER_FRAME`] columns evenly spread
/// over the supported ones, each measured across its own expected width (`width_at`, which
/// only places the core and background rows).
pub(super) fn measure_edge_widths(
    luma: &LumaImage,
    curve: &Curve,
    cols: &[(u32, f64)],
    polarity: Polarities,
    prior: f64,
    table: &HalfDepthTable,
    width_at: &dyn Fn(f64) -> f64,
) -> WidthMeasure {
    let step = (cols.len() / WIDTH_SAMPLES_PER_FRAME).max(1);
    let mut samples = Vec::with_capacity(cols.len() / step + 1);
    for &(u, _) in cols.iter().step_by(step) {
        let uf = u as f64;
        let sign = polarity.at(uf).sign();
        let n = (1.0 + curve.slope(uf).powi(2)).sqrt();
        // Along a column a line sloped by s is sqrt(1 + s^2) wider, its blur too.
        let half_col = 0.5 * width_at(uf).max(1.0) * n;
        if let Some(hd) =
            column_edge_width(luma, u, curve.eval(uf), half_col, table.blur_px * n, sign)
        {
            let w = table.width(hd / n);
            if w.is_finite() && w > 0.0 {
                samples.push([uf, w]);
            }
        }
    }
    let u_mid = if samples.is_empty() {
        0.0
    } else {
        samples.iter().map(|s| s[0]).sum::<f64>() / samples.len() as f64
    };
    let mut ws: Vec<f64> = samples.iter().map(|s| s[1]).collect();
    let width_px = if ws.len() >= 3 {
        gallop_imgproc::stats::median_in_place(&mut ws)
    } else {
        prior
    };
    WidthMeasure {
        width_px,
        growth_per_px: 0.0,
        u_mid,
        samples,
    }
}

/// The width of a conductor along the image: a robust low-order polynomial in the column
/// through width samples pooled over the memory (a few hundred to a thousand), held
/// constant beyond the sampled columns. The imaged width is inversely proportional to the
/// distance along the line of sight, which changes along the span; seen obliquely at close
/// range a conductor 5 px wide at one side of the frame is 3.8 px at the other, not on a
/// straight line (and where the camera faces the span's nearest point the width peaks inside
/// the frame), so one width grown linearly misplaces the edges by up to half a pixel. A
/// quadratic follows it to a few hundredths of a pixel. Tukey's biweight leaves out columns
/// whose edges a lattice member or a snow flake moved.
#[derive(Debug, Clone)]
pub(super) struct WidthProfile {
    pub(super) curve: Curve,
    pub(super) u_lo: f64,
    pub(super) u_hi: f64,
}

impl WidthProfile {
    /// The profile through `samples` (`[u_px, width_px]`); `None` with fewer than
    /// [`MIN_WIDTH_SAMPLES`]. The order falls with the sampled extent (a quadratic over a
    /// short stretch would follow noise): 0 under 150 px, 1 under 400 px, else 2.
    pub(super) fn fit<'a>(samples: impl Iterator<Item = &'a [f64; 2]>) -> Option<Self> {
        let all: Vec<&[f64; 2]> = samples.collect();
        if all.len() < MIN_WIDTH_SAMPLES {
            return None;
        }
        // A few hundred samples pin a quadratic to a hundredth of a pixel; more only cost
        // time (the fit runs every frame).
        let stride = all.len().div_ceil(MAX_PROFILE_SAMPLES);
        let (u, w): (Vec<f64>, Vec<f64>) = all.iter().step_by(stride).map(|s| (s[0], s[1])).unzip();
        let (u_lo, u_hi) = u
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let extent = u_hi - u_lo;
        let order = if extent < 150.0 {
            0
        } else if extent < 400.0 {
            1
        } else {
            2
        };
        let (curve, _) = CurveModel::Polynomial { order }.fit_robust(
            &u,
            &w,
            [u_lo, u_hi.max(u_lo + 1.0)],
            3.0,
            0.05,
            4,
        )?;
        Some(WidthProfile { curve, u_lo, u_hi })
    }

    /// The width at column `u`, px.
    pub(super) fn at(&self, u: f64) -> f64 {
        self.curve
            .eval(u.clamp(self.u_lo, self.u_hi))
            .clamp(0.0, MAX_WIDTH_PX)
    }
}

/// The half-depth widths ([`column_edge_width`], along the normal) of bars 0 to 30 px wide
/// blurred by `blur_px`, every 0.02 px, to turn a measured one into a width by
/// interpolation (each [`half_depth_width`] costs a hundred erf evaluations).
#[derive(Debug, Clone)]
pub(super) struct HalfDepthTable {
    pub(super) blur_px: f64,
    /// Half-depth width of a bar `k x STEP` wide.
    pub(super) half_depth_px: Vec<f64>,
}

impl HalfDepthTable {
    const STEP: f64 = 0.02;

    pub(super) fn new(blur_px: f64) -> Self {
        let n = (30.0 / Self::STEP) as usize;
        let half_depth_px = (0..=n)
            .map(|k| half_depth_width(k as f64 * Self::STEP, blur_px))
            .collect();
        HalfDepthTable {
            blur_px,
            half_depth_px,
        }
    }

    /// The bar width whose half-depth width is `half_depth_px` (0 below a vanishing bar's).
    pub(super) fn width(&self, half_depth_px: f64) -> f64 {
        let t = &self.half_depth_px;
        let i = t.partition_point(|&h| h < half_depth_px);
        if i == 0 {
            return 0.0;
        }
        if i >= t.len() {
            // Beyond 30 px the blur no longer matters.
            return half_depth_px;
        }
        let f = (half_depth_px - t[i - 1]) / (t[i] - t[i - 1]).max(1e-12);
        (i as f64 - 1.0 + f) * Self::STEP
    }
}

/// The conductor's width across one column from its two edges, px along the column: each
/// edge is where the luma crosses half-way between the conductor's core (the mean of the
/// rows within `half_px - 2 blur` of the centre `c`, at least the nearest one) and that
/// side's background (the median of four rows just beyond the blurred edge). Unlike the
/// equivalent width (integrated contrast over peak), only the rows at the edges decide: a
/// dark lattice member or a snow flake a few rows off, which the integral would add to the
/// conductor, changes neither crossing. The result is the half-depth width, the blurred
/// profile's counterpart of a full width at half maximum ([`HalfDepthTable::width`]
/// removes the blur). `None` when either side does not cross (the core is no darker than
/// its background, or a flake covers an edge).
pub(super) fn column_edge_width(
    luma: &LumaImage,
    u: u32,
    c: f64,
    half_px: f64,
    blur_px: f64,
    sign: f32,
) -> Option<f64> {
    let h = luma.height() as i64;
    let at = |v: i64| -> Option<f32> {
        (0..h)
            .contains(&v)
            .then(|| luma.get_pixel(u, v as u32).0[0])
    };
    let out = (half_px + 2.5 * blur_px).ceil() as i64;
    let bg = |dir: i64| -> Option<f32> {
        let c0 = if dir < 0 {
            (c - out as f64).floor() as i64
        } else {
            (c + out as f64).ceil() as i64
        };
        let mut s = Vec::with_capacity(4);
        for k in 0..4 {
            s.push(at(c0 + dir * k)?);
        }
        s.sort_by(f32::total_cmp);
        Some(0.5 * (s[1] + s[2]))
    };
    let (bg_a, bg_b) = (bg(-1)?, bg(1)?);
    let core_r = (half_px - 2.0 * blur_px).max(0.0);
    let (mut sum, mut n) = (0.0f32, 0usize);
    for v in (c - core_r).ceil() as i64..=(c + core_r).floor() as i64 {
        sum += at(v)?;
        n += 1;
    }
    let core = if n > 0 {
        sum / n as f32
    } else {
        // Narrower than the blur: the core value at the centre, between its two rows.
        let v0 = c.floor() as i64;
        let f = (c - v0 as f64) as f32;
        at(v0)? * (1.0 - f) + at(v0 + 1)? * f
    };
    // Walks from the centre row outward to where the luma crosses the level.
    let edge = |dir: i64, bgv: f32| -> Option<f64> {
        if sign * (bgv - core) <= 0.0 {
            return None;
        }
        let level = 0.5 * (bgv + core);
        // Depth below the level: positive inside the conductor.
        let d = |v: i64| at(v).map(|x| sign * (level - x));
        let mut v = c.round() as i64;
        let mut dv = d(v)?;
        if dv <= 0.0 {
            return None;
        }
        for _ in 0..out + 2 {
            let nv = v + dir;
            let dn = d(nv)?;
            if dn <= 0.0 {
                let f = (dv / (dv - dn)) as f64;
                return Some(v as f64 + dir as f64 * f);
            }
            v = nv;
            dv = dn;
        }
        None
    };
    let (ea, eb) = (edge(-1, bg_a)?, edge(1, bg_b)?);
    Some(eb - ea)
}

/// The half-depth width of a bar `w_px` wide blurred by a Gaussian of standard deviation
/// `blur_px`: the distance between the two points where its profile is half as deep as at
/// its centre. The profile of a box of width w is `C/2 [erf((d + w/2) k) - erf((d - w/2) k)]`,
/// k = 1 / (sqrt 2 s); its half-depth points lie at +-w/2 once w is a few s (3 px wide: 3.09
/// px, 4 px: 4.01 with s = 0.75), and at +-1.18 s, the Gaussian's half maximum, as w goes to
/// 0. The point is found by bisection.
pub(super) fn half_depth_width(w_px: f64, blur_px: f64) -> f64 {
    // At w = 0 the profile vanishes; its shape is the limit of a very thin bar's.
    let w_px = w_px.max(1e-6);
    let k = 1.0 / (std::f64::consts::SQRT_2 * blur_px.max(1e-3));
    let erf = statrs::function::erf::erf;
    let profile = |d: f64| erf((d + 0.5 * w_px) * k) - erf((d - 0.5 * w_px) * k);
    let target = 0.5 * profile(0.0);
    let (mut lo, mut hi) = (0.0, 0.5 * w_px + 6.0 / k);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if profile(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo + hi
}

/// Relative growth per column of the imaged width from per-column equivalent widths `eqs`
/// at columns `us` (in column order): the median de-blurred width of each quarter of the
/// columns, a least-squares line through the four, its slope over its mean. The imaged width
/// is inversely proportional to the distance, which changes along the span: at close range a
/// conductor 6.5 px wide at one side of the frame is 5.3 px at the other, and one width for
/// all columns costs the raw IoU several per cent. 0 when the columns span under 300 px or
/// the width cannot be measured in every quarter.
pub(super) fn width_growth(us: &[f64], eqs: &[f64], blur_px: f64) -> f64 {
    let n = us.len();
    if n < 16 || us[n - 1] - us[0] < 300.0 {
        return 0.0;
    }
    let mut pts = Vec::with_capacity(4);
    for q in 0..4 {
        let (a, b) = (q * n / 4, (q + 1) * n / 4);
        let mut w: Vec<f64> = eqs[a..b].to_vec();
        let wq = deblurred_width(gallop_imgproc::stats::median_in_place(&mut w), blur_px);
        if !(wq.is_finite() && wq > 0.0) {
            return 0.0;
        }
        let uq = us[a..b].iter().sum::<f64>() / (b - a) as f64;
        pts.push((uq, wq));
    }
    let mu = pts.iter().map(|p| p.0).sum::<f64>() / 4.0;
    let mw = pts.iter().map(|p| p.1).sum::<f64>() / 4.0;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mu).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mu) * (p.1 - mw)).sum();
    if sxx <= 0.0 || mw <= 0.0 {
        return 0.0;
    }
    sxy / sxx / mw
}

/// Width `w` of a bar whose profile blurred by a Gaussian of standard deviation `blur_px` has
/// equivalent width `eq_px`: for a box of width w convolved with that Gaussian, the integral
/// is w x C and the peak C x erf(w / (2 sqrt(2) s)), so eq = w / erf(w / (2 sqrt(2) s)), which
/// rises from sqrt(2 pi) s at w = 0 towards w. Solved by bisection; an eq below the w = 0
/// value (noise) gives 0.
pub(super) fn deblurred_width(eq_px: f64, blur_px: f64) -> f64 {
    let s = blur_px.max(1e-3);
    let g = |w: f64| {
        if w < 1e-9 {
            (2.0 * std::f64::consts::PI).sqrt() * s
        } else {
            w / statrs::function::erf::erf(w / (2.0 * std::f64::consts::SQRT_2 * s))
        }
    };
    if eq_px <= g(0.0) {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, eq_px);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < eq_px {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}
