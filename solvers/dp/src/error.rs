//! Error type of the DP stage. Every variant carries a stable code (`dp::E0xx`) from [`codes`].

use std::path::PathBuf;

use crate::codes;

/// Errors returned by problem construction, cost-matrix generation and the DP passes.
#[derive(Debug, thiserror::Error)]
pub enum DpError {
    /// A grid was empty, not strictly increasing or contained non-finite values.
    #[error("{code}: invalid grid: {reason}", code = codes::INVALID_GRID)]
    InvalidGrid { reason: String },
    /// The problem description is inconsistent (no stages, no controls, ...).
    #[error("{code}: invalid problem: {reason}", code = codes::INVALID_PROBLEM)]
    InvalidProblem { reason: String },
    /// The stage function returned an outcome of the wrong shape or with non-finite values.
    #[error("{code}: stage function returned a malformed outcome at stage {stage}, point {point}, control {control}: {reason}", code = codes::MALFORMED_OUTCOME)]
    MalformedOutcome {
        stage: usize,
        point: usize,
        control: usize,
        reason: String,
    },
    /// The stage function itself reported a failure (for example a simulation error).
    #[error("{code}: stage function failed at stage {stage}, point {point}, control {control}: {message}", code = codes::STAGE_FAILED)]
    StageFailed {
        stage: usize,
        point: usize,
        control: usize,
        message: String,
    },
    /// Weights or scale factors do not match the number of cost terms or are not finite.
    #[error("{code}: invalid weighting: {reason}", code = codes::INVALID_WEIGHTING)]
    InvalidWeighting { reason: String },
    /// Reading, writing or parsing a checkpoint file failed.
    #[error("{code}: checkpoint file {path}: {reason}", code = codes::CHECKPOINT_IO)]
    CheckpointIo { path: PathBuf, reason: String },
    /// A checkpoint file belongs to a different problem (grids, controls, stages, terms or tag differ).
    #[error("{code}: checkpoint file {path} does not match this problem: {reason}", code = codes::CHECKPOINT_MISMATCH)]
    CheckpointMismatch { path: PathBuf, reason: String },
    /// A state vector passed to a pass has the wrong length or non-finite entries.
    #[error("{code}: invalid state: {reason}", code = codes::INVALID_STATE)]
    InvalidState { reason: String },
    /// Two shards' matrices of one problem disagree (another problem, or an entry that differs).
    #[error("{code}: cannot merge cost-matrix shards: {reason}", code = codes::MERGE_MISMATCH)]
    MergeMismatch { reason: String },
    /// The cost matrix passed to the backward pass was not fully computed or belongs to another problem.
    #[error("{code}: cost matrix unusable: {reason}", code = codes::INCOMPLETE_MATRIX)]
    IncompleteMatrix { reason: String },
    /// A pass would read an entry or cost-to-go that a pruned matrix did not reach.
    #[error("{code}: read outside the pruned cost matrix: {reason}", code = codes::UNREACHED)]
    Unreached { reason: String },
    /// Exhaustive enumeration would need too many stage evaluations.
    #[error("{code}: exhaustive search too large: {sequences} control sequences exceed the limit {limit}", code = codes::TOO_LARGE)]
    TooLarge { sequences: f64, limit: usize },
}

impl DpError {
    /// The stable error code, one of [`codes`].
    pub fn code(&self) -> &'static str {
        match self {
            DpError::InvalidGrid { .. } => codes::INVALID_GRID,
            DpError::InvalidProblem { .. } => codes::INVALID_PROBLEM,
            DpError::MalformedOutcome { .. } => codes::MALFORMED_OUTCOME,
            DpError::StageFailed { .. } => codes::STAGE_FAILED,
            DpError::InvalidWeighting { .. } => codes::INVALID_WEIGHTING,
            DpError::CheckpointIo { .. } => codes::CHECKPOINT_IO,
            DpError::CheckpointMismatch { .. } => codes::CHECKPOINT_MISMATCH,
            DpError::InvalidState { .. } => codes::INVALID_STATE,
            DpError::IncompleteMatrix { .. } => codes::INCOMPLETE_MATRIX,
            DpError::TooLarge { .. } => codes::TOO_LARGE,
            DpError::MergeMismatch { .. } => codes::MERGE_MISMATCH,
            DpError::Unreached { .. } => codes::UNREACHED,
        }
    }
}
