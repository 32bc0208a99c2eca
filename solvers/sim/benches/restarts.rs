//! 10^4 restarts of a 300 s run on a 100-unknown sparse DAE (50 thermal
//! states + 50 algebraic heat flows), the DP's inner loop: each run starts
//! from a different grid state (states only, algebraics re-solved) with one
//! of four heater powers. Run: `cargo bench -p kirchhoff-sim --bench restarts`.

use std::time::Instant;

#[path = "util/cpu.rs"]
mod cpu;

use kirchhoff_sim::testing::{bench_chain, Hand};
use kirchhoff_sim::{Method, OutputSpec, SimOptions, Simulator, StartState, System};

fn main() {
    let m = Hand::new(bench_chain());
    let nodes = m.n() / 2;
    let runs = 10_000;
    println!(
        "restarts: {} unknowns ({} states), {} runs of 300 s, FinalOnly output, one thread",
        m.n(),
        nodes,
        runs
    );
    println!(
        "{:<9} {:>7} {:>10} {:>12} {:>12} {:>10} {:>8}",
        "method", "rtol", "setup_us", "run_wall_us", "run_cpu_us", "steps/run", "lu/run"
    );
    for (method, rtol) in [(Method::Bdf, 1e-4), (Method::Bdf, 1e-6), (Method::Esdirk34, 1e-4)] {
        let opts = SimOptions {
            method,
            rtol,
            atol_scale: rtol,
            ..Default::default()
        };
        let t0 = Instant::now();
        let mut sim = Simulator::new(&m, &opts).expect("setup");
        let setup = t0.elapsed();
        let base = m.default_params();
        let powers = [0.0, 250.0, 500.0, 1000.0];
        let (mut steps, mut lus) = (0usize, 0usize);
        let (t0, c0) = (Instant::now(), cpu::thread_cpu_seconds());
        for k in 0..runs {
            let mut p = base.clone();
            p[4] = powers[k % 4];
            sim.set_params(&p);
            // A grid of start states: a uniform offset plus a gradient.
            let off = (k % 50) as f64 * 0.4 - 10.0;
            let grad = ((k / 50) % 20) as f64 * 0.05;
            let y: Vec<f64> = (0..nodes).map(|i| 293.15 + off + grad * i as f64).collect();
            let start = StartState {
                t: 0.0,
                y,
                d: vec![],
                initial: true,
            };
            let r = sim.run(&start, 300.0, &OutputSpec::final_only()).expect("run");
            steps += r.stats.steps;
            lus += r.stats.lu_factorisations;
        }
        let per = t0.elapsed() / runs as u32;
        let cpu_per = (cpu::thread_cpu_seconds() - c0) / runs as f64;
        println!(
            "{:<9} {:>7.0e} {:>10.1} {:>12.1} {:>12.1} {:>10.1} {:>8.1}",
            format!("{method:?}"),
            rtol,
            setup.as_secs_f64() * 1e6,
            per.as_secs_f64() * 1e6,
            cpu_per * 1e6,
            steps as f64 / runs as f64,
            lus as f64 / runs as f64,
        );
    }
}
