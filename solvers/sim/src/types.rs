//! Options, inputs and results of a simulation run.

use std::time::Duration;

/// Integration method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Method {
    /// Variable-order BDF (orders 1–5), diffsol's `Bdf`: the default for stiff DAEs.
    #[default]
    Bdf,
    /// ESDIRK3(4) (diffsol's `Sdirk` with `Tableau::esdirk34`): one-step, so
    /// cheap restarts after frequent events.
    Esdirk34,
}

/// Which LU factorises the Newton iteration matrix `M - h*gamma*J`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinearSolverChoice {
    /// Dense for mid-sized dense-enough systems, sparse otherwise
    /// ([`LinearSolverChoice::resolve`]).
    #[default]
    Auto,
    /// The sparse LU: faer's symbolic analysis once per run and its pivots,
    /// refactorised on them while they stay acceptable (`refactor.rs`).
    Sparse,
    /// faer's dense partial-pivoting LU of the scattered sparse matrix.
    Dense,
}

impl LinearSolverChoice {
    /// `Auto` picks the dense LU only from this many unknowns...
    pub const DENSE_MIN_N: usize = 40;
    /// ... up to this many, when at least [`Self::DENSE_MIN_DENSITY`] of the
    /// Jacobian's `n * n` entries are structurally nonzero.
    pub const DENSE_MAX_N: usize = 192;
    /// See [`Self::DENSE_MAX_N`].
    pub const DENSE_MIN_DENSITY: f64 = 0.35;

    /// Whether this choice factorises a system of `n` unknowns and `nnz`
    /// Jacobian entries densely.
    ///
    /// The `Auto` rule comes from `cargo bench --bench lu_crossover` (per
    /// pattern, one numeric LU plus one solve, and one solve alone, least of
    /// 7 rounds on a shared 2-core machine; the table is in ARCHITECTURE.md).
    /// A run solves many times per factorisation (about 23 per LU in an EV
    /// stage), so the solve counts most. Since the sparse LU refactorises on
    /// kept pivots, its solve is faster than the dense one for every
    /// synthetic pattern up to n = 32, full ones included (1.15 to 4.9
    /// times), and its LU plus solve too up to n = 16. From n = 43 the dense
    /// LU wins where the sparse factors fill in: at density 0.35 and above,
    /// LU plus solve 0.08 to 0.58 of the sparse time and a solve 0.34 to 1.28
    /// times as long. Below that density the sparse LU is kept; it is 2.6
    /// times faster on the whole EV model run (n = 43, density 0.10). Beyond
    /// n = 192 nothing was measured, so sparse.
    pub fn resolve(self, n: usize, nnz: usize) -> bool {
        match self {
            LinearSolverChoice::Sparse => false,
            LinearSolverChoice::Dense => true,
            LinearSolverChoice::Auto => {
                (Self::DENSE_MIN_N..=Self::DENSE_MAX_N).contains(&n)
                    && nnz as f64 >= Self::DENSE_MIN_DENSITY * (n * n) as f64
            }
        }
    }
}

impl std::str::FromStr for LinearSolverChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(LinearSolverChoice::Auto),
            "sparse" => Ok(LinearSolverChoice::Sparse),
            "dense" => Ok(LinearSolverChoice::Dense),
            _ => Err(format!("unknown linear solver `{s}` (expected auto, sparse or dense)")),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    pub method: Method,
    /// The LU of the Newton iteration matrix.
    pub linear_solver: LinearSolverChoice,
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance per variable = `atol_scale * nominal_i` (unless `atol` is given).
    pub atol_scale: f64,
    /// Explicit per-variable absolute tolerances (length `n`), overriding `atol_scale`.
    pub atol: Option<Vec<f64>>,
    /// Maximum number of steps of one [`crate::Simulator::run`].
    pub max_steps: usize,
    /// Initial step size (and step after each event); `None` = estimated.
    pub h0: Option<f64>,
    /// Event-iteration limit per event instant before [`crate::SimError::Chattering`].
    pub max_event_iterations: usize,
    /// Minimum step size (`None` = diffsol's default, machine epsilon).
    pub min_step: Option<f64>,
    /// The strict domain policy: an external call that extrapolates beyond its accurate range
    /// stops the run with `sim::E011` instead of giving a `media::W001` warning (calls far
    /// outside stop it under either policy).
    pub strict_domains: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            method: Method::Bdf,
            linear_solver: LinearSolverChoice::Auto,
            rtol: 1e-6,
            atol_scale: 1e-6,
            atol: None,
            max_steps: 100_000,
            h0: None,
            max_event_iterations: 50,
            min_step: None,
            strict_domains: false,
        }
    }
}

