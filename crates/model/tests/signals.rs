//! Signal connectors of different names: a `RealOutput` drives a `RealInput`
//! when both carry the same signal variables; any other pair is E006.

use kirchhoff_dae::{EquationKind, FunctionRegistry};
use kirchhoff_model::Frontend;
use std::path::PathBuf;

fn load(text: &str) -> Result<kirchhoff_dae::FlatDae, Vec<kirchhoff_dae::Diagnostic>> {
    let mut fe = Frontend::new(FunctionRegistry::new());
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../systems/examples/virtual.toml");
    fe.load_str(&path, text)
}

const HEAD: &str = "[kirchhoff]\nversion = 1\nuses = [\"../../components/control.toml\"]\n";

fn codes(d: &[kirchhoff_dae::Diagnostic]) -> Vec<&str> {
    d.iter().map(|d| d.code.as_str()).collect()
}

#[test]
fn output_drives_input_of_another_connector() {
    let text = format!(
        "{HEAD}[system]\nname = \"s\"\ninstances.c = {{ type = \"Constant\", k = 2.0 }}\n\
         instances.g = {{ type = \"Gain\", k = 3.0 }}\ninstances.i = \"Integrator\"\n\
         connect = [[\"c.y\", \"g.u\"], [\"g.y\", \"i.u\"]]\n"
    );
    let dae = load(&text).unwrap_or_else(|d| panic!("{:?}", codes(&d)));
    assert_eq!(dae.balance().0, dae.balance().1);
    let printer = kirchhoff_dae::print::ExprPrinter::new(&dae);
    let joins: Vec<String> = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::ConnectPotential)
        .map(|e| format!("{} = {}", printer.to_string(&e.lhs), printer.to_string(&e.rhs)))
        .collect();
    assert_eq!(joins.len(), 2, "{joins:?}");
    for (a, b) in [("c.y.u", "g.u.u"), ("g.y.u", "i.u.u")] {
        assert!(
            joins
                .iter()
                .any(|j| *j == format!("{a} = {b}") || *j == format!("{b} = {a}")),
            "{joins:?}"
        );
    }
}

#[test]
fn signal_connectors_with_other_variables_do_not_connect() {
    let text = format!(
        "{HEAD}[connectors.Voltage]\ncausality = \"output\"\nsignal.v = {{ unit = \"V\" }}\n\
         [components.Probe]\nports.y = \"Voltage\"\nequations = ['y.v = 1']\n\
         [system]\nname = \"s\"\ninstances.p = \"Probe\"\ninstances.g = \"Gain\"\n\
         connect = [[\"p.y\", \"g.u\"]]\n"
    );
    let d = load(&text).unwrap_err();
    let e = d
        .iter()
        .find(|d| d.code == "model::E006")
        .unwrap_or_else(|| panic!("{:?}", codes(&d)));
    assert!(
        e.message.contains("`Voltage` port to a `RealInput` port"),
        "{}",
        e.message
    );
    assert!(e.notes.iter().any(|n| n.contains("`Voltage` has `v`")), "{:?}", e.notes);
}

#[test]
fn units_of_compatible_signals_are_still_checked() {
    let text = format!(
        "{HEAD}[components.Temp]\nports.y = {{ type = \"RealOutput\", units = {{ u = \"K\" }} }}\n\
         equations = ['y.u = 300']\n\
         [components.Load]\nports.P = {{ type = \"RealInput\", units = {{ u = \"W\" }} }}\n\
         variables.x = {{ unit = \"W\" }}\nequations = ['x = P.u']\n\
         [system]\nname = \"s\"\ninstances.t = \"Temp\"\ninstances.l = \"Load\"\n\
         connect = [[\"t.y\", \"l.P\"]]\n"
    );
    let d = load(&text).unwrap_err();
    assert!(codes(&d).contains(&"model::E029"), "{:?}", codes(&d));
}
