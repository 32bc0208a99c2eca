//! Human-readable outputs: `kpis.md`, `report.md` (KPI rows, beside reference values where
//! the experiment declares a reference file; the recommended schedule by thirds; headline
//! changes against the baselines) and the SVG plots.

use std::fmt::Write;

use crate::error::ExperimentError;
use crate::plot::{line_chart, panels, steps, Line};
use crate::runner::{amb_tag, file_stem, DpRecord, Results, RunRecord};
use crate::schema::Reference;
use crate::schema::{ControlTarget, Experiment, Kpi, Normalise, Strategy};

fn r1(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "–".into()
    }
}

/// A Markdown table column: its title, whether it is right-aligned, and whether a reference
/// column follows it when the table shows reference values.
type Col<'a> = (&'a str, bool, bool);

/// The header and rule of a table of `cols`; with `label`, each column that has one is
/// followed by a reference column titled `label` and aligned like it.
fn table_head(cols: &[Col], label: Option<&str>) -> String {
    let mut titles = Vec::new();
    let mut rules = Vec::new();
    for &(title, right, has_ref) in cols {
        let rule = if right { "---:" } else { "---" };
        titles.push(title);
        rules.push(rule);
        if let (Some(l), true) = (label, has_ref) {
            titles.push(l);
            rules.push(rule);
        }
    }
    format!("| {} |\n|{}|\n", titles.join(" | "), rules.join("|"))
}

/// A table row: each cell, followed by its reference cell where there is one and the table
/// shows reference values (`with_ref`).
fn table_row(cells: &[(String, Option<String>)], with_ref: bool) -> String {
    let mut out = Vec::new();
    for (ours, theirs) in cells {
        out.push(ours.as_str());
        if let (true, Some(t)) = (with_ref, theirs) {
            out.push(t.as_str());
        }
    }
    format!("| {} |\n", out.join(" | "))
}

fn fmt_digits(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "–".into()
    }
}

/// A KPI's column title: its name and unit.
fn kpi_title(k: &Kpi) -> String {
    format!("{}{}", k.name, k.unit.suffix())
}

/// `kpis.md`: every run and every KPI, rounded to each KPI's `digits`.
pub fn kpis_md(exp: &Experiment, results: &Results) -> String {
    let mut s = String::from("| case | strategy | weights | T_amb (°C) |");
    let mut rule = String::from("|---|---|---|---:|");
    for k in &exp.kpis {
        let _ = write!(s, " {} |", kpi_title(k));
        rule += "---:|";
    }
    let _ = writeln!(s, "\n{rule}");
    for r in &results.runs {
        let _ = write!(
            s,
            "| {} | {} | {} | {} |",
            r.case,
            r.strategy,
            r.weights,
            r1(r.ambient_C)
        );
        for (k, v) in exp.kpis.iter().zip(&r.kpis) {
            let _ = write!(s, " {} |", fmt_digits(*v, k.digits));
        }
        s.push('\n');
    }
    s
}

/// Level names of four controls (paper Sec. 5.1: none, low, medium, high).
const LEVELS: [&str; 4] = ["None", "Low", "Medium", "High"];

