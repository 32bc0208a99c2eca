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

/// Total normalised cost of a continuous run of `schedule` (the same J as the DP's).
fn cost(toy: &Toy, exp: &Experiment, schedule: &[f64], w: [f64; 3], base: &[f64; 3]) -> f64 {
    let req = RunRequest {
        cycle: "toy".into(),
        repeat: 1,
        ambient_K: -7.0 + ZERO_C,
        t0: 0.0,
        t_end: 1800.0,
        test: Test::Drive { hvac: Hvac::HeatPump },
        schedule: schedule
            .iter()
            .enumerate()
            .map(|(k, q)| (k as f64 * 600.0, *q))
            .collect(),
        heat_cutoff_K: None,
        start: None,
        overrides: vec![],
        series: None,
        snapshot_times: vec![],
    };
    let o = toy.run(&mut (), &req).unwrap();
    let t = cost_terms(&o.integrals, 1800.0, &exp.kpi);
    (0..3).map(|i| w[i] * t[i] / base[i]).sum()
}

#[test]
fn dp_end_to_end_matches_exhaustive_optimum_and_writes_outputs() {
    let exp = parse(TOY_DP);
    let toy = Toy::new(false);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let res = run(&exp, &toy, &out, 2).unwrap();

    // Rows: none, full, then one per weighting.
    let rows: Vec<(&str, &str)> = res
        .runs
        .iter()
        .map(|r| (r.strategy.as_str(), r.weights.as_str()))
        .collect();
    assert_eq!(
        rows,
        vec![
            ("none", ""),
            ("full", ""),
            ("dp", "Neutral N"),
            ("dp", "Battery E"),
            ("dp", "Cabin N")
        ]
    );
    // Full heating warms the battery, none does not.
    let none = &res.runs[0].kpis;
    let full = &res.runs[1].kpis;
    assert!(
        none.final_battery_C < -3.0 && full.final_battery_C > 15.0,
        "{none:?} {full:?}"
    );

    // Exhaustive search over all 4^3 schedules with continuous runs gives the true optimum.
    let base_req = cost_terms(
        &toy.run(
            &mut (),
            &RunRequest {
                cycle: "toy".into(),
                repeat: 1,
                ambient_K: -7.0 + ZERO_C,
                t0: 0.0,
                t_end: 1800.0,
                test: Test::Drive { hvac: Hvac::HeatPump },
                schedule: vec![],
                heat_cutoff_K: None,
                start: None,
                overrides: vec![],
                series: None,
                snapshot_times: vec![],
            },
        )
        .unwrap()
        .integrals,
        1800.0,
        &exp.kpi,
    );
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    for (ws, rec) in dp.weights.iter().zip(&res.dp) {
        let mut best = (f64::INFINITY, vec![]);
        for i in 0..64 {
            let s: Vec<f64> = (0..3).map(|k| dp.controls_kW[(i >> (2 * k)) & 3]).collect();
            let c = cost(&toy, &exp, &s, ws.w, &base_req);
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
            rec.heat_kW,
            rec.resimulated_cost,
            best.1,
            best.0
        );
        // Decoupled toy: stage-wise reconstruction equals the continuous run.
        assert!(rec.max_gap_K.iter().all(|g| *g < 1e-9), "{:?}", rec.max_gap_K);
        assert!((rec.forward_cost - rec.resimulated_cost).abs() < 1e-9);
        assert_eq!(rec.reconstructed.t.len(), 31);
    }
    // The weightings disagree, so the test exercises the weighting.
    assert_ne!(res.dp[1].heat_kW, res.dp[2].heat_kW);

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
    assert!(csv.starts_with(
        "case,strategy,weights,ambient_C,energy_Wh_per_km,range_km,mean_cabin_C,final_battery_C,final_soc,"
    ));
    assert!(csv.contains("\ndp,dp,Neutral N,-7,"));
    let sched = fs::read_to_string(out.join("schedules.csv")).unwrap();
    assert_eq!(sched.lines().count(), 1 + 3 * 3);
    let svg = fs::read_to_string(out.join("plots/schedules_dp_m7C.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Neutral N") && svg.contains("<polyline"));
    let report = fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| Neutral N |") && report.contains("Recommended control schedule by thirds"));
    // Without a reference file the report has no reference columns.
    assert!(!report.contains("paper") && report.contains("| row | energy (Wh/km) | range (km) | mean cabin (°C) |"));
    assert!(svg.contains("Schedule of control, dp at"), "{svg}");
}

