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
pub use kirchhoff_sim::{LinearSolverChoice, Method, SimError, StartState, Stats};

pub mod codes;
pub mod cycles;
pub mod fmu;
#[doc(hidden)]
pub mod fuzz;
mod io;
pub use io::atomic_write;
pub mod plotcsv;
pub mod regression;
pub mod saved;
#[cfg(feature = "testing")]
pub mod testing;
pub use saved::{CompiledFormat, LoadError, SavedInfo};
mod settings;
pub use settings::{VarInfo, VarKindInfo};
pub mod reference;
pub use reference::{library_reference, library_reference_files};

use kirchhoff_analysis::CausalModel;
use kirchhoff_sim::{OutputSpec, OutputTimes, SimOptions, Simulator};
use std::path::{Path, PathBuf};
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
    /// A saved compiled model could not be read (`compiled::E00n`).
    #[error(transparent)]
    Saved(#[from] LoadError),
}

fn help_line(help: &Option<String>) -> String {
    match help {
        Some(h) => format!("\n  help: {h}"),
        None => String::new(),
    }
}

/// A parameter-set error keeps the code its crate defines (`param::Ennn`, kirchhoff-codegen);
/// the CLI reports its own `cli::` codes before such an error can arise.
fn param_code(e: &ParamError) -> &'static str {
    e.code()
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
            Error::Saved(e) => vec![e.code],
            Error::Param(e) => vec![param_code(e)],
            Error::UnknownVariable { .. } => vec![codes::UNKNOWN_VARIABLE],
            Error::Experiment(e) => vec![e.code()],
            Error::Input { code, .. } => vec![code],
            Error::Io(text) => code_prefix(text)
                .into_iter()
                .chain(std::iter::once(codes::IO))
                .take(1)
                .collect(),
        }
    }
}

/// Reads the reference-values file an experiment names (`rel`, written at `span` of the
/// experiment file). A file that cannot be read points at the key that names it; a file with
/// errors renders them against its own lines.
fn load_reference(
    experiment: &Path,
    rel: &str,
    span: kirchhoff_dae::Span,
    sources: &mut kirchhoff_syntax::SourceMap,
    color: bool,
) -> Result<kirchhoff_experiment::Reference, Error> {
    let path = experiment.parent().unwrap_or(Path::new(".")).join(rel);
    let fail = |sources: &kirchhoff_syntax::SourceMap, diagnostics: Vec<kirchhoff_dae::Diagnostic>| {
        let rendered = kirchhoff_syntax::render(&diagnostics, sources, color);
        Error::Diagnostics { diagnostics, rendered }
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => {
            let mut d = kirchhoff_dae::Diagnostic::error(
                kirchhoff_experiment::codes::REFERENCE_FILE,
                format!("cannot read the reference file `{}`: {e}", path.display()),
                span,
            );
            d.help = Some("write the path relative to the experiment file".into());
            return Err(fail(sources, vec![d]));
        }
    };
    let id = sources.add(path, text.clone());
    kirchhoff_experiment::parse_reference(id, &text).map_err(|d| fail(sources, d))
}

/// Reads the files an experiment's `[kirchhoff] include` names (relative to the experiment
/// file) into `sources`: (source id, file name, text) each. An unreadable one is
/// `experiment::E027` at its entry.
pub fn load_includes(
    experiment: &Path,
    id: u32,
    text: &str,
    sources: &mut kirchhoff_syntax::SourceMap,
    color: bool,
) -> Result<Vec<(u32, String, String)>, Error> {
    let mut out = Vec::new();
    for (rel, span) in kirchhoff_experiment::experiment_includes(id, text) {
        let path = experiment.parent().unwrap_or(Path::new(".")).join(&rel);
        match std::fs::read_to_string(&path) {
            Ok(t) => {
                // Recorded under its file name, so an output never holds a path that climbs.
                let name = path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or(rel);
                out.push((sources.add(path, t.clone()), name, t))
            }
            Err(e) => {
                let mut d = kirchhoff_dae::Diagnostic::error(
                    kirchhoff_experiment::codes::INCLUDE,
                    format!("cannot read the included file `{}`: {e}", path.display()),
                    span,
                );
                // A misspelt file name gets the closest file of that folder.
                let names: Vec<String> = path
                    .parent()
                    .and_then(|dir| std::fs::read_dir(dir).ok())
                    .map(|entries| {
                        entries
                            .flatten()
                            .map(|e| e.file_name().to_string_lossy().into_owned())
                            .filter(|n| n.ends_with(".toml"))
                            .collect()
                    })
                    .unwrap_or_default();
                let file = path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                d.help = Some(
                    kirchhoff_syntax::doc::suggest(&file, names.iter().map(String::as_str))
                        .unwrap_or_else(|| "write the path relative to the experiment file".into()),
                );
                let diagnostics = vec![d];
                let rendered = kirchhoff_syntax::render(&diagnostics, sources, color);
                return Err(Error::Diagnostics { diagnostics, rendered });
            }
        }
    }
    Ok(out)
}

