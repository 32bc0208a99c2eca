//! Fast R134a properties: C¹ piecewise-cubic interpolants of the equation
//! of state, built once per process at first use (about 0.2 s in a release
//! build; call [`tables`] at start-up to take that cost early) and then
//! evaluated in tens (saturation) to about a hundred (two-dimensional)
//! nanoseconds, with analytic derivatives of the interpolant itself.
//!
//! Tables:
//! - saturation properties against T on −50..100 °C (0.25 K steps);
//! - saturation properties against ln p over the same range;
//! - superheated vapour on −50..90 °C saturation temperature, in
//!   coordinates measured from the saturated-vapour line so that every grid
//!   point is single-phase: h(ln p, s − s_vap(p)), T(ln p, h − h_vap(p)),
//!   and h, s (ln p, T − T_sat(p)); compressed liquid h(ln p, T_sat(p) − T).
//!
//! Every function returns the value and its partial derivatives. Outside a
//! table the interpolant continues linearly (C¹); below the saturated-vapour
//! line that continuation is exact for h(p, s) (the two-phase h is linear in
//! s with slope T_sat) and only a smooth extension for the others.

use super::eos::{self, State, R};
use super::saturation::{rho_vap_ancillary, saturation_from, saturation_t, SatState};
use crate::interp::{Grid, Hermite1, Hermite2};
use std::sync::OnceLock;

/// Lower end of every table (saturation temperature), K.
pub const T_MIN: f64 = 223.15;
/// Upper end of the saturation tables, K.
pub const T_MAX_SAT: f64 = 373.15;
/// Upper saturation temperature of the superheated-vapour tables, K.
pub const T_MAX_SUPERHEAT: f64 = 363.15;
/// Spans of the superheated tables above the saturated-vapour line: in
/// entropy (J/(kg·K)), enthalpy (J/kg) and temperature (K). They reach at
/// least 160 °C over the whole pressure range.
pub const DS_MAX: f64 = 600.0;
pub const DH_MAX: f64 = 200e3;
pub const DT_MAX: f64 = 220.0;
/// Subcooling span of the compressed-liquid table, K.
pub const DT_SUB_MAX: f64 = 40.0;

const N_SAT: usize = 601;
const N_U: usize = 141;
const N_Y: usize = 61;
const N_TP: usize = 89;

/// Saturation properties against temperature.
pub struct SatT {
    pub p: Hermite1,
    pub h_liq: Hermite1,
    pub h_vap: Hermite1,
    pub s_liq: Hermite1,
    pub s_vap: Hermite1,
    pub rho_liq: Hermite1,
    pub rho_vap: Hermite1,
}

/// Saturation properties against u = ln p.
pub struct SatP {
    pub t: Hermite1,
    pub h_vap: Hermite1,
    pub s_vap: Hermite1,
}

/// All interpolation tables.
pub struct Tables {
    pub sat_t: SatT,
    pub sat_p: SatP,
    /// h(u, s − s_vap(u)).
    pub h_ps: Hermite2,
    /// T(u, h − h_vap(u)).
    pub t_ph: Hermite2,
    /// h(u, T − T_sat(u)).
    pub h_tp: Hermite2,
    /// s(u, T − T_sat(u)).
    pub s_tp: Hermite2,
    /// Compressed-liquid h(u, T_sat(u) − T).
    pub h_liq_tp: Hermite2,
}

static TABLES: OnceLock<Tables> = OnceLock::new();

/// The tables, built on first call. Panics only if the equation of state
/// fails inside its own validated range, which the tests exclude.
pub fn tables() -> &'static Tables {
    TABLES.get_or_init(build)
}

fn sat_exact(t: f64) -> SatState {
    saturation_t(t).expect("saturation inside the table range")
}

