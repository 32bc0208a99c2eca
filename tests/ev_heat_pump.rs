//! Validation of the heat-pump EV system (`systems/ev_heat_pump/model.toml`)
//! against the paper's Section 4 (Jeffs et al.): the no-HVAC consumption
//! band at 23 degC, the PTC-only range sweep of Table 6 (direction and the
//! 40-70 % loss band), no versus full battery heating at -7 degC (Table 8
//! directions) and the battery energy balance. The KPI values are also
//! snapshotted (rounded to 0.1) so that model changes show up in review.

use kirchhoff::{Method, Model, Session, SimSpec};
use std::sync::OnceLock;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/ev_heat_pump/model.toml");
const STAGES: [f64; 8] = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];

#[derive(Clone, Copy, Debug)]
struct Case {
    name: &'static str,
    ambient_c: f64,
    /// `no_hvac`, `ptc_only` or the full system (`none`, `full`).
    variant: &'static str,
    heat_kw: f64,
}

#[derive(Clone, Debug)]
struct Kpis {
    case: Case,
    energy_wh_km: f64,
    range_km: f64,
    mean_cabin_c: f64,
    final_battery_c: f64,
    final_soc: f64,
    hvac_kwh: f64,
    /// (E_ocv - (drive + aux + HVAC + Joule heat of the cell resistors)) / E_ocv.
    balance: f64,
    /// (heat into the HTC coolant - heat out - heat stored in its volumes) / heat in.
    htc_balance: f64,
    /// (heat into the heater core - heat to the cabin air - heat stored in the core) / heat in.
    core_balance: f64,
    /// Heat delivered by the PCM store, kWh.
    pcm_kwh: f64,
    /// Recovered exhaust heat and the bound of an ideal exchanger between the same streams, J.
    rec_j: f64,
    rec_max_j: f64,
}

const CASES: [Case; 8] = [
    Case {
        name: "no_hvac",
        ambient_c: 23.0,
        variant: "no_hvac",
        heat_kw: 0.0,
    },
    Case {
        name: "ptc_only",
        ambient_c: -15.0,
        variant: "ptc_only",
        heat_kw: 0.0,
    },
    Case {
        name: "ptc_only",
        ambient_c: -5.0,
        variant: "ptc_only",
        heat_kw: 0.0,
    },
    Case {
        name: "ptc_only",
        ambient_c: 5.0,
        variant: "ptc_only",
        heat_kw: 0.0,
    },
    Case {
        name: "ptc_only",
        ambient_c: 15.0,
        variant: "ptc_only",
        heat_kw: 0.0,
    },
    Case {
        name: "ptc_only",
        ambient_c: 23.0,
        variant: "ptc_only",
        heat_kw: 0.0,
    },
    Case {
        name: "none",
        ambient_c: -7.0,
        variant: "full_system",
        heat_kw: 0.0,
    },
    Case {
        name: "full",
        ambient_c: -7.0,
        variant: "full_system",
        heat_kw: 10.0,
    },
];

fn simulate(model: &Model, c: Case) -> Kpis {
    let mut p = model.params();
    p.set("T_amb", c.ambient_c + 273.15).unwrap();
    match c.variant {
        "no_hvac" => p.set("hvac_mode", 0.0).unwrap(),
        "ptc_only" => p.set("hvac_mode", 1.0).unwrap(),
        _ => {}
    }
    p.set_table("batt_heat", &STAGES, &[c.heat_kw * 1000.0; 8]).unwrap();
    let spec = SimSpec {
        t_end: 1800.0,
        interval: Some(1800.0),
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        ..SimSpec::default()
    };
    let out = model
        .simulate(&p, &spec)
        .unwrap_or_else(|e| panic!("{c:?} does not simulate: {e}"));
    let f = |n: &str| out.final_value(n).unwrap_or_else(|e| panic!("{n}: {e}"));
    let e_ocv = f("E_ocv");
    let htc_in = f("E_cond") + f("E_ptc") + f("E_pcm");
    let t_amb = p.get("T_amb").unwrap();
    let stored = p.get("C_sup").unwrap() * (f("sup.T") - t_amb) + p.get("C_ret").unwrap() * (f("ret.T") - t_amb);
    let htc_out = f("E_core") + f("Q_batt_in") + stored;
    Kpis {
        case: c,
        energy_wh_km: f("energy_Wh_per_km"),
        range_km: f("range_km"),
        mean_cabin_c: f("mean_cabin_C"),
        final_battery_c: f("batt.T") - 273.15,
        final_soc: f("batt.SOC"),
        hvac_kwh: f("E_hvac") / 3.6e6,
        balance: (e_ocv - (f("E_drive") + f("E_aux") + f("E_hvac") + f("E_joule"))) / e_ocv,
        htc_balance: if htc_in > 0.0 { (htc_in - htc_out) / htc_in } else { 0.0 },
        core_balance: {
            let core_in = f("E_core");
            let core_out = f("Q_cab_in") + p.get("C_core").unwrap() * (f("core.T") - t_amb);
            if core_in.abs() > 0.0 {
                (core_in - core_out) / core_in
            } else {
                0.0
            }
        },
        pcm_kwh: f("E_pcm") / 3.6e6,
        rec_j: f("E_rec"),
        rec_max_j: f("E_rec_max"),
    }
}

