//! The `kirchhoff` command-line interface. Only this binary prints; the
//! library returns values and diagnostics.

use clap::{Parser, Subcommand, ValueEnum};
use kirchhoff::{Error, Method, Session, SimSpec};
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
enum MethodArg {
    Bdf,
    Esdirk34,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a system: counts of equations, states, algebraics and events.
    Check { file: PathBuf },
    /// Print a stage of the compiled system as text.
    Flatten {
        file: PathBuf,
        #[arg(long, value_enum, default_value = "flat")]
        emit: Emit,
    },
    /// Simulate a system and write the results as CSV.
    Simulate {
        file: PathBuf,
        /// End time in seconds.
        #[arg(long)]
        stop: f64,
        /// Start time in seconds.
        #[arg(long, default_value_t = 0.0)]
        start: f64,
        /// Parameter values, `name=value` in SI units (repeatable).
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Comma-separated variables to record (default: all).
        #[arg(long, value_delimiter = ',')]
        vars: Option<Vec<String>>,
        /// Output interval in seconds (default: every solver step).
        #[arg(long)]
        interval: Option<f64>,
        /// Relative tolerance.
        #[arg(long, default_value_t = 1e-6)]
        rtol: f64,
        /// Absolute tolerance as a fraction of each variable's nominal value.
        #[arg(long, default_value_t = 1e-6)]
        atol: f64,
        #[arg(long, value_enum, default_value = "bdf")]
        method: MethodArg,
        /// Output file (default: standard output).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Run an experiment (baselines, schedules, dynamic programming) and write its report.
    Run {
        file: PathBuf,
        /// Output directory; results appear there only when complete.
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: all CPUs).
        #[arg(long)]
        threads: Option<usize>,
        /// Relative tolerance of every simulation (default: the experiment's `[solver]`).
        #[arg(long)]
        rtol: Option<f64>,
        /// Integration method (default: the experiment's `[solver]`, else BDF).
        #[arg(long, value_enum)]
        method: Option<MethodArg>,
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
    let filter = tracing_subscriber::EnvFilter::try_from_env("KIRCHHOFF_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(format!("{level},diffsol=warn")));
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
            vars,
            interval,
            rtol,
            atol,
            method,
            output,
        } => {
            let model = session.compile_file(file)?;
            print_warnings(session);
            let mut p = model.params();
            for s in set {
                let (name, value) = s
                    .split_once('=')
                    .ok_or_else(|| Error::Io(format!("--set expects NAME=VALUE, got `{s}`")))?;
                let value: f64 = value
                    .trim()
                    .parse()
                    .map_err(|_| Error::Io(format!("--set {name}: `{value}` is not a number")))?;
                p.set(name.trim(), value)?;
            }
            let spec = SimSpec {
                t0: *start,
                t_end: *stop,
                interval: *interval,
                rtol: *rtol,
                atol_scale: *atol,
                vars: vars.clone(),
                method: match method {
                    MethodArg::Bdf => Method::Bdf,
                    MethodArg::Esdirk34 => Method::Esdirk34,
                },
            };
            let out = model.simulate(&p, &spec)?;
            let csv = out.to_csv(&model);
            match output {
                Some(path) => kirchhoff::atomic_write(path, csv.as_bytes())
                    .map_err(|e| Error::Io(format!("cannot write `{}`: {e}", path.display())))?,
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
        } => run_experiment(cli, session, file, out, *threads, *rtol, *method),
        Command::Doc { files, output } => write_reference(session, files, output.as_deref()),
    }
}

fn write_reference(session: &Session, files: &[PathBuf], output: Option<&std::path::Path>) -> Result<(), Error> {
    let text = kirchhoff::library_reference_files(files, session.registry())?;
    match output {
        Some(path) => kirchhoff::atomic_write(path, text.as_bytes())
            .map_err(|e| Error::Io(format!("cannot write `{}`: {e}", path.display()))),
        None => {
            print!("{text}");
            Ok(())
        }
    }
}

fn run_experiment(
    cli: &Cli,
    session: &mut Session,
    file: &std::path::Path,
    out: &std::path::Path,
    threads: Option<usize>,
    rtol: Option<f64>,
    method: Option<MethodArg>,
) -> Result<(), Error> {
    use kirchhoff::experiment::{parse_experiment, run_experiment, ModelBackend, ProgressEvent, RunOptions};
    let text =
        std::fs::read_to_string(file).map_err(|e| Error::Io(format!("cannot read `{}`: {e}", file.display())))?;
    let mut sources = kirchhoff::syntax::SourceMap::new();
    let id = sources.add(file.to_path_buf(), text.clone());
    let exp = parse_experiment(id, &text).map_err(|diagnostics| {
        let rendered = kirchhoff::syntax::render(&diagnostics, &sources, std::io::stderr().is_terminal());
        Error::Diagnostics { diagnostics, rendered }
    })?;
    let system = exp.system_path(file);
    let t = Instant::now();
    let model = session.compile_file(&system)?;
    print_warnings(session);
    tracing::info!(
        "compiled {} in {:.1} ms",
        system.display(),
        t.elapsed().as_secs_f64() * 1e3
    );
    // Command-line settings override the experiment's `[solver]`.
    let mut opts = exp.solver.sim_options();
    if let Some(r) = rtol {
        opts.rtol = r;
    }
    match method {
        Some(MethodArg::Esdirk34) => opts.method = Method::Esdirk34,
        Some(MethodArg::Bdf) => opts.method = Method::Bdf,
        None => {}
    }
    let backend = ModelBackend::new(model.compiled(), &exp.model, opts).map_err(|e| Error::Io(e.to_string()))?;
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
    let mut options = RunOptions::new(out);
    options.threads = threads;
    options.progress = Some(&progress);
    let system_text = std::fs::read_to_string(&system).unwrap_or_default();
    options.inputs = vec![
        (
            file.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "experiment.toml".into()),
            text,
        ),
        ("system.toml".into(), system_text),
    ];
    let t = Instant::now();
    let results = run_experiment(&exp, &backend, &options).map_err(|e| Error::Io(e.to_string()))?;
    bar.finish_and_clear();
    eprintln!(
        "{}: {} runs, {} DP solutions in {:.1} s; results in {}",
        exp.name,
        results.runs.len(),
        results.dp.len(),
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
