//! Coolant: monoethylene glycol–water 50 % by mass (CoolProp's
//! INCOMP::MEG-50%), valid −35..100 °C. CoolProp's model is a cubic in T
//! (ln μ a cubic), which `fits` reproduces to rounding.

use crate::fits::{COOLANT_CP, COOLANT_K, COOLANT_LN_MU, COOLANT_RHO};
use crate::poly;

/// Validity range of the fits, K.
pub const T_MIN: f64 = 238.15;
pub const T_MAX: f64 = 373.15;

/// Specific heat capacity, J/(kg·K), and its T-derivative.
pub fn cp(t: f64) -> (f64, f64) {
    poly::eval_t(&COOLANT_CP, t)
}

/// Density, kg/m³, and its T-derivative.
pub fn rho(t: f64) -> (f64, f64) {
    poly::eval_t(&COOLANT_RHO, t)
}

/// Thermal conductivity, W/(m·K), and its T-derivative.
pub fn k(t: f64) -> (f64, f64) {
    poly::eval_t(&COOLANT_K, t)
}

/// Dynamic viscosity, Pa·s, and its T-derivative.
pub fn mu(t: f64) -> (f64, f64) {
    let (l, dl) = poly::eval_t(&COOLANT_LN_MU, t);
    let m = l.exp();
    (m, m * dl)
}
