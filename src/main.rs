//! The `kirchhoff` command-line interface. Only this binary prints; the
//! library returns values and diagnostics.

use clap::{Parser, Subcommand, ValueEnum};
use kirchhoff::{codes, Error, LinearSolverChoice, Method, Session, SimSpec};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "kirchhoff",
    version,
    about = "Equation-based acausal modelling: TOML systems to stiff DAEs"
)]
struct Cli {
    /// More output: phase timings and solver statistics on stderr.
    #[arg(short, long, global = true)]
    verbose: bool,
    /// No progress bars or log lines (errors still go to stderr).
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Emit {
    /// The flat DAE: variables, parameters, equations.
    Flat,
    /// The DAE after analysis: states, algebraics, discrete values.
    Dae,
    /// The block-lower-triangular order with torn loops.
    Blt,
}

#[derive(Clone, Copy, ValueEnum)]
enum FmuKindArg {
    /// Model Exchange: the importer integrates.
    Me,
    /// Co-Simulation: Kirchhoff's integrator inside each step.
    Cs,
    Both,
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    Bdf,
    Esdirk34,
}

#[derive(Clone, Copy, ValueEnum)]
enum LinearSolverArg {
    Auto,
    Sparse,
    Dense,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a system (counts of equations, states, algebraics and events), an
    /// experiment with its system, drive cycle and bindings, or a library file (every
    /// component alone: names, units, local balance), without running anything.
    Check { file: PathBuf },
    /// Print a stage of the compiled system as text.
    Flatten {
        file: PathBuf,
        #[arg(long, value_enum, default_value = "flat")]
        emit: Emit,
    },
    /// Simulate a system and write the results as CSV.
    // Numbers may be negative (`--start -10`, `--rtol -1e-6` reaches the range check).
    #[command(allow_negative_numbers = true)]
    Simulate {
        file: PathBuf,
        /// End time in seconds (after `--start`).
        #[arg(long, required_unless_present = "list_vars", allow_hyphen_values = true)]
        stop: Option<f64>,
        /// Start time in seconds.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        start: f64,
        /// Parameter values, `name=value`: a bare number is in SI units, a unit suffix is
        /// converted (`T_amb=-7degC`, `P_aux=0.4kW`) (repeatable).
        #[arg(long = "set", value_name = "NAME=VALUE", allow_hyphen_values = true)]
        set: Vec<String>,
        /// Replace a 1-D table's data from a CSV file with two columns, argument and value;
        /// header units in brackets (`time [min]`) are converted (repeatable).
        #[arg(long = "set-table", value_name = "NAME=FILE.csv")]
        set_table: Vec<String>,
        /// Comma-separated variables or glob patterns to record, e.g. `batt.*` (default: all).
        #[arg(long, value_delimiter = ',')]
        vars: Option<Vec<String>>,
        /// List the model's variables, parameters and tables (name, kind, unit, doc),
        /// optionally only those matching a glob pattern, and do not simulate.
        #[arg(long, value_name = "GLOB", num_args = 0..=1)]
        list_vars: Option<Option<String>>,
        /// Output interval in seconds (default: every solver step).
        #[arg(long, allow_hyphen_values = true)]
        interval: Option<f64>,
        /// Relative tolerance.
        #[arg(long, default_value_t = 1e-6, allow_hyphen_values = true)]
        rtol: f64,
        /// Absolute tolerance as a fraction of each variable's nominal value.
        #[arg(long, default_value_t = 1e-6, allow_hyphen_values = true)]
        atol: f64,
        #[arg(long, value_enum, default_value = "bdf")]
        method: MethodArg,
        /// LU of the Newton iteration matrix: `auto` is dense only for mid-sized dense
        /// models (the measured crossover is in ARCHITECTURE.md), `sparse` or `dense`
        /// forces one.
        #[arg(long, value_enum, default_value = "auto")]
        linear_solver: LinearSolverArg,
        /// Make a function's extrapolation beyond its accurate range an error (`sim::E011`)
        /// instead of a `media::W001` warning.
        #[arg(long)]
        strict_domains: bool,
        /// Step budget of the run: more steps stop it with `sim::E003`.
        #[arg(long, default_value_t = kirchhoff::SimSpec::default().max_steps)]
        max_steps: usize,
        /// Output file (default: standard output).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Run an experiment (baselines, schedules, dynamic programming) and write its report.
    #[command(allow_negative_numbers = true)]
    Run {
        file: PathBuf,
        /// Output directory; results appear there only when complete.
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: all CPUs).
        #[arg(long)]
        threads: Option<usize>,
        /// Relative tolerance of every simulation (default: the experiment's `[solver]`).
        #[arg(long, allow_hyphen_values = true)]
        rtol: Option<f64>,
        /// Integration method (default: the experiment's `[solver]`, else BDF).
        #[arg(long, value_enum)]
        method: Option<MethodArg>,
        /// Cost-matrix entries between two checkpoint writes (default 256); a killed run
        /// resumes from the last checkpoint.
        #[arg(long, value_name = "N")]
        checkpoint_every: Option<usize>,
        /// Compute only one share of the DP cost matrices, for a cluster: `I/N` (1 to N),
        /// `auto` (a Slurm array task) or `auto/N` (a Kubernetes Indexed Job, or Slurm).
        /// Assemble the shards with `kirchhoff merge`.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
    },
    /// Plot a simulation's CSV (`simulate -o FILE.csv`) to SVG, one chart per unit.
    Plot {
        file: PathBuf,
        /// Variables to plot: names or globs, comma-separated (default: all).
        #[arg(long, value_delimiter = ',')]
        vars: Vec<String>,
        /// The SVG to write (default: the CSV's path with `.svg`).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Chart title (default: the file name).
        #[arg(long)]
        title: Option<String>,
    },
    /// Merge the output directories of `run --shard` into the study's results, byte-identical
    /// to an unsharded run.
    Merge {
        /// The shards' output directories (every shard from 1 to N, once).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Output directory of the merged study.
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: all CPUs).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Export a system as an FMI 2.0 FMU (Model Exchange and/or Co-Simulation).
    #[command(name = "export-fmu")]
    ExportFmu {
        file: PathBuf,
        /// The FMU file to write.
        #[arg(short, long)]
        output: PathBuf,
        /// FMI version (only 2 is implemented).
        #[arg(long, default_value_t = 2)]
        fmi: u32,
        /// Interfaces the FMU provides.
        #[arg(long, value_enum, default_value = "both")]
        kind: FmuKindArg,
        /// The runtime library to pack (default: the one built beside this executable).
        #[arg(long)]
        runtime: Option<PathBuf>,
        /// Relative tolerance of the default experiment (used by Co-Simulation steps).
        #[arg(long, default_value_t = 1e-6)]
        rtol: f64,
        /// Stop time of the default experiment, in seconds.
        #[arg(long)]
        stop: Option<f64>,
    },
    /// Run the regression cases of `*.test.toml` files (files, or directories searched for
    /// them) against their reference results; exit status 1 if any case fails or does not run.
    Test {
        /// Test files or directories (default: the current directory).
        paths: Vec<PathBuf>,
        /// (Re)write the references from this run instead of comparing; a case that does not
        /// run is refused.
        #[arg(long)]
        bless: bool,
        /// Only the cases whose name matches this glob.
        #[arg(long, value_name = "GLOB")]
        case: Option<String>,
        /// Directory of the Markdown report and the plots of failing variables.
        #[arg(long, default_value = "out/regression")]
        report: PathBuf,
        /// Worker threads (default: all CPUs).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Write the Markdown reference of library files (connectors, components, external functions).
    Doc {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Output file (default: standard output).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing(cli.verbose, cli.quiet);
    let mut session = Session::new();
    session.set_color(std::io::stderr().is_terminal());
    match run(&cli, &mut session) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}

fn init_tracing(verbose: bool, quiet: bool) {
    let level = if quiet {
        "error"
    } else if verbose {
        "info"
    } else {
        "warn"
    };
    // Cranelift logs every function it compiles, IR included, at `info`:
    // `-v` is for Kirchhoff's own phases and statistics, so the code
    // generator's crates stay at warnings (`KIRCHHOFF_LOG` can still ask).
    let filter = tracing_subscriber::EnvFilter::try_from_env("KIRCHHOFF_LOG").unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new(format!("{level},diffsol=warn,cranelift=warn,regalloc2=warn"))
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .without_time()
        .try_init();
}

fn print_warnings(session: &Session) {
    let w = session.warnings();
    if !w.is_empty() {
        eprint!("{}", session.render(w));
    }
}

fn run(cli: &Cli, session: &mut Session) -> Result<(), Error> {
    match &cli.command {
        Command::Check { file } if is_experiment(file) => {
            let c = session.check_experiment(file)?;
            print_warnings(session);
            println!("{}: ok (experiment `{}`)", file.display(), c.name);
            println!("  system              {}", c.system.display());
            println!("  cases               {}", c.cases.join(", "));
            let amb: Vec<String> = c.ambient_C.iter().map(|a| format!("{a} degC")).collect();
            println!("  ambient             {}", amb.join(", "));
            println!(
                "  drive               {} ({} s) x {} = {} s",
                c.cycle,
                c.duration_s,
                c.repeat,
                c.duration_s * c.repeat as f64
            );
            println!("  states              {}", c.stats.n_states);
            println!("  algebraic unknowns  {}", c.stats.n_algebraic);
            println!("  KPIs                {}", c.kpis.join(", "));
            if !c.costs.is_empty() {
                println!("  cost terms          {}", c.costs.join(", "));
            }
            if !c.controls.is_empty() {
                println!("  controls            {}", c.controls.join(", "));
            }
            println!("  bindings            ok (names and units)");
            Ok(())
        }
        Command::Check { file } if is_reference(file) => {
            let r = session.check_reference(file)?;
            println!("{}: ok (reference values `{}`)", file.display(), r.label);
            println!("  KPI rows            {}", r.kpis.len());
            println!("  schedules           {}", r.schedules.len());
            println!("  notes               {}", r.notes.len());
            println!("  capacity factors    {}", r.capacity_factor.len());
            Ok(())
        }
        Command::Check { file } if is_library(file) => {
            let c = session.check_library(file)?;
            print_warnings(session);
            println!(
                "{}: ok ({} component{}, {} connector{})",
                file.display(),
                c.components.len(),
                if c.components.len() == 1 { "" } else { "s" },
                c.n_connectors,
                if c.n_connectors == 1 { "" } else { "s" }
            );
            let width = c.components.iter().map(|k| k.name.len()).max().unwrap_or(0);
            for k in &c.components {
                if k.partial {
                    println!(
                        "  {:<width$}  partial (checked in the components that extend it)",
                        k.name
                    );
                    continue;
                }
                let mut line = format!("  {:<width$}  locally balanced, units consistent", k.name);
                if !k.placeholders.is_empty() {
                    line += &format!(" (checked with {} = 1)", k.placeholders.join(" = 1, "));
                }
                println!("{line}");
            }
            Ok(())
        }
        Command::Check { file } => {
            let t = Instant::now();
            let model = session.compile_file(file)?;
            print_warnings(session);
            let total = t.elapsed();
            let dae = model.dae();
            let st = model.compiled().stats();
            let (n_eq, n_unknowns) = dae.balance();
            println!("{}: ok", file.display());
            println!("  flat equations      {n_eq}");
            println!("  flat unknowns       {n_unknowns}");
            println!("  parameters          {}", dae.parameters.len());
            println!("  states              {}", st.n_states);
            println!("  algebraic unknowns  {}", st.n_algebraic);
            println!("  eliminated          {}", st.n_eliminated);
            println!("  discrete values     {}", st.n_discrete);
            println!("  event indicators    {}", st.n_roots);
            println!("  Jacobian nonzeros   {}", st.jac_nnz);
            if cli.verbose {
                let ph = session.last_times();
                eprintln!("phase timings:");
                eprintln!(
                    "  front end (parse, flatten)  {:>9.3} ms",
                    ph.frontend.as_secs_f64() * 1e3
                );
                eprintln!(
                    "  analysis                    {:>9.3} ms",
                    ph.analysis.as_secs_f64() * 1e3
                );
                eprintln!(
                    "  code generation             {:>9.3} ms",
                    ph.codegen.as_secs_f64() * 1e3
                );
                eprintln!("  total                       {:>9.3} ms", total.as_secs_f64() * 1e3);
            }
            Ok(())
        }
        Command::ExportFmu {
            file,
            output,
            fmi,
            kind,
            runtime,
            rtol,
            stop,
        } => {
            check_positive("--rtol", *rtol)?;
            let model = session.compile_file(file)?;
            print_warnings(session);
            let opts = kirchhoff::fmu::FmuOptions {
                kind: match kind {
                    FmuKindArg::Me => kirchhoff::fmu::FmuKind::ModelExchange,
                    FmuKindArg::Cs => kirchhoff::fmu::FmuKind::CoSimulation,
                    FmuKindArg::Both => kirchhoff::fmu::FmuKind::Both,
                },
                fmi_version: *fmi,
                runtime: runtime.clone(),
                rtol: *rtol,
                stop_time: *stop,
            };
            let s = kirchhoff::fmu::export_fmu(&model, output, &opts)?;
            if !cli.quiet {
                eprintln!(
                    "wrote {} ({} variables, {} states, {} event indicators, {} bytes)",
                    output.display(),
                    s.variables,
                    s.states,
                    s.event_indicators,
                    s.bytes
                );
            }
            Ok(())
        }
        Command::Flatten { file, emit } => {
            let dae = session.flatten_file(file)?;
            print_warnings(session);
            let text = match emit {
                Emit::Flat => dae.to_string(),
                Emit::Dae | Emit::Blt => {
                    let causal = session.analyse(&dae)?;
                    match emit {
                        Emit::Dae => kirchhoff::analysis::dae_text(&causal, &dae),
                        _ => kirchhoff::analysis::blt_text(&causal, &dae),
                    }
                }
            };
            print!("{text}");
            Ok(())
        }
        Command::Simulate {
            file,
            stop,
            start,
            set,
            set_table,
            vars,
            list_vars,
            interval,
            rtol,
            atol,
            method,
            linear_solver,
            strict_domains,
            max_steps,
            output,
        } => {
            // Clap makes `--stop` required unless `--list-vars` is given. The
            // settings are checked before compiling, so a typo fails at once.
            let stop = stop.unwrap_or(f64::NAN);
            if list_vars.is_none() {
                check_time_range(*start, stop)?;
                if let Some(dt) = interval {
                    check_positive("--interval", *dt)?;
                }
                check_positive("--rtol", *rtol)?;
                check_positive("--atol", *atol)?;
                check_positive("--max-steps", *max_steps as f64)?;
            }
            let model = session.compile_file(file)?;
            print_warnings(session);
            if let Some(pattern) = list_vars {
                print!("{}", list_variables(&model, pattern.as_deref())?);
                return Ok(());
            }
            let mut p = model.params();
            for s in set {
                let (name, value) = split_assignment("--set", s, "NAME=VALUE")?;
                model.set_param_text(&mut p, name, value)?;
            }
            for s in set_table {
                let (name, path) = split_assignment("--set-table", s, "NAME=FILE.csv")?;
                model.set_table_csv(&mut p, name, std::path::Path::new(path))?;
            }
            let vars = match vars {
                Some(v) => Some(model.expand_vars(v)?),
                None => None,
            };
            let spec = SimSpec {
                t0: *start,
                t_end: stop,
                interval: *interval,
                rtol: *rtol,
                atol_scale: *atol,
                vars,
                method: match method {
                    MethodArg::Bdf => Method::Bdf,
                    MethodArg::Esdirk34 => Method::Esdirk34,
                },
                linear_solver: match linear_solver {
                    LinearSolverArg::Auto => LinearSolverChoice::Auto,
                    LinearSolverArg::Sparse => LinearSolverChoice::Sparse,
                    LinearSolverArg::Dense => LinearSolverChoice::Dense,
                },
                strict_domains: *strict_domains,
                max_steps: *max_steps,
            };
            let out = model.simulate(&p, &spec)?;
            for w in &out.warnings {
                eprintln!("warning {w}");
            }
            let csv = out.to_csv(&model);
            match output {
                Some(path) => kirchhoff::atomic_write(path, csv.as_bytes()).map_err(|e| write_error(path, e))?,
                None => print!("{csv}"),
            }
            if cli.verbose {
                let s = &out.stats;
                eprintln!("solver statistics:");
                eprintln!("  steps               {}", s.steps);
                eprintln!("  rejected steps      {}", s.rejected_steps);
                eprintln!("  rhs evaluations     {}", s.rhs_evals);
                eprintln!("  Jacobian evaluations {}", s.jac_evals);
                eprintln!("  LU factorisations   {}", s.lu_factorisations);
                eprintln!("  events              {}", s.events);
                eprintln!("  wall time           {:.3} ms", s.wall.as_secs_f64() * 1e3);
            }
            Ok(())
        }
        Command::Run {
            file,
            out,
            threads,
            rtol,
            method,
            checkpoint_every,
            shard,
        } => {
            let shard = shard
                .as_deref()
                .map(|s| {
                    kirchhoff::experiment::Shard::parse(s, |k| std::env::var(k).ok()).map_err(|m| {
                        Error::input(
                            codes::BAD_SHARD,
                            format!("--shard {s}: {m}"),
                            Some("use `--shard 2/3` for the second of three shards, or `auto` in a Slurm array".into()),
                        )
                    })
                })
                .transpose()?;
            let settings = kirchhoff::ExperimentSettings {
                threads: *threads,
                rtol: *rtol,
                method: method.map(|m| match m {
                    MethodArg::Esdirk34 => Method::Esdirk34,
                    MethodArg::Bdf => Method::Bdf,
                }),
                checkpoint_every: *checkpoint_every,
                shard,
            };
            run_experiment(cli, session, Job::Run(file), out, &settings)
        }
        Command::Merge { shards, out, threads } => {
            let settings = kirchhoff::ExperimentSettings {
                threads: *threads,
                ..Default::default()
            };
            run_experiment(cli, session, Job::Merge(shards), out, &settings)
        }
        Command::Doc { files, output } => write_reference(session, files, output.as_deref()),
        Command::Test {
            paths,
            bless,
            case,
            report,
            threads,
        } => run_tests(cli, paths, *bless, case, report, *threads),
        Command::Plot {
            file,
            vars,
            output,
            title,
        } => {
            let text = std::fs::read_to_string(file)
                .map_err(|e| Error::input(codes::IO, format!("cannot read `{}`: {e}", file.display()), None))?;
            let name = file.display().to_string();
            let title = title.clone().unwrap_or_else(|| {
                file.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default()
            });
            let svg = kirchhoff::plotcsv::plot_csv(&text, &name, vars, &title)?;
            let out = output.clone().unwrap_or_else(|| file.with_extension("svg"));
            kirchhoff::atomic_write(&out, svg.as_bytes()).map_err(|e| write_error(&out, e))?;
            eprintln!("{}", out.display());
            Ok(())
        }
    }
}

/// A failed output write, with a help line where the user can fix the cause. The file is
/// either untouched or complete (`atomic_write`), never half-written.
fn write_error(path: &std::path::Path, e: std::io::Error) -> Error {
    use std::io::ErrorKind;
    let help = match e.kind() {
        ErrorKind::StorageFull | ErrorKind::FileTooLarge | ErrorKind::QuotaExceeded => {
            "\n  help: free space on that file system or write elsewhere; no partial file was left"
        }
        ErrorKind::PermissionDenied | ErrorKind::ReadOnlyFilesystem => {
            "\n  help: the directory is not writable; give another output path"
        }
        _ => "",
    };
    Error::Io(format!("cannot write `{}`: {e}{help}", path.display()))
}

/// Splits `NAME=VALUE` (the value may contain `=`).
fn split_assignment<'a>(flag: &str, s: &'a str, form: &str) -> Result<(&'a str, &'a str), Error> {
    match s.split_once('=') {
        Some((name, value)) if !name.trim().is_empty() => Ok((name.trim(), value.trim())),
        _ => Err(Error::input(
            codes::BAD_ASSIGNMENT,
            format!("{flag} expects {form}, got `{s}`"),
            Some(format!("for example `{flag} {}`", form.replace("NAME", "batt.T_start"))),
        )),
    }
}

/// The interval must be finite and not empty: a reversed range would
/// otherwise reach the solver as a run that records nothing useful.
fn check_time_range(start: f64, stop: f64) -> Result<(), Error> {
    if !start.is_finite() || !stop.is_finite() {
        return Err(Error::input(
            codes::BAD_TIME_RANGE,
            format!("--start {start} --stop {stop}: times must be finite numbers of seconds"),
            None,
        ));
    }
    if stop <= start {
        return Err(Error::input(
            codes::BAD_TIME_RANGE,
            format!("--stop {stop} is not after --start {start}"),
            Some("give a stop time greater than the start time (both in seconds)".into()),
        ));
    }
    Ok(())
}

/// Whether a TOML file is an experiment (it has an `[experiment]` table).
fn is_experiment(file: &std::path::Path) -> bool {
    std::fs::read_to_string(file)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .is_some_and(|t| t.contains_key("experiment"))
}

/// A reference-values file (it has a `[reference]` table and no `[experiment]`).
fn is_reference(file: &std::path::Path) -> bool {
    std::fs::read_to_string(file)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .is_some_and(|t| t.contains_key("reference") && !t.contains_key("experiment"))
}

/// A library file: connectors or components and no `[system]` (nor `[experiment]`).
fn is_library(file: &std::path::Path) -> bool {
    std::fs::read_to_string(file)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .is_some_and(|t| !t.contains_key("system") && (t.contains_key("components") || t.contains_key("connectors")))
}

fn check_positive(flag: &str, v: f64) -> Result<(), Error> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::input(
            codes::BAD_SETTING,
            format!("{flag} {v}: must be a positive finite number"),
            None,
        ))
    }
}

