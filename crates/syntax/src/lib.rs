//! Kirchhoff front end, first half: TOML files and equation strings to typed
//! ASTs with a span on every node, plus the source map and the diagnostic
//! renderer. Nothing here panics on bad input: every problem is a
//! [`kirchhoff_dae::Diagnostic`], with a stable code from [`codes`].

// Diagnostics are large, but they are the error path and carry spans,
// notes and help that callers want; boxing them would only add noise.
#![allow(clippy::result_large_err)]

pub mod codes;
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
