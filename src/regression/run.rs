//! Running a case, comparing it with its reference and blessing it.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use kirchhoff_dae::{Diagnostic, Span};
use kirchhoff_syntax::SourceMap;

use super::file::{Case, KpiOf};
use super::results::{self, KpiValue, Series};
use super::tube::{self, Curve, Tolerance, TubeResult};
use crate::{codes, Error, Model, Session, SimOutput, SimSpec};

/// One compared variable.
#[derive(Clone, Debug)]
pub struct VarOutcome {
    pub name: String,
    pub unit: String,
    pub tol: Tolerance,
    pub result: TubeResult,
    /// The reference and the result as `(time, value)` columns, kept for the plot of a
    /// variable that failed (empty for one that passed).
    pub reference: (Vec<f64>, Vec<f64>),
    pub actual: (Vec<f64>, Vec<f64>),
}

/// One compared KPI.
#[derive(Clone, Debug, PartialEq)]
pub struct KpiOutcome {
    pub name: String,
    pub unit: String,
    pub reference: f64,
    pub actual: f64,
    pub tol: f64,
}

impl KpiOutcome {
    pub fn passed(&self) -> bool {
        (self.actual - self.reference).abs() <= self.tol
    }
}

/// The compared event instants.
#[derive(Clone, Debug, PartialEq)]
pub struct EventOutcome {
    pub reference: Vec<f64>,
    pub actual: Vec<f64>,
    pub tol: f64,
}

/// Something that differs from the reference, for the case's line and the report.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    /// The variable, KPI or `events`.
    pub subject: String,
    /// Where it happens (the worst sample of a variable), if at a time.
    pub time: Option<f64>,
    /// The earliest time it is seen (a variable's first sample outside its tube).
    pub first: Option<f64>,
    pub text: String,
    /// How far outside its tolerance, in multiples of it (infinite for a structural difference
    /// such as a missing column).
    pub ratio: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Passed,
    Failed,
    /// The case did not run or its reference could not be read.
    Error,
    /// `--bless` wrote the reference; `changed` if its bytes differ from what was there.
    Blessed {
        changed: bool,
    },
}

/// What became of one case.
#[derive(Debug)]
pub struct CaseOutcome {
    /// The test file.
    pub file: PathBuf,
    /// The case's name (empty for a test file that could not be read).
    pub case: String,
    /// The system file, or the experiment file of an experiment case.
    pub system: PathBuf,
    pub experiment: bool,
    pub status: Status,
    pub vars: Vec<VarOutcome>,
    pub kpis: Vec<KpiOutcome>,
    pub events: Option<EventOutcome>,
    /// Differences from the reference, worst first.
    pub findings: Vec<Finding>,
    pub error: Option<Error>,
    pub wall: Duration,
}

impl CaseOutcome {
    /// A passed outcome with nothing compared yet, filled in as the case runs.
    fn passed(file: &Path, case: &str, system: &Path, experiment: bool) -> Self {
        CaseOutcome {
            file: file.to_path_buf(),
            case: case.to_string(),
            system: system.to_path_buf(),
            experiment,
            status: Status::Passed,
            vars: Vec::new(),
            kpis: Vec::new(),
            events: None,
            findings: Vec::new(),
            error: None,
            wall: Duration::ZERO,
        }
    }

    pub(crate) fn error(file: &Path, case: &str, system: &Path, e: Error, wall: Duration) -> Self {
        CaseOutcome {
            status: Status::Error,
            error: Some(e),
            wall,
            ..CaseOutcome::passed(file, case, system, false)
        }
    }

    /// `FILE::CASE`, or the file alone for a file that could not be read.
    pub fn label(&self) -> String {
        if self.case.is_empty() {
            self.file.display().to_string()
        } else {
            format!("{}::{}", self.file.display(), self.case)
        }
    }
}

/// A case's run: the compared series, the event instants and the KPIs.
pub(crate) struct CaseRun {
    pub series: Series,
    pub tols: Vec<Tolerance>,
    pub events: Vec<f64>,
    pub kpis: Vec<KpiValue>,
}

