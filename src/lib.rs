//! Kirchhoff: equation-based, acausal modelling in Rust.
//!
//! This crate is the facade over the pipeline stages: a [`Session`] loads
//! TOML systems (from files or strings) and compiles them to a [`Model`];
//! a model is simulated with [`Model::simulate`] or, for many short runs
//! restarted from saved states, through a [`Model::simulator`].
//!
//! ```
//! use kirchhoff::{Session, SimSpec};
//! let text = r#"
//! [kirchhoff]
//! version = 1
//! [system]
//! name = "decay"
//! parameters.k = { default = 0.5, unit = "1/s" }
//! variables.x = { start = 1.0, fixed = true }
//! equations = ['der(x) = -k * x']
//! "#;
//! let mut session = Session::new();
//! let model = session.compile_str("decay.toml", text)?;
//! let mut p = model.params();
//! p.set("k", 2.0)?;
//! let out = model.simulate(&p, &SimSpec { t_end: 1.0, interval: Some(0.5), ..SimSpec::default() })?;
//! let x = out.final_value("x")?;
//! assert!((x - (-2.0f64).exp()).abs() < 1e-4);
//! # Ok::<(), kirchhoff::Error>(())
//! ```

pub use kirchhoff_analysis as analysis;
pub use kirchhoff_codegen as codegen;
pub use kirchhoff_dae as dae;
pub use kirchhoff_dp as dp;
pub use kirchhoff_experiment as experiment;
pub use kirchhoff_media as media;
pub use kirchhoff_model as model;
pub use kirchhoff_sim as sim;
pub use kirchhoff_syntax as syntax;

pub use kirchhoff_codegen::{CompiledModel, ParamError, ParamSet};
pub use kirchhoff_dae::{Diagnostic, FlatDae, FunctionRegistry};
pub use kirchhoff_sim::{Method, SimError, StartState, Stats};

pub mod codes;
mod io;
pub use io::atomic_write;
mod settings;
pub use settings::{VarInfo, VarKindInfo};
pub mod reference;
pub use reference::{library_reference, library_reference_files};

use kirchhoff_analysis::CausalModel;
use kirchhoff_sim::{OutputSpec, OutputTimes, SimOptions, Simulator};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Everything that can go wrong in the facade. Every variant carries a
/// stable code ([`Error::codes`]) and shows it first in its message.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The model has errors; `rendered` shows them with file, line and column.
    #[error("{rendered}")]
    Diagnostics {
        diagnostics: Vec<Diagnostic>,
        rendered: String,
    },
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("{}: {}", param_code(.0), .0)]
    Param(#[from] ParamError),
    /// A name asked for in outputs that the model does not have.
    #[error("{}: no variable named `{name}` in the {place}{}", codes::UNKNOWN_VARIABLE, help_line(.help))]
    UnknownVariable {
        name: String,
        /// `model` or `outputs`.
        place: &'static str,
        help: Option<String>,
    },
    /// An experiment failed while running (its code is `experiment::E1nn`).
    #[error(transparent)]
    Experiment(#[from] kirchhoff_experiment::ExperimentError),
    /// A bad name, value or file from the caller (see [`codes`]).
    #[error("{code}: {message}{}", help_line(.help))]
    Input {
        code: &'static str,
        message: String,
        help: Option<String>,
    },
    /// A file could not be read or written.
    #[error("{}: {}", codes::IO, .0)]
    Io(String),
}

fn help_line(help: &Option<String>) -> String {
    match help {
        Some(h) => format!("\n  help: {h}"),
        None => String::new(),
    }
}

fn param_code(e: &ParamError) -> &'static str {
    match e {
        ParamError::UnknownParameter(_) => codes::UNKNOWN_PARAMETER,
        ParamError::UnknownTable(_) => codes::UNKNOWN_TABLE,
        ParamError::TableShape { .. } | ParamError::TableBreakpoints(_) => codes::BAD_TABLE_DATA,
    }
}

impl Error {
    /// A caller error with a code from [`codes`] and an optional help line.
    pub fn input(code: &'static str, message: impl Into<String>, help: Option<String>) -> Self {
        Error::Input {
            code,
            message: message.into(),
            help,
        }
    }

