//! The page and its assets, compiled into the binary: the terminal works with no network
//! beyond the tablet's link. No JavaScript library is used: the page draws its overlays and
//! charts on canvases itself (a few hundred lines, less than any charting library's glue).

use axum::extract::Path;
use axum::http::header;
use axum::response::{IntoResponse, Response};

const INDEX_HTML: &str = include_str!("../assets/index.html");
const FILES: &[(&str, &str, &str)] = &[
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_str!("../assets/app.js"),
    ),
    (
        "app.css",
        "text/css; charset=utf-8",
        include_str!("../assets/app.css"),
    ),
];

/// `GET /`: the terminal. A `?token=` in the URL has been turned into a cookie by the token
/// check; the page reloads without it so the token does not stay in the address bar.
pub async fn index() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            // The page runs only its own script and talks only to this server.
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'; \
                 style-src 'self'; script-src 'self'; frame-src 'self'",
            ),
        ],
        INDEX_HTML,
    )
        .into_response()
}

/// `GET /assets/{file}`: the page's script and style.
pub async fn asset(Path(file): Path<String>) -> Response {
    match FILES.iter().find(|(n, _, _)| *n == file) {
        Some((_, mime, body)) => ([(header::CONTENT_TYPE, *mime)], *body).into_response(),
        None => crate::api::ApiError::missing(format!("no asset {file:?}")).into_response(),
    }
}
