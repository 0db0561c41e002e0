//! Frequency: Hann-windowed FFT, the dominant peak in the galloping band refined below the bin
//! width, harmonics, and an amplitude spectrum for the plot (paper §3.6.3).
//!
//! The paper's resolution argument (`Δf = f_s / N`, 0.02 Hz at 10 fps × 500 frames) is the
//! spacing of FFT bins, not a limit on locating one peak: for a single tone the maximum of the
//! windowed DTFT is an unbiased frequency estimate whose spread is set by the noise, far below
//! the bin. So the peak is found on a zero-padded FFT (×8) and then refined by maximising the
//! windowed DTFT power (summed over the most-moving stations) with a golden-section search
//! inside ±1 bin, where the Hann main lobe (±2 bins) is unimodal.

use crate::series::{detrend, forward_plan};
use serde::{Deserialize, Serialize};

/// The Hann window of length `n` (symmetric, as numpy's `hanning`).
pub fn hann(n: usize) -> Vec<f64> {
    if n < 2 {
        return vec![1.0; n];
    }
    (0..n)
        .map(|j| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * j as f64 / (n - 1) as f64).cos())
        .collect()
}

/// Windowed DTFT of `x` at `f_hz`: `Σ w_j x_j e^{-2πi f j / fs}` as (re, im).
pub fn dtft(x: &[f64], w: &[f64], fs_hz: f64, f_hz: f64) -> (f64, f64) {
    let step = -2.0 * std::f64::consts::PI * f_hz / fs_hz;
    let (sin_s, cos_s) = step.sin_cos();
    let (mut c, mut s) = (1.0f64, 0.0f64);
    let (mut re, mut im) = (0.0, 0.0);
    for (j, (xi, wi)) in x.iter().zip(w).enumerate() {
        let v = xi * wi;
        re += v * c;
        im += v * s;
        // Rotate the phasor; renormalise now and then against rounding drift.
        let nc = c * cos_s - s * sin_s;
        s = c * sin_s + s * cos_s;
        c = nc;
        if j % 256 == 255 {
            let r = c.hypot(s);
            c /= r;
            s /= r;
        }
    }
    (re, im)
}

/// Amplitude of a sinusoid at `f_hz` in `x` from the Hann-windowed DTFT (`2 |X| / Σ w`).
pub fn tone_amplitude(x: &[f64], w: &[f64], fs_hz: f64, f_hz: f64) -> f64 {
    let (re, im) = dtft(x, w, fs_hz, f_hz);
    2.0 * re.hypot(im) / w.iter().sum::<f64>()
}

/// A spectral peak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Refined frequency, Hz.
    pub frequency_hz: f64,
    /// Peak power over the median power of the band (a signal-to-noise figure).
    pub prominence: f64,
}

/// Why no dominant peak was found.
#[derive(Debug, Clone, PartialEq)]
pub enum PeakError {
    /// The band is empty at this rate and length.
    EmptyBand {
        /// The searchable band, Hz.
        band_hz: [f64; 2],
    },
    /// The best peak does not stand out.
    NotProminent {
        /// Its frequency, Hz.
        frequency_hz: f64,
        /// Its prominence.
        prominence: f64,
    },
}

/// Zero-padded Hann power spectrum of each series, summed; returns (df, power).
fn summed_power(series: &[&[f64]], pad: usize) -> (usize, Vec<f64>) {
    let n = series[0].len();
    let m = (n * pad).next_multiple_of(2);
    let w = hann(n);
    let fft = forward_plan(m);
    let mut spec = fft.make_output_vec();
    let mut power = vec![0.0; spec.len()];
    let mut buf = vec![0.0; m];
    for s in series {
        let d = detrend(s);
        buf.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..n {
            buf[j] = d[j] * w[j];
        }
        fft.process(&mut buf, &mut spec)
            .expect("sizes from the plan");
        for (p, c) in power.iter_mut().zip(&spec) {
            *p += c.norm_sqr();
        }
    }
    (m, power)
}