    /// Stable codes of the error (several for a model with several diagnostics), for tests and tools.
    pub fn codes(&self) -> Vec<&str> {
        match self {
            Error::Diagnostics { diagnostics, .. } => diagnostics.iter().map(|d| d.code.as_str()).collect(),
            Error::Sim(e) => vec![e.code()],
            Error::Param(e) => vec![param_code(e)],
            Error::UnknownVariable { .. } => vec![codes::UNKNOWN_VARIABLE],
            Error::Experiment(e) => vec![e.code()],
            Error::Input { code, .. } => vec![code],
            Error::Io(_) => vec![codes::IO],
        }
    }
}

/// Timings of the compilation phases, for `kirchhoff check -v`.
#[derive(Clone, Copy, Debug, Default)]
pub struct PhaseTimes {
    pub frontend: Duration,
    pub analysis: Duration,
    pub codegen: Duration,
}

/// A front end with the standard function registry (media properties) and
/// the sources it has read, which diagnostics are rendered against.
pub struct Session {
    frontend: kirchhoff_model::Frontend,
    registry: FunctionRegistry,
    color: bool,
    last_times: PhaseTimes,
}

impl Default for Session {
    fn default() -> Self {
        Self::new()
    }
}

impl Session {
    /// A session whose equations may call every function of `kirchhoff-media`.
    pub fn new() -> Self {
        Self::with_registry(kirchhoff_media::registry())
    }

    /// A session with a custom set of external functions.
    pub fn with_registry(registry: FunctionRegistry) -> Self {
        Session {
            frontend: kirchhoff_model::Frontend::new(registry.clone()),
            registry,
            color: false,
            last_times: PhaseTimes::default(),
        }
    }

    /// Render diagnostics with ANSI colours (the CLI sets this for terminals).
    pub fn set_color(&mut self, color: bool) {
        self.color = color;
    }

    pub fn registry(&self) -> &FunctionRegistry {
        &self.registry
    }

    /// Phase timings of the last compilation.
    pub fn last_times(&self) -> PhaseTimes {
        self.last_times
    }

    /// Renders diagnostics against the sources this session has read.
    pub fn render(&self, diags: &[Diagnostic]) -> String {
        kirchhoff_syntax::render(diags, self.frontend.sources(), self.color)
    }

    /// Warnings of the last load, rendered (empty if none).
    pub fn warnings(&self) -> &[Diagnostic] {
        self.frontend.warnings()
    }

    /// `path:line:column` of a span in the sources this session has read
    /// (empty for generated items).
    pub fn locate(&self, span: kirchhoff_dae::Span) -> String {
        if span.is_dummy() || span.source as usize >= self.frontend.sources().len() {
            return String::new();
        }
        let (line, col) = self.frontend.sources().line_col(span);
        format!("{}:{line}:{col}", self.frontend.sources().path(span.source).display())
    }

    fn diag_error(&self, diagnostics: Vec<Diagnostic>) -> Error {
        let rendered = self.render(&diagnostics);
        Error::Diagnostics { diagnostics, rendered }
    }

    /// Loads and flattens a system file.
    pub fn flatten_file(&mut self, path: impl AsRef<Path>) -> Result<FlatDae, Error> {
        let t = Instant::now();
        let r = self.frontend.load_file(path.as_ref());
        self.last_times = PhaseTimes {
            frontend: t.elapsed(),
            ..PhaseTimes::default()
        };
        r.map_err(|d| self.diag_error(d))
    }

    /// Loads and flattens a system given as text; `uses` paths are resolved
    /// relative to `virtual_path`'s directory.
    pub fn flatten_str(&mut self, virtual_path: impl AsRef<Path>, text: &str) -> Result<FlatDae, Error> {
        let t = Instant::now();
        let r = self.frontend.load_str(virtual_path.as_ref(), text);
        self.last_times = PhaseTimes {
            frontend: t.elapsed(),
            ..PhaseTimes::default()
        };
        r.map_err(|d| self.diag_error(d))
    }

