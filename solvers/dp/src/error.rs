//! Error type of the DP stage. Every variant carries a stable code (`dp::E0xx`).

use std::path::PathBuf;

/// Errors returned by problem construction, cost-matrix generation and the DP passes.
#[derive(Debug, thiserror::Error)]
pub enum DpError {
    /// A grid was empty, not strictly increasing or contained non-finite values.
    #[error("dp::E001: invalid grid: {reason}")]
    InvalidGrid { reason: String },
    /// The problem description is inconsistent (no stages, no controls, ...).
    #[error("dp::E002: invalid problem: {reason}")]
    InvalidProblem { reason: String },
    /// The stage function returned an outcome of the wrong shape or with non-finite values.
    #[error("dp::E003: stage function returned a malformed outcome at stage {stage}, point {point}, control {control}: {reason}")]
    MalformedOutcome {
        stage: usize,
        point: usize,
        control: usize,
        reason: String,
    },
    /// The stage function itself reported a failure (for example a simulation error).
    #[error("dp::E004: stage function failed at stage {stage}, point {point}, control {control}: {message}")]
    StageFailed {
        stage: usize,
        point: usize,
        control: usize,
        message: String,
    },
    /// Weights or scale factors do not match the number of cost terms or are not finite.
    #[error("dp::E005: invalid weighting: {reason}")]
    InvalidWeighting { reason: String },
    /// Reading, writing or parsing a checkpoint file failed.
    #[error("dp::E006: checkpoint file {path}: {reason}")]
    CheckpointIo { path: PathBuf, reason: String },
    /// A checkpoint file belongs to a different problem (grids, controls, stages, terms or tag differ).
    #[error("dp::E007: checkpoint file {path} does not match this problem: {reason}")]
    CheckpointMismatch { path: PathBuf, reason: String },
    /// A state vector passed to a pass has the wrong length or non-finite entries.
    #[error("dp::E008: invalid state: {reason}")]
    InvalidState { reason: String },
    /// Two shards' matrices of one problem disagree (another problem, or an entry that differs).
    #[error("dp::E011: cannot merge cost-matrix shards: {reason}")]
    MergeMismatch { reason: String },
    /// The cost matrix passed to the backward pass was not fully computed or belongs to another problem.
    #[error("dp::E009: cost matrix unusable: {reason}")]
    IncompleteMatrix { reason: String },
    /// Exhaustive enumeration would need too many stage evaluations.
    #[error("dp::E010: exhaustive search too large: {sequences} control sequences exceed the limit {limit}")]
    TooLarge { sequences: f64, limit: usize },
}

impl DpError {
    /// The stable error code, e.g. `"dp::E003"`.
    pub fn code(&self) -> &'static str {
        match self {
            DpError::InvalidGrid { .. } => "dp::E001",
            DpError::InvalidProblem { .. } => "dp::E002",
            DpError::MalformedOutcome { .. } => "dp::E003",
            DpError::StageFailed { .. } => "dp::E004",
            DpError::InvalidWeighting { .. } => "dp::E005",
            DpError::CheckpointIo { .. } => "dp::E006",
            DpError::CheckpointMismatch { .. } => "dp::E007",
            DpError::InvalidState { .. } => "dp::E008",
            DpError::IncompleteMatrix { .. } => "dp::E009",
            DpError::TooLarge { .. } => "dp::E010",
            DpError::MergeMismatch { .. } => "dp::E011",
        }
    }
}
