//! The paper's main study at one ambient temperature
//! (`systems/ev_heat_pump/experiments/paper_m7.toml`), run whole through the
//! experiment runner once on 1 thread and once on 2 threads (issue 6: goal
//! under 60 s wall). Prints the wall time of each, the number of stage
//! simulations and their mean time, the parallel speed-up, and whether both
//! runs wrote byte-identical `kpis.csv` and `schedules.csv`.
//!
//! It then times one validation re-simulation (1800 s with a snapshot every
//! 10 s) as one integration against the former segmented path (one
//! integration per 10 s segment, each restarted from the previous final
//! state), reproduced here by [`Segmented`], which chains back-end runs.
//!
//! Run with `cargo bench --bench study`. Environment: `STUDY_REPS=5` for more
//! timing repetitions of the re-simulation comparison;
//! `STUDY_RESIM_ONLY=0,10,10,6.67,3.33,3.33` (kW per stage) to skip the study
//! and time only that re-simulation; `STUDY_COMPARE_SEGMENTED=1` to run the
//! study once more with the former segmented runs and list the output lines
//! that differ; `STUDY_FULL_GRID=1` to run it once more on the full grid
//! (without pruning, as before issue 14) and print the wall-time ratio and
//! whether the schedules are identical; `STUDY_THREE_STATE=1` to time the
//! three-state study (`paper_m7_3state.toml`) against the two-state one.

use kirchhoff::experiment::{
    run_experiment, Backend, BackendError, ModelBackend, Results, RunOptions, RunOutcome, RunRequest, Strategy, ZERO_C,
};
use kirchhoff::sim::System;
use kirchhoff::Session;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

const EXPERIMENT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/systems/ev_heat_pump/experiments/paper_m7.toml"
);
const THREE_STATE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/systems/ev_heat_pump/experiments/paper_m7_3state.toml"
);

/// A back end that counts and times the runs of the one it wraps. A run with
/// a start state is a DP stage simulation (cost matrix, forward pass or
/// reconstruction); the others are whole-cycle runs.
struct Counting<'a, B: Backend> {
    inner: &'a B,
    stage_runs: AtomicUsize,
    stage_nanos: AtomicU64,
    other_runs: AtomicUsize,
    other_nanos: AtomicU64,
}

impl<'a, B: Backend> Counting<'a, B> {
    fn new(inner: &'a B) -> Self {
        Self {
            inner,
            stage_runs: AtomicUsize::new(0),
            stage_nanos: AtomicU64::new(0),
            other_runs: AtomicUsize::new(0),
            other_nanos: AtomicU64::new(0),
        }
    }
}

impl<B: Backend> Backend for Counting<'_, B> {
    type Sim = B::Sim;
    fn new_sim(&self) -> Result<Self::Sim, BackendError> {
        self.inner.new_sim()
    }
    fn run(&self, sim: &mut Self::Sim, req: &RunRequest) -> Result<RunOutcome, BackendError> {
        let t = Instant::now();
        let r = self.inner.run(sim, req);
        let ns = t.elapsed().as_nanos() as u64;
        let (n, s) = if req.start.is_some() {
            (&self.stage_runs, &self.stage_nanos)
        } else {
            (&self.other_runs, &self.other_nanos)
        };
        n.fetch_add(1, Ordering::Relaxed);
        s.fetch_add(ns, Ordering::Relaxed);
        r
    }
    fn grid_x(&self, state: &kirchhoff::experiment::StateSnapshot, names: &[String]) -> Result<Vec<f64>, BackendError> {
        self.inner.grid_x(state, names)
    }
    fn reinit(
        &self,
        profile: &kirchhoff::experiment::StateSnapshot,
        names: &[String],
        x: &[f64],
    ) -> Result<kirchhoff::experiment::StateSnapshot, BackendError> {
        self.inner.reinit(profile, names, x)
    }
    fn model_id(&self) -> String {
        self.inner.model_id()
    }
}

