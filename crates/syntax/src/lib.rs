//! Kirchhoff front end, first half: TOML files and equation strings to typed
//! ASTs with a span on every node, plus the source map and the diagnostic
//! renderer. Nothing here panics on bad input: every problem is a
//! [`kirchhoff_dae::Diagnostic`].
//!
//! Stable diagnostic codes of this stage:
//! `syntax::E001` TOML syntax, `E002` wrong value type, `E003` unknown key,
//! `E004` missing key, `E005` missing version, `E006` unsupported version;
//! `E101` unexpected token, `E102` unclosed parenthesis, `E103` unexpected end
//! of expression, `E104` bad character, `E105` bad number, `E106` equation
//! without `=`, `E107` bad `when` statement.

// Diagnostics are large, but they are the error path and carry spans,
// notes and help that callers want; boxing them would only add noise.
#![allow(clippy::result_large_err)]

pub mod doc;
pub mod expr;
pub mod reference;
mod render;
mod source;
pub mod units;

pub use doc::{parse_file, FileAst};
pub use expr::{Ast, AstKind, EquationAst, Ident, Name, StatementAst};
pub use reference::file_reference;
pub use render::{render, render_plain};
pub use source::SourceMap;
pub use units::{parse_unit, UnitDef};
