//! Issue 16's clutter: scenes full of line-like things that are not conductors, for the
//! automatic detector (`gallop eval --detect`). The truth lists the conductors only: trees,
//! towers, insulator strings, the far line, birds and droppers are drawn but are not in it.

use super::vertical_phases;
use crate::scene::{FarLineSpec, FittingKind, FittingSpec, Scene};

/// Three vertical phases of a 300 m span, seen from 18 deg below, galloping at 0.45 Hz.
fn three_phases() -> Scene {
    let mut s = Scene::default();
    s.gallop.amplitude_m = 2.0;
    s.gallop.frequency_hz = 0.45;
    s.conductors = vertical_phases(3, 0.0, 20.0, 8.0, 7.0, 45.0);
    s.camera.elevation_deg = 18.0;
    s.laser_target.conductor = 1;
    s.look.cloud_cover = 0.4;
    s
}

/// Tall bare trees whose crowns reach up past the lowest phase and touch the middle one.
pub(super) fn trees() -> Scene {
    let mut s = three_phases();
    s.clutter.trees = 5;
    s.clutter.tree_height_frac = 0.85;
    s
}

/// Looking along the line towards tower A, 30 m away: its lattice, cross-arms and insulator
/// strings stand at the left edge of the view, where the phases leave it.
pub(super) fn tower() -> Scene {
    let mut s = Scene::default();
    s.gallop.amplitude_m = 1.5;
    s.gallop.frequency_hz = 0.5;
    s.conductors = vertical_phases(3, 0.0, 18.0, 6.0, 7.0, 40.0);
    s.camera.elevation_deg = 20.0;
    s.camera.yaw_deg = -30.0;
    s.laser_target.conductor = 1;
    s.laser_target.station_x_m = 30.0;
    s.look.cloud_cover = 0.3;
    s
}

/// A second line 150 m behind on higher ground (another circuit's span, sheltered and
/// still): three thin wires between the lower phases in the image. It is not a line to
/// measure: `not_conductor`.
pub(super) fn far_line() -> Scene {
    let mut s = three_phases();
    s.clutter.far_line = Some(FarLineSpec {
        behind_m: 150.0,
        wires: 3,
        lowest_z_m: 60.0,
        spacing_m: 7.0,
        sag_m: 9.0,
        diameter_m: 0.0216,
    });
    s
}

/// Birds perched along the phases (a dozen on the middle one, a few on the others), moving
/// with the wire.
pub(super) fn birds() -> Scene {
    let mut s = three_phases();
    let bird = |x: f64| FittingSpec {
        kind: FittingKind::Bird,
        station_x_m: x,
        ..FittingSpec::default()
    };
    s.conductors[0].fittings = [120.0, 171.0].map(bird).to_vec();
    s.conductors[1].fittings = (0..12).map(|k| bird(118.0 + 5.3 * k as f64)).collect();
    s.conductors[2].fittings = [130.0, 140.5, 190.0].map(bird).to_vec();
    s
}

/// Dropper loops hanging 2-3 m below the phases every 15-20 m across the view.
pub(super) fn droppers() -> Scene {
    let mut s = three_phases();
    for (k, c) in s.conductors.iter_mut().enumerate() {
        c.fittings = (0..7)
            .map(|j| FittingSpec {
                kind: FittingKind::Dropper,
                station_x_m: 95.0 + 17.0 * j as f64 + 5.0 * k as f64,
                size_m: 2.0 + 0.5 * ((j + k) % 3) as f64,
                ..FittingSpec::default()
            })
            .collect();
    }
    s
}

/// Grey winter dusk, snow falling and lying on the branches of tall trees below the phases:
/// bright lines along the top of every branch that is not steep.
pub(super) fn snow_branches() -> Scene {
    let mut s = three_phases();
    super::winter(&mut s, 0.5, 1500);
    s.clutter.trees = 6;
    s.clutter.tree_height_frac = 0.7;
    s.clutter.tree_snow = 0.8;
    s
}
