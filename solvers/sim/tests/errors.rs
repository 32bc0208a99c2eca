//! Failure modes return specific, structured errors.

use kirchhoff_sim::testing::{Hand, HandModel, JacWriter, Robertson};
use kirchhoff_sim::{simulate, EvalError, EventMode, OutputSpec, SimError, SimOptions, Simulator, StartState, System};

/// `x' = -x`, `0 = g(z)` with a chosen algebraic equation.
struct Alg {
    kind: u8,
    z0: f64,
}

impl HandModel for Alg {
    fn names(&self) -> Vec<String> {
        vec!["x".into(), "z".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, false]
    }
    fn params(&self) -> Vec<f64> {
        vec![]
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y[0] = 1.0;
        y[1] = self.z0;
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = -y[0];
        out[1] = match self.kind {
            0 => y[1] * y[1] + 1.0,          // no real root
            _ => (y[1] - 1.0 - y[0]).atan(), // root z = 1 + x; plain Newton diverges from far guesses
        };
        Ok(())
    }
    fn jac(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, -1.0);
        match self.kind {
            0 => w.set(1, 1, 2.0 * y[1]),
            _ => {
                let u = y[1] - 1.0 - y[0];
                w.set(1, 0, -1.0 / (1.0 + u * u));
                w.set(1, 1, 1.0 / (1.0 + u * u));
            }
        }
    }
}

#[test]
fn unsatisfiable_algebraic_names_the_residual() {
    let m = Hand::new(Alg { kind: 0, z0: 0.5 });
    let e = simulate(&m, &[], 0.0, 1.0, &SimOptions::default(), &OutputSpec::final_only()).unwrap_err();
    assert_eq!(e.code(), "sim::E004");
    match e {
        SimError::Initialisation { residuals, .. } => assert_eq!(residuals[0].0, "z"),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn damped_newton_converges_from_a_poor_guess() {
    let m = Hand::new(Alg { kind: 1, z0: 40.0 });
    let r = simulate(&m, &[], 0.0, 1.0, &SimOptions::default(), &OutputSpec::final_only()).unwrap();
    let (x, z) = (r.final_state.y[0], r.final_state.y[1]);
    assert!((x - (-1.0f64).exp()).abs() < 1e-5, "x = {x}");
    assert!((z - 1.0 - x).abs() < 1e-5, "z = {z}");
}

/// `x' = -1` with `sqrt(x)` in an output-free rhs: fails once x < 0.
struct Sqrt;
impl HandModel for Sqrt {
    fn names(&self) -> Vec<String> {
        vec!["x".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true]
    }
    fn params(&self) -> Vec<f64> {
        vec![]
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y[0] = 1.0;
    }
    fn rhs(&self, t: f64, y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        if y[0] < 0.0 {
            return Err(EvalError::External {
                function: "sqrt".into(),
                message: "negative argument".into(),
                time: t,
            });
        }
        out[0] = -y[0].sqrt() - 1.0;
        Ok(())
    }
    fn jac(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, -0.5 / y[0].max(1e-12).sqrt());
    }
}

#[test]
fn evaluation_error_is_reported_not_truncated() {
    let m = Hand::new(Sqrt);
    let e = simulate(&m, &[], 0.0, 5.0, &SimOptions::default(), &OutputSpec::final_only()).unwrap_err();
    eprintln!("{e}");
    assert_eq!(e.code(), "sim::E005", "{e}");
    match e {
        SimError::Eval(EvalError::External { function, time, .. }) => {
            assert_eq!(function, "sqrt");
            assert!(time > 0.5 && time < 1.0, "time {time}");
        }
        other => panic!("unexpected {other:?}"),
    }
}

/// A discrete value that flips at every event iteration.
struct Flip;
impl HandModel for Flip {
    fn names(&self) -> Vec<String> {
        vec!["x".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true]
    }
    fn params(&self) -> Vec<f64> {
        vec![]
    }
    fn n_discrete(&self) -> usize {
        1
    }
    fn n_roots(&self) -> usize {
        1
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y[0] = 1.0;
    }
    fn rhs(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = -1.0;
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, 0.0);
    }
    fn roots(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) {
        out[0] = y[0] - 0.5;
    }
    fn update_discrete(
        &self,
        mode: EventMode,
        _t: f64,
        _y: &mut [f64],
        _d_pre: &[f64],
        d: &mut [f64],
        _p: &[f64],
    ) -> bool {
        if mode == EventMode::Initial {
            return false;
        }
        d[0] = 1.0 - d[0];
        true
    }
}

