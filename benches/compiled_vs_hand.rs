//! Benchmark: a model compiled from TOML against the same equations written
//! by hand as diffsol closures, in one process, at equal tolerances and with
//! the same linear algebra.
//!
//! `cargo bench --bench compiled_vs_hand` prints, per problem and per LU, the
//! time per run of both (this thread's on-CPU time, the least of 15 round
//! means, rounds of about 100 ms or of `REPS` runs), their ratio, step counts
//! and the accuracy (mescd) reached. Each comparison uses one LU on both sides: the simulator's sparse
//! LU (`LinearSolverChoice::Sparse`) for the first ratio, its dense LU
//! (`Dense`) for the second; the hand-written closures get the same LU type
//! (`kirchhoff::sim::testing::baseline`). `auto` names the one `Auto` picks.
//! For a profiler, `ONLY=hires,orego`, `LU=sparse|dense` and `SIDE=hand|compiled`
//! narrow the run, and `REPS=n` fixes the runs per round (15 rounds).
//! The compiled models are the test-set files in `systems/testset/`.
//! Robertson's algebraic equation is solved explicitly by the analysis (the
//! compiled model is the index-0 form); Akzo Nobel's `y6` is declared
//! `irreducible`, so it is the same index-1 DAE as the hand-written one.
//! References: the Bari test set's (Mazzia & Magherini) for ROBER, CHEMAKZO,
//! HIRES, OREGO and POLLU (see `kirchhoff::sim::testing`); for Van der Pol
//! (mu = 1000, not the test set's scaling) a hand-written run at rtol 1e-10.

use kirchhoff::sim::testing::{baseline, mescd, CHEMAKZO_REF, HIRES_REF, OREGO_REF, POLLU_REF, ROBERTSON_REF};
use kirchhoff::sim::{LinearSolverChoice as Lin, OutputSpec, SimOptions};
use kirchhoff::Session;
use std::time::{Duration, Instant};

/// Time this thread has spent on a CPU (Linux `/proc/thread-self/schedstat`,
/// nanoseconds), or `None` elsewhere. On a shared machine, wall time also
/// counts the waits for a core; on-CPU time does not.
fn on_cpu() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok().map(Duration::from_nanos)
}

/// `f`'s result and the time it took: on-CPU time where the system gives it, else wall time.
fn timed<R>(f: impl FnOnce() -> R) -> (R, Duration) {
    let (c0, w0) = (on_cpu(), Instant::now());
    let r = f();
    let d = match (c0, on_cpu()) {
        (Some(a), Some(b)) => b.saturating_sub(a),
        _ => w0.elapsed(),
    };
    (r, d)
}

/// A compiled test-set model, ready to run to `t_end` with the outputs `names`.
struct Compiled {
    model: kirchhoff::Model,
    out: OutputSpec,
    t_end: f64,
}

impl Compiled {
    fn new(file: &str, names: &[&str], t_end: f64) -> Self {
        let model = Session::new().compile_file(file).expect("test-set model compiles");
        let vars: Vec<String> = names.iter().map(|n| n.to_string()).collect();
        let idx = model.output_indices(&vars).expect("variables exist");
        let out = OutputSpec {
            times: kirchhoff::sim::OutputTimes::FinalOnly,
            vars: Some(idx),
            snapshots: Vec::new(),
        };
        Compiled { model, out, t_end }
    }

    /// Final values of the outputs and steps of `reps` runs (simulator set-up included, as
    /// the hand-written side includes building its problem).
    fn run(&self, opts: &SimOptions, reps: usize) -> (Vec<f64>, usize) {
        let mut sim = kirchhoff::sim::Simulator::new(self.model.compiled(), opts).expect("simulator");
        sim.set_params(self.model.params().as_slice());
        let start = sim.initial_state(0.0);
        let mut last = None;
        for _ in 0..reps {
            let r = sim.run(&start, self.t_end, &self.out).expect("run succeeds");
            last = Some((r.values[0].clone(), r.stats.steps));
        }
        last.expect("reps > 0")
    }

    /// Whether `Auto` picks the dense LU for this model.
    fn auto_dense(&self, opts: &SimOptions) -> bool {
        let auto = SimOptions {
            linear_solver: Lin::Auto,
            ..opts.clone()
        };
        kirchhoff::sim::Simulator::new(self.model.compiled(), &auto)
            .expect("simulator")
            .dense_lu()
    }
}

