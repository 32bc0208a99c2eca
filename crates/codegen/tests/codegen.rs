//! Compiled models against finite differences, serde, parameters and events.

use kirchhoff_analysis::testing::{dims, DaeBuilder};
use kirchhoff_codegen::{compile_dae, CompiledModel, EvalError, EventMode, System};
use kirchhoff_dae::{Dimension, ExternalFunction, Extrapolation, FlatDae, FunctionRegistry, Interpolation};
use std::sync::Arc;

/// `f(x, y) = x * sin(y) + x^2 / (1 + y^2)` with exact partials.
struct TestFn {
    dims: Vec<Dimension>,
}

impl ExternalFunction for TestFn {
    fn name(&self) -> &str {
        "testfn"
    }
    fn arg_dims(&self) -> &[Dimension] {
        &self.dims
    }
    fn result_dim(&self) -> Dimension {
        Dimension::NONE
    }
    fn eval(&self, a: &[f64]) -> f64 {
        a[0] * a[1].sin() + a[0] * a[0] / (1.0 + a[1] * a[1])
    }
    fn eval_grad(&self, a: &[f64], g: &mut [f64]) -> f64 {
        let (x, y) = (a[0], a[1]);
        let q = 1.0 + y * y;
        g[0] = y.sin() + 2.0 * x / q;
        g[1] = x * y.cos() - x * x * 2.0 * y / (q * q);
        self.eval(a)
    }
}

fn registry() -> FunctionRegistry {
    let mut r = FunctionRegistry::new();
    r.register(Arc::new(TestFn { dims: dims(2) }));
    r
}

fn compiled(dae: &FlatDae) -> CompiledModel {
    match compile_dae(dae, &registry()) {
        Ok(m) => m,
        Err(d) => panic!("compile failed: {d:#?}"),
    }
}

/// Compares the compiled Jacobian with central differences at `y`.
fn check_jacobian(m: &CompiledModel, y: &[f64]) {
    let n = m.n();
    let p = m.default_params();
    let (mut y0, mut d) = (vec![0.0; n], vec![0.0; m.n_discrete()]);
    m.start(&p, &mut y0, &mut d);
    let mut ws = m.workspace();
    let pat = m.jacobian_pattern().clone();
    let mut vals = vec![0.0; pat.nnz()];
    m.jacobian(0.3, y, &d, &p, &mut ws, &mut vals).unwrap();
    let mut dense = vec![0.0; n * n];
    for j in 0..n {
        for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
            dense[pat.row_idx[k] * n + j] = vals[k];
        }
    }
    let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
    for j in 0..n {
        let h = 1e-6 * (1.0 + y[j].abs());
        let mut yp = y.to_vec();
        yp[j] += h;
        let mut ym = y.to_vec();
        ym[j] -= h;
        m.rhs(0.3, &yp, &d, &p, &mut ws, &mut fp).unwrap();
        m.rhs(0.3, &ym, &d, &p, &mut ws, &mut fm).unwrap();
        for i in 0..n {
            let fd = (fp[i] - fm[i]) / (2.0 * h);
            let an = dense[i * n + j];
            let scale = 1.0 + fd.abs().max(an.abs());
            assert!(
                (fd - an).abs() <= 1e-6 * scale,
                "d f[{i}] ({}) / d y[{j}] ({}): analytic {an}, finite difference {fd}",
                m.y_names()[i],
                m.y_names()[j]
            );
        }
    }
}

fn nonlinear_loop() -> FlatDae {
    let mut b = DaeBuilder::new("loop");
    b.param("k", 0.7);
    b.state("x", 1.0);
    b.state("z", 0.5);
    for n in ["a", "bb", "c"] {
        b.guess(n, 1.0);
    }
    b.eq("a = x + exp(-c)");
    b.eq("bb = 2 * a - c * z");
    b.eq("c = sqrt(1 + bb * bb) - 0.5 * a");
    b.eq("der(x) = -k * c + tanh(z)");
    b.eq("der(z) = log(1 + x * x) - z ^ 3 / (1 + a ^ 2) + atan2(x, 2)");
    b.build()
}

