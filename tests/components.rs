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
    run_sets(path, &[sets], t_end, interval, rtol, names)
        .pop()
        .expect("one parameter set gives one run")
}

/// Compiles `path` once and simulates it for each parameter set.
fn run_sets(path: &str, sets: &[&[(&str, f64)]], t_end: f64, interval: f64, rtol: f64, names: &[&str]) -> Vec<Run> {
    let mut s = Session::new();
    let model = s
        .compile_file(path)
        .unwrap_or_else(|e| panic!("{path} does not compile:\n{e}"));
    let spec = SimSpec {
        t0: 0.0,
        t_end,
        interval: Some(interval),
        rtol,
        ..SimSpec::default()
    };
    sets.iter()
        .map(|set| {
            let mut p = model.params();
            for (name, value) in set.iter() {
                p.set(name, *value)
                    .unwrap_or_else(|e| panic!("{path}: cannot set {name}: {e}"));
            }
            let r = model
                .simulate(&p, &spec)
                .unwrap_or_else(|e| panic!("{path} {set:?} does not simulate:\n{e}"));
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
        })
        .collect()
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

#[test]
fn prescribed_sources_convection_and_sensor() {
    let (c, t0) = (5000.0, 330.0);
    let cases: [(f64, f64, f64); 2] = [(500.0, 25.0, 280.0), (-200.0, 40.0, 300.0)];
    let sets: Vec<Vec<(&str, f64)>> = cases
        .iter()
        .map(|&(q, gc, tf)| vec![("Q", q), ("Gc", gc), ("T_f", tf)])
        .collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let runs = run_sets(
        "tests/components/thermal_sources.toml",
        &sets,
        400.0,
        1.0,
        1e-6,
        &["body.T", "sensor.T.u", "conv.Q_flow", "fluid.port.Q_flow"],
    );
    for (&(q, gc, tf), r) in cases.iter().zip(&runs) {
        let t_inf = tf + q / gc;
        for t in [50.0, 200.0, 400.0] {
            let exact = t_inf + (t0 - t_inf) * (-gc * t / c).exp();
            let what = |s: &str| format!("{s} at {t} s, Q = {q}, Gc = {gc}");
            assert_close(&what("capacitor"), r.at(0, t), exact, 2e-3);
            assert_close(&what("sensor"), r.at(1, t), r.at(0, t), 1e-9);
            assert_close(&what("convection"), r.at(2, t), gc * (exact - tf), 0.1);
            assert_close(&what("heat into the fluid"), r.at(3, t), r.at(2, t), 1e-9);
        }
    }
}

#[test]
fn speed_conductance_interpolates_its_table() {
    // FASTSim 3 calibration points (km/h -> W/K), held outside; scale 1.5.
    let vs = [10.0, 20.0, 50.0, 100.0, 130.0];
    let gs = [49.0, 75.0, 105.0, 122.0, 127.0];
    let speeds = [35.0, 5.0, 77.0, 150.0, -35.0];
    let sets: Vec<Vec<(&str, f64)>> = speeds.iter().map(|&v| vec![("v", v / 3.6)]).collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let runs = run_sets(
        "tests/components/thermal_sources.toml",
        &sets,
        1.0,
        1.0,
        1e-6,
        &["panels.G", "panels.Q_flow", "outside.port.Q_flow"],
    );
    for (&v, r) in speeds.iter().zip(&runs) {
        let g = 1.5 * interp(&vs, &gs, v.abs());
        assert_close(&format!("G at {v} km/h"), r.last(0), g, 1e-9);
        assert_close(&format!("Q at {v} km/h"), r.last(1), g * 30.0, 1e-7);
        assert_close(&format!("Q received at {v} km/h"), r.last(2), g * 30.0, 1e-7);
    }
}

#[test]
fn pcm_melts_on_heating_only_when_enabled() {
    // 10 kg, cp 2200 J/(kg K), L 169 kJ/kg, T_melt 75 degC, band 1 K, 1 kW from 70 degC.
    let (cs, ml, q) = (10.0 * 2200.0, 10.0 * 169000.0, 1000.0);
    let runs = run_sets(
        "tests/components/pcm_heating.toml",
        &[&[], &[("pcm.melt_on_heating", 0.0)]],
        2000.0,
        0.5,
        1e-6,
        &["pcm.T"],
    );
    let enter = 5.0 * cs / q;
    for (r, latent) in runs.iter().zip([true, false]) {
        let t_in = r.crossing(0, 348.15, true).expect("heats into the band");
        let t_out = r.crossing(0, 349.15, true).expect("heats out of the band");
        let band = if latent { (cs + ml) / q } else { cs / q };
        assert_close(&format!("entering the band (latent {latent})"), t_in, enter, 0.5);
        assert_close(&format!("time in the band (latent {latent})"), t_out - t_in, band, 1.0);
        assert_close(
            &format!("after the band (latent {latent})"),
            r.last(0),
            349.15 + (2000.0 - enter - band) * q / cs,
            0.05,
        );
    }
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
    // Starting above the band with y_start = 0, the state starts on (as in Modelica).
    let r = run(
        "tests/components/hysteresis.toml",
        &[("phase", PI / 2.0)],
        4.0,
        0.001,
        &["hyst.y.u"],
    );
    assert_eq!(r.series[0][0], 1.0, "starts on above uHigh");
    let off = r.crossing(0, 0.5, false).expect("switches off");
    assert_close("off at cos = -0.5", off, 2.0 * PI / 3.0, 5e-3);
}

/// The Ramp of signal_blocks.toml: -1 until 0.5 s, +2 per second until 2.5 s, then 3.
fn ramp_r(t: f64) -> f64 {
    -1.0 + 4.0 * ((t - 0.5) / 2.0).clamp(0.0, 1.0)
}

/// Integral of `ramp_r` from 0 to t, piecewise by hand.
fn ramp_r_integral(t: f64) -> f64 {
    if t < 0.5 {
        -t
    } else if t < 2.5 {
        let s = t - 0.5;
        -0.5 - s + s * s
    } else {
        1.5 + 3.0 * (t - 2.5)
    }
}

#[test]
fn signal_blocks_match_their_closed_forms() {
    let names = [
        "r.y.u",
        "s.y.u",
        "q.y.u",
        "add.y.u",
        "add3.y.u",
        "fb.y.u",
        "prod.y.u",
        "mn.y.u",
        "mx.y.u",
        "lim.y.u",
        "sw.y.u",
        "integ.y.u",
        "lag.y.u",
        "thermostat.y.u",
        "gain.y.u",
    ];
    let r = run("tests/components/signal_blocks.toml", &[], 4.0, 0.01, &names);
    let c = 0.7;
    // Sample times avoid the kinks and events (0.5, 2, 2.5 s), where an
    // output point may hold the value before or after the event.
    for t in [0.25, 0.61, 1.0, 1.33, 1.71, 1.97, 2.23, 2.71, 3.49, 3.9] {
        let rr = ramp_r(t);
        let ss = 0.5 + (t / 2.0).min(1.0);
        let qq = if t < 2.0 { 0.0 } else { 1.0 };
        let want = [
            rr,
            ss,
            qq,
            2.0 * rr - 3.0 * ss,
            rr + 2.0 * ss + 3.0 * c,
            rr - c,
            rr * ss,
            rr.min(ss),
            rr.max(ss),
            rr.clamp(-0.5, 1.5),
            if qq > 0.5 { rr } else { c },
        ];
        for (i, w) in want.iter().enumerate() {
            assert_close(&format!("{} at {t} s", names[i]), r.at(i, t), *w, 1e-9);
        }
        assert_close(&format!("gain at {t} s"), r.at(14, t), -1.5 * ss, 1e-9);
        assert_close(
            &format!("integrator at {t} s"),
            r.at(11, t),
            1.0 + 2.0 * ramp_r_integral(t),
            1e-4,
        );
        assert_close(
            &format!("first-order lag at {t} s"),
            r.at(12, t),
            2.0 * c + (1.0 - 2.0 * c) * (-t / 0.5).exp(),
            1e-4,
        );
    }
    // The inverse hysteresis on sin(t) starts on, switches off above 0.5
    // (t = pi/6) and on again below -0.5 (t = 7 pi/6).
    let off = r.crossing(13, 0.5, false).expect("the thermostat switches off");
    let on = r.crossing(13, 0.5, true).expect("the thermostat switches on again");
    assert_close("thermostat off", off, PI / 6.0, 5e-3);
    assert_close("thermostat on", on, 7.0 * PI / 6.0, 5e-3);
    assert_close("thermostat holds off at t = pi", r.at(13, PI), 0.0, 1e-12);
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
            &[
                "pipe.a.m_flow",
                "bypassLine.a.m_flow",
                "pump.a.m_flow",
                "pump.dp",
                "pump.P_hyd",
            ],
        );
        assert_rel("main-path flow", r.last(0), m_main, 1e-5);
        assert_rel("bypass flow", r.last(1), total - m_main, 1e-5);
        assert_rel("pump flow", r.last(2), total, 1e-9);
        // The pump's head is the drop over either parallel path.
        let dp = k_main * m_main * (m_main * m_main + m_lin * m_lin).sqrt();
        assert_rel("pump head", r.last(3), dp, 1e-5);
        assert_rel("hydraulic power", r.last(4), dp * total / 1065.0, 1e-5);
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

#[test]
fn loop_stays_well_posed_through_zero_and_reversed_flow() {
    // Heat balance as in the test above, now while the pump flow swings through zero and
    // reverses (bypass half open and closed), and with the pump stopped.
    let (rho, cp, q, t_end) = (1065.0, 3312.0, 2000.0, 100.0);
    let cases: [&[(&str, f64)]; 3] = [&[], &[("opening", 1.0)], &[("m_pump", 0.0)]];
    let names = ["pipe.T", "tank.T", "pump.m_flow.u", "pipe.a.m_flow"];
    let runs = run_sets("tests/components/flow_reversal.toml", &cases, t_end, 0.5, 1e-6, &names);
    for (r, sets) in runs.iter().zip(cases) {
        let energy = |k: usize| rho * cp * (2.0e-3 * r.series[0][k] + 5.0e-3 * r.series[1][k]);
        let gained = energy(r.t.len() - 1) - energy(0);
        assert_rel(&format!("stored heat {sets:?}"), gained, q * t_end, 1e-3);
        assert!(r.series[0]
            .iter()
            .chain(&r.series[1])
            .all(|t| t.is_finite() && *t < 400.0));
    }
    // The flow really reverses in the main path.
    let m_main = &runs[1].series[3];
    assert!(m_main.iter().any(|&m| m < -0.1) && m_main.iter().any(|&m| m > 0.1));
    // Stopped: the heat stays in the heated pipe. Stream connectors carry heat only with
    // the flow, so nothing is conducted through the stagnant fluid to the tank.
    let still = &runs[2];
    let rise_tank = still.last(1) - still.series[1][0];
    assert!(rise_tank.abs() < 1e-9, "tank rise {rise_tank} K with the pump stopped");
    assert_rel(
        "pipe heated alone",
        rho * cp * 2.0e-3 * (still.last(0) - still.series[0][0]),
        q * t_end,
        1e-3,
    );
}

/// A restart from a run's own final state must succeed. With the valve closed the
/// pressure residuals sit at a round-off floor far above `atol` of the flows they are
/// matched to; the consistency solve accepts the point by its (tiny) Newton step.
#[test]
fn closed_valve_model_restarts_from_its_final_state() {
    let mut s = Session::new();
    let m = s.compile_file("tests/components/valve_split.toml").expect("compiles");
    for opening in [-0.2, 0.0, 0.3] {
        let mut p = m.params();
        p.set("opening", opening).unwrap();
        let spec = SimSpec {
            t_end: 20.0,
            interval: Some(10.0),
            ..SimSpec::default()
        };
        let whole = m.simulate(&p, &spec).expect("runs");
        let first = m
            .simulate(
                &p,
                &SimSpec {
                    t_end: 10.0,
                    ..spec.clone()
                },
            )
            .expect("runs");
        let mut sim = m.simulator(&p, &spec).expect("simulator");
        let out = kirchhoff::sim::OutputSpec::final_only();
        let r = sim
            .run(&first.final_state, 20.0, &out)
            .unwrap_or_else(|e| panic!("opening {opening}: restart fails: {e}"));
        for (a, b) in r.final_state.y.iter().zip(&whole.final_state.y) {
            assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "opening {opening}: {a} vs {b}");
        }
    }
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
            "hx.b1.h_outflow",
            "hx.b2.h_outflow",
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

#[test]
fn valve_flow_follows_its_opening() {
    let (leak, m_lin, m_nom, total) = (1e-3, 0.01, 0.2, 0.3);
    let k_line = 9000.0 / (m_nom * m_nom);
    let openings = [-0.2, 0.0, 0.3, 0.7, 1.0, 1.5];
    let sets: Vec<Vec<(&str, f64)>> = openings.iter().map(|&y| vec![("opening", y)]).collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let runs = run_sets(
        "tests/components/valve_split.toml",
        &sets,
        1.0,
        0.5,
        1e-6,
        &["valve.mdot", "line.mdot", "valve.dp", "inlet.T.u", "valve.y_eff"],
    );
    let mut previous = 0.0;
    for (&y, r) in openings.iter().zip(&runs) {
        let y_eff = leak + (1.0 - leak) * y.clamp(0.0, 1.0);
        let k_valve = 6000.0 / (m_nom * y_eff).powi(2);
        let m_valve = split(k_valve, k_line, m_lin, total);
        let dp = k_line * (total - m_valve) * ((total - m_valve).powi(2) + m_lin * m_lin).sqrt();
        assert_close(&format!("y_eff at y = {y}"), r.last(4), y_eff, 1e-12);
        assert_close(
            &format!("valve flow at y = {y}"),
            r.last(0),
            m_valve,
            1e-5 * m_valve + 1e-9,
        );
        assert_rel(&format!("parallel flow at y = {y}"), r.last(1), total - m_valve, 1e-5);
        assert_rel(&format!("pressure drop at y = {y}"), r.last(2), dp, 1e-5);
        assert_close(&format!("inlet temperature at y = {y}"), r.last(3), 318.15, 1e-6);
        assert!(
            r.last(0) >= previous - 1e-12,
            "valve flow falls as the valve opens at y = {y}"
        );
        previous = r.last(0);
    }
    // Clipping: beyond the ends the valve behaves as at the ends.
    assert_close("below 0 as closed", runs[0].last(0), runs[1].last(0), 1e-12);
    assert_close("above 1 as open", runs[5].last(0), runs[4].last(0), 1e-12);
    // Closed, only the leakage flows: y_eff = leak, so about leak^2 times the open share.
    assert!(runs[1].last(0) < 1e-4, "closed valve passes {}", runs[1].last(0));
}

/// Operating point of the pump curve dp_max (n^2 - f(m)/m_max^2) on a loop
/// k f(m), f(m) = m sqrt(m^2 + m_lin^2), by bisection.
fn pump_operating_point(dp_max: f64, m_max: f64, n: f64, k: f64, m_lin: f64) -> f64 {
    let f = |m: f64| m * (m * m + m_lin * m_lin).sqrt();
    let (mut lo, mut hi) = (0.0, m_max * n.max(1e-9) * 1.01);
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        if dp_max * (n * n - f(m) / (m_max * m_max)) - k * f(m) > 0.0 {
            lo = m;
        } else {
            hi = m;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn pump_curve_meets_the_loop_resistance() {
    let (dp_max, m_max, m_lin, rho) = (6.0e4, 0.6, 0.01, 1065.0);
    let (k1, k2) = (1.5e4 / 0.04, 1.0e4 / 0.09);
    let names = ["pump.mdot", "pump.dp", "pump.P_hyd", "pipe1.dp", "pipe2.mdot"];
    let runs = run_sets(
        "tests/components/pump_curve.toml",
        &[&[], &[("n0", 0.25), ("n1", 0.8)]],
        2.0,
        0.01,
        1e-6,
        &names,
    );
    for ((n0, n1), r) in [(0.4, 1.0), (0.25, 0.8)].into_iter().zip(&runs) {
        // Ramp from n0 at 0.5 s to n1 at 1.5 s; the hydraulics are massless.
        for t in [0.25, 0.8, 1.13, 1.9] {
            let n = n0 + (n1 - n0) * (t - 0.5_f64).clamp(0.0, 1.0);
            let m = pump_operating_point(dp_max, m_max, n, k1 + k2, m_lin);
            let f = m * (m * m + m_lin * m_lin).sqrt();
            let what = |s: &str| format!("{s} at n = {n:.3}");
            assert_rel(&what("pump flow"), r.at(0, t), m, 1e-4);
            assert_rel(&what("pump head"), r.at(1, t), (k1 + k2) * f, 2e-4);
            assert_rel(&what("hydraulic power"), r.at(2, t), (k1 + k2) * f * m / rho, 3e-4);
            assert_rel(&what("first pipe's drop"), r.at(3, t), k1 * f, 2e-4);
            assert_rel(&what("flow round the loop"), r.at(4, t), m, 1e-4);
        }
    }
}

/// Dry air density at 1 atm from the ideal-gas law (the media function
/// adds a compressibility below 1e-3).
fn air_density(t: f64) -> f64 {
    101325.0 / (287.05 * t)
}

#[test]
fn radiator_matches_the_crossflow_closed_form() {
    let (cp, cp_air, t_in, t_amb, m_c) = (3312.0, 1006.0, 363.15, 268.15, 0.3);
    let (ua, area, k_ram, v_fan) = (1500.0, 0.4, 0.3, 3.0);
    let cases: [(f64, f64); 4] = [(0.0, 1.0), (25.0, 0.0), (10.0, 1.7), (-10.0, 0.5)];
    let sets: Vec<Vec<(&str, f64)>> = cases
        .iter()
        .map(|&(v, fan)| vec![("v", v), ("fan", fan), ("m_cool", m_c)])
        .collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let runs = run_sets(
        "tests/components/radiator.toml",
        &sets,
        2.0,
        1.0,
        1e-6,
        &["rad.m_air", "rad.Q_flow", "outlet.T.u", "amb.port.Q_flow"],
    );
    for (&(v, fan), r) in cases.iter().zip(&runs) {
        let m_air = air_density(t_amb) * area * (k_ram * v.abs() + fan.clamp(0.0, 1.0) * v_fan);
        let (cc, ca) = (m_c * cp, m_air * cp_air);
        let (cmin, cmax) = (cc.min(ca), cc.max(ca));
        let q = crossflow_unmixed_eff(ua / cmin, cmin / cmax) * cmin * (t_in - t_amb);
        let what = |s: &str| format!("{s} at v = {v} m/s, fan {fan}");
        assert_rel(&what("air flow"), r.last(0), m_air, 1.5e-3);
        assert_rel(&what("heat rejected"), r.last(1), q, 1e-3);
        assert_rel(&what("outlet cooling"), t_in - r.last(2), q / cc, 1e-3);
        assert_close(&what("outlet energy balance"), r.last(2), t_in - r.last(1) / cc, 1e-4);
        assert_rel(&what("heat reaching the ambient"), r.last(3), r.last(1), 1e-9);
    }
    // More air rejects more heat: the 25 m/s ram air beats the fan alone.
    assert!(runs[1].last(1) > runs[0].last(1));
}

#[test]
fn counterflow_with_balanced_capacity_rates() {
    // Equal flows make C_r = 1, where the effectiveness is NTU/(1 + NTU).
    let cp: f64 = 3312.0;
    let r = run(
        "tests/components/hx_closed_form.toml",
        &[("m1", 0.25), ("m2", 0.25)],
        5.0,
        1.0,
        &["hx.Q_flow", "hx.Cr", "hx.b2.h_outflow"],
    );
    let c = 0.25 * cp;
    let ntu = 500.0 / c;
    let q = ntu / (1.0 + ntu) * c * (353.15 - 293.15);
    assert_close("C_r", r.last(1), 1.0, 1e-12);
    assert_rel("balanced counterflow heat", r.last(0), q, 1e-4);
    assert_rel("cold outlet", r.last(2) / cp, 293.15 + q / c, 1e-6);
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

#[test]
fn battery_joule_heat_model_follows_the_rc_branch() {
    let (i_cell, cells) = (40.0, 108.0 * 3.0);
    let r = run(
        "tests/components/battery_joule.toml",
        &[],
        600.0,
        10.0,
        &["batt.Q_gen", "batt.SOC"],
    );
    // Uncharged RC branch at t = 0: only R0 heats.
    let r0 = 0.4 * dcir(0.9, 298.15);
    assert_rel("heat at t = 0", r.series[0][0], cells * i_cell * i_cell * r0, 1e-6);
    // After 20 RC time constants the branch carries I R1 (it lags the slowly
    // falling R1 by under 1 %).
    let soc = 0.9 - i_cell * 600.0 / (40.0 * 3600.0);
    assert_close("SOC", r.last(1), soc, 1e-6);
    assert_rel(
        "heat after charging the branch",
        r.last(0),
        cells * i_cell * i_cell * dcir(soc, 298.15),
        1e-2,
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
fn road_load_on_a_grade_while_accelerating() {
    let (m, f_rot, g, crr, cda) = (2500.0, 1.05, 9.80665, 0.012, 0.78);
    let (v, grade, a) = (60.0 / 3.6, 0.05_f64, 0.3);
    let r = run(
        "tests/components/vehicle_road.toml",
        &[("v", v), ("road.grade", grade), ("a0", a)],
        1.0,
        0.5,
        &["road.F", "road.F_roll", "road.P_wheel.u"],
    );
    let rho = 101325.0 / (287.05 * 273.15);
    let f_roll = m * g * (crr * grade.cos() + grade.sin());
    let f = m * f_rot * a + f_roll + 0.5 * rho * cda * v * v;
    assert_rel("rolling and grade force", r.last(1), f_roll, 1e-9);
    assert_rel("road load", r.last(0), f, 1e-3);
    assert_rel("wheel power", r.last(2), f * v, 1e-3);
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

#[test]
fn coast_down_road_load_at_constant_speed() {
    let (a, b, c, m, f_rot, t_ref) = (159.0, 3.851, 0.4016, 2722.0, 1.05, 293.15);
    // (speed m/s, acceleration m/s^2, ambient K)
    let cases: [(f64, f64, f64); 4] = [
        (25.0, 0.0, 293.15),
        (12.0, 0.8, 266.15),
        (30.0, -0.5, 308.15),
        (0.0, 0.0, 293.15),
    ];
    let sets: Vec<Vec<(&str, f64)>> = cases
        .iter()
        .map(|&(v, acc, t)| vec![("v", v), ("a0", acc), ("T_amb", t)])
        .collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let runs = run_sets(
        "tests/components/road_abc.toml",
        &sets,
        1.0,
        0.5,
        1e-6,
        &["road.F", "road.P_wheel.u"],
    );
    for (&(v, acc, t), r) in cases.iter().zip(&runs) {
        // Ideal-gas density ratio rho(T)/rho(T_ref) = T_ref/T; tanh(v/0.1) = 1 above 1 m/s.
        let s = if v > 1.0 { 1.0 } else { (v / 0.1f64).tanh() };
        let f = (a + b * v + c * t_ref / t * v * v) * s + m * f_rot * acc;
        let what = |q: &str| format!("{q} at {v} m/s, {acc} m/s^2, {t} K");
        assert_close(&what("road load"), r.last(0), f, 1e-3 * c * v * v + 1e-9);
        assert_close(&what("wheel power"), r.last(1), f * v, (1e-3 * c * v * v + 1e-9) * v);
    }
    // At rest and without acceleration there is no road load.
    assert_close("standstill", runs[3].last(0), 0.0, 1e-12);
}

/// Bilinear interpolation on a grid, held beyond its ends (the tables'
/// "linear"/"hold" rule), written independently of the table code.
fn bilinear(xs: &[f64], ys: &[f64], v: &[[f64; 6]; 6], x: f64, y: f64) -> f64 {
    let locate = |g: &[f64], q: f64| -> (usize, f64) {
        let q = q.clamp(g[0], g[g.len() - 1]);
        let k = (0..g.len() - 1).find(|&k| q <= g[k + 1]).unwrap_or(g.len() - 2);
        (k, (q - g[k]) / (g[k + 1] - g[k]))
    };
    let ((i, u), (j, w)) = (locate(xs, x), locate(ys, y));
    (1.0 - u) * (1.0 - w) * v[i][j]
        + u * (1.0 - w) * v[i + 1][j]
        + (1.0 - u) * w * v[i][j + 1]
        + u * w * v[i + 1][j + 1]
}

#[test]
fn motor_maps_give_electrical_power_losses_and_regen_limit() {
    // MotorInverterMap's default map (vehicle.toml), rows over speed.
    let ws = [0.0, 100.0, 300.0, 600.0, 1000.0, 1400.0];
    let taus = [0.0, 20.0, 60.0, 150.0, 250.0, 350.0];
    let map = [
        [0.70, 0.70, 0.70, 0.70, 0.70, 0.70],
        [0.75, 0.86, 0.90, 0.89, 0.86, 0.83],
        [0.78, 0.91, 0.94, 0.94, 0.92, 0.90],
        [0.80, 0.92, 0.95, 0.95, 0.94, 0.93],
        [0.80, 0.91, 0.94, 0.95, 0.94, 0.93],
        [0.78, 0.89, 0.93, 0.94, 0.93, 0.92],
    ];
    // MotorInverter's default 1-D table over |P_s|/P_max.
    let ex = [0.0, 0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.0];
    let ey = [0.70, 0.80, 0.87, 0.91, 0.93, 0.94, 0.93, 0.91];
    let (p_max, p_regen_max, regen, eta_gear) = (3.4e5, 1.5e5, 0.6, 0.97);
    let (c_map, c_drive, t_end) = (1.0e5, 2.0e5, 10.0);
    // (w rad/s, tau N m, P_wheel W): motoring, generating, beyond the grid
    // with a clipped regeneration, reversed speed, zero power.
    let cases: [(f64, f64, f64); 5] = [
        (450.0, 100.0, 5.0e4),
        (450.0, -100.0, -3.0e4),
        (1600.0, 400.0, -4.0e5),
        (-200.0, 30.0, 2.0e5),
        (800.0, 0.0, 0.0),
    ];
    let sets: Vec<Vec<(&str, f64)>> = cases
        .iter()
        .map(|&(w, tau, p)| vec![("w", w), ("tau", tau), ("P_wheel", p)])
        .collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let names = [
        "map.eta",
        "map.P_el.u",
        "map.P_loss",
        "mapMass.T",
        "drive.P_s",
        "drive.eta",
        "drive.P_el.u",
        "drive.P_loss",
        "driveMass.T",
        "bus.P.u",
    ];
    let runs = run_sets("tests/components/motor_map.toml", &sets, t_end, 5.0, 1e-6, &names);
    for (&(w, tau, p_wheel), r) in cases.iter().zip(&runs) {
        let what = |q: &str| format!("{q} at w = {w}, tau = {tau}, P_wheel = {p_wheel}");
        // 2-D map: P_el = P_s/eta motoring, P_s eta generating, waste heat |P_el - P_s|.
        let p_s = w * tau;
        let eta = bilinear(&ws, &taus, &map, w.abs(), tau.abs());
        let p_el = if p_s >= 0.0 { p_s / eta } else { p_s * eta };
        let loss = (p_el - p_s).abs();
        assert_close(&what("map efficiency"), r.last(0), eta, 1e-12);
        assert_close(&what("map electrical power"), r.last(1), p_el, 1e-9 * p_el.abs() + 1e-9);
        assert_close(&what("map losses"), r.last(2), loss, 1e-9 * loss + 1e-9);
        assert_close(
            &what("map winding warms"),
            r.last(3) - 300.0,
            loss * t_end / c_map,
            1e-6,
        );
        // 1-D: gear losses, brake blending and the regeneration limit.
        let ps = if p_wheel >= 0.0 {
            p_wheel / eta_gear
        } else {
            (regen * p_wheel * eta_gear).max(-p_regen_max)
        };
        let eta1 = interp(&ex, &ey, ps.abs() / p_max);
        let p_el1 = if ps >= 0.0 { ps / eta1 } else { ps * eta1 };
        let loss1 = (p_el1 - ps).abs();
        assert_close(&what("shaft power"), r.last(4), ps, 1e-9 * ps.abs() + 1e-9);
        assert_close(&what("1-D efficiency"), r.last(5), eta1, 1e-12);
        assert_close(
            &what("1-D electrical power"),
            r.last(6),
            p_el1,
            1e-9 * p_el1.abs() + 1e-9,
        );
        assert_close(&what("1-D losses"), r.last(7), loss1, 1e-9 * loss1 + 1e-9);
        assert_close(
            &what("1-D winding warms"),
            r.last(8) - 300.0,
            loss1 * t_end / c_drive,
            1e-6,
        );
    }
    assert_close("regeneration clipped", runs[2].last(4), -p_regen_max, 1e-6);
    // The bus adds the drive's electrical power, the 350 W base load and 1.2 kW of HVAC.
    for r in &runs {
        assert_close("bus total", r.last(9), r.last(6) + 350.0 + 1200.0, 1e-6);
    }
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
    // The recovery exchanger works against the evaporator side at 263.15 K (second law).
    assert_rel("recovered exhaust heat", r.last(1), 0.3 * ca * (t_cab - 263.15), 1e-3);
}

#[test]
fn ptc_heater_cycles_between_its_thresholds() {
    // Heater volume as a first-order lag: tau = rho V/m, T_hi = T_in + P/(m cp).
    let (rho, v, cp, m, t_in, p_nom, eta): (f64, f64, f64, f64, f64, f64, f64) =
        (1065.0, 5.0e-4, 3312.0, 0.05, 350.0, 4000.0, 0.95);
    let (t_on, t_off): (f64, f64) = (358.15, 363.15);
    let tau = rho * v / m;
    let t_hi = t_in + p_nom / (m * cp);
    let names = ["ptc.T", "ptc.on", "ptc.P_el.u"];
    let runs = run_sets(
        "tests/components/ptc_heater.toml",
        &[
            &[],
            &[("enable", 0.5)],
            &[("ptc.on_start", 0.0), ("T0", 360.0)],
            &[("ptc.on_start", 0.0), ("T0", 340.0)],
            &[("ptc.on_start", 1.0), ("T0", 370.0)],
        ],
        30.0,
        0.01,
        1e-6,
        &names,
    );
    let r = &runs[0];
    let off1 = tau * ((t_hi - t_in) / (t_hi - t_off)).ln();
    let on1 = off1 + tau * ((t_off - t_in) / (t_on - t_in)).ln();
    let off2 = on1 + tau * ((t_hi - t_on) / (t_hi - t_off)).ln();
    assert_close("first switch-off", r.crossing(1, 0.5, false).unwrap(), off1, 0.01);
    assert_close("switch-on", r.crossing(1, 0.5, true).unwrap(), on1, 0.01);
    let second = (1..r.t.len())
        .find(|&k| r.t[k] > on1 + 0.1 && r.series[1][k] < 0.5)
        .map(|k| r.t[k])
        .expect("switches off a second time");
    assert_close("second switch-off", second, off2, 0.02);
    for t in [2.0, 6.0] {
        let exact = t_hi + (t_in - t_hi) * (-t / tau).exp();
        assert_close(&format!("heating T({t})"), r.at(0, t), exact, 1e-3);
        assert_close(&format!("P_el({t})"), r.at(2, t), p_nom / eta, 1e-6);
    }
    let t = off1 + 2.0;
    let exact = t_in + (t_off - t_in) * (-(t - off1) / tau).exp();
    assert_close("cooling T", r.at(0, t), exact, 2e-3);
    assert_close("no power while off", r.at(2, t), 0.0, 1e-12);
    let peak = r.series[0].iter().cloned().fold(f64::MIN, f64::max);
    assert!(peak < t_off + 0.01, "peak {peak} K overshoots T_off");
    // Half enabled: T_in + P/2/(m cp) stays below T_off, so it never switches.
    let half = &runs[1];
    let t_half = t_in + 0.5 * p_nom / (m * cp);
    assert!(t_half < t_off);
    assert_close(
        "half power, final T",
        half.last(0),
        t_half + (t_in - t_half) * (-30.0 / tau).exp(),
        1e-3,
    );
    assert!(half.series[1].iter().all(|&o| o == 1.0), "stays on");
    assert_close("half power drawn", half.last(2), 0.5 * p_nom / eta, 1e-6);
    // Starting off inside the band, it cools to T_on and then switches on.
    let cold = &runs[2];
    let on = cold.crossing(1, 0.5, true).expect("switches on at T_on");
    assert_close("on at T_on", on, tau * ((360.0 - t_in) / (t_on - t_in)).ln(), 0.01);
    assert_close("off before", cold.at(2, on - 0.1), 0.0, 1e-12);
    // Outside the band the start state follows the temperature, whatever on_start says:
    // below T_on it heats from t = 0, above T_off it stays off until it has cooled to T_on.
    let below = &runs[3];
    assert_eq!(below.series[1][0], 1.0, "starts on below T_on");
    assert_close("heats from the start", below.at(2, 0.5), p_nom / eta, 1e-6);
    let above = &runs[4];
    assert_eq!(above.series[1][0], 0.0, "starts off above T_off");
    let on = above.crossing(1, 0.5, true).expect("switches on at T_on");
    assert_close(
        "on at T_on from above",
        on,
        tau * ((370.0 - t_in) / (t_on - t_in)).ln(),
        0.01,
    );
}

#[test]
fn refrigerant_cycle_cop_power_limit_and_pressure_derating() {
    let names = [
        "cycle.COP",
        "cycle.P",
        "cycle.f_lim",
        "cycle.Q_cond",
        "cycle.Q_evap",
        "condT.T.u",
        "cycle.p_cond",
        "evapSide.port.Q_flow",
    ];
    let c = 273.15;
    // MODELLING.md (CoolProp): COP at evaporating/condensing temperatures, 5 K
    // superheat and subcooling, eta_is 0.7; p_sat(40 degC) and p_sat(60 degC).
    let cop_cases: [(f64, f64, f64); 5] = [
        (-10.0, 40.0, 3.98),
        (-10.0, 60.0, 2.80),
        (-10.0, 75.0, 2.23),
        (-15.0, 75.0, 2.10),
        (-20.0, 75.0, 1.98),
    ];
    let sets: Vec<Vec<(&str, f64)>> = cop_cases
        .iter()
        .map(|&(te, tc, _)| vec![("T_e", te + c), ("T_c", tc + c), ("P_dem", 2000.0)])
        .collect();
    let sets: Vec<&[(&str, f64)]> = sets.iter().map(|s| s.as_slice()).collect();
    let runs = run_sets(
        "tests/components/refrigerant_limits.toml",
        &sets,
        1.0,
        1.0,
        1e-6,
        &names,
    );
    for (&(te, tc, cop), r) in cop_cases.iter().zip(&runs) {
        let what = |s: &str| format!("{s} at {te}/{tc} degC");
        // The reference values are given to three digits.
        assert_close(&what("COP"), r.last(0), cop, 0.006);
        assert_close(&what("power below the limit"), r.last(1), 2000.0, 1e-9);
        assert_close(&what("condenser heat"), r.last(3), r.last(0) * 2000.0, 1e-6);
        assert_close(&what("evaporator heat"), r.last(4), r.last(3) - 2000.0, 1e-6);
        assert_close(&what("heat drawn from the source"), r.last(7), -r.last(4), 1e-6);
        assert_close(&what("sensed condensing temperature"), r.last(5), tc + c, 1e-9);
    }
    assert_rel("p_sat(40 degC)", runs[0].last(6), 1016593.0, 1e-5);
    assert_rel("p_sat(60 degC)", runs[1].last(6), 1681784.2, 1e-5);
    // At -10/60 degC: a demand above the 2.5 kW default is clipped; a
    // pressure limit 1.7 MPa derates linearly over the 0.1 MPa band below it;
    // a limit below p_sat stops the compressor; a negative demand gives zero.
    let lim_sets: [&[(&str, f64)]; 4] = [
        &[("P_dem", 4000.0)],
        &[("P_dem", 4000.0), ("cycle.p_max", 1.7e6)],
        &[("P_dem", 4000.0), ("cycle.p_max", 1.6e6)],
        &[("P_dem", -100.0)],
    ];
    let lim = run_sets(
        "tests/components/refrigerant_limits.toml",
        &lim_sets,
        1.0,
        1.0,
        1e-6,
        &names,
    );
    let f = (1.7e6 - 1681784.2) / 1.0e5;
    assert_close("clipped to P_max", lim[0].last(1), 2500.0, 1e-9);
    assert_close("no derating below the band", lim[0].last(2), 1.0, 1e-12);
    assert_close("derating factor", lim[1].last(2), f, 1e-5);
    assert_close("derated power", lim[1].last(1), 2500.0 * f, 2500.0 * 1e-5);
    assert_close(
        "derated condenser heat",
        lim[1].last(3),
        lim[1].last(0) * 2500.0 * f,
        0.05,
    );
    assert_close("stopped above the limit", lim[2].last(1), 0.0, 1e-12);
    assert_close("no negative power", lim[3].last(1), 0.0, 1e-12);
}

#[test]
fn ventilation_heater_core_and_recovery_balance() {
    let (cp, cp_air, t_in, t_cab, t_amb, m_c, ua, eta_rec): (f64, f64, f64, f64, f64, f64, f64, f64) =
        (3312.0, 1006.0, 338.15, 291.15, 266.15, 0.1, 250.0, 0.3);
    let runs = run_sets(
        "tests/components/cabin_vent.toml",
        &[&[], &[("m_air", 0.3)]],
        1.0,
        1.0,
        1e-6,
        &[
            "vent.Q_core",
            "vent.T_supply",
            "cabin.port.Q_flow",
            "recovery.port.Q_flow",
            "amb.port.Q_flow",
            "outlet.T.u",
        ],
    );
    for (m_air, r) in [0.08_f64, 0.3].into_iter().zip(&runs) {
        let (cc, ca) = (m_c * cp, m_air * cp_air);
        let (cmin, cmax) = (cc.min(ca), cc.max(ca));
        let q_core = crossflow_unmixed_eff(ua / cmin, cmin / cmax) * cmin * (t_in - t_amb);
        let t_sup = t_amb + q_core / ca;
        let q_cab = ca * (t_sup - t_cab);
        // The exhaust exchanger works against the recovery side (263.15 K), not ambient.
        let q_rec = eta_rec * ca * (t_cab - 263.15);
        let what = |s: &str| format!("{s} at {m_air} kg/s of air");
        assert_rel(&what("heater-core heat"), r.last(0), q_core, 1e-5);
        assert_close(&what("supply air"), r.last(1), t_sup, 1e-4);
        assert_rel(&what("cabin gain"), r.last(2), q_cab, 1e-4);
        assert_rel(&what("recovered heat"), r.last(3), q_rec, 1e-5);
        assert_rel(
            &what("exhaust to ambient"),
            r.last(4),
            ca * (t_cab - t_amb) - q_rec,
            1e-5,
        );
        assert_close(
            &what("energy balance"),
            r.last(2) + r.last(3) + r.last(4),
            r.last(0),
            1e-6 * q_core,
        );
        assert_close(&what("coolant outlet"), r.last(5), t_in - q_core / cc, 1e-4);
    }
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

/// Flat-plate convection is continuous at its laminar/turbulent transition,
/// for the default Re_crit and another (the mixed layer's laminar part follows
/// Re_crit): across the crossing, h moves no more than the smooth trend next
/// to it. A jump there is marked by no event, and stalled BDF at 1e-8 on the
/// EV model (a 0.07 % jump with the textbook's rounded 871; with Re_crit =
/// 3e5 the fixed constant dropped h by a factor of 16). The standstill floor
/// is lowered out of the way.
#[test]
fn flat_plate_h_is_continuous_at_the_transition() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/components/plate_transition.toml");
    for re_crit in [5e5, 3e5] {
        let sets = [("plate.Re_crit", re_crit), ("plate.h_rest", 0.1)];
        let r = run_with(path, &sets, 30.0, 1e-3, 1e-8, &["plate.Re", "plate.h"]);
        let (re, h) = (&r.series[0], &r.series[1]);
        let k = re.iter().position(|&x| x >= re_crit).expect("Re passes Re_crit");
        assert!(k >= 2 && k + 2 < re.len(), "crossing at sample {k}");
        let step = |i: usize| (h[i] - h[i - 1]).abs();
        let trend = step(k - 1).max(step(k + 1));
        assert!(
            step(k) <= 2.0 * trend,
            "Re_crit {re_crit}: h {} -> {} across, steps of {trend:.3e} beside",
            h[k - 1],
            h[k]
        );
        assert!(h[k] > 10.0 * 0.1, "h {} is not far above its standstill floor", h[k]);
    }
}
