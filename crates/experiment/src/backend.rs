//! The simulation back end the experiments layer drives, and the data it exchanges with it.
//!
//! Division of labour: the back end simulates and measures the model variables the
//! experiment's formulas read, at the start and end of each run ([`Measured`]); this crate
//! evaluates the declared KPIs and cost terms on them, so that every strategy is scored by the
//! same formulas.

use serde::{Deserialize, Serialize};

/// The full state of a simulation at time `t`: differential/continuous unknowns `y` and
/// discrete variables `d`, in the back end's own order. The experiments layer never looks
/// inside; it only stores snapshots and hands them back to the same back end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateSnapshot {
    /// Simulation time in s.
    pub t: f64,
    /// Continuous unknowns.
    pub y: Vec<f64>,
    /// Discrete variables.
    pub d: Vec<f64>,
}

/// One simulation request. Values are SI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRequest {
    /// Ambient temperature in K (the scenario parameter bound as `[model] ambient`).
    pub ambient_K: f64,
    /// Start time in s (cycle time, so a DP stage starting at 600 s sees the cycle at 600 s).
    pub t0: f64,
    /// End time in s (the run ends earlier if the model terminates).
    pub t_end: f64,
    /// The controls, piecewise constant: `(start_s, values)` sorted by start time, one value
    /// per control of the back end (SI). Before the first start every control is at its
    /// default. Parameter controls take the first row's value for the whole run.
    pub schedule: Vec<(f64, Vec<f64>)>,
    /// Start from this state at `t0`; `None` means the model's initial state for this ambient
    /// (cold soak) at `t0`.
    pub start: Option<StateSnapshot>,
    /// Parameter overrides `(name, value in SI units)`, applied before the run.
    pub overrides: Vec<(String, f64)>,
    /// Variables to record and the sampling interval in s (`None`: record nothing).
    pub series: Option<(Vec<String>, f64)>,
    /// Times (within `[t0, t_end]`, increasing) at which to return full state snapshots. A
    /// time equal to `t_end` gives none: the outcome's `final_state` is that snapshot.
    pub snapshot_times: Vec<f64>,
}

/// The measured variables of a run (the experiment's `measured` list, in its order) at the
/// run's start and end, and their extremes over it, SI.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Measured {
    pub start: Vec<f64>,
    pub end: Vec<f64>,
    /// Least and greatest value of each over the run, when the experiment reads them
    /// (`peak`, `trough`); empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lo: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hi: Vec<f64>,
}

/// Recorded time series: `t[i]` and `values[j][i]` for `names[j]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Series {
    /// Variable names, as requested.
    pub names: Vec<String>,
    /// Sample times in s.
    pub t: Vec<f64>,
    /// One column per name, each as long as `t`.
    pub values: Vec<Vec<f64>>,
}

/// What a run returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunOutcome {
    /// The measured variables at the start and end.
    pub measured: Measured,
    /// State at `t_end` (or at the discharge cut-off).
    pub final_state: StateSnapshot,
    /// Recorded series if requested.
    pub series: Option<Series>,
    /// Snapshots at the requested `snapshot_times`, in order.
    pub snapshots: Vec<StateSnapshot>,
}

/// A back-end failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackendError {
    /// The run violates a physical limit (for example a state leaves the model's validity
    /// range); the DP treats such a stage as infeasible instead of aborting.
    #[error("infeasible: {0}")]
    Infeasible(String),
    /// Anything else (solver failure, unknown variable or parameter, ...): aborts the experiment.
    #[error("{0}")]
    Failed(String),
}

/// A simulation back end: typically a compiled model plus a solver.
///
/// Determinism contract: `run` must be a pure function of the request. A `Sim` is a reusable
/// per-thread workspace (for example a solver with its allocations); whatever it did before
/// must not influence the next result, or DP results would depend on the thread count.
pub trait Backend: Sync {
    /// One reusable simulator per worker thread.
    type Sim: Send;

    /// Creates a simulator.
    fn new_sim(&self) -> Result<Self::Sim, BackendError>;

    /// Runs one request.
    fn run(&self, sim: &mut Self::Sim, req: &RunRequest) -> Result<RunOutcome, BackendError>;

    /// SI values of the named DP grid states (for example `"cabin.T"`, `"battery.SOC"`) in a
    /// snapshot, in the order of `names`.
    fn grid_x(&self, state: &StateSnapshot, names: &[String]) -> Result<Vec<f64>, BackendError>;

    /// The DP stage start (paper Sec. 5.1): a copy of `profile` (a snapshot of the baseline
    /// run at the stage start, supplying the "static parameters") with the named grid states
    /// overwritten by `x` (SI), made consistent as the model requires (for example algebraic
    /// variables recomputed at the next `run`).
    fn reinit(&self, profile: &StateSnapshot, names: &[String], x: &[f64]) -> Result<StateSnapshot, BackendError>;

    /// A short identifier of the model and its parameters (for example a hash of the compiled
    /// model), recorded in `inputs/` and in DP checkpoints so that stale checkpoints are rejected.
    fn model_id(&self) -> String;
}
