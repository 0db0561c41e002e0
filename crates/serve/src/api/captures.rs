//! `GET /api/captures`, `GET /api/captures/{name}`, `GET /api/captures/{name}/frames/{n}.jpg`.

use super::{blocking, ApiError};
use crate::AppState;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use gallop_capture::{Capture, Frame};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Captures kept open with a decoded frame, for the tap preview (which must answer within a
/// tap's 200 ms: decoding a video's frame 0 through the ffmpeg tool alone can take that).
#[derive(Default)]
pub struct FrameCache {
    open: Mutex<HashMap<(PathBuf, usize), Opened>>,
}

/// A capture kept open and one of its frames, decoded.
pub type Opened = (Arc<Capture>, Arc<Frame>);

/// Frames kept decoded (each ~3 MB at 720p).
const CACHED_FRAMES: usize = 8;

impl FrameCache {
    /// The capture in `dir` and its video frame `index`, decoded once.
    pub fn get(&self, dir: &std::path::Path, index: usize) -> Result<Opened, ApiError> {
        let key = (dir.to_path_buf(), index);
        if let Some(hit) = self.open.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(hit);
        }
        let capture = Capture::open(dir).map_err(|e| ApiError::refused(e.to_string()))?;
        let frame = capture
            .frames()
            .map_err(|e| ApiError::refused(e.to_string()))?
            .keep(move |i| i == index)
            .next()
            .ok_or_else(|| ApiError::missing(format!("the capture has no frame {index}")))?
            .map_err(|e| ApiError::refused(e.to_string()))?;
        let hit = (Arc::new(capture), Arc::new(frame));
        if let Ok(mut m) = self.open.lock() {
            if m.len() >= CACHED_FRAMES {
                m.clear();
            }
            m.insert(key, hit.clone());
        }
        Ok(hit)
    }
}

/// A frame as JPEG, scaled down to `max_width_px` if wider.
pub fn jpeg_of(frame: &Frame, max_width_px: Option<u32>, quality: u8) -> Option<Vec<u8>> {
    let rgb = frame.rgb8();
    let scaled;
    let img = match max_width_px {
        Some(w) if rgb.width() > w => {
            let h = (rgb.height() as f64 * w as f64 / rgb.width() as f64)
                .round()
                .max(1.0) as u32;
            scaled =
                image::imageops::resize(rgb.as_ref(), w, h, image::imageops::FilterType::Triangle);
            &scaled
        }
        _ => rgb.as_ref(),
    };
    let (w, h) = (
        u16::try_from(img.width()).ok()?,
        u16::try_from(img.height()).ok()?,
    );
    let mut bytes = Vec::with_capacity(img.as_raw().len() / 10);
    jpeg_encoder::Encoder::new(&mut bytes, quality)
        .encode(img.as_raw(), w, h, jpeg_encoder::ColorType::Rgb)
        .ok()?;
    Some(bytes)
}

/// Every capture folder under `--data`.
pub async fn list(State(state): State<Arc<AppState>>) -> Result<Response, ApiError> {
    let list = blocking(move || Ok(state.data.list())).await?;
    Ok(Json(serde_json::json!({ "captures": list })).into_response())
}

/// One capture: size, rate, frames, camera, sensors' time span.
pub async fn info(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    let dir = state.data.capture(&name).map_err(ApiError::missing)?;
    let body = blocking(move || {
        let c = Capture::open(&dir).map_err(|e| ApiError::refused(e.to_string()))?;
        let frames = c.frame_count();
        Ok(serde_json::json!({
            "name": name,
            "width_px": c.meta.camera.width,
            "height_px": c.meta.camera.height,
            "fps": c.meta.fps,
            "frames": frames,
            "duration_s": frames.map(|n| n as f64 / c.meta.fps),
            "span_azimuth_deg": c.meta.span_azimuth_deg,
            "has_truth": dir.join("truth.json").is_file(),
        }))
    })
    .await?;
    Ok(Json(body).into_response())
}

/// Video frame `n` as JPEG (`{n}.jpg`; `?w=` scales it down to that width).
pub async fn frame(
    State(state): State<Arc<AppState>>,
    Path((name, file)): Path<(String, String)>,
    axum::extract::Query(q): axum::extract::Query<HashMap<String, String>>,
) -> Result<Response, ApiError> {
    let dir = state.data.capture(&name).map_err(ApiError::missing)?;
    let index: usize = file
        .strip_suffix(".jpg")
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| ApiError::missing(format!("{file:?}: frames are N.jpg")))?;
    let width = match q.get("w") {
        Some(w) => Some(
            w.parse::<u32>()
                .ok()
                .filter(|w| (16..=8192).contains(w))
                .ok_or_else(|| ApiError::bad(format!("w = {w:?}: a width of 16-8192 px")))?,
        ),
        None => None,
    };
    let jpeg = blocking(move || {
        let (_, frame) = state.frames.get(&dir, index)?;
        jpeg_of(&frame, width, 85)
            .ok_or_else(|| ApiError::internal("the frame could not be encoded"))
    })
    .await?;
    Ok(([(header::CONTENT_TYPE, "image/jpeg")], jpeg).into_response())
}

/// The conductors `gallop detect` finds on the capture, as suggestions for the taps.
pub async fn detect(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    let dir = state.data.capture(&name).map_err(ApiError::missing)?;
    let engine = state.engine.clone();
    let found = blocking(move || {
        engine
            .detect(&dir)
            .map_err(|e| ApiError::refused(format!("{e:#}")))
    })
    .await?;
    Ok(Json(serde_json::json!({ "conductors": found })).into_response())
}
