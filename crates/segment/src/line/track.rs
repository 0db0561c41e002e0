//! Tracking from memory, one frame: the band of bar responses around the predicted curve,
//! smoothed along it, candidates per column, the re-selection along two guides, and the
//! accepted curve with its width and contrast remembered for the next frame.

use super::width::{measure_width, SubRows, WidthProfile, MIN_WIDTH_SAMPLES};
use super::{tracking_bar, Cand, Found, LineTracker};
use gallop_capture::{Frame, LumaImage};
use gallop_imgproc::curve::CurveModel;
use gallop_imgproc::ridge::column_response;
use gallop_imgproc::stats::{median_in_place, robust_spread};

use crate::SegmentOutput;

/// The model of the frame-to-frame displacement from the prediction that guides the
/// re-selection of candidates.
const GUIDE_DISPLACEMENT: CurveModel = CurveModel::Polynomial { order: 3 };

/// Where the flexible guide is this far from the smooth one, px, it is a detour.
const DETOUR_PX: f64 = 4.0;

/// The columns searched on one frame and the half height of the band around the prediction.
struct Window {
    /// The remembered extent of the conductor, columns.
    range: [f64; 2],
    /// First and last searched column.
    ua: u32,
    ub: u32,
    n_cols: usize,
    /// The conductor is lost: the search is wider and re-acquisition is stricter.
    lost: bool,
    /// Search radius around the prediction, px, and as whole rows.
    r_px: f64,
    r: i64,
    /// Rows of the band (2r + 1).
    rows: usize,
}

impl LineTracker {
    pub(super) fn track_memory(&mut self, frame: &Frame) -> SegmentOutput {
        let (w, h) = (frame.width(), frame.height());
        let luma = frame.luma();
        let Some(win) = self.window(frame) else {
            return SegmentOutput::absent(w, h);
        };
        let width_mem = self.memory.width_px();
        let (expected, valid) = self.fill_band(luma, &win, width_mem, h);
        if expected == 0 {
            return self.lose(w, h);
        }
        let k = self.smooth_k as usize;
        self.smooth_band(win.n_cols, win.rows, k);
        let noise = self.band_noise(&valid, win.n_cols, win.rows, k);
        let contrast_mem = self.memory.contrast();
        let thr = (self.cfg.min_rel_contrast * contrast_mem).max(self.cfg.min_snr * noise);

        // Candidates: local maxima above threshold, up to three per column.
        let sigma_p = self
            .cfg
            .prior_sigma_min_px
            .max(2.0 * self.pred_err_px)
            .max(if win.lost { win.r_px / 2.0 } else { 0.0 });
        let (best_u, best_v) = self.candidates(&win, &valid, thr, sigma_p);
        let need = if win.lost {
            self.cfg.reacquire_support
        } else {
            self.cfg.min_support
        };
        if (best_u.len() as f64) < need * expected as f64 || best_u.len() < 8 {
            return self.lose(w, h);
        }
        let fit_range = [win.ua as f64, win.ub.max(win.ua + 1) as f64];
        let Some(chosen) = self.choose(&win, &best_u, &best_v, fit_range, width_mem) else {
            return self.lose(w, h);
        };
        let su: Vec<f64> = chosen.iter().map(|c| c.0).collect();
        let sv: Vec<f64> = chosen.iter().map(|c| c.1.v).collect();
        let mut strengths: Vec<f64> = chosen.iter().map(|c| c.1.strength as f64).collect();
        let support = su.len() as f64 / expected as f64;
        if support < need || su.len() < 8 {
            return self.lose(w, h);
        }
        let ones = vec![1.0; su.len()];
        let Some(curve) = self.cfg.fit.fit(&su, &sv, &ones, fit_range) else {
            return self.lose(w, h);
        };
        let contrast = median_in_place(&mut strengths) as f32;
        // A re-acquired conductor must look like the remembered one.
        if win.lost && !(0.4..=2.5).contains(&(contrast / contrast_mem.max(1e-6))) {
            return self.lose(w, h);
        }
        // Prediction error for the next band: median over the supported columns.
        let mut err: Vec<f64> = su
            .iter()
            .zip(&sv)
            .map(|(&u, &v)| (v - self.pred[(u as u32 - win.ua) as usize]).abs())
            .collect();
        let e = median_in_place(&mut err);
        self.pred_err_px = if win.lost {
            e
        } else {
            0.5 * self.pred_err_px + 0.5 * e
        };
        if win.lost {
            self.reacquisitions += 1;
        }
        self.lost_for = 0;
        let cols: Vec<(u32, f64)> = su.iter().zip(&sv).map(|(&u, &v)| (u as u32, v)).collect();
        let (found, width) = self.measured(luma, curve, cols, contrast, expected, width_mem);
        self.remember(frame, &found, width, false);
        if self.half_depth.is_some() {
            if let Some(p) = WidthProfile::fit(self.memory.width_samples()) {
                self.width_profile = Some(p);
            }
        }
        let width_out = self.memory.width_px();
        self.output(frame, &found, width_out, support)
    }

