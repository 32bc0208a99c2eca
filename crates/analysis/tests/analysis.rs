//! Structural analysis on small hand-built models.

use kirchhoff_analysis::testing::DaeBuilder;
use kirchhoff_analysis::{analyse, blt_text, dae_text, Block, CExpr, CausalModel, Unknown};
use kirchhoff_dae::{BinOp, Builtin, EquationKind, FlatDae, VarId};
use std::collections::HashMap;

/// Two capacitors and a conductor, flattened as the front end would.
fn two_masses() -> FlatDae {
    let mut b = DaeBuilder::new("two_masses");
    for n in ["hot.C", "cold.C", "wall.G"] {
        b.param(n, 1.0);
    }
    b.state("hot.T", 373.15);
    b.var("hot.port.T");
    b.var("hot.port.Q_flow");
    b.state("cold.T", 293.15);
    b.var("cold.port.T");
    b.var("cold.port.Q_flow");
    for n in ["wall.a.T", "wall.a.Q_flow", "wall.b.T", "wall.b.Q_flow"] {
        b.var(n);
    }
    b.eq("hot.T = hot.port.T");
    b.eq("hot.C * der(hot.T) = hot.port.Q_flow");
    b.eq("cold.T = cold.port.T");
    b.eq("cold.C * der(cold.T) = cold.port.Q_flow");
    b.eq("wall.a.Q_flow = wall.G * (wall.a.T - wall.b.T)");
    b.eq("wall.a.Q_flow + wall.b.Q_flow = 0");
    b.eq_kind("hot.port.T = wall.a.T", EquationKind::ConnectPotential);
    b.eq_kind("hot.port.Q_flow + wall.a.Q_flow = 0", EquationKind::ConnectFlow);
    b.eq_kind("wall.b.T = cold.port.T", EquationKind::ConnectPotential);
    b.eq_kind("wall.b.Q_flow + cold.port.Q_flow = 0", EquationKind::ConnectFlow);
    b.build()
}

fn codes(r: Result<CausalModel, Vec<kirchhoff_dae::Diagnostic>>) -> Vec<String> {
    match r {
        Ok(_) => vec![],
        Err(d) => d.into_iter().map(|d| d.code).collect(),
    }
}

#[test]
fn two_masses_aliases_and_blt() {
    let dae = two_masses();
    let cm = analyse(&dae).expect("analysis succeeds");
    assert_eq!(cm.states.len(), 2);
    assert!(cm.algebraics.is_empty());
    // Every port variable but one flow is an alias of a state or of that flow.
    assert_eq!(cm.aliases.len(), 7);
    assert_eq!(cm.n_equations, 3);
    assert!(cm.blocks.iter().all(|b| matches!(b, Block::Explicit(_))));
    insta::assert_snapshot!("two_masses_dae", dae_text(&cm, &dae));
    insta::assert_snapshot!("two_masses_blt", blt_text(&cm, &dae));
}

#[test]
fn alias_prefers_fixed_start_and_warns_on_conflict() {
    let mut b = DaeBuilder::new("m");
    b.guess("a", 1.0);
    b.state("b", 2.0);
    b.var("c");
    b.eq("a = b");
    b.eq("c = -a");
    b.eq("c = time");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    // `b` has the fixed start, so `a` is eliminated in its favour.
    let a = dae.var_by_name("a").unwrap();
    let kept = cm.aliases.iter().find(|x| x.var == a).unwrap();
    assert_eq!(
        kept.target,
        kirchhoff_analysis::AliasTarget::Var {
            var: dae.var_by_name("b").unwrap(),
            negated: false
        }
    );
    assert!(
        cm.warnings.iter().any(|w| w.code == "analysis::W001"),
        "{:?}",
        cm.warnings
    );
    // `c = -b` stays an alias with sign.
    let c = dae.var_by_name("c").unwrap();
    let ca = cm.aliases.iter().find(|x| x.var == c).unwrap();
    assert_eq!(
        ca.target,
        kirchhoff_analysis::AliasTarget::Var {
            var: dae.var_by_name("b").unwrap(),
            negated: true
        }
    );
}

