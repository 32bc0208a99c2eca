//! The experiment file: schema, parser (spans kept for every key and value) and validation.
//!
//! ```toml
//! [kirchhoff]
//! version = 2
//! include = ["definitions.toml"]    # optional: shared [constants], [kpi], [cost], [control], [constraint]
//!
//! [experiment]
//! name = "paper_m7"
//! system = "../model.toml"          # relative to the experiment file
//! reference = "paper_reference.toml" # optional published values, shown beside the KPIs
//!
//! [scenario]
//! ambient_C = [-7.0]                # a list runs every case at every temperature
//! cycle = "wltc_class3b"           # or "udds", "hwfet", "us06", "path/to/cycle.csv", or "none"
//! duration_s = 1800.0               # optional: the first part of the cycle (default: all of it)
//! repeat = 1                        # the (part of the) cycle driven this many times in a row
//! overrides = { "batt.SOC_start" = 0.9, T_batt_target = "20 degC" }
//!
//! [constants]                       # named quantities of the formulas
//! E_cap = "48 kWh"
//!
//! [kpi]                             # formulas over start(x), final(x), change(x), constants, metadata
//! energy_Wh_per_km = { expr = "change(E_ocv) / change(cycle.dist)", unit = "Wh/km" }
//!
//! [cost]                            # DP cost terms, weighted in this order
//! j1 = { expr = "change(E_ocv)", unit = "J", normalise = "baseline" }
//!
//! [control]                         # what strategies set: a time table or a parameter
//! heat = { table = "batt_heat", unit = "kW", min = 0.0, max = 10.0 }
//!
//! [case.none]
//! strategy = "constant"             # constant | schedule | dp | exhaustive
//!
//! [case.dp]
//! strategy = "dp"
//! controls = { heat = [0.0, 5.0, 10.0] }
//! states = [{ var = "batt.T", step = 2.0, unit = "degC" }]
//! baseline = "none"
//! weights = { "energy only" = [1.0] }
//!
//! [model]                           # the scenario's bindings
//! ambient = "T_amb"
//! cycle = "cycle.speed"             # the speed table the scenario's cycle fills
//! ```
//!
//! The facade resolves `cycle` before compiling (`kirchhoff::cycles`): the table bound
//! as `[model] cycle` gets the cycle's first `duration_s`, `repeat` times, so the
//! simulated car drives what the scenario names; without that binding only the
//! model's own (WLTC) cycle is accepted. `docs/experiments.md` is the full reference.
//!
//! Unknown keys are errors with a close-match suggestion. Every diagnostic has a code
//! `experiment::E0nn`, the span of the offending key or value and, where useful, a help line.

use std::borrow::Cow;
use std::ops::Range;

use kirchhoff_dae::{Diagnostic, Span};
use kirchhoff_dp::{ForwardMode, OutOfGrid};
use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::codes;
use crate::formula::{Constants, Formula};
use kirchhoff_syntax::expr::StrPos;

mod calibration;
mod reference;
pub use calibration::{Calibration, FreeParameter, Target};
pub use reference::{parse_reference, Reference, ReferenceKpis, ReferenceNote, ReferenceSchedule};

/// File format versions this crate reads.
pub const SUPPORTED_VERSION: i64 = 2;

/// Format version of reference-values files.
pub const REFERENCE_VERSION: i64 = 1;

/// A parsed and validated experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experiment {
    /// `[experiment] name`.
    pub name: String,
    /// `[experiment] system`: path of the system file, relative to the experiment file.
    pub system: String,
    /// `[experiment] doc`.
    pub doc: Option<String>,
    /// `[experiment] reference`: path of a reference-values file, relative to the experiment
    /// file, with where it is written.
    #[serde(default)]
    pub reference_file: Option<(String, Span)>,
    /// The reference values, read from `reference_file` by the caller that has the file
    /// system ([`parse_reference`]); reports show reference columns only when they are set.
    #[serde(default)]
    pub reference: Option<Reference>,
    /// `[scenario]`.
    pub scenario: Scenario,
    /// `[constants]`: named quantities of the formulas, in SI.
    pub constants: Constants,
    /// The model variables the formulas read (`start(x)`, `final(x)`, `change(x)`), in first-use
    /// order; a run measures each at its start and end.
    pub measured: Vec<String>,
    /// Where each measured variable is first named, for binding diagnostics.
    #[serde(skip)]
    pub measured_spans: Vec<Span>,
    /// `[kpi]`: the KPIs of every run, in file order (the columns of `kpis.csv`).
    pub kpis: Vec<Kpi>,
    /// `[cost]`: the DP's cost terms, in file order (the order of every weight vector).
    pub costs: Vec<CostTerm>,
    /// `[control]`: what strategies set, in file order.
    pub controls: Vec<Control>,
    /// `[constraint]`: path constraints, in file order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<Constraint>,
    /// `[report]`.
    pub report: ReportSettings,
    /// Cases in file order.
    pub cases: Vec<Case>,
    /// `[outputs]`.
    pub outputs: Outputs,
    /// `[model]`: the scenario's bindings, `(role, name)` (`ambient`, `cycle`).
    pub model: Vec<(String, String)>,
    /// Where each of `model`'s names is written, for diagnostics about the binding.
    #[serde(default)]
    pub model_spans: Vec<Span>,
    /// The `[model]` table's header, if there is one.
    #[serde(default)]
    pub model_table: Option<Span>,
    /// Every override's parameter name (scenario and cases) where it is written, so that a
    /// misspelt one is found before anything runs.
    #[serde(default)]
    pub override_spans: Vec<(String, Span)>,
    /// Overrides written with a unit: (parameter, the unit's dimension, place), checked
    /// against the parameter's dimension at binding.
    #[serde(skip)]
    pub override_units: Vec<(String, kirchhoff_dae::Dimension, Span)>,
    /// `[solver]`: integration settings for every run of the experiment.
    pub solver: SolverSettings,
    /// Every sweep as written: the scenario's, then each case's in case order (the cases are
    /// already expanded; this is for the columns of the outputs).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sweeps: Vec<SweepParam>,
    /// `[calibration]`: parameters fitted to KPI targets before the cases run.
    // Left out when absent, so that the recorded inputs of other experiments keep their bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
}

/// A unit as written, with its SI conversion (value in SI = value × scale + offset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    /// As written (`kW`, `degC`, `Wh/km`); empty for dimensionless.
    pub text: String,
    pub dimension: kirchhoff_dae::Dimension,
    pub scale: f64,
    pub offset: f64,
}

impl Unit {
    /// The dimensionless unit.
    pub fn one() -> Unit {
        Unit {
            text: String::new(),
            dimension: kirchhoff_dae::Dimension::NONE,
            scale: 1.0,
            offset: 0.0,
        }
    }
    /// A value in this unit, in SI.
    pub fn to_si(&self, v: f64) -> f64 {
        v * self.scale + self.offset
    }
    /// An SI value in this unit.
    pub fn from_si(&self, v: f64) -> f64 {
        (v - self.offset) / self.scale
    }
    /// A difference in this unit, in SI (no offset: 1 degC of difference is 1 K).
    pub fn diff_to_si(&self, v: f64) -> f64 {
        v * self.scale
    }
    /// ` (unit)` for a column or axis title, empty when dimensionless.
    pub fn suffix(&self) -> String {
        if self.text.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.text.replace("degC", "°C"))
        }
    }
}

/// One KPI: a formula over a run, shown in `unit`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Kpi {
    pub name: String,
    pub unit: Unit,
    pub formula: Formula,
    pub doc: Option<String>,
    /// Decimals in the Markdown tables.
    pub digits: usize,
}

/// How a cost term is scaled before the weights apply.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Normalise {
    /// Divided by the DP baseline case's whole-run value (paper Eq. 16).
    Baseline,
    /// Divided by this SI value.
    By(f64),
    /// Used as is.
    None,
}

/// One DP cost term: a formula over a stage (or, if `terminal`, over the last stage only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostTerm {
    pub name: String,
    pub unit: Unit,
    pub formula: Formula,
    pub normalise: Normalise,
    /// Counted once, on the last stage (a value of the final state).
    pub terminal: bool,
    pub doc: Option<String>,
}

/// A path constraint: a condition every run and every DP stage must meet (`peak(x) <= c`,
/// `trough(x) >= c`, or any relation over a run's values). A DP stage that breaks it is
/// infeasible; other runs report whether they meet it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Constraint {
    pub name: String,
    pub formula: Formula,
    pub doc: Option<String>,
}

/// What a control sets in the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ControlTarget {
    /// A time table, rewritten as a piecewise-constant schedule (the only kind a staged
    /// strategy can vary within a run).
    Table(String),
    /// A parameter, constant over a run.
    Param(String),
}

/// One control dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Control {
    pub name: String,
    pub target: ControlTarget,
    pub unit: Unit,
    /// Value (in `unit`) where a case does not set it.
    pub default: f64,
    /// Bounds in `unit`; every level and schedule value must lie inside.
    pub min: f64,
    pub max: f64,
    pub doc: Option<String>,
    #[serde(skip, default = "dummy_span")]
    pub span: Span,
}

/// `[report]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReportSettings {
    /// KPIs in the report's tables (default: every KPI).
    pub kpis: Vec<String>,
    /// Which KPI's value the report's capacity table compares with the reference's
    /// capacity factor (`[report] capacity = { kpi = ..., nominal = ... }`), if any.
    pub capacity: Option<(String, f64)>,
    /// Relative changes the report shows for every DP row: `(KPI, case)` pairs, the KPI of the
    /// row against the same KPI of the case (`[report] compare = [{ kpi, to }]`).
    #[serde(default)]
    pub compare: Vec<(String, String)>,
    /// Where each `compare` case is named.
    #[serde(skip)]
    pub compare_spans: Vec<Span>,
}

/// `[solver]` of an experiment; unset fields keep the simulator's defaults.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SolverSettings {
    /// `"bdf"` or `"esdirk34"`.
    pub method: Option<String>,
    /// Relative tolerance.
    pub rtol: Option<f64>,
    /// Absolute tolerance as a fraction of each variable's nominal value.
    pub atol: Option<f64>,
    /// The strict domain policy: a function extrapolated beyond its accurate range fails the
    /// run (`sim::E011`), which `on_solver_failure` then treats like any failed run.
    #[serde(default)]
    pub strict_domains: bool,
    /// The LU of the Newton matrix: `"auto"` (the simulator's size-and-density rule),
    /// `"sparse"` or `"dense"`. Unset is `auto`, and leaves the experiment's hash (and
    /// so its checkpoints' stamp) as it was before the setting existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_solver: Option<String>,
}

impl SolverSettings {
    /// The simulator options these settings give: unset fields keep
    /// [`kirchhoff_sim::SimOptions::default`]; a method other than `esdirk34` is BDF.
    pub fn sim_options(&self) -> kirchhoff_sim::SimOptions {
        let mut o = kirchhoff_sim::SimOptions::default();
        if let Some(r) = self.rtol {
            o.rtol = r;
        }
        if let Some(a) = self.atol {
            o.atol_scale = a;
        }
        if self.method.as_deref() == Some("esdirk34") {
            o.method = kirchhoff_sim::Method::Esdirk34;
        }
        o.strict_domains = self.strict_domains;
        // The parser admits only the names `LinearSolverChoice` reads.
        if let Some(ls) = self.linear_solver.as_deref().and_then(|s| s.parse().ok()) {
            o.linear_solver = ls;
        }
        o
    }
}

/// Roles a `[model]` table may bind: the scenario's ambient-temperature parameter and the
/// speed table its drive cycle fills.
pub const MODEL_ROLES: &[&str] = &["ambient", "cycle"];

impl Experiment {
    /// The system file, resolved against the directory of the experiment file.
    pub fn system_path(&self, experiment_file: &std::path::Path) -> std::path::PathBuf {
        experiment_file
            .parent()
            .unwrap_or(std::path::Path::new(""))
            .join(&self.system)
    }

    /// Every swept parameter, the scenario's first, then the cases' in case order (each once,
    /// in the unit of its first sweep).
    pub fn swept_params(&self) -> Vec<SweepParam> {
        let mut out: Vec<SweepParam> = Vec::new();
        for p in &self.sweeps {
            if !out.iter().any(|q| q.name == p.name) {
                out.push(p.clone());
            }
        }
        out
    }

