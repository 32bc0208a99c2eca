//! The standard component libraries (`components/*.toml`) checked against
//! analytic or independently computed results. Each test compiles a small
//! system from `tests/components/` through the facade, simulates it and
//! compares flat variables with closed forms written out here.

use kirchhoff::{Session, SimSpec};
use std::f64::consts::PI;

/// Time and the requested series of one simulation.
struct Run {
    t: Vec<f64>,
    series: Vec<Vec<f64>>,
}

impl Run {
    fn last(&self, i: usize) -> f64 {
        *self.series[i].last().expect("a simulation returns at least one point")
    }

    /// Linear interpolation of series `i` at time `t`.
    fn at(&self, i: usize, t: f64) -> f64 {
        interp(&self.t, &self.series[i], t)
    }

    /// The first time series `i` crosses `level` in the given direction,
    /// interpolated between output points.
    fn crossing(&self, i: usize, level: f64, rising: bool) -> Option<f64> {
        let y = &self.series[i];
        (1..y.len()).find_map(|k| {
            let (a, b) = (y[k - 1] - level, y[k] - level);
            let crossed = if rising {
                a < 0.0 && b >= 0.0
            } else {
                a > 0.0 && b <= 0.0
            };
            crossed.then(|| self.t[k - 1] + (self.t[k] - self.t[k - 1]) * a / (a - b))
        })
    }
}

fn interp(x: &[f64], y: &[f64], t: f64) -> f64 {
    if t <= x[0] {
        return y[0];
    }
    for k in 1..x.len() {
        if t <= x[k] {
            let w = if x[k] > x[k - 1] {
                (t - x[k - 1]) / (x[k] - x[k - 1])
            } else {
                1.0
            };
            return y[k - 1] + w * (y[k] - y[k - 1]);
        }
    }
    *y.last().unwrap()
}

fn run(path: &str, sets: &[(&str, f64)], t_end: f64, interval: f64, names: &[&str]) -> Run {
    run_with(path, sets, t_end, interval, 1e-6, names)
}

fn run_with(path: &str, sets: &[(&str, f64)], t_end: f64, interval: f64, rtol: f64, names: &[&str]) -> Run {
    let mut s = Session::new();
    let model = s
        .compile_file(path)
        .unwrap_or_else(|e| panic!("{path} does not compile:\n{e}"));
    let mut p = model.params();
    for (name, value) in sets {
        p.set(name, *value)
            .unwrap_or_else(|e| panic!("{path}: cannot set {name}: {e}"));
    }
    let spec = SimSpec {
        t0: 0.0,
        t_end,
        interval: Some(interval),
        rtol,
        ..SimSpec::default()
    };
    let r = model
        .simulate(&p, &spec)
        .unwrap_or_else(|e| panic!("{path} does not simulate:\n{e}"));
    let series = names
        .iter()
        .map(|n| {
            r.series(n)
                .unwrap_or_else(|e| panic!("{path}: no series {n}: {e}"))
                .to_vec()
        })
        .collect();
    Run {
        t: r.time().to_vec(),
        series,
    }
}

fn assert_close(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} (tolerance {tol})"
    );
}

fn assert_rel(what: &str, got: f64, want: f64, rel: f64) {
    assert!(
        (got - want).abs() <= rel * want.abs(),
        "{what}: got {got}, want {want} (relative tolerance {rel})"
    );
}

// ------------------------------------------------------------------ thermal

#[test]
fn rc_cooling_is_exponential() {
    let (t0, ta) = (373.15, 293.15);
    for (c, g) in [(1000.0, 10.0), (500.0, 10.0)] {
        let r = run(
            "tests/components/rc_cooling.toml",
            &[("cap.C", c)],
            300.0,
            1.0,
            &["cap.T"],
        );
        let mut worst: f64 = 0.0;
        for (k, &t) in r.t.iter().enumerate() {
            let exact = ta + (t0 - ta) * (-g * t / c).exp();
            worst = worst.max((r.series[0][k] - exact).abs());
        }
        assert!(
            worst < 2e-3,
            "C = {c}: largest deviation from the exponential {worst} K"
        );
        assert_close("T(300 s)", r.last(0), ta + (t0 - ta) * (-g * 300.0 / c).exp(), 1e-3);
    }
}

