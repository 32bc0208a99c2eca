//! Experiment-file parsing: accepted files and diagnostics (codes, spans, help).

use kirchhoff_dae::Diagnostic;
use kirchhoff_experiment::*;

const BASE: &str = r#"[kirchhoff]
version = 2

[experiment]
name = "t"
system = "../model.toml"

[scenario]
ambient_C = -7.0
cycle = "wltc_class3b"
"#;

/// Constants, one KPI, three cost terms and one control, to follow `BASE` (and anything
/// written into its `[scenario]`).
const DEFS: &str = r#"
[constants]
T_target = "22 degC"

[kpi]
energy = { expr = "change(E_ocv)", unit = "kWh" }

[cost]
j1 = { expr = "change(E_ocv)", unit = "J", normalise = "baseline" }
j2 = { expr = "start(batt.SOC) - final(batt.SOC)", normalise = "baseline" }
j3 = { expr = "T_target * duration - change(T_cab_int)", unit = "K*s", normalise = "baseline" }

[control]
heat = { table = "batt_heat", unit = "kW", min = 0.0, max = 10.0 }
"#;

const NONE: &str = "[case.none]\nstrategy = \"constant\"\n";
const FULL: &str = "[case.full]\nstrategy = \"constant\"\ncontrols = { heat = 10.0 }\n";

/// `BASE`, `DEFS` and `rest`.
fn file(rest: &str) -> String {
    format!("{BASE}{DEFS}{rest}")
}

fn errors(text: &str) -> Vec<Diagnostic> {
    match parse_experiment(7, text) {
        Ok(e) => panic!("accepted: {e:#?}"),
        Err(d) => d,
    }
}

/// The single diagnostic, with the text its span covers.
fn one(text: &str) -> (Diagnostic, String) {
    let d = errors(text);
    assert_eq!(d.len(), 1, "{d:#?}");
    let d = d.into_iter().next().unwrap();
    assert_eq!(d.span.source, 7);
    let covered = text[d.span.start as usize..d.span.end as usize].to_string();
    (d, covered)
}

/// The paper's shared definitions, which every paper experiment includes.
const PAPER_DEFINITIONS: &str = include_str!("../../../systems/ev_heat_pump/experiments/paper_definitions.toml");

/// A paper experiment, parsed with its include.
fn paper(text: &str) -> Result<Experiment, Vec<Diagnostic>> {
    assert_eq!(
        experiment_includes(0, text)
            .iter()
            .map(|(p, _)| p.as_str())
            .collect::<Vec<_>>(),
        ["paper_definitions.toml"]
    );
    parse_experiment_with(0, text, &[(1, PAPER_DEFINITIONS)])
}

/// Included definitions come first, in include order, then the experiment's own; their spans
/// point into their own files; and an experiment that lists an include but is parsed without
/// it is refused rather than parsed without the definitions.
#[test]
fn included_definitions_come_first_with_their_own_spans() {
    let shared = "[kirchhoff]\nversion = 2\n\n[constants]\nT_target = \"22 degC\"\n\n[kpi]\nshared_kpi = { expr = \"final(batt.T)\", unit = \"degC\" }\n";
    let defs = DEFS
        .replace("[constants]\nT_target = \"22 degC\"\n", "")
        .replace("[kpi]\n", "[kpi]\nown_kpi = { expr = \"final(batt.SOC)\" }\n");
    let base = BASE.replace("version = 2\n", "version = 2\ninclude = [\"shared.toml\"]\n");
    let main = format!("{base}{defs}{NONE}{FULL}");
    let e = parse_experiment_with(7, &main, &[(8, shared)]).unwrap_or_else(|d| panic!("{d:#?}"));
    let names: Vec<&str> = e.kpis.iter().map(|k| k.name.as_str()).collect();
    assert_eq!(names, ["shared_kpi", "own_kpi", "energy"]);
    assert_eq!(e.constants.names, ["T_target"]);
    // The shared KPI's formula and the variables it reads point into the shared file.
    let f = &e.kpis[0].formula;
    assert_eq!(f.span.source, 8);
    assert_eq!(&shared[f.span.start as usize..f.span.end as usize], "\"final(batt.T)\"");
    let (_, at) = f.var_spans[0];
    assert_eq!((at.source, &shared[at.start as usize..at.end as usize]), (8, "batt.T"));
    assert_eq!(e.kpis[1].formula.span.source, 7);
    assert!((e.constants.values[0] - 295.15).abs() < 1e-9);
    let d = errors(&main);
    assert_eq!(d[0].code, "experiment::E027", "{d:#?}");
    assert!(d[0].message.contains("not loaded"), "{d:#?}");
}

