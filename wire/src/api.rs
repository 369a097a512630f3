//! Request and response bodies of the labelling API, v1 (`/api/v1/...`).
//!
//! Each type names the endpoint that sends or receives it. Ids are integers; times are
//! RFC 3339 strings in UTC. Optional request fields may be left out.

use serde::{Deserialize, Serialize};

use crate::clip::Clip;
use crate::preference::{Choice, Counts};

/// The most labels a query may ask for.
pub const MAX_LABELS_REQUIRED: u8 = 9;

/// `POST /api/v1/labellers` (admin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NewLabeller {
    /// A display name, 1–64 characters.
    pub name: String,
}

/// `POST /api/v1/labellers` → 201. The token is shown only here; the server keeps its hash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CreatedLabeller {
    pub id: i64,
    pub name: String,
    /// The labeller's bearer token.
    pub token: String,
}

/// A labeller in `GET /api/v1/labellers` (admin), with its figures over every run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Labeller {
    pub id: i64,
    pub name: String,
    pub created_at: String,
    /// Disabled labellers' tokens no longer work; their answers stay.
    pub disabled: bool,
    /// Its answers are left out of μ (`exclude_answers`).
    #[serde(default)]
    pub answers_excluded: bool,
    pub answers: u64,
    /// Median seconds from lease to answer.
    pub median_answer_seconds: Option<f64>,
    /// Answers to gold pairs (known answer) and the share of them that were right.
    #[serde(default)]
    pub gold_answers: u64,
    pub gold_accuracy: Option<f64>,
    /// Answers to deliberate repeats of a pair it answered before, and the share of them that
    /// matched its first answer (left and right following the clips).
    #[serde(default)]
    pub repeat_answers: u64,
    pub self_consistency: Option<f64>,
    /// Pairs (its label, another labeller's label) on the same preference query, and the share
    /// of them that chose the same.
    #[serde(default)]
    pub agreement_pairs: u64,
    pub agreement: Option<f64>,
}

/// `GET /api/v1/labellers` (admin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabellerList {
    pub labellers: Vec<Labeller>,
}

/// `PATCH /api/v1/labellers/{id}` (admin).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LabellerUpdate {
    /// `true`: its token stops working at once; `false`: it works again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disabled: Option<bool>,
    /// `true`: its answers are left out of μ in the preferences read from now on (and of the
    /// run's agreement); `false`: they count again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exclude_answers: Option<bool>,
}

/// `POST /api/v1/runs` (admin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NewRun {
    /// A display name, 1–100 characters.
    pub name: String,
    /// The Gymnasium id every clip of this run must name.
    pub env: String,
    /// Any JSON the trainer wants to keep with the run (its configuration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub config: Option<serde_json::Value>,
    /// At most this many answers per labeller (1–100,000); then its queries are no longer
    /// leased to that labeller. None: no limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quota: Option<u32>,
    /// Shown to a labeller who has given `quota` answers (1–64 printable characters; needs a
    /// quota), to paste back into a crowd platform such as Prolific or MTurk.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub completion_code: Option<String>,
    /// The queries the trainer means to ask over the whole run (its `--max-queries`),
    /// 1–10,000,000; the index page measures the labelling against it. None: not said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub budget: Option<u32>,
}

/// A run as `POST /api/v1/runs` (201) and `GET /api/v1/runs` return it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Run {
    pub id: i64,
    pub name: String,
    pub env: String,
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub config: Option<serde_json::Value>,
    pub created_at: String,
    /// Whether its queries are being handed out (`active`), held back (`paused`), or never
    /// again (`finished`). A server older than this field sent none: `active`.
    #[serde(default)]
    pub status: RunStatus,
    /// Answers asked of each labeller, if limited.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quota: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub completion_code: Option<String>,
    /// The queries the trainer means to ask in all, if it said.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub budget: Option<u32>,
    pub counts: QueryCounts,
}

/// Where a run is in its life. The trainer sets it with `PATCH /api/v1/runs/{id}` and ends
/// its run with `finished`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Its queries are leased to labellers.
    #[default]
    Active,
    /// Its queries are kept but not leased; answers on leases already held are accepted, and
    /// new queries may still be posted.
    Paused,
    /// Nothing more: its queries are not leased, answers to them are refused (409
    /// `run_finished`), and so are new queries.
    Finished,
}

