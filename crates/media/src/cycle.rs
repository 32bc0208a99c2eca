//! Quasi-steady vapour-compression heating cycle with R134a, on the fast
//! interpolants so that it can sit in an integrator's right-hand side.
//!
//! States: 1 evaporator outlet (T_e + ΔT_sh at p_sat(T_e)), 2 compressor
//! outlet (h2 = h1 + (h2s − h1)/η_is, h2s at p_sat(T_c) and s1), 3 condenser
//! outlet (T_c − ΔT_sc at p_sat(T_c)), 4 after the expansion valve (h4 = h3).
//! Pressure drops are neglected. The heating COP is (h2 − h3)/(h2 − h1):
//! this definition reproduces the MODELLING.md values (3.98 at −10/40 °C,
//! ..., computed with CoolProp) to their last digit.

use crate::dual::Dual;
use crate::r134a::fast;
use crate::MediaError;

/// Operating point of the cycle. Temperatures in K, differences in K.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleInput {
    pub t_evap: f64,
    pub t_cond: f64,
    pub superheat: f64,
    pub subcooling: f64,
    /// Isentropic efficiency of the compressor, 0 < η ≤ 1.
    pub eta_is: f64,
}

/// Cycle state points and figures of merit (SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleResult {
    pub p_evap: f64,
    pub p_cond: f64,
    /// Specific enthalpies of the four points, J/kg (h4 = h3).
    pub h: [f64; 4],
    /// Isentropic compressor-outlet enthalpy, J/kg.
    pub h2s: f64,
    /// Compressor-outlet temperature, K.
    pub t2: f64,
    /// Heating COP (h2 − h3)/(h2 − h1).
    pub cop_heating: f64,
    /// Cooling COP (h1 − h4)/(h2 − h1) = COP_heating − 1.
    pub cop_cooling: f64,
}

impl CycleResult {
    /// Refrigerant mass flow (kg/s) for a compressor power (W).
    pub fn mass_flow(&self, compressor_power: f64) -> f64 {
        compressor_power / (self.h[1] - self.h[0])
    }

    /// Condenser heat flow (W) for a compressor power (W).
    pub fn heating_power(&self, compressor_power: f64) -> f64 {
        compressor_power * self.cop_heating
    }
}

/// Lowest and highest saturation temperatures the cycle accepts, K.
pub const T_MIN: f64 = fast::T_MIN;
pub const T_MAX: f64 = fast::T_MAX_SUPERHEAT;

/// Evaluates the cycle. Errors for an operating point outside the tables
/// or one that is not a heat pump (T_e ≥ T_c, η outside (0, 1], negative
/// superheat or subcooling).
pub fn quasi_steady(inp: &CycleInput) -> Result<CycleResult, MediaError> {
    let ok = inp.t_evap >= T_MIN
        && inp.t_cond <= T_MAX
        && inp.t_evap < inp.t_cond
        && inp.eta_is > 0.0
        && inp.eta_is <= 1.0
        && inp.superheat >= 0.0
        && inp.subcooling >= 0.0
        && inp.t_cond - inp.subcooling >= T_MIN
        && inp.superheat <= fast::DT_MAX;
    if !ok {
        return Err(MediaError::OutOfRange(format!("cycle operating point {inp:?}")));
    }
    let c = |v| Dual::<1>::constant(v);
    let pts = points(
        c(inp.t_evap),
        c(inp.t_cond),
        c(inp.superheat),
        c(inp.subcooling),
        c(inp.eta_is),
    );
    let (t2, _, _) = fast::t_ph(pts.p_cond.v, pts.h2.v);
    let cop = pts.cop().v;
    Ok(CycleResult {
        p_evap: pts.p_evap.v,
        p_cond: pts.p_cond.v,
        h: [pts.h1.v, pts.h2.v, pts.h3.v, pts.h3.v],
        h2s: pts.h2s.v,
        t2,
        cop_heating: cop,
        cop_cooling: cop - 1.0,
    })
}

/// The cycle's points as dual numbers over whatever independent variables
/// the caller seeded.
pub(crate) struct Points<const N: usize> {
    pub p_evap: Dual<N>,
    pub p_cond: Dual<N>,
    pub h1: Dual<N>,
    pub h2s: Dual<N>,
    pub h2: Dual<N>,
    pub h3: Dual<N>,
}

impl<const N: usize> Points<N> {
    pub fn cop(&self) -> Dual<N> {
        (self.h2 - self.h3) / (self.h2 - self.h1)
    }
}

/// Evaporator-outlet enthalpy and entropy.
pub(crate) fn evap_out<const N: usize>(t_evap: Dual<N>, sh: Dual<N>) -> (Dual<N>, Dual<N>, Dual<N>) {
    let (pe, pe_t) = fast::p_sat(t_evap.v);
    let p_evap = t_evap.chain(pe, pe_t);
    let t1 = t_evap + sh;
    // Without partials (`N == 0`, a value-only call) the tables' values alone.
    let ((h, h_t, h_p), (s, s_t, s_p)) = if N == 0 {
        let (h, s) = fast::hs_tp_value(t1.v, p_evap.v);
        ((h, 0.0, 0.0), (s, 0.0, 0.0))
    } else {
        fast::hs_tp(t1.v, p_evap.v)
    };
    (
        p_evap,
        Dual::chain2(t1, p_evap, h, h_t, h_p),
        Dual::chain2(t1, p_evap, s, s_t, s_p),
    )
}

/// Condenser-outlet (subcooled liquid) enthalpy and the condensing pressure.
pub(crate) fn cond_out<const N: usize>(t_cond: Dual<N>, sc: Dual<N>) -> (Dual<N>, Dual<N>) {
    let (pc, pc_t) = fast::p_sat(t_cond.v);
    let p_cond = t_cond.chain(pc, pc_t);
    let t3 = t_cond - sc;
    let (h3, h3_t, h3_p) = if N == 0 {
        (fast::h_subcooled_value(t3.v, p_cond.v), 0.0, 0.0)
    } else {
        fast::h_subcooled(t3.v, p_cond.v)
    };
    (p_cond, Dual::chain2(t3, p_cond, h3, h3_t, h3_p))
}

/// Compressor-outlet enthalpy (and the isentropic one).
pub(crate) fn compressor_out<const N: usize>(
    h1: Dual<N>,
    s1: Dual<N>,
    p_cond: Dual<N>,
    eta: Dual<N>,
) -> (Dual<N>, Dual<N>) {
    let (h, h_p, h_s) = if N == 0 {
        (fast::h_ps_value(p_cond.v, s1.v), 0.0, 0.0)
    } else {
        fast::h_ps(p_cond.v, s1.v)
    };
    let h2s = Dual::chain2(p_cond, s1, h, h_p, h_s);
    (h2s, h1 + (h2s - h1) / eta)
}

pub(crate) fn points<const N: usize>(
    t_evap: Dual<N>,
    t_cond: Dual<N>,
    sh: Dual<N>,
    sc: Dual<N>,
    eta: Dual<N>,
) -> Points<N> {
    let (p_evap, h1, s1) = evap_out(t_evap, sh);
    let (p_cond, h3) = cond_out(t_cond, sc);
    let (h2s, h2) = compressor_out(h1, s1, p_cond, eta);
    Points {
        p_evap,
        p_cond,
        h1,
        h2s,
        h2,
        h3,
    }
}
