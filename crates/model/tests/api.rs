//! The public API: load_str with relative `uses`, source map positions,
//! rendering, external functions, tables, inputs, flow signs, deep connection
//! ends, nested `for` blocks and `when` inside `for`.

use kirchhoff_dae::{Dimension, EquationKind, Expr, ExternalFunction, FunctionRegistry, TableData};
use kirchhoff_model::Frontend;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn load(text: &str) -> Result<kirchhoff_dae::FlatDae, (Vec<kirchhoff_dae::Diagnostic>, String)> {
    let mut fe = Frontend::new(FunctionRegistry::new());
    let path = root().join("systems/examples/virtual.toml");
    fe.load_str(&path, text).map_err(|d| {
        let r = kirchhoff_syntax::render_plain(&d, fe.sources());
        (d, r)
    })
}

const HEAD: &str = "[kirchhoff]\nversion = 1\nuses = [\"../../components/examples/thermal.toml\"]\n";

#[test]
fn features_example_tables_inputs_and_units() {
    let mut fe = Frontend::new(FunctionRegistry::new());
    let dae = fe.load_file(&root().join("systems/examples/features.toml")).unwrap();
    assert_eq!(dae.balance().0, dae.balance().1);
    let speed = dae.tables.iter().find(|t| t.name == "speed").unwrap();
    let TableData::OneD { x, values } = &speed.data else {
        panic!("1-D")
    };
    assert_eq!(x, &vec![0.0, 10.0, 20.0, 30.0]);
    // 36 km/h is 10 m/s.
    assert!((values[1] - 10.0).abs() < 1e-12);
    let power = dae.tables.iter().find(|t| t.name == "power").unwrap();
    let TableData::OneD { x, values } = &power.data else {
        panic!("1-D")
    };
    assert!((x[1] - 3600.0).abs() < 1e-9 && (values[1] - 1200.0).abs() < 1e-9);
    // An input is a variable bound to a parameter of the same name.
    let t_amb = dae.param_by_name("T_amb").unwrap();
    assert_eq!(dae.param(t_amb).value, Expr::Const(263.15));
    let v = dae.var_by_name("T_amb").unwrap();
    assert!(dae.var(v).input);
    assert!(dae
        .equations
        .iter()
        .any(|e| e.kind == EquationKind::Binding && e.lhs == Expr::Var(v) && e.rhs == Expr::Param(t_amb)));
    // Parameters stay runtime expressions.
    let c = dae.param_by_name("body.C").unwrap();
    assert!(matches!(dae.param(c).value, Expr::Binary(..)));
}

#[test]
fn source_map_and_render() {
    let text = format!("{HEAD}[system]\nname = \"s\"\ninstances.a = {{ type = \"HeatCapacitor\", C = 'x' }}\n");
    let mut fe = Frontend::new(FunctionRegistry::new());
    let path = root().join("systems/examples/virtual.toml");
    let d = fe.load_str(&path, &text).unwrap_err();
    assert_eq!(d[0].code, "model::E011");
    assert_eq!(fe.sources().line_col(d[0].span), (6, 46));
    assert!(fe.sources().path(d[0].span.source).ends_with("virtual.toml"));
    let r = kirchhoff_syntax::render_plain(&d, fe.sources());
    assert!(r.contains("virtual.toml:6:46"), "{r}");
    assert!(r.contains("error[model::E011]"), "{r}");
    assert!(!r.contains('\u{1b}'), "plain rendering has no colour codes");
    assert!(kirchhoff_syntax::render(&d, fe.sources(), true).contains('\u{1b}'));
}

struct Psat;

impl ExternalFunction for Psat {
    fn name(&self) -> &str {
        "psat"
    }
    fn arg_dims(&self) -> &[Dimension] {
        &[Dimension::TEMPERATURE]
    }
    fn result_dim(&self) -> Dimension {
        Dimension([-1, 1, -2, 0, 0, 0, 0])
    }
    fn eval(&self, args: &[f64]) -> f64 {
        args[0] * 1000.0
    }
    fn eval_grad(&self, args: &[f64], grad: &mut [f64]) -> f64 {
        grad[0] = 1000.0;
        self.eval(args)
    }
}

