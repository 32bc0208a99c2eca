//! Stable codes of experiment files (`E0nn`, checked before anything runs)
//! and of running an experiment (`E1nn`). Each code is defined here and
//! nowhere else; `docs/language.md` lists them.

/// An experiment file that cannot be read or is not valid TOML.
pub const TOML: &str = "experiment::E001";
/// A value of the wrong type.
pub const WRONG_TYPE: &str = "experiment::E002";
/// A key that is not allowed in its table (the help names a close one or the allowed keys).
pub const UNKNOWN_KEY: &str = "experiment::E003";
/// A required key that is missing.
pub const MISSING_KEY: &str = "experiment::E004";
/// A file without its `[kirchhoff]` table or version.
pub const MISSING_VERSION: &str = "experiment::E005";
/// A value out of its range, an empty list or an option that does not exist.
pub const INVALID_VALUE: &str = "experiment::E006";
/// A strategy that is not known.
pub const UNKNOWN_STRATEGY: &str = "experiment::E007";
/// Two entries of the same name where TOML cannot catch it (reference rows).
pub const DUPLICATE_CASE: &str = "experiment::E008";
/// A DP or exhaustive case that refers to a case that does not exist or has the wrong strategy.
pub const UNKNOWN_CASE: &str = "experiment::E009";
/// A weight set without one finite, non-negative weight per `[cost]` term.
pub const BAD_WEIGHTS: &str = "experiment::E010";
/// A schedule that does not cover the run, or a DP stage length that does not divide it.
pub const SCHEDULE_GAP: &str = "experiment::E011";
/// A reference-values file (`[experiment] reference`) that cannot be read.
pub const REFERENCE_FILE: &str = "experiment::E012";
/// A calibration parameter whose bounds, start or prior do not fit together.
pub const CALIBRATION_BOUNDS: &str = "experiment::E020";
/// A calibration parameter's unit that is not valid unit text.
pub const CALIBRATION_UNIT: &str = "experiment::E021";
/// A calibration target naming a KPI that does not exist.
pub const UNKNOWN_KPI: &str = "experiment::E022";
/// A calibration target at an ambient temperature its case does not run at (or none given).
pub const CALIBRATION_AMBIENT: &str = "experiment::E023";
/// A free parameter declared twice.
pub const CALIBRATION_DUPLICATE: &str = "experiment::E024";
/// Fewer residuals (targets and priors) than free parameters.
pub const CALIBRATION_UNDERDETERMINED: &str = "experiment::E025";
/// A sweep that cannot be expanded: no values, mixed units, a repeated value, a parameter
/// also overridden or swept twice, or a DP's reference swept on its own.
pub const SWEEP: &str = "experiment::E026";
/// An `[kirchhoff] include` that cannot be used: unreadable, nested, holding a table other
/// than shared definitions, or defining a name the experiment or another include defines.
pub const INCLUDE: &str = "experiment::E027";
/// The back end (a simulation) failed in a case.
pub const BACKEND: &str = "experiment::E101";
/// The DP engine failed in a case (its own code follows in the message).
pub const DP: &str = "experiment::E102";
/// A file of the output directory that cannot be read or written.
pub const IO: &str = "experiment::E103";
/// The thread pool cannot be built.
pub const THREAD_POOL: &str = "experiment::E104";
/// The back end's data do not fit the experiment (a baseline without snapshots, underivable grid bounds).
pub const INCONSISTENT: &str = "experiment::E105";
/// The output directory is locked by another run.
pub const LOCKED: &str = "experiment::E106";
/// Shards that cannot be merged: missing, duplicated, unfinished or from another study.
pub const SHARD: &str = "experiment::E107";
/// A KPI or cost formula that names something unknown or misuses `start`/`final`/`change` (a
/// formula that does not parse has the expression language's own `syntax::E1nn` code).
pub const BAD_FORMULA: &str = "experiment::E013";
/// Unit text that is not a unit.
pub const BAD_UNIT: &str = "experiment::E014";
/// A name that is not declared in the experiment (a control, a KPI).
pub const UNKNOWN_NAME: &str = "experiment::E015";
/// A calibration that cannot be completed (a run failed during the fit, or the solver stopped on a usage error).
pub const CALIBRATION: &str = "experiment::E120";