    /// The flattened model as text (the `--emit flat` dump).
    pub fn flatten_text(&mut self, path: impl AsRef<Path>) -> Result<String, Error> {
        Ok(self.flatten_file(path)?.to_string())
    }

    /// Structural analysis of a flat model.
    pub fn analyse(&mut self, dae: &FlatDae) -> Result<CausalModel, Error> {
        let t = Instant::now();
        let r = kirchhoff_analysis::analyse(dae);
        self.last_times.analysis = t.elapsed();
        r.map_err(|d| self.diag_error(d))
    }

    /// Analyses and compiles a flat model.
    pub fn compile_dae(&mut self, dae: FlatDae) -> Result<Model, Error> {
        let causal = self.analyse(&dae)?;
        let t = Instant::now();
        let r = kirchhoff_codegen::compile(&dae, &causal, &self.registry);
        self.last_times.codegen = t.elapsed();
        let compiled = r.map_err(|d| self.diag_error(d))?;
        let structural_at = dae.structural.iter().map(|p| self.locate(p.span)).collect();
        Ok(Model {
            dae: Arc::new(dae),
            causal: Arc::new(causal),
            compiled: Arc::new(compiled),
            structural_at: Arc::new(structural_at),
        })
    }

    /// Loads, flattens, analyses and compiles a system file.
    pub fn compile_file(&mut self, path: impl AsRef<Path>) -> Result<Model, Error> {
        let dae = self.flatten_file(path)?;
        let front = self.last_times.frontend;
        let m = self.compile_dae(dae)?;
        self.last_times.frontend = front;
        Ok(m)
    }

    /// Like [`Session::compile_file`] for a system given as text.
    pub fn compile_str(&mut self, virtual_path: impl AsRef<Path>, text: &str) -> Result<Model, Error> {
        let dae = self.flatten_str(virtual_path, text)?;
        let front = self.last_times.frontend;
        let m = self.compile_dae(dae)?;
        self.last_times.frontend = front;
        Ok(m)
    }
}

/// A compiled model with its flat DAE and causal structure. Cheap to clone.
#[derive(Clone)]
pub struct Model {
    dae: Arc<FlatDae>,
    causal: Arc<CausalModel>,
    compiled: Arc<CompiledModel>,
    /// Where each of `dae.structural` is declared (`path:line:column`).
    structural_at: Arc<Vec<String>>,
}

/// What to simulate: the interval, output sampling, tolerances and method.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSpec {
    pub t0: f64,
    pub t_end: f64,
    /// Output sampling interval; `None` records every accepted step.
    pub interval: Option<f64>,
    pub rtol: f64,
    /// Absolute tolerance per variable is `atol_scale * nominal`.
    pub atol_scale: f64,
    /// Variables to record (flat names); `None` records all.
    pub vars: Option<Vec<String>>,
    pub method: Method,
}

impl Default for SimSpec {
    fn default() -> Self {
        SimSpec {
            t0: 0.0,
            t_end: 1.0,
            interval: None,
            rtol: 1e-6,
            atol_scale: 1e-6,
            vars: None,
            method: Method::Bdf,
        }
    }
}

impl SimSpec {
    fn options(&self) -> SimOptions {
        SimOptions {
            method: self.method,
            rtol: self.rtol,
            atol_scale: self.atol_scale,
            ..SimOptions::default()
        }
    }
}

impl Model {
    pub fn dae(&self) -> &FlatDae {
        &self.dae
    }

    pub fn causal(&self) -> &CausalModel {
        &self.causal
    }

    pub fn compiled(&self) -> &CompiledModel {
        &self.compiled
    }

    /// The default parameter set (table data included).
    pub fn params(&self) -> ParamSet {
        self.compiled.params()
    }

    /// Output indices of the named variables.
    pub fn output_indices(&self, names: &[String]) -> Result<Vec<usize>, Error> {
        use kirchhoff_codegen::System;
        let all = self.compiled.output_names();
        names
            .iter()
            .map(|n| {
                all.iter().position(|o| o == n).ok_or_else(|| Error::UnknownVariable {
                    name: n.clone(),
                    place: "model",
                    help: kirchhoff_syntax::doc::suggest(n, all.iter().map(|s| s.as_str())),
                })
            })
            .collect()
    }