/// The dominant frequency of a set of equally long series (the stations of one conductor):
/// coarse peak of the summed zero-padded Hann power in `band_hz`, refined on the summed
/// windowed DTFT power. `min_prominence` is the least peak/median power ratio accepted.
pub fn dominant(
    series: &[&[f64]],
    fs_hz: f64,
    band_hz: [f64; 2],
    min_prominence: f64,
) -> Result<Peak, PeakError> {
    let n = series[0].len();
    let (m, power) = summed_power(series, 8);
    let df = fs_hz / m as f64;
    let bin = fs_hz / n as f64;
    // Below ~1.5 bins the mean removal and the window's main lobe dominate.
    let lo = band_hz[0].max(1.5 * bin);
    let hi = band_hz[1].min(0.98 * fs_hz / 2.0);
    let (i0, i1) = ((lo / df).ceil() as usize, (hi / df).floor() as usize);
    if i1 <= i0 || i1 >= power.len() {
        return Err(PeakError::EmptyBand { band_hz: [lo, hi] });
    }
    let band = &power[i0..=i1];
    let (imax, pmax) = band
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, p)| (i + i0, *p))
        .expect("non-empty band");
    let mut sorted = band.to_vec();
    sorted.sort_by(f64::total_cmp);
    let med = sorted[sorted.len() / 2].max(1e-300);
    let prominence = pmax / med;
    let coarse = imax as f64 * df;
    if prominence.is_nan() || prominence < min_prominence {
        return Err(PeakError::NotProminent {
            frequency_hz: coarse,
            prominence,
        });
    }
    let f = refine(series, fs_hz, coarse, bin);
    Ok(Peak {
        frequency_hz: f,
        prominence,
    })
}

/// Golden-section maximum of the summed windowed DTFT power within `f0 ± half_width_hz`.
pub fn refine(series: &[&[f64]], fs_hz: f64, f0: f64, half_width_hz: f64) -> f64 {
    let n = series[0].len();
    let w = hann(n);
    let detrended: Vec<Vec<f64>> = series.iter().map(|s| detrend(s)).collect();
    let power = |f: f64| -> f64 {
        detrended
            .iter()
            .map(|s| {
                let (re, im) = dtft(s, &w, fs_hz, f);
                re * re + im * im
            })
            .sum()
    };
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = ((f0 - half_width_hz).max(1e-6), f0 + half_width_hz);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (power(c), power(d));
    for _ in 0..60 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = power(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = power(d);
        }
        if b - a < 1e-9 * f0.max(1e-3) {
            break;
        }
    }
    0.5 * (a + b)
}

/// One harmonic of the dominant frequency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Harmonic {
    /// Harmonic number (2 = twice the fundamental).
    pub order: u32,
    /// Refined frequency, Hz.
    pub frequency_hz: f64,
    /// Sinusoid amplitude (half of its peak-to-trough), metres.
    pub amplitude_m: f64,
    /// Amplitude relative to the fundamental's.
    pub relative: f64,
}

/// Harmonics 2..=`max_order` of `f0` below 0.98 × Nyquist, on one series.
pub fn harmonics(x: &[f64], fs_hz: f64, f0: f64, max_order: u32) -> Vec<Harmonic> {
    let n = x.len();
    let w = hann(n);
    let d = detrend(x);
    let bin = fs_hz / n as f64;
    let a1 = tone_amplitude(&d, &w, fs_hz, f0).max(1e-300);
    (2..=max_order)
        .filter(|h| *h as f64 * f0 < 0.98 * fs_hz / 2.0)
        .map(|h| {
            let fh = refine(&[x], fs_hz, h as f64 * f0, bin);
            let a = tone_amplitude(&d, &w, fs_hz, fh);
            Harmonic {
                order: h,
                frequency_hz: fh,
                amplitude_m: a,
                relative: a / a1,
            }
        })
        .collect()
}

