//! The command line gives no silent wrong answers: every value given on it
//! is converted or refused with a stable code (`cli::Ennn`) and a hint, and
//! the successful forms give the same results as their SI equivalents. The
//! tests run the real `kirchhoff` binary.

use std::path::PathBuf;
use std::process::Command;

const EV: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/ev_heat_pump/model.toml");
const THERMOSTAT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/examples/thermostat.toml");
const TWO_MASSES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/examples/two_masses.toml");
const CHAIN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/examples/chain.toml");
const FEATURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/examples/features.toml");

/// Runs the CLI; returns (success, stdout, stderr).
fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
        .args(args)
        .env_remove("KIRCHHOFF_LOG")
        .output()
        .expect("the binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ok(args: &[&str]) -> String {
    let (success, stdout, stderr) = run(args);
    assert!(success, "{args:?} failed:\n{stderr}");
    stdout
}

/// Runs a command that must fail with `code`; returns its stderr.
fn fails(args: &[&str], code: &str) -> String {
    let (success, stdout, stderr) = run(args);
    assert!(!success, "{args:?} succeeded:\n{stdout}");
    assert!(
        stderr.contains(&format!("{code}: ")) || stderr.contains(&format!("error[{code}]: ")),
        "{args:?}: expected {code}, got:\n{stderr}"
    );
    stderr
}

/// A fresh directory for one test's files.
fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-cli-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `target` (absolute) as a path relative to the absolute directory `dir`,
/// since an experiment names its system by a relative path.
fn relative_to(dir: &std::path::Path, target: &str) -> String {
    let up = dir.components().count().saturating_sub(1);
    format!("{}{}", "../".repeat(up), target.trim_start_matches('/'))
}

/// The CSV column `name` (header cell `name [unit]` or `name`) as numbers.
fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let j = header
        .iter()
        .position(|h| h.split(" [").next() == Some(name))
        .unwrap_or_else(|| panic!("no column `{name}` in {header:?}"));
    lines
        .map(|l| l.split(',').nth(j).expect("a cell").parse().expect("a number"))
        .collect()
}

// --set with units, on the EV model (T_amb and P_aux are declared in K and W).

#[test]
fn set_with_degc_gives_the_same_run_as_kelvin() {
    let base = [
        "simulate",
        EV,
        "--stop",
        "20",
        "--interval",
        "10",
        "--vars",
        "batt.T,winding.T",
    ];
    let with = |v: &str| {
        let mut a = base.to_vec();
        a.extend(["--set", v]);
        ok(&a)
    };
    let degc = with("T_amb=-15degC");
    let kelvin = with("T_amb=258.15");
    assert_eq!(degc, kelvin);
    // The bodies start at the ambient temperature (cold soak), so the setting took effect.
    assert!((column(&degc, "batt.T")[0] - 258.15).abs() < 1e-9, "{degc}");
    assert!((column(&degc, "winding.T")[0] - 258.15).abs() < 1e-9, "{degc}");
    let default = ok(&base);
    assert!((column(&default, "batt.T")[0] - 266.15).abs() < 1e-9, "{default}");
}

