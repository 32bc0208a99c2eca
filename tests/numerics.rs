//! Issue 17: NaN and infinity never reach a result. Every model of
//! `tests/corpus/numerics/` produces a non-finite value mid-run (a built-in
//! outside its domain, a media function far outside its range, in the wrong
//! phase or at a non-positive pressure, an overflow); `simulate` must stop
//! with the code in the file's `# expect:` header, at the equation's line,
//! exit non-zero and write no result file. And no file that `simulate` or
//! `run` writes for any file of the whole failing corpus contains NaN or
//! infinity.

#[path = "corpus/expect.rs"]
mod expect;

use std::path::{Path, PathBuf};
use std::process::Command;

fn corpus() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-numerics-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("corpus dir")
        .flatten()
        .map(|e| e.path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            toml_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "toml") {
            out.push(p);
        }
    }
}

/// Any file under `dir` whose text holds a NaN or an infinity.
fn non_finite_files(dir: &Path) -> Vec<String> {
    let mut bad = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let text = String::from_utf8_lossy(&std::fs::read(&p).unwrap_or_default()).to_lowercase();
            if text
                .split(|c: char| !c.is_ascii_alphanumeric())
                .any(|w| w == "nan" || w == "inf" || w == "infinity")
            {
                bad.push(p.display().to_string());
            }
        }
    }
    bad
}