struct StudyRun {
    wall: f64,
    stage_runs: usize,
    stage_s: f64,
    other_runs: usize,
    other_s: f64,
    results: Results,
    dir: PathBuf,
}

fn run_study<B: Backend>(exp: &kirchhoff::experiment::Experiment, backend: &B, threads: usize, tag: &str) -> StudyRun {
    let dir = std::env::temp_dir().join(format!("kirchhoff-study-bench-{}-{tag}{threads}t", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let counting = Counting::new(backend);
    let mut options = RunOptions::new(&dir);
    options.threads = Some(threads);
    let t = Instant::now();
    let results = run_experiment(exp, &counting, &options).unwrap_or_else(|e| panic!("study fails: {e}"));
    let wall = t.elapsed().as_secs_f64();
    StudyRun {
        wall,
        stage_runs: counting.stage_runs.load(Ordering::Relaxed),
        stage_s: counting.stage_nanos.load(Ordering::Relaxed) as f64 * 1e-9,
        other_runs: counting.other_runs.load(Ordering::Relaxed),
        other_s: counting.other_nanos.load(Ordering::Relaxed) as f64 * 1e-9,
        results,
        dir,
    }
}

fn same_file(a: &Path, b: &Path, name: &str) -> bool {
    match (std::fs::read(a.join(name)), std::fs::read(b.join(name))) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// The validation re-simulation of a DP schedule: 1800 s, heat steps every
/// `stage_s`, the experiment's series, and a snapshot every `sample_s`.
fn resimulation(exp: &kirchhoff::experiment::Experiment, heat_kw: &[f64], stage_s: f64, sample_s: f64) -> RunRequest {
    let s = &exp.scenario;
    let t_end = s.t_end();
    let n = (t_end / sample_s + 1e-9).floor() as usize;
    RunRequest {
        ambient_K: s.ambient_C[0] + ZERO_C,
        t0: 0.0,
        t_end,
        schedule: heat_kw
            .iter()
            .enumerate()
            .map(|(k, q)| (k as f64 * stage_s, vec![q * 1e3]))
            .collect(),
        start: None,
        overrides: s.overrides.clone(),
        series: (!exp.outputs.series.is_empty()).then(|| (exp.outputs.series.clone(), exp.outputs.interval)),
        snapshot_times: (0..=n).map(|i| i as f64 * sample_s).collect(),
    }
}

/// The former `ModelBackend::run` for requests with snapshots: one
/// integration per interval between snapshot times, each restarted from the
/// previous final state, outputs concatenated. Requests without interior
/// snapshot times go straight to the wrapped back end, as they did before.
struct Segmented<'a, B: Backend>(&'a B);

impl<B: Backend> Backend for Segmented<'_, B> {
    type Sim = B::Sim;
    fn new_sim(&self) -> Result<Self::Sim, BackendError> {
        self.0.new_sim()
    }
    fn run(&self, sim: &mut Self::Sim, req: &RunRequest) -> Result<RunOutcome, BackendError> {
        let mut bounds: Vec<f64> = req
            .snapshot_times
            .iter()
            .copied()
            .filter(|t| *t > req.t0 && *t < req.t_end)
            .collect();
        if bounds.is_empty() {
            return self.0.run(sim, req);
        }
        bounds.push(req.t_end);
        let mut piece = req.clone();
        // Only the first piece keeps a snapshot at `t0` (the start state).
        piece.snapshot_times.retain(|t| (*t - req.t0).abs() < 1e-9);
        piece.snapshot_times.truncate(1);
        let mut t0 = req.t0;
        let mut total: Option<RunOutcome> = None;
        for b in bounds {
            piece.t0 = t0;
            piece.t_end = b;
            let o = self.0.run(sim, &piece)?;
            piece.start = Some(o.final_state.clone());
            piece.snapshot_times.clear();
            total = Some(match total {
                None => o,
                Some(mut acc) => {
                    // The measured values of the whole run: the first piece's start, the last's end.
                    acc.measured.end = o.measured.end.clone();
                    if let (Some(s), Some(ns)) = (acc.series.as_mut(), o.series) {
                        for (k, t) in ns.t.iter().enumerate() {
                            if s.t.last().is_some_and(|l| (l - t).abs() < 1e-12) {
                                continue;
                            }
                            s.t.push(*t);
                            for (col, ncol) in s.values.iter_mut().zip(&ns.values) {
                                col.push(ncol[k]);
                            }
                        }
                    }
                    acc.final_state = o.final_state;
                    acc
                }
            });
            let acc = total.as_mut().expect("set above");
            if b < req.t_end {
                acc.snapshots.push(acc.final_state.clone());
            }
            t0 = b;
        }
        Ok(total.expect("at least one piece"))
    }
    fn grid_x(&self, state: &kirchhoff::experiment::StateSnapshot, names: &[String]) -> Result<Vec<f64>, BackendError> {
        self.0.grid_x(state, names)
    }
    fn reinit(
        &self,
        profile: &kirchhoff::experiment::StateSnapshot,
        names: &[String],
        x: &[f64],
    ) -> Result<kirchhoff::experiment::StateSnapshot, BackendError> {
        self.0.reinit(profile, names, x)
    }
    fn model_id(&self) -> String {
        self.0.model_id()
    }
}

/// Lines of `name` that differ between two output directories, as `-old` / `+new` pairs.
fn diff_lines(old: &Path, new: &Path, name: &str, max: usize) -> Vec<String> {
    let read = |d: &Path| std::fs::read_to_string(d.join(name)).unwrap_or_default();
    let (a, b) = (read(old), read(new));
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    let mut out = Vec::new();
    if la.len() != lb.len() {
        out.push(format!("{name}: {} lines vs {}", la.len(), lb.len()));
    }
    for (x, y) in la.iter().zip(&lb) {
        if x != y && out.len() < 2 * max {
            out.push(format!("-{x}"));
            out.push(format!("+{y}"));
        }
    }
    out
}

fn main() {
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "load average before: {}",
        load.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
    );
    let mut session = Session::new();
    let exp = session
        .read_experiment(EXPERIMENT)
        .unwrap_or_else(|e| panic!("experiment does not parse: {e}"));
    let t = Instant::now();
    let model = session
        .compile_file(exp.system_path(Path::new(EXPERIMENT)))
        .unwrap_or_else(|e| panic!("model does not compile: {e}"));
    println!("compiled {} in {:.2} s", exp.system, t.elapsed().as_secs_f64());
    // Solver settings as `kirchhoff run` derives them.
    let opts = exp.solver.sim_options();
    let backend = ModelBackend::new(model.compiled(), &exp, opts.clone()).expect("names bind");
    // The change of a measured variable over a run.
    let change = |o: &RunOutcome, var: &str| {
        let i = exp.measured.iter().position(|v| v == var).expect("measured variable");
        o.measured.end[i] - o.measured.start[i]
    };

    let dp = exp
        .cases
        .iter()
        .find_map(|c| match &c.strategy {
            Strategy::Dp(dp) => Some(dp),
            _ => None,
        })
        .expect("the study has a DP case");
    // `STUDY_RESIM_ONLY=0,10,...` (kW per stage) skips the study and times only the re-simulation.
    let only: Option<Vec<f64>> = std::env::var("STUDY_RESIM_ONLY")
        .ok()
        .map(|s| s.split(',').map(|x| x.trim().parse().expect("kW values")).collect());
    let runs: Vec<StudyRun> = match only {
        Some(_) => Vec::new(),
        None => [1, 2].iter().map(|&n| run_study(&exp, &backend, n, "")).collect(),
    };
    for (r, n) in runs.iter().zip([1, 2]) {
        let entries: usize = r.results.matrix_entries.iter().map(|e| e.entries).sum();
        println!(
            "{n} thread(s): wall {:.1} s; {} stage simulations ({} cost-matrix entries), summed {:.1} s, \
             mean {:.1} ms each; {} whole-cycle runs, summed {:.1} s",
            r.wall,
            r.stage_runs,
            entries,
            r.stage_s,
            r.stage_s / r.stage_runs.max(1) as f64 * 1e3,
            r.other_runs,
            r.other_s
        );
    }
    if let [a, b] = &runs[..] {
        println!(
        "speed-up 1 -> 2 threads: {:.2} (wall {:.1} s -> {:.1} s); stage simulations per wall second {:.0} -> {:.0}",
        a.wall / b.wall,
        a.wall,
        b.wall,
        a.stage_runs as f64 / a.wall,
        b.stage_runs as f64 / b.wall
    );
        for f in ["kpis.csv", "schedules.csv"] {
            println!("{f} identical for 1 and 2 threads: {}", same_file(&a.dir, &b.dir, f));
        }
    }

    // One validation re-simulation: continuous with snapshots vs the former segments.
    let heat_kw = only
        .or_else(|| {
            runs.first()
                .and_then(|r| r.results.dp.first())
                .map(|d| d.values.iter().map(|v| v[0]).collect())
        })
        .expect("the study has a DP solution");
    let req = resimulation(&exp, &heat_kw, dp.stage_s, dp.sample_s);
    let reps: usize = std::env::var("STUDY_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let old_backend = Segmented(&backend);
    let mut sim = backend.new_sim().expect("simulator");
    let (mut best_new, mut best_old) = (f64::INFINITY, f64::INFINITY);
    let mut outs = None;
    for _ in 0..reps {
        let t = Instant::now();
        let new = backend.run(&mut sim, &req).expect("continuous re-simulation runs");
        best_new = best_new.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let old = old_backend.run(&mut sim, &req).expect("segmented re-simulation runs");
        best_old = best_old.min(t.elapsed().as_secs_f64());
        outs = Some((new, old));
    }
    let (new, old) = outs.expect("reps >= 1");
    // Largest difference relative to the larger magnitude (floored at the variable's nominal value).
    let m = model.compiled();
    let rel = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .zip(m.nominal())
            .map(|((x, y), n)| (x - y).abs() / x.abs().max(y.abs()).max(n.abs()).max(1e-12))
            .enumerate()
            .fold((0, 0.0), |b, (i, d)| if d > b.1 { (i, d) } else { b })
    };
    let (worst, dy) = rel(&new.final_state.y, &old.final_state.y);
    let snap_dy = new
        .snapshots
        .iter()
        .zip(&old.snapshots)
        .map(|(a, b)| rel(&a.y, &b.y).1)
        .fold(0.0, f64::max);
    println!(
        "validation re-simulation {heat_kw:?} kW, 1800 s with {} snapshots (best of {reps}): continuous {:.3} s, \
         segmented {:.3} s, ratio segmented/continuous {:.2}",
        new.snapshots.len(),
        best_new,
        best_old,
        best_old / best_new,
    );
    println!(
        "  continuous vs segmented: final state max rel. difference {dy:.1e} (`{}`), snapshots {snap_dy:.1e}; \
         battery heat {:.6e} J vs {:.6e} J, OCV energy {:.6e} J vs {:.6e} J",
        m.y_names()[worst],
        change(&new, "Q_batt_in"),
        change(&old, "Q_batt_in"),
        change(&new, "E_ocv"),
        change(&old, "E_ocv"),
    );
    // Which is closer to the truth: both against a continuous run at a 1000 times tighter tolerance.
    let mut tight = opts.clone();
    tight.rtol *= 1e-3;
    tight.atol_scale *= 1e-3;
    let reference_backend = ModelBackend::new(m, &exp, tight).expect("names bind");
    let mut ref_sim = reference_backend.new_sim().expect("simulator");
    let reference = reference_backend.run(&mut ref_sim, &req).expect("reference runs");
    let err = |o: &RunOutcome| {
        let d = |v: &str| ((change(o, v) - change(&reference, v)) / change(&reference, v)).abs();
        (
            rel(&o.final_state.y, &reference.final_state.y).1,
            d("E_ocv"),
            d("Q_batt_in"),
            d("T_cab_int_K"),
        )
    };
    for (name, o) in [("continuous", &new), ("segmented", &old)] {
        let (y, e, q, c) = err(o);
        println!(
            "  {name} vs rtol {:.0e} reference: final state {y:.1e}, OCV energy {e:.1e}, battery heat {q:.1e}, \
             cabin T integral {c:.1e} (relative)",
            opts.rtol * 1e-3
        );
    }
    // `STUDY_COMPARE_SEGMENTED=1`: the whole study again with the former segmented runs (2 threads),
    // and the lines of the outputs that differ from the continuous runs.
    if std::env::var_os("STUDY_COMPARE_SEGMENTED").is_some() {
        if let Some(new_run) = runs.get(1) {
            let old_run = run_study(&exp, &old_backend, 2, "segmented-");
            println!("segmented study, 2 threads: wall {:.1} s", old_run.wall);
            for f in ["kpis.csv", "schedules.csv", "reconstruction.csv"] {
                let d = diff_lines(&old_run.dir, &new_run.dir, f, 40);
                println!(
                    "{f}: {} (old segmented -, new continuous +)",
                    if d.is_empty() { "identical" } else { "differs" }
                );
                for l in d {
                    println!("  {l}");
                }
            }
            let _ = std::fs::remove_dir_all(&old_run.dir);
        }
    }
    // `STUDY_FULL_GRID=1`: the study again on the full grid (2 threads), as before pruning.
    if std::env::var_os("STUDY_FULL_GRID").is_some() {
        if let Some(pruned) = runs.get(1) {
            let mut full = exp.clone();
            for c in &mut full.cases {
                if let Strategy::Dp(dp) = &mut c.strategy {
                    dp.prune = false;
                }
            }
            let f = run_study(&full, &backend, 2, "full-");
            let entries = |r: &StudyRun| r.results.matrix_entries.iter().map(|e| e.entries).sum::<usize>();
            println!(
                "full grid, 2 threads: wall {:.1} s, {} stage simulations ({} entries); pruned {:.1} s, {} ({} entries); \
                 ratio full/pruned {:.2}; schedules.csv identical: {}",
                f.wall,
                f.stage_runs,
                entries(&f),
                pruned.wall,
                pruned.stage_runs,
                entries(pruned),
                f.wall / pruned.wall,
                same_file(&f.dir, &pruned.dir, "schedules.csv")
            );
            let _ = std::fs::remove_dir_all(&f.dir);
        }
    }
    // `STUDY_THREE_STATE=1`: the three-state study (heater core as a grid state), 2 threads.
    if std::env::var_os("STUDY_THREE_STATE").is_some() {
        if let Some(two) = runs.get(1) {
            let exp3 = session
                .read_experiment(THREE_STATE)
                .unwrap_or_else(|e| panic!("three-state experiment does not parse: {e}"));
            let backend3 = ModelBackend::new(model.compiled(), &exp3, exp3.solver.sim_options()).expect("names bind");
            let r3 = run_study(&exp3, &backend3, 2, "3state-");
            let entries = |r: &StudyRun| r.results.matrix_entries.iter().map(|e| e.entries).sum::<usize>();
            println!(
                "three-state study, 2 threads: wall {:.1} s, {} stage simulations ({} entries); two-state {:.1} s; \
                 ratio three/two {:.2}",
                r3.wall,
                r3.stage_runs,
                entries(&r3),
                two.wall,
                r3.wall / two.wall
            );
            let _ = std::fs::remove_dir_all(&r3.dir);
        }
    }
    for r in &runs {
        let _ = std::fs::remove_dir_all(&r.dir);
    }
}
