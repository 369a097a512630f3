//! Integration tests of the labelling API: each test spawns the real application on
//! 127.0.0.1:0 with a fresh store (a SQLite file; for the contract tests marked so, PostgreSQL
//! too: `helpers::on_both_backends!`) and talks to it over HTTP with reqwest.
//! Responses are read into the `wire` types, which keeps the server and its clients honest.

// First: its macro is in scope for the modules below.
#[macro_use]
mod helpers;

mod answers;
mod auth;
mod axe;
mod browser;
mod clip_aids;
mod concurrency;
mod connections;
mod dashboard;
mod dashboard_page;
mod durability;
mod export;
mod faults;
mod label_page;
mod labellers;
mod leases;
mod meta;
mod metrics;
mod onboarding;
mod operations;
mod page_answers;
mod postgres;
mod preferences;
pub mod progress;
mod quality;
mod queries;
mod replicas;
mod runs;
mod security;
mod sides;
mod standalone;
mod storage;
mod validation;