#[test]
fn draft_paper_experiments_parse() {
    for (name, text) in [
        (
            "paper_m7",
            include_str!("../../../systems/ev_heat_pump/experiments/paper_m7.toml"),
        ),
        (
            "paper_m7_follow",
            include_str!("../../../systems/ev_heat_pump/experiments/paper_m7_follow.toml"),
        ),
        (
            "paper_sweep",
            include_str!("../../../systems/ev_heat_pump/experiments/paper_sweep.toml"),
        ),
        (
            "validation",
            include_str!("../../../systems/ev_heat_pump/experiments/validation.toml"),
        ),
    ] {
        let e = paper(text).unwrap_or_else(|d| panic!("{name}: {d:#?}"));
        assert_eq!(e.name, name);
        assert_eq!(e.system, "../model.toml");
    }
    let m7 = paper(include_str!("../../../systems/ev_heat_pump/experiments/paper_m7.toml")).unwrap();
    let dp = |e: &Experiment| match &e.cases.iter().find(|c| c.name == "dp").unwrap().strategy {
        Strategy::Dp(d) => d.clone(),
        _ => panic!("the dp case is a DP"),
    };
    assert_eq!(dp(&m7).reinit, ReinitRule::Profile, "paper_m7 keeps the paper's rule");
    let follow = paper(include_str!(
        "../../../systems/ev_heat_pump/experiments/paper_m7_follow.toml"
    ))
    .unwrap();
    assert_eq!(dp(&follow).reinit, ReinitRule::Follow);
    assert_eq!(dp(&follow).states[0].follow, ["hard.T", "soft.T"]);
    let names: Vec<&str> = m7.cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["none", "full", "dp"]);
    let Strategy::Dp(dp) = &m7.cases[2].strategy else {
        panic!()
    };
    assert_eq!(dp.n_stages(m7.scenario.t_end()), 6);
    assert_eq!(dp.weights.len(), 9);
    assert!(
        dp.weights
            .iter()
            .all(|w| w.w.len() == 3 && (w.w.iter().sum::<f64>() - 1.0).abs() < 1e-12),
        "Table 7 rows sum to 1"
    );
    assert_eq!(dp.levels, [[0.0, 3.33, 6.67, 10.0]]);
    assert_eq!(dp.control_set().len(), 4);
    assert_eq!((dp.states[0].step, dp.states[1].step), (1.0, 2.0));
    assert_eq!(
        (dp.states[0].unit.text.as_str(), dp.states[1].unit.text.as_str()),
        ("degC", "degC")
    );
    assert_eq!(dp.baseline, "none");
    // The paper's definitions are data: constants in SI, formulas, one control.
    let c = |n: &str| m7.constants.values[m7.constants.names.iter().position(|x| x == n).unwrap()];
    assert!((c("E_cap") - 48_000.0 * 3600.0).abs() < 1e-6);
    assert!((c("D_wltp") - 23_250.0).abs() < 1e-9);
    assert!((c("T_target") - 295.15).abs() < 1e-9);
    assert_eq!(m7.kpis[0].name, "energy_Wh_per_km");
    assert_eq!(m7.kpi_index("range_km"), Some(1));
    assert_eq!(m7.measured[0], "E_ocv");
    assert!(m7.measured.contains(&"batt.C_eff".to_string()));
    let costs: Vec<(&str, Normalise, bool)> = m7
        .costs
        .iter()
        .map(|c| (c.name.as_str(), c.normalise, c.terminal))
        .collect();
    assert_eq!(
        costs,
        [
            ("j1", Normalise::Baseline, false),
            ("j2", Normalise::Baseline, false),
            ("j3", Normalise::Baseline, false)
        ]
    );
    assert_eq!(m7.controls.len(), 1);
    assert_eq!(m7.controls[0].target, ControlTarget::Table("batt_heat".into()));
    assert_eq!((m7.controls[0].unit.scale, m7.controls[0].max), (1000.0, 10.0));
    assert_eq!(m7.report.kpis, ["energy_Wh_per_km", "range_km", "mean_cabin_C"]);
    assert_eq!(m7.cases[1].strategy, Strategy::Constant { values: vec![10.0] });
    assert!((m7.cases[1].overrides[0].1 - 293.15).abs() < 1e-9, "20 degC in K");
    let sweep = paper(include_str!(
        "../../../systems/ev_heat_pump/experiments/paper_sweep.toml"
    ))
    .unwrap();
    assert_eq!(sweep.scenario.ambient_C, [-15.0, -7.0, 0.0]);
    let val = paper(include_str!(
        "../../../systems/ev_heat_pump/experiments/validation.toml"
    ))
    .unwrap();
    // The old validation strategies (no_hvac, ptc_only, capacity) are constant cases with
    // parameter overrides; the capacity test has its own duration.
    let names: Vec<&str> = val.cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["no_hvac_23C", "ptc_only", "capacity_0.1C", "none", "full"]);
    assert!(val.cases.iter().all(|c| c.strategy.keyword() == "constant"));
    assert_eq!(
        val.cases[1].ambient_C.as_deref(),
        Some(&[-15.0, -5.0, 5.0, 15.0, 23.0][..])
    );
    assert_eq!(val.cases[1].overrides, [("hvac_mode".to_string(), 1.0)]);
    assert_eq!(
        val.cases[2].overrides,
        [("SOC_start".to_string(), 1.0), ("I_dis".to_string(), 12.0)]
    );
    assert_eq!(val.cases[2].duration_s, Some(43200.0));
    assert_eq!(val.cases[0].duration_s, None);
    assert_eq!(val.report.capacity, Some(("charge_Ah".to_string(), 120.0)));
}

