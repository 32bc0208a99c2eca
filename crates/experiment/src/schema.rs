//! The experiment file: schema, parser (spans kept for every key and value) and validation.
//!
//! ```toml
//! [kirchhoff]
//! version = 1
//!
//! [experiment]
//! name = "paper_m7"
//! system = "../model.toml"          # relative to the experiment file
//! doc = "Table 8 at -7 °C"
//!
//! [scenario]
//! ambient_C = [-7.0]                # a list runs every case at every temperature
//! cycle = "wltc_class3b"           # or "udds", "hwfet", "us06", "path/to/cycle.csv", or "none"
//! duration_s = 1800.0               # optional: the first part of the cycle (default: all of it)
//! repeat = 1                        # the (part of the) cycle driven this many times in a row
//! overrides = { "battery.SOC_init" = 0.9 }
//!
//! [kpi]
//! capacity_kWh = 48.0               # E_cap of Eq. 9
//! distance_km = 23.25               # D_WLTP of Eqs. 8-9; omit to use the simulated distance
//! comfort_target_C = 22.0           # Eq. 14
//!
//! [strategy.none]                   # a case named after its strategy
//! [strategy.full]
//! power_kW = 10.0
//! target_C = 20.0
//!
//! [[case]]                          # or explicit cases
//! name = "ptc_6k5"
//! strategy = "ptc_only"
//! ambient_C = [-15.0, 23.0]
//! overrides = { "ptc.P_max" = 6500.0 }
//!
//! [outputs]
//! series = ["cabin.T", "battery.T"]
//! interval = 10.0
//!
//! [model]                           # roles of the system's names (see model_backend)
//! ambient = "T_amb"
//! cycle = "cycle.speed"             # the speed table the scenario's cycle fills
//! # ...
//! ```
//!
//! The facade resolves `cycle` before compiling (`kirchhoff::cycles`): the table bound
//! as `[model] cycle` gets the cycle's first `duration_s`, `repeat` times, so the
//! simulated car drives what the scenario names; without that binding only the
//! model's own (WLTC) cycle is accepted.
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

mod calibration;
mod reference;
pub use calibration::{Calibration, FreeParameter, Target};
pub use reference::{parse_reference, Reference, ReferenceKpis, ReferenceNote, ReferenceSchedule};

/// File format versions this crate reads.
pub const SUPPORTED_VERSION: i64 = 1;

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
    /// `[kpi]`.
    pub kpi: KpiSettings,
    /// Cases in file order (`[strategy.*]` tables first, then `[[case]]` entries).
    pub cases: Vec<Case>,
    /// `[outputs]`.
    pub outputs: Outputs,
    /// `[model]`: which parameters, tables and variables of the system play
    /// the roles the back end needs, as `(role, name)` pairs.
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
    /// `[solver]`: integration settings for every run of the experiment.
    pub solver: SolverSettings,
    /// `[calibration]`: parameters fitted to KPI targets before the cases run.
    // Left out when absent, so that the recorded inputs of other experiments keep their bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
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
        o
    }
}

/// Roles a `[model]` table may bind (see `model_backend`): the first
/// [`N_PARAM_ROLES`] name parameters or tables, the rest ([`VAR_ROLES`]) variables.
pub const MODEL_ROLES: &[&str] = &[
    "ambient",
    "heat_request",
    "heat_cutoff",
    "hvac_mode",
    "discharge_current",
    "cycle",
    "ocv_energy",
    "soc",
    "cabin_T_integral",
    "battery_T",
    "c_eff",
    "distance",
    "hvac_energy",
    "heat_to_battery",
    "heat_to_cabin",
    "charge",
];

/// How many of [`MODEL_ROLES`] bind parameters or tables.
pub const N_PARAM_ROLES: usize = 6;

/// The roles of [`MODEL_ROLES`] whose binding is a model variable (read from outputs).
pub const VAR_ROLES: &[&str] = MODEL_ROLES.split_at(N_PARAM_ROLES).1;

