//! Model regression testing (`kirchhoff test`, `kirchhoff::regression`, `kirchhoff::testing`):
//! the project's own cases pass against their committed references, a deliberate model change
//! fails them with a report that names what moved and where, blessing is reproducible, and the
//! tube tolerates solver noise and event shifts within it but not a 1 % parameter change.

use std::path::{Path, PathBuf};
use std::process::Command;

use kirchhoff::regression::{self, compare_series, results, Tolerance};
use kirchhoff::testing;
use kirchhoff::{Session, SimSpec};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn root(p: &str) -> PathBuf {
    Path::new(ROOT).join(p)
}

/// Runs the CLI in the repository root; returns (success, stdout, stderr).
fn cli(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
        .args(args)
        .current_dir(ROOT)
        .env_remove("KIRCHHOFF_LOG")
        .output()
        .expect("the binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-regression-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_projects_cases_pass_against_their_committed_references() {
    let report = temp_dir("pass");
    let t = std::time::Instant::now();
    let (ok, stdout, stderr) = cli(&[
        "test",
        "systems/examples",
        "systems/ev_heat_pump",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    let lines: Vec<&str> = stdout.lines().collect();
    let cases: Vec<&str> = lines.iter().copied().filter(|l| l.starts_with("ok ")).collect();
    assert_eq!(cases.len(), 11, "{stdout}");
    // The order is the files' and the cases' whatever the threads.
    assert!(
        cases[0].contains("systems/examples/examples.test.toml::thermostat"),
        "{stdout}"
    );
    assert!(
        cases[7].contains("systems/ev_heat_pump/ev.test.toml::no_hvac_23C"),
        "{stdout}"
    );
    assert!(
        lines
            .last()
            .unwrap()
            .starts_with("11 cases: 11 passed, 0 failed, 0 errors"),
        "{stdout}"
    );
    assert!(
        cases[10].contains("::validation  168 KPIs within tolerance"),
        "{stdout}"
    );
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(
        md.contains("| `systems/examples/examples.test.toml::grid` | ok |"),
        "{md}"
    );
    // The debug build runs the whole set in about 4 s (the validation experiment is 3 s of it);
    // the bound, the issue's, leaves room for a busy machine.
    assert!(t.elapsed().as_secs() < 30, "{:?}", t.elapsed());
    std::fs::remove_dir_all(report).unwrap();
}

/// A copy of a test file in `dir` whose systems and references are the repository's, with
/// `edit` applied to its text.
fn copy_test_file(dir: &Path, from: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let src = root(from);
    let base = src.parent().unwrap();
    let mut text = std::fs::read_to_string(&src).unwrap();
    text = text.replace("system = \"", &format!("system = \"{}/", base.display()));
    text = text.replace("experiment = \"", &format!("experiment = \"{}/", base.display()));
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(src.file_name().unwrap());
    std::fs::write(&path, edit(text)).unwrap();
    // The references go with the copy, so a bless there leaves the repository alone.
    let refs = dir.join("references");
    std::fs::create_dir_all(&refs).unwrap();
    for e in std::fs::read_dir(base.join("references")).unwrap().flatten() {
        std::fs::copy(e.path(), refs.join(e.file_name())).unwrap();
    }
    path
}

#[test]
fn a_changed_component_parameter_fails_with_a_report_that_names_the_variable_and_time() {
    // A temporary copy of the two-masses system with the wall's conductance 1 % higher, tested
    // against the committed references.
    let dir = temp_dir("broken");
    let system = std::fs::read_to_string(root("systems/examples/two_masses.toml")).unwrap();
    let components = root("components/examples/thermal.toml");
    let changed = system
        .replace("../../components/examples/thermal.toml", components.to_str().unwrap())
        .replace(
            "type = \"ThermalConductor\", G = 10.0",
            "type = \"ThermalConductor\", G = 10.1",
        );
    assert_ne!(changed, system, "the edit must change the model");
    std::fs::write(dir.join("two_masses.toml"), changed).unwrap();
    let file = copy_test_file(&dir, "systems/examples/examples.test.toml", |t| {
        t.replace(
            &format!("{}/two_masses.toml", root("systems/examples").display()),
            dir.join("two_masses.toml").to_str().unwrap(),
        )
    });
    let report = dir.join("report");
    let (ok, stdout, _) = cli(&["test", file.to_str().unwrap(), "--report", report.to_str().unwrap()]);
    assert!(!ok, "{stdout}");
    let line = stdout.lines().find(|l| l.contains("::two_masses")).unwrap();
    assert!(line.starts_with("FAIL "), "{line}");
    // The line names the worst difference: the final heat flow, 79 times its tolerance off.
    assert!(
        line.contains("KPI Q_final: 0.09174 W against the reference's 0.09959 W") && line.contains("(+3 more)"),
        "{line}"
    );
    assert_eq!(stdout.lines().filter(|l| l.starts_with("ok ")).count(), 6, "{stdout}");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    // The conductance sets the heat flow at once: its first difference is at t = 0.
    assert!(md.contains("First difference: `wall.a.Q_flow` at t = 0 s."), "{md}");
    assert!(
        md.contains("- `wall.a.Q_flow` 7.2 W outside its tube at t = 0 s"),
        "{md}"
    );
    assert!(md.contains("| `hot.T` | 0.05333 K | 0.6 |"), "{md}");
    assert!(md.contains("| `Q_final` [W] | 0.09959 | 0.09174 |"), "{md}");
    let svg = std::fs::read_to_string(report.join("plots/examples__two_masses/hot.T.svg")).unwrap();
    assert!(
        svg.contains("tube (upper)") && svg.contains("minus the reference"),
        "the plot"
    );
    assert!(md.contains("](plots/examples__two_masses/hot.T.svg)"), "{md}");

    // Blessing the change makes the case pass; the repository's references stay as they were.
    let (ok, stdout, _) = cli(&["test", file.to_str().unwrap(), "--bless", "--case", "two_*"]);
    assert!(ok, "{stdout}");
    assert!(
        stdout.contains("blessed ") && stdout.contains("1 case: 1 blessed (1 changed)"),
        "{stdout}"
    );
    let (ok, stdout, _) = cli(&["test", file.to_str().unwrap(), "--report", report.to_str().unwrap()]);
    assert!(ok, "{stdout}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn blessing_twice_writes_the_committed_bytes() {
    let dir = temp_dir("bless");
    let files = [
        copy_test_file(&dir.join("examples"), "systems/examples/examples.test.toml", |t| t),
        copy_test_file(&dir.join("ev"), "systems/ev_heat_pump/ev.test.toml", |t| t),
    ];
    let args: Vec<&str> = ["test", "--bless"]
        .into_iter()
        .chain(files.iter().map(|f| f.to_str().unwrap()))
        .collect();
    for _ in 0..2 {
        let (ok, stdout, stderr) = cli(&args);
        assert!(ok, "{stdout}\n{stderr}");
        assert!(stdout.contains("11 cases: 11 blessed (0 changed)"), "{stdout}");
    }
    for (copy, original) in [("examples", "systems/examples"), ("ev", "systems/ev_heat_pump")] {
        let refs = dir.join(copy).join("references");
        let mut n = 0;
        for e in std::fs::read_dir(root(original).join("references")).unwrap().flatten() {
            let blessed = std::fs::read(refs.join(e.file_name())).unwrap();
            assert!(
                blessed == std::fs::read(e.path()).unwrap(),
                "{:?} differs",
                e.file_name()
            );
            n += 1;
        }
        assert_eq!(std::fs::read_dir(&refs).unwrap().count(), n, "no stray files");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_case_that_does_not_run_is_refused_and_not_blessed() {
    let dir = temp_dir("refuse");
    let file = dir.join("bad.test.toml");
    let system = root("systems/examples/thermostat.toml");
    std::fs::write(
        &file,
        format!(
            "[kirchhoff]\nversion = 1\n\n[[regression]]\nname = \"typo\"\nsystem = \"{}\"\nstop = 10.0\n\
             vars = [\"room.T\", \"room.Tx\"]\nset = {{ T_outt = 270.0 }}\n",
            system.display()
        ),
    )
    .unwrap();
    let (ok, stdout, stderr) = cli(&["test", file.to_str().unwrap(), "--bless"]);
    assert!(!ok, "{stdout}");
    assert!(stdout.starts_with("ERROR "), "{stdout}");
    // Both names are diagnosed at their place in the test file, with the close names.
    assert_eq!(stderr.matches("error[regress::E008]").count(), 2, "{stderr}");
    assert!(
        stderr.contains("bad.test.toml:9:9") && stderr.contains("bad.test.toml:8:19"),
        "{stderr}"
    );
    assert!(stderr.contains("T_out"), "{stderr}");
    assert!(stderr.contains("regress::E105: 1 of 1 cases did not pass"), "{stderr}");
    assert!(!dir.join("references").exists(), "nothing was blessed");
    // Without a reference the comparison says how to record one.
    let fixed = std::fs::read_to_string(&file)
        .unwrap()
        .replace(", \"room.Tx\"", "")
        .replace("T_outt", "T_out");
    std::fs::write(&file, fixed).unwrap();
    let report = dir.join("report");
    let (ok, stdout, stderr) = cli(&["test", file.to_str().unwrap(), "--report", report.to_str().unwrap()]);
    assert!(!ok);
    assert!(stdout.contains("regress::E101: no reference results"), "{stdout}");
    assert!(stderr.contains("--bless"), "{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_test_files_are_diagnosed_at_their_lines() {
    let cases = [
        ("no version", "[[regression]]\nname = \"a\"\nsystem = \"s.toml\"\nstop = 1.0\nvars = [\"x\"]\n"),
        (
            "misspelt key",
            "[kirchhoff]\nversion = 1\n[[regression]]\nname = \"a\"\nsystem = \"s.toml\"\nstop = 1.0\nvars = [\"x\"]\nevnets = true\n",
        ),
        (
            "missing stop, wrong type",
            "[kirchhoff]\nversion = 1\n[[regression]]\nname = \"a\"\nsystem = \"s.toml\"\nvars = \"x\"\n",
        ),
        (
            "bad values",
            "[kirchhoff]\nversion = 1\n[tolerance]\nrel = -1\n[[regression]]\nname = \"a/b\"\nsystem = \"s.toml\"\nstop = 1.0\nvars = [\"x\"]\nmethod = \"rk4\"\nkpis = { e = { var = \"x\", of = \"maximum\" } }\n",
        ),
        (
            "duplicate",
            "[kirchhoff]\nversion = 1\n[[regression]]\nname = \"a\"\nsystem = \"s.toml\"\nstop = 1.0\nvars = [\"x\"]\n[[regression]]\nname = \"a\"\nsystem = \"t.toml\"\nstop = 2.0\nvars = [\"y\"]\n",
        ),
        ("toml", "[kirchhoff\nversion = 1\n"),
    ];
    let mut transcript = String::new();
    for (what, text) in cases {
        let mut sources = kirchhoff::syntax::SourceMap::new();
        let path = PathBuf::from(format!("{}.test.toml", what.replace([' ', ','], "_")));
        let id = sources.add(path.clone(), text.to_string());
        let diags = regression::parse_test_file(id, &path, text).expect_err(what);
        transcript += &format!("## {what}\n{}\n", kirchhoff::syntax::render(&diags, &sources, false));
    }
    for code in ["E001", "E002", "E003", "E004", "E005", "E006", "E007"] {
        assert!(
            transcript.contains(&format!("regress::{code}")),
            "{code} in\n{transcript}"
        );
    }
    insta::assert_snapshot!("bad_test_files", transcript);
}

/// The two-masses system's reference run, as the committed case records it.
fn two_masses(set: &[(&str, f64)], rtol: f64) -> (kirchhoff::Model, kirchhoff::SimOutput) {
    let model = Session::new()
        .compile_file(root("systems/examples/two_masses.toml"))
        .unwrap();
    let mut p = model.params();
    for (n, v) in set {
        p.set(n, *v).unwrap();
    }
    let spec = SimSpec {
        t_end: 600.0,
        interval: Some(5.0),
        rtol,
        vars: Some(vec!["hot.T".into(), "cold.T".into(), "wall.a.Q_flow".into()]),
        ..SimSpec::default()
    };
    let out = model.simulate_rows(&p, &spec, true).unwrap();
    (model, out)
}

/// The case's tube: the file's `[tolerance]` and a thousandth of the run in time.
const TUBE: Tolerance = Tolerance {
    rel: 1e-3,
    abs: 1e-6,
    time: 0.6,
};

#[test]
fn a_tighter_solver_tolerance_passes_and_a_one_percent_change_fails() {
    let reference = root("systems/examples/references/two_masses.csv");
    let (model, tight) = two_masses(&[], 1e-9);
    testing::assert_reference(&tight, &model, &reference, TUBE);
    let g = model.params().get("wall.G").unwrap();
    let (model, changed) = two_masses(&[("wall.G", 1.01 * g)], 1e-6);
    let report = testing::check_reference(&changed, &model, &reference, TUBE).unwrap_err();
    assert!(report.contains("hot.T"), "{report}");
    // Half a percent stays inside the thousandth-of-range tube for the temperatures only
    // where they barely move; the 1 % change leaves it for a sixth of the run.
    let stored = results::read_series(&reference).unwrap();
    let actual = results::Series {
        names: vec!["hot.T".into()],
        units: vec!["K".into()],
        time: changed.time().to_vec(),
        columns: vec![changed.series("hot.T").unwrap().to_vec()],
    };
    let (vars, findings) = compare_series(
        &results::Series {
            names: vec!["hot.T".into()],
            units: vec!["K".into()],
            time: stored.time.clone(),
            columns: vec![stored.columns[stored.column("hot.T").unwrap()].clone()],
        },
        &actual,
        &[TUBE],
    );
    assert_eq!(findings.len(), 1, "{findings:?}");
    assert!(vars[0].result.outside >= 20, "{:?}", vars[0].result);
}

#[test]
fn an_event_shifted_within_the_tube_passes_and_the_first_violation_is_located() {
    // The thermostat switches off when the room reaches T_high; 0.5 mK higher shifts the
    // switching by about a quarter of a second, well inside a 5 s tube but not a 0 s one.
    let model = Session::new()
        .compile_file(root("systems/examples/thermostat.toml"))
        .unwrap();
    let run = |dt_high: f64| {
        let mut p = model.params();
        let t_high = p.get("heater.T_high").unwrap();
        p.set("heater.T_high", t_high + dt_high).unwrap();
        let spec = SimSpec {
            t_end: 7200.0,
            interval: Some(20.0),
            vars: Some(vec!["room.T".into(), "heater.on".into()]),
            ..SimSpec::default()
        };
        model.simulate_rows(&p, &spec, true).unwrap()
    };
    let series = |out: &kirchhoff::SimOutput| results::Series {
        names: out.names().to_vec(),
        units: vec!["K".into(), String::new()],
        time: out.time().to_vec(),
        columns: out.names().iter().map(|n| out.series(n).unwrap().to_vec()).collect(),
    };
    let reference = series(&run(0.0));
    let shifted = run(5e-4);
    let shift = shifted.event_times()[0] - run(0.0).event_times()[0];
    assert!(shift > 0.05 && shift < 1.0, "the event moved by {shift} s");
    let tube = Tolerance {
        rel: 1e-3,
        abs: 1e-6,
        time: 5.0,
    };
    let (_, findings) = compare_series(&reference, &series(&shifted), &[tube, tube]);
    assert!(findings.is_empty(), "{findings:?}");
    assert!(regression::compare_events(run(0.0).event_times(), shifted.event_times(), 5.0).is_none());
    // Without the time tube the step's sample at the event instant is outside.
    let sharp = Tolerance { time: 0.0, ..tube };
    let (_, findings) = compare_series(&reference, &series(&shifted), &[sharp, sharp]);
    assert_eq!(findings[0].subject, "heater.on", "{findings:?}");

    // Half a kelvin higher: the heater stays on for about 250 s more. The first difference is
    // right after the reference's first switching (1053.6 s) and the report says so.
    let late = series(&run(0.5));
    let (vars, findings) = compare_series(&reference, &late, &[tube, tube]);
    let first = findings
        .iter()
        .filter_map(|f| f.first.map(|t| (t, f.subject.clone())))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap();
    let t_off = run(0.0).event_times()[0];
    assert!(
        first.0 > t_off && first.0 <= t_off + tube.time + 20.0,
        "{first:?}, off at {t_off}"
    );
    // The on/off signal leaves its tube at the first grid sample past the reference's switch
    // plus the time tube.
    let on = vars.iter().find(|v| v.name == "heater.on").unwrap();
    let expected = ((t_off + tube.time) / 20.0).ceil() * 20.0;
    assert_eq!(on.result.first.unwrap().time, expected, "{:?}", on.result);
}

#[test]
fn the_digest_of_a_run_is_rounded_and_reviewable() {
    let model = Session::new()
        .compile_file(root("systems/examples/thermostat.toml"))
        .unwrap();
    let spec = SimSpec {
        t_end: 7200.0,
        interval: Some(60.0),
        vars: Some(vec!["room.T".into(), "heater.on".into()]),
        ..SimSpec::default()
    };
    let out = model.simulate_rows(&model.params(), &spec, true).unwrap();
    let tight = model
        .simulate_rows(
            &model.params(),
            &SimSpec {
                rtol: 1e-9,
                ..spec.clone()
            },
            true,
        )
        .unwrap();
    let e = out.final_value("room.T").unwrap();
    let d = testing::digest_with(&out, &model, 4, &[("T_end", e, "K")]);
    // Solver noise stays below the rounding: a tighter tolerance gives the same digest.
    assert_eq!(
        d,
        testing::digest_with(
            &tight,
            &model,
            4,
            &[("T_end", tight.final_value("room.T").unwrap(), "K")]
        )
    );
    insta::assert_snapshot!("thermostat_digest", d);
}

/// `to` as a path relative to the directory `from` (both absolute): an experiment names its
/// system relative to itself.
fn relative_from(from: &Path, to: &Path) -> String {
    let up = from.components().count() - 1;
    let rest = to.strip_prefix("/").unwrap();
    format!("{}{}", "../".repeat(up), rest.display())
}

#[test]
fn an_experiment_case_compares_the_kpi_table_cell_by_cell() {
    // The validation experiment with the auxiliary load 1 % higher: every energy KPI moves.
    let dir = temp_dir("experiment");
    let exp = root("systems/ev_heat_pump/experiments/validation.toml");
    let text = std::fs::read_to_string(&exp).unwrap();
    let changed = text
        .replace(
            "system = \"../model.toml\"",
            &format!(
                "system = \"{}\"",
                relative_from(&dir, &root("systems/ev_heat_pump/model.toml"))
            ),
        )
        .replace(
            "reference = \"paper_reference.toml\"",
            &format!(
                "reference = \"{}\"",
                relative_from(&dir, &root("systems/ev_heat_pump/experiments/paper_reference.toml"))
            ),
        )
        .replace(
            "include = [\"paper_definitions.toml\"]",
            &format!(
                "include = [\"{}\"]",
                relative_from(&dir, &root("systems/ev_heat_pump/experiments/paper_definitions.toml"))
            ),
        )
        .replace("[scenario]\n", "[scenario]\noverrides = { P_aux = 404.0 }\n");
    assert_ne!(changed, text);
    std::fs::write(dir.join("validation.toml"), changed).unwrap();
    let file = copy_test_file(&dir.join("t"), "systems/ev_heat_pump/ev.test.toml", |t| {
        t.replace(
            &format!("{}/experiments/validation.toml", root("systems/ev_heat_pump").display()),
            dir.join("validation.toml").to_str().unwrap(),
        )
    });
    let report = dir.join("report");
    let (ok, stdout, _) = cli(&[
        "test",
        file.to_str().unwrap(),
        "--case",
        "validation",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(!ok, "{stdout}");
    let line = stdout.lines().next().unwrap();
    assert!(line.starts_with("FAIL ") && line.contains("::validation  "), "{line}");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    // The drive at 23 degC without HVAC uses the auxiliary load's energy too.
    assert!(
        md.contains("| `no_hvac_23C/constant/23 energy_Wh_per_km` |") && md.contains("**differs**"),
        "{md}"
    );
    // The distance driven is the cycle's, whatever the load.
    assert!(!md.contains("distance_m` "), "{md}");
    std::fs::remove_dir_all(dir).unwrap();
}
