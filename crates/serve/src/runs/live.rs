//! A live run: `gallop monitor` on one of the box's live sources, its rolling estimates,
//! alarms and displacement kept as the dashboard's state and published as they happen.
//!
//! The state is bounded whatever the run's length (an unattended box runs for days): the
//! estimate history keeps [`HISTORY`] points, the displacement one window, the alarm log
//! [`ALARM_LOG`] events; the alarms still active are kept whatever their age.

use super::{catch_panic, Event, RunHandle, RunStatus};
use crate::{Engine, LiveSettings};
use gallop_capture::Frame;
use gallop_monitor::{AlarmEdge, AlarmEvent, DisplacementChunk, Estimate, MonitorSink, Note};
use gallop_pipeline::FrameResult;
use gallop_signal::Status as ValueStatus;
use gallop_telemetry::{Estimate as EstimatePayload, Window};
use serde::Serialize;
use std::collections::VecDeque;

/// Estimates kept for the dashboard's time charts (an hour at the default 2 s cadence).
pub const HISTORY: usize = 1800;
/// Alarm events kept in the log (the active ones are kept regardless).
pub const ALARM_LOG: usize = 100;
/// `gallop monitor`'s default window, seconds (the displacement chart's span when unset).
const DEFAULT_WINDOW_S: f64 = 40.0;
/// The spectrum is shown up to here, Hz (galloping is 0.1-3 Hz).
const SPECTRUM_MAX_HZ: f64 = 3.0;

/// What the dashboard of a live run shows.
#[derive(Debug, Clone, Serialize)]
pub struct LiveState {
    /// How it estimates.
    pub settings: LiveSettings,
    /// The last rolling estimate, as the MQTT `estimate` topic carries it.
    pub latest: Option<EstimatePayload>,
    /// Its latency: the window's last frame arriving -> the estimate, seconds.
    pub latency_s: Option<f64>,
    /// Estimates made.
    pub estimates: usize,
    /// Analysed frames the source dropped so far because the monitor fell behind.
    pub dropped: u64,
    /// One point per estimate, oldest first (at most [`HISTORY`]).
    pub history: VecDeque<HistoryPoint>,
    /// Each conductor's displacement at its amplitude station over the last window.
    pub displacement: Vec<DisplacementSeries>,
    /// The last estimate's spectrum of each conductor with a measured frequency.
    pub spectrum: Vec<SpectrumSeries>,
    /// The alarms raised and not yet cleared.
    pub active_alarms: Vec<AlarmEvent>,
    /// The last alarm events, oldest first (at most [`ALARM_LOG`]).
    pub alarm_log: VecDeque<AlarmEvent>,
    /// What is wrong with the monitor now (source silent, sensors missing, ...), if anything.
    pub degraded: Option<String>,
}

/// One estimate, for the time charts.
#[derive(Debug, Clone, Serialize)]
pub struct HistoryPoint {
    /// The end of the estimate's window, source seconds.
    pub t_s: f64,
    /// Its worst status.
    pub status: ValueStatus,
    /// Per conductor, spatial order.
    pub conductors: Vec<HistoryConductor>,
    /// The smallest spacing over all pairs, metres.
    pub min_spacing_m: Option<f64>,
}

/// One conductor of a [`HistoryPoint`].
#[derive(Debug, Clone, Serialize)]
pub struct HistoryConductor {
    /// Its name.
    pub name: String,
    /// Amplitude, metres.
    pub amplitude_m: Option<f64>,
    /// Dominant frequency, Hz.
    pub frequency_hz: Option<f64>,
}

/// A conductor's recent displacement at its amplitude station.
#[derive(Debug, Clone, Serialize)]
pub struct DisplacementSeries {
    /// The conductor's name.
    pub conductor: String,
    /// Sample times, source seconds.
    pub t_s: Vec<f64>,
    /// Vertical displacement, metres.
    pub d_m: Vec<f64>,
}

/// A conductor's spectrum over an estimate's window, up to [`SPECTRUM_MAX_HZ`].
#[derive(Debug, Clone, Serialize)]
pub struct SpectrumSeries {
    /// The conductor's name.
    pub conductor: String,
    /// Bin frequencies, Hz.
    pub frequency_hz: Vec<f64>,
    /// Peak-to-trough amplitude per bin, metres (the convention of every amplitude gallop
    /// reports, as spectrum.png).
    pub amplitude_m: Vec<f64>,
}

