//! Vapour–liquid equilibrium from the equation of state: equal pressure and
//! equal Gibbs energy of the two phases (the Maxwell criterion), solved by
//! Newton's method in (ρ_liq, ρ_vap) from ancillary-equation guesses.

use super::eos::{State, P_CRIT, RHO_CRIT, T_CRIT, T_TRIPLE};
use crate::MediaError;

// Ancillary equations used only as starting guesses; coefficients from
// CoolProp 8.0.0's R134a fluid file (`ANCILLARIES.pS`, `rhoL`, `rhoV`).
const PS_N: [f64; 6] = [
    0.4331478287291047,
    -9.090302559074352,
    2.1476074125217703,
    -1.557687007603464,
    -3.5020328972698604,
    14.958442337201044,
];
const PS_T: [f64; 6] = [0.845, 0.99, 1.14, 2.651, 4.507, 17.235];
const RL_N: [f64; 6] = [
    18.772731940930015,
    -51.49939472178225,
    40.793536440596085,
    -1481.6500471538966,
    1600.534434298925,
    -67338.52423732559,
];
const RL_T: [f64; 6] = [0.673, 0.994, 1.257, 5.783, 5.943, 19.94];
const RV_N: [f64; 6] = [
    -5.147386240766544,
    5.34618043286371,
    -7.611015272838434,
    -28.85436432788653,
    -9.079306067130748,
    64.0,
];
const RV_T: [f64; 6] = [0.476, 0.966, 1.321, 8.491, 13.463, 13.463];

fn sum(n: &[f64; 6], t: &[f64; 6], theta: f64) -> f64 {
    n.iter().zip(t).map(|(n, t)| n * theta.powf(*t)).sum()
}

/// Ancillary saturation pressure (starting guess only), Pa.
pub fn p_sat_ancillary(t: f64) -> f64 {
    let th = 1.0 - t / T_CRIT;
    P_CRIT * (T_CRIT / t * sum(&PS_N, &PS_T, th)).exp()
}

/// Ancillary saturated-liquid density (starting guess only), kg/m³.
pub fn rho_liq_ancillary(t: f64) -> f64 {
    let th = 1.0 - t / T_CRIT;
    RHO_CRIT * (1.0 + sum(&RL_N, &RL_T, th))
}

/// Ancillary saturated-vapour density (starting guess only), kg/m³.
pub fn rho_vap_ancillary(t: f64) -> f64 {
    let th = 1.0 - t / T_CRIT;
    RHO_CRIT * (T_CRIT / t * sum(&RV_N, &RV_T, th)).exp()
}

/// Both phases at equilibrium.
#[derive(Clone, Copy, Debug)]
pub struct SatState {
    pub t: f64,
    pub p: f64,
    pub liq: State,
    pub vap: State,
}

impl SatState {
    /// dp_sat/dT by Clausius–Clapeyron, Pa/K.
    pub fn dp_dt(&self) -> f64 {
        (self.vap.s - self.liq.s) / (1.0 / self.vap.rho - 1.0 / self.liq.rho)
    }

    /// Derivative of a liquid property along the saturation line, given
    /// its partials (∂y/∂T)_ρ and (∂y/∂ρ)_T.
    pub fn along_liq(&self, y_t: f64, y_rho: f64) -> f64 {
        y_t + y_rho * self.drho_liq_dt()
    }

    /// Same for the vapour.
    pub fn along_vap(&self, y_t: f64, y_rho: f64) -> f64 {
        y_t + y_rho * self.drho_vap_dt()
    }

    /// dρ_liq/dT along the saturation line.
    pub fn drho_liq_dt(&self) -> f64 {
        (self.dp_dt() - self.liq.dp_dt) / self.liq.dp_drho
    }

    /// dρ_vap/dT along the saturation line.
    pub fn drho_vap_dt(&self) -> f64 {
        (self.dp_dt() - self.vap.dp_dt) / self.vap.dp_drho
    }

    /// dh_liq/dT along the saturation line.
    pub fn dh_liq_dt(&self) -> f64 {
        self.along_liq(self.liq.dh_dt, self.liq.dh_drho)
    }