/// A diagnostic in the test file, for a name the system does not have.
fn name_diag(e: &Error, span: Span, fallback: &str) -> Diagnostic {
    let (code, message, help) = match e {
        Error::Input { code, message, help } => (*code, message.clone(), help.clone()),
        Error::UnknownVariable { name, help, .. } => (
            codes::TEST_UNKNOWN_NAME,
            format!("no variable named `{name}` in the system"),
            help.clone(),
        ),
        other => (fallback, other.to_string(), None),
    };
    // Names the system lacks are this file's problem; bad values keep their own codes.
    let code = if [codes::NO_MATCH, codes::UNKNOWN_VARIABLE, codes::UNKNOWN_PARAMETER].contains(&code) {
        codes::TEST_UNKNOWN_NAME
    } else {
        code
    };
    let mut d = Diagnostic::error(code, message, span);
    d.help = help.or_else(|| Some("`kirchhoff simulate SYSTEM --list-vars` lists the system's names".into()));
    d
}

/// Compiles and simulates a case (`sources` holds the test file, for diagnostics about it).
pub(crate) fn run_case(case: &Case, sources: &SourceMap, color: bool) -> Result<CaseRun, Error> {
    let mut session = Session::new();
    session.set_color(color);
    let model = session.compile_file(&case.system).map_err(|e| {
        Error::input(
            codes::CASE_RUN,
            format!(
                "case `{}`: `{}` does not compile:\n{e}",
                case.name,
                case.system.display()
            ),
            Some("fix the system; a case that does not run is neither compared nor blessed".into()),
        )
    })?;
    let mut p = model.params();
    let mut diags = Vec::new();
    for (name, text, span) in &case.set {
        if let Err(e) = model.set_param_text(&mut p, name, text) {
            diags.push(name_diag(&e, *span, codes::TEST_INVALID));
        }
    }
    let duration = case.stop - case.start;
    let mut names: Vec<String> = Vec::new();
    let mut tols = Vec::new();
    for v in &case.vars {
        // An exact name goes first: `rod.cap[2].T` is a name, not a glob with a class.
        let exact = model.output_indices(std::slice::from_ref(&v.pattern)).is_ok();
        let found = if exact {
            Ok(vec![v.pattern.clone()])
        } else {
            model.expand_vars(std::slice::from_ref(&v.pattern))
        };
        match found {
            Ok(found) => {
                let tol = v.tol.over(case.tol).resolve(duration);
                for n in found {
                    if !names.contains(&n) {
                        names.push(n);
                        tols.push(tol);
                    }
                }
            }
            Err(e) => diags.push(name_diag(&e, v.span, codes::TEST_UNKNOWN_NAME)),
        }
    }
    let mut recorded = names.clone();
    for k in &case.kpis {
        match model.output_indices(std::slice::from_ref(&k.var)) {
            Ok(_) if !recorded.contains(&k.var) => recorded.push(k.var.clone()),
            Ok(_) => {}
            Err(e) => diags.push(name_diag(&e, k.span, codes::TEST_UNKNOWN_NAME)),
        }
    }
    if !diags.is_empty() {
        let rendered = kirchhoff_syntax::render(&diags, sources, color);
        return Err(Error::Diagnostics {
            diagnostics: diags,
            rendered,
        });
    }
    let spec = SimSpec {
        t0: case.start,
        t_end: case.stop,
        interval: Some(case.interval),
        rtol: case.rtol,
        atol_scale: case.atol,
        vars: Some(recorded),
        method: case.method,
        linear_solver: Default::default(),
        strict_domains: false,
        ..SimSpec::default()
    };
    let out = model.simulate_rows(&p, &spec, true).map_err(|e| {
        Error::input(
            codes::CASE_RUN,
            format!("case `{}` does not simulate: {e}", case.name),
            Some("fix the system or the case; a case that does not run is neither compared nor blessed".into()),
        )
    })?;
    let series = series_of(&out, &model, &names)?;
    let kpis = case
        .kpis
        .iter()
        .map(|k| {
            let unit = model.unit_of(&k.var);
            Ok(KpiValue {
                name: k.name.clone(),
                var: k.var.clone(),
                of: k.of.as_str().to_string(),
                unit: kpi_unit(unit, k.of),
                value: kpi(out.time(), out.series(&k.var)?, k.of),
            })
        })
        .collect::<Result<Vec<_>, Error>>()?;
    Ok(CaseRun {
        series,
        tols,
        events: out.event_times().to_vec(),
        kpis,
    })
}