    /// The conductor is not found on this frame.
    fn lose(&mut self, w: u32, h: u32) -> SegmentOutput {
        self.lost_for += 1;
        SegmentOutput::absent(w, h)
    }

    /// The searched columns, the prediction per column (`self.pred`) and the search radius;
    /// `None` before anything is remembered.
    fn window(&mut self, frame: &Frame) -> Option<Window> {
        let w = frame.width();
        let range = self.memory.u_range()?;
        // The search reaches beyond the seen extent, so that a part not seen at init (hidden,
        // or cut at a crossing) is found within a few frames.
        let margin = 96.0;
        let ua = (range[0] - margin).max(0.0) as u32;
        let ub = ((range[1] + margin).min(w as f64 - 1.0)).max(ua as f64) as u32;
        let n_cols = (ub - ua + 1) as usize;
        let lost = self.lost_for > 0;

        // Prediction per column (exact at knots every 8 columns, linear between).
        self.pred.clear();
        self.pred.resize(n_cols, 0.0);
        let knot = 8usize;
        let mut prev: Option<(usize, f64)> = None;
        let mut spread_max: f64 = 0.0;
        let mut i = 0usize;
        loop {
            let u = ua as f64 + i as f64;
            let p = if lost {
                spread_max = spread_max.max(self.memory.spread_at(u));
                self.memory.mean_at(u)
            } else {
                self.memory.predict(u, frame.t_s)
            }
            .unwrap_or(0.0);
            if let Some((i0, p0)) = prev {
                for j in i0..=i {
                    let f = (j - i0) as f64 / (i - i0).max(1) as f64;
                    self.pred[j] = p0 + (p - p0) * f;
                }
            } else {
                self.pred[0] = p;
            }
            prev = Some((i, p));
            if i == n_cols - 1 {
                break;
            }
            i = (i + knot).min(n_cols - 1);
        }
        let r_px = if lost {
            (0.5 * spread_max + self.cfg.search_min_px + 4.0 * self.lost_for as f64)
                .min(self.cfg.search_max_px)
        } else if self.memory.recent().len() < 3 {
            // The motion is not known yet: a galloping conductor can move several pixels per
            // analysed frame, so the first frames after init look wider.
            self.cfg.search_startup_px.min(self.cfg.search_max_px)
        } else {
            (self.cfg.search_min_px + self.cfg.search_gain * self.pred_err_px)
                .min(self.cfg.search_max_px)
        };
        let r = r_px.ceil() as i64;
        let rows = (2 * r + 1) as usize;
        Some(Window {
            range,
            ua,
            ub,
            n_cols,
            lost,
            r_px,
            r,
            rows,
        })
    }

