//! The three-level scheme of the crate doc: clean-up, skeleton points, grouped local fits,
//! Z-score rejection of groups, the global fit and the resampling.

use crate::subpixel;
use crate::{Centreline, ContourConfig, ContourFailure, ZScore};
use gallop_capture::LumaImage;
use gallop_imgproc::columns::MaskColumns;
use gallop_imgproc::curve::CurveModel;
use gallop_imgproc::stats::{median_in_place, robust_sigma};
use image::GrayImage;

/// A skeleton point: column, centre row, and the run's length.
#[derive(Debug, Clone, Copy)]
struct Point {
    u: f64,
    v: f64,
    len: f64,
}

/// The centreline of `mask`, or `None` when the mask is not usable (see [`fit()`] for why).
/// `luma` is the frame's luma plane (`Frame::luma()`), used for the sub-pixel centre.
pub fn fit_centreline(
    mask: &GrayImage,
    luma: Option<&LumaImage>,
    cfg: &ContourConfig,
) -> Option<Centreline> {
    fit(mask, luma, cfg).ok()
}

/// The centreline of `mask`, or the reason there is none.
pub fn fit(
    mask: &GrayImage,
    luma: Option<&LumaImage>,
    cfg: &ContourConfig,
) -> Result<Centreline, ContourFailure> {
    let cols = MaskColumns::from_mask(mask);
    fit_columns(cols, luma, cfg)
}

/// As [`fit()`], for a mask already split into column runs (the occlusion stage has them).
pub fn fit_columns(
    cols: MaskColumns,
    luma: Option<&LumaImage>,
    cfg: &ContourConfig,
) -> Result<Centreline, ContourFailure> {
    fit_columns_with_prior(cols, &[], luma, cfg)
}

