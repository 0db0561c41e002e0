//! Thin-structure responses: how much a pixel looks like the middle of a thin dark (or
//! bright) line.
//!
//! Two detectors built on one primitive:
//! - [`column_response`], a bar detector along one image column: for a dark line, the darker
//!   of the two flanking strips' mean luma minus the bar's mean, via a prefix sum so a whole
//!   search window costs O(rows). Taking the flank that looks *least* like background rejects
//!   a step edge (one flank equals the bar) and the gradient of the sky. Tracking (a band
//!   around the predicted conductor, column by column) runs on it because it reads each pixel
//!   once and walks memory in order.
//! - [`LineMeasure`], the same bar averaged along oriented digital lines over a 2D window, for
//!   every slope a conductor can have and several widths. It needs no prior on direction or
//!   width, so adsorption (§3.3) uses it around the operator's tap. Conductors run across the
//!   image (the camera looks at the span from the side with at most +-45 deg of yaw, which at
//!   70 deg of elevation tilts the span's image by at most atan(sin 70 tan 45) = 43 deg), so
//!   slopes up to 1 are searched; steeper structures (tree trunks, tower legs) are not lines
//!   to it.

use gallop_capture::LumaImage;

/// Whether the conductor is darker or brighter than what lies behind it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// Darker than the background (a conductor against the sky, the usual case).
    Dark,
    /// Brighter than the background (lit or iced, against dark clouds, trees or night sky).
    Bright,
}

impl Polarity {
    /// +1 for dark, -1 for bright: the sign that makes the line's contrast positive when
    /// multiplied with (background - line).
    pub fn sign(self) -> f32 {
        match self {
            Polarity::Dark => 1.0,
            Polarity::Bright => -1.0,
        }
    }

    /// The other polarity.
    pub fn opposite(self) -> Polarity {
        match self {
            Polarity::Dark => Polarity::Bright,
            Polarity::Bright => Polarity::Dark,
        }
    }
}

/// A bar detector across a line: `inner` rows each side of the centre row form the bar, then
/// `gap` rows skipped (the blurred flank), then `side` rows of background on each side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bar {
    /// Half height of the bar, rows (0 = one row).
    pub half_inner: u32,
    /// Rows skipped between bar and flanks.
    pub gap: u32,
    /// Rows in each flank.
    pub side: u32,
    /// Half height of the vertical running mean subtracted first (0: none).
    pub detrend: u32,
}

impl Bar {
    /// The bar matched to a conductor whose vertical extent (across the column) is
    /// `width_px`: the bar covers its core, the gap its blurred edge.
    pub fn for_width(width_px: f64) -> Bar {
        let w = if width_px.is_finite() {
            width_px.clamp(0.0, MAX_BAR_WIDTH_PX)
        } else {
            1.0
        };
        let half_inner = ((w - 1.0) / 2.0).round().max(0.0) as u32;
        let gap = 1 + (w / 6.0).floor() as u32;
        let side = 2 + (w / 4.0).ceil() as u32;
        Bar {
            half_inner,
            gap,
            side,
            detrend: (3 * (half_inner + gap + side)).max(DETREND_MIN_ROWS),
        }
    }

    /// Rows from the centre to the outer edge of a flank.
    pub fn reach(&self) -> u32 {
        self.half_inner + self.gap + self.side
    }
}

/// The widest bar, px: a 30 px conductor (a telephoto or close-range view) and its blur.
pub const MAX_BAR_WIDTH_PX: f64 = 40.0;

/// Half height of the running mean a column is detrended by, at least.
pub const DETREND_MIN_ROWS: u32 = 12;