#[test]
fn defaults_and_case_tables() {
    let e = parse_experiment(0, &file(&format!("{NONE}{FULL}"))).unwrap();
    assert_eq!(e.scenario.ambient_C, [-7.0]);
    assert_eq!((e.scenario.duration_s, e.scenario.repeat), (1800.0, 1));
    assert!(!e.scenario.duration_declared);
    // A constant case holds every control at its value, or at the control's default.
    assert_eq!(e.cases[0].strategy, Strategy::Constant { values: vec![0.0] });
    assert_eq!(e.cases[1].strategy, Strategy::Constant { values: vec![10.0] });
    assert_eq!(e.cases[0].duration_s, None);
    assert_eq!(e.outputs.interval, 10.0);
    // Without `[report]`, the report shows every KPI; without `[model]`, no bindings.
    assert_eq!(e.report.kpis, ["energy"]);
    assert_eq!(e.report.capacity, None);
    assert!(e.model.is_empty());
    assert_eq!(e.measured, ["E_ocv", "batt.SOC", "T_cab_int"]);
    let k = &e.kpis[0];
    assert_eq!((k.unit.text.as_str(), k.unit.scale, k.digits), ("kWh", 3.6e6, 1));
    assert_eq!(k.formula.text, "change(E_ocv)");
    let c = &e.controls[0];
    assert_eq!((c.default, c.min, c.max), (0.0, 0.0, 10.0));
    // A schedule: one row per stage, every control.
    let s = parse_experiment(
        0,
        &file("[case.s]\nstrategy = \"schedule\"\nstage_s = 600.0\ncontrols = { heat = [0.0, 5.0, 10.0] }\n"),
    )
    .unwrap();
    assert_eq!(
        s.cases[0].strategy,
        Strategy::Schedule {
            stage_s: 600.0,
            values: vec![vec![0.0], vec![5.0], vec![10.0]]
        }
    );
    // Overrides in SI, with or without a unit; a case's own duration.
    let o = parse_experiment(
        0,
        &file("[case.cap]\nstrategy = \"constant\"\noverrides = { I_dis = \"12 A\", T_cut = \"20 degC\", x = 2.5 }\nduration_s = 100.0\n"),
    )
    .unwrap();
    let ov: Vec<(&str, f64)> = o.cases[0].overrides.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    assert_eq!(ov[0], ("I_dis", 12.0));
    assert!((ov[1].1 - 293.15).abs() < 1e-9);
    assert_eq!(ov[2], ("x", 2.5));
    assert_eq!(o.cases[0].duration_s, Some(100.0));
}

#[test]
fn toml_syntax_error_is_e001() {
    let (d, _) = one("[kirchhoff\nversion = 2\n");
    assert_eq!(d.code, "experiment::E001");
}

#[test]
fn unknown_key_is_e003_with_suggestion_and_key_span() {
    let text = format!("{BASE}duraton_s = 1800.0\n{DEFS}{NONE}");
    let (d, covered) = one(&text);
    assert_eq!(d.code, "experiment::E003");
    assert_eq!(covered, "duraton_s");
    assert_eq!(d.help.as_deref(), Some("did you mean `duration_s`?"));
}

#[test]
fn unknown_key_without_close_match_lists_allowed_keys() {
    let (d, covered) = one(&file(&format!("{FULL}zzz = 1\n")));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E003", "zzz"));
    assert_eq!(
        d.help.as_deref(),
        Some("allowed keys: strategy, ambient_C, overrides, duration_s, doc, sweep, controls")
    );
}