/// The WebSocket's `estimate` event.
#[derive(Debug, Clone, Serialize)]
pub struct EstimateEvent {
    /// The estimate, as the MQTT `estimate` topic carries it.
    pub estimate: EstimatePayload,
    /// Its latency, seconds.
    pub latency_s: f64,
    /// Analysed frames dropped so far.
    pub dropped: u64,
    /// Its point on the time charts.
    pub point: HistoryPoint,
    /// Its spectra.
    pub spectrum: Vec<SpectrumSeries>,
}

/// The WebSocket's `displacement` event: samples new since the last one.
#[derive(Debug, Clone, Serialize)]
pub struct DisplacementEvent {
    /// The conductor's name.
    pub conductor: String,
    /// Time of the first sample, source seconds.
    pub t0_s: f64,
    /// Between samples, seconds.
    pub dt_s: f64,
    /// Vertical displacement, metres.
    pub d_m: Vec<f64>,
}

impl LiveState {
    /// A live run's state before its first frame.
    pub fn new(settings: LiveSettings) -> Self {
        LiveState {
            settings,
            latest: None,
            latency_s: None,
            estimates: 0,
            dropped: 0,
            history: VecDeque::new(),
            displacement: Vec::new(),
            spectrum: Vec::new(),
            active_alarms: Vec::new(),
            alarm_log: VecDeque::new(),
            degraded: None,
        }
    }

    fn window_s(&self) -> f64 {
        self.settings.window_s.unwrap_or(DEFAULT_WINDOW_S)
    }

    fn add_estimate(&mut self, e: &EstimateEvent) {
        self.latest = Some(e.estimate.clone());
        self.latency_s = Some(e.latency_s);
        self.dropped = e.dropped;
        self.estimates += 1;
        self.spectrum = e.spectrum.clone();
        self.history.push_back(e.point.clone());
        while self.history.len() > HISTORY {
            self.history.pop_front();
        }
    }

    fn add_alarm(&mut self, e: &AlarmEvent) {
        let same = |a: &AlarmEvent| a.alarm == e.alarm && a.conductors == e.conductors;
        self.active_alarms.retain(|a| !same(a));
        if e.event == AlarmEdge::Raised {
            self.active_alarms.push(e.clone());
        }
        self.alarm_log.push_back(e.clone());
        while self.alarm_log.len() > ALARM_LOG {
            self.alarm_log.pop_front();
        }
    }

    fn add_displacement(&mut self, d: &DisplacementEvent) {
        let keep_from_s = d.t0_s + d.dt_s * d.d_m.len() as f64 - self.window_s();
        let series = match self
            .displacement
            .iter_mut()
            .position(|s| s.conductor == d.conductor)
        {
            Some(i) => &mut self.displacement[i],
            None => {
                self.displacement.push(DisplacementSeries {
                    conductor: d.conductor.clone(),
                    t_s: Vec::new(),
                    d_m: Vec::new(),
                });
                self.displacement.last_mut().expect("just pushed")
            }
        };
        for (k, v) in d.d_m.iter().enumerate() {
            series.t_s.push(d.t0_s + d.dt_s * k as f64);
            series.d_m.push(*v);
        }
        let old = series.t_s.partition_point(|t| *t < keep_from_s);
        series.t_s.drain(..old);
        series.d_m.drain(..old);
    }
}

/// Each conductor's spectrum in `r` (Hann-windowed, as `gallop measure` plots it).
fn spectra_of(r: &gallop_report::report::Report) -> Vec<SpectrumSeries> {
    r.details
        .conductors
        .iter()
        .filter_map(|d| {
            let f = d.frequency.value()?;
            let (hz, amp): (Vec<f64>, Vec<f64>) = f
                .spectrum
                .frequency_hz
                .iter()
                .zip(&f.spectrum.amplitude_m)
                .filter(|(hz, _)| **hz <= SPECTRUM_MAX_HZ)
                // Sinusoid amplitudes are half peak-to-trough.
                .map(|(hz, a)| (*hz, 2.0 * a))
                .unzip();
            Some(SpectrumSeries {
                conductor: r.name_of(d.conductor),
                frequency_hz: hz,
                amplitude_m: amp,
            })
        })
        .collect()
}

