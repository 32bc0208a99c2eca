//! Executes the cases of an experiment on a [`Backend`]: baselines and schedules as single runs,
//! the DP as cost matrix → backward pass per weighting → forward (reconstructed) pass →
//! continuous re-simulation (paper Sec. 5.3, steps 1–5).

use std::path::PathBuf;
use std::sync::Mutex;

use kirchhoff_dp::{
    backward, compute_cost_matrix, forward, BackwardOptions, ComputeOptions, Grid, Problem, PrunedDp, StageOutcome,
    StageQuery, Weighting,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::backend::{Backend, BackendError, Measured, RunOutcome, RunRequest, Series, StateSnapshot};
use crate::error::ExperimentError;
use crate::kpi::{condition_holds, constraints_met, cost_terms, kpis, Kpis, RunMeta, ZERO_C};
use crate::schema::{Case, DpSpec, ExhaustiveSpec, Experiment, Normalise, OnFailure, ReinitRule, Strategy, Unit};
use crate::shard::RunCheckpoint;

/// Progress reported to the caller (the CLI draws bars from it).
#[derive(Debug, Clone, PartialEq)]
pub enum ProgressEvent {
    /// A step started (human-readable).
    Step(String),
    /// Progress of a batch of simulations: a DP case's cost matrix or an exhaustive search.
    Runs {
        /// What the batch is, for the bar's label: `cost matrix` or `exhaustive search`.
        phase: &'static str,
        /// Case name.
        case: String,
        /// Ambient temperature in °C.
        ambient_C: f64,
        /// Entries available.
        done: usize,
        /// Total entries.
        total: usize,
    },
}

/// Options of [`run_experiment`].
pub struct RunOptions<'a> {
    /// Output directory (created if missing). Results appear there only when complete; see
    /// [`crate::output`].
    pub out_dir: PathBuf,
    /// Worker threads; `None` uses rayon's default (the number of CPUs).
    pub threads: Option<usize>,
    /// Progress callback, called from worker threads.
    pub progress: Option<&'a (dyn Fn(&ProgressEvent) + Sync)>,
    /// Extra input files to record verbatim under `inputs/`: (file name, contents), for example
    /// the experiment file and the system file as read.
    pub inputs: Vec<(String, String)>,
    /// Cost-matrix entries between two checkpoint writes.
    pub checkpoint_every: usize,
    /// Compute only this shard's share of the cost matrices and write it (no results); see
    /// [`crate::shard`].
    pub shard: Option<crate::shard::Shard>,
    /// The experiment file, recorded in a shard's `shard.json` so that a merge can find it.
    pub experiment_file: Option<PathBuf>,
}

impl<'a> RunOptions<'a> {
    /// Defaults for an output directory: all CPUs, no progress, checkpoint every 256 entries.
    pub fn new(out_dir: impl Into<PathBuf>) -> RunOptions<'a> {
        RunOptions {
            out_dir: out_dir.into(),
            threads: None,
            progress: None,
            inputs: Vec::new(),
            checkpoint_every: 256,
            shard: None,
            experiment_file: None,
        }
    }
}

/// One completed run (a row of `kpis.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Case name.
    pub case: String,
    /// Strategy keyword.
    pub strategy: String,
    /// Weighting name for DP rows, empty otherwise.
    pub weights: String,
    /// Ambient temperature in °C.
    pub ambient_C: f64,
    /// KPIs, in `[kpi]` order and units.
    pub kpis: Kpis,
    /// Controls applied: `(start_s, values in the controls' units)` per stage (one row for a
    /// constant strategy).
    pub schedule: Vec<(f64, Vec<f64>)>,
    /// Recorded series (`[outputs] series`).
    pub series: Option<Series>,
    /// Whether the run meets each `[constraint]`, in file order (empty without constraints).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<bool>,
}

/// A DP state trajectory sampled at fixed times: `x[i]` (one entry per grid state, each in its
/// declared unit) at `t[i]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Samples {
    /// Times in s.
    pub t: Vec<f64>,
    /// States, each in its grid unit.
    pub x: Vec<Vec<f64>>,
}

impl Samples {
    /// `(t, x[j])` points of state `j`, for plotting.
    pub fn points(&self, j: usize) -> Vec<(f64, f64)> {
        self.t.iter().zip(&self.x).map(|(t, x)| (*t, x[j])).collect()
    }
}

/// The result of one DP weighting at one ambient temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpRecord {
    /// Case name.
    pub case: String,
    /// Weighting name.
    pub weights: String,
    /// Ambient temperature in °C.
    pub ambient_C: f64,
    /// Grid state variables.
    pub vars: Vec<String>,
    /// Each state's unit.
    pub units: Vec<Unit>,
    /// Grid points per state, in its unit.
    pub grid: Vec<Vec<f64>>,
    /// Control index per stage (padded with 0 after an infeasible stage).
    pub controls: Vec<usize>,
    /// Control values per stage, in the controls' units (`[control]` order).
    pub values: Vec<Vec<f64>>,
    /// First infeasible stage of the forward pass, if any.
    pub infeasible_stage: Option<usize>,
    /// J_0(x_0) predicted by the backward pass.
    pub predicted_cost: f64,
    /// Cost of the forward (reconstructed) pass.
    pub forward_cost: f64,
    /// Cost of the continuous re-simulation, with the same normalisation.
    pub resimulated_cost: f64,
    /// Reconstructed trajectory (stage-wise re-initialised runs, paper step 4).
    pub reconstructed: Samples,
    /// Continuous re-simulation (paper step 5).
    pub resimulated: Samples,
    /// Max |reconstructed − re-simulated| per state, in its unit.
    pub max_gap: Vec<f64>,
    /// Mean |reconstructed − re-simulated| per state, in its unit.
    pub mean_gap: Vec<f64>,
    /// With `profile_iterations`: the schedule (control indices) of each solution, the first
    /// from the `profile` case, each later one from the previous one's re-simulation.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub profile_schedules: Vec<Vec<usize>>,
    /// With `profile_iterations`: whether the last solution reproduced the schedule whose
    /// re-simulation gave its profile (a fixed point) within the allowed iterations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile_converged: Option<bool>,
}

/// The size of one DP case's cost matrix and how many of its entries are infeasible.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatrixRecord {
    /// Case name.
    pub case: String,
    /// Ambient temperature in °C.
    pub ambient_C: f64,
    /// Stage simulations (entries) the DP needed, including those loaded from a checkpoint:
    /// every entry of the full grid, or with `prune` the entries reachable from the initial
    /// state (see [`kirchhoff_dp::PrunedDp`]). A shard's record counts its share.
    pub entries: usize,
    /// Entries of the full grid (stages × grid points × controls).
    #[serde(default)]
    pub grid_entries: usize,
    /// Whether the matrix was pruned to the reachable entries.
    #[serde(default)]
    pub pruned: bool,
    /// Entries that are infeasible: the back end said so, or its simulation failed and the
    /// DP's `on_solver_failure = "infeasible"` counted the failure as infeasible.
    pub infeasible: usize,
}

/// One schedule of an exhaustive search with its cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RankedSchedule {
    /// Control index per stage.
    pub controls: Vec<usize>,
    /// Cost J of the continuous run (the DP's re-simulated cost); `None` if the run was
    /// infeasible.
    pub cost: Option<f64>,
}

/// The exhaustive search of one weighting at one ambient temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExhaustiveRecord {
    /// Case name.
    pub case: String,
    /// The DP case searched.
    pub of: String,
    /// Weighting name.
    pub weights: String,
    /// Ambient temperature in °C.
    pub ambient_C: f64,
    /// The DP case's control set, in the controls' units.
    pub control_set: Vec<Vec<f64>>,
    /// Every schedule, sorted by cost (ties and infeasible runs by enumeration order,
    /// infeasible last); rank r is `ranked[r - 1]`.
    pub ranked: Vec<RankedSchedule>,
    /// The DP's schedule (control indices).
    pub dp_controls: Vec<usize>,
    /// The DP's re-simulated cost as recorded by the DP case.
    pub dp_resimulated_cost: f64,
    /// The DP schedule's cost within this enumeration (the same request, so equal to
    /// `dp_resimulated_cost` for a deterministic back end).
    pub dp_cost: Option<f64>,
    /// 1-based rank of the DP schedule: one plus the number of schedules strictly cheaper.
    pub dp_rank: usize,
}

