//! Declared validity ranges of the media functions: inside a value, slightly
//! outside a value with a warning code, far outside, in the wrong phase or
//! at a non-positive pressure the error code that explains it.

use kirchhoff_dae::Validity;
use kirchhoff_media::{codes, registry};

const K0: f64 = 273.15;

/// The value and the code of the function's verdict (`None` inside).
fn verdict(name: &str, args: &[f64]) -> (f64, Option<&'static str>, String) {
    let r = registry();
    let f = r.get(name).unwrap_or_else(|| panic!("{name}"));
    let v = f.eval(args);
    let mut g = vec![0.0; args.len()];
    assert_eq!(v.to_bits(), f.eval_grad(args, &mut g).to_bits(), "{name}{args:?}");
    match f.validity(args) {
        Validity::Inside => (v, None, String::new()),
        Validity::Extrapolated { code, reason } | Validity::Outside { code, reason } => (v, Some(code), reason),
    }
}

fn inside(name: &str, args: &[f64]) {
    let (v, code, why) = verdict(name, args);
    assert!(v.is_finite() && code.is_none(), "{name}{args:?}: {v} {code:?} {why}");
    assert!(registry().get(name).unwrap().in_range(args), "{name}{args:?}");
}

fn warns(name: &str, args: &[f64]) {
    let (v, code, why) = verdict(name, args);
    assert!(v.is_finite(), "{name}{args:?}: extrapolation gives a value, got {v}");
    assert_eq!(code, Some(codes::EXTRAPOLATED), "{name}{args:?}: {why}");
    assert!(!registry().get(name).unwrap().in_range(args), "{name}{args:?}");
}

fn fails(name: &str, args: &[f64], want: &str) {
    let (_, code, why) = verdict(name, args);
    assert_eq!(code, Some(want), "{name}{args:?}: {why}");
    assert!(!why.is_empty());
    let r = registry();
    assert!(!r.get(name).unwrap().in_range(args), "{name}{args:?}");
}

#[test]
fn r134a_saturation_functions() {
    for f in [
        "r134a_psat",
        "r134a_h_liq",
        "r134a_h_vap",
        "r134a_s_vap",
        "r134a_rho_liq",
    ] {
        inside(f, &[K0 - 50.0]);
        inside(f, &[K0 + 100.0]);
        warns(f, &[K0 + 100.5]);
        warns(f, &[K0 - 51.0]);
        fails(f, &[K0 + 101.5], codes::OUT_OF_RANGE);
        fails(f, &[K0 - 60.0], codes::OUT_OF_RANGE);
        fails(f, &[-1.0], codes::NON_POSITIVE);
        fails(f, &[f64::NAN], codes::NON_POSITIVE);
    }
    inside("r134a_tsat", &[30e5]);
    warns("r134a_tsat", &[39.9e5]);
    // The example: T_sat(0 Pa) was -inf in a result file.
    fails("r134a_tsat", &[0.0], codes::NON_POSITIVE);
    fails("r134a_tsat", &[-1e5], codes::NON_POSITIVE);
    fails("r134a_tsat", &[45e5], codes::OUT_OF_RANGE);
}