#[test]
fn binding_to_parameter_is_eliminated() {
    let mut b = DaeBuilder::new("m");
    b.param("p", 3.0);
    b.state("x", 0.0);
    b.var("u");
    b.eq("u = -p");
    b.eq("der(x) = u");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    assert_eq!(cm.aliases.len(), 1);
    let Block::Explicit(a) = &cm.blocks[0] else {
        panic!("explicit expected")
    };
    assert_eq!(a.value, CExpr::Neg(Box::new(CExpr::Param(kirchhoff_dae::ParamId(0)))));
}

#[test]
fn under_determined_names_the_free_variables() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 0.0);
    b.var("u");
    b.var("w");
    b.eq("der(x) = u * w");
    b.eq("u = sin(w)");
    let dae = b.build();
    let err = analyse(&dae).unwrap_err();
    assert_eq!(err.len(), 1);
    assert_eq!(err[0].code, "analysis::E001");
    assert!(
        err[0].message.contains("`u`") && err[0].message.contains("`w`"),
        "{}",
        err[0].message
    );
}

#[test]
fn unused_variable_is_under_determined() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 0.0);
    b.var("orphan");
    b.eq("der(x) = 1");
    let dae = b.build();
    let err = analyse(&dae).unwrap_err();
    assert_eq!(err[0].code, "analysis::E001");
    assert!(err[0].message.contains("`orphan`"));
    assert_eq!(err[0].span, dae.variables[1].span);
}

#[test]
fn over_determined_names_the_equations() {
    let mut b = DaeBuilder::new("m");
    b.var("u");
    b.var("w");
    b.eq("u + w = 1");
    b.eq("u - 2 * w = 0");
    b.eq("u * w = 0.25");
    let dae = b.build();
    let err = analyse(&dae).unwrap_err();
    assert_eq!(codes(Err(err.clone())), vec!["analysis::E002"]);
    // All three equations are part of the over-determined set.
    assert_eq!(err[0].labels.len(), 2);
}

#[test]
fn constant_equation_is_over_determined() {
    let mut b = DaeBuilder::new("m");
    b.param("p", 1.0);
    b.var("u");
    b.eq("u = 2");
    b.eq("p = 1");
    let dae = b.build();
    let err = analyse(&dae).unwrap_err();
    assert_eq!(err[0].code, "analysis::E002");
    assert_eq!(err[0].span, dae.equations[1].span);
}

fn two_capacitors(constraint: &str) -> (FlatDae, usize) {
    let mut b = DaeBuilder::new("m");
    b.param("C1", 1.0);
    b.param("C2", 1.0);
    b.table1(
        "f",
        &[0.0, 1000.0],
        &[0.0, 1000.0],
        kirchhoff_dae::Interpolation::Linear,
        kirchhoff_dae::Extrapolation::Linear,
    );
    b.state("a.T", 300.0);
    b.var("a.port.T");
    b.var("a.port.Q_flow");
    b.state("b.T", 310.0);
    b.var("b.port.T");
    b.var("b.port.Q_flow");
    b.eq("a.T = a.port.T");
    b.eq("C1 * der(a.T) = a.port.Q_flow");
    b.eq("b.T = b.port.T");
    b.eq("C2 * der(b.T) = b.port.Q_flow");
    let c = b.eq_kind(constraint, EquationKind::ConnectPotential);
    b.eq_kind("a.port.Q_flow + b.port.Q_flow = 0", EquationKind::ConnectFlow);
    (b.build(), c)
}

#[test]
fn two_capacitors_directly_connected_are_index_reduced() {
    let (dae, _) = two_capacitors("a.port.T = b.port.T");
    let cm = analyse(&dae).expect("index reduction succeeds");
    assert_eq!(cm.states, vec![dae.var_by_name("a.T").unwrap()]);
    assert_eq!(cm.dummy_states, vec![dae.var_by_name("b.T").unwrap()]);
    assert_eq!(cm.differentiated.len(), 1);
    // Both starts are fixed and differ: the dummy's start is reported unused.
    assert!(cm.warnings.iter().any(|w| w.code == "analysis::W002"));
    insta::assert_snapshot!("two_capacitors_blt", blt_text(&cm, &dae));
}

