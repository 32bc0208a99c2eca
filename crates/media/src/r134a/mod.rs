//! R134a: the Tillner-Roth & Baehr equation of state ([`eos`]), phase
//! equilibrium ([`saturation`]), single-phase inverse solves ([`Eos`]) and
//! fast C¹ interpolants built from them at first use ([`fast`]).

pub mod eos;
pub mod fast;
pub mod saturation;

pub use eos::{Phase, State, MOLAR_MASS, P_CRIT, R, RHO_CRIT, T_CRIT, T_TRIPLE};
pub use saturation::{saturation_p, saturation_t, SatState};

use crate::MediaError;

/// Direct (slow, exact) property evaluation from the equation of state.
/// Every method solves the equation to machine precision; use [`fast`] in
/// an integrator's right-hand side.
#[derive(Clone, Copy, Debug, Default)]
pub struct Eos;

impl Eos {
    /// All properties at temperature `t` (K) and density `rho` (kg/m³).
    pub fn state(&self, t: f64, rho: f64) -> State {
        State::new(t, rho)
    }

    /// Phase equilibrium at temperature `t` (K).
    pub fn saturation_t(&self, t: f64) -> Result<SatState, MediaError> {
        saturation_t(t)
    }

    /// Phase equilibrium at pressure `p` (Pa).
    pub fn saturation_p(&self, p: f64) -> Result<SatState, MediaError> {
        saturation_p(p)
    }

    /// Single-phase state at (T, p): vapour when T is above the saturation
    /// temperature at p (or above the critical temperature), liquid below.
    pub fn state_tp(&self, t: f64, p: f64) -> Result<State, MediaError> {
        if !(t > T_TRIPLE && p > 0.0 && t.is_finite() && p.is_finite()) {
            return Err(MediaError::OutOfRange(format!("state_tp(T={t}, p={p})")));
        }
        if t >= T_CRIT - 0.05 || p >= saturation::p_sat_ancillary(T_CRIT - 0.05) {
            return eos::density_tp(t, p, p / (R * t));
        }
        // The ancillary p_sat is good to 0.01 %: only a state close to the
        // saturation line needs the exact phase equilibrium to pick its side.
        let pa = saturation::p_sat_ancillary(t);
        let liquid = if (p / pa - 1.0).abs() > 0.01 {
            p > pa
        } else {
            p >= saturation_t(t)?.p
        };
        if liquid {
            // Newton from above the root descends monotonically on the
            // convex liquid isotherm.
            let sat = saturation_t(t).ok();
            let rho0 = sat.map_or(1.02 * saturation::rho_liq_ancillary(t), |s| s.liq.rho * 1.0001);
            eos::density_tp(t, p, rho0)
        } else {
            // Ideal gas underestimates the density, so Newton climbs
            // monotonically towards the root on the vapour branch.
            eos::density_tp(t, p, p / (R * t))
        }
    }

    /// Vapour state at pressure `p` and entropy `s` (superheated or
    /// supercritical). Wet or liquid states are an error.
    pub fn state_ps(&self, p: f64, s: f64) -> Result<State, MediaError> {
        self.vapour_solve(p, s, |st| st.s, |st| st.cp / st.t)
    }

    /// Vapour state at pressure `p` and enthalpy `h`.
    pub fn state_ph(&self, p: f64, h: f64) -> Result<State, MediaError> {
        self.vapour_solve(p, h, |st| st.h, |st| st.cp)
    }

    /// Enthalpy at (p, s): superheated vapour, or the two-phase mixture
    /// (h = h_liq + T_sat (s − s_liq)) inside the dome.
    pub fn h_ps(&self, p: f64, s: f64) -> Result<f64, MediaError> {
        if p < saturation::p_sat_ancillary(T_CRIT - 0.05) {
            let sat = saturation_p(p)?;
            if s < sat.vap.s {
                if s < sat.liq.s {
                    return Err(MediaError::OutOfRange(format!("h_ps(p={p}, s={s}): liquid")));
                }
                return Ok(sat.liq.h + sat.t * (s - sat.liq.s));
            }
        }
        Ok(self.state_ps(p, s)?.h)
    }

    /// Temperature at (p, h): superheated vapour, or T_sat(p) in the dome.
    pub fn t_ph(&self, p: f64, h: f64) -> Result<f64, MediaError> {
        if p < saturation::p_sat_ancillary(T_CRIT - 0.05) {
            let sat = saturation_p(p)?;
            if h < sat.vap.h {
                if h < sat.liq.h {
                    return Err(MediaError::OutOfRange(format!("t_ph(p={p}, h={h}): liquid")));
                }
                return Ok(sat.t);
            }
        }
        Ok(self.state_ph(p, h)?.t)
    }

    // Newton on T at fixed p for y(T, p) = target, with (∂y/∂T)_p = dy;
    // every density comes from a monotone vapour-branch solve.
    fn vapour_solve(
        &self,
        p: f64,
        target: f64,
        y: impl Fn(&State) -> f64,
        dy: impl Fn(&State) -> f64,
    ) -> Result<State, MediaError> {
        if !(p > 0.0 && p.is_finite() && target.is_finite()) {
            return Err(MediaError::OutOfRange(format!("vapour state at p={p}")));
        }
        let mut t_lo = 0.0;
        let mut t = if p < saturation::p_sat_ancillary(T_CRIT - 0.05) {
            let sat = saturation_p(p)?;
            if target < y(&sat.vap) {
                return Err(MediaError::OutOfRange(format!(
                    "p={p} Pa, value {target} is not superheated vapour"
                )));
            }
            t_lo = sat.t;
            sat.t + (target - y(&sat.vap)) / dy(&sat.vap).max(1e-300) * 0.5 + 1e-3
        } else {
            T_CRIT + 20.0
        };
        for _ in 0..100 {
            let st = eos::density_tp(t, p, p / (R * t))?;
            let step = (y(&st) - target) / dy(&st);
            let tn = (t - step).max(0.5 * (t + t_lo));
            if (tn - t).abs() < 1e-12 * t {
                return Ok(st);
            }
            t = tn;
        }
        Err(MediaError::NoConvergence(format!(
            "vapour state at p={p}, value {target}"
        )))
    }
}