#[test]
fn external_functions_are_checked_and_named() {
    let mut reg = FunctionRegistry::new();
    reg.register(Arc::new(Psat));
    let comp = "[components.P]\nports.port = \"HeatPort\"\nvariables.p = { unit = \"bar\" }\nequations = ['p = psat(port.T)', 'port.Q_flow = 0']\n";
    let text = format!("{HEAD}{comp}[system]\nname = \"s\"\ninstances.a = \"P\"\n");
    let path = root().join("systems/examples/virtual.toml");
    let mut fe = Frontend::new(reg.clone());
    let dae = fe.load_str(&path, &text).unwrap();
    assert_eq!(dae.externals, vec!["psat".to_string()]);
    // Wrong argument dimension and wrong arity.
    let bad = text.replace("psat(port.T)", "psat(port.Q_flow)");
    let d = Frontend::new(reg.clone()).load_str(&path, &bad).unwrap_err();
    assert_eq!(d[0].code, "model::E007");
    let bad = text.replace("psat(port.T)", "psat(port.T, 1)");
    let d = Frontend::new(reg).load_str(&path, &bad).unwrap_err();
    assert_eq!(d[0].code, "model::E013");
    // Without the registry the name is unknown.
    assert_eq!(load(&text).unwrap_err().0[0].code, "model::E012");
}

#[test]
fn many_errors_at_once() {
    let comp =
        "[components.X]\nports.p = \"HeatPort\"\nequations = ['p.Q_flow = p.T', 'p.Q_flow = foo(1)', 'p.T = q']\n";
    let text = format!(
        "{HEAD}{comp}[system]\nname = \"s\"\ninstances.a = {{ type = \"X\", Z = 1 }}\ninstances.b = \"Nope\"\n"
    );
    let (d, r) = load(&text).unwrap_err();
    let codes: Vec<&str> = d.iter().map(|d| d.code.as_str()).collect();
    for c in [
        "model::E007",
        "model::E012",
        "model::E011",
        "model::E004",
        "model::E001",
    ] {
        assert!(codes.contains(&c), "missing {c} in\n{r}");
    }
}

#[test]
fn uses_resolve_relative_to_the_virtual_path() {
    let text = format!("{HEAD}[system]\nname = \"s\"\ninstances.a = \"HeatCapacitor\"\n");
    let mut fe = Frontend::new(FunctionRegistry::new());
    let d = fe.load_str(Path::new("/nonexistent/dir/sys.toml"), &text).unwrap_err();
    assert_eq!(d[0].code, "model::E025");
    assert!(load(&text).is_ok());
}

#[test]
fn flows_cross_two_composite_levels_with_inside_signs() {
    let comp = "[components.Outer]\nports.p = \"HeatPort\"\ninstances.r = { type = \"Rod\", N = 2 }\nconnect = [[\"p\", \"r.a\"]]\n";
    let text = format!(
        "{HEAD}{comp}[system]\nname = \"s\"\ninstances.o = \"Outer\"\ninstances.src = \"FixedTemperature\"\nconnect = [[\"src.port\", \"o.p\"]]\n"
    );
    let dae = load(&text).unwrap();
    assert_eq!(dae.balance().0, dae.balance().1);
    let flows: Vec<String> = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::ConnectFlow)
        .map(|e| kirchhoff_dae::print::ExprPrinter::new(&dae).to_string(&e.lhs))
        .collect();
    assert!(flows.contains(&"src.port.Q_flow + o.p.Q_flow".to_string()), "{flows:?}");
    assert!(flows.contains(&"-o.p.Q_flow + o.r.a.Q_flow".to_string()), "{flows:?}");
    assert!(
        flows.contains(&"-o.r.a.Q_flow + o.r.cap[1].port.Q_flow + o.r.cond[1].a.Q_flow".to_string()),
        "{flows:?}"
    );
    // The rod's far end is open: no heat passes.
    let open = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::UnconnectedFlow)
        .count();
    assert_eq!(open, 1);
}