/// An input error with the place (file, section) put in front of its message.
fn prefix_error(e: Error, place: &str) -> Error {
    match e {
        Error::Input { code, message, help } => Error::Input {
            code,
            message: format!("{place}: {message}"),
            help,
        },
        other => other,
    }
}

/// A leading `stage::Ennn` of a message, if any.
fn code_prefix(text: &str) -> Option<&str> {
    let (stage, rest) = text.split_once("::")?;
    let n = rest.find(|c: char| !c.is_ascii_alphanumeric()).unwrap_or(rest.len());
    let num = &rest[..n];
    let valid = !stage.is_empty()
        && stage.chars().all(|c| c.is_ascii_lowercase() || c == '_')
        && num.len() > 1
        && num.starts_with('E')
        && num[1..].chars().all(|c| c.is_ascii_digit());
    valid.then(|| &text[..stage.len() + 2 + n])
}

/// What [`Session::check_experiment`] found valid.
#[derive(Clone, Debug)]
#[allow(non_snake_case)]
pub struct ExperimentCheck {
    pub name: String,
    pub system: std::path::PathBuf,
    pub cases: Vec<String>,
    pub ambient_C: Vec<f64>,
    pub cycle: String,
    pub duration_s: f64,
    pub repeat: u32,
    pub stats: kirchhoff_codegen::Stats,
    /// The declared KPIs, cost terms and controls, each as `name [unit]`.
    pub kpis: Vec<String>,
    pub costs: Vec<String>,
    pub controls: Vec<String>,
}

/// An experiment parsed with its system compiled, before its bindings are checked.
/// An experiment file as read: the experiment, its text and includes, and the source map of
/// its files.
struct ReadExperiment {
    exp: kirchhoff_experiment::Experiment,
    text: String,
    includes: Vec<(String, String)>,
    sources: kirchhoff_syntax::SourceMap,
    id: u32,
}

struct PreparedExperiment {
    exp: kirchhoff_experiment::Experiment,
    model: Model,
    system: std::path::PathBuf,
    text: String,
    /// The files its `[kirchhoff] include` names: file names and texts (recorded as inputs).
    includes: Vec<(String, String)>,
    opts: kirchhoff_sim::SimOptions,
    /// The experiment file and its includes, for rendering diagnostics about its bindings.
    sources: kirchhoff_syntax::SourceMap,
    source: u32,
    color: bool,
}

impl PreparedExperiment {
    /// The experiment's `[model]` bindings resolved against the compiled system.
    /// The back end over the compiled system, after every `[model]` binding has been checked
    /// at once: each unresolved name is a diagnostic at its place in the experiment file, with
    /// a close name of the right kind where there is one.
    fn backend(&self, file: &Path) -> Result<kirchhoff_experiment::ModelBackend<'_>, Error> {
        // The SI dimension of every model name, for the units of controls, states and formulas.
        let dims: std::collections::HashMap<String, kirchhoff_dae::Dimension> = self
            .model
            .variables()
            .into_iter()
            .filter_map(|v| {
                let d = if v.unit.is_empty() {
                    Some(kirchhoff_dae::Dimension::NONE)
                } else {
                    kirchhoff_syntax::units::parse_unit(&v.unit).ok().map(|u| u.dimension)
                };
                d.map(|d| (v.name, d))
            })
            .collect();
        let problems = kirchhoff_experiment::model_backend::check_bindings(self.model.compiled(), &self.exp, &|n| {
            dims.get(n).copied()
        });
        let params = self.model.params();
        let mut diagnostics: Vec<Diagnostic> = self
            .exp
            .override_spans
            .iter()
            .filter(|(name, _)| params.get(name).is_none())
            .map(|(name, span)| {
                let help = kirchhoff_syntax::doc::suggest(name, params.names().iter().map(|s| s.as_str()))
                    .unwrap_or_else(|| "`kirchhoff simulate SYSTEM --list-vars` lists the system's parameters".into());
                Diagnostic::error(
                    codes::UNKNOWN_PARAMETER,
                    format!("override `{name}`: the system has no runtime parameter of that name"),
                    *span,
                )
                .with_note(format!(
                    "overrides are checked against the system `{}`",
                    self.exp.system
                ))
                .with_help(help)
            })
            .collect();
        if let Some(rf) = &self.exp.reference {
            let names: Vec<&str> = self.exp.kpis.iter().map(|k| k.name.as_str()).collect();
            for (key, span) in rf.kpi_keys.iter().filter(|(k, _)| !names.contains(&k.as_str())) {
                let help = kirchhoff_syntax::doc::suggest(key, names.iter().copied())
                    .unwrap_or_else(|| format!("the experiment's KPIs: {}", names.join(", ")));
                diagnostics.push(
                    Diagnostic::error(
                        kirchhoff_experiment::codes::UNKNOWN_NAME,
                        format!("reference value `{key}`: the experiment declares no KPI of that name"),
                        *span,
                    )
                    .with_help(help),
                );
            }
        }
        diagnostics.extend(self.calibration_problems());
        if !problems.is_empty() || !diagnostics.is_empty() {
            let start = kirchhoff_dae::Span::new(self.source, 0, 0);
            let bindings: Vec<Diagnostic> = problems
                .iter()
                .map(|p| {
                    let span = p.span.or(self.exp.model_table).unwrap_or(start);
                    let mut d = Diagnostic::error(codes::BAD_BINDING, p.message.clone(), span).with_note(format!(
                        "the bindings are checked against the system `{}`",
                        self.exp.system
                    ));
                    if let Some(h) = &p.help {
                        d = d.with_help(h.clone());
                    }
                    d
                })
                .collect();
            diagnostics.splice(0..0, bindings);
            let rendered = kirchhoff_syntax::render(&diagnostics, &self.sources, self.color);
            return Err(Error::Diagnostics { diagnostics, rendered });
        }
        kirchhoff_experiment::ModelBackend::new(self.model.compiled(), &self.exp, self.opts.clone()).map_err(|e| {
            Error::input(
                codes::BAD_BINDING,
                format!(
                    "{}: the experiment's [model] bindings do not fit `{}`: {e}",
                    file.display(),
                    self.system.display()
                ),
                None,
            )
        })
    }
}

