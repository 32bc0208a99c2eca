//! Working-fluid properties for the heat-pump study: refrigerant R134a
//! from its Helmholtz equation of state, the coolant MEG 50 % and air,
//! exposed to equations as [`kirchhoff_dae::ExternalFunction`]s through
//! [`registry`].
//!
//! - [`r134a::Eos`], [`r134a::saturation_t`], [`r134a::saturation_p`]: the
//!   Tillner-Roth & Baehr (1994) equation with CoolProp's constants, solved
//!   to machine precision (microseconds per call). Agrees with CoolProp
//!   8.0.0 to 1e-12 in p_sat and 1e-3 J/kg in h (tests/data).
//! - [`r134a::fast`]: C¹ cubic Hermite interpolants of that equation, built
//!   on first use (~0.2 s), tens to hundreds of nanoseconds per call with
//!   analytic partials; interpolation error below 0.1 J/kg (saturation),
//!   2.5 J/kg (h(T, p) next to the near-critical vapour line), 0.02 J/kg
//!   (h(p, s)).
//! - [`cycle::quasi_steady`]: the heating cycle; [`coolant`], [`air`]: fits.
//!
//! All values are SI: T in K, p in Pa, h in J/kg, s in J/(kg·K).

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