    /// Whether a formula reads a variable's `peak` or `trough`, so that runs must track extremes.
    pub fn reads_extremes(&self) -> bool {
        use crate::formula::reads_extremes as r;
        self.kpis.iter().any(|k| r(&k.formula.node))
            || self.costs.iter().any(|c| r(&c.formula.node))
            || self.constraints.iter().any(|c| r(&c.formula.node))
            || self.cases.iter().any(|c| match &c.strategy {
                Strategy::Rule(rule) => rule.rules.iter().any(|x| r(&x.when.node)),
                _ => false,
            })
    }

    /// Index of a KPI by name.
    pub fn kpi_index(&self, name: &str) -> Option<usize> {
        self.kpis.iter().position(|k| k.name == name)
    }
}

/// Driving scenario shared by all cases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Ambient temperatures in °C; every case runs at each (unless it has its own list).
    pub ambient_C: Vec<f64>,
    /// Drive cycle name, passed to the back end.
    pub cycle: String,
    /// Duration of one cycle in s (the run covers the first `duration_s` of the cycle).
    pub duration_s: f64,
    /// Whether `duration_s` was written in the file (else it is the cycle's length).
    #[serde(default)]
    pub duration_declared: bool,
    /// Cycle repetitions.
    pub repeat: u32,
    /// Parameter overrides for every case, in SI units.
    pub overrides: Vec<(String, f64)>,
    /// `[scenario] sweep`: every case runs at every point of this sweep (already expanded
    /// into [`Experiment::cases`]; kept for the record).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sweep: Vec<SweepParam>,
}

/// One swept parameter: its values in SI and as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepParam {
    /// Model parameter.
    pub name: String,
    /// The unit the values are written in (dimensionless for plain numbers).
    pub unit: Unit,
    /// Values in `unit`, in file order.
    pub values: Vec<f64>,
}

impl SweepParam {
    /// `name [unit]`, the column title of the swept values.
    pub fn title(&self) -> String {
        if self.unit.text.is_empty() {
            self.name.clone()
        } else {
            format!("{} [{}]", self.name, self.unit.text)
        }
    }
}

/// The point of a sweep a case runs at: `(parameter, value in SI, value as written)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    pub name: String,
    pub si: f64,
    pub value: f64,
}

impl Scenario {
    /// End time of a drive run: `duration_s × repeat`.
    pub fn t_end(&self) -> f64 {
        self.duration_s * self.repeat as f64
    }
}

/// One case: a strategy run at one or more ambient temperatures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// Unique case name.
    pub name: String,
    /// The strategy.
    pub strategy: Strategy,
    /// Ambient temperatures in °C; `None` uses the scenario's list.
    pub ambient_C: Option<Vec<f64>>,
    /// Parameter overrides of this case (applied after the scenario's), in SI.
    pub overrides: Vec<(String, f64)>,
    /// Run length in s; `None` is the scenario's (`duration_s × repeat`). A run also ends
    /// where the model terminates (a discharge at its cut-off voltage).
    pub duration_s: Option<f64>,
    /// Free-text description.
    pub doc: Option<String>,
    /// The sweep point this case runs at, if it was expanded from a sweep (its overrides
    /// already hold the values).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sweep: Vec<SweepPoint>,
    /// The case as written, for a case expanded from a sweep (`name` is then
    /// `written[param=value, ...]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swept_from: Option<String>,
    /// Whether the sweep that expanded this case is the scenario's (every case at the same
    /// point, so a DP's references are to cases at its point).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub scenario_sweep: bool,
    /// Where the case is defined.
    #[serde(skip, default = "dummy_span")]
    pub span: Span,
}

pub(crate) fn dummy_span() -> Span {
    Span::DUMMY
}

/// What a case does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Strategy {
    /// Every control held at one value for the whole run (`values[j]` in control `j`'s unit).
    Constant { values: Vec<f64> },
    /// Piecewise-constant controls, one row per stage (`values[k][j]`, control `j` in stage `k`).
    Schedule {
        /// Stage length in s.
        stage_s: f64,
        values: Vec<Vec<f64>>,
    },
    /// Thresholds with hysteresis on model variables, evaluated by a sampled controller.
    Rule(RuleSpec),
    /// Dynamic programming over the declared controls (paper Sec. 5).
    Dp(DpSpec),
    /// Every control sequence of a DP case, each simulated continuously and scored with the
    /// DP's re-simulated cost: the true optimum and the DP schedule's rank.
    Exhaustive(ExhaustiveSpec),
}

/// One rule of a rule-based strategy: when `when` holds at a sample instant, the controls in
/// `set` take their values (in the controls' units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    pub when: Formula,
    /// `(control index, value)`.
    pub set: Vec<(usize, f64)>,
}

/// A sampled-data controller: every `sample_s` from the run's start, the rules are evaluated
/// in order on the model's values at that instant and the first that holds sets its controls;
/// when none holds the controls keep their values (which is what makes a pair of thresholds a
/// hysteresis). The controls are held between samples; the integration restarts at each
/// sample from the state it reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleSpec {
    /// Sample period in s.
    pub sample_s: f64,
    /// Control values before the first rule fires (in the controls' units, `[control]` order).
    pub initial: Vec<f64>,
    pub rules: Vec<Rule>,
}

/// The exhaustive strategy's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExhaustiveSpec {
    /// The DP case whose controls, stages, weightings and normalisation are used.
    pub of: String,
    /// Weighting names of that case to score; empty means all of them.
    pub weights: Vec<String>,
    /// Refuse to enumerate more schedules than this (controls^stages).
    pub max_schedules: u64,
}

/// Default of [`ExhaustiveSpec::max_schedules`]: 4^6 = 4096 fits, 4^8 does not.
pub const DEFAULT_MAX_SCHEDULES: u64 = 10_000;

impl Strategy {
    /// The strategy keyword as written in files and in `kpis.csv`.
    pub fn keyword(&self) -> &'static str {
        match self {
            Strategy::Constant { .. } => "constant",
            Strategy::Schedule { .. } => "schedule",
            Strategy::Rule(_) => "rule",
            Strategy::Dp(_) => "dp",
            Strategy::Exhaustive(_) => "exhaustive",
        }
    }
}

/// One DP grid state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// Model variable (passed to [`crate::Backend::grid_x`] and [`crate::Backend::reinit`]).
    pub var: String,
    /// The unit of `step`, `lo`, `hi` and of the grid in outputs.
    pub unit: Unit,
    /// Grid step in `unit`.
    pub step: f64,
    /// Lower bound in `unit`; `None`: from the bound cases, rounded down to the step.
    pub lo: Option<f64>,
    /// Upper bound in `unit`; `None`: from the bound cases, rounded up to the step.
    pub hi: Option<f64>,
    /// Model variables that follow this state when a stage is re-initialised under
    /// [`ReinitRule::Follow`]: each keeps its offset from the state in the profile.
    pub follow: Vec<String>,
}

/// What a DP does with a stage whose simulation fails (a solver error, not a declared limit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OnFailure {
    /// Stop the experiment with the solver's error (the default).
    Abort,
    /// Treat the stage as infeasible (DPM's large penalty) and go on; each such stage is
    /// logged as a warning with its stage, grid point and control.
    Infeasible,
}

/// How the non-grid states of a DP stage start are taken from the profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ReinitRule {
    /// Every non-grid state from the static profile (paper Sec. 5.1).
    Profile,
    /// As `Profile`, but the `follow` variables of each grid state are shifted by the same
    /// amount as the state itself (bodies that track it within the stage).
    Follow,
}

/// A named weighting of the cost terms (the paper's Table 7 rows), one weight per `[cost]`
/// term in file order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightSet {
    /// Name, e.g. `Neutral N`.
    pub name: String,
    /// One weight per cost term.
    pub w: Vec<f64>,
}

/// The DP strategy's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpSpec {
    /// Levels of each control (in its unit; `[control]` order). The DP's control set is their
    /// Cartesian product; a control the case does not list keeps its default (one level).
    pub levels: Vec<Vec<f64>>,
    /// Stage length in s.
    pub stage_s: f64,
    /// Grid states.
    pub states: Vec<GridSpec>,
    /// Grid steps added beyond the bounds taken from the bound cases.
    pub margin_steps: u32,
    /// Case whose whole-run cost terms normalise the terms declared `normalise = "baseline"`
    /// (paper Eq. 16).
    pub baseline: String,
    /// Drive case whose snapshots at the stage starts supply the "static parameters" of Sec. 5.1
    /// (default: `baseline`; the paper does not say which Step-1 run it used).
    pub profile: String,
    /// Cases whose state ranges bound the grid (default: the baseline alone).
    pub bounds_from: Vec<String>,
    /// Forward pass mode.
    pub forward: ForwardMode,
    /// Treatment of next states outside the grid: infeasible (DPM's rule) or clamped.
    pub out_of_grid: OutOfGrid,
    /// Weightings, in file order.
    pub weights: Vec<WeightSet>,
    /// Interval in s of the state samples used for bounds, plots and the reconstruction gap.
    pub sample_s: f64,
    /// Re-initialisation rule of the non-grid states.
    pub reinit: ReinitRule,
    /// Treatment of a stage whose simulation fails.
    pub on_failure: OnFailure,
    /// Evaluate only the cost-matrix entries reachable from the initial state (default), with
    /// results identical to the full grid; `false` evaluates the full grid.
    #[serde(default = "default_prune")]
    pub prune: bool,
    /// Iterated static profile: at most this many further DP solutions per weighting, each
    /// with the stage-start profile taken from the previous solution's continuous
    /// re-simulation instead of the `profile` case, until the schedule stops changing (0: the
    /// paper's single solution).
    #[serde(default)]
    pub profile_iterations: u32,
}

fn default_prune() -> bool {
    true
}

impl DpSpec {
    /// Number of stages over `t_end`.
    pub fn n_stages(&self, t_end: f64) -> usize {
        (t_end / self.stage_s).round() as usize
    }

    /// The control set: every combination of the levels, the last control varying fastest.
    pub fn control_set(&self) -> Vec<Vec<f64>> {
        let mut out: Vec<Vec<f64>> = vec![vec![]];
        for levels in &self.levels {
            out = out
                .into_iter()
                .flat_map(|prefix| {
                    levels.iter().map(move |l| {
                        let mut v = prefix.clone();
                        v.push(*l);
                        v
                    })
                })
                .collect();
        }
        out
    }
}

/// `[outputs]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outputs {
    /// Variables to record for every run.
    pub series: Vec<String>,
    /// Sampling interval in s.
    pub interval: f64,
    /// Where `series` is written.
    #[serde(skip)]
    pub series_span: Option<Span>,
}

/// Parses and validates an experiment file. `source` is the caller's source id, put into every
/// span. Returns all diagnostics found (errors only) if the file is not usable. A file with
/// `[kirchhoff] include` needs [`parse_experiment_with`].
pub fn parse_experiment(source: u32, text: &str) -> Result<Experiment, Vec<Diagnostic>> {
    parse_experiment_with(source, text, &[])
}

/// Table `name` of a parsed document, if present.
fn sec<'t, 'i>(d: &'t DeTable<'i>, name: &str) -> Option<&'t V<'i>> {
    d.iter().find(|(k, _)| k.get_ref() == name).map(|(_, v)| v)
}

/// The tables an included file may hold: the definitions several experiments share.
const INCLUDE_TABLES: &[&str] = &["constants", "kpi", "cost", "control", "constraint"];

/// The files an experiment's `[kirchhoff] include` names (paths relative to the experiment
/// file) with their places, read before the experiment is parsed so that the caller can load
/// them for [`parse_experiment_with`]. A malformed file or value gives none here; the parse
/// reports it.
pub fn experiment_includes(source: u32, text: &str) -> Vec<(String, Span)> {
    let Ok(doc) = DeTable::parse(text) else {
        return Vec::new();
    };
    let Some((_, k)) = doc.get_ref().iter().find(|(k, _)| k.get_ref() == "kirchhoff") else {
        return Vec::new();
    };
    let DeValue::Table(k) = k.get_ref() else {
        return Vec::new();
    };
    let Some((_, inc)) = k.iter().find(|(k, _)| k.get_ref() == "include") else {
        return Vec::new();
    };
    let DeValue::Array(a) = inc.get_ref() else {
        return Vec::new();
    };
    a.iter()
        .filter_map(|v| match v.get_ref() {
            // An empty or absolute path is the parse's to report, never a file to read.
            DeValue::String(s) if include_path_ok(s) => Some((
                s.to_string(),
                Span::new(source, v.span().start as u32, v.span().end as u32),
            )),
            _ => None,
        })
        .collect()
}

/// Whether an include path may be read: relative and not empty (the parse and
/// [`experiment_includes`] agree on it, so the loaded files pair with the listed ones).
fn include_path_ok(path: &str) -> bool {
    !path.is_empty() && !path.starts_with('/')
}

