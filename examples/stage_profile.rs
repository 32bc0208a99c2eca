//! Profiling driver for the DP's unit of work: one 300 s stage of the
//! heat-pump EV model (`systems/ev_heat_pump/model.toml`) restarted from a
//! saved state, at the DP study's solver settings (ESDIRK34, rtol 1e-4,
//! atol 1e-5 x nominal).
//!
//! `cargo run --release --example stage_profile -- [N]` runs the −7 °C case
//! with 10 kW battery heating to 1200 s, then repeats the 1200→1500 s stage
//! `N` times (default 200) and prints the time per stage (mean and median),
//! the solver statistics of one stage and a few final values, so that a
//! change to the solver path can be checked for both speed and results.
//! `-- N --compare-checks` instead alternates batches of 10 stages with the
//! external calls' domain checks (issue 17: after every accepted step and
//! recorded point) on and off, prints both timings and their ratio, and
//! times the check alone per accepted step. `-- N --compare-hints` does the
//! same with the remembered table intervals on and off (issue 14), and also
//! checks that both give the same final state, bit for bit. `-- N --compare-jit`
//! likewise alternates the tape's native code (issue 14) with the
//! interpreter, and also prints the JIT's compile time. `STAGE_LU=dense` runs
//! everything with the dense LU instead of the one `Auto` picks (sparse).

use kirchhoff::codegen::System;
use kirchhoff::sim::OutputSpec;
use kirchhoff::{Method, Session, SimSpec};
use std::time::Instant;

const MODEL: &str = "systems/ev_heat_pump/model.toml";
const STAGE_X: [f64; 8] = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    let mut s = Session::new();
    let model = s.compile_file(MODEL).unwrap_or_else(|e| panic!("{e}"));
    // `STAGE_DUMP=path` saves the compiled model as JSON (for inspecting the tape).
    if let Ok(path) = std::env::var("STAGE_DUMP") {
        model
            .save_compiled(std::path::Path::new(&path))
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let mut p = model.params();
    p.set("T_amb", -7.0 + 273.15).unwrap();
    let heat: Vec<f64> = [0.0, 0.0, 0.0, 0.0, 10.0, 10.0, 10.0, 10.0]
        .iter()
        .map(|k| k * 1000.0)
        .collect();
    p.set_table("batt_heat", &STAGE_X, &heat).unwrap();
    let spec = SimSpec {
        t_end: 1200.0,
        interval: Some(1200.0),
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        linear_solver: match std::env::var("STAGE_LU").as_deref() {
            Ok("dense") => kirchhoff::sim::LinearSolverChoice::Dense,
            _ => kirchhoff::sim::LinearSolverChoice::Auto,
        },
        ..SimSpec::default()
    };
    let first = model.simulate(&p, &spec).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = model.simulator(&p, &spec).unwrap_or_else(|e| panic!("{e}"));
    // One warm-up stage, whose statistics and final state are printed.
    let r = sim
        .run(&first.final_state, 1500.0, &OutputSpec::final_only())
        .unwrap_or_else(|e| panic!("{e}"));
    if std::env::args().any(|a| a == "--compare-jit") {
        compare_jit(n, &model, &mut sim, &first.final_state);
        return;
    }
    let compare: Option<(&str, fn(bool))> = if std::env::args().any(|a| a == "--compare-checks") {
        Some(("checks", kirchhoff::codegen::set_domain_checks))
    } else if std::env::args().any(|a| a == "--compare-hints") {
        Some(("hints", kirchhoff::codegen::set_table_hints))
    } else {
        None
    };
    if let Some((what, switch)) = compare {
        let (mut on, mut off) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let mut finals: [Option<Vec<f64>>; 2] = [None, None];
        for k in 0..n.div_ceil(10) * 2 {
            let enabled = k % 2 == 0;
            switch(enabled);
            for _ in 0..10 {
                let t = Instant::now();
                let r = sim
                    .run(&first.final_state, 1500.0, &OutputSpec::final_only())
                    .unwrap_or_else(|e| panic!("{e}"));
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if enabled {
                    on.push(ms)
                } else {
                    off.push(ms)
                }
                finals[enabled as usize].get_or_insert(r.final_state.y);
            }
        }
        switch(true);
        let identical = finals[0]
            .iter()
            .zip(finals[1].iter())
            .all(|(a, b)| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        // Median, 10th percentile and minimum.
        let q = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[v.len() / 10], v[0])
        };
        let ((m1, p1, n1), (m0, p0, n0)) = (q(&mut on), q(&mut off));
        println!(
            "{} stages each: {what} on median {m1:.3} / p10 {p1:.3} / min {n1:.3} ms, off {m0:.3} / {p0:.3} / {n0:.3} ms; \
             ratio on/off median {:.4}, p10 {:.4}, min {:.4}; final states bit-identical: {identical}",
            on.len(),
            m1 / m0,
            p1 / p0,
            n1 / n0
        );
        if what != "checks" {
            return;
        }
        // The check alone, on the workspace of an evaluation at the stage's
        // end state, times the stage's accepted steps: the machine's noise
        // does not enter this figure.
        let c = model.compiled();
        let mut ws = c.workspace();
        let fs = &r.final_state;
        let mut f = vec![0.0; c.n()];
        c.rhs(1500.0, &fs.y, &fs.d, p.as_slice(), &mut ws, &mut f)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut warnings = Vec::new();
        let reps = 200_000;
        let t = Instant::now();
        for _ in 0..reps {
            c.check_domains(1500.0, std::hint::black_box(&ws), false, &mut warnings)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        let ns = t.elapsed().as_secs_f64() * 1e9 / reps as f64;
        let per_stage_ms = ns * r.stats.steps as f64 * 1e-6;
        println!(
            "check_domains: {ns:.1} ns per accepted step x {} steps = {per_stage_ms:.4} ms per stage = {:.3} % of the min stage ({n0:.3} ms, checks off)",
            r.stats.steps,
            100.0 * per_stage_ms / n0
        );
        return;
    }
    let mut times = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        sim.run(&first.final_state, 1500.0, &OutputSpec::final_only())
            .unwrap_or_else(|e| panic!("{e}"));
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = times.iter().sum::<f64>() / n.max(1) as f64;
    times.sort_by(f64::total_cmp);
    let median = times.get(n / 2).copied().unwrap_or(f64::NAN);
    let min = times.first().copied().unwrap_or(f64::NAN);
    let st = &r.stats;
    println!(
        "stage 1200-1500 s: steps {} (rejected {}), rhs {}, jac {}, LU {}, events {}",
        st.steps, st.rejected_steps, st.rhs_evals, st.jac_evals, st.lu_factorisations, st.events
    );
    let c = model.compiled();
    println!(
        "  n = {}, nnz(J) = {}, roots = {}",
        c.n(),
        c.jacobian_pattern().nnz(),
        c.n_roots()
    );
    let names = c.y_names();
    for var in ["cabinAir.T", "batt.T", "batt.SOC", "sup.T"] {
        if let Some(i) = names.iter().position(|x| x == var) {
            println!("  final {var} = {:.9}", r.final_state.y[i]);
        }
    }
    println!("{n} runs: mean {mean:.3} ms, median {median:.3} ms, min {min:.3} ms per stage");
}

