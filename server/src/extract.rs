//! Extractors that reject in our error shape instead of axum's plain-text bodies.
//!
//! [`ApiJson`] reads a JSON body: a missing JSON content type is 415, a body over the limit 413,
//! malformed JSON 400, and JSON of the wrong shape 422 with the path of the offending field
//! (`queries[0].left.fps: invalid type: string "x", expected f64`). [`ApiPath`] and
//! [`ApiQuery`] do the same for path and query-string parameters, and [`ApiForm`] for an HTML
//! form's body (the sign-in page's).

use axum::body::Bytes;
use axum::extract::{Form, FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use serde::de::DeserializeOwned;
use serde_json::error::Category;

use crate::error::ApiError;

/// A JSON request body, deserialised with field paths in its errors.
#[derive(Debug, Clone, Copy, Default)]
pub struct ApiJson<T>(pub T);

impl<S, T> FromRequest<S> for ApiJson<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !is_json(req.headers()) {
            return Err(ApiError::UnsupportedMediaType);
        }
        let bytes = Bytes::from_request(req, state).await.map_err(|rejection| {
            if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::PayloadTooLarge
            } else {
                ApiError::BadRequest(format!("could not read the body: {rejection}"))
            }
        })?;
        parse_json(&bytes).map(ApiJson)
    }
}

fn is_json(headers: &axum::http::HeaderMap) -> bool {
    let Some(value) = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
    else {
        return false;
    };
    let essence = value.split(';').next().unwrap_or_default().trim();
    essence.eq_ignore_ascii_case("application/json")
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

/// Deserialise `bytes`: 400 if they are not JSON at all, 422 (naming the field) if they are
/// JSON of the wrong shape — including numbers no f64 can hold, such as `1e999`.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let err = match serde_path_to_error::deserialize(&mut de) {
        Ok(value) => match de.end() {
            Ok(()) => return Ok(value),
            Err(err) => return Err(malformed(&err)),
        },
        Err(err) => err,
    };
    let path = err.path().to_string();
    let inner = err.into_inner();
    // serde_json reports some shape errors (an integer where an enum belongs, a number out
    // of f64's range) as syntax errors. Scanning the body without types tells them apart.
    let well_formed = inner.classify() == Category::Data
        || serde_json::from_slice::<serde::de::IgnoredAny>(bytes).is_ok();
    if !well_formed {
        return Err(malformed(&inner));
    }
    // JSON has one kind of number: `2.0` is the integer 2 (JSON Schema says so too, and
    // clients that write every number as a float send it). Tried only after a shape error,
    // so a well-formed body is read once.
    if let Ok(mut value) = serde_json::from_slice::<serde_json::Value>(bytes)
        && whole_floats_to_integers(&mut value)
        && let Ok(parsed) = T::deserialize(value)
    {
        return Ok(parsed);
    }
    Err(ApiError::Unprocessable {
        code: "invalid_body",
        message: if path == "." {
            inner.to_string()
        } else {
            format!("{path}: {inner}")
        },
    })
}

/// Turns every float with no fraction that an f64 holds exactly (|x| ≤ 2⁵³) into an integer;
/// whether it changed anything.
fn whole_floats_to_integers(value: &mut serde_json::Value) -> bool {
    use serde_json::Value;
    const EXACT: f64 = 9_007_199_254_740_992.0; // 2^53
    match value {
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x.fract() == 0.0 && x.abs() <= EXACT {
                #[expect(clippy::cast_possible_truncation, reason = "whole and within 2^53")]
                let whole = x as i64;
                *value = Value::from(whole);
                true
            } else {
                false
            }
        }
        // Every element is visited (no short circuit): `count`, not `any`.
        Value::Array(items) => {
            items
                .iter_mut()
                .map(whole_floats_to_integers)
                .filter(|&changed| changed)
                .count()
                > 0
        }
        Value::Object(fields) => {
            fields
                .values_mut()
                .map(whole_floats_to_integers)
                .filter(|&changed| changed)
                .count()
                > 0
        }
        _ => false,
    }
}

fn malformed(err: &serde_json::Error) -> ApiError {
    ApiError::BadRequest(format!("malformed JSON: {err}"))
}

