//! End-to-end runs of the experiments layer on the toy back end.

mod common;

use std::fs;
use std::path::Path;

use common::{Toy, TOY_DP};
use kirchhoff_experiment::*;

fn parse(text: &str) -> Experiment {
    parse_experiment(0, text).unwrap_or_else(|d| panic!("{d:#?}"))
}

fn run(exp: &Experiment, toy: &Toy, dir: &Path, threads: usize) -> Result<Results, ExperimentError> {
    let mut o = RunOptions::new(dir);
    o.threads = Some(threads);
    o.checkpoint_every = 50;
    o.inputs = vec![("experiment.toml".into(), TOY_DP.into())];
    run_experiment(exp, toy, &o)
}

/// The toy measuring what `exp` reads.
fn toy(coupled: bool, exp: &Experiment) -> Toy {
    Toy::for_exp(coupled, exp)
}

/// All files under `dir` (relative path → bytes), except checkpoints.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(dir).unwrap().to_string_lossy().to_string();
            if rel.starts_with("checkpoints") {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((rel, fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// The measured values of a continuous run at -7 °C over 1800 s of `schedule` (one row of
/// control values per stage of `stage_s`, in kW).
fn measured(toy: &Toy, schedule: &[Vec<f64>], stage_s: f64) -> Measured {
    let req = RunRequest {
        ambient_K: -7.0 + ZERO_C,
        t0: 0.0,
        t_end: 1800.0,
        schedule: schedule
            .iter()
            .enumerate()
            .map(|(k, q)| (k as f64 * stage_s, q.iter().map(|x| x * 1000.0).collect()))
            .collect(),
        start: None,
        overrides: vec![],
        series: None,
        snapshot_times: vec![],
    };
    toy.run(&mut (), &req).unwrap().measured
}

/// The whole-run cost terms of a continuous run (terminal terms included).
fn terms(toy: &Toy, exp: &Experiment, schedule: &[Vec<f64>], stage_s: f64) -> Vec<f64> {
    let meta = RunMeta {
        t0: 0.0,
        t_end: 1800.0,
        repeat: 1.0,
        ambient_K: -7.0 + ZERO_C,
    };
    cost_terms(exp, &measured(toy, schedule, stage_s), &meta, true)
}

/// Total normalised cost of a continuous run of `schedule` (the same J as the DP's).
fn cost(toy: &Toy, exp: &Experiment, schedule: &[Vec<f64>], w: &[f64], base: &[f64]) -> f64 {
    let t = terms(toy, exp, schedule, 600.0);
    (0..t.len()).map(|i| w[i] * t[i] / base[i]).sum()
}

/// A KPI of a run by name.
fn kpi(exp: &Experiment, r: &RunRecord, name: &str) -> f64 {
    kpi_value(exp, &r.kpis, name).unwrap_or_else(|| panic!("no KPI {name}"))
}

/// The first control of each stage of a DP record.
fn heat(d: &DpRecord) -> Vec<f64> {
    d.values.iter().map(|v| v[0]).collect()
}

#[test]
fn dp_end_to_end_matches_exhaustive_optimum_and_writes_outputs() {
    let exp = parse(TOY_DP);
    let toy = toy(false, &exp);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let res = run(&exp, &toy, &out, 2).unwrap();

    // Rows: none, full, then one per weighting.
    let rows: Vec<(&str, &str, &str)> = res
        .runs
        .iter()
        .map(|r| (r.case.as_str(), r.strategy.as_str(), r.weights.as_str()))
        .collect();
    assert_eq!(
        rows,
        vec![
            ("none", "constant", ""),
            ("full", "constant", ""),
            ("dp", "dp", "Neutral N"),
            ("dp", "dp", "Battery E"),
            ("dp", "dp", "Cabin N")
        ]
    );
    // Full heating warms the battery, none does not.
    let none = kpi(&exp, &res.runs[0], "final_battery_C");
    let full = kpi(&exp, &res.runs[1], "final_battery_C");
    assert!(none < -3.0 && full > 15.0, "{none} {full}");

    // Exhaustive search over all 4^3 schedules with continuous runs gives the true optimum.
    let base = terms(&toy, &exp, &[], 600.0);
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    let set = dp.control_set();
    assert_eq!(set.len(), 4);
    for (ws, rec) in dp.weights.iter().zip(&res.dp) {
        let mut best = (f64::INFINITY, vec![]);
        for i in 0..64 {
            let s: Vec<Vec<f64>> = (0..3).map(|k| set[(i >> (2 * k)) & 3].clone()).collect();
            let c = cost(&toy, &exp, &s, &ws.w, &base);
            if c < best.0 {
                best = (c, s);
            }
        }
        assert!(rec.infeasible_stage.is_none());
        // The DP's schedule, re-simulated, is optimal up to the grid interpolation error.
        assert!(
            rec.resimulated_cost <= best.0 + 2e-3,
            "{}: dp {:?} cost {} vs optimum {:?} {}",
            ws.name,
            rec.values,
            rec.resimulated_cost,
            best.1,
            best.0
        );
        // ... and its re-simulated cost is the continuous run's, by the same formulas.
        let own = cost(&toy, &exp, &rec.values, &ws.w, &base);
        assert!(
            (own - rec.resimulated_cost).abs() <= 1e-12 * own.abs(),
            "{own} vs {}",
            rec.resimulated_cost
        );
        // Decoupled toy: stage-wise reconstruction equals the continuous run.
        assert!(rec.max_gap.iter().all(|g| *g < 1e-9), "{:?}", rec.max_gap);
        assert!((rec.forward_cost - rec.resimulated_cost).abs() < 1e-9);
        assert_eq!(rec.reconstructed.t.len(), 31);
        assert_eq!(rec.units[0].text, "degC");
        assert!(
            rec.grid[0].iter().all(|x| (x / 2.0 - (x / 2.0).round()).abs() < 1e-9),
            "a °C grid"
        );
    }
    // The weightings disagree, so the test exercises the weighting.
    assert_ne!(res.dp[1].values, res.dp[2].values);

    for f in [
        "manifest.json",
        "kpis.csv",
        "kpis.md",
        "schedules.csv",
        "reconstruction.csv",
        "report.md",
        "inputs/experiment.json",
        "inputs/experiment.toml",
        "inputs/build.json",
        "series/none_m7C.csv",
        "series/dp_neutral_n_m7C.csv",
        "series/dp_neutral_n_m7C_reconstructed.csv",
        "plots/schedules_dp_m7C.svg",
        "plots/profiles_cabin_t_dp_m7C.svg",
        "plots/reconstruction_cabin_n_dp_m7C.svg",
        "checkpoints/dp_m7C.json",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    assert!(!fs::read_dir(&out)
        .unwrap()
        .any(|e| e.unwrap().file_name().to_string_lossy().starts_with(".tmp")));
    let csv = fs::read_to_string(out.join("kpis.csv")).unwrap();
    assert!(
        csv.starts_with(
            "case,strategy,weights,ambient_C,energy_Wh_per_km,range_km,mean_cabin_C,final_battery_C,final_soc,j1_ocv_energy_J,j2_soc_drop,j3_discomfort_Ks\n"
        ),
        "{csv}"
    );
    assert!(csv.contains("\ndp,dp,Neutral N,-7,"));
    let sched = fs::read_to_string(out.join("schedules.csv")).unwrap();
    assert_eq!(sched.lines().count(), 1 + 3 * 3);
    assert!(
        sched.starts_with("case,weights,ambient_C,stage,start_s,heat [kW]\n"),
        "{sched}"
    );
    let svg = fs::read_to_string(out.join("plots/schedules_dp_m7C.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Neutral N") && svg.contains("<polyline"));
    let report = fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("| Neutral N |") && report.contains("Recommended `heat` schedule by thirds"),
        "{report}"
    );
    // Without a reference file the report has no reference columns; it shows the `[report]`
    // KPIs, each titled by its name and unit.
    assert!(
        !report.contains("paper")
            && report.contains("| row | energy_Wh_per_km (Wh/km) | range_km (km) | mean_cabin_C (°C) |\n"),
        "{report}"
    );
    assert!(
        report.contains("| j1 | J | `change(E_ocv)` | by the DP baseline's whole run |"),
        "{report}"
    );
    assert!(svg.contains("Schedule of heat, dp at"), "{svg}");
}

#[test]
fn coupled_static_state_shows_a_reconstruction_gap() {
    let exp = parse(TOY_DP);
    let toy = toy(true, &exp);
    let dir = tempfile::tempdir().unwrap();
    let res = run(&exp, &toy, dir.path(), 2).unwrap();
    // Heating changes the heater core, which the stage runs take from the no-heating profile,
    // so the reconstruction over-predicts the cabin temperature where the DP heats (Fig. 19b).
    let heated = res
        .dp
        .iter()
        .find(|d| heat(d).iter().any(|q| *q > 0.0))
        .expect("some weighting heats");
    assert!(heated.max_gap[0] > 0.05, "{:?}", heated.max_gap);
}

#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let exp = parse(TOY_DP);
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("t1");
    let b = dir.path().join("t2");
    run(&exp, &toy(true, &exp), &a, 1).unwrap();
    run(&exp, &toy(true, &exp), &b, 2).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), fb.len());
    for ((na, ba), (nb, bb)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs");
    }
    assert_eq!(
        fs::read(a.join("checkpoints/dp_m7C.json")).unwrap(),
        fs::read(b.join("checkpoints/dp_m7C.json")).unwrap()
    );
}

