//! The simulation back end the experiments layer drives, and the data it exchanges with it.
//!
//! Division of labour: the back end simulates and integrates raw physical quantities
//! ([`Integrals`]); this crate turns them into the paper's KPIs ([`crate::Kpis`], Eqs. 8–10)
//! and DP cost terms (Eqs. 12–14), so that every strategy is scored by the same formulas.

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

/// Which heating and ventilation equipment a drive run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Hvac {
    /// Heat pump and PTC heater under their controllers (the paper's vehicle).
    HeatPump,
    /// Heat pump off, PTC heater only (paper Table 6).
    PtcOnly,
    /// No cabin heating at all (paper Sec. 4.2, 243 Wh/km at 23 °C).
    Off,
}

/// What a run simulates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Test {
    /// The drive cycle with the given HVAC equipment.
    Drive {
        /// HVAC equipment in use.
        hvac: Hvac,
    },
    /// A constant-current discharge of the battery alone at `c_rate` (1/h), soaked at the
    /// ambient temperature, until the back end's cut-off voltage or `t_end`.
    Discharge {
        /// Discharge rate in multiples of the nominal capacity per hour.
        c_rate: f64,
    },
}

/// One simulation request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRequest {
    /// Drive cycle name from the experiment (`[scenario] cycle`).
    pub cycle: String,
    /// Number of back-to-back repetitions of the cycle (`[scenario] repeat`).
    pub repeat: u32,
    /// Ambient temperature in K.
    pub ambient_K: f64,
    /// Start time in s (cycle time, so a DP stage starting at 600 s sees the cycle at 600 s).
    pub t0: f64,
    /// End time in s.
    pub t_end: f64,
    /// What to simulate.
    pub test: Test,
    /// Battery heat request, piecewise constant: `(start_s, kW)` pairs sorted by start time;
    /// the request before the first start is 0. The back end's thermal switch still cuts the
    /// heating at `heat_cutoff_K` (the paper's 20 °C).
    pub schedule: Vec<(f64, f64)>,
    /// Battery temperature at which battery heating is cut; `None` leaves the model default.
    pub heat_cutoff_K: Option<f64>,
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

/// Raw quantities integrated by the back end over `[t0, t_end]`. SI units throughout.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Integrals {
    /// ∫ I·V_OCV dt in J (battery discharge positive; paper Eqs. 8, 9, 12).
    pub ocv_energy_J: f64,
    /// State of charge at `t0` (1 = full).
    pub soc_start: f64,
    /// State of charge at `t_end`.
    pub soc_end: f64,
    /// ∫ T_cabin dt in K·s (paper Eqs. 10, 14).
    pub cabin_T_integral_Ks: f64,
    /// Battery temperature at `t_end` in K.
    pub final_battery_K: f64,
    /// The model's capacity factor C_eff (paper Table 3) at `final_battery_K`.
    pub final_c_eff: f64,
    /// Distance driven in m.
    pub distance_m: f64,
    /// Electrical energy of the HVAC (compressor + PTC) in J.
    pub hvac_energy_J: f64,
    /// Heat delivered to the battery in J.
    pub heat_to_battery_J: f64,
    /// Heat delivered to the cabin in J.
    pub heat_to_cabin_J: f64,
    /// Charge delivered by the battery in A·h (used by [`Test::Discharge`]).
    pub charge_Ah: f64,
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
    /// Raw integrals over the run.
    pub integrals: Integrals,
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

    /// Values in K of the named DP grid states (for example `"cabin.T"`, `"battery.T"`) in a
    /// snapshot, in the order of `names`.
    fn grid_x(&self, state: &StateSnapshot, names: &[String]) -> Result<Vec<f64>, BackendError>;

    /// The DP stage start (paper Sec. 5.1): a copy of `profile` (a snapshot of the baseline
    /// run at the stage start, supplying the "static parameters") with the named grid states
    /// overwritten by `x` (K), made consistent as the model requires (for example algebraic
    /// variables recomputed at the next `run`).
    fn reinit(&self, profile: &StateSnapshot, names: &[String], x: &[f64]) -> Result<StateSnapshot, BackendError>;

    /// A short identifier of the model and its parameters (for example a hash of the compiled
    /// model), recorded in `inputs/` and in DP checkpoints so that stale checkpoints are rejected.
    fn model_id(&self) -> String;
}
