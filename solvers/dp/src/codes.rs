//! Stable codes of the DP engine's errors. Each code is defined here and
//! nowhere else; `docs/language.md` lists them.

/// A grid that is empty, not strictly increasing or not finite.
pub const INVALID_GRID: &str = "dp::E001";
/// A problem description that is inconsistent (no stages, no controls, ...).
pub const INVALID_PROBLEM: &str = "dp::E002";
/// A stage function that returned an outcome of the wrong shape or with non-finite values.
pub const MALFORMED_OUTCOME: &str = "dp::E003";
/// A stage function that reported a failure (with `on_solver_failure = "abort"`).
pub const STAGE_FAILED: &str = "dp::E004";
/// Weights or scale factors that do not match the cost terms or are not finite.
pub const INVALID_WEIGHTING: &str = "dp::E005";
/// A checkpoint file that cannot be read, written or parsed.
pub const CHECKPOINT_IO: &str = "dp::E006";
/// A checkpoint file of another problem (grids, controls, stages, terms or tag differ).
pub const CHECKPOINT_MISMATCH: &str = "dp::E007";
/// A state vector of the wrong length or with non-finite entries.
pub const INVALID_STATE: &str = "dp::E008";
/// A cost matrix that is not fully computed or belongs to another problem.
pub const INCOMPLETE_MATRIX: &str = "dp::E009";
/// An exhaustive search over more control sequences than the limit.
pub const TOO_LARGE: &str = "dp::E010";
/// Cost-matrix shards that disagree (another problem, or an entry that differs).
pub const MERGE_MISMATCH: &str = "dp::E011";
/// A pass that would read a cost-to-go or entry a pruned matrix did not reach (a bug in the
/// pruning, or a pruned solution used with another initial state).
pub const UNREACHED: &str = "dp::E012";