#[test]
fn interrupted_run_leaves_no_results_and_resumes_bit_identically() {
    let exp = parse(TOY_DP);
    let dir = tempfile::tempdir().unwrap();
    let fresh = dir.path().join("fresh");
    let clean = toy(true, &exp);
    run(&exp, &clean, &fresh, 2).unwrap();
    let fresh_runs = clean.runs();

    // A complete earlier result in the same directory must disappear when a new run starts.
    let resumed = dir.path().join("resumed");
    run(&exp, &toy(true, &exp), &resumed, 1).unwrap();
    assert!(resumed.join("manifest.json").is_file());
    fs::remove_file(resumed.join("checkpoints/dp_m7C.json")).unwrap();

    // Fail in the middle of the (pruned) cost matrix (2 baseline runs, then stage runs).
    let mut failing = toy(true, &exp);
    failing.fail_after = Some(150);
    let err = run(&exp, &failing, &resumed, 1).unwrap_err();
    assert_eq!(err.code(), "experiment::E102", "{err}");
    for f in ["manifest.json", "kpis.csv", "kpis.md", "report.md", "schedules.csv"] {
        assert!(!resumed.join(f).exists(), "{f} survived an interrupted run");
    }
    assert!(!fs::read_dir(&resumed)
        .unwrap()
        .any(|e| e.unwrap().file_name().to_string_lossy().starts_with(".tmp")));
    let ckpt = resumed.join("checkpoints/dp_m7C.json");
    assert!(ckpt.is_file(), "checkpoint kept for the resume");

    let again = toy(true, &exp);
    run(&exp, &again, &resumed, 2).unwrap();
    assert!(
        again.runs() < fresh_runs - 100,
        "resume recomputed everything: {} vs {}",
        again.runs(),
        fresh_runs
    );
    assert_eq!(files(&fresh), files(&resumed));
    assert_eq!(
        fs::read(fresh.join("checkpoints/dp_m7C.json")).unwrap(),
        fs::read(&ckpt).unwrap()
    );
}

#[test]
fn failure_before_the_dp_has_code_e101() {
    let exp = parse(TOY_DP);
    let dir = tempfile::tempdir().unwrap();
    let mut failing = toy(false, &exp);
    failing.fail_after = Some(0);
    let err = run(&exp, &failing, dir.path(), 1).unwrap_err();
    assert_eq!(err.code(), "experiment::E101");
    assert!(!dir.path().join("kpis.csv").exists());
}

/// A solver failure inside one DP stage (stage 1, the 10 kW control) under the declared
/// `on_failure`: counted as infeasible and avoided, or the whole experiment aborts with a code.
#[test]
fn solver_failure_in_one_dp_stage_follows_on_failure() {
    let text = TOY_DP.replace(
        "forward = \"reevaluate\"",
        "forward = \"reevaluate\"\non_solver_failure = \"infeasible\"",
    );
    // The full grid first: every grid point of stage 1 with the 10 kW control failed, and
    // nothing else.
    let exp = parse(&text.replace("forward = ", "prune = false\nforward = "));
    let mut failing = toy(false, &exp);
    failing.fail_stage = Some((600.0, 10_000.0));
    let dir = tempfile::tempdir().unwrap();
    let full = run(&exp, &failing, dir.path(), 2).expect("failures counted as infeasible do not abort");
    let m = &full.matrix_entries[0];
    let points: usize = full.dp[0].grid.iter().map(|g| g.len()).product();
    assert_eq!(m.infeasible, points, "{m:?}");
    assert_eq!(
        (m.entries, m.grid_entries, m.pruned),
        (3 * points * 4, 3 * points * 4, false)
    );
    let report = fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(report.contains(&format!("{points} infeasible")), "{report}");
    // Pruned (the default): only the reachable stage-1 points fail, with the same schedules.
    let exp = parse(&text);
    let dir = tempfile::tempdir().unwrap();
    let r = run(&exp, &failing, dir.path(), 2).expect("failures counted as infeasible do not abort");
    let m = &r.matrix_entries[0];
    assert!(m.pruned && m.entries < m.grid_entries, "{m:?}");
    assert!(m.infeasible > 0 && m.infeasible < points, "{m:?}");
    let schedules = |r: &Results| r.dp.iter().map(|d| d.values.clone()).collect::<Vec<_>>();
    assert_eq!(schedules(&r), schedules(&full));
    let points = m.infeasible;
    for d in &r.dp {
        assert_eq!(d.values.len(), 3);
        assert_ne!(d.values[1], [10.0], "{}: the DP chose the failed control", d.weights);
        assert!(d.resimulated_cost.is_finite());
    }
    let report = fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(report.contains(&format!("{points} infeasible")), "{report}");
    assert!(dir.path().join("kpis.csv").exists());

    // The default is to abort: a coded error and no result that looks complete.
    let exp = parse(TOY_DP);
    let dir = tempfile::tempdir().unwrap();
    let err = run(&exp, &failing, dir.path(), 2).unwrap_err();
    assert_eq!(err.code(), "experiment::E102", "{err}");
    assert!(err.to_string().contains("injected step-size failure"), "{err}");
    assert!(!dir.path().join("kpis.csv").exists());
    assert!(!dir.path().join("report.md").exists());
}

#[test]
fn staged_output_is_invisible_until_finished() {
    let dir = tempfile::tempdir().unwrap();
    {
        let mut out = output::OutputDir::begin(dir.path()).unwrap();
        out.write("kpis.csv", b"case\n".to_vec()).unwrap();
        // Dropped without `finish`, as when a later step fails.
    }
    assert!(!dir.path().join("kpis.csv").exists());
    assert!(!dir.path().join(output::MANIFEST).exists());
    let mut out = output::OutputDir::begin(dir.path()).unwrap();
    out.write("sub/a.csv", b"x\n".to_vec()).unwrap();
    out.finish("m").unwrap();
    assert_eq!(fs::read(dir.path().join("sub/a.csv")).unwrap(), b"x\n");
    let m: output::Manifest = serde_json::from_slice(&fs::read(dir.path().join(output::MANIFEST)).unwrap()).unwrap();
    assert_eq!(
        m.files,
        vec![("sub/a.csv".to_string(), 2, format!("{:016x}", output::fnv1a(b"x\n")))]
    );
}

/// The toy's constants, KPIs, cost terms and control (`TOY_DP` without its cases).
fn toy_definitions() -> &'static str {
    let a = TOY_DP.find("[constants]").unwrap();
    let b = TOY_DP.find("[case.none]").unwrap();
    &TOY_DP[a..b]
}

fn baselines() -> String {
    format!(
        r#"
[kirchhoff]
version = 2
[experiment]
name = "toy_baselines"
system = "../toy.toml"
[scenario]
ambient_C = [-7.0, 0.0]
cycle = "toy"
{}
[case.none]
strategy = "constant"
[case.full]
strategy = "constant"
controls = {{ heat = 10.0 }}
overrides = {{ T_cut = "20 degC" }}
[case.late]
strategy = "schedule"
stage_s = 600.0
controls = {{ heat = [0.0, 0.0, 10.0] }}
ambient_C = [-7.0]
"#,
        toy_definitions()
    )
}