/// The `--list-vars` table: name, kind, unit and doc in aligned columns.
fn list_variables(model: &kirchhoff::Model, pattern: Option<&str>) -> Result<String, Error> {
    let mut rows = model.variables();
    if let Some(pat) = pattern {
        let g = glob::Pattern::new(pat)
            .map_err(|e| Error::input(codes::NO_MATCH, format!("`{pat}` is not a valid pattern: {e}"), None))?;
        rows.retain(|r| g.matches(&r.name));
        if rows.is_empty() {
            return Err(Error::input(
                codes::NO_MATCH,
                format!("the pattern `{pat}` matches no name of the model"),
                Some("run --list-vars without a pattern to see every name".into()),
            ));
        }
    }
    let w_name = rows.iter().map(|r| r.name.len()).max().unwrap_or(0).max(4);
    let w_unit = rows.iter().map(|r| r.unit.chars().count()).max().unwrap_or(0).max(4);
    let mut s = format!("{:w_name$}  {:10}  {:w_unit$}  doc\n", "name", "kind", "unit");
    for r in &rows {
        let unit = if r.unit.is_empty() { "1" } else { r.unit.as_str() };
        let line = format!(
            "{:w_name$}  {:10}  {:w_unit$}  {}",
            r.name,
            r.kind.as_str(),
            unit,
            r.doc
        );
        s.push_str(line.trim_end());
        s.push('\n');
    }
    Ok(s)
}