/// The bar response of column `u` at rows `lo..=hi` (inclusive; rows outside the image read
/// the nearest edge row). `scratch` is reused between calls to avoid allocation. Positive
/// values mean "line of this polarity here", in luma units (the line's contrast).
///
/// The column is first detrended: a running mean over `2 detrend + 1` rows is subtracted.
/// A conductor crossing a cloud's edge sits on a brightness gradient that can exceed its own
/// contrast over the few rows between bar and flank, and the darker-flank rule would then
/// see no line; a running mean follows a linear gradient exactly and hardly sees a thin
/// line, so the detrended profile is the line on a flat background. A sharp step edge keeps
/// a small response (about 12 % of the step for the default window).
#[allow(clippy::too_many_arguments)]
pub fn column_response(
    luma: &LumaImage,
    u: u32,
    lo: i64,
    hi: i64,
    bar: Bar,
    polarity: Polarity,
    scratch: &mut Vec<f32>,
    out: &mut Vec<f32>,
) {
    out.clear();
    if hi < lo || u >= luma.width() {
        return;
    }
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let raw = luma.as_raw();
    let reach = bar.reach() as i64;
    let (a, b) = (lo - reach, hi + reach);
    let d = bar.detrend as i64;
    let col = u as usize;
    let stride = w as usize;
    // scratch holds two prefix sums: raw luma over rows a-d..=b+d (raw[k] = sum of the first
    // k rows), then detrended luma over rows a..=b.
    let n_raw = (b - a + 2 * d + 1) as usize;
    let n_det = (b - a + 1) as usize;
    scratch.clear();
    scratch.resize(n_raw + 1 + n_det + 1, 0.0);
    let (raw_p, det_p) = scratch.split_at_mut(n_raw + 1);
    let mut acc = 0.0f32;
    for (k, v) in ((a - d)..=(b + d)).enumerate() {
        acc += raw[v.clamp(0, h - 1) as usize * stride + col];
        raw_p[k + 1] = acc;
    }
    let inv = 1.0 / (2 * d + 1) as f32;
    let d_us = d as usize;
    let mut acc = 0.0f32;
    for i in 0..n_det {
        // Row a+i is raw index i+d; its running mean covers raw rows i..=i+2d.
        let value = raw_p[i + d_us + 1] - raw_p[i + d_us];
        let mean = if d > 0 {
            (raw_p[i + 2 * d_us + 1] - raw_p[i]) * inv
        } else {
            0.0
        };
        acc += value - mean;
        det_p[i + 1] = acc;
    }
    let sum = |from: i64, to: i64| -> f32 {
        // rows from..=to, relative to a
        det_p[(to - a + 1) as usize] - det_p[(from - a) as usize]
    };
    let hi_ = bar.half_inner as i64;
    let g = bar.gap as i64;
    let s = bar.side as i64;
    let n_in = 1.0 / (2 * hi_ + 1) as f32;
    let n_side = 1.0 / s as f32;
    out.reserve((hi - lo + 1) as usize);
    for c in lo..=hi {
        let inner = sum(c - hi_, c + hi_) * n_in;
        let above = sum(c - hi_ - g - s, c - hi_ - g - 1) * n_side;
        let below = sum(c + hi_ + g + 1, c + hi_ + g + s) * n_side;
        let r = match polarity {
            Polarity::Dark => above.min(below) - inner,
            Polarity::Bright => inner - above.max(below),
        };
        out.push(r);
    }
}

/// Settings of the oriented line measure.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct MeasureConfig {
    /// Bar widths tried (the line's extent across a column, px).
    pub widths_px: Vec<f64>,
    /// Steepest slope |dv/du| looked for.
    pub max_slope: f64,
    /// The bar response is averaged over `2 half_length + 1` columns along the line.
    pub half_length: u32,
}

impl Default for MeasureConfig {
    fn default() -> Self {
        MeasureConfig {
            widths_px: vec![1.0, 2.0, 3.5, 6.0, 9.0],
            max_slope: 1.0,
            half_length: 20,
        }
    }
}

/// An oriented, multi-width line measure over a window of the frame.
///
/// For every pixel, every bar width and every slope (in steps of `1 / half_length`, so that
/// the ends of the averaging segment are off by at most half a pixel), the column bar
/// response is averaged along the digital line of that slope through the pixel over
/// `2 half_length + 1` columns, and divided by its noise standard deviation. The maximum over
/// widths and slopes, per polarity, is the pixel's line strength as a signal-to-noise ratio.
///
/// Averaging along the line is what finds a conductor at night, where its contrast is about
/// the pixel noise (one column: SNR ~1; 41 columns: ~7). The noise of the average follows
/// from the pixel noise, estimated robustly from the image (Immerkaer's Laplacian-difference
/// operator, with a median so that lines and edges do not count as noise), and the bar's
/// pixel counts: strong clutter in the window does not inflate it, as an empirical spread of
/// the responses would. Sums along each digital line are prefix sums, so the cost per pixel
/// and slope is constant, not proportional to the segment length.
#[derive(Debug, Clone)]
pub struct LineMeasure {
    /// Window origin in the frame (column, row of the window's pixel 0, 0).
    pub origin: [i64; 2],
    /// Window size.
    pub size: [u32; 2],
    /// Line evidence as signal-to-noise (max over widths and slopes) with each column's
    /// contribution capped, per polarity `[dark, bright]`: what decides foreground, robust to
    /// a few strong outliers (snow flakes, a bird) along the segment.
    pub snr: [Vec<f32>; 2],
    /// The same without the cap: peaks sharply on the line's centre, so it locates the
    /// cross-section and the direction.
    pub strength: [Vec<f32>; 2],
    /// The bar width that gave the maximum, per polarity.
    pub width: [Vec<f32>; 2],
    /// The slope dv/du that gave the maximum, per polarity.
    pub slope: [Vec<f32>; 2],
    /// Pixel noise standard deviation of the frame around the window (luma units).
    pub pixel_noise: f32,
}