#[test]
fn wrong_type_is_e002_on_the_value() {
    let text = BASE.replace("cycle = \"wltc_class3b\"", "cycle = 3") + DEFS + NONE;
    let (d, covered) = one(&text);
    assert_eq!(d.code, "experiment::E002");
    assert_eq!(covered, "3");
    assert_eq!(d.message, "expected a string, found integer");
}

#[test]
fn missing_and_unsupported_version_are_e005() {
    let (d, _) = one(&format!("{}{DEFS}{NONE}", &BASE["[kirchhoff]\nversion = 2\n".len()..]));
    assert_eq!(d.code, "experiment::E005");
    // Version 1 files (`[strategy.X]`, `[[case]]`) are no longer read.
    let (d, covered) = one(&(BASE.replace("version = 2", "version = 1") + DEFS + NONE));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E005", "1"));
    assert_eq!(d.help.as_deref(), Some("this build reads `version = 2`"));
}

#[test]
fn missing_key_is_e004() {
    let d = errors(&(BASE.replace("cycle = \"wltc_class3b\"\n", "") + DEFS + NONE));
    assert_eq!(d[0].code, "experiment::E004");
    assert!(d[0].message.contains("`cycle`"), "{}", d[0].message);
    let (d, _) = one(&file(""));
    assert_eq!(d.code, "experiment::E004");
    assert_eq!(d.message, "the experiment has no cases");
    // `[kpi]` is required.
    let (d, _) = one(&format!("{BASE}{NONE}"));
    assert_eq!(d.code, "experiment::E004");
    assert_eq!(d.message, "the experiment declares no KPIs");
    // A DP needs its baseline named.
    let (d, _) = one(&file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("baseline = \"none\"\n", "")
    )));
    assert_eq!(d.code, "experiment::E004");
    assert!(d.message.contains("`baseline`"), "{}", d.message);
    // ... and cost terms to weight.
    let no_costs = file(&format!("{NONE}{FULL}{DP}"));
    let a = no_costs.find("[cost]").unwrap();
    let b = no_costs.find("[control]").unwrap();
    let no_costs = format!("{}{}", &no_costs[..a], &no_costs[b..]).replace("T_target * duration", "duration");
    let d = errors(&no_costs);
    assert_eq!(d[0].code, "experiment::E004", "{d:#?}");
    assert!(d[0].message.contains("cost terms"), "{}", d[0].message);
}

#[test]
fn invalid_values_are_e006() {
    let (d, covered) = one(&file(
        "[case.full]\nstrategy = \"constant\"\ncontrols = { heat = -1.0 }\n",
    ));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "-1.0"));
    assert!(d.message.contains("outside min 0 .. max 10"), "{}", d.message);
    let (d, covered) = one(&(BASE.replace("\"../model.toml\"", "\"/abs/model.toml\"") + DEFS + NONE));
    assert_eq!(
        (d.code.as_str(), covered.as_str()),
        ("experiment::E006", "\"/abs/model.toml\"")
    );
    let (d, covered) = one(&(BASE.replace("ambient_C = -7.0", "ambient_C = []") + DEFS + NONE));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "[]"));
    // A control's default outside its bounds.
    let (d, _) = one(&file(NONE).replace("min = 0.0, max = 10.0", "default = 11.0, min = 0.0, max = 10.0"));
    assert_eq!(d.code, "experiment::E006");
    // A parameter control is constant over a run: a schedule or DP cannot vary it.
    let text = file(&format!(
        "{NONE}[case.s]\nstrategy = \"schedule\"\nstage_s = 900.0\ncontrols = {{ pmax = [1.0, 2.0] }}\n"
    ))
    .replace(
        "[control]\n",
        "[control]\npmax = { param = \"ptc.P_max\", unit = \"kW\", default = 1.0 }\n",
    );
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "pmax"));
}

#[test]
fn unknown_strategy_is_e007_with_suggestion() {
    let (d, covered) = one(&file("[case.a]\nstrategy = \"constnat\"\n"));
    assert_eq!(
        (d.code.as_str(), covered.as_str()),
        ("experiment::E007", "\"constnat\"")
    );
    assert_eq!(d.help.as_deref(), Some("did you mean `constant`?"));
    // The paper-specific keywords of version 1 are gone: their cases are constant cases with
    // overrides now.
    let (d, _) = one(&file("[case.a]\nstrategy = \"ptc_only\"\n"));
    assert_eq!(d.code, "experiment::E007");
    assert_eq!(
        d.help.as_deref(),
        Some("strategies: constant, schedule, rule, dp, exhaustive")
    );
}