/// The recommendation of a schedule by thirds (the paper's Table 11): for the start, middle
/// and end third of the run, the level nearest to the mean value of one control over the third
/// (ties go to the higher level). Four levels are named None/Low/Medium/High, other counts by
/// their value and `unit`.
pub fn table11_levels(heat_kW: &[f64], stage_s: f64, controls_kW: &[f64], unit: &str) -> [String; 3] {
    let n = heat_kW.len();
    let t_end = n as f64 * stage_s;
    let mut sums = [0.0f64; 3];
    let mut lens = [0.0f64; 3];
    for (k, q) in heat_kW.iter().enumerate() {
        // A stage may straddle a third boundary; split its duration exactly.
        let (a, b) = (k as f64 * stage_s, (k + 1) as f64 * stage_s);
        for third in 0..3 {
            let (lo, hi) = (third as f64 * t_end / 3.0, (third + 1) as f64 * t_end / 3.0);
            let overlap = (b.min(hi) - a.max(lo)).max(0.0);
            sums[third] += q * overlap;
            lens[third] += overlap;
        }
    }
    let mut sorted: Vec<(usize, f64)> = controls_kW.iter().copied().enumerate().collect();
    sorted.sort_by(|x, y| x.1.total_cmp(&y.1));
    let name = |mean: f64| -> String {
        let mut best = 0;
        for (i, (_, u)) in sorted.iter().enumerate() {
            if (mean - u).abs() <= (mean - sorted[best].1).abs() + 1e-9 {
                best = i;
            }
        }
        if sorted.len() == 4 {
            LEVELS[best].to_string()
        } else {
            format!("{} {unit}", sorted[best].1).trim_end().to_string()
        }
    };
    [0, 1, 2].map(|i| name(if lens[i] > 0.0 { sums[i] / lens[i] } else { 0.0 }))
}

/// When a schedule first sets a control above zero (`"never"` if it does not) and whether it
/// sets more in its last third than in its first (`"yes"`/`"no"`), by the sum per third.
pub fn heating_timing(heat_kW: &[f64], stage_s: f64) -> (String, &'static str) {
    let begins = heat_kW
        .iter()
        .position(|q| *q > 1e-9)
        .map_or("never".to_string(), |k| format!("{:.0} s", k as f64 * stage_s));
    let n = heat_kW.len();
    let third = |i: usize| -> f64 {
        let (lo, hi) = (i * n / 3, (i + 1) * n / 3);
        heat_kW[lo..hi.max(lo + 1).min(n)].iter().sum::<f64>()
    };
    let later = if n >= 3 && third(2) > third(0) + 1e-9 {
        "yes"
    } else {
        "no"
    };
    (begins, later)
}

fn ambients(results: &Results) -> Vec<f64> {
    let mut v: Vec<f64> = Vec::new();
    for r in &results.runs {
        if !v.iter().any(|a| (a - r.ambient_C).abs() < 1e-9) {
            v.push(r.ambient_C);
        }
    }
    v
}

fn normalise_text(n: &Normalise) -> String {
    match n {
        Normalise::Baseline => "by the DP baseline's whole run".into(),
        Normalise::By(x) => format!("by {x} (SI)"),
        Normalise::None => "none".into(),
    }
}

/// The experiment's definitions: constants, KPIs, cost terms and controls, as declared.
fn definitions_md(s: &mut String, exp: &Experiment) {
    s.push_str("## Definitions\n\n");
    if !exp.constants.names.is_empty() {
        let c: Vec<String> = exp
            .constants
            .names
            .iter()
            .zip(&exp.constants.values)
            .zip(&exp.constants.dims)
            .map(|((n, v), d)| {
                if d.is_none() {
                    format!("`{n}` = {v}")
                } else {
                    format!("`{n}` = {v} {}", kirchhoff_syntax::units::si_text(*d))
                }
            })
            .collect();
        let _ = writeln!(s, "Constants (SI): {}.\n", c.join(", "));
    }
    s.push_str("| KPI | unit | formula | meaning |\n|---|---|---|---|\n");
    for k in &exp.kpis {
        let _ = writeln!(
            s,
            "| {} | {} | `{}` | {} |",
            k.name,
            k.unit.text,
            k.formula.text,
            k.doc.as_deref().unwrap_or("")
        );
    }
    s.push('\n');
    if !exp.costs.is_empty() {
        s.push_str("| cost term | unit | formula | normalised | meaning |\n|---|---|---|---|---|\n");
        for c in &exp.costs {
            let _ = writeln!(
                s,
                "| {}{} | {} | `{}` | {} | {} |",
                c.name,
                if c.terminal { " (terminal)" } else { "" },
                c.unit.text,
                c.formula.text,
                normalise_text(&c.normalise),
                c.doc.as_deref().unwrap_or("")
            );
        }
        s.push('\n');
    }
    if !exp.controls.is_empty() {
        s.push_str("| control | sets | unit | default |\n|---|---|---|---:|\n");
        for c in &exp.controls {
            let target = match &c.target {
                ControlTarget::Table(t) => format!("time table `{t}`"),
                ControlTarget::Param(p) => format!("parameter `{p}`"),
            };
            let _ = writeln!(s, "| {} | {target} | {} | {} |", c.name, c.unit.text, c.default);
        }
        s.push('\n');
    }
    if !exp.constraints.is_empty() {
        s.push_str("| path constraint | condition | meaning |\n|---|---|---|\n");
        for c in &exp.constraints {
            let _ = writeln!(
                s,
                "| {} | `{}` | {} |",
                c.name,
                c.formula.text,
                c.doc.as_deref().unwrap_or("")
            );
        }
        s.push_str("\nA DP stage that breaks a path constraint is infeasible.\n\n");
    }
}