impl PreparedExperiment {
    /// The calibration's free parameters checked against the system: each must be a runtime
    /// parameter (`cli::E005`, with a close name), other than the ambient temperature the cases
    /// set (`cli::E017`), and its declared unit must have the parameter's dimension (`cli::E004`).
    fn calibration_problems(&self) -> Vec<Diagnostic> {
        let Some(cal) = &self.exp.calibration else {
            return Vec::new();
        };
        let params = self.model.params();
        let dae = self.model.dae();
        let ambient = self
            .exp
            .model
            .iter()
            .find(|(r, _)| r == "ambient")
            .map(|(_, n)| n.as_str());
        let note = format!("the calibration is checked against the system `{}`", self.exp.system);
        let mut out = Vec::new();
        for p in &cal.parameters {
            if params.get(&p.name).is_none() {
                let help = kirchhoff_syntax::doc::suggest(&p.name, params.names().iter().map(|s| s.as_str()))
                    .unwrap_or_else(|| "`kirchhoff simulate SYSTEM --list-vars` lists the system's parameters".into());
                out.push(
                    Diagnostic::error(
                        codes::UNKNOWN_PARAMETER,
                        format!(
                            "free parameter `{}`: the system has no runtime parameter of that name",
                            p.name
                        ),
                        p.name_span,
                    )
                    .with_note(note.clone())
                    .with_help(help),
                );
                continue;
            }
            if ambient == Some(p.name.as_str()) {
                out.push(
                    Diagnostic::error(
                        codes::BAD_BINDING,
                        format!(
                            "free parameter `{}` is the ambient temperature, which every case sets",
                            p.name
                        ),
                        p.name_span,
                    )
                    .with_note(note.clone())
                    .with_help("fit another parameter; the targets' `ambient_C` choose the ambient"),
                );
                continue;
            }
            let declared = dae
                .parameters
                .iter()
                .find(|q| q.name == p.name)
                .map(|q| q.unit.dimension);
            let given = kirchhoff_syntax::units::parse_unit(&p.unit).map(|u| u.dimension).ok();
            if let (Some(want), Some(got)) = (declared, given) {
                if want != got {
                    let text = kirchhoff_syntax::units::dimension_text;
                    out.push(
                        Diagnostic::error(
                            codes::UNIT_MISMATCH,
                            format!(
                                "free parameter `{}` is given in `{}` ({}), but the system declares it in {}",
                                p.name,
                                if p.unit.is_empty() { "SI" } else { &p.unit },
                                text(got),
                                text(want)
                            ),
                            p.unit_span,
                        )
                        .with_note(note.clone())
                        .with_help(format!("give `unit` with the dimension {}", text(want))),
                    );
                }
            }
        }
        out
    }
}

/// Settings of [`Session::run_experiment`] that override the experiment's
/// `[solver]` table (the CLI's `--threads`, `--rtol` and `--method`) and the checkpoint
/// interval (`--checkpoint-every`).
#[derive(Clone, Debug, Default)]
pub struct ExperimentSettings {
    pub threads: Option<usize>,
    pub rtol: Option<f64>,
    pub method: Option<Method>,
    /// Cost-matrix entries between two checkpoint writes (default 256).
    pub checkpoint_every: Option<usize>,
    /// Compute only this share of the cost matrices (`kirchhoff run --shard I/N`).
    pub shard: Option<kirchhoff_experiment::Shard>,
}

