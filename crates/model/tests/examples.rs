//! The example systems flatten with the structure they are meant to have; their
//! flat text is reviewed in the root package's `tests/examples.rs` snapshots.

use kirchhoff_dae::{EquationKind, FunctionRegistry, VarKind};
use kirchhoff_model::Frontend;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn flat(name: &str) -> kirchhoff_dae::FlatDae {
    let mut fe = Frontend::new(FunctionRegistry::new());
    let path = root().join("systems/examples").join(format!("{name}.toml"));
    match fe.load_file(&path) {
        Ok(d) => d,
        Err(e) => panic!("{}", kirchhoff_syntax::render_plain(&e, fe.sources())),
    }
}

#[test]
fn two_masses() {
    let dae = flat("two_masses");
    let (ne, nu) = dae.balance();
    assert_eq!(ne, nu);
    // 100 degC given explicitly is converted at the boundary.
    let hot = dae.var_by_name("hot.T").unwrap();
    assert_eq!(dae.var(hot).start, Some(kirchhoff_dae::Expr::Const(373.15)));
}

#[test]
fn rc_circuit() {
    let dae = flat("rc_circuit");
    assert_eq!(dae.balance().0, dae.balance().1);
}

#[test]
fn chain() {
    let dae = flat("chain");
    assert_eq!(dae.balance().0, dae.balance().1);
    // The composite's port enters its inner set with the opposite sign.
    let inner = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::ConnectFlow)
        .count();
    assert_eq!(inner, 5);
    let origin = &dae
        .equations
        .iter()
        .find(|e| e.kind == EquationKind::User)
        .unwrap()
        .origin;
    assert_eq!(origin.instance_path, vec!["rod".to_string(), "cap[1]".to_string()]);
    assert_eq!(origin.component.as_deref(), Some("HeatCapacitor"));
}

#[test]
fn algebraic_loop() {
    let dae = flat("algebraic_loop");
    assert_eq!(dae.balance().0, dae.balance().1);
    assert!(!dae.equations.iter().any(|e| e.lhs.has_der() || e.rhs.has_der()));
}

#[test]
fn thermostat() {
    let dae = flat("thermostat");
    assert_eq!(dae.balance().0, dae.balance().1);
    assert_eq!(dae.whens.len(), 2);
    assert_eq!(dae.variables.iter().filter(|v| v.kind == VarKind::Discrete).count(), 1);
}