/// [`parse_experiment`] with the files its `[kirchhoff] include` names, in that order, each
/// as (source id, text). Their definitions come before the experiment's own, in the order
/// written; a name defined twice is `experiment::E027` at the second definition.
pub fn parse_experiment_with(source: u32, text: &str, includes: &[(u32, &str)]) -> Result<Experiment, Vec<Diagnostic>> {
    let mut r = Reader::new(source);
    r.includes = includes.iter().map(|(i, t)| (*i, t.to_string())).collect();
    let mut exp = r.document(text);
    if let Some(e) = &mut exp {
        e.override_spans = std::mem::take(&mut r.override_spans);
        e.override_units = std::mem::take(&mut r.override_units);
    }
    r.finish(exp, "experiment")
}

type V<'i> = Spanned<DeValue<'i>>;
type K<'i> = Spanned<Cow<'i, str>>;

struct Reader {
    source: u32,
    /// The file's text, for the places inside formula strings.
    text: String,
    diags: Vec<Diagnostic>,
    /// Where each measured variable is first named.
    measured_spans: Vec<Span>,
    /// Overrides written with a unit: (parameter, the unit's dimension, place).
    override_units: Vec<(String, kirchhoff_dae::Dimension, Span)>,
    /// The KPI keys of a reference file's rows with their places.
    reference_keys: Vec<(String, Span)>,
    /// Every override's parameter name with its place, for checking against the system.
    override_spans: Vec<(String, Span)>,
    /// The included files' source ids and texts, in `[kirchhoff] include` order.
    includes: Vec<(u32, String)>,
}

/// The strategy keywords of a case.
const STRATEGIES: &[&str] = &["constant", "schedule", "rule", "dp", "exhaustive"];

/// A "did you mean" line for the closest option within a small edit
/// distance; the same rule as the model files use.
fn suggest(name: &str, options: &[&str]) -> Option<String> {
    kirchhoff_syntax::doc::suggest(name, options.iter().copied())
}

/// Fields of one table, looked up by name with unknown keys reported.
struct Fields<'t, 'i> {
    table: &'t DeTable<'i>,
    span: Span,
}

impl<'t, 'i> Fields<'t, 'i> {
    fn get(&self, name: &str) -> Option<(&'t K<'i>, &'t V<'i>)> {
        self.table.iter().find(|(k, _)| k.get_ref() == name)
    }
}

impl Reader {
    fn new(source: u32) -> Self {
        Reader {
            source,
            text: String::new(),
            diags: Vec::new(),
            measured_spans: Vec::new(),
            override_units: Vec::new(),
            reference_keys: Vec::new(),
            override_spans: Vec::new(),
            includes: Vec::new(),
        }
    }

    /// The TOML syntax errors of the current file, the first few of them with a count of
    /// the rest.
    fn toml_errors(&mut self, errors: Vec<toml::de::Error>) {
        use kirchhoff_syntax::doc::{more_toml_errors, MAX_TOML_ERRORS};
        let n = errors.len();
        for e in errors.into_iter().take(MAX_TOML_ERRORS) {
            let span = e.span().map(|s| self.span(s)).unwrap_or(Span::new(self.source, 0, 0));
            let msg = e.message().lines().next().unwrap_or("invalid TOML").to_string();
            self.err(codes::TOML, format!("TOML syntax error: {msg}"), span, None);
        }
        if let (true, Some(last)) = (n > MAX_TOML_ERRORS, self.diags.last_mut()) {
            last.notes.push(more_toml_errors(n - MAX_TOML_ERRORS));
        }
    }

    /// Runs `f` with the spans and formula places of another file (an included one).
    fn in_file<T>(&mut self, source: u32, text: &str, f: impl FnOnce(&mut Self) -> T) -> T {
        let saved = (self.source, std::mem::replace(&mut self.text, text.to_string()));
        self.source = source;
        let out = f(self);
        self.source = saved.0;
        self.text = saved.1;
        out
    }

    /// The parsed file if no diagnostic was found; otherwise every diagnostic (at least one).
    fn finish<T>(mut self, out: Option<T>, what: &str) -> Result<T, Vec<Diagnostic>> {
        match out {
            Some(x) if self.diags.is_empty() => Ok(x),
            _ => {
                if self.diags.is_empty() {
                    self.diags.push(Diagnostic::error(
                        codes::TOML,
                        format!("the {what} file could not be read"),
                        Span::new(self.source, 0, 0),
                    ));
                }
                Err(self.diags)
            }
        }
    }

    fn span(&self, r: Range<usize>) -> Span {
        Span::new(self.source, r.start as u32, r.end as u32)
    }

    fn err(&mut self, code: &str, msg: impl Into<String>, span: Span, help: Option<String>) {
        let mut d = Diagnostic::error(code, msg, span);
        d.help = help;
        self.diags.push(d);
    }

    fn type_err(&mut self, what: &str, v: &V) {
        let span = self.span(v.span());
        self.err(
            codes::WRONG_TYPE,
            format!("expected {what}, found {}", v.get_ref().type_str()),
            span,
            None,
        );
    }

    /// A keyword option: one of `options` (the first is the default when `key` is absent); an
    /// unknown word is `experiment::E006` with a suggestion or the list of words.
    fn choice<T: Copy>(&mut self, f: &Fields, key: &str, what: &str, options: &[(&str, T)]) -> Option<T> {
        let Some((_, v)) = f.get(key) else {
            return Some(options[0].1);
        };
        let word = self.string(v)?;
        if let Some((_, t)) = options.iter().find(|(w, _)| *w == word) {
            return Some(*t);
        }
        let words: Vec<&str> = options.iter().map(|(w, _)| *w).collect();
        let span = self.span(v.span());
        let help = suggest(&word, &words).unwrap_or_else(|| {
            let quoted: Vec<String> = words.iter().map(|w| format!("\"{w}\"")).collect();
            format!("use {}", quoted.join(" or "))
        });
        self.invalid(format!("unknown {what} `{word}`"), span, help);
        None
    }

