//! Amplitude: a window of several galloping cycles slides along each station's displacement;
//! in each window a fundamental-plus-harmonics model is fitted by least squares and its
//! peak-to-trough is the window's full amplitude (paper §3.6.3, "peak-to-trough maximum
//! difference" of the envelope over multiple cycles). The maximum over windows is the
//! station's amplitude, the maximum over stations the conductor's, with where and when.
//!
//! Why a fitted model rather than the raw max - min: raw extremes of a noisy series are biased
//! up by the noise (about 2-3 σ for a few hundred samples); the model's extremes average the
//! noise over the window. Harmonics (a two-loop component, a non-sinusoidal trajectory) are
//! kept so the model's peak-to-trough is that of the real waveform, and a linear term absorbs
//! a slow drift of the mean without counting it as galloping.

use crate::series::Displacement;
use nalgebra::{DMatrix, DVector};

/// Settings of the amplitude scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AmplitudeOptions {
    /// Window length in galloping periods.
    pub window_cycles: f64,
    /// Harmonics in the window model (1 = a pure sinusoid).
    pub harmonics: usize,
    /// A window with more than this fraction of gap samples at a station is skipped there.
    pub max_gap_fraction: f64,
}

impl Default for AmplitudeOptions {
    fn default() -> Self {
        AmplitudeOptions {
            window_cycles: 3.0,
            harmonics: 3,
            max_gap_fraction: 0.1,
        }
    }
}

/// Phases at which a window's model is evaluated for its extremes; with a parabola through
/// the three samples around each extreme, 64 per period leave an error below 1e-5 of the
/// amplitude (the parabola is exact to second order; the error is the fourth-order term).
const PHASES: usize = 64;

/// One window of the scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// First sample.
    pub start: usize,
    /// Number of samples.
    pub len: usize,
    /// Model frequency in this window, Hz.
    pub frequency_hz: f64,
}

/// The scan's result for a set of stations.
#[derive(Debug, Clone, PartialEq)]
pub struct AmplitudeScan {
    /// The windows.
    pub windows: Vec<Window>,
    /// `per_window[i][w]`: peak-to-trough at the i-th scanned station in window w (`None`
    /// where the window had too many gaps there).
    pub per_window: Vec<Vec<Option<f64>>>,
    /// The stations scanned (indices into the displacement's stations).
    pub stations: Vec<usize>,
}

impl AmplitudeScan {
    /// Largest amplitude of each scanned station and the window it came from.
    pub fn station_maxima(&self) -> Vec<Option<(f64, usize)>> {
        self.per_window
            .iter()
            .map(|row| {
                row.iter()
                    .enumerate()
                    .filter_map(|(w, a)| a.map(|a| (a, w)))
                    .max_by(|a, b| a.0.total_cmp(&b.0))
            })
            .collect()
    }

