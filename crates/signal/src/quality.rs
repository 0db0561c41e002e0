//! The self-checks' verdict on each measured value: ok, suspect (reported, with the reason),
//! or not measurable. One mechanism for every stage: the tracking stage, the geometry and the
//! signal analysis all add their findings to the same [`Quality`].

use crate::quantity::{NotMeasurable, Quantity};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The values a conductor's quality rates, by their names in the report.
pub const CONDUCTOR_VALUES: [&str; 3] = ["amplitude_m", "frequency_hz", "stationary"];

/// The value a pair's quality rates.
pub const PAIR_VALUES: [&str; 1] = ["min_spacing_m"];

/// How far a value can be trusted, from best to worst (the order is used: a quality's status
/// is the worst of its values').
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Every self-check passed: the value is right within its interval.
    Ok,
    /// Reported, but a self-check failed: the value may be wrong; see the reasons.
    Suspect,
    /// No value (its reason says why).
    NotMeasurable,
}

impl Status {
    /// The status as serialised (`ok`, `suspect`, `not_measurable`).
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Suspect => "suspect",
            Status::NotMeasurable => "not_measurable",
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One failed self-check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Finding {
    /// Machine-readable code (`sensors_partial`, `off_ridge`, `too_few_cycles`, ...).
    pub code: String,
    /// The value it concerns (`amplitude_m`, `frequency_hz`, `min_spacing_m`, ...).
    pub value: String,
    /// What it does to that value.
    pub status: Status,
    /// For a person, with the numbers that decided it and what to do.
    pub message: String,
}

/// The self-checks' verdict on one conductor or one pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// The worst of `values`.
    pub status: Status,
    /// Each value's status, by the value's name in the report.
    pub values: BTreeMap<String, Status>,
    /// Every failed check, in the order found.
    pub reasons: Vec<Finding>,
}

impl Quality {
    /// The reasons with a cause shared by several values once: each distinct (code, message)
    /// in first-seen order, with the values it concerns (what the terminal summary and
    /// report.html list).
    pub fn grouped_reasons(&self) -> Vec<(Vec<&str>, &Finding)> {
        let mut out: Vec<(Vec<&str>, &Finding)> = Vec::new();
        for f in &self.reasons {
            match out
                .iter_mut()
                .find(|(_, g)| g.code == f.code && g.message == f.message)
            {
                Some((values, _)) => values.push(f.value.as_str()),
                None => out.push((vec![f.value.as_str()], f)),
            }
        }
        out
    }

    /// A verdict on `values`, all ok until a check says otherwise.
    pub fn new(values: &[&str]) -> Self {
        Quality {
            status: Status::Ok,
            values: values.iter().map(|v| (v.to_string(), Status::Ok)).collect(),
            reasons: Vec::new(),
        }
    }

    /// Records a failed check on `value` (a value not yet listed is added). A value's status
    /// only gets worse: a suspect finding does not revive a value that is not measurable.
    pub fn flag(&mut self, value: &str, status: Status, code: &str, message: impl Into<String>) {
        let message = message.into();
        let slot = self.values.entry(value.to_string()).or_insert(Status::Ok);
        *slot = (*slot).max(status);
        self.status = self.status.max(status);
        // One finding per (code, value): several stages may notice the same thing.
        if !self
            .reasons
            .iter()
            .any(|r| r.code == code && r.value == value)
        {
            self.reasons.push(Finding {
                code: code.into(),
                value: value.into(),
                status,
                message,
            });
        }
    }

    /// Records `q`'s reason when it was not measured.
    pub fn flag_missing<T>(&mut self, value: &str, q: &Quantity<T>) {
        if let Some(NotMeasurable { code, reason }) = q.reason() {
            self.flag(value, Status::NotMeasurable, code.code(), reason.clone());
        }
    }

    /// Marks every value (measured ones only) suspect for the same cause.
    pub fn flag_all(&mut self, code: &str, message: impl Into<String>) {
        let message = message.into();
        let names: Vec<String> = self.values.keys().cloned().collect();
        for v in names {
            if self.values[&v] != Status::NotMeasurable {
                self.flag(&v, Status::Suspect, code, message.clone());
            }
        }
    }

    /// The status of one value (`Ok` when it is not listed).
    pub fn of(&self, value: &str) -> Status {
        self.values.get(value).copied().unwrap_or(Status::Ok)
    }

    /// The findings on one value.
    pub fn reasons_for<'a>(&'a self, value: &'a str) -> impl Iterator<Item = &'a Finding> + 'a {
        self.reasons.iter().filter(move |r| r.value == value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quantity::Reason;

    #[test]
    fn status_is_the_worst_of_the_values() {
        let mut q = Quality::new(&["amplitude_m", "frequency_hz"]);
        assert_eq!(q.status, Status::Ok);
        q.flag("amplitude_m", Status::Suspect, "off_ridge", "left the wire");
        assert_eq!(q.status, Status::Suspect);
        assert_eq!(q.of("frequency_hz"), Status::Ok);
        let nm: Quantity<f64> = Quantity::not(Reason::TooFewCycles, "1.2 cycles");
        q.flag_missing("frequency_hz", &nm);
        assert_eq!(q.status, Status::NotMeasurable);
        // Suspect does not revive a missing value, and duplicates are dropped.
        q.flag_all("sensors_partial", "sensors cover 70 %");
        q.flag_all("sensors_partial", "sensors cover 70 %");
        assert_eq!(q.of("frequency_hz"), Status::NotMeasurable);
        assert_eq!(q.reasons.len(), 3, "{:?}", q.reasons);
        assert_eq!(q.reasons_for("amplitude_m").count(), 2);
        let json = serde_json::to_value(&q).unwrap();
        assert_eq!(json["status"], "not_measurable");
        assert_eq!(json["values"]["amplitude_m"], "suspect");
        assert_eq!(json["reasons"][1]["code"], "too_few_cycles");
    }
}