impl LineMeasure {
    /// Computes the measure over the window of `luma` centred at `centre` with the given half
    /// size, for both polarities.
    pub fn compute(luma: &LumaImage, centre: [f64; 2], half_px: u32, cfg: &MeasureConfig) -> Self {
        Self::compute_for(
            luma,
            centre,
            half_px,
            cfg,
            &[Polarity::Dark, Polarity::Bright],
        )
    }

    /// As [`Self::compute`], for the given polarities only (the others stay zero).
    pub fn compute_for(
        luma: &LumaImage,
        centre: [f64; 2],
        half_px: u32,
        cfg: &MeasureConfig,
        polarities: &[Polarity],
    ) -> Self {
        let (fw, fh) = (luma.width() as i64, luma.height() as i64);
        let cu = (centre[0].round() as i64).clamp(0, fw - 1);
        let cv = (centre[1].round() as i64).clamp(0, fh - 1);
        let x0 = (cu - half_px as i64).clamp(0, fw - 1);
        let y0 = (cv - half_px as i64).clamp(0, fh - 1);
        let x1 = (cu + half_px as i64).clamp(0, fw - 1);
        let y1 = (cv + half_px as i64).clamp(0, fh - 1);
        let ww = (x1 - x0 + 1) as usize;
        let wh = (y1 - y0 + 1) as usize;
        let n = ww * wh;
        let l = cfg.half_length.max(1) as i64;
        let reach_rows = (cfg.max_slope * l as f64).ceil() as i64 + 1;
        // Extended region: the segments of window pixels reach L columns and L * max_slope
        // rows beyond the window.
        let ex0 = (x0 - l).max(0);
        let ex1 = (x1 + l).min(fw - 1);
        let ey0 = (y0 - reach_rows).max(0);
        let ey1 = (y1 + reach_rows).min(fh - 1);
        let ew = (ex1 - ex0 + 1) as usize;
        let eh = (ey1 - ey0 + 1) as usize;
        let pixel_noise = pixel_noise(luma, [ex0, ey0, ex1, ey1]);

        let mut snr = [vec![0.0f32; n], vec![0.0f32; n]];
        let mut strength = [vec![0.0f32; n], vec![0.0f32; n]];
        let mut width = [vec![0.0f32; n], vec![0.0f32; n]];
        let mut slope = [vec![0.0f32; n], vec![0.0f32; n]];
        // Per extended pixel: (capped, raw) bar response.
        let mut bars = vec![[0.0f32; 2]; ew * eh];
        let mut line = vec![[0.0f32; 2]; ew + 1];
        let mut shift = vec![0i64; ew];
        let mut scratch = Vec::new();
        let mut out = Vec::new();
        let n_slopes = (2.0 * cfg.max_slope / SLOPE_STEP_COLS * l as f64)
            .round()
            .max(0.0) as i64;
        for &w_px in &cfg.widths_px {
            let bar = Bar::for_width(w_px);
            let per_col = pixel_noise
                * (1.0 / (2 * bar.half_inner + 1) as f32 + 1.0 / bar.side as f32).sqrt();
            // 1 / sigma of the mean of c columns is sqrt(c) / per_col.
            let inv_sigma: Vec<f32> = (0..=(2 * l + 1) as usize)
                .map(|c| (c as f32).sqrt() / per_col.max(1e-7))
                .collect();
            let cap = CLIP_SNR_PER_COLUMN * per_col;
            for &polarity in polarities {
                let pol = match polarity {
                    Polarity::Dark => 0,
                    Polarity::Bright => 1,
                };
                let rows = [ey0, ey1];
                capped_bars(
                    luma,
                    ex0,
                    rows,
                    ew,
                    (bar, polarity),
                    cap,
                    &mut bars,
                    &mut scratch,
                    &mut out,
                );
                for j in 0..=n_slopes {
                    let sl = if n_slopes > 0 {
                        -cfg.max_slope + 2.0 * cfg.max_slope * j as f64 / n_slopes as f64
                    } else {
                        0.0
                    };
                    // Row shift of the digital line at each extended column, relative to the
                    // window's centre column.
                    for (x, sh) in shift.iter_mut().enumerate() {
                        *sh = (sl * (ex0 + x as i64 - cu) as f64).round() as i64;
                    }
                    let win = &shift[(x0 - ex0) as usize..=(x1 - ex0) as usize];
                    let (w_lo, w_hi) = (
                        *win.iter().min().unwrap_or(&0),
                        *win.iter().max().unwrap_or(&0),
                    );
                    // Each digital line (offset o at the centre column): prefix sums along it,
                    // then the window pixels on it read their segment's mean.
                    for o in (y0 - w_hi)..=(y1 - w_lo) {
                        line[0] = [0.0, 0.0];
                        for x in 0..ew {
                            let y = (o + shift[x]).clamp(ey0, ey1);
                            let b = bars[(y - ey0) as usize * ew + x];
                            line[x + 1] = [line[x][0] + b[0], line[x][1] + b[1]];
                        }
                        for (wx, &sh) in win.iter().enumerate() {
                            let v = o + sh;
                            if v < y0 || v > y1 {
                                continue;
                            }
                            let xu = wx + (x0 - ex0) as usize;
                            let a = xu.saturating_sub(l as usize);
                            let b = (xu + l as usize).min(ew - 1) + 1;
                            let c = b - a;
                            let is = inv_sigma[c] / c as f32;
                            let z = (line[b][0] - line[a][0]) * is;
                            if z <= 0.0 {
                                continue;
                            }
                            // A line has evidence along all of the segment. A steep segment
                            // through two conductors collects evidence only where it crosses
                            // them: each third of the segment must hold some on its own.
                            let t1 = a + c / 3;
                            let t2 = a + 2 * c / 3;
                            let mean = (line[b][0] - line[a][0]) / c as f32;
                            let part_ok = |p: usize, q: usize| {
                                let n = q - p;
                                n == 0 || (line[q][0] - line[p][0]) / n as f32 >= PART_SHARE * mean
                            };
                            if !(part_ok(a, t1) && part_ok(t1, t2) && part_ok(t2, b)) {
                                continue;
                            }
                            let zr = (line[b][1] - line[a][1]) * is;
                            let k = (v - y0) as usize * ww + wx;
                            if z > snr[pol][k] {
                                snr[pol][k] = z;
                            }
                            if zr > strength[pol][k] {
                                strength[pol][k] = zr;
                                width[pol][k] = w_px as f32;
                                slope[pol][k] = sl as f32;
                            }
                        }
                    }
                }
            }
        }
        // A thin bright gap between two dark structures (or the reverse) reads as a weak line
        // of the other polarity; where the opposite polarity is much stronger nearby, drop it.
        if polarities.len() == 2 {
            drop_ghosts(&mut snr, &mut strength, ww, wh);
        }
        LineMeasure {
            origin: [x0, y0],
            size: [ww as u32, wh as u32],
            snr,
            strength,
            width,
            slope,
            pixel_noise,
        }
    }

