//! Human-readable outputs: `kpis.md`, `report.md` (KPI rows, beside reference values where
//! the experiment declares a reference file; the recommended schedule by thirds; headline
//! changes against the baselines) and the SVG plots.

use std::fmt::Write;

use crate::error::ExperimentError;
use crate::plot::{line_chart, panels, steps, Line};
use crate::runner::{amb_tag, file_stem, DpRecord, Results, RunRecord};
use crate::schema::{Experiment, Strategy};
use crate::schema::{Reference, ReferenceKpis};

fn r1(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "–".into()
    }
}

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{x:+.1} %")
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

/// `kpis.md`: every run, rounded for reading.
pub fn kpis_md(results: &Results) -> String {
    let mut s = String::from(
        "| case | strategy | weights | T_amb (°C) | energy (Wh/km) | range (km) | mean cabin (°C) | final battery (°C) | final SOC |\n\
         |---|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in &results.runs {
        let k = &r.kpis;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.3} |",
            r.case,
            r.strategy,
            r.weights,
            r1(r.ambient_C),
            r1(k.energy_Wh_per_km),
            r1(k.range_km),
            r1(k.mean_cabin_C),
            r1(k.final_battery_C),
            k.final_soc
        );
    }
    s
}

/// Level names of four controls (paper Sec. 5.1: none, low, medium, high).
const LEVELS: [&str; 4] = ["None", "Low", "Medium", "High"];

/// The Table 11 recommendation of a schedule: for the start, middle and end third of the run,
/// the control level nearest to the mean heat request of the third (ties go to the higher level).
/// Levels are named None/Low/Medium/High for four controls, otherwise by their kW value.
pub fn table11_levels(heat_kW: &[f64], stage_s: f64, controls_kW: &[f64]) -> [String; 3] {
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
            format!("{} kW", sorted[best].1)
        }
    };
    [0, 1, 2].map(|i| name(if lens[i] > 0.0 { sums[i] / lens[i] } else { 0.0 }))
}

/// When a schedule first requests heat (`"never"` if it does not) and whether it heats
/// more in its last third than in its first (`"yes"`/`"no"`), by the mean request per third.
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

