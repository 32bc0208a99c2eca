//! KPI server for the calibration of the heat-pump EV model
//! (`tools/calibrate/ev_calibrate.py`): compiles the model once, then reads one
//! JSON object of parameter values per line on standard input and answers each
//! with one JSON line of KPIs for the calibration and validation cases
//! (paper Tables 5, 6 and 8 baselines, and the −15 / 0 °C baselines).
//!
//! `cargo run --release --example ev_kpis` then, on stdin,
//! `{"Ea_batt": 40000, "C_batt": 3.4e5}`; an empty object gives the committed model.
//! A line `{"cases": ["none_m7"], "params": {...}}` restricts the cases run.

use kirchhoff::{Method, Model, ParamSet, Session, SimSpec};
use std::io::{BufRead, Write};

const MODEL: &str = "systems/ev_heat_pump/model.toml";
const STAGES: [f64; 8] = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];

/// (case name, ambient °C, hvac_mode, battery heat kW).
const CASES: [(&str, f64, f64, f64); 12] = [
    ("t5_23", 23.0, 0.0, 0.0),
    ("t6_m15", -15.0, 1.0, 0.0),
    ("t6_m5", -5.0, 1.0, 0.0),
    ("t6_5", 5.0, 1.0, 0.0),
    ("t6_15", 15.0, 1.0, 0.0),
    ("t6_23", 23.0, 1.0, 0.0),
    ("none_m7", -7.0, 2.0, 0.0),
    ("full_m7", -7.0, 2.0, 10.0),
    ("none_m15", -15.0, 2.0, 0.0),
    ("full_m15", -15.0, 2.0, 10.0),
    ("none_0", 0.0, 2.0, 0.0),
    ("full_0", 0.0, 2.0, 10.0),
];

fn case_params(model: &Model, base: &[(String, f64)], amb: f64, mode: f64, kw: f64) -> Result<ParamSet, String> {
    let mut p = model.params();
    for (k, v) in base {
        p.set(k, *v).map_err(|e| format!("{k}: {e}"))?;
    }
    p.set("T_amb", amb + 273.15).map_err(|e| e.to_string())?;
    p.set("hvac_mode", mode).map_err(|e| e.to_string())?;
    p.set_table("batt_heat", &STAGES, &[kw * 1000.0; 8])
        .map_err(|e| e.to_string())?;
    Ok(p)
}

fn kpis(model: &Model, p: &ParamSet) -> Result<serde_json::Value, String> {
    let spec = SimSpec {
        t_end: 1800.0,
        interval: Some(60.0),
        // Tighter than the study's 1e-4, so that the fit's finite differences see the
        // parameters and not the step-size controller.
        rtol: 1e-5,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        ..SimSpec::default()
    };
    // A failed run is retried once at a slightly different tolerance: a solver failure at one
    // parameter point must not end a fit (the failure is reported if the retry fails too).
    let out = match model.simulate(p, &spec) {
        Ok(o) => o,
        Err(first) => model
            .simulate(
                p,
                &SimSpec {
                    rtol: 2e-5,
                    ..spec.clone()
                },
            )
            .map_err(|e| format!("{first}; retried at rtol 2e-5: {e}"))?,
    };
    let f = |n: &str| out.final_value(n).map_err(|e| e.to_string());
    // Cabin heat in the first minute (paper Fig. 18).
    let q60 = out.series("Q_cab_in").map_err(|e| e.to_string())?[1];
    Ok(serde_json::json!({
        "energy": f("energy_Wh_per_km")?,
        "range": f("range_km")?,
        "cabin": f("mean_cabin_C")?,
        "batt_C": f("batt.T")? - 273.15,
        "comp_kWh": f("E_comp")? / 3.6e6,
        "pcm_kWh": f("E_pcm")? / 3.6e6,
        "q_batt_kWh": f("Q_batt_in")? / 3.6e6,
        "q_cab_kWh": f("Q_cab_in")? / 3.6e6,
        "q_cab_60s_kJ": q60 / 1e3,
        "joule_kWh": f("E_joule")? / 3.6e6,
        "hvac_kWh": f("E_hvac")? / 3.6e6,
        "ptc_kWh": f("E_ptc")? / 3.6e6,
    }))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = Session::new().compile_file(MODEL)?;
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(&line)?;
        let (params, only) = match v.get("params") {
            Some(p) => (p.clone(), v.get("cases").cloned()),
            None => (v.clone(), None),
        };
        let base: Vec<(String, f64)> = params
            .as_object()
            .ok_or("parameters must be a JSON object")?
            .iter()
            .map(|(k, v)| (k.clone(), v.as_f64().unwrap_or(f64::NAN)))
            .collect();
        let wanted = |name: &str| match &only {
            Some(serde_json::Value::Array(a)) => a.iter().any(|c| c.as_str() == Some(name)),
            _ => true,
        };
        let selected: Vec<_> = CASES.iter().filter(|c| wanted(c.0)).collect();
        let run = |cs: &[&(&str, f64, f64, f64)]| -> Vec<(String, serde_json::Value)> {
            cs.iter()
                .map(|(name, amb, mode, kw)| {
                    let r = case_params(&model, &base, *amb, *mode, *kw).and_then(|p| kpis(&model, &p));
                    let v = r.unwrap_or_else(|e| serde_json::json!({ "error": e }));
                    (name.to_string(), v)
                })
                .collect()
        };
        // Two threads, as the machine has two cores; each case is independent.
        let half = selected.len().div_ceil(2);
        let (a, b) = selected.split_at(half);
        let results: Vec<(String, serde_json::Value)> = std::thread::scope(|s| {
            let h = s.spawn(|| run(b));
            let mut r = run(a);
            r.extend(h.join().expect("worker thread"));
            r
        });
        let obj: serde_json::Map<String, serde_json::Value> = results.into_iter().collect();
        writeln!(stdout, "{}", serde_json::Value::Object(obj))?;
        stdout.flush()?;
    }
    Ok(())
}