    /// The band of bar responses (`self.band`), rows relative to each column's rounded
    /// prediction; returns the columns expected to hold the conductor and which columns'
    /// predictions lie on (or near) the image.
    fn fill_band(
        &mut self,
        luma: &LumaImage,
        win: &Window,
        width_mem: f64,
        h: u32,
    ) -> (usize, Vec<bool>) {
        let (ua, ub, n_cols, r, rows) = (win.ua, win.ub, win.n_cols, win.r, win.rows);
        let bar = tracking_bar(width_mem, &self.sub_offsets_tightest(ua as f64, ub as f64));
        let floor = -self.memory.contrast();
        let widest = self.sub_scale(ua as f64).max(self.sub_scale(ub as f64));
        let o_max = self
            .sub_offsets
            .iter()
            .map(|o| (o.abs() * widest).round() as i64)
            .max()
            .unwrap_or(0);
        let mut subs: Vec<i64> = Vec::with_capacity(self.sub_offsets.len());
        self.band.clear();
        self.band.resize(n_cols * rows, 0.0);
        let mut expected = 0usize;
        let mut valid = vec![false; n_cols];
        let hh = h as i64;
        for (i, ok) in valid.iter_mut().enumerate() {
            let c = self.pred[i].round() as i64;
            // Columns whose prediction is off the image are not expected to hold it.
            if c < -r || c > hh - 1 + r {
                continue;
            }
            *ok = true;
            let u = ua as f64 + i as f64;
            if u >= win.range[0] && u <= win.range[1] && c >= 0 && c < hh {
                expected += 1;
            }
            let scale = self.sub_scale(u);
            subs.clear();
            subs.extend(
                self.sub_offsets
                    .iter()
                    .map(|o| ((o * scale).round() as i64).clamp(-o_max, o_max)),
            );
            column_response(
                luma,
                ua + i as u32,
                c - r - o_max,
                c + r + o_max,
                bar,
                self.polarity.at(u),
                &mut self.col_scratch,
                &mut self.col_out,
            );
            // Rows off the image read the edge row: they carry no evidence. A snow flake in
            // front of the conductor makes a strongly negative response; clipped, it costs
            // that column its evidence but does not cancel its neighbours' in the smoothing.
            // A bundle's response at a centre row is the weakest of its sub-lines' there:
            // shifted by one sub-line spacing, all but one still match, and a mean would
            // give that wrong position three quarters of the right one's response.
            for d in 0..rows {
                let mut acc = f32::INFINITY;
                for &o in &subs {
                    let j = (d as i64 + o_max + o) as usize;
                    let v = c - r - o_max + j as i64;
                    let x = if v < 0 || v >= hh {
                        0.0
                    } else {
                        self.col_out[j].max(floor)
                    };
                    acc = acc.min(x);
                }
                self.band[i * rows + d] = acc;
            }
        }
        (expected, valid)
    }

    /// Along-curve smoothing of the band into `self.smooth`: a running mean over 2k+1
    /// columns in band coordinates, column by column with a running sum per row (contiguous
    /// memory).
    fn smooth_band(&mut self, n_cols: usize, rows: usize, k: usize) {
        self.smooth.clear();
        self.smooth.resize(n_cols * rows, 0.0);
        let mut acc = vec![0.0f32; rows];
        let mut cnt = 0usize;
        for i in 0..n_cols.min(k + 1) {
            for (a, b) in acc.iter_mut().zip(&self.band[i * rows..(i + 1) * rows]) {
                *a += b;
            }
            cnt += 1;
        }
        for i in 0..n_cols {
            let inv = 1.0 / cnt as f32;
            for (o, a) in self.smooth[i * rows..(i + 1) * rows].iter_mut().zip(&acc) {
                *o = a * inv;
            }
            if i + k + 1 < n_cols {
                let j = i + k + 1;
                for (a, b) in acc.iter_mut().zip(&self.band[j * rows..(j + 1) * rows]) {
                    *a += b;
                }
                cnt += 1;
            }
            if i >= k {
                let j = i - k;
                for (a, b) in acc.iter_mut().zip(&self.band[j * rows..(j + 1) * rows]) {
                    *a -= b;
                }
                cnt -= 1;
            }
        }
    }