fn build_sat_t() -> SatT {
    let g = Grid::new(T_MIN, T_MAX_SAT, N_SAT);
    let sats: Vec<SatState> = (0..g.n()).map(|i| sat_exact(g.x(i))).collect();
    let mk = |f: &dyn Fn(&SatState) -> [f64; 2]| Hermite1 {
        grid: g.clone(),
        nodes: sats.iter().map(f).collect(),
    };
    SatT {
        p: mk(&|s| [s.p, s.dp_dt()]),
        h_liq: mk(&|s| [s.liq.h, s.dh_liq_dt()]),
        h_vap: mk(&|s| [s.vap.h, s.dh_vap_dt()]),
        s_liq: mk(&|s| [s.liq.s, s.ds_liq_dt()]),
        s_vap: mk(&|s| [s.vap.s, s.ds_vap_dt()]),
        rho_liq: mk(&|s| [s.liq.rho, s.drho_liq_dt()]),
        rho_vap: mk(&|s| [s.vap.rho, s.drho_vap_dt()]),
    }
}

fn build_sat_p(sat_t: &SatT) -> SatP {
    let u0 = sat_t.p.eval(T_MIN).0.ln();
    let u1 = sat_t.p.eval(T_MAX_SAT).0.ln();
    let g = Grid::new(u0, u1, 801);
    let mut sats = Vec::with_capacity(g.n());
    let mut prev: Option<SatState> = None;
    for i in 0..g.n() {
        let p = g.x(i).exp();
        let s = match prev {
            Some(s) => warm_saturation_p(p, &s),
            None => super::saturation::saturation_p(p).expect("saturation inside the table range"),
        };
        sats.push(s);
        prev = Some(s);
    }
    // d/du = p d/dp = p (d/dT) / (dp/dT).
    let mk = |f: &dyn Fn(&SatState) -> [f64; 2]| Hermite1 {
        grid: g.clone(),
        nodes: sats
            .iter()
            .map(|s| {
                let [v, d] = f(s);
                [v, d * s.p / s.dp_dt()]
            })
            .collect(),
    };
    SatP {
        t: mk(&|s| [s.t, 1.0]),
        h_vap: mk(&|s| [s.vap.h, s.dh_vap_dt()]),
        s_vap: mk(&|s| [s.vap.s, s.ds_vap_dt()]),
    }
}

// Newton on T from a neighbouring saturation state.
fn warm_saturation_p(p: f64, from: &SatState) -> SatState {
    let mut sat = *from;
    for _ in 0..50 {
        let step = (sat.p - p) / sat.dp_dt();
        sat = saturation_from(sat.t - step, sat.liq.rho, sat.vap.rho).expect("saturation inside the table range");
        if step.abs() < 1e-11 * sat.t {
            break;
        }
    }
    sat
}

// Vapour state at (p, y = h or s), 2-D Newton from `guess`, falling back to
// the robust nested solve.
fn vapour_py(p: f64, y: f64, guess: &State, is_h: bool) -> State {
    let pick = |st: &State| {
        if is_h {
            (st.h, st.dh_dt, st.dh_drho)
        } else {
            (st.s, st.ds_dt, st.ds_drho)
        }
    };
    eos::solve_p_y(p, y, guess.t, guess.rho, pick)
        .or_else(|_| {
            if is_h {
                super::Eos.state_ph(p, y)
            } else {
                super::Eos.state_ps(p, y)
            }
        })
        .expect("superheated state inside the table range")
}

const DU: f64 = 1e-4;

