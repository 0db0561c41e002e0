//! What a careful operator gives gallop for a simulated scene: one tap per phase conductor on
//! frame 0, which of them the laser is aimed at, and where each phase's vertical plane lies
//! relative to the laser conductor's (known from the line's design drawings). `gallop demo`
//! and `gallop eval` tap the simulator's conductors through this, so both tap alike.

use crate::Simulation;

/// The operator's input for one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorInput {
    /// Scene conductor id of each tap, in tap order (phases only; ground wires are not tapped).
    pub conductors: Vec<usize>,
    /// The taps on frame 0, `[u_px, v_px]`, in scene order of the phases.
    pub clicks_px: Vec<[f64; 2]>,
    /// Which tap is on the conductor the laser is aimed at.
    pub laser_tap: usize,
    /// Each tapped phase's plane offset from the laser conductor's, metres across the span
    /// (+ = farther from the camera), as `--plane-offsets-m` takes it.
    pub plane_offsets_m: Vec<f64>,
}

/// Taps every phase where its frame-0 centreline crosses `u_frac` of the image width (or its
/// nearest visible point), `offset_px` below the line as a finger would miss it. `None` when
/// the laser conductor is not a tapped phase or a phase is not visible on frame 0.
pub fn operator_input(sim: &Simulation, u_frac: f64, offset_px: f64) -> Option<OperatorInput> {
    let scene = sim.scene();
    let u_want = u_frac * sim.intrinsics().width as f64;
    let mut input = OperatorInput {
        conductors: Vec::new(),
        clicks_px: Vec::new(),
        laser_tap: usize::MAX,
        plane_offsets_m: Vec::new(),
    };
    let laser = scene.laser_target.conductor;
    let laser_y_m = scene.conductors.get(laser)?.a_y_m;
    for (id, c) in scene.conductors.iter().enumerate() {
        if c.ground_wire {
            continue;
        }
        let line = sim.true_centreline_px(id, 0);
        let p = line
            .iter()
            .min_by(|a, b| (a[0] - u_want).abs().total_cmp(&(b[0] - u_want).abs()))?;
        if id == laser {
            input.laser_tap = input.conductors.len();
        }
        input.conductors.push(id);
        input.clicks_px.push([p[0], p[1] + offset_px]);
        // The camera stands on the -y side, so a larger y is farther from it. The mean of the
        // two attachment points: the plane of a conductor strung between them.
        let y = 0.5 * (c.a_y_m + c.b_y_m);
        input
            .plane_offsets_m
            .push(y - 0.5 * (laser_y_m + scene.conductors[laser].b_y_m));
    }
    (input.laser_tap != usize::MAX).then_some(input)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scene;

    #[test]
    fn taps_every_phase_near_its_line() {
        let scene = Scene::preset("huaian", 1)
            .unwrap()
            .with_overrides(&["frames=2".into()])
            .unwrap();
        let sim = Simulation::new(&scene).unwrap();
        let op = operator_input(&sim, 0.4, 5.0).unwrap();
        // Three phases; the ground wire is not tapped.
        assert_eq!(op.conductors, vec![0, 1, 2]);
        assert_eq!(op.laser_tap, scene.laser_target.conductor);
        assert_eq!(op.plane_offsets_m[op.laser_tap], 0.0);
        for (k, &id) in op.conductors.iter().enumerate() {
            let line = sim.true_centreline_px(id, 0);
            let d = line
                .iter()
                .map(|p| (p[0] - op.clicks_px[k][0]).hypot(p[1] - op.clicks_px[k][1]))
                .fold(f64::INFINITY, f64::min);
            assert!((d - 5.0).abs() < 1.0, "tap {k} is {d} px off");
        }
    }
}
