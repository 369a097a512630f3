//! The OpenAPI document of `/api/v1`, generated from the handlers' `#[utoipa::path]`
//! attributes and the `wire` types, served at `/api/v1/openapi.json` ([`router`]).
//!
//! It lists every route, so it sits above [`crate::routes`] and is merged beside it in
//! [`crate::startup::app`].
//!
//! The generated document is then made to say what the server enforces ([`document`]), so
//! that tools can trust it (issue 19): every response has a description; every operation
//! lists the statuses its extractors give (400 for a path or query parameter that does not
//! parse or malformed JSON, 401/403 with a token, 404 with an id, 413/415/422 with a body);
//! and the schemas carry the limits of `crate::domain`, `wire::Clip::validate` and the
//! handlers (names, env ids, clip shapes, ranges), from the same constants. What JSON Schema
//! cannot say (a clip's T+1 observations for T actions, rows of its env's widths, the run's env) is
//! in the descriptions. `scripts/check_openapi.sh` checks the served document with
//! openapi-spec-validator, openapi-python-client and schemathesis against the real server.

use std::sync::LazyLock;

use axum::routing::get;
use axum::{Json, Router};
use serde_json::{Map, Value, json};
use utoipa::openapi::security::{ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use crate::domain::{self, ClientId, LabellerName, PageLimit, Quota, RunName};
use crate::routes;
use crate::state::AppState;

pub fn router() -> Router<AppState> {
    Router::new().route("/api/v1/openapi.json", get(openapi))
}

/// This API's OpenAPI document, generated from the handlers and the `wire` types.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "meta",
    responses((status = 200, description = "the OpenAPI document")))]
async fn openapi() -> Json<&'static Value> {
    static DOCUMENT: LazyLock<Value> = LazyLock::new(document);
    Json(&DOCUMENT)
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "RLHF labelling service",
        description = "Trainers post pairs of clips; labellers answer which is better; \
                       trainers poll the answers as preferences with μ."
    ),
    paths(
        routes::health,
        routes::ready,
        routes::metrics_text,
        openapi,
        routes::labellers::create,
        routes::labellers::list,
        routes::labellers::update,
        routes::labellers::rotate,
        routes::runs::create,
        routes::runs::list,
        routes::runs::update,
        routes::queries::create,
        routes::queries::next,
        routes::queries::answer,
        routes::queries::progress,
        routes::queries::onboarded,
        routes::preferences::list,
        routes::stats::show,
        routes::export::export,
        routes::metrics::create,
        routes::metrics::series,
    ),
    components(schemas(wire::ErrorBody, wire::Clip, wire::Choice)),
    modifiers(&BearerTokens),
    tags(
        (name = "admin", description = "needs the admin token"),
        (name = "labeller", description = "needs a labeller's token"),
        (name = "meta", description = "no token needed"),
    )
)]
pub struct ApiDoc;

/// Declares the two bearer-token schemes the paths refer to, and the labelling page's cookie.
struct BearerTokens;

impl Modify for BearerTokens {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        for name in ["admin_token", "labeller_token"] {
            components.add_security_scheme(
                name,
                SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
            );
        }
        components.add_security_scheme(
            "labeller_cookie",
            SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::with_description(
                crate::auth::LABELLER_COOKIE,
                "set by the sign-in form (GET /label?token=… asks, POST /label sets it); the \
                 request must also send X-Requested-With: rlhf \
                 from the same origin, else 403 cross_site_request",
            ))),
        );
    }
}

/// The document as served: [`ApiDoc`]'s, with every status and limit the server has.
pub fn document() -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).expect("the document serialises");
    if let Some(schemas) = doc
        .pointer_mut("/components/schemas")
        .and_then(Value::as_object_mut)
    {
        limits(schemas);
    }
    if let Some(paths) = doc.pointer_mut("/paths").and_then(Value::as_object_mut) {
        parameters(paths);
        for (path, item) in paths.iter_mut() {
            let Some(item) = item.as_object_mut() else {
                continue;
            };
            for (method, operation) in item.iter_mut() {
                let Some(operation) = operation.as_object_mut() else {
                    continue;
                };
                // The handlers' names (`create`, `list`) repeat across modules; an id must be
                // unique, so it is the method and the path: `get_runs_preferences`.
                operation.insert("operationId".into(), json!(operation_id(method, path)));
                statuses(operation, method != "get");
            }
        }
    }
    doc
}