/// All cases, simulated once (on two threads) and shared by the tests.
fn results() -> &'static [Kpis] {
    static R: OnceLock<Vec<Kpis>> = OnceLock::new();
    R.get_or_init(|| {
        let model = Session::new()
            .compile_file(MODEL)
            .unwrap_or_else(|e| panic!("model does not compile:\n{e}"));
        let (a, b) = CASES.split_at(4);
        std::thread::scope(|s| {
            let m2 = model.clone();
            let h = s.spawn(move || b.iter().map(|&c| simulate(&m2, c)).collect::<Vec<_>>());
            let mut r: Vec<Kpis> = a.iter().map(|&c| simulate(&model, c)).collect();
            r.extend(h.join().unwrap());
            r
        })
    })
}

fn find(name: &str, ambient_c: f64) -> &'static Kpis {
    results()
        .iter()
        .find(|k| k.case.name == name && k.case.ambient_c == ambient_c)
        .unwrap()
}

#[test]
fn no_hvac_at_23c_is_inside_the_band_of_real_suvs() {
    // Paper Table 5: 216-269 Wh/km for real electric SUVs (the paper's model: 243).
    let k = find("no_hvac", 23.0);
    assert!((216.0..=269.0).contains(&k.energy_wh_km), "{k:?}");
    assert!(k.hvac_kwh.abs() < 1e-9, "no HVAC energy expected: {k:?}");
}

#[test]
fn ptc_only_range_grows_with_ambient_and_loses_40_to_70_percent() {
    let temps = [-15.0, -5.0, 5.0, 15.0, 23.0];
    let r: Vec<f64> = temps.iter().map(|&t| find("ptc_only", t).range_km).collect();
    for w in r.windows(2) {
        assert!(w[1] > w[0], "range must grow with ambient temperature: {r:?}");
    }
    // Paper Sec. 4.2: 41 % from 23 to -15 degC, literature band 40-70 %.
    let loss = 1.0 - r[0] / r[4];
    assert!((0.40..=0.70).contains(&loss), "loss {loss} from {r:?}");
}

#[test]
fn full_battery_heating_at_minus_7c_takes_heat_from_the_cabin_and_saves_energy() {
    // Paper Table 8: none 405.8 Wh/km, 111.1 km, 11.2 degC; full 373.8 Wh/km, 127.1 km,
    // 9.0 degC (full - none: -32 Wh/km, +16 km, -2.2 K). The bands are the acceptance of the
    // model-fidelity issue: the trade-off must come out of the physics, in the paper's sizes.
    let (none, full) = (find("none", -7.0), find("full", -7.0));
    let d_cab = full.mean_cabin_c - none.mean_cabin_c;
    let d_energy = full.energy_wh_km - none.energy_wh_km;
    let d_range = full.range_km - none.range_km;
    assert!(
        (-4.0..=-1.0).contains(&d_cab),
        "cabin {d_cab:+.2} K\n{none:?}\n{full:?}"
    );
    assert!(d_energy <= -15.0, "energy {d_energy:+.1} Wh/km\n{none:?}\n{full:?}");
    assert!(
        (10.0..=20.0).contains(&d_range),
        "range {d_range:+.1} km\n{none:?}\n{full:?}"
    );
    assert!(
        (9.0..=13.0).contains(&none.mean_cabin_c),
        "no-heating cabin {:.1} degC",
        none.mean_cabin_c
    );
    assert!(full.final_battery_c >= 19.0, "{full:?}");
}

#[test]
fn energy_audit_pcm_within_4_kwh_and_recovery_within_its_exchanger() {
    for k in results() {
        // Table 2: 4 kWh usable; the fade-out below the melting point is inside that figure.
        assert!(k.pcm_kwh <= 4.0 + 1e-6, "PCM gave {} kWh in {:?}", k.pcm_kwh, k.case);
        // Exhaust recovery never exceeds what an ideal exchanger between the exhaust and the
        // chiller loop could pass (the second-law bound; the model's effectiveness is 0.3).
        assert!(
            k.rec_j <= 0.3 * k.rec_max_j * (1.0 + 1e-6) + 1e-3,
            "recovered {} J of at most {} J in {:?}",
            k.rec_j,
            0.3 * k.rec_max_j,
            k.case
        );
        assert!(
            k.core_balance.abs() < 0.005,
            "heater core balance error {} in {:?}",
            k.core_balance,
            k.case
        );
    }
}

