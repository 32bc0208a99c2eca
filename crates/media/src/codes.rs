//! Stable codes of the media functions' domain checks. Each code is defined
//! here and nowhere else; `docs/language.md` lists them.

/// An argument far outside the function's validity range.
pub const OUT_OF_RANGE: &str = "media::E001";
/// A state in the wrong phase for the function (a two-phase enthalpy given
/// to a vapour function, a liquid temperature to a vapour one).
pub const WRONG_PHASE: &str = "media::E002";
/// A pressure or temperature that is zero, negative or not finite.
pub const NON_POSITIVE: &str = "media::E003";
/// An argument slightly outside the validity range: the function
/// extrapolates, and the run warns.
pub const EXTRAPOLATED: &str = "media::W001";