impl ExhaustiveRecord {
    /// Control values per stage of a schedule.
    pub fn values(&self, controls: &[usize]) -> Vec<Vec<f64>> {
        controls.iter().map(|c| self.control_set[*c].clone()).collect()
    }

    /// Feasible costs in increasing order.
    pub fn costs(&self) -> Vec<f64> {
        self.ranked.iter().filter_map(|r| r.cost).collect()
    }

    /// Minimum, median and maximum of the feasible costs (NaN if none is feasible).
    pub fn distribution(&self) -> (f64, f64, f64) {
        let c = self.costs();
        if c.is_empty() {
            return (f64::NAN, f64::NAN, f64::NAN);
        }
        let n = c.len();
        let median = if n % 2 == 1 {
            c[n / 2]
        } else {
            0.5 * (c[n / 2 - 1] + c[n / 2])
        };
        (c[0], median, c[n - 1])
    }

    /// The DP's re-simulated cost minus the optimum, absolute and in % of the optimum.
    pub fn gap(&self) -> (f64, f64) {
        let opt = self.ranked.first().and_then(|r| r.cost).unwrap_or(f64::NAN);
        let d = self.dp_resimulated_cost - opt;
        (d, 100.0 * d / opt)
    }
}

/// Sampled grid-state profiles of the bound cases, for plots (paper Fig. 17).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileRecord {
    /// Case name.
    pub case: String,
    /// Ambient temperature in °C.
    pub ambient_C: f64,
    /// Variables.
    pub vars: Vec<String>,
    /// Samples.
    pub samples: Samples,
}

/// Everything an experiment produced.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Results {
    /// All runs, in case order, then ambient order, then weighting order.
    pub runs: Vec<RunRecord>,
    /// DP details, same order as the DP rows of `runs`.
    pub dp: Vec<DpRecord>,
    /// Baseline profiles used by DP cases.
    pub profiles: Vec<ProfileRecord>,
    /// Cost-matrix entries evaluated per DP case and ambient (including loaded ones).
    pub matrix_entries: Vec<MatrixRecord>,
    /// Exhaustive searches, in case order, then ambient order, then weighting order.
    #[serde(default)]
    pub exhaustive: Vec<ExhaustiveRecord>,
    /// The calibration's fit, if the experiment has `[calibration]`.
    // Left out when absent, so that the recorded inputs of other experiments keep their bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::calibration::CalibrationRecord>,
    /// A shard's run checkpoints and how many runs each holds (for its `shard.json`).
    #[serde(skip)]
    pub shard_runs: Vec<(String, usize)>,
}

/// Runs an experiment and writes its outputs to `options.out_dir`.
pub fn run_experiment<B: Backend>(
    exp: &Experiment,
    backend: &B,
    options: &RunOptions<'_>,
) -> Result<Results, ExperimentError> {
    let pool =
        match options.threads {
            Some(n) => Some(rayon::ThreadPoolBuilder::new().num_threads(n).build().map_err(|e| {
                ExperimentError::ThreadPool {
                    threads: n,
                    reason: e.to_string(),
                }
            })?),
            None => None,
        };
    let mut out = crate::output::OutputDir::begin(&options.out_dir)?;
    crate::shard::stamp_checkpoints(
        out.checkpoint_dir(),
        &crate::shard::checkpoint_stamp(exp, &backend.model_id(), &options.inputs),
    )?;
    let work = || -> Result<Results, ExperimentError> {
        // A calibration fits first; the cases then run at the fitted values.
        let (fitted, record) = match &exp.calibration {
            Some(cal) => {
                if let Some(cb) = options.progress {
                    cb(&ProgressEvent::Step(format!(
                        "calibration: {} parameters, {} targets",
                        cal.parameters.len(),
                        cal.targets.len()
                    )));
                }
                let record = crate::calibration::calibrate(exp, cal, backend)?;
                let mut e = exp.clone();
                for c in &mut e.cases {
                    c.overrides.extend(record.overrides());
                }
                (Some(e), Some(record))
            }
            None => (None, None),
        };
        let runner = Runner {
            exp: fitted.as_ref().unwrap_or(exp),
            backend,
            pool: SimPool {
                backend,
                idle: Mutex::new(Vec::new()),
            },
            options,
            checkpoint_dir: out.checkpoint_dir().to_path_buf(),
        };
        let mut results = runner.run_all()?;
        results.calibration = record;
        Ok(results)
    };
    let results = match &pool {
        Some(p) => p.install(work)?,
        None => work()?,
    };
    let model_id = backend.model_id();
    match options.shard {
        Some(shard) => crate::shard::write_shard(&mut out, exp, &model_id, shard, &results, options)?,
        None => crate::output::write_all(&mut out, exp, &model_id, &results, &options.inputs)?,
    }
    out.finish(&model_id)?;
    Ok(results)
}

/// Per-thread simulators: a worker takes an idle one (creating it on demand) and returns it.
struct SimPool<'b, B: Backend> {
    backend: &'b B,
    idle: Mutex<Vec<B::Sim>>,
}

impl<B: Backend> SimPool<'_, B> {
    fn run(&self, req: &RunRequest) -> Result<RunOutcome, BackendError> {
        let taken = self.idle.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut sim = match taken {
            Some(s) => s,
            None => self.backend.new_sim()?,
        };
        let r = self.backend.run(&mut sim, req);
        self.idle.lock().unwrap_or_else(|e| e.into_inner()).push(sim);
        r
    }
}

struct Runner<'a, B: Backend> {
    exp: &'a Experiment,
    backend: &'a B,
    pool: SimPool<'a, B>,
    options: &'a RunOptions<'a>,
    checkpoint_dir: PathBuf,
}

/// A single (non-DP) run with its snapshots kept for DP cases that depend on it.
/// What a single run gives, as a shard's checkpoint keeps it.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SingleRun {
    /// The run's start time (for its metadata).
    t0: f64,
    outcome: RunOutcome,
    schedule: Vec<(f64, Vec<f64>)>,
}

/// The single runs' checkpoint: keyed by the job list (case name and ambient of each).
type SingleCheckpoint = RunCheckpoint<Vec<(String, f64)>, SingleRun>;

/// One exhaustive schedule's run: infeasible, or the measured values.
#[derive(Debug, Clone, Serialize, Deserialize)]
enum ScheduleRun {
    Infeasible,
    Feasible(Measured),
}

/// An exhaustive search's checkpoint: keyed by the stage count and the control set.
type ExhaustiveCheckpoint = RunCheckpoint<(usize, Vec<Vec<f64>>), ScheduleRun>;

struct Single {
    case: usize,
    ambient_C: f64,
    outcome: RunOutcome,
    record: RunRecord,
}

