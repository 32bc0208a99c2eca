//! The media properties as [`ExternalFunction`]s for equation strings.
//! Every function evaluates the fast interpolants (R134a) or fits (coolant,
//! air) and returns exact partials of what it evaluates.
//!
//! Every function declares where it is accurate ([`ArgRange`]s, and for the
//! refrigerant the phase it needs). Inside, it is as accurate as the tests
//! show. Outside it still evaluates its C¹ extrapolation (a Newton iterate
//! may pass there), and [`ExternalFunction::validity`] tells the solver,
//! which checks the calls at every accepted step and recorded point: slightly
//! outside is a warning (`media::W001`); far outside, the wrong phase or a
//! non-positive pressure an error (`media::E001`..`E003`).

use crate::codes;
use crate::dual::Dual;
use crate::{air, coolant, cycle, r134a::fast};
use kirchhoff_dae::{ArgRange, Dimension, ExternalFunction, FunctionRegistry, Validity};
use std::sync::Arc;

const TEMP: Dimension = Dimension([0, 0, 0, 0, 1, 0, 0]);
const PRESSURE: Dimension = Dimension([-1, 1, -2, 0, 0, 0, 0]);
const SPEC_ENERGY: Dimension = Dimension([2, 0, -2, 0, 0, 0, 0]);
const SPEC_ENTROPY: Dimension = Dimension([2, 0, -2, 0, -1, 0, 0]);
const DENSITY: Dimension = Dimension([-3, 1, 0, 0, 0, 0, 0]);
const VISCOSITY: Dimension = Dimension([-1, 1, -1, 0, 0, 0, 0]);
const CONDUCTIVITY: Dimension = Dimension([1, 1, -3, 0, -1, 0, 0]);
const POWER: Dimension = Dimension([2, 1, -3, 0, 0, 0, 0]);
const MASS_FLOW: Dimension = Dimension([0, 1, -1, 0, 0, 0, 0]);
const ONE: Dimension = Dimension::NONE;

/// Computes the value and writes the partials into `grad` (which has one
/// slot per argument).
type Kernel = fn(&[f64], &mut [f64]) -> f64;
/// The value alone, where carrying the partials through a composition
/// costs more than the value (the cycle functions): bit for bit the
/// kernel's value, since a dual number's value never depends on its partials.
type ValueFn = fn(&[f64]) -> f64;

struct Func {
    name: &'static str,
    doc: &'static str,
    args: &'static [Dimension],
    result: Dimension,
    kernel: Kernel,
    value: Option<ValueFn>,
    ranges: &'static [ArgRange],
    phase: Option<&'static PhaseCheck>,
}

