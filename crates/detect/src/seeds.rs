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
}

/// Columns each side averaged with the seed column.
const HALF_COLS: i64 = 4;

/// The candidates on column `u`, strongest first, at most `cfg.max_seeds_per_column`.
pub fn column_seeds(luma: &LumaImage, u: u32, cfg: &DetectConfig) -> Vec<Seed> {
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let u = u as i64;
    let noise = pixel_noise(luma, [(u - 24).max(0), 0, (u + 24).min(w - 1), h - 1]);
    let cols: Vec<u32> = (u - HALF_COLS..=u + HALF_COLS)
        .filter(|c| (0..w).contains(c))
        .map(|c| c as u32)
        .collect();
    let n = cols.len() as f32;
    let mut best: Vec<Option<Seed>> = vec![None; h as usize];
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut acc = vec![0.0f32; h as usize];
    for polarity in [Polarity::Dark, Polarity::Bright] {
        for &width_px in &cfg.seed_widths_px {
            let bar = Bar::for_width(width_px);
            let per_col =
                noise * (1.0 / (2 * bar.half_inner + 1) as f32 + 1.0 / bar.side as f32).sqrt();
            let sigma = (per_col / n.sqrt()).max(1e-7);
            acc.iter_mut().for_each(|a| *a = 0.0);
            for &c in &cols {
                column_response(luma, c, 0, h - 1, bar, polarity, &mut scratch, &mut out);
                for (a, o) in acc.iter_mut().zip(&out) {
                    *a += o;
                }
            }
            for (v, a) in acc.iter().enumerate() {
                let snr = a / n / sigma;
                if best[v].is_none_or(|b| snr > b.snr) {
                    best[v] = Some(Seed {
                        v_px: v as f64,
                        snr,
                        width_px,
                        polarity,
                    });
                }
            }
        }
    }
    peaks(&best, cfg)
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