impl<B: Backend> Runner<'_, B> {
    fn progress(&self, e: ProgressEvent) {
        if let Some(cb) = self.options.progress {
            cb(&e);
        }
    }

    fn ambients<'c>(&'c self, case: &'c Case) -> &'c [f64] {
        case.ambient_C.as_deref().unwrap_or(&self.exp.scenario.ambient_C)
    }

    fn overrides(&self, case: &Case) -> Vec<(String, f64)> {
        let mut o = self.exp.scenario.overrides.clone();
        o.extend(case.overrides.iter().cloned());
        o
    }

    /// Snapshot times every case needs: the sampling grid of the DP cases plus stage starts.
    fn snapshot_times(&self) -> Vec<f64> {
        let t_end = self.exp.scenario.t_end();
        let mut times = Vec::new();
        for c in &self.exp.cases {
            if let Strategy::Dp(dp) = &c.strategy {
                let n = (t_end / dp.sample_s).floor() as usize;
                times.extend((0..=n).map(|i| i as f64 * dp.sample_s));
                times.extend((0..dp.n_stages(t_end)).map(|k| k as f64 * dp.stage_s));
                times.push(t_end);
            }
        }
        times.sort_by(f64::total_cmp);
        times.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        times.retain(|t| *t <= t_end + 1e-9);
        times
    }

    /// The controls of a case's stage values in SI, per control.
    fn si(&self, values: &[f64]) -> Vec<f64> {
        self.exp
            .controls
            .iter()
            .zip(values)
            .map(|(c, v)| c.unit.to_si(*v))
            .collect()
    }

    /// A schedule in the controls' units as the back end's SI rows.
    fn si_schedule(&self, schedule: &[(f64, Vec<f64>)]) -> Vec<(f64, Vec<f64>)> {
        schedule.iter().map(|(t, v)| (*t, self.si(v))).collect()
    }

    /// The case's own schedule (in the controls' units): one row for a constant strategy, one
    /// per stage for a schedule; the controls' defaults for a DP or exhaustive case.
    fn case_schedule(&self, case: &Case) -> Vec<(f64, Vec<f64>)> {
        let defaults = || self.exp.controls.iter().map(|c| c.default).collect::<Vec<_>>();
        match &case.strategy {
            Strategy::Constant { values } => vec![(0.0, values.clone())],
            Strategy::Schedule { stage_s, values } => values
                .iter()
                .enumerate()
                .map(|(k, v)| (k as f64 * stage_s, v.clone()))
                .collect(),
            Strategy::Rule(r) => vec![(0.0, r.initial.clone())],
            Strategy::Dp(_) | Strategy::Exhaustive(_) => vec![(0.0, defaults())],
        }
    }

    fn t_end(&self, case: &Case) -> f64 {
        case.duration_s.unwrap_or_else(|| self.exp.scenario.t_end())
    }

    fn request(&self, case: &Case, ambient_C: f64) -> (RunRequest, Vec<(f64, Vec<f64>)>) {
        let schedule = self.case_schedule(case);
        let req = RunRequest {
            ambient_K: ambient_C + ZERO_C,
            t0: 0.0,
            t_end: self.t_end(case),
            schedule: self.si_schedule(&schedule),
            start: None,
            overrides: self.overrides(case),
            series: self.series_request(),
            snapshot_times: Vec::new(),
        };
        (req, schedule)
    }

    fn meta(&self, t0: f64, t_end: f64, ambient_C: f64) -> RunMeta {
        RunMeta {
            t0,
            t_end,
            repeat: self.exp.scenario.repeat as f64,
            ambient_K: ambient_C + ZERO_C,
        }
    }

    fn series_request(&self) -> Option<(Vec<String>, f64)> {
        let o = &self.exp.outputs;
        (!o.series.is_empty()).then(|| (o.series.clone(), o.interval))
    }

    fn backend_err(case: &str, ambient_C: f64) -> impl Fn(BackendError) -> ExperimentError + '_ {
        move |source| ExperimentError::Backend {
            case: case.to_string(),
            ambient_C,
            source,
        }
    }

    fn run_all(&self) -> Result<Results, ExperimentError> {
        let exp = self.exp;
        let times = self.snapshot_times();
        // Non-DP cases at their own ambients, plus those DP cases depend on at the DP ambients.
        let mut jobs: Vec<(usize, f64)> = Vec::new();
        for (i, c) in exp.cases.iter().enumerate() {
            if matches!(c.strategy, Strategy::Dp(_) | Strategy::Exhaustive(_)) {
                continue;
            }
            for &a in self.ambients(c) {
                jobs.push((i, a));
            }
        }
        for c in &exp.cases {
            if let Strategy::Dp(dp) = &c.strategy {
                for &a in self.ambients(c) {
                    for r in [&dp.baseline, &dp.profile].into_iter().chain(&dp.bounds_from) {
                        if let Some(i) = exp.cases.iter().position(|o| &o.name == r) {
                            if !jobs.iter().any(|(j, b)| *j == i && same(*b, a)) {
                                jobs.push((i, a));
                            }
                        }
                    }
                }
            }
        }
        // A shard runs its share of the jobs (job j is shard j mod N's) and the jobs its DP
        // cases start from; a complete checkpoint (a merge's) replaces them all.
        let needed: Vec<bool> = jobs
            .iter()
            .map(|&(i, a)| {
                exp.cases.iter().any(|c| match &c.strategy {
                    Strategy::Dp(dp) => {
                        self.ambients(c).iter().any(|b| same(*b, a))
                            && [&dp.baseline, &dp.profile]
                                .into_iter()
                                .chain(&dp.bounds_from)
                                .any(|r| *r == exp.cases[i].name)
                    }
                    _ => false,
                })
            })
            .collect();
        let shard = self.options.shard;
        let mine = |j: usize| shard.is_none_or(|s| s.owns(j));
        let key: Vec<(String, f64)> = jobs.iter().map(|&(i, a)| (exp.cases[i].name.clone(), a)).collect();
        let ckpt = self.checkpoint_dir.join(crate::shard::SINGLES_FILE);
        let cached = SingleCheckpoint::load_complete(&ckpt, &key, jobs.len());
        self.progress(ProgressEvent::Step(format!("{} single runs", jobs.len())));
        info!(runs = jobs.len(), cached = cached.is_some(), "single runs");
        let ran: Vec<Result<Option<SingleRun>, ExperimentError>> = jobs
            .par_iter()
            .enumerate()
            .map(|(j, &(i, a))| {
                if let Some(c) = &cached {
                    return Ok(Some(c[j].clone()));
                }
                if !mine(j) && !needed[j] {
                    return Ok(None);
                }
                let case = &exp.cases[i];
                let (mut req, schedule) = self.request(case, a);
                // A case with its own duration (a discharge test) is no DP's baseline or
                // profile, so it needs no snapshots.
                if case.duration_s.is_none() {
                    req.snapshot_times = times.clone();
                }
                let (outcome, schedule) = match &case.strategy {
                    Strategy::Rule(rule) => self.run_rule(rule, &req, a).map_err(Self::backend_err(&case.name, a))?,
                    _ => (self.pool.run(&req).map_err(Self::backend_err(&case.name, a))?, schedule),
                };
                info!(case = %case.name, ambient_C = a, "run finished");
                Ok(Some(SingleRun {
                    t0: req.t0,
                    outcome,
                    schedule,
                }))
            })
            .collect();
        let ran: Vec<Option<SingleRun>> = ran.into_iter().collect::<Result<_, _>>()?;
        let mut shard_runs = Vec::new();
        if shard.is_some() {
            let own = || RunCheckpoint {
                key: key.clone(),
                runs: ran
                    .iter()
                    .enumerate()
                    .map(|(j, r)| r.clone().filter(|_| mine(j)))
                    .collect(),
            };
            let n = RunCheckpoint::write_share(&ckpt, cached.as_ref().map(Vec::len), own)?;
            shard_runs.push((crate::shard::SINGLES_FILE.to_string(), n));
        }
        let singles: Vec<Result<Single, ExperimentError>> = jobs
            .iter()
            .zip(ran)
            .filter_map(|(&(i, a), r)| r.map(|r| (i, a, r)))
            .map(|(i, a, SingleRun { t0, outcome, schedule })| {
                let case = &exp.cases[i];
                let meta = self.meta(t0, outcome.final_state.t, a);
                let record = RunRecord {
                    case: case.name.clone(),
                    strategy: case.strategy.keyword().to_string(),
                    weights: String::new(),
                    ambient_C: a,
                    kpis: kpis(exp, &outcome.measured, &meta),
                    schedule,
                    series: outcome.series.clone(),
                    constraints: constraints_met(exp, &outcome.measured, &meta),
                };
                Ok(Single {
                    case: i,
                    ambient_C: a,
                    outcome,
                    record,
                })
            })
            .collect();
        let singles: Vec<Single> = singles.into_iter().collect::<Result<_, _>>()?;

        let mut results = Results {
            shard_runs,
            ..Results::default()
        };
        for (i, c) in exp.cases.iter().enumerate() {
            match &c.strategy {
                Strategy::Dp(dp) => {
                    for &a in self.ambients(c) {
                        self.run_dp(c, dp, a, &singles, &mut results)?;
                    }
                }
                // After all DP cases, which it compares with.
                Strategy::Exhaustive(_) => {}
                _ => {
                    for &a in self.ambients(c) {
                        if let Some(s) = singles.iter().find(|s| s.case == i && same(s.ambient_C, a)) {
                            results.runs.push(s.record.clone());
                        }
                    }
                }
            }
        }
        for c in &exp.cases {
            if let Strategy::Exhaustive(ex) = &c.strategy {
                for &a in self.ambients(c) {
                    self.run_exhaustive(c, ex, a, &singles, &mut results)?;
                }
            }
        }
        Ok(results)
    }

    /// A rule-based run: the sampled controller of [`crate::schema::RuleSpec`]. Each sample
    /// period is one back-end run from the state the previous one reached; the rules are
    /// evaluated on the values at its end. At the start they are evaluated on the initial
    /// state, and the first period is run again if they change the controls. Returns the
    /// joined outcome (measured at the first start and the last end, series and snapshots in
    /// order) and the schedule of control changes (in the controls' units).
    fn run_rule(
        &self,
        rule: &crate::schema::RuleSpec,
        req: &RunRequest,
        ambient_C: f64,
    ) -> Result<(RunOutcome, Vec<(f64, Vec<f64>)>), BackendError> {
        let exp = self.exp;
        let decide = |u: &mut Vec<f64>, m: &Measured, t0: f64, t: f64| {
            let meta = self.meta(t0, t, ambient_C);
            if let Some(r) = rule.rules.iter().find(|r| condition_holds(exp, &r.when, m, &meta)) {
                for (j, x) in &r.set {
                    u[*j] = *x;
                }
            }
        };
        let on_grid = |t: f64| match &req.series {
            Some((_, dt)) => ((t / dt) - (t / dt).round()).abs() < 1e-9,
            None => false,
        };
        let mut u = rule.initial.clone();
        let mut schedule: Vec<(f64, Vec<f64>)> = Vec::new();
        let mut state = req.start.clone();
        let mut t = req.t0;
        let mut start: Option<Vec<f64>> = None;
        let mut series: Option<Series> = None;
        let mut snapshots = Vec::new();
        let (mut lo, mut hi): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
        loop {
            let t1 = (t + rule.sample_s).min(req.t_end);
            let mut seg = req.clone();
            seg.t0 = t;
            seg.t_end = t1;
            seg.start = state.clone();
            seg.snapshot_times = req
                .snapshot_times
                .iter()
                .copied()
                .filter(|s| *s >= t - 1e-9 && *s < t1 - 1e-9)
                .collect();
            seg.schedule = vec![(t, self.si(&u))];
            let mut out = self.pool.run(&seg)?;
            if start.is_none() {
                // The rules at the start, on the initial state.
                let before = u.clone();
                let at_start = Measured {
                    start: out.measured.start.clone(),
                    end: out.measured.start.clone(),
                    lo: if out.measured.lo.is_empty() {
                        vec![]
                    } else {
                        out.measured.start.clone()
                    },
                    hi: if out.measured.hi.is_empty() {
                        vec![]
                    } else {
                        out.measured.start.clone()
                    },
                };
                decide(&mut u, &at_start, t, t);
                if u != before {
                    seg.schedule = vec![(t, self.si(&u))];
                    out = self.pool.run(&seg)?;
                }
                start = Some(out.measured.start.clone());
            }
            if schedule.last().is_none_or(|(_, v)| *v != u) {
                schedule.push((t, u.clone()));
            }
            // The extremes of the whole run are those of its periods.
            if lo.is_empty() {
                (lo, hi) = (out.measured.lo.clone(), out.measured.hi.clone());
            } else {
                lo.iter_mut().zip(&out.measured.lo).for_each(|(a, b)| *a = a.min(*b));
                hi.iter_mut().zip(&out.measured.hi).for_each(|(a, b)| *a = a.max(*b));
            }
            snapshots.extend(out.snapshots.drain(..));
            if let Some(s) = out.series.take() {
                match &mut series {
                    None => series = Some(s),
                    Some(acc) => {
                        // The period's first row is the previous one's last (the same
                        // state); a boundary off the output grid is dropped altogether.
                        let skip = usize::from(
                            s.t.first()
                                .is_some_and(|f| acc.t.last().is_some_and(|l| (l - f).abs() < 1e-9)),
                        );
                        if acc.t.last().is_some_and(|l| !on_grid(*l)) {
                            acc.t.pop();
                            acc.values.iter_mut().for_each(|c| {
                                c.pop();
                            });
                        }
                        acc.t.extend_from_slice(&s.t[skip..]);
                        for (c, v) in acc.values.iter_mut().zip(&s.values) {
                            c.extend_from_slice(&v[skip..]);
                        }
                    }
                }
            }
            let ended = out.final_state.t < t1 - 1e-9 || t1 >= req.t_end - 1e-9;
            if ended {
                let outcome = RunOutcome {
                    measured: Measured {
                        start: start.expect("set on the first period"),
                        end: out.measured.end,
                        lo,
                        hi,
                    },
                    final_state: out.final_state,
                    series,
                    snapshots,
                };
                return Ok((outcome, schedule));
            }
            decide(&mut u, &out.measured, t, t1);
            t = t1;
            state = Some(out.final_state);
        }
    }

    /// The divisor of each cost term (Eq. 16 for `normalise = "baseline"`: the term over the
    /// baseline's whole run).
    fn normalisation(&self, dp: &DpSpec, base: &Single) -> Result<Vec<f64>, String> {
        let t_end = self.exp.scenario.t_end();
        let terms = cost_terms(
            self.exp,
            &base.outcome.measured,
            &self.meta(0.0, t_end, base.ambient_C),
            true,
        );
        let mut out = Vec::new();
        for (c, t) in self.exp.costs.iter().zip(terms) {
            out.push(match c.normalise {
                // Eq. 16 divides by the baseline totals; a non-positive total would flip the
                // sign of that term (for example a baseline cabin above the comfort target on
                // average).
                Normalise::Baseline if !(t.is_finite() && t > 0.0) => {
                    return Err(format!(
                        "baseline `{}` has cost term `{}` = {t}; normalising by the baseline needs a positive total",
                        dp.baseline, c.name
                    ))
                }
                Normalise::Baseline => t,
                Normalise::By(x) => x,
                Normalise::None => 1.0,
            });
        }
        Ok(out)
    }

    /// The continuous run of a DP-case schedule (paper step 5), also used by the exhaustive
    /// search so that both score identical runs. `values` per stage, in the controls' units.
    fn resimulation_request(
        &self,
        case: &Case,
        dp: &DpSpec,
        a: f64,
        values: &[Vec<f64>],
    ) -> (RunRequest, Vec<(f64, Vec<f64>)>) {
        let (mut req, _) = self.request(case, a);
        let schedule: Vec<(f64, Vec<f64>)> = values
            .iter()
            .enumerate()
            .map(|(k, v)| (k as f64 * dp.stage_s, v.clone()))
            .collect();
        req.schedule = self.si_schedule(&schedule);
        req.snapshot_times = sample_times(0.0, self.exp.scenario.t_end(), dp.sample_s);
        (req, schedule)
    }

    /// J of a continuous run: the whole-run cost terms weighted as one stage.
    fn continuous_cost(&self, weighting: &Weighting, m: &Measured, a: f64) -> f64 {
        let t_end = self.exp.scenario.t_end();
        weighting.stage_cost(0, &cost_terms(self.exp, m, &self.meta(0.0, t_end, a), true))
    }

    /// Simulates every control sequence of the DP case `ex.of` continuously and ranks them with
    /// the DP's re-simulated cost, once per requested weighting (the runs do not depend on it).
    fn run_exhaustive(
        &self,
        case: &Case,
        ex: &ExhaustiveSpec,
        a: f64,
        singles: &[Single],
        results: &mut Results,
    ) -> Result<(), ExperimentError> {
        let name = case.name.as_str();
        let inconsistent = |reason: String| ExperimentError::Inconsistent {
            case: name.to_string(),
            ambient_C: a,
            reason,
        };
        let Some((dp_case, dp)) = self.exp.cases.iter().find_map(|c| match &c.strategy {
            Strategy::Dp(dp) if c.name == ex.of => Some((c, dp)),
            _ => None,
        }) else {
            return Err(inconsistent(format!("`{}` is not a DP case", ex.of)));
        };
        let base = self
            .single(singles, &dp.baseline, a)
            .ok_or_else(|| inconsistent(format!("baseline `{}` did not run at {a} °C", dp.baseline)))?;
        let base_terms = self.normalisation(dp, base).map_err(inconsistent)?;
        let n_stages = dp.n_stages(self.exp.scenario.t_end());
        let control_set = dp.control_set();
        let n_controls = control_set.len();
        let total = (n_controls as u64)
            .checked_pow(n_stages as u32)
            .filter(|n| *n <= ex.max_schedules)
            .ok_or_else(|| {
                inconsistent(format!(
                    "{n_controls}^{n_stages} schedules exceed max_schedules = {}",
                    ex.max_schedules
                ))
            })? as usize;
        // Schedule i has the control of stage k in base-`n_controls` digit k, stage 0 most
        // significant, so enumeration order is lexicographic.
        let decode = |mut i: usize| {
            let mut c = vec![0usize; n_stages];
            for k in (0..n_stages).rev() {
                c[k] = i % n_controls;
                i /= n_controls;
            }
            c
        };
        self.progress(ProgressEvent::Step(format!(
            "exhaustive `{name}` at {a} °C: {total} continuous runs"
        )));
        info!(case = name, ambient_C = a, schedules = total, "exhaustive search");
        // A shard runs schedule i if i mod N is its index; a complete checkpoint (a merge's)
        // replaces the search's runs.
        let shard = self.options.shard;
        let mine = |i: usize| shard.is_none_or(|s| s.owns(i));
        let ckpt = self
            .checkpoint_dir
            .join(crate::shard::exhaustive_checkpoint_name(name, a));
        let key = (n_stages, control_set.clone());
        let cached = ExhaustiveCheckpoint::load_complete(&ckpt, &key, total);
        let done = std::sync::atomic::AtomicUsize::new(0);
        let step = (total / 100).max(1);
        let terms: Vec<Result<Option<ScheduleRun>, ExperimentError>> = (0..total)
            .into_par_iter()
            .map(|i| {
                if let Some(c) = &cached {
                    return Ok(Some(c[i].clone()));
                }
                if !mine(i) {
                    return Ok(None);
                }
                let values: Vec<Vec<f64>> = decode(i).iter().map(|c| control_set[*c].clone()).collect();
                // Exactly the DP's re-simulation request (series and snapshot times may place
                // solver stops); only the measured values are kept.
                let (req, _) = self.resimulation_request(dp_case, dp, a, &values);
                let r = match self.pool.run(&req) {
                    // A schedule that breaks a path constraint is infeasible.
                    Ok(o)
                        if constraints_met(self.exp, &o.measured, &self.meta(req.t0, o.final_state.t, a))
                            .contains(&false) =>
                    {
                        Ok(Some(ScheduleRun::Infeasible))
                    }
                    Ok(o) => Ok(Some(ScheduleRun::Feasible(o.measured))),
                    Err(BackendError::Infeasible(_)) => Ok(Some(ScheduleRun::Infeasible)),
                    Err(e) => Err(Self::backend_err(name, a)(e)),
                };
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                if n == total || n.is_multiple_of(step) {
                    self.progress(ProgressEvent::Runs {
                        phase: "exhaustive search",
                        case: name.to_string(),
                        ambient_C: a,
                        done: n,
                        total,
                    });
                }
                r
            })
            .collect();
        let runs: Vec<Option<ScheduleRun>> = terms.into_iter().collect::<Result<_, _>>()?;
        if shard.is_some() {
            // A shard stops at its share of the schedules; the merge ranks them.
            let n = RunCheckpoint::write_share(&ckpt, cached.as_ref().map(Vec::len), || ExhaustiveCheckpoint {
                key,
                runs,
            })?;
            results
                .shard_runs
                .push((crate::shard::exhaustive_checkpoint_name(name, a), n));
            return Ok(());
        }
        let measured: Vec<Option<Measured>> = runs
            .into_iter()
            .map(|r| match r {
                Some(ScheduleRun::Feasible(m)) => Some(m),
                _ => None,
            })
            .collect();
        let selected: Vec<_> = dp
            .weights
            .iter()
            .filter(|w| ex.weights.is_empty() || ex.weights.contains(&w.name))
            .collect();
        for ws in selected {
            let weighting = Weighting::normalised(ws.w.clone(), &base_terms).map_err(|source| ExperimentError::Dp {
                case: name.to_string(),
                ambient_C: a,
                source,
            })?;
            let costs: Vec<Option<f64>> = measured
                .iter()
                .map(|o| o.as_ref().map(|m| self.continuous_cost(&weighting, m, a)))
                .collect();
            let mut order: Vec<usize> = (0..total).collect();
            // Infeasible last, then by cost; the stable sort breaks ties by enumeration order.
            order.sort_by(|&x, &y| match (costs[x], costs[y]) {
                (Some(p), Some(q)) => p.total_cmp(&q),
                (Some(_), None) => std::cmp::Ordering::Less,
                (None, Some(_)) => std::cmp::Ordering::Greater,
                (None, None) => std::cmp::Ordering::Equal,
            });
            let rec = results
                .dp
                .iter()
                .find(|d| d.case == ex.of && d.weights == ws.name && same(d.ambient_C, a))
                .ok_or_else(|| inconsistent(format!("DP case `{}` did not run `{}` at {a} °C", ex.of, ws.name)))?;
            let dp_index = rec.controls.iter().fold(0usize, |acc, c| acc * n_controls + c);
            let dp_cost = costs.get(dp_index).copied().flatten();
            let dp_rank = 1 + costs
                .iter()
                .filter(|c| match (c, dp_cost) {
                    (Some(c), Some(d)) => *c < d,
                    (Some(_), None) => true,
                    _ => false,
                })
                .count();
            info!(case = name, ambient_C = a, weights = %ws.name, rank = dp_rank, "exhaustive result");
            results.exhaustive.push(ExhaustiveRecord {
                case: name.to_string(),
                of: ex.of.clone(),
                weights: ws.name.clone(),
                ambient_C: a,
                control_set: control_set.clone(),
                ranked: order
                    .iter()
                    .map(|&i| RankedSchedule {
                        controls: decode(i),
                        cost: costs[i],
                    })
                    .collect(),
                dp_controls: rec.controls.clone(),
                dp_resimulated_cost: rec.resimulated_cost,
                dp_cost,
                dp_rank,
            });
        }
        Ok(())
    }

    fn single<'s>(&self, singles: &'s [Single], name: &str, a: f64) -> Option<&'s Single> {
        let i = self.exp.cases.iter().position(|c| c.name == name)?;
        singles.iter().find(|s| s.case == i && same(s.ambient_C, a))
    }

    fn samples(
        &self,
        snaps: &[StateSnapshot],
        vars: &[String],
        units: &[Unit],
        sample_s: f64,
    ) -> Result<Samples, BackendError> {
        let mut s = Samples::default();
        for snap in snaps {
            let k = snap.t / sample_s;
            if (k - k.round()).abs() > 1e-6 {
                continue;
            }
            let x = self.backend.grid_x(snap, vars)?;
            s.t.push(snap.t);
            s.x.push(x.iter().zip(units).map(|(v, u)| u.from_si(*v)).collect());
        }
        Ok(s)
    }

    fn run_dp(
        &self,
        case: &Case,
        dp: &DpSpec,
        a: f64,
        singles: &[Single],
        results: &mut Results,
    ) -> Result<(), ExperimentError> {
        let exp = self.exp;
        let name = case.name.as_str();
        let inconsistent = |reason: String| ExperimentError::Inconsistent {
            case: name.to_string(),
            ambient_C: a,
            reason,
        };
        let berr = Self::backend_err(name, a);
        let vars: Vec<String> = dp.states.iter().map(|s| s.var.clone()).collect();
        let units: Vec<Unit> = dp.states.iter().map(|s| s.unit.clone()).collect();
        let t_end = exp.scenario.t_end();
        let n_stages = dp.n_stages(t_end);
        let base = self
            .single(singles, &dp.baseline, a)
            .ok_or_else(|| inconsistent(format!("baseline `{}` did not run", dp.baseline)))?;
        let prof = self
            .single(singles, &dp.profile, a)
            .ok_or_else(|| inconsistent(format!("profile case `{}` did not run", dp.profile)))?;
        let profiles = stage_starts(&prof.outcome.snapshots, n_stages, dp.stage_s)
            .map_err(|t| inconsistent(format!("profile has no snapshot at {t} s")))?;

        let base_terms = self.normalisation(dp, base).map_err(inconsistent)?;
        // Step 1: grid bounds from the bound cases' sampled states.
        let mut lo = vec![f64::INFINITY; vars.len()];
        let mut hi = vec![f64::NEG_INFINITY; vars.len()];
        for b in &dp.bounds_from {
            let s = self
                .single(singles, b, a)
                .ok_or_else(|| inconsistent(format!("bound case `{b}` did not run")))?;
            let samples = self
                .samples(&s.outcome.snapshots, &vars, &units, dp.sample_s)
                .map_err(&berr)?;
            for x in &samples.x {
                for (j, v) in x.iter().enumerate() {
                    lo[j] = lo[j].min(*v);
                    hi[j] = hi[j].max(*v);
                }
            }
            results.profiles.push(ProfileRecord {
                case: b.clone(),
                ambient_C: a,
                vars: vars.clone(),
                samples,
            });
        }
        let mut grids = Vec::new();
        let mut grid_points = Vec::new();
        for (j, g) in dp.states.iter().enumerate() {
            let m = dp.margin_steps as f64 * g.step;
            let l = g.lo.unwrap_or(((lo[j] - m) / g.step).floor() * g.step);
            let h = g.hi.unwrap_or(((hi[j] + m) / g.step).ceil() * g.step);
            if !(l.is_finite() && h.is_finite() && h > l) {
                return Err(inconsistent(format!(
                    "cannot bound the grid of `{}` ({l} .. {h}{})",
                    g.var,
                    g.unit.suffix()
                )));
            }
            let n = ((h - l) / g.step).round() as usize + 1;
            let grid =
                Grid::uniform(l, l + (n - 1) as f64 * g.step, n.max(2)).map_err(|e| inconsistent(e.to_string()))?;
            grid_points.push(grid.points().to_vec());
            grids.push(grid);
        }
        let controls: Vec<Vec<f64>> = dp.control_set();
        let costs: Vec<(&str, &str, bool)> = exp
            .costs
            .iter()
            .map(|c| (c.name.as_str(), c.formula.text.as_str(), c.terminal))
            .collect();
        let tag = serde_json::json!({
            "model": self.backend.model_id(),
            "case": name,
            "ambient_C": a,
            "vars": vars,
            "stage_s": dp.stage_s,
            "cycle": exp.scenario.cycle,
            "overrides": self.overrides(case),
            "costs": costs,
            "constants": exp.constants,
            "controls": exp.controls,
            "units": units,
        })
        .to_string();
        let iteration_grids = grids.clone();
        let problem = Problem::new(grids, controls.clone(), n_stages, exp.costs.len())
            .map_err(|source| ExperimentError::Dp {
                case: name.to_string(),
                ambient_C: a,
                source,
            })?
            .with_tag(tag.clone());
        let dp_err = |source| ExperimentError::Dp {
            case: name.to_string(),
            ambient_C: a,
            source,
        };

        // Step 2: cost matrix, one simulation per (stage, grid point, control).
        let (mut template, _) = self.request(case, a);
        template.series = None;
        let stage_fn = |q: &StageQuery<'_>| -> Result<StageOutcome, String> {
            self.stage(&template, &profiles[q.stage], &vars, dp, q, |r| self.pool.run(r))
                .map(|(o, _)| o)
        };
        let ckpt = self.checkpoint_dir.join(crate::shard::checkpoint_name(name, a));
        let total = problem.n_entries();
        let step = (total / 100).max(1);
        let progress_cb = |p: kirchhoff_dp::Progress| {
            if p.done == p.total || p.done.is_multiple_of(step) {
                self.progress(ProgressEvent::Runs {
                    phase: "cost matrix",
                    case: name.to_string(),
                    ambient_C: a,
                    done: p.done,
                    total: p.total,
                });
            }
        };
        // Pruning needs the whole of stage k before stage k + 1, so a shard, which computes
        // its share without seeing the others', computes its share of the full grid; the
        // merge then prunes the complete matrix without simulating anything.
        let prune = dp.prune && self.options.shard.is_none();
        info!(case = name, ambient_C = a, entries = total, prune, checkpoint = %ckpt.display(), "cost matrix");
        self.progress(ProgressEvent::Step(if prune {
            format!("cost matrix `{name}` at {a} °C: the stage runs reachable from the initial state")
        } else {
            format!("cost matrix `{name}` at {a} °C: {total} stage runs")
        }));
        // Each finished entry is a crash point of the matrix phase (not the forward pass's calls).
        let matrix_fn = |q: &StageQuery<'_>| -> Result<StageOutcome, String> {
            let r = stage_fn(q);
            crate::crashpoint::reached(crate::crashpoint::Phase::Matrix);
            r
        };
        let compute_options = ComputeOptions {
            checkpoint: Some(&ckpt),
            checkpoint_every: self.options.checkpoint_every,
            progress: Some(&progress_cb),
            shard: self.options.shard.map(|s| (s.index, s.count)),
        };
        let x0: Vec<f64> = self
            .backend
            .grid_x(&profiles[0], &vars)
            .map_err(&berr)?
            .iter()
            .zip(&units)
            .map(|(v, u)| u.from_si(*v))
            .collect();
        let backward_options = BackwardOptions {
            out_of_grid: dp.out_of_grid,
            ..BackwardOptions::default()
        };
        let mut solver =
            Solver::compute(&problem, &matrix_fn, &x0, prune, dp.out_of_grid, compute_options).map_err(dp_err)?;
        if self.options.shard.is_some() {
            // A shard stops at its share of the matrix; the merge runs the rest.
            let m = solver.matrix();
            results.matrix_entries.push(MatrixRecord {
                case: name.to_string(),
                ambient_C: a,
                entries: m.n_computed(),
                grid_entries: total,
                pruned: false,
                infeasible: m.n_infeasible(),
            });
            return Ok(());
        }

        let mut solved = Vec::new();
        for ws in &dp.weights {
            // Step 3: backward pass with the Eq. 16 normalisation.
            let weighting = Weighting::normalised(ws.w.clone(), &base_terms).map_err(dp_err)?;
            // Step 4: forward pass at the actual states (with pruning it evaluates, as matrix
            // entries, any row its actual states need beyond the reachable set).
            let traj = solver
                .solve(&problem, &stage_fn, &weighting, &backward_options, &x0, dp.forward)
                .map_err(dp_err)?;
            solved.push((ws, weighting, traj));
        }
        let record = match &solver {
            Solver::Full(m) => MatrixRecord {
                case: name.to_string(),
                ambient_C: a,
                entries: total,
                grid_entries: total,
                pruned: false,
                infeasible: m.n_infeasible(),
            },
            Solver::Pruned(p) => {
                if p.matrix().n_computed() > p.n_needed_entries() {
                    // Loaded from a full or merged checkpoint: keep what this study needed, so
                    // the checkpoint left behind is the one an unsharded pruned run leaves.
                    p.needed_matrix().save(&ckpt).map_err(dp_err)?;
                }
                MatrixRecord {
                    case: name.to_string(),
                    ambient_C: a,
                    entries: p.n_needed_entries(),
                    grid_entries: total,
                    pruned: true,
                    infeasible: p.n_needed_infeasible(),
                }
            }
        };
        info!(
            case = name,
            ambient_C = a,
            entries = record.entries,
            grid_entries = total,
            "cost matrix done"
        );
        results.matrix_entries.push(record);

        let padded = |c: &[usize]| {
            let mut c = c.to_vec();
            c.resize(n_stages, 0);
            c
        };
        for (ws, weighting, traj) in solved {
            // The iterated static profile: solve again with the stage starts of the previous
            // solution's continuous re-simulation as the profile, until the schedule repeats.
            let mut traj = traj;
            let mut iterated: Option<Vec<StateSnapshot>> = None;
            let mut profile_schedules = Vec::new();
            let mut profile_converged = None;
            if dp.profile_iterations > 0 {
                profile_schedules.push(padded(&traj.controls));
                profile_converged = Some(false);
            }
            for it in 1..=dp.profile_iterations {
                let values: Vec<Vec<f64>> = padded(&traj.controls).iter().map(|c| controls[*c].clone()).collect();
                let (mut req, _) = self.resimulation_request(case, dp, a, &values);
                req.series = None;
                req.snapshot_times = (0..n_stages).map(|k| k as f64 * dp.stage_s).collect();
                let o = self.pool.run(&req).map_err(&berr)?;
                let next = stage_starts(&o.snapshots, n_stages, dp.stage_s)
                    .map_err(|t| inconsistent(format!("profile iteration {it}: no snapshot at {t} s")))?;
                let problem_it = Problem::new(iteration_grids.clone(), controls.clone(), n_stages, exp.costs.len())
                    .map_err(dp_err)?
                    .with_tag(format!("{tag} profile iteration {it} of `{}`", ws.name));
                let ckpt_it = self.checkpoint_dir.join(crate::shard::checkpoint_name(
                    &format!("{name} {} profile {it}", ws.name),
                    a,
                ));
                let stage_it = |q: &StageQuery<'_>| -> Result<StageOutcome, String> {
                    self.stage(&template, &next[q.stage], &vars, dp, q, |r| self.pool.run(r))
                        .map(|(o, _)| o)
                };
                let options_it = ComputeOptions {
                    checkpoint: Some(&ckpt_it),
                    checkpoint_every: self.options.checkpoint_every,
                    progress: Some(&progress_cb),
                    shard: None,
                };
                info!(case = name, ambient_C = a, weights = %ws.name, iteration = it, "profile iteration");
                let t = Solver::compute(&problem_it, &stage_it, &x0, dp.prune, dp.out_of_grid, options_it)
                    .and_then(|mut s| s.solve(&problem_it, &stage_it, &weighting, &backward_options, &x0, dp.forward))
                    .map_err(dp_err)?;
                let repeated = padded(&t.controls) == padded(&traj.controls);
                traj = t;
                iterated = Some(next);
                profile_schedules.push(padded(&traj.controls));
                if repeated {
                    profile_converged = Some(true);
                    break;
                }
            }
            let profiles = iterated.as_ref().unwrap_or(&profiles);
            let mut ctrl = traj.controls.clone();
            ctrl.resize(n_stages, 0);
            let values: Vec<Vec<f64>> = ctrl.iter().map(|c| controls[*c].clone()).collect();
            info!(case = name, ambient_C = a, weights = %ws.name, ?values, "dp solution");
            // Reconstructed profile: each stage re-initialised from its forward-pass start state.
            let mut reconstructed = Samples::default();
            for (k, x) in traj.states.iter().take(traj.controls.len()).enumerate() {
                let q = StageQuery {
                    stage: k,
                    x,
                    u_index: ctrl[k],
                    u: &values[k],
                };
                let (_, o) = self
                    .stage(&template, &profiles[k], &vars, dp, &q, |r| {
                        let mut r = r.clone();
                        r.snapshot_times = sample_times(r.t0, r.t_end, dp.sample_s);
                        self.pool.run(&r)
                    })
                    .map_err(|e| inconsistent(format!("reconstruction of stage {k}: {e}")))?;
                crate::crashpoint::reached(crate::crashpoint::Phase::Reconstruction);
                let s = self.samples(&o.snapshots, &vars, &units, dp.sample_s).map_err(&berr)?;
                // The last sample of a stage is the next stage's first; keep the later stage's.
                for (t, x) in s.t.into_iter().zip(s.x) {
                    if reconstructed.t.last().is_some_and(|l| (l - t).abs() < 1e-9) {
                        reconstructed.t.pop();
                        reconstructed.x.pop();
                    }
                    reconstructed.t.push(t);
                    reconstructed.x.push(x);
                }
            }
            // Step 5: continuous re-simulation of the schedule; the reported KPIs.
            let (req, schedule) = self.resimulation_request(case, dp, a, &values);
            let o = self.pool.run(&req).map_err(&berr)?;
            crate::crashpoint::reached(crate::crashpoint::Phase::Reconstruction);
            let resimulated = self.samples(&o.snapshots, &vars, &units, dp.sample_s).map_err(&berr)?;
            let (max_gap, mean_gap) = gaps(&reconstructed, &resimulated, vars.len());
            let resimulated_cost = self.continuous_cost(&weighting, &o.measured, a);
            let meta = self.meta(req.t0, o.final_state.t, a);
            results.runs.push(RunRecord {
                case: name.to_string(),
                strategy: "dp".into(),
                weights: ws.name.clone(),
                ambient_C: a,
                kpis: kpis(exp, &o.measured, &meta),
                schedule,
                series: o.series.clone(),
                constraints: constraints_met(exp, &o.measured, &meta),
            });
            results.dp.push(DpRecord {
                case: name.to_string(),
                weights: ws.name.clone(),
                ambient_C: a,
                vars: vars.clone(),
                units: units.clone(),
                grid: grid_points.clone(),
                controls: ctrl,
                values,
                infeasible_stage: traj.infeasible_stage,
                predicted_cost: traj.predicted_cost,
                forward_cost: traj.total_cost,
                resimulated_cost,
                reconstructed,
                resimulated,
                max_gap,
                mean_gap,
                profile_schedules,
                profile_converged,
            });
        }
        Ok(())
    }

    /// One DP stage from grid or actual state `q.x` (in the grid units): re-initialise the
    /// baseline profile, simulate the stage with controls `q.u` (in their units), return the
    /// next state (grid units) and the cost terms.
    fn stage(
        &self,
        template: &RunRequest,
        profile: &StateSnapshot,
        vars: &[String],
        dp: &DpSpec,
        q: &StageQuery<'_>,
        run: impl Fn(&RunRequest) -> Result<RunOutcome, BackendError>,
    ) -> Result<(StageOutcome, RunOutcome), String> {
        let units: Vec<&Unit> = dp.states.iter().map(|g| &g.unit).collect();
        let mut x_si: Vec<f64> = q.x.iter().zip(&units).map(|(v, u)| u.to_si(*v)).collect();
        let mut names = vars.to_vec();
        if dp.reinit == ReinitRule::Follow {
            // A follower keeps its profile offset from its grid state, so a body that tracks
            // the state within seconds (furnishings, a heater core) starts consistent with it.
            for (j, g) in dp.states.iter().enumerate() {
                if g.follow.is_empty() {
                    continue;
                }
                let mut read = vec![g.var.clone()];
                read.extend(g.follow.iter().cloned());
                let v = self.backend.grid_x(profile, &read).map_err(|e| e.to_string())?;
                for (f, vf) in g.follow.iter().zip(&v[1..]) {
                    names.push(f.clone());
                    x_si.push(vf + (x_si[j] - v[0]));
                }
            }
        }
        let start = self.backend.reinit(profile, &names, &x_si).map_err(|e| e.to_string())?;
        let t0 = q.stage as f64 * dp.stage_s;
        let mut req = template.clone();
        req.t0 = t0;
        req.t_end = t0 + dp.stage_s;
        req.schedule = vec![(t0, self.si(q.u))];
        req.start = Some(start);
        req.snapshot_times.clear();
        match run(&req) {
            Ok(o) => {
                let next: Vec<f64> = self
                    .backend
                    .grid_x(&o.final_state, vars)
                    .map_err(|e| e.to_string())?
                    .iter()
                    .zip(&units)
                    .map(|(v, u)| u.from_si(*v))
                    .collect();
                let last = q.stage + 1 == dp.n_stages(self.exp.scenario.t_end());
                let meta = RunMeta {
                    t0,
                    t_end: t0 + dp.stage_s,
                    repeat: self.exp.scenario.repeat as f64,
                    ambient_K: template.ambient_K,
                };
                let terms = cost_terms(self.exp, &o.measured, &meta, last);
                // A stage that breaks a path constraint is infeasible, like one that leaves
                // the grid.
                if constraints_met(self.exp, &o.measured, &meta).contains(&false) {
                    return Ok((StageOutcome::infeasible(vars.len(), self.exp.costs.len()), o));
                }
                Ok((StageOutcome::feasible(next, terms), o))
            }
            Err(e @ (BackendError::Infeasible(_) | BackendError::Failed(_))) => {
                if let BackendError::Failed(m) = &e {
                    if dp.on_failure == OnFailure::Abort {
                        return Err(m.clone());
                    }
                    tracing::warn!(
                        "stage {} from {:?} with controls {:?} failed and counts as infeasible: {m}",
                        q.stage,
                        q.x,
                        q.u
                    );
                }
                // An infeasible stage has no meaningful outcome; the DP only reads the flag.
                let o = RunOutcome {
                    measured: Default::default(),
                    final_state: profile.clone(),
                    series: None,
                    snapshots: vec![],
                };
                Ok((StageOutcome::infeasible(vars.len(), self.exp.costs.len()), o))
            }
        }
    }
}