    pub fn dh_vap_dt(&self) -> f64 {
        self.along_vap(self.vap.dh_dt, self.vap.dh_drho)
    }

    pub fn ds_liq_dt(&self) -> f64 {
        self.along_liq(self.liq.ds_dt, self.liq.ds_drho)
    }

    pub fn ds_vap_dt(&self) -> f64 {
        self.along_vap(self.vap.ds_dt, self.vap.ds_drho)
    }
}

/// Saturation state at temperature `t` (K), between the triple point and
/// 0.05 K below the critical point.
pub fn saturation_t(t: f64) -> Result<SatState, MediaError> {
    if !(T_TRIPLE..=T_CRIT - 0.05).contains(&t) {
        return Err(MediaError::OutOfRange(format!(
            "saturation temperature {t} K outside {T_TRIPLE}..{} K",
            T_CRIT - 0.05
        )));
    }
    saturation_from(t, rho_liq_ancillary(t), rho_vap_ancillary(t))
}

/// Saturation state at `t` starting from the densities `rl`, `rv`.
pub fn saturation_from(t: f64, mut rl: f64, mut rv: f64) -> Result<SatState, MediaError> {
    for _ in 0..100 {
        let l = State::new(t, rl);
        let v = State::new(t, rv);
        let f1 = l.p - v.p;
        let f2 = l.g - v.g;
        // dg = dp/ρ at constant temperature.
        let (a, b) = (l.dp_drho, -v.dp_drho);
        let (c, d) = (l.dp_drho / rl, -v.dp_drho / rv);
        let det = a * d - b * c;
        if det == 0.0 || !det.is_finite() {
            break;
        }
        let mut dl = (f1 * d - f2 * b) / det;
        let mut dv = (a * f2 - c * f1) / det;
        let scale = 1.0f64
            .min(0.2 * rl / dl.abs().max(1e-300))
            .min(0.5 * rv / dv.abs().max(1e-300));
        dl *= scale;
        dv *= scale;
        rl -= dl;
        rv -= dv;
        if dl.abs() < 1e-13 * rl && dv.abs() < 1e-13 * rv {
            let liq = State::new(t, rl);
            let vap = State::new(t, rv);
            if (rl - rv).abs() < 1e-6 * rl {
                break;
            }
            return Ok(SatState {
                t,
                p: 0.5 * (liq.p + vap.p),
                liq,
                vap,
            });
        }
    }
    Err(MediaError::NoConvergence(format!("saturation at T={t} K")))
}

/// Saturation state at pressure `p` (Pa): Newton on T with the
/// Clausius–Clapeyron slope, each step warm-started from the last densities.
pub fn saturation_p(p: f64) -> Result<SatState, MediaError> {
    let p_lo = p_sat_ancillary(T_TRIPLE);
    let p_hi = p_sat_ancillary(T_CRIT - 0.05);
    if !(p >= p_lo && p <= p_hi) {
        return Err(MediaError::OutOfRange(format!(
            "saturation pressure {p} Pa outside {p_lo:.1}..{p_hi:.1} Pa"
        )));
    }
    // Start from the ancillary equation inverted by a few secant-free steps
    // in ln p versus 1/T.
    let mut t = 300.0f64;
    for _ in 0..50 {
        let pa = p_sat_ancillary(t);
        let h = 1e-3;
        let dlnp = ((p_sat_ancillary(t + h)).ln() - (p_sat_ancillary(t - h)).ln()) / (2.0 * h);
        let step = (pa.ln() - p.ln()) / dlnp;
        t = (t - step).clamp(T_TRIPLE, T_CRIT - 0.05);
        if step.abs() < 1e-9 {
            break;
        }
    }
    let mut sat = saturation_t(t)?;
    for _ in 0..50 {
        let step = (sat.p - p) / sat.dp_dt();
        let tn = (sat.t - step).clamp(T_TRIPLE, T_CRIT - 0.05);
        sat = saturation_from(tn, sat.liq.rho, sat.vap.rho)?;
        if step.abs() < 1e-11 * tn {
            return Ok(sat);
        }
    }
    Err(MediaError::NoConvergence(format!("saturation at p={p} Pa")))
}
