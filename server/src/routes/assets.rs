//! `GET /static/{path}`: the pages' scripts, styles and renderers (`web/static/`), built into
//! the binary, so that a copied or installed server needs no source tree. Each file carries an
//! `ETag` (its SHA-256), and a matching `If-None-Match` gets 304. `--web-dir DIR` replaces this
//! with the files of `DIR/static/` ([`from_dir`]).

use std::path::PathBuf;

use axum::Router;
use axum::extract::{Path, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use tower_http::services::ServeDir;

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

/// `--web-dir DIR`: `/static/…` from the folder `dir` through tower-http's `ServeDir`, whose
/// I/O errors come back in our error shape: a file that is not there, or a name no file can
/// have (over 255 bytes: `ENAMETOOLONG`, which `ServeDir` answers with 500 and an ERROR
/// line), is 404; any other error is logged and 500.
pub fn from_dir(dir: PathBuf) -> Router<AppState> {
    Router::new().nest_service(
        "/static",
        get(file_from_dir).with_state::<()>(ServeDir::new(dir)),
    )
}

async fn file_from_dir(State(mut files): State<ServeDir>, request: Request) -> Response {
    match files.try_call(request).await {
        Ok(response) => response.into_response(),
        Err(err) if no_such_file(&err) => ApiError::NotFound("file").into_response(),
        Err(err) => ApiError::Internal(anyhow::Error::new(err).context("reading a static file"))
            .into_response(),
    }
}

/// Whether reading a file failed because there is no such file (or no file may have that
/// name), as opposed to a failure of the disk or the server.
fn no_such_file(err: &std::io::Error) -> bool {
    use std::io::ErrorKind;
    matches!(
        err.kind(),
        ErrorKind::NotFound
            | ErrorKind::PermissionDenied
            | ErrorKind::NotADirectory
            | ErrorKind::IsADirectory
            | ErrorKind::InvalidFilename
            | ErrorKind::InvalidInput
    )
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