#[test]
fn kpis_md_snapshot() {
    let exp = parse(&baselines());
    let dir = tempfile::tempdir().unwrap();
    let res = run(&exp, &toy(false, &exp), dir.path(), 2).unwrap();
    insta::assert_snapshot!(report::kpis_md(&exp, &res));
    let sched = fs::read_to_string(dir.path().join("schedules.csv")).unwrap();
    assert_eq!(
        sched,
        "case,weights,ambient_C,stage,start_s,heat [kW]\nlate,,-7,0,0,0\nlate,,-7,1,600,0\nlate,,-7,2,1200,10\n"
    );
}

/// Measured values by name, in the experiment's `measured` order (0 for the others).
fn measured_of(exp: &Experiment, start: &[(&str, f64)], end: &[(&str, f64)]) -> Measured {
    let pick = |vals: &[(&str, f64)]| {
        exp.measured
            .iter()
            .map(|n| vals.iter().find(|(m, _)| m == n).map_or(0.0, |(_, v)| *v))
            .collect()
    };
    Measured {
        start: pick(start),
        end: pick(end),
        ..Default::default()
    }
}

/// The paper's Eqs. 8-10 and 12-14 written as `[kpi]` and `[cost]` formulas, evaluated on
/// given measured values.
#[test]
fn kpi_formulas_follow_equations_8_to_10() {
    let exp = parse(TOY_DP);
    assert_eq!(
        exp.measured,
        ["E_ocv", "battery.C_eff", "T_cab_int", "battery.T", "battery.SOC"]
    );
    let m = measured_of(
        &exp,
        &[("battery.SOC", 0.9)],
        &[
            ("E_ocv", 9_435_240.0 * 3600.0 / 1000.0), // 9435.24 Wh
            ("battery.SOC", 0.7),
            ("T_cab_int", (11.2 + ZERO_C) * 1800.0),
            ("battery.T", ZERO_C),
            ("battery.C_eff", 0.918),
        ],
    );
    let meta = RunMeta {
        t0: 0.0,
        t_end: 1800.0,
        repeat: 1.0,
        ambient_K: -7.0 + ZERO_C,
    };
    let k = kpis(&exp, &m, &meta);
    assert_eq!(k.len(), exp.kpis.len());
    let v = |name: &str| kpi_value(&exp, &k, name).unwrap();
    assert!((v("energy_Wh_per_km") - 405.816).abs() < 1e-3);
    assert!((v("range_km") - 48_000.0 * 0.918 / 405.816).abs() < 1e-3);
    assert!((v("mean_cabin_C") - 11.2).abs() < 1e-9);
    assert!(v("final_battery_C").abs() < 1e-12);
    assert!((v("final_soc") - 0.7).abs() < 1e-12);
    assert!((v("j2_soc_drop") - 0.2).abs() < 1e-12);
    assert!((v("j3_discomfort_Ks") - 10.8 * 1800.0).abs() < 1e-6);
    assert_eq!(kpi_value(&exp, &k, "no_such_kpi"), None);
    // The cost terms are the same formulas, in SI.
    let t = cost_terms(&exp, &m, &meta, false);
    assert!((t[0] - 9435.24 * 3600.0).abs() < 1e-6);
    assert!((t[1] - 0.2).abs() < 1e-12);
    assert!((t[2] - 10.8 * 1800.0).abs() < 1e-6);
    // Metadata: twice the cycle halves the energy per km.
    let twice = kpis(&exp, &m, &RunMeta { repeat: 2.0, ..meta });
    assert!((kpi_value(&exp, &twice, "energy_Wh_per_km").unwrap() - 405.816 / 2.0).abs() < 1e-3);
    // The simulated distance instead of the declared one.
    let simulated = parse(&TOY_DP.replace("change(E_ocv) / (D * repeat)", "change(E_ocv) / change(dist)"));
    let m = measured_of(
        &simulated,
        &[],
        &[("E_ocv", 9_435_240.0 * 3600.0 / 1000.0), ("dist", 23_266.0)],
    );
    let e = kpi_value(&simulated, &kpis(&simulated, &m, &meta), "energy_Wh_per_km").unwrap();
    assert!((e - 9435.24 / 23.266).abs() < 1e-9);
    // A division by zero energy is undefined (NaN, an empty cell), not infinite.
    let zero = kpis(&exp, &measured_of(&exp, &[], &[]), &meta);
    assert!(kpi_value(&exp, &zero, "range_km").unwrap().is_nan());
    assert_eq!(kpi_value(&exp, &zero, "energy_Wh_per_km"), Some(0.0));
}

#[test]
fn table11_generator_snapshot() {
    let u = [0.0, 3.33, 6.67, 10.0];
    let cases: [(&str, Vec<f64>); 5] = [
        ("late heating", vec![0.0, 0.0, 0.0, 0.0, 6.67, 6.67]),
        ("early full", vec![10.0, 10.0, 6.67, 3.33, 0.0, 0.0]),
        ("half of a third", vec![0.0, 3.33, 0.0, 0.0, 0.0, 10.0]),
        ("none", vec![0.0; 6]),
        ("three stages", vec![3.33, 0.0, 10.0]),
    ];
    let mut s = String::new();
    for (name, h) in &cases {
        let stage_s = 1800.0 / h.len() as f64;
        s += &format!("{name}: {}\n", report::table11_levels(h, stage_s, &u, "kW").join(" / "));
    }
    insta::assert_snapshot!(s);
    // Other level counts are named by their value and unit.
    assert_eq!(
        report::table11_levels(&[0.0, 5.0, 10.0], 600.0, &[0.0, 5.0, 10.0], "kW"),
        ["0 kW", "5 kW", "10 kW"]
    );
}

fn sweep() -> String {
    format!(
        r#"
[kirchhoff]
version = 2
[experiment]
name = "toy_sweep"
system = "../toy.toml"
[scenario]
ambient_C = [-7.0, 0.0]
cycle = "toy"
{}
[case.none]
strategy = "constant"
[case.full]
strategy = "constant"
controls = {{ heat = 10.0 }}
overrides = {{ T_cut = "20 degC" }}
[case.dp]
strategy = "dp"
controls = {{ heat = [0.0, 5.0, 10.0] }}
stage_s = 600.0
sample_s = 60.0
states = [{{ var = "cabin.T", step = 4.0, unit = "degC" }}, {{ var = "battery.T", step = 4.0, unit = "degC" }}]
baseline = "none"
bounds_from = ["none", "full"]
forward = "nearest"
out_of_grid = "clamp"
weights = {{ "Neutral N" = [0.25, 0.25, 0.5], "Battery E" = [0.5, 0.16666666666666666, 0.3333333333333333] }}
[case.no_hvac_23C]
strategy = "constant"
overrides = {{ hvac_mode = 0 }}
ambient_C = [23.0]
[case.ptc]
strategy = "constant"
overrides = {{ hvac_mode = 1 }}
ambient_C = [-15.0, 23.0]
[case.cap]
strategy = "constant"
overrides = {{ I_dis = "12 A" }}
duration_s = 40000.0
ambient_C = [-10.0, 25.0]
"#,
        toy_definitions()
            .replace(
                "j3_discomfort_Ks =",
                "charge_Ah = { expr = \"change(charge)\", unit = \"A*h\", digits = 2 }\nj3_discomfort_Ks ="
            )
            .replace(
                "[report]\n",
                "[report]\ncapacity = { kpi = \"charge_Ah\", nominal = 120.0 }\n"
            )
    )
}

