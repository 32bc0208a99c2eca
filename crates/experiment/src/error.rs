//! Errors of running an experiment. Every variant has a stable code `experiment::E1nn` from
//! [`codes`].

use std::path::PathBuf;

use crate::backend::BackendError;
use crate::codes;

/// A failure while running an experiment or writing its outputs.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The back end failed (not an infeasible DP stage, which is handled by the DP).
    #[error("{code}: case `{case}` at {ambient_C} °C: back end failed: {source}", code = codes::BACKEND)]
    Backend {
        case: String,
        ambient_C: f64,
        #[source]
        source: BackendError,
    },
    /// The DP engine reported an error.
    #[error("{code}: case `{case}` at {ambient_C} °C: {source}", code = codes::DP)]
    Dp {
        case: String,
        ambient_C: f64,
        #[source]
        source: kirchhoff_dp::DpError,
    },
    /// Reading or writing a file failed.
    #[error("{code}: {path}: {reason}", code = codes::IO)]
    Io { path: PathBuf, reason: String },
    /// The thread pool could not be built.
    #[error("{code}: cannot build a thread pool of {threads} threads: {reason}", code = codes::THREAD_POOL)]
    ThreadPool { threads: usize, reason: String },
    /// Another run holds the output directory's lock.
    #[error(
        "{code}: the output directory {dir} is in use by another run{holder}\n  help: wait for that run to finish, or write to another output directory",
        code = codes::LOCKED
    )]
    Locked { dir: PathBuf, holder: String },
    /// Shards that cannot be merged: missing, duplicated, incomplete or from another study.
    #[error("{code}: {reason}\n  help: {help}", code = codes::SHARD)]
    Shard { reason: String, help: String },
    /// The back end's data do not fit the experiment (for example a baseline without snapshots,
    /// or grid bounds that cannot be derived).
    #[error("{code}: case `{case}` at {ambient_C} °C: {reason}", code = codes::INCONSISTENT)]
    Inconsistent {
        case: String,
        ambient_C: f64,
        reason: String,
    },
    /// A calibration that cannot be completed.
    #[error("{code}: calibration: {reason}", code = codes::CALIBRATION)]
    Calibration { reason: String },
}

impl ExperimentError {
    /// The stable code, one of the `E1nn` constants of [`codes`].
    pub fn code(&self) -> &'static str {
        match self {
            ExperimentError::Backend { .. } => codes::BACKEND,
            ExperimentError::Dp { .. } => codes::DP,
            ExperimentError::Io { .. } => codes::IO,
            ExperimentError::ThreadPool { .. } => codes::THREAD_POOL,
            ExperimentError::Inconsistent { .. } => codes::INCONSISTENT,
            ExperimentError::Locked { .. } => codes::LOCKED,
            ExperimentError::Shard { .. } => codes::SHARD,
            ExperimentError::Calibration { .. } => codes::CALIBRATION,
        }
    }
}