#[test]
fn deep_ends_reach_ports_inside_composites() {
    // The system heats the middle capacitor of a rod inside a composite,
    // three levels down, and cools the rod's first capacitor two levels down.
    let comp = "[components.Outer]\nports.p = \"HeatPort\"\ninstances.r = { type = \"Rod\", N = 3 }\nconnect = [[\"p\", \"r.a\"]]\n";
    let text = format!(
        "{HEAD}{comp}[system]\nname = \"s\"\ninstances.o = \"Outer\"\ninstances.hot = {{ type = \"FixedTemperature\", T = 400.0 }}\n\
         instances.cold = {{ type = \"FixedTemperature\", T = 300.0 }}\n\
         connect = [[\"hot.port\", \"o.r.cap[2].port\"], [\"cold.port\", \"o.r.cap[1].port\"]]\n"
    );
    let dae = match load(&text) {
        Ok(d) => d,
        Err((_, r)) => panic!("{r}"),
    };
    assert_eq!(dae.balance().0, dae.balance().1);
    let pr = kirchhoff_dae::print::ExprPrinter::new(&dae);
    let flows: Vec<String> = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::ConnectFlow)
        .map(|e| pr.to_string(&e.lhs))
        .collect();
    // The middle capacitor's inner set (with both conductors) and the
    // system's set merged into one.
    let mid: Vec<&String> = flows.iter().filter(|f| f.contains("o.r.cap[2].port.Q_flow")).collect();
    assert_eq!(mid.len(), 1, "{flows:?}");
    for term in ["hot.port.Q_flow", "o.r.cond[1].b.Q_flow", "o.r.cond[2].a.Q_flow"] {
        assert!(mid[0].contains(term), "{term} missing in {}", mid[0]);
    }
    // The first capacitor's set also holds the rod's port `a`, from inside.
    let first: Vec<&String> = flows.iter().filter(|f| f.contains("o.r.cap[1].port.Q_flow")).collect();
    assert_eq!(first.len(), 1, "{flows:?}");
    assert!(
        first[0].contains("cold.port.Q_flow") && first[0].contains("- o.r.a.Q_flow"),
        "{}",
        first[0]
    );
    // The potentials of the deep ends are tied to the sources.
    let pots: Vec<String> = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::ConnectPotential)
        .map(|e| format!("{} = {}", pr.to_string(&e.lhs), pr.to_string(&e.rhs)))
        .collect();
    assert!(pots.iter().any(|p| p.contains("hot.port.T")), "{pots:?}");
}

#[test]
fn deep_ends_report_unknown_ports_and_missing_indices() {
    let bad = |end: &str| {
        let text = format!(
            "{HEAD}[system]\nname = \"s\"\ninstances.r = {{ type = \"Rod\", N = 3 }}\ninstances.hot = \"FixedTemperature\"\n\
             connect = [[\"hot.port\", \"{end}\"]]\n"
        );
        let (d, r) = load(&text).expect_err("must fail");
        (d.iter().map(|d| d.code.clone()).collect::<Vec<_>>(), r)
    };
    let (codes, r) = bad("r.cap[2].nope");
    assert!(codes.contains(&"model::E003".to_string()), "{r}");
    assert!(r.contains("available ports: port"), "{r}");
    let (codes, r) = bad("r.cap.port");
    assert!(codes.contains(&"model::E036".to_string()), "{r}");
    let (codes, r) = bad("r.cap[7].port");
    assert!(codes.contains(&"model::E024".to_string()), "{r}");
    let (codes, r) = bad("r.N.port");
    assert!(codes.contains(&"model::E030".to_string()), "{r}");
}

