//! Bari test-set problems against their published reference solutions.

use kirchhoff_sim::testing::{mescd, ChemAkzo, Hand, Robertson, VanDerPol, CHEMAKZO_REF, ROBERTSON_REF};
use kirchhoff_sim::{simulate, Method, OutputSpec, SimOptions, System};

#[test]
fn robertson_dae_to_1e11() {
    let m = Hand::new(Robertson);
    // Per-component atol: y1 ends near 2e-8 and y2 near 1e-13, so both need
    // absolute tolerances below their final size. (diffsol's BDF, with its
    // own closures too, drives y2 negative and blows up with atol =
    // [1e-6, 1e-8, 1e-6]: y1's error is then uncontrolled late in the run.)
    let opts = SimOptions {
        rtol: 1e-6,
        atol: Some(vec![1e-8, 1e-10, 1e-8]),
        ..Default::default()
    };
    let r = simulate(&m, &m.default_params(), 0.0, 1e11, &opts, &OutputSpec::final_only()).unwrap();
    let y = &r.final_state.y;
    // mescd with the test set's scalar atol = rtol = 1e-6 convention.
    let sc = mescd(y, &ROBERTSON_REF, 1e-6, 1e-6);
    eprintln!("robertson: y = {y:?}, mescd = {sc:.2}, stats = {:?}", r.stats);
    assert!(sc >= 6.5, "mescd {sc}");
    assert_eq!(r.t, vec![1e11]);
}

#[test]
fn chemakzo_dae_to_180() {
    let m = Hand::new(ChemAkzo);
    let opts = SimOptions {
        rtol: 1e-6,
        atol_scale: 1e-6,
        ..Default::default()
    };
    let r = simulate(&m, &m.default_params(), 0.0, 180.0, &opts, &OutputSpec::final_only()).unwrap();
    let y = &r.final_state.y;
    let sc = mescd(y, &CHEMAKZO_REF, 1e-6, 1e-6);
    eprintln!("chemakzo: y = {y:?}, mescd = {sc:.2}, stats = {:?}", r.stats);
    assert!(sc >= 6.3, "mescd {sc}");
}

#[test]
fn chemakzo_esdirk34() {
    let m = Hand::new(ChemAkzo);
    let opts = SimOptions {
        method: Method::Esdirk34,
        rtol: 1e-6,
        atol_scale: 1e-6,
        ..Default::default()
    };
    let r = simulate(&m, &m.default_params(), 0.0, 180.0, &opts, &OutputSpec::final_only()).unwrap();
    let sc = mescd(&r.final_state.y, &CHEMAKZO_REF, 1e-6, 1e-6);
    eprintln!("chemakzo esdirk34: mescd = {sc:.2}, stats = {:?}", r.stats);
    assert!(sc >= 5.0, "mescd {sc}");
}

/// Van der Pol, mu = 1000, to t = 2000 (past the first relaxation jump near
/// t = 807 and the second near t = 1614), against the same engine at
/// rtol = 1e-10 (atol = 1e-12): independent enough because the step
/// sequences differ completely.
#[test]
fn van_der_pol_mu_1000() {
    let m = Hand::new(VanDerPol);
    let p = m.default_params();
    let times: Vec<f64> = (1..=20).map(|k| k as f64 * 100.0).collect();
    let out = OutputSpec {
        times: kirchhoff_sim::OutputTimes::At(times.clone()),
        vars: None,
        snapshots: Vec::new(),
    };
    let tight = SimOptions {
        rtol: 1e-10,
        atol_scale: 1e-12,
        max_steps: 1_000_000,
        ..Default::default()
    };
    let reference = simulate(&m, &p, 0.0, 2000.0, &tight, &out).unwrap();
    let loose = SimOptions {
        rtol: 1e-6,
        atol_scale: 1e-8,
        ..Default::default()
    };
    let r = simulate(&m, &p, 0.0, 2000.0, &loose, &out).unwrap();
    assert_eq!(r.t, times);
    let mut worst: f64 = 0.0;
    for (a, b) in r.values.iter().zip(&reference.values) {
        // y1 only: y2 is O(mu) during the jumps, compared relative to 1 + |ref|.
        worst = worst.max((a[0] - b[0]).abs() / (1.0 + b[0].abs()));
    }
    eprintln!(
        "vdp: worst rel err y1 = {worst:e}, ref stats {:?}, stats {:?}",
        reference.stats, r.stats
    );
    assert!(worst < 1e-3, "worst {worst}");
    // The tight run must itself be converged: halving its tolerance changes little.
    let tighter = SimOptions {
        rtol: 1e-11,
        atol_scale: 1e-13,
        max_steps: 1_000_000,
        ..Default::default()
    };
    let r2 = simulate(&m, &p, 0.0, 2000.0, &tighter, &out).unwrap();
    let d = r2
        .values
        .iter()
        .zip(&reference.values)
        .map(|(a, b)| (a[0] - b[0]).abs())
        .fold(0.0, f64::max);
    assert!(d < 1e-6, "reference not converged: {d}");
}

/// The dense LU reaches the references as the sparse one does, with BDF and
/// ESDIRK34, and agrees with it to well inside the tolerances (the two
/// factorisations pivot differently, so the results differ by round-off
/// amplified through the step-size control).
#[test]
fn dense_and_sparse_lu_agree_on_the_dae_problems() {
    use kirchhoff_sim::{LinearSolverChoice, Simulator};
    let rob = Hand::new(Robertson);
    let akzo = Hand::new(ChemAkzo);
    for method in [Method::Bdf, Method::Esdirk34] {
        let run = |lin: LinearSolverChoice, akzo_problem: bool| {
            let opts = SimOptions {
                method,
                rtol: 1e-6,
                atol: (!akzo_problem).then(|| vec![1e-8, 1e-10, 1e-8]),
                atol_scale: 1e-6,
                linear_solver: lin,
                ..Default::default()
            };
            let r = if akzo_problem {
                assert_eq!(
                    Simulator::new(&akzo, &opts).unwrap().dense_lu(),
                    lin == LinearSolverChoice::Dense
                );
                simulate(
                    &akzo,
                    &akzo.default_params(),
                    0.0,
                    180.0,
                    &opts,
                    &OutputSpec::final_only(),
                )
            } else {
                simulate(&rob, &rob.default_params(), 0.0, 1e11, &opts, &OutputSpec::final_only())
            };
            r.unwrap().final_state.y
        };
        for (akzo_problem, reference, digits) in [(false, &ROBERTSON_REF[..], 6.0), (true, &CHEMAKZO_REF[..], 5.0)] {
            let sparse = run(LinearSolverChoice::Sparse, akzo_problem);
            let dense = run(LinearSolverChoice::Dense, akzo_problem);
            let (ss, sd) = (
                mescd(&sparse, reference, 1e-6, 1e-6),
                mescd(&dense, reference, 1e-6, 1e-6),
            );
            eprintln!("{method:?} akzo={akzo_problem}: mescd sparse {ss:.2}, dense {sd:.2}");
            assert!(
                sd >= digits && ss >= digits,
                "{method:?}: mescd sparse {ss}, dense {sd}"
            );
            // Agreement to a tenth of the accuracy reached, relative to 1 + |y|.
            for (a, b) in sparse.iter().zip(&dense) {
                assert!(
                    (a - b).abs() / (1.0 + b.abs()) < 1e-7,
                    "{method:?}: {sparse:?} vs {dense:?}"
                );
            }
        }
    }
}