/// `report.md`.
pub fn report_md(exp: &Experiment, model_id: &str, results: &Results) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", exp.name);
    if let Some(doc) = &exp.doc {
        let _ = writeln!(s, "{doc}\n");
    }
    let _ = writeln!(
        s,
        "Model `{model_id}`, kirchhoff-experiment {}. DP rows are continuous re-simulations of the DP schedules.\n",
        env!("CARGO_PKG_VERSION"),
    );
    definitions_md(&mut s, exp);
    let reference = exp.reference.as_ref();
    if let Some(rf) = reference.filter(|r| !r.source.is_empty()) {
        let _ = writeln!(s, "Columns `{}`: {}.\n", rf.label, rf.source);
    }
    let shown: Vec<usize> = exp.report.kpis.iter().filter_map(|n| exp.kpi_index(n)).collect();
    for a in ambients(results) {
        let rows_here = reference.filter(|r| r.has_rows(a));
        let _ = writeln!(s, "## Ambient {} °C\n", r1(a));
        let titles: Vec<String> = shown.iter().map(|&i| kpi_title(&exp.kpis[i])).collect();
        let mut cols: Vec<Col> = vec![("row", false, false)];
        cols.extend(titles.iter().map(|t| (t.as_str(), true, true)));
        s += &table_head(&cols, rows_here.map(|rf| rf.label.as_str()));
        for r in results.runs.iter().filter(|r| (r.ambient_C - a).abs() < 1e-9) {
            let key = if r.weights.is_empty() {
                r.case.as_str()
            } else {
                r.weights.as_str()
            };
            let label = if r.weights.is_empty() {
                r.case.clone()
            } else {
                format!("{} ({})", r.weights, r.case)
            };
            let p = rows_here.and_then(|rf| rf.row(a, key));
            let mut cells = vec![(label, None)];
            for &i in &shown {
                let k = &exp.kpis[i];
                let theirs = p.and_then(|p| p.value(&k.name));
                cells.push((
                    fmt_digits(r.kpis[i], k.digits),
                    Some(theirs.map_or("–".to_string(), |v| fmt_digits(v, k.digits))),
                ));
            }
            s += &table_row(&cells, rows_here.is_some());
        }
        if !exp.constraints.is_empty() {
            let broken: Vec<String> = results
                .runs
                .iter()
                .filter(|r| (r.ambient_C - a).abs() < 1e-9)
                .filter_map(|r| {
                    let names: Vec<&str> = exp
                        .constraints
                        .iter()
                        .zip(&r.constraints)
                        .filter(|(_, met)| !**met)
                        .map(|(c, _)| c.name.as_str())
                        .collect();
                    let row = if r.weights.is_empty() {
                        r.case.clone()
                    } else {
                        format!("{} ({})", r.weights, r.case)
                    };
                    (!names.is_empty()).then(|| format!("{row}: {}", names.join(", ")))
                })
                .collect();
            if broken.is_empty() {
                s += "\nEvery run meets every path constraint.\n";
            } else {
                let _ = write!(s, "\nRuns that break a path constraint: {}.\n", broken.join("; "));
            }
        }
        if let Some(rf) = reference {
            let notes = rf.notes_at(a);
            if !notes.is_empty() {
                let _ = write!(s, "\nThe {} states: {}.\n", rf.label, notes.join("; "));
            }
        }
        s += "\n";

        let dps: Vec<&DpRecord> = results.dp.iter().filter(|d| (d.ambient_C - a).abs() < 1e-9).collect();
        if dps.is_empty() {
            capacity_md(&mut s, exp, results, a, reference);
            continue;
        }
        let sched_ref = reference.filter(|r| dps.iter().any(|d| r.schedule(a, &d.weights).is_some()));
        for (j, ctl) in exp.controls.iter().enumerate() {
            let levels_j = |d: &DpRecord| dp_levels(exp, &d.case, j);
            if dps.iter().all(|d| levels_j(d).1.len() < 2) {
                continue;
            }
            let _ = write!(
                s,
                "### Recommended `{}` schedule by thirds\n\nLevel nearest to the mean value of each third of the run; the first stage where it is above zero; whether the last third sets more than the first (delayed to the end).\n\n",
                ctl.name
            );
            s += &table_head(
                &[
                    ("weights", false, false),
                    ("start", false, false),
                    ("middle", false, false),
                    ("end", false, false),
                    ("begins", false, false),
                    ("later than it starts", false, true),
                ],
                sched_ref.map(|rf| rf.label.as_str()),
            );
            for d in &dps {
                let (stage_s, levels) = levels_j(d);
                let col: Vec<f64> = d.values.iter().map(|v| v[j]).collect();
                let lv = table11_levels(&col, stage_s, &levels, &ctl.unit.text);
                let (begins, later) = heating_timing(&col, stage_s);
                let p = sched_ref.map(|rf| rf.schedule(a, &d.weights).map_or("–".to_string(), |p| p.join(" / ")));
                s += &table_row(
                    &[
                        (dp_row_label(&dps, d), None),
                        (lv[0].to_string(), None),
                        (lv[1].to_string(), None),
                        (lv[2].to_string(), None),
                        (begins.to_string(), None),
                        (later.to_string(), p),
                    ],
                    sched_ref.is_some(),
                );
            }
            s += "\n";
        }

        let units: Vec<String> = exp.controls.iter().map(|c| c.unit.text.clone()).collect();
        compare_md(&mut s, exp, results, &dps, a, rows_here);
        let _ = writeln!(
            s,
            "### DP reconstruction vs continuous re-simulation (Figs. 19–20 analogue)\n\nSchedule per stage (controls {} in {}, separated by `/`); gaps in each state's unit.\n\n| weights | schedule | J predicted | J forward | J re-simulated | max / mean gap per state |\n|---|---|---:|---:|---:|---|",
            exp.controls.iter().map(|c| format!("`{}`", c.name)).collect::<Vec<_>>().join(", "),
            units.join(", ")
        );
        for d in &dps {
            let gaps: Vec<String> = d
                .vars
                .iter()
                .enumerate()
                .map(|(j, v)| format!("{v}: {:.2} / {:.2}", d.max_gap[j], d.mean_gap[j]))
                .collect();
            let flag = d.infeasible_stage.map_or(String::new(), |k| {
                format!(" (infeasible from stage {k}; padded with the first control)")
            });
            let _ = writeln!(
                s,
                "| {} | {}{flag} | {:.4} | {:.4} | {:.4} | {} |",
                d.weights,
                schedule_cells(&d.values),
                d.predicted_cost,
                d.forward_cost,
                d.resimulated_cost,
                gaps.join("; ")
            );
        }
        if dps.iter().any(|d| !d.profile_schedules.is_empty()) {
            let _ = writeln!(
                s,
                "\n**Iterated static profile.** Each solution after the first takes its stage-start profile from the previous one's continuous re-simulation (control indices per stage, one schedule per solution).\n\n| weights | solutions | fixed point | schedules |\n|---|---:|---|---|"
            );
            for d in dps.iter().filter(|d| !d.profile_schedules.is_empty()) {
                let schedules: Vec<String> = d
                    .profile_schedules
                    .iter()
                    .map(|c| c.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(""))
                    .collect();
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} |",
                    d.weights,
                    d.profile_schedules.len(),
                    if d.profile_converged == Some(true) { "yes" } else { "no" },
                    schedules.join(" → ")
                );
            }
        }
        for m in results.matrix_entries.iter().filter(|m| (m.ambient_C - a).abs() < 1e-9) {
            let (case, n) = (&m.case, m.entries);
            let _ = write!(s, "\nCost matrix of `{case}`: {n} stage simulations");
            if m.pruned {
                let _ = write!(
                    s,
                    " of the full grid's {} ({:.1} %: pruned to the entries reachable from the initial state)",
                    m.grid_entries,
                    100.0 * n as f64 / m.grid_entries.max(1) as f64
                );
            }
            // Shown only when there are any, so a clean study's report stays as it was.
            if m.infeasible > 0 {
                let _ = write!(
                    s,
                    ", {} infeasible (out of range, or failed and counted as infeasible by `on_solver_failure`)",
                    m.infeasible
                );
            }
            s += ".\n";
        }
        s += "\n";
        exhaustive_md(&mut s, results, a);
        capacity_md(&mut s, exp, results, a, reference);
    }
    let plots = plot_names(exp, results);
    if !plots.is_empty() {
        s += "## Plots\n\n";
        for p in plots {
            let _ = writeln!(s, "- [{p}](plots/{p})");
        }
    }
    s
}