/// As [`fit_columns`], with extra centre points `prior_px` (`[u, v]`, increasing u) where
/// the conductor is hidden: the occlusion stage's curve prior across an occluded span. They
/// join the skeleton points as they are (no sub-pixel step: there is no conductor to see
/// there) and go through the same grouping and rejection.
pub fn fit_columns_with_prior(
    mut cols: MaskColumns,
    prior_px: &[[f64; 2]],
    luma: Option<&LumaImage>,
    cfg: &ContourConfig,
) -> Result<Centreline, ContourFailure> {
    cfg.validate().map_err(ContourFailure::Config)?;
    if cols.n_runs() == 0 && prior_px.is_empty() {
        return Err(ContourFailure::EmptyMask);
    }
    // Specks first (so that closing does not glue them on), then the closing across the
    // conductor, which also joins the sub-conductors of a bundle into one run per column: the
    // centreline of a bundle is its centre.
    cols.remove_small_components(cfg.min_component_px, cfg.min_component_frac);
    cols.close_vertical(cfg.close_gap_px);

    // Skeleton points, one per run.
    let polarity = match (cfg.subpixel, luma) {
        (true, Some(l)) => subpixel::polarity(&cols, l),
        _ => None,
    };
    let mut pts: Vec<Point> = Vec::with_capacity(cols.n_runs());
    for u in 0..cols.width() {
        for r in cols.column(u) {
            let v = match (polarity, luma) {
                (Some(sign), Some(l)) => subpixel::centre(l, u, *r, sign),
                _ => r.mid(),
            };
            pts.push(Point {
                u: u as f64,
                v,
                len: r.len() as f64,
            });
        }
    }
    let prior_columns = prior_px.len();
    if !prior_px.is_empty() {
        pts.extend(
            prior_px
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| Point {
                    u: p[0],
                    v: p[1],
                    len: 0.0,
                }),
        );
        pts.sort_by(|a, b| a.u.total_cmp(&b.u));
    }
    let columns = count_columns(&pts);
    if columns < cfg.min_columns {
        return Err(ContourFailure::TooFewColumns {
            columns,
            needed: cfg.min_columns,
        });
    }
    let u_lo = pts.first().map(|p| p.u).unwrap_or(0.0);
    let u_hi = pts.last().map(|p| p.u).unwrap_or(0.0);
    let range = [u_lo, u_hi.max(u_lo + 1.0)];

    // Below this scatter a point is never an outlier: mask centres are quantised to half a
    // pixel (a uniform error of sd 0.29 px); sub-pixel centres are good to a few hundredths.
    let sigma_floor = if polarity.is_some() { 0.1 } else { 0.3 };
    let n_all = pts.len();
    let mut groups_rejected = 0;
    if cfg.z_rejection {
        groups_rejected = reject_groups(&mut pts, range, sigma_floor, cfg);
    }
    let (u, v): (Vec<f64>, Vec<f64>) = pts.iter().map(|p| (p.u, p.v)).unzip();
    let (curve, keep) = if cfg.z_rejection {
        // The robust iterations on a few hundred points, then the inliers among all points
        // (by the robust curve and its scatter) in one last least-squares fit: the same
        // result as iterating on all of them, at a fraction of the cost.
        let thin = (u.len() / 400).max(1);
        let tu: Vec<f64> = u.iter().step_by(thin).copied().collect();
        let tv: Vec<f64> = v.iter().step_by(thin).copied().collect();
        let (rough, _) = cfg
            .global
            .fit_robust(&tu, &tv, range, cfg.z_threshold, sigma_floor, 8)
            .ok_or(ContourFailure::FitFailed)?;
        let resid: Vec<f64> = u.iter().zip(&v).map(|(&a, &b)| b - rough.eval(a)).collect();
        let limit = cfg.z_threshold * robust_sigma(&resid).max(sigma_floor);
        let keep: Vec<bool> = resid.iter().map(|r| r.abs() <= limit).collect();
        let w: Vec<f64> = keep.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();
        let c = cfg
            .global
            .fit(&u, &v, &w, range)
            .ok_or(ContourFailure::FitFailed)?;
        (c, keep)
    } else {
        let w = vec![1.0; u.len()];
        let c = cfg
            .global
            .fit(&u, &v, &w, range)
            .ok_or(ContourFailure::FitFailed)?;
        (c, vec![true; u.len()])
    };
    let kept: Vec<Point> = pts
        .iter()
        .zip(&keep)
        .filter(|(_, &k)| k)
        .map(|(p, _)| *p)
        .collect();
    let support_columns = count_columns(&kept);
    if support_columns < cfg.min_columns {
        return Err(ContourFailure::TooFewColumns {
            columns: support_columns,
            needed: cfg.min_columns,
        });
    }
    let ss: f64 = kept.iter().map(|p| (p.v - curve.eval(p.u)).powi(2)).sum();
    let residual_px = (ss / kept.len() as f64).sqrt();
    if residual_px > cfg.max_residual_px {
        return Err(ContourFailure::ResidualTooLarge {
            residual_px,
            limit_px: cfg.max_residual_px,
        });
    }
    let a = kept.first().map(|p| p.u).unwrap_or(u_lo);
    let b = kept.last().map(|p| p.u).unwrap_or(u_hi);
    let n_out = cfg.points;
    let points_px = (0..n_out)
        .map(|i| {
            let uu = a + (b - a) * i as f64 / (n_out - 1) as f64;
            [uu, curve.eval(uu)]
        })
        .collect();
    let mut lens: Vec<f64> = kept.iter().filter(|p| p.len > 0.0).map(|p| p.len).collect();
    let width_px = median_in_place(&mut lens);
    Ok(Centreline {
        points_px,
        residual_px,
        u_range_px: [a, b],
        support_columns,
        coverage: support_columns as f64 / (b - a + 1.0),
        prior_columns,
        groups_rejected,
        points_rejected: n_all - kept.len(),
        width_px,
        curve,
    })
}

fn count_columns(pts: &[Point]) -> usize {
    let mut n = 0;
    let mut last = f64::NAN;
    for p in pts {
        if p.u != last {
            n += 1;
            last = p.u;
        }
    }
    n
}