impl Experiment {
    /// The system file, resolved against the directory of the experiment file.
    pub fn system_path(&self, experiment_file: &std::path::Path) -> std::path::PathBuf {
        experiment_file
            .parent()
            .unwrap_or(std::path::Path::new(""))
            .join(&self.system)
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
}

impl Scenario {
    /// End time of a drive run: `duration_s × repeat`.
    pub fn t_end(&self) -> f64 {
        self.duration_s * self.repeat as f64
    }
}

/// Constants of the KPI formulas (paper Eqs. 8–10, 14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KpiSettings {
    /// Usable battery energy E_cap in kWh (Eq. 9).
    pub capacity_kWh: f64,
    /// Distance D of one cycle in km used by Eqs. 8–9 (multiplied by `repeat`); `None` uses the
    /// distance the back end reports.
    pub distance_km: Option<f64>,
    /// Cabin target temperature in °C (Eq. 14).
    pub comfort_target_C: f64,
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
    /// Parameter overrides of this case (applied after the scenario's).
    pub overrides: Vec<(String, f64)>,
    /// Free-text description.
    pub doc: Option<String>,
    /// Where the case is defined.
    #[serde(skip, default = "dummy_span")]
    pub span: Span,
}

fn dummy_span() -> Span {
    Span::DUMMY
}

/// What a case does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Strategy {
    /// No battery heating (the paper's "no heating" baseline).
    None,
    /// Battery heating at `power_kW` from t = 0 until the battery reaches `target_C`.
    Full {
        /// Heat request in kW.
        power_kW: f64,
        /// Cut-off temperature in °C (`None`: model default).
        target_C: Option<f64>,
    },
    /// Heat pump off, PTC heater only; no battery heating (paper Table 6).
    PtcOnly,
    /// No HVAC at all; no battery heating.
    NoHvac,
    /// Piecewise-constant battery heat request, one value per stage.
    Schedule {
        /// Stage length in s.
        stage_s: f64,
        /// Heat request of each stage in kW.
        heat_kW: Vec<f64>,
    },
    /// Dynamic programming over the battery heat request (paper Sec. 5).
    Dp(DpSpec),
    /// Constant-current discharge of the soaked battery (paper Sec. 4.1).
    Capacity {
        /// Discharge rate in 1/h.
        c_rate: f64,
    },
    /// Every control sequence of a DP case, each simulated continuously and scored with the
    /// DP's re-simulated cost: the true optimum and the DP schedule's rank.
    Exhaustive(ExhaustiveSpec),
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
            Strategy::None => "none",
            Strategy::Full { .. } => "full",
            Strategy::PtcOnly => "ptc_only",
            Strategy::NoHvac => "no_hvac",
            Strategy::Schedule { .. } => "schedule",
            Strategy::Dp(_) => "dp",
            Strategy::Capacity { .. } => "capacity",
            Strategy::Exhaustive(_) => "exhaustive",
        }
    }
}

/// One DP grid state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// Model variable (passed to [`crate::Backend::grid_x`] and [`crate::Backend::reinit`]).
    pub var: String,
    /// Grid step in K.
    pub step_K: f64,
    /// Lower bound in °C; `None`: from the bound cases, rounded down to the step.
    pub lo_C: Option<f64>,
    /// Upper bound in °C; `None`: from the bound cases, rounded up to the step.
    pub hi_C: Option<f64>,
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

/// A named weighting (paper Table 7): weights of j1 (energy), j2 (SOC drop), j3 (discomfort).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightSet {
    /// Name, e.g. `Neutral N`.
    pub name: String,
    /// `[w1, w2, w3]`.
    pub w: [f64; 3],
}

