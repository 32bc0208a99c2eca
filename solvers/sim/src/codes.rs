//! Stable codes of the simulator's errors. Each code is defined here and
//! nowhere else; `docs/language.md` lists them.

/// The step size fell below the minimum (a singularity or a stiff blow-up).
pub const STEP_SIZE_TOO_SMALL: &str = "sim::E001";
/// Newton's method (or the error test) kept failing.
pub const NEWTON_FAILURE: &str = "sim::E002";
/// More steps than allowed in one run.
pub const TOO_MANY_STEPS: &str = "sim::E003";
/// The algebraic equations cannot be satisfied at the start or after an event.
pub const INITIALISATION: &str = "sim::E004";
/// The model cannot be evaluated (a non-finite value, an external function failing).
pub const EVAL: &str = "sim::E005";
/// Event iteration that does not settle (chattering).
pub const CHATTERING: &str = "sim::E006";
/// Invalid input to the simulator (times, state sizes, options).
pub const INVALID_INPUT: &str = "sim::E007";
/// The model's structure cannot be prepared for the solver.
pub const SETUP: &str = "sim::E008";
/// Any other solver failure (diffsol's error, or a panic inside it, caught).
pub const SOLVER: &str = "sim::E009";
/// A built-in function or operator outside its domain (`log` of a non-positive
/// argument, `sqrt` of a negative one, division by zero, `pow` of a negative
/// base to a fractional exponent); names the equation and the time.
pub const DOMAIN: &str = "sim::E010";
/// Under the strict domain policy (`SimOptions::strict_domains`), an external function
/// extrapolated beyond its accurate range; names the call, its arguments, the equation and
/// the time.
pub const EXTRAPOLATED: &str = "sim::E011";
