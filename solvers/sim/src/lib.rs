//! Simulation engine: diffsol's BDF / ESDIRK34 over any
//! [`kirchhoff_codegen::System`], with consistent initialisation, root and
//! time events, event iteration and cheap restarts.
//!
//! Architecture Invariant: this crate knows nothing about the modelling
//! language; it sees only the `System` trait. Hand-written systems in
//! [`testing`] exercise it without the compiler.

mod adapter;
mod consistent;
mod error;
mod sim;
pub mod testing;
mod types;

pub use error::SimError;
pub use kirchhoff_codegen::{EvalError, EventMode, System};
pub use sim::{simulate, Simulator};
pub use types::{Method, OutputSpec, OutputTimes, SimOptions, SimResult, StartState, Stats};