/// The old validation strategies as generic features: HVAC modes and the capacity test are
/// parameter overrides of constant cases (the capacity test with its own duration, which the
/// back end ends early), reported beside a reference file's values and capacity factors.
#[test]
fn sweep_with_validation_cases() {
    let mut exp = parse(&sweep());
    // Reference values are data attached to the study; the report shows them beside its own.
    exp.reference = Some(
        parse_reference(
            1,
            "[kirchhoff]\nversion = 1\n[reference]\nlabel = \"bench\"\ncapacity_factor = { temperature_C = [-10.0, 25.0], factor = [0.842, 1.0] }\n[[reference.kpis]]\nambient_C = -15.0\nrow = \"ptc\"\nrange_km = 119.0\n",
        )
        .unwrap(),
    );
    let toy = toy(false, &exp);
    let dir = tempfile::tempdir().unwrap();
    let events = std::sync::Mutex::new(Vec::new());
    let progress = |e: &ProgressEvent| {
        if let ProgressEvent::Runs {
            phase: "cost matrix",
            ambient_C,
            done,
            total,
            ..
        } = e
        {
            events.lock().unwrap().push((*ambient_C, *done, *total));
        }
    };
    let mut o = RunOptions::new(dir.path());
    o.threads = Some(2);
    o.progress = Some(&progress);
    let res = run_experiment(&exp, &toy, &o).unwrap();
    let rows: Vec<String> = res
        .runs
        .iter()
        .map(|r| format!("{} {} {}", r.case, r.weights, r.ambient_C))
        .collect();
    assert_eq!(
        rows,
        [
            "none  -7",
            "none  0",
            "full  -7",
            "full  0",
            "dp Neutral N -7",
            "dp Battery E -7",
            "dp Neutral N 0",
            "dp Battery E 0",
            "no_hvac_23C  23",
            "ptc  -15",
            "ptc  23",
            "cap  -10",
            "cap  25"
        ]
    );
    // Both cost matrices reported completion.
    let ev = events.into_inner().unwrap();
    for a in [-7.0, 0.0] {
        assert!(ev.iter().any(|(b, d, t)| *b == a && d == t && *t > 0), "{ev:?}");
    }
    assert!(
        dir.path().join("checkpoints/dp_m7C.json").is_file() && dir.path().join("checkpoints/dp_0C.json").is_file()
    );
    // Capacity: the toy delivers C_eff(T) × 120 A·h, ending the run early.
    let cap: Vec<f64> = res
        .runs
        .iter()
        .filter(|r| r.case == "cap")
        .map(|r| kpi(&exp, r, "charge_Ah"))
        .collect();
    assert!(
        (cap[0] - 0.842 * 120.0).abs() < 1e-9 && (cap[1] - 120.0).abs() < 1e-9,
        "{cap:?}"
    );
    // No HVAC uses less energy than PTC-only heating at the same temperature.
    let e = |case: &str, a: f64| {
        let r = res.runs.iter().find(|r| r.case == case && r.ambient_C == a).unwrap();
        kpi(&exp, r, "energy_Wh_per_km")
    };
    assert!(e("no_hvac_23C", 23.0) < e("ptc", 23.0));
    let report = fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(
        report.contains("## Ambient -15.0 °C") && report.contains("| range_km (km) | bench |"),
        "{report}"
    );
    assert!(report.contains("bench's capacity factors: 0.842 at -10 °C"), "{report}");
    assert!(report.contains("| ptc | ") && report.contains("| 119.0 |"), "{report}");
    assert!(report.contains("### Discharge capacity"), "{report}");
    assert!(report.contains("| cap | 101.04 | 0.842 |"), "{report}");
    assert!(report.contains("## Ambient 0.0 °C") && report.contains("## Ambient -7.0 °C"));
    assert!(dir.path().join("plots/schedules_dp_0C.svg").is_file());
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    assert_eq!(dp.out_of_grid, OutOfGrid::Clamp);
    assert!(res.dp.iter().all(|d| d.infeasible_stage.is_none()));
}

#[test]
fn non_positive_baseline_term_is_rejected() {
    // With a comfort target far below the cabin temperatures the baseline discomfort is
    // negative and Eq. 16 would flip the sign of the comfort term.
    let text = TOY_DP.replace("T_target = \"22 degC\"", "T_target = \"-20 degC\"");
    let exp = parse(&text);
    let dir = tempfile::tempdir().unwrap();
    let err = run(&exp, &toy(false, &exp), dir.path(), 2).unwrap_err();
    assert_eq!(err.code(), "experiment::E105");
    assert!(err.to_string().contains("j3"), "{err}");
}

#[test]
fn profile_case_supplies_the_static_parameters() {
    // With the heater core taken from the full-heating run, the stage runs start from a
    // cooler heater core, so the reconstruction differs from the default (no-heating) profile.
    let dir = tempfile::tempdir().unwrap();
    let exp = parse(TOY_DP);
    let base = run(&exp, &toy(true, &exp), &dir.path().join("a"), 2).unwrap();
    let text = TOY_DP.replace(
        "forward = \"reevaluate\"",
        "forward = \"reevaluate\"\nprofile = \"full\"",
    );
    let exp = parse(&text);
    let other = run(&exp, &toy(true, &exp), &dir.path().join("b"), 2).unwrap();
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    assert_eq!((dp.baseline.as_str(), dp.profile.as_str()), ("none", "full"));
    assert_ne!(base.dp[0].reconstructed, other.dp[0].reconstructed);
    // The normalisation still comes from `none`, so equal schedules have equal re-simulated costs.
    for (a, b) in base.dp.iter().zip(&other.dp) {
        if a.values == b.values {
            assert_eq!(a.resimulated_cost, b.resimulated_cost);
        }
    }
}

const EXHAUSTIVE: &str = r#"
[case.exhaustive]
strategy = "exhaustive"
of = "dp"
weights = ["Neutral N", "Cabin N"]
max_schedules = 64
"#;

#[test]
fn exhaustive_strategy_finds_the_true_optimum_and_ranks_the_dp() {
    let text = format!("{TOY_DP}{EXHAUSTIVE}");
    let exp = parse(&text);
    let toy = toy(false, &exp);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let res = run(&exp, &toy, &out, 2).unwrap();
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    // Independent reference: the no-heating totals and every schedule's continuous cost.
    let none = &res.runs[0];
    assert_eq!(none.case, "none");
    let base: Vec<f64> = ["j1_ocv_energy_J", "j2_soc_drop", "j3_discomfort_Ks"]
        .iter()
        .map(|k| kpi(&exp, none, k))
        .collect();
    let names: Vec<&str> = res.exhaustive.iter().map(|e| e.weights.as_str()).collect();
    assert_eq!(names, ["Neutral N", "Cabin N"]);
    for e in &res.exhaustive {
        let ws = dp.weights.iter().find(|w| w.name == e.weights).unwrap();
        assert_eq!(
            (e.case.as_str(), e.of.as_str(), e.ambient_C),
            ("exhaustive", "dp", -7.0)
        );
        assert_eq!(e.control_set, dp.control_set());
        assert_eq!(e.ranked.len(), 64);
        let mut seen: Vec<&Vec<usize>> = e.ranked.iter().map(|r| &r.controls).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 64, "every schedule exactly once");
        let reference: Vec<(Vec<usize>, f64)> = e
            .ranked
            .iter()
            .map(|r| {
                let c = cost(&toy, &exp, &e.values(&r.controls), &ws.w, &base);
                let j = r.cost.expect("the toy has no infeasible runs");
                assert!((j - c).abs() <= 1e-9 * c.abs(), "{:?}: {j} vs {c}", r.controls);
                (r.controls.clone(), c)
            })
            .collect();
        let costs = e.costs();
        assert!(costs.windows(2).all(|w| w[0] <= w[1]), "sorted by cost");
        let best = reference.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        assert_eq!(e.ranked[0].controls, best.0, "{}", e.weights);
        // The DP row of the same weighting: its schedule, scored by the identical request.
        let rec = res.dp.iter().find(|d| d.weights == e.weights).unwrap();
        assert_eq!(e.dp_controls, rec.controls);
        assert_eq!(e.values(&e.dp_controls), rec.values);
        assert_eq!(e.dp_cost, Some(rec.resimulated_cost));
        let dp_ref = reference.iter().find(|r| r.0 == rec.controls).unwrap().1;
        let rank = 1 + reference.iter().filter(|r| r.1 < dp_ref).count();
        assert_eq!(e.dp_rank, rank, "{}", e.weights);
        let (gap, gap_pct) = e.gap();
        assert!((gap - (rec.resimulated_cost - best.1)).abs() < 1e-12);
        assert!((0.0..2e-3).contains(&gap), "{}: gap {gap}", e.weights);
        assert!((gap_pct - 100.0 * gap / best.1).abs() < 1e-9);
        assert_eq!(gap == 0.0, e.dp_rank == 1);
        let (lo, med, hi) = e.distribution();
        assert_eq!((lo, hi), (costs[0], costs[63]));
        assert_eq!(med, 0.5 * (costs[31] + costs[32]));
    }
    // Outputs: the report section and the full ranking.
    let csv = fs::read_to_string(out.join("exhaustive.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 128);
    assert_eq!(lines[0], "case,ambient_C,weights,rank,schedule,cost");
    let first = &res.exhaustive[0];
    let kw: Vec<String> = first
        .values(&first.ranked[0].controls)
        .iter()
        .map(|q| format!("{}", q[0]))
        .collect();
    assert_eq!(
        lines[1],
        format!(
            "exhaustive,-7,Neutral N,1,{},{}",
            kw.join(" "),
            first.ranked[0].cost.unwrap()
        )
    );
    let report = fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("### Exhaustive check"), "{report}");
    assert!(report.contains(&format!("| {} of 64 (", first.dp_rank)), "{report}");
    let manifest = fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("exhaustive.csv"));

    // Deterministic whatever the thread count.
    let one = dir.path().join("one");
    let res1 = run(&exp, &toy, &one, 1).unwrap();
    assert_eq!(res1.exhaustive, res.exhaustive);
    assert_eq!(fs::read(one.join("exhaustive.csv")).unwrap(), csv.into_bytes());
}

