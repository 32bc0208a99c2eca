//! Experiment-file parsing: accepted files and diagnostics (codes, spans, help).

use kirchhoff_dae::Diagnostic;
use kirchhoff_experiment::*;

const BASE: &str = r#"[kirchhoff]
version = 1

[experiment]
name = "t"
system = "../model.toml"

[scenario]
ambient_C = -7.0
cycle = "wltc_class3b"
"#;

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
        let e = parse_experiment(0, text).unwrap_or_else(|d| panic!("{name}: {d:#?}"));
        assert_eq!(e.name, name);
        assert_eq!(e.system, "../model.toml");
    }
    let m7 = parse_experiment(
        0,
        include_str!("../../../systems/ev_heat_pump/experiments/paper_m7.toml"),
    )
    .unwrap();
    let dp = |e: &Experiment| match &e.cases.iter().find(|c| c.name == "dp").unwrap().strategy {
        Strategy::Dp(d) => d.clone(),
        _ => panic!("the dp case is a DP"),
    };
    assert_eq!(dp(&m7).reinit, ReinitRule::Profile, "paper_m7 keeps the paper's rule");
    let follow = parse_experiment(
        0,
        include_str!("../../../systems/ev_heat_pump/experiments/paper_m7_follow.toml"),
    )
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
        dp.weights.iter().all(|w| (w.w.iter().sum::<f64>() - 1.0).abs() < 1e-12),
        "Table 7 rows sum to 1"
    );
    assert_eq!(dp.controls_kW, [0.0, 3.33, 6.67, 10.0]);
    assert_eq!((dp.states[0].step_K, dp.states[1].step_K), (1.0, 2.0));
    let sweep = parse_experiment(
        0,
        include_str!("../../../systems/ev_heat_pump/experiments/paper_sweep.toml"),
    )
    .unwrap();
    assert_eq!(sweep.scenario.ambient_C, [-15.0, -7.0, 0.0]);
    let val = parse_experiment(
        0,
        include_str!("../../../systems/ev_heat_pump/experiments/validation.toml"),
    )
    .unwrap();
    let kinds: Vec<&str> = val.cases.iter().map(|c| c.strategy.keyword()).collect();
    assert_eq!(kinds, ["no_hvac", "ptc_only", "capacity", "none", "full"]);
    assert_eq!(
        val.cases[1].ambient_C.as_deref(),
        Some(&[-15.0, -5.0, 5.0, 15.0, 23.0][..])
    );
    assert!(val.cases[1].overrides.is_empty());
    assert_eq!(val.cases[2].overrides, [("SOC_start".to_string(), 1.0)]);
}

#[test]
fn defaults_and_strategy_tables() {
    let e = parse_experiment(0, &format!("{BASE}[strategy.none]\n[strategy.full]\n")).unwrap();
    assert_eq!(e.scenario.ambient_C, [-7.0]);
    assert_eq!((e.scenario.duration_s, e.scenario.repeat), (1800.0, 1));
    assert_eq!(e.kpi.distance_km, Some(23.25));
    assert_eq!(
        e.cases[1].strategy,
        Strategy::Full {
            power_kW: 10.0,
            target_C: None
        }
    );
    assert_eq!(e.outputs.interval, 10.0);
}

#[test]
fn toml_syntax_error_is_e001() {
    let (d, _) = one("[kirchhoff\nversion = 1\n");
    assert_eq!(d.code, "experiment::E001");
}

#[test]
fn unknown_key_is_e003_with_suggestion_and_key_span() {
    let text = format!("{BASE}duraton_s = 1800.0\n[strategy.none]\n");
    let (d, covered) = one(&text);
    assert_eq!(d.code, "experiment::E003");
    assert_eq!(covered, "duraton_s");
    assert_eq!(d.help.as_deref(), Some("did you mean `duration_s`?"));
}

