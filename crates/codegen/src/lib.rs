//! Code generation: the causal model to an evaluable, serialisable tape.
//!
//! [`compile`] (or [`compile_dae`], which runs the analysis too) produces a
//! [`CompiledModel`]: an SSA tape evaluated by a small interpreter, a
//! forward-mode Jacobian program with a fixed CSC pattern, parameter and
//! start-value programs, event relations with hysteresis and `when`
//! clauses. It implements [`System`] for the solvers.
//!
//! Events: relations outside `noEvent` read their boolean from `d` during
//! integration, so the right-hand side is smooth between events; see
//! [`model::HYSTERESIS`] for the switching rule. Tables with constant
//! interpolation whose argument is `time` report their breakpoints through
//! `next_time_event`; a constant-interpolation table of any other argument
//! switches without an event (as if wrapped in `noEvent`), so use it only
//! where the solver may see a jump, or express the switch with a relation.
//! `floor`/`ceil` likewise do not create events.
mod check;
pub mod codes;
pub mod compile;
mod jac;
pub mod jit;
pub mod model;
mod singular;
pub mod system;
mod tables;
mod tape;

pub use compile::{compile, compile_dae};
pub use jit::{jit_enabled, set_jit};
pub use model::{set_domain_checks, set_table_hints};
pub use model::{CompiledModel, Dependencies, ParamError, ParamSet, Stats, Workspace, HYSTERESIS};
pub use system::{CscPattern, DomainWarning, EvalError, EventMode, Origin, OriginKind, System};