/// The named columns of a run, with their units.
pub(crate) fn series_of(out: &SimOutput, model: &Model, names: &[String]) -> Result<Series, Error> {
    Ok(Series {
        names: names.to_vec(),
        units: names.iter().map(|n| model.unit_of(n).to_string()).collect(),
        time: out.time().to_vec(),
        columns: names
            .iter()
            .map(|n| out.series(n).map(|s| s.to_vec()))
            .collect::<Result<_, _>>()?,
    })
}

fn kpi_unit(unit: &str, of: KpiOf) -> String {
    match (of, unit) {
        (KpiOf::Integral, "") => "s".into(),
        (KpiOf::Integral, u) => format!("{u}*s"),
        (_, u) => u.to_string(),
    }
}

/// One number of a curve (the trapezoidal integral over the samples for `integral` and `mean`).
pub fn kpi(time: &[f64], values: &[f64], of: KpiOf) -> f64 {
    let integral = || {
        time.windows(2)
            .zip(values.windows(2))
            .map(|(t, v)| 0.5 * (v[0] + v[1]) * (t[1] - t[0]))
            .sum::<f64>()
    };
    match of {
        KpiOf::Initial => values.first().copied().unwrap_or(f64::NAN),
        KpiOf::Final => values.last().copied().unwrap_or(f64::NAN),
        KpiOf::Min => values.iter().copied().fold(f64::INFINITY, f64::min),
        KpiOf::Max => values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        KpiOf::Integral => integral(),
        KpiOf::Mean => {
            let span = time.last().unwrap_or(&0.0) - time.first().unwrap_or(&0.0);
            if span > 0.0 {
                integral() / span
            } else {
                values.first().copied().unwrap_or(f64::NAN)
            }
        }
    }
}

/// Numbers for messages: four significant digits.
pub fn g(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let e = x.abs().log10().floor();
    if (-4.0..6.0).contains(&e) {
        let decimals = (3.0 - e).max(0.0) as usize;
        let s = format!("{x:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.3e}")
    }
}

fn with_unit(x: f64, unit: &str) -> String {
    if unit.is_empty() {
        g(x)
    } else {
        format!("{} {unit}", g(x))
    }
}

/// Compares a result with its reference under a tube per column of `actual` (`tols[i]` for
/// column `i`). The findings are sorted worst first.
pub fn compare_series(reference: &Series, actual: &Series, tols: &[Tolerance]) -> (Vec<VarOutcome>, Vec<Finding>) {
    let mut vars = Vec::new();
    let mut findings = Vec::new();
    let structural = |subject: &str, text: String| Finding {
        subject: subject.to_string(),
        time: None,
        first: None,
        text,
        ratio: f64::INFINITY,
    };
    if reference.time.is_empty() || actual.time.is_empty() {
        findings.push(structural("time", "no samples to compare".into()));
        return (vars, findings);
    }
    let (r0, r1) = (reference.time[0], *reference.time.last().unwrap());
    let (a0, a1) = (actual.time[0], *actual.time.last().unwrap());
    let slack = 1e-9 * (r1 - r0).abs().max(1.0);
    if (r0 - a0).abs() > slack || (r1 - a1).abs() > slack {
        findings.push(structural(
            "time",
            format!(
                "the run covers {} s to {} s, the reference {} s to {} s",
                g(a0),
                g(a1),
                g(r0),
                g(r1)
            ),
        ));
    }
    for n in &reference.names {
        if actual.column(n).is_none() {
            findings.push(structural(
                n,
                "is in the reference but no longer compared; bless to drop it".into(),
            ));
        }
    }
    for (i, name) in actual.names.iter().enumerate() {
        let unit = &actual.units[i];
        let Some(j) = reference.column(name) else {
            findings.push(structural(name, "is not in the reference; bless to record it".into()));
            continue;
        };
        if &reference.units[j] != unit {
            findings.push(structural(
                name,
                format!("has the unit `{unit}`, the reference `{}`", reference.units[j]),
            ));
            continue;
        }
        let tol = tols[i];
        let rc = Curve {
            time: &reference.time,
            values: &reference.columns[j],
        };
        let ac = Curve {
            time: &actual.time,
            values: &actual.columns[i],
        };
        let result = tube::compare(rc, ac, &tol);
        let keep = !result.passed();
        if let (Some(first), Some(worst)) = (result.first, result.worst) {
            findings.push(Finding {
                subject: name.clone(),
                time: Some(worst.time),
                first: Some(first.time),
                text: format!(
                    "{} outside its tube at t = {} s (tube ±{}; {}x the tolerance); first at t = {} s, {} of {} samples outside",
                    with_unit(worst.excess, unit),
                    g(worst.time),
                    with_unit(result.value_tol, unit),
                    g(result.worst_ratio()),
                    g(first.time),
                    result.outside,
                    actual.time.len()
                ),
                ratio: result.worst_ratio(),
            });
        }
        vars.push(VarOutcome {
            name: name.clone(),
            unit: unit.clone(),
            tol,
            result,
            reference: if keep {
                (reference.time.clone(), reference.columns[j].clone())
            } else {
                Default::default()
            },
            actual: if keep {
                (actual.time.clone(), actual.columns[i].clone())
            } else {
                Default::default()
            },
        });
    }
    sort_findings(&mut findings);
    (vars, findings)
}

