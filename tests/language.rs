//! The language where Modelica users expect it (issue 15): models whose
//! derivative terms cancel between equations, numerically singular blocks.

use kirchhoff::{Session, SimSpec};
use std::path::PathBuf;

fn here(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("systems/examples")
        .join(file)
}

/// A sine source charging a capacitor between two nodes, neither of them
/// ground: source -> R1 -> node 1 -> C -> node 2 -> R2 -> ground.
const PER_COMPONENT: &str = r#"
[kirchhoff]
version = 1
uses = ["../../components/examples/electrical.toml"]

[components.SineVoltage]
extends = ["TwoPin"]
parameters.V0 = { unit = "V", default = 10.0 }
parameters.w = { unit = "1/s", default = 12.566370614359172 }
equations = ['v = V0 * sin(w * time)']

[system]
name = "floating_capacitor_components"
instances.src = "SineVoltage"
instances.r1 = { type = "Resistor", R = 100.0 }
instances.c = { type = "Capacitor", C = 1000.0, v.start = 0.0, v.fixed = true }
instances.r2 = { type = "Resistor", R = 200.0 }
instances.gnd = "Ground"
connect = [["src.p", "r1.p"], ["r1.n", "c.p"], ["c.n", "r2.p"], ["r2.n", "src.n", "gnd.p"]]
"#;

/// The same circuit written per node: the capacitor's current appears in
/// both node equations, so their derivative terms cancel in the sum.
const PER_NODE: &str = r#"
[kirchhoff]
version = 1

[system]
name = "floating_capacitor_nodes"
parameters.V0 = { unit = "V", default = 10.0 }
parameters.w = { unit = "1/s", default = 12.566370614359172 }
parameters.C = { unit = "F", default = 1e-3 }
parameters.R1 = { unit = "Ohm", default = 100.0 }
parameters.R2 = { unit = "Ohm", default = 200.0 }
variables.v1 = { unit = "V", start = 0.0, fixed = true }
variables.v2 = { unit = "V", start = 0.0 }
equations = [
  'C * (der(v1) - der(v2)) = (V0 * sin(w * time) - v1) / R1',
  'C * (der(v2) - der(v1)) = -v2 / R2',
]
"#;

#[test]
fn capacitor_between_two_nodes_written_per_node_matches_the_component_circuit() {
    let mut session = Session::new();
    let comp = session
        .compile_str(here("floating_capacitor_components.toml"), PER_COMPONENT)
        .unwrap_or_else(|e| panic!("{e}"));
    let node = session
        .compile_str(here("floating_capacitor_nodes.toml"), PER_NODE)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(comp.compiled().stats().n_states, 1);
    assert_eq!(node.compiled().stats().n_states, 1, "one state, not two");
    let spec = SimSpec {
        t_end: 1.0,
        interval: Some(0.01),
        rtol: 1e-8,
        atol_scale: 1e-10,
        ..SimSpec::default()
    };
    let a = comp.simulate(&comp.params(), &spec).unwrap_or_else(|e| panic!("{e}"));
    let b = node.simulate(&node.params(), &spec).unwrap_or_else(|e| panic!("{e}"));
    let (v1a, v2a) = (a.series("c.p.v").unwrap(), a.series("c.n.v").unwrap());
    let (v1b, v2b) = (b.series("v1").unwrap(), b.series("v2").unwrap());
    assert_eq!(v1a.len(), v1b.len());
    let mut worst = 0.0f64;
    for k in 0..v1a.len() {
        worst = worst.max((v1a[k] - v1b[k]).abs()).max((v2a[k] - v2b[k]).abs());
    }
    // Both are integrated at rtol 1e-8 on a 10 V signal.
    assert!(worst < 1e-5, "largest node-voltage difference {worst} V");
    // And they move: the capacitor charges.
    assert!(v2a.iter().fold(0.0f64, |m, x| m.max(x.abs())) > 1.0);
}

#[test]
fn deliberately_singular_model_is_rejected_naming_its_block() {
    let text = r#"
[kirchhoff]
version = 1
[system]
name = "singular"
variables.x = { unit = "s", start = 1.0 }
variables.y = { unit = "s", start = 2.0 }
equations = ['x + y = time', '2 * x + 2 * y = 1']
"#;
    let mut session = Session::new();
    let Err(err) = session.compile_str(here("singular.toml"), text) else {
        panic!("a singular model compiled");
    };
    let msg = err.to_string();
    assert!(msg.contains("codegen::E007"), "{msg}");
    assert!(
        msg.contains("`x + y = time`") && msg.contains("`x`") && msg.contains("`y`"),
        "{msg}"
    );
    // The rendered diagnostic points into the file at the equations.
    assert!(msg.contains("singular.toml:"), "{msg}");
}
