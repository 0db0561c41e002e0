//! The JSON API under `/api`, the page and its assets (every route is listed in the README).

pub mod captures;
pub mod live;
pub mod preview;
pub mod runs;
pub mod upload;

use crate::AppState;
use axum::extract::DefaultBodyLimit;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use std::sync::Arc;

/// An API error: a status and a message naming the field or value at fault, as
/// `{"error": "..."}`.
#[derive(Debug)]
pub struct ApiError(pub StatusCode, pub String);

impl ApiError {
    /// 400: the request is malformed or a field is out of range.
    pub fn bad(msg: impl Into<String>) -> Self {
        ApiError(StatusCode::BAD_REQUEST, msg.into())
    }
    /// 404: no such capture, run or file.
    pub fn missing(msg: impl Into<String>) -> Self {
        ApiError(StatusCode::NOT_FOUND, msg.into())
    }
    /// 409: the source is busy (a live source being monitored by another run).
    pub fn conflict(msg: impl Into<String>) -> Self {
        ApiError(StatusCode::CONFLICT, msg.into())
    }
    /// 422: well formed, but the pipeline refused it (a tap off every conductor, ...).
    pub fn refused(msg: impl Into<String>) -> Self {
        ApiError(StatusCode::UNPROCESSABLE_ENTITY, msg.into())
    }
    /// 500: something on the box failed (a disk, the decoder).
    pub fn internal(msg: impl Into<String>) -> Self {
        ApiError(StatusCode::INTERNAL_SERVER_ERROR, msg.into())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.0, Json(serde_json::json!({ "error": self.1 }))).into_response()
    }
}

/// Runs blocking work (decoding, tracking frame 0, file system walks) off the async threads.
pub(crate) async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(format!("worker failed: {e}")))?
}

/// Every route; the token check wraps them all.
pub fn router(state: Arc<AppState>) -> Router {
    let upload_limit = usize::try_from(state.max_upload_bytes)
        .unwrap_or(usize::MAX)
        .saturating_add(1 << 20);
    Router::new()
        .route("/", get(crate::assets::index))
        .route("/assets/{file}", get(crate::assets::asset))
        .route("/api/health", get(health))
        .route("/api/captures", get(captures::list))
        .route("/api/captures/{name}", get(captures::info))
        .route("/api/captures/{name}/frames/{file}", get(captures::frame))
        .route("/api/captures/{name}/preview", post(preview::preview))
        .route("/api/captures/{name}/detect", get(captures::detect))
        .route(
            "/api/uploads",
            post(upload::upload).layer(DefaultBodyLimit::max(upload_limit)),
        )
        .route("/api/live", get(live::list))
        .route("/api/live/{name}", get(live::info))
        .route("/api/live/{name}/frame.jpg", get(live::frame))
        .route("/api/live/{name}/preview", post(live::preview))
        .route("/api/live/{name}/detect", get(live::detect))
        .route("/api/runs", get(runs::list).post(runs::start))
        .route("/api/runs/{id}", get(runs::state))
        .route("/api/runs/{id}/stop", post(runs::stop))
        .route("/api/runs/{id}/live", get(runs::live))
        .route("/api/runs/{id}/frame.jpg", get(runs::preview_frame))
        .route("/api/runs/{id}/files/{file}", get(runs::file))
        .fallback(|| async { ApiError::missing("no such route") })
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            crate::auth::require_token,
        ))
        .layer(axum::middleware::map_response(no_store))
        .with_state(state)
}

/// The terminal's answers are live state: a tablet's cache must never show an old run.
async fn no_store(mut resp: Response) -> Response {
    resp.headers_mut().insert(
        header::CACHE_CONTROL,
        header::HeaderValue::from_static("no-store"),
    );
    resp
}

async fn health() -> Json<serde_json::Value> {
    Json(serde_json::json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
    }))
}
