//! Stable diagnostic codes of the syntax stage (TOML files and equation
//! strings). Each code is defined here and nowhere else; `docs/language.md`
//! lists them.

/// A file that is not valid TOML.
pub const TOML: &str = "syntax::E001";
/// A value of the wrong type (a string where a table belongs, ...).
pub const WRONG_TYPE: &str = "syntax::E002";
/// A key that is not allowed in its table (the help names a close one).
pub const UNKNOWN_KEY: &str = "syntax::E003";
/// A required key that is missing (`type` of an instance, `range` of a for block, ...).
pub const MISSING_KEY: &str = "syntax::E004";
/// A file without `[kirchhoff] version`.
pub const MISSING_VERSION: &str = "syntax::E005";
/// A file format version this build does not read.
pub const UNSUPPORTED_VERSION: &str = "syntax::E006";
/// A variable's `state_select` that is not one of `never`, `avoid`, `default`, `prefer`, `always`.
pub const BAD_STATE_SELECT: &str = "syntax::E007";
/// An unexpected token in an expression (or an unmatched `)`).
pub const UNEXPECTED_TOKEN: &str = "syntax::E101";
/// A parenthesis that is never closed.
pub const UNCLOSED_PAREN: &str = "syntax::E102";
/// An expression that ends too early (a trailing operator).
pub const UNEXPECTED_END: &str = "syntax::E103";
/// A character that starts no token.
pub const BAD_CHARACTER: &str = "syntax::E104";
/// A number literal that does not parse.
pub const BAD_NUMBER: &str = "syntax::E105";
/// An equation without `=`.
pub const NO_EQUALS: &str = "syntax::E106";
/// A `when` statement that is neither an assignment nor a `reinit`.
pub const BAD_WHEN_STATEMENT: &str = "syntax::E107";