/// Amplitude spectrum for the plot: frequencies and sinusoid amplitudes (metres) of the
/// zero-padded Hann FFT from 0 to `max_hz`, at most `max_points` points (decimated by taking
/// the maximum of each group so peaks survive).
pub fn amplitude_spectrum(
    x: &[f64],
    fs_hz: f64,
    max_hz: f64,
    max_points: usize,
) -> (Vec<f64>, Vec<f64>) {
    let n = x.len();
    let (m, power) = summed_power(&[x], 4);
    let wsum: f64 = hann(n).iter().sum();
    let df = fs_hz / m as f64;
    let last = ((max_hz.min(fs_hz / 2.0)) / df).floor() as usize;
    let last = last.min(power.len() - 1);
    let group = (last + 1).div_ceil(max_points.max(1)).max(1);
    let mut f = Vec::new();
    let mut a = Vec::new();
    let mut i = 0;
    while i <= last {
        let end = (i + group).min(last + 1);
        let (k, p) = (i..end)
            .map(|k| (k, power[k]))
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .expect("non-empty group");
        f.push(k as f64 * df);
        a.push(2.0 * p.sqrt() / wsum);
        i = end;
    }
    (f, a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn tone(n: usize, fs: f64, f: f64, a: f64, phase: f64) -> Vec<f64> {
        (0..n)
            .map(|j| a * (2.0 * std::f64::consts::PI * f * j as f64 / fs + phase).sin())
            .collect()
    }

    #[test]
    fn sub_bin_frequency_of_a_pure_sine() {
        // 10 fps x 500 frames: the paper's 0.02 Hz bins; the estimate must do far better.
        for f in [0.37, 0.5, 0.5131, 0.74, 1.9] {
            let x = tone(500, 10.0, f, 1.0, 0.4);
            let p = dominant(&[&x], 10.0, [0.05, 5.0], 10.0).unwrap();
            assert!((p.frequency_hz - f).abs() < 2e-4, "{f}: {}", p.frequency_hz);
            let w = hann(500);
            let a = tone_amplitude(&x, &w, 10.0, p.frequency_hz);
            assert!((a - 1.0).abs() < 0.01, "amplitude {a}");
        }
    }

    #[test]
    fn noisy_sine_and_harmonics() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise = Normal::new(0.0, 0.05).unwrap();
        let fs = 12.5;
        let mut x = tone(300, fs, 0.45, 1.0, 0.0);
        for (j, v) in x.iter_mut().enumerate() {
            *v += 0.2 * (2.0 * std::f64::consts::PI * 0.9 * j as f64 / fs + 0.5).sin()
                + noise.sample(&mut rng);
        }
        let p = dominant(&[&x], fs, [0.05, 5.0], 10.0).unwrap();
        assert!((p.frequency_hz - 0.45).abs() < 0.003, "{}", p.frequency_hz);
        let h = harmonics(&x, fs, p.frequency_hz, 5);
        assert_eq!(h[0].order, 2);
        assert!((h[0].frequency_hz - 0.9).abs() < 0.01);
        assert!((h[0].relative - 0.2).abs() < 0.03, "{:?}", h[0]);
        assert!(h[1].relative < 0.05);
        // Orders above 0.98 x Nyquist (6.125 Hz) are not listed.
        assert!(h.iter().all(|k| k.frequency_hz < 6.2));
    }

    #[test]
    fn noise_alone_has_no_dominant_peak() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let noise = Normal::new(0.0, 1.0).unwrap();
        let x: Vec<f64> = (0..500).map(|_| noise.sample(&mut rng)).collect();
        assert!(matches!(
            dominant(&[&x], 25.0, [0.05, 5.0], 30.0),
            Err(PeakError::NotProminent { .. })
        ));
        assert!(matches!(
            dominant(&[&x], 0.08, [0.05, 5.0], 30.0),
            Err(PeakError::EmptyBand { .. })
        ));
    }

    #[test]
    fn spectrum_series_peaks_at_the_tone() {
        let x = tone(400, 25.0, 0.6, 0.75, 0.0);
        let (f, a) = amplitude_spectrum(&x, 25.0, 5.0, 300);
        assert!(f.len() <= 300 && *f.last().unwrap() <= 5.0);
        let (i, amax) = a
            .iter()
            .enumerate()
            .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
        assert!((f[i] - 0.6).abs() < 0.05);
        assert!((amax - 0.75).abs() < 0.05, "{amax}");
    }
}
