//! Input parsed into types at the boundary ("parse, don't validate").
//!
//! A handler turns a wire body into these before it touches the database, so everything below
//! the handlers can trust a `RunName` to be a sensible name and a `QueryDraft` to hold two
//! valid clips of the run's environment.

use std::fmt;

use sha2::{Digest, Sha256};
use unicode_properties::{GeneralCategory, UnicodeGeneralCategory};
use wire::{Choice, Clip, MAX_LABELS_REQUIRED, NewQuery};

/// A field the client sent that we cannot accept; becomes a 422 naming the field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    /// The error code clients see (`invalid_field` or `invalid_clip`).
    pub code: &'static str,
    pub field: String,
    pub reason: String,
}

impl Invalid {
    fn field(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Invalid {
            code: "invalid_field",
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

/// How a value the client sent is quoted in an error: cut short if it is long, so a 1 MB
/// value is not echoed back whole.
pub fn quoted(value: &str) -> String {
    const SHOWN: usize = 70;
    if value.chars().count() <= SHOWN {
        format!("{value:?}")
    } else {
        let head: String = value.chars().take(SHOWN).collect();
        format!("{head:?}…")
    }
}

/// Whether a name or a `client_id` may not hold `c`: a control character or a Unicode format
/// character (general category Cc or Cf), as [`printable`] refuses them. The OpenAPI document
/// builds its patterns from this (`crate::openapi`).
pub fn refused_in_names(c: char) -> bool {
    c.is_control() || c.general_category() == GeneralCategory::Format
}

/// Refuses control characters and Unicode format characters (general category Cf: the bidi
/// overrides that make "gpj.exe" read as "exe.jpg", zero-width spaces and joiners), which
/// would let a name look like another one on the dashboard.
fn printable(field: &str, value: &str) -> Result<(), Invalid> {
    if value.chars().any(char::is_control) {
        return Err(Invalid::field(field, "must not contain control characters"));
    }
    if let Some(c) = value
        .chars()
        .find(|c| c.general_category() == GeneralCategory::Format)
    {
        return Err(Invalid::field(
            field,
            format!(
                "must not contain invisible format characters (U+{:04X})",
                c as u32
            ),
        ));
    }
    Ok(())
}

/// A trimmed, non-empty name of at most `max` characters without control or format
/// characters.
fn parse_name(field: &str, raw: &str, max: usize) -> Result<String, Invalid> {
    let name = raw.trim();
    if name.is_empty() {
        return Err(Invalid::field(field, "must not be empty"));
    }
    if name.chars().count() > max {
        return Err(Invalid::field(
            field,
            format!("must be at most {max} characters"),
        ));
    }
    printable(field, name)?;
    Ok(name.to_owned())
}

/// A labeller's display name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabellerName(String);

impl LabellerName {
    pub const MAX_CHARS: usize = 64;

    pub fn parse(raw: &str) -> Result<Self, Invalid> {
        parse_name("name", raw, Self::MAX_CHARS).map(LabellerName)
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A run's display name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunName(String);

impl RunName {
    pub const MAX_CHARS: usize = 100;

    pub fn parse(raw: &str) -> Result<Self, Invalid> {
        parse_name("name", raw, Self::MAX_CHARS).map(RunName)
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// What a run asks of each labeller: at most `quota` answers, then `completion_code`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Quota {
    pub quota: Option<u32>,
    pub completion_code: Option<String>,
}

impl Quota {
    pub const MAX: u32 = 100_000;
    pub const MAX_CODE_CHARS: usize = 64;

    pub fn parse(quota: Option<u32>, code: Option<&str>) -> Result<Self, Invalid> {
        if let Some(n) = quota
            && !(1..=Self::MAX).contains(&n)
        {
            return Err(Invalid::field(
                "quota",
                format!("must be between 1 and {}", Self::MAX),
            ));
        }
        let code = code
            .map(|raw| parse_name("completion_code", raw, Self::MAX_CODE_CHARS))
            .transpose()?;
        if code.is_some() && quota.is_none() {
            return Err(Invalid::field(
                "completion_code",
                "is shown when a labeller reaches the quota: give a quota too",
            ));
        }
        Ok(Quota {
            quota,
            completion_code: code,
        })
    }
}

/// The queries a run means to ask in all, if the trainer said: 1–[`Budget::MAX`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Budget(Option<u32>);

impl Budget {
    pub const MAX: u32 = 10_000_000;

    pub fn parse(budget: Option<u32>) -> Result<Self, Invalid> {
        match budget {
            Some(n) if !(1..=Self::MAX).contains(&n) => Err(Invalid::field(
                "budget",
                format!("must be between 1 and {}", Self::MAX),
            )),
            other => Ok(Budget(other)),
        }
    }

    pub fn get(self) -> Option<u32> {
        self.0
    }
}

/// One of [`wire::KNOWN_ENVS`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EnvId(String);

impl EnvId {
    pub fn parse(raw: &str) -> Result<Self, Invalid> {
        if wire::is_known_env(raw) {
            Ok(EnvId(raw.to_owned()))
        } else {
            Err(Invalid::field(
                "env",
                format!(
                    "unknown environment id {}; known ids are {}",
                    quoted(raw),
                    wire::KNOWN_ENVS.join(", ")
                ),
            ))
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// The trainer's idempotency key for a query: 1–128 printable characters, kept verbatim.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClientId(String);

impl ClientId {
    pub const MAX_CHARS: usize = 128;

    pub fn parse(field: &str, raw: &str) -> Result<Self, Invalid> {
        if raw.is_empty() || raw.chars().count() > Self::MAX_CHARS {
            return Err(Invalid::field(
                field,
                format!("must be 1 to {} characters", Self::MAX_CHARS),
            ));
        }
        printable(field, raw)?;
        Ok(ClientId(raw.to_owned()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// How many different labellers must answer a query: 1 ..= [`MAX_LABELS_REQUIRED`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LabelsRequired(u8);

impl LabelsRequired {
    pub fn parse(field: &str, raw: Option<u8>) -> Result<Self, Invalid> {
        match raw.unwrap_or(1) {
            n @ 1..=MAX_LABELS_REQUIRED => Ok(LabelsRequired(n)),
            _ => Err(Invalid::field(
                field,
                format!("must be between 1 and {MAX_LABELS_REQUIRED}"),
            )),
        }
    }

    pub fn get(self) -> u8 {
        self.0
    }
}

/// A query's priority: any finite number, default 0; higher is leased first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Priority(f64);

impl Priority {
    pub fn parse(field: &str, raw: Option<f64>) -> Result<Self, Invalid> {
        match raw.unwrap_or(0.0) {
            p if p.is_finite() => Ok(Priority(p)),
            _ => Err(Invalid::field(field, "must be a finite number")),
        }
    }

    pub fn get(self) -> f64 {
        self.0
    }
}

/// What a posted query is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum QueryKind {
    /// A preference the trainer wants (the usual kind).
    Preference,
    /// A check: a gold pair with its known answer.
    Gold(Choice),
    /// A check: a deliberate repeat of the run's query with this `client_id`.
    Repeat(ClientId),
}

/// A query ready to store: both clips checked and matching the run's env, kept as JSON text.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryDraft {
    pub client_id: ClientId,
    pub labels_required: LabelsRequired,
    pub priority: Priority,
    pub kind: QueryKind,
    pub left_json: String,
    pub right_json: String,
}

/// SHA-256 of a pair's two stored clips in a fixed order: equal for the same two clips in
/// either order (how a duplicate pair is found).
pub fn pair_key(left_json: &str, right_json: &str) -> [u8; 32] {
    let (a, b) = if left_json <= right_json {
        (left_json, right_json)
    } else {
        (right_json, left_json)
    };
    let mut hash = Sha256::new();
    hash.update((a.len() as u64).to_le_bytes());
    hash.update(a);
    hash.update(b);
    hash.finalize().into()
}

impl QueryDraft {
    /// Parse `queries[index]` of a post to a run whose environment is `run_env`.
    pub fn parse(index: usize, run_env: &str, query: &NewQuery) -> Result<Self, Invalid> {
        let at = format!("queries[{index}]");
        let clip_json = |side: &str, clip: &Clip| -> Result<String, Invalid> {
            let path = format!("{at}.{side}");
            // The env first: the widths the rows are checked against are the env's.
            if clip.env != run_env {
                return Err(Invalid {
                    code: "invalid_clip",
                    field: format!("{path}.env"),
                    reason: format!("is {} but the run's env is {run_env:?}", quoted(&clip.env)),
                });
            }
            clip.validate().map_err(|err| {
                let err = err.within(&path);
                Invalid {
                    code: "invalid_clip",
                    field: err.field,
                    reason: err.reason,
                }
            })?;
            if clip.render.is_none()
                && wire::envs::env_entry(&clip.env).is_some_and(|e| e.needs_render())
            {
                return Err(Invalid {
                    code: "invalid_clip",
                    field: format!("{path}.render"),
                    reason: format!(
                        "is required for {}: its clips are drawn from the render rows (one per \
                         observation, see docs/MUJOCO.md), and without them a person cannot \
                         judge the pair",
                        clip.env
                    ),
                });
            }
            serde_json::to_string(clip)
                .map_err(|err| Invalid::field(path, format!("cannot be stored: {err}")))
        };
        let kind = match (query.gold, &query.repeat_of) {
            (None, None) => QueryKind::Preference,
            (Some(gold), None) => QueryKind::Gold(gold),
            (None, Some(of)) => QueryKind::Repeat(ClientId::parse(&format!("{at}.repeat_of"), of)?),
            (Some(_), Some(_)) => {
                return Err(Invalid::field(
                    format!("{at}.repeat_of"),
                    "a query is a gold pair or a repeat, not both",
                ));
            }
        };
        Ok(QueryDraft {
            kind,
            client_id: ClientId::parse(&format!("{at}.client_id"), &query.client_id)?,
            labels_required: LabelsRequired::parse(
                &format!("{at}.labels_required"),
                query.labels_required,
            )?,
            priority: Priority::parse(&format!("{at}.priority"), query.priority)?,
            left_json: clip_json("left", &query.left)?,
            right_json: clip_json("right", &query.right)?,
        })
    }
}

/// How many preferences one page may hold: 1 ..= 1000, default 100.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PageLimit(u32);

impl PageLimit {
    pub const DEFAULT: u32 = 100;
    pub const MAX: u32 = 1000;

    pub fn parse(raw: Option<u32>) -> Result<Self, Invalid> {
        match raw.unwrap_or(Self::DEFAULT) {
            n @ 1..=Self::MAX => Ok(PageLimit(n)),
            _ => Err(Invalid::field(
                "limit",
                format!("must be between 1 and {}", Self::MAX),
            )),
        }
    }

    pub fn get(self) -> u32 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_is_at_least_one_query_and_at_most_ten_million() {
        assert_eq!(Budget::parse(None).map(Budget::get), Ok(None));
        assert_eq!(Budget::parse(Some(50)).map(Budget::get), Ok(Some(50)));
        assert!(Budget::parse(Some(0)).is_err());
        assert!(Budget::parse(Some(Budget::MAX + 1)).is_err());
    }

    /// A two-step clip of `env` with its widths, without render rows.
    fn clip(env: &str) -> Clip {
        let entry = wire::envs::env_entry(env).expect("a registered env");
        Clip {
            env: env.into(),
            fps: 30.0,
            observations: vec![vec![0.0; entry.obs_width]; 3],
            actions: vec![vec![0.0; entry.act_width]; 2],
            render: None,
        }
    }

    fn query() -> NewQuery {
        NewQuery {
            client_id: "pair-1".into(),
            left: clip("Pendulum-v1"),
            right: clip("Pendulum-v1"),
            labels_required: None,
            priority: None,
            gold: None,
            repeat_of: None,
        }
    }

    #[test]
    fn names_are_trimmed_and_bounded() {
        assert_eq!(LabellerName::parse("  ada ").map(|n| n.0), Ok("ada".into()));
        assert!(LabellerName::parse("   ").is_err());
        assert!(LabellerName::parse(&"x".repeat(65)).is_err());
        assert!(LabellerName::parse("a\u{0}b").is_err());
        assert!(RunName::parse(&"é".repeat(100)).is_ok());
        assert!(RunName::parse(&"é".repeat(101)).is_err());
    }

    #[test]
    fn a_quota_is_bounded_and_a_code_needs_one() {
        assert_eq!(Quota::parse(None, None), Ok(Quota::default()));
        let q = Quota::parse(Some(50), Some(" C0DE-1 ")).expect("valid");
        assert_eq!(
            (q.quota, q.completion_code.as_deref()),
            (Some(50), Some("C0DE-1"))
        );
        assert_eq!(
            Quota::parse(Some(0), None).map_err(|e| e.field),
            Err("quota".into())
        );
        assert!(Quota::parse(Some(100_001), None).is_err());
        let err = Quota::parse(None, Some("C")).expect_err("code without quota");
        assert_eq!(err.field, "completion_code");
        assert!(Quota::parse(Some(5), Some(&"x".repeat(65))).is_err());
        assert!(Quota::parse(Some(5), Some("")).is_err());
    }

    #[test]
    fn env_ids_must_be_known() {
        assert!(EnvId::parse("Pendulum-v1").is_ok());
        assert_eq!(
            EnvId::parse("CartPole-v1").map_err(|e| e.field),
            Err("env".into())
        );
    }

    #[test]
    fn client_ids_are_bounded() {
        assert!(ClientId::parse("c", "step-1200/pair-3").is_ok());
        assert!(ClientId::parse("c", "").is_err());
        assert!(ClientId::parse("c", &"x".repeat(129)).is_err());
        assert!(ClientId::parse("c", "a\nb").is_err());
    }

    #[test]
    fn labels_required_defaults_to_one_and_is_bounded() {
        assert_eq!(
            LabelsRequired::parse("f", None).map(LabelsRequired::get),
            Ok(1)
        );
        assert_eq!(
            LabelsRequired::parse("f", Some(9)).map(LabelsRequired::get),
            Ok(9)
        );
        assert!(LabelsRequired::parse("f", Some(0)).is_err());
        assert!(LabelsRequired::parse("f", Some(10)).is_err());
    }

    #[test]
    fn priority_defaults_to_zero_and_must_be_finite() {
        assert_eq!(Priority::parse("p", None).map(Priority::get), Ok(0.0));
        assert_eq!(
            Priority::parse("p", Some(-2.5)).map(Priority::get),
            Ok(-2.5)
        );
        assert!(Priority::parse("p", Some(f64::NAN)).is_err());
    }

    #[test]
    fn a_good_query_becomes_a_draft() {
        let draft = QueryDraft::parse(0, "Pendulum-v1", &query()).expect("valid");
        assert_eq!(draft.client_id.as_str(), "pair-1");
        let left: Clip = serde_json::from_str(&draft.left_json).expect("stored JSON");
        assert_eq!(left, query().left);
    }

    #[test]
    fn a_bad_clip_is_named_by_its_place_in_the_request() {
        let mut q = query();
        q.right.actions[1][0] = f64::INFINITY;
        let err = QueryDraft::parse(4, "Pendulum-v1", &q).expect_err("inf");
        assert_eq!(err.field, "queries[4].right.actions[1][0]");
        assert_eq!(err.code, "invalid_clip");
    }

    #[test]
    fn clips_must_match_the_run_env() {
        let mut q = query();
        q.left = clip("MountainCarContinuous-v0");
        let err = QueryDraft::parse(0, "Pendulum-v1", &q).expect_err("env");
        assert_eq!(err.field, "queries[0].left.env");
    }

    #[test]
    fn a_mujoco_clip_needs_its_render_rows() {
        let mut q = query();
        q.left = clip("Hopper-v5");
        q.right = clip("Hopper-v5");
        let err = QueryDraft::parse(1, "Hopper-v5", &q).expect_err("no render rows");
        assert_eq!(err.field, "queries[1].left.render");
        assert!(err.reason.contains("Hopper-v5"), "{}", err.reason);
        for side in [&mut q.left, &mut q.right] {
            side.render = Some(vec![vec![0.0; 24]; 3]);
        }
        assert!(QueryDraft::parse(1, "Hopper-v5", &q).is_ok());
        // Classic control draws from the observations.
        assert!(QueryDraft::parse(0, "Pendulum-v1", &query()).is_ok());
    }

    #[test]
    fn gold_or_repeat_but_not_both() {
        let mut q = query();
        q.gold = Some(Choice::Right);
        let draft = QueryDraft::parse(0, "Pendulum-v1", &q).expect("gold");
        assert_eq!(draft.kind, QueryKind::Gold(Choice::Right));
        q.repeat_of = Some("pair-0".into());
        let err = QueryDraft::parse(2, "Pendulum-v1", &q).expect_err("both");
        assert_eq!(err.field, "queries[2].repeat_of");
        q.gold = None;
        q.repeat_of = Some(String::new());
        assert!(QueryDraft::parse(0, "Pendulum-v1", &q).is_err());
    }

    #[test]
    fn a_pair_has_one_key_in_either_order() {
        assert_eq!(pair_key("a", "bc"), pair_key("bc", "a"));
        assert_ne!(pair_key("a", "bc"), pair_key("ab", "c"));
        assert_ne!(pair_key("a", "b"), pair_key("a", "c"));
    }

    #[test]
    fn page_limits() {
        assert_eq!(PageLimit::parse(None).map(PageLimit::get), Ok(100));
        assert!(PageLimit::parse(Some(0)).is_err());
        assert!(PageLimit::parse(Some(1001)).is_err());
    }
}