#[test]
fn r134a_single_phase_functions() {
    // Superheated vapour up to 40 bar and 150 °C is inside.
    inside("r134a_h_tp", &[K0 + 150.0, 40e5]);
    inside("r134a_s_tp", &[K0 + 110.0, 35e5]);
    inside("r134a_T_ph", &[35e5, 480e3]);
    inside("r134a_h_ps", &[38e5, 1800.0]);
    // h(p, s) is exact in the two-phase region too.
    inside("r134a_h_ps", &[10e5, 1400.0]);
    inside("r134a_h_subcooled", &[K0 + 20.0, 30e5]);
    // Just across the saturation line: extrapolated with a warning.
    warns("r134a_h_tp", &[K0 - 0.5, 2.928e5]);
    warns("r134a_h_subcooled", &[K0 + 0.5, 2.928e5]);
    // The wrong phase: vapour functions given a liquid or wet state.
    fails("r134a_h_tp", &[K0 + 20.0, 10e5], codes::WRONG_PHASE);
    fails("r134a_s_tp", &[K0 + 20.0, 10e5], codes::WRONG_PHASE);
    fails("r134a_T_ph", &[10e5, 300e3], codes::OUT_OF_RANGE);
    fails("r134a_T_ph", &[10e5, 380e3], codes::WRONG_PHASE);
    fails("r134a_h_subcooled", &[K0 + 60.0, 10e5], codes::WRONG_PHASE);
    fails("r134a_h_ps", &[10e5, 900.0], codes::WRONG_PHASE);
    // Non-positive pressure: the h(300 K, -1 Pa) was NaN in a result file.
    fails("r134a_h_tp", &[300.0, -1.0], codes::NON_POSITIVE);
    fails("r134a_h_tp", &[300.0, 0.0], codes::NON_POSITIVE);
    fails("r134a_T_ph", &[0.0, 420e3], codes::NON_POSITIVE);
    fails("r134a_h_subcooled", &[300.0, -5.0], codes::NON_POSITIVE);
    // Far outside: supercritical pressure, very hot vapour.
    fails("r134a_h_tp", &[K0 + 150.0, 60e5], codes::OUT_OF_RANGE);
    fails("r134a_h_tp", &[K0 + 250.0, 10e5], codes::OUT_OF_RANGE);
    warns("r134a_h_tp", &[K0 + 160.0, 10e5]);
}

#[test]
fn r134a_cycle_functions() {
    let ok = [K0 - 10.0, K0 + 40.0, 5.0, 0.7];
    inside("r134a_h_compressor_out", &ok);
    inside("r134a_mdot", &[K0 - 10.0, K0 + 60.0, 5.0, 0.7, 2500.0]);
    inside("r134a_cop_heating", &[K0 - 10.0, K0 + 95.0, 5.0, 5.0, 0.7]);
    warns("r134a_h_evap_out", &[K0 - 10.0, -0.2]);
    // Not a heat pump: evaporating above condensing.
    fails(
        "r134a_cop_heating",
        &[K0 + 50.0, K0 + 40.0, 5.0, 5.0, 0.7],
        codes::WRONG_PHASE,
    );
    fails(
        "r134a_h_compressor_out",
        &[K0 - 10.0, K0 + 40.0, 5.0, 0.0],
        codes::OUT_OF_RANGE,
    );
    fails("r134a_h_cond_out", &[K0 + 120.0, 5.0], codes::OUT_OF_RANGE);
    fails("r134a_h_evap_out", &[-5.0, 5.0], codes::NON_POSITIVE);
}

#[test]
fn coolant_and_air_functions() {
    for f in ["coolant_cp", "coolant_rho", "coolant_mu", "coolant_k"] {
        inside(f, &[K0 + 90.0]);
        warns(f, &[K0 + 102.0]);
        fails(f, &[K0 + 150.0], codes::OUT_OF_RANGE);
        fails(f, &[0.0], codes::NON_POSITIVE);
    }
    for f in ["air_rho", "air_mu", "air_k", "air_cp", "air_pr"] {
        inside(f, &[K0 - 40.0]);
        warns(f, &[K0 - 55.0]);
        fails(f, &[K0 - 100.0], codes::OUT_OF_RANGE);
    }
    inside("air_rho_p", &[K0, 1e5]);
    warns("air_rho_p", &[K0, 1.6e5]);
    fails("air_rho_p", &[K0, 3e5], codes::OUT_OF_RANGE);
    fails("air_rho_p", &[K0, -1.0], codes::NON_POSITIVE);
}

#[test]
fn every_function_declares_a_range_per_argument() {
    for f in registry().iter() {
        let r = f.ranges();
        assert_eq!(r.len(), f.arg_dims().len(), "{}", f.name());
        for a in r {
            assert!(
                a.warn_lo <= a.lo && a.lo < a.hi && a.hi <= a.warn_hi,
                "{}: {a:?}",
                f.name()
            );
        }
    }
}
