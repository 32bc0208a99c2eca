//! The rule-based strategy: a sampled thermostat with hysteresis on the toy model's battery,
//! checked against the same controller applied to the exact solution of the battery's linear
//! ODE (switching instants, the final temperature), and its joined series and schedule.

#[path = "experiments/harness.rs"]
mod harness;

use kirchhoff::experiment::parse_experiment;

const EXPERIMENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments/toy_rule.toml");

#[test]
fn thermostat_with_hysteresis_matches_the_exact_sampled_controller() {
    let text = std::fs::read_to_string(EXPERIMENT).expect("experiment file");
    let exp = parse_experiment(0, &text).expect("experiment parses");
    let (results, out) = harness::run_study(EXPERIMENT, &exp, "rule");
    let run = results.runs.iter().find(|r| r.case == "thermostat").expect("rule run");
    assert_eq!(run.strategy, "rule");

    // The same controller on C dT/dt = G (Ta - T) + P, solved exactly over each 30 s period.
    let (c, g, ta) = (1.5e5, 100.0, 266.15);
    let (t_on, t_off) = (278.15, 283.15);
    let mut t_b = ta;
    let mut p = 0.0;
    let mut switches: Vec<(f64, f64)> = Vec::new();
    let mut k = 0;
    while k * 30 <= 3600 {
        let t = (k * 30) as f64;
        if t_b < t_on {
            p = 5000.0;
        } else if t_b > t_off {
            p = 0.0;
        }
        if t >= 3600.0 {
            break;
        }
        if switches.last().is_none_or(|(_, q)| *q != p / 1000.0) {
            switches.push((t, p / 1000.0));
        }
        let t_inf = ta + p / g;
        t_b = t_inf + (t_b - t_inf) * (-g * 30.0 / c).exp();
        k += 1;
    }
    assert!(
        switches.len() >= 5,
        "the battery crosses the band several times: {switches:?}"
    );
    let got: Vec<(f64, f64)> = run.schedule.iter().map(|(t, v)| (*t, v[0])).collect();
    assert_eq!(got, switches);
    let i = exp.kpi_index("final_battery_C").expect("KPI");
    let exact = t_b - 273.15;
    assert!((run.kpis[i] - exact).abs() < 1e-6, "{} vs {exact}", run.kpis[i]);

    // The joined series lies on the output grid, each instant once.
    let s = run.series.as_ref().expect("series");
    let expected: Vec<f64> = (0..=180).map(|k| k as f64 * 20.0).collect();
    assert_eq!(s.t, expected);
    // schedules.csv lists the rule's switching instants.
    let csv = std::fs::read_to_string(out.join("schedules.csv")).expect("schedules.csv");
    let rows = csv.lines().filter(|l| l.starts_with("thermostat,")).count();
    assert_eq!(rows, switches.len(), "{csv}");
}