fn tables_and_externals() -> FlatDae {
    let mut b = DaeBuilder::new("tabext");
    b.table1(
        "lin",
        &[0.0, 1.0, 2.5, 4.0],
        &[1.0, 3.0, 2.0, 5.0],
        Interpolation::Linear,
        Extrapolation::Linear,
    );
    b.table1(
        "held",
        &[0.0, 1.0, 2.0],
        &[0.0, 2.0, 1.0],
        Interpolation::Linear,
        Extrapolation::Hold,
    );
    b.table2(
        "map",
        &[0.0, 1.0, 3.0],
        &[-1.0, 0.0, 2.0],
        &[1.0, 2.0, 0.5, 3.0, 1.5, 2.5, 0.0, 4.0, 1.0],
        Extrapolation::Linear,
    );
    b.state("x", 0.4);
    b.state("w", 1.3);
    b.var("u");
    b.var("q");
    b.eq("u = lin(x + w) * held(w)");
    b.eq("q = map(x, w - 1) + testfn(u, x)");
    b.eq("der(x) = -q / (1 + x * x)");
    b.eq("der(w) = u - w * testfn(w, q)");
    b.build()
}

fn implicit_derivative() -> FlatDae {
    let mut b = DaeBuilder::new("implicit");
    b.state("x", 0.5);
    b.state("v", -0.2);
    b.eq("der(x) + 0.1 * exp(der(x)) = -x + v");
    b.eq("der(v) = -x * der(x)");
    b.build()
}

#[test]
fn jacobian_matches_finite_differences_on_torn_loop() {
    let m = compiled(&nonlinear_loop());
    assert_eq!(m.stats().n_algebraic, 1, "one tear variable");
    check_jacobian(&m, &[0.8, 0.3, 1.1]);
    check_jacobian(&m, &[-0.4, 1.7, 0.2]);
}

#[test]
fn jacobian_matches_finite_differences_with_tables_and_externals() {
    let m = compiled(&tables_and_externals());
    // Points inside segments, in the hold region and in the extrapolated region.
    check_jacobian(&m, &[0.4, 1.3]);
    check_jacobian(&m, &[2.2, 2.7]);
    check_jacobian(&m, &[-0.7, 0.35]);
}

#[test]
fn jacobian_matches_finite_differences_with_implicit_derivative() {
    let m = compiled(&implicit_derivative());
    assert_eq!(m.n(), 3);
    assert_eq!(m.differential(), &[true, true, false]);
    check_jacobian(&m, &[0.5, -0.2, 0.3]);
}

#[test]
fn serde_round_trip_gives_identical_rhs() {
    for dae in [nonlinear_loop(), tables_and_externals(), implicit_derivative()] {
        let m = compiled(&dae);
        let json = serde_json::to_string(&m).unwrap();
        let mut back: CompiledModel = serde_json::from_str(&json).unwrap();
        back.bind(&registry()).unwrap();
        let p = m.default_params();
        assert_eq!(p, back.default_params());
        let n = m.n();
        let (mut y, mut d) = (vec![0.0; n], vec![0.0; m.n_discrete()]);
        m.start(&p, &mut y, &mut d);
        for (i, yi) in y.iter_mut().enumerate() {
            *yi += 0.1 * i as f64;
        }
        let (mut f1, mut f2) = (vec![0.0; n], vec![0.0; n]);
        m.rhs(0.2, &y, &d, &p, &mut m.workspace(), &mut f1).unwrap();
        back.rhs(0.2, &y, &d, &p, &mut back.workspace(), &mut f2).unwrap();
        assert_eq!(f1, f2);
    }
}

#[test]
fn unbound_external_is_an_error() {
    let m = compiled(&tables_and_externals());
    let json = serde_json::to_string(&m).unwrap();
    let mut back: CompiledModel = serde_json::from_str(&json).unwrap();
    let (y, d, p) = (vec![0.4, 1.3], vec![], back.default_params());
    let mut f = vec![0.0; 2];
    let err = back.rhs(0.0, &y, &d, &p, &mut back.workspace(), &mut f).unwrap_err();
    assert!(matches!(err, EvalError::External { ref function, .. } if function == "testfn"));
    let errs = back.bind(&FunctionRegistry::new()).unwrap_err();
    assert_eq!(errs[0].code, "codegen::E002");
}