/// The runner's options for an experiment file: threads, checkpoints, shard and the input
/// files recorded with the results (the experiment and its system, as read).
fn run_options<'a>(
    p: &PreparedExperiment,
    file: &Path,
    out: &Path,
    settings: &ExperimentSettings,
    progress: Option<&'a (dyn Fn(&kirchhoff_experiment::ProgressEvent) + Sync)>,
) -> kirchhoff_experiment::RunOptions<'a> {
    let mut options = kirchhoff_experiment::RunOptions::new(out);
    options.threads = settings.threads;
    if let Some(n) = settings.checkpoint_every {
        options.checkpoint_every = n;
    }
    options.progress = progress;
    options.shard = settings.shard;
    options.experiment_file = Some(std::fs::canonicalize(file).unwrap_or_else(|_| file.to_path_buf()));
    let system_text = std::fs::read_to_string(&p.system).unwrap_or_default();
    options.inputs = vec![
        (
            file.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "experiment.toml".into()),
            p.text.clone(),
        ),
        ("system.toml".into(), system_text),
    ];
    options.inputs.extend(p.includes.iter().cloned());
    options
}

/// What an experiment run produced (the files are in the output directory).
#[derive(Clone, Debug)]
pub struct ExperimentSummary {
    pub name: String,
    pub runs: usize,
    pub dp_solutions: usize,
    pub wall: Duration,
    pub results: kirchhoff_experiment::Results,
    /// The experiment as run: its KPI, cost and control declarations name the results' columns.
    pub experiment: kirchhoff_experiment::Experiment,
}

