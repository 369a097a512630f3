//! The labelling server's HTTP API (docs/SERVER.md) as the trainer and the label-bot call it,
//! blocking: they are plain threads. [`ServerClient`] makes the calls — the admin side
//! (labellers, runs, queries, preferences, metrics) with the admin token, the labeller side
//! (next query, answer) with a labeller's — and sorts every failure into a [`CallError`] that says what to do about
//! it; [`super::retry`] is the one retry policy (backoff while the server is unavailable, stop
//! on anything else).
//!
//! What counts as what:
//! - not reached, timed out, a 5xx (a proxy's 502 while the server restarts): **unavailable**,
//!   retried with backoff;
//! - a 404 `{"error": {"code": "not_found", "message": "run not found"}}` from an endpoint under
//!   `/api/v1/runs/{id}/`: **the run is gone** (the server lost or changed its database);
//! - any other 4xx: **refused**, the server understood and said no;
//! - a 2xx whose body is not the API's JSON (another program, a proxy's page, another version of
//!   the API at this address): a **protocol** error. Retrying would not help either.

use anyhow::{Result, bail};
use reqwest::StatusCode;
use reqwest::blocking::{Client, RequestBuilder};
use serde::de::{DeserializeOwned, IgnoredAny};
use std::time::Duration;
use wire::{
    Answer, CreatedLabeller, NewLabeller, NewMetrics, NewQueries, NewRun, NextQuery,
    PreferencesPage, QueryIds, Run, RunStatus, RunUpdate,
};

/// Why a call to the server did not succeed. Each names the endpoint (`GET /api/v1/runs`).
#[derive(Debug)]
pub enum CallError {
    /// Not reached, timed out, or a 5xx: worth retrying.
    Unavailable(String),
    /// The server understood and said no (4xx): retrying would not help.
    Refused {
        endpoint: String,
        status: StatusCode,
        body: String,
    },
    /// A 2xx whose body does not decode as the API's answer.
    Protocol {
        endpoint: String,
        status: StatusCode,
        why: String,
        /// The body's first [`BODY_SHOWN`] characters.
        body: String,
    },
    /// The server has no run of this id (404 `run not found`).
    RunGone { endpoint: String },
}

/// Characters of an unexpected body shown in an error.
const BODY_SHOWN: usize = 200;

/// The server's answer for an id in the path it does not have (server/src/error.rs:
/// `ApiError::NotFound("run")`). The code alone is shared by every 404 (`route`, `query`).
const NOT_FOUND_CODE: &str = "not_found";
const RUN_NOT_FOUND: &str = "run not found";

impl std::fmt::Display for CallError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CallError::Unavailable(why) => write!(f, "unavailable: {why}"),
            CallError::Refused {
                endpoint,
                status,
                body,
            } => write!(f, "refused {endpoint} ({status}): {body}"),
            CallError::Protocol {
                endpoint,
                status,
                why,
                body,
            } => write!(
                f,
                "answered {endpoint} with {status} but not with the labelling API's JSON ({why}); \
                 the body begins {body:?}. Is another program, a proxy or another version of the \
                 server at this address?"
            ),
            CallError::RunGone { endpoint } => {
                write!(f, "has no such run ({endpoint}: 404 {RUN_NOT_FOUND})")
            }
        }
    }
}

/// The labelling API, with the admin token or a labeller's.
#[derive(Clone, Debug)]
pub struct ServerClient {
    http: Client,
    base: String,
    token: String,
}