#[test]
fn dependent_parameters_follow_and_tables_change_at_runtime() {
    let mut b = DaeBuilder::new("params");
    b.param("a", 2.0);
    b.param_text("b", "3 * a + 1");
    b.param_text("c", "b / a");
    b.table1(
        "sched",
        &[0.0, 1.0],
        &[10.0, 20.0],
        Interpolation::Linear,
        Extrapolation::Hold,
    );
    b.state("x", 0.0);
    b.eq("der(x) = c + sched(time)");
    let dae = b.build();
    let m = compiled(&dae);
    let mut ps = m.params();
    assert_eq!(ps.get("b"), Some(7.0));
    assert_eq!(ps.get("c"), Some(3.5));
    ps.set("a", 1.0).unwrap();
    assert_eq!(ps.get("b"), Some(4.0));
    assert_eq!(ps.get("c"), Some(4.0));
    let mut ws = m.workspace();
    let mut f = [0.0];
    m.rhs(0.5, &[0.0], &[], ps.as_slice(), &mut ws, &mut f).unwrap();
    assert!((f[0] - (4.0 + 15.0)).abs() < 1e-12);
    ps.set_table("sched", &[0.0, 2.0], &[0.0, 4.0]).unwrap();
    m.rhs(0.5, &[0.0], &[], ps.as_slice(), &mut ws, &mut f).unwrap();
    assert!((f[0] - (4.0 + 1.0)).abs() < 1e-12);
    assert!(ps.set_table("sched", &[0.0, 1.0, 2.0], &[0.0, 1.0, 2.0]).is_err());
    assert!(ps.set("nope", 1.0).is_err());
}

#[test]
fn parameter_cycle_is_a_diagnostic() {
    let mut b = DaeBuilder::new("cycle");
    let pa = b.param("a", 0.0);
    b.param_text("b", "a + 1");
    b.state("x", 0.0);
    b.eq("der(x) = b");
    let mut dae = b.build();
    dae.parameters[pa.index()].value = kirchhoff_dae::Expr::binary(
        kirchhoff_dae::BinOp::Mul,
        kirchhoff_dae::Expr::Param(kirchhoff_dae::ParamId(1)),
        kirchhoff_dae::Expr::Const(2.0),
    );
    let errs = compile_dae(&dae, &registry()).unwrap_err();
    assert_eq!(errs[0].code, "codegen::E001");
    assert!(errs[0].message.contains("`a`") && errs[0].message.contains("`b`"));
}

#[test]
fn outputs_include_eliminated_variables_and_derivatives() {
    let mut b = DaeBuilder::new("two");
    b.param("C", 2.0);
    b.param("G", 0.5);
    b.state("T1", 350.0);
    b.var("p1.T");
    b.var("p1.Q");
    b.state("T2", 300.0);
    b.var("p2.T");
    b.var("p2.Q");
    b.eq("T1 = p1.T");
    b.eq("C * der(T1) = p1.Q");
    b.eq("T2 = p2.T");
    b.eq("C * der(T2) = p2.Q");
    b.eq("p1.Q = G * (p2.T - p1.T)");
    b.eq("p1.Q + p2.Q = 0");
    let m = compiled(&b.build());
    let names = m.output_names().to_vec();
    assert_eq!(
        names,
        ["T1", "p1.T", "p1.Q", "T2", "p2.T", "p2.Q", "der(T1)", "der(T2)"]
    );
    let p = m.default_params();
    let mut out = vec![0.0; names.len()];
    m.outputs(0.0, &[350.0, 300.0], &[], &p, &mut m.workspace(), &mut out)
        .unwrap();
    assert_eq!(out[1], 350.0);
    assert!((out[2] - (-25.0)).abs() < 1e-12);
    assert!((out[5] - 25.0).abs() < 1e-12);
    assert!((out[6] - (-12.5)).abs() < 1e-12);
    let s = m.stats();
    assert_eq!((s.n_states, s.n_algebraic, s.n_eliminated), (2, 0, 3));
}

#[test]
fn non_finite_value_names_the_variable() {
    let mut b = DaeBuilder::new("nan");
    b.state("x", 1.0);
    b.var("y");
    b.eq("y = sqrt(x - 2)");
    b.eq("der(x) = y");
    let m = compiled(&b.build());
    let err = m
        .rhs(0.0, &[1.0], &[], &m.default_params(), &mut m.workspace(), &mut [0.0])
        .unwrap_err();
    let EvalError::NonFinite { variable, time, origin } = err else {
        panic!("not NonFinite: {err}");
    };
    assert_eq!((variable.as_str(), time), ("y", 0.0));
    // Traced back to the sqrt and its equation.
    let o = origin.expect("an origin");
    assert_eq!(o.kind, kirchhoff_codegen::OriginKind::Domain);
    assert_eq!(o.cause, "sqrt of a negative argument (-1.0)");
    assert_eq!(o.equation.as_deref(), Some("y = sqrt(x - 2.0)"));
}