#[test]
fn chattering_event_iteration_is_an_error() {
    let m = Hand::new(Flip);
    let opts = SimOptions {
        max_event_iterations: 20,
        ..Default::default()
    };
    let e = simulate(&m, &[], 0.0, 1.0, &opts, &OutputSpec::final_only()).unwrap_err();
    assert_eq!(e.code(), "sim::E006");
    match e {
        SimError::Chattering {
            time,
            iterations,
            changing,
        } => {
            assert!((time - 0.5).abs() < 1e-6);
            assert_eq!(iterations, 20);
            assert_eq!(changing, vec!["d[0]".to_string()]);
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn step_budget_exhaustion_is_too_many_steps() {
    let m = Hand::new(Robertson);
    let opts = SimOptions {
        max_steps: 50,
        ..Default::default()
    };
    let e = simulate(&m, &m.default_params(), 0.0, 1e11, &opts, &OutputSpec::final_only()).unwrap_err();
    match e {
        SimError::TooManySteps { steps, time, .. } => {
            assert_eq!(steps, 50);
            assert!(time > 0.0 && time < 1e11);
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn bad_inputs_are_rejected() {
    let m = Hand::new(Robertson);
    let mut sim = Simulator::new(&m, &SimOptions::default()).unwrap();
    let bad = StartState {
        t: 0.0,
        y: vec![1.0; 5],
        d: vec![],
        initial: true,
    };
    assert_eq!(
        sim.run(&bad, 1.0, &OutputSpec::final_only()).unwrap_err().code(),
        "sim::E007"
    );
    let ok = sim.initial_state(0.0);
    assert_eq!(
        sim.run(&ok, -1.0, &OutputSpec::final_only()).unwrap_err().code(),
        "sim::E007"
    );
    let out = OutputSpec {
        times: kirchhoff_sim::OutputTimes::FinalOnly,
        vars: Some(vec![7]),
        snapshots: Vec::new(),
    };
    assert_eq!(sim.run(&ok, 1.0, &out).unwrap_err().code(), "sim::E007");
    let opts = SimOptions {
        atol: Some(vec![1e-6]),
        ..Default::default()
    };
    assert_eq!(Simulator::new(&m, &opts).err().unwrap().code(), "sim::E007");
    // Still usable after rejected inputs.
    assert!(sim.run(&ok, 1.0, &OutputSpec::final_only()).is_ok());
}

/// `0 = z^3 - x` driven through a turning point by a Jacobian that lies
/// (its sign is flipped): Newton cannot converge at any step size.
struct WrongJac;
impl HandModel for WrongJac {
    fn names(&self) -> Vec<String> {
        vec!["x".into(), "z".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, false]
    }
    fn params(&self) -> Vec<f64> {
        vec![]
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y[0] = 1.0;
        y[1] = 1.0;
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = 1.0;
        out[1] = y[1] * y[1] * y[1] - y[0];
        Ok(())
    }
    fn jac(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, 0.0);
        w.set(1, 0, 1.0);
        w.set(1, 1, -3.0 * y[1] * y[1]);
    }
}

#[test]
fn newton_failure_names_the_worst_variable() {
    let m = Hand::new(WrongJac);
    let e = simulate(&m, &[], 0.0, 10.0, &SimOptions::default(), &OutputSpec::final_only()).unwrap_err();
    eprintln!("{e}");
    assert_eq!(e.code(), "sim::E002", "{e}");
    match e {
        SimError::NewtonFailure { worst, time, .. } => {
            assert!(time < 10.0);
            assert!(!worst.is_empty());
        }
        other => panic!("unexpected {other:?}"),
    }
}

/// `x' = 1`, `0 = z − x` with a Jacobian whose algebraic pivot is exactly
/// zero: every LU factorisation of the iteration matrix is singular.
struct SingularPivot;
impl HandModel for SingularPivot {
    fn names(&self) -> Vec<String> {
        vec!["x".into(), "z".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, false]
    }
    fn params(&self) -> Vec<f64> {
        vec![]
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y[0] = 0.0;
        y[1] = 0.0;
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = 1.0;
        out[1] = y[1] - y[0];
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, 0.0);
        w.set(1, 0, -1.0);
        w.set(1, 1, 0.0);
    }
}

#[test]
fn a_singular_iteration_matrix_is_an_error_not_a_panic() {
    let m = Hand::new(SingularPivot);
    for method in [kirchhoff_sim::Method::Bdf, kirchhoff_sim::Method::Esdirk34] {
        let opts = SimOptions {
            method,
            ..Default::default()
        };
        let r = simulate(&m, &[], 0.0, 10.0, &opts, &OutputSpec::final_only());
        let e = r.expect_err("the iteration matrix is singular");
        eprintln!("{method:?}: {e}");
        assert!(["sim::E002", "sim::E009"].contains(&e.code()), "{method:?}: {e}");
    }
}