#[test]
fn constraint_through_a_table_is_high_index() {
    let (dae, c) = two_capacitors("a.port.T = f(b.port.T)");
    let err = analyse(&dae).unwrap_err();
    assert_eq!(codes(Err(err.clone())), vec!["analysis::E003"]);
    assert_eq!(err[0].span, dae.equations[c].span);
    assert!(
        err[0].message.contains("`a.T`") && err[0].message.contains("`b.T`"),
        "{}",
        err[0].message
    );
}

#[test]
fn linear_equation_solved_explicitly() {
    let mut b = DaeBuilder::new("m");
    b.param("k", 2.0);
    b.state("x", 1.0);
    b.var("y");
    b.eq("3 + k * y = x - y");
    b.eq("der(x) = -y");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    assert!(cm.algebraics.is_empty());
    let Block::Explicit(a) = &cm.blocks[0] else { panic!() };
    assert_eq!(a.unknown, Unknown::Var(VarId(1)));
    // y = (x - 3) / (k + 1); check numerically at x = 5, k = 2.
    let env = |e: &CExpr| match e {
        CExpr::Var(VarId(0)) => Some(5.0),
        CExpr::Param(_) => Some(2.0),
        _ => None,
    };
    assert!((eval(&a.value, &env) - 2.0 / 3.0).abs() < 1e-14);
}

#[test]
fn nonlinear_scalar_is_torn() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 1.0);
    b.var("y");
    b.eq("y * y + y = x");
    b.eq("der(x) = -y");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    assert_eq!(cm.algebraics, vec![Unknown::Var(VarId(1))]);
}

/// A nonlinear loop of three unknowns: tearing must leave fewer residuals
/// than unknowns, and Newton on the residuals must satisfy the originals.
#[test]
fn tearing_nonlinear_loop_satisfies_original_equations() {
    let mut b = DaeBuilder::new("loop");
    b.state("x", 1.0);
    for n in ["a", "b", "c"] {
        b.guess(n, 1.0);
    }
    b.eq("a = x + exp(-c)");
    b.eq("b = 2 * a - c");
    b.eq("c = sqrt(1 + b * b) - 0.5 * a");
    b.eq("der(x) = -c");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    let torn: Vec<_> = cm.blocks.iter().filter(|b| matches!(b, Block::Torn { .. })).collect();
    assert_eq!(torn.len(), 1);
    let Block::Torn {
        tears,
        assigns,
        residuals,
    } = torn[0]
    else {
        unreachable!()
    };
    assert_eq!(tears.len(), 1);
    assert_eq!(residuals.len(), 1);
    assert_eq!(assigns.len(), 2);
    // Newton with a finite-difference derivative on the single tear.
    let xval = 0.7;
    let solve = |tear: f64| -> (f64, HashMap<VarId, f64>) {
        let mut vals: HashMap<VarId, f64> = HashMap::new();
        vals.insert(VarId(0), xval);
        let Unknown::Var(tv) = tears[0] else { panic!() };
        vals.insert(tv, tear);
        for a in assigns {
            let Unknown::Var(v) = a.unknown else { panic!() };
            let val = eval(&a.value, &|e| match e {
                CExpr::Var(w) => vals.get(w).copied(),
                _ => None,
            });
            vals.insert(v, val);
        }
        let r = eval(&residuals[0].expr, &|e| match e {
            CExpr::Var(w) => vals.get(w).copied(),
            _ => None,
        });
        (r, vals)
    };
    let mut t = 1.0;
    for _ in 0..50 {
        let (r, _) = solve(t);
        let h = 1e-7;
        let dr = (solve(t + h).0 - solve(t - h).0) / (2.0 * h);
        t -= r / dr;
        if r.abs() < 1e-13 {
            break;
        }
    }
    let (_, v) = solve(t);
    let (a, bb, c) = (v[&VarId(1)], v[&VarId(2)], v[&VarId(3)]);
    assert!((a - (xval + (-c).exp())).abs() < 1e-10);
    assert!((bb - (2.0 * a - c)).abs() < 1e-10);
    assert!((c - ((1.0 + bb * bb).sqrt() - 0.5 * a)).abs() < 1e-10);
}

#[test]
fn derivative_in_implicit_block_becomes_algebraic() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 1.0);
    b.eq("der(x) + exp(der(x)) = -x");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    assert_eq!(cm.algebraics, vec![Unknown::Der(VarId(0))]);
}

