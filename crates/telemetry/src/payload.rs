//! The four kinds of message and the envelope every one of them travels in.

use gallop_report::report::{MinSpacing, Report};
use gallop_signal::{Quality, Status as ValueStatus};
use serde::{Deserialize, Serialize};

/// The envelope's format tag.
pub const SCHEMA: &str = "gallop-telemetry/1";

/// The kind of a message (its MQTT topic's last level, the envelope's `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// [`Status`].
    Status,
    /// [`Estimate`].
    Estimate,
    /// [`AlarmEvent`].
    Alarm,
    /// [`Displacement`].
    Displacement,
}

impl Kind {
    /// Every kind, in the order the queue's files are kept.
    pub const ALL: [Kind; 4] = [
        Kind::Status,
        Kind::Estimate,
        Kind::Alarm,
        Kind::Displacement,
    ];

    /// The kind as serialised and as the topic's last level.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Status => "status",
            Kind::Estimate => "estimate",
            Kind::Alarm => "alarm",
            Kind::Displacement => "displacement",
        }
    }

    /// Index into [`Kind::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One outgoing message before it is enveloped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Payload {
    /// Whether the monitor is measuring (retained on MQTT).
    Status(Status),
    /// One window's measured figures.
    Estimate(Estimate),
    /// An alarm raised or cleared.
    Alarm(AlarmEvent),
    /// The displacement series at a conductor's amplitude station.
    Displacement(Displacement),
}

impl Payload {
    /// Its kind.
    pub fn kind(&self) -> Kind {
        match self {
            Payload::Status(_) => Kind::Status,
            Payload::Estimate(_) => Kind::Estimate,
            Payload::Alarm(_) => Kind::Alarm,
            Payload::Displacement(_) => Kind::Displacement,
        }
    }
}

/// What every NDJSON line and MQTT payload is: the envelope's fields and the payload's,
/// flattened into one JSON object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// 1, 2, 3, ... across every kind of one device; a consumer finds gaps and drops
    /// duplicates with it.
    pub seq: u64,
    /// Wall-clock time of publishing, RFC 3339 UTC with milliseconds.
    pub time_utc: String,
    /// The site (an MQTT topic level).
    pub site: String,
    /// The device (an MQTT topic level).
    pub device: String,
    /// The message; serialised as `kind` and the payload's fields.
    #[serde(flatten)]
    pub payload: Payload,
}

impl Envelope {
    /// The envelope's kind.
    pub fn kind(&self) -> Kind {
        self.payload.kind()
    }

    /// The envelope as one line of JSON (no newline).
    pub fn to_json(&self) -> Vec<u8> {
        // Every field is a plain value (NaN becomes null): serialisation cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }
}

/// The monitor's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Measuring.
    Online,
    /// Stopped (also the MQTT last will, published by the broker when the link drops).
    Offline,
    /// Measuring, but something is wrong (see `detail`): a lost sensor, dropped messages.
    Degraded,
}

/// Messages dropped from the on-disk queue because it reached its bound, per kind (only
/// displacement and estimates are ever dropped).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dropped {
    /// Status messages (never dropped by the queue; an NDJSON write that failed).
    pub status: u64,
    /// Estimates.
    pub estimate: u64,
    /// Alarms (never dropped by the queue; an NDJSON write that failed).
    pub alarm: u64,
    /// Displacement series.
    pub displacement: u64,
}

impl Dropped {
    /// The count of one kind.
    pub fn of(&self, kind: Kind) -> u64 {
        match kind {
            Kind::Status => self.status,
            Kind::Estimate => self.estimate,
            Kind::Alarm => self.alarm,
            Kind::Displacement => self.displacement,
        }
    }

    /// Adds one to `kind`'s count.
    pub fn count(&mut self, kind: Kind) {
        match kind {
            Kind::Status => self.status += 1,
            Kind::Estimate => self.estimate += 1,
            Kind::Alarm => self.alarm += 1,
            Kind::Displacement => self.displacement += 1,
        }
    }

    /// Per kind, the larger of the two counts (outputs that got the same messages).
    pub fn max(&self, other: &Dropped) -> Dropped {
        Dropped {
            status: self.status.max(other.status),
            estimate: self.estimate.max(other.estimate),
            alarm: self.alarm.max(other.alarm),
            displacement: self.displacement.max(other.displacement),
        }
    }

    /// All kinds together.
    pub fn total(&self) -> u64 {
        self.status + self.estimate + self.alarm + self.displacement
    }
}

/// The monitor's status (retained on MQTT, so a consumer that connects later sees it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Online, offline or degraded.
    pub state: State,
    /// gallop's version.
    pub version: String,
    /// What it measures (a camera URL, a capture folder).
    pub source: String,
    /// The conductors' names, in spatial order.
    pub conductors: Vec<String>,
    /// Why degraded or offline, for a person.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
    /// Messages this device's outputs dropped so far (set on the `degraded` status the
    /// telemetry publishes itself once a link is back after drops).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropped: Option<Dropped>,
}

/// The stretch of source time an estimate covers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Start, seconds since the start of the stream.
    pub from_s: f64,
    /// End, seconds since the start of the stream.
    pub to_s: f64,
    /// Analysed frames in it.
    pub frames: usize,
}