fn build() -> Tables {
    let sat_t = build_sat_t();
    let sat_p = build_sat_p(&sat_t);
    let u0 = sat_t.p.eval(T_MIN).0.ln();
    let u1 = sat_t.p.eval(T_MAX_SUPERHEAT).0.ln();
    let gu = Grid::new(u0, u1, N_U);

    // Saturated vapour at u from the interpolants, as a Newton start.
    let sat_vap_guess = |u: f64| {
        let t = sat_p.t.eval(u).0;
        State::new(t, rho_vap_ancillary(t))
    };

    // h(u, v) with s = v + s_vap(u); every partial is analytic.
    let h_ps = {
        let gv = Grid::new(0.0, DS_MAX, N_Y);
        let mut guess = sat_vap_guess(u0);
        Hermite2::build(gu.clone(), gv.clone(), |i, j| {
            let u = gu.x(i);
            let (sv, sv_u) = sat_p.s_vap.eval(u);
            if j == 0 {
                guess = sat_vap_guess(u);
            }
            let p = u.exp();
            let st = vapour_py(p, gv.x(j) + sv, &guess, false);
            guess = st;
            let f_v = st.t;
            let f_u = p / st.rho + st.t * sv_u;
            let f_uv = p * st.dt_dp_s() + st.t / st.cp * sv_u;
            [st.h, f_u, f_v, f_uv]
        })
    };

    // Generic builder for tables whose cross derivative is a central
    // difference (in u) of the analytic partial along the second
    // coordinate. Each row starts from `init(u)` and every further solve is
    // warm-started from its neighbour; several tables can share the states.
    type NodeFn<'a> = &'a dyn Fn(f64, &State) -> [f64; 3];
    let build_fd = |gy: Grid,
                    init: &dyn Fn(f64) -> State,
                    state: &dyn Fn(f64, f64, &State) -> State,
                    nodes: &[NodeFn]|
     -> Vec<Hermite2> {
        let mut data = vec![Vec::with_capacity(gu.n() * gy.n()); nodes.len()];
        for i in 0..gu.n() {
            let u = gu.x(i);
            let mut guess = init(u);
            for j in 0..gy.n() {
                let y = gy.x(j);
                let st = state(u, y, &guess);
                guess = st;
                let (sp, sm) = (state(u + DU, y, &st), state(u - DU, y, &st));
                for (k, node) in nodes.iter().enumerate() {
                    let [f, f_u, f_y] = node(u, &st);
                    let cross = (node(u + DU, &sp)[2] - node(u - DU, &sm)[2]) / (2.0 * DU);
                    data[k].push([f, f_u, f_y, cross]);
                }
            }
        }
        data.into_iter()
            .map(|nodes| Hermite2::new(gu.clone(), gy.clone(), nodes))
            .collect()
    };

    let t_ph = build_fd(
        Grid::new(0.0, DH_MAX, N_Y),
        &sat_vap_guess,
        &|u, w, g| vapour_py(u.exp(), w + sat_p.h_vap.eval(u).0, g, true),
        &[&|u, st| {
            let p = u.exp();
            let hv_u = sat_p.h_vap.eval(u).1;
            let dt_dp_h = -st.dh_dp_t() / st.cp;
            [st.t, p * dt_dp_h + hv_u / st.cp, 1.0 / st.cp]
        }],
    )
    .remove(0);
    // Vapour densities: Newton from the neighbouring (denser) state stays on
    // the stable branch of the concave vapour isotherm.
    let tp_state = |u: f64, d: f64, g: &State| {
        let (t, p) = (d + sat_p.t.eval(u).0, u.exp());
        eos::density_tp(t, p, g.rho)
            .or_else(|_| eos::density_tp(t, p, p / (R * t)))
            .expect("superheated state")
    };
    let mut hs = build_fd(
        Grid::new(0.0, DT_MAX, N_TP),
        &sat_vap_guess,
        &tp_state,
        &[
            &|u, st| {
                let ts_u = sat_p.t.eval(u).1;
                [st.h, u.exp() * st.dh_dp_t() + st.cp * ts_u, st.cp]
            },
            &|u, st| {
                let ts_u = sat_p.t.eval(u).1;
                [st.s, u.exp() * st.ds_dp_t() + st.cp / st.t * ts_u, st.cp / st.t]
            },
        ],
    );
    let (s_tp, h_tp) = (hs.pop().unwrap(), hs.pop().unwrap());
    // Liquid densities: Newton on the convex liquid isotherm from a nearby
    // liquid density.
    let sat_liq_guess = |u: f64| {
        let t = sat_p.t.eval(u).0;
        State::new(t, 1.02 * super::saturation::rho_liq_ancillary(t))
    };
    let liq_state = |u: f64, d: f64, g: &State| {
        let (t, p) = (sat_p.t.eval(u).0 - d, u.exp());
        eos::density_tp(t, p, g.rho)
            .or_else(|_| super::Eos.state_tp(t, p))
            .expect("compressed liquid inside the table range")
    };
    let h_liq_tp = build_fd(
        Grid::new(0.0, DT_SUB_MAX, 41),
        &sat_liq_guess,
        &liq_state,
        &[&|u, st| {
            let ts_u = sat_p.t.eval(u).1;
            [st.h, u.exp() * st.dh_dp_t() + st.cp * ts_u, -st.cp]
        }],
    )
    .remove(0);
    Tables {
        sat_t,
        sat_p,
        h_ps,
        t_ph,
        h_tp,
        s_tp,
        h_liq_tp,
    }
}