/// The estimate's point on the time charts.
fn point_of(e: &EstimatePayload) -> HistoryPoint {
    HistoryPoint {
        t_s: e.window.to_s,
        status: e.status,
        conductors: e
            .conductors
            .iter()
            .map(|c| HistoryConductor {
                name: c.name.clone(),
                amplitude_m: c.amplitude_m,
                frequency_hz: c.frequency_hz,
            })
            .collect(),
        min_spacing_m: e.min_spacing.as_ref().map(|m| m.min_spacing_m),
    }
}

/// The monitor's sink for a terminal run: every frame, estimate, alarm and note into the
/// run's state and onto its WebSocket.
struct View<'a> {
    h: &'a RunHandle,
    last_preview: Option<f64>,
}

impl View<'_> {
    fn update(&self, f: impl FnOnce(&mut LiveState)) {
        if let Some(m) = self.h.lock().monitor.as_mut() {
            f(m);
        }
    }
}

impl MonitorSink for View<'_> {
    fn frame(&mut self, frame: &Frame, result: &FrameResult) {
        self.h.show_frame(frame, result, &mut self.last_preview);
    }

    fn estimate(&mut self, e: &Estimate) {
        let estimate = EstimatePayload::from_report(
            &e.report,
            Window {
                from_s: e.window_s[0],
                to_s: e.window_s[1],
                frames: e.frames,
            },
        );
        let ev = EstimateEvent {
            spectrum: spectra_of(&e.report),
            point: point_of(&estimate),
            estimate,
            latency_s: e.latency_s,
            dropped: e.feed.dropped,
        };
        self.update(|m| m.add_estimate(&ev));
        self.h.publish(&Event::Estimate(Box::new(ev)));
    }

    fn alarm(&mut self, e: &AlarmEvent) {
        self.update(|m| m.add_alarm(e));
        self.h.publish(&Event::Alarm(e.clone()));
    }

    fn displacement(&mut self, d: &DisplacementChunk) {
        let ev = DisplacementEvent {
            conductor: d.conductor.clone(),
            t0_s: d.t0_s,
            dt_s: d.dt_s,
            d_m: d.d_m.clone(),
        };
        self.update(|m| m.add_displacement(&ev));
        self.h.publish(&Event::Displacement(ev));
    }

    fn note(&mut self, n: &Note) {
        let degraded = match n {
            Note::Running => None,
            Note::Degraded(why) => Some(crate::redact(why)),
        };
        self.update(|m| m.degraded = degraded.clone());
        self.h.publish(&Event::Note { degraded });
    }
}

/// The thread of a live run: the monitor until the source ends or the operator stops it;
/// then the last estimate's report is the run's result.
pub(super) fn run_thread(h: &RunHandle, engine: &dyn Engine, source: &str) {
    let (job, settings) = {
        let s = h.lock();
        let settings = s.monitor.as_ref().map(|m| m.settings.clone());
        (s.job.clone(), settings.unwrap_or_default())
    };
    let mut view = View {
        h,
        last_preview: None,
    };
    let stop = || h.stopping();
    let result = catch_panic(|| engine.monitor(&job, source, &settings, &h.out, &mut view, &stop));
    let result = match result {
        Ok(Some(_)) => Ok(()),
        Ok(None) if h.stopping() => Err(anyhow::anyhow!(
            "stopped by the operator before the first estimate"
        )),
        Ok(None) => Err(anyhow::anyhow!(
            "{source} ended before the first estimate (no report)"
        )),
        Err(e) => Err(anyhow::anyhow!("{}", crate::redact(&format!("{e:#}")))),
    };
    h.finish(result);
    debug_assert!(h.state().status != RunStatus::Running);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(t0_s: f64, n: usize) -> DisplacementEvent {
        DisplacementEvent {
            conductor: "A".into(),
            t0_s,
            dt_s: 0.2,
            d_m: vec![1.0; n],
        }
    }

    #[test]
    fn the_displacement_keeps_one_window() {
        let mut s = LiveState::new(LiveSettings {
            window_s: Some(10.0),
            ..LiveSettings::default()
        });
        for k in 0..100 {
            s.add_displacement(&chunk(k as f64 * 2.0, 10));
        }
        let d = &s.displacement[0];
        assert_eq!(d.t_s.len(), d.d_m.len());
        let span = d.t_s.last().unwrap() - d.t_s[0];
        assert!((9.5..=10.0).contains(&span), "{span}");
    }
}