/// Merges `extra` into the property `property` of the schema `schema` (or into the schema
/// itself with `property` empty); panics on a name the document does not have, so a renamed
/// field fails the tests instead of losing its limit.
fn merge(schemas: &mut Map<String, Value>, schema: &str, property: &str, extra: Value) {
    let mut target = schemas
        .get_mut(schema)
        .unwrap_or_else(|| panic!("no schema {schema}"));
    if !property.is_empty() {
        target = target
            .pointer_mut(&format!("/properties/{property}"))
            .unwrap_or_else(|| panic!("no property {schema}.{property}"));
    }
    let target = target.as_object_mut().expect("a schema is an object");
    for (key, value) in extra.as_object().expect("an object of keywords") {
        target.insert(key.clone(), value.clone());
    }
}

/// The limits of the request bodies, from the constants the server checks them with.
fn limits(schemas: &mut Map<String, Value>) {
    let envs: Vec<&str> = wire::KNOWN_ENVS.to_vec();
    let name = |max: usize| json!({"type": "string", "pattern": name_pattern(max)});
    merge(
        schemas,
        "NewLabeller",
        "name",
        name(LabellerName::MAX_CHARS),
    );
    merge(schemas, "NewRun", "name", name(RunName::MAX_CHARS));
    merge(schemas, "NewRun", "env", json!({"enum": envs}));
    // Any JSON value is kept as it is.
    for schema in ["NewRun", "Run"] {
        let config = schemas
            .get_mut(schema)
            .and_then(|s| s.pointer_mut("/properties/config"))
            .expect("a run has a config");
        *config = json!({"description": "Any JSON the trainer keeps with the run."});
    }
    merge(
        schemas,
        "NewRun",
        "quota",
        json!({"minimum": 1, "maximum": Quota::MAX}),
    );
    merge(
        schemas,
        "NewRun",
        "completion_code",
        json!({"type": ["string", "null"], "pattern": name_pattern(Quota::MAX_CODE_CHARS)}),
    );
    merge(
        schemas,
        "NewRun",
        "budget",
        json!({"minimum": 1, "maximum": domain::Budget::MAX}),
    );
    // A completion code is shown when a labeller reaches the quota: it needs one.
    merge(
        schemas,
        "NewRun",
        "",
        json!({
            "if": {"required": ["completion_code"],
                   "properties": {"completion_code": {"type": "string"}}},
            "then": {"required": ["quota"], "properties": {"quota": {"type": "integer"}}},
        }),
    );
    // A body that sets neither (both left out or null) is 422.
    merge(
        schemas,
        "LabellerUpdate",
        "",
        json!({"anyOf": [
            {"required": ["disabled"], "properties": {"disabled": {"type": "boolean"}}},
            {"required": ["exclude_answers"], "properties": {"exclude_answers": {"type": "boolean"}}},
        ]}),
    );

    let client_id = json!({"type": "string", "pattern": format!("^{}{{1,{}}}$", class(false), ClientId::MAX_CHARS)});
    merge(schemas, "NewQueries", "queries", json!({"minItems": 1}));
    merge(schemas, "NewQuery", "client_id", client_id.clone());
    merge(
        schemas,
        "NewQuery",
        "labels_required",
        json!({"minimum": 1, "maximum": wire::MAX_LABELS_REQUIRED}),
    );
    let repeat_of = schemas
        .get_mut("NewQuery")
        .and_then(|s| s.pointer_mut("/properties/repeat_of"))
        .expect("a query may repeat another");
    repeat_of["type"] = json!(["string", "null"]);
    repeat_of["pattern"] = client_id["pattern"].clone();
    // A check is a gold pair or a repeat, not both.
    merge(
        schemas,
        "NewQuery",
        "",
        json!({"not": {"required": ["gold", "repeat_of"],
                       "properties": {"gold": {"type": "string"}, "repeat_of": {"type": "string"}}}}),
    );

    let row = json!({"type": "array", "minItems": 1,
                     "items": {"type": "number", "format": "double"}});
    merge(schemas, "Clip", "env", json!({"enum": envs}));
    merge(
        schemas,
        "Clip",
        "fps",
        json!({"minimum": wire::MIN_FPS, "maximum": wire::MAX_FPS}),
    );
    merge(
        schemas,
        "Clip",
        "actions",
        json!({"minItems": 1, "maxItems": wire::MAX_STEPS, "items": row}),
    );
    merge(
        schemas,
        "Clip",
        "observations",
        json!({"minItems": 2, "maxItems": wire::MAX_STEPS + 1, "items": row}),
    );
    merge(
        schemas,
        "Clip",
        "render",
        json!({"minItems": 2, "maxItems": wire::MAX_STEPS + 1, "items": row}),
    );
    merge(
        schemas,
        "Clip",
        "",
        json!({"description": format!(
            "One trajectory segment: T actions, T+1 observations, optional per-frame render \
             state. Checked when posted (422 `invalid_clip` naming the field), beyond what this \
             schema says: env is the run's env, observations has one row more than actions, \
             each row has the env's width (values per observation / action / render row: {}), \
             and render (one row per observation) is required for the MuJoCo tasks and refused \
             for the others.",
            wire::envs::ENVS
                .iter()
                .map(|e| match e.render_width {
                    Some(r) => format!("{} {} / {} / {r}", e.id, e.obs_width, e.act_width),
                    None => format!("{} {} / {} / none", e.id, e.obs_width, e.act_width),
                })
                .collect::<Vec<_>>()
                .join(", ")
        )}),
    );

    let metric_name = format!("[A-Za-z0-9_/.-]{{1,{}}}", wire::MAX_METRIC_NAME_CHARS);
    merge(
        schemas,
        "NewMetrics",
        "points",
        json!({"minItems": 1, "maxItems": wire::MAX_METRIC_POINTS_PER_POST}),
    );
    merge(schemas, "MetricPoint", "step", json!({"maximum": i64::MAX}));
    merge(
        schemas,
        "MetricPoint",
        "values",
        json!({"minProperties": 1, "maxProperties": wire::MAX_METRICS_PER_POINT,
               "propertyNames": {"type": "string", "pattern": format!("^{metric_name}$")}}),
    );
}