// ---- Public fast functions: value and partials. --------------------------

/// Saturation pressure (Pa) and dp/dT at temperature `t` (K).
#[inline]
pub fn p_sat(t: f64) -> (f64, f64) {
    tables().sat_t.p.eval(t)
}

/// Saturation temperature (K) and dT/dp at pressure `p` (Pa).
#[inline]
pub fn t_sat(p: f64) -> (f64, f64) {
    let (t, t_u) = tables().sat_p.t.eval(p.ln());
    (t, t_u / p)
}

/// Saturated-liquid enthalpy (J/kg) and its T-derivative.
#[inline]
pub fn h_liq(t: f64) -> (f64, f64) {
    tables().sat_t.h_liq.eval(t)
}

/// Saturated-vapour enthalpy (J/kg) and its T-derivative.
#[inline]
pub fn h_vap(t: f64) -> (f64, f64) {
    tables().sat_t.h_vap.eval(t)
}

/// Saturated-liquid entropy (J/(kg·K)) and its T-derivative.
#[inline]
pub fn s_liq(t: f64) -> (f64, f64) {
    tables().sat_t.s_liq.eval(t)
}

/// Saturated-vapour entropy (J/(kg·K)) and its T-derivative.
#[inline]
pub fn s_vap(t: f64) -> (f64, f64) {
    tables().sat_t.s_vap.eval(t)
}

/// Saturated-liquid density (kg/m³) and its T-derivative.
#[inline]
pub fn rho_liq(t: f64) -> (f64, f64) {
    tables().sat_t.rho_liq.eval(t)
}

/// Saturated-vapour density (kg/m³) and its T-derivative.
#[inline]
pub fn rho_vap(t: f64) -> (f64, f64) {
    tables().sat_t.rho_vap.eval(t)
}

/// Top of the superheated and compressed-liquid tables in u = ln p: the
/// saturation pressure at [`T_MAX_SUPERHEAT`] (32.4 bar). Above it the
/// functions evaluate the equation of state itself, which stays accurate to
/// the critical point and beyond; below it they blend into the tables over
/// [`BLEND_U`] so that they stay C¹.
#[inline]
fn u_top(tb: &Tables) -> f64 {
    tb.h_tp.gx.x_max()
}

/// Width in ln p of the band below [`u_top`] where the tables blend into
/// the equation of state (2 %, about 0.65 bar).
pub const BLEND_U: f64 = 0.02;
/// Subcooling band (K) below the end of the compressed-liquid table where
/// `h_subcooled` blends into the equation of state.
const BLEND_SUB: f64 = 2.0;

/// Smoothstep from 0 at `a` to 1 at `b`, with its derivative.
#[inline]
fn ramp(x: f64, a: f64, b: f64) -> (f64, f64) {
    if x <= a {
        (0.0, 0.0)
    } else if x >= b {
        (1.0, 0.0)
    } else {
        let z = (x - a) / (b - a);
        (z * z * (3.0 - 2.0 * z), 6.0 * z * (1.0 - z) / (b - a))
    }
}

