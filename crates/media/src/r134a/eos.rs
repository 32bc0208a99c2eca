//! The fundamental Helmholtz equation of state of Tillner-Roth & Baehr
//! (1994) for R134a, with the constants and coefficients exactly as CoolProp
//! 8.0.0 ships them (`CoolProp.CoolProp.get_fluid_param_string('R134a',
//! 'JSON')`, keys `EOS[0].alpha0`, `EOS[0].alphar`, `STATES`). The ideal-gas
//! constants `a1`, `a2` there fix the IIR reference state (h = 200 kJ/kg,
//! s = 1 kJ/(kg·K) for saturated liquid at 0 °C).

use crate::MediaError;

/// Molar gas constant used by the equation, J/(mol·K).
pub const R_MOLAR: f64 = 8.314471;
/// Molar mass, kg/mol.
pub const MOLAR_MASS: f64 = 0.102032;
/// Specific gas constant, J/(kg·K).
pub const R: f64 = R_MOLAR / MOLAR_MASS;
/// Reducing temperature of the equation, K.
pub const T_RED: f64 = 374.18;
/// Reducing density of the equation, kg/m³ (4978.830171 mol/m³).
pub const RHO_RED: f64 = 4978.830171 * MOLAR_MASS;
/// Critical temperature, K.
pub const T_CRIT: f64 = 374.21;
/// Critical density, kg/m³ (5017.053 mol/m³).
pub const RHO_CRIT: f64 = 5017.053 * MOLAR_MASS;
/// Critical pressure, Pa.
pub const P_CRIT: f64 = 4_059_280.0;
/// Triple-point temperature, K.
pub const T_TRIPLE: f64 = 169.85;

// Ideal-gas part: ln δ + A1 + A2 τ + A_LOG ln τ + Σ N0_i τ^T0_i.
const A1: f64 = -1.019535;
const A2: f64 = 9.047135;
const A_LOG: f64 = -1.629789;
const N0: [f64; 2] = [-9.723916, -3.92717];
const T0: [f64; 2] = [-0.5, -0.75];

// Residual part: Σ n_i δ^d_i τ^t_i exp(-δ^l_i) (no exponential where l = 0).
// Every exponent t_i is a multiple of 1/2, stored here as 2 t_i so that
// τ^t_i is an integer power of √τ.
const N: [f64; 21] = [
    0.05586817,
    0.498223,
    0.02458698,
    0.0008570145,
    0.0004788584,
    -1.800808,
    0.2671641,
    -0.04781652,
    0.01423987,
    0.3324062,
    -0.007485907,
    0.0001017263,
    -0.5184567,
    -0.08692288,
    0.2057144,
    -0.005000457,
    0.0004603262,
    -0.003497836,
    0.006995038,
    -0.01452184,
    -0.0001285458,
];
const D: [i32; 21] = [2, 1, 3, 6, 6, 1, 1, 2, 5, 2, 2, 4, 1, 4, 1, 2, 4, 1, 5, 3, 10];
const T2: [i32; 21] = [
    -1, 0, 0, 0, 3, 3, 4, 4, 2, 6, 10, 2, 10, 10, 12, 20, 20, 20, 36, 44, 100,
];
const L: [i32; 21] = [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 2, 2, 2, 3, 3, 3, 4];

/// The reduced Helmholtz energy and its derivatives at one (τ, δ).
#[derive(Clone, Copy, Debug, Default)]
pub struct Alpha {
    /// Ideal part α⁰ and τ-derivatives α⁰_τ, α⁰_ττ.
    pub a0: f64,
    pub a0_t: f64,
    pub a0_tt: f64,
    /// Residual part αʳ and its derivatives.
    pub ar: f64,
    pub ar_d: f64,
    pub ar_dd: f64,
    pub ar_t: f64,
    pub ar_tt: f64,
    pub ar_dt: f64,
}