/// `[report] compare`: each DP row's KPI against the same KPI of a named case, in %, computed
/// the same way for the reference's rows where it gives both.
fn compare_md(
    s: &mut String,
    exp: &Experiment,
    results: &Results,
    dps: &[&DpRecord],
    a: f64,
    reference: Option<&Reference>,
) {
    if exp.report.compare.is_empty() {
        return;
    }
    let here = |case: &str, weights: &str| {
        results
            .runs
            .iter()
            .find(|r| (r.ambient_C - a).abs() < 1e-9 && r.case == case && r.weights == weights)
    };
    let theirs = |row: &str, kpi: &str| reference.and_then(|rf| rf.row(a, row)).and_then(|r| r.value(kpi));
    let pct = |x: f64, base: f64| {
        let v = (x / base - 1.0) * 100.0;
        if v.is_finite() {
            format!("{v:+.1} %")
        } else {
            "–".into()
        }
    };
    let titles: Vec<String> = exp
        .report
        .compare
        .iter()
        .map(|(k, to)| format!("{k} vs {to}"))
        .collect();
    let with_ref = reference.filter(|_| {
        exp.report
            .compare
            .iter()
            .any(|(k, to)| theirs(to, k).is_some() && dps.iter().any(|d| theirs(&d.weights, k).is_some()))
    });
    s.push_str(
        "### Changes against the compared cases

",
    );
    let mut cols: Vec<Col> = vec![("weights", false, false)];
    cols.extend(titles.iter().map(|t| (t.as_str(), true, true)));
    s.push_str(&table_head(&cols, with_ref.map(|rf| rf.label.as_str())));
    for d in dps {
        let Some(row) = here(&d.case, &d.weights) else { continue };
        // Under a scenario sweep the compared case is the one at the DP row's point.
        let label = exp
            .cases
            .iter()
            .find(|c| c.name == d.case && c.scenario_sweep)
            .and_then(|c| c.swept_from.as_ref().map(|f| c.name[f.len()..].to_string()))
            .unwrap_or_default();
        let mut cells = vec![(dp_row_label(dps, d), None)];
        for (k, to) in &exp.report.compare {
            let (Some(i), Some(base)) = (exp.kpi_index(k), here(&format!("{to}{label}"), "")) else {
                cells.push(("–".into(), Some("–".into())));
                continue;
            };
            let ref_cell = match (theirs(&d.weights, k), theirs(to, k)) {
                (Some(x), Some(b)) => pct(x, b),
                _ => "–".into(),
            };
            cells.push((pct(row.kpis[i], base.kpis[i]), Some(ref_cell)));
        }
        s.push_str(&table_row(&cells, with_ref.is_some()));
    }
    s.push('\n');
}