/// `(1 − w)·tab + w·eos` of a value with two partials, where the weight's
/// own partials are `w1`, `w2`.
#[inline]
fn blend(tab: (f64, f64, f64), eos: (f64, f64, f64), w: f64, w1: f64, w2: f64) -> (f64, f64, f64) {
    let d = eos.0 - tab.0;
    (
        tab.0 + w * d,
        tab.1 + w * (eos.1 - tab.1) + d * w1,
        tab.2 + w * (eos.2 - tab.2) + d * w2,
    )
}

/// The weight of the equation of state at pressure `p` (with ∂w/∂p).
#[inline]
fn eos_weight(tb: &Tables, p: f64) -> (f64, f64) {
    let top = u_top(tb);
    let (w, w_u) = ramp(p.ln(), top - BLEND_U, top);
    (w, w_u / p)
}

/// Vapour at (T, p) from the equation of state; the ideal-gas density
/// climbs monotonically to the vapour root.
fn eos_vapour_tp(t: f64, p: f64) -> Option<State> {
    eos::density_tp(t, p, p / (R * t)).ok()
}

/// Enthalpy (J/kg) at pressure `p` (Pa) and entropy `s` (J/(kg·K)) of
/// superheated vapour, with ∂h/∂p and ∂h/∂s.
#[inline]
pub fn h_ps(p: f64, s: f64) -> (f64, f64, f64) {
    let tb = tables();
    let tab = h_ps_table(tb, p, s);
    let (w, w_p) = eos_weight(tb, p);
    if w == 0.0 {
        return tab;
    }
    match super::Eos.state_ps(p, s) {
        Ok(st) => blend(tab, (st.h, 1.0 / st.rho, st.t), w, w_p, 0.0),
        Err(_) => tab,
    }
}

/// `h_ps(p, s).0`, bit for bit, without the partials where the table alone
/// gives it (below the blend into the equation of state).
pub fn h_ps_value(p: f64, s: f64) -> f64 {
    let tb = tables();
    if eos_weight(tb, p).0 != 0.0 {
        return h_ps(p, s).0;
    }
    let u = p.ln();
    tb.h_ps.value(u, s - tb.sat_p.s_vap.eval(u).0)
}

fn h_ps_table(tb: &Tables, p: f64, s: f64) -> (f64, f64, f64) {
    let u = p.ln();
    let (sv, sv_u) = tb.sat_p.s_vap.eval(u);
    let (h, h_u, h_v) = tb.h_ps.eval(u, s - sv);
    (h, (h_u - h_v * sv_u) / p, h_v)
}

/// Temperature (K) at pressure `p` and enthalpy `h` of superheated vapour,
/// with ∂T/∂p and ∂T/∂h.
#[inline]
pub fn t_ph(p: f64, h: f64) -> (f64, f64, f64) {
    let tb = tables();
    let tab = t_ph_table(tb, p, h);
    let (w, w_p) = eos_weight(tb, p);
    if w == 0.0 {
        return tab;
    }
    match super::Eos.state_ph(p, h) {
        Ok(st) => blend(tab, (st.t, -st.dh_dp_t() / st.cp, 1.0 / st.cp), w, w_p, 0.0),
        Err(_) => tab,
    }
}

fn t_ph_table(tb: &Tables, p: f64, h: f64) -> (f64, f64, f64) {
    let u = p.ln();
    let (hv, hv_u) = tb.sat_p.h_vap.eval(u);
    let (t, t_u, t_w) = tb.t_ph.eval(u, h - hv);
    (t, (t_u - t_w * hv_u) / p, t_w)
}