/// The cost matrix of a DP case: the full grid, or pruned to what the initial state reaches.
/// The snapshots at the starts of `n_stages` stages of `stage_s` (a DP's stage-start
/// profile), or the first start time that has none.
fn stage_starts(snapshots: &[StateSnapshot], n_stages: usize, stage_s: f64) -> Result<Vec<StateSnapshot>, f64> {
    (0..n_stages)
        .map(|k| {
            let t = k as f64 * stage_s;
            snapshots.iter().find(|s| (s.t - t).abs() < 1e-6).cloned().ok_or(t)
        })
        .collect()
}

enum Solver<'a, F: kirchhoff_dp::StageFn> {
    Full(kirchhoff_dp::CostMatrix),
    Pruned(PrunedDp<'a, F>),
}

impl<'a, F: kirchhoff_dp::StageFn> Solver<'a, F> {
    /// The cost matrix of `problem`: pruned to the entries reachable from `x0`, or full.
    fn compute(
        problem: &'a Problem,
        entry_fn: &'a F,
        x0: &[f64],
        prune: bool,
        out_of_grid: kirchhoff_dp::OutOfGrid,
        options: ComputeOptions<'a>,
    ) -> Result<Self, kirchhoff_dp::DpError> {
        Ok(if prune {
            Solver::Pruned(PrunedDp::compute(problem, entry_fn, x0, out_of_grid, options)?)
        } else {
            Solver::Full(compute_cost_matrix(problem, entry_fn, &options)?)
        })
    }