#[test]
fn exhaustive_settings_are_checked() {
    let code = |extra: &str| match parse_experiment(
        0,
        &format!("{TOY_DP}[case.exhaustive]\nstrategy = \"exhaustive\"\n{extra}"),
    ) {
        Ok(_) => panic!("accepted {extra}"),
        Err(d) => d.iter().map(|d| d.code.clone()).collect::<Vec<_>>(),
    };
    // 4^3 = 64 schedules exceed the guard.
    assert_eq!(code("max_schedules = 63\n"), ["experiment::E006"]);
    assert_eq!(code("of = \"full\"\n"), ["experiment::E009"]);
    assert_eq!(code("of = \"dpp\"\n"), ["experiment::E009"]);
    assert_eq!(code("weights = \"Neutral X\"\n"), ["experiment::E010"]);
    assert_eq!(code("max_schedule = 10\n"), ["experiment::E003"]);
    // Defaults: `of = "dp"`, all weightings, guard 10 000.
    let exp = parse(&format!("{TOY_DP}[case.exhaustive]\nstrategy = \"exhaustive\"\n"));
    let Strategy::Exhaustive(ex) = &exp.cases[3].strategy else {
        panic!()
    };
    assert_eq!((ex.of.as_str(), ex.weights.len(), ex.max_schedules), ("dp", 0, 10_000));
    let one = parse(&format!(
        "{TOY_DP}[case.exhaustive]\nstrategy = \"exhaustive\"\nweights = \"Cabin N\"\n"
    ));
    let Strategy::Exhaustive(ex) = &one.cases[3].strategy else {
        panic!()
    };
    assert_eq!(ex.weights, ["Cabin N"]);
}

/// The `follow` re-initialisation rule (paper Sec. 5.1 takes every non-grid state from the
/// static profile; `follow` shifts the listed bodies with their grid state). On the coupled
/// toy the heater temperature drives the cabin, so letting it follow the cabin state changes
/// the stage results; with an empty follow list the rule is the paper's, bit for bit.
#[test]
fn follow_rule_shifts_the_listed_bodies_and_is_the_profile_rule_without_them() {
    let base = parse(TOY_DP);
    let toy = toy(true, &base);
    let with = |text: &str| parse(&TOY_DP.replace("forward = \"reevaluate\"", text));
    let follow = with("forward = \"reevaluate\"\nreinit = \"follow\"");
    let follow_heater = parse(
        &TOY_DP
            .replace(
                "forward = \"reevaluate\"",
                "forward = \"reevaluate\"\nreinit = \"follow\"",
            )
            .replace(
                "{ var = \"cabin.T\", step = 2.0, unit = \"degC\" }",
                "{ var = \"cabin.T\", step = 2.0, unit = \"degC\", follow = [\"heater.T\"] }",
            ),
    );
    let Strategy::Dp(dp) = &follow_heater.cases.iter().find(|c| c.name == "dp").unwrap().strategy else {
        panic!("the dp case is a DP");
    };
    assert_eq!(dp.reinit, ReinitRule::Follow);
    assert_eq!(dp.states[0].follow, vec!["heater.T".to_string()]);
    let dir = tempfile::tempdir().unwrap();
    let r_base = run(&base, &toy, &dir.path().join("base"), 1).unwrap();
    let r_empty = run(&follow, &toy, &dir.path().join("empty"), 1).unwrap();
    let r_heater = run(&follow_heater, &toy, &dir.path().join("heater"), 1).unwrap();
    let costs = |r: &Results| r.dp.iter().map(|d| d.predicted_cost).collect::<Vec<_>>();
    assert_eq!(costs(&r_base), costs(&r_empty), "no followers: the paper's rule");
    assert_ne!(costs(&r_base), costs(&r_heater), "a follower changes the cost matrix");
}

/// A shard's run options: the toy's inputs and `shard` of `count`.
fn shard_options(dir: &Path, shard: Option<Shard>) -> RunOptions<'static> {
    let mut o = RunOptions::new(dir);
    o.threads = Some(2);
    o.checkpoint_every = 50;
    o.inputs = vec![("experiment.toml".into(), TOY_DP.into())];
    o.shard = shard;
    o
}

/// A swept constant case (four single runs besides the DP's two) and an exhaustive search of
/// the DP's 4^5 schedules, for the sharded study.
const SHARDED_EXTRA: &str = r#"
[case.swept]
strategy = "constant"
controls = { heat = 5.0 }
sweep = { T_cut = ["18 degC", "19 degC", "21 degC", "22 degC"] }

[case.exhaustive]
strategy = "exhaustive"
of = "dp"
weights = ["Neutral N"]
max_schedules = 1024
"#;