#[test]
fn event_relations() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 1.0);
    b.var("y");
    b.var("z");
    b.discrete("n", 0.0);
    b.eq("y = if x > 0.5 then 1 else noEvent(if x < 0.2 then 2 else 3)");
    b.eq("z = abs(x - 1) + noEvent(abs(x)) + (if x == 2 then 1 else 0)");
    b.eq("der(x) = -y - z + n");
    b.when("x < 0.1", &[("n", "pre(n) + 1")], &[]);
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    let printed: Vec<String> = cm
        .relations
        .iter()
        .map(|r| {
            kirchhoff_analysis::Printer {
                dae: &dae,
                relations: &cm.relations,
            }
            .print(&CExpr::Bin(r.op, Box::new(r.lhs.clone()), Box::new(r.rhs.clone())))
        })
        .collect();
    assert_eq!(
        printed,
        vec!["noEvent(x > 0.5)", "noEvent(x - 1.0 >= 0.0)", "noEvent(x < 0.1)"]
    );
    assert_eq!(cm.whens.len(), 1);
    assert!(matches!(cm.whens[0].condition, CExpr::Rel(2)));
}

#[test]
fn reinit_of_algebraic_is_rejected() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 1.0);
    b.var("y");
    b.eq("der(x) = -x");
    b.eq("y = 2 * x");
    b.when("x < 0.5", &[], &[("y", "1")]);
    assert_eq!(codes(analyse(&b.build())), vec!["analysis::E006"]);
}

#[test]
fn deep_chain_does_not_overflow() {
    // y1 = x, y_{i+1} = y_i + 1: a dependency chain as deep as the model.
    let mut b = DaeBuilder::new("chain");
    b.state("x", 0.0);
    let n = 20000;
    for i in 0..n {
        b.var(&format!("y{i}"));
    }
    b.eq("y0 = 2 * x");
    for i in 1..n {
        b.eq(&format!("y{i} = 2 * y{} + 1", i - 1));
    }
    b.eq(&format!("der(x) = -y{}", n - 1));
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    assert_eq!(cm.blocks.len(), n + 1);
    // Dependencies first: y0 before y1.
    let Block::Explicit(a) = &cm.blocks[0] else { panic!() };
    assert_eq!(a.unknown, Unknown::Var(VarId(1)));
}

fn eval(e: &CExpr, env: &dyn Fn(&CExpr) -> Option<f64>) -> f64 {
    if let Some(v) = env(e) {
        return v;
    }
    let f = |x: &CExpr| eval(x, env);
    match e {
        CExpr::Const(c) => *c,
        CExpr::Neg(a) => -f(a),
        CExpr::Bin(op, a, b) => {
            let (x, y) = (f(a), f(b));
            match op {
                BinOp::Add => x + y,
                BinOp::Sub => x - y,
                BinOp::Mul => x * y,
                BinOp::Div => x / y,
                BinOp::Pow => x.powf(y),
                _ => panic!("unsupported {op:?}"),
            }
        }
        CExpr::Call(Builtin::Exp, a) => f(&a[0]).exp(),
        CExpr::Call(Builtin::Sqrt, a) => f(&a[0]).sqrt(),
        other => panic!("unsupported {other:?}"),
    }
}

#[test]
fn text_dumps_of_a_model_with_loop_events_and_discrete() {
    let mut b = DaeBuilder::new("mixed");
    b.param("k", 2.0);
    b.state("x", 1.0);
    b.guess("a", 1.0);
    b.guess("c", 0.5);
    b.var("u");
    b.var("alias_u");
    b.discrete("n", 0.0);
    b.eq("a = x + exp(-c)");
    b.eq("c = sqrt(1 + a * a) - 0.5 * a");
    b.eq("u = if x > 0.5 then k * c else noEvent(abs(c))");
    b.eq("alias_u = -u");
    b.eq("der(x) = alias_u + n");
    b.when("x < 0.1", &[("n", "pre(n) + 1")], &[("x", "1")]);
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    insta::assert_snapshot!("mixed_dae", dae_text(&cm, &dae));
    insta::assert_snapshot!("mixed_blt", blt_text(&cm, &dae));
}