const GRID: &str = r#"
[components.Grid]
doc = "N rows of M capacitors, each row a chain; every capacitor is reset when too hot."
ports.a = "HeatPort"
parameters.N = { default = 2, structural = true }
parameters.M = { default = 3, structural = true }
parameters.T_max = { unit = "K", default = 400.0 }
instances.cap = { type = "HeatCapacitor", count = 'N * M' }
instances.cond = { type = "ThermalConductor", count = 'N * (M - 1)' }

[[components.Grid.for]]
range = 'i in 1:N'
connect = [["a", "cap[(i - 1) * M + 1].port"]]
[[components.Grid.for.for]]
range = 'j in 1:M-1'
connect = [
  ["cap[(i - 1) * M + j].port", "cond[(i - 1) * (M - 1) + j].a"],
  ["cond[(i - 1) * (M - 1) + j].b", "cap[(i - 1) * M + j + 1].port"],
]
[[components.Grid.for.for.when]]
condition = 'cap[(i - 1) * M + j].T > T_max'
do = ['reinit(cap[(i - 1) * M + j].T, T_max - i - j)']
"#;

#[test]
fn nested_for_blocks_and_when_inside_for() {
    let text = format!(
        "{HEAD}{GRID}[system]\nname = \"s\"\ninstances.g = {{ type = \"Grid\", N = 3, M = 4 }}\n\
         instances.src = {{ type = \"FixedTemperature\", T = 350.0 }}\nconnect = [[\"src.port\", \"g.a\"]]\n"
    );
    let dae = match load(&text) {
        Ok(d) => d,
        Err((_, r)) => panic!("{r}"),
    };
    assert_eq!(dae.balance().0, dae.balance().1);
    let pr = kirchhoff_dae::print::ExprPrinter::new(&dae);
    let flows: Vec<String> = dae
        .equations
        .iter()
        .filter(|e| e.kind == EquationKind::ConnectFlow)
        .map(|e| pr.to_string(&e.lhs))
        .collect();
    // Row 2 runs from cap[5] to cap[8] through cond[4..6].
    assert!(
        flows
            .iter()
            .any(|f| f == "g.cond[4].b.Q_flow + g.cap[6].port.Q_flow + g.cond[5].a.Q_flow"),
        "{flows:?}"
    );
    assert!(
        flows.iter().any(|f| f == "g.cond[6].b.Q_flow + g.cap[8].port.Q_flow"),
        "{flows:?}"
    );
    // The three row heads share the grid's port.
    let head = flows.iter().find(|f| f.contains("-g.a.Q_flow")).unwrap();
    for c in ["g.cap[1]", "g.cap[5]", "g.cap[9]"] {
        assert!(head.contains(c), "{head}");
    }
    // One reset per conductor position (j < M), with both indices evaluated.
    assert_eq!(dae.whens.len(), 3 * 3);
    let whens: Vec<String> = dae
        .whens
        .iter()
        .map(|w| format!("{} | {:?}", pr.to_string(&w.condition), w.actions.len()))
        .collect();
    assert!(whens.iter().any(|w| w.starts_with("g.cap[7].T > g.T_max")), "{whens:?}");
    let last = dae.whens.last().unwrap();
    let kirchhoff_dae::WhenAction::Reinit { value, .. } = &last.actions[0] else {
        panic!("a reinit")
    };
    assert_eq!(pr.to_string(value), "g.T_max - 3.0 - 3.0");
}

#[test]
fn for_blocks_nest_at_most_four_deep() {
    let mut comp = String::from("[components.D]\nports.p = \"HeatPort\"\nequations = ['p.Q_flow = 0']\n");
    let mut key = String::from("components.D.for");
    for k in 0..5 {
        comp.push_str(&format!("[[{key}]]\nrange = 'i{k} in 1:1'\n"));
        key.push_str(".for");
    }
    let text = format!("{HEAD}{comp}[system]\nname = \"s\"\ninstances.d = \"D\"\n");
    let (d, r) = load(&text).expect_err("too deep");
    assert!(d.iter().any(|d| d.code == "model::E039"), "{r}");
    assert!(r.contains("i4 in 1:1"), "the error points at the fifth range:\n{r}");
}