    /// Checks the keys of a table against `allowed` and returns a lookup helper.
    fn fields<'t, 'i>(&mut self, v: &'t V<'i>, ctx: &str, allowed: &[&str]) -> Option<Fields<'t, 'i>> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err(&format!("a table for {ctx}"), v);
            return None;
        };
        for (k, _) in t.iter() {
            if !allowed.contains(&k.get_ref().as_ref()) {
                let span = self.span(k.span());
                let help =
                    suggest(k.get_ref(), allowed).unwrap_or_else(|| format!("allowed keys: {}", allowed.join(", ")));
                self.err(
                    codes::UNKNOWN_KEY,
                    format!("unknown key `{}` in {ctx}", k.get_ref()),
                    span,
                    Some(help),
                );
            }
        }
        Some(Fields {
            table: t,
            span: self.span(v.span()),
        })
    }

    fn missing(&mut self, key: &str, ctx: &str, span: Span) {
        self.err(
            codes::MISSING_KEY,
            format!("missing key `{key}` in {ctx}"),
            span,
            Some(format!("add `{key} = ...` to {ctx}")),
        );
    }

    fn invalid(&mut self, msg: impl Into<String>, span: Span, help: impl Into<String>) {
        self.err(codes::INVALID_VALUE, msg, span, Some(help.into()));
    }

    fn string(&mut self, v: &V) -> Option<String> {
        match v.get_ref() {
            DeValue::String(s) => Some(s.to_string()),
            _ => {
                self.type_err("a string", v);
                None
            }
        }
    }

    fn number(&mut self, v: &V) -> Option<f64> {
        let x = match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix())
                .ok()
                .map(|x| x as f64),
            DeValue::Float(f) => f.as_str().replace('_', "").parse::<f64>().ok(),
            _ => {
                self.type_err("a number", v);
                return None;
            }
        };
        match x {
            Some(x) if x.is_finite() => Some(x),
            _ => {
                let span = self.span(v.span());
                self.invalid("number is not finite", span, "use a finite number");
                None
            }
        }
    }

    fn positive(&mut self, v: &V, what: &str) -> Option<f64> {
        let x = self.number(v)?;
        if x <= 0.0 {
            let span = self.span(v.span());
            self.invalid(format!("{what} must be positive, got {x}"), span, "use a value > 0");
            return None;
        }
        Some(x)
    }

    fn numbers(&mut self, v: &V) -> Option<Vec<f64>> {
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of numbers", v);
            return None;
        };
        let mut out = Vec::with_capacity(a.len());
        let mut ok = true;
        for x in a.iter() {
            match self.number(x) {
                Some(x) => out.push(x),
                None => ok = false,
            }
        }
        ok.then_some(out)
    }

    /// A number or an array of numbers (non-empty).
    fn number_list(&mut self, v: &V, what: &str) -> Option<Vec<f64>> {
        let list = match v.get_ref() {
            DeValue::Array(_) => self.numbers(v)?,
            _ => vec![self.number(v)?],
        };
        if list.is_empty() {
            let span = self.span(v.span());
            self.invalid(format!("{what} is empty"), span, "give at least one value");
            return None;
        }
        Some(list)
    }

    fn strings(&mut self, v: &V) -> Option<Vec<String>> {
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of strings", v);
            return None;
        };
        let mut out = Vec::new();
        for x in a.iter() {
            out.push(self.string(x)?);
        }
        Some(out)
    }

    fn count(&mut self, v: &V, what: &str) -> Option<u32> {
        let x = self.number(v)?;
        if x.fract() != 0.0 || !(1.0..=1e6).contains(&x) {
            let span = self.span(v.span());
            self.invalid(
                format!("{what} must be a positive integer, got {x}"),
                span,
                "use 1, 2, ...",
            );
            return None;
        }
        Some(x as u32)
    }

    /// A parameter-override table: numbers in SI, or strings with a unit (`"20 degC"`),
    /// converted to SI; the unit's dimension is checked against the parameter's at binding.
    fn overrides(&mut self, v: &V) -> Vec<(String, f64)> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of parameter values", v);
            return Vec::new();
        };
        let mut out = Vec::new();
        for (k, x) in t.iter() {
            let name = k.get_ref().to_string();
            let value = match x.get_ref() {
                DeValue::String(_) => self.quantity(x).map(|(v, u)| {
                    self.override_units
                        .push((name.clone(), u.dimension, self.span(x.span())));
                    v
                }),
                _ => self.number(x),
            };
            if let Some(x) = value {
                out.push((name.clone(), x));
                self.override_spans.push((name, self.span(k.span())));
            }
        }
        out
    }

    /// A `sweep = { PARAM = [values] }` table. Values are numbers or quantities in one unit
    /// per parameter, distinct, at least one. A parameter also fixed by an override in `fixed`,
    /// or swept by `outer` (the scenario's sweep), is `experiment::E026`.
    fn sweep_table(&mut self, v: &V, fixed: &[(String, f64)], outer: &[SweepParam]) -> Option<Vec<SweepParam>> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of parameters and their values (`sweep = { NAME = [...] }`)", v);
            return None;
        };
        let mut out = Vec::new();
        for (k, x) in t.iter() {
            let name = k.get_ref().to_string();
            let kspan = self.span(k.span());
            if fixed.iter().any(|(n, _)| *n == name) {
                self.err(
                    codes::SWEEP,
                    format!("`{name}` is both overridden and swept"),
                    kspan,
                    Some("remove it from `overrides` (the sweep sets it) or from the sweep".into()),
                );
                continue;
            }
            if outer.iter().any(|p| p.name == name) {
                self.err(
                    codes::SWEEP,
                    format!("`{name}` is already swept by [scenario] sweep"),
                    kspan,
                    Some("sweep a parameter in one place only".into()),
                );
                continue;
            }
            let DeValue::Array(a) = x.get_ref() else {
                self.type_err(&format!("an array of values for the sweep of `{name}`"), x);
                continue;
            };
            if a.is_empty() {
                let span = self.span(x.span());
                self.err(
                    codes::SWEEP,
                    format!("the sweep of `{name}` has no values"),
                    span,
                    Some("give at least one value, e.g. [\"40 kWh\", \"60 kWh\"]".into()),
                );
                continue;
            }
            let mut unit: Option<Unit> = None;
            let mut values = Vec::new();
            let mut ok = true;
            for item in a.iter() {
                let Some((si, u)) = self.quantity(item) else {
                    ok = false;
                    continue;
                };
                let ispan = self.span(item.span());
                match &unit {
                    None => unit = Some(u),
                    Some(first) if first.text != u.text => {
                        self.err(
                            codes::SWEEP,
                            format!(
                                "the sweep of `{name}` mixes units: `{}` and `{}`",
                                if first.text.is_empty() { "1" } else { &first.text },
                                if u.text.is_empty() { "1" } else { &u.text }
                            ),
                            ispan,
                            Some("write every value of one sweep in the same unit".into()),
                        );
                        ok = false;
                        continue;
                    }
                    Some(_) => {}
                }
                let written = unit.as_ref().expect("set").from_si(si);
                if values
                    .iter()
                    .any(|w: &f64| (*w - written).abs() <= 1e-12 * written.abs().max(1.0))
                {
                    self.err(
                        codes::SWEEP,
                        format!("the sweep of `{name}` repeats the value {written}"),
                        ispan,
                        Some("every value of a sweep gives one case; list each once".into()),
                    );
                    ok = false;
                    continue;
                }
                values.push(written);
            }
            let Some(unit) = unit else { continue };
            if !ok {
                continue;
            }
            if !unit.text.is_empty() {
                self.override_units
                    .push((name.clone(), unit.dimension, self.span(x.span())));
            }
            self.override_spans.push((name.clone(), kspan));
            out.push(SweepParam { name, unit, values });
        }
        Some(out)
    }

    /// Expands the sweeps into cases: a case with its own sweep becomes one case per point
    /// (case by case, points in order, the last parameter varying fastest); the scenario's
    /// sweep makes a copy of every case per point (point by point), with the references of DP
    /// and exhaustive cases renamed to the cases at the same point.
    fn expand_sweeps(
        &mut self,
        cases: Vec<Case>,
        case_sweeps: &[Vec<SweepParam>],
        scenario: &[SweepParam],
        report: &ReportSettings,
    ) -> Vec<Case> {
        // Cases swept on their own cannot be a DP's reference or a DP themselves.
        let swept: Vec<&str> = cases
            .iter()
            .zip(case_sweeps)
            .filter(|(_, s)| !s.is_empty())
            .map(|(c, _)| c.name.as_str())
            .collect();
        for (c, s) in cases.iter().zip(case_sweeps) {
            if !s.is_empty() && matches!(c.strategy, Strategy::Dp(_) | Strategy::Exhaustive(_)) {
                self.err(
                    codes::SWEEP,
                    format!(
                        "{} case `{}` cannot have its own sweep",
                        c.strategy.keyword(),
                        c.name
                    ),
                    c.span,
                    Some("sweep the whole study with `[scenario] sweep`, so that its baseline and profile cases are swept with it".into()),
                );
            }
            let refs: Vec<&str> = match &c.strategy {
                Strategy::Dp(dp) => [dp.baseline.as_str(), dp.profile.as_str()]
                    .into_iter()
                    .chain(dp.bounds_from.iter().map(|b| b.as_str()))
                    .collect(),
                Strategy::Exhaustive(ex) => vec![ex.of.as_str()],
                _ => vec![],
            };
            for r in refs.into_iter().filter(|r| swept.contains(r)) {
                self.err(
                    codes::SWEEP,
                    format!(
                        "case `{}` refers to `{r}`, which has its own sweep and so is several runs",
                        c.name
                    ),
                    c.span,
                    Some("sweep the whole study with `[scenario] sweep` instead".into()),
                );
            }
        }
        for (_, to) in &report.compare {
            if swept.contains(&to.as_str()) {
                self.err(
                    codes::SWEEP,
                    format!("[report] compare names `{to}`, which has its own sweep and so is several runs"),
                    report.compare_spans.first().copied().unwrap_or(Span::DUMMY),
                    Some("compare against a case that is not swept on its own".into()),
                );
            }
        }
        let mut expanded = Vec::new();
        for (c, s) in cases.into_iter().zip(case_sweeps) {
            if s.is_empty() {
                expanded.push(c);
            } else {
                for point in sweep_points(s) {
                    let mut e = c.clone();
                    apply_point(&mut e, &point, s, false);
                    expanded.push(e);
                }
            }
        }
        if scenario.is_empty() {
            return expanded;
        }
        let mut out = Vec::new();
        for point in sweep_points(scenario) {
            let label = point_label(&point, scenario);
            for c in &expanded {
                let mut e = c.clone();
                let rename = |n: &mut String| *n = format!("{n}{label}");
                match &mut e.strategy {
                    Strategy::Dp(dp) => {
                        rename(&mut dp.baseline);
                        rename(&mut dp.profile);
                        dp.bounds_from.iter_mut().for_each(rename);
                    }
                    Strategy::Exhaustive(ex) => rename(&mut ex.of),
                    _ => {}
                }
                apply_point(&mut e, &point, scenario, true);
                out.push(e);
            }
        }
        out
    }

    /// Unit text (`kW`, `degC`, `Wh/km`; empty or `1` for dimensionless).
    fn unit(&mut self, v: &V) -> Option<Unit> {
        let text = self.string(v)?;
        self.unit_text(&text, self.span(v.span()))
    }

    fn unit_text(&mut self, text: &str, span: Span) -> Option<Unit> {
        let t = text.trim();
        if t.is_empty() || t == "1" {
            return Some(Unit::one());
        }
        match kirchhoff_syntax::units::parse_unit(t) {
            Ok(u) => Some(Unit {
                text: t.to_string(),
                dimension: u.dimension,
                scale: u.scale,
                offset: u.offset,
            }),
            Err(e) => {
                self.err(
                    codes::BAD_UNIT,
                    format!("`{t}` is not a unit: {}", e.message),
                    span,
                    Some("units are written as in model files: kW, degC, km/h, kJ/(kg*K), Wh/km".into()),
                );
                None
            }
        }
    }

    /// A quantity: a number (dimensionless) or `"value unit"` text, as an SI value.
    fn quantity(&mut self, v: &V) -> Option<(f64, Unit)> {
        match v.get_ref() {
            DeValue::String(s) => {
                let s = s.trim();
                let span = self.span(v.span());
                let (num, unit) = s.split_once(char::is_whitespace).unwrap_or((s, ""));
                let Ok(x) = num.parse::<f64>() else {
                    self.invalid(
                        format!("`{s}` is not a quantity"),
                        span,
                        "write a number and a unit separated by a space, e.g. \"48 kWh\" or \"22 degC\"",
                    );
                    return None;
                };
                let u = self.unit_text(unit, span)?;
                Some((u.to_si(x), u))
            }
            _ => Some((self.number(v)?, Unit::one())),
        }
    }

    /// The position of a TOML string's characters in the file, for spans inside it.
    fn str_pos(&self, v: &V) -> StrPos {
        let r = v.span();
        let whole = self.span(r.clone());
        let raw = self.text.get(r.clone()).unwrap_or("");
        let exact = raw.len() >= 2
            && (raw.starts_with('"') || raw.starts_with('\''))
            && !raw.starts_with("\"\"\"")
            && !raw.starts_with("'''")
            && !raw.contains('\\');
        if exact {
            StrPos {
                source: self.source,
                offset: r.start as u32 + 1,
                exact: true,
                whole,
            }
        } else {
            StrPos::detached(whole)
        }
    }

    fn formula(&mut self, v: &V, consts: &Constants, measured: &mut Vec<String>) -> Option<Formula> {
        self.formula_in(v, consts, measured, false)
    }

    /// A rule's condition: bare model variables are their values at the sample instant.
    fn condition(&mut self, v: &V, consts: &Constants, measured: &mut Vec<String>) -> Option<Formula> {
        self.formula_in(v, consts, measured, true)
    }

    fn formula_in(&mut self, v: &V, consts: &Constants, measured: &mut Vec<String>, bare: bool) -> Option<Formula> {
        let text = self.string(v)?;
        let pos = self.str_pos(v);
        let n = measured.len();
        let f = if bare {
            crate::formula::parse_condition(&text, &pos, consts, measured, &mut self.diags)?
        } else {
            crate::formula::parse(&text, &pos, consts, measured, &mut self.diags)?
        };
        // The first place each new variable is named, for binding diagnostics.
        for (i, span) in &f.var_spans {
            if *i >= n && self.measured_spans.len() <= *i {
                self.measured_spans.push(*span);
            }
        }
        Some(f)
    }

    /// `[constraint] NAME = { expr = "...", doc = "..." }` (or `NAME = "..."`).
    fn constraints(&mut self, v: Option<&V>, consts: &Constants, measured: &mut Vec<String>) -> Vec<Constraint> {
        let mut out = Vec::new();
        let Some(v) = v else { return out };
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of constraints (`[constraint] NAME = { expr = \"...\" }`)", v);
            return out;
        };
        for (k, item) in t.iter() {
            let name = k.get_ref().to_string();
            let ctx = format!("[constraint] {name}");
            let (formula, doc) = match item.get_ref() {
                DeValue::String(_) => (self.formula(item, consts, measured), None),
                _ => {
                    let Some(f) = self.fields(item, &ctx, &["expr", "doc"]) else {
                        continue;
                    };
                    let formula = self.required(&f, "expr", &ctx, |r, v| r.formula(v, consts, measured));
                    let doc = f.get("doc").and_then(|(_, v)| self.string(v));
                    (formula, doc)
                }
            };
            if let Some(formula) = formula {
                out.push(Constraint { name, formula, doc });
            }
        }
        out
    }

    fn constants(&mut self, v: Option<&V>) -> Constants {
        let mut c = Constants::default();
        let Some(v) = v else { return c };
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of named quantities", v);
            return c;
        };
        for (k, x) in t.iter() {
            // A constant with a bad value keeps its name (as NaN), so the formulas that use it
            // get no second, misleading "unknown name".
            let (value, dim) = self
                .quantity(x)
                .map_or((f64::NAN, kirchhoff_dae::Dimension::NONE), |(v, u)| (v, u.dimension));
            c.names.push(k.get_ref().to_string());
            c.values.push(value);
            c.dims.push(dim);
        }
        c
    }

    fn kpis(&mut self, v: Option<&V>, consts: &Constants, measured: &mut Vec<String>) -> Vec<Kpi> {
        let mut out = Vec::new();
        let Some(v) = v else { return out };
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of KPIs (name = { expr = ..., unit = ... })", v);
            return out;
        };
        for (k, x) in t.iter() {
            let ctx = format!("[kpi] {}", k.get_ref());
            let Some(f) = self.fields(x, &ctx, &["expr", "unit", "doc", "digits"]) else {
                continue;
            };
            let formula = self.required(&f, "expr", &ctx, |r, v| r.formula(v, consts, measured));
            let unit = match f.get("unit") {
                Some((_, v)) => self.unit(v),
                None => Some(Unit::one()),
            };
            let doc = f.get("doc").and_then(|(_, v)| self.string(v));
            let digits = match f.get("digits") {
                Some((_, v)) => self.number(v).and_then(|d| {
                    if d.fract() == 0.0 && (0.0..=12.0).contains(&d) {
                        Some(d as usize)
                    } else {
                        let span = self.span(v.span());
                        self.invalid("digits must be an integer in 0..=12", span, "use e.g. 1");
                        None
                    }
                }),
                None => Some(1),
            };
            if let (Some(formula), Some(unit), Some(digits)) = (formula, unit, digits) {
                out.push(Kpi {
                    name: k.get_ref().to_string(),
                    unit,
                    formula,
                    doc,
                    digits,
                });
            }
        }
        out
    }

    fn costs(&mut self, v: Option<&V>, consts: &Constants, measured: &mut Vec<String>) -> Vec<CostTerm> {
        let mut out = Vec::new();
        let Some(v) = v else { return out };
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of cost terms (name = { expr = ..., normalise = ... })", v);
            return out;
        };
        for (k, x) in t.iter() {
            let ctx = format!("[cost] {}", k.get_ref());
            let Some(f) = self.fields(x, &ctx, &["expr", "unit", "normalise", "terminal", "doc"]) else {
                continue;
            };
            let formula = self.required(&f, "expr", &ctx, |r, v| r.formula(v, consts, measured));
            let unit = match f.get("unit") {
                Some((_, v)) => self.unit(v),
                None => Some(Unit::one()),
            };
            let normalise = match f.get("normalise") {
                None => Some(Normalise::None),
                Some((_, v)) => match v.get_ref() {
                    DeValue::String(s) if s.as_ref() == "baseline" => Some(Normalise::Baseline),
                    DeValue::String(s) if s.as_ref() == "none" => Some(Normalise::None),
                    DeValue::String(s) if s.trim().starts_with(|c: char| c.is_ascii_digit()) => {
                        self.quantity(v).map(|(x, _)| Normalise::By(x))
                    }
                    DeValue::String(s) => {
                        let span = self.span(v.span());
                        let help = suggest(s, &["baseline", "none"]).unwrap_or_else(|| {
                            "use \"baseline\" (divide by the DP baseline's whole run), \"none\", or a quantity such as \"3.6 MJ\"".into()
                        });
                        self.invalid(format!("unknown normalisation `{s}`"), span, help);
                        None
                    }
                    _ => self.positive(v, "normalise").map(Normalise::By),
                },
            };
            if let Some(Normalise::By(x)) = normalise {
                if !(x.is_finite() && x > 0.0) {
                    let span = f.get("normalise").map_or(f.span, |(_, v)| self.span(v.span()));
                    self.invalid("a normalisation constant must be positive", span, "use e.g. \"3.6 MJ\"");
                }
            }
            let terminal = match f.get("terminal") {
                Some((_, v)) => match v.get_ref() {
                    DeValue::Boolean(b) => Some(*b),
                    _ => {
                        self.type_err("true or false for `terminal`", v);
                        None
                    }
                },
                None => Some(false),
            };
            let doc = f.get("doc").and_then(|(_, v)| self.string(v));
            if let (Some(formula), Some(unit), Some(normalise), Some(terminal)) = (formula, unit, normalise, terminal) {
                out.push(CostTerm {
                    name: k.get_ref().to_string(),
                    unit,
                    formula,
                    normalise,
                    terminal,
                    doc,
                });
            }
        }
        out
    }

    fn controls(&mut self, v: Option<&V>) -> Vec<Control> {
        let mut out = Vec::new();
        let Some(v) = v else { return out };
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of controls (name = { table = ..., unit = ... })", v);
            return out;
        };
        for (k, x) in t.iter() {
            let ctx = format!("[control] {}", k.get_ref());
            let span = self.span(k.span());
            let Some(f) = self.fields(x, &ctx, &["table", "param", "unit", "default", "min", "max", "doc"]) else {
                continue;
            };
            let target = match (f.get("table"), f.get("param")) {
                (Some((_, v)), None) => self.string(v).map(ControlTarget::Table),
                (None, Some((_, v))) => self.string(v).map(ControlTarget::Param),
                (Some(_), Some((_, v))) => {
                    let s = self.span(v.span());
                    self.invalid(
                        "a control sets either a `table` or a `param`, not both",
                        s,
                        "drop one of them",
                    );
                    None
                }
                (None, None) => {
                    self.missing("table", &ctx, f.span);
                    None
                }
            };
            let unit = match f.get("unit") {
                Some((_, v)) => self.unit(v),
                None => Some(Unit::one()),
            };
            let num = |r: &mut Reader, key: &str, default: f64| match f.get(key) {
                Some((_, v)) => r.number(v),
                None => Some(default),
            };
            let default = num(self, "default", 0.0);
            let min = num(self, "min", f64::NEG_INFINITY);
            let max = num(self, "max", f64::INFINITY);
            let doc = f.get("doc").and_then(|(_, v)| self.string(v));
            if let (Some(lo), Some(hi), Some(d)) = (min, max, default) {
                if !(lo <= d && d <= hi) {
                    self.invalid(
                        format!("control `{}`: default {d} is outside min {lo} .. max {hi}", k.get_ref()),
                        f.span,
                        "give `default` inside the bounds",
                    );
                }
            }
            if let (Some(target), Some(unit), Some(default), Some(min), Some(max)) = (target, unit, default, min, max) {
                out.push(Control {
                    name: k.get_ref().to_string(),
                    target,
                    unit,
                    default,
                    min,
                    max,
                    doc,
                    span,
                });
            }
        }
        out
    }

    fn report(&mut self, v: Option<&V>, kpis: &[Kpi]) -> ReportSettings {
        let mut r = ReportSettings::default();
        let names: Vec<&str> = kpis.iter().map(|k| k.name.as_str()).collect();
        let Some(v) = v else {
            r.kpis = names.iter().map(|s| s.to_string()).collect();
            return r;
        };
        let Some(f) = self.fields(v, "[report]", &["kpis", "capacity", "compare"]) else {
            return r;
        };
        match f.get("kpis") {
            Some((_, v)) => {
                if let DeValue::Array(a) = v.get_ref() {
                    for item in a.iter() {
                        if let Some(s) = self.string(item) {
                            self.known_kpi(&s, item, &names);
                            r.kpis.push(s);
                        }
                    }
                } else {
                    self.type_err("an array of KPI names", v);
                }
            }
            None => r.kpis = names.iter().map(|s| s.to_string()).collect(),
        }
        if let Some((_, v)) = f.get("compare") {
            if let DeValue::Array(a) = v.get_ref() {
                for item in a.iter() {
                    let Some(c) = self.fields(item, "[report] compare", &["kpi", "to"]) else {
                        continue;
                    };
                    let kpi = self.required(&c, "kpi", "[report] compare", |r, v| {
                        let s = r.string(v)?;
                        r.known_kpi(&s, v, &names);
                        Some(s)
                    });
                    let to = self.required(&c, "to", "[report] compare", |r, v| r.string(v));
                    if let (Some(k), Some(t), Some((_, tv))) = (kpi, to, c.get("to")) {
                        r.compare.push((k, t));
                        r.compare_spans.push(self.span(tv.span()));
                    }
                }
            } else {
                self.type_err("an array of { kpi, to } tables", v);
            }
        }
        if let Some((_, v)) = f.get("capacity") {
            if let Some(c) = self.fields(v, "[report] capacity", &["kpi", "nominal"]) {
                let kpi = self.required(&c, "kpi", "[report] capacity", |r, v| {
                    let s = r.string(v)?;
                    r.known_kpi(&s, v, &names);
                    Some(s)
                });
                let nominal = self.required(&c, "nominal", "[report] capacity", |r, v| r.positive(v, "nominal"));
                if let (Some(k), Some(n)) = (kpi, nominal) {
                    r.capacity = Some((k, n));
                }
            }
        }
        r
    }

    fn known_kpi(&mut self, s: &str, v: &V, names: &[&str]) {
        if !names.contains(&s) {
            let span = self.span(v.span());
            let help = suggest(s, names).unwrap_or_else(|| format!("KPIs: {}", names.join(", ")));
            self.err(codes::UNKNOWN_NAME, format!("no KPI `{s}` in [kpi]"), span, Some(help));
        }
    }

    fn document(&mut self, text: &str) -> Option<Experiment> {
        self.text = text.to_string();
        let (doc, errors) = DeTable::parse_recoverable(text);
        if !errors.is_empty() {
            self.toml_errors(errors);
            return None;
        }
        let root_span = self.span(doc.span());
        let root = Spanned::new(doc.span(), DeValue::Table(doc.into_inner()));
        let top = self.fields(
            &root,
            "the experiment file",
            &[
                "kirchhoff",
                "experiment",
                "scenario",
                "constants",
                "kpi",
                "cost",
                "control",
                "constraint",
                "report",
                "case",
                "outputs",
                "model",
                "solver",
                "calibration",
            ],
        )?;
        let file_start = Span::new(self.source, 0, 0);

        self.version(&top, file_start, "experiment", SUPPORTED_VERSION);

        let (mut name, mut system, mut doc_s, mut reference_file) = (None, None, None, None);
        match top.get("experiment") {
            None => self.missing("experiment", "the experiment file", file_start),
            Some((_, v)) => {
                if let Some(f) = self.fields(v, "[experiment]", &["name", "system", "doc", "reference"]) {
                    name = self.required(&f, "name", "[experiment]", |r, v| r.string(v));
                    system = self.required(&f, "system", "[experiment]", |r, v| r.string(v));
                    doc_s = f.get("doc").and_then(|(_, v)| self.string(v));
                    if let Some((_, v)) = f.get("reference") {
                        let span = self.span(v.span());
                        match self.string(v) {
                            Some(s) if s.is_empty() || s.starts_with('/') => self.invalid(
                                "`reference` must be a relative path to a reference-values file",
                                span,
                                "write it relative to the experiment file, e.g. \"paper_reference.toml\"",
                            ),
                            Some(s) => reference_file = Some((s, span)),
                            None => {}
                        }
                    }
                    if let (Some(s), Some((_, v))) = (&system, f.get("system")) {
                        if s.is_empty() || s.starts_with('/') {
                            let span = self.span(v.span());
                            self.invalid(
                                "`system` must be a relative path to the system file",
                                span,
                                "write it relative to the experiment file, e.g. \"../model.toml\"",
                            );
                        }
                    }
                }
            }
        }

        let scenario = self.scenario(top.get("scenario").map(|(_, v)| v), file_start);
        // The shared definitions of included files come first, each read against its own file.
        let incs = std::mem::take(&mut self.includes);
        let docs = self.include_docs(&top, &incs);
        self.duplicate_definitions(&docs, &top);
        let mut constants = Constants::default();
        for (id, text, d) in &docs {
            let c = self.in_file(*id, text, |r| r.constants(sec(d, "constants")));
            constants.extend(c);
        }
        constants.extend(self.constants(top.get("constants").map(|(_, v)| v)));
        let mut measured = Vec::new();
        let mut kpis = Vec::new();
        let mut costs = Vec::new();
        let mut controls = Vec::new();
        let mut constraints = Vec::new();
        for (id, text, d) in &docs {
            self.in_file(*id, text, |r| {
                kpis.extend(r.kpis(sec(d, "kpi"), &constants, &mut measured));
                costs.extend(r.costs(sec(d, "cost"), &constants, &mut measured));
                controls.extend(r.controls(sec(d, "control")));
                constraints.extend(r.constraints(sec(d, "constraint"), &constants, &mut measured));
            });
        }
        kpis.extend(self.kpis(top.get("kpi").map(|(_, v)| v), &constants, &mut measured));
        costs.extend(self.costs(top.get("cost").map(|(_, v)| v), &constants, &mut measured));
        controls.extend(self.controls(top.get("control").map(|(_, v)| v)));
        constraints.extend(self.constraints(top.get("constraint").map(|(_, v)| v), &constants, &mut measured));
        let report = self.report(top.get("report").map(|(_, v)| v), &kpis);
        let outputs = self.outputs(top.get("outputs").map(|(_, v)| v));
        let mut solver = SolverSettings::default();
        if let Some((_, v)) = top.get("solver") {
            if let Some(f) = self.fields(
                v,
                "[solver]",
                &["method", "rtol", "atol", "strict_domains", "linear_solver"],
            ) {
                if let Some((_, v)) = f.get("method") {
                    if let Some(m) = self.string(v) {
                        if m == "bdf" || m == "esdirk34" {
                            solver.method = Some(m);
                        } else {
                            let span = self.span(v.span());
                            self.invalid(format!("unknown method `{m}`"), span, "use \"bdf\" or \"esdirk34\"");
                        }
                    }
                }
                if let Some((_, v)) = f.get("rtol") {
                    solver.rtol = self.positive(v, "rtol");
                }
                if let Some((_, v)) = f.get("atol") {
                    solver.atol = self.positive(v, "atol");
                }
                if let Some((_, v)) = f.get("strict_domains") {
                    match v.get_ref() {
                        DeValue::Boolean(b) => solver.strict_domains = *b,
                        _ => self.type_err("true or false for `strict_domains`", v),
                    }
                }
                if let Some((_, v)) = f.get("linear_solver") {
                    if let Some(m) = self.string(v) {
                        if m.parse::<kirchhoff_sim::LinearSolverChoice>().is_ok() {
                            solver.linear_solver = Some(m);
                        } else {
                            let span = self.span(v.span());
                            self.invalid(
                                format!("unknown linear solver `{m}`"),
                                span,
                                "use \"auto\", \"sparse\" or \"dense\"",
                            );
                        }
                    }
                }
            }
        }
        let mut model = Vec::new();
        let mut model_spans = Vec::new();
        let mut model_table = None;
        if let Some((k, v)) = top.get("model") {
            model_table = Some(self.span(k.span()));
            if let Some(f) = self.fields(v, "[model]", MODEL_ROLES) {
                for (k, v) in f.table.iter() {
                    if let Some(name) = self.string(v) {
                        model.push((k.get_ref().to_string(), name));
                        model_spans.push(self.span(v.span()));
                    }
                }
            }
        }

        let mut cases = Vec::new();
        let mut case_sweeps: Vec<Vec<SweepParam>> = Vec::new();
        if let Some((_, v)) = top.get("case") {
            match v.get_ref() {
                DeValue::Table(t) => {
                    for (k, item) in t.iter() {
                        let span = self.span(k.span());
                        let ctx = format!("[case.{}]", k.get_ref());
                        if let Some(c) = self.case_body(
                            item,
                            k.get_ref(),
                            &ctx,
                            span,
                            &controls,
                            costs.len(),
                            &constants,
                            &mut measured,
                        ) {
                            let sweep = match item.get_ref() {
                                DeValue::Table(t) => match t.iter().find(|(k, _)| k.get_ref() == "sweep") {
                                    Some((_, v)) => {
                                        let outer = scenario.as_ref().map(|s| s.sweep.clone()).unwrap_or_default();
                                        let mut fixed =
                                            scenario.as_ref().map(|s| s.overrides.clone()).unwrap_or_default();
                                        fixed.extend(c.overrides.iter().cloned());
                                        self.sweep_table(v, &fixed, &outer).unwrap_or_default()
                                    }
                                    None => Vec::new(),
                                },
                                _ => Vec::new(),
                            };
                            case_sweeps.push(sweep);
                            cases.push(c);
                        }
                    }
                }
                _ => self.type_err("a table of cases (`[case.NAME]`)", v),
            }
        }
        if cases.is_empty() && self.diags.is_empty() {
            self.err(
                codes::MISSING_KEY,
                "the experiment has no cases",
                root_span,
                Some("add a case, e.g. `[case.baseline]` with `strategy = \"constant\"`".into()),
            );
        }
        if kpis.is_empty() && self.diags.is_empty() {
            self.err(
                codes::MISSING_KEY,
                "the experiment declares no KPIs",
                root_span,
                Some("add `[kpi]` with e.g. `energy = { expr = \"change(E)\", unit = \"kWh\" }`".into()),
            );
        }
        self.check_cases(&cases, &scenario, &controls);
        for ((_, to), span) in report.compare.iter().zip(&report.compare_spans) {
            if !cases.iter().any(|c| &c.name == to) {
                let names: Vec<&str> = cases.iter().map(|c| c.name.as_str()).collect();
                let help = suggest(to, &names).unwrap_or_else(|| format!("cases: {}", names.join(", ")));
                self.err(
                    codes::UNKNOWN_CASE,
                    format!("[report] compare: no case `{to}`"),
                    *span,
                    Some(help),
                );
            }
        }
        let calibration = match top.get("calibration") {
            Some((k, v)) => {
                let span = self.span(k.span());
                self.calibration(span, v, &cases, &scenario, &kpis)
            }
            None => None,
        };
        let scenario_sweep = scenario.as_ref().map(|s| s.sweep.clone()).unwrap_or_default();
        let sweeps: Vec<SweepParam> = scenario_sweep
            .iter()
            .chain(case_sweeps.iter().flatten())
            .cloned()
            .collect();
        if !scenario_sweep.is_empty() || case_sweeps.iter().any(|s| !s.is_empty()) {
            if let (Some(_), Some((k, _))) = (&calibration, top.get("calibration")) {
                let span = self.span(k.span());
                self.err(
                    codes::SWEEP,
                    "an experiment with `[calibration]` cannot sweep parameters",
                    span,
                    Some("fit the parameters in one experiment and sweep them in another".into()),
                );
            }
            cases = self.expand_sweeps(cases, &case_sweeps, &scenario_sweep, &report);
        }

        Some(Experiment {
            name: name?,
            system: system?,
            doc: doc_s,
            reference_file,
            reference: None,
            scenario: scenario?,
            constants,
            measured,
            measured_spans: std::mem::take(&mut self.measured_spans),
            kpis,
            costs,
            controls,
            constraints,
            report,
            cases,
            outputs,
            model,
            model_spans,
            model_table,
            override_spans: Vec::new(),
            override_units: Vec::new(),
            solver,
            sweeps,
            calibration,
        })
    }

    /// The `[kirchhoff] version` of a file of the kind `what` (experiment, reference).
    /// The included files, parsed, with their top level checked: only the shared definition
    /// tables and an optional `[kirchhoff] version`. Every entry of `[kirchhoff] include`
    /// must have been loaded by the caller.
    fn include_docs<'a>(&mut self, top: &Fields, incs: &'a [(u32, String)]) -> Vec<(u32, &'a str, DeTable<'a>)> {
        let listed: Vec<Span> = match top.get("kirchhoff").map(|(_, v)| v.get_ref()) {
            Some(DeValue::Table(k)) => match k.iter().find(|(k, _)| k.get_ref() == "include") {
                Some((_, v)) => match v.get_ref() {
                    DeValue::Array(a) => {
                        let mut spans = Vec::new();
                        for x in a.iter() {
                            match x.get_ref() {
                                DeValue::String(p) if include_path_ok(p) => spans.push(self.span(x.span())),
                                DeValue::String(_) => {
                                    let span = self.span(x.span());
                                    self.err(
                                        codes::INCLUDE,
                                        "an include must be a relative path to a definitions file",
                                        span,
                                        Some(
                                            "write it relative to the experiment file, e.g. \"definitions.toml\""
                                                .into(),
                                        ),
                                    );
                                }
                                _ => self.type_err("a path (a string)", x),
                            }
                        }
                        spans
                    }
                    _ => {
                        self.type_err("a list of paths (`include = [\"definitions.toml\"]`)", v);
                        Vec::new()
                    }
                },
                None => Vec::new(),
            },
            _ => Vec::new(),
        };
        for span in listed.iter().skip(incs.len()) {
            self.err(
                codes::INCLUDE,
                "the included file was not loaded",
                *span,
                Some("parse the experiment with the files `experiment_includes` names (`parse_experiment_with`), as `kirchhoff check` does".into()),
            );
        }
        let mut docs = Vec::new();
        for (id, text) in incs.iter().take(listed.len()) {
            let (id, text) = (*id, text.as_str());
            let parsed = self.in_file(id, text, |r| {
                let (doc, errors) = DeTable::parse_recoverable(text);
                if !errors.is_empty() {
                    r.toml_errors(errors);
                    return None;
                }
                let doc = doc.into_inner();
                for (k, v) in doc.iter() {
                    let key = k.get_ref().as_ref();
                    let span = r.span(k.span());
                    if key == "kirchhoff" {
                        let DeValue::Table(t) = v.get_ref() else {
                            r.type_err("a table for [kirchhoff]", v);
                            continue;
                        };
                        for (kk, vv) in t.iter() {
                            let span = r.span(kk.span());
                            match kk.get_ref().as_ref() {
                                "version" => {
                                    if r.number(vv) != Some(SUPPORTED_VERSION as f64) {
                                        let span = r.span(vv.span());
                                        r.err(
                                            codes::MISSING_VERSION,
                                            "unsupported definitions format version",
                                            span,
                                            Some(format!("this build reads `version = {SUPPORTED_VERSION}`")),
                                        );
                                    }
                                }
                                "include" => r.err(
                                    codes::INCLUDE,
                                    "an included file cannot include others",
                                    span,
                                    Some(
                                        "list every definitions file in the experiment's own `[kirchhoff] include`"
                                            .into(),
                                    ),
                                ),
                                other => r.err(
                                    codes::UNKNOWN_KEY,
                                    format!("unknown key `{other}` in [kirchhoff]"),
                                    span,
                                    Some("allowed keys: version".into()),
                                ),
                            }
                        }
                    } else if !INCLUDE_TABLES.contains(&key) {
                        r.err(
                            codes::INCLUDE,
                            format!("an included file holds only shared definitions, not `[{key}]`"),
                            span,
                            Some(format!(
                                "keep [{}] here and put `[{key}]` in the experiment file",
                                INCLUDE_TABLES.join("], [")
                            )),
                        );
                    }
                }
                Some(doc)
            });
            if let Some(doc) = parsed {
                docs.push((id, text, doc));
            }
        }
        docs
    }

    /// A name defined in two files (the experiment and an include, or two includes) is
    /// `experiment::E027` at the later definition, with the first one labelled.
    fn duplicate_definitions(&mut self, docs: &[(u32, &str, DeTable<'_>)], top: &Fields) {
        for table in INCLUDE_TABLES {
            let mut seen: Vec<(String, Span)> = Vec::new();
            let mut keys: Vec<(String, Span)> = Vec::new();
            for (id, _, d) in docs {
                if let Some((_, DeValue::Table(t))) = d
                    .iter()
                    .find(|(k, _)| k.get_ref() == table)
                    .map(|(k, v)| (k, v.get_ref()))
                {
                    for (k, _) in t.iter() {
                        let r = k.span();
                        keys.push((k.get_ref().to_string(), Span::new(*id, r.start as u32, r.end as u32)));
                    }
                }
            }
            if let Some((_, v)) = top.get(table) {
                if let DeValue::Table(t) = v.get_ref() {
                    for (k, _) in t.iter() {
                        keys.push((k.get_ref().to_string(), self.span(k.span())));
                    }
                }
            }
            for (name, span) in keys {
                if let Some((_, first)) = seen.iter().find(|(n, _)| *n == name) {
                    let mut d =
                        Diagnostic::error(codes::INCLUDE, format!("`{name}` is defined twice in [{table}]"), span)
                            .with_label(*first, "first defined here");
                    d.help = Some(
                        "an experiment cannot redefine an included name; rename one, or drop one of the two".into(),
                    );
                    self.diags.push(d);
                } else {
                    seen.push((name, span));
                }
            }
        }
    }

    fn version(&mut self, top: &Fields, file_start: Span, what: &str, supported: i64) {
        let Some((_, v)) = top.get("kirchhoff") else {
            self.err(
                codes::MISSING_VERSION,
                "missing `[kirchhoff]` table with the format version",
                file_start,
                Some(format!("start the file with `[kirchhoff]` and `version = {supported}`")),
            );
            return;
        };
        // Only an experiment file includes others.
        let keys: &[&str] = if what == "experiment" {
            &["version", "include"]
        } else {
            &["version"]
        };
        let Some(f) = self.fields(v, "[kirchhoff]", keys) else {
            return;
        };
        let Some((_, v)) = f.get("version") else {
            self.missing("version", "[kirchhoff]", f.span);
            return;
        };
        if let Some(n) = self.number(v) {
            if n != supported as f64 {
                let span = self.span(v.span());
                self.err(
                    codes::MISSING_VERSION,
                    format!("unsupported {what} format version {n}"),
                    span,
                    Some(format!("this build reads `version = {supported}`")),
                );
            }
        }
    }

    fn required<T>(
        &mut self,
        f: &Fields,
        key: &str,
        ctx: &str,
        read: impl FnOnce(&mut Reader, &V) -> Option<T>,
    ) -> Option<T> {
        match f.get(key) {
            Some((_, v)) => read(self, v),
            None => {
                self.missing(key, ctx, f.span);
                None
            }
        }
    }

    fn scenario(&mut self, v: Option<&V>, file_start: Span) -> Option<Scenario> {
        let Some(v) = v else {
            self.missing("scenario", "the experiment file", file_start);
            return None;
        };
        let ctx = "[scenario]";
        let f = self.fields(
            v,
            ctx,
            &["ambient_C", "cycle", "duration_s", "repeat", "overrides", "sweep"],
        )?;
        let ambient_C = self.required(&f, "ambient_C", ctx, |r, v| r.number_list(v, "ambient_C"));
        let cycle = self.required(&f, "cycle", ctx, |r, v| r.string(v));
        let duration_declared = f.get("duration_s").is_some();
        let duration_s = match f.get("duration_s") {
            Some((_, v)) => self.positive(v, "duration_s"),
            None => Some(1800.0),
        };
        let repeat = match f.get("repeat") {
            Some((_, v)) => self.count(v, "repeat"),
            None => Some(1),
        };
        let overrides = f.get("overrides").map(|(_, v)| self.overrides(v)).unwrap_or_default();
        let sweep = match f.get("sweep") {
            Some((_, v)) => self.sweep_table(v, &overrides, &[])?,
            None => Vec::new(),
        };
        Some(Scenario {
            ambient_C: ambient_C?,
            cycle: cycle?,
            duration_s: duration_s?,
            duration_declared,
            repeat: repeat?,
            overrides,
            sweep,
        })
    }

    fn outputs(&mut self, v: Option<&V>) -> Outputs {
        let mut o = Outputs {
            series: Vec::new(),
            interval: 10.0,
            series_span: None,
        };
        let Some(v) = v else { return o };
        let Some(f) = self.fields(v, "[outputs]", &["series", "interval"]) else {
            return o;
        };
        if let Some((_, v)) = f.get("series") {
            o.series_span = Some(self.span(v.span()));
            o.series = self.strings(v).unwrap_or_default();
        }
        if let Some((_, v)) = f.get("interval") {
            o.interval = self.positive(v, "interval").unwrap_or(o.interval);
        }
        o
    }

    /// Reads a `[case.NAME]` table.
    #[allow(clippy::too_many_arguments)]
    fn case_body(
        &mut self,
        v: &V,
        name: &str,
        ctx: &str,
        span: Span,
        controls: &[Control],
        n_costs: usize,
        consts: &Constants,
        measured: &mut Vec<String>,
    ) -> Option<Case> {
        const COMMON: &[&str] = &["strategy", "ambient_C", "overrides", "duration_s", "doc", "sweep"];
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err(&format!("a table for {ctx}"), v);
            return None;
        };
        let keyword = match t.iter().find(|(k, _)| k.get_ref() == "strategy") {
            Some((_, v)) => {
                let keyword = self.string(v)?;
                if !STRATEGIES.contains(&keyword.as_str()) {
                    let vspan = self.span(v.span());
                    let help = suggest(&keyword, STRATEGIES)
                        .unwrap_or_else(|| format!("strategies: {}", STRATEGIES.join(", ")));
                    self.err(
                        codes::UNKNOWN_STRATEGY,
                        format!("unknown strategy `{keyword}`"),
                        vspan,
                        Some(help),
                    );
                    return None;
                }
                keyword
            }
            None => {
                self.missing("strategy", ctx, span);
                return None;
            }
        };
        let specific: &[&str] = match keyword.as_str() {
            "constant" => &["controls"],
            "schedule" => &["stage_s", "controls"],
            "rule" => &["controls", "sample_s", "rules"],
            "dp" => &[
                "controls",
                "stage_s",
                "states",
                "margin_steps",
                "baseline",
                "profile",
                "bounds_from",
                "forward",
                "out_of_grid",
                "weights",
                "sample_s",
                "reinit",
                "on_solver_failure",
                "prune",
                "profile_iterations",
            ],
            "exhaustive" => &["of", "weights", "max_schedules"],
            _ => &[],
        };
        let mut allowed: Vec<&str> = COMMON.to_vec();
        allowed.extend_from_slice(specific);
        let f = self.fields(v, ctx, &allowed)?;
        let ambient_C = match f.get("ambient_C") {
            Some((_, v)) => Some(self.number_list(v, "ambient_C")?),
            None => None,
        };
        let overrides = f.get("overrides").map(|(_, v)| self.overrides(v)).unwrap_or_default();
        let duration_s = match f.get("duration_s") {
            Some((_, v)) => Some(self.positive(v, "duration_s")?),
            None => None,
        };
        let doc = match f.get("doc") {
            Some((_, v)) => Some(self.string(v)?),
            None => None,
        };
        let strategy = match keyword.as_str() {
            "constant" => {
                let values = match f.get("controls") {
                    Some((_, v)) => self.control_values(v, controls, false)?,
                    None => vec![],
                };
                let values = controls
                    .iter()
                    .enumerate()
                    .map(|(j, c)| values.iter().find(|(i, _)| *i == j).map_or(c.default, |(_, x)| x[0]))
                    .collect();
                Strategy::Constant { values }
            }
            "schedule" => {
                let stage_s = self.required(&f, "stage_s", ctx, |r, v| r.positive(v, "stage_s"));
                let given = self.required(&f, "controls", ctx, |r, v| r.control_values(v, controls, true))?;
                let n = given.iter().map(|(_, x)| x.len()).max().unwrap_or(0);
                if let (Some((_, v)), Some((j, x))) = (f.get("controls"), given.iter().find(|(_, x)| x.len() != n)) {
                    let s = self.span(v.span());
                    self.invalid(
                        format!(
                            "control `{}` has {} stage values, another has {n}",
                            controls[*j].name,
                            x.len()
                        ),
                        s,
                        "give every scheduled control one value per stage",
                    );
                    return None;
                }
                let values = (0..n)
                    .map(|k| {
                        controls
                            .iter()
                            .enumerate()
                            .map(|(j, c)| given.iter().find(|(i, _)| *i == j).map_or(c.default, |(_, x)| x[k]))
                            .collect()
                    })
                    .collect();
                Strategy::Schedule {
                    stage_s: stage_s?,
                    values,
                }
            }
            "rule" => Strategy::Rule(self.rule(&f, ctx, span, controls, consts, measured)?),
            "dp" => Strategy::Dp(self.dp(&f, ctx, controls, n_costs)?),
            "exhaustive" => {
                let of = match f.get("of") {
                    Some((_, v)) => self.string(v)?,
                    None => "dp".to_string(),
                };
                let weights = match f.get("weights") {
                    Some((_, v)) => match v.get_ref() {
                        DeValue::String(s) => vec![s.to_string()],
                        _ => self.strings(v)?,
                    },
                    None => Vec::new(),
                };
                let max_schedules = match f.get("max_schedules") {
                    Some((_, v)) => {
                        let x = self.number(v)?;
                        if x.fract() != 0.0 || !(1.0..=1e9).contains(&x) {
                            let span = self.span(v.span());
                            self.invalid(
                                format!("max_schedules must be an integer in 1..=1e9, got {x}"),
                                span,
                                "use e.g. 10000",
                            );
                            return None;
                        }
                        x as u64
                    }
                    None => DEFAULT_MAX_SCHEDULES,
                };
                Strategy::Exhaustive(ExhaustiveSpec {
                    of,
                    weights,
                    max_schedules,
                })
            }
            _ => return None,
        };
        Some(Case {
            name: name.to_string(),
            strategy,
            ambient_C,
            overrides,
            duration_s,
            doc,
            sweep: Vec::new(),
            swept_from: None,
            scenario_sweep: false,
            span,
        })
    }

    /// A `controls = { NAME = value | [values] }` table: `(control index, values)` per named
    /// control; each name must be declared in `[control]` and each value within its bounds.
    fn control_values(&mut self, v: &V, controls: &[Control], lists: bool) -> Option<Vec<(usize, Vec<f64>)>> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of control values (name = value)", v);
            return None;
        };
        let names: Vec<&str> = controls.iter().map(|c| c.name.as_str()).collect();
        let mut out = Vec::new();
        let mut ok = true;
        for (k, x) in t.iter() {
            let Some(j) = names.iter().position(|n| *n == k.get_ref().as_ref()) else {
                let span = self.span(k.span());
                let help = suggest(k.get_ref(), &names).unwrap_or_else(|| {
                    if names.is_empty() {
                        "declare the control first: `[control] NAME = { table = \"...\", unit = \"...\" }`".into()
                    } else {
                        format!("controls: {}", names.join(", "))
                    }
                });
                self.err(
                    codes::UNKNOWN_NAME,
                    format!("no control `{}` in [control]", k.get_ref()),
                    span,
                    Some(help),
                );
                ok = false;
                continue;
            };
            let values = if lists {
                self.number_list(x, k.get_ref())
            } else {
                self.number(x).map(|n| vec![n])
            };
            let Some(values) = values else {
                ok = false;
                continue;
            };
            let c = &controls[j];
            if let Some(bad) = values.iter().find(|u| !(c.min..=c.max).contains(*u)) {
                let span = self.span(x.span());
                self.invalid(
                    format!("control `{}` = {bad} is outside min {} .. max {}", c.name, c.min, c.max),
                    span,
                    format!(
                        "give values of `{}` between {} and {}{}",
                        c.name,
                        c.min,
                        c.max,
                        c.unit.suffix()
                    ),
                );
                ok = false;
                continue;
            }
            out.push((j, values));
        }
        ok.then_some(out)
    }

    /// The settings of a rule-based case.
    fn rule(
        &mut self,
        f: &Fields,
        ctx: &str,
        span: Span,
        controls: &[Control],
        consts: &Constants,
        measured: &mut Vec<String>,
    ) -> Option<RuleSpec> {
        let sample_s = self.required(f, "sample_s", ctx, |r, v| r.positive(v, "sample_s"));
        let given = match f.get("controls") {
            Some((_, v)) => self.control_values(v, controls, false)?,
            None => vec![],
        };
        let initial: Vec<f64> = controls
            .iter()
            .enumerate()
            .map(|(j, c)| given.iter().find(|(i, _)| *i == j).map_or(c.default, |(_, x)| x[0]))
            .collect();
        let Some((_, list)) = f.get("rules") else {
            self.missing("rules", ctx, span);
            return None;
        };
        let DeValue::Array(items) = list.get_ref() else {
            self.type_err(
                "an array of rules (`rules = [{ when = \"...\", set = { ... } }]`)",
                list,
            );
            return None;
        };
        if items.is_empty() {
            let s = self.span(list.span());
            self.invalid(
                "`rules` is empty",
                s,
                "give at least one rule, e.g. { when = \"batt.T < T_on\", set = { heat = 4 } }",
            );
            return None;
        }
        let mut rules = Vec::new();
        let mut ok = true;
        for item in items.iter() {
            let Some(rf) = self.fields(item, &format!("a rule of {ctx}"), &["when", "set"]) else {
                ok = false;
                continue;
            };
            let when = self.required(&rf, "when", "a rule", |r, v| r.condition(v, consts, measured));
            let set = self.required(&rf, "set", "a rule", |r, v| r.control_values(v, controls, false));
            let (Some(when), Some(set)) = (when, set) else {
                ok = false;
                continue;
            };
            for (j, _) in &set {
                if let ControlTarget::Param(p) = &controls[*j].target {
                    let s = self.span(rf.get("set").expect("read").1.span());
                    self.invalid(
                        format!(
                            "a rule sets control `{}`, but it sets the parameter `{p}`, which is constant over a run",
                            controls[*j].name
                        ),
                        s,
                        "bind the control to a time table (`table = \"...\"`) to switch it during a run",
                    );
                    ok = false;
                }
            }
            rules.push(Rule {
                when,
                set: set.into_iter().map(|(j, x)| (j, x[0])).collect(),
            });
        }
        (ok).then_some(RuleSpec {
            sample_s: sample_s?,
            initial,
            rules,
        })
    }

    fn dp(&mut self, f: &Fields, ctx: &str, controls: &[Control], n_costs: usize) -> Option<DpSpec> {
        let given = self.required(f, "controls", ctx, |r, v| r.control_values(v, controls, true));
        let levels = given.map(|g| {
            controls
                .iter()
                .enumerate()
                .map(|(j, c)| {
                    g.iter()
                        .find(|(i, _)| *i == j)
                        .map_or(vec![c.default], |(_, x)| x.clone())
                })
                .collect::<Vec<_>>()
        });
        let stage_s = match f.get("stage_s") {
            Some((_, v)) => self.positive(v, "stage_s"),
            None => Some(300.0),
        };
        let sample_s = match f.get("sample_s") {
            Some((_, v)) => self.positive(v, "sample_s"),
            None => Some(10.0),
        };
        let margin_steps = match f.get("margin_steps") {
            Some((_, v)) => self.number(v).and_then(|x| {
                if x.fract() == 0.0 && (0.0..=100.0).contains(&x) {
                    Some(x as u32)
                } else {
                    let span = self.span(v.span());
                    self.invalid("margin_steps must be an integer in 0..=100", span, "use 0, 1, 2, ...");
                    None
                }
            }),
            None => Some(1),
        };
        let baseline = self.required(f, "baseline", ctx, |r, v| r.string(v));
        let profile = match f.get("profile") {
            Some((_, v)) => self.string(v),
            None => baseline.clone(),
        };
        let bounds_from = match f.get("bounds_from") {
            Some((_, v)) => self.strings(v),
            None => baseline.clone().map(|b| vec![b]),
        };
        let forward = self.choice(
            f,
            "forward",
            "forward mode",
            &[
                ("reevaluate", ForwardMode::Reevaluate),
                ("nearest", ForwardMode::NearestPolicy),
            ],
        );
        let out_of_grid = self.choice(
            f,
            "out_of_grid",
            "out-of-grid rule",
            &[("infeasible", OutOfGrid::Infeasible), ("clamp", OutOfGrid::Clamp)],
        );
        let reinit = self.choice(
            f,
            "reinit",
            "re-initialisation rule",
            &[("profile", ReinitRule::Profile), ("follow", ReinitRule::Follow)],
        );
        let on_failure = self.choice(
            f,
            "on_solver_failure",
            "solver-failure rule",
            &[("abort", OnFailure::Abort), ("infeasible", OnFailure::Infeasible)],
        );
        let profile_iterations = match f.get("profile_iterations") {
            Some((_, v)) => self.number(v).and_then(|x| {
                if x.fract() == 0.0 && (0.0..=20.0).contains(&x) {
                    Some(x as u32)
                } else {
                    let span = self.span(v.span());
                    self.invalid(
                        "profile_iterations must be an integer in 0..=20",
                        span,
                        "each iteration is a whole cost matrix per weighting; 2 to 5 usually settle",
                    );
                    None
                }
            }),
            None => Some(0),
        };
        let prune = match f.get("prune") {
            Some((_, v)) => match v.get_ref() {
                DeValue::Boolean(b) => Some(*b),
                other => {
                    let span = self.span(v.span());
                    self.err(
                        codes::WRONG_TYPE,
                        format!("expected true or false for `prune`, found {}", other.type_str()),
                        span,
                        Some("`prune = true` (the default) evaluates only the cost-matrix entries reachable from the initial state, `prune = false` the full grid; both give the same results".into()),
                    );
                    None
                }
            },
            None => Some(true),
        };
        let states = self.required(f, "states", ctx, |r, v| r.grid_specs(v));
        if let (Some(b), Some(st)) = (&bounds_from, &states) {
            if b.is_empty() && st.iter().any(|g| g.lo.is_none() || g.hi.is_none()) {
                let span = f.get("bounds_from").map_or(f.span, |(_, v)| self.span(v.span()));
                self.invalid(
                    "no cases bound the grid and some states have no `lo`/`hi`",
                    span,
                    "list bound cases (e.g. [\"none\", \"full\"]) or give every state `lo` and `hi`",
                );
            }
        }
        if n_costs == 0 {
            self.err(
                codes::MISSING_KEY,
                format!("{ctx} needs cost terms, and the experiment declares none"),
                f.span,
                Some("add `[cost]` with e.g. `energy = { expr = \"change(E)\", unit = \"J\", normalise = \"baseline\" }`".into()),
            );
            return None;
        }
        let weights = self.required(f, "weights", ctx, |r, v| r.weight_sets(v, n_costs));
        Some(DpSpec {
            levels: levels?,
            stage_s: stage_s?,
            states: states?,
            margin_steps: margin_steps?,
            baseline: baseline?,
            profile: profile?,
            bounds_from: bounds_from?,
            forward: forward?,
            out_of_grid: out_of_grid?,
            weights: weights?,
            sample_s: sample_s?,
            reinit: reinit?,
            on_failure: on_failure?,
            prune: prune?,
            profile_iterations: profile_iterations?,
        })
    }

    fn grid_specs(&mut self, v: &V) -> Option<Vec<GridSpec>> {
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of grid tables", v);
            return None;
        };
        if a.is_empty() {
            let span = self.span(v.span());
            self.invalid(
                "no DP states",
                span,
                "add e.g. `{ var = \"cabin.T\", step = 1.0, unit = \"degC\" }`",
            );
            return None;
        }
        let mut out = Vec::new();
        for item in a.iter() {
            let ctx = "a DP state";
            let f = self.fields(item, ctx, &["var", "step", "unit", "lo", "hi", "follow"])?;
            let var = self.required(&f, "var", ctx, |r, v| r.string(v));
            let step = self.required(&f, "step", ctx, |r, v| r.positive(v, "step"));
            let unit = match f.get("unit") {
                Some((_, v)) => self.unit(v),
                None => Some(Unit::one()),
            };
            let lo = f.get("lo").and_then(|(_, v)| self.number(v));
            let hi = f.get("hi").and_then(|(_, v)| self.number(v));
            let follow = match f.get("follow") {
                Some((_, v)) => self.strings(v),
                None => Some(Vec::new()),
            };
            if let (Some(lo), Some(hi)) = (lo, hi) {
                if hi <= lo {
                    self.invalid(
                        format!("hi {hi} is not above lo {lo}"),
                        f.span,
                        "swap or widen the bounds",
                    );
                }
            }
            out.push(GridSpec {
                var: var?,
                unit: unit?,
                step: step?,
                lo,
                hi,
                follow: follow?,
            });
        }
        Some(out)
    }

    fn weight_sets(&mut self, v: &V, n: usize) -> Option<Vec<WeightSet>> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of weight sets (name = [w1, w2, ...])", v);
            return None;
        };
        let mut out = Vec::new();
        for (k, wv) in t.iter() {
            let span = self.span(wv.span());
            let w = self.numbers(wv)?;
            if w.len() != n {
                self.err(
                    codes::BAD_WEIGHTS,
                    format!("weight set `{}` has {} weights, expected {n}", k.get_ref(), w.len()),
                    span,
                    Some(format!("give one weight per [cost] term ({n}), in their order")),
                );
                continue;
            }
            if w.iter().any(|x| *x < 0.0) || w.iter().sum::<f64>() <= 0.0 {
                self.err(
                    codes::BAD_WEIGHTS,
                    format!("weight set `{}` must be non-negative and not all zero", k.get_ref()),
                    span,
                    Some("weights are non-negative fractions, usually summing to 1".into()),
                );
                continue;
            }
            out.push(WeightSet {
                name: k.get_ref().to_string(),
                w,
            });
        }
        if out.is_empty() && self.diags.is_empty() {
            let span = self.span(v.span());
            self.err(
                codes::BAD_WEIGHTS,
                "no weight sets",
                span,
                Some("add e.g. `\"Neutral N\" = [0.25, 0.25, 0.5]`".into()),
            );
        }
        Some(out)
    }

    /// Cross-case checks: unique names, DP references, schedule lengths, controls a DP varies.
    fn check_cases(&mut self, cases: &[Case], scenario: &Option<Scenario>, controls: &[Control]) {
        let Some(scenario) = scenario else { return };
        let t_end = scenario.t_end();
        for c in cases {
            match &c.strategy {
                Strategy::Schedule { stage_s, values } => {
                    if (values.len() as f64) * stage_s < t_end - 1e-9 {
                        self.err(
                            codes::SCHEDULE_GAP,
                            format!(
                                "schedule `{}` covers {} s of the {} s run",
                                c.name,
                                values.len() as f64 * stage_s,
                                t_end
                            ),
                            c.span,
                            Some(format!("give {} stage values", (t_end / stage_s).ceil())),
                        );
                    }
                    self.check_staged(c, controls, values.first().map(|_| ()).is_some(), |j| {
                        values.iter().any(|row| row[j] != values[0][j])
                    });
                }
                Strategy::Dp(dp) => {
                    self.check_staged(c, controls, true, |j| dp.levels[j].len() > 1);
                    let n = t_end / dp.stage_s;
                    if (n - n.round()).abs() > 1e-9 || n.round() < 1.0 {
                        self.err(
                            codes::SCHEDULE_GAP,
                            format!("stage_s {} does not divide the {} s run", dp.stage_s, t_end),
                            c.span,
                            Some("choose a stage length that divides duration_s × repeat".into()),
                        );
                    }
                    let mut refs = vec![dp.baseline.as_str(), dp.profile.as_str()];
                    refs.extend(dp.bounds_from.iter().map(|b| b.as_str()));
                    for r in refs {
                        match cases.iter().find(|o| o.name == r) {
                            None => {
                                let names: Vec<&str> = cases.iter().map(|o| o.name.as_str()).collect();
                                let help = suggest(r, &names).unwrap_or_else(|| {
                                    format!("add a case named `{r}` (e.g. `[case.{r}]` with `strategy = \"constant\"`)")
                                });
                                self.err(
                                    codes::UNKNOWN_CASE,
                                    format!("DP case `{}` refers to unknown case `{r}`", c.name),
                                    c.span,
                                    Some(help),
                                );
                            }
                            Some(o)
                                if matches!(o.strategy, Strategy::Dp(_) | Strategy::Exhaustive(_))
                                    || o.duration_s.is_some() =>
                            {
                                self.err(
                                    codes::UNKNOWN_CASE,
                                    format!(
                                        "case `{r}` cannot serve as a DP baseline, profile or bound (strategy `{}`{})",
                                        o.strategy.keyword(),
                                        if o.duration_s.is_some() { ", own duration" } else { "" }
                                    ),
                                    o.span,
                                    Some("use a constant or schedule case over the scenario's run".into()),
                                );
                            }
                            Some(_) => {}
                        }
                    }
                }
                Strategy::Exhaustive(ex) => self.check_exhaustive(c, ex, cases, t_end),
                _ => {}
            }
        }
    }

    /// A staged strategy can vary only time-table controls within a run.
    fn check_staged(&mut self, c: &Case, controls: &[Control], any: bool, varies: impl Fn(usize) -> bool) {
        if !any {
            return;
        }
        for (j, ctl) in controls.iter().enumerate() {
            if let ControlTarget::Param(p) = &ctl.target {
                if varies(j) {
                    self.err(
                        codes::INVALID_VALUE,
                        format!(
                            "case `{}` varies control `{}` between stages, but it sets the parameter `{p}`, which is constant over a run",
                            c.name, ctl.name
                        ),
                        ctl.span,
                        Some("bind the control to a time table (`table = \"...\"`) to schedule it".into()),
                    );
                }
            }
        }
    }

    /// An exhaustive case must name a DP case and some of its weightings, and its schedule
    /// count must stay within `max_schedules`.
    fn check_exhaustive(&mut self, c: &Case, ex: &ExhaustiveSpec, cases: &[Case], t_end: f64) {
        let dp = match cases.iter().find(|o| o.name == ex.of) {
            Some(Case {
                strategy: Strategy::Dp(dp),
                ..
            }) => dp,
            Some(o) => {
                self.err(
                    codes::UNKNOWN_CASE,
                    format!(
                        "exhaustive case `{}` refers to `{}`, which has strategy `{}`, not `dp`",
                        c.name,
                        ex.of,
                        o.strategy.keyword()
                    ),
                    c.span,
                    Some("set `of` to the name of a DP case".into()),
                );
                return;
            }
            None => {
                let names: Vec<&str> = cases.iter().map(|o| o.name.as_str()).collect();
                let help = suggest(&ex.of, &names).unwrap_or_else(|| "set `of` to the name of a DP case".into());
                self.err(
                    codes::UNKNOWN_CASE,
                    format!("exhaustive case `{}` refers to unknown case `{}`", c.name, ex.of),
                    c.span,
                    Some(help),
                );
                return;
            }
        };
        for w in &ex.weights {
            if !dp.weights.iter().any(|ws| &ws.name == w) {
                let names: Vec<&str> = dp.weights.iter().map(|ws| ws.name.as_str()).collect();
                let help =
                    suggest(w, &names).unwrap_or_else(|| format!("weightings of `{}`: {}", ex.of, names.join(", ")));
                self.err(
                    codes::BAD_WEIGHTS,
                    format!("DP case `{}` has no weighting `{w}`", ex.of),
                    c.span,
                    Some(help),
                );
            }
        }
        let n_controls = dp.control_set().len();
        let n = (n_controls as f64).powf(dp.n_stages(t_end) as f64);
        if n > ex.max_schedules as f64 {
            self.invalid(
                format!(
                    "`{}` would simulate {n} schedules ({} controls over {} stages), more than max_schedules = {}",
                    c.name,
                    n_controls,
                    dp.n_stages(t_end),
                    ex.max_schedules
                ),
                c.span,
                "raise `max_schedules` if the run time is acceptable",
            );
        }
    }
}