#[test]
fn a_model_producing_nan_mid_run_fails_with_its_code_and_writes_nothing() {
    let mut files = Vec::new();
    toml_files(&corpus().join("numerics"), &mut files);
    assert!(files.len() >= 8, "only {} numerics models", files.len());
    let dir = scratch("run");
    for f in &files {
        let text = std::fs::read_to_string(f).expect("readable");
        let exp = expect::parse_header(&text).unwrap_or_else(|| panic!("{}: no # expect: header", f.display()));
        let csv = dir.join("out.csv");
        let out = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args([
                "simulate",
                f.to_str().unwrap(),
                "--stop",
                "3",
                "-o",
                csv.to_str().unwrap(),
            ])
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(!out.status.success(), "{name}: exit 0\n{stderr}");
        assert!(
            stderr.starts_with(&exp.code),
            "{name}: expected {}, got\n{stderr}",
            exp.code
        );
        // The equation that produced the value, with its place in the file.
        let place = format!("{name}:{}:", exp.line);
        assert!(stderr.contains(&place), "{name}: expected {place}\n{stderr}");
        assert!(stderr.contains("in equation `"), "{name}: {stderr}");
        assert!(!csv.exists(), "{name}: a failed run must not leave a result file");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn no_output_of_the_failing_corpus_holds_nan_or_infinity() {
    let mut files = Vec::new();
    toml_files(&corpus(), &mut files);
    assert!(files.len() > 80, "only {} corpus files", files.len());
    let dir = scratch("sweep");
    let mut wrote = 0;
    for (k, f) in files.iter().enumerate() {
        let out_dir = dir.join(k.to_string());
        std::fs::create_dir_all(&out_dir).expect("dir");
        let csv = out_dir.join("out.csv");
        let is_experiment = f.components().any(|c| c.as_os_str() == "experiments");
        let args: Vec<String> = if is_experiment {
            vec![
                "run".into(),
                f.display().to_string(),
                "--quiet".into(),
                "--out".into(),
                out_dir.join("run").display().to_string(),
            ]
        } else {
            vec![
                "simulate".into(),
                f.display().to_string(),
                "--stop".into(),
                "3".into(),
                "-o".into(),
                csv.display().to_string(),
            ]
        };
        let out = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args(&args)
            .output()
            .expect("runs");
        if out.status.success() {
            wrote += 1;
        }
        let bad = non_finite_files(&out_dir);
        assert!(bad.is_empty(), "{}: non-finite values in {bad:?}", f.display());
    }
    // The corpus is of failing models: almost none may succeed.
    assert!(wrote < files.len() / 4, "{wrote} of {} corpus files ran", files.len());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Slightly outside a media function's range the run goes on with the
/// function's extrapolation and `simulate` warns once per call site, naming
/// the call, the first time and the equation's place.
#[test]
fn slightly_outside_a_range_warns_and_the_run_completes() {
    const MODEL: &str = r#"[kirchhoff]
version = 1

[system]
name = "hot_saturation"
parameters.T0 = { default = 373.0, unit = "K" }
parameters.rate = { default = 0.5, unit = "K/s" }
variables.T = { unit = "K" }
variables.p = { unit = "Pa" }
equations = [
  'T = T0 + rate*time',
  'p = r134a_psat(T)',
]
"#;
    let dir = scratch("warn");
    let model = dir.join("hot_saturation.toml");
    std::fs::write(&model, MODEL).expect("write model");
    let csv = dir.join("out.csv");
    let run_with = |stop: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args(["simulate", model.to_str().unwrap(), "--stop", stop, "--interval", "0.5"])
            .args(extra)
            .arg("-o")
            .arg(&csv)
            .output()
            .expect("runs")
    };
    let run = |stop: &str| run_with(stop, &[]);
    // Up to 101 °C (374.15 K): the table's extrapolation, with a warning.
    let out = run("2");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning media::W001"))
        .collect();
    assert_eq!(warnings.len(), 1, "one warning per call site:\n{stderr}");
    assert!(
        warnings[0].contains("r134a_psat(T = 373.1")
            && warnings[0].contains("at t = 0.3")
            && warnings[0].contains("hot_saturation.toml:12:"),
        "{stderr}"
    );
    assert!(csv.exists() && non_finite_files(&dir).is_empty());
    // The strict policy makes the same extrapolation an error at its call, and writes nothing.
    std::fs::remove_file(&csv).expect("remove");
    let out = run_with("2", &["--strict-domains"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.starts_with("sim::E011"), "{stderr}");
    assert!(
        stderr.contains("r134a_psat(T = 373.1") && stderr.contains("hot_saturation.toml:12:"),
        "{stderr}"
    );
    assert!(!csv.exists());
    // Past the tolerated extrapolation: an error, and no result file.
    let out = run("5");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.starts_with("media::E001"), "{stderr}");
    assert!(stderr.contains("hot_saturation.toml:12:"), "{stderr}");
    assert!(!csv.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A DP stage whose run produces a NaN (here `sqrt` of a negative number at the 10 kW
/// control) is a failed run, never a cost: under `on_solver_failure = "infeasible"` the DP
/// avoids that control and every output is finite; by default the experiment aborts with a
/// code and leaves no results.
#[test]
fn a_dp_stage_producing_nan_is_infeasible_or_aborts_as_declared() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/experiments");
    let system = std::fs::read_to_string(root.join("toy_dp_system.toml")).expect("toy system");
    let system = system
        .replace(
            "variables.P_h = { unit = \"W\" }",
            "variables.P_h = { unit = \"W\" }\nvariables.margin = {}",
        )
        .replace(
            "  'P_h = batt_heat(time)',",
            "  'P_h = batt_heat(time)',\n  'margin = sqrt(0.7 - P_h / P_drive)',",
        );
    assert!(system.contains("sqrt(0.7 - P_h / P_drive)"), "the toy system changed");
    let exp = std::fs::read_to_string(root.join("toy_dp.toml")).expect("toy experiment");
    let exp = exp
        .replace("[case.full]\nstrategy = \"constant\"\ncontrols = { heat = 10.0 }\n", "")
        .replace("bounds_from = [\"none\", \"full\"]", "bounds_from = [\"none\"]");
    assert!(!exp.contains("case.full"), "the toy experiment changed");
    for (policy, ok) in [("infeasible", true), ("abort", false)] {
        let dir = scratch(&format!("dp-{policy}"));
        std::fs::write(dir.join("toy_dp_system.toml"), &system).expect("write");
        let text = exp.replace(
            "forward = \"reevaluate\"",
            &format!("forward = \"reevaluate\"\non_solver_failure = \"{policy}\""),
        );
        std::fs::write(dir.join("toy_dp.toml"), text).expect("write");
        let out_dir = dir.join("out");
        let out = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args([
                "run",
                dir.join("toy_dp.toml").to_str().unwrap(),
                "--quiet",
                "--threads",
                "1",
                "--out",
            ])
            .arg(&out_dir)
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.success(), ok, "{policy}: {stderr}");
        assert!(
            non_finite_files(&out_dir).is_empty(),
            "{policy}: {:?}",
            non_finite_files(&out_dir)
        );
        if ok {
            // Exactly the 10 kW third of the stage simulations failed: 25 of the 75 entries
            // that the pruned matrix needs (of the full grid's 288).
            let report = std::fs::read_to_string(out_dir.join("report.md")).expect("report");
            assert!(
                report.contains("75 stage simulations of the full grid's 288") && report.contains(", 25 infeasible"),
                "{report}"
            );
            let schedules = std::fs::read_to_string(out_dir.join("schedules.csv")).expect("schedules");
            let heat: Vec<&str> = schedules.lines().skip(1).filter_map(|l| l.rsplit(',').next()).collect();
            assert!(!heat.is_empty() && heat.iter().all(|h| *h != "10"), "{schedules}");
        } else {
            assert!(
                stderr.starts_with("experiment::E102") && stderr.contains("sim::E010"),
                "{stderr}"
            );
            assert!(!out_dir.join("kpis.csv").exists());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