/// Worst first; among equals, the earliest.
fn sort_findings(f: &mut [Finding]) {
    f.sort_by(|a, b| {
        b.ratio.total_cmp(&a.ratio).then(
            a.first
                .unwrap_or(f64::INFINITY)
                .total_cmp(&b.first.unwrap_or(f64::INFINITY)),
        )
    });
}

/// The event instants compared pairwise in order, each within `tol` seconds.
pub fn compare_events(reference: &[f64], actual: &[f64], tol: f64) -> Option<Finding> {
    let n = reference.len().min(actual.len());
    for i in 0..n {
        let d = (actual[i] - reference[i]).abs();
        if d > tol {
            return Some(Finding {
                subject: "events".into(),
                time: Some(reference[i]),
                first: Some(reference[i].min(actual[i])),
                text: format!(
                    "event {} at t = {} s, the reference's at {} s ({} s apart, tolerance {} s)",
                    i + 1,
                    g(actual[i]),
                    g(reference[i]),
                    g(d),
                    g(tol)
                ),
                ratio: d / tol.max(f64::MIN_POSITIVE),
            });
        }
    }
    (reference.len() != actual.len()).then(|| {
        let at = reference.get(n).or(actual.get(n)).copied();
        Finding {
            subject: "events".into(),
            time: at,
            first: at,
            text: format!(
                "{} events, the reference has {}; the first unmatched one at t = {} s",
                actual.len(),
                reference.len(),
                g(at.unwrap_or(f64::NAN))
            ),
            ratio: f64::INFINITY,
        }
    })
}

/// Runs a case and compares it with its reference, or blesses it.
pub(crate) fn check_case(case: &Case, file: &Path, sources: &SourceMap, bless: bool, color: bool) -> CaseOutcome {
    let t = Instant::now();
    if let Some(exp) = &case.experiment {
        return check_experiment_case(case, exp, file, bless, t);
    }
    let run = match run_case(case, sources, color) {
        Ok(r) => r,
        Err(e) => return CaseOutcome::error(file, &case.name, &case.system, e, t.elapsed()),
    };
    let mut outcome = CaseOutcome::passed(file, &case.name, &case.system, false);
    if bless {
        match bless_case(case, &run) {
            Ok(changed) => outcome.status = Status::Blessed { changed },
            Err(e) => {
                outcome.status = Status::Error;
                outcome.error = Some(e);
            }
        }
        outcome.wall = t.elapsed();
        return outcome;
    }
    if let Err(e) = compare_case(case, &run, &mut outcome) {
        outcome.status = Status::Error;
        outcome.error = Some(e);
    } else if !outcome.findings.is_empty() {
        outcome.status = Status::Failed;
    }
    outcome.wall = t.elapsed();
    outcome
}