    /// Index of frame pixel `(u, v)` in the window, if inside.
    pub fn index(&self, u: i64, v: i64) -> Option<usize> {
        let x = u - self.origin[0];
        let y = v - self.origin[1];
        (x >= 0 && y >= 0 && x < self.size[0] as i64 && y < self.size[1] as i64)
            .then(|| (y * self.size[0] as i64 + x) as usize)
    }

    /// Frame pixel of window index `k`.
    pub fn pixel(&self, k: usize) -> [i64; 2] {
        let w = self.size[0] as usize;
        [
            self.origin[0] + (k % w) as i64,
            self.origin[1] + (k / w) as i64,
        ]
    }

    /// Bilinear sample of a polarity's (uncapped) strength map at a sub-pixel frame position
    /// (0 outside).
    pub fn strength_at(&self, pol: usize, u: f64, v: f64) -> f64 {
        let x = u - self.origin[0] as f64;
        let y = v - self.origin[1] as f64;
        let (w, h) = (self.size[0] as i64, self.size[1] as i64);
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let get = |xx: i64, yy: i64| -> f64 {
            if xx < 0 || yy < 0 || xx >= w || yy >= h {
                0.0
            } else {
                self.strength[pol][(yy * w + xx) as usize] as f64
            }
        };
        get(x0, y0) * (1.0 - fx) * (1.0 - fy)
            + get(x0 + 1, y0) * fx * (1.0 - fy)
            + get(x0, y0 + 1) * (1.0 - fx) * fy
            + get(x0 + 1, y0 + 1) * fx * fy
    }
}

