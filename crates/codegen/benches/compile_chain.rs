//! Analysis + code generation time on a flattened thermal chain of N
//! capacitors and N-1 conductors (see `kirchhoff_analysis::testing::thermal_chain`).
//! Run with `cargo bench -p kirchhoff-codegen --bench compile_chain`
//! (`CHAIN_SIZES=100,30000` to choose the sizes).

use kirchhoff_analysis::testing::thermal_chain;
use kirchhoff_codegen::{compile, System};
use kirchhoff_dae::FunctionRegistry;
use std::time::Instant;

/// CPU time of this thread in seconds, so that the figures mean something
/// on a machine shared with other jobs.
fn cpu_time() -> Option<f64> {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
}

/// Best wall time and best CPU time over `reps` runs.
fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let (mut wall, mut cpu) = (f64::INFINITY, f64::INFINITY);
    let mut out = None;
    for _ in 0..reps {
        let c0 = cpu_time();
        let t = Instant::now();
        let r = f();
        wall = wall.min(t.elapsed().as_secs_f64());
        if let (Some(a), Some(b)) = (c0, cpu_time()) {
            cpu = cpu.min(b - a);
        }
        out = Some(r);
    }
    (wall, cpu, out.expect("at least one repetition"))
}

fn main() {
    let registry = FunctionRegistry::new();
    println!("times: best of several runs; wall clock, and in brackets CPU time of the thread;");
    println!("us/eq, rhs_us and jac_us (one evaluation) are CPU time");
    println!(
        "{:>6} {:>7} {:>7} {:>17} {:>17} {:>17} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8}",
        "N",
        "eqs",
        "vars",
        "analysis_ms",
        "codegen_ms",
        "total_ms",
        "us/eq",
        "states",
        "tape",
        "jac_nnz",
        "rhs_us",
        "jac_us"
    );
    // `CHAIN_SIZES=100,30000` overrides the sizes.
    let sizes: Vec<usize> = std::env::var("CHAIN_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![100, 1000, 10000]);
    for n in sizes {
        let dae = thermal_chain(n);
        let reps = if n >= 10000 { 3 } else { 5 };
        let (ta, ca, cm) = best_of(reps, || kirchhoff_analysis::analyse(&dae).expect("chain analyses"));
        let (tc, cc, m) = best_of(reps, || compile(&dae, &cm, &registry).expect("chain compiles"));
        let s = m.stats();
        // Evaluation cost at the start point, for reference.
        let p = m.default_params();
        let (mut y, mut d) = (vec![0.0; m.n()], vec![0.0; m.n_discrete()]);
        m.start(&p, &mut y, &mut d);
        let mut ws = m.workspace();
        let mut f = vec![0.0; m.n()];
        let mut jv = vec![0.0; m.jacobian_pattern().nnz()];
        let evals = 200;
        let (_, t_rhs, _) = best_of(3, || {
            for _ in 0..evals {
                m.rhs(0.0, &y, &d, &p, &mut ws, &mut f).expect("finite");
            }
        });
        let t_rhs = t_rhs / evals as f64;
        let (_, t_jac, _) = best_of(3, || {
            for _ in 0..evals {
                m.jacobian(0.0, &y, &d, &p, &mut ws, &mut jv).expect("finite");
            }
        });
        let t_jac = t_jac / evals as f64;
        let both = |w: f64, c: f64| format!("{:.2} [{:.2}]", w * 1e3, c * 1e3);
        println!(
            "{:>6} {:>7} {:>7} {:>17} {:>17} {:>17} {:>7.2} {:>7} {:>8} {:>8} {:>8.1} {:>8.1}",
            n,
            dae.equations.len(),
            dae.variables.len(),
            both(ta, ca),
            both(tc, cc),
            both(ta + tc, ca + cc),
            (ca + cc) * 1e6 / dae.equations.len() as f64,
            s.n_states,
            s.tape_len,
            s.jac_nnz,
            t_rhs * 1e6,
            t_jac * 1e6
        );
    }
}
