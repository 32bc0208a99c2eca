//! Stable codes of the errors the Python module reports itself (errors of
//! the other stages keep their codes). Each code is defined here and nowhere
//! else; `docs/language.md` lists them.

/// A panic inside the module (a bug in Kirchhoff).
pub const INTERNAL: &str = "python::E001";
/// A result that cannot be encoded for Python.
pub const ENCODE: &str = "python::E002";