#[test]
fn der_of_discrete_is_rejected() {
    let mut b = DaeBuilder::new("m");
    b.discrete("n", 0.0);
    b.state("x", 0.0);
    b.eq("der(x) = der(n)");
    assert_eq!(codes(analyse(&b.build())), vec!["analysis::E004"]);
}

#[test]
fn when_assigning_continuous_is_rejected() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 1.0);
    b.var("y");
    b.eq("der(x) = -x");
    b.eq("y = x");
    b.when("x < 0.5", &[("y", "1")], &[]);
    assert_eq!(codes(analyse(&b.build())), vec!["analysis::E005"]);
}

#[test]
fn invalid_ids_are_diagnosed_not_panicking() {
    let mut b = DaeBuilder::new("m");
    b.state("x", 1.0);
    b.eq("der(x) = -x");
    let mut dae = b.build();
    dae.equations[0].rhs = kirchhoff_dae::Expr::Var(VarId(99));
    assert_eq!(codes(analyse(&dae)), vec!["analysis::E007"]);
}

#[test]
fn three_rigidly_coupled_capacitors_leave_one_state() {
    let mut b2 = DaeBuilder::new("m3");
    for n in ["a", "b", "c"] {
        b2.param(&format!("{n}.C"), 1.0);
        b2.state(&format!("{n}.T"), 300.0);
        b2.var(&format!("{n}.Q"));
    }
    for n in ["a", "b", "c"] {
        b2.eq(&format!("{n}.C * der({n}.T) = {n}.Q"));
    }
    b2.eq("a.T = b.T");
    b2.eq("b.T = c.T");
    b2.eq("a.Q + b.Q + c.Q = 0");
    let dae = b2.build();
    let cm = analyse(&dae).expect("index reduction succeeds");
    assert_eq!(cm.states.len(), 1);
    assert_eq!(cm.dummy_states.len(), 2);
    // Equal starts: no warning about unused starts.
    assert!(
        !cm.warnings.iter().any(|w| w.code == "analysis::W002"),
        "{:?}",
        cm.warnings
    );
}

#[test]
fn rigid_coupling_with_different_fixed_starts_warns() {
    let mut b = DaeBuilder::new("m");
    b.state("a.T", 300.0);
    b.state("b.T", 320.0);
    b.var("Q");
    b.eq("der(a.T) = Q");
    b.eq("der(b.T) = -Q + 1");
    b.eq("a.T = b.T");
    let cm = analyse(&b.build()).unwrap();
    assert!(cm.warnings.iter().any(|w| w.code == "analysis::W002"));
}

fn pendulum(select: &[(&str, kirchhoff_dae::StateSelect)], y0: f64) -> FlatDae {
    // Cartesian pendulum: the rod length constrains the positions (index 3).
    let mut b = DaeBuilder::new("pendulum");
    b.param("L", 1.0);
    b.param("g", 9.81);
    b.state("x", (1.0 - y0 * y0).sqrt());
    b.guess("y", y0);
    b.state("vx", 0.0);
    b.guess("vy", 0.0);
    b.var("lam");
    b.eq("der(x) = vx");
    b.eq("der(y) = vy");
    b.eq("der(vx) = -lam * x");
    b.eq("der(vy) = -lam * y - g");
    b.eq("x^2 + y^2 = L^2");
    let mut dae = b.build();
    for (n, s) in select {
        let v = dae.var_by_name(n).unwrap();
        dae.variables[v.index()].state_select = *s;
    }
    dae
}

fn state_names(cm: &CausalModel, dae: &FlatDae) -> Vec<String> {
    let ext = cm.extended_dae(dae);
    cm.states.iter().map(|v| ext.var(*v).name.clone()).collect()
}

#[test]
fn pendulum_index_three_is_reduced_to_two_states() {
    let dae = pendulum(&[], -0.8);
    let cm = analyse(&dae).expect("Pantelides reduces the pendulum");
    // Hanging below the pivot, `y` is far from zero, so it is the dummy and
    // the horizontal motion keeps the states.
    assert_eq!(state_names(&cm, &dae), ["x", "vx"], "{}", blt_text(&cm, &dae));
    // The rod constraint is differentiated twice, the two kinematic
    // equations once, and `der(x)`, `der(y)` become variables.
    assert_eq!(cm.derivatives.len(), 2);
    let mut orders = cm.derivative_orders.clone();
    orders.sort_unstable();
    assert_eq!(orders, [0, 0, 1, 1, 1, 2]);
    insta::assert_snapshot!("pendulum_blt", blt_text(&cm, &dae));
}

