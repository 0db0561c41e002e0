//! The self-checks of stage 4b: what the signal analysis can tell about its own values. Each
//! failed check marks a value suspect (or not measurable) in its [`Quality`] with a reason a
//! user can act on; the tracking stage adds its own findings to the same verdicts.

use crate::quality::{Quality, Status};
use crate::result::Measurement;
use gallop_geometry::ClipInput;

/// Largest motion beyond the galloping model (camera shake, jitter), as four robust standard
/// deviations over the amplitude: beyond it the sliding-window peak-to-trough reads noise
/// peaks as galloping (clean scenes stay under 1 %, a tripod rocking in the wind reaches 8 %).
const MAX_NOISE_SHARE: f64 = 0.03;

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
        q.flag_missing("amplitude_m", &c.amplitude);
        q.flag_missing("frequency_hz", &c.frequency);
        q.flag_missing("stationary", &c.stationarity);
        if let Some((gaps, n)) = frames_without_attitude {
            sensor_gaps(q, gaps, n);
        }
        motion_noise(c);
    }
    let noisy: Vec<usize> = m
        .conductors
        .iter()
        .filter(|c| {
            c.quality
                .reasons_for("amplitude_m")
                .any(|r| r.code == "motion_noise")
        })
        .map(|c| c.conductor)
        .collect();
    for p in &mut m.pairs {
        if let Some(&c) = noisy.iter().find(|&&c| c == p.a || c == p.b) {
            if p.quality.of("min_spacing_m") == Status::Ok {
                p.quality.flag(
                    "min_spacing_m",
                    Status::Suspect,
                    "motion_noise",
                    format!(
                        "conductor {c} moves with noise beyond the galloping model (see its amplitude): the minimum over the clip reads its troughs as closer than they are"
                    ),
                );
            }
        }
    }
    for p in &mut m.pairs {
        p.quality.flag_missing("min_spacing_m", &p.spacing);
        if let Some((gaps, n)) = frames_without_attitude {
            sensor_gaps(&mut p.quality, gaps, n);
        }
    }
    for s in &sensor_checks {
        m.flag_metric(&s.code, &s.message);
    }
}

/// Flags the amplitude when the displacement holds motion the galloping model does not explain.
fn motion_noise(c: &mut crate::result::ConductorResult) {
    let (Some(a), Some(sigma_m)) = (c.amplitude.value(), c.motion_noise_m()) else {
        return;
    };
    let share = 4.0 * sigma_m / a.amplitude_m.max(1e-9);
    if share > MAX_NOISE_SHARE {
        c.quality.flag(
            "amplitude_m",
            Status::Suspect,
            "motion_noise",
            format!(
                "the displacement moves {sigma_m:.3} m (robust standard deviation) beyond the galloping model, {:.1} % of the amplitude in four deviations (at most {:.0} % is trusted): camera shake or tracking jitter, which the peak-to-trough reads as galloping; steady the tripod, or frame static background (trees, a building, a tower) with the conductors so the stabilisation can measure the shake",
                100.0 * share,
                100.0 * MAX_NOISE_SHARE
            ),
        );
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
