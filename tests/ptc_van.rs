//! The second architecture (`systems/ptc_van`): a study that is pure data on a car that is not
//! the paper's — a DP over two controls (cabin and battery PTC power) with a squared-discomfort
//! cost and a terminal cold-pack cost — runs end to end and each weighting buys what it says.
//! Also the second law of the van's heat paths.

use kirchhoff::experiment::{kpi_value, Strategy};
use kirchhoff::{ExperimentSettings, Session, SimSpec};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/ptc_van");

#[test]
fn the_two_control_study_runs_and_each_weighting_buys_what_it_says() {
    let file = format!("{DIR}/experiments/heating_dp.toml");
    let out = std::env::temp_dir().join(format!("kirchhoff-ptc-van-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let s = Session::new()
        .run_experiment(&file, &out, &ExperimentSettings::default())
        .unwrap_or_else(|e| panic!("{e}"));
    let exp = &s.experiment;
    let Strategy::Dp(dp) = &exp.cases.iter().find(|c| c.name == "dp").expect("dp case").strategy else {
        panic!("not a DP case")
    };
    assert_eq!(dp.control_set().len(), 6, "3 cabin levels x 2 battery levels");
    let row = |w: &str| {
        s.results
            .runs
            .iter()
            .find(|r| r.weights == w || (w == r.case && r.weights.is_empty()))
            .unwrap_or_else(|| panic!("no row {w}"))
    };
    let k = |w: &str, name: &str| kpi_value(exp, &row(w).kpis, name).expect("KPI");
    // Both dimensions of the control are used: some stage heats the cabin, some the pack.
    for d in &s.results.dp {
        assert!(d.values.iter().any(|v| v[0] > 0.0), "{}: no cabin heat", d.weights);
        assert!(d.values.iter().any(|v| v[1] > 0.0), "{}: no battery heat", d.weights);
        // The stage-wise prediction holds: the cabin and pack have no hidden fast states.
        let rel = (d.predicted_cost - d.resimulated_cost).abs() / d.resimulated_cost;
        assert!(
            rel < 2e-3,
            "{}: J predicted {} vs re-simulated {}",
            d.weights,
            d.predicted_cost,
            d.resimulated_cost
        );
    }
    // The comfort weighting buys a smaller shortfall with more energy than the balanced one.
    assert!(k("comfort", "rms_shortfall") < k("balanced", "rms_shortfall") - 1.0);
    assert!(k("comfort", "energy") > k("balanced", "energy"));
    // Every DP row sits between the two baselines in energy.
    for w in ["comfort", "balanced", "depot"] {
        assert!(
            k(w, "energy") > k("off", "energy") && k(w, "energy") < k("max", "energy"),
            "{w}"
        );
    }
    // The terminal cost: the weightings that price a cold pack leave it above the depot
    // threshold (10 degC), which no heating misses by far.
    assert!(k("off", "final_battery") < 0.0);
    for w in ["balanced", "depot"] {
        assert!(k(w, "final_battery") > 10.0, "{w}: {}", k(w, "final_battery"));
    }
    // The KPI definitions reach the files: kpis.csv has the declared names as columns.
    let csv = std::fs::read_to_string(out.join("kpis.csv")).expect("kpis.csv");
    assert!(
        csv.starts_with(
            "case,strategy,weights,ambient_C,energy,heater_energy,soc_drop,mean_cabin,rms_shortfall,final_battery\n"
        ),
        "{csv}"
    );
    let schedules = std::fs::read_to_string(out.join("schedules.csv")).expect("schedules.csv");
    assert!(
        schedules.starts_with("case,weights,ambient_C,stage,start_s,cabin [kW],battery [kW]\n"),
        "{schedules}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Heat only runs downhill in the van: the cabin loses heat to the colder ambient, the pack
/// exchanges heat with the ambient through its enclosure in the direction of the temperature
/// difference, and the heaters only add heat.
#[test]
fn every_heat_path_of_the_van_runs_downhill() {
    let model = Session::new()
        .compile_file(format!("{DIR}/model.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut p = model.params();
    // Both heaters on for the first half, off for the second, so both directions occur.
    let on = |t: f64| if t < 900.0 { 1.0 } else { 0.0 };
    let x = [0.0, 600.0, 1200.0, 1800.0];
    p.set_table("cab_heat", &x, &x.map(|t| 6e3 * on(t))).expect("table");
    p.set_table("batt_heat", &x, &x.map(|t| 3e3 * on(t))).expect("table");
    let spec = SimSpec {
        t_end: 1800.0,
        interval: Some(10.0),
        method: kirchhoff::Method::Esdirk34,
        rtol: 1e-6,
        ..SimSpec::default()
    };
    let o = model.simulate(&p, &spec).unwrap_or_else(|e| panic!("{e}"));
    let s = |n: &str| o.series(n).unwrap_or_else(|e| panic!("{n}: {e}")).to_vec();
    let (t_cab, q_cab) = (s("cabin.T"), s("cab_loss.Q_flow"));
    let (t_batt, q_plate) = (s("batt.T"), s("batt.plate.Q_flow"));
    let (q_h1, q_h2) = (s("cab_ptc.port.Q_flow"), s("batt_ptc.port.Q_flow"));
    let t_amb = 263.15;
    let mut reversed = false;
    for k in 0..o.time().len() {
        // Cabin to ambient: the flow has the sign of the temperature difference.
        assert!(
            q_cab[k] * (t_cab[k] - t_amb) >= -1e-9,
            "cabin loss uphill at {}",
            o.time()[k]
        );
        // Ambient into the pack through the plate: positive only when the ambient is warmer.
        assert!(
            q_plate[k] * (t_amb - t_batt[k]) >= -1e-9,
            "pack loss uphill at {}",
            o.time()[k]
        );
        reversed |= t_batt[k] > t_amb + 1.0;
        // A heater's port flow out of it is never positive: it only gives heat.
        assert!(q_h1[k] <= 1e-9 && q_h2[k] <= 1e-9);
    }
    assert!(
        reversed,
        "the pack never got warmer than the ambient, so one direction is untested"
    );
}
