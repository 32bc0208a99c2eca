//! Work-precision table for Kirchhoff's engine on ROBER (as a DAE) and
//! CHEMAKZO, in the format `bench/peers/peers.py` prints for scipy and
//! CasADi/IDAS. Run: `cargo bench -p kirchhoff-sim --bench peers`.
//!
//! Tolerances: rtol = tol; atol = tol for CHEMAKZO, and for ROBER
//! (1e-2, 1e-4, 1e-2) x tol per component (y2 ends near 1e-13). mescd uses
//! atol/rtol = 1: `-log10 max |err_i| / (1 + |ref_i|)` for every tool.

use std::time::Instant;

use kirchhoff_sim::testing::{mescd, ChemAkzo, Hand, Robertson, CHEMAKZO_REF, ROBERTSON_REF};
use kirchhoff_sim::{Method, OutputSpec, SimOptions, Simulator, System};

fn bench<S: System>(name: &str, m: &S, t_end: f64, reference: &[f64], atol: &dyn Fn(f64) -> Vec<f64>, method: Method) {
    for k in 4..=10 {
        let tol = 10f64.powi(-k);
        let opts = SimOptions {
            method,
            rtol: tol,
            atol: Some(atol(tol)),
            max_steps: 1_000_000,
            ..Default::default()
        };
        let mut sim = Simulator::new(m, &opts).expect("setup");
        let start = sim.initial_state(0.0);
        let reps = 20;
        let t0 = Instant::now();
        let mut res = None;
        for _ in 0..reps {
            res = Some(sim.run(&start, t_end, &OutputSpec::final_only()));
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
        let tool = format!("kirchhoff-{}", if method == Method::Bdf { "bdf" } else { "esdirk34" });
        match res.unwrap() {
            Ok(r) => println!(
                "{:<22} {:<10} {:>7.0e} {:>7.2} {:>10.3} {:>7}",
                tool,
                name,
                tol,
                mescd(&r.final_state.y, reference, 1.0, 1.0),
                ms,
                r.stats.steps
            ),
            Err(e) => println!(
                "{:<22} {:<10} {:>7.0e} {:>7} {:>10.3} {:>7}  ({})",
                tool,
                name,
                tol,
                "fail",
                ms,
                "-",
                e.code()
            ),
        }
    }
}

fn main() {
    println!(
        "{:<22} {:<10} {:>7} {:>7} {:>10} {:>7}",
        "tool", "problem", "tol", "mescd", "time_ms", "steps"
    );
    let rob = Hand::new(Robertson);
    let akzo = Hand::new(ChemAkzo);
    for method in [Method::Bdf, Method::Esdirk34] {
        bench(
            "robertson",
            &rob,
            1e11,
            &ROBERTSON_REF,
            &|t| vec![1e-2 * t, 1e-4 * t, 1e-2 * t],
            method,
        );
        bench("chemakzo", &akzo, 180.0, &CHEMAKZO_REF, &|t| vec![t; 6], method);
    }
}