/// Version 2 cases are TOML tables, so a second `[case.none]` is a TOML error; E008 is left to
/// reference files (duplicate rows).
#[test]
fn duplicate_case_is_a_toml_error() {
    let text = file(&format!("{NONE}{NONE}"));
    let d = errors(&text);
    assert!(
        d.iter()
            .all(|d| d.code == "experiment::E001" && d.message.contains("duplicate")),
        "{d:#?}"
    );
    assert!(
        d.iter()
            .all(|d| text.rfind("[case.none]").unwrap() <= d.span.start as usize),
        "{d:#?}"
    );
}

const DP: &str = r#"[case.dp]
strategy = "dp"
controls = { heat = [0.0, 10.0] }
states = [{ var = "battery.T", step = 2.0, unit = "degC" }]
baseline = "none"
bounds_from = ["none", "full"]
weights = { "Neutral N" = [0.25, 0.25, 0.5] }
"#;

#[test]
fn dp_references_are_checked_e009() {
    let d = errors(&file(&format!("{NONE}{DP}")));
    assert_eq!(d.len(), 1, "{d:#?}");
    assert_eq!(d[0].code, "experiment::E009");
    assert!(d[0].message.contains("unknown case `full`"), "{}", d[0].message);
    let ok = parse_experiment(0, &file(&format!("{NONE}{FULL}{DP}"))).unwrap();
    let Strategy::Dp(dp) = &ok.cases[2].strategy else {
        panic!()
    };
    assert_eq!(
        (dp.stage_s, dp.margin_steps, dp.baseline.as_str(), dp.profile.as_str()),
        (300.0, 1, "none", "none")
    );
    assert_eq!(dp.levels, [[0.0, 10.0]]);
    assert_eq!(dp.control_set(), [[0.0], [10.0]]);
    assert_eq!(dp.states[0].unit.text, "degC");
    // Without `bounds_from` the baseline alone bounds the grid.
    let only = parse_experiment(
        0,
        &file(&format!("{NONE}{DP}").replace("bounds_from = [\"none\", \"full\"]\n", "")),
    )
    .unwrap();
    let Strategy::Dp(dp) = &only.cases[1].strategy else {
        panic!()
    };
    assert_eq!(dp.bounds_from, ["none"]);
    // The baseline must be a constant or schedule case over the scenario's run: not a case
    // with its own duration (a discharge test), nor a DP.
    let d = errors(&file(&format!(
        "{NONE}{FULL}[case.cap]\nstrategy = \"constant\"\nduration_s = 100.0\n{}",
        DP.replace("baseline = \"none\"", "baseline = \"cap\"")
    )));
    assert_eq!(d[0].code, "experiment::E009");
    assert!(d[0].message.contains("own duration"), "{}", d[0].message);
    let d = errors(&file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("baseline = \"none\"", "baseline = \"dp\"")
    )));
    assert_eq!(d[0].code, "experiment::E009");
}

#[test]
fn bad_weights_are_e010() {
    let text = file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("[0.25, 0.25, 0.5]", "[0.5, 0.5]")
    ));
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E010", "[0.5, 0.5]"));
    assert_eq!(d.message, "weight set `Neutral N` has 2 weights, expected 3");
    // One weight per declared cost term: a fourth term needs four.
    let four = file(&format!("{NONE}{FULL}{DP}")).replace(
        "[control]\n",
        "j4 = { expr = \"final(batt.T)\", unit = \"K\", terminal = true }\n\n[control]\n",
    );
    let (d, _) = one(&four);
    assert_eq!(d.code, "experiment::E010");
    assert!(d.message.contains("expected 4"), "{}", d.message);
    parse_experiment(0, &four.replace("[0.25, 0.25, 0.5]", "[0.25, 0.25, 0.5, 0.1]")).unwrap();
    let (d, _) = one(&file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("[0.25, 0.25, 0.5]", "[-0.25, 0.25, 0.5]")
    )));
    assert_eq!(d.code, "experiment::E010");
}

#[test]
fn schedule_and_stage_lengths_are_e011() {
    let (d, _) = one(&file(
        "[case.s]\nstrategy = \"schedule\"\nstage_s = 300.0\ncontrols = { heat = [0.0, 10.0] }\n",
    ));
    assert_eq!(d.code, "experiment::E011");
    let text = file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("strategy = \"dp\"\n", "strategy = \"dp\"\nstage_s = 700.0\n")
    ));
    let (d, _) = one(&text);
    assert_eq!(d.code, "experiment::E011");
}