#[test]
fn conductor_and_resistor_in_series_reach_the_steady_state() {
    let (th, tc, g1, r2) = (373.15, 273.15, 20.0, 0.1);
    let q = (th - tc) / (1.0 / g1 + r2);
    let r = run(
        "tests/components/conductor_steady.toml",
        &[],
        200.0,
        1.0,
        &["node.T", "sensor.Q_flow.u", "g1.Q_flow", "r2.Q_flow"],
    );
    assert_close("node temperature", r.last(0), th - q / g1, 1e-4);
    assert_close("sensed heat flow", r.last(1), q, 1e-3);
    assert_close("conductor heat flow", r.last(2), q, 1e-3);
    assert_close("resistor heat flow", r.last(3), q, 1e-3);
}

#[test]
fn pcm_plateau_lasts_latent_heat_over_heat_flow() {
    // 10 kg, cp 2200 J/(kg K), L 169 kJ/kg, T_melt 75 degC, band 1 K, 1 kW.
    let (m, cp, l, q) = (10.0, 2200.0, 169000.0, 1000.0);
    let cs = m * cp;
    let r = run("tests/components/pcm_plateau.toml", &[], 1900.0, 0.5, &["pcm.T"]);
    let t_enter = r.crossing(0, 349.15, false).expect("the store cools into the band");
    let t_leave = r.crossing(0, 348.15, false).expect("the store solidifies");
    assert_close("entering the band", t_enter, 4.0 * cs / q, 0.5);
    assert_close("plateau duration", t_leave - t_enter, (cs * 1.0 + m * l) / q, 1.0);
    assert_close(
        "after solidifying",
        r.last(0),
        348.15 - (1900.0 - t_leave) * q / cs,
        0.05,
    );
}

// ------------------------------------------------------------------ control

#[test]
fn pid_step_response_matches_the_closed_form() {
    let (k, ti, td, nd): (f64, f64, f64, f64) = (2.0, 4.0, 0.5, 5.0);
    let r = run("tests/components/pid_step.toml", &[], 5.0, 0.01, &["pid.y.u"]);
    for t in [0.05, 0.1, 0.3, 1.0, 2.0, 5.0] {
        let exact = k * (1.0 + t / ti) + k * nd * (-nd * t / td).exp();
        assert_close(&format!("y({t})"), r.at(0, t), exact, 2e-3 * exact.abs().max(1.0));
    }
}

#[test]
fn pi_back_calculation_limits_windup() {
    let names = ["pi.y.u", "pi.I"];
    let r = run("tests/components/pi_antiwindup.toml", &[], 4.0, 0.01, &names);
    // Unsaturated until t = 1 s: I = t, y = 1 + t.
    assert_close("y(0.5)", r.at(0, 0.5), 1.5, 1e-3);
    // Saturated afterwards: y = yMax and I = 2 - exp(-(t - 1)).
    assert_close("y(3)", r.at(0, 3.0), 2.0, 1e-6);
    for t in [1.5, 2.0, 4.0] {
        assert_close(&format!("I({t})"), r.at(1, t), 2.0 - (-(t - 1.0)).exp(), 2e-3);
    }
    // Without anti-windup (a huge tracking time) the integral keeps growing.
    let wound = run(
        "tests/components/pi_antiwindup.toml",
        &[("pi.Tt", 1e9)],
        4.0,
        0.01,
        &names,
    );
    assert_close("wound-up I(4)", wound.last(1), 4.0, 1e-3);
    assert_close("wound-up y(4)", wound.last(0), 2.0, 1e-6);
}

