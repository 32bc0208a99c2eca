//! Benchmark: a model compiled from TOML against the same equations written
//! by hand as diffsol closures, in one process, at equal tolerances.
//!
//! `cargo bench --bench compiled_vs_hand` prints, per problem, the mean wall
//! time of both, their ratio, step counts and the accuracy (mescd) reached.
//! The compiled models are the test-set files in `systems/testset/`. Robertson's
//! algebraic equation is solved explicitly by the analysis (the compiled model
//! is the index-0 form); Akzo Nobel's `y6` is declared `irreducible`, so it is
//! the same index-1 DAE as the hand-written one.

use kirchhoff::sim::testing::{baseline, mescd, CHEMAKZO_REF, ROBERTSON_REF};
use kirchhoff::sim::{OutputSpec, SimOptions};
use kirchhoff::Session;
use std::time::{Duration, Instant};

fn compiled_run(file: &str, names: &[&str], t_end: f64, opts: &SimOptions, reps: usize) -> (Vec<f64>, usize, Duration) {
    let mut s = Session::new();
    let model = s.compile_file(file).expect("test-set model compiles");
    let p = model.params();
    let vars: Vec<String> = names.iter().map(|n| n.to_string()).collect();
    let idx = model.output_indices(&vars).expect("variables exist");
    let out = OutputSpec {
        times: kirchhoff::sim::OutputTimes::FinalOnly,
        vars: Some(idx),
        snapshots: Vec::new(),
    };
    let mut sim = kirchhoff::sim::Simulator::new(model.compiled(), opts).expect("simulator");
    sim.set_params(p.as_slice());
    let start = sim.initial_state(0.0);
    let mut last = None;
    let t0 = Instant::now();
    for _ in 0..reps {
        let r = sim.run(&start, t_end, &out).expect("run succeeds");
        last = Some((r.values[0].clone(), r.stats.steps));
    }
    let el = t0.elapsed() / reps as u32;
    let (y, steps) = last.expect("reps > 0");
    (y, steps, el)
}

fn main() {
    let reps: usize = std::env::var("REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(200);
    println!("problem    | hand-written (µs) | compiled (µs) | ratio | steps hand/compiled | mescd hand/compiled");
    println!("-----------|-------------------|---------------|-------|---------------------|--------------------");

    // Robertson: rtol 1e-6, per-component atol (1e-8, 1e-10, 1e-8), as in the sim tests.
    let (yh, sh, th) = baseline::robertson(1e-6, &[1e-8, 1e-10, 1e-8], 1e11, reps).expect("baseline");
    let opts = SimOptions {
        rtol: 1e-6,
        atol: Some(vec![1e-8, 1e-10]),
        ..SimOptions::default()
    };
    let (yc, sc, tc) = compiled_run("systems/testset/robertson.toml", &["y1", "y2", "y3"], 1e11, &opts, reps);
    row(
        "robertson",
        th,
        tc,
        sh,
        sc,
        mescd(&yh, &ROBERTSON_REF, 1e-6, 1e-6),
        mescd(&yc, &ROBERTSON_REF, 1e-6, 1e-6),
    );

    // Chemical Akzo Nobel: rtol = atol = 1e-6.
    let (yh, sh, th) = baseline::chemakzo(1e-6, 1e-6, 180.0, reps).expect("baseline");
    let opts = SimOptions {
        rtol: 1e-6,
        atol_scale: 1e-6,
        ..SimOptions::default()
    };
    // chemakzo.toml gives every unknown nominal = 1, so atol_scale is the uniform atol.
    let names = ["y1", "y2", "y3", "y4", "y5", "y6"];
    let (yc, sc, tc) = compiled_run("systems/testset/chemakzo.toml", &names, 180.0, &opts, reps);
    row(
        "chemakzo",
        th,
        tc,
        sh,
        sc,
        mescd(&yh, &CHEMAKZO_REF, 1e-6, 1e-6),
        mescd(&yc, &CHEMAKZO_REF, 1e-6, 1e-6),
    );
}

fn row(name: &str, th: Duration, tc: Duration, sh: usize, sc: usize, mh: f64, mc: f64) {
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    println!(
        "{name:<10} | {:>17.1} | {:>13.1} | {:>5.2} | {:>9} / {:<9} | {:>8.2} / {:<8.2}",
        us(th),
        us(tc),
        us(tc) / us(th),
        sh,
        sc,
        mh,
        mc
    );
}
