//! The store's error, and reading stored counts back.

/// What a store call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The database's own error (the 500's logged cause is "database: <this>", as before the
    /// store existed).
    #[error(transparent)]
    Database(#[from] sqlx::Error),
    /// A stored row that cannot be read back (say, a run's config that is not JSON).
    #[error("{0}")]
    Corrupt(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// A stored count as an unsigned number; a negative one (never stored) reads as 0.
pub(super) fn count<T: TryFrom<i64> + Default>(n: i64) -> T {
    T::try_from(n).unwrap_or_default()
}
