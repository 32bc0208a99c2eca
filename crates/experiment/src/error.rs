//! Errors of running an experiment. Every variant has a stable code `experiment::E1nn`.

use std::path::PathBuf;

use crate::backend::BackendError;

/// A failure while running an experiment or writing its outputs.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The back end failed (not an infeasible DP stage, which is handled by the DP).
    #[error("experiment::E101: case `{case}` at {ambient_C} °C: back end failed: {source}")]
    Backend {
        case: String,
        ambient_C: f64,
        #[source]
        source: BackendError,
    },
    /// The DP engine reported an error.
    #[error("experiment::E102: case `{case}` at {ambient_C} °C: {source}")]
    Dp {
        case: String,
        ambient_C: f64,
        #[source]
        source: kirchhoff_dp::DpError,
    },
    /// Reading or writing a file failed.
    #[error("experiment::E103: {path}: {reason}")]
    Io { path: PathBuf, reason: String },
    /// The thread pool could not be built.
    #[error("experiment::E104: cannot build a thread pool of {threads} threads: {reason}")]
    ThreadPool { threads: usize, reason: String },
    /// Another run holds the output directory's lock.
    #[error(
        "experiment::E106: the output directory {dir} is in use by another run{holder}\n  help: wait for that run to finish, or write to another output directory"
    )]
    Locked { dir: PathBuf, holder: String },
    /// Shards that cannot be merged: missing, duplicated, incomplete or from another study.
    #[error("experiment::E107: {reason}\n  help: {help}")]
    Shard { reason: String, help: String },
    /// The back end's data do not fit the experiment (for example a baseline without snapshots,
    /// or grid bounds that cannot be derived).
    #[error("experiment::E105: case `{case}` at {ambient_C} °C: {reason}")]
    Inconsistent {
        case: String,
        ambient_C: f64,
        reason: String,
    },
}

impl ExperimentError {
    /// The stable code, e.g. `"experiment::E101"`.
    pub fn code(&self) -> &'static str {
        match self {
            ExperimentError::Backend { .. } => "experiment::E101",
            ExperimentError::Dp { .. } => "experiment::E102",
            ExperimentError::Io { .. } => "experiment::E103",
            ExperimentError::ThreadPool { .. } => "experiment::E104",
            ExperimentError::Inconsistent { .. } => "experiment::E105",
            ExperimentError::Locked { .. } => "experiment::E106",
            ExperimentError::Shard { .. } => "experiment::E107",
        }
    }
}
