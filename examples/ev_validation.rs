//! Runs the Section 4 validation cases of the heat-pump EV model
//! (`systems/ev_heat_pump/model.toml`) as the markdown tables of
//! `systems/ev_heat_pump/VALIDATION.md`, with solver statistics, a sensitivity
//! study of the −7 °C strategy differences, and the timing of a 300 s stage
//! restarted from a saved state.
//!
//! `cargo run --release --example ev_validation` prints the tables;
//! `cargo run --release --example ev_validation -- --write` replaces the
//! generated section of VALIDATION.md (between its `generated` markers) in place,
//! atomically, leaving the hand-written discussion around it untouched.

use kirchhoff::codegen::System;
use kirchhoff::sim::OutputSpec;
use kirchhoff::{Method, Model, ParamSet, Session, SimSpec};
use std::fmt::Write as _;
use std::time::Instant;

const MODEL: &str = "systems/ev_heat_pump/model.toml";
const REPORT: &str = "systems/ev_heat_pump/VALIDATION.md";
const BEGIN: &str = "<!-- generated:begin (cargo run --release --example ev_validation -- --write) -->";
const END: &str = "<!-- generated:end -->";
const STAGE_X: [f64; 8] = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];

/// KPIs of one run, in the paper's units.
struct Kpis {
    energy: f64,
    range: f64,
    cabin: f64,
    batt_c: f64,
    soc: f64,
    hvac_kwh: f64,
    comp_kwh: f64,
    q_batt_kwh: f64,
    q_cab_kwh: f64,
    balance: f64,
    htc_balance: f64,
    core_balance: f64,
    pcm_kwh: f64,
    rec_kwh: f64,
    rec_share: f64,
    amb_kwh: f64,
    motor_kwh: f64,
    steps: usize,
    events: usize,
    lu: usize,
    wall: f64,
}

fn c2k(c: f64) -> f64 {
    c + 273.15
}

/// Parameters of a case: ambient in degC, variant and battery heating schedule in kW.
fn params(model: &Model, t_amb_c: f64, variant: &str, heat_kw: [f64; 8]) -> ParamSet {
    let mut p = model.params();
    p.set("T_amb", c2k(t_amb_c)).unwrap();
    match variant {
        "no_hvac" => p.set("hvac_mode", 0.0).unwrap(),
        "ptc_only" => p.set("hvac_mode", 1.0).unwrap(),
        _ => {}
    }
    let w: Vec<f64> = heat_kw.iter().map(|k| k * 1000.0).collect();
    p.set_table("batt_heat", &STAGE_X, &w).unwrap();
    p
}

/// The solver settings of the tests and of VALIDATION.md.
fn spec(t_end: f64) -> SimSpec {
    SimSpec {
        t_end,
        interval: Some(t_end),
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        ..SimSpec::default()
    }
}

fn run(model: &Model, p: &ParamSet) -> Kpis {
    let spec = spec(1800.0);
    let t = Instant::now();
    let out = model.simulate(p, &spec).expect("simulation");
    let wall = t.elapsed().as_secs_f64();
    let f = |n: &str| out.final_value(n).unwrap();
    let e_ocv = f("E_ocv");
    let parts = f("E_drive") + f("E_aux") + f("E_hvac") + f("E_joule");
    let t_amb = p.get("T_amb").unwrap();
    let pv = |n: &str| p.get(n).unwrap();
    // HTC coolant: condenser + PCM + PTC = heater core + battery branch + heat stored in the two volumes.
    let htc_in = f("E_cond") + f("E_ptc") + f("E_pcm");
    let htc_stored = pv("C_sup") * (f("sup.T") - t_amb) + pv("C_ret") * (f("ret.T") - t_amb);
    let htc_out = f("E_core") + f("Q_batt_in") + htc_stored;
    // Heater core: heat from the coolant = heat to the cabin air + heat stored in the core.
    let core_in = f("E_core");
    let core_out = f("Q_cab_in") + pv("C_core") * (f("core.T") - t_amb);
    Kpis {
        energy: f("energy_Wh_per_km"),
        range: f("range_km"),
        cabin: f("mean_cabin_C"),
        batt_c: f("batt.T") - 273.15,
        soc: f("batt.SOC"),
        hvac_kwh: f("E_hvac") / 3.6e6,
        comp_kwh: f("E_comp") / 3.6e6,
        q_batt_kwh: f("Q_batt_in") / 3.6e6,
        q_cab_kwh: f("Q_cab_in") / 3.6e6,
        balance: (e_ocv - parts) / e_ocv,
        htc_balance: if htc_in > 0.0 { (htc_in - htc_out) / htc_in } else { 0.0 },
        core_balance: if core_in.abs() > 0.0 {
            (core_in - core_out) / core_in
        } else {
            0.0
        },
        pcm_kwh: f("E_pcm") / 3.6e6,
        rec_kwh: f("E_rec") / 3.6e6,
        rec_share: if f("E_rec_max") > 0.0 {
            f("E_rec") / f("E_rec_max")
        } else {
            0.0
        },
        amb_kwh: f("E_ambhx") / 3.6e6,
        motor_kwh: f("E_motorhx") / 3.6e6,
        steps: out.stats.steps,
        events: out.stats.events,
        lu: out.stats.lu_factorisations,
        wall,
    }
}