#[test]
fn bouncing_ball_events_with_hysteresis() {
    let mut b = DaeBuilder::new("ball");
    b.state("h", 1.0);
    b.state("v", 0.0);
    b.discrete("bounces", 0.0);
    b.var("a");
    b.eq("der(h) = v");
    b.eq("der(v) = a");
    b.eq("a = if h > 0.5 then -9.81 else -9.0");
    b.when("h < 0", &[("bounces", "pre(bounces) + 1")], &[("v", "-0.8 * v")]);
    let m = compiled(&b.build());
    assert_eq!(m.n_roots(), 2);
    // d = [bounces, rel(h > 0.5), rel(h < 0), when condition].
    assert_eq!(m.n_discrete(), 4);
    let p = m.default_params();
    let (mut y, mut d) = (vec![0.0; 2], vec![0.0; 4]);
    m.start(&p, &mut y, &mut d);
    let mut ws = m.workspace();
    let pre = d.clone();
    assert!(m
        .update_discrete(EventMode::Initial, 0.0, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    assert_eq!(d, [0.0, 1.0, 0.0, 0.0]);
    assert!(!m
        .update_discrete(EventMode::Initial, 0.0, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    // During integration the relation reads d: a jumps only at an event.
    let mut f = [0.0; 2];
    m.rhs(0.0, &[0.4, -3.0], &d, &p, &mut ws, &mut f).unwrap();
    assert_eq!(f[1], -9.81);
    // The root of `h > 0.5` (true) is g + h_eps: still positive just below 0.5.
    let mut r = [0.0; 2];
    m.roots(0.0, &[0.5 - 1e-12, -3.0], &d, &p, &mut ws, &mut r).unwrap();
    assert!(r[0] > 0.0);
    m.roots(0.0, &[0.5 - 1e-6, -3.0], &d, &p, &mut ws, &mut r).unwrap();
    assert!(r[0] < 0.0);
    // Event at the located root of `g + h_eps` (h_eps = 1e-8 * (1 + 0.5 + 0.5)),
    // round-off just past it: the relation switches.
    let pre = d.clone();
    let mut y = [0.5 - 2e-8 - 1e-15, -3.0];
    assert!(m
        .update_discrete(EventMode::Event, 0.3, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    assert_eq!(d[1], 0.0);
    assert!(!m
        .update_discrete(EventMode::Event, 0.3, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    // Round-off around the switching point does not switch it back.
    let pre = d.clone();
    let mut y = [0.5 - 2e-8 + 1e-12, -3.0];
    assert!(!m
        .update_discrete(EventMode::Event, 0.31, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    // Ground contact: counter and reinit fire once.
    let pre = d.clone();
    let mut y = [-1e-14, -4.0];
    assert!(m
        .update_discrete(EventMode::Event, 0.5, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    assert_eq!(d[0], 1.0);
    assert!((y[1] - 3.2).abs() < 1e-12);
    assert!(!m
        .update_discrete(EventMode::Event, 0.5, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    assert_eq!(d[0], 1.0);
    assert!((y[1] - 3.2).abs() < 1e-12);
}

#[test]
fn time_table_with_constant_interpolation_reports_breakpoints() {
    let mut b = DaeBuilder::new("sched");
    b.table1(
        "u_sched",
        &[0.0, 10.0, 25.0],
        &[1.0, 2.0, 3.0],
        Interpolation::Constant,
        Extrapolation::Hold,
    );
    b.state("x", 0.0);
    b.eq("der(x) = u_sched(time)");
    let m = compiled(&b.build());
    let p = m.default_params();
    assert_eq!(m.next_time_event(0.0, &[], &p), Some(10.0));
    assert_eq!(m.next_time_event(10.0, &[], &p), Some(25.0));
    assert_eq!(m.next_time_event(25.0, &[], &p), None);
    let mut f = [0.0];
    let mut ws = m.workspace();
    m.rhs(10.0, &[0.0], &[], &p, &mut ws, &mut f).unwrap();
    assert_eq!(f[0], 2.0);
    m.rhs(9.999, &[0.0], &[], &p, &mut ws, &mut f).unwrap();
    assert_eq!(f[0], 1.0);
}

#[test]
fn initial_when_fires_only_at_start() {
    let mut b = DaeBuilder::new("init");
    b.param("k", 4.0);
    b.state("x", 1.0);
    b.discrete("m", 0.0);
    b.eq("der(x) = -m * x");
    b.when("initial()", &[("m", "k")], &[]);
    let m = compiled(&b.build());
    let p = m.default_params();
    let (mut y, mut d) = (vec![0.0; 1], vec![0.0; m.n_discrete()]);
    m.start(&p, &mut y, &mut d);
    let mut ws = m.workspace();
    let pre = d.clone();
    assert!(m
        .update_discrete(EventMode::Initial, 0.0, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap());
    assert_eq!(d[0], 4.0);
    let pre = d.clone();
    d[0] = 0.0;
    m.update_discrete(EventMode::Event, 1.0, &mut y, &pre, &mut d, &p, &mut ws)
        .unwrap();
    assert_eq!(d[0], 0.0, "initial() is false at later events");
}

#[test]
fn thermal_chain_compiles_to_the_expected_right_hand_side() {
    let n = 60;
    let dae = kirchhoff_analysis::testing::thermal_chain(n);
    let m = compiled(&dae);
    let s = m.stats();
    assert_eq!((s.n_states, s.n_algebraic), (n, 0));
    let p = m.default_params();
    let (mut y, mut d) = (vec![0.0; n], vec![]);
    m.start(&p, &mut y, &mut d);
    // A linear temperature profile: interior capacitors are in balance,
    // the ends lose or gain G * 1 K.
    let mut f = vec![0.0; n];
    m.rhs(0.0, &y, &d, &p, &mut m.workspace(), &mut f).unwrap();
    for (i, fi) in f.iter().enumerate() {
        let c = 1000.0 + i as f64;
        let want = if i == 0 {
            10.0 / c
        } else if i == n - 1 {
            -10.0 / c
        } else {
            0.0
        };
        assert!((fi - want).abs() < 1e-12, "der(c{i}.T) = {fi}, want {want}");
    }
    // Tridiagonal Jacobian.
    assert_eq!(m.jacobian_pattern().nnz(), 3 * n - 2);
    check_jacobian(&m, &y.iter().map(|t| t + (t * 0.37).sin()).collect::<Vec<_>>());
}

#[test]
fn discrete_entries_are_named() {
    let mut b = DaeBuilder::new("names");
    b.state("x", 1.0);
    b.guess("y", 0.0);
    b.discrete("n", 0.0);
    b.eq("der(x) = -x + n");
    b.eq("y = max(x, 0.5)");
    b.when("x < 0.2", &[("n", "pre(n) + 1")], &[]);
    let m = compiled(&b.build());
    assert_eq!(m.d_names(), ["n", "x >= 0.5", "x < 0.2", "when x < 0.2"]);
    assert_eq!(m.fixed(), [true]);
}

#[test]
fn rigidly_coupled_capacitors_after_index_reduction() {
    let mut b = DaeBuilder::new("rigid");
    b.param("C1", 1000.0);
    b.param("C2", 3000.0);
    b.param("G", 10.0);
    b.param("Tamb", 300.0);
    for (n, s) in [("a", Some(350.0)), ("b", None)] {
        match s {
            Some(t) => b.state(&format!("{n}.T"), t),
            None => b.var(&format!("{n}.T")),
        };
        b.var(&format!("{n}.port.T"));
        b.var(&format!("{n}.port.Q_flow"));
    }
    b.var("w.a.T");
    b.var("w.a.Q_flow");
    b.eq("a.T = a.port.T");
    b.eq("C1 * der(a.T) = a.port.Q_flow");
    b.eq("b.T = b.port.T");
    b.eq("C2 * der(b.T) = b.port.Q_flow");
    b.eq("w.a.Q_flow = G * (w.a.T - Tamb)");
    b.eq("a.port.T = b.port.T");
    b.eq("a.port.T = w.a.T");
    b.eq("a.port.Q_flow + b.port.Q_flow + w.a.Q_flow = 0");
    let m = compiled(&b.build());
    assert_eq!(m.y_names()[0], "a.T");
    assert_eq!(m.differential(), [true, false]);
    let p = m.default_params();
    let mut f = [0.0; 2];
    let mut ws = m.workspace();
    // Make the (linear) algebraic row consistent with one Newton step.
    let mut y = [350.0, 0.0];
    m.rhs(0.0, &y, &[], &p, &mut ws, &mut f).unwrap();
    let pat = m.jacobian_pattern().clone();
    let mut jv = vec![0.0; pat.nnz()];
    m.jacobian(0.0, &y, &[], &p, &mut ws, &mut jv).unwrap();
    let k = (pat.col_ptr[1]..pat.col_ptr[2]).find(|&k| pat.row_idx[k] == 1).unwrap();
    y[1] -= f[1] / jv[k];
    m.rhs(0.0, &y, &[], &p, &mut ws, &mut f).unwrap();
    assert!(f[1].abs() < 1e-9, "residual {}", f[1]);
    // (C1 + C2) der(T) = -G (T - Tamb): der(T) = -500 / 4000.
    assert!((f[0] + 0.125).abs() < 1e-12, "der(a.T) = {}", f[0]);
    check_jacobian(&m, &[350.0, 0.3]);
    // The dummy state is an output, equal to the state.
    let mut out = vec![0.0; m.output_names().len()];
    m.outputs(0.0, &y, &[], &p, &mut ws, &mut out).unwrap();
    let at = |name: &str| out[m.output_names().iter().position(|n| n == name).unwrap()];
    assert_eq!(at("b.T"), 350.0);
    assert!((at("der(b.T)") + 0.125).abs() < 1e-12);
}

#[test]
fn empty_and_purely_algebraic_models_compile() {
    let m = compiled(&DaeBuilder::new("empty").build());
    assert_eq!((m.n(), m.n_discrete(), m.n_roots()), (0, 0, 0));
    let mut b = DaeBuilder::new("alg");
    b.param("k", 3.0);
    b.var("u");
    b.var("w");
    b.eq("u = k * time");
    b.eq("w = pre(u) + 1");
    let m = compiled(&b.build());
    assert_eq!(m.n(), 0);
    let mut out = [0.0; 2];
    m.outputs(2.0, &[], &[], &m.default_params(), &mut m.workspace(), &mut out)
        .unwrap();
    assert_eq!(out, [6.0, 7.0]);
}

#[test]
fn start_values_follow_parameters() {
    let mut b = DaeBuilder::new("start");
    b.param("T0", 280.0);
    let x = b.var("x");
    b.eq("der(x) = -x");
    let mut dae = b.build();
    dae.variables[x.index()].start = Some(kirchhoff_dae::Expr::Param(kirchhoff_dae::ParamId(0)));
    dae.variables[x.index()].fixed = true;
    let m = compiled(&dae);
    let mut ps = m.params();
    ps.set("T0", 300.0).unwrap();
    let mut y = [0.0];
    m.start(ps.as_slice(), &mut y, &mut []);
    assert_eq!(y, [300.0]);
    // The nominal comes from the default start value.
    assert_eq!(m.nominal(), [280.0]);
}

#[test]
fn numerically_singular_block_is_named_at_compile_time() {
    let mut b = DaeBuilder::new("singular");
    b.guess("x", 1.0);
    b.guess("y", 2.0);
    let e1 = b.eq("x + y = sin(time)");
    let e2 = b.eq("2 * x + 2 * y = 1");
    let dae = b.build();
    let err = compile_dae(&dae, &registry()).unwrap_err();
    assert_eq!(err.len(), 1, "{err:?}");
    let d = &err[0];
    assert_eq!(d.code, "codegen::E007");
    assert!(d.message.contains("`x + y = sin(time)`"), "{}", d.message);
    assert!(d.message.contains("`2.0 * x + 2.0 * y = 1.0`"), "{}", d.message);
    assert!(d.message.contains("`x`") && d.message.contains("`y`"), "{}", d.message);
    let spans: Vec<_> = std::iter::once(d.span).chain(d.labels.iter().map(|l| l.span)).collect();
    for s in [
        dae.equations[e1].span,
        dae.equations[e2].span,
        dae.var(kirchhoff_dae::VarId(0)).span,
    ] {
        assert!(spans.contains(&s), "{s:?} not pointed at");
    }
}

#[test]
fn block_singular_only_at_its_start_value_is_not_reported() {
    // d/dx (x^3) vanishes at the start guess x = 0 only; Newton leaves it.
    let mut b = DaeBuilder::new("fold");
    b.guess("x", 0.0);
    b.eq("x ^ 3 = 2");
    compiled(&b.build());
}