    /// The scan with each window's along-span profile replaced by a least-squares polynomial
    /// in x (Legendre, `degree`, stations normalised to [-1, 1]) fitted to it.
    ///
    /// Why: each station's window amplitude carries the noise of its own centreline points,
    /// and the maximum over a few hundred noisy stations reads high by two to three of their
    /// standard deviations. Galloping mode shapes are smooth along the span (a half sine per
    /// loop, and only part of a loop is in view), so a low-order fit keeps the shape and
    /// averages the noise across stations before the maximum is taken. Windows with too few
    /// stations for the fit are kept as they are.
    pub fn smoothed(&self, x_m: &[f64], degree: usize) -> AmplitudeScan {
        let xs: Vec<f64> = self.stations.iter().map(|&k| x_m[k]).collect();
        let (lo, hi) = (
            xs.iter().copied().fold(f64::INFINITY, f64::min),
            xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        let norm = |x: f64| {
            if hi > lo {
                2.0 * (x - lo) / (hi - lo) - 1.0
            } else {
                0.0
            }
        };
        let basis: Vec<Vec<f64>> = xs
            .iter()
            .map(|x| crate::model::legendre(norm(*x), degree))
            .collect();
        let mut per_window = self.per_window.clone();
        // `w` indexes the inner (window) dimension of the station-major table.
        #[allow(clippy::needless_range_loop)]
        for w in 0..self.windows.len() {
            let rows: Vec<usize> = (0..xs.len())
                .filter(|&i| self.per_window[i][w].is_some())
                .collect();
            if rows.len() < degree + 3 {
                continue;
            }
            let a = DMatrix::from_fn(rows.len(), degree + 1, |r, c| basis[rows[r]][c]);
            let y = DVector::from_iterator(
                rows.len(),
                rows.iter()
                    .map(|&i| self.per_window[i][w].expect("filtered")),
            );
            let Some(chol) = (a.transpose() * &a).cholesky() else {
                continue;
            };
            let coef = chol.solve(&(a.transpose() * y));
            for i in 0..xs.len() {
                let v: f64 = basis[i].iter().zip(coef.iter()).map(|(b, c)| b * c).sum();
                per_window[i][w] = Some(v);
            }
        }
        AmplitudeScan {
            windows: self.windows.clone(),
            per_window,
            stations: self.stations.clone(),
        }
    }

    /// The overall maximum: `(amplitude, index into stations, window)`.
    pub fn maximum(&self) -> Option<(f64, usize, usize)> {
        self.station_maxima()
            .into_iter()
            .enumerate()
            .filter_map(|(i, m)| m.map(|(a, w)| (a, i, w)))
            .max_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// The window layout for a series of `n` samples at `fs_hz`, frequency given per time.
pub fn windows(
    n: usize,
    fs_hz: f64,
    frequency_at: &dyn Fn(f64) -> f64,
    opts: &AmplitudeOptions,
) -> Vec<Window> {
    let f_mid = frequency_at(n as f64 / 2.0 / fs_hz);
    let len = ((opts.window_cycles * fs_hz / f_mid).round() as usize).clamp(8.min(n), n);
    let stride = ((fs_hz / (4.0 * f_mid)).round() as usize).max(1);
    let mut starts: Vec<usize> = (0..)
        .map(|k| k * stride)
        .take_while(|s| s + len <= n)
        .collect();
    if starts.last().is_some_and(|s| s + len < n) {
        starts.push(n - len);
    }
    starts
        .into_iter()
        .map(|start| Window {
            start,
            len,
            frequency_hz: frequency_at((start as f64 + len as f64 / 2.0) / fs_hz),
        })
        .collect()
}

/// Least-squares projector of one window: rows give the harmonic coefficients
/// `[a1, b1, a2, b2, ...]` from the samples (the constant and trend rows are dropped).
fn projector(len: usize, fs_hz: f64, f_hz: f64, harmonics: usize) -> Option<DMatrix<f64>> {
    let p = 2 + 2 * harmonics;
    if len <= p {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(len, p);
    let mid = (len as f64 - 1.0) / 2.0;
    for j in 0..len {
        let tau = (j as f64 - mid) / fs_hz;
        a[(j, 0)] = 1.0;
        a[(j, 1)] = tau;
        for h in 1..=harmonics {
            let ph = 2.0 * std::f64::consts::PI * h as f64 * f_hz * tau;
            a[(j, 2 * h)] = ph.cos();
            a[(j, 2 * h + 1)] = ph.sin();
        }
    }
    let ata = a.transpose() * &a;
    let inv = ata.try_inverse()?;
    let full = inv * a.transpose();
    Some(full.rows(2, 2 * harmonics).into_owned())
}

/// Peak-to-trough of `Σ a_h cos(hφ) + b_h sin(hφ)` over one period.
fn peak_to_trough(coef: &DVector<f64>, basis: &DMatrix<f64>) -> f64 {
    let v = basis * coef;
    let n = v.len();
    let (mut imax, mut imin) = (0, 0);
    for i in 1..n {
        if v[i] > v[imax] {
            imax = i;
        }
        if v[i] < v[imin] {
            imin = i;
        }
    }
    // Vertex of the parabola through the extreme sample and its (periodic) neighbours.
    let vertex = |i: usize| {
        let (a, b, c) = (v[(i + n - 1) % n], v[i], v[(i + 1) % n]);
        let den = a - 2.0 * b + c;
        if den.abs() < 1e-300 {
            b
        } else {
            b - (c - a) * (c - a) / (8.0 * den)
        }
    };
    vertex(imax) - vertex(imin)
}

/// Scans the given stations (indices into `d.stations_x_m`) with the given windows.
pub fn scan(
    d: &Displacement,
    stations: &[usize],
    windows: &[Window],
    opts: &AmplitudeOptions,
) -> AmplitudeScan {
    let h = opts.harmonics.max(1);
    let basis = DMatrix::from_fn(PHASES, 2 * h, |m, c| {
        let phi = 2.0 * std::f64::consts::PI * m as f64 / PHASES as f64;
        let order = (c / 2 + 1) as f64;
        if c % 2 == 0 {
            (order * phi).cos()
        } else {
            (order * phi).sin()
        }
    });
    // Windows of equal length and frequency share a projector (the common steady case).
    type Key = (usize, u64);
    let mut cache: Vec<(Key, Option<DMatrix<f64>>)> = Vec::new();
    let mut proj_of = |w: &Window| -> Option<DMatrix<f64>> {
        let key = (w.len, w.frequency_hz.to_bits());
        if let Some((_, p)) = cache.iter().find(|(k, _)| *k == key) {
            return p.clone();
        }
        let p = projector(w.len, d.grid.fs_hz, w.frequency_hz, h);
        cache.push((key, p.clone()));
        p
    };
    let projectors: Vec<Option<DMatrix<f64>>> = windows.iter().map(&mut proj_of).collect();
    let per_window = stations
        .iter()
        .map(|&k| {
            let z = &d.motion_m[k];
            let gap = &d.gap[k];
            windows
                .iter()
                .zip(&projectors)
                .map(|(w, p)| {
                    let p = p.as_ref()?;
                    let gaps = gap[w.start..w.start + w.len].iter().filter(|g| **g).count();
                    if gaps as f64 > opts.max_gap_fraction * w.len as f64 {
                        return None;
                    }
                    let seg = DVector::from_column_slice(&z[w.start..w.start + w.len]);
                    Some(peak_to_trough(&(p * seg), &basis))
                })
                .collect()
        })
        .collect();
    AmplitudeScan {
        windows: windows.to_vec(),
        per_window,
        stations: stations.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::series::TimeGrid;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn displacement(
        fs: f64,
        n: usize,
        mut f: impl FnMut(usize, f64) -> f64,
        stations: usize,
    ) -> Displacement {
        let grid = TimeGrid {
            t0_s: 0.0,
            fs_hz: fs,
            len: n,
        };
        Displacement {
            stations_x_m: (0..stations).map(|k| k as f64).collect(),
            grid,
            motion_m: (0..stations)
                .map(|k| (0..n).map(|j| f(k, j as f64 / fs)).collect())
                .collect(),
            static_z_m: vec![0.0; stations],
            gap: vec![vec![false; n]; stations],
            outside_share: vec![0.0; stations],
        }
    }

    #[test]
    fn pure_sine_of_known_amplitude() {
        // Full amplitude 2.0 m (peak-to-trough) at 0.5 Hz, largest at station 3.
        let d = displacement(
            12.5,
            250,
            |k, t| {
                let shape = [0.2, 0.6, 0.9, 1.0, 0.8][k];
                shape * (2.0 * std::f64::consts::PI * 0.5 * t + 0.3).sin()
            },
            5,
        );
        let opts = AmplitudeOptions::default();
        let w = windows(250, 12.5, &|_| 0.5, &opts);
        assert!(w.len() > 10 && w.iter().all(|w| w.len == 75));
        let s = scan(&d, &[0, 1, 2, 3, 4], &w, &opts);
        let (a, i, _) = s.maximum().unwrap();
        assert!((a - 2.0).abs() < 1e-6, "{a}");
        assert_eq!(i, 3);
        let m = s.station_maxima();
        assert!((m[0].unwrap().0 - 0.4).abs() < 1e-6);
    }

    #[test]
    fn harmonics_and_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.05).unwrap();
        let fs = 25.0;
        let f = 0.37;
        let truth_wave = |t: f64| {
            let p = 2.0 * std::f64::consts::PI * f * t;
            p.sin() + 0.15 * (2.0 * p + 0.5).sin()
        };
        // Exact peak-to-trough of the waveform.
        let want = {
            let v: Vec<f64> = (0..10000)
                .map(|i| truth_wave(i as f64 / 10000.0 / f))
                .collect();
            v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
        };
        let d = displacement(fs, 500, |_, t| truth_wave(t) + noise.sample(&mut rng), 1);
        let opts = AmplitudeOptions::default();
        let w = windows(500, fs, &|_| f, &opts);
        let (a, _, _) = scan(&d, &[0], &w, &opts).maximum().unwrap();
        // The raw max - min of the noisy samples is biased up by several noise sigmas.
        let raw = d.motion_m[0].iter().copied().fold(f64::MIN, f64::max)
            - d.motion_m[0].iter().copied().fold(f64::MAX, f64::min);
        assert!((a - want).abs() < 0.05, "{a} vs {want}");
        assert!(raw - want > 0.1, "raw {raw}");
    }

    #[test]
    fn growth_is_followed_by_the_windows() {
        let fs = 10.0;
        let d = displacement(
            fs,
            300,
            |_, t| (1.0 + 0.05 * t) * (2.0 * std::f64::consts::PI * 0.5 * t).sin(),
            1,
        );
        let opts = AmplitudeOptions::default();
        let w = windows(300, fs, &|_| 0.5, &opts);
        let s = scan(&d, &[0], &w, &opts);
        let first = s.per_window[0][0].unwrap();
        let last = s.per_window[0].last().unwrap().unwrap();
        assert!(last > first * 1.5, "{first} -> {last}");
        // The last window is centred 3 s before the end: amplitude there 2 (1 + 0.05 * 27).
        assert!((last - 2.0 * (1.0 + 0.05 * 27.0)).abs() < 0.15, "{last}");
    }

    #[test]
    fn smoothing_along_the_span_removes_the_maximum_bias() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let noise = Normal::new(0.0, 0.02).unwrap();
        let k = 200;
        // A half-sine mode, 2.0 m at its peak (x = 0), seen over ±30 m of a 300 m span.
        let xs: Vec<f64> = (0..k)
            .map(|i| -30.0 + 60.0 * i as f64 / (k - 1) as f64)
            .collect();
        let mut d = displacement(
            12.5,
            250,
            |kk, t| {
                let shape = (std::f64::consts::PI * (xs[kk] + 150.0) / 300.0).sin();
                shape * (2.0 * std::f64::consts::PI * 0.5 * t).sin() + noise.sample(&mut rng)
            },
            k,
        );
        d.stations_x_m = xs.clone();
        let opts = AmplitudeOptions::default();
        let w = windows(250, 12.5, &|_| 0.5, &opts);
        let all: Vec<usize> = (0..k).collect();
        let raw = scan(&d, &all, &w, &opts);
        let (a_raw, _, _) = raw.maximum().unwrap();
        let (a_s, i, _) = raw.smoothed(&d.stations_x_m, 4).maximum().unwrap();
        assert!(a_raw - 2.0 > 0.01, "raw maximum reads high: {a_raw}");
        assert!((a_s - 2.0).abs() < 0.006, "smoothed {a_s}");
        assert!(
            xs[raw.stations[i]].abs() < 8.0,
            "peak station {}",
            xs[raw.stations[i]]
        );
    }

    #[test]
    fn gappy_windows_are_skipped() {
        let mut d = displacement(10.0, 200, |_, t| (t * 3.0).sin(), 1);
        for j in 0..200 {
            d.gap[0][j] = j < 120;
        }
        let opts = AmplitudeOptions::default();
        let w = windows(200, 10.0, &|_| 0.5, &opts);
        let s = scan(&d, &[0], &w, &opts);
        assert!(s.per_window[0][0].is_none());
        assert!(s.per_window[0].last().unwrap().is_some());
    }
}