#[test]
fn forward_mode_typo_is_e006_with_suggestion() {
    let text = file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("strategy = \"dp\"\n", "strategy = \"dp\"\nforward = \"neares\"\n")
    ));
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "\"neares\""));
    assert_eq!(d.help.as_deref(), Some("did you mean `nearest`?"));
}

#[test]
fn several_errors_are_reported_at_once() {
    let text = format!("{BASE}repeats = 2\n{DEFS}[case.nonee]\nstrategy = \"nonee\"\n[outputs]\ninterval = 0.0\n");
    let codes: Vec<String> = errors(&text).into_iter().map(|d| d.code).collect();
    assert_eq!(codes, ["experiment::E003", "experiment::E006", "experiment::E007"]);
}

#[test]
fn system_path_is_relative_to_the_experiment_file() {
    let e = parse_experiment(0, &file(NONE)).unwrap();
    let p = e.system_path(std::path::Path::new("systems/ev_heat_pump/experiments/paper_m7.toml"));
    assert_eq!(
        p,
        std::path::Path::new("systems/ev_heat_pump/experiments/../model.toml")
    );
}

#[test]
fn unbounded_grid_is_e006() {
    let text = file(&format!(
        "{NONE}{}",
        DP.replace("bounds_from = [\"none\", \"full\"]", "bounds_from = []")
    ));
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "[]"));
    let fixed = text.replace("unit = \"degC\" }", "unit = \"degC\", lo = -10.0, hi = 30.0 }");
    let e = parse_experiment(0, &fixed).unwrap();
    let Strategy::Dp(dp) = &e.cases[1].strategy else {
        panic!()
    };
    assert_eq!((dp.states[0].lo, dp.states[0].hi), (Some(-10.0), Some(30.0)));
}

#[test]
fn exhaustive_m7_copies_the_paper_dp_case() {
    let ex = paper(include_str!(
        "../../../systems/ev_heat_pump/experiments/exhaustive_m7.toml"
    ))
    .unwrap();
    let m7 = paper(include_str!("../../../systems/ev_heat_pump/experiments/paper_m7.toml")).unwrap();
    let kinds: Vec<&str> = ex.cases.iter().map(|c| c.strategy.keyword()).collect();
    assert_eq!(kinds, ["constant", "constant", "dp", "exhaustive"]);
    let (Strategy::Dp(a), Strategy::Dp(b)) = (&ex.cases[2].strategy, &m7.cases[2].strategy) else {
        panic!()
    };
    // Same DP apart from the weightings, which are a subset of the paper's.
    assert_eq!(
        DpSpec {
            weights: vec![],
            ..a.clone()
        },
        DpSpec {
            weights: vec![],
            ..b.clone()
        }
    );
    assert!(a.weights.iter().all(|w| b.weights.contains(w)));
    for (x, y) in ex.cases[..2].iter().zip(&m7.cases[..2]) {
        assert_eq!(
            (&x.name, &x.strategy, &x.ambient_C, &x.overrides),
            (&y.name, &y.strategy, &y.ambient_C, &y.overrides)
        );
    }
    // The same definitions (formulas compared by text: their spans are in different files).
    let kpis = |e: &Experiment| {
        e.kpis
            .iter()
            .map(|k| (k.name.clone(), k.unit.clone(), k.formula.text.clone(), k.digits))
            .collect::<Vec<_>>()
    };
    let costs = |e: &Experiment| {
        e.costs
            .iter()
            .map(|c| (c.name.clone(), c.formula.text.clone(), c.normalise, c.terminal))
            .collect::<Vec<_>>()
    };
    let controls = |e: &Experiment| {
        e.controls
            .iter()
            .map(|c| {
                (
                    c.name.clone(),
                    c.target.clone(),
                    c.unit.clone(),
                    c.default,
                    c.min,
                    c.max,
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(kpis(&ex), kpis(&m7));
    assert_eq!(costs(&ex), costs(&m7));
    assert_eq!(controls(&ex), controls(&m7));
    assert_eq!(
        (&ex.scenario, &ex.constants, &ex.measured, &ex.model, &ex.solver),
        (&m7.scenario, &m7.constants, &m7.measured, &m7.model, &m7.solver)
    );
    let Strategy::Exhaustive(e) = &ex.cases[3].strategy else {
        panic!()
    };
    assert_eq!((e.of.as_str(), e.max_schedules), ("dp", 4096));
    assert_eq!(e.weights, ["Neutral N", "Cabin N"]);
}

#[test]
fn prune_defaults_to_true_and_a_non_boolean_is_e002_on_the_value() {
    let dp_of = |text: &str| {
        let exp = parse_experiment(0, text).unwrap_or_else(|d| panic!("{d:#?}"));
        exp.cases
            .iter()
            .find_map(|c| match &c.strategy {
                Strategy::Dp(dp) => Some(dp.prune),
                _ => None,
            })
            .expect("a DP case")
    };
    let with = |dp: &str| file(&format!("{NONE}{FULL}{dp}"));
    assert!(dp_of(&with(DP)));
    let off = DP.replace("strategy = \"dp\"\n", "strategy = \"dp\"\nprune = false\n");
    assert!(!dp_of(&with(&off)));
    let bad = DP.replace("strategy = \"dp\"\n", "strategy = \"dp\"\nprune = \"no\"\n");
    let (d, covered) = one(&with(&bad));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E002", "\"no\""));
    assert_eq!(d.message, "expected true or false for `prune`, found string");
    assert!(d.help.as_deref().is_some_and(|h| h.contains("prune = false")), "{d:#?}");
}

#[test]
fn solver_strict_domains_is_a_boolean_that_reaches_the_simulator() {
    let text = file(&format!("{NONE}\n[solver]\nstrict_domains = true\n"));
    let e = parse_experiment(7, &text).unwrap_or_else(|d| panic!("{d:#?}"));
    assert!(e.solver.sim_options().strict_domains);
    let default = parse_experiment(7, &file(NONE)).unwrap();
    assert!(!default.solver.sim_options().strict_domains);
    let (d, covered) = one(&file(&format!("{NONE}\n[solver]\nstrict_domains = \"yes\"\n")));
    assert_eq!(d.code, "experiment::E002");
    assert_eq!(covered, "\"yes\"");
}

#[test]
fn solver_linear_solver_reaches_the_simulator_and_leaves_the_hash_alone_when_unset() {
    use kirchhoff_sim::LinearSolverChoice as L;
    for (name, want) in [("auto", L::Auto), ("sparse", L::Sparse), ("dense", L::Dense)] {
        let text = file(&format!("{NONE}\n[solver]\nlinear_solver = \"{name}\"\n"));
        let e = parse_experiment(7, &text).unwrap_or_else(|d| panic!("{d:#?}"));
        assert_eq!(e.solver.sim_options().linear_solver, want, "{name}");
    }
    // Unset, the serialized experiment (which the checkpoint stamp hashes) has no such field.
    let default = parse_experiment(7, &file(NONE)).unwrap();
    assert_eq!(default.solver.sim_options().linear_solver, L::Auto);
    let json = serde_json::to_string(&default.solver).unwrap();
    assert!(!json.contains("linear_solver"), "{json}");
    let (d, covered) = one(&file(&format!("{NONE}\n[solver]\nlinear_solver = \"lu\"\n")));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "\"lu\""));
    assert!(d.help.as_deref().is_some_and(|h| h.contains("\"dense\"")), "{d:#?}");
}