#[test]
fn pendulum_state_choice_follows_the_start_values_and_state_select() {
    use kirchhoff_dae::StateSelect;
    // Horizontal at the start: `y = 0` makes `y` a singular dummy, so the
    // vertical motion keeps the states.
    let dae = pendulum(&[], 0.0);
    let cm = analyse(&dae).unwrap();
    assert_eq!(state_names(&cm, &dae), ["y", "vy"], "{}", blt_text(&cm, &dae));
    // `avoid` on the horizontal pair turns the default choice around.
    let dae = pendulum(&[("x", StateSelect::Avoid), ("vx", StateSelect::Avoid)], -0.8);
    let cm = analyse(&dae).unwrap();
    assert_eq!(state_names(&cm, &dae), ["y", "vy"], "{}", blt_text(&cm, &dae));
    let dae = pendulum(&[("y", StateSelect::Prefer), ("vy", StateSelect::Prefer)], -0.8);
    let cm = analyse(&dae).unwrap();
    assert_eq!(state_names(&cm, &dae), ["y", "vy"]);
}

#[test]
fn prescribed_position_leaves_no_state() {
    let mut b = DaeBuilder::new("s");
    b.param("m", 2.0);
    b.param("A", 0.1);
    b.param("w", 3.0);
    b.state("x", 0.0);
    b.state("v", 1.0);
    b.var("F");
    b.eq("der(x) = v");
    b.eq("m * der(v) = F");
    b.eq("x = A * sin(w * time)");
    let dae = b.build();
    let cm = analyse(&dae).unwrap();
    assert!(cm.states.is_empty(), "{}", blt_text(&cm, &dae));
    insta::assert_snapshot!("prescribed_position_blt", blt_text(&cm, &dae));
}

#[test]
fn reinit_of_dummy_state_points_at_the_action() {
    let (mut dae, _) = two_capacitors("a.port.T = b.port.T");
    let mut b = DaeBuilder::new("m");
    b.dae = std::mem::take(&mut dae);
    b.when("a.T > 400", &[], &[("a.T", "300"), ("b.T", "300")]);
    let dae = b.build();
    let err = analyse(&dae).unwrap_err();
    assert_eq!(codes(Err(err.clone())), vec!["analysis::E006"]);
    let kirchhoff_dae::WhenAction::Reinit { span, .. } = &dae.whens[0].actions[1] else {
        panic!("second action is the reinit of b.T");
    };
    assert_eq!(err[0].span, *span);
    assert_ne!(err[0].span, dae.whens[0].span);
}

/// A capacitor between two non-ground nodes, written per node: the two node
/// equations' derivative terms cancel in their sum (a singular constant mass
/// matrix), so the circuit has one state, not two.
fn floating_capacitor(c2: &str) -> FlatDae {
    let mut b = DaeBuilder::new("per_node");
    b.param("C", 1e-3);
    b.param_text("C2", c2);
    b.param("R1", 100.0);
    b.param("R2", 200.0);
    b.state("v1", 1.0);
    b.guess("v2", 0.0);
    b.eq("C * (der(v1) - der(v2)) = (sin(time) - v1) / R1");
    b.eq("C2 * (der(v2) - der(v1)) = -v2 / R2");
    b.build()
}

#[test]
fn floating_capacitor_per_node_combines_its_node_equations() {
    let dae = floating_capacitor("C");
    let cm = analyse(&dae).expect("the singular mass matrix is eliminated");
    assert_eq!(cm.states.len(), 1, "one state: the capacitor voltage");
    assert_eq!(cm.dummy_states.len(), 1);
    assert_eq!(cm.combined.len(), 1);
    let mut rows = cm.combined[0].clone();
    rows.sort_unstable();
    assert_eq!(rows, vec![0, 1]);
    insta::assert_snapshot!("floating_capacitor_blt", blt_text(&cm, &dae));
}

