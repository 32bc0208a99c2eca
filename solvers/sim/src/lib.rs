//! Simulation engine: diffsol's BDF / ESDIRK34 over any
//! [`kirchhoff_codegen::System`], with consistent initialisation, root and
//! time events, event iteration and cheap restarts.
//!
//! ```text
//! let mut sim = Simulator::new(&model, &SimOptions::default())?;   // once per thread
//! sim.set_params(&p);
//! let start = sim.initial_state(0.0);                               // model start values, initial = true
//! let r = sim.run(&start, 300.0, &OutputSpec::interval(10.0))?;     // r.t, r.names, r.values, r.stats
//! let next = sim.run(&r.final_state, 600.0, &OutputSpec::final_only())?;  // continuation
//! let s = sim.run(&start, 600.0, &OutputSpec::final_only().with_snapshots(vec![300.0]))?;
//! let from_300 = &s.snapshots[0];                                   // StartState at 300 s, initial = false
//! ```
//!
//! Semantics:
//! - A run starts with event iteration at `t0` (`EventMode::Initial` if
//!   `StartState::initial`, else `EventMode::Event`), each pass preceded by
//!   a damped Newton solve of the algebraic rows with the states fixed.
//! - Roots are located by diffsol (sign change bracketed to ~100 eps); the
//!   state is interpolated back to the root, event iteration runs, and only
//!   if `d` or `y` changed is the integrator restarted (order 1, estimated
//!   step capped by the previous one) and the event counted.
//! - Time events (`System::next_time_event`) and `t_end` are solver stop
//!   times; output times are interpolated, never stopped at.
//! - Snapshot times (`OutputSpec::snapshots`) are stop times too, but the
//!   integrator continues from them without a restart (order and step-size
//!   history kept). Each `SimResult::snapshots` entry is the exact
//!   integrator state there, before any event at that instant: the same as
//!   `final_state` of a run ending there, so restarting from it continues.
//! - Outputs at an event instant show the post-event values; with
//!   `OutputTimes::Steps` both sides are recorded (two rows, same `t`).
//! - Each `run` builds a fresh diffsol solver on the stored problem, so the
//!   step limit (`SimOptions::max_steps`) is per run, not per simulator.
//!
//! Architecture Invariant: this crate knows nothing about the modelling
//! language; it sees only the `System` trait. Hand-written systems in
//! `testing` (behind the `testing` feature) exercise it without the compiler.
//!
//! Architecture Invariant: no panic escapes `run`: model errors, diffsol
//! errors and (as a last resort) panics inside diffsol become [`SimError`]s.

mod adapter;
pub mod codes;
mod consistent;
mod error;
mod exchange;
mod refactor;
mod sim;
// Hand-written test systems only for the tests and benchmarks that enable them.
#[cfg(feature = "testing")]
pub mod testing;
mod types;

pub use error::SimError;
pub use exchange::Exchange;
pub use kirchhoff_codegen::{EvalError, EventMode, System};
pub use sim::{panic_message, simulate, Simulator};
pub use types::{LinearSolverChoice, Method, OutputSpec, OutputTimes, SimOptions, SimResult, StartState, Stats};
