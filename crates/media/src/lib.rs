//! Working-fluid properties for the heat-pump study: refrigerant R134a
//! from its Helmholtz equation of state, the coolant MEG 50 % and air,
//! exposed to equations as [`kirchhoff_dae::ExternalFunction`]s through
//! [`registry`].

pub mod air;
pub mod coolant;
pub mod cycle;
mod dual;
mod fits;
mod functions;
pub mod interp;
mod poly;
pub mod r134a;

pub use functions::registry;

use std::fmt;

/// Why a direct property evaluation failed.
#[derive(Clone, Debug, PartialEq)]
pub enum MediaError {
    /// The inputs lie outside the range the function covers.
    OutOfRange(String),
    /// An iterative solve did not converge.
    NoConvergence(String),
}

impl fmt::Display for MediaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MediaError::OutOfRange(m) => write!(f, "out of range: {m}"),
            MediaError::NoConvergence(m) => write!(f, "no convergence: {m}"),
        }
    }
}

impl std::error::Error for MediaError {}
