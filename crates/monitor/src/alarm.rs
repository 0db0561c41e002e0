//! Alarms with hysteresis and hold time, fed one rolling estimate at a time.
//!
//! An alarm is raised when its condition holds in `raise_after` consecutive estimates (one
//! noisy window does not page a crew), and cleared only when the value has been back inside
//! the threshold by `clear_margin` (5 %) for `clear_hold_s` (30 s): a gallop that hovers at
//! the threshold raises once, not every two seconds. A value that could not be measured in an
//! estimate neither raises nor clears (a lost conductor has its own alarm). Every event carries
//! its evidence: the value, its interval, the source time and the frame.

use gallop_report::report::Report;
use gallop_signal::Status;
use serde::Serialize;
use std::collections::BTreeMap;

/// The alarm settings (thresholds off unless given).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AlarmConfig {
    /// Raise when a conductor's amplitude exceeds this, metres.
    pub amplitude_m: Option<f64>,
    /// Raise when a pair's minimum spacing falls below this clearance, metres.
    pub min_spacing_m: Option<f64>,
    /// Raise when a conductor's galloping frequency lies in this band, Hz (e.g. a span's
    /// known dangerous mode).
    pub frequency_band_hz: Option<[f64; 2]>,
    /// Consecutive estimates past the threshold before an alarm is raised.
    pub raise_after: usize,
    /// How far back inside the threshold a value must be to count as clear, as a share of
    /// the threshold (of the band's width for the frequency).
    pub clear_margin: f64,
    /// How long a value must stay clear before the alarm clears, seconds.
    pub clear_hold_s: f64,
    /// A conductor counts as lost in an estimate when it was tracked on less than this share
    /// of the window's frames.
    pub lost_below_share: f64,
    /// The sensors count as lost when the laser or the gimbal has given nothing for this
    /// long at the window's end, seconds.
    pub sensor_silent_s: f64,
}

impl Default for AlarmConfig {
    fn default() -> Self {
        AlarmConfig {
            amplitude_m: None,
            min_spacing_m: None,
            frequency_band_hz: None,
            raise_after: 2,
            clear_margin: 0.05,
            clear_hold_s: 30.0,
            lost_below_share: 0.5,
            sensor_silent_s: 5.0,
        }
    }
}

impl AlarmConfig {
    /// Checks the settings; the error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v} must be a number > 0"))
            }
        };
        if let Some(v) = self.amplitude_m {
            pos("the amplitude alarm threshold (m)", v)?;
        }
        if let Some(v) = self.min_spacing_m {
            pos("the spacing alarm clearance (m)", v)?;
        }
        if let Some([lo, hi]) = self.frequency_band_hz {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi) {
                return Err(format!(
                    "the frequency alarm band {lo}-{hi} Hz must be two numbers 0 <= low < high"
                ));
            }
        }
        if self.raise_after == 0 {
            return Err("raise after 0 estimates: give at least 1".into());
        }
        if !(self.clear_margin.is_finite() && (0.0..1.0).contains(&self.clear_margin)) {
            return Err(format!(
                "the clear margin {} must be a share in [0, 1)",
                self.clear_margin
            ));
        }
        if !(self.clear_hold_s.is_finite() && self.clear_hold_s >= 0.0) {
            return Err(format!(
                "the clear hold time {} s must be a number >= 0",
                self.clear_hold_s
            ));
        }
        pos(
            "the sensor silence before an alarm (s)",
            self.sensor_silent_s,
        )
    }
}

pub use gallop_telemetry::{AlarmChange as AlarmEdge, AlarmEvent, AlarmKind, Unit};

/// The name used in messages and telemetry.
fn kind_name(k: AlarmKind) -> &'static str {
    match k {
        AlarmKind::Amplitude => "amplitude",
        AlarmKind::Spacing => "spacing",
        AlarmKind::Frequency => "frequency",
        AlarmKind::ConductorLost => "conductor_lost",
        AlarmKind::SensorLost => "sensor_lost",
    }
}