/// Formulas that name something unknown, call an unknown function or misuse `start`/`final`/
/// `change` are `experiment::E013` on the offending text.
#[test]
fn bad_formulas_are_e013_on_the_name() {
    let kpi = |expr: &str| {
        file(NONE).replace(
            "expr = \"change(E_ocv)\", unit = \"kWh\"",
            &format!("expr = \"{expr}\", unit = \"kWh\""),
        )
    };
    let (d, covered) = one(&kpi("change(E_ocv) / E_capp"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E013", "E_capp"));
    assert_eq!(d.message, "unknown name `E_capp`");
    let (d, covered) = one(&kpi("change(E_ocv) * T_targt"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E013", "T_targt"));
    assert_eq!(d.help.as_deref(), Some("did you mean `T_target`?"));
    let (d, covered) = one(&kpi("integral(E_ocv)"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E013", "integral"));
    assert_eq!(d.message, "unknown function `integral`");
    let (d, _) = one(&kpi("change(E_ocv + 1)"));
    assert_eq!(d.code, "experiment::E013");
    let (d, _) = one(&kpi("change(E_ocv, E_hvac)"));
    assert_eq!(d.code, "experiment::E013");
    let (d, _) = one(&kpi("time"));
    assert_eq!(d.code, "experiment::E013");
    // Cost terms are formulas too.
    let (d, covered) = one(&file(NONE).replace("T_target * duration", "T_target * durration"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E013", "durration"));
    // Metadata and functions are known.
    parse_experiment(
        0,
        &kpi("max(change(E_ocv), 0) / (duration * repeat) + 0 * (t0 + t_end + ambient)"),
    )
    .unwrap();
}

/// A formula that does not parse has the expression language's syntax code, as in model files.
#[test]
fn unparsable_formula_has_the_expression_syntax_code() {
    // The expression language's own code (as in model files), at the place inside the string.
    let text = file(NONE).replace(
        "expr = \"change(E_ocv)\", unit = \"kWh\"",
        "expr = \"change(E_ocv) /\", unit = \"kWh\"",
    );
    let (d, _) = one(&text);
    assert!(d.code.starts_with("syntax::E1"), "{d:#?}");
}

/// Unit text that is not a unit is `experiment::E014`, wherever it is written.
#[test]
fn bad_units_are_e014() {
    let (d, covered) = one(&file(NONE).replace("unit = \"kWh\"", "unit = \"kWhh\""));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E014", "\"kWhh\""));
    let (d, covered) =
        one(&file(NONE).replace("T_target = \"22 degC\"", "T_target = \"22 degC\"\nE_cap = \"48 kWhh\""));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E014", "\"48 kWhh\""));
    let (d, _) = one(&file(NONE).replace("unit = \"kW\"", "unit = \"kWw\""));
    assert_eq!(d.code, "experiment::E014");
    let (d, _) = one(&file(
        "[case.none]\nstrategy = \"constant\"\noverrides = { T_cut = \"20 degCC\" }\n",
    ));
    assert_eq!(d.code, "experiment::E014");
    let (d, _) = one(&file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("unit = \"degC\"", "unit = \"dgC\"")
    )));
    assert_eq!(d.code, "experiment::E014");
    // A quantity without a number is E006.
    let (d, covered) = one(&file(NONE).replace("T_target = \"22 degC\"", "T_target = \"22 degC\"\nE_cap = \"kWh\""));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "\"kWh\""));
}

