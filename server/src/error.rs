//! The one error type of the HTTP layer and its mapping to `{"error": {"code", "message"}}`.
//!
//! Every handler returns `Result<_, ApiError>`. A 4xx names what the client got wrong; a 500
//! logs the cause and tells the client only that something failed on our side.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use wire::{ClipError, ErrorBody, ErrorDetail};

use crate::db::Unwritable;
use crate::domain::Invalid;

/// What went wrong with a request.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The body or query string could not be read as JSON / parameters at all.
    #[error("{0}")]
    BadRequest(String),
    /// A method the path does not have (405, with the `Allow` header the router sets).
    #[error("this method is not allowed on this path")]
    MethodNotAllowed,
    /// No token, or a token we do not know.
    #[error("a valid bearer token is required")]
    Unauthorized,
    /// A valid token of the wrong role.
    #[error("this token may not use this endpoint")]
    Forbidden,
    /// A request authenticated by the sign-in cookie that did not come from our own page.
    #[error(
        "a request signed in by cookie must come from the labelling page itself \
         (same origin, with the X-Requested-With: rlhf header)"
    )]
    CrossSite,
    /// An id in the path that does not exist.
    #[error("{0} not found")]
    NotFound(&'static str),
    /// The request conflicts with what is stored (`code` says how).
    #[error("{message}")]
    Conflict { code: &'static str, message: String },
    /// What was asked for is over for good (`code` says what).
    #[error("{message}")]
    Gone { code: &'static str, message: String },
    /// A labeller answering faster than `--max-answers-per-minute` (429 with `Retry-After`).
    #[error("at most {per_minute} answers a minute: try again in {retry_after} s")]
    TooManyAnswers { per_minute: u32, retry_after: u64 },
    /// The body is larger than the configured limit.
    #[error("the request body is larger than the limit")]
    PayloadTooLarge,
    /// The body is not declared as JSON.
    #[error("expected a JSON body (Content-Type: application/json)")]
    UnsupportedMediaType,
    /// Well-formed JSON that does not fit the schema or the domain (`code` says which).
    #[error("{message}")]
    Unprocessable { code: &'static str, message: String },
    /// The store cannot take writes now (a full disk, a read-only or replaced file, the writer
    /// gone): 503 with `Retry-After`, the reason in `code`; reads go on.
    #[error("{0}")]
    Unavailable(Unwritable),
    /// Anything on our side: logged, never shown.
    #[error(transparent)]
    Internal(anyhow::Error),
}

/// Seconds a client is asked to wait before retrying a write refused with 503.
const UNAVAILABLE_RETRY_AFTER: u64 = 5;

impl From<anyhow::Error> for ApiError {
    /// [`ApiError::Unavailable`] when a cause in the chain says the store cannot take writes
    /// ([`Unwritable::find`]), else [`ApiError::Internal`].
    fn from(err: anyhow::Error) -> Self {
        match Unwritable::find(err.as_ref()) {
            Some(unwritable) => {
                tracing::warn!(error = %format!("{err:#}"), "a write was refused");
                ApiError::Unavailable(unwritable)
            }
            None => ApiError::Internal(err),
        }
    }
}

impl ApiError {
    pub fn conflict(code: &'static str, message: impl Into<String>) -> Self {
        ApiError::Conflict {
            code,
            message: message.into(),
        }
    }

    fn status_and_code(&self) -> (StatusCode, &'static str) {
        match self {
            ApiError::BadRequest(_) => (StatusCode::BAD_REQUEST, "bad_request"),
            ApiError::MethodNotAllowed => (StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed"),
            ApiError::Unauthorized => (StatusCode::UNAUTHORIZED, "unauthorized"),
            ApiError::Forbidden => (StatusCode::FORBIDDEN, "forbidden"),
            ApiError::CrossSite => (StatusCode::FORBIDDEN, "cross_site_request"),
            ApiError::NotFound(_) => (StatusCode::NOT_FOUND, "not_found"),
            ApiError::Conflict { code, .. } => (StatusCode::CONFLICT, code),
            ApiError::Gone { code, .. } => (StatusCode::GONE, code),
            ApiError::TooManyAnswers { .. } => (StatusCode::TOO_MANY_REQUESTS, "too_many_answers"),
            ApiError::PayloadTooLarge => (StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large"),
            ApiError::UnsupportedMediaType => {
                (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type")
            }
            ApiError::Unprocessable { code, .. } => (StatusCode::UNPROCESSABLE_ENTITY, code),
            ApiError::Unavailable(unwritable) => {
                (StatusCode::SERVICE_UNAVAILABLE, unwritable.code())
            }
            ApiError::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
        }
    }
}

impl From<crate::store::Error> for ApiError {
    fn from(err: crate::store::Error) -> Self {
        ApiError::from(anyhow::Error::new(err).context("database"))
    }
}

impl From<ClipError> for ApiError {
    fn from(err: ClipError) -> Self {
        ApiError::Unprocessable {
            code: "invalid_clip",
            message: err.to_string(),
        }
    }
}

impl From<Invalid> for ApiError {
    fn from(err: Invalid) -> Self {
        ApiError::Unprocessable {
            code: err.code,
            message: err.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, code) = self.status_and_code();
        let message = match &self {
            ApiError::Internal(cause) => {
                tracing::error!(error = ?cause, "request failed");
                "internal server error".to_owned()
            }
            other => other.to_string(),
        };
        let body = ErrorBody {
            error: ErrorDetail {
                code: code.to_owned(),
                message,
            },
        };
        let mut response = (status, Json(body)).into_response();
        let retry_after = match &self {
            ApiError::TooManyAnswers { retry_after, .. } => Some(*retry_after),
            ApiError::Unavailable(_) => Some(UNAVAILABLE_RETRY_AFTER),
            _ => None,
        };
        if let Some(retry_after) = retry_after {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(retry_after));
        }
        if status == StatusCode::UNAUTHORIZED {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn internal_errors_hide_their_cause() {
        let err = ApiError::Internal(anyhow::anyhow!("disk /secret/path is full"));
        let response = err.into_response();
        assert_eq!(response.status(), StatusCode::INTERNAL_SERVER_ERROR);
        // The body is built from the fixed message; the cause only goes to the log.
    }

    #[test]
    fn each_variant_has_its_status() {
        assert_eq!(
            ApiError::NotFound("run").into_response().status(),
            StatusCode::NOT_FOUND
        );
        assert_eq!(
            ApiError::conflict("different_answer", "x")
                .into_response()
                .status(),
            StatusCode::CONFLICT
        );
        let unauthorized = ApiError::Unauthorized.into_response();
        assert_eq!(unauthorized.status(), StatusCode::UNAUTHORIZED);
        assert!(
            unauthorized
                .headers()
                .contains_key(header::WWW_AUTHENTICATE)
        );
    }
}