fn find(results: &Results, a: f64, pred: impl Fn(&RunRecord) -> bool) -> Option<&RunRecord> {
    results.runs.iter().find(|r| (r.ambient_C - a).abs() < 1e-9 && pred(r))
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

/// Relative changes behind the paper's headline claims: range vs no heating, mean cabin
/// temperature vs full heating, and the distance to the comfort target vs full heating.
fn claims(row: (f64, f64), none: (f64, f64), full: (f64, f64), target: f64) -> [f64; 3] {
    let (range, cabin) = row;
    [
        (range / none.0 - 1.0) * 100.0,
        (cabin / full.1 - 1.0) * 100.0,
        ((target - cabin) / (target - full.1) - 1.0) * 100.0,
    ]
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
        "Model `{model_id}`, kirchhoff-experiment {}. KPIs: energy = ∫I·V_OCV dt / D, range = D·E_cap·C_eff(T_battery,end) / ∫I·V_OCV dt (E_cap = {} kWh), mean cabin temperature; D = {}. DP rows are continuous re-simulations of the DP schedules.\n",
        env!("CARGO_PKG_VERSION"),
        exp.kpi.capacity_kWh,
        exp.kpi.distance_km.map_or("the simulated distance".to_string(), |d| format!("{d} km")),
    );
    let reference = exp.reference.as_ref();
    if let Some(rf) = reference.filter(|r| !r.source.is_empty()) {
        let _ = writeln!(s, "Columns `{}`: {}.\n", rf.label, rf.source);
    }
    validation_md(&mut s, results, reference);
    let target = exp.kpi.comfort_target_C;
    for a in ambients(results) {
        let rows_here = reference.filter(|r| r.has_rows(a));
        let _ = writeln!(s, "## Ambient {} °C\n", r1(a));
        s += &table_head(
            &[
                ("row", false, false),
                ("energy (Wh/km)", true, true),
                ("range (km)", true, true),
                ("mean cabin (°C)", true, true),
            ],
            rows_here.map(|rf| rf.label.as_str()),
        );
        for r in results.runs.iter().filter(|r| (r.ambient_C - a).abs() < 1e-9) {
            let key = if r.weights.is_empty() {
                r.strategy.as_str()
            } else {
                r.weights.as_str()
            };
            let label = if r.weights.is_empty() {
                format!("{} ({})", r.case, r.strategy)
            } else {
                r.weights.clone()
            };
            let p = rows_here.and_then(|rf| rf.row(a, key));
            let pv = |f: fn(&ReferenceKpis) -> Option<f64>| Some(p.and_then(f).map_or("–".to_string(), r1));
            s += &table_row(
                &[
                    (label, None),
                    (r1(r.kpis.energy_Wh_per_km), pv(|r| r.energy_Wh_per_km)),
                    (r1(r.kpis.range_km), pv(|r| r.range_km)),
                    (r1(r.kpis.mean_cabin_C), pv(|r| r.mean_cabin_C)),
                ],
                rows_here.is_some(),
            );
        }
        s += "\n";

        let dps: Vec<&DpRecord> = results.dp.iter().filter(|d| (d.ambient_C - a).abs() < 1e-9).collect();
        if dps.is_empty() {
            continue;
        }
        let sched_ref = reference.filter(|r| dps.iter().any(|d| r.schedule(a, &d.weights).is_some()));
        s += "### Recommended control schedule by thirds\n\nLevel nearest to the mean request of each third of the run; the first stage with a request; whether the last third requests more than the first (heating delayed to the end).\n\n";
        s += &table_head(
            &[
                ("weights", false, false),
                ("start", false, false),
                ("middle", false, false),
                ("end", false, false),
                ("heating begins", false, false),
                ("heats later than it starts", false, true),
            ],
            sched_ref.map(|rf| rf.label.as_str()),
        );
        for d in &dps {
            let (stage_s, controls) = dp_settings(exp, &d.case);
            let lv = table11_levels(&d.heat_kW, stage_s, &controls);
            let (begins, later) = heating_timing(&d.heat_kW, stage_s);
            let p = sched_ref.map(|rf| rf.schedule(a, &d.weights).map_or("–".to_string(), |p| p.join(" / ")));
            s += &table_row(
                &[
                    (d.weights.clone(), None),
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

        let none = find(results, a, |r| r.strategy == "none");
        let full = find(results, a, |r| r.strategy == "full");
        if let (Some(none), Some(full)) = (none, full) {
            let kp = |r: &RunRecord| (r.kpis.range_km, r.kpis.mean_cabin_C);
            let prow = |k: &str| {
                rows_here
                    .and_then(|rf| rf.row(a, k))
                    .and_then(|r| Some((r.range_km?, r.mean_cabin_C?)))
            };
            let theirs_known = prow("none").is_some() && prow("full").is_some();
            let _ = write!(
                s,
                "### Headline changes against the baselines\n\nRange vs no heating; mean cabin temperature vs full heating; distance to {target} °C vs full heating (negative = closer){}.\n\n",
                if theirs_known { ", computed the same way for this run and for the reference" } else { "" }
            );
            s += &table_head(
                &[
                    ("weights", false, false),
                    ("range", true, true),
                    ("mean cabin", true, true),
                    ("discomfort", true, true),
                ],
                rows_here.filter(|_| theirs_known).map(|rf| rf.label.as_str()),
            );
            for d in &dps {
                let Some(r) = find(results, a, |r| {
                    r.strategy == "dp" && r.weights == d.weights && r.case == d.case
                }) else {
                    continue;
                };
                let ours = claims(kp(r), kp(none), kp(full), target);
                let theirs = match (prow(&d.weights), prow("none"), prow("full")) {
                    (Some(x), Some(n), Some(f)) => claims(x, n, f, target),
                    _ => [f64::NAN; 3],
                };
                let cell = |i: usize| (pct(ours[i]), Some(pct(theirs[i])));
                s += &table_row(&[(d.weights.clone(), None), cell(0), cell(1), cell(2)], theirs_known);
            }
            if let Some(rf) = reference {
                let notes = rf.notes_at(a);
                if !notes.is_empty() {
                    let _ = write!(s, "\nThe {} states: {}.\n", rf.label, notes.join("; "));
                }
            }
            s += "\n";
        }

        let _ = writeln!(
            s,
            "### DP reconstruction vs continuous re-simulation (Figs. 19–20 analogue)\n\n| weights | schedule (kW) | J predicted | J forward | J re-simulated | max / mean gap per state (K) |\n|---|---|---:|---:|---:|---|"
        );
        for d in &dps {
            let gaps: Vec<String> = d
                .vars
                .iter()
                .enumerate()
                .map(|(j, v)| format!("{v}: {:.2} / {:.2}", d.max_gap_K[j], d.mean_gap_K[j]))
                .collect();
            let sched: Vec<String> = d.heat_kW.iter().map(|q| format!("{q}")).collect();
            let flag = d.infeasible_stage.map_or(String::new(), |k| {
                format!(" (infeasible from stage {k}; padded with 0)")
            });
            let _ = writeln!(
                s,
                "| {} | {}{flag} | {:.4} | {:.4} | {:.4} | {} |",
                d.weights,
                sched.join(", "),
                d.predicted_cost,
                d.forward_cost,
                d.resimulated_cost,
                gaps.join("; ")
            );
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
        "### Exhaustive check: every schedule simulated continuously\n\nJ as the DP's re-simulated cost (Eq. 15 with the Eq. 16 normalisation by the `none` run); gap = J(DP) − J(optimum); DP rank = 1 + the number of schedules strictly cheaper (rank 1 = optimal), with the number of other schedules of exactly the same J. Full list in `exhaustive.csv` (its rank column is the position in the sorted list).\n\n| case | weights | schedules (infeasible) | optimum (kW) | J optimum | DP schedule (kW) | J DP | gap | gap % | DP rank | J min / median / max |\n|---|---|---:|---|---:|---|---:|---:|---:|---:|---|"
    );
    let kw = |v: Vec<f64>| v.iter().map(|q| format!("{q}")).collect::<Vec<_>>().join(", ");
    for e in ex {
        let n = e.ranked.len();
        let infeasible = n - e.costs().len();
        let (opt_kw, opt_j) = e.ranked.first().map_or((String::new(), f64::NAN), |r| {
            (kw(e.heat_kW(&r.controls)), r.cost.unwrap_or(f64::NAN))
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
            "| {} | {} | {n} ({infeasible}) | {opt_kw} | {opt_j:.6} | {} | {:.6} | {gap:.3e} | {gap_pct:.4} | {} of {n} ({ties} tied) | {lo:.4} / {med:.4} / {hi:.4} |",
            e.case,
            e.weights,
            kw(e.heat_kW(&e.dp_controls)),
            e.dp_resimulated_cost,
            e.dp_rank,
        );
    }
    s.push('\n');
}

/// The validation runs (no HVAC, PTC only, discharge capacities), beside the reference's rows
/// of the same strategy and ambient temperature where it gives them.
fn validation_md(s: &mut String, results: &Results, reference: Option<&Reference>) {
    let no_hvac: Vec<&RunRecord> = results.runs.iter().filter(|r| r.strategy == "no_hvac").collect();
    let ptc: Vec<&RunRecord> = results.runs.iter().filter(|r| r.strategy == "ptc_only").collect();
    let cap: Vec<&RunRecord> = results.runs.iter().filter(|r| r.strategy == "capacity").collect();
    if no_hvac.is_empty() && ptc.is_empty() && cap.is_empty() {
        return;
    }
    s.push_str("## Validation runs\n\n");
    if !no_hvac.is_empty() || !ptc.is_empty() {
        let with_ref = reference.filter(|rf| {
            no_hvac
                .iter()
                .chain(&ptc)
                .any(|r| rf.row(r.ambient_C, &r.strategy).is_some())
        });
        s.push_str(&table_head(
            &[
                ("case", false, false),
                ("T_amb (°C)", true, false),
                ("energy (Wh/km)", true, true),
                ("range (km)", true, true),
            ],
            with_ref.map(|rf| rf.label.as_str()),
        ));
        for r in no_hvac.iter().chain(&ptc) {
            let row = with_ref.and_then(|rf| rf.row(r.ambient_C, &r.strategy));
            let pv = |f: fn(&ReferenceKpis) -> Option<f64>| Some(row.and_then(f).map_or("–".to_string(), r1));
            s.push_str(&table_row(
                &[
                    (r.case.clone(), None),
                    (r1(r.ambient_C), None),
                    (r1(r.kpis.energy_Wh_per_km), pv(|k| k.energy_Wh_per_km)),
                    (r1(r.kpis.range_km), pv(|k| k.range_km)),
                ],
                with_ref.is_some(),
            ));
        }
        s.push('\n');
    }
    if !cap.is_empty() {
        let factors: Vec<String> = reference
            .map(|rf| {
                rf.capacity_factor
                    .iter()
                    .map(|(t, c)| format!("{c} at {t} °C"))
                    .collect()
            })
            .unwrap_or_default();
        let compare = match reference {
            Some(rf) if !factors.is_empty() => {
                format!(
                    " (compare the ratios with the {}'s capacity factors: {})",
                    rf.label,
                    factors.join(", ")
                )
            }
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "Discharge capacity{compare}.\n\n| case | T_amb (°C) | charge (A·h) | final battery (°C) |\n|---|---:|---:|---:|"
        );
        for r in &cap {
            let _ = writeln!(
                s,
                "| {} | {} | {:.2} | {} |",
                r.case,
                r1(r.ambient_C),
                r.kpis.charge_Ah,
                r1(r.kpis.final_battery_C)
            );
        }
        s.push('\n');
    }
}

fn dp_settings(exp: &Experiment, case: &str) -> (f64, Vec<f64>) {
    exp.cases
        .iter()
        .find_map(|c| match (&c.strategy, c.name == case) {
            (Strategy::Dp(dp), true) => Some((dp.stage_s, dp.controls_kW.clone())),
            _ => None,
        })
        .unwrap_or((300.0, vec![0.0, 3.33, 6.67, 10.0]))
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
        let (stage_s, controls) = dp_settings(exp, &case);
        // The axis spans the control levels (and zero), whatever the schedules use.
        let control_range = Some(
            controls
                .iter()
                .fold((0.0f64, 0.0f64), |(lo, hi), u| (lo.min(*u), hi.max(*u))),
        );
        let lines: Vec<Line> = recs
            .iter()
            .map(|d| Line {
                label: &d.weights,
                points: steps(
                    &d.heat_kW
                        .iter()
                        .enumerate()
                        .map(|(k, q)| (k as f64 * stage_s, *q))
                        .collect::<Vec<_>>(),
                    t_end,
                ),
                dashed: false,
                colour: None,
            })
            .collect();
        // The control is whatever table `[model] heat_request` binds, so the title names it.
        let control = exp
            .model
            .iter()
            .find(|(role, _)| role == "heat_request")
            .map_or("control", |(_, name)| name.as_str());
        let title = format!("Schedule of {control}, {case} at {} °C", r1(a));
        out.push((
            format!("schedules_{tag}.svg"),
            panels(&title, "time (s)", &format!("{control} (kW)"), &lines, control_range).map_err(err)?,
        ));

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
            out.push((
                format!("profiles_{}_{tag}.svg", file_stem(v)),
                line_chart(&title, "time (s)", "temperature (°C)", &lines).map_err(err)?,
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
                            "{v} re-simulated (gap max {:.2} K, mean {:.2} K)",
                            d.max_gap_K[j], d.mean_gap_K[j]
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
            out.push((
                format!("reconstruction_{}_{tag}.svg", file_stem(&d.weights)),
                line_chart(&title, "time (s)", "temperature (°C)", &lines).map_err(err)?,
            ));
        }
    }
    Ok(out)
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