/// The DP strategy's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpSpec {
    /// Discrete controls (battery heat request) in kW.
    pub controls_kW: Vec<f64>,
    /// Stage length in s.
    pub stage_s: f64,
    /// Grid states.
    pub states: Vec<GridSpec>,
    /// Grid steps added beyond the bounds taken from the bound cases.
    pub margin_steps: u32,
    /// Case (strategy `none`) supplying the normalisation (Eq. 16).
    pub baseline: String,
    /// Drive case whose snapshots at the stage starts supply the "static parameters" of Sec. 5.1
    /// (default: `baseline`; the paper does not say which Step-1 run it used).
    pub profile: String,
    /// Cases whose state ranges bound the grid (default `["none", "full"]`).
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
}

fn default_prune() -> bool {
    true
}

impl DpSpec {
    /// Number of stages over `t_end`.
    pub fn n_stages(&self, t_end: f64) -> usize {
        (t_end / self.stage_s).round() as usize
    }
}

/// `[outputs]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outputs {
    /// Variables to record for every run.
    pub series: Vec<String>,
    /// Sampling interval in s.
    pub interval: f64,
}

/// Parses and validates an experiment file. `source` is the caller's source id, put into every
/// span. Returns all diagnostics found (errors only) if the file is not usable.
pub fn parse_experiment(source: u32, text: &str) -> Result<Experiment, Vec<Diagnostic>> {
    let mut r = Reader::new(source);
    let mut exp = r.document(text);
    if let Some(e) = &mut exp {
        e.override_spans = std::mem::take(&mut r.override_spans);
    }
    r.finish(exp, "experiment")
}

type V<'i> = Spanned<DeValue<'i>>;
type K<'i> = Spanned<Cow<'i, str>>;

struct Reader {
    source: u32,
    diags: Vec<Diagnostic>,
    /// Every override's parameter name with its place, for checking against the system.
    override_spans: Vec<(String, Span)>,
}