impl ExperimentSummary {
    fn new(exp: &kirchhoff_experiment::Experiment, results: kirchhoff_experiment::Results, started: Instant) -> Self {
        ExperimentSummary {
            name: exp.name.clone(),
            runs: results.runs.len(),
            dp_solutions: results.dp.len(),
            wall: started.elapsed(),
            results,
            experiment: exp.clone(),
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

    /// File, 1-based line and column of a diagnostic's main location, if it
    /// points into a source this session has read.
    pub fn locate(&self, d: &Diagnostic) -> Option<(std::path::PathBuf, usize, usize)> {
        let sources = self.frontend.sources();
        let path = sources.path(d.span.source);
        let (line, col) = sources.line_col(d.span);
        (line > 0 && !path.as_os_str().is_empty()).then(|| (path.to_path_buf(), line, col))
    }

    /// Runs an experiment file as `kirchhoff run` does and writes the results to `out`.
    pub fn run_experiment(
        &mut self,
        file: impl AsRef<Path>,
        out: impl AsRef<Path>,
        settings: &ExperimentSettings,
    ) -> Result<ExperimentSummary, Error> {
        self.run_experiment_with(file, out, settings, None)
    }

    /// [`Session::run_experiment`] with a progress callback (called from worker threads).
    pub fn run_experiment_with(
        &mut self,
        file: impl AsRef<Path>,
        out: impl AsRef<Path>,
        settings: &ExperimentSettings,
        progress: Option<&(dyn Fn(&kirchhoff_experiment::ProgressEvent) + Sync)>,
    ) -> Result<ExperimentSummary, Error> {
        let file = file.as_ref();
        let p = self.prepare_experiment(file, settings)?;
        let backend = p.backend(file)?;
        let options = run_options(&p, file, out.as_ref(), settings, progress);
        let t = Instant::now();
        let results = kirchhoff_experiment::run_experiment(&p.exp, &backend, &options)?;
        Ok(ExperimentSummary::new(&p.exp, results, t))
    }

    /// Merges the finished shards of a study (the output directories of `kirchhoff run
    /// --shard I/N`) into `out`: checks that they are every shard of one experiment with the
    /// same inputs, joins their cost matrices and runs the rest there. The outputs are
    /// byte-identical to those of the unsharded run. The experiment file is the one the shards
    /// recorded.
    pub fn merge_shards(
        &mut self,
        shards: &[PathBuf],
        out: impl AsRef<Path>,
        settings: &ExperimentSettings,
        progress: Option<&(dyn Fn(&kirchhoff_experiment::ProgressEvent) + Sync)>,
    ) -> Result<ExperimentSummary, Error> {
        let first = shards
            .first()
            .ok_or_else(|| Error::input(codes::BAD_SETTING, "`merge` needs the shards' output directories", None))?;
        let record = kirchhoff_experiment::shard::read_shard(first)?;
        let file = record.experiment_file.ok_or_else(|| {
            Error::input(
                codes::IO,
                format!("{} does not record its experiment file", first.display()),
                Some("run the shards with `kirchhoff run EXP --shard I/N`".into()),
            )
        })?;
        let p = self.prepare_experiment(&file, settings)?;
        let backend = p.backend(&file)?;
        let mut whole = settings.clone();
        whole.shard = None;
        let options = run_options(&p, &file, out.as_ref(), &whole, progress);
        let t = Instant::now();
        let results = kirchhoff_experiment::merge_shards(&p.exp, &backend, shards, &options)?;
        Ok(ExperimentSummary::new(&p.exp, results, t))
    }

    /// Checks a library file (connectors and components, no `[system]`): every
    /// component in isolation, for names, units and local balance; see
    /// [`kirchhoff_model::Frontend::check_library`].
    pub fn check_library(&mut self, file: impl AsRef<Path>) -> Result<kirchhoff_model::LibraryCheck, Error> {
        self.front_end(|fe| fe.check_library(file.as_ref()))
    }

    /// Validates an experiment without running anything: the file itself, its
    /// system (compiled with the scenario's drive cycle) and its `[model]`
    /// bindings against that system.
    pub fn check_experiment(&mut self, file: impl AsRef<Path>) -> Result<ExperimentCheck, Error> {
        let file = file.as_ref();
        let p = self.prepare_experiment(file, &ExperimentSettings::default())?;
        p.backend(file)?;
        Ok(ExperimentCheck {
            name: p.exp.name.clone(),
            system: p.system.clone(),
            cases: p.exp.cases.iter().map(|c| c.name.clone()).collect(),
            ambient_C: p.exp.scenario.ambient_C.clone(),
            cycle: p.exp.scenario.cycle.clone(),
            duration_s: p.exp.scenario.duration_s,
            repeat: p.exp.scenario.repeat,
            stats: p.model.compiled().stats(),
            kpis: p
                .exp
                .kpis
                .iter()
                .map(|k| kirchhoff_experiment::output::titled(&k.name, &k.unit))
                .collect(),
            costs: p
                .exp
                .costs
                .iter()
                .map(|c| kirchhoff_experiment::output::titled(&c.name, &c.unit))
                .collect(),
            controls: p
                .exp
                .controls
                .iter()
                .map(|c| kirchhoff_experiment::output::titled(&c.name, &c.unit))
                .collect(),
        })
    }

    /// Validates a reference-values file (the one an experiment's `[experiment] reference`
    /// names) on its own, with diagnostics against its own lines.
    pub fn check_reference(&mut self, file: impl AsRef<Path>) -> Result<kirchhoff_experiment::Reference, Error> {
        let file = file.as_ref();
        let text =
            std::fs::read_to_string(file).map_err(|e| Error::Io(format!("cannot read `{}`: {e}", file.display())))?;
        let mut sources = kirchhoff_syntax::SourceMap::new();
        let id = sources.add(file.to_path_buf(), text.clone());
        kirchhoff_experiment::parse_reference(id, &text).map_err(|diagnostics| {
            let rendered = kirchhoff_syntax::render(&diagnostics, &sources, self.color);
            Error::Diagnostics { diagnostics, rendered }
        })
    }

    /// Parses an experiment and compiles its system for the scenario; the
    /// caller's settings override the experiment's `[solver]`.
    /// Reads an experiment file with the files it includes and its reference values, without
    /// compiling its system: for tools that drive the experiment engine themselves.
    pub fn read_experiment(&self, file: impl AsRef<Path>) -> Result<kirchhoff_experiment::Experiment, Error> {
        self.read_experiment_file(file.as_ref()).map(|r| r.exp)
    }

    fn read_experiment_file(&self, file: &Path) -> Result<ReadExperiment, Error> {
        let text =
            std::fs::read_to_string(file).map_err(|e| Error::Io(format!("cannot read `{}`: {e}", file.display())))?;
        // The experiment file is parsed against its own source map (with its includes), so
        // its diagnostics render with their lines.
        let mut sources = kirchhoff_syntax::SourceMap::new();
        let id = sources.add(file.to_path_buf(), text.clone());
        let includes = load_includes(file, id, &text, &mut sources, self.color)?;
        let with: Vec<(u32, &str)> = includes.iter().map(|(i, _, t)| (*i, t.as_str())).collect();
        let mut exp = kirchhoff_experiment::parse_experiment_with(id, &text, &with).map_err(|diagnostics| {
            let rendered = kirchhoff_syntax::render(&diagnostics, &sources, self.color);
            Error::Diagnostics { diagnostics, rendered }
        })?;
        let includes: Vec<(String, String)> = includes.into_iter().map(|(_, n, t)| (n, t)).collect();
        if let Some((rel, span)) = exp.reference_file.clone() {
            exp.reference = Some(load_reference(file, &rel, span, &mut sources, self.color)?);
        }
        Ok(ReadExperiment {
            exp,
            text,
            includes,
            sources,
            id,
        })
    }

    fn prepare_experiment(&mut self, file: &Path, settings: &ExperimentSettings) -> Result<PreparedExperiment, Error> {
        let ReadExperiment {
            mut exp,
            text,
            includes,
            sources,
            id,
        } = self.read_experiment_file(file)?;
        let system = exp.system_path(file);
        let t = Instant::now();
        let model = self.compile_for_scenario(&system, file, &mut exp)?;
        tracing::info!(
            "compiled {} in {:.1} ms",
            system.display(),
            t.elapsed().as_secs_f64() * 1e3
        );
        let mut opts = exp.solver.sim_options();
        if let Some(r) = settings.rtol {
            opts.rtol = r;
        }
        if let Some(m) = settings.method {
            opts.method = m;
        }
        Ok(PreparedExperiment {
            exp,
            model,
            system,
            text,
            includes,
            opts,
            sources,
            source: id,
            color: self.color,
        })
    }

    /// Compiles an experiment's system with the scenario's drive cycle in the
    /// table `[model] cycle` binds (its first `duration_s`, `repeat` times; the
    /// number of points is fixed at compilation, so the cycle goes in before).
    /// Without that binding the model keeps its own cycle, which must then be
    /// the default one, so a scenario never names a cycle it does not drive;
    /// `cycle = "none"` is a system that drives no cycle.
    fn compile_for_scenario(
        &mut self,
        system: &Path,
        file: &Path,
        exp: &mut kirchhoff_experiment::Experiment,
    ) -> Result<Model, Error> {
        let binding = exp.model.iter().find(|(r, _)| r == "cycle").map(|(_, n)| n.clone());
        // A system that drives no cycle (a bench test, a toy) says so.
        if exp.scenario.cycle.trim() == "none" {
            if let Some(table) = binding {
                return Err(Error::input(
                    codes::CYCLE_BINDING,
                    format!(
                        "{}: [scenario] cycle = \"none\", but [model] cycle = \"{table}\" asks for one",
                        file.display()
                    ),
                    Some("name the cycle to drive, or drop the [model] cycle binding".into()),
                ));
            }
            return self.compile_file(system);
        }
        let base = file.parent().unwrap_or(Path::new("."));
        let cycle = cycles::load(&exp.scenario.cycle, base)
            .map_err(|e| prefix_error(e, &format!("{}: [scenario] cycle", file.display())))?;
        let Some(table) = binding else {
            if cycle.name != "wltc_class3b" {
                return Err(Error::input(
                    codes::CYCLE_BINDING,
                    format!(
                        "{}: [scenario] cycle = \"{}\", but [model] binds no cycle table to drive it",
                        file.display(),
                        exp.scenario.cycle
                    ),
                    Some("bind the speed table of the system's drive cycle: `[model] cycle = \"cycle.speed\"`".into()),
                ));
            }
            return self.compile_file(system);
        };
        let length = cycle.duration_s();
        let duration = if exp.scenario.duration_declared {
            exp.scenario.duration_s
        } else {
            length
        };
        if duration > length * (1.0 + 1e-12) {
            return Err(Error::input(
                codes::CYCLE_DURATION,
                format!(
                    "{}: [scenario] duration_s = {duration} is longer than the cycle `{}` ({length} s)",
                    file.display(),
                    cycle.name
                ),
                Some(format!(
                    "drop duration_s (the run then covers the whole cycle) or use repeat for longer drives; \
                     {duration} s would leave the car standing for the last {} s",
                    duration - length
                )),
            ));
        }
        exp.scenario.duration_s = duration;
        let section = cycle.section_repeated(duration, exp.scenario.repeat);
        let mut dae = self.flatten_file(system)?;
        cycles::install(&mut dae, &table, &section).map_err(|e| prefix_error(e, &format!("{}", file.display())))?;
        let front = self.last_times.frontend;
        let m = self.compile_dae(dae)?;
        self.last_times.frontend = front;
        Ok(m)
    }

    /// `path:line:column` of a span in the sources this session has read
    /// (empty for generated items).
    pub fn locate_span(&self, span: kirchhoff_dae::Span) -> String {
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
        self.front_end(|fe| fe.load_file(path.as_ref()))
    }

    /// Runs one front-end job, timed as the phase `frontend` of [`Session::last_times`].
    fn front_end<T>(
        &mut self,
        job: impl FnOnce(&mut kirchhoff_model::Frontend) -> Result<T, Vec<Diagnostic>>,
    ) -> Result<T, Error> {
        let t = Instant::now();
        let r = job(&mut self.frontend);
        self.last_times = PhaseTimes {
            frontend: t.elapsed(),
            ..PhaseTimes::default()
        };
        r.map_err(|d| self.diag_error(d))
    }

    /// Loads and flattens a system given as text; `uses` paths are resolved
    /// relative to `virtual_path`'s directory.
    pub fn flatten_str(&mut self, virtual_path: impl AsRef<Path>, text: &str) -> Result<FlatDae, Error> {
        self.front_end(|fe| fe.load_str(virtual_path.as_ref(), text))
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
        let structural_at = dae.structural.iter().map(|p| self.locate_span(p.span)).collect();
        let equation_at = dae
            .equations
            .iter()
            .map(|e| (e.span, self.locate_span(e.span)))
            .collect();
        Ok(Model {
            source: Some(Arc::new((dae, causal))),
            compiled: Arc::new(compiled),
            units: None,
            structural_at: Arc::new(structural_at),
            equation_at: Arc::new(equation_at),
        })
    }

    /// Loads a model saved by [`Model::save_compiled`] or
    /// [`Model::save_compiled_as`] (either encoding) and binds its external
    /// functions from this session's registry.
    pub fn load_compiled(&self, path: impl AsRef<Path>) -> Result<Model, Error> {
        let path = path.as_ref();
        let bytes =
            std::fs::read(path).map_err(|e| saved::io_error(format!("cannot read `{}`: {e}", path.display())))?;
        self.load_compiled_bytes(&bytes)
    }

    /// Like [`Session::load_compiled`] for the bytes of a saved model.
    pub fn load_compiled_bytes(&self, bytes: &[u8]) -> Result<Model, Error> {
        Model::from_saved_bytes(bytes, &self.registry)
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
///
/// A model read back with [`Model::load_compiled`] has only the compiled
/// form (and the units of its outputs): it simulates exactly like the model
/// that was saved, but [`Model::dae`] and [`Model::causal`] are empty.
#[derive(Clone)]
pub struct Model {
    /// The flat DAE and causal model it was compiled from; `None` if loaded.
    source: Option<Arc<(FlatDae, CausalModel)>>,
    compiled: Arc<CompiledModel>,
    /// Unit text per output (loaded models, which have no DAE to ask).
    units: Option<Arc<Vec<String>>>,
    /// Where each of `dae.structural` is declared (`path:line:column`).
    structural_at: Arc<Vec<String>>,
    /// Every equation's span and `path:line:column`, to locate the equation
    /// that produced a non-finite value.
    equation_at: Arc<Vec<(kirchhoff_dae::Span, String)>>,
}

/// What a loaded model's [`Model::dae`] and [`Model::causal`] return.
static NO_SOURCE: std::sync::OnceLock<(FlatDae, CausalModel)> = std::sync::OnceLock::new();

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
    /// The LU of the Newton iteration matrix: under `Auto`, dense only for mid-sized dense ones.
    pub linear_solver: LinearSolverChoice,
    /// The strict domain policy: an external function extrapolated beyond its accurate range
    /// stops the run (`sim::E011`) instead of giving a warning.
    pub strict_domains: bool,
    /// The step budget of one run (accepted steps): a run that needs more
    /// stops with `sim::E003`, so that a stalled one ends.
    pub max_steps: usize,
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
            linear_solver: LinearSolverChoice::Auto,
            strict_domains: false,
            max_steps: SimOptions::default().max_steps,
        }
    }
}

impl SimSpec {
    fn options(&self) -> SimOptions {
        SimOptions {
            method: self.method,
            rtol: self.rtol,
            atol_scale: self.atol_scale,
            linear_solver: self.linear_solver,
            strict_domains: self.strict_domains,
            max_steps: self.max_steps,
            ..SimOptions::default()
        }
    }
}

impl Model {
    /// The flat DAE (empty for a loaded model; see [`Model::has_source`]).
    pub fn dae(&self) -> &FlatDae {
        &self.source_or_empty().0
    }

