//! The Bari test-set problems as TOML models (`systems/testset/`), compiled
//! and simulated through the facade, against their published references.
//! Absolute tolerances are the default `1e-6 * nominal` per variable.

use kirchhoff::sim::testing::{mescd, CHEMAKZO_REF, HIRES_REF, OREGO_REF, POLLU_REF, ROBERTSON_REF};
use kirchhoff::{Session, SimSpec};

fn final_values(file: &str, t_end: f64, names: &[&str]) -> Vec<f64> {
    let mut s = Session::new();
    let model = s.compile_file(file).unwrap_or_else(|e| panic!("{file}: {e}"));
    let vars = names.iter().map(|n| n.to_string()).collect();
    let spec = SimSpec {
        t_end,
        interval: Some(t_end),
        rtol: 1e-6,
        vars: Some(vars),
        ..SimSpec::default()
    };
    let out = model.simulate(&model.params(), &spec).expect("simulation succeeds");
    names.iter().map(|n| out.final_value(n).expect("recorded")).collect()
}

#[test]
fn robertson_toml_reaches_the_reference() {
    let y = final_values("systems/testset/robertson.toml", 1e11, &["y1", "y2", "y3"]);
    let sc = mescd(&y, &ROBERTSON_REF, 1e-6, 1e-6);
    assert!(sc >= 6.5, "mescd {sc}, y = {y:?}");
}

#[test]
fn chemakzo_toml_reaches_the_reference() {
    let y = final_values(
        "systems/testset/chemakzo.toml",
        180.0,
        &["y1", "y2", "y3", "y4", "y5", "y6"],
    );
    let sc = mescd(&y, &CHEMAKZO_REF, 1e-6, 1e-6);
    assert!(sc >= 6.3, "mescd {sc}, y = {y:?}");
}

#[test]
fn hires_toml_reaches_the_reference() {
    let names = ["Pr", "Pfr", "PrX", "PfrX", "PrX2", "PfrX2", "PfrX2E", "E"];
    let y = final_values("systems/testset/hires.toml", 321.8122, &names);
    // Mixed error with the run's own atol (1e-8 from nominal 1e-2) and rtol (1e-6).
    let sc = mescd(&y, &HIRES_REF, 1e-8, 1e-6);
    assert!(sc >= 4.0, "mescd {sc}, y = {y:?}");
}

#[test]
fn orego_toml_reaches_the_reference() {
    let y = final_values("systems/testset/orego.toml", 360.0, &["y1", "y2", "y3"]);
    let sc = mescd(&y, &OREGO_REF, 1e-6, 1e-6);
    assert!(sc >= 4.5, "mescd {sc}, y = {y:?}");
}

#[test]
fn pollution_toml_reaches_the_reference() {
    let names: Vec<String> = (1..=20).map(|i| format!("y{i}")).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let y = final_values("systems/testset/pollution.toml", 60.0, &names);
    let sc = mescd(&y, &POLLU_REF, 1e-6, 1e-6);
    assert!(sc >= 6.5, "mescd {sc}, y = {y:?}");
}

#[test]
fn vanderpol_toml_matches_a_tight_run() {
    let mut s = Session::new();
    let model = s.compile_file("systems/testset/vanderpol.toml").expect("compiles");
    let run = |rtol: f64| {
        let spec = SimSpec {
            t_end: 2000.0,
            interval: Some(2000.0),
            rtol,
            atol_scale: rtol,
            ..SimSpec::default()
        };
        model
            .simulate(&model.params(), &spec)
            .expect("runs")
            .final_value("y1")
            .expect("recorded")
    };
    let (loose, tight) = (run(1e-6), run(1e-10));
    assert!((loose - tight).abs() < 1e-3 * tight.abs(), "{loose} vs {tight}");
}

/// `irreducible = true` keeps the Akzo Nobel `y6` a DAE unknown: the dump
/// lists it as an algebraic and its equation as a torn block's residual.
#[test]
fn irreducible_keeps_an_algebraic_in_the_dae() {
    let mut s = Session::new();
    let m = s.compile_file("systems/testset/chemakzo.toml").expect("compiles");
    let text = kirchhoff::analysis::dae_text(m.causal(), m.dae());
    let mut settings = insta::Settings::clone_current();
    settings.set_prepend_module_to_snapshot(false);
    settings.bind(|| insta::assert_snapshot!("chemakzo_dae", text));
    // The same model with the attribute removed solves y6 out.
    let src = std::fs::read_to_string("systems/testset/chemakzo.toml").expect("readable");
    let plain = src.replace(", irreducible = true", "");
    assert_ne!(plain, src, "the test model declares y6 irreducible");
    let m2 = s.compile_str("chemakzo_plain.toml", &plain).expect("compiles");
    let text2 = kirchhoff::analysis::dae_text(m2.causal(), m2.dae());
    assert!(text.contains("5 states, 1 algebraic"), "{text}");
    assert!(text2.contains("5 states, 0 algebraic"), "{text2}");
}