fn write_reference(session: &Session, files: &[PathBuf], output: Option<&std::path::Path>) -> Result<(), Error> {
    let text = kirchhoff::library_reference_files(files, session.registry())?;
    match output {
        Some(path) => kirchhoff::atomic_write(path, text.as_bytes()).map_err(|e| write_error(path, e)),
        None => {
            print!("{text}");
            Ok(())
        }
    }
}

/// `kirchhoff test`: one line per case on stdout in file and case order, the report,
/// then the summary; failures make the exit status 1 through a `regress::E105` error.
fn run_tests(
    cli: &Cli,
    paths: &[PathBuf],
    bless: bool,
    case: &Option<String>,
    report: &std::path::Path,
    threads: Option<usize>,
) -> Result<(), Error> {
    use kirchhoff::regression;
    if threads == Some(0) {
        return Err(Error::input(
            codes::BAD_SETTING,
            "--threads 0: give at least one thread",
            None,
        ));
    }
    let paths = if paths.is_empty() {
        vec![PathBuf::from(".")]
    } else {
        paths.to_vec()
    };
    let options = regression::TestOptions {
        bless,
        threads,
        case: case.clone(),
        color: std::io::stderr().is_terminal(),
    };
    let summary = regression::run_tests(&paths, &options)?;
    for o in &summary.outcomes {
        println!("{}", regression::report::case_line(o));
    }
    // A case that did not run shows its whole diagnostic, which one line cannot hold; missing
    // references, the usual state of new cases, get one hint for all.
    let mut unrecorded = 0;
    for o in &summary.outcomes {
        match &o.error {
            Some(e) if e.codes().contains(&codes::REF_MISSING) => unrecorded += 1,
            Some(e) => eprintln!("\n{}:\n{e}", o.label()),
            None => {}
        }
    }
    if unrecorded > 0 {
        let shown: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        eprintln!(
            "{unrecorded} case{} without reference results: record them with `kirchhoff test {} --bless`, \
             review and commit them",
            if unrecorded == 1 { "" } else { "s" },
            shown.join(" ")
        );
    }
    let written = if bless {
        None
    } else {
        Some(regression::report::write_report(report, &summary)?)
    };
    let line = regression::report::summary_line(&summary);
    if !cli.quiet {
        match &written {
            Some(p) => println!("{line}; report: {}", p.display()),
            None => println!("{line}"),
        }
    }
    if summary.ok() {
        return Ok(());
    }
    let failed = summary.count(|s| matches!(s, regression::Status::Failed | regression::Status::Error));
    Err(Error::input(
        codes::REGRESSION,
        format!("{failed} of {} cases did not pass", summary.outcomes.len()),
        Some(if bless {
            "a case that does not run is not blessed; fix it and bless again".to_string()
        } else {
            "read the report; once a change is intended, bless it with `kirchhoff test PATH --bless`".to_string()
        }),
    ))
}

