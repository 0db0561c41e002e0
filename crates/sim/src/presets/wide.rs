//! Issue 13's wide conductors and fittings: a telephoto view (15-30 px wires), ~10 px wires
//! with a clamp and a dropper at the tap point and the common dampers and spheres, and lit
//! wires brighter than the sky (partly both along one wire).

use super::{horizontal_phases, vertical_phases};

use crate::scene::{FittingKind, FittingSpec, ModeSpec, Scene};

/// A fitting of `kind` at `station_x_m` with its typical size and colour.
fn fitting(kind: FittingKind, station_x_m: f64) -> FittingSpec {
    FittingSpec {
        kind,
        station_x_m,
        ..FittingSpec::default()
    }
}

/// The 1/2.8" sensor (1920x1080 at 2.9 um) read out at 1280x720: 4.35 um effective pixels.
const SENSOR_2_8_PIXEL_UM: f64 = 4.35;

/// A 50 mm lens on the 1/2.8" sensor, looking up at an iced 10 kV-class line from a few tens
/// of metres: the near phase ~29 px wide, the far one ~17 px. (No fittings: at this scale a
/// 0.3 m clamp is a sleeve 180 px long and 70 px thick; `wide-fittings` has them at 10 px.)
pub(super) fn wide_telephoto() -> Scene {
    let mut s = Scene::default();
    s.span.length_m = 120.0;
    s.gallop.amplitude_m = 0.35;
    s.gallop.frequency_hz = 0.8;
    // The near phase, and one of the other circuit 10 m further back and 9 m higher: just
    // above the near one's line of sight, at about 1.6 times its distance.
    s.conductors = horizontal_phases(2, 0.0, 16.0, 10.0, 2.5, 35.0);
    s.conductors[1].a_z_m = 25.2;
    s.conductors[1].b_z_m = 25.2;
    for c in &mut s.conductors {
        c.diameter_m = 0.0276;
        c.ice_thickness_m = 0.010;
    }
    s.camera.focal_mm = 50.0;
    s.camera.pixel_um = SENSOR_2_8_PIXEL_UM;
    s.camera.elevation_deg = 40.0;
    s.camera.yaw_deg = 0.0;
    s.laser_target.conductor = 0;
    s.laser_target.station_x_m = 60.0;
    s.look.cloud_cover = 0.2;
    s
}

/// ~10 px wires on a bright overcast sky (a 25 mm lens from ~18 m): a single conductor with
/// a clamp and a dropper loop beside the laser target (where the operator taps), Stockbridge
/// dampers near both ends of the view and an aircraft-warning sphere; above it a 4-bundle
/// with spacer dampers.
pub(super) fn wide_fittings() -> Scene {
    let mut s = Scene::default();
    s.span.length_m = 200.0;
    s.gallop.amplitude_m = 0.5;
    s.gallop.frequency_hz = 0.6;
    s.gallop.modes = vec![ModeSpec::default()];
    let mut c = vertical_phases(2, 0.0, 14.0, 9.6, 3.0, 30.0);
    // Top: the 4-bundle of the circuit behind, 8 m further back (just above the near wire's
    // line of sight); bottom: the single conductor the operator taps.
    c[0].a_y_m = 8.0;
    c[0].b_y_m = 8.0;
    c[0].bundle_count = 4;
    c[0].bundle_spacing_m = 0.45;
    c[0].diameter_m = 0.0216;
    c[0].ice_thickness_m = 0.0;
    c[0].fittings = [97.0, 100.0, 103.0]
        .iter()
        .map(|&x| fitting(FittingKind::SpacerDamper, x))
        .collect();
    c[1].diameter_m = 0.0276;
    c[1].ice_thickness_m = 0.002;
    c[1].fittings = vec![
        fitting(FittingKind::Clamp, 100.4),
        fitting(FittingKind::Dropper, 99.2),
        fitting(FittingKind::StockbridgeDamper, 98.4),
        fitting(FittingKind::StockbridgeDamper, 101.3),
        FittingSpec {
            size_m: 0.6,
            ..fitting(FittingKind::WarningSphere, 102.0)
        },
    ];
    s.conductors = c;
    s.camera.focal_mm = 25.0;
    s.camera.elevation_deg = 45.0;
    s.laser_target.conductor = 1;
    s.laser_target.station_x_m = 100.0;
    // A bright, even overcast: the field report's "thick wire on a bright sky".
    s.look.sky_zenith_rgb = [0.80, 0.82, 0.86];
    s.look.sky_horizon_rgb = [0.88, 0.89, 0.91];
    s.look.cloud_cover = 0.6;
    s.look.cloud_brightness = 1.05;
    s.look.conductor_rgb = [0.12, 0.12, 0.13];
    s
}

/// Dusk with the line lit from below (floodlights of a substation, a low sun): the phases are
/// brighter than the sky; the lowest one is lit only near tower A and goes from bright on
/// dark there to dark on bright near tower B.
pub(super) fn bright_wire() -> Scene {
    let mut s = Scene::default();
    s.span.length_m = 260.0;
    s.gallop.amplitude_m = 1.5;
    s.gallop.frequency_hz = 0.45;
    s.conductors = vertical_phases(3, 0.0, 20.0, 4.0, 6.0, 40.0);
    for c in &mut s.conductors {
        c.diameter_m = 0.0276;
        c.ice_thickness_m = 0.012;
    }
    // Lit up to station 128 m, unlit (dark on the sky) from 134 m: the two looks meet in
    // the middle of the view.
    s.conductors[2].rgb_b = Some([0.03, 0.03, 0.03]);
    s.conductors[2].rgb_ramp_x_m = Some([128.0, 134.0]);
    s.camera.focal_mm = 16.0;
    s.camera.elevation_deg = 24.0;
    s.laser_target.conductor = 1;
    s.laser_target.station_x_m = 130.0;
    s.look.sky_zenith_rgb = [0.20, 0.22, 0.30];
    s.look.sky_horizon_rgb = [0.50, 0.44, 0.40];
    s.look.cloud_cover = 0.4;
    s.look.cloud_brightness = 0.9;
    s.look.conductor_rgb = [0.90, 0.86, 0.76];
    s.look.exposure = 0.8;
    s.clutter.ridge = true;
    s
}