impl RunStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Active => "active",
            RunStatus::Paused => "paused",
            RunStatus::Finished => "finished",
        }
    }

    /// The stored name back (`None` for anything else).
    pub fn parse(s: &str) -> Option<RunStatus> {
        match s {
            "active" => Some(RunStatus::Active),
            "paused" => Some(RunStatus::Paused),
            "finished" => Some(RunStatus::Finished),
            _ => None,
        }
    }
}

/// `PATCH /api/v1/runs/{run_id}` (admin): what to change about a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RunUpdate {
    pub status: RunStatus,
}

/// Where a run's queries stand. Every query is in exactly one of the four states.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QueryCounts {
    /// Still needs labels and nobody holds a live lease on it.
    pub pending: u64,
    /// Still needs labels and at least one labeller holds a live lease on it.
    pub leased: u64,
    /// Has all its labels and a μ.
    pub complete: u64,
    /// Has all its labels, all incomparable: no μ.
    pub discarded: u64,
}

/// `GET /api/v1/runs` (admin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunList {
    pub runs: Vec<Run>,
}

/// One query pair in `POST /api/v1/runs/{run_id}/queries`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NewQuery {
    /// Chosen by the trainer, unique within the run (1–128 characters). Posting the same
    /// `client_id` again creates nothing and returns the id of the first post.
    pub client_id: String,
    /// σ¹
    pub left: Clip,
    /// σ²
    pub right: Clip,
    /// How many different labellers must answer, 1–9; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels_required: Option<u8>,
    /// Higher goes first; default 0. Ties go oldest first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priority: Option<f64>,
    /// A gold pair: its known answer. Never a preference; each labeller answers it at most
    /// once, mixed in between preference queries (the server's `--check-every`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gold: Option<Choice>,
    /// A deliberate repeat of the run's query with this `client_id` (posted before, with the
    /// same two clips in either order). Never a preference; offered, mixed in as gold pairs
    /// are, to each labeller who answered that query.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeat_of: Option<String>,
}

/// `POST /api/v1/runs/{run_id}/queries` (admin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NewQueries {
    pub queries: Vec<NewQuery>,
}

/// `POST /api/v1/runs/{run_id}/queries` → 201 (200 if every query already existed): the query
/// ids in the order of the request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QueryIds {
    pub ids: Vec<i64>,
}

/// `GET /api/v1/queries/next` (labeller) → 200. The query is leased to the caller until
/// `lease_expires_at`; asking again before then returns the same query with a fresh lease.
/// `left` and `right` are as this lease shows them: with `--swap-sides` (the default) each
/// new lease draws the order at random, and the answer, about the clips as shown, is stored
/// about the pair as posted. The order stays for the lease's life (renewals, a reload).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NextQuery {
    pub query_id: i64,
    pub run_id: i64,
    pub left: Clip,
    pub right: Clip,
    pub lease_expires_at: String,
}

/// `GET /api/v1/progress` (labeller): the calling labeller's answers on each run that is not
/// finished or that it answered in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Progress {
    pub runs: Vec<RunProgress>,
    /// The labeller has been through the page's onboarding (or skipped it):
    /// `POST /api/v1/onboarding`. The page shows it before the first pair until then.
    #[serde(default)]
    pub onboarded: bool,
}

/// One run in [`Progress`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunProgress {
    pub run_id: i64,
    pub status: RunStatus,
    /// This labeller's answers to the run's queries (checks included).
    pub answered: u64,
    pub quota: Option<u32>,
    /// The run's completion code, once `answered` has reached `quota`.
    pub completion_code: Option<String>,
}

/// `POST /api/v1/queries/{id}/answer` (labeller).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Answer {
    pub choice: Choice,
}

/// `POST /api/v1/queries/{id}/answer` → 201 (stored) or 200 (the same answer was already stored).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AnswerReceipt {
    pub query_id: i64,
    pub choice: Choice,
    /// Whether this query now has all the labels it asked for.
    pub complete: bool,
}