impl ServerClient {
    /// A client for the server at `base` (`http://host:port`, optionally with a path prefix),
    /// calling with `token`.
    pub fn new(base: &str, token: &str) -> Result<Self> {
        match reqwest::Url::parse(base) {
            Ok(url) if matches!(url.scheme(), "http" | "https") => {}
            _ => bail!("--server {base}: expected an http:// or https:// URL"),
        }
        let http = Client::builder()
            .connect_timeout(Duration::from_secs(2))
            .timeout(Duration::from_secs(20))
            .build()?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_string(),
            token: token.to_string(),
        })
    }

    pub fn base(&self) -> &str {
        &self.base
    }

    /// A call whose answer is JSON of type `T`.
    fn call<T: DeserializeOwned>(&self, req: RequestBuilder) -> Result<T, CallError> {
        let (endpoint, status, body) = self.send(req)?;
        decode(endpoint, status, &body)
    }

    /// Sends `req` with the token; a 2xx as (endpoint, status, body), anything else sorted
    /// into a [`CallError`].
    fn send(&self, req: RequestBuilder) -> Result<(String, StatusCode, Vec<u8>), CallError> {
        let req = req
            .bearer_auth(&self.token)
            .build()
            .map_err(|e| CallError::Unavailable(e.to_string()))?;
        let endpoint = match req.url().query() {
            Some(q) => format!("{} {}?{q}", req.method(), req.url().path()),
            None => format!("{} {}", req.method(), req.url().path()),
        };
        let resp = self
            .http
            .execute(req)
            .map_err(|e| CallError::Unavailable(e.to_string()))?;
        let status = resp.status();
        if status.is_server_error() {
            return Err(CallError::Unavailable(format!(
                "{endpoint}: server error {status}"
            )));
        }
        // A body cut short by a dropped connection is the network's doing: retry.
        let body = resp
            .bytes()
            .map_err(|e| CallError::Unavailable(format!("{endpoint}: reading the answer: {e}")))?
            .to_vec();
        if !status.is_success() {
            if status == StatusCode::NOT_FOUND && is_run_not_found(&body) {
                return Err(CallError::RunGone { endpoint });
            }
            let body = String::from_utf8_lossy(&body).into_owned();
            return Err(CallError::Refused {
                endpoint,
                status,
                body,
            });
        }
        Ok((endpoint, status, body))
    }

    /// `POST /api/v1/runs`.
    pub fn create_run(&self, run: &NewRun) -> Result<Run, CallError> {
        self.call(
            self.http
                .post(format!("{}/api/v1/runs", self.base))
                .json(run),
        )
    }

    /// `POST /api/v1/labellers`: a new labeller and its token (shown only this once).
    pub fn create_labeller(&self, name: &str) -> Result<CreatedLabeller, CallError> {
        self.call(
            self.http
                .post(format!("{}/api/v1/labellers", self.base))
                .json(&NewLabeller { name: name.into() }),
        )
    }

    /// `GET /api/v1/runs`: the run with this id, if the server has it.
    pub fn find_run(&self, id: i64) -> Result<Option<Run>, CallError> {
        let list: wire::RunList = self.call(self.http.get(format!("{}/api/v1/runs", self.base)))?;
        Ok(list.runs.into_iter().find(|r| r.id == id))
    }

    /// `POST /api/v1/runs/{run_id}/queries` (idempotent by `client_id`).
    pub fn post_queries(&self, run_id: i64, body: &NewQueries) -> Result<QueryIds, CallError> {
        self.call(
            self.http
                .post(format!("{}/api/v1/runs/{run_id}/queries", self.base))
                .json(body),
        )
    }

    /// `GET /api/v1/runs/{run_id}/preferences?after=&limit=`.
    pub fn preferences(
        &self,
        run_id: i64,
        after: i64,
        limit: usize,
    ) -> Result<PreferencesPage, CallError> {
        self.call(self.http.get(format!(
            "{}/api/v1/runs/{run_id}/preferences?after={after}&limit={limit}",
            self.base
        )))
    }

    /// `PATCH /api/v1/runs/{run_id}`: set the run's status; the run as it is now.
    pub fn set_run_status(&self, run_id: i64, status: RunStatus) -> Result<Run, CallError> {
        self.call(
            self.http
                .patch(format!("{}/api/v1/runs/{run_id}", self.base))
                .json(&RunUpdate { status }),
        )
    }

    /// `GET /api/v1/queries/next` (labeller): the query leased to this labeller, `None` when
    /// none is waiting (204) or every run is finished (410 `run_finished`: a bot then idles
    /// as it would on a lull, in case a new run starts).
    pub fn next_query(&self) -> Result<Option<NextQuery>, CallError> {
        let sent = self.send(self.http.get(format!("{}/api/v1/queries/next", self.base)));
        let (endpoint, status, body) = match sent {
            Err(CallError::Refused { status, .. }) if status == StatusCode::GONE => {
                return Ok(None);
            }
            other => other?,
        };
        if status == StatusCode::NO_CONTENT {
            return Ok(None);
        }
        decode(endpoint, status, &body).map(Some)
    }

    /// `POST /api/v1/queries/{query_id}/answer` (labeller; idempotent for the same answer).
    pub fn answer(&self, query_id: i64, answer: &Answer) -> Result<(), CallError> {
        self.call::<IgnoredAny>(
            self.http
                .post(format!("{}/api/v1/queries/{query_id}/answer", self.base))
                .json(answer),
        )
        .map(|_| ())
    }

    /// `POST /api/v1/runs/{run_id}/metrics` (an upsert per step and name).
    pub fn post_metrics(&self, run_id: i64, body: &NewMetrics) -> Result<(), CallError> {
        self.call::<serde_json::Value>(
            self.http
                .post(format!("{}/api/v1/runs/{run_id}/metrics", self.base))
                .json(body),
        )
        .map(|_| ())
    }
}

/// A 2xx body as the API's JSON answer of type `T`, else a [`CallError::Protocol`].
fn decode<T: DeserializeOwned>(
    endpoint: String,
    status: StatusCode,
    body: &[u8],
) -> Result<T, CallError> {
    serde_json::from_slice(body).map_err(|e| CallError::Protocol {
        endpoint,
        status,
        why: e.to_string(),
        body: String::from_utf8_lossy(body)
            .chars()
            .take(BODY_SHOWN)
            .collect(),
    })
}

/// Whether a 404's body is the server's "this run does not exist" (not a route or a query).
fn is_run_not_found(body: &[u8]) -> bool {
    serde_json::from_slice::<wire::ErrorBody>(body)
        .is_ok_and(|b| b.error.code == NOT_FOUND_CODE && b.error.message == RUN_NOT_FOUND)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_servers_run_not_found_means_the_run_is_gone() {
        let body = |code: &str, message: &str| {
            serde_json::to_vec(&serde_json::json!({"error": {"code": code, "message": message}}))
                .unwrap()
        };
        assert!(is_run_not_found(&body("not_found", "run not found")));
        assert!(!is_run_not_found(&body("not_found", "query not found")));
        assert!(!is_run_not_found(&body("not_found", "route not found")));
        assert!(!is_run_not_found(b""));
        assert!(!is_run_not_found(
            b"<html><body>404 run not found</body></html>"
        ));
    }

    #[test]
    fn a_url_without_a_scheme_is_refused_at_once() {
        assert!(ServerClient::new("127.0.0.1:8080", "t").is_err());
        assert!(ServerClient::new("http://127.0.0.1:8080/", "t").is_ok());
    }
}