/// When outputs are recorded.
#[derive(Clone, Debug, PartialEq)]
pub enum OutputTimes {
    /// `t0, t0 + dt, ...` and `t_end`.
    Interval(f64),
    /// As `Interval`, plus both sides of every event that changed something (two rows at its
    /// instant), so that a recorded step is sharp in the output; for reference results.
    IntervalAndEvents(f64),
    /// These times (those inside `[t0, t_end]`, ascending).
    At(Vec<f64>),
    /// The start, every accepted step, both sides of each event, and the end.
    Steps,
    /// Only `t_end`.
    FinalOnly,
}

#[derive(Clone, Debug, PartialEq)]
pub struct OutputSpec {
    pub times: OutputTimes,
    /// Indices into `System::output_names()`; `None` = all outputs.
    pub vars: Option<Vec<usize>>,
    /// Times strictly inside `(t0, t_end)`, strictly ascending, at which the
    /// full state is captured into [`SimResult::snapshots`]. The integrator
    /// stops exactly at each (like at a time event) and continues without a
    /// restart, so its step-size and order history are kept.
    pub snapshots: Vec<f64>,
}

impl OutputSpec {
    pub fn final_only() -> Self {
        Self {
            times: OutputTimes::FinalOnly,
            vars: None,
            snapshots: Vec::new(),
        }
    }
    pub fn interval(dt: f64) -> Self {
        Self {
            times: OutputTimes::Interval(dt),
            vars: None,
            snapshots: Vec::new(),
        }
    }
    /// The same spec, also capturing the full state at `times`.
    pub fn with_snapshots(mut self, times: Vec<f64>) -> Self {
        self.snapshots = times;
        self
    }
    pub fn steps() -> Self {
        Self {
            times: OutputTimes::Steps,
            vars: None,
            snapshots: Vec::new(),
        }
    }
}

/// A point to start (or continue) a simulation from.
#[derive(Clone, Debug, PartialEq)]
pub struct StartState {
    pub t: f64,
    /// Either all `n` unknowns (algebraics are then start guesses), or only
    /// the states in the order they appear in `y` (algebraic guesses then
    /// come from the model's start values).
    pub y: Vec<f64>,
    /// Discrete values (length `n_discrete`).
    pub d: Vec<f64>,
    /// `true`: the start of an experiment, event iteration runs in
    /// `EventMode::Initial`. `false`: a continuation (e.g. a previous run's
    /// `final_state`), relations are re-evaluated as at an ordinary event.
    pub initial: bool,
}

/// Solver statistics of one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    pub steps: usize,
    /// Steps rejected by the error test or a Newton failure.
    pub rejected_steps: usize,
    pub rhs_evals: usize,
    pub jac_evals: usize,
    pub lu_factorisations: usize,
    /// Event instants handled (roots and time events).
    pub events: usize,
    pub wall: Duration,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SimResult {
    pub t: Vec<f64>,
    /// Names of the selected outputs.
    pub names: Vec<String>,
    /// One row per entry of `t`, the selected outputs in `names` order.
    pub values: Vec<Vec<f64>>,
    /// State at `t_end` (continuous `y`, discrete `d`), for a restart.
    pub final_state: StartState,
    /// One state per [`OutputSpec::snapshots`] time (`initial: false`): the
    /// integrator's own `y` there and the discrete `d`, both before any event
    /// at that instant, i.e. what `final_state` of a run ending there would
    /// be. A run started from it (which begins with event iteration) thus
    /// continues this run.
    pub snapshots: Vec<StartState>,
    /// The instant of every event that changed something (`stats.events` of them), in order.
    pub event_times: Vec<f64>,
    /// External calls that extrapolated slightly outside their declared
    /// range at accepted steps or recorded points, one per call site.
    pub warnings: Vec<kirchhoff_codegen::DomainWarning>,
    /// `(least, greatest)` value of each output of `Simulator::track_extremes`, over the
    /// recorded rows and the end of every accepted step.
    pub extremes: Vec<(f64, f64)>,
    pub stats: Stats,
}

impl SimResult {
    /// Column of the output called `name`, if selected.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.names.iter().position(|n| n == name)?;
        Some(self.values.iter().map(|r| r[j]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::LinearSolverChoice as L;

    #[test]
    fn auto_is_dense_for_mid_sized_dense_systems_only() {
        // The small test-set problems (n <= 8), POLLU (n = 20, nnz = 86) and the EV
        // heat-pump model (n = 43, nnz = 184).
        assert!(!L::Auto.resolve(2, 4));
        assert!(!L::Auto.resolve(8, 25));
        assert!(!L::Auto.resolve(32, 32 * 32));
        assert!(L::Auto.resolve(40, 40 * 40));
        assert!(!L::Auto.resolve(20, 86));
        assert!(!L::Auto.resolve(43, 184));
        assert!(L::Auto.resolve(43, 783));
        assert!(!L::Auto.resolve(193, 193 * 193));
        assert!(!L::Sparse.resolve(2, 4));
        assert!(L::Dense.resolve(1000, 1000));
        assert_eq!("dense".parse::<L>(), Ok(L::Dense));
        assert!("lu".parse::<L>().is_err());
    }
}