fn compare_case(case: &Case, run: &CaseRun, outcome: &mut CaseOutcome) -> Result<(), Error> {
    let reference = results::read_series(&case.reference)?;
    let (vars, mut findings) = compare_series(&reference, &run.series, &run.tols);
    outcome.vars = vars;
    let tol = case.tol.resolve(case.stop - case.start);
    if case.events {
        let r = results::read_events(&case.events_file())?;
        findings.extend(compare_events(&r, &run.events, tol.time));
        outcome.events = Some(EventOutcome {
            reference: r,
            actual: run.events.clone(),
            tol: tol.time,
        });
    }
    if !case.kpis.is_empty() {
        let r = results::read_kpis(&case.kpis_file())?;
        for (spec, k) in case.kpis.iter().zip(&run.kpis) {
            let Some(rk) = r.iter().find(|x| x.name == k.name) else {
                findings.push(Finding {
                    subject: format!("KPI {}", k.name),
                    time: None,
                    first: None,
                    text: "is not in the reference; bless to record it".into(),
                    ratio: f64::INFINITY,
                });
                continue;
            };
            let allowed = spec
                .abs
                .unwrap_or(tol.abs)
                .max(spec.rel.unwrap_or(tol.rel) * rk.value.abs());
            let o = KpiOutcome {
                name: k.name.clone(),
                unit: k.unit.clone(),
                reference: rk.value,
                actual: k.value,
                tol: allowed,
            };
            if rk.var != k.var || rk.of != k.of || rk.unit != k.unit {
                findings.push(Finding {
                    subject: format!("KPI {}", k.name),
                    time: None,
                    first: None,
                    text: format!(
                        "is the {} of `{}` [{}], the reference's the {} of `{}` [{}]; bless to update it",
                        k.of, k.var, k.unit, rk.of, rk.var, rk.unit
                    ),
                    ratio: f64::INFINITY,
                });
            } else if !o.passed() {
                let d = (o.actual - o.reference).abs();
                findings.push(Finding {
                    subject: format!("KPI {}", k.name),
                    time: None,
                    first: None,
                    text: format!(
                        "{} against the reference's {} (off by {}, tolerance {})",
                        with_unit(o.actual, &o.unit),
                        with_unit(o.reference, &o.unit),
                        with_unit(d, &o.unit),
                        with_unit(o.tol, &o.unit)
                    ),
                    ratio: d / o.tol.max(f64::MIN_POSITIVE),
                });
            }
            outcome.kpis.push(o);
        }
    }
    sort_findings(&mut findings);
    outcome.findings = findings;
    Ok(())
}

/// Writes a case's reference files, each atomically; a file the case no longer declares
/// (events, KPIs) is removed. Returns whether any byte changed.
fn bless_case(case: &Case, run: &CaseRun) -> Result<bool, Error> {
    let mut files: Vec<(PathBuf, Option<String>)> =
        vec![(case.reference.clone(), Some(results::series_csv(&run.series)))];
    files.push((
        case.events_file(),
        case.events.then(|| results::events_csv(&run.events)),
    ));
    files.push((
        case.kpis_file(),
        (!case.kpis.is_empty()).then(|| results::kpis_csv(&run.kpis)),
    ));
    let mut changed = false;
    for (path, text) in files {
        let old = std::fs::read_to_string(&path).ok();
        match text {
            Some(text) if old.as_deref() != Some(text.as_str()) => {
                crate::atomic_write(&path, text.as_bytes())
                    .map_err(|e| Error::Io(format!("cannot write `{}`: {e}", path.display())))?;
                changed = true;
            }
            None if old.is_some() => {
                std::fs::remove_file(&path)
                    .map_err(|e| Error::Io(format!("cannot remove `{}`: {e}", path.display())))?;
                changed = true;
            }
            _ => {}
        }
    }
    Ok(changed)
}

/// A CSV table of text cells (an experiment's `kpis.csv`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// The cells of a CSV line; a quoted cell may hold commas and doubled quotes.
fn split_csv(line: &str) -> Vec<String> {
    let mut cells = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                cells.last_mut().unwrap().push('"');
            }
            ('"', _) => quoted = !quoted,
            (',', false) => cells.push(String::new()),
            (c, _) => cells.last_mut().unwrap().push(c),
        }
    }
    cells
}

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn number(cell: &str) -> Option<f64> {
    cell.trim().parse::<f64>().ok().filter(|x| x.is_finite())
}

pub fn parse_table(text: &str) -> Table {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty()).map(split_csv);
    Table {
        header: lines.next().unwrap_or_default(),
        rows: lines.collect(),
    }
}

