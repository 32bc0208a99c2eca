//! Every heat path of the thermal-level coolant and HVAC parts obeys the second law:
//! heat moves from the warmer side to the colder one unless work drives it, and no
//! exchanger outlet overshoots the temperature of the other side. Checked at every
//! output point of a loop shaped like the paper's HTC (tests/components/coolant_loop.toml),
//! with the heat balance of the whole loop and the flow split of the battery branch; and
//! the mixing of stream connectors at a junction (tests/stream/tee.toml).

use kirchhoff::{Model, ParamSet, Session, SimOutput, SimSpec};

const LOOP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/components/coolant_loop.toml");
/// Temperature slack of the comparisons (K): solver tolerance, not physics.
const SLACK: f64 = 1e-6;

fn model() -> Model {
    Session::new()
        .compile_file(LOOP)
        .unwrap_or_else(|e| panic!("{LOOP} does not compile:\n{e}"))
}

fn sim(model: &Model, sets: &[(&str, f64)], t_end: f64) -> SimOutput {
    let mut p: ParamSet = model.params();
    for (n, v) in sets {
        p.set(n, *v).unwrap_or_else(|e| panic!("{n}: {e}"));
    }
    let spec = SimSpec {
        t_end,
        interval: Some(5.0),
        rtol: 1e-8,
        ..SimSpec::default()
    };
    model.simulate(&p, &spec).unwrap_or_else(|e| panic!("{sets:?}: {e}"))
}

fn s(out: &SimOutput, name: &str) -> Vec<f64> {
    out.series(name).unwrap_or_else(|e| panic!("{name}: {e}")).to_vec()
}

/// The second-law checks of every path, at every output point.
fn assert_second_law(out: &SimOutput, label: &str) {
    let n = out.time().len();
    let (t_ret, t_sup) = (s(out, "ret.T"), s(out, "sup.T"));
    let (t_store, q_store) = (s(out, "store.T"), s(out, "storeX.Q"));
    let t_store_in = s(out, "pump.b.T");
    let t_store_out = s(out, "storeX.b.T");
    let (t_bat, q_bat, t_br) = (s(out, "bat.T"), s(out, "bb.Q"), s(out, "bb.c.T"));
    let (t_core, q_c, q_a) = (s(out, "core.T"), s(out, "core.Q_c"), s(out, "core.Q_a"));
    let t_core_out = s(out, "core.b.T");
    let (t_cab, t_chill, q_rec) = (s(out, "cab.T"), s(out, "chill.T"), s(out, "vent.Q_rec"));
    // The fresh-air source is the fixed 266.15 K of the test system (a parameter, not an output).
    let t_amb = vec![266.15; n];
    let t_mix = s(out, "mix.b.T");
    for k in 0..n {
        let at = |what: &str| format!("{label}: {what} at t = {}", out.time()[k]);
        // Store exchanger: discharge only, from the warmer store, outlet not above the store.
        assert!(q_store[k] >= -SLACK, "{}", at("store takes heat"));
        if q_store[k] > 1e-6 {
            assert!(t_store[k] > t_store_in[k], "{}", at("store heats a warmer coolant"));
            assert!(
                t_store_out[k] <= t_store[k] + SLACK,
                "{}",
                at("store outlet above the store")
            );
        }
        // Battery branch: heat only from a warmer supply; outlet between body and supply.
        assert!(q_bat[k] >= -SLACK, "{}", at("branch cools the battery"));
        if q_bat[k] > 1e-6 {
            assert!(t_sup[k] > t_bat[k], "{}", at("branch heats a warmer body"));
            assert!(
                t_br[k] >= t_bat[k] - 1e-3 - SLACK && t_br[k] <= t_sup[k] + SLACK,
                "{}",
                at("branch outlet")
            );
        }
        // Heater core: coolant side either way but downhill, air side only from a warmer core.
        assert!(
            q_c[k] * (t_sup[k] - t_core[k]) >= -SLACK,
            "{}",
            at("core coolant side uphill")
        );
        let (lo, hi) = (t_sup[k].min(t_core[k]), t_sup[k].max(t_core[k]));
        assert!(
            t_core_out[k] >= lo - SLACK && t_core_out[k] <= hi + SLACK,
            "{}",
            at("core outlet")
        );
        assert!(q_a[k] >= -SLACK, "{}", at("core cools the air"));
        if q_a[k] > 1e-6 {
            assert!(t_core[k] > t_amb[k], "{}", at("core heats air warmer than itself"));
        }
        // Exhaust recovery: only from a cabin warmer than the recovery side.
        assert!(q_rec[k] >= -SLACK, "{}", at("recovery negative"));
        if q_rec[k] > 1e-6 {
            assert!(t_cab[k] > t_chill[k], "{}", at("recovery moves heat uphill"));
        }
        // Merge: the mixed temperature lies between the two inlets.
        let (a, b) = (t_core_out[k], t_br[k]);
        assert!(
            t_mix[k] >= a.min(b) - 1e-3 - SLACK && t_mix[k] <= a.max(b) + SLACK,
            "{}",
            at("merge")
        );
        let _ = t_ret[k];
    }
}