/// One conductor's figures over a window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConductorEstimate {
    /// Its name.
    pub name: String,
    /// Whether it is the ground (earth) wire.
    pub ground_wire: bool,
    /// Full (peak-to-trough) galloping amplitude, metres (null when not measurable).
    pub amplitude_m: Option<f64>,
    /// Its 95 % interval, metres.
    pub amplitude_ci95_m: Option<[f64; 2]>,
    /// Dominant galloping frequency, Hz.
    pub frequency_hz: Option<f64>,
    /// Its 95 % interval, Hz.
    pub frequency_ci95_hz: Option<[f64; 2]>,
    /// Frames of the window on which it was tracked.
    pub tracked_frames: usize,
    /// Analysed frames of the window.
    pub frames: usize,
    /// The self-checks' verdict on each value, as in `report.json`.
    pub quality: Quality,
}

/// One pair's figures over a window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairEstimate {
    /// The two conductors' names, in spatial order.
    pub conductors: [String; 2],
    /// Whether they are spatial neighbours.
    pub adjacent: bool,
    /// Minimum inter-phase spacing over the window and the span, metres.
    pub min_spacing_m: Option<f64>,
    /// Its 95 % interval, metres.
    pub min_spacing_ci95_m: Option<[f64; 2]>,
    /// The self-checks' verdict on `min_spacing_m`.
    pub quality: Quality,
}

/// One window's measured figures, in spatial order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The source time it covers.
    pub window: Window,
    /// The worst status over every conductor and pair.
    pub status: ValueStatus,
    /// Per conductor, in spatial order.
    pub conductors: Vec<ConductorEstimate>,
    /// Every pair, neighbours first.
    pub pairs: Vec<PairEstimate>,
    /// The smallest measured spacing over all pairs (as in `report.json`).
    pub min_spacing: Option<MinSpacing>,
    /// Things the user should know.
    pub warnings: Vec<String>,
}

impl Estimate {
    /// The window's figures from the report `Run::finish` made of it.
    pub fn from_report(report: &Report, window: Window) -> Estimate {
        let finite = |v: Option<f64>| v.filter(|x| x.is_finite());
        let interval = |v: Option<[f64; 2]>| v.filter(|[lo, hi]| lo.is_finite() && hi.is_finite());
        Estimate {
            window,
            status: report.status,
            conductors: report
                .conductors
                .iter()
                .map(|c| ConductorEstimate {
                    name: c.name.clone(),
                    ground_wire: c.ground_wire,
                    amplitude_m: finite(c.amplitude_m),
                    amplitude_ci95_m: interval(c.amplitude_ci95_m),
                    frequency_hz: finite(c.frequency_hz),
                    frequency_ci95_hz: interval(c.frequency_ci95_hz),
                    tracked_frames: c.track.tracked,
                    frames: c.track.frames,
                    quality: c.quality.clone(),
                })
                .collect(),
            pairs: report
                .pairs
                .iter()
                .map(|p| PairEstimate {
                    conductors: p.conductors.clone(),
                    adjacent: p.adjacent,
                    min_spacing_m: finite(p.min_spacing_m),
                    min_spacing_ci95_m: interval(p.min_spacing_ci95_m),
                    quality: p.quality.clone(),
                })
                .collect(),
            min_spacing: report.min_spacing.clone().filter(|m| {
                m.min_spacing_m.is_finite() && m.min_spacing_ci95_m.iter().all(|x| x.is_finite())
            }),
            warnings: report.warnings.clone(),
        }
    }
}

/// Raised or cleared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmChange {
    /// The condition began.
    Raised,
    /// The condition ended.
    Cleared,
}

/// What an alarm is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmKind {
    /// A conductor's amplitude above its threshold.
    Amplitude,
    /// A pair's minimum spacing below the clearance.
    Spacing,
    /// A galloping frequency outside its band.
    Frequency,
    /// A conductor no longer tracked.
    ConductorLost,
    /// A sensor (laser range, gimbal) no longer reporting.
    SensorLost,
}

/// The unit of an alarm's value and threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Unit {
    /// Metres.
    #[serde(rename = "m")]
    M,
    /// Hertz.
    #[serde(rename = "Hz")]
    Hz,
}

/// An alarm raised or cleared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmEvent {
    /// Raised or cleared.
    pub event: AlarmChange,
    /// What it is about.
    pub alarm: AlarmKind,
    /// The conductors (one) or the pair (two) it concerns, by name.
    pub conductors: Vec<String>,
    /// The measured value, in `unit` (null for a lost conductor or sensor).
    pub value: Option<f64>,
    /// Its 95 % interval.
    pub ci95: Option<[f64; 2]>,
    /// The threshold crossed, in `unit`.
    pub threshold: Option<f64>,
    /// The unit of `value`, `ci95` and `threshold`.
    pub unit: Option<Unit>,
    /// When, source time in seconds since the start of the stream.
    pub t_s: f64,
    /// The video frame index, when known.
    pub frame: Option<u64>,
    /// A sentence a grid engineer reads.
    pub message: String,
}

/// The decimated displacement series at a conductor's amplitude station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Displacement {
    /// The conductor's name.
    pub conductor: String,
    /// Where along the span, metres from the laser's aim point.
    pub station_x_m: f64,
    /// Source time of the first sample, seconds since the start of the stream.
    pub t0_s: f64,
    /// Time between samples, seconds.
    pub dt_s: f64,
    /// Vertical displacement, metres; a sample that is not a number (a frame the conductor
    /// was lost on) is written `null` and read back as NaN.
    #[serde(with = "nan_as_null")]
    pub d_m: Vec<f64>,
}

/// `Vec<f64>` with NaN written as `null` (JSON has no NaN) and `null` read back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let v: Vec<Option<f64>> = v.iter().map(|x| x.is_finite().then_some(*x)).collect();
        v.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let v: Vec<Option<f64>> = Vec::deserialize(d)?;
        Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    }
}