/// The table as CSV with its numbers rounded like the series references.
pub fn table_csv(t: &Table) -> String {
    let line = |cells: &[String]| {
        cells
            .iter()
            .map(|c| match number(c) {
                Some(x) => format!("{}", results::round(x)),
                None => csv_cell(c),
            })
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut s = line(&t.header) + "\n";
    for r in &t.rows {
        s += &(line(r) + "\n");
    }
    s
}

/// A row's name: its cells up to and including the first number (for an experiment's KPI
/// table: case, strategy, weights and ambient temperature).
fn row_label(row: &[String]) -> String {
    let mut parts = Vec::new();
    for c in row {
        if !c.is_empty() {
            parts.push(c.as_str());
        }
        if number(c).is_some() {
            break;
        }
    }
    parts.join("/")
}

/// Compares two tables cell by cell: text equal, numbers within `max(abs, rel · |reference|)`.
pub fn compare_tables(reference: &Table, actual: &Table, tol: &Tolerance) -> (Vec<KpiOutcome>, Vec<Finding>) {
    let structural = |subject: String, text: String| Finding {
        subject,
        time: None,
        first: None,
        text,
        ratio: f64::INFINITY,
    };
    let mut kpis = Vec::new();
    let mut findings = Vec::new();
    if reference.header != actual.header {
        findings.push(structural(
            "columns".into(),
            format!(
                "are `{}`, the reference's `{}`",
                actual.header.join(","),
                reference.header.join(",")
            ),
        ));
        return (kpis, findings);
    }
    if reference.rows.len() != actual.rows.len() {
        findings.push(structural(
            "rows".into(),
            format!("{} rows, the reference has {}", actual.rows.len(), reference.rows.len()),
        ));
    }
    for (r, a) in reference.rows.iter().zip(&actual.rows) {
        let label = row_label(r);
        for ((column, rc), ac) in reference.header.iter().zip(r).zip(a) {
            match (number(rc), number(ac)) {
                (Some(x), Some(y)) => {
                    let o = KpiOutcome {
                        name: format!("{label} {column}"),
                        unit: String::new(),
                        reference: x,
                        actual: y,
                        tol: tol.abs.max(tol.rel * x.abs()),
                    };
                    if !o.passed() {
                        let d = (y - x).abs();
                        findings.push(Finding {
                            subject: o.name.clone(),
                            time: None,
                            first: None,
                            text: format!(
                                "{} against the reference's {} (off by {}, tolerance {})",
                                g(y),
                                g(x),
                                g(d),
                                g(o.tol)
                            ),
                            ratio: d / o.tol.max(f64::MIN_POSITIVE),
                        });
                    }
                    kpis.push(o);
                }
                _ if rc.trim() == ac.trim() => {}
                _ => findings.push(structural(
                    format!("{label} {column}"),
                    format!("is `{ac}`, the reference's `{rc}`"),
                )),
            }
        }
    }
    sort_findings(&mut findings);
    (kpis, findings)
}

/// Runs an experiment into a temporary directory and returns its KPI table.
fn run_experiment_table(case: &Case, exp: &Path) -> Result<Table, Error> {
    let out = std::env::temp_dir().join(format!(
        "kirchhoff-test-{}-{}-{}",
        std::process::id(),
        case.name,
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    // The cases already run in parallel, so each experiment keeps to one thread.
    let settings = crate::ExperimentSettings {
        threads: Some(1),
        ..Default::default()
    };
    let run = Session::new().run_experiment(exp, &out, &settings);
    let text = std::fs::read_to_string(out.join("kpis.csv"));
    let _ = std::fs::remove_dir_all(&out);
    run.map_err(|e| {
        Error::input(
            codes::CASE_RUN,
            format!(
                // The codes go on the first line too, which is all the one-line summary shows.
                "case `{}`: the experiment `{}` does not run ({}):\n{e}",
                case.name,
                exp.display(),
                e.codes().join(", ")
            ),
            Some("fix the experiment; a case that does not run is neither compared nor blessed".into()),
        )
    })?;
    let text = text.map_err(|e| Error::Io(format!("the experiment wrote no kpis.csv: {e}")))?;
    Ok(parse_table(&text))
}

fn check_experiment_case(case: &Case, exp: &Path, file: &Path, bless: bool, t: Instant) -> CaseOutcome {
    let table = match run_experiment_table(case, exp) {
        Ok(x) => x,
        Err(e) => {
            let mut o = CaseOutcome::error(file, &case.name, exp, e, t.elapsed());
            o.experiment = true;
            return o;
        }
    };
    let mut outcome = CaseOutcome::passed(file, &case.name, exp, true);
    let text = table_csv(&table);
    if bless {
        let old = std::fs::read_to_string(&case.reference).ok();
        let changed = old.as_deref() != Some(text.as_str());
        let written = if changed {
            crate::atomic_write(&case.reference, text.as_bytes())
                .map_err(|e| Error::Io(format!("cannot write `{}`: {e}", case.reference.display())))
        } else {
            Ok(())
        };
        match written {
            Ok(()) => outcome.status = Status::Blessed { changed },
            Err(e) => {
                outcome.status = Status::Error;
                outcome.error = Some(e);
            }
        }
    } else {
        match std::fs::read_to_string(&case.reference) {
            Ok(r) => {
                let tol = case.tol.resolve(1.0);
                let (kpis, findings) = compare_tables(&parse_table(&r), &parse_table(&text), &tol);
                outcome.kpis = kpis;
                if !findings.is_empty() {
                    outcome.status = Status::Failed;
                }
                outcome.findings = findings;
            }
            Err(e) => {
                outcome.status = Status::Error;
                outcome.error = Some(if e.kind() == std::io::ErrorKind::NotFound {
                    Error::input(
                        codes::REF_MISSING,
                        format!("no reference results `{}`", case.reference.display()),
                        Some("record them with `kirchhoff test FILE.test.toml --bless` and commit them".into()),
                    )
                } else {
                    Error::input(
                        codes::REF_BAD,
                        format!("cannot read `{}`: {e}", case.reference.display()),
                        None,
                    )
                });
            }
        }
    }
    outcome.wall = t.elapsed();
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kpis_of_a_curve() {
        let t = [0.0, 1.0, 2.0, 2.0, 4.0];
        let v = [0.0, 2.0, 2.0, 4.0, 4.0];
        assert_eq!(kpi(&t, &v, KpiOf::Initial), 0.0);
        assert_eq!(kpi(&t, &v, KpiOf::Final), 4.0);
        assert_eq!(kpi(&t, &v, KpiOf::Max), 4.0);
        // 1 (ramp) + 2 (flat) + 0 (the step's zero-width row pair) + 8.
        assert!((kpi(&t, &v, KpiOf::Integral) - 11.0).abs() < 1e-12);
        assert!((kpi(&t, &v, KpiOf::Mean) - 2.75).abs() < 1e-12);
    }

    #[test]
    fn tables_compare_text_exactly_and_numbers_within_tolerance() {
        assert_eq!(split_csv("a,\"b, \"\"c\"\"\",,1.5"), ["a", "b, \"c\"", "", "1.5"]);
        let r = parse_table("case,ambient_C,E\nx,-7,100\n\"y, z\",5,200\n");
        let tol = Tolerance {
            rel: 1e-3,
            abs: 1e-6,
            time: 0.0,
        };
        let (kpis, findings) = compare_tables(
            &r,
            &parse_table("case,ambient_C,E\nx,-7,100.05\n\"y, z\",5,200\n"),
            &tol,
        );
        assert_eq!(kpis.len(), 4);
        assert!(findings.is_empty(), "{findings:?}");
        let (_, findings) = compare_tables(&r, &parse_table("case,ambient_C,E\nx,-7,100.2\n\"y, z\",5,200\n"), &tol);
        assert_eq!(findings.len(), 1);
        assert_eq!(findings[0].subject, "x/-7 E");
        assert!((findings[0].ratio - 2.0).abs() < 1e-6, "{findings:?}");
        let (_, findings) = compare_tables(&r, &parse_table("case,ambient_C,E\nw,-7,100\n"), &tol);
        assert_eq!(findings.len(), 2, "a row fewer and a changed name: {findings:?}");
        assert!(findings.iter().all(|f| f.ratio.is_infinite()));
        assert_eq!(table_csv(&r), "case,ambient_C,E\nx,-7,100\n\"y, z\",5,200\n");
    }
}