    /// This frame's noise in the smoothed band. The band is narrow, so the conductor fills a
    /// good part of it and the spread of the responses themselves would count the conductor
    /// as noise. The difference between neighbouring columns cancels the (smooth, nearly
    /// horizontal) conductor and leaves sqrt(2) x the noise of one column's response; the
    /// running mean divides it by sqrt(2k + 1).
    fn band_noise(&self, valid: &[bool], n_cols: usize, rows: usize, k: usize) -> f32 {
        let mut diffs = Vec::with_capacity(rows * n_cols / 3 + 1);
        for i in (0..n_cols.saturating_sub(1)).step_by(3) {
            if valid[i] && valid[i + 1] {
                for d in 0..rows {
                    diffs.push(self.band[i * rows + d] - self.band[(i + 1) * rows + d]);
                }
            }
        }
        (robust_spread(&diffs) / std::f32::consts::SQRT_2 / ((2 * k + 1) as f32).sqrt()).max(1e-5)
    }

    /// Up to three candidates per column (`self.cands`: the strongest local maxima of the
    /// smoothed band above `thr`), and per column the best one under the prediction's prior
    /// of width `sigma_p`, as `(u, v)` columns.
    fn candidates(
        &mut self,
        win: &Window,
        valid: &[bool],
        thr: f32,
        sigma_p: f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let (ua, n_cols, r, rows) = (win.ua, win.n_cols, win.r, win.rows);
        self.cands.clear();
        self.cands.resize(n_cols, [None; 3]);
        let mut best_u = Vec::with_capacity(n_cols);
        let mut best_v = Vec::with_capacity(n_cols);
        for (i, _) in valid.iter().enumerate().filter(|(_, ok)| **ok) {
            let col = &self.smooth[i * rows..(i + 1) * rows];
            let c = self.pred[i].round() as i64;
            let mut found: [Option<Cand>; 3] = [None; 3];
            let mut best: Option<(f32, f64)> = None;
            for d in 1..rows.saturating_sub(1) {
                let m = col[d];
                if m < thr || m < col[d - 1] || m < col[d + 1] {
                    continue;
                }
                let den = col[d - 1] - 2.0 * m + col[d + 1];
                let off = if den < 0.0 {
                    (0.5 * (col[d - 1] - col[d + 1]) / den).clamp(-0.5, 0.5) as f64
                } else {
                    0.0
                };
                let v = (c - r + d as i64) as f64 + off;
                let cand = Cand { v, strength: m };
                // Keep the three strongest.
                let mut slot = None;
                for (s, f) in found.iter().enumerate() {
                    if f.is_none_or(|x| x.strength < m) {
                        slot = Some(s);
                        break;
                    }
                }
                if let Some(s) = slot {
                    for t in (s + 1..3).rev() {
                        found[t] = found[t - 1];
                    }
                    found[s] = Some(cand);
                }
                let dz = (v - self.pred[i]) / sigma_p;
                let score = m * (-0.5 * dz * dz).exp() as f32;
                if best.is_none_or(|b| score > b.0) {
                    best = Some((score, v));
                }
            }
            self.cands[i] = found;
            if let Some((_, v)) = best {
                best_u.push(ua as f64 + i as f64);
                best_v.push(v);
            }
        }
        (best_u, best_v)
    }

