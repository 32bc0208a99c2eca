//! Calibration on an analytic back end: a lumped thermal mass heated by a constant power, whose
//! temperature and mean are known in closed form, and an energy that depends on two parameters
//! only through their product.

#![allow(non_snake_case)]

use std::fs;
use std::path::Path;

use kirchhoff_experiment::*;

/// `C dT/dt = G (T_amb − T) + P` from `T(0) = T_amb`, and an energy `m k t_end`. The parameters
/// are read from the request's overrides (later ones win), with defaults. It measures `T`, its
/// integral `T_int` and the energy `E`, in the order the experiment's formulas name them.
struct Lumped(Vec<String>);

fn lumped(exp: &Experiment) -> Lumped {
    Lumped(exp.measured.clone())
}

impl Backend for Lumped {
    type Sim = ();

    fn new_sim(&self) -> Result<(), BackendError> {
        Ok(())
    }

    fn run(&self, _: &mut (), req: &RunRequest) -> Result<RunOutcome, BackendError> {
        let get = |name: &str, default: f64| {
            req.overrides
                .iter()
                .rev()
                .find(|(n, _)| n == name)
                .map_or(default, |(_, v)| *v)
        };
        let (g, c, p) = (get("G", 100.0), get("C", 2.0e5), get("P", 3000.0));
        let (m, k) = (get("m", 2.0), get("k", 5.0));
        if g <= 0.0 || c <= 0.0 {
            return Err(BackendError::Failed(format!("G = {g}, C = {c}")));
        }
        let t = req.t_end - req.t0;
        let tau = c / g;
        let rise = p / g;
        let final_k = req.ambient_K + rise * (1.0 - (-t / tau).exp());
        let mean_k = req.ambient_K + rise * (1.0 - tau / t * (1.0 - (-t / tau).exp()));
        let value = |name: &str| match name {
            "T" => Ok((req.ambient_K, final_k)),
            "T_int" => Ok((0.0, mean_k * t)),
            "E" => Ok((0.0, m * k * t * 1000.0)),
            other => Err(BackendError::Failed(format!("no variable `{other}`"))),
        };
        let pairs: Vec<(f64, f64)> = self.0.iter().map(|n| value(n)).collect::<Result<_, _>>()?;
        Ok(RunOutcome {
            measured: Measured {
                start: pairs.iter().map(|p| p.0).collect(),
                end: pairs.iter().map(|p| p.1).collect(),
                ..Default::default()
            },
            final_state: StateSnapshot {
                t: req.t_end,
                y: vec![final_k],
                d: vec![],
            },
            series: None,
            snapshots: vec![],
        })
    }

    fn grid_x(&self, s: &StateSnapshot, _: &[String]) -> Result<Vec<f64>, BackendError> {
        Ok(s.y.clone())
    }

    fn reinit(&self, p: &StateSnapshot, _: &[String], x: &[f64]) -> Result<StateSnapshot, BackendError> {
        Ok(StateSnapshot {
            y: x.to_vec(),
            ..p.clone()
        })
    }

    fn model_id(&self) -> String {
        "lumped".into()
    }
}

const HEAD: &str = r#"
[kirchhoff]
version = 2

[experiment]
name = "lumped"
system = "lumped.toml"

[scenario]
ambient_C = [-7.0, 5.0]
cycle = "none"
duration_s = 1800.0

[constants]
D = "3 km"

[kpi]
energy_Wh_per_km = { expr = "change(E) / D", unit = "Wh/km" }
mean_cabin_C = { expr = "change(T_int) / duration", unit = "degC" }
final_battery_C = { expr = "final(T)", unit = "degC" }

[case.none]
strategy = "constant"
"#;

/// A KPI of the truth by name.
fn kv(exp: &Experiment, k: &Kpis, name: &str) -> f64 {
    kpi_value(exp, k, name).expect("declared KPI")
}

