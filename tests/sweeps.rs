//! Parameter sweeps (`sweep = { PARAM = [values] }`): a case's own sweep runs it once per
//! value, checked against the closed form of the toy model's cabin; the scenario's sweep runs
//! the whole study at each point, and each point's results equal those of the same study run
//! unswept with the point's values as overrides, bit for bit.

#[path = "experiments/harness.rs"]
mod harness;

use kirchhoff::experiment::{parse_experiment, Experiment, Results};

const EXPERIMENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments/toy_sweep.toml");

fn run(exp: &Experiment, tag: &str) -> (Results, std::path::PathBuf) {
    harness::run_study(EXPERIMENT, exp, &format!("sweep-{tag}"))
}

#[test]
fn sweeps_expand_into_cases_and_match_unswept_runs() {
    let text = std::fs::read_to_string(EXPERIMENT).expect("experiment file");
    let exp = parse_experiment(0, &text).expect("experiment parses");
    let names: Vec<&str> = exp.cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "none[G_batt=5 W/K]",
            "full[G_batt=5 W/K]",
            "cabin[G_cab=50][G_batt=5 W/K]",
            "cabin[G_cab=100][G_batt=5 W/K]",
            "cabin[G_cab=200][G_batt=5 W/K]",
            "dp[G_batt=5 W/K]",
            "none[G_batt=20 W/K]",
            "full[G_batt=20 W/K]",
            "cabin[G_cab=50][G_batt=20 W/K]",
            "cabin[G_cab=100][G_batt=20 W/K]",
            "cabin[G_cab=200][G_batt=20 W/K]",
            "dp[G_batt=20 W/K]",
        ]
    );
    let (swept, out) = run(&exp, "all");

    // The case's own sweep against the closed form of the cabin with no battery heat:
    // C dT/dt = G (Ta - T) + P, T(0) = Ta, so the mean over D is
    // Ta + P/G (1 - C/(G D) (1 - exp(-G D / C))).
    let (c, p, d, ta) = (2.0e5, 3000.0, 600.0, -7.0);
    let i = exp.kpi_index("mean_cabin_C").expect("KPI");
    for g in [50.0_f64, 100.0, 200.0] {
        for gb in ["5 W/K", "20 W/K"] {
            let name = format!("cabin[G_cab={g}][G_batt={gb}]");
            let r = swept.runs.iter().find(|r| r.case == name).expect("swept run");
            let exact = ta + p / g * (1.0 - c / (g * d) * (1.0 - (-g * d / c).exp()));
            assert!(
                (r.kpis[i] - exact).abs() < 1e-6 * exact.abs(),
                "{name}: {} vs {exact}",
                r.kpis[i]
            );
        }
    }
    // kpis.csv has a column per swept parameter, in its sweep's unit, empty where a case does
    // not sweep it.
    let csv = std::fs::read_to_string(out.join("kpis.csv")).expect("kpis.csv");
    let header = csv.lines().next().expect("header");
    assert!(
        header.starts_with("case,strategy,weights,ambient_C,G_batt [W/K],G_cab,"),
        "{header}"
    );
    let none5 = csv.lines().find(|l| l.starts_with("none[G_batt=5 W/K],")).expect("row");
    assert!(none5.starts_with("none[G_batt=5 W/K],constant,,-7,5,,"), "{none5}");
    // The report compares each DP row with `none` at the DP row's own point.
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(report.contains("| Neutral N (dp[G_batt=20 W/K]) |"), "{report}");

    // Each point of the scenario's sweep equals the study run unswept at that point.
    for (value, tag) in [("5.0", "5 W/K"), ("20.0", "20 W/K")] {
        let unswept = text
            .replace(
                "sweep = { G_batt = [\"5 W/K\", \"20 W/K\"] }",
                &format!("overrides = {{ G_batt = {value} }}"),
            )
            .replace("sweep = { G_cab = [50.0, 100.0, 200.0] }", "");
        let one = parse_experiment(0, &unswept).expect("unswept experiment parses");
        assert!(one.sweeps.is_empty());
        let (single, _) = run(&one, tag.split(' ').next().expect("value"));
        for r in &single.runs {
            let name = if r.case == "cabin" {
                format!("cabin[G_cab=100][G_batt={tag}]")
            } else {
                format!("{}[G_batt={tag}]", r.case)
            };
            let s = swept
                .runs
                .iter()
                .find(|x| x.case == name && x.weights == r.weights)
                .unwrap_or_else(|| panic!("no swept run {name} / {}", r.weights));
            assert_eq!(s.kpis, r.kpis, "{name} {}", r.weights);
            assert_eq!(s.schedule, r.schedule, "{name} {}", r.weights);
        }
    }
}