/// Pixel noise standard deviation in a region `[x0, y0, x1, y1]` (inclusive) of the frame:
/// Immerkaer's operator (the difference of two Laplacians, blind to planes and slow
/// gradients; its output on white noise has standard deviation 6 sigma), with 1.4826 x the
/// median absolute value instead of the mean, so that edges and lines do not count as noise.
pub fn pixel_noise(luma: &LumaImage, region: [i64; 4]) -> f32 {
    let [x0, y0, x1, y1] = region;
    let raw = luma.as_raw();
    let w = luma.width() as i64;
    let at = |x: i64, y: i64| raw[(y * w + x) as usize];
    let mut vals = Vec::new();
    let step = if (x1 - x0) * (y1 - y0) > 40_000 { 2 } else { 1 };
    let mut y = y0 + 1;
    while y < y1 {
        let mut x = x0 + 1;
        while x < x1 {
            let r = at(x - 1, y - 1) - 2.0 * at(x, y - 1) + at(x + 1, y - 1) - 2.0 * at(x - 1, y)
                + 4.0 * at(x, y)
                - 2.0 * at(x + 1, y)
                + at(x - 1, y + 1)
                - 2.0 * at(x, y + 1)
                + at(x + 1, y + 1);
            vals.push(r.abs());
            x += step;
        }
        y += step;
    }
    if vals.is_empty() {
        return 1e-3;
    }
    let med = crate::stats::upper_median_f32(&mut vals).unwrap_or(0.0);
    (1.4826 * med / 6.0).max(1e-5)
}

/// Per-column bar responses are capped at this many noise standard deviations.
const CLIP_SNR_PER_COLUMN: f32 = 3.0;

/// Each third of an averaging segment must hold at least this share of the segment's mean
/// evidence: a line's is spread evenly, noise at night leaves each third well above a third
/// of it, while a segment crossing two lines has none between them.
const PART_SHARE: f32 = 0.3;

/// Slope step, in rows of misalignment at the ends of the averaging segment (per half
/// length): 1.5 means the segment's ends are off the line by at most 0.75 px.
const SLOPE_STEP_COLS: f64 = 1.5;

/// A response below this fraction of the opposite polarity's nearby maximum is a ghost.
const GHOST_RATIO: f32 = 0.6;
/// Every extended column's bar response, as `(capped, raw)` pairs per pixel. Each column's
/// evidence is capped: one very dark spot (a bird, a knot in a branch) must not pass for a
/// line over the whole segment. Both ways: a snow flake in front of the line must not cancel
/// it.
#[allow(clippy::too_many_arguments)]
fn capped_bars(
    luma: &LumaImage,
    ex0: i64,
    [ey0, ey1]: [i64; 2],
    ew: usize,
    (bar, polarity): (Bar, Polarity),
    cap: f32,
    bars: &mut [[f32; 2]],
    scratch: &mut Vec<f32>,
    out: &mut Vec<f32>,
) {
    for x in 0..ew {
        column_response(
            luma,
            (ex0 + x as i64) as u32,
            ey0,
            ey1,
            bar,
            polarity,
            scratch,
            out,
        );
        for (y, r) in out.iter().enumerate() {
            bars[y * ew + x] = [r.clamp(-cap, cap), r.max(-cap)];
        }
    }
}

/// Drops the weak responses of one polarity next to a much stronger one of the other.
fn drop_ghosts(snr: &mut [Vec<f32>; 2], strength: &mut [Vec<f32>; 2], ww: usize, wh: usize) {
    let n = ww * wh;
    let near_max = [
        max_filter(&snr[0], ww, wh, 3),
        max_filter(&snr[1], ww, wh, 3),
    ];
    for pol in 0..2 {
        for k in 0..n {
            if snr[pol][k] < GHOST_RATIO * near_max[1 - pol][k] {
                snr[pol][k] = 0.0;
                strength[pol][k] = 0.0;
            }
        }
    }
}