    /// The candidate per column nearest to a guide, as `(u, candidate)`; `None` when the
    /// flexible guide cannot be fitted.
    ///
    /// Two guides for the re-selection. The flexible one is a curve through the best
    /// candidates. The smooth one is the prediction moved by a low-order displacement:
    /// between two analysed frames a conductor's shape changes by low-order modes along the
    /// span, while a neighbour that came into the band (a crossing sweeping along the image)
    /// is a displacement of tens of pixels over a stretch of columns, which the robust
    /// polynomial leaves out but the flexible curve may follow (a detour onto the neighbour,
    /// an ID switch). Where the view compresses a loop of a short span into a few columns
    /// (rapid deformation), the polynomial cannot follow the conductor itself and holds
    /// fewer candidates; the flexible guide is then taken.
    fn choose(
        &self,
        win: &Window,
        best_u: &[f64],
        best_v: &[f64],
        fit_range: [f64; 2],
        width_mem: f64,
    ) -> Option<Vec<(f64, Cand)>> {
        let (ua, n_cols) = (win.ua, win.n_cols);
        // The robust curve only guides the re-selection: a few hundred columns suffice.
        let thin = (best_u.len() / 400).max(1);
        let tu: Vec<f64> = best_u.iter().step_by(thin).copied().collect();
        let tv: Vec<f64> = best_v.iter().step_by(thin).copied().collect();
        let (curve0, _) = self.cfg.fit.fit_robust(&tu, &tv, fit_range, 3.0, 0.5, 6)?;
        let td: Vec<f64> = best_u
            .iter()
            .zip(best_v)
            .step_by(thin)
            .map(|(&u, &v)| v - self.pred[(u as u32 - ua) as usize])
            .collect();
        let disp = GUIDE_DISPLACEMENT
            .fit_robust(&tu, &td, fit_range, 3.0, 0.5, 6)
            .map(|d| d.0);
        // Re-select per column the candidate nearest to a guide.
        let tol = self.cfg.inlier_px.max(0.5 * width_mem);
        let select = |guide: &dyn Fn(usize) -> f64| {
            let mut sel: Vec<(f64, Cand)> = Vec::with_capacity(n_cols);
            for i in 0..n_cols {
                let target = guide(i);
                let mut pick: Option<Cand> = None;
                for c in self.cands[i].iter().flatten() {
                    if (c.v - target).abs() <= tol
                        && pick.is_none_or(|p| (c.v - target).abs() < (p.v - target).abs())
                    {
                        pick = Some(*c);
                    }
                }
                if let Some(c) = pick {
                    sel.push((ua as f64 + i as f64, c));
                }
            }
            sel
        };
        let flexible = |i: usize| curve0.eval(ua as f64 + i as f64);
        let guide = |i: usize| {
            let f = flexible(i);
            let Some(d) = &disp else {
                return f;
            };
            let s = self.pred[i] + d.eval(ua as f64 + i as f64);
            // Where the two part ways and the smooth one is on a line, the flexible one has
            // taken a detour.
            if (f - s).abs() > DETOUR_PX
                && self.cands[i]
                    .iter()
                    .flatten()
                    .any(|c| (c.v - s).abs() <= tol)
            {
                s
            } else {
                f
            }
        };
        Some(select(&guide))
    }

    /// The accepted frame's finding with its width measured, and the width this frame adds
    /// to the memory.
    fn measured(
        &self,
        luma: &LumaImage,
        curve: gallop_imgproc::curve::Curve,
        cols: Vec<(u32, f64)>,
        contrast: f32,
        expected: usize,
        width_mem: f64,
    ) -> (Found, f64) {
        let measured = measure_width(
            luma,
            &curve,
            &cols,
            self.polarity,
            width_mem,
            self.cfg.blur_px,
            SubRows {
                offsets: &self.sub_offsets,
                scale: &|u| self.sub_scale(u),
                width_at: &|u| self.width_at(u, width_mem),
            },
            self.half_depth.as_ref(),
        );
        // Too few edge samples (most of the conductor behind snow): this frame adds nothing
        // to the width; the remembered one stands.
        let (width, width_samples) = match &self.half_depth {
            Some(_) if measured.samples.len() < MIN_WIDTH_SAMPLES => (width_mem, Vec::new()),
            _ => (measured.width_px, measured.samples),
        };
        let found = Found {
            curve,
            cols,
            contrast,
            expected_cols: expected,
            width_samples,
        };
        (found, width)
    }
}
