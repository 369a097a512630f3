//! Rebuild when a migration changes: `sqlx::migrate!` embeds `../migrations` and
//! `../migrations/postgres` at compile time (cargo watches a folder's files recursively).

fn main() {
    println!("cargo:rerun-if-changed=../migrations");
}