    /// The causal model (empty for a loaded model).
    pub fn causal(&self) -> &CausalModel {
        &self.source_or_empty().1
    }

    /// Whether the model was compiled in this process, so that
    /// [`Model::dae`] and [`Model::causal`] are its real stages.
    pub fn has_source(&self) -> bool {
        self.source.is_some()
    }

    fn source_or_empty(&self) -> &(FlatDae, CausalModel) {
        match &self.source {
            Some(s) => s,
            None => NO_SOURCE.get_or_init(Default::default),
        }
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
        use kirchhoff_codegen::System;
        match (&self.source, &self.units) {
            (Some(s), _) => {
                s.0.var_by_name(name)
                    .map(|v| s.0.var(v).unit.text.as_str())
                    .unwrap_or("")
            }
            (None, Some(units)) => self
                .compiled
                .output_names()
                .iter()
                .position(|n| n == name)
                .and_then(|i| units.get(i))
                .map(|u| u.as_str())
                .unwrap_or(""),
            (None, None) => "",
        }
    }

    /// The unit text of every output, in output order.
    fn output_units(&self) -> Vec<String> {
        use kirchhoff_codegen::System;
        match (&self.source, &self.units) {
            (None, Some(u)) => u.to_vec(),
            _ => {
                let dae = self.dae();
                let unit: std::collections::HashMap<&str, &str> = dae
                    .variables
                    .iter()
                    .map(|v| (v.name.as_str(), v.unit.text.as_str()))
                    .collect();
                self.compiled
                    .output_names()
                    .iter()
                    .map(|n| unit.get(n.as_str()).copied().unwrap_or("").to_string())
                    .collect()
            }
        }
    }