/// Three shards of a study whose work splits unevenly (a cost matrix, six single runs, 1024
/// exhaustive schedules), merged: outputs byte-identical to the unsharded run, each shard
/// about a third of each kind of work, and every way of merging the wrong set of shards
/// refused with `experiment::E107`.
#[test]
fn merged_shards_are_byte_identical_to_the_unsharded_run() {
    // Five stages of 360 s, so the matrix (5 stages x points x 4 controls) splits unevenly.
    let text = TOY_DP.replace("stage_s = 600.0", "stage_s = 360.0").replace(
        "{ var = \"battery.T\", step = 2.0, unit = \"degC\" }",
        "{ var = \"battery.T\", step = 3.5, unit = \"degC\" }",
    ) + SHARDED_EXTRA;
    let exp = parse(&text);
    let toy = toy(false, &exp);
    let whole = tempfile::tempdir().unwrap();
    let mut o = shard_options(whole.path(), None);
    o.inputs = vec![("experiment.toml".into(), text.clone())];
    let r = run_experiment(&exp, &toy, &o).unwrap();
    // Shards compute their share of the full grid; the unsharded run prunes.
    let total = r.matrix_entries[0].grid_entries;
    assert!(r.matrix_entries[0].entries < total, "{:?}", r.matrix_entries[0]);
    assert_ne!(total % 3, 0, "the split must be uneven: {total} entries");

    let root = tempfile::tempdir().unwrap();
    let mut dirs = Vec::new();
    for i in 0..3 {
        let d = root.path().join(format!("shard{i}"));
        let mut o = shard_options(&d, Some(Shard { index: i, count: 3 }));
        o.inputs = vec![("experiment.toml".into(), text.clone())];
        let r = run_experiment(&exp, &toy, &o).unwrap();
        let share = r.matrix_entries[0].entries;
        assert!(
            share == total / 3 || share == total / 3 + 1,
            "shard {i}: {share} of {total}"
        );
        assert!(d.join("shard.json").exists() && !d.join("kpis.csv").exists());
        // Its share of the single runs (job j is shard j mod 3's; every shard also runs the
        // DP's `none` and `full`, jobs 0 and 1) and of the schedules.
        let m = kirchhoff_experiment::shard::read_shard(&d).unwrap();
        let runs: std::collections::BTreeMap<_, _> = m.runs.iter().cloned().collect();
        assert_eq!(runs["singles.runs.json"], 2, "shard {i}: {:?}", m.runs);
        let schedules = runs["exhaustive_m7C.exhaustive.json"];
        assert_eq!(schedules, if i == 0 { 342 } else { 341 }, "shard {i}");
        dirs.push(d);
    }
    let merged = root.path().join("merged");
    let mut o = shard_options(&merged, None);
    o.inputs = vec![("experiment.toml".into(), text.clone())];
    merge_shards(&exp, &toy, &dirs, &o).unwrap();
    let (a, b) = (files(whole.path()), files(&merged));
    assert_eq!(a.len(), b.len());
    for ((na, ba), (nb, bb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs between the unsharded and the merged run");
    }

    let code = |dirs: &[std::path::PathBuf], inputs: &str| {
        let out = root.path().join("bad");
        let mut o = shard_options(&out, None);
        o.inputs = vec![("experiment.toml".into(), inputs.to_string())];
        let e = merge_shards(&exp, &toy, dirs, &o).unwrap_err();
        (e.code(), e.to_string())
    };
    let (c, m) = code(&dirs[..2], &text);
    assert_eq!(c, "experiment::E107");
    assert!(m.contains("missing shard 3/3"), "{m}");
    let (c, m) = code(&[dirs[0].clone(), dirs[1].clone(), dirs[1].clone()], &text);
    assert_eq!(c, "experiment::E107");
    assert!(m.contains("given twice"), "{m}");
    let (c, m) = code(&dirs, &format!("{text}\n# edited"));
    assert_eq!(c, "experiment::E107");
    assert!(m.contains("other inputs"), "{m}");
    let (c, _) = code(&[whole.path().to_path_buf()], &text);
    assert_eq!(c, "experiment::E107");
}

/// A re-run into the same output directory after an edit that keeps the DP grid but changes
/// its costs (the discomfort target) never reuses the stale cost matrix: its outputs equal a
/// fresh run's byte for byte, and an unedited re-run keeps and reuses the checkpoints.
#[test]
fn checkpoints_of_other_inputs_are_never_reused() {
    let edited = TOY_DP.replace("T_target = \"22 degC\"", "T_target = \"19 degC\"");
    assert_ne!(edited, TOY_DP);
    let (exp, exp2) = (parse(TOY_DP), parse(&edited));
    let toy = toy(false, &exp);
    let root = tempfile::tempdir().unwrap();
    let (reused, fresh) = (root.path().join("reused"), root.path().join("fresh"));
    let options = |dir: &Path, text: &str| {
        let mut o = shard_options(dir, None);
        o.inputs = vec![("experiment.toml".into(), text.to_string())];
        o
    };
    run_experiment(&exp, &toy, &options(&reused, TOY_DP)).unwrap();
    let ckpt = reused.join("checkpoints").join("dp_m7C.json");
    let before = fs::read(&ckpt).unwrap();
    // The same inputs again: the checkpoint is kept (and read, not rewritten differently).
    run_experiment(&exp, &toy, &options(&reused, TOY_DP)).unwrap();
    assert_eq!(fs::read(&ckpt).unwrap(), before);
    run_experiment(&exp2, &toy, &options(&reused, &edited)).unwrap();
    run_experiment(&exp2, &toy, &options(&fresh, &edited)).unwrap();
    let (a, b) = (files(&reused), files(&fresh));
    assert_eq!(a.len(), b.len());
    for ((na, ba), (nb, bb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(
            ba == bb,
            "{na} differs between the re-run and a fresh run of the edited study"
        );
    }
    assert_ne!(
        fs::read(&ckpt).unwrap(),
        before,
        "the edited study's matrix replaced the stale one"
    );
}

#[test]
fn shard_specifications_parse_from_the_flag_slurm_and_kubernetes() {
    let none = |_: &str| None;
    assert_eq!(Shard::parse("2/3", none), Ok(Shard { index: 1, count: 3 }));
    assert!(Shard::parse("0/3", none).unwrap_err().contains("numbered from 1"));
    assert!(Shard::parse("4/3", none).unwrap_err().contains("does not exist"));
    assert!(Shard::parse("2", none).is_err());
    assert!(Shard::parse("auto", none).is_err());
    let slurm = |k: &str| match k {
        "SLURM_ARRAY_TASK_ID" => Some("5".to_string()),
        "SLURM_ARRAY_TASK_MIN" => Some("4".to_string()),
        "SLURM_ARRAY_TASK_COUNT" => Some("3".to_string()),
        _ => None,
    };
    assert_eq!(Shard::parse("auto", slurm), Ok(Shard { index: 1, count: 3 }));
    assert!(Shard::parse("auto/4", slurm)
        .unwrap_err()
        .contains("SLURM_ARRAY_TASK_COUNT is 3"));
    let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "0".to_string());
    assert_eq!(Shard::parse("auto/3", k8s), Ok(Shard { index: 0, count: 3 }));
    assert!(Shard::parse("auto", k8s).unwrap_err().contains("auto/N"));
}

/// Pruning (the default) against `prune = false` on several DP problems of the toy back end:
/// every output byte-identical (schedules, KPIs, costs, reconstruction, series, plots) except
/// the report's cost-matrix line and the resolved experiment, with fewer stage simulations.
#[test]
fn pruned_and_full_grid_runs_give_identical_outputs() {
    let finer = TOY_DP.replace("stage_s = 600.0", "stage_s = 300.0").replace(
        "step = 2.0, unit = \"degC\" }, { var",
        "step = 1.0, unit = \"degC\" }, { var",
    );
    let variants: Vec<(&str, String, bool)> = vec![
        ("reevaluate", TOY_DP.to_string(), false),
        ("coupled", TOY_DP.to_string(), true),
        (
            "nearest",
            TOY_DP.replace("forward = \"reevaluate\"", "forward = \"nearest\""),
            true,
        ),
        (
            "clamp",
            TOY_DP.replace(
                "forward = \"reevaluate\"",
                "forward = \"reevaluate\"\nout_of_grid = \"clamp\"",
            ),
            true,
        ),
        ("finer", finer, true),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (name, text, coupled) in variants {
        let pruned_dir = dir.path().join(format!("{name}_pruned"));
        let full_dir = dir.path().join(format!("{name}_full"));
        let exp = parse(&text);
        let pruned = run(&exp, &toy(coupled, &exp), &pruned_dir, 2).unwrap();
        let full_text = text.replace("[case.dp]\n", "[case.dp]\nprune = false\n");
        assert_ne!(full_text, text);
        let exp = parse(&full_text);
        let full = run(&exp, &toy(coupled, &exp), &full_dir, 2).unwrap();
        let (p, f) = (&pruned.matrix_entries[0], &full.matrix_entries[0]);
        assert!(p.pruned && !f.pruned, "{name}");
        assert_eq!((p.grid_entries, f.entries), (f.grid_entries, f.grid_entries), "{name}");
        assert!(
            p.entries < f.entries / 2,
            "{name}: {} of {} entries",
            p.entries,
            f.entries
        );
        assert_eq!(pruned.dp, full.dp, "{name}: DP records");
        assert_eq!(pruned.runs, full.runs, "{name}: runs");
        let (a, b) = (files(&pruned_dir), files(&full_dir));
        assert_eq!(a.len(), b.len(), "{name}");
        let mut compared = 0;
        for ((na, ba), (nb, bb)) in a.iter().zip(&b) {
            assert_eq!(na, nb, "{name}");
            match na.as_str() {
                "manifest.json" | "inputs/experiment.json" => continue,
                "report.md" => {
                    let strip = |s: &[u8]| -> String {
                        String::from_utf8_lossy(s)
                            .lines()
                            .filter(|l| !l.starts_with("Cost matrix of"))
                            .collect::<Vec<_>>()
                            .join("\n")
                    };
                    assert_eq!(strip(ba), strip(bb), "{name}: report.md");
                }
                _ => assert!(ba == bb, "{name}: {na} differs between the pruned and the full run"),
            }
            compared += 1;
        }
        assert!(compared > 10, "{name}: {compared} files compared");
        let report = fs::read_to_string(pruned_dir.join("report.md")).unwrap();
        let line = format!(
            "Cost matrix of `dp`: {} stage simulations of the full grid's {} ({:.1} %: pruned to the entries reachable from the initial state).",
            p.entries,
            p.grid_entries,
            100.0 * p.entries as f64 / p.grid_entries as f64
        );
        assert!(report.contains(&line), "{name}: {report}");
    }
}

/// `TOY_DP` with a second time-table control, an extra cabin heater: the DP's control set is
/// the product of both controls' levels.
fn two_controls() -> String {
    let text = TOY_DP
        .replace(
            "heat = { table = \"batt_heat\", unit = \"kW\", min = 0.0, max = 10.0 }\n",
            "heat = { table = \"batt_heat\", unit = \"kW\", min = 0.0, max = 10.0 }\ncab = { table = \"cab_heat\", unit = \"kW\", min = 0.0, max = 3.0 }\n",
        )
        .replace(
            "controls = { heat = [0.0, 3.33, 6.67, 10.0] }",
            "controls = { heat = [0.0, 5.0, 10.0], cab = [0.0, 1.5] }",
        )
        // The cabin heater warms the cabin beyond what the bound cases reach.
        .replace(
            "{ var = \"cabin.T\", step = 2.0, unit = \"degC\" }",
            "{ var = \"cabin.T\", step = 2.0, unit = \"degC\", lo = -10.0, hi = 50.0 }",
        );
    assert_ne!(text, TOY_DP);
    format!("{text}[case.exhaustive]\nstrategy = \"exhaustive\"\nmax_schedules = 216\n")
}

/// A DP over two controls (battery heat × cabin heat, 3 × 2 levels): the same outputs for 1
/// and 2 threads, a schedule of both controls per stage, and the exhaustive optimum over all
/// 6^3 schedules.
#[test]
fn two_dimensional_control_dp_is_deterministic_and_near_the_optimum() {
    let text = two_controls();
    let exp = parse(&text);
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    assert_eq!(dp.levels, [vec![0.0, 5.0, 10.0], vec![0.0, 1.5]]);
    let set = dp.control_set();
    assert_eq!(set.len(), 6);
    assert_eq!(
        (set[0].clone(), set[1].clone(), set[5].clone()),
        (vec![0.0, 0.0], vec![0.0, 1.5], vec![10.0, 1.5])
    );
    // Constant cases that do not set `cab` keep its default.
    assert_eq!(
        exp.cases[1].strategy,
        Strategy::Constant {
            values: vec![10.0, 0.0]
        }
    );

    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("t1"), dir.path().join("t2"));
    let opts = |d: &Path, threads| {
        let mut o = RunOptions::new(d);
        o.threads = Some(threads);
        o.checkpoint_every = 50;
        o.inputs = vec![("experiment.toml".into(), text.clone())];
        o
    };
    // The decoupled toy: the stage runs reproduce the continuous run, so the DP is optimal up
    // to the grid interpolation.
    let r1 = run_experiment(&exp, &toy(false, &exp), &opts(&a, 1)).unwrap();
    let r2 = run_experiment(&exp, &toy(false, &exp), &opts(&b, 2)).unwrap();
    assert_eq!(r1, r2);
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), fb.len());
    for ((na, ba), (nb, bb)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs between 1 and 2 threads");
    }
    assert_eq!(
        fs::read(a.join("checkpoints/dp_m7C.json")).unwrap(),
        fs::read(b.join("checkpoints/dp_m7C.json")).unwrap()
    );
    assert_eq!(r2.matrix_entries[0].grid_entries % 6, 0);
    for d in &r2.dp {
        assert_eq!(d.values.len(), 3);
        assert!(
            d.values.iter().all(|v| v.len() == 2 && set.contains(v)),
            "{:?}",
            d.values
        );
        assert_eq!(d.values, d.controls.iter().map(|c| set[*c].clone()).collect::<Vec<_>>());
    }
    // The cabin heater matters to the comfort-weighted rows.
    assert!(r2.dp.iter().any(|d| d.values.iter().any(|v| v[1] > 0.0)), "{:?}", r2.dp);
    // Exhaustive: every schedule of both controls, and the DP within the grid error.
    for e in &r2.exhaustive {
        assert_eq!(e.ranked.len(), 216);
        assert_eq!(e.control_set, set);
        let (gap, _) = e.gap();
        assert!(
            (0.0..2e-3).contains(&gap),
            "{}: gap {gap}, rank {}",
            e.weights,
            e.dp_rank
        );
    }
    let sched = fs::read_to_string(b.join("schedules.csv")).unwrap();
    assert!(
        sched.starts_with("case,weights,ambient_C,stage,start_s,heat [kW],cab [kW]\n"),
        "{sched}"
    );
    assert_eq!(sched.lines().count(), 1 + 3 * 3);
    for f in ["plots/schedules_heat_dp_m7C.svg", "plots/schedules_cab_dp_m7C.svg"] {
        assert!(b.join(f).is_file(), "missing {f}");
    }
    let report = fs::read_to_string(b.join("report.md")).unwrap();
    assert!(
        report.contains("Recommended `heat` schedule by thirds")
            && report.contains("Recommended `cab` schedule by thirds"),
        "{report}"
    );
}

