//! What `kirchhoff test` shows: one line per case, and a Markdown report with an SVG plot of
//! every variable that left its tube (the reference, the tube and the result above; below,
//! their difference from the reference, where a small deviation is visible).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use kirchhoff_experiment::plot::{stacked, Line};

use super::run::{g, CaseOutcome, Status, VarOutcome};
use super::tube::{self, Curve};
use super::TestSummary;
use crate::{codes, Error};

/// `ok`, `FAIL`, `ERROR` or `blessed`, padded to one width.
fn word(s: Status) -> &'static str {
    match s {
        Status::Passed => "ok     ",
        Status::Failed => "FAIL   ",
        Status::Error => "ERROR  ",
        Status::Blessed { changed: true } => "blessed",
        Status::Blessed { changed: false } => "same   ",
    }
}

/// The one line of a case: its status and label, then what passed or the worst finding.
pub fn case_line(o: &CaseOutcome) -> String {
    let label = o.label();
    let detail = match o.status {
        Status::Passed => {
            let mut parts = Vec::new();
            if !o.vars.is_empty() || o.kpis.is_empty() {
                parts.push(plural(o.vars.len(), "variable"));
            }
            if let Some(e) = &o.events {
                parts.push(plural(e.actual.len(), "event"));
            }
            if !o.kpis.is_empty() {
                parts.push(plural(o.kpis.len(), "KPI"));
            }
            format!("{} within tolerance", parts.join(", "))
        }
        Status::Failed => {
            let w = &o.findings[0];
            let more = match o.findings.len() {
                1 => String::new(),
                n => format!(" (+{} more)", n - 1),
            };
            format!("{}: {}{more}", w.subject, w.text)
        }
        Status::Error => o
            .error
            .as_ref()
            .map(|e| e.to_string().lines().next().unwrap_or_default().to_string())
            .unwrap_or_default(),
        Status::Blessed { changed: true } => "reference written".into(),
        Status::Blessed { changed: false } => "reference unchanged".into(),
    };
    format!("{} {label}  {detail} ({:.2} s)", word(o.status), o.wall.as_secs_f64())
}

fn plural(n: usize, what: &str) -> String {
    if n == 1 {
        format!("1 {what}")
    } else {
        format!("{n} {what}s")
    }
}

/// The summary line: counts and the wall time.
pub fn summary_line(s: &TestSummary) -> String {
    let n = s.outcomes.len();
    let blessed = s.count(|x| matches!(x, Status::Blessed { .. }));
    let errors = s.count(|x| *x == Status::Error);
    if blessed > 0 {
        let changed = s.count(|x| *x == Status::Blessed { changed: true });
        return format!(
            "{}: {blessed} blessed ({changed} changed), {errors} not run, in {:.2} s",
            plural(n, "case"),
            s.wall.as_secs_f64()
        );
    }
    format!(
        "{}: {} passed, {} failed, {errors} errors, in {:.2} s",
        plural(n, "case"),
        s.count(|x| *x == Status::Passed),
        s.count(|x| *x == Status::Failed),
        s.wall.as_secs_f64()
    )
}

/// A file-name-safe form of a name.
fn safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The directory of a case's plots, below the report's directory.
fn plot_dir(o: &CaseOutcome) -> PathBuf {
    let stem = o
        .file
        .file_name()
        .map(|n| n.to_string_lossy().trim_end_matches(".test.toml").to_string())
        .unwrap_or_default();
    PathBuf::from("plots").join(format!("{}__{}", safe(&stem), safe(&o.case)))
}

/// The SVG of a variable that left its tube.
pub fn plot_var(title: &str, v: &VarOutcome) -> Result<String, Error> {
    let rc = Curve {
        time: &v.reference.0,
        values: &v.reference.1,
    };
    let mut times: Vec<f64> = v.reference.0.iter().chain(&v.actual.0).copied().collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let band: Vec<(f64, f64, f64)> = times
        .iter()
        .map(|&t| {
            let (lo, hi) = tube::bounds(rc, v.result.value_tol, v.tol.time, t);
            (t, lo, hi)
        })
        .collect();
    let pts = |c: &(Vec<f64>, Vec<f64>)| -> Vec<(f64, f64)> { c.0.iter().copied().zip(c.1.iter().copied()).collect() };
    let line = |label: &'static str, points: Vec<(f64, f64)>, dashed: bool, colour: usize| Line {
        label,
        points,
        dashed,
        colour: Some(colour),
    };
    let values = vec![
        line("tube (lower)", band.iter().map(|b| (b.0, b.1)).collect(), true, 11),
        line("tube (upper)", band.iter().map(|b| (b.0, b.2)).collect(), true, 11),
        line("reference", pts(&v.reference), false, 10),
        line("result", pts(&v.actual), false, 3),
    ];
    let diff = |t: f64, x: f64| x - tube::at(rc, t);
    let deviation = vec![
        line(
            "tube (lower)",
            band.iter().map(|b| (b.0, diff(b.0, b.1))).collect(),
            true,
            11,
        ),
        line(
            "tube (upper)",
            band.iter().map(|b| (b.0, diff(b.0, b.2))).collect(),
            true,
            11,
        ),
        line(
            "result",
            v.actual
                .0
                .iter()
                .zip(&v.actual.1)
                .map(|(&t, &x)| (t, diff(t, x)))
                .collect(),
            false,
            3,
        ),
    ];
    let unit = if v.unit.is_empty() {
        String::new()
    } else {
        format!(" [{}]", v.unit)
    };
    let groups = vec![
        (format!("{}{unit}", v.name), values),
        (format!("minus the reference{unit}"), deviation),
    ];
    stacked(title, "time (s)", &groups).map_err(|e| Error::input(codes::IO, format!("cannot draw the plot: {e}"), None))
}