/// `--compare-jit`: stage times with the JIT and with the interpreter, in
/// alternating batches of 10 so that the machine's load affects both alike.
fn compare_jit(
    n: usize,
    model: &kirchhoff::Model,
    sim: &mut kirchhoff::sim::Simulator<'_, kirchhoff::codegen::CompiledModel>,
    start: &kirchhoff::StartState,
) {
    use kirchhoff::codegen::jit;
    match jit::compile_time(model.compiled()) {
        Some((t, ops)) => println!(
            "JIT compile time of the right-hand side ({ops} ops, tape of {}): {:.2} ms",
            model.compiled().stats().tape_len,
            t.as_secs_f64() * 1e3
        ),
        None => println!("the JIT does not compile this model here: only the interpreter runs"),
    }
    let mut finals = Vec::new();
    for on in [true, false] {
        jit::set_jit(on);
        let r = sim
            .run(start, 1500.0, &OutputSpec::final_only())
            .unwrap_or_else(|e| panic!("{e}"));
        finals.push(r.final_state.y.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
    }
    println!(
        "final state bit-identical with the JIT and the interpreter: {}",
        finals[0] == finals[1]
    );
    let (mut on, mut off) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n.div_ceil(10) * 2 {
        let native = k % 2 == 0;
        jit::set_jit(native);
        for _ in 0..10 {
            let t = Instant::now();
            sim.run(start, 1500.0, &OutputSpec::final_only())
                .unwrap_or_else(|e| panic!("{e}"));
            let ms = t.elapsed().as_secs_f64() * 1e3;
            if native {
                on.push(ms)
            } else {
                off.push(ms)
            }
        }
    }
    jit::set_jit(true);
    let q = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[v.len() / 10], v[0])
    };
    let ((m1, p1, n1), (m0, p0, n0)) = (q(&mut on), q(&mut off));
    println!(
        "{} stages each: JIT median {m1:.3} / p10 {p1:.3} / min {n1:.3} ms, interpreter {m0:.3} / {p0:.3} / {n0:.3} ms; \
         ratio JIT/interpreter median {:.4}, p10 {:.4}, min {:.4}",
        on.len(),
        m1 / m0,
        p1 / p0,
        n1 / n0
    );
}