/// One alarm's condition in one estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// What is watched.
    pub kind: AlarmKind,
    /// The conductor or pair, by name (none for the sensors).
    pub conductors: Vec<String>,
    /// Past the threshold (`None`: not measurable in this estimate).
    pub over: Option<bool>,
    /// Back inside by the clear margin.
    pub clear: bool,
    /// The value.
    pub value: Option<f64>,
    /// Its 95 % interval.
    pub ci95: Option<[f64; 2]>,
    /// The threshold.
    pub threshold: Option<f64>,
    /// The value's unit (none for a share or a time).
    pub unit: Option<Unit>,
    /// Why the value is doubtful, when it is.
    pub suspect: Option<String>,
}

#[derive(Debug, Clone, Default)]
struct State {
    active: bool,
    over_run: usize,
    clear_since_s: Option<f64>,
}

/// The alarms of one monitored span.
#[derive(Debug, Clone)]
pub struct Alarms {
    cfg: AlarmConfig,
    states: BTreeMap<(AlarmKind, Vec<String>), State>,
}

impl Alarms {
    /// Alarms with these settings (checked with [`AlarmConfig::validate`]).
    pub fn new(cfg: AlarmConfig) -> Result<Self, String> {
        cfg.validate()?;
        Ok(Alarms {
            cfg,
            states: BTreeMap::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &AlarmConfig {
        &self.cfg
    }

    /// The alarms raised now, by kind and conductors.
    pub fn active(&self) -> Vec<(AlarmKind, Vec<String>)> {
        self.states
            .iter()
            .filter(|(_, s)| s.active)
            .map(|(k, _)| k.clone())
            .collect()
    }

    /// Takes one rolling estimate's readings (see [`Alarms::readings`]; the window ends at
    /// `t_s`, frame `frame`); returns what was raised or cleared.
    pub fn update(
        &mut self,
        readings: &[Reading],
        t_s: f64,
        frame: Option<usize>,
    ) -> Vec<AlarmEvent> {
        let mut events = Vec::new();
        for o in readings {
            let key = (o.kind, o.conductors.clone());
            let st = self.states.entry(key).or_default();
            let Some(over) = o.over else { continue };
            if over {
                st.over_run += 1;
                st.clear_since_s = None;
                if !st.active && st.over_run >= self.cfg.raise_after {
                    st.active = true;
                    events.push(event(AlarmEdge::Raised, o, t_s, frame));
                }
                continue;
            }
            st.over_run = 0;
            if !st.active {
                continue;
            }
            if !o.clear {
                st.clear_since_s = None;
                continue;
            }
            let since = *st.clear_since_s.get_or_insert(t_s);
            if t_s - since >= self.cfg.clear_hold_s {
                st.active = false;
                st.clear_since_s = None;
                events.push(event(AlarmEdge::Cleared, o, t_s, frame));
            }
        }
        events
    }

    /// Each alarm's condition in one rolling estimate: every conductor's amplitude,
    /// frequency and tracked share, every adjacent pair's spacing, and the time since the
    /// sensors last spoke (`sensor_silence_s`).
    pub fn readings(&self, r: &Report, sensor_silence_s: f64) -> Vec<Reading> {
        let c = &self.cfg;
        let mut obs = Vec::new();
        let base = |kind, conductors: Vec<String>| Reading {
            kind,
            conductors,
            over: None,
            clear: false,
            value: None,
            ci95: None,
            threshold: None,
            unit: None,
            suspect: None,
        };
        for k in &r.conductors {
            let names = vec![k.name.clone()];
            let suspect = |value: &str| {
                (k.quality.of(value) == Status::Suspect).then(|| {
                    k.quality
                        .reasons
                        .iter()
                        .filter(|f| f.value == value)
                        .map(|f| f.code.clone())
                        .collect::<Vec<_>>()
                        .join(", ")
                })
            };
            if let Some(thr) = c.amplitude_m {
                let mut o = base(AlarmKind::Amplitude, names.clone());
                o.threshold = Some(thr);
                o.unit = Some(Unit::M);
                o.value = k.amplitude_m;
                o.ci95 = k.amplitude_ci95_m;
                o.over = k.amplitude_m.map(|a| a > thr);
                o.clear = k
                    .amplitude_m
                    .is_some_and(|a| a <= thr * (1.0 - c.clear_margin));
                o.suspect = suspect("amplitude_m");
                obs.push(o);
            }
            if let Some([lo, hi]) = c.frequency_band_hz {
                let mut o = base(AlarmKind::Frequency, names.clone());
                let m = c.clear_margin * (hi - lo);
                o.unit = Some(Unit::Hz);
                o.value = k.frequency_hz;
                o.ci95 = k.frequency_ci95_hz;
                o.threshold = Some(lo);
                o.over = k.frequency_hz.map(|f| (lo..=hi).contains(&f));
                o.clear = k.frequency_hz.is_some_and(|f| f < lo - m || f > hi + m);
                o.suspect = suspect("frequency_hz");
                obs.push(o);
            }
            let share = k.track.tracked as f64 / k.track.frames.max(1) as f64;
            let mut o = base(AlarmKind::ConductorLost, names);
            o.value = Some(share);
            o.threshold = Some(c.lost_below_share);
            o.over = Some(share < c.lost_below_share);
            o.clear = share >= c.lost_below_share;
            obs.push(o);
        }
        if let Some(clearance) = c.min_spacing_m {
            for p in r.pairs.iter().filter(|p| p.adjacent) {
                let mut o = base(AlarmKind::Spacing, p.conductors.to_vec());
                o.threshold = Some(clearance);
                o.unit = Some(Unit::M);
                o.value = p.min_spacing_m;
                o.ci95 = p.min_spacing_ci95_m;
                o.over = p.min_spacing_m.map(|s| s < clearance);
                o.clear = p
                    .min_spacing_m
                    .is_some_and(|s| s >= clearance * (1.0 + c.clear_margin));
                o.suspect = (p.quality.of("min_spacing_m") == Status::Suspect)
                    .then(|| "see the estimate's quality".to_string());
                obs.push(o);
            }
        }
        let mut o = base(AlarmKind::SensorLost, Vec::new());
        o.value = Some(sensor_silence_s);
        o.threshold = Some(c.sensor_silent_s);
        o.over = Some(sensor_silence_s > c.sensor_silent_s);
        o.clear = sensor_silence_s <= c.sensor_silent_s;
        obs.push(o);
        obs
    }
}

fn event(edge: AlarmEdge, o: &Reading, t_s: f64, frame: Option<usize>) -> AlarmEvent {
    let who = match o.conductors.as_slice() {
        [] => "the sensors".to_string(),
        [one] => format!("conductor {one}"),
        many => format!("conductors {}", many.join(" and ")),
    };
    let v = |d: usize| {
        o.value
            .map_or("not measurable".into(), |v| format!("{v:.d$}"))
    };
    let ci = o
        .ci95
        .map(|[a, b]| format!(" [95 %: {a:.3}, {b:.3}]"))
        .unwrap_or_default();
    let thr = o.threshold.unwrap_or(f64::NAN);
    let what = match o.kind {
        AlarmKind::Amplitude => format!("amplitude {} m{ci} against {thr:.3} m", v(3)),
        AlarmKind::Spacing => format!("minimum spacing {} m{ci} against a clearance of {thr:.3} m", v(3)),
        AlarmKind::Frequency => format!("frequency {} Hz{ci} in the alarm band from {thr:.3} Hz", v(4)),
        AlarmKind::ConductorLost => format!(
            "tracked on {:.0} % of the window's frames (alarm below {:.0} %)",
            o.value.unwrap_or(0.0) * 100.0,
            thr * 100.0
        ),
        AlarmKind::SensorLost => format!(
            "no laser or gimbal reading for {} s (alarm after {thr:.0} s): the values in metres cannot be mapped",
            v(1)
        ),
    };
    let doubt = o
        .suspect
        .as_ref()
        .map(|r| format!(" (value suspect: {r})"))
        .unwrap_or_default();
    let message = match edge {
        AlarmEdge::Raised => format!(
            "ALARM {}: {who}: {what}{doubt} at t = {t_s:.1} s",
            kind_name(o.kind)
        ),
        AlarmEdge::Cleared => format!(
            "cleared {}: {who}: {what} at t = {t_s:.1} s",
            kind_name(o.kind)
        ),
    };
    // A lost conductor or sensor has no value in the telemetry's sense (its share or
    // silence is in the message).
    let lost = matches!(o.kind, AlarmKind::ConductorLost | AlarmKind::SensorLost);
    AlarmEvent {
        event: edge,
        alarm: o.kind,
        conductors: o.conductors.clone(),
        value: if lost { None } else { o.value },
        ci95: o.ci95,
        threshold: if lost { None } else { o.threshold },
        unit: o.unit,
        t_s,
        frame: frame.map(|f| f as u64),
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn amp(value: Option<f64>, thr: f64) -> Reading {
        Reading {
            kind: AlarmKind::Amplitude,
            conductors: vec!["A".into()],
            over: value.map(|v| v > thr),
            clear: value.is_some_and(|v| v <= thr * 0.95),
            value,
            ci95: value.map(|v| [v - 0.05, v + 0.05]),
            threshold: Some(thr),
            unit: Some(Unit::M),
            suspect: None,
        }
    }

    fn alarms() -> Alarms {
        Alarms::new(AlarmConfig {
            amplitude_m: Some(2.0),
            ..AlarmConfig::default()
        })
        .unwrap()
    }

    /// Feeds amplitudes every 2 s; returns (time, edge) of each event.
    fn run(a: &mut Alarms, values: &[Option<f64>]) -> Vec<(f64, AlarmEdge)> {
        let mut out = Vec::new();
        for (k, v) in values.iter().enumerate() {
            let t = 2.0 * k as f64;
            for e in a.update(&[amp(*v, 2.0)], t, Some(k)) {
                out.push((e.t_s, e.event));
            }
        }
        out
    }

    #[test]
    fn one_window_over_does_not_raise_two_do() {
        let mut a = alarms();
        assert!(run(&mut a, &[Some(1.0), Some(2.5), Some(1.0)]).is_empty());
        let mut a = alarms();
        let ev = run(&mut a, &[Some(1.0), Some(2.5), Some(2.6), Some(2.7)]);
        assert_eq!(
            ev,
            vec![(4.0, AlarmEdge::Raised)],
            "raised once, on the second"
        );
        assert_eq!(a.active().len(), 1);
    }

    #[test]
    fn hovering_at_the_threshold_raises_once_and_clears_after_the_hold() {
        let mut a = alarms();
        // Over twice, then just inside (not 5 % inside: no clear), over again, then well
        // inside for 40 s.
        let mut v = vec![Some(2.1), Some(2.1), Some(1.98), Some(2.05), Some(1.97)];
        v.extend(std::iter::repeat_n(Some(1.5), 20));
        let ev = run(&mut a, &v);
        assert_eq!(ev[0], (2.0, AlarmEdge::Raised));
        assert_eq!(ev.len(), 2, "{ev:?}");
        // Clear since t = 10 s (the first 1.5), held 30 s: cleared at 40 s.
        assert_eq!(ev[1], (40.0, AlarmEdge::Cleared));
        assert!(a.active().is_empty());
    }

    #[test]
    fn a_value_not_measured_neither_raises_nor_clears() {
        let mut a = alarms();
        let ev = run(&mut a, &[Some(2.5), None, Some(2.5)]);
        assert_eq!(ev, vec![(4.0, AlarmEdge::Raised)]);
        let mut v = vec![Some(2.5), Some(2.5)];
        v.extend(std::iter::repeat_n(None, 30));
        let mut a = alarms();
        let ev = run(&mut a, &v);
        assert_eq!(ev.len(), 1, "no clear without a value: {ev:?}");
    }

    #[test]
    fn events_carry_their_evidence() {
        let mut a = alarms();
        a.update(&[amp(Some(2.4), 2.0)], 0.0, Some(0));
        let e = a.update(&[amp(Some(2.5), 2.0)], 2.0, Some(50)).remove(0);
        assert_eq!(e.value, Some(2.5));
        assert_eq!(e.ci95, Some([2.45, 2.55]));
        assert_eq!(e.threshold, Some(2.0));
        assert_eq!(e.frame, Some(50));
        assert!(e.message.contains("conductor A"), "{}", e.message);
        assert!(e.message.contains("2.500 m"), "{}", e.message);
    }

    #[test]
    fn bad_settings_are_named() {
        let bad = |c: AlarmConfig| Alarms::new(c).unwrap_err();
        assert!(bad(AlarmConfig {
            amplitude_m: Some(-1.0),
            ..AlarmConfig::default()
        })
        .contains("amplitude"));
        assert!(bad(AlarmConfig {
            frequency_band_hz: Some([0.5, 0.2]),
            ..AlarmConfig::default()
        })
        .contains("band"));
        assert!(bad(AlarmConfig {
            raise_after: 0,
            ..AlarmConfig::default()
        })
        .contains("raise"));
    }
}