/// The phase a refrigerant function needs: `excess(args)` is how far the
/// state lies on the wrong side of the phase boundary (≤ 0 when right), in
/// `unit`; up to `margin` is tolerated with a warning.
struct PhaseCheck {
    needs: &'static str,
    unit: &'static str,
    margin: f64,
    excess: fn(&[f64]) -> f64,
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Level {
    Inside,
    Warn,
    Error,
}

impl Func {
    /// The allocation-free check behind [`ExternalFunction::validity`]; NaN
    /// arguments fail it.
    #[inline]
    fn level(&self, a: &[f64]) -> Level {
        let mut l = Level::Inside;
        for (&x, r) in a.iter().zip(self.ranges) {
            if x.is_nan() || x < r.warn_lo || x > r.warn_hi {
                return Level::Error;
            }
            if below(x, r.lo) || above(x, r.hi) {
                l = Level::Warn;
            }
        }
        if let Some(ph) = self.phase {
            let e = (ph.excess)(a);
            if e.is_nan() || e > ph.margin {
                return Level::Error;
            }
            if e > 0.0 {
                l = Level::Warn;
            }
        }
        l
    }
}

// A range end given in °C (−50 °C = 223.14999999999998 K after conversion)
// holds its own rounding.
#[inline]
fn below(x: f64, lo: f64) -> bool {
    x < lo - 1e-12 * lo.abs()
}

#[inline]
fn above(x: f64, hi: f64) -> bool {
    x > hi + 1e-12 * hi.abs()
}

fn show(x: f64) -> String {
    format!("{x:.6}")
        .trim_end_matches('0')
        .trim_end_matches('.')
        .to_string()
}

impl ExternalFunction for Func {
    fn name(&self) -> &str {
        self.name
    }
    fn doc(&self) -> &str {
        self.doc
    }
    fn arg_dims(&self) -> &[Dimension] {
        self.args
    }
    fn result_dim(&self) -> Dimension {
        self.result
    }
    fn eval(&self, args: &[f64]) -> f64 {
        if args.len() != self.args.len() {
            return f64::NAN;
        }
        if let Some(value) = self.value {
            return value(args);
        }
        let mut g = [0.0; 8];
        (self.kernel)(args, &mut g[..args.len()])
    }
    /// A call with the wrong number of arguments or partial slots (which
    /// the model checker rules out) yields NaN rather than a panic.
    fn eval_grad(&self, args: &[f64], grad: &mut [f64]) -> f64 {
        if args.len() != self.args.len() || grad.len() != args.len() {
            grad.fill(f64::NAN);
            return f64::NAN;
        }
        (self.kernel)(args, grad)
    }
    fn ranges(&self) -> &[ArgRange] {
        self.ranges
    }
    fn in_range(&self, a: &[f64]) -> bool {
        a.len() == self.args.len() && self.level(a) == Level::Inside
    }
    fn validity(&self, a: &[f64]) -> Validity {
        if a.len() != self.args.len() {
            return Validity::Outside {
                code: codes::OUT_OF_RANGE,
                reason: format!("{} arguments given, {} expected", a.len(), self.args.len()),
            };
        }
        let mut warn = None;
        for (&x, r) in a.iter().zip(self.ranges) {
            let (name, unit) = (r.name, r.unit);
            let positive = r.lo > 0.0 && (unit == "K" || unit == "Pa");
            if !x.is_finite() || (positive && x <= 0.0) {
                let what = if positive { "positive and finite" } else { "finite" };
                return Validity::Outside {
                    code: codes::NON_POSITIVE,
                    reason: format!("{name} = {} {unit} must be {what}", show(x)),
                };
            }
            let range = format!("{}..{} {unit}", show(r.lo), show(r.hi));
            if x < r.warn_lo || x > r.warn_hi {
                return Validity::Outside {
                    code: codes::OUT_OF_RANGE,
                    reason: format!(
                        "{name} = {} {unit} is far outside the valid range {range} (extrapolation ends at {} {unit})",
                        show(x),
                        show(if x < r.lo { r.warn_lo } else { r.warn_hi })
                    ),
                };
            }
            if (below(x, r.lo) || above(x, r.hi)) && warn.is_none() {
                warn = Some(format!(
                    "{name} = {} {unit} is outside the valid range {range}",
                    show(x)
                ));
            }
        }
        if let Some(ph) = self.phase {
            let e = (ph.excess)(a);
            if e.is_nan() || e > ph.margin {
                return Validity::Outside {
                    code: codes::WRONG_PHASE,
                    reason: format!(
                        "the state is in the wrong phase: the function needs {}, missed by {} {}",
                        ph.needs,
                        show(e),
                        ph.unit
                    ),
                };
            }
            if e > 0.0 && warn.is_none() {
                warn = Some(format!(
                    "the state is just across the phase boundary: the function needs {}, missed by {} {}",
                    ph.needs,
                    show(e),
                    ph.unit
                ));
            }
        }
        match warn {
            Some(reason) => Validity::Extrapolated {
                code: codes::EXTRAPOLATED,
                reason,
            },
            None => Validity::Inside,
        }
    }
}

fn one(f: fn(f64) -> (f64, f64)) -> impl Fn(&[f64], &mut [f64]) -> f64 {
    move |a, g| {
        let (v, d) = f(a[0]);
        g[0] = d;
        v
    }
}

macro_rules! unary {
    ($f:expr) => {
        |a: &[f64], g: &mut [f64]| one($f)(a, g)
    };
}

fn two(v: (f64, f64, f64), g: &mut [f64]) -> f64 {
    g[0] = v.1;
    g[1] = v.2;
    v.0
}

fn write<const N: usize>(d: Dual<N>, g: &mut [f64]) -> f64 {
    g[..N].copy_from_slice(&d.d);
    d.v
}

fn vars<const N: usize>(a: &[f64]) -> [Dual<N>; N] {
    std::array::from_fn(|i| Dual::var(a[i], i))
}

/// Plain values as dual numbers without partials, for the value-only paths.
fn consts<const K: usize>(a: &[f64]) -> [Dual<0>; K] {
    std::array::from_fn(|i| Dual::constant(a[i]))
}

fn compressor<const N: usize>(x: &[Dual<N>]) -> (Dual<N>, Dual<N>, Dual<N>) {
    let (_, h1, s1) = cycle::evap_out(x[0], x[2]);
    let (pc, pc_t) = fast::p_sat(x[1].v);
    let p_cond = x[1].chain(pc, pc_t);
    let (_, h2) = cycle::compressor_out(h1, s1, p_cond, x[3]);
    (h1, h2, p_cond)
}

// The cycle functions, generic in the number of partials: `N` = the number
// of arguments for the kernels, 0 for the values.
fn d_h_evap_out<const N: usize>(x: &[Dual<N>]) -> Dual<N> {
    cycle::evap_out(x[0], x[1]).1
}

fn d_h_cond_out<const N: usize>(x: &[Dual<N>]) -> Dual<N> {
    cycle::cond_out(x[0], x[1]).1
}

fn d_h_compressor_out<const N: usize>(x: &[Dual<N>]) -> Dual<N> {
    compressor(x).1
}

fn d_t_compressor_out<const N: usize>(x: &[Dual<N>]) -> Dual<N> {
    let (_, h2, p) = compressor(x);
    let (t, t_p, t_h) = fast::t_ph(p.v, h2.v);
    Dual::chain2(p, h2, t, t_p, t_h)
}

fn d_mdot<const N: usize>(x: &[Dual<N>]) -> Dual<N> {
    let (h1, h2, _) = compressor(x);
    x[4] / (h2 - h1)
}

fn d_cop_heating<const N: usize>(x: &[Dual<N>]) -> Dual<N> {
    cycle::points(x[0], x[1], x[2], x[3], x[4]).cop()
}

/// A cycle function's kernel (value and all partials) and its value alone.
macro_rules! cycle_fn {
    ($d:ident, $k:literal) => {
        (
            (|a: &[f64], g: &mut [f64]| write($d(&vars::<$k>(a)), g)) as Kernel,
            Some((|a: &[f64]| $d(&consts::<$k>(a)).v) as ValueFn),
        )
    };
}

const T1: &[Dimension] = &[TEMP];
const P1: &[Dimension] = &[PRESSURE];

const fn range(name: &'static str, unit: &'static str, warn_lo: f64, lo: f64, hi: f64, warn_hi: f64) -> ArgRange {
    ArgRange {
        name,
        unit,
        warn_lo,
        lo,
        hi,
        warn_hi,
    }
}

// Refrigerant ranges. Saturation: the tables' −50..100 °C, extrapolated by
// 2 K below and 1 K above (the critical point is at 101.06 °C). Single
// phase: 0.295 bar (p_sat at −50 °C) to 40 bar, the equation of state
// taking over from the tables above 32.4 bar; 40.5 bar is still below the
// critical pressure, where the vapour line ends.
const R_T_SAT: ArgRange = range("T", "K", 221.15, 223.15, 373.15, 374.15);
const R_P_SAT: ArgRange = range("p", "Pa", 26.0e3, 29.5e3, 39.7e5, 40.0e5);
const R_P: ArgRange = range("p", "Pa", 20.0e3, 29.5e3, 40.0e5, 40.5e5);
const R_T_VAP: ArgRange = range("T", "K", 213.15, 223.15, 423.15, 443.15);
const R_T_LIQ: ArgRange = range("T", "K", 213.15, 218.15, 373.15, 374.15);
const R_H_VAP: ArgRange = range("h", "J/kg", 350e3, 360e3, 560e3, 580e3);
const R_S: ArgRange = range("s", "J/(kg*K)", 650.0, 700.0, 2300.0, 2400.0);
const R_T_EVAP: ArgRange = range("T_evap", "K", 221.15, 223.15, 353.15, 355.15);
const R_T_COND: ArgRange = range("T_cond", "K", 223.15, 228.15, 373.15, 374.15);
const R_SH: ArgRange = range("dT_sh", "K", -0.5, 0.0, 100.0, 110.0);
const R_SC: ArgRange = range("dT_sc", "K", -0.5, 0.0, 60.0, 70.0);
const R_ETA: ArgRange = range("eta_is", "1", 0.01, 0.05, 1.0, 1.0);
const R_POWER: ArgRange = range("P_comp", "W", -1e9, 0.0, 1e7, 1e9);
const C_T: ArgRange = range("T", "K", 233.15, 238.15, 373.15, 378.15);
const A_T: ArgRange = range("T", "K", 213.15, 223.15, 423.15, 433.15);
const A_P: ArgRange = range("p", "Pa", 0.5e5, 0.6e5, 1.5e5, 1.7e5);

static VAPOUR_TP: PhaseCheck = PhaseCheck {
    needs: "superheated vapour, T >= T_sat(p)",
    unit: "K",
    margin: 1.0,
    excess: |a| fast::t_sat(a[1]).0 - a[0],
};
static LIQUID_TP: PhaseCheck = PhaseCheck {
    needs: "subcooled liquid, T <= T_sat(p)",
    unit: "K",
    margin: 1.0,
    excess: |a| a[0] - fast::t_sat(a[1]).0,
};
static VAPOUR_PH: PhaseCheck = PhaseCheck {
    needs: "superheated vapour, h >= h''(p)",
    unit: "J/kg",
    margin: 2000.0,
    excess: |a| fast::h_vap(fast::t_sat(a[0]).0).0 - a[1],
};
static NOT_LIQUID_PS: PhaseCheck = PhaseCheck {
    needs: "vapour or a two-phase mixture, s >= s'(p)",
    unit: "J/(kg*K)",
    margin: 5.0,
    excess: |a| fast::s_liq(fast::t_sat(a[0]).0).0 - a[1],
};
static HEAT_PUMP: PhaseCheck = PhaseCheck {
    needs: "a heat pump, T_evap < T_cond",
    unit: "K",
    margin: 0.0,
    excess: |a| a[0] - a[1],
};

/// The declared range of each function, by name.
fn ranges_of(name: &str) -> (&'static [ArgRange], Option<&'static PhaseCheck>) {
    const CYCLE4: &[ArgRange] = &[R_T_EVAP, R_T_COND, R_SH, R_ETA];
    match name {
        "r134a_tsat" => (&[R_P_SAT], None),
        "r134a_h_ps" => (&[R_P, R_S], Some(&NOT_LIQUID_PS)),
        "r134a_T_ph" => (&[R_P, R_H_VAP], Some(&VAPOUR_PH)),
        "r134a_h_tp" | "r134a_s_tp" => (&[R_T_VAP, R_P], Some(&VAPOUR_TP)),
        "r134a_h_subcooled" => (&[R_T_LIQ, R_P], Some(&LIQUID_TP)),
        "r134a_h_evap_out" => (&[R_T_EVAP, R_SH], None),
        "r134a_h_cond_out" => (&[R_T_COND, R_SC], None),
        "r134a_h_compressor_out" | "r134a_T_compressor_out" => (CYCLE4, Some(&HEAT_PUMP)),
        "r134a_cop_heating" => (&[R_T_EVAP, R_T_COND, R_SH, R_SC, R_ETA], Some(&HEAT_PUMP)),
        "r134a_mdot" => (&[R_T_EVAP, R_T_COND, R_SH, R_ETA, R_POWER], Some(&HEAT_PUMP)),
        n if n.starts_with("r134a_") => (&[R_T_SAT], None),
        n if n.starts_with("coolant_") => (&[C_T], None),
        "air_rho_p" => (&[A_T, A_P], None),
        _ => (&[A_T], None),
    }
}

/// Every media function, named as equations call them.
pub fn all() -> Vec<Arc<dyn ExternalFunction>> {
    let fv = |name, doc, args: &'static [Dimension], result, (kernel, value): (Kernel, Option<ValueFn>)| {
        let (ranges, phase) = ranges_of(name);
        assert_eq!(ranges.len(), args.len(), "{name}: one range per argument");
        Arc::new(Func {
            name,
            doc,
            args,
            result,
            kernel,
            value,
            ranges,
            phase,
        }) as Arc<dyn ExternalFunction>
    };
    let f = |name, doc, args: &'static [Dimension], result, kernel: Kernel| fv(name, doc, args, result, (kernel, None));
    vec![
        f(
            "r134a_psat",
            "R134a saturation pressure p_sat(T) [Pa]; T in K, -50..100 degC.",
            T1,
            PRESSURE,
            unary!(fast::p_sat),
        ),
        f(
            "r134a_tsat",
            "R134a saturation temperature T_sat(p) [K]; p in Pa.",
            P1,
            TEMP,
            unary!(fast::t_sat),
        ),
        f(
            "r134a_h_liq",
            "R134a saturated-liquid enthalpy h'(T) [J/kg]; T in K.",
            T1,
            SPEC_ENERGY,
            unary!(fast::h_liq),
        ),
        f(
            "r134a_h_vap",
            "R134a saturated-vapour enthalpy h''(T) [J/kg]; T in K.",
            T1,
            SPEC_ENERGY,
            unary!(fast::h_vap),
        ),
        f(
            "r134a_s_liq",
            "R134a saturated-liquid entropy s'(T) [J/(kg*K)]; T in K.",
            T1,
            SPEC_ENTROPY,
            unary!(fast::s_liq),
        ),
        f(
            "r134a_s_vap",
            "R134a saturated-vapour entropy s''(T) [J/(kg*K)]; T in K.",
            T1,
            SPEC_ENTROPY,
            unary!(fast::s_vap),
        ),
        f(
            "r134a_rho_liq",
            "R134a saturated-liquid density [kg/m^3]; T in K.",
            T1,
            DENSITY,
            unary!(fast::rho_liq),
        ),
        f(
            "r134a_rho_vap",
            "R134a saturated-vapour density [kg/m^3]; T in K.",
            T1,
            DENSITY,
            unary!(fast::rho_vap),
        ),
        f(
            "r134a_h_ps",
            "R134a enthalpy h(p, s) [J/kg] of superheated vapour or (below s'') the two-phase mixture; p in Pa, s in J/(kg*K); the equation of state above 32.4 bar.",
            &[PRESSURE, SPEC_ENTROPY],
            SPEC_ENERGY,
            |a, g| two(fast::h_ps(a[0], a[1]), g),
        ),
        f(
            "r134a_T_ph",
            "R134a superheated-vapour temperature T(p, h) [K]; p in Pa, h >= h''(p) in J/kg; the equation of state above 32.4 bar.",
            &[PRESSURE, SPEC_ENERGY],
            TEMP,
            |a, g| two(fast::t_ph(a[0], a[1]), g),
        ),
        f(
            "r134a_h_tp",
            "R134a superheated-vapour enthalpy h(T, p) [J/kg]; T >= T_sat(p) in K, p in Pa; the equation of state above 32.4 bar.",
            &[TEMP, PRESSURE],
            SPEC_ENERGY,
            |a, g| two(fast::hs_tp(a[0], a[1]).0, g),
        ),
        f(
            "r134a_s_tp",
            "R134a superheated-vapour entropy s(T, p) [J/(kg*K)]; T >= T_sat(p) in K, p in Pa; the equation of state above 32.4 bar.",
            &[TEMP, PRESSURE],
            SPEC_ENTROPY,
            |a, g| two(fast::hs_tp(a[0], a[1]).1, g),
        ),
        f(
            "r134a_h_subcooled",
            "R134a subcooled-liquid enthalpy h(T, p) [J/kg]; T <= T_sat(p) in K, p in Pa; the equation of state past 40 K subcooling and above 32.4 bar.",
            &[TEMP, PRESSURE],
            SPEC_ENERGY,
            |a, g| two(fast::h_subcooled(a[0], a[1]), g),
        ),
        fv(
            "r134a_h_evap_out",
            "R134a evaporator-outlet enthalpy h1(T_evap, dT_sh) [J/kg] at p_sat(T_evap); K, K.",
            &[TEMP, TEMP],
            SPEC_ENERGY,
            cycle_fn!(d_h_evap_out, 2),
        ),
        fv(
            "r134a_h_cond_out",
            "R134a condenser-outlet enthalpy h3(T_cond, dT_sc) [J/kg] at p_sat(T_cond); K, K.",
            &[TEMP, TEMP],
            SPEC_ENERGY,
            cycle_fn!(d_h_cond_out, 2),
        ),
        fv(
            "r134a_h_compressor_out",
            "R134a compressor-outlet enthalpy h2(T_evap, T_cond, dT_sh, eta_is) [J/kg]; K, K, K, 1.",
            &[TEMP, TEMP, TEMP, ONE],
            SPEC_ENERGY,
            cycle_fn!(d_h_compressor_out, 4),
        ),
        fv(
            "r134a_T_compressor_out",
            "R134a compressor-outlet temperature T2(T_evap, T_cond, dT_sh, eta_is) [K]; K, K, K, 1.",
            &[TEMP, TEMP, TEMP, ONE],
            TEMP,
            cycle_fn!(d_t_compressor_out, 4),
        ),
        fv(
            "r134a_cop_heating",
            "R134a heating COP (h2-h3)/(h2-h1) (T_evap, T_cond, dT_sh, dT_sc, eta_is) [1]; K, K, K, K, 1.",
            &[TEMP, TEMP, TEMP, TEMP, ONE],
            ONE,
            cycle_fn!(d_cop_heating, 5),
        ),
        fv(
            "r134a_mdot",
            "R134a mass flow P/(h2-h1) (T_evap, T_cond, dT_sh, eta_is, P_comp) [kg/s]; K, K, K, 1, W.",
            &[TEMP, TEMP, TEMP, ONE, POWER],
            MASS_FLOW,
            cycle_fn!(d_mdot, 5),
        ),
        f(
            "coolant_cp",
            "MEG 50 % specific heat c_p(T) [J/(kg*K)]; T in K, -35..100 degC.",
            T1,
            SPEC_ENTROPY,
            unary!(coolant::cp),
        ),
        f(
            "coolant_rho",
            "MEG 50 % density rho(T) [kg/m^3]; T in K, -35..100 degC.",
            T1,
            DENSITY,
            unary!(coolant::rho),
        ),
        f(
            "coolant_mu",
            "MEG 50 % dynamic viscosity mu(T) [Pa*s]; T in K, -35..100 degC.",
            T1,
            VISCOSITY,
            unary!(coolant::mu),
        ),
        f(
            "coolant_k",
            "MEG 50 % thermal conductivity k(T) [W/(m*K)]; T in K, -35..100 degC.",
            T1,
            CONDUCTIVITY,
            unary!(coolant::k),
        ),
        f(
            "air_rho",
            "Air density at 1 atm rho(T) [kg/m^3]; T in K, -50..150 degC.",
            T1,
            DENSITY,
            unary!(air::rho),
        ),
        f(
            "air_rho_p",
            "Air density rho(T, p) [kg/m^3]; T in K, p in Pa (0.6..1.5 bar), -50..150 degC.",
            &[TEMP, PRESSURE],
            DENSITY,
            |a, g| two(air::rho_tp(a[0], a[1]), g),
        ),
        f(
            "air_mu",
            "Air dynamic viscosity mu(T) [Pa*s] at 1 atm; T in K, -50..150 degC.",
            T1,
            VISCOSITY,
            unary!(air::mu),
        ),
        f(
            "air_k",
            "Air thermal conductivity k(T) [W/(m*K)] at 1 atm; T in K, -50..150 degC.",
            T1,
            CONDUCTIVITY,
            unary!(air::k),
        ),
        f(
            "air_cp",
            "Air specific heat c_p(T) [J/(kg*K)] at 1 atm; T in K, -50..150 degC.",
            T1,
            SPEC_ENTROPY,
            unary!(air::cp),
        ),
        f(
            "air_pr",
            "Air Prandtl number Pr(T) [1] at 1 atm; T in K, -50..150 degC.",
            T1,
            ONE,
            unary!(air::pr),
        ),
    ]
}

/// A registry holding every media function.
pub fn registry() -> FunctionRegistry {
    let mut r = FunctionRegistry::new();
    for f in all() {
        r.register(f);
    }
    r
}
