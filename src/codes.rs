//! Stable codes of the errors the facade and the `kirchhoff` command line
//! report themselves (model, analysis, simulation and experiment errors keep
//! the codes of their stage). Each code is defined here and nowhere else;
//! `docs/language.md` lists them.

/// A `--set`/`--set-table` argument without `NAME=VALUE`.
pub const BAD_ASSIGNMENT: &str = "cli::E001";
/// A `--set` value that is not a number (with an optional unit).
pub const NOT_A_NUMBER: &str = "cli::E002";
/// A unit suffix (in `--set` or a CSV header) that is not valid unit text.
pub const UNKNOWN_UNIT: &str = "cli::E003";
/// A unit whose dimension differs from the target's declared unit.
pub const UNIT_MISMATCH: &str = "cli::E004";
/// No runtime parameter of that name (the help names a close one).
pub const UNKNOWN_PARAMETER: &str = "cli::E005";
/// A structural parameter: its value shaped the model, so it needs a recompile.
pub const STRUCTURAL_PARAMETER: &str = "cli::E006";
/// An absolute temperature below 0 K.
pub const BELOW_ABSOLUTE_ZERO: &str = "cli::E007";
/// A bare number below 200 for an absolute temperature in K: probably °C.
pub const AMBIGUOUS_TEMPERATURE: &str = "cli::E008";
/// An offset unit (`degC`) for a temperature difference.
pub const OFFSET_UNIT: &str = "cli::E009";
/// A time range that is empty, reversed or not finite (`--stop` before `--start`).
pub const BAD_TIME_RANGE: &str = "cli::E010";
/// A solver or output setting that must be positive and finite.
pub const BAD_SETTING: &str = "cli::E011";
/// No variable of that name among the model's outputs.
pub const UNKNOWN_VARIABLE: &str = "cli::E012";
/// A glob pattern that is malformed or matches nothing.
pub const NO_MATCH: &str = "cli::E013";
/// No table of that name.
pub const UNKNOWN_TABLE: &str = "cli::E014";
/// Table data that cannot replace the table (unreadable CSV, columns, size, breakpoints).
pub const BAD_TABLE_DATA: &str = "cli::E015";
/// A file that cannot be read or written.
pub const IO: &str = "cli::E016";
/// An experiment's `[model]` bindings that do not fit the compiled model.
pub const BAD_BINDING: &str = "cli::E017";
/// A run that recorded no output where a value was asked for.
pub const NO_OUTPUT: &str = "cli::E018";
/// A `--shard` that is not `I/N`, `auto` or `auto/N`, or names a shard that does not exist.
pub const BAD_SHARD: &str = "cli::E019";
/// A file given to `kirchhoff plot` that is not a simulation CSV (header, cells, numbers).
pub const BAD_PLOT_DATA: &str = "cli::E020";
/// An FMI version whose export is not implemented (`--fmi 3`).
pub const FMU_VERSION: &str = "fmu::E001";
/// The FMU runtime library (`crates/fmu`, a cdylib) is not built or not found.
pub const FMU_RUNTIME_MISSING: &str = "fmu::E002";
/// A model that cannot be described as an FMU (loaded without its source, or a state without a name).
pub const FMU_NO_SOURCE: &str = "fmu::E003";
/// A drive cycle that is neither a shipped cycle nor a readable CSV file.
pub const CYCLE_UNKNOWN: &str = "cycle::E001";
/// A drive-cycle CSV without time and speed columns with units, or with bad values.
pub const CYCLE_DATA: &str = "cycle::E002";
/// `[model] cycle` that names no 1-D speed-over-time table, or a scenario cycle with no table to feed.
pub const CYCLE_BINDING: &str = "cycle::E003";
/// A scenario `duration_s` longer than its drive cycle.
pub const CYCLE_DURATION: &str = "cycle::E004";
/// A file that is not a saved compiled model (a foreign file).
pub const COMPILED_FOREIGN: &str = "compiled::E001";
/// A saved model written in an incompatible format version (recompile and save again).
pub const COMPILED_STALE: &str = "compiled::E002";
/// A corrupt saved model (checksum, truncation, inconsistency or decoding failed).
pub const COMPILED_CORRUPT: &str = "compiled::E003";
/// A saved model that cannot be read or written.
pub const COMPILED_IO: &str = "compiled::E004";
/// A regression test file (`*.test.toml`) that cannot be read or is not valid TOML.
pub const TEST_TOML: &str = "regress::E001";
/// A value of the wrong type in a test file.
pub const TEST_TYPE: &str = "regress::E002";
/// A key that is not allowed in its table of a test file (the help names a close one).
pub const TEST_UNKNOWN_KEY: &str = "regress::E003";
/// A required key of a test file that is missing.
pub const TEST_MISSING_KEY: &str = "regress::E004";
/// A test file without its `[kirchhoff]` table or with an unsupported version.
pub const TEST_VERSION: &str = "regress::E005";
/// A value out of its range or an option that does not exist in a test file.
pub const TEST_INVALID: &str = "regress::E006";
/// Two regression cases of the same name in one test file.
pub const TEST_DUPLICATE: &str = "regress::E007";
/// A variable or parameter of a case that the case's system does not have.
pub const TEST_UNKNOWN_NAME: &str = "regress::E008";
/// A case without its reference results (record them with `kirchhoff test --bless`).
pub const REF_MISSING: &str = "regress::E101";
/// Reference results that cannot be read (header, cells, numbers, times).
pub const REF_BAD: &str = "regress::E102";
/// A case whose system failed to compile or simulate; it is neither compared nor blessed.
pub const CASE_RUN: &str = "regress::E103";
/// `kirchhoff test` found no test file (`*.test.toml`) under its paths.
pub const NO_TESTS: &str = "regress::E104";
/// Cases that failed their comparison or did not run (the summary of `kirchhoff test`).
pub const REGRESSION: &str = "regress::E105";