#[test]
fn coupled_static_state_shows_a_reconstruction_gap() {
    let exp = parse(TOY_DP);
    let toy = Toy::new(true);
    let dir = tempfile::tempdir().unwrap();
    let res = run(&exp, &toy, dir.path(), 2).unwrap();
    // Heating changes the heater core, which the stage runs take from the no-heating profile,
    // so the reconstruction over-predicts the cabin temperature where the DP heats (Fig. 19b).
    let heated = res
        .dp
        .iter()
        .find(|d| d.heat_kW.iter().any(|q| *q > 0.0))
        .expect("some weighting heats");
    assert!(heated.max_gap_K[0] > 0.05, "{:?}", heated.max_gap_K);
}

#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let exp = parse(TOY_DP);
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("t1");
    let b = dir.path().join("t2");
    run(&exp, &Toy::new(true), &a, 1).unwrap();
    run(&exp, &Toy::new(true), &b, 2).unwrap();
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
    let clean = Toy::new(true);
    run(&exp, &clean, &fresh, 2).unwrap();
    let fresh_runs = clean.runs();

    // A complete earlier result in the same directory must disappear when a new run starts.
    let resumed = dir.path().join("resumed");
    run(&exp, &Toy::new(true), &resumed, 1).unwrap();
    assert!(resumed.join("manifest.json").is_file());
    fs::remove_file(resumed.join("checkpoints/dp_m7C.json")).unwrap();

    // Fail in the middle of the (pruned) cost matrix (3 baseline runs, then stage runs).
    let mut failing = Toy::new(true);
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

    let again = Toy::new(true);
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
    let mut failing = Toy::new(false);
    failing.fail_after = Some(0);
    let err = run(&exp, &failing, dir.path(), 1).unwrap_err();
    assert_eq!(err.code(), "experiment::E101");
    assert!(!dir.path().join("kpis.csv").exists());
}

