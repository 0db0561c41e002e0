//! The access token, checked on every request and WebSocket.
//!
//! A browser's WebSocket cannot set headers, so the tablet opens the URL the server prints
//! (`/?token=T`); the server answers with the token in an HTTP-only cookie, which the page's
//! requests and WebSocket then carry. Scripts may send `Authorization: Bearer T` instead.

use crate::AppState;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// The cookie the page carries the token in.
pub const COOKIE: &str = "gallop_token";

/// A token must be long enough not to be guessed over the tablet's link and plain enough to
/// travel in a URL, a cookie and a header untouched.
pub fn check_token_shape(t: &str) -> anyhow::Result<()> {
    if t.len() < 12
        || t.len() > 128
        || !t
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '~'))
    {
        anyhow::bail!(
            "--token: 12-128 characters of A-Z a-z 0-9 - _ . ~ (it goes into a URL and a cookie)"
        );
    }
    Ok(())
}

/// Constant-time comparison, so the answer's timing says nothing about how much of a guess
/// was right (a dozen lines; not worth a crate).
fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn from_cookie(headers: &HeaderMap) -> Option<String> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == COOKIE)
        .map(|(_, v)| v.to_string())
}

fn from_bearer(headers: &HeaderMap) -> Option<String> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
        .map(|t| t.trim().to_string())
}

fn from_query(req: &Request) -> Option<String> {
    req.uri()
        .query()?
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == "token")
        .map(|(_, v)| v.to_string())
}

/// The middleware: with a token configured, a request without the right one gets 401 and
/// nothing else; one carrying it in the query string gets the cookie set.
pub async fn require_token(
    State(state): State<Arc<AppState>>,
    req: Request,
    next: Next,
) -> Response {
    let Some(token) = state.token.as_deref() else {
        return next.run(req).await;
    };
    let query = from_query(&req);
    let given = from_bearer(req.headers())
        .or_else(|| from_cookie(req.headers()))
        .or(query.clone());
    if !given.is_some_and(|g| same(&g, token)) {
        return (
            StatusCode::UNAUTHORIZED,
            [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
            "401: this gallop terminal needs its access token: open the URL `gallop serve` \
             printed (it ends in ?token=...)\n",
        )
            .into_response();
    }
    let set_cookie = query.is_some_and(|q| same(&q, token));
    let mut resp = next.run(req).await;
    if set_cookie {
        let cookie = format!("{COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict");
        if let Ok(v) = HeaderValue::from_str(&cookie) {
            resp.headers_mut().append(header::SET_COOKIE, v);
        }
    }
    resp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_compared_whole() {
        assert!(same("abcdefghijkl", "abcdefghijkl"));
        assert!(!same("abcdefghijkl", "abcdefghijkm"));
        assert!(!same("abcdefghijkl", "abcdefghijk"));
        assert!(check_token_shape("short").is_err());
        assert!(check_token_shape("has space in it!").is_err());
        assert!(check_token_shape("a-fine_token.123").is_ok());
    }
}
