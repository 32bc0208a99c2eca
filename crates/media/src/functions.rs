//! The media properties as [`ExternalFunction`]s for equation strings.
//! Every function evaluates the fast interpolants (R134a) or fits (coolant,
//! air) and returns exact partials of what it evaluates. Inputs outside a
//! table continue C¹-linearly; a non-positive pressure gives NaN.

use crate::dual::Dual;
use crate::{air, coolant, cycle, r134a::fast};
use kirchhoff_dae::{Dimension, ExternalFunction, FunctionRegistry};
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

struct Func {
    name: &'static str,
    doc: &'static str,
    args: &'static [Dimension],
    result: Dimension,
    kernel: Kernel,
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
        let mut g = [0.0; 8];
        if args.len() != self.args.len() {
            return f64::NAN;
        }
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

fn h_evap_out(a: &[f64], g: &mut [f64]) -> f64 {
    let [te, sh] = vars::<2>(a);
    write(cycle::evap_out(te, sh).1, g)
}

fn h_cond_out(a: &[f64], g: &mut [f64]) -> f64 {
    let [tc, sc] = vars::<2>(a);
    write(cycle::cond_out(tc, sc).1, g)
}

fn compressor<const N: usize>(x: &[Dual<N>]) -> (Dual<N>, Dual<N>, Dual<N>) {
    let (_, h1, s1) = cycle::evap_out(x[0], x[2]);
    let (pc, pc_t) = fast::p_sat(x[1].v);
    let p_cond = x[1].chain(pc, pc_t);
    let (_, h2) = cycle::compressor_out(h1, s1, p_cond, x[3]);
    (h1, h2, p_cond)
}

fn h_compressor_out(a: &[f64], g: &mut [f64]) -> f64 {
    write(compressor(&vars::<4>(a)).1, g)
}

fn t_compressor_out(a: &[f64], g: &mut [f64]) -> f64 {
    let (_, h2, p) = compressor(&vars::<4>(a));
    let (t, t_p, t_h) = fast::t_ph(p.v, h2.v);
    write(Dual::chain2(p, h2, t, t_p, t_h), g)
}

fn mdot(a: &[f64], g: &mut [f64]) -> f64 {
    let x = vars::<5>(a);
    let (h1, h2, _) = compressor(&x);
    write(x[4] / (h2 - h1), g)
}

fn cop_heating(a: &[f64], g: &mut [f64]) -> f64 {
    let [te, tc, sh, sc, eta] = vars::<5>(a);
    write(cycle::points(te, tc, sh, sc, eta).cop(), g)
}

const T1: &[Dimension] = &[TEMP];
const P1: &[Dimension] = &[PRESSURE];

/// Every media function, named as equations call them.
pub fn all() -> Vec<Arc<dyn ExternalFunction>> {
    let f = |name, doc, args, result, kernel: Kernel| -> Arc<dyn ExternalFunction> {
        Arc::new(Func {
            name,
            doc,
            args,
            result,
            kernel,
        })
    };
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
            "R134a superheated-vapour enthalpy h(p, s) [J/kg]; p in Pa, s in J/(kg*K) (two-phase h below s'').",
            &[PRESSURE, SPEC_ENTROPY],
            SPEC_ENERGY,
            |a, g| two(fast::h_ps(a[0], a[1]), g),
        ),
        f(
            "r134a_T_ph",
            "R134a superheated-vapour temperature T(p, h) [K]; p in Pa, h in J/kg.",
            &[PRESSURE, SPEC_ENERGY],
            TEMP,
            |a, g| two(fast::t_ph(a[0], a[1]), g),
        ),
        f(
            "r134a_h_tp",
            "R134a superheated-vapour enthalpy h(T, p) [J/kg]; T in K, p in Pa.",
            &[TEMP, PRESSURE],
            SPEC_ENERGY,
            |a, g| two(fast::hs_tp(a[0], a[1]).0, g),
        ),
        f(
            "r134a_s_tp",
            "R134a superheated-vapour entropy s(T, p) [J/(kg*K)]; T in K, p in Pa.",
            &[TEMP, PRESSURE],
            SPEC_ENTROPY,
            |a, g| two(fast::hs_tp(a[0], a[1]).1, g),
        ),
        f(
            "r134a_h_subcooled",
            "R134a subcooled-liquid enthalpy h(T, p) [J/kg]; T in K, p >= p_sat(T) in Pa.",
            &[TEMP, PRESSURE],
            SPEC_ENERGY,
            |a, g| two(fast::h_subcooled(a[0], a[1]), g),
        ),
        f(
            "r134a_h_evap_out",
            "R134a evaporator-outlet enthalpy h1(T_evap, dT_sh) [J/kg] at p_sat(T_evap); K, K.",
            &[TEMP, TEMP],
            SPEC_ENERGY,
            h_evap_out,
        ),
        f(
            "r134a_h_cond_out",
            "R134a condenser-outlet enthalpy h3(T_cond, dT_sc) [J/kg] at p_sat(T_cond); K, K.",
            &[TEMP, TEMP],
            SPEC_ENERGY,
            h_cond_out,
        ),
        f(
            "r134a_h_compressor_out",
            "R134a compressor-outlet enthalpy h2(T_evap, T_cond, dT_sh, eta_is) [J/kg]; K, K, K, 1.",
            &[TEMP, TEMP, TEMP, ONE],
            SPEC_ENERGY,
            h_compressor_out,
        ),
        f(
            "r134a_T_compressor_out",
            "R134a compressor-outlet temperature T2(T_evap, T_cond, dT_sh, eta_is) [K]; K, K, K, 1.",
            &[TEMP, TEMP, TEMP, ONE],
            TEMP,
            t_compressor_out,
        ),
        f(
            "r134a_cop_heating",
            "R134a heating COP (h2-h3)/(h2-h1) (T_evap, T_cond, dT_sh, dT_sc, eta_is) [1]; K, K, K, K, 1.",
            &[TEMP, TEMP, TEMP, TEMP, ONE],
            ONE,
            cop_heating,
        ),
        f(
            "r134a_mdot",
            "R134a mass flow P/(h2-h1) (T_evap, T_cond, dT_sh, eta_is, P_comp) [kg/s]; K, K, K, 1, W.",
            &[TEMP, TEMP, TEMP, ONE, POWER],
            MASS_FLOW,
            mdot,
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