    fn output_spec(&self, spec: &SimSpec) -> Result<OutputSpec, Error> {
        self.output_spec_rows(spec, false)
    }

    /// The output spec of `spec`; `event_rows` adds both sides of every event to an
    /// interval's rows (regression references).
    fn output_spec_rows(&self, spec: &SimSpec, event_rows: bool) -> Result<OutputSpec, Error> {
        let vars = match &spec.vars {
            Some(v) => Some(self.output_indices(v)?),
            None => None,
        };
        let times = match spec.interval {
            Some(dt) if event_rows => OutputTimes::IntervalAndEvents(dt),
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
        self.simulate_rows(p, spec, false)
    }

    /// Like [`Model::simulate`]; with `event_rows`, an interval's rows also hold both sides of
    /// every event (two rows at its instant), as regression references record them.
    pub fn simulate_rows(&self, p: &ParamSet, spec: &SimSpec, event_rows: bool) -> Result<SimOutput, Error> {
        let out = self.output_spec_rows(spec, event_rows)?;
        let r = kirchhoff_sim::simulate(
            &*self.compiled,
            p.as_slice(),
            spec.t0,
            spec.t_end,
            &spec.options(),
            &out,
        )
        .map_err(|e| self.locate(e))?;
        Ok(self.locate_warnings(SimOutput::from_result(r)))
    }

    fn locate_warnings(&self, mut out: SimOutput) -> SimOutput {
        for w in &mut out.warnings {
            if let (Some(span), None) = (w.span, &w.location) {
                w.location = self.equation_location(span);
            }
        }
        out
    }

    fn equation_location(&self, span: kirchhoff_dae::Span) -> Option<String> {
        self.equation_at
            .iter()
            .find(|(s, at)| *s == span && !at.is_empty())
            .map(|(_, at)| at.clone())
    }

    /// Adds the file, line and column of the equation that produced a
    /// non-finite value to the error.
    pub fn locate(&self, mut e: SimError) -> SimError {
        use kirchhoff_codegen::EvalError;
        if let SimError::Eval(EvalError::NonFinite { origin: Some(o), .. } | EvalError::OutOfDomain { origin: o, .. }) =
            &mut e
        {
            if let (Some(span), None) = (o.span, &o.location) {
                o.location = self.equation_location(span);
            }
        }
        if let SimError::Extrapolated { warning } = &mut e {
            if let (Some(span), None) = (warning.span, &warning.location) {
                warning.location = self.equation_location(span);
            }
        }
        e
    }

    /// One simulation continuing from `start` (for example a previous run's
    /// `final_state`) to `spec.t_end`; `spec.t0` is ignored. Use a
    /// [`Model::simulator`] instead for many short runs.
    pub fn simulate_from(&self, p: &ParamSet, spec: &SimSpec, start: &StartState) -> Result<SimOutput, Error> {
        let out = self.output_spec(spec)?;
        let mut s = self.simulator(p, spec)?;
        Ok(self.locate_warnings(SimOutput::from_result(
            s.run(start, spec.t_end, &out).map_err(|e| self.locate(e))?,
        )))
    }

    /// A reusable simulator for many runs on one thread (re-initialised from
    /// saved states); create one per worker thread.
    pub fn simulator(&self, p: &ParamSet, spec: &SimSpec) -> Result<Simulator<'_, CompiledModel>, Error> {
        let mut s = Simulator::new(&*self.compiled, &spec.options())?;
        s.set_params(p.as_slice());
        Ok(s)
    }