/// What `run_experiment` does: run an experiment file (whole or one shard), or merge shards.
enum Job<'a> {
    Run(&'a std::path::Path),
    Merge(&'a [PathBuf]),
}

fn run_experiment(
    cli: &Cli,
    session: &mut Session,
    job: Job<'_>,
    out: &std::path::Path,
    settings: &kirchhoff::ExperimentSettings,
) -> Result<(), Error> {
    use kirchhoff::experiment::ProgressEvent;
    // Settings are checked before the model is compiled, so a typo fails at once.
    if let Some(r) = settings.rtol {
        check_positive("--rtol", r)?;
    }
    if settings.threads == Some(0) {
        return Err(Error::input(
            codes::BAD_SETTING,
            "--threads 0: give at least one thread",
            None,
        ));
    }
    if settings.checkpoint_every == Some(0) {
        return Err(Error::input(
            codes::BAD_SETTING,
            "--checkpoint-every 0: give at least one entry",
            None,
        ));
    }
    let bar = indicatif::ProgressBar::hidden();
    if !cli.quiet && std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        bar.set_style(
            indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
                .expect("the template is valid")
                .progress_chars("=> "),
        );
    }
    let progress = |ev: &ProgressEvent| match ev {
        ProgressEvent::Step(s) => {
            if bar.is_hidden() {
                tracing::info!("{s}");
            } else {
                bar.set_message(s.clone());
            }
        }
        ProgressEvent::Runs {
            phase,
            case,
            ambient_C,
            done,
            total,
        } => {
            bar.set_length(*total as u64);
            bar.set_position(*done as u64);
            bar.set_message(format!("{phase} {case} at {ambient_C} °C"));
        }
    };
    let run = match job {
        Job::Run(file) => session.run_experiment_with(file, out, settings, Some(&progress)),
        Job::Merge(shards) => session.merge_shards(shards, out, settings, Some(&progress)),
    };
    print_warnings(session);
    let summary = run?;
    bar.finish_and_clear();
    if let Some(shard) = settings.shard {
        let entries: usize = summary.results.matrix_entries.iter().map(|m| m.entries).sum();
        // Single runs and exhaustive schedules, its share of the other independent work.
        let runs: usize = summary.results.shard_runs.iter().map(|(_, n)| n).sum();
        eprintln!(
            "{}: shard {shard}, {entries} cost-matrix entries and {runs} runs in {:.1} s, in {}; assemble all shards with `kirchhoff merge DIR... --out OUT`",
            summary.name,
            summary.wall.as_secs_f64(),
            out.display()
        );
        return Ok(());
    }
    let matrices = &summary.results.matrix_entries;
    let (entries, grid): (usize, usize) = matrices
        .iter()
        .map(|m| (m.entries, m.grid_entries))
        .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    let evaluated = if matrices.is_empty() {
        String::new()
    } else {
        format!(
            " ({entries} of {grid} cost-matrix entries, {:.1} %)",
            100.0 * entries as f64 / grid.max(1) as f64
        )
    };
    eprintln!(
        "{}: {} runs, {} DP solutions{evaluated} in {:.1} s; results in {}",
        summary.name,
        summary.runs,
        summary.dp_solutions,
        summary.wall.as_secs_f64(),
        out.display()
    );
    Ok(())
}