/// The limits of the query parameters.
fn parameters(paths: &mut Map<String, Value>) {
    let mut merge = |path: &str, name: &str, extra: Value| {
        let parameter = paths
            .get_mut(path)
            .and_then(|item| item["get"]["parameters"].as_array_mut())
            .and_then(|ps| ps.iter_mut().find(|p| p["name"] == name))
            .unwrap_or_else(|| panic!("no parameter {name} of GET {path}"));
        let schema = parameter["schema"]
            .as_object_mut()
            .expect("a parameter's schema");
        for (key, value) in extra.as_object().expect("an object of keywords") {
            if value.is_null() {
                schema.remove(key);
            } else {
                schema.insert(key.clone(), value.clone());
            }
        }
    };
    merge(
        "/api/v1/runs/{run_id}/preferences",
        "limit",
        json!({"minimum": 1, "maximum": PageLimit::MAX}),
    );
    // Steps are u64; past i64::MAX "after" matches nothing.
    merge(
        "/api/v1/runs/{run_id}/metrics",
        "after",
        json!({"format": null, "maximum": u64::MAX}),
    );
    let name = format!("[A-Za-z0-9_/.-]{{1,{}}}", wire::MAX_METRIC_NAME_CHARS);
    merge(
        "/api/v1/runs/{run_id}/metrics",
        "names",
        json!({"pattern": format!("^{name}(?:,{name}){{0,{}}}$", wire::MAX_METRICS_PER_POINT - 1)}),
    );
}

/// A character class of what names may hold (`[^…]` of the refused characters), without
/// white space if `solid`.
fn class(solid: bool) -> String {
    let mut out = String::from("[^");
    let mut push = |lo: u32, hi: u32| {
        let one = |c: u32| match char::from_u32(c) {
            // Escaped in the BMP (ECMA-262 and Python read `\uXXXX`); a character beyond it is
            // written as itself, which both read in a class.
            Some(_) if c <= 0xFFFF => format!("\\u{c:04X}"),
            Some(ch) => ch.to_string(),
            None => unreachable!("ranges hold characters"),
        };
        if lo == hi {
            out.push_str(&one(lo));
        } else {
            out.push_str(&format!("{}-{}", one(lo), one(hi)));
        }
    };
    let refused = |c: char| domain::refused_in_names(c) || (solid && c.is_whitespace());
    let mut start: Option<u32> = None;
    for code in 0..=0x11_0000u32 {
        let bad = char::from_u32(code).is_some_and(refused);
        match (bad, start) {
            (true, None) => start = Some(code),
            (false, Some(lo)) => {
                push(lo, code - 1);
                start = None;
            }
            _ => {}
        }
    }
    out.push(']');
    out
}

