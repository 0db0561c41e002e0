//! A measured value or an explicit "not measurable" with its reason: results never hold NaN.

use serde::{Deserialize, Serialize};
use std::fmt;

/// Why a quantity could not be measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// The clip holds fewer galloping cycles than the analysis needs.
    TooFewCycles,
    /// The conductor has no centreline in most frames.
    MostlyLost,
    /// No span station is seen in most frames (or the pair shares none).
    NoCommonStations,
    /// The spectrum has no clear peak in the galloping band (the conductor hardly moves, or
    /// the motion is noise).
    NoDominantPeak,
    /// The analysis frame rate cannot resolve the galloping band.
    FrameRateTooLow,
    /// The series is too short for the test.
    SeriesTooShort,
    /// The frequency is not measurable, and this quantity needs it.
    NeedsFrequency,
    /// The series does not vary at all.
    ConstantSeries,
    /// No laser range reading falls within the clip: nothing fixes the metric scale.
    NoRangeSamples,
    /// A laser range reading is zero or negative.
    RangeNotPositive,
    /// The gimbal pitch is beyond ±89°: the span plane is seen edge-on.
    PitchOutOfRange,
}

impl Reason {
    /// The code as serialised.
    pub fn code(self) -> &'static str {
        match self {
            Reason::TooFewCycles => "too_few_cycles",
            Reason::MostlyLost => "mostly_lost",
            Reason::NoCommonStations => "no_common_stations",
            Reason::NoDominantPeak => "no_dominant_peak",
            Reason::FrameRateTooLow => "frame_rate_too_low",
            Reason::SeriesTooShort => "series_too_short",
            Reason::NeedsFrequency => "needs_frequency",
            Reason::ConstantSeries => "constant_series",
            Reason::NoRangeSamples => "no_range_samples",
            Reason::RangeNotPositive => "range_not_positive",
            Reason::PitchOutOfRange => "pitch_out_of_range",
        }
    }
}

/// A quantity that could not be measured: a machine-readable code and a sentence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NotMeasurable {
    /// The reason, as a code.
    pub code: Reason,
    /// The reason, for a person, with the numbers that decided it.
    pub reason: String,
}

impl fmt::Display for NotMeasurable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "not measurable ({}): {}", self.code.code(), self.reason)
    }
}

/// A result: measured, or not measurable with the reason.
///
/// Serialised with a `status` tag: `{"status": "measured", ...the fields of T}` or
/// `{"status": "not_measurable", "code": "too_few_cycles", "reason": "..."}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Quantity<T> {
    /// The measured value.
    Measured(T),
    /// Why there is none.
    NotMeasurable(NotMeasurable),
}

impl<T> Quantity<T> {
    /// A not-measurable result.
    pub fn not(code: Reason, reason: impl Into<String>) -> Self {
        Quantity::NotMeasurable(NotMeasurable {
            code,
            reason: reason.into(),
        })
    }

    /// The value, if measured.
    pub fn value(&self) -> Option<&T> {
        match self {
            Quantity::Measured(v) => Some(v),
            Quantity::NotMeasurable(_) => None,
        }
    }

    /// The reason, if not measured.
    pub fn reason(&self) -> Option<&NotMeasurable> {
        match self {
            Quantity::Measured(_) => None,
            Quantity::NotMeasurable(n) => Some(n),
        }
    }

    /// Whether it was measured.
    pub fn is_measured(&self) -> bool {
        matches!(self, Quantity::Measured(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct V {
        amplitude_m: f64,
    }

    #[test]
    fn serialises_with_a_status_tag() {
        let m: Quantity<V> = Quantity::Measured(V { amplitude_m: 2.0 });
        assert_eq!(
            serde_json::to_string(&m).unwrap(),
            r#"{"status":"measured","amplitude_m":2.0}"#
        );
        let n: Quantity<V> = Quantity::not(Reason::TooFewCycles, "1.2 cycles; 3 needed");
        let s = serde_json::to_string(&n).unwrap();
        assert_eq!(
            s,
            r#"{"status":"not_measurable","code":"too_few_cycles","reason":"1.2 cycles; 3 needed"}"#
        );
        let back: Quantity<V> = serde_json::from_str(&s).unwrap();
        assert_eq!(back, n);
        assert!(n.reason().unwrap().to_string().contains("too_few_cycles"));
        assert_eq!(m.value().unwrap().amplitude_m, 2.0);
    }
}
