//! A `RealOutput` driving a `RealInput` end to end: the connection compiles
//! and the signal reaches the integrator.

use kirchhoff::{Session, SimSpec};
use std::path::PathBuf;

#[test]
fn constant_through_gain_into_integrator() {
    let text = r#"
[kirchhoff]
version = 1
uses = ["../../components/control.toml"]
[system]
name = "signals"
instances.c = { type = "Constant", k = 2.0 }
instances.g = { type = "Gain", k = 3.0 }
instances.i = { type = "Integrator", k = 0.5, y_start = 1.0 }
connect = [["c.y", "g.u"], ["g.y", "i.u"]]
"#;
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("systems/examples/signals.toml");
    let mut session = Session::new();
    let model = session.compile_str(&path, text).unwrap_or_else(|e| panic!("{e}"));
    let spec = SimSpec {
        t_end: 2.0,
        interval: Some(1.0),
        ..SimSpec::default()
    };
    let out = model.simulate(&model.params(), &spec).unwrap_or_else(|e| panic!("{e}"));
    // y(t) = y_start + k * (2 * 3) * t = 1 + 3 t.
    let y = out.final_value("i.y.u").unwrap();
    assert!((y - 7.0).abs() < 1e-6, "i.y.u(2) = {y}");
}