/// A DP row's label in the tables of one ambient: its weighting, and its case when the
/// ambient has DP rows of several cases (a swept study).
fn dp_row_label(dps: &[&DpRecord], d: &DpRecord) -> String {
    if dps.iter().all(|o| o.case == d.case) {
        d.weights.clone()
    } else {
        format!("{} ({})", d.weights, d.case)
    }
}

/// A schedule for a table cell: stages separated by commas, a stage's controls by `/`.
fn schedule_cells(values: &[Vec<f64>]) -> String {
    values
        .iter()
        .map(|v| v.iter().map(|q| format!("{q}")).collect::<Vec<_>>().join("/"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The exhaustive searches at ambient `a`: true optimum vs the DP schedule.
fn exhaustive_md(s: &mut String, results: &Results, a: f64) {
    let ex: Vec<_> = results
        .exhaustive
        .iter()
        .filter(|e| (e.ambient_C - a).abs() < 1e-9)
        .collect();
    if ex.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "### Exhaustive check: every schedule simulated continuously\n\nJ as the DP's re-simulated cost (Eq. 15 with the DP's normalisation); gap = J(DP) − J(optimum); DP rank = 1 + the number of schedules strictly cheaper (rank 1 = optimal), with the number of other schedules of exactly the same J. Full list in `exhaustive.csv` (its rank column is the position in the sorted list).\n\n| case | weights | schedules (infeasible) | optimum | J optimum | DP schedule | J DP | gap | gap % | DP rank | J min / median / max |\n|---|---|---:|---|---:|---|---:|---:|---:|---:|---|"
    );
    for e in ex {
        let n = e.ranked.len();
        let infeasible = n - e.costs().len();
        let (opt, opt_j) = e.ranked.first().map_or((String::new(), f64::NAN), |r| {
            (schedule_cells(&e.values(&r.controls)), r.cost.unwrap_or(f64::NAN))
        });
        let (gap, gap_pct) = e.gap();
        let (lo, med, hi) = e.distribution();
        let ties = e
            .ranked
            .iter()
            .filter(|r| r.cost.is_some() && r.cost == e.dp_cost && r.controls != e.dp_controls)
            .count();
        let _ = writeln!(
            s,
            "| {} | {} | {n} ({infeasible}) | {opt} | {opt_j:.6} | {} | {:.6} | {gap:.3e} | {gap_pct:.4} | {} of {n} ({ties} tied) | {lo:.4} / {med:.4} / {hi:.4} |",
            e.case,
            e.weights,
            schedule_cells(&e.values(&e.dp_controls)),
            e.dp_resimulated_cost,
            e.dp_rank,
        );
    }
    s.push('\n');
}

/// `[report] capacity`: the runs with their own duration (discharge tests) at ambient `a`,
/// the declared KPI over its nominal value, beside the reference's capacity factors.
fn capacity_md(s: &mut String, exp: &Experiment, results: &Results, a: f64, reference: Option<&Reference>) {
    let Some((kpi, nominal)) = &exp.report.capacity else {
        return;
    };
    let Some(i) = exp.kpi_index(kpi) else { return };
    let runs: Vec<&RunRecord> = results
        .runs
        .iter()
        .filter(|r| (r.ambient_C - a).abs() < 1e-9)
        .filter(|r| exp.cases.iter().any(|c| c.name == r.case && c.duration_s.is_some()))
        .collect();
    if runs.is_empty() {
        return;
    }
    let factors: Vec<String> = reference
        .map(|rf| {
            rf.capacity_factor
                .iter()
                .map(|(t, c)| format!("{c} at {t} °C"))
                .collect()
        })
        .unwrap_or_default();
    let compare = match reference {
        Some(rf) if !factors.is_empty() => format!(
            " (compare the ratios with the {}'s capacity factors: {})",
            rf.label,
            factors.join(", ")
        ),
        _ => String::new(),
    };
    let k = &exp.kpis[i];
    let _ = writeln!(
        s,
        "### Discharge capacity{compare}\n\n| case | {} | ratio to {nominal} |\n|---|---:|---:|",
        kpi_title(k)
    );
    for r in runs {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} |",
            r.case,
            fmt_digits(r.kpis[i], k.digits),
            r.kpis[i] / nominal
        );
    }
    s.push('\n');
}