#[test]
fn battery_energy_equals_traction_hvac_aux_and_losses() {
    // The Joule heat is integrated from the resistor currents, independently
    // of the terminal power, so this checks the circuit and the integration;
    // the energy left in the RC capacitors is far below the tolerance.
    for k in results() {
        assert!(
            k.balance.abs() < 0.005,
            "energy balance error {} in {:?}",
            k.balance,
            k.case
        );
    }
}

#[test]
fn htc_heat_in_equals_heat_delivered_plus_stored() {
    for k in results() {
        assert!(
            k.htc_balance.abs() < 0.005,
            "HTC balance error {} in {:?}",
            k.htc_balance,
            k.case
        );
    }
}

#[test]
fn a_battery_above_its_target_receives_no_heat() {
    // The thermal switch starts open when the pack starts above 20 degC.
    let model = Session::new().compile_file(MODEL).unwrap();
    let mut p = model.params();
    p.set("T_amb", 296.15).unwrap();
    p.set_table("batt_heat", &STAGES, &[10e3; 8]).unwrap();
    let spec = SimSpec {
        t_end: 600.0,
        interval: Some(600.0),
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        ..SimSpec::default()
    };
    let out = model.simulate(&p, &spec).unwrap();
    assert!(out.final_value("Q_batt_in").unwrap().abs() < 1e-6);
    assert_eq!(out.final_value("bb.closed").unwrap(), 0.0);
}

#[test]
fn capacity_at_0_1c_follows_c_eff_of_table_3() {
    // Paper Sec. 4.1 / Fig. 11: 0.1 C discharges at -15, -5, 5 and 15 degC.
    // The capacity seen by the SOC (charge per SOC drop) must be the nominal
    // 120 Ah scaled by C_eff at the pack's present (final) temperature: eq. 7
    // divides all the charge drawn by C_eff(T), so the SOC is a function of the
    // charge and the temperature, not of the path (a rate integral of
    // I / C_eff would give C_eff at some mean temperature of the run).
    let model = Session::new().compile_file(MODEL).unwrap();
    for t_c in [-15.0, -5.0, 5.0, 15.0] {
        let mut p = model.params();
        p.set("T_amb", t_c + 273.15).unwrap();
        p.set("hvac_mode", 0.0).unwrap();
        p.set("I_dis", 0.1 * p.get("I_dis_1C").unwrap()).unwrap();
        let spec = SimSpec {
            t_end: 3600.0,
            interval: Some(3600.0),
            rtol: 1e-4,
            atol_scale: 1e-5,
            method: Method::Esdirk34,
            ..SimSpec::default()
        };
        let out = model.simulate(&p, &spec).unwrap();
        let ah = out.final_value("charge").unwrap() / 3600.0;
        let dsoc = p.get("SOC_start").unwrap() - out.final_value("batt.SOC").unwrap();
        let t_end = out.final_value("batt.T").unwrap() - 273.15;
        assert!((ah - 12.0).abs() < 1e-3, "0.1 C for 1 h draws 12 Ah, got {ah}");
        let expected = 120.0 * table3_c_eff(t_end);
        let capacity = ah / dsoc;
        if t_c < -10.0 {
            // At -15 degC the Joule heat warms the pack by several kelvin, which is
            // where the path-independent form of eq. 7 shows.
            assert!(t_end - t_c > 1.0, "{t_c} degC: the pack warms by {}", t_end - t_c);
        }
        assert!(
            (capacity / expected - 1.0).abs() < 1e-6,
            "{t_c} degC: {capacity} Ah vs {expected} Ah"
        );
    }
}

#[test]
fn kpi_snapshot() {
    let mut s =
        String::from("case,ambient_C,energy_Wh_per_km,range_km,mean_cabin_C,final_battery_C,final_soc_pct,hvac_MJ\n");
    for k in results() {
        s.push_str(&format!(
            "{},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1}\n",
            k.case.name,
            k.case.ambient_c,
            k.energy_wh_km,
            k.range_km,
            k.mean_cabin_c,
            k.final_battery_c,
            100.0 * k.final_soc,
            3.6 * k.hvac_kwh
        ));
    }
    insta::assert_snapshot!(s);
}

