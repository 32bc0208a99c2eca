//! A small DP study on the real EV model (`tests/experiments/mini_dp.toml`: two
//! 300 s stages at −7 °C, two heat levels, a coarse grid) through the library
//! API, end to end: baselines, cost matrix, backward and forward passes,
//! re-simulation and the output directory. Its rounded KPI table is
//! snapshotted so that model or solver changes that move the study show up in
//! review.

use kirchhoff::experiment::{parse_experiment, run_experiment, ModelBackend, RunOptions};
use kirchhoff::sim::Method;
use kirchhoff::Session;
use std::path::Path;

const EXPERIMENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments/mini_dp.toml");

#[test]
fn mini_dp_study_on_the_ev_model() {
    let text = std::fs::read_to_string(EXPERIMENT).expect("experiment file");
    let exp = parse_experiment(0, &text).expect("experiment parses");
    let mut session = Session::new();
    let model = session
        .compile_file(exp.system_path(Path::new(EXPERIMENT)))
        .expect("EV model compiles");
    let opts = exp.solver.sim_options();
    assert_eq!(opts.method, Method::Esdirk34);
    let backend = ModelBackend::new(model.compiled(), &exp, opts).expect("names bind");
    let out = std::env::temp_dir().join(format!("kirchhoff-mini-dp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let results = run_experiment(&exp, &backend, &RunOptions::new(&out)).expect("study runs");

    // Every output is there, the manifest last.
    for f in [
        "kpis.csv",
        "kpis.md",
        "schedules.csv",
        "report.md",
        "reconstruction.csv",
        "manifest.json",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    // The DP's predicted cost is close to what its continuous re-simulation gives. Not equal:
    // the stage-wise prediction starts the heater core and the HTC volumes from the
    // no-heating profile (the paper's Sec. 5.1 rule), which is the reconstruction gap of the
    // paper's Fig. 19; with the supply-limited cabin it is 1.5 % for two heated stages here.
    assert_eq!(results.dp.len(), 3);
    for d in &results.dp {
        assert!(
            (d.predicted_cost - d.resimulated_cost).abs() < 0.025 * d.resimulated_cost.abs(),
            "{}: J predicted {} vs re-simulated {}",
            d.weights,
            d.predicted_cost,
            d.resimulated_cost
        );
    }
    // `[report] compare`: each DP row's change against the named cases, from the KPIs above.
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    let none = results.runs.iter().find(|r| r.case == "none").expect("none");
    let battery = results
        .runs
        .iter()
        .find(|r| r.weights == "Battery R")
        .expect("Battery R");
    let range = exp.kpi_index("range_km").expect("range KPI");
    let change = (battery.kpis[range] / none.kpis[range] - 1.0) * 100.0;
    assert!(
        report.contains("| weights | range_km vs none | mean_cabin_C vs full |")
            && report.contains(&format!("| Battery R | {change:+.1} % |")),
        "{report}"
    );
    let kpis = std::fs::read_to_string(out.join("kpis.md")).expect("kpis.md");
    let schedules = std::fs::read_to_string(out.join("schedules.csv")).expect("schedules.csv");
    let mut settings = insta::Settings::clone_current();
    settings.set_prepend_module_to_snapshot(false);
    settings.bind(|| insta::assert_snapshot!("mini_dp_study", format!("{kpis}\n{schedules}")));

    // Pruning (the default) evaluates fewer entries than the full grid (`prune = false`) and
    // gives byte-identical KPIs, schedules and reconstruction.
    let m = &results.matrix_entries[0];
    assert!(m.pruned && m.entries < m.grid_entries, "{m:?}");
    let full_exp =
        parse_experiment(0, &text.replace("[case.dp]\n", "[case.dp]\nprune = false\n")).expect("experiment parses");
    let full_out = out.with_extension("full");
    let _ = std::fs::remove_dir_all(&full_out);
    let full = run_experiment(&full_exp, &backend, &RunOptions::new(&full_out)).expect("study runs");
    let f = &full.matrix_entries[0];
    assert!(!f.pruned && f.entries == m.grid_entries, "{f:?}");
    for file in ["kpis.csv", "schedules.csv", "reconstruction.csv"] {
        let read = |d: &Path| std::fs::read(d.join(file)).expect("output file");
        assert!(
            read(&out) == read(&full_out),
            "{file} differs between the pruned and the full grid"
        );
    }
    assert_eq!(results.dp, full.dp);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&full_out);
}