/// Local fits per group, point rejection inside each group, then Z-score rejection of whole
/// groups on residual, curvature and offset from a robust global fit. Returns the number of
/// groups removed; `pts` keeps the survivors.
fn reject_groups(
    pts: &mut Vec<Point>,
    range: [f64; 2],
    sigma_floor: f64,
    cfg: &ContourConfig,
) -> usize {
    let k = cfg.groups;
    let [a, b] = range;
    let width = (b - a + 1.0) / k as f64;
    let group_of = |u: f64| (((u - a) / width).floor().max(0.0) as usize).min(k - 1);
    let local = CurveModel::Polynomial {
        order: cfg.local_order,
    };
    // The robust global reference for the offset index. A few hundred points describe a
    // smooth curve as well as a thousand; thinning them keeps this fit cheap.
    let thin = (pts.len() / 400).max(1);
    let (u_all, v_all): (Vec<f64>, Vec<f64>) = pts.iter().step_by(thin).map(|p| (p.u, p.v)).unzip();
    let reference = cfg
        .global
        .fit_robust(&u_all, &v_all, range, cfg.z_threshold, sigma_floor, 8)
        .map(|(c, _)| c);

    #[derive(Clone, Copy)]
    struct Stat {
        resid: f64,
        curv: f64,
        offset: f64,
    }
    let mut keep_pt = vec![true; pts.len()];
    let mut stats: Vec<Option<Stat>> = vec![None; k];
    let mut start = 0;
    while start < pts.len() {
        let g = group_of(pts[start].u);
        let mut end = start;
        while end < pts.len() && group_of(pts[end].u) == g {
            end += 1;
        }
        let slice = &pts[start..end];
        if slice.len() >= cfg.local_order + 4 {
            let u: Vec<f64> = slice.iter().map(|p| p.u).collect();
            let v: Vec<f64> = slice.iter().map(|p| p.v).collect();
            let lo = u[0];
            let hi = u[u.len() - 1].max(lo + 1.0);
            if let Some((c, inl)) =
                local.fit_robust(&u, &v, [lo, hi], cfg.z_threshold, sigma_floor, 4)
            {
                let mut ss = 0.0;
                let mut n = 0;
                for (i, &ok) in inl.iter().enumerate() {
                    keep_pt[start + i] = ok;
                    if ok {
                        ss += (v[i] - c.eval(u[i])).powi(2);
                        n += 1;
                    }
                }
                let mid = 0.5 * (lo + hi);
                let offset = match &reference {
                    Some(r) => {
                        let mut d: Vec<f64> = u.iter().map(|&x| c.eval(x) - r.eval(x)).collect();
                        median_in_place(&mut d).abs()
                    }
                    None => 0.0,
                };
                stats[g] = Some(Stat {
                    resid: (ss / n.max(1) as f64).sqrt(),
                    curv: c.curvature(mid),
                    offset,
                });
            }
        }
        start = end;
    }
    // Z-scores across the groups that have statistics. Floors keep a perfect mask (MAD = 0)
    // from turning noise-level differences into huge scores.
    let valid: Vec<(usize, Stat)> = stats
        .iter()
        .enumerate()
        .filter_map(|(g, s)| s.map(|s| (g, s)))
        .collect();
    let mut bad = vec![false; k];
    if valid.len() >= 3 {
        let score = |xs: Vec<f64>, floor: f64| -> Vec<f64> {
            let (centre, spread) = match cfg.z_score {
                ZScore::Robust => {
                    let mut c = xs.clone();
                    (median_in_place(&mut c), robust_sigma(&xs))
                }
                ZScore::Classic => {
                    let n = xs.len() as f64;
                    let m = xs.iter().sum::<f64>() / n;
                    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
                    (m, var.sqrt())
                }
            };
            let s = spread.max(floor);
            xs.iter().map(|x| (x - centre) / s).collect()
        };
        let zr = score(valid.iter().map(|(_, s)| s.resid).collect(), 0.1);
        let zc = score(valid.iter().map(|(_, s)| s.curv).collect(), 2e-4);
        let zo = score(valid.iter().map(|(_, s)| s.offset).collect(), 0.3);
        for (i, (g, _)) in valid.iter().enumerate() {
            // A low residual or offset is good news; only the high side is an anomaly.
            if zr[i] > cfg.z_threshold || zc[i].abs() > cfg.z_threshold || zo[i] > cfg.z_threshold {
                bad[*g] = true;
            }
        }
    }
    let mut i = 0;
    pts.retain(|p| {
        let ok = keep_pt[i] && !bad[group_of(p.u)];
        i += 1;
        ok
    });
    bad.iter().filter(|&&x| x).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ContourConfig;
    use image::Luma;

    /// A mask of the band |v - f(u)| <= half_px over the columns in `cols`.
    fn band(
        w: u32,
        h: u32,
        f: impl Fn(f64) -> f64,
        half_px: f64,
        cols: std::ops::Range<u32>,
    ) -> GrayImage {
        let mut m = GrayImage::new(w, h);
        for u in cols {
            let c = f(u as f64);
            for v in 0..h {
                if (v as f64 - c).abs() <= half_px {
                    m.put_pixel(u, v, Luma([255]));
                }
            }
        }
        m
    }

    #[test]
    fn clean_band_gives_its_centre() {
        let f = |u: f64| 100.0 + 0.05 * u + 3e-4 * (u - 200.0).powi(2) / 4.0;
        let m = band(400, 200, f, 1.6, 0..400);
        let c = fit_centreline(&m, None, &ContourConfig::default()).unwrap();
        assert_eq!(c.points_px.len(), 200);
        assert!(c.points_px.windows(2).all(|p| p[1][0] > p[0][0]));
        // Mask quantisation alone: centres are within half a pixel.
        for p in &c.points_px {
            assert!((p[1] - f(p[0])).abs() < 0.5, "{p:?} vs {}", f(p[0]));
        }
        assert_eq!(c.groups_rejected, 0);
        assert!((c.coverage - 1.0).abs() < 1e-9);
        assert!(c.residual_px < 0.5);
        assert_eq!(c.width_px, 3.0);
    }

    #[test]
    fn an_attached_branch_is_rejected_and_a_speck_removed() {
        let f = |u: f64| 80.0 + 0.02 * u;
        let mut m = band(600, 160, f, 1.0, 0..600);
        // A branch leaving the conductor between columns 300 and 340.
        for u in 300..340u32 {
            let v = (f(u as f64) + 3.0 + 0.6 * (u - 300) as f64).round() as u32;
            for dv in 0..2 {
                m.put_pixel(u, v + dv, Luma([255]));
            }
        }
        m.put_pixel(100, 150, Luma([255]));
        let c = fit_centreline(&m, None, &ContourConfig::default()).unwrap();
        for p in &c.points_px {
            assert!((p[1] - f(p[0])).abs() < 0.6, "{p:?}");
        }
        assert!(c.points_rejected >= 30);
    }

    #[test]
    fn z_rejection_matters_for_a_branch() {
        // The ablation row "without Z-score rejection" is worse on the same mask.
        let f = |u: f64| 80.0 + 0.02 * u;
        let mut m = band(600, 200, f, 1.0, 0..600);
        for u in 300..360u32 {
            let v = (f(u as f64) + 3.0 + 1.0 * (u - 300) as f64).round() as u32;
            m.put_pixel(u, v, Luma([255]));
        }
        let err = |cfg: &ContourConfig| {
            let c = fit_centreline(&m, None, cfg).unwrap();
            c.points_px
                .iter()
                .map(|p| (p[1] - f(p[0])).abs())
                .fold(0.0, f64::max)
        };
        let with = err(&ContourConfig::default());
        let without = err(&ContourConfig {
            z_rejection: false,
            max_residual_px: 100.0,
            ..ContourConfig::default()
        });
        assert!(
            with < 0.6 && without > 2.0 * with,
            "with {with}, without {without}"
        );
    }

    #[test]
    fn occluded_third_is_bridged() {
        let f = |u: f64| 150.0 + 20.0 * (u / 640.0 * std::f64::consts::PI).sin();
        let mut m = band(640, 300, f, 1.2, 0..640);
        for u in 200..413 {
            for v in 0..300 {
                m.put_pixel(u, v, Luma([0]));
            }
        }
        let c = fit_centreline(&m, None, &ContourConfig::default()).unwrap();
        let worst = c
            .points_px
            .iter()
            .map(|p| (p[1] - f(p[0])).abs())
            .fold(0.0, f64::max);
        assert!(worst < 3.0, "worst {worst} px across a 33 % occlusion");
        assert!(c.coverage < 0.7);
        // With the occlusion stage's prior across the gap, the bridge is exact.
        let prior: Vec<[f64; 2]> = (200..413).map(|u| [u as f64, f(u as f64)]).collect();
        let cols = MaskColumns::from_mask(&m);
        let c = fit_columns_with_prior(cols, &prior, None, &ContourConfig::default()).unwrap();
        let worst = c
            .points_px
            .iter()
            .map(|p| (p[1] - f(p[0])).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.5, "worst {worst} px with the prior");
        assert_eq!(c.prior_columns, 213);
    }

    #[test]
    fn unusable_masks_say_why() {
        let cfg = ContourConfig::default();
        let empty = GrayImage::new(50, 50);
        assert_eq!(
            fit(&empty, None, &cfg).unwrap_err(),
            ContourFailure::EmptyMask
        );
        let short = band(50, 50, |_| 20.0, 1.0, 0..10);
        assert!(matches!(
            fit(&short, None, &cfg),
            Err(ContourFailure::TooFewColumns { columns: 10, .. })
        ));
        let bad = ContourConfig {
            groups: 1,
            ..ContourConfig::default()
        };
        assert!(
            matches!(fit(&short, None, &bad), Err(ContourFailure::Config(m)) if m.to_string().contains("groups"))
        );
    }
}
