//! Stable codes of code generation and of parameter sets. Each code is
//! defined here and nowhere else; `docs/language.md` lists them.

/// Parameter defaults that form a cycle.
pub const PARAMETER_CYCLE: &str = "codegen::E001";
/// An external function that is not registered (a saved model loaded with another registry).
pub const UNREGISTERED_FUNCTION: &str = "codegen::E002";
/// An external function called with the wrong number of arguments.
pub const EXTERNAL_ARITY: &str = "codegen::E003";
/// A parameter value that cannot be evaluated (not finite, or depends on an unknown).
pub const BAD_PARAMETER_VALUE: &str = "codegen::E004";
/// A start value that cannot be evaluated.
pub const BAD_START_VALUE: &str = "codegen::E005";
/// A table whose breakpoints do not increase strictly, or whose value count does not fit.
pub const BAD_TABLE: &str = "codegen::E006";
/// A torn block whose Jacobian is singular at the start values and near them.
pub const SINGULAR_BLOCK: &str = "codegen::E007";
/// An internal error of the code generator (a bug).
pub const INTERNAL: &str = "codegen::E099";
/// No parameter of that name in a parameter set.
pub const UNKNOWN_PARAMETER: &str = "param::E001";
/// No table of that name in a parameter set.
pub const UNKNOWN_TABLE: &str = "param::E002";
/// Table data of the wrong shape (the number of points is fixed at compile time).
pub const TABLE_SHAPE: &str = "param::E003";
/// Table breakpoints that do not increase strictly or are not finite.
pub const TABLE_BREAKPOINTS: &str = "param::E004";