#[test]
fn hysteresis_switches_at_both_thresholds() {
    let r = run("tests/components/hysteresis.toml", &[], 8.0, 0.001, &["hyst.y.u"]);
    let on = r.crossing(0, 0.5, true).expect("switches on");
    let off = r.crossing(0, 0.5, false).expect("switches off");
    assert_close("on at sin = 0.5", on, PI / 6.0, 5e-3);
    assert_close("off at sin = -0.5", off, 7.0 * PI / 6.0, 5e-3);
    // Between the thresholds the state holds: still on at sin = 0 falling (t = pi).
    assert_close("holds on at t = pi", r.at(0, PI), 1.0, 1e-12);
    let again = (0..r.t.len())
        .filter(|&k| r.t[k] > off)
        .find(|&k| r.series[0][k] > 0.5)
        .map(|k| r.t[k])
        .expect("switches on again");
    assert_close("on again", again, 2.0 * PI + PI / 6.0, 5e-3);
}

// ------------------------------------------------------------------ fluid

/// Mass flow of a path dp = k m sqrt(m^2 + m_lin^2) for a given dp (bisection).
fn path_flow(k: f64, m_lin: f64, dp: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 10.0);
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        if k * m * (m * m + m_lin * m_lin).sqrt() < dp {
            lo = m;
        } else {
            hi = m;
        }
    }
    0.5 * (lo + hi)
}

/// Splits `total` between two paths with coefficients k1, k2 (equal dp).
fn split(k1: f64, k2: f64, m_lin: f64, total: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1e9);
    for _ in 0..300 {
        let dp = 0.5 * (lo + hi);
        if path_flow(k1, m_lin, dp) + path_flow(k2, m_lin, dp) < total {
            lo = dp;
        } else {
            hi = dp;
        }
    }
    path_flow(k1, m_lin, 0.5 * (lo + hi))
}

#[test]
fn bypass_loop_splits_flow_by_path_resistance() {
    let (leak, m_lin, m_nom) = (1e-3, 0.01, 0.2);
    let (dp_valve, dp_pipe, dp_line) = (5000.0, 20000.0, 8000.0);
    for (opening, total) in [(0.5, 0.3), (0.9, 0.25)] {
        let yb: f64 = leak + (1.0 - leak) * opening;
        let yc: f64 = leak + (1.0 - leak) * (1.0 - opening);
        let k_main = dp_valve / (m_nom * yb).powi(2) + dp_pipe / (m_nom * m_nom);
        let k_bypass = dp_valve / (m_nom * yc).powi(2) + dp_line / (m_nom * m_nom);
        let m_main = split(k_main, k_bypass, m_lin, total);
        let r = run(
            "tests/components/flow_split.toml",
            &[("opening", opening), ("m_pump", total)],
            10.0,
            1.0,
            &["pipe.a.m_flow", "bypassLine.a.m_flow", "pump.a.m_flow"],
        );
        assert_rel("main-path flow", r.last(0), m_main, 1e-5);
        assert_rel("bypass flow", r.last(1), total - m_main, 1e-5);
        assert_rel("pump flow", r.last(2), total, 1e-9);
    }
}

#[test]
fn heated_loop_stores_exactly_the_heat_supplied() {
    // Energy of the two volumes (pipe 2 L, tank 5 L) rises by Q t; the closed
    // loop exchanges nothing with its pressure reference.
    let (rho, cp, q, t_end) = (1065.0, 3312.0, 2000.0, 100.0);
    let r = run(
        "tests/components/flow_split.toml",
        &[],
        t_end,
        1.0,
        &["pipe.T", "tank.T"],
    );
    let energy = |k: usize| rho * cp * (2.0e-3 * r.series[0][k] + 5.0e-3 * r.series[1][k]);
    let gained = energy(r.t.len() - 1) - energy(0);
    assert_rel("stored heat", gained, q * t_end, 1e-3);
}

fn counterflow_eff(ntu: f64, cr: f64) -> f64 {
    if (1.0 - cr).abs() < 1e-9 {
        ntu / (1.0 + ntu)
    } else {
        let e = (-ntu * (1.0 - cr)).exp();
        (1.0 - e) / (1.0 - cr * e)
    }
}

fn crossflow_unmixed_eff(ntu: f64, cr: f64) -> f64 {
    1.0 - ((ntu.powf(0.22) / cr) * ((-cr * ntu.powf(0.78)).exp() - 1.0)).exp()
}

