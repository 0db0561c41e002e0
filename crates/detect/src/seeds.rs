//! Candidate line crossings along one image column.
//!
//! Every conductor crosses most columns of the frame, so a handful of columns holds a seed of
//! each. Along a column the detrended bar response ([`column_response`]) for each bar width
//! is averaged over a few neighbouring columns (a conductor runs across them; a snow flake
//! does not) and divided by its noise (from the frame's robust pixel noise); its peaks above
//! `seed_snr` are the candidates, strongest first. They are only candidates: adsorption and
//! tracing decide.

use crate::DetectConfig;
use gallop_imgproc::ridge::{column_response, pixel_noise, Bar, Polarity};
use gallop_imgproc::LumaImage;

/// A candidate line crossing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seed {
    /// Row, px.
    pub v_px: f64,
    /// Bar response in noise standard deviations.
    pub snr: f32,
    /// The bar width that gave it, px.
    pub width_px: f64,
    /// Dark or bright.
    pub polarity: Polarity,
    /// The slope `dv/du` along which the response is strongest.
    pub slope: f64,
}

/// Columns each side averaged with the seed column: a conductor runs straight over 25
/// columns, so their average is its response at 5 times the single column's signal-to-noise
/// (a phase at night is about 1 noise deviation on one column), while a flake or a twig is
/// diluted.
const HALF_COLS: i64 = 12;

/// The average is taken along digital lines of these slopes (steps of `1 / HALF_COLS`, so
/// that the ends are off by at most half a pixel): a sloping line averaged straight down the
/// columns would be smeared over rows.
const MAX_SLOPE: f64 = 1.0;

/// The standard deviation of 8-bit quantisation, in luma units (1 / 255 / sqrt 12).
const QUANTISATION_NOISE: f32 = 1.0 / (255.0 * 3.464_101_6);

/// A wide seed this many times stronger than a thin one within its width is the line there.
const WIDE_WINS: f32 = 2.0;

/// The candidates on column `u`, strongest first, at most `cfg.max_seeds_per_column`.
pub fn column_seeds(luma: &LumaImage, u: u32, cfg: &DetectConfig) -> Vec<Seed> {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let u = u as i64;
    // A compressed video has lost its sensor noise (the robust estimate goes to nothing,
    // and every ripple of cloud would be a seed): the 8-bit quantisation is the least noise a
    // frame holds.
    let noise =
        pixel_noise(luma, [(u - 24).max(0), 0, (u + 24).min(w - 1), h - 1]).max(QUANTISATION_NOISE);
    let cols: Vec<i64> = (u - HALF_COLS..=u + HALF_COLS)
        .filter(|c| (0..w).contains(c))
        .collect();
    let n = cols.len() as f32;
    let steps = (MAX_SLOPE * HALF_COLS as f64).round() as i64;
    // Thin and wide bars are searched apart: over cloud texture a wide bar's response at a
    // thin line's row can be the stronger one, and the thin line would be seeded as the
    // wide structure beside it.
    let thin = |width_px: f64| width_px <= cfg.adsorb.max_width_px;
    let mut best: [Vec<Option<Seed>>; 2] = [vec![None; h as usize], vec![None; h as usize]];
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut responses: Vec<Vec<f32>> = vec![Vec::new(); cols.len()];
    let mut acc = vec![0.0f32; h as usize];
    for polarity in [Polarity::Dark, Polarity::Bright] {
        for &width_px in &cfg.seed_widths_px {
            let bar = Bar::for_width(width_px);
            let per_col =
                noise * (1.0 / (2 * bar.half_inner + 1) as f32 + 1.0 / bar.side as f32).sqrt();
            let sigma = (per_col / n.sqrt()).max(1e-7);
            // Each column's response over the rows a line of the steepest slope can come
            // from, then the averages along each slope.
            let reach = steps;
            for (r, &c) in responses.iter_mut().zip(&cols) {
                column_response(
                    luma,
                    c as u32,
                    -reach,
                    h - 1 + reach,
                    bar,
                    polarity,
                    &mut scratch,
                    &mut out,
                );
                std::mem::swap(r, &mut out);
            }
            let class = &mut best[usize::from(!thin(width_px))];
            for k in -steps..=steps {
                let slope = k as f64 / HALF_COLS as f64;
                acc.iter_mut().for_each(|a| *a = 0.0);
                for (r, &c) in responses.iter().zip(&cols) {
                    let shift = reach + (slope * (c - u) as f64).round() as i64;
                    let row = &r[shift as usize..shift as usize + h as usize];
                    for (a, o) in acc.iter_mut().zip(row) {
                        *a += o;
                    }
                }
                for (v, a) in acc.iter().enumerate() {
                    let snr = a / n / sigma;
                    if class[v].is_none_or(|b| snr > b.snr) {
                        class[v] = Some(Seed {
                            v_px: v as f64,
                            snr,
                            width_px,
                            polarity,
                            slope,
                        });
                    }
                }
            }
        }
    }
    let [thin_best, wide_best] = best;
    let wide = peaks(&wide_best, cfg);
    let mut seeds = peaks(&thin_best, cfg);
    // A thin bar also answers at a wide wire's edges and in its texture: where a wide bar
    // answers across it far more strongly, the thin seed is the wide wire's.
    seeds.retain(|t| {
        !wide
            .iter()
            .any(|s| (s.v_px - t.v_px).abs() <= 0.5 * s.width_px + 1.0 && s.snr > WIDE_WINS * t.snr)
    });
    seeds.extend(wide);
    seeds.sort_by(|a, b| b.snr.total_cmp(&a.snr).then(a.v_px.total_cmp(&b.v_px)));
    seeds
}

/// Local maxima of the best response per row above the threshold, one per line (a peak
/// suppresses weaker ones within its bar's reach), strongest first.
fn peaks(best: &[Option<Seed>], cfg: &DetectConfig) -> Vec<Seed> {
    let mut cands: Vec<Seed> = best
        .iter()
        .flatten()
        .filter(|s| s.snr >= cfg.seed_snr)
        .copied()
        .collect();
    cands.sort_by(|a, b| b.snr.total_cmp(&a.snr).then(a.v_px.total_cmp(&b.v_px)));
    // The detrending lifts the sky beside a dark line into a bright one (and the reverse): a
    // seed of the other polarity within a bar's reach of a dark line is its ghost, as the
    // line measure's own ghost rule says. Dark lines win, as adsorption prefers them.
    let dark: Vec<Seed> = cands
        .iter()
        .filter(|s| s.polarity == Polarity::Dark)
        .copied()
        .collect();
    cands.retain(|s| {
        s.polarity == Polarity::Dark
            || dark.iter().all(|d| {
                let reach = Bar::for_width(s.width_px).reach() as f64 + d.width_px;
                (d.v_px - s.v_px).abs() > reach || d.snr < 0.5 * s.snr
            })
    });
    let mut out: Vec<Seed> = Vec::new();
    for c in cands {
        let clear = out
            .iter()
            .all(|s| (s.v_px - c.v_px).abs() > 3.0f64.max(0.6 * s.width_px.max(c.width_px)));
        if clear {
            out.push(c);
            if out.len() >= cfg.max_seeds_per_column {
                break;
            }
        }
    }
    out
}