/// Square max filter of half size `r` (separable: rows, then columns).
fn max_filter(x: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut tmp = vec![0.0f32; x.len()];
    for y in 0..h {
        for cx in 0..w {
            let (a, b) = (cx.saturating_sub(r), (cx + r).min(w - 1));
            tmp[y * w + cx] = x[y * w + a..=y * w + b].iter().cloned().fold(0.0, f32::max);
        }
    }
    let mut out = vec![0.0f32; x.len()];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for cx in 0..w {
            out[y * w + cx] = (a..=b).map(|yy| tmp[yy * w + cx]).fold(0.0, f32::max);
        }
    }
    out
}

/// Bilinear sample of luma at a sub-pixel position (edges clamped).
pub fn luma_at(luma: &LumaImage, u: f64, v: f64) -> f32 {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (u.floor() as i64, v.floor() as i64);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
    let raw = luma.as_raw();
    let g = |x: i64, y: i64| raw[(y * w + x) as usize];
    g(x0, y0) * (1.0 - fx) * (1.0 - fy)
        + g(x1, y0) * fx * (1.0 - fy)
        + g(x0, y1) * (1.0 - fx) * fy
        + g(x1, y1) * fx * fy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{draw_scene, Line};
    use image::Luma;

    #[test]
    fn bar_peaks_on_the_line_and_ignores_an_edge() {
        let line = Line::straight(0.0, 30.4, 1.5);
        let img = draw_scene(64, 64, &[line], 0.0, 0.8, 1);
        let mut scratch = Vec::new();
        let mut out = Vec::new();
        column_response(
            &img,
            20,
            0,
            63,
            Bar::for_width(1.5),
            Polarity::Dark,
            &mut scratch,
            &mut out,
        );
        let best = (0..out.len())
            .max_by(|&a, &b| out[a].total_cmp(&out[b]))
            .unwrap();
        assert!((best as i64 - 30).abs() <= 1, "peak at row {best}");
        assert!(out[best] > 0.15);
        // A step edge of 0.5: the darker half below row 32 gives at most 14 % of it.
        let mut edge = LumaImage::from_pixel(8, 64, Luma([0.8]));
        for v in 32..64 {
            for u in 0..8 {
                edge.put_pixel(u, v, Luma([0.3]));
            }
        }
        column_response(
            &edge,
            3,
            0,
            63,
            Bar::for_width(1.0),
            Polarity::Dark,
            &mut scratch,
            &mut out,
        );
        let worst = out.iter().fold(0.0f32, |m, &r| m.max(r));
        assert!(worst < 0.07, "edge response {worst}");
        // A faint line on a gradient steeper than its contrast (a cloud's edge): found.
        let mut grad = LumaImage::new(8, 64);
        for v in 0..64u32 {
            for u in 0..8 {
                let bg = 0.3 + 0.012 * v as f32;
                let line = if v == 30 { 0.02 } else { 0.0 };
                grad.put_pixel(u, v, Luma([bg - line]));
            }
        }
        column_response(
            &grad,
            3,
            0,
            63,
            Bar::for_width(1.0),
            Polarity::Dark,
            &mut scratch,
            &mut out,
        );
        let best = (0..out.len())
            .max_by(|&a, &b| out[a].total_cmp(&out[b]))
            .unwrap();
        assert_eq!(best, 30);
        assert!(out[30] > 0.015, "line on gradient {}", out[30]);
    }

    #[test]
    fn oriented_measure_finds_a_faint_line_in_noise_not_a_blob() {
        // Contrast about the pixel noise, as at night.
        let mut line = Line::straight(0.2, 40.0, 1.0);
        line.contrast = 0.08;
        let mut img = draw_scene(121, 81, &[line], 0.02, 0.7, 2);
        crate::synth::blob(&mut img, [100.0, 15.0], 1.5, -0.3);
        let m = LineMeasure::compute(&img, [60.0, 40.0], 40, &MeasureConfig::default());
        assert!(
            (m.pixel_noise - 0.02).abs() < 0.004,
            "noise {}",
            m.pixel_noise
        );
        let on_line = m.index(60, line.v_at(60.0).round() as i64).unwrap();
        let on_blob = m.index(100, 15).unwrap();
        assert!(m.snr[0][on_line] > 6.0, "line snr {}", m.snr[0][on_line]);
        assert!(
            m.snr[0][on_blob] < 0.6 * m.snr[0][on_line],
            "blob {}",
            m.snr[0][on_blob]
        );
        assert!((m.slope[0][on_line] - 0.2).abs() < 0.06);
        // Away from both, noise stays below the foreground threshold.
        let far = m.index(20, 75).unwrap();
        assert!(m.snr[0][far] < 4.0 && m.snr[1][far] < 4.0);
    }
}
