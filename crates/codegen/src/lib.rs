//! Code generation: the causal model to an evaluable, serialisable tape.
pub mod system;
pub use system::{CscPattern, EvalError, EventMode, System};