    /// Saves the compiled model as JSON in the versioned envelope
    /// (atomically); [`Model::load_compiled`] reads it back.
    pub fn save_compiled(&self, path: &Path) -> Result<(), Error> {
        self.save_compiled_as(path, CompiledFormat::Json)
    }

    /// Saves the compiled model in the given encoding (atomically).
    pub fn save_compiled_as(&self, path: &Path, format: CompiledFormat) -> Result<(), Error> {
        let bytes = self.to_saved_bytes(format)?;
        atomic_write(path, &bytes)
            .map_err(|e| saved::io_error(format!("cannot write `{}`: {e}", path.display())).into())
    }

    /// The bytes [`Model::save_compiled_as`] writes.
    pub fn to_saved_bytes(&self, format: CompiledFormat) -> Result<Vec<u8>, Error> {
        Ok(saved::encode(&self.compiled, &self.output_units(), format)?)
    }

    /// Loads a saved model (JSON or binary, told apart by content) and binds
    /// its external functions from the standard registry (media
    /// properties); use [`Session::load_compiled`] for a custom registry.
    /// A stale, foreign or corrupt file is an [`Error::Saved`] with a code.
    pub fn load_compiled(path: impl AsRef<Path>) -> Result<Model, Error> {
        Session::new().load_compiled(path)
    }

    /// Decodes a saved model and binds it against `registry`.
    pub fn from_saved_bytes(bytes: &[u8], registry: &FunctionRegistry) -> Result<Model, Error> {
        let (mut compiled, units, _info) = saved::decode(bytes)?;
        compiled.bind(registry).map_err(|diagnostics| {
            let rendered = kirchhoff_syntax::render(&diagnostics, &kirchhoff_syntax::SourceMap::new(), false);
            Error::Diagnostics { diagnostics, rendered }
        })?;
        Ok(Model {
            source: None,
            compiled: Arc::new(compiled),
            units: Some(Arc::new(units)),
            structural_at: Arc::new(Vec::new()),
            equation_at: Arc::new(Vec::new()),
        })
    }
}

/// Sampled results of a run, by column.
#[derive(Clone, Debug)]
pub struct SimOutput {
    time: Vec<f64>,
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    event_times: Vec<f64>,
    pub final_state: StartState,
    pub stats: Stats,
    /// External calls that extrapolated slightly outside their declared
    /// range, one per call site, located in the sources where known.
    pub warnings: Vec<kirchhoff_codegen::DomainWarning>,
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
            event_times: r.event_times,
            final_state: r.final_state,
            stats: r.stats,
            warnings: r.warnings,
        }
    }

    pub fn time(&self) -> &[f64] {
        &self.time
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The instant of every event of the run that changed something, in order.
    pub fn event_times(&self) -> &[f64] {
        &self.event_times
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