/// The KPIs at the true values (G = 100 W/K, C = 200 kJ/K, P = 3 kW, m k = 10).
fn truth(ambient_C: f64) -> Kpis {
    let req = RunRequest {
        ambient_K: ambient_C + ZERO_C,
        t0: 0.0,
        t_end: 1800.0,
        schedule: vec![],
        start: None,
        overrides: vec![],
        series: None,
        snapshot_times: vec![],
    };
    let exp = parse(HEAD);
    let out = lumped(&exp).run(&mut (), &req).unwrap();
    let meta = RunMeta {
        t0: 0.0,
        t_end: 1800.0,
        repeat: 1.0,
        ambient_K: req.ambient_K,
    };
    kpis(&exp, &out.measured, &meta)
}

fn parse(text: &str) -> Experiment {
    parse_experiment(0, text).unwrap_or_else(|d| panic!("{d:#?}"))
}

fn run(text: &str, dir: &Path, threads: usize) -> Results {
    let exp = parse(text);
    let mut o = RunOptions::new(dir);
    o.threads = Some(threads);
    run_experiment(&exp, &lumped(&exp), &o).unwrap_or_else(|e| panic!("{e}"))
}

/// Targets from the model at the true values: the mean and final temperature at −7 °C, the final
/// temperature at 5 °C and the energy.
fn targets() -> String {
    let (a, b) = (truth(-7.0), truth(5.0));
    let exp = parse(HEAD);
    let k = |t: &Kpis, n: &str| kv(&exp, t, n);
    format!(
        r#"
[[calibration.targets]]
case = "none"
ambient_C = -7.0
kpi = "mean_cabin_C"
value = {}
tolerance = 0.1

[[calibration.targets]]
case = "none"
ambient_C = -7.0
kpi = "final_battery_C"
value = {}
tolerance = 0.1

[[calibration.targets]]
case = "none"
ambient_C = 5.0
kpi = "final_battery_C"
value = {}
weight = 10.0

[[calibration.targets]]
case = "none"
ambient_C = 5.0
kpi = "energy_Wh_per_km"
value = {}
tolerance = 1.0
"#,
        k(&a, "mean_cabin_C"),
        k(&a, "final_battery_C"),
        k(&b, "final_battery_C"),
        k(&b, "energy_Wh_per_km")
    )
}

const FREE_GCM: &str = r#"
[calibration]
tolerance = 1e-12

[[calibration.parameters]]
name = "G"
unit = "W/K"
start = 150.0
lo = 20.0
hi = 500.0

[[calibration.parameters]]
name = "C"
unit = "kJ/K"
start = 120.0
lo = 10.0

[[calibration.parameters]]
name = "m"
start = 3.0
"#;

fn fitted(r: &Results) -> Vec<f64> {
    r.calibration
        .as_ref()
        .unwrap()
        .parameters
        .iter()
        .map(|p| p.fitted)
        .collect()
}

#[test]
fn recovers_known_parameters_from_synthetic_targets() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!("{HEAD}{FREE_GCM}{}", targets());
    let r = run(&text, dir.path(), 2);
    let c = r.calibration.as_ref().unwrap();
    for (x, want) in fitted(&r).iter().zip([100.0, 200.0, 2.0]) {
        assert!(((x - want) / want).abs() < 1e-6, "fitted {x}, true {want}: {c:#?}");
    }
    assert!(c.ssq < 1e-12, "{c:#?}");
    assert!(c.ssq < c.start_ssq);
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    // The KPI rows ran at the fitted values.
    let k = &r.runs.iter().find(|k| (k.ambient_C + 7.0).abs() < 1e-9).unwrap().kpis;
    let exp = parse(HEAD);
    assert!((kv(&exp, k, "mean_cabin_C") - kv(&exp, &truth(-7.0), "mean_cabin_C")).abs() < 1e-6);
    // The outputs and the report section.
    let report = fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(report.contains("## Calibration"), "{report}");
    assert!(report.contains("Identifiability: no pair"), "{report}");
    let params = fs::read_to_string(dir.path().join("calibration/parameters.csv")).unwrap();
    assert!(params.starts_with("name,unit,start,fitted,std_error"), "{params}");
    assert!(params.contains("\nC,kJ/K,120,"), "{params}");
    let res = fs::read_to_string(dir.path().join("calibration/residuals.csv")).unwrap();
    assert_eq!(res.lines().count(), 5, "{res}");
    assert!(dir.path().join("calibration/correlation.csv").exists());
    let manifest = fs::read_to_string(dir.path().join("manifest.json")).unwrap();
    assert!(manifest.contains("calibration/calibration.json"));
}

