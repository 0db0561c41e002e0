//! `/api/runs`: start, watch and stop measurements; their report files.

use super::ApiError;
use crate::runs::{Event, RunHandle};
use crate::{AppState, Job, LiveSettings};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use std::sync::Arc;
use tokio::sync::broadcast::error::RecvError;

/// `POST /api/runs`'s body: a capture to measure or a live source to monitor.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRun {
    /// The capture folder's name (`gallop measure`).
    #[serde(default)]
    pub capture: Option<String>,
    /// The live source's name (`gallop monitor`).
    #[serde(default)]
    pub live: Option<String>,
    /// Taps, names and settings.
    pub job: Job,
    /// How a live run estimates.
    #[serde(default)]
    pub monitor: Option<LiveSettings>,
}

fn run_of(state: &AppState, id: &str) -> Result<Arc<RunHandle>, ApiError> {
    state
        .runs
        .get(id)
        .ok_or_else(|| ApiError::missing(format!("no run {id:?}")))
}

/// Every run since the server started.
pub async fn list(State(state): State<Arc<AppState>>) -> Response {
    Json(serde_json::json!({ "runs": state.runs.list() })).into_response()
}

/// Starts a measurement or a live monitor; answers with its state (its `id` names it from
/// now on).
pub async fn start(
    State(state): State<Arc<AppState>>,
    Json(mut req): Json<StartRun>,
) -> Result<Response, ApiError> {
    req.job.validate().map_err(ApiError::bad)?;
    let h = match (&req.capture, &req.live) {
        (Some(capture), None) => {
            if req.monitor.is_some() {
                return Err(ApiError::bad(
                    "monitor: settings of a live run; a capture is measured whole",
                ));
            }
            let dir = state.data.capture(capture).map_err(ApiError::missing)?;
            state
                .data
                .resolve_files(&mut req.job, &dir)
                .map_err(ApiError::bad)?;
            state
                .runs
                .start(state.engine.clone(), capture, &dir, req.job)
        }
        (None, Some(live)) => {
            let settings = req.monitor.unwrap_or_default();
            super::live::check_start(&state, live, &mut req.job, &settings)?;
            if let Some(busy) = state.runs.live_run_on(live) {
                return Err(ApiError::conflict(format!(
                    "{live} is being monitored by run {busy}: stop it first"
                )));
            }
            state
                .runs
                .start_live(state.engine.clone(), live, settings, req.job)
        }
        _ => {
            return Err(ApiError::bad(
                "give one of capture (a capture folder's name) or live (a live source's name)",
            ))
        }
    }
    .map_err(|e| ApiError::internal(format!("{e:#}")))?;
    Ok((axum::http::StatusCode::CREATED, Json(h.state())).into_response())
}

/// A run's state.
pub async fn state(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    Ok(Json(run_of(&state, &id)?.state()).into_response())
}

/// Asks a run to stop at its next frame.
pub async fn stop(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let h = run_of(&state, &id)?;
    h.stop();
    Ok(Json(h.state()).into_response())
}

/// The latest preview frame of a run, JPEG.
pub async fn preview_frame(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let jpeg = run_of(&state, &id)?
        .preview()
        .ok_or_else(|| ApiError::missing("no preview frame yet"))?;
    Ok(([(header::CONTENT_TYPE, "image/jpeg")], jpeg).into_response())
}

/// One of the run's report files.
pub async fn file(
    State(state): State<Arc<AppState>>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let (path, mime) = run_of(&state, &id)?
        .file(&file)
        .ok_or_else(|| ApiError::missing(format!("run {id:?} has no file {file:?}")))?;
    let bytes = tokio::fs::read(&path)
        .await
        .map_err(|e| ApiError::internal(format!("{}: {e}", path.display())))?;
    let disposition = format!("inline; filename=\"{file}\"");
    Ok((
        [
            (header::CONTENT_TYPE, mime.to_string()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    )
        .into_response())
}

/// The live WebSocket: the run's whole state first, then every event as it happens.
pub async fn live(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    ws: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let h = run_of(&state, &id)?;
    Ok(ws.on_upgrade(move |socket| forward(socket, h)))
}

async fn forward(mut socket: WebSocket, h: Arc<RunHandle>) {
    // Subscribe before taking the snapshot, so nothing falls between them.
    let mut rx = h.subscribe();
    if send_state(&mut socket, &h).await.is_err() {
        return;
    }
    loop {
        tokio::select! {
            ev = rx.recv() => match ev {
                Ok(text) => {
                    if socket.send(Message::Text(text.as_ref().into())).await.is_err() {
                        return;
                    }
                }
                // A slow link missed events: the state has everything that matters.
                Err(RecvError::Lagged(_)) => {
                    if send_state(&mut socket, &h).await.is_err() {
                        return;
                    }
                }
                Err(RecvError::Closed) => return,
            },
            msg = socket.recv() => match msg {
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            },
        }
    }
}

async fn send_state(socket: &mut WebSocket, h: &RunHandle) -> Result<(), axum::Error> {
    let text = serde_json::to_string(&Event::State(Box::new(h.state()))).unwrap_or_default();
    socket.send(Message::Text(text.into())).await
}
