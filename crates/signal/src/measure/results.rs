//! The results of one conductor: track, stations, frequency, amplitude, stationarity and
//! the displacement series, with their intervals.

use super::conductor::{lost_spans, variance, Conductor, Data};
use super::freq_budget::corrected;
use super::replicates::{Ctx, Propagation, FLOOR_HZ, FLOOR_M};
use crate::adf::adfuller;
use crate::quantity::{NotMeasurable, Quantity, Reason};
use crate::result::*;
use crate::spectrum;
use crate::uncertainty::{EffectiveSigmas, FirstOrder};
use gallop_geometry::ClipGeometry;

/// What turning the nominal analysis and the runs into results reads.
pub(super) struct Report<'a> {
    pub(super) geo: &'a ClipGeometry,
    pub(super) ctx: &'a Ctx<'a>,
    pub(super) sigmas: &'a EffectiveSigmas,
    pub(super) runs: &'a Propagation,
}

impl Report<'_> {
    /// Conductor `c`'s results and its centreline jitter in pixels (at the amplitude station,
    /// from the residuals; `None` without data or a local scale). Warnings go to `warnings`
    /// in the order the report lists them.
    pub(super) fn conductor(
        &self,
        c: usize,
        cond: &Conductor,
        warnings: &mut Vec<String>,
    ) -> (ConductorResult, Option<f64>) {
        let (geo, input, cfg, grid) = (self.geo, self.ctx.input, self.ctx.cfg, self.ctx.grid);
        let times = input.frame_times_s;
        let plane = Some(geo.report().planes[c].clone());
        let track = TrackSummary {
            frames: times.len(),
            mapped: cond.mapped_count,
            mapped_fraction: cond.mapped_count as f64 / times.len() as f64,
            lost_s: lost_spans(&cond.mapped, times),
        };
        let first_frame = cond.mapped.iter().position(|m| m.is_some());
        let d = match &cond.data {
            Err(nm) => {
                let result = ConductorResult {
                    conductor: c,
                    plane,
                    track,
                    stations: None,
                    amplitude: Quantity::NotMeasurable(nm.clone()),
                    frequency: Quantity::NotMeasurable(nm.clone()),
                    stationarity: Quantity::NotMeasurable(nm.clone()),
                    displacement: None,
                    quality: crate::quality::Quality::new(&crate::quality::CONDUCTOR_VALUES),
                };
                return (result, None);
            }
            Ok(d) => d,
        };
        let stations = Some(StationGrid {
            first_x_m: d.disp.stations_x_m[0],
            last_x_m: *d.disp.stations_x_m.last().expect("stations"),
            count: d.disp.stations_x_m.len(),
        });
        let k_amp = d.amp.as_ref().map_or(d.ref_idx[0], |a| a.2);
        let x_amp = d.disp.stations_x_m[k_amp];
        // Jitter in pixels at the amplitude station: residual scatter over the local scale.
        let scale_px = first_frame.and_then(|f| {
            let px = self.station(c, first_frame, x_amp).pixel_first_frame?;
            geo.vertical_scale_m_per_px(c, f, px)
        });
        let sub = self.ctx.subs[c].as_ref().expect("data implies sub");
        let kpos = d
            .subset
            .iter()
            .position(|s| *s == k_amp)
            .expect("in subset");
        let res = &sub.residual[kpos];
        let res_sigma_m = (variance(res)).sqrt() * sub.scale;
        let jitter_px = scale_px.map(|s| res_sigma_m / s);
        let sigma_px = cfg.noise.pixel_sigma_px.or(jitter_px).unwrap_or(0.0);

        let frequency = self.frequency(c, d, k_amp, res_sigma_m, warnings);
        let amplitude = self.amplitude(c, d, first_frame, scale_px, sigma_px);
        let stationarity = self.stationarity(c, d, k_amp, warnings);
        if let Ok(fi) = &d.freq {
            if fi.drifting {
                warnings.push(format!(
                    "conductor {c}: the frequency drifts over the clip ({:.3} -> {:.3} Hz in the sub-windows); the amplitude windows follow it",
                    fi.windows.first().map_or(0.0, |w| w.frequency_hz),
                    fi.windows.last().map_or(0.0, |w| w.frequency_hz)
                ));
            }
        }

        let displacement = Some(DisplacementSeries {
            station_x_m: x_amp,
            t_s: (0..grid.len).map(|j| grid.t(j)).collect(),
            displacement_m: d.disp.motion_m[k_amp].clone(),
            smoothed_m: d.smooth[k_amp].clone(),
            gap: d.disp.gap[k_amp].clone(),
        });
        let result = ConductorResult {
            conductor: c,
            plane,
            track,
            stations,
            amplitude,
            frequency,
            stationarity,
            displacement,
            quality: crate::quality::Quality::new(&crate::quality::CONDUCTOR_VALUES),
        };
        (result, jitter_px)
    }

    /// A station of conductor `c` and its pixel on the first tracked frame.
    fn station(&self, c: usize, first_frame: Option<usize>, x: f64) -> Station {
        Station {
            x_m: x,
            pixel_first_frame: first_frame.and_then(|f| {
                self.ctx.input.centrelines[c][f]
                    .as_ref()
                    .and_then(|p| self.geo.pixel_at_station(c, f, p, x))
            }),
        }
    }

    /// The dominant frequency at the amplitude station `k_amp`, with its interval, harmonics
    /// and spectrum; warns when the analysis rate is too low for it.
    fn frequency(
        &self,
        c: usize,
        d: &Data,
        k_amp: usize,
        res_sigma_m: f64,
        warnings: &mut Vec<String>,
    ) -> Quantity<Frequency> {
        let (cfg, grid) = (self.ctx.cfg, self.ctx.grid);
        let fs = grid.fs_hz;
        let x_amp = d.disp.stations_x_m[k_amp];
        match &d.freq {
            Err(nm) => Quantity::NotMeasurable(nm.clone()),
            Ok(fi) => {
                let f0 = fi.peak.frequency_hz;
                let series = &d.disp.motion_m[k_amp];
                // Cramér-Rao bound of a real tone's frequency in white noise (one station),
                // for the first-order interval: σ_f = √24 σ / (a N^1.5) · fs / 2π (Kay's
                // 12 / ((2π)² η N³) with η = a² / 2σ²); the budget's surrogates add the
                // residuals' real correlation.
                let tone = spectrum::tone_amplitude(series, &spectrum::hann(series.len()), fs, f0)
                    .max(1e-12);
                let n = series.len() as f64;
                let crlb =
                    24f64.sqrt() * res_sigma_m / (tone * n.powf(1.5)) * fs / std::f64::consts::TAU;
                let sigma_f = crlb.hypot(f0 * cfg.noise.clock_ppm * 1e-6);
                match self.runs.interval(
                    f0,
                    self.runs.reference.frequency[c],
                    &|r| r.frequency[c],
                    FLOOR_HZ,
                    sigma_f,
                ) {
                    Err(why) => Quantity::not(Reason::NoDominantPeak, why),
                    Ok((ci, mc)) => {
                        // The replicates see only the noise about the estimate; the budget
                        // adds the estimator's own error on this clip and corrects its bias.
                        let (f_hz, ci) = corrected(f0, ci, fi.budget.as_ref());
                        let (sf, sa) = spectrum::amplitude_spectrum(
                            series,
                            fs,
                            cfg.band_hz[1].min(fs / 2.0),
                            cfg.spectrum_points,
                        );
                        if f0 > 0.4 * fs {
                            warnings.push(format!(
                                "conductor {c}: the peak at {f0:.3} Hz is above 0.4 x the analysis rate ({fs:.2} fps), fewer than 2.5 samples per cycle: the rate is too low for it (Nyquist {:.2} Hz) and it may be an alias; analyse at a higher rate",
                                fs / 2.0
                            ));
                        } else if (cfg.amplitude.harmonics as f64) * f0 > fs / 2.0 {
                            warnings.push(format!(
                                "conductor {c}: harmonic {} of {f0:.3} Hz lies above the Nyquist frequency {:.2} Hz; the waveform's shape (and so the amplitude) is under-sampled",
                                cfg.amplitude.harmonics,
                                fs / 2.0
                            ));
                        }
                        Quantity::Measured(Frequency {
                            frequency_hz: f_hz,
                            ci95_hz: ci,
                            bin_width_hz: fs / grid.len as f64,
                            cycles: f0 * grid.duration_s(),
                            prominence: fi.peak.prominence,
                            nyquist_hz: fs / 2.0,
                            harmonics: spectrum::harmonics(series, fs, f0, cfg.report_harmonics),
                            spectrum: SpectrumSeries {
                                station_x_m: x_amp,
                                frequency_hz: sf,
                                amplitude_m: sa,
                            },
                            monte_carlo: mc,
                            budget: fi.budget,
                        })
                    }
                }
            }
        }
    }

    /// The largest sliding-window amplitude, where and when, its profile and envelope.
    fn amplitude(
        &self,
        c: usize,
        d: &Data,
        first_frame: Option<usize>,
        scale_px: Option<f64>,
        sigma_px: f64,
    ) -> Quantity<Amplitude> {
        let (grid, sigmas) = (self.ctx.grid, self.sigmas);
        let fs = grid.fs_hz;
        match (&d.freq, &d.amp) {
            (Err(nm), _) => Quantity::NotMeasurable(match nm.code {
                Reason::TooFewCycles | Reason::MostlyLost => nm.clone(),
                _ => NotMeasurable {
                    code: Reason::NeedsFrequency,
                    reason: format!("the sliding-window amplitude needs the galloping frequency, which is not measurable: {}", nm.reason),
                },
            }),
            (Ok(_), None) => Quantity::not(
                Reason::MostlyLost,
                "every sliding window has too many tracking gaps",
            ),
            (Ok(_), Some((scan, a, k, w))) => {
                let first_order = FirstOrder::new(
                    self.runs.d_range(&|r| r.amplitude[c]),
                    self.runs.d_pitch(&|r| r.amplitude[c]),
                    scale_px.unwrap_or(0.0),
                    sigmas.range_m,
                    sigmas.pitch_deg,
                    sigma_px,
                );
                match self.runs.interval(*a, self.runs.reference.amplitude[c], &|r| r.amplitude[c], FLOOR_M, first_order.total) {
                    Err(why) => Quantity::not(Reason::NoDominantPeak, why),
                    Ok((ci, mc)) => {
                        let maxima = scan.station_maxima();
                        let profile = maxima
                            .iter()
                            .zip(&scan.stations)
                            .filter_map(|(m, k)| {
                                m.map(|(a, _)| ProfilePoint {
                                    x_m: d.disp.stations_x_m[*k],
                                    amplitude_m: a,
                                })
                            })
                            .collect();
                        let win = scan.windows[*w];
                        let envelope = scan.windows
                            .iter()
                            .zip(&scan.per_window[*k])
                            .filter_map(|(wi, a)| {
                                a.map(|a| EnvelopePoint {
                                    t_s: grid.t(wi.start) + wi.len as f64 / 2.0 / fs,
                                    amplitude_m: a,
                                })
                            })
                            .collect();
                        // The orbit's across-span motion δy is read as z/D δy more height
                        // (z the station's height above the camera, D the plane's
                        // distance). In quadrature with the vertical motion, as an orbit
                        // with vertical and horizontal axes has it, that only ever adds:
                        // A sqrt(1 + (r z/D)^2) is read for A, so the truth may lie below.
                        let x = d.disp.stations_x_m[*k];
                        let plane_m = self.geo.report().planes.get(c).map(|p| p.distance_m);
                        let lean = crate::spacing::static_height(&d.disp, x)
                            .zip(plane_m)
                            .map_or(0.0, |(z, dist)| z / dist.max(1e-9));
                        let r = self.ctx.cfg.noise.unobserved_orbit_axis_ratio;
                        let unobserved_m = a * (1.0 - 1.0 / (1.0 + (r * lean).powi(2)).sqrt());
                        Quantity::Measured(Amplitude {
                            amplitude_m: *a,
                            ci95_m: [(ci[0] - unobserved_m).max(0.0), ci[1]],
                            station: self.station(c, first_frame, d.disp.stations_x_m[*k]),
                            time_s: grid.t(win.start) + win.len as f64 / 2.0 / fs,
                            window_s: win.len as f64 / fs,
                            profile,
                            envelope,
                            first_order,
                            monte_carlo: mc,
                            unobserved_motion_m: unobserved_m,
                        })
                    }
                }
            }
        }
    }

    /// The ADF test at the amplitude station and, when the series is not stationary (or
    /// always when asked), the sub-window frequencies.
    fn stationarity(
        &self,
        c: usize,
        d: &Data,
        k_amp: usize,
        warnings: &mut Vec<String>,
    ) -> Quantity<Stationarity> {
        let cfg = self.ctx.cfg;
        let x_amp = d.disp.stations_x_m[k_amp];
        match &d.freq {
            Err(nm) if nm.code == Reason::TooFewCycles => Quantity::NotMeasurable(nm.clone()),
            _ => match adfuller(&d.disp.motion_m[k_amp]) {
                Err(e) => Quantity::not(Reason::SeriesTooShort, format!("ADF test: {e}")),
                Ok(adf) => {
                    let stationary = adf.p_value <= cfg.adf_alpha;
                    let windows = match &d.freq {
                        Ok(fi) if !stationary || cfg.always_drift_windows => fi.windows.clone(),
                        _ => Vec::new(),
                    };
                    if !stationary {
                        warnings.push(format!(
                            "conductor {c}: the displacement is not stationary (ADF p = {:.3} > {}); see the per-window frequencies",
                            adf.p_value, cfg.adf_alpha
                        ));
                    }
                    Quantity::Measured(Stationarity {
                        adf,
                        station_x_m: x_amp,
                        stationary,
                        alpha: cfg.adf_alpha,
                        windows,
                    })
                }
            },
        }
    }
}