/// One answered query in `GET /api/v1/runs/{run_id}/preferences`: the triple (σ¹, σ², μ) of the
/// seed's §2.2.1, with the clips named by the trainer's `client_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Preference {
    pub query_id: i64,
    pub client_id: String,
    /// [μ_left, μ_right], or `null` when every label was incomparable (discard the pair).
    pub mu: Option<[f64; 2]>,
    pub counts: Counts,
}

/// `GET /api/v1/runs/{run_id}/preferences?after=<cursor>&limit=<n>` (admin): complete queries
/// in completion order. Pass `next_cursor` back as `after` to get only what completed since;
/// it equals `after` when nothing did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PreferencesPage {
    pub preferences: Vec<Preference>,
    pub next_cursor: i64,
}

/// One line of `GET /api/v1/runs/{run_id}/export` (admin, JSON Lines): a complete preference
/// query with its two clips, μ, and every label it was given, in completion order. μ and
/// `counts` leave out the labels of labellers whose answers are excluded (as the preferences
/// page does); those labels are listed with `excluded: true`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ExportedPreference {
    pub query_id: i64,
    pub client_id: String,
    /// Its place in the run's completion order (the preferences cursor).
    pub completed_seq: i64,
    pub created_at: String,
    pub completed_at: String,
    pub labels_required: u8,
    /// σ¹, shown on the left.
    pub left: Clip,
    /// σ², shown on the right.
    pub right: Clip,
    /// [μ_left, μ_right], or `null` when every counted label was incomparable.
    pub mu: Option<[f64; 2]>,
    pub counts: Counts,
    /// Its labels in the order they were given; `choice` refers to this query's left and
    /// right (a duplicate's labels are those of the query it duplicates, turned round if its
    /// clips are the other way round).
    pub labels: Vec<ExportedLabel>,
}

/// One label in an [`ExportedPreference`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ExportedLabel {
    pub labeller_id: i64,
    pub choice: Choice,
    /// When the labeller was handed the pair, and when the answer was stored.
    pub leased_at: String,
    pub answered_at: String,
    /// `answered_at − leased_at`.
    pub answer_seconds: f64,
    /// The labeller's answers are excluded from μ.
    pub excluded: bool,
    /// The labeller was shown this pair the other way round (`right` on the left); `choice`
    /// is about the pair as exported all the same. A labeller's leaning to one side shows as
    /// choices that follow the side shown.
    pub shown_swapped: bool,
}

/// `GET /api/v1/runs/{run_id}/stats` (admin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunStats {
    pub run_id: i64,
    pub counts: QueryCounts,
    /// Every labeller who answered at least one of this run's queries.
    pub labellers: Vec<LabellerStats>,
    /// Between labellers, over the run's queries with two or more labels.
    #[serde(default)]
    pub agreement: Agreement,
    /// Labels given so far against time: `[unix seconds, labels given by then]`, in time
    /// order, every label of the run's queries counted (check queries too), at most
    /// [`MAX_SERIES_POINTS`] points (thinned evenly, keeping the last).
    #[serde(default)]
    pub labels_over_time: Vec<[f64; 2]>,
}

/// One labeller's work on one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabellerStats {
    pub labeller_id: i64,
    pub name: String,
    pub answers: u64,
    /// Median seconds from lease to answer.
    pub median_answer_seconds: Option<f64>,
    /// On complete multi-label queries with a strict majority choice: how often this labeller
    /// chose it. `None` when there is no such query.
    pub agreement: Option<f64>,
    /// How many queries `agreement` was computed over.
    pub agreement_queries: u64,
}

/// How much a run's labellers agree beyond chance: Krippendorff's α (nominal, the four
/// choices as categories) over its preference queries with at least two labels, leaving out
/// the labels of labellers whose answers are excluded. 1 is perfect agreement, 0 what chance
/// gives; `None` with fewer than two such labels or when every label is the same choice.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Agreement {
    pub alpha: Option<f64>,
    /// The queries α was computed over.
    pub queries: u64,
    /// The labels α was computed over.
    pub labels: u64,
}