/// One problem: its hand-written run for an LU, its compiled file, outputs,
/// end time, compiled options, reference and mescd tolerances.
struct Problem<'a> {
    name: &'a str,
    /// The hand-written run with an LU, repeated a number of times.
    hand: &'a dyn Fn(Lin, usize) -> baseline::Outcome,
    file: &'a str,
    names: &'a [&'a str],
    t_end: f64,
    opts: SimOptions,
    reference: &'a [f64],
    /// `(atol, rtol)` of the mixed error in mescd.
    scd: (f64, f64),
}

fn main() {
    // Runs per round: `REPS`, or as many as fill about 100 ms of the first hand-written run's
    // time, since the kernel updates a running thread's on-CPU time only at ticks (ms).
    let reps_env: Option<usize> = std::env::var("REPS").ok().and_then(|s| s.parse().ok());
    // `ONLY=hires,orego` runs only those problems (for a profiler).
    let only: Option<Vec<String>> = std::env::var("ONLY")
        .ok()
        .map(|s| s.split(',').map(|n| n.trim().to_string()).collect());
    // `SIDE=hand` or `SIDE=compiled` runs only that side (for a profiler: the
    // instructions of one side per run are then the whole process's, less its set-up).
    let side = std::env::var("SIDE").ok();
    let run_hand = side.as_deref() != Some("compiled");
    let run_compiled = side.as_deref() != Some("hand");
    // `LU=sparse` or `LU=dense` runs only that LU.
    let lus: Vec<Lin> = match std::env::var("LU").as_deref() {
        Ok("sparse") => vec![Lin::Sparse],
        Ok("dense") => vec![Lin::Dense],
        _ => vec![Lin::Sparse, Lin::Dense],
    };
    println!(
        "Each ratio compares compiled and hand-written runs with the same LU; times are per run, on-CPU ({}), the least of 15 round means (rounds of about 100 ms).",
        if on_cpu().is_some() { "schedstat" } else { "wall, no schedstat" },
    );
    println!(
        "problem    | n h/c | LU     | hand-written (µs) | compiled (µs) | ratio | steps hand/compiled | mescd hand/compiled | auto"
    );
    println!(
        "-----------|-------|--------|-------------------|---------------|-------|---------------------|---------------------|------"
    );

    // Van der Pol has no test-set reference at mu = 1000; a tight hand-written run stands in.
    let (vdp_ref, _, _) = baseline::van_der_pol(1e-10, 1e-12, 2000.0, 1, Lin::Sparse).expect("reference run");
    let rob_atol = [1e-8, 1e-10, 1e-8];
    let pollu_names: Vec<String> = (1..=20).map(|i| format!("y{i}")).collect();
    let pollu_names: Vec<&str> = pollu_names.iter().map(String::as_str).collect();
    let problems = [
        // Robertson: rtol 1e-6, per-component atol (1e-8, 1e-10, 1e-8), as in the sim tests.
        Problem {
            name: "robertson",
            hand: &|lin, reps| baseline::robertson(1e-6, &rob_atol, 1e11, reps, lin),
            file: "systems/testset/robertson.toml",
            names: &["y1", "y2", "y3"],
            t_end: 1e11,
            opts: SimOptions {
                rtol: 1e-6,
                atol: Some(vec![1e-8, 1e-10]),
                ..SimOptions::default()
            },
            reference: &ROBERTSON_REF,
            scd: (1e-6, 1e-6),
        },
        // Chemical Akzo Nobel: rtol = atol = 1e-6 (chemakzo.toml gives every unknown nominal = 1).
        Problem {
            name: "chemakzo",
            hand: &|lin, reps| baseline::chemakzo(1e-6, 1e-6, 180.0, reps, lin),
            file: "systems/testset/chemakzo.toml",
            names: &["y1", "y2", "y3", "y4", "y5", "y6"],
            t_end: 180.0,
            opts: SimOptions {
                rtol: 1e-6,
                atol_scale: 1e-6,
                ..SimOptions::default()
            },
            reference: &CHEMAKZO_REF,
            scd: (1e-6, 1e-6),
        },
        // Van der Pol, mu = 1000, to t = 2000: rtol = atol = 1e-6 on both unknowns.
        Problem {
            name: "vanderpol",
            hand: &|lin, reps| baseline::van_der_pol(1e-6, 1e-6, 2000.0, reps, lin),
            file: "systems/testset/vanderpol.toml",
            names: &["y1", "y2"],
            t_end: 2000.0,
            opts: SimOptions {
                rtol: 1e-6,
                atol: Some(vec![1e-6, 1e-6]),
                ..SimOptions::default()
            },
            reference: &vdp_ref,
            scd: (1e-6, 1e-6),
        },
        // HIRES: rtol 1e-6, atol 1e-8 on every unknown (the final values are of order 1e-3).
        Problem {
            name: "hires",
            hand: &|lin, reps| baseline::hires(1e-6, 1e-8, 321.8122, reps, lin),
            file: "systems/testset/hires.toml",
            names: &["Pr", "Pfr", "PrX", "PfrX", "PrX2", "PfrX2", "PfrX2E", "E"],
            t_end: 321.8122,
            opts: SimOptions {
                rtol: 1e-6,
                atol: Some(vec![1e-8; 8]),
                ..SimOptions::default()
            },
            reference: &HIRES_REF,
            scd: (1e-8, 1e-6),
        },
        // OREGO: rtol = atol = 1e-6, the test set's uniform setting.
        Problem {
            name: "orego",
            hand: &|lin, reps| baseline::orego(1e-6, 1e-6, 360.0, reps, lin),
            file: "systems/testset/orego.toml",
            names: &["y1", "y2", "y3"],
            t_end: 360.0,
            opts: SimOptions {
                rtol: 1e-6,
                atol: Some(vec![1e-6; 3]),
                ..SimOptions::default()
            },
            reference: &OREGO_REF,
            scd: (1e-6, 1e-6),
        },
        // POLLU: rtol = atol = 1e-6, the test set's uniform setting.
        Problem {
            name: "pollution",
            hand: &|lin, reps| baseline::pollution(1e-6, 1e-6, 60.0, reps, lin),
            file: "systems/testset/pollution.toml",
            names: &pollu_names,
            t_end: 60.0,
            opts: SimOptions {
                rtol: 1e-6,
                atol: Some(vec![1e-6; 20]),
                ..SimOptions::default()
            },
            reference: &POLLU_REF,
            scd: (1e-6, 1e-6),
        },
    ];
    // The machine is shared: each figure is the least, over `ROUNDS` rounds, of the mean
    // on-CPU time of `per_round` runs, the hand-written and the compiled runs alternating
    // round by round. Each side's set-up (problem or simulator) is inside its round.
    // The machine's speed also changes by tens of percent for seconds at a time: many
    // short rounds give both sides a round at its fast speed.
    const ROUNDS: usize = 15;
    // A side that did not run (`SIDE`) shows as NaN.
    let us = |d: Duration| {
        if d == Duration::MAX {
            f64::NAN
        } else {
            d.as_secs_f64() * 1e6
        }
    };
    for p in problems
        .iter()
        .filter(|p| only.as_ref().is_none_or(|o| o.iter().any(|n| n == p.name)))
    {
        let compiled = Compiled::new(p.file, p.names, p.t_end);
        let nc = kirchhoff::sim::System::n(compiled.model.compiled());
        let auto_dense = compiled.auto_dense(&p.opts);
        // The estimate is wall time (never less than on-CPU time), so rounds are at most 100 ms.
        let per_round = match reps_env {
            Some(r) => r.max(1),
            None => {
                let (_, _, one) = (p.hand)(Lin::Sparse, 10).expect("baseline");
                ((0.1 / one.as_secs_f64().max(1e-6)) as usize).max(1)
            }
        };
        for &lin in &lus {
            let opts = SimOptions {
                linear_solver: lin,
                ..p.opts.clone()
            };
            let (mut th, mut tc) = (Duration::MAX, Duration::MAX);
            let (mut hand, mut comp) = (None, None);
            for _ in 0..ROUNDS {
                if run_hand {
                    let ((yh, sh, _), t) = timed(|| (p.hand)(lin, per_round).expect("baseline"));
                    th = th.min(t / per_round as u32);
                    hand = Some((yh, sh));
                }
                if run_compiled {
                    let ((yc, sc), t) = timed(|| compiled.run(&opts, per_round));
                    tc = tc.min(t / per_round as u32);
                    comp = Some((yc, sc));
                }
            }
            let none = || (vec![f64::NAN; p.reference.len()], 0);
            let ((yh, sh), (yc, sc)) = (hand.unwrap_or_else(none), comp.unwrap_or_else(none));
            let (a, r) = p.scd;
            println!(
                "{:<10} | {:>2}/{:<2} | {:<6} | {:>17.1} | {:>13.1} | {:>5.2} | {:>9} / {:<9} | {:>9.2} / {:<9.2} | {}",
                p.name,
                yh.len(),
                nc,
                if lin == Lin::Sparse { "sparse" } else { "dense" },
                us(th),
                us(tc),
                us(tc) / us(th),
                sh,
                sc,
                mescd(&yh, p.reference, a, r),
                mescd(&yc, p.reference, a, r),
                if auto_dense { "dense" } else { "sparse" },
            );
        }
    }
}