#[test]
fn singular_mass_matrix_with_parameter_ratio_is_combined() {
    // C2 = 2 C: the rows are still multiples of each other.
    let cm = analyse(&floating_capacitor("2 * C")).unwrap();
    assert_eq!(cm.combined.len(), 1);
    assert_eq!(cm.states.len(), 1);
}

#[test]
fn regular_mass_matrix_is_left_alone() {
    let mut b = DaeBuilder::new("grounded");
    b.param("C", 1e-3);
    b.param("R", 100.0);
    b.state("v1", 1.0);
    b.state("v2", 0.0);
    // A second capacitor from node 2 to ground makes the mass matrix regular.
    b.eq("C * (der(v1) - der(v2)) = (sin(time) - v1) / R");
    b.eq("C * (der(v2) - der(v1)) + C * der(v2) = -v2 / R");
    let cm = analyse(&b.build()).unwrap();
    assert!(cm.combined.is_empty());
    assert_eq!(cm.states.len(), 2);
}

/// `m_flow * cp * (T_out - T_in) = Q` with `T_out` matched to it: solving
/// explicitly would divide by a flow that may be zero.
fn heated_flow() -> FlatDae {
    let mut b = DaeBuilder::new("heater");
    b.param("cp", 4180.0);
    b.var("m_flow");
    b.guess("T_out", 300.0);
    b.var("Q");
    b.eq("m_flow = 0.1 * sin(time)");
    b.eq("Q = 1000");
    b.eq("m_flow * cp * (T_out - 300) = Q");
    b.build()
}

#[test]
fn tearing_never_divides_by_a_coefficient_that_can_vanish() {
    let dae = heated_flow();
    let t_out = dae.var_by_name("T_out").unwrap();
    let cm = analyse(&dae).unwrap();
    // `Q = 1000` is a binding, eliminated; the flow's equation is explicit.
    let torn: Vec<&Block> = cm.blocks.iter().filter(|b| matches!(b, Block::Torn { .. })).collect();
    assert_eq!(torn.len(), 1, "{}", blt_text(&cm, &dae));
    let Block::Torn { tears, residuals, .. } = torn[0] else {
        unreachable!()
    };
    assert_eq!(tears, &vec![Unknown::Var(t_out)]);
    assert_eq!(residuals.len(), 1);
    // Declared away from zero, the flow may be divided by.
    let mut dae = heated_flow();
    let m = dae.var_by_name("m_flow").unwrap();
    dae.variables[m.index()].min = Some(1e-3);
    let cm = analyse(&dae).unwrap();
    assert!(
        cm.blocks.iter().all(|b| matches!(b, Block::Explicit(_))),
        "{}",
        blt_text(&cm, &dae)
    );
}

#[test]
fn parameter_and_exp_coefficients_are_still_divided_by() {
    let mut b = DaeBuilder::new("m");
    b.param("C", 2.0);
    b.param("k", 3.0);
    b.state("T", 300.0);
    b.var("x");
    b.eq("C * k * der(T) = 10 - T");
    b.eq("exp(T / 300) * x = T");
    let cm = analyse(&b.build()).unwrap();
    assert!(cm.blocks.iter().all(|b| matches!(b, Block::Explicit(_))));
}

#[test]
fn combination_that_reads_algebraic_currents_is_index_reduced() {
    // The node equations' sum, `0 = i1 - i2`, reads the currents, which
    // Pantelides differentiates with their own equations: one state, as
    // for the circuit written per component.
    let mut b = DaeBuilder::new("per_node_currents");
    b.param("C", 1e-3);
    b.param("R1", 100.0);
    b.param("R2", 200.0);
    b.state("v1", 1.0);
    b.guess("v2", 0.0);
    b.var("i1");
    b.var("i2");
    b.eq("i1 = (sin(time) - v1) / R1");
    b.eq("i2 = v2 / R2");
    b.eq("C * (der(v1) - der(v2)) = i1");
    b.eq("C * (der(v2) - der(v1)) = -i2");
    let dae = b.build();
    let cm = analyse(&dae).expect("the combination is index-reduced");
    assert_eq!(cm.combined.len(), 1);
    assert_eq!(cm.states.len(), 1, "{}", blt_text(&cm, &dae));
    assert_eq!(cm.differentiated.len(), 3, "{}", blt_text(&cm, &dae));
}
