//! Measures where the dense LU of the Newton iteration matrix becomes
//! slower than the sparse one, the data behind
//! `kirchhoff::sim::LinearSolverChoice::DENSE_MAX_N`.
//!
//! `cargo bench --bench lu_crossover` prints, first, the mean time of one
//! numeric factorisation plus one solve, and of one solve alone
//! (`kirchhoff::sim::testing::lu_times`)
//! for synthetic patterns of growing size and density and for the Jacobian
//! patterns of real models, then whole simulations of the real models with
//! either LU forced. `REPS` scales the repetitions. Every figure is the least
//! of several rounds (the machine is shared; the least is the one with the
//! fewest interruptions), the two LUs alternating round by round.

use kirchhoff::codegen::CscPattern;
use kirchhoff::sim::testing::lu_times;
use kirchhoff::sim::System as _;
use kirchhoff::sim::{LinearSolverChoice, Method, OutputSpec, SimOptions, Simulator};
use kirchhoff::Session;
use std::time::{Duration, Instant};

/// A pattern with the diagonal, the first `band` off-diagonals on both sides
/// and every `stride`-th further entry of each column (0: none).
fn pattern(n: usize, band: usize, stride: usize) -> CscPattern {
    let mut col_ptr = vec![0];
    let mut row_idx = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let d = i.abs_diff(j);
            if d <= band || (stride > 0 && (i * 7 + j * 3) % stride == 0) {
                row_idx.push(i);
            }
        }
        col_ptr.push(row_idx.len());
    }
    CscPattern { n, col_ptr, row_idx }
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn main() {
    let reps: usize = std::env::var("REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(2000);
    println!("one numeric LU + one solve, and one solve alone (µs), same pattern both ways");
    println!("pattern            |    n |  nnz | density | LU+solve sparse | dense | dense/sparse | solve sparse | dense | dense/sparse");
    println!("-------------------|------|------|---------|-----------------|-------|--------------|--------------|-------|-------------");
    let rounds = 7;
    let show = |name: &str, p: &CscPattern| {
        let mut best = [(Duration::MAX, Duration::MAX); 2];
        for _ in 0..rounds {
            let t = lu_times(p, reps / rounds);
            for (b, t) in best.iter_mut().zip(t) {
                *b = (b.0.min(t.0), b.1.min(t.1));
            }
        }
        let dens = p.nnz() as f64 / (p.n * p.n) as f64;
        let [(fs, fd), (ss, sd)] = best;
        println!(
            "{name:<18} | {:>4} | {:>4} | {:>7.3} | {:>15.2} | {:>5.2} | {:>12.2} | {:>12.3} | {:>5.3} | {:>6.2}",
            p.n,
            p.nnz(),
            dens,
            us(fs),
            us(fd),
            us(fd) / us(fs),
            us(ss),
            us(sd),
            us(sd) / us(ss)
        );
    };
    for n in [4, 8, 12, 16, 24, 32, 43, 48, 64, 96, 128, 192] {
        show("tridiagonal", &pattern(n, 1, 0));
        show("band 3", &pattern(n, 3, 0));
        show("band 1 + 1/32 fill", &pattern(n, 1, 32));
        show("band 1 + 1/8 fill", &pattern(n, 1, 8));
        show("band 2 + 1/3 fill", &pattern(n, 2, 3));
        show("full", &pattern(n, n, 0));
    }
    let models = [
        ("robertson", "systems/testset/robertson.toml"),
        ("vanderpol", "systems/testset/vanderpol.toml"),
        ("chemakzo", "systems/testset/chemakzo.toml"),
        ("hires", "systems/testset/hires.toml"),
        ("orego", "systems/testset/orego.toml"),
        ("pollution", "systems/testset/pollution.toml"),
        ("ev_heat_pump", "systems/ev_heat_pump/model.toml"),
    ];
    let mut compiled = Vec::new();
    for (name, file) in models {
        let model = Session::new().compile_file(file).expect("model compiles");
        show(name, model.compiled().jacobian_pattern());
        compiled.push((name, model));
    }

    println!();
    println!("whole runs (µs, least of the runs) of the compiled models with either LU forced");
    println!("model        |  t_end | method   | sparse | dense | dense/sparse | steps");
    println!("-------------|--------|----------|--------|-------|--------------|------");
    for (name, model) in &compiled {
        // The EV model as a DP stage runs it (ESDIRK34, the study's tolerances); the
        // test-set problems as the compiled-vs-hand benchmark does.
        let (t_end, method, rtol, atol, runs) = match *name {
            "robertson" => (1e11, Method::Bdf, 1e-6, 1e-6, 20),
            "vanderpol" => (2000.0, Method::Bdf, 1e-6, 1e-6, 20),
            "chemakzo" => (180.0, Method::Bdf, 1e-6, 1e-6, 20),
            "hires" => (321.8122, Method::Bdf, 1e-6, 1e-6, 20),
            "orego" => (360.0, Method::Bdf, 1e-6, 1e-6, 20),
            "pollution" => (60.0, Method::Bdf, 1e-6, 1e-6, 20),
            _ => (900.0, Method::Esdirk34, 1e-4, 1e-5, 5),
        };
        let time = |lin: LinearSolverChoice| {
            let opts = SimOptions {
                method,
                rtol,
                atol_scale: atol,
                linear_solver: lin,
                ..SimOptions::default()
            };
            let mut sim = Simulator::new(model.compiled(), &opts).expect("simulator");
            sim.set_params(model.params().as_slice());
            let start = sim.initial_state(0.0);
            let mut steps = 0;
            let t0 = Instant::now();
            for _ in 0..runs {
                steps = sim
                    .run(&start, t_end, &OutputSpec::final_only())
                    .expect("runs")
                    .stats
                    .steps;
            }
            (t0.elapsed() / runs as u32, steps)
        };
        let (ts, steps) = time(LinearSolverChoice::Sparse);
        let (td, _) = time(LinearSolverChoice::Dense);
        let m = if method == Method::Bdf { "bdf" } else { "esdirk34" };
        println!(
            "{name:<12} | {t_end:>6.0e} | {m:<8} | {:>6.0} | {:>5.0} | {:>12.2} | {steps}",
            us(ts),
            us(td),
            us(td) / us(ts)
        );
    }
}
