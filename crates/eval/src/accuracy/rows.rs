//! The rows of `gallop bench accuracy`, its settings, and the scene each seed of a row
//! measures.

use gallop_sim::scene::ConductorSpec;
use gallop_sim::{Scene, SimError};

/// How the bench measures each seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Seeds per row (1..=seeds).
    pub seeds: u64,
    /// Frames per clip at the scene's 25 fps.
    pub frames: usize,
    /// Analysis frame rate (frames are picked by the streaming core's rule).
    pub analysis_fps: f64,
    /// Gaussian noise added to the truth centrelines' v coordinate, pixels.
    pub pixel_noise: f64,
    /// Monte-Carlo replicates for the span-plane intervals.
    pub replicates: usize,
}

/// How the phases hang.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrangement {
    /// One above the other, 4 m apart (a 110 kV double-circuit side).
    Vertical,
    /// Side by side, 5 m apart.
    Horizontal,
}

/// One row of the table: a variation of the paper's Table 5 scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The row's name, as printed (and matched by `--rows`).
    pub name: &'static str,
    /// Camera elevation, degrees.
    pub elevation_deg: f64,
    /// Camera yaw off the span's normal, degrees.
    pub yaw_deg: f64,
    /// Galloping orbit's axis ratio (0: in the vertical plane).
    pub axis_ratio: f64,
    /// How the three phases hang.
    pub arrangement: Arrangement,
    /// Whether the span azimuth is given to the geometry (else the vanishing point finds it).
    pub reveal_span_azimuth: bool,
    /// In-plane galloping: the targets and the coverage apply.
    pub in_plane: bool,
    /// The paper's Table 5 (without IPM, with IPM + ELT), metres, where it has the row.
    pub paper: Option<(f64, f64)>,
}

/// The rows of `gallop bench accuracy`, in order.
pub fn rows() -> Vec<Row> {
    let base = Row {
        name: "",
        elevation_deg: 30.0,
        yaw_deg: 0.0,
        axis_ratio: 0.0,
        arrangement: Arrangement::Vertical,
        reveal_span_azimuth: true,
        in_plane: true,
        paper: None,
    };
    vec![
        Row {
            name: "elevation 15",
            elevation_deg: 15.0,
            paper: Some((0.12, 0.08)),
            ..base.clone()
        },
        Row {
            name: "elevation 30",
            elevation_deg: 30.0,
            paper: Some((0.31, 0.15)),
            ..base.clone()
        },
        Row {
            name: "elevation 45",
            elevation_deg: 45.0,
            paper: Some((0.58, 0.28)),
            ..base.clone()
        },
        Row {
            name: "elevation 60",
            elevation_deg: 60.0,
            paper: Some((0.94, 0.42)),
            ..base.clone()
        },
        Row {
            name: "yaw 30 (elev 30)",
            yaw_deg: 30.0,
            ..base.clone()
        },
        Row {
            name: "no span azimuth, VP (elev 30, yaw 20)",
            yaw_deg: 20.0,
            reveal_span_azimuth: false,
            ..base.clone()
        },
        Row {
            name: "horizontal phases (elev 30)",
            arrangement: Arrangement::Horizontal,
            ..base.clone()
        },
        Row {
            name: "elliptical 0.4 (elev 30)",
            axis_ratio: 0.4,
            in_plane: false,
            ..base.clone()
        },
        Row {
            name: "elliptical 0.4 (elev 60)",
            elevation_deg: 60.0,
            axis_ratio: 0.4,
            in_plane: false,
            ..base
        },
    ]
}

/// The paper's Table 5 condition (2.0 m, 0.5 Hz, clear weather) with three phases.
pub(super) fn scene(row: &Row, seed: u64, frames: usize) -> Result<Scene, SimError> {
    let name = match row.elevation_deg as u32 {
        15 => "table5-15",
        45 => "table5-45",
        60 => "table5-60",
        _ => "table5-30",
    };
    let mut s = Scene::preset(name, seed)?;
    s.frames = frames;
    s.camera.elevation_deg = row.elevation_deg;
    s.camera.yaw_deg = row.yaw_deg;
    s.gallop.axis_ratio = row.axis_ratio;
    s.gallop.tilt_deg = 0.0;
    s.sensors.reveal_span_azimuth = row.reveal_span_azimuth;
    // Phase lags of 40° make adjacent phases approach each other (the spacing compresses).
    s.conductors = (0..3)
        .map(|k| {
            let (y, z) = match row.arrangement {
                Arrangement::Vertical => (0.0, 32.0 - 4.0 * k as f64),
                Arrangement::Horizontal => (-5.0 + 5.0 * k as f64, 24.0),
            };
            ConductorSpec {
                label: ["A", "B", "C"][k].into(),
                a_y_m: y,
                b_y_m: y,
                a_z_m: z,
                b_z_m: z,
                phase_lag_deg: 40.0 * k as f64,
                ..ConductorSpec::default()
            }
        })
        .collect();
    s.laser_target.conductor = 1;
    Ok(s)
}
