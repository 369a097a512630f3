//! `GET /static/{path}`: the pages' scripts, styles and renderers (`web/static/`), built into
//! the binary, so that a copied or installed server needs no source tree. Each file carries an
//! `ETag` (its SHA-256), and a matching `If-None-Match` gets 304. `--web-dir DIR` replaces this
//! with the files of `DIR/static/` (see `startup::app`).

use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use crate::error::ApiError;
use crate::state::AppState;

/// `web/static/`, read at build time.
#[derive(rust_embed::Embed)]
#[folder = "../web/static/"]
struct Static;

pub fn router() -> Router<AppState> {
    Router::new().route("/static/{*path}", get(file))
}

async fn file(Path(path): Path<String>, headers: HeaderMap) -> Response {
    let Some(file) = Static::get(&path) else {
        return ApiError::NotFound("file").into_response();
    };
    let etag = format!("\"{}\"", hex(&file.metadata.sha256_hash()));
    let etag = HeaderValue::from_str(&etag).expect("hex digits are a valid header value");
    // Browsers revalidate (`no-cache`), so a new build's files are picked up at once.
    let cache = (header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if headers.get(header::IF_NONE_MATCH) == Some(&etag) {
        return (StatusCode::NOT_MODIFIED, [(header::ETAG, etag), cache]).into_response();
    }
    (
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static(content_type(&path)),
            ),
            (header::ETAG, etag),
            cache,
        ],
        file.data,
    )
        .into_response()
}

/// The media type of a file in `web/static/`, by its extension.
fn content_type(path: &str) -> &'static str {
    match path.rsplit_once('.').map(|(_, ext)| ext) {
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("html") => "text/html; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        Some("json") => "application/json",
        _ => "application/octet-stream",
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pages_scripts_are_built_in() {
        for path in ["label.js", "runs.js", "style.css", "renderers/pendulum.js"] {
            assert!(Static::get(path).is_some(), "{path} is not embedded");
        }
        assert_eq!(content_type("label.js"), "text/javascript; charset=utf-8");
        assert_eq!(content_type("style.css"), "text/css; charset=utf-8");
        assert_eq!(content_type("README"), "application/octet-stream");
    }
}
