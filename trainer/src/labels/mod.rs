//! Who answers the queries: everything between the RLHF loop asking about a pair of clips and
//! the answer coming back with μ. The loop sees one trait, [`PreferenceSource`]; behind it is
//! either a synthetic teacher in this process or the labelling server over HTTP.
//!
//! - [`source`]: the seam: [`Query`], [`Answered`], [`PreferenceSource`], and
//!   [`TeacherSource`] (a teacher answering in-process, for fast experiments).
//! - [`teacher`]: synthetic labellers (oracle, B-Pref's stochastic/myopic/skip/equal/mistake),
//!   judging by each task's reward from what a clip holds ([`crate::env::true_reward`]).
//! - [`client`]: the labelling server's HTTP API (admin and labeller calls), its failures
//!   sorted into what to do about them.
//! - [`retry`]: the one backoff policy towards the server.
//! - [`server_run`]: which run on which server (`server.json`) and how to reach it.
//! - [`server_source`]: the labelling server as the source: the journal and the outbox.
//! - [`server_worker`]: the source's thread: posts, polls, retries, re-creates a run the
//!   server lost.
//! - [`bot`]: the `label-bot`, a labeller of the server that is a program (a teacher behind
//!   the labeller calls).
//!
//! Dependencies point one way: `bot` → `client`, `retry`, `teacher`; `server_source` →
//! `server_worker` → `client`, `retry`, `server_run`, `source`; `source` → `teacher` →
//! `env::true_reward`.

pub mod bot;
pub mod client;
pub mod retry;
pub mod server_run;
pub mod server_source;
pub mod server_worker;
pub mod source;
pub mod teacher;

pub use source::{Answered, PreferenceSource, Query, TeacherSource};
pub use teacher::{Teacher, TeacherKind};