fn write(path: &Path, text: &str) -> Result<(), Error> {
    crate::atomic_write(path, text.as_bytes()).map_err(|e| Error::Io(format!("cannot write `{}`: {e}", path.display())))
}

/// Writes `DIR/report.md` and the plots of the failing variables in `DIR/plots/` (plots of an
/// earlier report are removed first); the report is written last. Returns its path.
pub fn write_report(dir: &Path, s: &TestSummary) -> Result<PathBuf, Error> {
    let plots = dir.join("plots");
    if plots.is_dir() {
        std::fs::remove_dir_all(&plots).map_err(|e| Error::Io(format!("cannot clear `{}`: {e}", plots.display())))?;
    }
    let mut md = String::from("# Regression report\n\n");
    let _ = writeln!(md, "`kirchhoff test`: {}.\n", summary_line(s));
    md.push_str("| case | result | worst | at t [s] | deviation / tolerance |\n| --- | --- | --- | --- | --- |\n");
    for o in &s.outcomes {
        let (subject, at, excess) = match o.findings.first() {
            Some(f) if o.status == Status::Failed => (
                format!("`{}`", f.subject),
                f.time.map(g).unwrap_or_default(),
                if f.ratio.is_finite() {
                    format!("{}x", g(f.ratio))
                } else {
                    "structural".into()
                },
            ),
            _ => Default::default(),
        };
        let _ = writeln!(
            md,
            "| `{}` | {} | {subject} | {at} | {excess} |",
            o.label(),
            word(o.status).trim()
        );
    }
    for o in s
        .outcomes
        .iter()
        .filter(|o| matches!(o.status, Status::Failed | Status::Error))
    {
        let _ = writeln!(md, "\n## {} `{}`\n", word(o.status).trim(), o.label());
        if let Some(e) = &o.error {
            let _ = writeln!(md, "```text\n{}\n```", e.to_string().trim_end());
            continue;
        }
        let kind = if o.experiment { "Experiment" } else { "System" };
        let _ = writeln!(md, "{kind} `{}`.\n", o.system.display());
        // The worst differences; an experiment's table can hold a hundred more.
        const LISTED: usize = 12;
        for f in o.findings.iter().take(LISTED) {
            let _ = writeln!(md, "- `{}` {}", f.subject, f.text);
        }
        if o.findings.len() > LISTED {
            let _ = writeln!(md, "- and {} more", o.findings.len() - LISTED);
        }
        if let Some(first) = o
            .findings
            .iter()
            .filter(|f| f.first.is_some())
            .min_by(|a, b| a.first.unwrap().total_cmp(&b.first.unwrap()))
        {
            let _ = writeln!(
                md,
                "\nFirst difference: `{}` at t = {} s.",
                first.subject,
                g(first.first.unwrap())
            );
        }
        let failing: Vec<&VarOutcome> = o.vars.iter().filter(|v| !v.result.passed()).collect();
        if !failing.is_empty() {
            md.push_str(
                "\n| variable | tube ± | time tube [s] | samples outside | first at t [s] | worst at t [s] | worst excess (deviation / tolerance) |\n\
                 | --- | --- | --- | --- | --- | --- | --- |\n",
            );
            for v in &failing {
                let (first, worst) = (v.result.first.unwrap(), v.result.worst.unwrap());
                let u = if v.unit.is_empty() {
                    String::new()
                } else {
                    format!(" {}", v.unit)
                };
                let _ = writeln!(
                    md,
                    "| `{}` | {}{u} | {} | {} | {} | {} | {}{u} ({}x) |",
                    v.name,
                    g(v.result.value_tol),
                    g(v.tol.time),
                    v.result.outside,
                    g(first.time),
                    g(worst.time),
                    g(worst.excess),
                    g(v.result.worst_ratio())
                );
            }
            md.push('\n');
            for v in failing {
                let rel = plot_dir(o).join(format!("{}.svg", safe(&v.name)));
                let svg = plot_var(&format!("{}: {}", o.case, v.name), v)?;
                write(&dir.join(&rel), &svg)?;
                let _ = writeln!(md, "![{} against its tube]({})\n", v.name, rel.display());
            }
        }
        if !o.kpis.is_empty() {
            // An experiment's table has a KPI per cell; only the differing ones are listed.
            let many = o.kpis.len() > 20;
            md.push_str("\n| KPI | reference | result | tolerance | |\n| --- | --- | --- | --- | --- |\n");
            for k in o.kpis.iter().filter(|k| !many || !k.passed()) {
                let _ = writeln!(
                    md,
                    "| `{}`{} | {} | {} | ±{} | {} |",
                    k.name,
                    if k.unit.is_empty() {
                        String::new()
                    } else {
                        format!(" [{}]", k.unit)
                    },
                    g(k.reference),
                    g(k.actual),
                    g(k.tol),
                    if k.passed() { "ok" } else { "**differs**" }
                );
            }
        }
        if let Some(e) = &o.events {
            let _ = writeln!(
                md,
                "\nEvents: {} in the run, {} in the reference (each within ±{} s).",
                e.actual.len(),
                e.reference.len(),
                g(e.tol)
            );
        }
    }
    md.push_str(
        "\nBless the new results as references with `kirchhoff test PATH --bless` once the change is intended.\n",
    );
    let path = dir.join("report.md");
    write(&path, &md)?;
    Ok(path)
}
