//! Drive cycles as scenario data: each shipped cycle, and `repeat = 2`, drive
//! the EV model over the distance the cycle's own speed trace integrates to
//! (computed here from the data file, independently of the model), and bad
//! cycles, bindings and durations are coded errors.

use kirchhoff::{ExperimentSettings, Session};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Distance of a 1 Hz trace by the trapezoidal rule (the table interpolates linearly), in m.
fn trace_distance_m(file: &str, speed_column: &str, to_mps: f64, up_to_s: f64) -> f64 {
    let text = std::fs::read_to_string(root().join(file)).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (ti, vi) = (0, header.iter().position(|h| *h == speed_column).unwrap());
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
            (c[ti], c[vi] * to_mps)
        })
        .filter(|(t, _)| *t <= up_to_s)
        .collect();
    rows.windows(2)
        .map(|w| (w[1].0 - w[0].0) * (w[0].1 + w[1].1) / 2.0)
        .sum()
}

/// `to` relative to the directory `from` (experiment files name their system relatively).
fn relative(from: &Path, to: &Path) -> PathBuf {
    let (from, to) = (from.canonicalize().unwrap(), to.canonicalize().unwrap());
    let common = from
        .components()
        .zip(to.components())
        .take_while(|(a, b)| a == b)
        .count();
    let mut r = PathBuf::new();
    for _ in from.components().skip(common) {
        r.push("..");
    }
    to.components().skip(common).for_each(|c| r.push(c));
    r
}

fn experiment(dir: &Path, name: &str, scenario: &str, bind_cycle: bool) -> PathBuf {
    let system = relative(dir, &root().join("systems/ev_heat_pump/model.toml"));
    let binding = if bind_cycle { "cycle = \"cycle.speed\"\n" } else { "" };
    let text = format!(
        r#"[kirchhoff]
version = 2

[experiment]
name = "{name}"
system = "{}"

[scenario]
ambient_C = [0.0]
{scenario}

[kpi]
distance_m = {{ expr = "change(cycle.dist)", unit = "m" }}

[case.none]
strategy = "constant"

[model]
ambient = "T_amb"
{binding}"#,
        system.display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-cycles-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn distance_of(file: &Path, out: &Path) -> f64 {
    let s = Session::new()
        .run_experiment(file, out, &ExperimentSettings::default())
        .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    assert_eq!(s.results.runs.len(), 1);
    s.results.runs[0].kpis[0]
}

#[test]
fn each_shipped_cycle_and_a_repetition_drive_their_own_distance() {
    let dir = tmp("distances");
    let kmh = 1.0 / 3.6;
    let cases = [
        (
            "wltc",
            "cycle = \"wltc_class3b\"",
            trace_distance_m("data/wltc_class3b.csv", "speed_kmh", kmh, 1800.0),
        ),
        (
            "udds",
            "cycle = \"udds\"",
            trace_distance_m("data/cycles/udds.csv", "cycMps", 1.0, 1369.0),
        ),
        (
            "hwfet",
            "cycle = \"hwfet\"",
            trace_distance_m("data/cycles/hwfet.csv", "cycMps", 1.0, 765.0),
        ),
        (
            "us06",
            "cycle = \"us06\"",
            trace_distance_m("data/cycles/us06.csv", "cycMps", 1.0, 600.0),
        ),
        (
            "us06_twice",
            "cycle = \"us06\"\nrepeat = 2",
            2.0 * trace_distance_m("data/cycles/us06.csv", "cycMps", 1.0, 600.0),
        ),
        (
            "wltc_part_twice",
            "cycle = \"wltc_class3b\"\nduration_s = 600.0\nrepeat = 2",
            2.0 * trace_distance_m("data/wltc_class3b.csv", "speed_kmh", kmh, 600.0),
        ),
    ];
    for (name, scenario, want) in cases {
        let file = experiment(&dir, name, scenario, true);
        let got = distance_of(&file, &dir.join(format!("out-{name}")));
        assert!(
            (got - want).abs() <= 1e-4 * want,
            "{name}: the model drove {got:.3} m, the trace integrates to {want:.3} m"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_cycles_bindings_and_durations_are_coded_errors() {
    let dir = tmp("errors");
    let code = |scenario: &str, bind: bool| {
        let file = experiment(&dir, "bad", scenario, bind);
        let e = Session::new()
            .run_experiment(&file, dir.join("out"), &ExperimentSettings::default())
            .unwrap_err();
        (
            e.codes().iter().map(|c| c.to_string()).collect::<Vec<_>>(),
            e.to_string(),
        )
    };
    let (c, text) = code("cycle = \"nedc\"", true);
    assert_eq!(c, ["cycle::E001"], "{text}");
    assert!(text.contains("wltc_class3b, udds, hwfet, us06"), "{text}");
    let (c, text) = code("cycle = \"udds\"\nduration_s = 1800.0", true);
    assert_eq!(c, ["cycle::E004"], "{text}");
    // A scenario naming another cycle than the model's own, with nothing to feed it to.
    let (c, text) = code("cycle = \"udds\"", false);
    assert_eq!(c, ["cycle::E003"], "{text}");
    std::fs::write(dir.join("mine.csv"), "time [s],speed\n0,0\n1,2\n").unwrap();
    let (c, text) = code("cycle = \"mine.csv\"", true);
    assert_eq!(c, ["cycle::E002"], "{text}");
    assert!(!dir.join("out").join("manifest.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cycle_from_a_csv_file_with_units_in_its_header() {
    let dir = tmp("csv");
    // 10 s ramps up to and down from 36 km/h with 90 s at that speed between, in
    // minutes and km/h; it ends standing, as real cycles do.
    let mut csv = String::from("# a test trace\ntime [min],speed [km/h]\n0,0\n");
    csv.push_str(&format!(
        "{},36\n{},36\n{},0\n",
        10.0 / 60.0,
        100.0 / 60.0,
        110.0 / 60.0
    ));
    std::fs::write(dir.join("flat.csv"), csv).unwrap();
    let file = experiment(&dir, "flat", "cycle = \"flat.csv\"", true);
    let got = distance_of(&file, &dir.join("out"));
    let want = 10.0 * 10.0 / 2.0 + 90.0 * 10.0 + 10.0 * 10.0 / 2.0;
    // The drive-cycle component smooths each slope change over its look-ahead
    // time (0.5 s), which shifts the distance by a fraction of tau times the speed
    // change: here four sharp corners of 10 m/s, about 0.2 m.
    assert!((got - want).abs() <= 0.5, "{got} m, want {want} m");
    let _ = std::fs::remove_dir_all(&dir);
}