#[test]
fn warnings_are_kept_apart_from_errors() {
    let comp = "[components.W]\nports.port = \"HeatPort\"\nvariables.T = { unit = \"K\", fixed = true }\nequations = ['T = port.T', 'port.Q_flow = 0']\n";
    let text = format!("{HEAD}{comp}[system]\nname = \"s\"\ninstances.a = \"W\"\ninstances.b = \"W\"\n");
    let mut fe = Frontend::new(FunctionRegistry::new());
    let path = root().join("systems/examples/virtual.toml");
    assert!(fe.load_str(&path, &text).is_ok());
    // One warning per declaration, not per instance.
    assert_eq!(fe.warnings().len(), 1);
    assert_eq!(fe.warnings()[0].code, "model::W001");
    assert!(!fe.warnings()[0].is_error());
}

#[test]
fn built_in_constants_have_values_and_units_and_declarations_shadow_them() {
    let text = r#"[kirchhoff]
version = 1
[system]
name = "s"
parameters.L = { unit = "m", default = 2.0 }
parameters.T0 = { unit = "s", default = 'pi * sqrt(L / g_n)' }
parameters.e = { unit = "1", default = 0.5 }
variables.x = { unit = "1", start = 0.0 }
equations = ['x = 2 * pi + e']
"#;
    let dae = load(text).unwrap_or_else(|(_, r)| panic!("{r}"));
    let pr = kirchhoff_dae::print::ExprPrinter::new(&dae);
    let t0 = dae.param_by_name("T0").unwrap();
    let v = pr.to_string(&dae.param(t0).value);
    assert!(v.contains("3.14159265358979") && v.contains("9.80665"), "{v}");
    // `e` is the parameter, not Euler's number.
    let eq = &dae.equations[0];
    assert_eq!(
        pr.to_string(&eq.rhs),
        format!("2.0 * {} + e", kirchhoff_dae::print::fmt_f64(std::f64::consts::PI))
    );
    // g_n is an acceleration: adding it to a length is a unit error.
    let bad = text.replace("'x = 2 * pi + e'", "'x = g_n + L'");
    let (d, r) = load(&bad).expect_err("unit mismatch");
    assert!(d.iter().any(|d| d.code == "model::E007"), "{r}");
}

#[test]
fn connector_variables_take_start_values_from_the_connector_and_the_instance() {
    let text = r#"[kirchhoff]
version = 1
[connectors.Port]
potential.p = { unit = "bar", start = 2.0 }
flow.m = { unit = "kg/s" }
[components.Tank]
ports.a = "Port"
parameters.k = { unit = "kg/(s*Pa)", default = 1e-6 }
equations = ['a.m = k * a.p']
[components.Source]
ports.b = "Port"
equations = ['b.p = 3e5']
[system]
name = "s"
instances.t1 = "Tank"
instances.t2 = { type = "Tank", a.p.start = { value = 1.5, unit = "bar" } }
instances.t3 = { type = "Tank", a.m.start = 0.25 }
instances.s = "Source"
connect = [["t1.a", "s.b"], ["t2.a", "t3.a"]]
"#;
    let dae = load(text).unwrap_or_else(|(_, r)| panic!("{r}"));
    let start = |n: &str| dae.var(dae.var_by_name(n).unwrap()).start.clone();
    assert_eq!(start("t1.a.p"), Some(Expr::Const(2e5)));
    assert_eq!(start("t2.a.p"), Some(Expr::Const(1.5e5)));
    assert_eq!(start("t3.a.m"), Some(Expr::Const(0.25)));
    assert_eq!(start("t1.a.m"), None);
    let bad = text.replace("a.m.start = 0.25", "a.q.start = 0.25");
    let (d, r) = load(&bad).expect_err("unknown port variable");
    assert!(d.iter().any(|d| d.code == "model::E004"), "{r}");
    assert!(r.contains("port `a` has no variable `q`"), "{r}");
}