/// A control or KPI name that is not declared is `experiment::E015`, with a suggestion.
#[test]
fn unknown_control_and_kpi_names_are_e015() {
    let (d, covered) = one(&file(
        "[case.full]\nstrategy = \"constant\"\ncontrols = { heatt = 10.0 }\n",
    ));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E015", "heatt"));
    assert_eq!(d.help.as_deref(), Some("did you mean `heat`?"));
    let (d, covered) = one(&file(&format!(
        "{NONE}{FULL}{}",
        DP.replace("controls = { heat", "controls = { hot")
    )));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E015", "hot"));
    let (d, covered) = one(&file(&format!("{NONE}[report]\nkpis = [\"energi\"]\n")));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E015", "\"energi\""));
    assert_eq!(d.help.as_deref(), Some("did you mean `energy`?"));
    let (d, _) = one(&file(&format!(
        "{NONE}[report]\ncapacity = {{ kpi = \"charge\", nominal = 120.0 }}\n"
    )));
    assert_eq!(d.code, "experiment::E015");
    let e = parse_experiment(
        0,
        &file(&format!(
            "{NONE}[report]\nkpis = [\"energy\"]\ncapacity = {{ kpi = \"energy\", nominal = 2.0 }}\n"
        )),
    )
    .unwrap();
    assert_eq!(e.report.capacity, Some(("energy".to_string(), 2.0)));
}

/// `normalise`: `"baseline"` (Eq. 16), `"none"` (the default), or a positive quantity in SI.
#[test]
fn normalisation_and_terminal_settings() {
    let with = |j1: &str| file(NONE).replace("unit = \"J\", normalise = \"baseline\"", &format!("unit = \"J\"{j1}"));
    let n = |j1: &str| {
        parse_experiment(0, &with(j1))
            .unwrap_or_else(|d| panic!("{d:#?}"))
            .costs[0]
            .clone()
    };
    assert_eq!(n("").normalise, Normalise::None);
    assert_eq!(n(", normalise = \"none\"").normalise, Normalise::None);
    assert_eq!(n(", normalise = \"baseline\"").normalise, Normalise::Baseline);
    assert_eq!(n(", normalise = \"3.6 MJ\"").normalise, Normalise::By(3.6e6));
    assert_eq!(n(", normalise = 2.5").normalise, Normalise::By(2.5));
    assert!(!n("").terminal);
    assert!(n(", terminal = true").terminal);
    let (d, covered) = one(&with(", normalise = \"basline\""));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "\"basline\""));
    assert_eq!(d.help.as_deref(), Some("did you mean `baseline`?"));
    let (d, _) = one(&with(", normalise = \"0 J\""));
    assert_eq!(d.code, "experiment::E006");
    let (d, _) = one(&with(", normalise = \"3.6 MJJ\""));
    assert_eq!(d.code, "experiment::E014");
    let (d, covered) = one(&with(", terminal = \"yes\""));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E002", "\"yes\""));
}
