//! Model regression testing (`kirchhoff test`): cases declared in `*.test.toml` files beside
//! the systems they test, each run and compared with committed reference results under a
//! tube in value and time ([`tube`]), with KPIs and event instants where declared, and a
//! Markdown report with a plot of every variable that left its tube ([`report`]).

pub mod file;
pub mod report;
pub mod results;
pub mod run;
pub mod tube;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rayon::prelude::*;

pub use file::{parse_test_file, Case, KpiOf, TestFile, TolSpec};
pub use run::{compare_events, compare_series, CaseOutcome, Finding, Status};
pub use tube::Tolerance;

use crate::{codes, Error};

/// Settings of a `kirchhoff test` run.
#[derive(Clone, Debug, Default)]
pub struct TestOptions {
    /// Write the references instead of comparing with them.
    pub bless: bool,
    /// Worker threads (default: rayon's, one per CPU).
    pub threads: Option<usize>,
    /// Only cases whose name matches this glob.
    pub case: Option<String>,
    /// Render diagnostics with ANSI colours.
    pub color: bool,
}

/// Every case's outcome, in file order and case order whatever the threads.
#[derive(Debug)]
pub struct TestSummary {
    pub outcomes: Vec<CaseOutcome>,
    pub wall: Duration,
}

impl TestSummary {
    pub fn count(&self, pred: impl Fn(&Status) -> bool) -> usize {
        self.outcomes.iter().filter(|o| pred(&o.status)).count()
    }

    /// Whether every case passed (or was blessed).
    pub fn ok(&self) -> bool {
        self.count(|s| matches!(s, Status::Failed | Status::Error)) == 0
    }
}

/// The test files under `paths`: a file as given, a directory searched for `*.test.toml`
/// (hidden directories and `target` skipped), sorted and without repeats.
pub fn discover(paths: &[PathBuf]) -> Result<Vec<PathBuf>, Error> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_file() {
            if !p.to_string_lossy().ends_with(".test.toml") {
                return Err(Error::input(
                    codes::NO_TESTS,
                    format!("`{}` is not a test file (`NAME.test.toml`)", p.display()),
                    Some(
                        "declare the cases of a system in a `NAME.test.toml` beside it (see docs/testing.md), \
                         and give that file or its directory"
                            .into(),
                    ),
                ));
            }
            out.push(p.clone());
            continue;
        }
        if !p.is_dir() {
            return Err(Error::input(
                codes::IO,
                format!("`{}` is neither a test file nor a directory", p.display()),
                Some("give `*.test.toml` files or directories that hold them".into()),
            ));
        }
        let mut found = Vec::new();
        let mut dirs = vec![p.clone()];
        while let Some(d) = dirs.pop() {
            let entries = std::fs::read_dir(&d)
                .map_err(|e| Error::input(codes::IO, format!("cannot read `{}`: {e}", d.display()), None))?;
            for e in entries.flatten() {
                let path = e.path();
                let name = e.file_name().to_string_lossy().into_owned();
                if path.is_dir() {
                    if !name.starts_with('.') && name != "target" {
                        dirs.push(path);
                    }
                } else if name.ends_with(".test.toml") {
                    // `kirchhoff test .` shows `systems/...`, not `./systems/...`.
                    found.push(path.strip_prefix(".").map(Path::to_path_buf).unwrap_or(path));
                }
            }
        }
        found.sort();
        out.extend(found);
    }
    let mut seen = std::collections::HashSet::new();
    out.retain(|p| seen.insert(std::fs::canonicalize(p).unwrap_or_else(|_| p.clone())));
    if out.is_empty() {
        let shown: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        return Err(Error::input(
            codes::NO_TESTS,
            format!("no test file (`*.test.toml`) under {}", shown.join(", ")),
            Some("declare cases in a `NAME.test.toml` beside the systems (see docs/testing.md)".into()),
        ));
    }
    Ok(out)
}

/// A test file read and parsed, with its source map for diagnostics.
pub fn load(path: &Path, color: bool) -> Result<(TestFile, kirchhoff_syntax::SourceMap), Error> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::input(codes::TEST_TOML, format!("cannot read `{}`: {e}", path.display()), None))?;
    let mut sources = kirchhoff_syntax::SourceMap::new();
    let id = sources.add(path.to_path_buf(), text.clone());
    match parse_test_file(id, path, &text) {
        Ok(f) => Ok((f, sources)),
        Err(diagnostics) => {
            let rendered = kirchhoff_syntax::render(&diagnostics, &sources, color);
            Err(Error::Diagnostics { diagnostics, rendered })
        }
    }
}

/// Runs (or blesses) every case of the test files under `paths`, in parallel; the outcomes
/// come back in file and case order. Fails only when there is nothing to run.
pub fn run_tests(paths: &[PathBuf], options: &TestOptions) -> Result<TestSummary, Error> {
    let started = Instant::now();
    let files = discover(paths)?;
    let filter = match &options.case {
        Some(p) => Some(crate::settings::pattern(p)?),
        None => None,
    };
    enum Job {
        Bad(PathBuf, Error),
        Case(usize, usize),
    }
    let mut loaded = Vec::new();
    let mut jobs = Vec::new();
    for path in &files {
        match load(path, options.color) {
            Ok((f, sources)) => {
                let k = loaded.len();
                for (i, c) in f.cases.iter().enumerate() {
                    if filter.as_ref().is_none_or(|g| g.matches(&c.name)) {
                        jobs.push(Job::Case(k, i));
                    }
                }
                loaded.push((f, sources));
            }
            Err(e) => jobs.push(Job::Bad(path.clone(), e)),
        }
    }
    if jobs.is_empty() {
        return Err(Error::input(
            codes::NO_TESTS,
            format!("no case matches `{}`", options.case.as_deref().unwrap_or_default()),
            Some("`--case` takes a case name or a glob such as `ev_*`".into()),
        ));
    }
    let work = || {
        jobs.into_par_iter()
            .map(|job| match job {
                Job::Bad(path, e) => CaseOutcome::error(&path, "", Path::new(""), e, Duration::ZERO),
                Job::Case(k, i) => {
                    let (f, sources) = &loaded[k];
                    run::check_case(&f.cases[i], &f.path, sources, options.bless, options.color)
                }
            })
            .collect::<Vec<_>>()
    };
    let outcomes = match options.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|e| Error::input(codes::BAD_SETTING, format!("cannot start {n} threads: {e}"), None))?
            .install(work),
        None => work(),
    };
    Ok(TestSummary {
        outcomes,
        wall: started.elapsed(),
    })
}