/// Every point of a sweep (the Cartesian product of its parameters' values, the last
/// parameter varying fastest), as indices into each parameter's values.
fn sweep_points(params: &[SweepParam]) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = vec![vec![]];
    for p in params {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                (0..p.values.len()).map(move |i| {
                    let mut v = prefix.clone();
                    v.push(i);
                    v
                })
            })
            .collect();
    }
    out
}

/// `[name=value unit, ...]`, the suffix of a case expanded at a sweep point.
fn point_label(point: &[usize], params: &[SweepParam]) -> String {
    let items: Vec<String> = params
        .iter()
        .zip(point)
        .map(|(p, &i)| {
            let v = p.values[i];
            if p.unit.text.is_empty() {
                format!("{}={v}", p.name)
            } else {
                format!("{}={v} {}", p.name, p.unit.text)
            }
        })
        .collect();
    format!("[{}]", items.join(", "))
}

/// Puts `case` at a sweep point: its name gains the point's label and its overrides the
/// point's values (after its own, which never name a swept parameter).
fn apply_point(case: &mut Case, point: &[usize], params: &[SweepParam], scenario: bool) {
    case.swept_from.get_or_insert_with(|| case.name.clone());
    case.name = format!("{}{}", case.name, point_label(point, params));
    for (p, &i) in params.iter().zip(point) {
        let si = p.unit.to_si(p.values[i]);
        case.overrides.push((p.name.clone(), si));
        case.sweep.push(SweepPoint {
            name: p.name.clone(),
            si,
            value: p.values[i],
        });
    }
    case.scenario_sweep |= scenario;
}