/// Path parameters; a value of the wrong type (`/queries/abc/answer`) is a 400.
#[derive(Debug, Clone, Copy)]
pub struct ApiPath<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiPath<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        Path::<T>::from_request_parts(parts, state)
            .await
            .map(|Path(value)| ApiPath(value))
            .map_err(|rejection| ApiError::BadRequest(rejection.body_text()))
    }
}

/// Query-string parameters; a malformed one is a 400.
#[derive(Debug, Clone, Copy, Default)]
pub struct ApiQuery<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiQuery<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        Query::<T>::from_request_parts(parts, state)
            .await
            .map(|Query(value)| ApiQuery(value))
            .map_err(|rejection| ApiError::BadRequest(rejection.body_text()))
    }
}

/// An `application/x-www-form-urlencoded` body; anything else, or a malformed one, is a 400.
#[derive(Debug, Clone, Copy, Default)]
pub struct ApiForm<T>(pub T);

impl<S, T> FromRequest<S> for ApiForm<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        Form::<T>::from_request(req, state)
            .await
            .map(|Form(value)| ApiForm(value))
            .map_err(|rejection| {
                if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::PayloadTooLarge
                } else {
                    ApiError::BadRequest(rejection.body_text())
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    struct Body {
        #[allow(dead_code)]
        xs: Vec<f64>,
    }

    fn status(result: Result<Body, ApiError>) -> StatusCode {
        use axum::response::IntoResponse;
        result.expect_err("should fail").into_response().status()
    }

    #[test]
    fn good_json_parses() {
        assert!(parse_json::<Body>(br#"{"xs": [1, 2.5]}"#).is_ok());
    }

    #[test]
    fn a_whole_float_is_an_integer() {
        #[derive(Debug, serde::Deserialize)]
        struct Counts {
            n: u32,
            step: u64,
            fps: f64,
        }
        let c: Counts = parse_json(br#"{"n": 2.0, "step": 4096.0, "fps": 30.0}"#).expect("parses");
        assert_eq!((c.n, c.step, c.fps), (2, 4096, 30.0));
        for body in [
            &br#"{"n": 2.5, "step": 1, "fps": 1}"#[..],
            br#"{"n": -1.0, "step": 1, "fps": 1}"#,
            br#"{"n": 1, "step": 1e30, "fps": 1}"#,
        ] {
            let err = parse_json::<Counts>(body).expect_err("not a u32 / u64");
            assert!(matches!(err, ApiError::Unprocessable { .. }), "{err:?}");
        }
    }

    #[test]
    fn malformed_json_is_400() {
        assert_eq!(
            status(parse_json(br#"{"xs": [1,"#)),
            StatusCode::BAD_REQUEST
        );
        assert_eq!(
            status(parse_json(br#"{"xs": [NaN]}"#)),
            StatusCode::BAD_REQUEST
        );
        assert_eq!(
            status(parse_json(br#"{"xs": []} x"#)),
            StatusCode::BAD_REQUEST
        );
    }

    #[test]
    fn wrong_types_and_huge_numbers_are_422_naming_the_field() {
        let err = parse_json::<Body>(br#"{"xs": [1, "two"]}"#).expect_err("wrong type");
        assert!(err.to_string().starts_with("xs[1]: "), "{err}");
        assert_eq!(
            status(parse_json(br#"{"xs": [1e999]}"#)),
            StatusCode::UNPROCESSABLE_ENTITY
        );
        assert_eq!(
            status(parse_json(br#"{"ys": []}"#)),
            StatusCode::UNPROCESSABLE_ENTITY
        );
        assert_eq!(
            status(parse_json(br#"{"xs": {"a": 1}}"#)),
            StatusCode::UNPROCESSABLE_ENTITY
        );
    }

    #[test]
    fn json_content_types() {
        let mut headers = axum::http::HeaderMap::new();
        assert!(!is_json(&headers));
        for (value, ok) in [
            ("application/json", true),
            ("application/json; charset=utf-8", true),
            ("application/problem+json", true),
            ("text/plain", false),
        ] {
            headers.insert(header::CONTENT_TYPE, value.parse().expect("header value"));
            assert_eq!(is_json(&headers), ok, "{value}");
        }
    }
}
