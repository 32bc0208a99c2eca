//! Path constraints (`[constraint]`) and the `peak` / `trough` of a variable: on the toy DP,
//! a cap on the battery's peak temperature makes the DP's stages that break it infeasible, so
//! every DP schedule meets it where the unconstrained DP does not, and the constant case that
//! breaks it is reported as breaking it.

#[path = "experiments/harness.rs"]
mod harness;

use kirchhoff::experiment::{parse_experiment, Experiment, Results};

const EXPERIMENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments/toy_dp.toml");

fn run(exp: &Experiment, tag: &str) -> (Results, std::path::PathBuf) {
    harness::run_study(EXPERIMENT, exp, &format!("constraint-{tag}"))
}

fn with_kpis(text: &str) -> String {
    text.replace(
        "[kpi]\n",
        "[kpi]\npeak_battery_C = { expr = \"peak(batt_T)\", unit = \"degC\" }\n\
         trough_battery_C = { expr = \"trough(batt_T)\", unit = \"degC\" }\n",
    )
    .replace(
        "T_target = \"22 degC\"\n",
        "T_target = \"22 degC\"\nT_max = \"5 degC\"\n",
    )
}

#[test]
fn a_peak_temperature_cap_constrains_the_dp() {
    let text = std::fs::read_to_string(EXPERIMENT).expect("experiment file");
    let free = parse_experiment(0, &with_kpis(&text)).expect("parses");
    let capped_text = format!(
        "{}\n[constraint]\nbattery_cap = {{ expr = \"peak(batt_T) <= T_max\", doc = \"no hotter than 5 degC\" }}\n",
        with_kpis(&text)
    );
    let capped = parse_experiment(0, &capped_text).expect("parses");
    let (free_r, _) = run(&free, "free");
    let (cap_r, out) = run(&capped, "capped");
    let peak = capped.kpi_index("peak_battery_C").expect("KPI");
    let trough = capped.kpi_index("trough_battery_C").expect("KPI");
    let last = capped.kpi_index("final_battery_C").expect("KPI");

    // Heating only raises the battery's temperature: its peak is the final value and its
    // trough the start (the cold soak at the ambient).
    let full = cap_r.runs.iter().find(|r| r.case == "full").expect("full");
    assert!((full.kpis[peak] - full.kpis[last]).abs() < 1e-9, "{:?}", full.kpis);
    assert!((full.kpis[trough] + 7.0).abs() < 1e-9, "{:?}", full.kpis);
    assert_eq!(full.constraints, vec![false]);
    let none = cap_r.runs.iter().find(|r| r.case == "none").expect("none");
    assert_eq!(none.constraints, vec![true]);

    // The constraint binds: some unconstrained DP schedule heats past the cap, and every
    // constrained one stays below it.
    assert!(
        free_r.runs.iter().any(|r| r.strategy == "dp" && r.kpis[peak] > 5.0),
        "the cap must be active for this test to mean anything"
    );
    for r in cap_r.runs.iter().filter(|r| r.strategy == "dp") {
        assert!(r.kpis[peak] <= 5.0 + 1e-6, "{}: peak {}", r.weights, r.kpis[peak]);
        assert_eq!(r.constraints, vec![true], "{}", r.weights);
    }
    let csv = std::fs::read_to_string(out.join("kpis.csv")).expect("kpis.csv");
    assert!(csv.lines().next().expect("header").ends_with(",meets battery_cap"));
    assert!(
        csv.lines().any(|l| l.starts_with("full,") && l.ends_with(",0")),
        "{csv}"
    );
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(
        report.contains("Runs that break a path constraint: full: battery_cap."),
        "{report}"
    );
}