fn row(o: &mut String, case: &str, amb: f64, k: &Kpis, paper: &str) {
    let _ = writeln!(
        o,
        "| {case} | {amb:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {paper} |",
        k.energy, k.range, k.cabin, k.batt_c, k.soc, k.hvac_kwh, k.comp_kwh, k.q_batt_kwh, k.q_cab_kwh
    );
}

/// Full minus no battery heating at −7 °C under changed assumptions: which
/// unknown inputs decide the size of the Table 8 differences.
fn sensitivity(o: &mut String, model: &Model) {
    let _ = writeln!(
        o,
        "\n| −7 °C variant (assumption changed) | none: range km / cabin °C / Wh/km | full: range km / cabin °C / Wh/km | full − none: range km, cabin K, Wh/km |"
    );
    let _ = writeln!(o, "|---|---|---|---|");
    let variants: [(&str, &[(&str, f64)]); 7] = [
        ("as committed", &[]),
        ("PCM half charged (`pcm_charge = 0.5`)", &[("pcm_charge", 0.5)]),
        ("PCM empty (`pcm_charge = 0`)", &[("pcm_charge", 0.0)]),
        ("ventilation 0.05 kg/s", &[("m_air", 0.05)]),
        ("ventilation 0.12 kg/s", &[("m_air", 0.12)]),
        (
            "pack heat capacity −20 %",
            &[("C_batt", 0.8 * model.params().get("C_batt").unwrap())],
        ),
        ("PTC 6.5 kW instead of 4 kW", &[("P_ptc_hp", 6500.0)]),
    ];
    let _ = writeln!(
        o,
        "| paper Table 8 | 111.1 / 11.2 / 405.8 | 127.1 / 9.0 / 373.8 | +16.0, −2.2, −32.0 |"
    );
    for (label, sets) in variants {
        let mut k = Vec::new();
        for heat in [[0.0; 8], [10.0; 8]] {
            let mut p = params(model, -7.0, "full_system", heat);
            for (n, v) in sets {
                p.set(n, *v).unwrap_or_else(|e| panic!("{n}: {e}"));
            }
            k.push(run(model, &p));
        }
        let (a, b) = (&k[0], &k[1]);
        let _ = writeln!(
            o,
            "| {label} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:+.1}, {:+.1}, {:+.1} |",
            a.range,
            a.cabin,
            a.energy,
            b.range,
            b.cabin,
            b.energy,
            b.range - a.range,
            b.cabin - a.cabin,
            b.energy - a.energy
        );
    }
}