/// A solver failure inside one DP stage (stage 1, the 10 kW control) under the declared
/// `on_failure`: counted as infeasible and avoided, or the whole experiment aborts with a code.
#[test]
fn solver_failure_in_one_dp_stage_follows_on_failure() {
    let mut failing = Toy::new(false);
    failing.fail_stage = Some((600.0, 10.0));

    let text = TOY_DP.replace(
        "forward = \"reevaluate\"",
        "forward = \"reevaluate\"\non_solver_failure = \"infeasible\"",
    );
    // The full grid first: every grid point of stage 1 with the 10 kW control failed, and
    // nothing else.
    let exp = parse(&text.replace("forward = ", "prune = false\nforward = "));
    let dir = tempfile::tempdir().unwrap();
    let full = run(&exp, &failing, dir.path(), 2).expect("failures counted as infeasible do not abort");
    let m = &full.matrix_entries[0];
    let points: usize = full.dp[0].grid_C.iter().map(|g| g.len()).product();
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
    let schedules = |r: &Results| r.dp.iter().map(|d| d.heat_kW.clone()).collect::<Vec<_>>();
    assert_eq!(schedules(&r), schedules(&full));
    let points = m.infeasible;
    for d in &r.dp {
        assert_eq!(d.heat_kW.len(), 3);
        assert_ne!(d.heat_kW[1], 10.0, "{}: the DP chose the failed control", d.weights);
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

const BASELINES: &str = r#"
[kirchhoff]
version = 1
[experiment]
name = "toy_baselines"
system = "../toy.toml"
[scenario]
ambient_C = [-7.0, 0.0]
cycle = "toy"
[strategy.none]
[strategy.full]
target_C = 20.0
[[case]]
name = "late"
strategy = "schedule"
stage_s = 600.0
heat_kW = [0.0, 0.0, 10.0]
ambient_C = [-7.0]
"#;

#[test]
fn kpis_md_snapshot() {
    let exp = parse(BASELINES);
    let dir = tempfile::tempdir().unwrap();
    let res = run(&exp, &Toy::new(false), dir.path(), 2).unwrap();
    insta::assert_snapshot!(report::kpis_md(&res));
    let sched = fs::read_to_string(dir.path().join("schedules.csv")).unwrap();
    assert_eq!(
        sched,
        "case,weights,ambient_C,stage,start_s,heat_kW\nlate,,-7,0,0,0\nlate,,-7,1,600,0\nlate,,-7,2,1200,10\n"
    );
}

#[test]
fn kpi_formulas_follow_equations_8_to_10() {
    let i = Integrals {
        ocv_energy_J: 9_435_240.0 * 3600.0 / 1000.0, // 9435.24 Wh
        soc_start: 0.9,
        soc_end: 0.7,
        cabin_T_integral_Ks: (11.2 + ZERO_C) * 1800.0,
        final_battery_K: ZERO_C,
        final_c_eff: 0.918,
        distance_m: 23_266.0,
        ..Default::default()
    };
    let s = KpiSettings {
        capacity_kWh: 48.0,
        distance_km: Some(23.25),
        comfort_target_C: 22.0,
    };
    let k = kpis(&i, 1800.0, &s);
    assert!((k.energy_Wh_per_km - 405.816).abs() < 1e-3);
    assert!((k.range_km - 48_000.0 * 0.918 / 405.816).abs() < 1e-3);
    assert!((k.mean_cabin_C - 11.2).abs() < 1e-9);
    assert!((k.j2_soc_drop - 0.2).abs() < 1e-12);
    assert!((k.j3_discomfort_Ks - 10.8 * 1800.0).abs() < 1e-6);
    let simulated = KpiSettings { distance_km: None, ..s };
    assert!((kpis(&i, 1800.0, &simulated).energy_Wh_per_km - 9435.24 / 23.266).abs() < 1e-9);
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
        s += &format!("{name}: {}\n", report::table11_levels(h, stage_s, &u).join(" / "));
    }
    insta::assert_snapshot!(s);
}

const SWEEP: &str = r#"
[kirchhoff]
version = 1
[experiment]
name = "toy_sweep"
system = "../toy.toml"
[scenario]
ambient_C = [-7.0, 0.0]
cycle = "toy"
[strategy.none]
[strategy.full]
target_C = 20.0
[strategy.dp]
controls_kW = [0.0, 5.0, 10.0]
stage_s = 600.0
sample_s = 60.0
states = [{ var = "cabin.T", step_K = 4.0 }, { var = "battery.T", step_K = 4.0 }]
forward = "nearest"
out_of_grid = "clamp"
weights = { "Neutral N" = [0.25, 0.25, 0.5], "Battery E" = [0.5, 0.16666666666666666, 0.3333333333333333] }
[[case]]
name = "no_hvac_23C"
strategy = "no_hvac"
ambient_C = [23.0]
[[case]]
name = "ptc"
strategy = "ptc_only"
ambient_C = [-15.0, 23.0]
[[case]]
name = "cap"
strategy = "capacity"
c_rate = 0.1
ambient_C = [-10.0, 25.0]
"#;

#[test]
fn sweep_with_validation_cases() {
    let mut exp = parse(SWEEP);
    // Reference values are data attached to the study; the report shows them beside its own.
    exp.reference = Some(
        parse_reference(
            1,
            "[kirchhoff]\nversion = 1\n[reference]\nlabel = \"bench\"\ncapacity_factor = { temperature_C = [-10.0, 25.0], factor = [0.842, 1.0] }\n[[reference.kpis]]\nambient_C = -15.0\nrow = \"ptc_only\"\nrange_km = 119.0\n",
        )
        .unwrap(),
    );
    let toy = Toy::new(false);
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
    // Capacity: the toy delivers C_eff(T) × 120 A·h.
    let cap: Vec<f64> = res
        .runs
        .iter()
        .filter(|r| r.strategy == "capacity")
        .map(|r| r.kpis.charge_Ah)
        .collect();
    assert!((cap[0] - 0.842 * 120.0).abs() < 1e-9 && (cap[1] - 120.0).abs() < 1e-9);
    // No HVAC uses less energy than PTC-only heating at the same temperature.
    let e = |case: &str, a: f64| {
        res.runs
            .iter()
            .find(|r| r.case == case && r.ambient_C == a)
            .unwrap()
            .kpis
            .energy_Wh_per_km
    };
    assert!(e("no_hvac_23C", 23.0) < e("ptc", 23.0));
    let report = fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(report.contains("## Validation runs") && report.contains("| range (km) | bench |"));
    assert!(report.contains("bench's capacity factors: 0.842 at -10 °C"), "{report}");
    assert!(
        report.contains("| ptc | -15.0 |") && report.contains("| 119.0 |"),
        "{report}"
    );
    assert!(report.contains("| cap | -10.0 | 101.04 |"), "{report}");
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
    let text = TOY_DP.replace("[strategy.none]", "[kpi]\ncomfort_target_C = -20.0\n\n[strategy.none]");
    let exp = parse(&text);
    let dir = tempfile::tempdir().unwrap();
    let err = run(&exp, &Toy::new(false), dir.path(), 2).unwrap_err();
    assert_eq!(err.code(), "experiment::E105");
    assert!(err.to_string().contains("j3"), "{err}");
}

#[test]
fn profile_case_supplies_the_static_parameters() {
    // With the heater core taken from the full-heating run, the stage runs start from a
    // cooler heater core, so the reconstruction differs from the default (no-heating) profile.
    let dir = tempfile::tempdir().unwrap();
    let base = run(&parse(TOY_DP), &Toy::new(true), &dir.path().join("a"), 2).unwrap();
    let text = TOY_DP.replace(
        "forward = \"reevaluate\"",
        "forward = \"reevaluate\"\nprofile = \"full\"",
    );
    let other = run(&parse(&text), &Toy::new(true), &dir.path().join("b"), 2).unwrap();
    let Strategy::Dp(dp) = &parse(&text).cases[2].strategy else {
        panic!()
    };
    assert_eq!((dp.baseline.as_str(), dp.profile.as_str()), ("none", "full"));
    assert_ne!(base.dp[0].reconstructed, other.dp[0].reconstructed);
    // The normalisation still comes from `none`, so equal schedules have equal re-simulated costs.
    for (a, b) in base.dp.iter().zip(&other.dp) {
        if a.heat_kW == b.heat_kW {
            assert_eq!(a.resimulated_cost, b.resimulated_cost);
        }
    }
}

const EXHAUSTIVE: &str = r#"
[strategy.exhaustive]
of = "dp"
weights = ["Neutral N", "Cabin N"]
max_schedules = 64
"#;

#[test]
fn exhaustive_strategy_finds_the_true_optimum_and_ranks_the_dp() {
    let text = format!("{TOY_DP}{EXHAUSTIVE}");
    let exp = parse(&text);
    let toy = Toy::new(false);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let res = run(&exp, &toy, &out, 2).unwrap();
    let Strategy::Dp(dp) = &exp.cases[2].strategy else {
        panic!()
    };
    // Independent reference: the no-heating totals and every schedule's continuous cost.
    let none = &res.runs[0].kpis;
    let base = [none.j1_ocv_energy_J, none.j2_soc_drop, none.j3_discomfort_Ks];
    let names: Vec<&str> = res.exhaustive.iter().map(|e| e.weights.as_str()).collect();
    assert_eq!(names, ["Neutral N", "Cabin N"]);
    for e in &res.exhaustive {
        let ws = dp.weights.iter().find(|w| w.name == e.weights).unwrap();
        assert_eq!(
            (e.case.as_str(), e.of.as_str(), e.ambient_C),
            ("exhaustive", "dp", -7.0)
        );
        assert_eq!(e.ranked.len(), 64);
        let mut seen: Vec<&Vec<usize>> = e.ranked.iter().map(|r| &r.controls).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 64, "every schedule exactly once");
        let reference: Vec<(Vec<usize>, f64)> = e
            .ranked
            .iter()
            .map(|r| {
                let c = cost(&toy, &exp, &e.heat_kW(&r.controls), ws.w, &base);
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
        .heat_kW(&first.ranked[0].controls)
        .iter()
        .map(|q| format!("{q}"))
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
    let code = |extra: &str| match parse_experiment(0, &format!("{TOY_DP}{extra}")) {
        Ok(_) => panic!("accepted {extra}"),
        Err(d) => d.iter().map(|d| d.code.clone()).collect::<Vec<_>>(),
    };
    // 4^3 = 64 schedules exceed the guard.
    assert_eq!(
        code("[strategy.exhaustive]\nmax_schedules = 63\n"),
        ["experiment::E006"]
    );
    assert_eq!(code("[strategy.exhaustive]\nof = \"full\"\n"), ["experiment::E009"]);
    assert_eq!(code("[strategy.exhaustive]\nof = \"dpp\"\n"), ["experiment::E009"]);
    assert_eq!(
        code("[strategy.exhaustive]\nweights = \"Neutral X\"\n"),
        ["experiment::E010"]
    );
    assert_eq!(code("[strategy.exhaustive]\nmax_schedule = 10\n"), ["experiment::E003"]);
    // Defaults: `of = "dp"`, all weightings, guard 10 000.
    let exp = parse(&format!("{TOY_DP}[strategy.exhaustive]\n"));
    let Strategy::Exhaustive(ex) = &exp.cases[3].strategy else {
        panic!()
    };
    assert_eq!((ex.of.as_str(), ex.weights.len(), ex.max_schedules), ("dp", 0, 10_000));
    let one = parse(&format!("{TOY_DP}[strategy.exhaustive]\nweights = \"Cabin N\"\n"));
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
    let toy = Toy::new(true);
    let base = parse(TOY_DP);
    let with = |text: &str| parse(&TOY_DP.replace("forward = \"reevaluate\"", text));
    let follow = with("forward = \"reevaluate\"\nreinit = \"follow\"");
    let follow_heater = parse(
        &TOY_DP
            .replace(
                "forward = \"reevaluate\"",
                "forward = \"reevaluate\"\nreinit = \"follow\"",
            )
            .replace(
                "{ var = \"cabin.T\", step_K = 2.0 }",
                "{ var = \"cabin.T\", step_K = 2.0, follow = [\"heater.T\"] }",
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

/// Three shards of a cost matrix whose size is not a multiple of three, merged: outputs
/// byte-identical to the unsharded run, each shard about a third of the work, and every way of
/// merging the wrong set of shards refused with `experiment::E107`.
#[test]
fn merged_shards_are_byte_identical_to_the_unsharded_run() {
    // Five stages of 360 s, so the matrix (5 stages x points x 4 controls) splits unevenly.
    let text = TOY_DP.replace("stage_s = 600.0", "stage_s = 360.0").replace(
        "{ var = \"battery.T\", step_K = 2.0 }",
        "{ var = \"battery.T\", step_K = 3.5 }",
    );
    let exp = parse(&text);
    let toy = Toy::new(false);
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
    let finer = TOY_DP
        .replace("stage_s = 600.0", "stage_s = 300.0")
        .replace("step_K = 2.0 }, { var", "step_K = 1.0 }, { var");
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
        let pruned = run(&parse(&text), &Toy::new(coupled), &pruned_dir, 2).unwrap();
        let full_text = text.replace("[strategy.dp]\n", "[strategy.dp]\nprune = false\n");
        let full = run(&parse(&full_text), &Toy::new(coupled), &full_dir, 2).unwrap();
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
