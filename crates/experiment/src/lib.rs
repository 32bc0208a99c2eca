//! The experiments layer of Kirchhoff: experiment files, strategies, KPIs, reports and plots.
//!
//! An experiment file ([`parse_experiment`], schema in [`schema`]) names a system, a driving
//! scenario (ambient temperatures, cycle), and declares what the engine needs as data:
//! constants, KPIs and DP cost terms as formulas over model variables ([`formula`]), the
//! controls (time tables or parameters, with units and bounds) and the cases. Each case runs a
//! [`Strategy`]: `constant`, a piecewise `schedule`, `dp` — dynamic programming over the
//! product of the controls' levels with any grid states and weightings (Jeffs et al. 2020,
//! Sec. 5, is one such study) — or `exhaustive`. The crate knows nothing of vehicles.
//!
//! The simulation itself is behind the [`Backend`] trait, so this crate is tested with an
//! analytic toy and the real model plugs in unchanged. The back end measures the variables the
//! formulas read at the start and end of each run ([`Measured`]); [`kpis`] and [`cost_terms`]
//! evaluate the declared formulas on them, identically for every strategy.
//!
//! [`run_experiment`] executes everything on a rayon pool of the requested size (one back-end
//! simulator per worker thread), checkpoints DP cost matrices in `DIR/checkpoints/`, and writes
//! the results atomically ([`output`]): `kpis.csv`, `kpis.md`, `schedules.csv`,
//! `reconstruction.csv`, `series/*.csv`, `plots/*.svg`, `inputs/`, `report.md` and finally
//! `manifest.json`. Outputs do not depend on the thread count.

// Unit suffixes keep their SI capitalisation (`ambient_K`, `energy_Wh_per_km`): `_k` and `_wh`
// would be ambiguous.
#![allow(non_snake_case)]

pub mod backend;
pub mod calibration;
pub mod codes;
mod crashpoint;
mod error;
pub mod formula;
mod kpi;
pub mod model_backend;
pub mod output;
pub mod plot;
pub mod report;
mod runner;
pub mod schema;
pub mod shard;

pub use backend::{Backend, BackendError, Measured, RunOutcome, RunRequest, Series, StateSnapshot};
pub use error::ExperimentError;
/// DP settings that appear in [`DpSpec`].
pub use kirchhoff_dp::{ForwardMode, OutOfGrid};
pub use kpi::{cost_terms, kpi_value, kpis, Kpis, RunMeta, ZERO_C};
pub use model_backend::ModelBackend;
pub use runner::{
    amb_tag, file_stem, run_experiment, DpRecord, ExhaustiveRecord, MatrixRecord, ProfileRecord, ProgressEvent,
    Results, RunOptions, RunRecord, Samples,
};
pub use schema::{
    experiment_includes, parse_experiment, parse_experiment_with, parse_reference, Case, Control, ControlTarget,
    CostTerm, DpSpec, ExhaustiveSpec, Experiment, GridSpec, Kpi, Normalise, OnFailure, Outputs, Reference,
    ReferenceKpis, ReferenceNote, ReferenceSchedule, ReinitRule, ReportSettings, Scenario, SolverSettings, Strategy,
    SweepParam, SweepPoint, Unit, WeightSet,
};
pub use shard::{merge_shards, Shard, ShardManifest};
