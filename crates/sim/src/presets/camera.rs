//! Issue 13's camera effects beyond tripod shake: auto-exposure and white-balance steps, focus
//! breathing, a rolling shutter and a drifting gimbal, each on the shake presets' scene (two
//! phases in front of a treeline and broken cloud, `shake-still`) with a few parameters
//! changed.

use super::shaken;
use crate::scene::{ExposureChange, FocusSpec, GimbalDriftSpec, Scene};

/// An exposure (and white-balance) change at `t_s` over `ramp_s`.
fn change(t_s: f64, ramp_s: f64, gain: f64, wb_rgb: [f64; 3]) -> ExposureChange {
    ExposureChange {
        t_s,
        ramp_s,
        gain,
        wb_rgb,
    }
}

/// Auto-exposure hunting as clouds pass: jumps between two frames of -30 % to +20 %, slow
/// ramps, and the white balance drifting warm then cool, partly in steps with the exposure.
pub(super) fn exposure_steps() -> Scene {
    let mut s = shaken(0.0, true);
    s.look.exposure = 0.8;
    s.look.exposure_changes = vec![
        change(3.02, 0.0, 1.2, [1.0, 1.0, 1.0]),
        change(6.02, 0.0, 0.7, [1.0, 1.0, 1.0]),
        change(9.0, 2.0, 1.0, [1.15, 1.0, 0.85]),
        change(13.02, 0.0, 1.15, [0.9, 1.0, 1.12]),
        change(16.0, 3.0, 0.85, [1.0, 1.0, 1.0]),
    ];
    s
}

/// The lens breathing through one slow focus cycle over the clip: the image scale grows to
/// +0.4 % at 10 s and back, the defocus blur to 1.2 px (sigma) with it.
pub(super) fn focus_breathing() -> Scene {
    let mut s = shaken(0.0, true);
    s.camera.focus = FocusSpec {
        magnification: 0.004,
        defocus_px: 1.2,
        period_s: 20.0,
    };
    s
}

/// `shake-0.1` read out by a rolling shutter: 30 ms from the top row to the bottom, so the
/// shake and the galloping skew each frame.
pub(super) fn rolling_shutter() -> Scene {
    let mut s = shaken(0.1, true);
    s.camera.readout_ms = 30.0;
    s
}

/// The gimbal creeping 0.5 deg in pan and -0.3 deg in tilt over the clip (a loose clamp or a
/// slow servo), which its encoders record in `sensors.csv`.
pub(super) fn gimbal_drift() -> Scene {
    let mut s = shaken(0.0, true);
    s.camera.drift = GimbalDriftSpec {
        pan_deg: 0.5,
        tilt_deg: -0.3,
    };
    s
}