    /// One weighting's backward pass, then the forward pass from `x0`, which calls `stage_fn`
    /// at the actual states (and, when pruned, evaluates the rows they need beyond the
    /// reachable set).
    fn solve<G: kirchhoff_dp::StageFn + ?Sized>(
        &mut self,
        problem: &Problem,
        stage_fn: &G,
        weighting: &Weighting,
        options: &BackwardOptions<'_>,
        x0: &[f64],
        mode: kirchhoff_dp::ForwardMode,
    ) -> Result<kirchhoff_dp::Trajectory, kirchhoff_dp::DpError> {
        match self {
            Solver::Full(matrix) => {
                let sol = backward(matrix, weighting, options)?;
                forward(problem, &sol, x0, stage_fn, mode)
            }
            Solver::Pruned(p) => Ok(p.solve(stage_fn, weighting, options, x0, mode)?.1),
        }
    }

    fn matrix(&self) -> &kirchhoff_dp::CostMatrix {
        match self {
            Solver::Full(m) => m,
            Solver::Pruned(p) => p.matrix(),
        }
    }
}

fn sample_times(t0: f64, t1: f64, dt: f64) -> Vec<f64> {
    let first = (t0 / dt - 1e-9).ceil() as i64;
    let last = (t1 / dt + 1e-9).floor() as i64;
    (first..=last).map(|i| i as f64 * dt).collect()
}