#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let text = format!("{HEAD}{FREE_GCM}{}", targets());
    let (d1, d2) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run(&text, d1.path(), 1);
    run(&text, d2.path(), 2);
    for name in [
        "calibration/parameters.csv",
        "calibration/residuals.csv",
        "calibration/correlation.csv",
        "calibration/calibration.json",
        "report.md",
        "kpis.csv",
        "manifest.json",
    ] {
        let (a, b) = (
            fs::read(d1.path().join(name)).unwrap(),
            fs::read(d2.path().join(name)).unwrap(),
        );
        assert!(a == b, "{name} differs between 1 and 2 threads");
    }
}

#[test]
fn a_pair_seen_only_through_its_product_is_reported_unidentifiable() {
    let free = r#"
[calibration]

[[calibration.parameters]]
name = "m"
start = 3.0
lo = 0.5
hi = 20.0

[[calibration.parameters]]
name = "k"
start = 4.0
lo = 0.5
hi = 20.0

[[calibration.parameters]]
name = "G"
unit = "W/K"
start = 120.0
lo = 20.0
hi = 500.0
"#;
    let dir = tempfile::tempdir().unwrap();
    let r = run(&format!("{HEAD}{free}{}", targets()), dir.path(), 2);
    let c = r.calibration.as_ref().unwrap();
    let f = fitted(&r);
    // The product is recovered, the factors are not determined.
    assert!((f[0] * f[1] - 10.0).abs() < 1e-5, "{c:#?}");
    assert!((f[2] - 100.0).abs() < 1e-3, "{c:#?}");
    assert!(c.correlation[0][1].abs() > 0.95, "{:?}", c.correlation);
    let smin = c.singular_values.last().unwrap() / c.singular_values[0];
    assert!(smin < 1e-3, "{:?}", c.singular_values);
    assert!(c.warnings.iter().any(|w| w.contains("`m` and `k`")), "{:?}", c.warnings);
    assert!(
        c.warnings
            .iter()
            .any(|w| w.contains("singular value") && w.contains("·m") && w.contains("·k")),
        "{:?}",
        c.warnings
    );
    let report = fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(report.contains("**Identifiability warning:**"), "{report}");
}

#[test]
fn a_prior_adds_a_residual_and_fixes_an_otherwise_free_factor() {
    let free = r#"
[calibration]
tolerance = 1e-12

[[calibration.parameters]]
name = "m"
start = 3.0
lo = 0.5
hi = 20.0
prior = { mean = 2.5, sd = 0.5 }

[[calibration.parameters]]
name = "k"
start = 4.0
lo = 0.5
hi = 20.0
"#;
    let dir = tempfile::tempdir().unwrap();
    let r = run(&format!("{HEAD}{free}{}", targets()), dir.path(), 1);
    let c = r.calibration.as_ref().unwrap();
    let f = fitted(&r);
    // m k = 10 exactly and m at its prior mean: the prior's residual is zero at m = 2.5, k = 4.
    assert!((f[0] - 2.5).abs() < 1e-5 && (f[1] - 4.0).abs() < 1e-5, "{c:#?}");
    assert!(c.residuals.iter().any(|r| r.target == "prior:m"));
    assert!(c.std_error_finite());
}

trait Finite {
    fn std_error_finite(&self) -> bool;
}

impl Finite for calibration::CalibrationRecord {
    fn std_error_finite(&self) -> bool {
        self.parameters.iter().all(|p| p.std_error.is_finite())
    }
}
