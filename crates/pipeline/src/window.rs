//! A stretch of a run's frames, measured by stage 4: the whole clip at the end of `measure`,
//! or the last `--window-s` of a live run while its tracking goes on.

use crate::checks::Checks;
use crate::history::Lines;
use crate::run::{Outcome, PipelineError, Tracking};
use crate::stabilise::ShakeRecord;
use gallop_camera::Intrinsics;
use gallop_capture::Sensors;
use gallop_geometry::Stabilisation;
use gallop_report::report::Naming;
use gallop_signal::{MeasureConfig, Measurement};

/// What stage 4 needs of a stretch of frames: an owned copy, so it can be measured on
/// another thread ([`crate::Run::window`]).
#[derive(Debug, Clone)]
pub struct Window {
    pub(crate) camera: Intrinsics,
    pub(crate) sensors: Sensors,
    pub(crate) measure: MeasureConfig,
    pub(crate) names: Option<Vec<String>>,
    pub(crate) ground_wire: Option<usize>,
    pub(crate) times_s: Vec<f64>,
    pub(crate) centrelines: Lines,
    pub(crate) shake: ShakeRecord,
    pub(crate) checks: Checks,
    pub(crate) tracking: Tracking,
}

impl Window {
    /// Analysed frames in the window.
    pub fn frames(&self) -> usize {
        self.times_s.len()
    }

    /// Times of the first and last frame, seconds.
    pub fn span_s(&self) -> Option<[f64; 2]> {
        Some([*self.times_s.first()?, *self.times_s.last()?])
    }

    /// Removes the shake, maps the centrelines to metres and measures the galloping
    /// parameters (stage 4), then adds the tracking checks' findings and names the
    /// conductors.
    pub fn measure(mut self) -> Result<Outcome, PipelineError> {
        let stabilisation = self.shake.apply(
            &self.camera,
            &self.sensors,
            &self.times_s,
            &mut self.centrelines,
        );
        let input = gallop_geometry::ClipInput {
            frame_times_s: &self.times_s,
            centrelines: &self.centrelines,
            intrinsics: &self.camera,
            sensors: &self.sensors,
        };
        let mut measurement = gallop_signal::measure(&input, &self.measure)?;
        self.checks
            .apply(&mut measurement, &self.tracking.prompts, self.camera.fx);
        unremoved_shake(&mut measurement, &stabilisation);
        let naming = Naming::assign(&measurement.order, self.names.as_deref(), self.ground_wire)
            .map_err(PipelineError::Naming)?;
        Ok(Outcome {
            measurement,
            tracking: self.tracking,
            naming,
            stabilisation,
        })
    }
}

/// Without a background to measure it on, shake stays in the motion: say so, and widen each
/// amplitude's interval by the motion the galloping model does not explain.
fn unremoved_shake(m: &mut Measurement, s: &Stabilisation) {
    if s.status != gallop_geometry::StabilisationStatus::NoBackground {
        return;
    }
    let widened: Vec<String> = m
        .conductors
        .iter_mut()
        .filter_map(|c| c.widen_for_shake().map(|n| (c.conductor, n)))
        .map(|(c, n)| format!("conductor {c} by {n:.3} m"))
        .collect();
    m.warnings.push(if widened.is_empty() {
        s.message.clone()
    } else {
        format!(
            "{}; the amplitude intervals are widened by four deviations of the motion beyond the galloping model ({})",
            s.message,
            widened.join(", ")
        )
    });
}