/// `-v` adds the solver statistics, not the JIT's compiled code (Cranelift
/// logs every function's IR at `info`).
#[test]
fn verbose_output_shows_statistics_not_compiler_internals() {
    let (success, _, stderr) = run(&["simulate", EV, "--stop", "5", "--interval", "5", "-v"]);
    assert!(success, "{stderr}");
    assert!(
        stderr.contains("solver statistics:") && stderr.contains("rhs evaluations"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("cranelift") && !stderr.contains("function u0:"),
        "{stderr}"
    );
    assert!(
        stderr.lines().count() < 40,
        "{} lines:\n{stderr}",
        stderr.lines().count()
    );
}

/// The step budget is the user's: too small a one stops the run with
/// `sim::E003` and a help line that names the flag, and the flag is obeyed.
#[test]
fn max_steps_bounds_a_run_and_its_error_says_how_to_raise_it() {
    let args = ["simulate", EV, "--stop", "20", "--interval", "20", "--max-steps"];
    let err = fails(&[&args[..], &["5"]].concat(), "sim::E003");
    assert!(
        err.contains("too many steps (5)") && err.contains("help: raise the step budget (`--max-steps`"),
        "{err}"
    );
    let out = ok(&[&args[..], &["100000"]].concat());
    assert_eq!(out.lines().count(), 3, "{out}");
    // A budget of no steps is a setting error, found before compiling.
    let err = fails(&[&args[..], &["0"]].concat(), "cli::E011");
    assert!(err.contains("--max-steps 0: must be a positive"), "{err}");
}

#[test]
fn set_with_kw_gives_the_same_run_as_watts() {
    let base = [
        "simulate",
        THERMOSTAT,
        "--stop",
        "600",
        "--interval",
        "300",
        "--vars",
        "room.T",
    ];
    let with = |v: &str| {
        let mut a = base.to_vec();
        a.extend(["--set", v]);
        ok(&a)
    };
    // `heater.P` is declared in kW in the component, so in the flat model it is in W.
    let kw = with("heater.P=0.4kW");
    assert_eq!(kw, with("heater.P=400"));
    assert_eq!(kw, with("heater.P=400W"));
    assert_ne!(kw, ok(&base), "a 0.4 kW heater must differ from the default 1.5 kW");
}

#[test]
fn set_rejects_a_unit_of_the_wrong_dimension() {
    let e = fails(&["simulate", EV, "--stop", "1", "--set", "P_aux=0.4kJ"], "cli::E004");
    assert!(e.contains("`kJ` is J but `P_aux` is in W"), "{e}");
}

#[test]
fn set_rejects_unknown_unit_text() {
    let e = fails(
        &["simulate", THERMOSTAT, "--stop", "1", "--set", "heater.P=2kWatt"],
        "cli::E003",
    );
    assert!(e.contains("`kWatt` is not a unit"), "{e}");
}

#[test]
fn set_rejects_a_temperature_below_absolute_zero_and_suggests_degc() {
    let e = fails(&["simulate", EV, "--stop", "1", "--set", "T_amb=-7"], "cli::E007");
    assert!(e.contains("-7 K is below absolute zero"), "{e}");
    assert!(e.contains("help: did you mean `T_amb=-7degC` (266.15 K)?"), "{e}");
    let e = fails(
        &["simulate", THERMOSTAT, "--stop", "1", "--set", "T_out=-300degC"],
        "cli::E007",
    );
    assert!(e.contains("below absolute zero"), "{e}");
}

#[test]
fn set_refuses_an_implausibly_cold_bare_kelvin_value() {
    let e = fails(
        &["simulate", THERMOSTAT, "--stop", "1", "--set", "T_out=20"],
        "cli::E008",
    );
    assert!(e.contains("did you mean `T_out=20degC` (293.15 K)?"), "{e}");
    assert!(e.contains("Write `T_out=20K` if you mean kelvin"), "{e}");
    // With the unit written out the value is taken as given.
    ok(&["simulate", THERMOSTAT, "--stop", "1", "--set", "T_out=150K"]);
}

#[test]
fn set_refuses_degc_for_a_temperature_difference() {
    // `bms.dT_hyst` style parameters (default 1 K) are differences: 1 degC would be 274.15 K.
    let e = fails(&["simulate", EV, "--stop", "1", "--set", "K1=1degC"], "cli::E009");
    assert!(e.contains("`K1` is a temperature difference (default 1 K)"), "{e}");
    assert!(e.contains("help: give the difference in K: `K1=1K`"), "{e}");
}

#[test]
fn set_of_an_unknown_name_suggests_the_close_one() {
    let e = fails(&["simulate", EV, "--stop", "1", "--set", "batt.ns=100"], "cli::E005");
    assert!(e.contains("no parameter named `batt.ns` in the model"), "{e}");
    assert!(e.contains("help: did you mean `batt.nS`?"), "{e}");
}

#[test]
fn set_of_a_structural_parameter_says_it_needs_a_recompile() {
    let e = fails(&["simulate", CHAIN, "--stop", "1", "--set", "rod.N=5"], "cli::E006");
    assert!(e.contains("`rod.N` is a structural parameter"), "{e}");
    assert!(
        e.contains("components/examples/thermal.toml:32:"),
        "declaration location: {e}"
    );
    assert!(
        e.contains("need a recompile: change the value in the model file"),
        "{e}"
    );
}

#[test]
fn set_of_a_table_or_a_variable_says_what_it_is() {
    let e = fails(&["simulate", FEATURES, "--stop", "1", "--set", "power=3"], "cli::E005");
    assert!(
        e.contains("`power` is a table") && e.contains("--set-table power=FILE.csv"),
        "{e}"
    );
    let e = fails(
        &["simulate", TWO_MASSES, "--stop", "1", "--set", "hot.T=300"],
        "cli::E005",
    );
    assert!(e.contains("`hot.T` is a variable, not a parameter"), "{e}");
}

#[test]
fn set_rejects_malformed_assignments_and_numbers() {
    let e = fails(&["simulate", TWO_MASSES, "--stop", "1", "--set", "wall.G"], "cli::E001");
    assert!(e.contains("--set expects NAME=VALUE, got `wall.G`"), "{e}");
    let e = fails(
        &["simulate", TWO_MASSES, "--stop", "1", "--set", "wall.G=fast"],
        "cli::E002",
    );
    assert!(e.contains("`fast` is not a number"), "{e}");
}

// --vars

#[test]
fn vars_with_a_typo_gives_one_did_you_mean() {
    let (success, _, stderr) = run(&["simulate", EV, "--stop", "1", "--vars", "batt.t"]);
    assert!(!success);
    assert!(
        stderr.ends_with("cli::E012: no variable named `batt.t` in the model\n  help: did you mean `batt.T`?\n"),
        "{stderr}"
    );
    assert!(!stderr.contains("did you mean `did you mean"), "{stderr}");
}

#[test]
fn vars_take_an_array_element_by_its_exact_name() {
    // `[` starts a glob class, but a name that exists is taken as written.
    let chain = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/examples/chain.toml");
    let csv = ok(&[
        "simulate",
        chain,
        "--stop",
        "10",
        "--interval",
        "5",
        "--vars",
        "rod.cap[2].T",
    ]);
    let header = csv.lines().next().expect("header");
    assert_eq!(header, "time [s],rod.cap[2].T [K]");
}

#[test]
fn vars_accept_glob_patterns() {
    let csv = ok(&[
        "simulate",
        TWO_MASSES,
        "--stop",
        "10",
        "--interval",
        "5",
        "--vars",
        "hot.*,wall.a.Q_flow",
    ]);
    let header = csv.lines().next().expect("header");
    assert!(header.starts_with("time [s],hot.T [K],"), "{header}");
    assert!(
        header
            .split(',')
            .skip(1)
            .all(|h| h.starts_with("hot.") || h == "wall.a.Q_flow [W]"),
        "{header}"
    );
    let e = fails(
        &["simulate", TWO_MASSES, "--stop", "10", "--vars", "hto.*"],
        "cli::E013",
    );
    assert!(e.contains("the pattern `hto.*` matches no variable"), "{e}");
    assert!(e.contains("did you mean `hot`?"), "{e}");
}

#[test]
fn list_vars_names_kind_unit_and_doc() {
    let out = ok(&["simulate", FEATURES, "--list-vars"]);
    let row = |name: &str| -> Vec<String> {
        out.lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no row `{name}` in\n{out}"))
            .split_whitespace()
            .map(str::to_string)
            .collect()
    };
    assert_eq!(
        out.lines().next().map(|l| l.split_whitespace().collect::<Vec<_>>()),
        Some(vec!["name", "kind", "unit", "doc"])
    );
    assert_eq!(row("body.T")[1..3], ["state", "K"]);
    assert_eq!(row("Q_amb")[1..3], ["algebraic", "W"]);
    assert_eq!(row("P_req")[1..3], ["input", "W"]);
    assert_eq!(row("body.resets")[1], "discrete");
    assert_eq!(row("G_amb")[1..3], ["parameter", "W/K"]);
    assert_eq!(row("tau")[1..3], ["parameter", "s"]);
    assert_eq!(row("rod.N")[1], "structural");
    assert_eq!(row("power")[1..3], ["table", "W"]);
    let docs = ok(&["simulate", FEATURES, "--list-vars", "src.*"]);
    assert!(docs.lines().skip(1).all(|l| l.starts_with("src.")), "{docs}");
    assert!(docs.contains("src.eff"), "{docs}");
    fails(&["simulate", FEATURES, "--list-vars", "nothing.*"], "cli::E013");
}

// Negative numbers and time ranges.

#[test]
fn negative_times_parse_and_a_stop_before_start_is_refused() {
    let e = fails(&["simulate", TWO_MASSES, "--stop", "-10"], "cli::E010");
    assert!(e.contains("--stop -10 is not after --start 0"), "{e}");
    let e = fails(&["simulate", TWO_MASSES, "--start", "5", "--stop", "5"], "cli::E010");
    assert!(e.contains("--stop 5 is not after --start 5"), "{e}");
    let csv = ok(&[
        "simulate",
        TWO_MASSES,
        "--start",
        "-10",
        "--stop",
        "10",
        "--interval",
        "10",
        "--vars",
        "hot.T",
    ]);
    assert_eq!(column(&csv, "time"), vec![-10.0, 0.0, 10.0]);
    let e = fails(
        &["simulate", TWO_MASSES, "--stop", "1", "--interval", "-1"],
        "cli::E011",
    );
    assert!(e.contains("--interval -1: must be a positive finite number"), "{e}");
    fails(&["simulate", TWO_MASSES, "--stop", "1", "--rtol", "-1e-6"], "cli::E011");
    fails(&["simulate", TWO_MASSES, "--stop", "1e-3", "--atol", "0"], "cli::E011");
}

// --set-table

const TABLE_MODEL: &str = r#"
[kirchhoff]
version = 1

[system]
name = "tabled"
tables.q = { x = [0.0, 30.0, 60.0], values = [100.0, 200.0, 300.0], arg_units = ["s"], unit = "W" }
variables.E = { unit = "J", start = 0.0, fixed = true }
equations = ['der(E) = q(time)']
"#;

#[test]
fn set_table_reads_csv_with_header_units() {
    let dir = temp_dir("table");
    let model = dir.join("tabled.toml");
    std::fs::write(&model, TABLE_MODEL).expect("write model");
    let si = dir.join("si.csv");
    std::fs::write(&si, "# heat request\nt, P\n0, 250\n30, 500\n60, 125\n").expect("write");
    let scaled = dir.join("scaled.csv");
    std::fs::write(&scaled, "t [min], P [kW]\n0, 0.25\n0.5, 0.5\n1, 0.125\n").expect("write");
    let m = model.to_str().unwrap();
    let base = ["simulate", m, "--stop", "60", "--interval", "30"];
    let with = |f: &PathBuf| {
        let mut a = base.to_vec();
        let s = format!("q={}", f.display());
        a.extend(["--set-table", &s]);
        ok(&a)
    };
    let a = with(&si);
    assert_eq!(a, with(&scaled));
    // The integral of the new piecewise-linear profile: 30 (250+500)/2 + 30 (500+125)/2.
    let e = column(&a, "E");
    assert!((e[2] - 20625.0).abs() < 0.1, "{a}");
    assert_ne!(a, ok(&base));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn set_table_refuses_bad_data_with_the_place() {
    let dir = temp_dir("badtable");
    let model = dir.join("tabled.toml");
    std::fs::write(&model, TABLE_MODEL).expect("write model");
    let m = model.to_str().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        p.display().to_string()
    };
    let sim = |arg: String, code: &str| fails(&["simulate", m, "--stop", "1", "--set-table", &arg], code);
    let short = write("short.csv", "t,P\n0,1\n60,2\n");
    let e = sim(format!("q={short}"), "cli::E015");
    assert!(e.contains("2 rows, but table `q` has 3 points"), "{e}");
    let unsorted = write("unsorted.csv", "t,P\n0,1\n60,2\n30,3\n");
    let e = sim(format!("q={unsorted}"), "cli::E015");
    assert!(
        e.contains(&format!(
            "{unsorted}:4:1: breakpoint 30 is not above the one before (60)"
        )),
        "{e}"
    );
    let cell = write("cell.csv", "t,P\n0,1\n30,x\n60,3\n");
    let e = sim(format!("q={cell}"), "cli::E015");
    assert!(e.contains(&format!("{cell}:3:4: `x` is not a number")), "{e}");
    let wrong_unit = write("unit.csv", "t [K],P\n0,1\n30,2\n60,3\n");
    let e = sim(format!("q={wrong_unit}"), "cli::E004");
    assert!(e.contains("column `t [K]` is K but table `q` needs s"), "{e}");
    let e = sim(format!("qq={short}"), "cli::E014");
    assert!(
        e.contains("no table named `qq`") && e.contains("did you mean `q`?"),
        "{e}"
    );
    let e = sim(format!("q={}", dir.join("missing.csv").display()), "cli::E016");
    assert!(e.contains("missing.csv"), "{e}");
    let e = fails(
        &[
            "simulate",
            FEATURES,
            "--stop",
            "1",
            "--set-table",
            &format!("src.eff={short}"),
        ],
        "cli::E015",
    );
    assert!(e.contains("`src.eff` is a 2-D table"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

// `kirchhoff run`: settings and bindings are coded errors, not I/O errors.

#[test]
fn run_reports_bad_settings_and_bindings_with_their_codes() {
    let dir = temp_dir("run");
    let validation = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systems/ev_heat_pump/experiments/validation.toml"
    );
    let text = std::fs::read_to_string(validation).expect("the validation experiment");
    let exp = dir.join("bad_binding.toml");
    let text = text
        .replace(
            "system = \"../model.toml\"",
            &format!("system = \"{}\"", relative_to(&dir, EV)),
        )
        .replace(
            "reference = \"paper_reference.toml\"",
            &format!(
                "reference = \"{}\"",
                relative_to(
                    &dir,
                    concat!(
                        env!("CARGO_MANIFEST_DIR"),
                        "/systems/ev_heat_pump/experiments/paper_reference.toml"
                    )
                )
            ),
        )
        .replace(
            "include = [\"paper_definitions.toml\"]",
            &format!(
                "include = [\"{}\"]",
                relative_to(
                    &dir,
                    concat!(
                        env!("CARGO_MANIFEST_DIR"),
                        "/systems/ev_heat_pump/experiments/paper_definitions.toml"
                    )
                )
            ),
        )
        .replace("ambient = \"T_amb\"", "ambient = \"T_ambient\"");
    std::fs::write(&exp, text).expect("write");
    let out = dir.join("out");
    let (e, o) = (exp.to_str().unwrap(), out.to_str().unwrap());
    let err = fails(&["run", e, "--out", o], "cli::E017");
    assert!(
        err.contains("[model] ambient = \"T_ambient\": the system has no parameter of that name"),
        "{err}"
    );
    assert!(!out.join("manifest.json").exists());
    let err = fails(&["run", e, "--out", o, "--rtol", "-1e-4"], "cli::E011");
    assert!(
        err.contains("--rtol -0.0001: must be a positive finite number"),
        "{err}"
    );
    fails(&["run", e, "--out", o, "--threads", "0"], "cli::E011");
    let err = fails(
        &["run", dir.join("missing.toml").to_str().unwrap(), "--out", o],
        "cli::E016",
    );
    assert!(err.contains("missing.toml"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `kirchhoff check` on a reference-values file validates it on its own: the paper's file
/// passes with its counts, a misspelt KPI is `experiment::E003` at its line.
#[test]
fn check_validates_a_reference_file() {
    let paper = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systems/ev_heat_pump/experiments/paper_reference.toml"
    );
    let out = ok(&["check", paper]);
    assert!(out.contains("ok (reference values `paper`)"), "{out}");
    assert!(
        out.contains("KPI rows            35") && out.contains("schedules           9"),
        "{out}"
    );
    // A reference file alone is checked for its structure; its KPI names are checked against
    // an experiment that uses it (`tests/corpus/bindings/reference_bad_key.toml`).
    let dir = temp_dir("check-ref");
    let bad = dir.join("bad_reference.toml");
    std::fs::write(
        &bad,
        "[kirchhoff]\nversion = 1\n[reference]\nlabel = \"bench\"\n[[reference.kpis]]\nambient_C = -7.0\nrow = \"none\"\nrange_km = \"111.1\"\n",
    )
    .unwrap();
    let e = fails(&["check", bad.to_str().unwrap()], "experiment::E002");
    assert!(e.contains("bad_reference.toml:8:12"), "{e}");
}

/// `kirchhoff check` on an experiment compiles its system with the scenario's
/// cycle and resolves its bindings, and runs nothing: a misspelt binding is
/// `cli::E017` and no output directory appears.
#[test]
fn check_validates_an_experiment_without_running_it() {
    let exp = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments/mini_dp.toml");
    let out = ok(&["check", exp]);
    assert!(out.contains("ok (experiment `mini_dp`)"), "{out}");
    assert!(
        out.contains("wltc_class3b (600 s) x 1 = 600 s")
            && out.contains("controls            heat [kW]")
            && out.contains("bindings            ok (names and units)"),
        "{out}"
    );
    let dir = temp_dir("check-exp");
    let text = std::fs::read_to_string(exp)
        .unwrap()
        .replace(
            "../../systems",
            &relative_to(&dir, concat!(env!("CARGO_MANIFEST_DIR"), "/systems")),
        )
        .replace("change(Q_cab_in)", "change(Q_cab_inn)");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, text).unwrap();
    let err = fails(&["check", bad.to_str().unwrap()], "cli::E017");
    assert!(err.contains("Q_cab_inn"), "{err}");
    let missing = bad.to_str().unwrap().replace("bad.toml", "missing.toml");
    let (success, _, err) = run(&["check", &missing]);
    assert!(
        !success && err.contains("error[model::E025]") && err.contains("missing.toml"),
        "{err}"
    );
    assert!(std::fs::read_dir(&dir).unwrap().count() == 1, "check wrote files");
}

/// Broken command lines, each with the whole message it gives (code, place and hint), run from
/// the checkout with relative paths so the transcript is the same on every machine. A hint that
/// regresses, or a new error without a code, shows up in review of this snapshot.
#[test]
fn broken_command_lines_transcript() {
    let cases: &[&[&str]] = &[
        &[
            "simulate",
            "systems/examples/two_masses.toml",
            "--stop",
            "1",
            "--set",
            "wall.G",
        ],
        &[
            "simulate",
            "systems/examples/two_masses.toml",
            "--stop",
            "1",
            "--set",
            "wall.G=ten",
        ],
        &[
            "simulate",
            "systems/examples/two_masses.toml",
            "--stop",
            "1",
            "--set",
            "wall.G=10 W/Kelvin",
        ],
        &[
            "simulate",
            "systems/ev_heat_pump/model.toml",
            "--stop",
            "1",
            "--set",
            "P_aux=0.4kJ",
        ],
        &[
            "simulate",
            "systems/ev_heat_pump/model.toml",
            "--stop",
            "1",
            "--set",
            "batt.ns=100",
        ],
        &[
            "simulate",
            "systems/examples/chain.toml",
            "--stop",
            "1",
            "--set",
            "rod.N=5",
        ],
        &[
            "simulate",
            "systems/ev_heat_pump/model.toml",
            "--stop",
            "1",
            "--set",
            "T_amb=-7",
        ],
        &[
            "simulate",
            "systems/ev_heat_pump/model.toml",
            "--stop",
            "1",
            "--set",
            "T_amb=20",
        ],
        &[
            "simulate",
            "systems/ev_heat_pump/model.toml",
            "--stop",
            "1",
            "--set",
            "K1=1degC",
        ],
        &["simulate", "systems/examples/two_masses.toml", "--stop", "-10"],
        &[
            "simulate",
            "systems/examples/two_masses.toml",
            "--stop",
            "1",
            "--rtol",
            "-1e-6",
        ],
        &[
            "simulate",
            "systems/ev_heat_pump/model.toml",
            "--stop",
            "1",
            "--vars",
            "batt.t",
        ],
        &[
            "simulate",
            "systems/examples/features.toml",
            "--stop",
            "1",
            "--vars",
            "nothing.*",
        ],
        &[
            "simulate",
            "systems/examples/features.toml",
            "--stop",
            "1",
            "--set-table",
            "qq=missing.csv",
        ],
        &[
            "simulate",
            "systems/examples/features.toml",
            "--stop",
            "1",
            "--set-table",
            "power=missing.csv",
        ],
        &["simulate", "systems/examples/nothing.toml", "--stop", "1"],
        &["check", "tests/corpus/unbalanced_too_few.toml"],
        &["check", "tests/corpus/libraries/unbalanced_leaf.toml"],
        &["check", "tests/corpus/experiments/unknown_key.toml"],
        &[
            "run",
            "systems/ev_heat_pump/experiments/nothing.toml",
            "--out",
            "/tmp/kirchhoff-never-written",
        ],
        &[
            "run",
            "tests/corpus/bindings/misspelt_ambient.toml",
            "--out",
            "/tmp/kirchhoff-never-written",
        ],
        &[
            "run",
            "tests/experiments/toy_dp.toml",
            "--out",
            "/tmp/kirchhoff-never-written",
            "--shard",
            "0/3",
        ],
        &["merge", "tests/experiments", "--out", "/tmp/kirchhoff-never-written"],
        &[
            "export-fmu",
            "systems/examples/two_masses.toml",
            "-o",
            "/nonexistent-dir/x.fmu",
            "--fmi",
            "3",
        ],
    ];
    let mut transcript = String::new();
    for args in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args(*args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env_remove("KIRCHHOFF_LOG")
            .output()
            .expect("the binary runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains("::E"), "{args:?}: no code in\n{stderr}");
        transcript += &format!(
            "$ kirchhoff {}\n{}\n(exit {})\n\n",
            args.join(" "),
            stderr.trim_end(),
            out.status.code().unwrap_or(-1)
        );
    }
    insta::assert_snapshot!("broken_command_lines", transcript);
}

/// `kirchhoff plot` of a simulation's CSV writes an SVG with one chart per unit; a misspelt
/// column has a did-you-mean, a file that is not a simulation CSV a code.
#[test]
fn plot_draws_a_simulation_csv_and_refuses_other_files() {
    let dir = temp_dir("plot");
    let csv = dir.join("th.csv");
    ok(&[
        "simulate",
        THERMOSTAT,
        "--stop",
        "600",
        "--interval",
        "10",
        "-o",
        csv.to_str().unwrap(),
    ]);
    let svg = dir.join("th.svg");
    ok(&["plot", csv.to_str().unwrap(), "--vars", "room.T,heater.*"]);
    let text = std::fs::read_to_string(&svg).expect("the SVG is written beside the CSV");
    assert!(
        text.contains("room.T") && text.contains("[K]") && text.contains("[W]"),
        "{text}"
    );
    let e = fails(&["plot", csv.to_str().unwrap(), "--vars", "room.t"], "cli::E012");
    assert!(e.contains("did you mean `room.T`?"), "{e}");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "a,b\n1,2\n").unwrap();
    fails(&["plot", bad.to_str().unwrap()], "cli::E020");
}

/// `--linear-solver` forces either LU; both reach the same final state of a stiff problem to
/// well inside the run's tolerance (rtol 1e-6), and a misspelt choice is refused by clap.
#[test]
fn linear_solver_choice_gives_the_same_run() {
    let orego = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/testset/orego.toml");
    let last = |lin: &str| {
        let csv = ok(&[
            "simulate",
            orego,
            "--stop",
            "360",
            "--interval",
            "360",
            "--vars",
            "y2",
            "--linear-solver",
            lin,
        ]);
        *column(&csv, "y2").last().expect("a final row")
    };
    let (sparse, dense) = (last("sparse"), last("dense"));
    assert!((sparse - dense).abs() < 1e-6 * sparse.abs(), "{sparse} vs {dense}");
    // The Bari test set's reference y2(360) = 1228.178521549917, to the run's accuracy.
    assert!((dense - 1228.178521549917).abs() < 1e-4 * 1228.2, "{dense}");
    let (success, _, stderr) = run(&["simulate", orego, "--stop", "1", "--linear-solver", "lu"]);
    assert!(!success && stderr.contains("--linear-solver"), "{stderr}");
}