/// A terminal cost term counts once, on the last stage (a value of the final state): it is 0
/// on every other stage, a zero weight leaves the DP as without it, and a positive weight
/// pulls the final battery temperature up; the re-simulated cost counts it once.
#[test]
fn terminal_cost_term_counts_on_the_last_stage_only() {
    let with_term = |w: &str| {
        TOY_DP
            .replace("T_target = \"22 degC\"\n", "T_target = \"22 degC\"\nT_goal = \"25 degC\"\n")
            .replace(
                "[control]\n",
                "cold = { expr = \"T_goal - final(battery.T)\", unit = \"K\", normalise = \"none\", terminal = true }\n\n[control]\n",
            )
            .replace("[0.25, 0.25, 0.5]", &format!("[0.25, 0.25, 0.5, {w}]"))
            .replace(
                "[0.5, 0.16666666666666666, 0.3333333333333333]",
                "[0.5, 0.16666666666666666, 0.3333333333333333, 0.0]",
            )
            .replace(
                "[0.16666666666666666, 0.16666666666666666, 0.6666666666666666]",
                "[0.16666666666666666, 0.16666666666666666, 0.6666666666666666, 0.0]",
            )
    };
    let zero = parse(&with_term("0.0"));
    assert!(zero.costs[3].terminal && !zero.costs[0].terminal);
    assert_eq!(zero.costs[3].normalise, Normalise::None);
    // On its own: 0 unless last.
    let m = measured_of(&zero, &[], &[("battery.T", ZERO_C + 5.0)]);
    let meta = RunMeta {
        t0: 600.0,
        t_end: 1200.0,
        repeat: 1.0,
        ambient_K: -7.0 + ZERO_C,
    };
    assert_eq!(cost_terms(&zero, &m, &meta, false)[3], 0.0);
    assert!((cost_terms(&zero, &m, &meta, true)[3] - 20.0).abs() < 1e-9);

    let dir = tempfile::tempdir().unwrap();
    let base = parse(TOY_DP);
    let r_base = run(&base, &toy(false, &base), &dir.path().join("base"), 2).unwrap();
    let r_zero = run(&zero, &toy(false, &zero), &dir.path().join("zero"), 2).unwrap();
    let values = |r: &Results| r.dp.iter().map(|d| d.values.clone()).collect::<Vec<_>>();
    assert_eq!(
        values(&r_base),
        values(&r_zero),
        "a zero-weighted terminal term changes nothing"
    );
    for (a, b) in r_base.dp.iter().zip(&r_zero.dp) {
        assert!((a.predicted_cost - b.predicted_cost).abs() < 1e-12);
        assert!((a.resimulated_cost - b.resimulated_cost).abs() < 1e-12);
    }

    let heavy = parse(&with_term("0.2"));
    let toy = toy(false, &heavy);
    let r = run(&heavy, &toy, &dir.path().join("heavy"), 2).unwrap();
    let (b0, h0) = (&r_base.dp[0], &r.dp[0]);
    assert_eq!(h0.weights, "Neutral N");
    let final_t = |r: &Results| kpi(&heavy, &r.runs[2], "final_battery_C");
    assert!(
        final_t(&r) > final_t(&r_base) + 1.0,
        "{:?} -> {:?}: {} vs {}",
        b0.values,
        h0.values,
        final_t(&r_base),
        final_t(&r)
    );
    // The re-simulated cost: the normalised whole-run terms plus the terminal term once.
    let t = terms(&toy, &heavy, &h0.values, 600.0);
    let none = terms(&toy, &heavy, &[], 600.0);
    let w = &heavy.cases[2].strategy;
    let Strategy::Dp(dp) = w else { panic!() };
    let ws = &dp.weights[0].w;
    let own = ws[0] * t[0] / none[0] + ws[1] * t[1] / none[1] + ws[2] * t[2] / none[2] + ws[3] * t[3];
    assert!(
        (own - h0.resimulated_cost).abs() < 1e-9,
        "{own} vs {}",
        h0.resimulated_cost
    );
    assert!((t[3] - (25.0 - kpi(&heavy, &r.runs[2], "final_battery_C"))).abs() < 1e-9);
}

