//! Index reduction to any index (issue 15): Pantelides' algorithm with
//! dummy derivatives on the Cartesian pendulum (index 3) and on two rigidly
//! coupled inertias, constraint drift over whole trajectories, and the
//! diagnostics of models that cannot be reduced.

use kirchhoff::{Model, Session, SimOutput, SimSpec};
use std::path::PathBuf;

fn here(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/index").join(file)
}

/// A model of `tests/index/`, compiled.
fn compile(file: &str) -> Model {
    Session::new()
        .compile_file(here(file))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A model given as text (placed at `tests/index/FILE` for its paths), compiled.
fn compile_text(file: &str, text: &str) -> Model {
    Session::new()
        .compile_str(here(file), text)
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The model simulated to `t_end` with output every `interval`, at rtol = atol = 1e-9.
fn simulate_tight(model: &Model, t_end: f64, interval: f64) -> SimOutput {
    let spec = SimSpec {
        t_end,
        interval: Some(interval),
        rtol: 1e-9,
        atol_scale: 1e-9,
        ..SimSpec::default()
    };
    model.simulate(&model.params(), &spec).unwrap_or_else(|e| panic!("{e}"))
}

/// The complete elliptic integral of the first kind K(k), by the
/// arithmetic–geometric mean: K = π / (2 AGM(1, sqrt(1 - k²))).
fn elliptic_k(k: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (1.0 - k * k).sqrt());
    while (a - b).abs() > 1e-15 * a {
        let m = 0.5 * (a + b);
        b = (a * b).sqrt();
        a = m;
    }
    std::f64::consts::PI / (2.0 * a)
}

#[test]
fn elliptic_integral_matches_known_values() {
    // K(0) = π/2; K(sin 45°) = 1.854074677301372 (Abramowitz & Stegun, table 17.1).
    assert!((elliptic_k(0.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-14);
    assert!((elliptic_k(std::f64::consts::FRAC_1_SQRT_2) - 1.854_074_677_301_372).abs() < 1e-12);
}

/// Times where `s` crosses zero downwards, by linear interpolation.
fn downward_crossings(t: &[f64], s: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    for k in 1..s.len() {
        if s[k - 1] > 0.0 && s[k] <= 0.0 {
            let f = s[k - 1] / (s[k - 1] - s[k]);
            out.push(t[k - 1] + f * (t[k] - t[k - 1]));
        }
    }
    out
}

#[test]
fn cartesian_pendulum_holds_its_constraints_and_swings_with_the_elliptic_period() {
    let model = compile("pendulum.toml");
    // Two states out of four differential variables: index reduction made
    // the other two (and the derivatives it needed) algebraic.
    assert_eq!(model.compiled().stats().n_states, 2);
    let r = simulate_tight(&model, 100.0, 0.002);
    let t = r.time();
    let (x, y) = (r.series("x").unwrap(), r.series("y").unwrap());
    let (vx, vy) = (r.series("vx").unwrap(), r.series("vy").unwrap());
    let f = r.series("F").unwrap();
    assert!((t[t.len() - 1] - 100.0).abs() < 1e-9);
    let (l, m, g, theta0) = (1.0f64, 1.0f64, 9.80665f64, std::f64::consts::PI / 3.0);
    // Drift of the position and velocity constraints over the whole run.
    let mut pos = 0.0f64;
    let mut vel = 0.0f64;
    let mut energy = 0.0f64;
    let e0 = -m * g * l * theta0.cos();
    for k in 0..t.len() {
        pos = pos.max((x[k] * x[k] + y[k] * y[k] - l * l).abs());
        vel = vel.max((x[k] * vx[k] + y[k] * vy[k]).abs());
        let e = 0.5 * m * (vx[k] * vx[k] + vy[k] * vy[k]) + m * g * y[k];
        energy = energy.max((e - e0).abs());
    }
    assert!(pos < 1e-6, "length constraint drifted by {pos:e} m²");
    assert!(vel < 1e-6, "velocity constraint drifted by {vel:e} m²/s");
    // Energy is not a constraint of the model: it measures the
    // integration error, which must stay small over 100 s.
    assert!(energy < 1e-4 * m * g * l, "energy drifted by {energy:e} J");
    // At rest at the start, the rod force is m g cos(theta0); at the bottom
    // it is m g (3 - 2 cos(theta0)).
    assert!((f[0] - m * g * theta0.cos()).abs() < 1e-6, "F(0) = {}", f[0]);
    let fmax = f.iter().fold(f64::MIN, |a, &b| a.max(b));
    let fbottom = m * g * (3.0 - 2.0 * theta0.cos());
    assert!(
        (fmax - fbottom).abs() < 1e-3 * fbottom,
        "largest rod force {fmax} N, expected {fbottom} N"
    );
    // The exact large-amplitude period, 4 sqrt(L/g) K(sin(theta0/2)).
    let period = 4.0 * (l / g).sqrt() * elliptic_k((theta0 / 2.0).sin());
    let cross = downward_crossings(t, x);
    assert!(cross.len() >= 40, "{} swings in 100 s", cross.len());
    let measured = (cross[cross.len() - 1] - cross[0]) / (cross.len() - 1) as f64;
    // Crossing times interpolated on a 2 ms grid, averaged over ~46 periods.
    let rel = (measured - period).abs() / period;
    eprintln!(
        "pendulum: length drift {pos:e} m², velocity drift {vel:e} m²/s, energy drift {energy:e} J, \
         period {measured} s, exact {period} s, relative error {rel:e}"
    );
    assert!(
        rel < 1e-6,
        "period {measured} s, exact {period} s (relative error {rel:e})"
    );
    // And not the small-angle period, 7 % shorter at 60°.
    let small = 2.0 * std::f64::consts::PI * (l / g).sqrt();
    assert!((measured - small).abs() / small > 0.05);
}

#[test]
fn pendulum_start_values_are_consistent_with_the_hidden_constraints() {
    // A start guess for `y` off the circle and a tangential guess for the
    // velocity: the initial solve must put the dummies on the constraint
    // and its derivative.
    let text = std::fs::read_to_string(here("pendulum.toml")).unwrap();
    let text = text.replace("start = '-L * cos(theta0)'", "start = -0.3").replace(
        "variables.vy = { unit = \"m/s\", start = 0.0 }",
        "variables.vy = { unit = \"m/s\", start = 2.0 }",
    );
    let model = compile_text("pendulum_guess.toml", &text);
    let r = simulate_tight(&model, 1.0, 0.01);
    let (x, y) = (r.series("x").unwrap(), r.series("y").unwrap());
    let (vx, vy) = (r.series("vx").unwrap(), r.series("vy").unwrap());
    let theta0 = std::f64::consts::PI / 3.0;
    // The fixed states keep their starts; the dummies follow from them.
    assert!((x[0] - theta0.sin()).abs() < 1e-12);
    assert!((y[0] + theta0.cos()).abs() < 1e-9, "y(0) = {}", y[0]);
    assert!(
        vx[0].abs() < 1e-12 && vy[0].abs() < 1e-9,
        "v(0) = ({}, {})",
        vx[0],
        vy[0]
    );
    for k in 0..x.len() {
        assert!((x[k] * x[k] + y[k] * y[k] - 1.0).abs() < 1e-6);
        assert!((x[k] * vx[k] + y[k] * vy[k]).abs() < 1e-6);
    }
}

#[test]
fn rigidly_coupled_inertias_accelerate_together() {
    let model = compile("coupled_inertias.toml");
    assert_eq!(model.compiled().stats().n_states, 2, "one angle and one speed");
    let r = simulate_tight(&model, 2.0, 0.1);
    let (tau, j1, j2) = (6.0f64, 2.0f64, 3.0f64);
    let a = tau / (j1 + j2);
    let t = r.time();
    let (p1, p2) = (r.series("j1.phi").unwrap(), r.series("j2.phi").unwrap());
    let (w1, w2) = (r.series("j1.w").unwrap(), r.series("j2.w").unwrap());
    let (dw1, dw2) = (r.series("der(j1.w)").unwrap(), r.series("der(j2.w)").unwrap());
    // The torque that the first body passes to the second through the joint.
    let f = r.series("j2.a.tau").unwrap();
    for k in 0..t.len() {
        assert!(
            (dw1[k] - a).abs() < 1e-9 && (dw2[k] - a).abs() < 1e-9,
            "acceleration {} at t = {}",
            dw1[k],
            t[k]
        );
        assert!(
            (f[k] - j2 * a).abs() < 1e-9,
            "constraint torque {} at t = {}",
            f[k],
            t[k]
        );
        assert!((w1[k] - a * t[k]).abs() < 1e-7 && (w2[k] - w1[k]).abs() < 1e-9);
        assert!((p1[k] - 0.5 * a * t[k] * t[k]).abs() < 1e-7);
        // Position and velocity constraints hold along the run.
        assert!((p1[k] - p2[k]).abs() < 1e-9);
    }
}

#[test]
fn input_through_a_table_that_must_be_differentiated_is_named() {
    // A mass whose position follows a tabulated input: the force needs the
    // table's second derivative, which does not exist.
    let text = r#"
[kirchhoff]
version = 1

[system]
name = "table_position"
parameters.m = { unit = "kg", default = 2.0 }
tables.profile = { x = [0.0, 1.0, 2.0], values = [0.0, 0.1, 0.0], arg_units = ["s"], unit = "m" }
inputs.pos = { unit = "m", table = "profile" }
variables.x = { unit = "m", start = 0.0 }
variables.v = { unit = "m/s", start = 0.0 }
variables.F = { unit = "N" }
equations = [
  'der(x) = v',
  'm * der(v) = F',
  'x = pos',
]
"#;
    let mut session = Session::new();
    let Err(err) = session.compile_str(here("table_position.toml"), text) else {
        panic!("a position through a table compiled");
    };
    assert_eq!(err.codes(), ["analysis::E003"], "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("the input `pos`") && msg.contains("table `profile`"),
        "{msg}"
    );
    // Pointed at the input's declaration, whose binding it is.
    assert!(msg.contains("table_position.toml:9:8"), "{msg}");
    assert!(msg.contains("states `x`"), "{msg}");
}

#[test]
fn bad_state_select_value_has_its_code_and_a_close_match() {
    let text = r#"
[kirchhoff]
version = 1

[system]
name = "s"
parameters.k = { unit = "1/s", default = 1.0 }
variables.x = { unit = "m", start = 1.0, state_select = "prefered" }
equations = ['der(x) = -k * x']
"#;
    let mut session = Session::new();
    let Err(err) = session.compile_str(here("bad_state_select.toml"), text) else {
        panic!("a bad state_select compiled");
    };
    assert_eq!(err.codes(), ["syntax::E007"], "{err}");
    let msg = err.to_string();
    assert!(msg.contains("did you mean `prefer`?"), "{msg}");
    assert!(msg.contains("bad_state_select.toml:8:"), "{msg}");
}

#[test]
fn state_select_turns_the_pendulum_choice_around() {
    // `prefer` on the vertical pair makes `y`, `vy` the states although the
    // default would keep `x`, `vx`; the trajectory is the same pendulum.
    let text = std::fs::read_to_string(here("pendulum.toml")).unwrap();
    let text = text
        .replace(
            "variables.y = { unit = \"m\", start = '-L * cos(theta0)' }",
            "variables.y = { unit = \"m\", start = '-L * cos(theta0)', fixed = true, state_select = \"prefer\" }",
        )
        .replace(
            "variables.vy = { unit = \"m/s\", start = 0.0 }",
            "variables.vy = { unit = \"m/s\", start = 0.0, fixed = true, state_select = \"prefer\" }",
        )
        .replace("start = 'L * sin(theta0)', fixed = true", "start = 'L * sin(theta0)'")
        .replace(
            "variables.vx = { unit = \"m/s\", start = 0.0, fixed = true }",
            "variables.vx = { unit = \"m/s\", start = 0.0 }",
        );
    let model = compile_text("pendulum_y.toml", &text);
    let causal = model.causal();
    let names: Vec<&str> = causal
        .states
        .iter()
        .map(|v| model.dae().var(*v).name.as_str())
        .collect();
    assert_eq!(names, ["y", "vy"]);
    let r = simulate_tight(&model, 0.4, 0.01);
    let (x, y) = (r.series("x").unwrap(), r.series("y").unwrap());
    // From 60° the bob stays right of the pivot for the first quarter
    // period (0.54 s): `x` is the positive root of the constraint there.
    for k in 0..x.len() {
        assert!((x[k] * x[k] + y[k] * y[k] - 1.0).abs() < 1e-6);
    }
    assert!(x[0] > 0.86 && x[0] < 0.87, "x(0) = {}", x[0]);
}

#[test]
fn prescribed_position_gives_the_force_of_its_second_derivative() {
    let model = compile("prescribed_position.toml");
    assert_eq!(model.compiled().stats().n_states, 0, "the position is prescribed");
    let spec = SimSpec {
        t_end: 2.0,
        interval: Some(0.05),
        ..SimSpec::default()
    };
    let r = model.simulate(&model.params(), &spec).unwrap_or_else(|e| panic!("{e}"));
    let (m, a, w) = (2.0f64, 0.1f64, 3.0f64);
    let (t, x, v, f) = (
        r.time(),
        r.series("x").unwrap(),
        r.series("v").unwrap(),
        r.series("F").unwrap(),
    );
    for k in 0..t.len() {
        let s = (w * t[k]).sin();
        assert!((x[k] - a * s).abs() < 1e-12);
        assert!((v[k] - a * w * (w * t[k]).cos()).abs() < 1e-12);
        assert!((f[k] + m * a * w * w * s).abs() < 1e-12, "F = {} at t = {}", f[k], t[k]);
    }
}

#[test]
fn per_node_capacitor_with_current_variables_charges_like_the_series_circuit() {
    // V0 on source -> R1 -> C -> R2 -> ground with node 1 fixed at 0 V at
    // the start: the one current then puts node 2 at V0 R2 / R1, so the
    // capacitor starts at -V0 R2 / R1 and relaxes to V0 with the time
    // constant (R1 + R2) C.
    let model = compile("per_node_currents.toml");
    assert_eq!(model.compiled().stats().n_states, 1);
    let r = simulate_tight(&model, 1.0, 0.01);
    let (v0, c, r1, r2) = (10.0f64, 1e-3f64, 100.0f64, 200.0f64);
    let (t, v1, v2) = (r.time(), r.series("v1").unwrap(), r.series("v2").unwrap());
    let (i1, i2) = (r.series("i1").unwrap(), r.series("i2").unwrap());
    for k in 0..t.len() {
        let vc = v0 + (-v0 * r2 / r1 - v0) * (-t[k] / ((r1 + r2) * c)).exp();
        assert!(
            (v1[k] - v2[k] - vc).abs() < 1e-6,
            "v_C = {} at t = {}, expected {vc}",
            v1[k] - v2[k],
            t[k]
        );
        // One current flows through the series circuit.
        assert!((i1[k] - i2[k]).abs() < 1e-9);
    }
}