/// Evaluates the reduced Helmholtz energy at τ = T_red/T, δ = ρ/ρ_red.
pub fn alpha(tau: f64, delta: f64) -> Alpha {
    let sq = tau.sqrt();
    let mut e = [1.0f64; 5];
    let mut dl = [1.0f64; 5];
    for l in 1..5 {
        dl[l] = dl[l - 1] * delta;
        e[l] = (-dl[l]).exp();
    }
    let (mut ar, mut ar_d, mut ar_dd, mut ar_t, mut ar_tt, mut ar_dt) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..21 {
        let d = D[i] as f64;
        let t = T2[i] as f64 * 0.5;
        let l = L[i] as usize;
        let base = N[i] * delta.powi(D[i]) * sq.powi(T2[i]);
        let (f, ld) = if l == 0 {
            (base, 0.0)
        } else {
            (base * e[l], l as f64 * dl[l])
        };
        // δ-derivative factors of δ^d exp(-δ^l): δ f_δ = f (d - l δ^l).
        let k = d - ld;
        ar += f;
        ar_d += f * k;
        ar_dd += f * (k * (k - 1.0) - l as f64 * ld);
        ar_t += f * t;
        ar_tt += f * t * (t - 1.0);
        ar_dt += f * t * k;
    }
    let lt = tau.ln();
    let mut a0 = delta.ln() + A1 + A2 * tau + A_LOG * lt;
    let mut a0_t = A2 + A_LOG / tau;
    let mut a0_tt = -A_LOG / (tau * tau);
    for i in 0..2 {
        let p = (T0[i] * lt).exp();
        a0 += N0[i] * p;
        a0_t += N0[i] * T0[i] * p / tau;
        a0_tt += N0[i] * T0[i] * (T0[i] - 1.0) * p / (tau * tau);
    }
    Alpha {
        a0,
        a0_t,
        a0_tt,
        ar,
        ar_d: ar_d / delta,
        ar_dd: ar_dd / (delta * delta),
        ar_t: ar_t / tau,
        ar_tt: ar_tt / (tau * tau),
        ar_dt: ar_dt / (delta * tau),
    }
}

/// Thermodynamic state at (T, ρ) with the derivatives the solvers and the
/// interpolant construction need. SI units, specific (per kg).
#[derive(Clone, Copy, Debug)]
pub struct State {
    pub t: f64,
    pub rho: f64,
    pub p: f64,
    pub h: f64,
    pub s: f64,
    /// Specific Gibbs energy.
    pub g: f64,
    pub cv: f64,
    pub cp: f64,
    /// (∂p/∂ρ)_T.
    pub dp_drho: f64,
    /// (∂p/∂T)_ρ.
    pub dp_dt: f64,
    /// (∂h/∂T)_ρ.
    pub dh_dt: f64,
    /// (∂h/∂ρ)_T.
    pub dh_drho: f64,
    /// (∂s/∂T)_ρ.
    pub ds_dt: f64,
    /// (∂s/∂ρ)_T.
    pub ds_drho: f64,
}

impl State {
    /// Evaluates every property at temperature `t` (K) and density `rho` (kg/m³).
    pub fn new(t: f64, rho: f64) -> State {
        let tau = T_RED / t;
        let delta = rho / RHO_RED;
        let a = alpha(tau, delta);
        let rt = R * t;
        let dad = delta * a.ar_d;
        let d2 = delta * delta * a.ar_dd;
        let dt = delta * tau * a.ar_dt;
        let tt = tau * tau * (a.a0_tt + a.ar_tt);
        let p = rho * rt * (1.0 + dad);
        let h = rt * (1.0 + tau * (a.a0_t + a.ar_t) + dad);
        let s = R * (tau * (a.a0_t + a.ar_t) - a.a0 - a.ar);
        let g = rt * (1.0 + a.a0 + a.ar + dad);
        let cv = -R * tt;
        let dp_drho = rt * (1.0 + 2.0 * dad + d2);
        let dp_dt = rho * R * (1.0 + dad - dt);
        let cp = cv + R * (1.0 + dad - dt).powi(2) / (1.0 + 2.0 * dad + d2);
        State {
            t,
            rho,
            p,
            h,
            s,
            g,
            cv,
            cp,
            dp_drho,
            dp_dt,
            dh_dt: cv + R * (1.0 + dad - dt),
            dh_drho: rt / rho * (dt + dad + d2),
            ds_dt: cv / t,
            ds_drho: -dp_dt / (rho * rho),
        }
    }

