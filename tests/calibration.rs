//! The calibration kind on a compiled system: the toy cabin-and-battery model
//! (`tests/experiments/calibration_toy.toml`) recovers the parameters that generated its
//! targets, and a pair that the targets see only through a ratio is reported unidentifiable.

#![allow(non_snake_case)]

use kirchhoff::experiment::{kpi_value, parse_experiment};
use kirchhoff::ExperimentSummary;
use kirchhoff::{ExperimentSettings, Session};
use std::path::{Path, PathBuf};

/// A scratch directory removed when dropped (the root package has no `tempfile`).
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!("kirchhoff-calibration-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("scratch directory");
        TempDir(p)
    }

    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments");

fn example() -> String {
    std::fs::read_to_string(Path::new(DIR).join("calibration_toy.toml")).expect("example")
}

/// The example without its `[calibration]` (the cases, the bindings, the solver).
fn head() -> String {
    let text = example();
    let at = text.find("\n[calibration]").expect("a [calibration] table");
    text[..at + 1].to_string()
}

/// Writes `text` as an experiment beside a copy of the toy system and runs it.
fn run(dir: &Path, text: &str, threads: usize) -> ExperimentSummary {
    std::fs::copy(
        Path::new(DIR).join("toy_dp_system.toml"),
        dir.join("toy_dp_system.toml"),
    )
    .expect("copy");
    let file = dir.join("experiment.toml");
    std::fs::write(&file, text).expect("write");
    let settings = ExperimentSettings {
        threads: Some(threads),
        ..Default::default()
    };
    let out: PathBuf = dir.join(format!("out{threads}"));
    Session::new()
        .run_experiment(&file, &out, &settings)
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The KPI `kpi` of `case` at `ambient_C` in a run's results.
fn kpi(s: &ExperimentSummary, case: &str, ambient_C: f64, kpi: &str) -> f64 {
    let row = s
        .results
        .runs
        .iter()
        .find(|k| k.case == case && (k.ambient_C - ambient_C).abs() < 1e-9)
        .unwrap_or_else(|| panic!("no run {case} at {ambient_C}"));
    kpi_value(&s.experiment, &row.kpis, kpi).expect("a KPI name")
}

#[test]
fn the_toy_example_recovers_the_parameters_that_made_its_targets() {
    let dir = TempDir::new("recover");
    // The targets are the model's own KPIs at its defaults: check the committed values against
    // a fresh run, so that the example stays synthetic when the model or the solver changes.
    let truth = run(dir.path(), &head(), 1);
    let exp = parse_experiment(0, &example()).expect("the example parses");
    let cal = exp.calibration.as_ref().expect("[calibration]");
    for t in &cal.targets {
        let fresh = kpi(&truth, &t.case, t.ambient_C, &t.kpi);
        assert!(
            (fresh - t.value).abs() <= 1e-9 * t.value.abs().max(1.0),
            "target {}: committed {}, the model gives {fresh}",
            t.name,
            t.value
        );
    }

    let t0 = std::time::Instant::now();
    let r = run(dir.path(), &example(), 2);
    let wall = t0.elapsed();
    let c = r.results.calibration.as_ref().expect("a calibration record");
    let want = [("G_cab", 100.0), ("C_batt", 150.0), ("k_cold", 0.05)];
    for (p, (name, x)) in c.parameters.iter().zip(want) {
        assert_eq!(p.name, name);
        let rel = ((p.fitted - x) / x).abs();
        assert!(
            rel < 1e-4,
            "{name}: fitted {} vs {x} (relative {rel:.1e})\n{c:#?}",
            p.fitted
        );
        eprintln!(
            "{name}: fitted {} (true {x}, relative error {rel:.2e}) ± {}",
            p.fitted, p.std_error
        );
    }
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    eprintln!(
        "SSQ {:.3e} → {:.3e}, {} evaluations, {} runs, {:.2} s (debug build unless --release)",
        c.start_ssq,
        c.ssq,
        c.evaluations,
        c.runs,
        wall.as_secs_f64()
    );
}

#[test]
fn a_ratio_seen_only_together_is_reported_unidentifiable() {
    let dir = TempDir::new("ratio");
    let truth = run(dir.path(), &head(), 1);
    // The SOC of the toy falls as P_drive / E_cap: two targets on the final SOC alone cannot
    // separate the drive power from the battery capacity.
    let soc_m7 = kpi(&truth, "none", -7.0, "final_soc");
    let soc_5 = kpi(&truth, "none", 5.0, "final_soc");
    let text = format!(
        r#"{}
[calibration]

[[calibration.parameters]]
name = "P_drive"
unit = "kW"
start = 12.0
lo = 2.0
hi = 50.0

[[calibration.parameters]]
name = "E_cap"
unit = "kW*h"
start = 40.0
lo = 10.0
hi = 200.0

[[calibration.targets]]
case = "none"
ambient_C = -7.0
kpi = "final_soc"
value = {soc_m7}
tolerance = 1e-4

[[calibration.targets]]
case = "none"
ambient_C = 5.0
kpi = "final_soc"
value = {soc_5}
tolerance = 1e-4
"#,
        head()
    );
    let r = run(dir.path(), &text, 2);
    let c = r.results.calibration.as_ref().expect("a calibration record");
    assert!(c.correlation[0][1].abs() > 0.95, "{:?}", c.correlation);
    assert!(
        c.warnings.iter().any(|w| w.contains("`P_drive` and `E_cap`")),
        "{:?}",
        c.warnings
    );
    assert!(
        c.warnings
            .iter()
            .any(|w| w.contains("singular value 2") && w.contains("P_drive") && w.contains("E_cap")),
        "{:?}",
        c.warnings
    );
    // The ratio itself is fitted: 10 kW over 48 kWh.
    let ratio = c.parameters[0].fitted / c.parameters[1].fitted;
    assert!((ratio - 10.0 / 48.0).abs() < 1e-3 * ratio, "{c:#?}");
    let report = std::fs::read_to_string(dir.path().join("out2/report.md")).expect("report.md");
    assert!(report.contains("**Identifiability warning:**"), "{report}");
    eprintln!("{}", &report[report.find("## Calibration").unwrap_or(0)..]);
}