/// The Table 7 weight names (accepted as given; listed for suggestions only).
const STRATEGIES: &[&str] = &[
    "none",
    "full",
    "ptc_only",
    "no_hvac",
    "schedule",
    "dp",
    "capacity",
    "exhaustive",
];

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
            diags: Vec::new(),
            override_spans: Vec::new(),
        }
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

    fn overrides(&mut self, v: &V) -> Vec<(String, f64)> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of parameter values", v);
            return Vec::new();
        };
        let mut out = Vec::new();
        for (k, x) in t.iter() {
            if let Some(x) = self.number(x) {
                out.push((k.get_ref().to_string(), x));
                self.override_spans.push((k.get_ref().to_string(), self.span(k.span())));
            }
        }
        out
    }

    fn document(&mut self, text: &str) -> Option<Experiment> {
        let (doc, errors) = DeTable::parse_recoverable(text);
        if !errors.is_empty() {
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
                "kpi",
                "strategy",
                "case",
                "outputs",
                "model",
                "solver",
                "calibration",
            ],
        )?;
        let file_start = Span::new(self.source, 0, 0);

        self.version(&top, file_start, "experiment");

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
        let kpi = self.kpi(top.get("kpi").map(|(_, v)| v));
        let outputs = self.outputs(top.get("outputs").map(|(_, v)| v));
        let mut solver = SolverSettings::default();
        if let Some((_, v)) = top.get("solver") {
            if let Some(f) = self.fields(v, "[solver]", &["method", "rtol", "atol", "strict_domains"]) {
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
        if let Some((_, v)) = top.get("strategy") {
            if let Some(f) = self.fields(v, "[strategy]", STRATEGIES) {
                for (k, v) in f.table.iter() {
                    if !STRATEGIES.contains(&k.get_ref().as_ref()) {
                        continue;
                    }
                    let span = self.span(k.span());
                    let ctx = format!("[strategy.{}]", k.get_ref());
                    if let Some(c) = self.case_body(v, k.get_ref(), &ctx, false, span) {
                        cases.push(Case {
                            name: k.get_ref().to_string(),
                            ..c
                        });
                    }
                }
            }
        }
        if let Some((_, v)) = top.get("case") {
            match v.get_ref() {
                DeValue::Array(a) => {
                    for item in a.iter() {
                        let span = self.span(item.span());
                        if let Some(c) = self.case_body(item, "", "[[case]]", true, span) {
                            cases.push(c);
                        }
                    }
                }
                _ => self.type_err("an array of tables (`[[case]]`)", v),
            }
        }
        if cases.is_empty() && self.diags.is_empty() {
            self.err(
                codes::MISSING_KEY,
                "the experiment has no cases",
                root_span,
                Some("add `[strategy.none]` or a `[[case]]` entry".into()),
            );
        }
        self.check_cases(&cases, &scenario);
        let calibration = match top.get("calibration") {
            Some((k, v)) => {
                let span = self.span(k.span());
                self.calibration(span, v, &cases, &scenario)
            }
            None => None,
        };

        Some(Experiment {
            name: name?,
            system: system?,
            doc: doc_s,
            reference_file,
            reference: None,
            scenario: scenario?,
            kpi,
            cases,
            outputs,
            model,
            model_spans,
            model_table,
            override_spans: Vec::new(),
            solver,
            calibration,
        })
    }

    /// The `[kirchhoff] version` of a file of the kind `what` (experiment, reference).
    fn version(&mut self, top: &Fields, file_start: Span, what: &str) {
        let Some((_, v)) = top.get("kirchhoff") else {
            self.err(
                codes::MISSING_VERSION,
                "missing `[kirchhoff]` table with the format version",
                file_start,
                Some("start the file with `[kirchhoff]` and `version = 1`".into()),
            );
            return;
        };
        let Some(f) = self.fields(v, "[kirchhoff]", &["version"]) else {
            return;
        };
        let Some((_, v)) = f.get("version") else {
            self.missing("version", "[kirchhoff]", f.span);
            return;
        };
        if let Some(n) = self.number(v) {
            if n != SUPPORTED_VERSION as f64 {
                let span = self.span(v.span());
                self.err(
                    codes::MISSING_VERSION,
                    format!("unsupported {what} format version {n}"),
                    span,
                    Some("this build reads `version = 1`".into()),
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
        let f = self.fields(v, ctx, &["ambient_C", "cycle", "duration_s", "repeat", "overrides"])?;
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
        Some(Scenario {
            ambient_C: ambient_C?,
            cycle: cycle?,
            duration_s: duration_s?,
            duration_declared,
            repeat: repeat?,
            overrides,
        })
    }

    fn kpi(&mut self, v: Option<&V>) -> KpiSettings {
        let mut k = KpiSettings {
            capacity_kWh: 48.0,
            distance_km: Some(23.25),
            comfort_target_C: 22.0,
        };
        let Some(v) = v else { return k };
        let Some(f) = self.fields(v, "[kpi]", &["capacity_kWh", "distance_km", "comfort_target_C"]) else {
            return k;
        };
        if let Some((_, v)) = f.get("capacity_kWh") {
            k.capacity_kWh = self.positive(v, "capacity_kWh").unwrap_or(k.capacity_kWh);
        }
        if let Some((_, v)) = f.get("distance_km") {
            match v.get_ref() {
                DeValue::String(s) if s == "simulated" => k.distance_km = None,
                _ => k.distance_km = self.positive(v, "distance_km").or(k.distance_km),
            }
        }
        if let Some((_, v)) = f.get("comfort_target_C") {
            k.comfort_target_C = self.number(v).unwrap_or(k.comfort_target_C);
        }
        k
    }

    fn outputs(&mut self, v: Option<&V>) -> Outputs {
        let mut o = Outputs {
            series: Vec::new(),
            interval: 10.0,
        };
        let Some(v) = v else { return o };
        let Some(f) = self.fields(v, "[outputs]", &["series", "interval"]) else {
            return o;
        };
        if let Some((_, v)) = f.get("series") {
            o.series = self.strings(v).unwrap_or_default();
        }
        if let Some((_, v)) = f.get("interval") {
            o.interval = self.positive(v, "interval").unwrap_or(o.interval);
        }
        o
    }

    /// Reads a case table. In `[[case]]` form the table carries `name` and `strategy`; in
    /// `[strategy.X]` form the strategy is the key.
    fn case_body(&mut self, v: &V, keyword: &str, ctx: &str, explicit: bool, span: Span) -> Option<Case> {
        const COMMON: &[&str] = &["ambient_C", "overrides", "doc"];
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err(&format!("a table for {ctx}"), v);
            return None;
        };
        let (mut name, mut keyword) = (String::new(), keyword.to_string());
        if explicit {
            let find = |n: &str| t.iter().find(|(k, _)| k.get_ref() == n);
            match find("name") {
                Some((_, v)) => name = self.string(v)?,
                None => {
                    self.missing("name", ctx, span);
                    return None;
                }
            }
            match find("strategy") {
                Some((_, v)) => {
                    keyword = self.string(v)?;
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
                }
                None => {
                    self.missing("strategy", ctx, span);
                    return None;
                }
            }
        }
        let specific: &[&str] = match keyword.as_str() {
            "full" => &["power_kW", "target_C"],
            "schedule" => &["stage_s", "heat_kW"],
            "dp" => &[
                "controls_kW",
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
            ],
            "capacity" => &["c_rate"],
            "exhaustive" => &["of", "weights", "max_schedules"],
            _ => &[],
        };
        let mut allowed: Vec<&str> = COMMON.to_vec();
        allowed.extend_from_slice(specific);
        if explicit {
            allowed.extend_from_slice(&["name", "strategy"]);
        }
        let f = self.fields(v, ctx, &allowed)?;
        let ambient_C = match f.get("ambient_C") {
            Some((_, v)) => Some(self.number_list(v, "ambient_C")?),
            None => None,
        };
        let overrides = f.get("overrides").map(|(_, v)| self.overrides(v)).unwrap_or_default();
        let doc = match f.get("doc") {
            Some((_, v)) => Some(self.string(v)?),
            None => None,
        };
        let strategy = match keyword.as_str() {
            "none" => Strategy::None,
            "ptc_only" => Strategy::PtcOnly,
            "no_hvac" => Strategy::NoHvac,
            "full" => {
                let power_kW = match f.get("power_kW") {
                    Some((_, v)) => self.positive(v, "power_kW")?,
                    None => 10.0,
                };
                let target_C = match f.get("target_C") {
                    Some((_, v)) => Some(self.number(v)?),
                    None => None,
                };
                Strategy::Full { power_kW, target_C }
            }
            "schedule" => {
                let stage_s = self.required(&f, "stage_s", ctx, |r, v| r.positive(v, "stage_s"));
                let heat_kW = self.required(&f, "heat_kW", ctx, |r, v| r.number_list(v, "heat_kW"));
                let heat_kW = heat_kW?;
                if let (Some(i), Some((_, v))) = (heat_kW.iter().position(|x| *x < 0.0), f.get("heat_kW")) {
                    let span = self.span(v.span());
                    self.invalid(
                        format!("heat request {} of stage {i} is negative", heat_kW[i]),
                        span,
                        "battery heat requests are ≥ 0 kW",
                    );
                    return None;
                }
                Strategy::Schedule {
                    stage_s: stage_s?,
                    heat_kW,
                }
            }
            "capacity" => {
                let c_rate = match f.get("c_rate") {
                    Some((_, v)) => self.positive(v, "c_rate")?,
                    None => 0.1,
                };
                Strategy::Capacity { c_rate }
            }
            "dp" => Strategy::Dp(self.dp(&f, ctx)?),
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
            name,
            strategy,
            ambient_C,
            overrides,
            doc,
            span,
        })
    }

    fn dp(&mut self, f: &Fields, ctx: &str) -> Option<DpSpec> {
        let controls_kW = self.required(f, "controls_kW", ctx, |r, v| r.number_list(v, "controls_kW"));
        if let (Some(c), Some((_, v))) = (&controls_kW, f.get("controls_kW")) {
            if c.iter().any(|x| *x < 0.0) {
                let span = self.span(v.span());
                self.invalid("controls must be ≥ 0 kW", span, "battery heat requests are ≥ 0 kW");
            }
        }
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
        let baseline = match f.get("baseline") {
            Some((_, v)) => self.string(v),
            None => Some("none".to_string()),
        };
        let profile = match f.get("profile") {
            Some((_, v)) => self.string(v),
            None => baseline.clone(),
        };
        let bounds_from = match f.get("bounds_from") {
            Some((_, v)) => self.strings(v),
            None => Some(vec!["none".to_string(), "full".to_string()]),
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
            if b.is_empty() && st.iter().any(|g| g.lo_C.is_none() || g.hi_C.is_none()) {
                let span = f.get("bounds_from").map_or(f.span, |(_, v)| self.span(v.span()));
                self.invalid(
                    "no cases bound the grid and some states have no `lo_C`/`hi_C`",
                    span,
                    "list bound cases (e.g. [\"none\", \"full\"]) or give every state `lo_C` and `hi_C`",
                );
            }
        }
        let weights = self.required(f, "weights", ctx, |r, v| r.weight_sets(v));
        Some(DpSpec {
            controls_kW: controls_kW?,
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
        })
    }

    fn grid_specs(&mut self, v: &V) -> Option<Vec<GridSpec>> {
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of grid tables", v);
            return None;
        };
        if a.is_empty() {
            let span = self.span(v.span());
            self.invalid("no DP states", span, "add e.g. `{ var = \"cabin.T\", step_K = 1.0 }`");
            return None;
        }
        let mut out = Vec::new();
        for item in a.iter() {
            let ctx = "a DP state";
            let f = self.fields(item, ctx, &["var", "step_K", "lo_C", "hi_C", "follow"])?;
            let var = self.required(&f, "var", ctx, |r, v| r.string(v));
            let step_K = self.required(&f, "step_K", ctx, |r, v| r.positive(v, "step_K"));
            let lo_C = f.get("lo_C").and_then(|(_, v)| self.number(v));
            let hi_C = f.get("hi_C").and_then(|(_, v)| self.number(v));
            let follow = match f.get("follow") {
                Some((_, v)) => self.strings(v),
                None => Some(Vec::new()),
            };
            if let (Some(lo), Some(hi)) = (lo_C, hi_C) {
                if hi <= lo {
                    self.invalid(
                        format!("hi_C {hi} is not above lo_C {lo}"),
                        f.span,
                        "swap or widen the bounds",
                    );
                }
            }
            out.push(GridSpec {
                var: var?,
                step_K: step_K?,
                lo_C,
                hi_C,
                follow: follow?,
            });
        }
        Some(out)
    }

    fn weight_sets(&mut self, v: &V) -> Option<Vec<WeightSet>> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of weight sets (name = [w1, w2, w3])", v);
            return None;
        };
        let mut out = Vec::new();
        for (k, wv) in t.iter() {
            let span = self.span(wv.span());
            let w = self.numbers(wv)?;
            if w.len() != 3 {
                self.err(
                    codes::BAD_WEIGHTS,
                    format!("weight set `{}` has {} weights, expected 3", k.get_ref(), w.len()),
                    span,
                    Some("give [w1 energy, w2 SOC drop, w3 discomfort]".into()),
                );
                continue;
            }
            if w.iter().any(|x| *x < 0.0) || w.iter().sum::<f64>() <= 0.0 {
                self.err(
                    codes::BAD_WEIGHTS,
                    format!("weight set `{}` must be non-negative and not all zero", k.get_ref()),
                    span,
                    Some("Table 7 weights are fractions summing to 1".into()),
                );
                continue;
            }
            out.push(WeightSet {
                name: k.get_ref().to_string(),
                w: [w[0], w[1], w[2]],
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

    /// Cross-case checks: unique names, DP references, schedule lengths.
    fn check_cases(&mut self, cases: &[Case], scenario: &Option<Scenario>) {
        for (i, c) in cases.iter().enumerate() {
            if let Some(first) = cases[..i].iter().find(|o| o.name == c.name) {
                let d = Diagnostic::error(
                    codes::DUPLICATE_CASE,
                    format!("duplicate case name `{}`", c.name),
                    c.span,
                )
                .with_label(first.span, "first defined here")
                .with_help("give every case a unique name");
                self.diags.push(d);
            }
        }
        let Some(scenario) = scenario else { return };
        let t_end = scenario.t_end();
        for c in cases {
            match &c.strategy {
                Strategy::Schedule { stage_s, heat_kW } if heat_kW.len() as f64 * stage_s < t_end - 1e-9 => {
                    self.err(
                        codes::SCHEDULE_GAP,
                        format!(
                            "schedule `{}` covers {} s of the {} s run",
                            c.name,
                            heat_kW.len() as f64 * stage_s,
                            t_end
                        ),
                        c.span,
                        Some(format!("give {} stage values", (t_end / stage_s).ceil())),
                    );
                }
                Strategy::Dp(dp) => {
                    let n = t_end / dp.stage_s;
                    if (n - n.round()).abs() > 1e-9 || n.round() < 1.0 {
                        self.err(
                            codes::SCHEDULE_GAP,
                            format!("stage_s {} does not divide the {} s run", dp.stage_s, t_end),
                            c.span,
                            Some("choose a stage length that divides duration_s × repeat".into()),
                        );
                    }
                    let mut refs = vec![(dp.baseline.as_str(), "none"), (dp.profile.as_str(), "")];
                    refs.extend(dp.bounds_from.iter().map(|b| (b.as_str(), "")));
                    for (r, want) in refs {
                        match cases.iter().find(|o| o.name == r) {
                            None => {
                                let names: Vec<&str> = cases.iter().map(|o| o.name.as_str()).collect();
                                let help = suggest(r, &names)
                                    .unwrap_or_else(|| format!("add a case named `{r}` (e.g. `[strategy.{r}]`)"));
                                self.err(
                                    codes::UNKNOWN_CASE,
                                    format!("DP case `{}` refers to unknown case `{r}`", c.name),
                                    c.span,
                                    Some(help),
                                );
                            }
                            Some(o) if !want.is_empty() && o.strategy.keyword() != want => {
                                self.err(
                                    codes::UNKNOWN_CASE,
                                    format!(
                                        "DP baseline `{r}` must have strategy `{want}`, it has `{}`",
                                        o.strategy.keyword()
                                    ),
                                    o.span,
                                    Some("the normalisation of Eq. 16 uses the no-heating run".into()),
                                );
                            }
                            Some(o)
                                if matches!(
                                    o.strategy,
                                    Strategy::Dp(_) | Strategy::Capacity { .. } | Strategy::Exhaustive(_)
                                ) =>
                            {
                                self.err(
                                    codes::UNKNOWN_CASE,
                                    format!(
                                        "case `{r}` cannot serve as a DP baseline, profile or bound (strategy `{}`)",
                                        o.strategy.keyword()
                                    ),
                                    o.span,
                                    Some("use drive cases such as `none` and `full`".into()),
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
        let n = (dp.controls_kW.len() as f64).powf(dp.n_stages(t_end) as f64);
        if n > ex.max_schedules as f64 {
            self.invalid(
                format!(
                    "`{}` would simulate {n} schedules ({} controls over {} stages), more than max_schedules = {}",
                    c.name,
                    dp.controls_kW.len(),
                    dp.n_stages(t_end),
                    ex.max_schedules
                ),
                c.span,
                "raise `max_schedules` if the run time is acceptable",
            );
        }
    }
}