#[test]
fn heat_exchangers_match_epsilon_ntu_closed_forms() {
    let cp: f64 = 3312.0;
    let r = run(
        "tests/components/hx_closed_form.toml",
        &[],
        5.0,
        1.0,
        &[
            "hx.Q_flow",
            "hx.b1.h",
            "hx.b2.h",
            "wallhx.Q_flow",
            "airhx.Q_flow",
            "airhx.T_air_out.u",
        ],
    );
    // Counterflow: 0.2 kg/s at 80 degC against 0.3 kg/s at 20 degC, UA 500 W/K.
    let (c1, c2) = (0.2 * cp, 0.3 * cp);
    let (cmin, cmax) = (c1.min(c2), c1.max(c2));
    let q = counterflow_eff(500.0 / cmin, cmin / cmax) * cmin * (353.15 - 293.15);
    assert_rel("counterflow heat", r.last(0), q, 1e-4);
    assert_rel("hot outlet", r.last(1) / cp, 353.15 - q / c1, 1e-6);
    assert_rel("cold outlet", r.last(2) / cp, 293.15 + q / c2, 1e-6);
    // Wall: 0.1 kg/s at 10 degC past a 40 degC wall, UA 300 W/K.
    let c = 0.1 * cp;
    assert_rel("wall heat", r.last(3), (1.0 - (-300.0 / c).exp()) * c * 30.0, 1e-4);
    // Air: 0.15 kg/s coolant at 70 degC, 0.25 kg/s air at -5 degC, UA 400 W/K.
    let (cc, ca) = (0.15 * cp, 0.25 * 1006.0);
    let (cmin, cmax) = (cc.min(ca), cc.max(ca));
    let qa = crossflow_unmixed_eff(400.0 / cmin, cmin / cmax) * cmin * 75.0;
    assert_rel("air heat", r.last(4), qa, 1e-4);
    assert_rel("air outlet", r.last(5), 268.15 + qa / ca, 1e-6);
}

// ------------------------------------------------------------------ battery

/// OCV of the PyBaMM ECM example set, linear between its points.
fn ocv(soc: f64) -> f64 {
    let x = [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0];
    let y = [3.200, 3.494, 3.625, 3.697, 3.854, 4.046, 4.187];
    interp(&x, &y, soc)
}

/// DCIR of the 40 Ah cell: 2.5 mOhm at 25 degC and 50 % SOC, quadratic in
/// SOC, Arrhenius with Ea = 20 kJ/mol.
fn dcir(soc: f64, t: f64) -> f64 {
    2.5e-3 * (1.0 + 0.8 * (soc - 0.5).powi(2)) * (20000.0 / 8.314462618 * (1.0 / t - 1.0 / 298.15)).exp()
}

#[test]
fn battery_constant_current_discharge() {
    let names = ["batt.SOC", "batt.V", "batt.Q_gen", "batt.I"];
    let (i_pack, n_s, n_p, q_cell) = (120.0, 108.0, 3.0, 40.0 * 3600.0);
    let i_cell = i_pack / n_p;
    let r = run("tests/components/battery_cc.toml", &[], 1800.0, 10.0, &names);
    let soc_end = 0.9 - i_cell * 1800.0 / q_cell;
    assert_close("SOC after 30 min at 1C", r.last(0), soc_end, 1e-6);
    assert_close("current", r.last(3), i_pack, 1e-6);
    // After 60 time constants the RC branch carries I R1.
    let (r0, r1) = (0.4 * dcir(soc_end, 298.15), 0.6 * dcir(soc_end, 298.15));
    let v = n_s * (ocv(soc_end) - i_cell * (r0 + r1));
    assert_close("terminal voltage", r.last(1), v, 0.2);
    assert_rel(
        "heat (paper eq. 1)",
        r.last(2),
        n_s * n_p * i_cell * i_cell * (r0 + r1),
        2e-3,
    );
    // At -10 degC the same charge is a larger share of the effective capacity.
    let cold = run(
        "tests/components/battery_cc.toml",
        &[("bath.T", 263.15), ("batt.T_start", 263.15)],
        1800.0,
        10.0,
        &names,
    );
    assert_close(
        "SOC at -10 degC",
        cold.last(0),
        0.9 - i_cell * 1800.0 / (q_cell * 0.842),
        1e-6,
    );
}

