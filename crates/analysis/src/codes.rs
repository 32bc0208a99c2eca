//! Stable diagnostic codes of the structural analysis. Each code is defined
//! here and nowhere else; `docs/language.md` lists them.

/// Under-determined: no equation can determine the named variables.
pub const UNDER_DETERMINED: &str = "analysis::E001";
/// Over-determined: the named equations are too many for their unknowns.
pub const OVER_DETERMINED: &str = "analysis::E002";
/// High index: a constraint between states that index reduction cannot handle.
pub const HIGH_INDEX: &str = "analysis::E003";
/// `der()` of a discrete variable.
pub const DER_OF_DISCRETE: &str = "analysis::E004";
/// A `when` statement that assigns a continuous variable.
pub const WHEN_ASSIGNS_CONTINUOUS: &str = "analysis::E005";
/// `reinit` of a variable that is not a state, or that index reduction made algebraic.
pub const REINIT_NOT_STATE: &str = "analysis::E006";
/// A flat model with an id or arity out of range (a bug of whoever built it).
pub const INVALID_DAE: &str = "analysis::E007";
/// Warning: aliased variables with conflicting start values; the named one's start is used.
pub const CONFLICTING_STARTS: &str = "analysis::W001";
/// Warning: a start value that is unused because index reduction made the variable algebraic.
pub const UNUSED_START: &str = "analysis::W002";
/// Warning: every choice of dummy derivatives for the named equations is singular at the start values.
pub const DUMMY_SINGULAR_AT_START: &str = "analysis::W003";
