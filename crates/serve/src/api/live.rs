//! `/api/live`: the live sources the box was started with (`gallop serve --live`): a frame of
//! each to tap on, and the tap preview on that frame.
//!
//! A live source has no frame 0 waiting on disk: the operator taps on a snapshot, the
//! source's current frame, and the monitor's stage 1 snaps those taps onto the conductors of
//! its own first frame (a tripod does not move between the two; a galloping conductor moves
//! less than the adsorption radius in the second it takes), exactly as `gallop monitor
//! --click` does with taps read off an earlier frame. The snapshot is kept until the operator
//! asks for a fresh one, so the preview and the page show the same frame.

use super::{blocking, preview::preview_on, preview::Preview, ApiError};
use crate::{AppState, Job, LiveSourceInfo};
use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use gallop_capture::{CaptureMeta, Frame};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// A live source's frame the operator taps on.
pub struct Snapshot {
    /// The source's camera.
    pub meta: CaptureMeta,
    /// The frame.
    pub frame: Frame,
}

/// The last snapshot of each live source.
#[derive(Default)]
pub struct Snapshots {
    taken: Mutex<HashMap<String, Arc<Snapshot>>>,
}

impl Snapshots {
    /// Keeps `snap` as the snapshot of `name`.
    fn put(&self, name: &str, snap: Snapshot) {
        if let Ok(mut m) = self.taken.lock() {
            m.insert(name.to_string(), Arc::new(snap));
        }
    }

    /// The kept snapshot of `name`, or a new one when there is none or `fresh`.
    fn get(
        &self,
        state: &AppState,
        name: &str,
        job: &Job,
        fresh: bool,
    ) -> Result<Arc<Snapshot>, ApiError> {
        if !fresh {
            if let Some(s) = self.taken.lock().ok().and_then(|m| m.get(name).cloned()) {
                return Ok(s);
            }
        }
        let (meta, frame) = state
            .engine
            .live_snapshot(name, job)
            .map_err(|e| ApiError::refused(crate::redact(&format!("{e:#}"))))?;
        let snap = Arc::new(Snapshot { meta, frame });
        if let Ok(mut m) = self.taken.lock() {
            m.insert(name.to_string(), snap.clone());
        }
        Ok(snap)
    }
}

/// The source called `name`, if the box offers it (nothing else is ever opened).
pub(crate) fn source_of(state: &AppState, name: &str) -> Result<LiveSourceInfo, ApiError> {
    state
        .engine
        .live_sources()
        .into_iter()
        .find(|s| s.name == name)
        .ok_or_else(|| ApiError::missing(format!("no live source {name:?}")))
}

/// A live job's files: a site profile inside `--data`; the camera is the source's own.
fn resolve(state: &AppState, job: &mut Job) -> Result<(), ApiError> {
    if job.settings.calibration.is_some() {
        return Err(ApiError::bad(
            "settings.calibration: a live source's camera is the one `gallop serve --live-camera` gives",
        ));
    }
    if let Some(name) = job.settings.site_profile.take() {
        let p = state
            .data
            .data_file(&name)
            .map_err(|m| ApiError::bad(format!("settings.site_profile: {m}")))?;
        job.settings.site_profile = Some(p.display().to_string());
    }
    Ok(())
}

/// Every live source the box offers.
pub async fn list(State(state): State<Arc<AppState>>) -> Response {
    Json(serde_json::json!({ "sources": state.engine.live_sources() })).into_response()
}

fn fresh(q: &HashMap<String, String>) -> bool {
    q.get("fresh").is_some_and(|v| v == "1" || v == "true")
}

/// One source: its camera, and the frame its taps go on (`?fresh=1` takes a new one).
pub async fn info(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Response, ApiError> {
    let src = source_of(&state, &name)?;
    let body = blocking(move || {
        let s = state
            .snapshots
            .get(&state, &name, &Job::default(), fresh(&q))?;
        Ok(serde_json::json!({
            "name": src.name,
            "kind": src.kind,
            "label": src.label,
            "width_px": s.meta.camera.width,
            "height_px": s.meta.camera.height,
            "fps": s.meta.fps,
            "frame": s.frame.index,
            "t_s": s.frame.t_s,
        }))
    })
    .await?;
    Ok(Json(body).into_response())
}

/// The frame the taps go on, as JPEG.
pub async fn frame(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    source_of(&state, &name)?;
    let jpeg = blocking(move || {
        let s = state.snapshots.get(&state, &name, &Job::default(), false)?;
        super::captures::jpeg_of(&s.frame, None, 85)
            .ok_or_else(|| ApiError::internal("the frame could not be encoded"))
    })
    .await?;
    Ok(([(header::CONTENT_TYPE, "image/jpeg")], jpeg).into_response())
}

/// The conductors the detector finds on the source's next frame and a second of motion
/// after it; that frame becomes the snapshot (the page reloads it), so the suggested taps are
/// on the frame shown.
pub async fn detect(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    source_of(&state, &name)?;
    let body = blocking(move || {
        let (meta, frame, found) = state
            .engine
            .live_detect(&name, &Job::default())
            .map_err(|e| ApiError::refused(crate::redact(&format!("{e:#}"))))?;
        let index = frame.index;
        state.snapshots.put(&name, Snapshot { meta, frame });
        Ok(serde_json::json!({ "conductors": found, "frame": index }))
    })
    .await?;
    Ok(Json(body).into_response())
}

/// Taps on the snapshot -> the snapped prompts and the traced lines, as for a capture.
pub async fn preview(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Json(mut job): Json<Job>,
) -> Result<Json<Preview>, ApiError> {
    job.validate().map_err(ApiError::bad)?;
    source_of(&state, &name)?;
    resolve(&state, &mut job)?;
    let p = blocking(move || {
        let t0 = Instant::now();
        let s = state.snapshots.get(&state, &name, &job, false)?;
        preview_on(
            state.engine.as_ref(),
            &job,
            std::path::Path::new(&name),
            &s.meta,
            &gallop_capture::Sensors::default(),
            &s.frame,
            t0,
        )
    })
    .await?;
    Ok(Json(p))
}

/// Checks a live run's job and settings before it starts.
pub(crate) fn check_start(
    state: &AppState,
    name: &str,
    job: &mut Job,
    settings: &crate::LiveSettings,
) -> Result<(), ApiError> {
    let src = source_of(state, name)?;
    settings
        .validate(src.kind == "simulator")
        .map_err(ApiError::bad)?;
    resolve(state, job)
}