// ------------------------------------------------------------------ vehicle

#[test]
fn road_load_and_underbody_convection_at_constant_speed() {
    let v = 100.0 / 3.6;
    let r = run(
        "tests/components/vehicle_road.toml",
        &[],
        1.0,
        0.5,
        &["road.F", "plate.h"],
    );
    let rho = 101325.0 / (287.05 * 273.15);
    let f = 2500.0 * 9.80665 * 0.012 * (v / 0.1f64).tanh() + 0.5 * rho * 0.78 * v * v;
    assert_rel("road load", r.last(0), f, 5e-3);
    // Flat plate, L = 4 m, film temperature 10 degC: air properties from
    // MODELLING.md (k, Pr interpolated between 0 and 25 degC), Sutherland's
    // viscosity and the ideal-gas density.
    let tf = 283.15;
    let k: f64 = 0.02436 + (0.02625 - 0.02436) * 10.0 / 25.0;
    let pr: f64 = 0.7108 + (0.7073 - 0.7108) * 10.0 / 25.0;
    let mu = 1.716e-5 * (tf / 273.15f64).powf(1.5) * (273.15 + 110.4) / (tf + 110.4);
    let re = 101325.0 / (287.05 * tf) * v * 4.0 / mu;
    let h = (0.037 * re.powf(0.8) - 871.0) * pr.powf(1.0 / 3.0) * k / 4.0;
    assert_rel("flat-plate coefficient", r.last(1), h, 0.03);
}

#[test]
fn drive_cycle_speed_and_distance_follow_the_table() {
    let text = std::fs::read_to_string("data/wltc_class3b.csv").expect("the WLTC table ships with the project");
    let (mut tt, mut vt) = (Vec::new(), Vec::new());
    for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
        let mut cols = line.split(',');
        tt.push(cols.next().unwrap().trim().parse::<f64>().unwrap());
        vt.push(cols.next().unwrap().trim().parse::<f64>().unwrap() / 3.6);
    }
    let dist_table: f64 = (1..tt.len())
        .map(|k| 0.5 * (vt[k] + vt[k - 1]) * (tt[k] - tt[k - 1]))
        .sum();
    // The 1 Hz trace makes the battery current kink every second; a looser
    // tolerance keeps the step count down without affecting these checks.
    let r = run_with(
        "tests/components/battery_drive.toml",
        &[],
        1800.0,
        0.5,
        1e-5,
        &["cycle.v.u", "cycle.dist", "cycle.a.u", "batt.SOC", "batt.P_ocv"],
    );
    let worst =
        r.t.iter()
            .enumerate()
            .map(|(k, &t)| (r.series[0][k] - interp(&tt, &vt, t)).abs())
            .fold(0.0, f64::max);
    assert!(worst < 0.5, "speed deviates from the table by up to {worst} m/s");
    assert_rel("distance", r.last(1), dist_table, 2e-3);
    // a is der(v): its integral reproduces the speed.
    let dv: f64 = (1..r.t.len())
        .map(|k| 0.5 * (r.series[2][k] + r.series[2][k - 1]) * (r.t[k] - r.t[k - 1]))
        .sum();
    assert_close("integral of a", dv, r.last(0) - r.series[0][0], 0.1);
    // The pack discharges, with a plausible consumption for an electric SUV
    // without HVAC at -7 degC (paper Table 5 band 216-269 Wh/km at 23 degC).
    let e_ocv: f64 = (1..r.t.len())
        .map(|k| 0.5 * (r.series[4][k] + r.series[4][k - 1]) * (r.t[k] - r.t[k - 1]))
        .sum();
    let wh_per_km = e_ocv / 3600.0 / (r.last(1) / 1000.0);
    assert!((150.0..320.0).contains(&wh_per_km), "consumption {wh_per_km} Wh/km");
    assert!(r.last(3) < 0.9, "SOC falls");
}

