//! `POST /api/captures/{name}/preview`: taps on frame 0 -> the snapped prompts and the line
//! each conductor's tracker will follow.
//!
//! The preview is frame 0 of a real run: the engine builds the run exactly as a measurement
//! would, and [`gallop_pipeline::Run::push`] adsorbs the taps, checks them together (off
//! every conductor, two on one conductor) and starts the trackers; what it returns is what
//! the run will start from, not a second guess at it.

use super::{blocking, ApiError};
use crate::{AppState, Job};
use axum::extract::{Path, State};
use axum::Json;
use gallop_pipeline::Run;
use gallop_report::report::Naming;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// One conductor of a preview.
#[derive(Debug, Serialize)]
pub struct PreviewConductor {
    /// The tap (tap order).
    pub tap: usize,
    /// Its name as the run will give it (`A`, `B`, ... top down on frame 0, or the given
    /// name; a side-by-side layout is ordered by the measurement).
    pub name: String,
    /// Where the operator tapped.
    pub tap_px: [f64; 2],
    /// The adsorbed prompt (the conductor's centre; a bundle's centre).
    pub prompt_px: [f64; 2],
    /// How far the tap moved, px.
    pub moved_px: f64,
    /// The conductor's width, px.
    pub width_px: f64,
    /// Sub-conductors seen at the tap (1: a single conductor).
    pub sub_conductors: usize,
    /// The traced line on frame 0 (decimated), or `None` if no centreline could be fitted.
    pub line_px: Option<Vec<[f32; 2]>>,
}

/// The answer to a preview.
#[derive(Debug, Serialize)]
pub struct Preview {
    /// Per tap, in tap order.
    pub conductors: Vec<PreviewConductor>,
    /// The time the server took, milliseconds.
    pub took_ms: f64,
}

/// Adsorbs the taps and traces the lines on frame 0; a refused tap is a 422 naming it.
pub async fn preview(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Json(mut job): Json<Job>,
) -> Result<Json<Preview>, ApiError> {
    job.validate().map_err(ApiError::bad)?;
    let dir = state.data.capture(&name).map_err(ApiError::missing)?;
    state
        .data
        .resolve_files(&mut job, &dir)
        .map_err(ApiError::bad)?;
    let p = blocking(move || {
        let t0 = Instant::now();
        let (capture, frame) = state.frames.get(&dir, 0)?;
        preview_on(
            state.engine.as_ref(),
            &job,
            &dir,
            &capture.meta,
            &capture.sensors,
            &frame,
            t0,
        )
    })
    .await?;
    Ok(Json(p))
}

/// The preview of `job` on `frame` (the first frame of the run to come): the run built by
/// the engine as the measurement (or monitor) will build it, and that frame pushed through.
pub(crate) fn preview_on(
    engine: &dyn crate::Engine,
    job: &Job,
    source: &std::path::Path,
    meta: &gallop_capture::CaptureMeta,
    sensors: &gallop_capture::Sensors,
    frame: &gallop_capture::Frame,
    t0: Instant,
) -> Result<Preview, ApiError> {
    let (mut config, factory, taps) = engine
        .setup(job, source, meta)
        .map_err(|e| ApiError::refused(format!("{e:#}")))?;
    // The shake is measured from frame 1 on; starting its reference here would only slow
    // the answer down.
    config.stabilise.enabled = false;
    let mut run = Run::new(meta, sensors, factory, taps, config)
        .map_err(|e| ApiError::refused(e.to_string()))?;
    let result = run
        .push(frame)
        .map_err(|e| ApiError::refused(e.to_string()))?;
    let prompts = run.prompts();
    let mut order: Vec<usize> = (0..prompts.len()).collect();
    order.sort_by(|&a, &b| prompts[a].centre_px[1].total_cmp(&prompts[b].centre_px[1]));
    let given = (!job.names.is_empty()).then_some(job.names.as_slice());
    let naming = Naming::assign(&order, given, job.ground_wire).map_err(ApiError::bad)?;
    let conductors = prompts
        .iter()
        .zip(&result.conductors)
        .map(|(p, c)| PreviewConductor {
            tap: p.tap,
            name: naming.of(p.tap),
            tap_px: p.tap_px,
            prompt_px: p.centre_px,
            moved_px: p.moved_px,
            width_px: p.width_px,
            sub_conductors: p.sub_offsets.len().max(1),
            line_px: c
                .centreline
                .as_ref()
                .map(|cl| crate::runs::decimate(&cl.points_px)),
        })
        .collect();
    Ok(Preview {
        conductors,
        took_ms: t0.elapsed().as_secs_f64() * 1e3,
    })
}