    /// The unit text of a flat variable (empty if dimensionless or unknown).
    pub fn unit_of(&self, name: &str) -> &str {
        self.dae
            .var_by_name(name)
            .map(|v| self.dae.var(v).unit.text.as_str())
            .unwrap_or("")
    }

    fn output_spec(&self, spec: &SimSpec) -> Result<OutputSpec, Error> {
        let vars = match &spec.vars {
            Some(v) => Some(self.output_indices(v)?),
            None => None,
        };
        let times = match spec.interval {
            Some(dt) => OutputTimes::Interval(dt),
            None => OutputTimes::Steps,
        };
        Ok(OutputSpec {
            times,
            vars,
            snapshots: Vec::new(),
        })
    }

    /// One simulation from the model's start values at `spec.t0`.
    pub fn simulate(&self, p: &ParamSet, spec: &SimSpec) -> Result<SimOutput, Error> {
        let out = self.output_spec(spec)?;
        let r = kirchhoff_sim::simulate(
            &*self.compiled,
            p.as_slice(),
            spec.t0,
            spec.t_end,
            &spec.options(),
            &out,
        )?;
        Ok(SimOutput::from_result(r))
    }

    /// A reusable simulator for many runs on one thread (re-initialised from
    /// saved states); create one per worker thread.
    pub fn simulator(&self, p: &ParamSet, spec: &SimSpec) -> Result<Simulator<'_, CompiledModel>, Error> {
        let mut s = Simulator::new(&*self.compiled, &spec.options())?;
        s.set_params(p.as_slice());
        Ok(s)
    }

    /// Saves the compiled model as JSON (atomically).
    pub fn save_compiled(&self, path: &Path) -> Result<(), Error> {
        let json = serde_json::to_vec(&*self.compiled).map_err(|e| Error::Io(e.to_string()))?;
        atomic_write(path, &json).map_err(|e| Error::Io(format!("cannot write `{}`: {e}", path.display())))
    }
}

/// Sampled results of a run, by column.
#[derive(Clone, Debug)]
pub struct SimOutput {
    time: Vec<f64>,
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    pub final_state: StartState,
    pub stats: Stats,
}

impl SimOutput {
    fn from_result(r: kirchhoff_sim::SimResult) -> Self {
        let mut columns = vec![Vec::with_capacity(r.t.len()); r.names.len()];
        for row in &r.values {
            for (c, v) in columns.iter_mut().zip(row) {
                c.push(*v);
            }
        }
        SimOutput {
            time: r.t,
            names: r.names,
            columns,
            final_state: r.final_state,
            stats: r.stats,
        }
    }

    pub fn time(&self) -> &[f64] {
        &self.time
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The recorded values of `name`.
    pub fn series(&self, name: &str) -> Result<&[f64], Error> {
        match self.names.iter().position(|n| n == name) {
            Some(j) => Ok(&self.columns[j]),
            None => Err(Error::UnknownVariable {
                name: name.to_string(),
                place: "outputs",
                help: kirchhoff_syntax::doc::suggest(name, self.names.iter().map(|s| s.as_str())),
            }),
        }
    }

    /// The last recorded value of `name`.
    pub fn final_value(&self, name: &str) -> Result<f64, Error> {
        let s = self.series(name)?;
        s.last()
            .copied()
            .ok_or_else(|| Error::input(codes::NO_OUTPUT, format!("the run recorded no value of `{name}`"), None))
    }

    /// The results as CSV: a header of names (with units from `model`), one row per time.
    pub fn to_csv(&self, model: &Model) -> String {
        let mut s = String::from("time [s]");
        for n in &self.names {
            let u = model.unit_of(n);
            if u.is_empty() {
                s.push_str(&format!(",{n}"));
            } else {
                s.push_str(&format!(",{n} [{u}]"));
            }
        }
        s.push('\n');
        for (i, t) in self.time.iter().enumerate() {
            s.push_str(&format!("{t}"));
            for c in &self.columns {
                s.push_str(&format!(",{}", c[i]));
            }
            s.push('\n');
        }
        s
    }
}