/// DP re-initialisation puts the grid temperatures into a profile state taken
/// from another run. A battery placed above the thermal switch's 20 degC while
/// the profile's switch is closed must still get no heat: the back end's
/// `reinit` makes the latches follow the new state.
#[test]
fn a_reinitialised_battery_above_the_switch_threshold_gets_no_heat() {
    use kirchhoff::experiment::{Backend, ModelBackend, RunRequest};
    use kirchhoff::sim::{Method as M, SimOptions};
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systems/ev_heat_pump/experiments/paper_m7.toml"
    );
    let exp = Session::new().read_experiment(path).expect("experiment parses");
    let model = Session::new().compile_file(MODEL).unwrap();
    let opts = SimOptions {
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: M::Esdirk34,
        ..SimOptions::default()
    };
    let backend = ModelBackend::new(model.compiled(), &exp, opts).expect("names bind");
    let mut sim = backend.new_sim().unwrap();
    let request = |t0: f64, t_end: f64, start, snapshot_times: Vec<f64>, kw: f64| RunRequest {
        ambient_K: 266.15,
        t0,
        t_end,
        schedule: vec![(0.0, vec![kw * 1e3])],
        start,
        overrides: vec![],
        series: None,
        snapshot_times,
    };
    // The no-heating profile at 600 s: a cold pack, the switch closed.
    let base = backend
        .run(&mut sim, &request(0.0, 600.0, None, vec![600.0], 0.0))
        .unwrap();
    let profile = base.final_state.clone();
    let closed = model
        .compiled()
        .d_names()
        .iter()
        .position(|n| n == "bb.closed")
        .expect("switch state");
    assert_eq!(profile.d[closed], 1.0);
    for (t_batt, heated) in [(273.15 + 22.0, false), (273.15 + 10.0, true)] {
        let x = backend.reinit(&profile, &["batt.T".into()], &[t_batt]).unwrap();
        let r = backend
            .run(&mut sim, &request(600.0, 900.0, Some(x), vec![], 10.0))
            .unwrap();
        // The heat delivered to the pack over the stage, as the study's KPI measures it.
        let i = exp.measured.iter().position(|v| v == "Q_batt_in").expect("measured");
        let q = r.measured.end[i] - r.measured.start[i];
        if heated {
            assert!(q > 1e5, "a cold pack is heated: {q} J");
        } else {
            assert!(q.abs() < 1.0, "a pack above 20 degC gets no heat: {q} J");
        }
    }
}

/// Paper Table 3: capacity factor at 0.1 C by battery temperature (degC), linear between
/// its points and held outside them; an independent copy of the model's `Ceff` table.
fn table3_c_eff(t_c: f64) -> f64 {
    const T: [(f64, f64); 4] = [(-20.0, 0.780), (-10.0, 0.842), (0.0, 0.918), (25.0, 1.000)];
    if t_c <= T[0].0 {
        return T[0].1;
    }
    for w in T.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if t_c <= x1 {
            return y0 + (t_c - x0) / (x1 - x0) * (y1 - y0);
        }
    }
    T[T.len() - 1].1
}

/// A root that the solver locates where the consistent state is still on the
/// relation's old side switches its relation at the end of its step, and the
/// step's later outputs are still written. Here the cell voltage collapses
/// through its minimum (the run starts mid-cycle from rest, so the driver
/// demands far more than the pack gives) at tolerances of 1e-8: this failed
/// with `sim::E009` (an output interpolated outside the step), and where no
/// output fell in that step the relation was never switched.
#[test]
fn an_unconfirmed_root_switches_its_relation_at_the_step_end() {
    let model = Session::new().compile_file(MODEL).unwrap_or_else(|e| panic!("{e}"));
    let p = model.params();
    let spec = SimSpec {
        t0: 1400.0,
        t_end: 1400.09,
        interval: Some(0.002),
        rtol: 1e-8,
        atol_scale: 1e-8,
        method: Method::Esdirk34,
        vars: Some(vec!["batt.v_cell".into(), "batt.low_voltage".into()]),
        ..SimSpec::default()
    };
    let out = model.simulate(&p, &spec).unwrap_or_else(|e| panic!("{e}"));
    let (t, v, low) = (
        out.time(),
        out.series("batt.v_cell").unwrap(),
        out.series("batt.low_voltage").unwrap(),
    );
    let v_min = p.get("batt.V_cell_min").expect("a parameter");
    assert_eq!(t.len(), 46, "{t:?}");
    assert!(v[0] > v_min && *v.last().unwrap() < v_min, "{v:?}");
    // Switched once, within one step (about 4 ms) of the crossing, and never
    // on above the minimum.
    let cross = v.iter().position(|&x| x < v_min).unwrap();
    let on = low.iter().position(|&x| x == 1.0).expect("the relation switched");
    assert!(
        on >= cross && t[on] - t[cross] < 0.005,
        "crossing at {}, switched at {}",
        t[cross],
        t[on]
    );
    assert!(low[on..].iter().all(|&x| x == 1.0), "{low:?}");
    let events = out.event_times();
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(events[0] > t[cross - 1] && events[0] <= t[on], "{events:?}");
}
