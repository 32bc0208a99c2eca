//! Overhead of the generic `System` adapter against hand-written diffsol
//! closures (rhs, Jacobian-vector product, mass) on the same equations,
//! tolerances and solver. Run: `cargo bench -p kirchhoff-sim --bench overhead`.

use std::time::{Duration, Instant};

#[path = "util/cpu.rs"]
mod cpu;

use kirchhoff_sim::testing::{baseline, mescd, ChemAkzo, Hand, Robertson, CHEMAKZO_REF, ROBERTSON_REF};
use kirchhoff_sim::{simulate, LinearSolverChoice, OutputSpec, SimOptions, Simulator, System};

fn time_runs<S: System>(m: &S, opts: &SimOptions, t_end: f64, reps: usize) -> (Vec<f64>, usize, Duration, Duration) {
    let mut sim = Simulator::new(m, opts).expect("setup");
    let start = sim.initial_state(0.0);
    let out = OutputSpec::final_only();
    let t0 = Instant::now();
    let mut last = None;
    for _ in 0..reps {
        last = Some(sim.run(&start, t_end, &out).expect("run"));
    }
    let reused = t0.elapsed() / reps as u32;
    let t0 = Instant::now();
    for _ in 0..reps {
        simulate(m, &m.default_params(), 0.0, t_end, opts, &out).expect("simulate");
    }
    let oneshot = t0.elapsed() / reps as u32;
    let r = last.unwrap();
    (r.final_state.y, r.stats.steps, reused, oneshot)
}

fn main() {
    let reps = 300;
    let c0 = cpu::thread_cpu_seconds();
    let w0 = Instant::now();
    println!("adapter overhead: BDF, faer sparse LU, mean of {reps} solves each (one process, one run)");
    println!(
        "{:<10} {:>7} {:>7} {:>7} {:>7} {:>12} {:>12} {:>12} {:>8}",
        "problem", "steps_a", "steps_c", "mescd_a", "mescd_c", "adapter_us", "oneshot_us", "closure_us", "ratio"
    );
    let rob = Hand::new(Robertson);
    let atol = vec![1e-8, 1e-10, 1e-8];
    let opts = SimOptions {
        rtol: 1e-6,
        atol: Some(atol.clone()),
        linear_solver: LinearSolverChoice::Sparse,
        ..Default::default()
    };
    let (ya, sa, ta, to) = time_runs(&rob, &opts, 1e11, reps);
    let (yc, sc, tc) = baseline::robertson(1e-6, &atol, 1e11, reps, LinearSolverChoice::Sparse).expect("closure run");
    row(
        "robertson",
        sa,
        sc,
        mescd(&ya, &ROBERTSON_REF, 1e-6, 1e-6),
        mescd(&yc, &ROBERTSON_REF, 1e-6, 1e-6),
        ta,
        to,
        tc,
    );

    let akzo = Hand::new(ChemAkzo);
    let opts = SimOptions {
        rtol: 1e-6,
        atol_scale: 1e-6,
        linear_solver: LinearSolverChoice::Sparse,
        ..Default::default()
    };
    let (ya, sa, ta, to) = time_runs(&akzo, &opts, 180.0, reps);
    let (yc, sc, tc) = baseline::chemakzo(1e-6, 1e-6, 180.0, reps, LinearSolverChoice::Sparse).expect("closure run");
    row(
        "chemakzo",
        sa,
        sc,
        mescd(&ya, &CHEMAKZO_REF, 1e-6, 1e-6),
        mescd(&yc, &CHEMAKZO_REF, 1e-6, 1e-6),
        ta,
        to,
        tc,
    );
    println!("ratio = adapter (reused Simulator) / closure; oneshot = simulate() incl. setup");
    let (cpu, wall) = (cpu::thread_cpu_seconds() - c0, w0.elapsed().as_secs_f64());
    println!(
        "whole bench: wall {wall:.2} s, thread CPU {cpu:.2} s (wall/CPU = {:.2}: machine load)",
        wall / cpu
    );
}

#[allow(clippy::too_many_arguments)]
fn row(name: &str, sa: usize, sc: usize, ma: f64, mc: f64, ta: Duration, to: Duration, tc: Duration) {
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    println!(
        "{:<10} {:>7} {:>7} {:>7.2} {:>7.2} {:>12.1} {:>12.1} {:>12.1} {:>8.2}",
        name,
        sa,
        sc,
        ma,
        mc,
        us(ta),
        us(to),
        us(tc),
        us(ta) / us(tc)
    );
}
