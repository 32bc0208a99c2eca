//! The experiments layer of Kirchhoff: experiment files, strategies, KPIs, reports and plots.
//!
//! An experiment file ([`parse_experiment`], schema in [`schema`]) names a system, a driving
//! scenario (ambient temperatures, cycle), KPI constants and cases. Each case runs a
//! [`Strategy`]: the baselines `none` and `full`, `ptc_only`, `no_hvac`, a fixed `schedule`, a
//! battery `capacity` test, or `dp` — the paper's dynamic programming over the battery heat
//! request (Jeffs et al. 2020, Sec. 5) with any number of Table 7 weightings.
//!
//! The simulation itself is behind the [`Backend`] trait, so this crate is tested with an
//! analytic toy and the real EV model plugs in unchanged. The back end reports raw integrals
//! ([`Integrals`]); [`kpis`] and [`cost_terms`] derive the paper's KPIs (Eqs. 8–10) and DP
//! cost terms (Eqs. 12–14) from them, identically for every strategy.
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
mod kpi;
pub mod model_backend;
pub mod output;
pub mod plot;
pub mod report;
mod runner;
pub mod schema;
pub mod shard;

pub use backend::{Backend, BackendError, Hvac, Integrals, RunOutcome, RunRequest, Series, StateSnapshot, Test};
pub use error::ExperimentError;
/// DP settings that appear in [`DpSpec`].
pub use kirchhoff_dp::{ForwardMode, OutOfGrid};
pub use kpi::{cost_terms, kpi_value, kpis, Kpis, KPI_NAMES, ZERO_C};
pub use model_backend::ModelBackend;
pub use runner::{
    amb_tag, file_stem, run_experiment, DpRecord, ExhaustiveRecord, MatrixRecord, ProfileRecord, ProgressEvent,
    Results, RunOptions, RunRecord, Samples,
};
pub use schema::{
    parse_experiment, parse_reference, Case, DpSpec, ExhaustiveSpec, Experiment, GridSpec, KpiSettings, OnFailure,
    Outputs, Reference, ReferenceKpis, ReferenceNote, ReferenceSchedule, ReinitRule, Scenario, SolverSettings,
    Strategy, WeightSet,
};
pub use shard::{merge_shards, Shard, ShardManifest};