/// The most values one [`MetricPoint`] may carry.
pub const MAX_METRICS_PER_POINT: usize = 64;

/// The most points one `POST /api/v1/runs/{run_id}/metrics` may carry.
pub const MAX_METRIC_POINTS_PER_POST: usize = 10_000;

/// The longest metric name, in characters (of `A–Z a–z 0–9 _ / . -`).
pub const MAX_METRIC_NAME_CHARS: usize = 64;

/// The most `[step, value]` pairs one series of a [`MetricSeries`] holds; longer series are
/// thinned evenly, keeping their first and last points.
pub const MAX_SERIES_POINTS: usize = 5_000;

/// One training step's metrics in [`NewMetrics`]: CleanRL-style names
/// (`charts/episodic_return`, `reward/spearman`, ...) to values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MetricPoint {
    /// The env step the values belong to (the x axis), at most 2⁶³ − 1.
    pub step: u64,
    /// 1–64 names, each 1–64 characters of `A–Z a–z 0–9 _ / . -`, to finite numbers.
    pub values: std::collections::BTreeMap<String, f64>,
}

/// `POST /api/v1/runs/{run_id}/metrics` (admin): 1–10,000 points. A (step, name) the run
/// already has is overwritten, so a retried post stores nothing twice.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NewMetrics {
    pub points: Vec<MetricPoint>,
}

/// `POST /api/v1/runs/{run_id}/metrics` → 201: how many (step, name) values were stored
/// (new or overwritten).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MetricsReceipt {
    pub stored: u64,
}

/// `GET /api/v1/runs/{run_id}/metrics?names=a,b&after=<step>` (no token): each series as
/// `[step, value]` pairs in step order, only steps after `after`, at most
/// [`MAX_SERIES_POINTS`] per series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MetricSeries {
    pub series: std::collections::BTreeMap<String, Vec<[f64; 2]>>,
}

/// Every 4xx and 5xx response: `{"error": {"code": "...", "message": "..."}}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

/// A stable machine-readable `code` (e.g. `invalid_clip`, `not_found`) and a human message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorDetail {
    pub code: String,
    pub message: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optional_query_fields_may_be_left_out() {
        let clip = r#"{"env":"Pendulum-v1","fps":30,"observations":[[0],[0]],"actions":[[0]]}"#;
        let json = format!(r#"{{"queries":[{{"client_id":"a","left":{clip},"right":{clip}}}]}}"#);
        let body: NewQueries = serde_json::from_str(&json).expect("parses");
        assert_eq!(body.queries[0].labels_required, None);
        assert_eq!(body.queries[0].priority, None);
    }

    #[test]
    fn a_discarded_preference_has_null_mu() {
        let pref = Preference {
            query_id: 1,
            client_id: "c".into(),
            mu: None,
            counts: Counts {
                incomparable: 2,
                ..Counts::default()
            },
        };
        let json = serde_json::to_value(&pref).expect("serialises");
        assert_eq!(json["mu"], serde_json::Value::Null);
        assert_eq!(json["counts"]["incomparable"], 2);
    }

    #[test]
    fn metrics_bodies() {
        let body: NewMetrics = serde_json::from_str(
            r#"{"points":[{"step":4096,"values":{"charts/episodic_return":-812.5,"reward/spearman":0.4}}]}"#,
        )
        .expect("parses");
        assert_eq!(body.points[0].step, 4096);
        assert_eq!(body.points[0].values["reward/spearman"], 0.4);
        let series = MetricSeries {
            series: [("reward/pearson".to_owned(), vec![[4096.0, 0.5]])].into(),
        };
        assert_eq!(
            serde_json::to_string(&series).expect("serialises"),
            r#"{"series":{"reward/pearson":[[4096.0,0.5]]}}"#
        );
    }

    #[test]
    fn the_error_shape() {
        let body = ErrorBody {
            error: ErrorDetail {
                code: "not_found".into(),
                message: "no such run".into(),
            },
        };
        let json = serde_json::to_string(&body).expect("serialises");
        assert_eq!(
            json,
            r#"{"error":{"code":"not_found","message":"no such run"}}"#
        );
    }
}