/// `normalise = "none"` uses a term as it is and a quantity divides by it: dividing by the
/// baseline's own totals written as constants reproduces the baseline normalisation bit for
/// bit, and `none` with the weights divided by those totals gives the same schedules.
#[test]
fn constant_and_no_normalisation() {
    let base = parse(TOY_DP);
    let toy = toy(false, &base);
    let dir = tempfile::tempdir().unwrap();
    let r_base = run(&base, &toy, &dir.path().join("base"), 2).unwrap();
    let b = terms(&toy, &base, &[], 600.0);
    let norm = |text: &str, j: usize, n: &str| {
        let key = ["j1 = {", "j2 = {", "j3 = {"][j];
        let line = text.lines().find(|l| l.starts_with(key)).unwrap().to_string();
        text.replace(
            &line,
            &line.replace("normalise = \"baseline\"", &format!("normalise = \"{n}\"")),
        )
    };
    // Constants: the baseline's totals in their units.
    let mut text = TOY_DP.to_string();
    for (j, unit) in ["J", "", "K*s"].iter().enumerate() {
        text = norm(&text, j, format!("{} {unit}", b[j]).trim());
    }
    let by = parse(&text);
    assert_eq!(by.costs[0].normalise, Normalise::By(b[0]));
    assert_eq!(by.costs[1].normalise, Normalise::By(b[1]));
    assert_eq!(by.costs[2].normalise, Normalise::By(b[2]));
    let r_by = run(&by, &toy, &dir.path().join("by"), 2).unwrap();
    assert_eq!(r_by.dp, r_base.dp, "the same divisors, the same DP");
    let report = fs::read_to_string(dir.path().join("by/report.md")).unwrap();
    assert!(report.contains(&format!("| by {} (SI) |", b[0])), "{report}");

    // None: the weights divided by the totals instead.
    let mut text = TOY_DP.to_string();
    for j in 0..3 {
        text = norm(&text, j, "none");
    }
    let Strategy::Dp(dp) = &base.cases[2].strategy else {
        panic!()
    };
    for ws in &dp.weights {
        let old = format!("{:?}", ws.w).replace(",", ", ").replace(",  ", ", ");
        let new: Vec<String> = ws.w.iter().zip(&b).map(|(w, x)| format!("{:?}", w / x)).collect();
        assert!(text.contains(&old), "{old}");
        text = text.replace(&old, &format!("[{}]", new.join(", ")));
    }
    let none = parse(&text);
    assert!(none.costs.iter().all(|c| c.normalise == Normalise::None));
    let r_none = run(&none, &toy, &dir.path().join("none"), 2).unwrap();
    for (a, n) in r_base.dp.iter().zip(&r_none.dp) {
        assert_eq!(a.values, n.values, "{}", a.weights);
        assert!((a.resimulated_cost - n.resimulated_cost).abs() < 1e-9 * a.resimulated_cost.abs());
        assert!((a.predicted_cost - n.predicted_cost).abs() < 1e-9 * a.predicted_cost.abs());
    }
    // Without a positive baseline total, `none` still runs (no Eq. 16 check).
    let cold = parse(&text.replace("T_target = \"22 degC\"", "T_target = \"-20 degC\""));
    run(&cold, &toy, &dir.path().join("cold"), 2).expect("no baseline normalisation, no positivity check");
}

/// The iterated static profile (`profile_iterations`) on the toy with its heater coupled (so
/// the profile's non-grid state matters): the first solution is the uniterated DP's, the
/// iteration stops at a repeated schedule, and that schedule is a fixed point checked from
/// outside: a DP whose profile case is a `schedule` case running that schedule gives it back,
/// with the same predicted cost.
#[test]
fn iterated_profile_stops_at_a_fixed_point() {
    let plain = parse(TOY_DP);
    let iterated = parse(&TOY_DP.replace(
        "forward = \"reevaluate\"\n",
        "forward = \"reevaluate\"\nprofile_iterations = 4\n",
    ));
    let toy = toy(true, &plain);
    let dir = tempfile::tempdir().unwrap();
    let r_plain = run(&plain, &toy, &dir.path().join("plain"), 2).unwrap();
    let r_it = run(&iterated, &toy, &dir.path().join("iterated"), 2).unwrap();
    let report = fs::read_to_string(dir.path().join("iterated").join("report.md")).unwrap();
    assert!(report.contains("**Iterated static profile.**"), "{report}");
    let csv = fs::read_to_string(dir.path().join("iterated").join("profile_iterations.csv")).unwrap();
    let solutions: usize = r_it.dp.iter().map(|d| d.profile_schedules.len()).sum();
    assert_eq!(csv.lines().count(), 1 + solutions, "{csv}");
    assert!(
        csv.starts_with("case,ambient_C,weights,solution,schedule,fixed_point\n"),
        "{csv}"
    );
    assert!(!dir.path().join("plain").join("profile_iterations.csv").exists());
    let mut checked = 0;
    for (p, d) in r_plain.dp.iter().zip(&r_it.dp) {
        assert!(p.profile_schedules.is_empty() && p.profile_converged.is_none());
        assert_eq!(
            d.profile_schedules[0], p.controls,
            "{}: the first solution is the paper's",
            d.weights
        );
        assert_eq!(d.profile_schedules.last(), Some(&d.controls));
        assert!(d.profile_schedules.len() <= 5);
        if d.profile_converged != Some(true) {
            continue;
        }
        let n = d.profile_schedules.len();
        assert!(n >= 2 && d.profile_schedules[n - 1] == d.profile_schedules[n - 2]);
        // From outside: the schedule as a case, and a DP that takes its profile from that case.
        let kw = |c: &[usize]| {
            c.iter()
                .map(|i| ["0.0", "3.33", "6.67", "10.0"][*i])
                .collect::<Vec<_>>()
                .join(", ")
        };
        let text = TOY_DP
            .replace("baseline = \"none\"\n", "baseline = \"none\"\nprofile = \"fixed\"\n")
            .replace(
                "[case.dp]\n",
                &format!(
                    "[case.fixed]\nstrategy = \"schedule\"\nstage_s = 600.0\ncontrols = {{ heat = [{}] }}\n\n[case.dp]\n",
                    kw(&d.controls)
                ),
            );
        let fixed = parse(&text);
        let out = dir.path().join(format!("fixed{checked}"));
        let r = run(&fixed, &toy, &out, 2).unwrap();
        let again = r.dp.iter().find(|x| x.weights == d.weights).unwrap();
        assert_eq!(again.controls, d.controls, "{}: not a fixed point", d.weights);
        assert!(
            (again.predicted_cost - d.predicted_cost).abs() <= 1e-6 * d.predicted_cost.abs(),
            "{}: J {} vs {}",
            d.weights,
            again.predicted_cost,
            d.predicted_cost
        );
        checked += 1;
    }
    assert!(checked > 0, "no weighting reached a fixed point");
}