#[test]
fn unknown_key_without_close_match_lists_allowed_keys() {
    let (d, covered) = one(&format!("{BASE}[strategy.full]\nzzz = 1\n"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E003", "zzz"));
    assert_eq!(
        d.help.as_deref(),
        Some("allowed keys: ambient_C, overrides, doc, power_kW, target_C")
    );
}

#[test]
fn wrong_type_is_e002_on_the_value() {
    let text = BASE.replace("cycle = \"wltc_class3b\"", "cycle = 3") + "[strategy.none]\n";
    let (d, covered) = one(&text);
    assert_eq!(d.code, "experiment::E002");
    assert_eq!(covered, "3");
    assert_eq!(d.message, "expected a string, found integer");
}

#[test]
fn missing_and_unsupported_version_are_e005() {
    let (d, _) = one(&format!(
        "{}[strategy.none]\n",
        &BASE["[kirchhoff]\nversion = 1\n".len()..]
    ));
    assert_eq!(d.code, "experiment::E005");
    let (d, covered) = one(&BASE.replace("version = 1", "version = 2"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E005", "2"));
    assert_eq!(d.help.as_deref(), Some("this build reads `version = 1`"));
}

#[test]
fn missing_key_is_e004() {
    let d = errors(&BASE.replace("cycle = \"wltc_class3b\"\n", "[strategy.none]\n"));
    assert_eq!(d[0].code, "experiment::E004");
    assert!(d[0].message.contains("`cycle`"), "{}", d[0].message);
    let (d, _) = one(BASE);
    assert_eq!(d.code, "experiment::E004");
    assert_eq!(d.message, "the experiment has no cases");
}

#[test]
fn invalid_values_are_e006() {
    let (d, covered) = one(&format!("{BASE}[strategy.full]\npower_kW = -1.0\n"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "-1.0"));
    let (d, covered) = one(&(BASE.replace("\"../model.toml\"", "\"/abs/model.toml\"") + "[strategy.none]\n"));
    assert_eq!(
        (d.code.as_str(), covered.as_str()),
        ("experiment::E006", "\"/abs/model.toml\"")
    );
    let (d, covered) = one(&(BASE.replace("ambient_C = -7.0", "ambient_C = []") + "[strategy.none]\n"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "[]"));
}

#[test]
fn unknown_strategy_is_e007_with_suggestion() {
    let (d, covered) = one(&format!("{BASE}[[case]]\nname = \"a\"\nstrategy = \"ptc-only\"\n"));
    assert_eq!(
        (d.code.as_str(), covered.as_str()),
        ("experiment::E007", "\"ptc-only\"")
    );
    assert_eq!(d.help.as_deref(), Some("did you mean `ptc_only`?"));
}

#[test]
fn duplicate_case_is_e008_with_label() {
    let text = format!("{BASE}[strategy.none]\n[[case]]\nname = \"none\"\nstrategy = \"none\"\n");
    let (d, _) = one(&text);
    assert_eq!(d.code, "experiment::E008");
    assert_eq!(d.labels.len(), 1);
    assert_eq!(
        &text[d.labels[0].span.start as usize..d.labels[0].span.end as usize],
        "none"
    );
}

const DP: &str = r#"[strategy.dp]
controls_kW = [0.0, 10.0]
states = [{ var = "battery.T", step_K = 2.0 }]
weights = { "Neutral N" = [0.25, 0.25, 0.5] }
"#;

#[test]
fn dp_references_are_checked_e009() {
    let d = errors(&format!("{BASE}[strategy.none]\n{DP}"));
    assert_eq!(d.len(), 1, "{d:#?}");
    assert_eq!(d[0].code, "experiment::E009");
    assert!(d[0].message.contains("unknown case `full`"), "{}", d[0].message);
    let ok = parse_experiment(0, &format!("{BASE}[strategy.none]\n[strategy.full]\n{DP}")).unwrap();
    let Strategy::Dp(dp) = &ok.cases[2].strategy else {
        panic!()
    };
    assert_eq!((dp.stage_s, dp.margin_steps, dp.baseline.as_str()), (300.0, 1, "none"));
    // The normalisation baseline must be a no-heating case.
    let d = errors(&format!(
        "{BASE}[strategy.none]\n[strategy.full]\n{}",
        DP.replace("[strategy.dp]\n", "[strategy.dp]\nbaseline = \"full\"\n")
    ));
    assert_eq!(d[0].code, "experiment::E009");
}

#[test]
fn bad_weights_are_e010() {
    let text = format!(
        "{BASE}[strategy.none]\n[strategy.full]\n{}",
        DP.replace("[0.25, 0.25, 0.5]", "[0.5, 0.5]")
    );
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E010", "[0.5, 0.5]"));
}

#[test]
fn schedule_and_stage_lengths_are_e011() {
    let (d, _) = one(&format!(
        "{BASE}[strategy.schedule]\nstage_s = 300.0\nheat_kW = [0.0, 10.0]\n"
    ));
    assert_eq!(d.code, "experiment::E011");
    let text = format!(
        "{BASE}[strategy.none]\n[strategy.full]\n{}",
        DP.replace("[strategy.dp]\n", "[strategy.dp]\nstage_s = 700.0\n")
    );
    let (d, _) = one(&text);
    assert_eq!(d.code, "experiment::E011");
}

#[test]
fn forward_mode_typo_is_e006_with_suggestion() {
    let text = format!(
        "{BASE}[strategy.none]\n[strategy.full]\n{}",
        DP.replace("[strategy.dp]\n", "[strategy.dp]\nforward = \"neares\"\n")
    );
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "\"neares\""));
    assert_eq!(d.help.as_deref(), Some("did you mean `nearest`?"));
}

#[test]
fn several_errors_are_reported_at_once() {
    let text = format!("{BASE}repeats = 2\n[strategy.nonee]\n[outputs]\ninterval = 0.0\n");
    let codes: Vec<String> = errors(&text).into_iter().map(|d| d.code).collect();
    assert_eq!(codes, ["experiment::E003", "experiment::E006", "experiment::E003"]);
}

#[test]
fn system_path_is_relative_to_the_experiment_file() {
    let e = parse_experiment(0, &format!("{BASE}[strategy.none]\n")).unwrap();
    let p = e.system_path(std::path::Path::new("systems/ev_heat_pump/experiments/paper_m7.toml"));
    assert_eq!(
        p,
        std::path::Path::new("systems/ev_heat_pump/experiments/../model.toml")
    );
}

#[test]
fn unbounded_grid_is_e006() {
    let text = format!(
        "{BASE}[strategy.none]\n{}",
        DP.replace("[strategy.dp]\n", "[strategy.dp]\nbounds_from = []\n")
    );
    let (d, covered) = one(&text);
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E006", "[]"));
    let fixed = text.replace("step_K = 2.0", "step_K = 2.0, lo_C = -10.0, hi_C = 30.0");
    let e = parse_experiment(0, &fixed).unwrap();
    let Strategy::Dp(dp) = &e.cases[1].strategy else {
        panic!()
    };
    assert_eq!((dp.states[0].lo_C, dp.states[0].hi_C), (Some(-10.0), Some(30.0)));
}

#[test]
fn exhaustive_m7_copies_the_paper_dp_case() {
    let ex = parse_experiment(
        0,
        include_str!("../../../systems/ev_heat_pump/experiments/exhaustive_m7.toml"),
    )
    .unwrap();
    let m7 = parse_experiment(
        0,
        include_str!("../../../systems/ev_heat_pump/experiments/paper_m7.toml"),
    )
    .unwrap();
    let kinds: Vec<&str> = ex.cases.iter().map(|c| c.strategy.keyword()).collect();
    assert_eq!(kinds, ["none", "full", "dp", "exhaustive"]);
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
    assert_eq!(
        (&ex.scenario, &ex.kpi, &ex.model, &ex.solver),
        (&m7.scenario, &m7.kpi, &m7.model, &m7.solver)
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
    let base = format!("{BASE}[strategy.none]\n[strategy.full]\n");
    assert!(dp_of(&format!("{base}{DP}")));
    let off = DP.replace("[strategy.dp]\n", "[strategy.dp]\nprune = false\n");
    assert!(!dp_of(&format!("{base}{off}")));
    let bad = DP.replace("[strategy.dp]\n", "[strategy.dp]\nprune = \"no\"\n");
    let (d, covered) = one(&format!("{base}{bad}"));
    assert_eq!((d.code.as_str(), covered.as_str()), ("experiment::E002", "\"no\""));
    assert_eq!(d.message, "expected true or false for `prune`, found string");
    assert!(d.help.as_deref().is_some_and(|h| h.contains("prune = false")), "{d:#?}");
}

#[test]
fn solver_strict_domains_is_a_boolean_that_reaches_the_simulator() {
    let text = format!("{BASE}\n[strategy.none]\n\n[solver]\nstrict_domains = true\n");
    let e = parse_experiment(7, &text).unwrap_or_else(|d| panic!("{d:#?}"));
    assert!(e.solver.sim_options().strict_domains);
    let default = parse_experiment(7, &format!("{BASE}\n[strategy.none]\n")).unwrap();
    assert!(!default.solver.sim_options().strict_domains);
    let (d, covered) = one(&format!(
        "{BASE}\n[strategy.none]\n\n[solver]\nstrict_domains = \"yes\"\n"
    ));
    assert_eq!(d.code, "experiment::E002");
    assert_eq!(covered, "\"yes\"");
}