#[test]
fn every_heat_path_runs_downhill_while_the_loop_warms_up() {
    let m = model();
    let out = sim(&m, &[], 1800.0);
    assert_second_law(&out, "warm-up");
    // The loop must actually exercise every path, or the checks above prove nothing.
    let last = |n: &str| *s(&out, n).last().unwrap();
    assert!(s(&out, "storeX.Q").iter().cloned().fold(0.0, f64::max) > 1000.0);
    assert!(last("bat.T") > 266.15 + 5.0, "the battery is heated");
    assert!(last("cab.T") > 266.15 + 5.0, "the cabin is heated");
    assert!(s(&out, "vent.Q_rec").iter().cloned().fold(0.0, f64::max) > 100.0);
}

#[test]
fn a_warm_recovery_side_gets_no_exhaust_heat() {
    // The recovery body starts at 47 degC, far above the cabin: the exchanger is bypassed.
    let m = model();
    let out = sim(&m, &[("T_chill", 320.15), ("Q_heat", 0.0), ("T_store", 330.0)], 600.0);
    assert_second_law(&out, "warm recovery side");
    let q = s(&out, "vent.Q_rec");
    let t_cab = s(&out, "cab.T");
    let t_chill = s(&out, "chill.T");
    for k in 0..q.len() {
        if t_chill[k] > t_cab[k] {
            assert!(
                q[k].abs() < 1e-9,
                "heat recovered from a colder cabin at t = {}",
                out.time()[k]
            );
        }
    }
}

#[test]
fn a_store_below_its_usable_range_gives_no_heat() {
    // T_body_min = 340 K: a store at 335 K is empty, whatever the coolant temperature.
    let m = model();
    let out = sim(&m, &[("T_store", 335.0)], 600.0);
    assert!(s(&out, "storeX.Q").iter().all(|q| q.abs() < 1e-9));
}

#[test]
fn the_loop_conserves_energy() {
    // Heat into the loop (heater element, store) = heat stored in all bodies and volumes
    // + heat lost to ambient by the ventilation (the recovered part stays in `chill`).
    let m = model();
    let out = sim(&m, &[], 1800.0);
    let p = m.params();
    let d = |n: &str| {
        let v = s(&out, n);
        v.last().unwrap() - v[0]
    };
    let t = out.time();
    let integral = |v: &[f64]| -> f64 { (1..t.len()).map(|k| 0.5 * (v[k] + v[k - 1]) * (t[k] - t[k - 1])).sum() };
    let q_in = p.get("Q_heat").unwrap() * 1800.0;
    let store_loss = -1.5e5 * d("store.T");
    let stored = 8000.0 * (d("ret.T") + d("sup.T"))
        + 3.0e5 * d("bat.T")
        + 20000.0 * d("cab.T")
        + 15000.0 * d("chill.T")
        + 3000.0 * d("core.T");
    let q_vent = s(&out, "vent.Q_vent");
    let q_rec = s(&out, "vent.Q_rec");
    let to_amb: Vec<f64> = q_vent.iter().zip(&q_rec).map(|(a, b)| a - b).collect();
    let lost = integral(&to_amb);
    let err = (q_in + store_loss - stored - lost) / (q_in + store_loss);
    // Trapezoidal integration of the loss over 5 s samples limits the accuracy.
    assert!(
        err.abs() < 2e-3,
        "energy error {err}: in {q_in} + {store_loss}, stored {stored}, lost {lost}"
    );
}