/// Max and mean absolute difference per state over the common sample times.
fn gaps(a: &Samples, b: &Samples, dims: usize) -> (Vec<f64>, Vec<f64>) {
    let mut max = vec![0.0f64; dims];
    let mut sum = vec![0.0f64; dims];
    let mut n = 0usize;
    for (t, xa) in a.t.iter().zip(&a.x) {
        if let Some(i) = b.t.iter().position(|s| (s - t).abs() < 1e-6) {
            n += 1;
            for j in 0..dims {
                let d = (xa[j] - b.x[i][j]).abs();
                max[j] = max[j].max(d);
                sum[j] += d;
            }
        }
    }
    let mean = sum
        .iter()
        .map(|s| if n > 0 { s / n as f64 } else { f64::NAN })
        .collect();
    (max, mean)
}

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// A file-name-safe form of a name: ASCII alphanumerics kept, everything else `_`.
pub fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect()
}

/// A file-name-safe ambient tag: −7 °C → `m7C`, 0.5 °C → `0p5C`.
pub fn amb_tag(a: f64) -> String {
    let s = format!("{}", a.abs()).replace('.', "p");
    if a < 0.0 {
        format!("m{s}C")
    } else {
        format!("{s}C")
    }
}

/// The request of one single run of `case` at `ambient_C`, built as [`run_experiment`] builds
/// it, without series (the calibration's runs).
pub(crate) fn single_request<B: Backend>(exp: &Experiment, backend: &B, case: &Case, ambient_C: f64) -> RunRequest {
    let options = RunOptions::new(PathBuf::new());
    let runner = Runner {
        exp,
        backend,
        pool: SimPool {
            backend,
            idle: Mutex::new(Vec::new()),
        },
        options: &options,
        checkpoint_dir: PathBuf::new(),
    };
    let (mut req, _) = runner.request(case, ambient_C);
    req.series = None;
    req
}