/// Enthalpy and entropy of superheated vapour at (T, p), each with its
/// partials (∂/∂T, ∂/∂p): ((h, h_T, h_p), (s, s_T, s_p)).
#[inline]
pub fn hs_tp(t: f64, p: f64) -> ((f64, f64, f64), (f64, f64, f64)) {
    let tb = tables();
    let (h_tab, s_tab) = hs_tp_table(tb, t, p);
    let (w, w_p) = eos_weight(tb, p);
    if w == 0.0 {
        return (h_tab, s_tab);
    }
    match eos_vapour_tp(t, p) {
        Some(st) => (
            blend(h_tab, (st.h, st.cp, st.dh_dp_t()), w, 0.0, w_p),
            blend(s_tab, (st.s, st.cp / st.t, st.ds_dp_t()), w, 0.0, w_p),
        ),
        None => (h_tab, s_tab),
    }
}

/// The values of `hs_tp(t, p)`, bit for bit, without the partials where the
/// tables alone give them.
pub fn hs_tp_value(t: f64, p: f64) -> (f64, f64) {
    let tb = tables();
    if eos_weight(tb, p).0 != 0.0 {
        let (h, s) = hs_tp(t, p);
        return (h.0, s.0);
    }
    let u = p.ln();
    let d = t - tb.sat_p.t.eval(u).0;
    (tb.h_tp.value(u, d), tb.s_tp.value(u, d))
}

fn hs_tp_table(tb: &Tables, t: f64, p: f64) -> ((f64, f64, f64), (f64, f64, f64)) {
    let u = p.ln();
    let (ts, ts_u) = tb.sat_p.t.eval(u);
    let d = t - ts;
    let (h, h_u, h_d) = tb.h_tp.eval(u, d);
    let (s, s_u, s_d) = tb.s_tp.eval(u, d);
    ((h, h_d, (h_u - h_d * ts_u) / p), (s, s_d, (s_u - s_d * ts_u) / p))
}

/// `h_subcooled(t, p).0`, bit for bit, without the partials where the
/// table alone gives it.
pub fn h_subcooled_value(t: f64, p: f64) -> f64 {
    let tb = tables();
    let u = p.ln();
    let ts = tb.sat_p.t.eval(u).0;
    let wd = ramp(ts - t, DT_SUB_MAX - BLEND_SUB, DT_SUB_MAX).0;
    if eos_weight(tb, p).0 != 0.0 || wd != 0.0 {
        return h_subcooled(t, p).0;
    }
    tb.h_liq_tp.value(u, ts - t)
}

/// Enthalpy of subcooled (compressed) liquid at temperature `t` and
/// pressure `p` (T below T_sat(p)), with (∂h/∂T, ∂h/∂p): the table up to
/// [`DT_SUB_MAX`] of subcooling below 32.4 bar, the equation of state
/// beyond.
#[inline]
pub fn h_subcooled(t: f64, p: f64) -> (f64, f64, f64) {
    let tb = tables();
    let u = p.ln();
    let (ts, ts_u) = tb.sat_p.t.eval(u);
    let (h, h_u, h_d) = tb.h_liq_tp.eval(u, ts - t);
    let tab = (h, -h_d, (h_u + h_d * ts_u) / p);
    let (wp, wp_p) = eos_weight(tb, p);
    let (wd, wd_d) = ramp(ts - t, DT_SUB_MAX - BLEND_SUB, DT_SUB_MAX);
    if wp == 0.0 && wd == 0.0 {
        return tab;
    }
    // w = 1 − (1 − w_p)(1 − w_d), with d = T_sat(p) − T.
    let w = 1.0 - (1.0 - wp) * (1.0 - wd);
    let w_t = -(1.0 - wp) * wd_d;
    let w_p = wp_p * (1.0 - wd) + (1.0 - wp) * wd_d * ts_u / p;
    match super::Eos.state_tp(t, p) {
        Ok(st) if st.rho > super::RHO_CRIT => blend(tab, (st.h, st.cp, st.dh_dp_t()), w, w_t, w_p),
        _ => tab,
    }
}