#[test]
fn opening_the_battery_branch_takes_flow_and_heat_from_the_heater_core() {
    let m = model();
    let closed = sim(&m, &[("Q_req", 0.0)], 900.0);
    let open = sim(&m, &[("Q_req", 8000.0)], 900.0);
    let pump_c = 0.15 * 3400.0;
    // The capacity rates of the two parallel branches add up to the pump's.
    for out in [&closed, &open] {
        let (cb, cc) = (s(out, "bb.c.C"), s(out, "core.a.C"));
        for k in 0..cb.len() {
            assert!((cb[k] + cc[k] - pump_c).abs() < 1e-9 * pump_c);
            assert!(cb[k] <= 0.6 * pump_c + 1e-9, "branch above x_max");
        }
    }
    assert!(
        s(&closed, "bb.c.C").iter().all(|c| c.abs() < 1e-12),
        "a closed branch takes no flow"
    );
    let q_cab = |o: &SimOutput| {
        let t = o.time();
        let v = s(o, "core.Q_a");
        (1..t.len())
            .map(|k| 0.5 * (v[k] + v[k - 1]) * (t[k] - t[k - 1]))
            .sum::<f64>()
    };
    assert!(
        q_cab(&open) < 0.95 * q_cab(&closed),
        "the cabin gets less heat with the branch open: {} vs {}",
        q_cab(&open),
        q_cab(&closed)
    );
    // When the supply can deliver it, the branch passes exactly the request.
    let q = s(&open, "bb.Q");
    let lim: Vec<f64> = s(&open, "sup.T")
        .iter()
        .zip(s(&open, "bat.T"))
        .map(|(a, b)| 0.7 * 0.6 * pump_c * (a - b))
        .collect();
    let k = q.len() - 1;
    if lim[k] > 8000.0 * 1.01 {
        assert!((q[k] - 8000.0).abs() < 1e-6 * 8000.0, "delivered {} of 8000 W", q[k]);
    } else {
        assert!((q[k] - lim[k].max(0.0)).abs() < 1e-6 * 8000.0);
    }
}

/// Mixing at a stream junction (tests/stream/tee.toml: two sources at 350 K and 290 K, a
/// volume and a sensor on one connection set) never leaves the range of what flows in: the
/// mixture lies between the inflows' temperatures for any split, and a source that draws
/// from the junction gets the other's fluid, never a hotter or colder one.
#[test]
fn stream_mixing_stays_between_its_inflows() {
    let tee = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/stream/tee.toml");
    let model = Session::new()
        .compile_file(tee)
        .unwrap_or_else(|e| panic!("{tee} does not compile:\n{e}"));
    for (m1, m2) in [(0.2, 0.05), (0.01, 0.3), (1e-7, 0.2), (0.2, -0.05), (0.3, 1e-7)] {
        let out = sim(&model, &[("m1", m1), ("m2", m2)], 10.0);
        let (lo, hi) = match (m1 > 0.0, m2 > 0.0) {
            (true, true) => (290.0, 350.0),
            (true, false) => (350.0, 350.0),
            _ => unreachable!("source 1 always feeds"),
        };
        for (k, t) in s(&out, "sensor.T.u").iter().enumerate() {
            assert!(
                *t >= lo - SLACK && *t <= hi + SLACK,
                "m1 {m1}, m2 {m2}: mixture {t} K outside [{lo}, {hi}] at point {k}"
            );
        }
        for t in s(&out, "mixer.T") {
            assert!(
                t >= 290.0 - SLACK && t <= 350.0 + SLACK,
                "m1 {m1}, m2 {m2}: volume {t} K"
            );
        }
    }
}