/// The stage length and the levels of control `j` of the DP case `case`.
fn dp_levels(exp: &Experiment, case: &str, j: usize) -> (f64, Vec<f64>) {
    exp.cases
        .iter()
        .find_map(|c| match (&c.strategy, c.name == case) {
            (Strategy::Dp(dp), true) => Some((dp.stage_s, dp.levels[j].clone())),
            _ => None,
        })
        .unwrap_or((300.0, vec![]))
}

/// Groups of DP records by (case, ambient).
fn dp_groups(results: &Results) -> Vec<(String, f64, Vec<&DpRecord>)> {
    let mut groups: Vec<(String, f64, Vec<&DpRecord>)> = Vec::new();
    for d in &results.dp {
        match groups
            .iter_mut()
            .find(|g| g.0 == d.case && (g.1 - d.ambient_C).abs() < 1e-9)
        {
            Some(g) => g.2.push(d),
            None => groups.push((d.case.clone(), d.ambient_C, vec![d])),
        }
    }
    groups
}

fn plot_names(exp: &Experiment, results: &Results) -> Vec<String> {
    plots(exp, results)
        .map(|p| p.into_iter().map(|(n, _)| n).collect())
        .unwrap_or_default()
}

/// All plots as (file name, SVG): per DP case and ambient the schedules (Figs. 15–16), the
/// state profiles of the baselines and DP re-simulations (Fig. 17), and per weighting the
/// reconstructed vs re-simulated states (Figs. 19–20).
pub fn plots(exp: &Experiment, results: &Results) -> Result<Vec<(String, String)>, ExperimentError> {
    let t_end = exp.scenario.t_end();
    let err = |e: String| ExperimentError::Io {
        path: "plots".into(),
        reason: e,
    };
    let mut out = Vec::new();
    for (case, a, recs) in dp_groups(results) {
        let tag = format!("{}_{}", file_stem(&case), amb_tag(a));
        for (j, ctl) in exp.controls.iter().enumerate() {
            let (stage_s, levels) = dp_levels(exp, &case, j);
            if levels.len() < 2 {
                continue;
            }
            // The axis spans the control levels (and zero), whatever the schedules use.
            let control_range = Some(
                levels
                    .iter()
                    .fold((0.0f64, 0.0f64), |(lo, hi), u| (lo.min(*u), hi.max(*u))),
            );
            let lines: Vec<Line> = recs
                .iter()
                .map(|d| Line {
                    label: &d.weights,
                    points: steps(
                        &d.values
                            .iter()
                            .enumerate()
                            .map(|(k, q)| (k as f64 * stage_s, q[j]))
                            .collect::<Vec<_>>(),
                        t_end,
                    ),
                    dashed: false,
                    colour: None,
                })
                .collect();
            let title = format!("Schedule of {}, {case} at {} °C", ctl.name, r1(a));
            // One control keeps the file name of a single-control study.
            let file = if exp.controls.len() == 1 {
                format!("schedules_{tag}.svg")
            } else {
                format!("schedules_{}_{tag}.svg", file_stem(&ctl.name))
            };
            out.push((
                file,
                panels(
                    &title,
                    "time (s)",
                    &format!("{}{}", ctl.name, ctl.unit.suffix()),
                    &lines,
                    control_range,
                )
                .map_err(err)?,
            ));
        }

        let vars = &recs[0].vars;
        for (j, v) in vars.iter().enumerate() {
            let mut lines: Vec<Line> = Vec::new();
            for p in results.profiles.iter().filter(|p| (p.ambient_C - a).abs() < 1e-9) {
                if lines.iter().any(|l| l.label == p.case) {
                    continue;
                }
                lines.push(Line {
                    label: &p.case,
                    points: p.samples.points(j),
                    dashed: true,
                    // Baselines in black and grey, the DP lines in the palette.
                    colour: Some(10 + lines.len() % 2),
                });
            }
            for (i, d) in recs.iter().enumerate() {
                lines.push(Line {
                    label: &d.weights,
                    points: d.resimulated.points(j),
                    dashed: false,
                    colour: Some(i % 10),
                });
            }
            let title = format!("{v}, {case} at {} °C", r1(a));
            let axis = axis_title(&recs[0].units[j]);
            out.push((
                format!("profiles_{}_{tag}.svg", file_stem(v)),
                line_chart(&title, "time (s)", &axis, &lines).map_err(err)?,
            ));
        }

        for d in &recs {
            let mut lines = Vec::new();
            let names: Vec<(String, String)> = d
                .vars
                .iter()
                .enumerate()
                .map(|(j, v)| {
                    (
                        format!("{v} reconstructed"),
                        format!(
                            "{v} re-simulated (gap max {:.2}, mean {:.2}{})",
                            d.max_gap[j],
                            d.mean_gap[j],
                            d.units[j].suffix()
                        ),
                    )
                })
                .collect();
            // Re-simulated solid in the palette, reconstructed dashed in black on top: the gap
            // is often below a line width, and the dashes keep both visible.
            for (j, (_, sn)) in names.iter().enumerate() {
                lines.push(Line {
                    label: sn,
                    points: d.resimulated.points(j),
                    dashed: false,
                    colour: Some(j),
                });
            }
            for (j, (rn, _)) in names.iter().enumerate() {
                lines.push(Line {
                    label: rn,
                    points: d.reconstructed.points(j),
                    dashed: true,
                    colour: Some(10 + j % 2),
                });
            }
            let title = format!("{}: reconstructed vs re-simulated, {case} at {} °C", d.weights, r1(a));
            // States of different units cannot share an axis; their chart is titled by the first.
            let axis = if d.units.iter().all(|u| u == &d.units[0]) {
                axis_title(&d.units[0])
            } else {
                "value (each state in its unit)".to_string()
            };
            out.push((
                format!("reconstruction_{}_{tag}.svg", file_stem(&d.weights)),
                line_chart(&title, "time (s)", &axis, &lines).map_err(err)?,
            ));
        }
    }
    Ok(out)
}

/// The axis title of a state in `unit`: temperatures say so, other quantities show the unit.
fn axis_title(u: &crate::schema::Unit) -> String {
    if u.dimension == kirchhoff_dae::Dimension::TEMPERATURE {
        format!("temperature{}", u.suffix())
    } else if u.text.is_empty() {
        "value".into()
    } else {
        format!("value{}", u.suffix())
    }
}

#[cfg(test)]
mod tests {
    use super::heating_timing;

    #[test]
    fn heating_timing_names_the_first_stage_and_the_late_pattern() {
        // The paper's Cabin N schedule: nothing until 1200 s, then heating (Figs. 16a, 19a).
        assert_eq!(
            heating_timing(&[0.0, 0.0, 0.0, 0.0, 3.33, 3.33], 300.0),
            ("1200 s".to_string(), "yes")
        );
        // Full heating from the start, stopped by the switch: early, not later.
        assert_eq!(
            heating_timing(&[10.0, 10.0, 10.0, 0.0, 0.0, 0.0], 300.0),
            ("0 s".to_string(), "no")
        );
        assert_eq!(heating_timing(&[0.0; 6], 300.0), ("never".to_string(), "no"));
    }
}
