//! `POST /api/uploads`: a recording (video, optional sensor log, calibration, site profile)
//! as multipart form data, streamed to disk under `--max-upload-mb` and imported into a new
//! capture folder as `gallop import` does.
//!
//! Nothing is left behind by a refused upload: the files are received in a temporary folder
//! that is removed whatever happens, and the capture folder appears only once the import has
//! succeeded.

use super::{blocking, ApiError};
use crate::{AppState, UploadForm};
use axum::extract::{Multipart, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::sync::Arc;
use tokio::io::AsyncWriteExt;

/// The file fields an upload may carry; each is saved under its field name.
pub const FILE_FIELDS: &[&str] = &["video", "sensors", "calibration", "site_profile"];

fn too_large(limit: u64) -> ApiError {
    ApiError(
        StatusCode::PAYLOAD_TOO_LARGE,
        format!(
            "the upload is larger than --max-upload-mb {} MB",
            limit.div_ceil(1 << 20)
        ),
    )
}

/// Receives and imports one recording; answers 201 with the new capture's name.
pub async fn upload(
    State(state): State<Arc<AppState>>,
    headers: HeaderMap,
    mut multipart: Multipart,
) -> Result<Response, ApiError> {
    let limit = state.max_upload_bytes;
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > limit) {
        return Err(too_large(limit));
    }
    let uploads = state
        .data
        .uploads_dir()
        .map_err(|e| ApiError::internal(format!("{e:#}")))?;
    let tmp = tempfile::Builder::new()
        .prefix("upload-")
        .tempdir_in(&uploads)
        .map_err(|e| ApiError::internal(format!("{}: {e}", uploads.display())))?;
    let mut form = UploadForm::default();
    let mut received: u64 = 0;
    while let Some(mut field) = multipart
        .next_field()
        .await
        .map_err(multipart_error(limit))?
    {
        let name = field.name().unwrap_or_default().to_string();
        if FILE_FIELDS.contains(&name.as_str()) {
            if name == "video" {
                form.video_file = field.file_name().map(str::to_string);
            }
            let path = tmp.path().join(&name);
            let mut out = tokio::fs::File::create(&path)
                .await
                .map_err(|e| ApiError::internal(format!("{}: {e}", path.display())))?;
            while let Some(chunk) = field.chunk().await.map_err(multipart_error(limit))? {
                received += chunk.len() as u64;
                if received > limit {
                    return Err(too_large(limit));
                }
                out.write_all(&chunk)
                    .await
                    .map_err(|e| ApiError::internal(format!("{}: {e}", path.display())))?;
            }
            out.flush()
                .await
                .map_err(|e| ApiError::internal(format!("{}: {e}", path.display())))?;
            match name.as_str() {
                "sensors" => form.has_sensors = true,
                "calibration" => form.has_calibration = true,
                "site_profile" => form.has_site_profile = true,
                _ => {}
            }
        } else {
            let text = field.text().await.map_err(multipart_error(limit))?;
            received += text.len() as u64;
            if received > limit {
                return Err(too_large(limit));
            }
            form.set(&name, &text).map_err(ApiError::bad)?;
        }
    }
    if !tmp.path().join("video").is_file() {
        return Err(ApiError::bad("the upload has no `video` file"));
    }
    let out = state
        .data
        .new_capture(&form.name)
        .map_err(|m| ApiError::bad(format!("name: {m}")))?;
    let engine = state.engine.clone();
    let name = form.name.clone();
    blocking(move || {
        let r = engine.import(&form, tmp.path(), &out);
        if r.is_err() && out.exists() {
            // A half-written capture would be listed and fail later: the operator must see
            // the import's error now, and retry into the same name.
            let _ = std::fs::remove_dir_all(&out);
        }
        drop(tmp);
        r.map_err(|e| ApiError::refused(format!("{e:#}")))
    })
    .await?;
    Ok((
        StatusCode::CREATED,
        Json(serde_json::json!({ "capture": name })),
    )
        .into_response())
}

fn multipart_error(limit: u64) -> impl Fn(axum::extract::multipart::MultipartError) -> ApiError {
    move |e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            too_large(limit)
        } else {
            ApiError::bad(format!("the upload could not be read: {}", e.body_text()))
        }
    }
}