fn main() {
    let write = std::env::args().any(|a| a == "--write");
    let mut o = String::new();
    let t = Instant::now();
    let mut s = Session::new();
    let model = s.compile_file(MODEL).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "Compiled in {:.2} s ({} outputs).",
        t.elapsed().as_secs_f64(),
        model.compiled().output_names().len()
    );
    let _ = writeln!(o, "| case | T_amb °C | Wh/km | range km | mean cabin °C | final battery °C | final SOC | HVAC kWh | compressor kWh | heat to battery kWh | heat to cabin kWh | paper (Wh/km; km; °C) |");
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut stats: Vec<(String, Kpis)> = Vec::new();
    let k = run(&model, &params(&model, 23.0, "no_hvac", [0.0; 8]));
    row(&mut o, "no_hvac", 23.0, &k, "243 (band 216–269)");
    stats.push(("no_hvac 23 °C".into(), k));
    let paper6 = [
        (-15.0, "119 km"),
        (-5.0, "126 km"),
        (5.0, "133 km"),
        (15.0, "170 km"),
        (23.0, "201 km"),
    ];
    let mut ranges = Vec::new();
    for (amb, paper) in paper6 {
        let k = run(&model, &params(&model, amb, "ptc_only", [0.0; 8]));
        row(&mut o, "ptc_only", amb, &k, paper);
        ranges.push(k.range);
        stats.push((format!("ptc_only {amb:.0} °C"), k));
    }
    for (name, heat, paper) in [
        ("none", [0.0; 8], "405.8; 111.1; 11.2"),
        ("full", [10.0; 8], "373.8; 127.1; 9.0"),
    ] {
        for amb in [-15.0, -7.0, 0.0] {
            let k = run(&model, &params(&model, amb, "full_system", heat));
            row(&mut o, name, amb, &k, if amb == -7.0 { paper } else { "—" });
            stats.push((format!("{name} {amb:.0} °C"), k));
        }
    }
    let _ = writeln!(
        o,
        "\nPTC-only range loss 23 → −15 °C: {:.1} % (paper 41 %, band 40–70 %); 15 → −15 °C: {:.1} % (paper 30 %).",
        100.0 * (1.0 - ranges[0] / ranges[4]),
        100.0 * (1.0 - ranges[0] / ranges[3])
    );
    let _ = writeln!(o, "\n| run | steps | events | LU factorisations | wall s | battery energy balance error | HTC heat balance error | heater core balance error |");
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|");
    for (n, k) in &stats {
        let _ = writeln!(
            o,
            "| {n} | {} | {} | {} | {:.3} | {:.2e} | {:.2e} | {:.2e} |",
            k.steps, k.events, k.lu, k.wall, k.balance, k.htc_balance, k.core_balance
        );
    }
    // Energy audit: the PCM within its 4 kWh, the exhaust recovery within the second-law
    // bound of an ideal exchanger (share <= 1; the model's effectiveness is 0.3).
    let _ = writeln!(o, "\n| run | PCM delivered kWh (≤ 4) | exhaust recovered kWh | recovered / ideal exchanger | ambient HX kWh | motor HX kWh |");
    let _ = writeln!(o, "|---|---|---|---|---|---|");
    for (n, k) in &stats {
        let _ = writeln!(
            o,
            "| {n} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            k.pcm_kwh, k.rec_kwh, k.rec_share, k.amb_kwh, k.motor_kwh
        );
    }
    // Sec. 4.1 / Fig. 11: 0.1 C from full until SOC = 0, battery soaked at ambient.
    let _ = writeln!(o, "\n| 0.1 C discharge at °C | capacity Ah | capacity / 120 Ah | final battery °C | C_eff (Table 3) at that temperature |");
    let _ = writeln!(o, "|---|---|---|---|---|");
    for amb in [-15.0, -5.0, 5.0, 15.0] {
        let mut p = params(&model, amb, "no_hvac", [0.0; 8]);
        p.set("SOC_start", 1.0).unwrap();
        p.set("I_dis", 0.1 * p.get("I_dis_1C").unwrap()).unwrap();
        let out = model.simulate(&p, &spec(40000.0)).unwrap();
        let ah = out.final_value("charge").unwrap() / 3600.0;
        // Eq. 7 divides all the charge by C_eff at the present temperature, so the test ends
        // when the charge reaches C_eff(T_end) times the nominal capacity.
        let t_end = out.final_value("batt.T").unwrap() - 273.15;
        let _ = writeln!(
            o,
            "| {amb:.0} | {ah:.1} | {:.3} | {t_end:.1} | {:.3} |",
            ah / 120.0,
            out.final_value("batt.C_eff").unwrap()
        );
    }
    // A 300 s stage restarted from a saved state (the DP's unit of work).
    let p = params(
        &model,
        -7.0,
        "full_system",
        [0.0, 0.0, 0.0, 0.0, 10.0, 10.0, 10.0, 10.0],
    );
    let spec = spec(1200.0);
    let first = model.simulate(&p, &spec).unwrap();
    let mut sim = model.simulator(&p, &spec).unwrap();
    let n = 20;
    let t = Instant::now();
    for _ in 0..n {
        sim.run(&first.final_state, 1500.0, &OutputSpec::final_only()).unwrap();
    }
    let _ = writeln!(
        o,
        "\n300 s stage (1200–1500 s, 10 kW battery heating) restarted from a saved state: {:.2} ms per run (mean of {n}).",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    sensitivity(&mut o, &model);
    if write {
        let doc = std::fs::read_to_string(REPORT).unwrap_or_else(|e| panic!("{REPORT}: {e}"));
        let (Some(b), Some(e)) = (doc.find(BEGIN), doc.find(END)) else {
            panic!("{REPORT} has no `{BEGIN}` … `{END}` section to replace");
        };
        let updated = format!("{}{BEGIN}\n\n{o}\n{}", &doc[..b], &doc[e..]);
        kirchhoff::atomic_write(std::path::Path::new(REPORT), updated.as_bytes())
            .unwrap_or_else(|e| panic!("{REPORT}: {e}"));
        eprintln!("wrote the generated section of {REPORT}");
    } else {
        print!("{o}");
    }
}