    /// (∂h/∂p)_T = v − T (∂v/∂T)_p.
    pub fn dh_dp_t(&self) -> f64 {
        self.dh_drho / self.dp_drho
    }

    /// (∂v/∂T)_p.
    pub fn dv_dt_p(&self) -> f64 {
        self.dp_dt / (self.dp_drho * self.rho * self.rho)
    }

    /// (∂s/∂p)_T = −(∂v/∂T)_p.
    pub fn ds_dp_t(&self) -> f64 {
        -self.dv_dt_p()
    }

    /// (∂T/∂p)_s = T (∂v/∂T)_p / c_p.
    pub fn dt_dp_s(&self) -> f64 {
        self.t * self.dv_dt_p() / self.cp
    }
}

/// Which density root a single-phase solve is after.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Liquid,
    Vapour,
}

/// Solves p(T, ρ) = p by Newton's method from `rho0` (monotone from the
/// ideal-gas side on a vapour isotherm, from the saturated-liquid side on a
/// liquid isotherm).
pub fn density_tp(t: f64, p: f64, rho0: f64) -> Result<State, MediaError> {
    if !(t > 0.0 && p > 0.0 && rho0 > 0.0) {
        return Err(MediaError::OutOfRange(format!("density_tp(T={t}, p={p})")));
    }
    let mut rho = rho0;
    for _ in 0..100 {
        let st = State::new(t, rho);
        let f = st.p - p;
        if st.dp_drho <= 0.0 {
            return Err(MediaError::NoConvergence(format!(
                "density_tp(T={t}, p={p}): unstable at ρ={rho}"
            )));
        }
        let mut step = f / st.dp_drho;
        // A step may not more than halve or double the density.
        step = step.clamp(-rho, 0.5 * rho);
        rho -= step;
        if step.abs() <= 1e-13 * rho {
            return Ok(State::new(t, rho));
        }
    }
    Err(MediaError::NoConvergence(format!("density_tp(T={t}, p={p})")))
}

/// Solves two equations in (T, ρ) by Newton's method: p(T, ρ) = p and
/// y(T, ρ) = y, where `y` picks h or s together with its partials.
pub(crate) fn solve_p_y(
    p: f64,
    y: f64,
    mut t: f64,
    mut rho: f64,
    pick: impl Fn(&State) -> (f64, f64, f64),
) -> Result<State, MediaError> {
    for _ in 0..60 {
        let st = State::new(t, rho);
        let (yv, y_t, y_rho) = pick(&st);
        let f1 = st.p - p;
        let f2 = yv - y;
        let det = st.dp_dt * y_rho - st.dp_drho * y_t;
        if det == 0.0 || !det.is_finite() {
            break;
        }
        let mut dt = (f1 * y_rho - f2 * st.dp_drho) / det;
        let mut drho = (f2 * st.dp_dt - f1 * y_t) / det;
        // Damp steps that would leave the physical region.
        let scale = (1.0f64)
            .min(0.2 * t / dt.abs().max(1e-300))
            .min(0.5 * rho / drho.abs().max(1e-300));
        dt *= scale;
        drho *= scale;
        t -= dt;
        rho -= drho;
        if dt.abs() < 1e-12 * t && drho.abs() < 1e-12 * rho {
            return Ok(State::new(t, rho));
        }
    }
    Err(MediaError::NoConvergence(format!("solve(p={p}, y={y})")))
}