// ------------------------------------------------------------------ heat pump and cabin

#[test]
fn refrigerant_cycle_cop_matches_the_reference_cycle() {
    let r = run(
        "tests/components/refrigerant_cop.toml",
        &[],
        10.0,
        1.0,
        &[
            "cycle.COP",
            "cycle.Q_cond",
            "cycle.Q_evap",
            "cycle.P",
            "cycle.f_lim",
            "cycle.m_ref",
        ],
    );
    // MODELLING.md: 2.80 at -10/60 degC with 5 K superheat, 5 K subcooling, eta_is 0.7.
    assert_rel("COP", r.last(0), 2.80, 0.02);
    assert_close("no pressure derating at 60 degC", r.last(4), 1.0, 1e-12);
    assert_rel("condenser heat", r.last(1), r.last(0) * 2500.0, 1e-9);
    assert_close("energy balance", r.last(1) - r.last(2), r.last(3), 1e-6);
    // MODELLING.md: "a 2.5 kW compressor moves about 0.038 kg/s" there.
    assert_rel("refrigerant flow", r.last(5), 0.038, 0.03);
}

#[test]
fn heat_pump_between_loops_conserves_energy() {
    let r = run(
        "tests/components/heatpump_loops.toml",
        &[],
        300.0,
        1.0,
        &[
            "hp.cycle.Q_cond",
            "hp.cycle.Q_evap",
            "hp.cycle.P",
            "hp.cycle.T_evap",
            "pipeC.T",
            "hp.cycle.T_cond",
            "pipeH.T",
        ],
    );
    assert_close("compressor power", r.last(2), 2000.0, 1e-6);
    assert_close("cycle balance", r.last(0) - r.last(1), 2000.0, 1e-6);
    assert!(r.last(3) < r.last(4), "evaporating below the chiller coolant");
    assert!(r.last(5) > r.last(6), "condensing above the hot coolant");
}

#[test]
fn cabin_reaches_its_heat_balance() {
    let (cp, cp_air, t_amb, t_c): (f64, f64, f64, f64) = (3312.0, 1006.0, 266.15, 333.15);
    let r = run(
        "tests/components/cabin_steady.toml",
        &[],
        20000.0,
        100.0,
        &["cabin.cabinAir.T", "cabin.vent.Q_rec", "cabin.hard.T"],
    );
    let (cc, ca) = (0.1 * cp, 0.05 * cp_air);
    let (cmin, cmax) = (cc.min(ca), cc.max(ca));
    let q_core = crossflow_unmixed_eff(250.0 / cmin, cmin / cmax) * cmin * (t_c - t_amb);
    // Panels at 50 km/h: 105 W/K (table point).
    let t_cab = t_amb + q_core / (ca + 105.0);
    assert_close("cabin air", r.last(0), t_cab, 0.02);
    assert_close("hard furnishings", r.last(2), t_cab, 0.02);
    assert_rel("recovered exhaust heat", r.last(1), 0.3 * ca * (t_cab - t_amb), 1e-3);
}

// ------------------------------------------------------------------ flattened text

fn snapshot(name: &str, path: &str) {
    let mut s = Session::new();
    let flat = s
        .flatten_text(path)
        .unwrap_or_else(|e| panic!("{path} does not flatten:\n{e}"));
    insta::with_settings!({ snapshot_path => "components/snapshots", prepend_module_to_snapshot => false }, {
        insta::assert_snapshot!(name, flat);
    });
}

#[test]
fn flat_text_of_a_coolant_loop_with_bypass() {
    snapshot("coolant_loop_with_bypass", "tests/components/flow_split.toml");
}

#[test]
fn flat_text_of_a_heat_pump_between_two_loops() {
    snapshot("heat_pump_between_loops", "tests/components/heatpump_loops.toml");
}

#[test]
fn flat_text_of_a_battery_on_a_drive_cycle() {
    snapshot("battery_on_drive_cycle", "tests/components/battery_drive.toml");
}