/// A display name as `domain::parse_name` takes it: white space around it is trimmed, and
/// what is left is 1 to `max` characters without control or format characters, first and
/// last not white space.
fn name_pattern(max: usize) -> String {
    let space = {
        let mut s = String::from("[");
        for c in (0..=0x10FFFFu32)
            .filter_map(char::from_u32)
            .filter(|c| c.is_whitespace())
        {
            s.push_str(&format!("\\u{:04X}", c as u32));
        }
        s.push(']');
        s
    };
    let (solid, any) = (class(true), class(false));
    format!(
        "^{space}*{solid}(?:{any}{{0,{}}}{solid})?{space}*$",
        max.saturating_sub(2)
    )
}

/// `post_runs_queries` for `POST /api/v1/runs/{run_id}/queries`.
fn operation_id(method: &str, path: &str) -> String {
    let words = path
        .trim_start_matches("/api/v1")
        .split(['/', '.'])
        .filter(|w| !w.is_empty() && !w.starts_with('{'));
    std::iter::once(method)
        .chain(words)
        .collect::<Vec<_>>()
        .join("_")
}

/// Adds the statuses the extractors give (and, for a call that writes, the store's 503), and
/// a description to every response.
fn statuses(operation: &mut Map<String, Value>, writes: bool) {
    let has_body = operation.contains_key("requestBody");
    let params: Vec<String> = operation
        .get("parameters")
        .and_then(Value::as_array)
        .map(|ps| {
            ps.iter()
                .filter_map(|p| p["in"].as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default();
    let secured = operation.contains_key("security");
    let mut add = Vec::new();
    if has_body || !params.is_empty() {
        add.push("400");
    }
    if secured {
        add.extend(["401", "403"]);
    }
    if params.iter().any(|p| p == "path") {
        add.push("404");
    }
    if has_body {
        add.extend(["413", "415", "422"]);
    } else if params.iter().any(|p| p == "query") {
        add.push("422");
    }
    if writes {
        add.push("503");
    }
    let responses = operation
        .entry("responses")
        .or_insert_with(|| json!({}))
        .as_object_mut()
        .expect("responses are an object");
    for status in add {
        responses.entry(status).or_insert_with(|| {
            json!({"content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}})
        });
    }
    for (status, response) in responses.iter_mut() {
        let Some(response) = response.as_object_mut() else {
            continue;
        };
        let empty = response
            .get("description")
            .and_then(Value::as_str)
            .is_none_or(str::is_empty);
        if empty {
            response.insert("description".into(), json!(describe(status)));
        }
    }
}

/// What a status means on this API, for a response the attributes gave no description.
fn describe(status: &str) -> &'static str {
    match status {
        "200" => "OK",
        "201" => "created",
        "204" => "no content",
        "400" => "`bad_request`: malformed JSON, or a path or query parameter that does not parse",
        "401" => "`unauthorized`: no token, or one the server does not know (or disabled)",
        "403" => {
            "`forbidden`: the other role's token; `cross_site_request`: a cookie request \
                  not from the labelling page"
        }
        "404" => "`not_found`: no such id",
        "409" => "conflicts with what is stored (`code` says how)",
        "410" => "over for good (`code` says what)",
        "413" => "`payload_too_large`: the body is over the server's --max-body-bytes",
        "415" => "`unsupported_media_type`: the body is not declared as JSON",
        "422" => {
            "JSON of the wrong shape or outside the limits (`invalid_body`, \
                  `invalid_field`, `invalid_clip`); the message names the field"
        }
        "429" => "too many requests: `Retry-After` says when to try again",
        "503" => {
            "the store cannot take writes now (`disk_full`, `database_read_only`, \
                  `database_replaced`, `writer_stopped`): `Retry-After` says when to try again"
        }
        _ => "see the error's code",
    }
}
