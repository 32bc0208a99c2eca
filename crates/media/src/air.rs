//! Dry air (CoolProp's pseudo-pure Lemmon et al. 2000 model), fitted on
//! −50..150 °C: transport properties and c_p at 1 atm, density for 0.6 to
//! 1.5 bar through a compressibility correction Z = 1 + p·b(T).

use crate::fits::{AIR_CP, AIR_K, AIR_MU, AIR_R, AIR_Z_B};
use crate::poly;

/// Standard atmosphere, Pa.
pub const P_ATM: f64 = 101_325.0;
/// Validity range of the fits, K.
pub const T_MIN: f64 = 223.15;
pub const T_MAX: f64 = 423.15;
/// Specific gas constant, J/(kg·K).
pub const R: f64 = AIR_R;

/// Density, kg/m³, at (T, p) with (∂ρ/∂T, ∂ρ/∂p).
pub fn rho_tp(t: f64, p: f64) -> (f64, f64, f64) {
    let (b, db) = poly::eval_t(&AIR_Z_B, t);
    let z = 1.0 + p * b;
    let rho = p / (R * t * z);
    // ln ρ = ln p − ln R − ln T − ln Z.
    (rho, rho * (-1.0 / t - p * db / z), rho * (1.0 / p - b / z))
}

/// Density at 1 atm, kg/m³, and its T-derivative.
pub fn rho(t: f64) -> (f64, f64) {
    let (r, dt, _) = rho_tp(t, P_ATM);
    (r, dt)
}

/// Specific heat capacity at 1 atm, J/(kg·K), and its T-derivative.
pub fn cp(t: f64) -> (f64, f64) {
    poly::eval_t(&AIR_CP, t)
}

/// Dynamic viscosity, Pa·s, and its T-derivative.
pub fn mu(t: f64) -> (f64, f64) {
    poly::eval_t(&AIR_MU, t)
}

/// Thermal conductivity, W/(m·K), and its T-derivative.
pub fn k(t: f64) -> (f64, f64) {
    poly::eval_t(&AIR_K, t)
}

/// Prandtl number c_p μ / k and its T-derivative.
pub fn pr(t: f64) -> (f64, f64) {
    let (c, dc) = cp(t);
    let (m, dm) = mu(t);
    let (kk, dk) = k(t);
    let pr = c * m / kk;
    (pr, pr * (dc / c + dm / m - dk / kk))
}
