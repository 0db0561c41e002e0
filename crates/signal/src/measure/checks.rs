//! The self-checks of stage 4b: what the signal analysis can tell about its own values. Each
//! failed check marks a value suspect (or not measurable) in its [`Quality`] with a reason a
//! user can act on; the tracking stage adds its own findings to the same verdicts.

use crate::quality::{Quality, Status};
use crate::result::Measurement;
use gallop_geometry::ClipInput;

/// Share of the analysed frames that may fall in sensor gaps (bridged by interpolation) before
/// the values resting on them are suspect.
const MAX_SENSOR_GAP_FRACTION: f64 = 0.1;

/// The analysed frames the gimbal log covers: from the first to the last frame with an
/// attitude reading near it, `[first, end)`. Frames before or after the log cannot be mapped,
/// and bridging them would bias amplitude and frequency (they are gaps at the clip's ends, not
/// short dropouts), so the clip is measured over the covered frames only.
pub(super) fn sensor_cover(input: &ClipInput) -> [usize; 2] {
    let covered: Vec<bool> = input
        .frame_times_s
        .iter()
        .map(|&t| !input.sensors.at(t).angle_gap)
        .collect();
    match (
        covered.iter().position(|&c| c),
        covered.iter().rposition(|&c| c),
    ) {
        (Some(a), Some(b)) => [a, b + 1],
        // No frame has an attitude: geometry says so with its own error.
        _ => [0, covered.len()],
    }
}

/// The warning for a clip measured over part of its frames only.
pub(super) fn cover_warning(input: &ClipInput, [a, b]: [usize; 2]) -> Option<String> {
    let t = input.frame_times_s;
    if a == 0 && b == t.len() {
        return None;
    }
    let (t0, t1) = (t[0], t[t.len() - 1]);
    Some(format!(
        "sensors.csv's gimbal readings cover {:.2}-{:.2} s of the {t0:.2}-{t1:.2} s clip: measured over those {:.1} s only ({:.0} % of the analysed frames); frames outside the log cannot be mapped to metres",
        t[a],
        t[b - 1],
        t[b - 1] - t[a],
        100.0 * (b - a) as f64 / t.len() as f64
    ))
}

/// Adds the signal stage's findings to every conductor's and pair's quality.
pub(super) fn assess(m: &mut Measurement, frames: usize) {
    let frames_without_attitude = m
        .geometry
        .as_ref()
        .map(|g| (g.frames_without_attitude, frames))
        .filter(|&(_, n)| n > 0);
    let sensor_checks = m
        .geometry
        .as_ref()
        .map(|g| g.sensor_checks.clone())
        .unwrap_or_default();
    for c in &mut m.conductors {
        let q = &mut c.quality;
        for s in &sensor_checks {
            if q.of("amplitude_m") != Status::NotMeasurable {
                q.flag("amplitude_m", Status::Suspect, &s.code, s.message.clone());
            }
        }
        q.flag_missing("amplitude_m", &c.amplitude);
        q.flag_missing("frequency_hz", &c.frequency);
        q.flag_missing("stationary", &c.stationarity);
        if let Some((gaps, n)) = frames_without_attitude {
            sensor_gaps(q, gaps, n);
        }
    }
    for p in &mut m.pairs {
        p.quality.flag_missing("min_spacing_m", &p.spacing);
        for s in &sensor_checks {
            if p.quality.of("min_spacing_m") != Status::NotMeasurable {
                p.quality
                    .flag("min_spacing_m", Status::Suspect, &s.code, s.message.clone());
            }
        }
        if let Some((gaps, n)) = frames_without_attitude {
            sensor_gaps(&mut p.quality, gaps, n);
        }
    }
}

fn sensor_gaps(q: &mut Quality, gaps: usize, frames: usize) {
    let share = gaps as f64 / frames as f64;
    if share > MAX_SENSOR_GAP_FRACTION {
        q.flag_all(
            "sensor_gaps",
            format!(
                "{gaps} of {frames} analysed frames ({:.0} %) fall in gaps of the gimbal log and were bridged by interpolation (at most {:.0} % is trusted); fix the log or measure a range it covers",
                100.0 * share,
                100.0 * MAX_SENSOR_GAP_FRACTION
            ),
        );
    }
}
