//! Full-state snapshots captured inside one integration (`OutputSpec::snapshots`).

use kirchhoff_sim::testing::{Hand, HandModel, HeatChain, JacWriter, Thermostat};
use kirchhoff_sim::{EvalError, EventMode, Method, OutputSpec, SimError, SimOptions, Simulator, StartState, System};

/// `x' = u`, `0 = z - (x + u)`, with `u` (discrete) toggled at every multiple
/// of `p[0]` (time events). `z` jumps with `u`, so it shows which side of an
/// event a state belongs to.
struct Pulse;

impl HandModel for Pulse {
    fn names(&self) -> Vec<String> {
        vec!["x".into(), "z".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, false]
    }
    fn params(&self) -> Vec<f64> {
        vec![0.7]
    }
    fn n_discrete(&self) -> usize {
        1
    }
    fn start(&self, _p: &[f64], y: &mut [f64], d: &mut [f64]) {
        y[0] = 0.0;
        y[1] = 1.0;
        d[0] = 1.0;
    }
    fn rhs(&self, _t: f64, y: &[f64], d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = d[0];
        out[1] = y[1] - (y[0] + d[0]);
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, 0.0);
        w.set(1, 0, -1.0);
        w.set(1, 1, 1.0);
    }
    fn next_time_event(&self, t: f64, _d: &[f64], p: &[f64]) -> Option<f64> {
        Some(((t / p[0] + 1e-9).floor() + 1.0) * p[0])
    }
    fn update_discrete(
        &self,
        mode: EventMode,
        t: f64,
        _y: &mut [f64],
        d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
    ) -> bool {
        let k = t / p[0];
        let at_sample = t > 0.0 && (k - k.round()).abs() < 1e-9;
        if mode == EventMode::Event && at_sample && d[0] == d_pre[0] {
            d[0] = 1.0 - d_pre[0];
            return true;
        }
        false
    }
}

fn opts(method: Method) -> SimOptions {
    SimOptions {
        method,
        rtol: 1e-8,
        atol_scale: 1e-9,
        ..Default::default()
    }
}

fn max_rel_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(1.0))
        .fold(0.0, f64::max)
}

/// The thermostat (a root event about every 10 s) over 1800 s with snapshots
/// every 10 s: the final state matches the run without snapshots, each
/// snapshot matches the interpolated output there, and the continuous run
/// takes fewer steps than 180 restarted segments.
#[test]
fn snapshots_leave_the_run_unchanged_and_need_no_restarts() {
    let m = Hand::new(Thermostat);
    let times: Vec<f64> = (1..180).map(|k| 10.0 * k as f64).collect();
    for method in [Method::Bdf, Method::Esdirk34] {
        let mut sim = Simulator::new(&m, &opts(method)).unwrap();
        let start = sim.initial_state(0.0);
        let at = OutputSpec {
            times: kirchhoff_sim::OutputTimes::At(times.clone()),
            vars: None,
            snapshots: Vec::new(),
        };
        let plain = sim.run(&start, 1800.0, &at).unwrap();
        assert!(plain.snapshots.is_empty());
        let snap = sim
            .run(&start, 1800.0, &OutputSpec::final_only().with_snapshots(times.clone()))
            .unwrap();
        assert_eq!(snap.snapshots.len(), times.len());
        let d = max_rel_diff(&plain.final_state.y, &snap.final_state.y);
        assert!(d < 1e-6, "{method:?}: final state differs by {d}");
        assert_eq!(plain.final_state.d, snap.final_state.d);
        assert_eq!(plain.stats.events, snap.stats.events, "{method:?}: event count");
        for (k, s) in snap.snapshots.iter().enumerate() {
            assert_eq!(s.t, times[k]);
            assert!(!s.initial);
            let dy = (s.y[0] - plain.values[k][0]).abs();
            assert!(dy < 1e-5, "{method:?}: T at {} differs by {dy}", s.t);
            assert_eq!(s.d[0], plain.values[k][1], "{method:?}: u at {}", s.t);
        }
        // The old way: one integration per segment between snapshot times.
        let mut state = start.clone();
        let mut seg_steps = 0;
        for &tb in times.iter().chain([&1800.0]) {
            let r = sim.run(&state, tb, &OutputSpec::final_only()).unwrap();
            seg_steps += r.stats.steps;
            state = r.final_state;
        }
        eprintln!(
            "{method:?}: steps plain {}, with 179 snapshots {}, 180 segments {seg_steps}",
            plain.stats.steps, snap.stats.steps
        );
        assert!(
            snap.stats.steps < seg_steps,
            "{method:?}: {} steps with snapshots, {seg_steps} in segments",
            snap.stats.steps
        );
        // Landing on a stop shortens up to two steps, so a snapshot costs a few steps at most.
        assert!(snap.stats.steps <= plain.stats.steps + 3 * times.len());
    }
}

/// A run restarted from any snapshot reaches the continuous run's final
/// state, on a DAE (algebraic flows) for both methods.
#[test]
fn restart_from_a_snapshot_agrees_with_the_continuous_run() {
    let n = 4;
    let m = Hand::new(HeatChain::new(
        n,
        vec![360.0, 330.0, 300.0, 280.0],
        [50.0, 2.0, 0.5, 270.0, 30.0],
    ));
    for method in [Method::Bdf, Method::Esdirk34] {
        let mut sim = Simulator::new(&m, &opts(method)).unwrap();
        let start = sim.initial_state(0.0);
        let times = vec![5.0, 40.0, 120.0, 250.0];
        let whole = sim
            .run(&start, 300.0, &OutputSpec::final_only().with_snapshots(times.clone()))
            .unwrap();
        for s in &whole.snapshots {
            // The algebraic flows are consistent with the temperatures (the
            // integrator's own state, not an interpolant).
            for i in 0..n - 1 {
                let q = 2.0 * (s.y[2 * i] - s.y[2 * i + 2]);
                assert!(
                    (s.y[2 * i + 1] - q).abs() < 1e-6,
                    "Q{} at {}: {} vs {q}",
                    i + 1,
                    s.t,
                    s.y[2 * i + 1]
                );
            }
            let rest = sim.run(s, 300.0, &OutputSpec::final_only()).unwrap();
            let d = max_rel_diff(&rest.final_state.y, &whole.final_state.y);
            assert!(d < 1e-6, "{method:?}: restart from {} differs by {d}", s.t);
        }
    }
}

/// Snapshots at time events hold the pre-event state (discrete value and
/// algebraics before event iteration, as a run ending there would); a
/// snapshot within rounding of an event time (3 * 0.7 vs 2.1) is merged with
/// it; event counts are unchanged, and a restart from an event-time snapshot
/// performs that event exactly once (the model toggles on every pass).
#[test]
fn snapshots_at_time_events_hold_the_pre_event_state() {
    let m = Hand::new(Pulse);
    for method in [Method::Bdf, Method::Esdirk34] {
        let mut sim = Simulator::new(&m, &opts(method)).unwrap();
        let start = sim.initial_state(0.0);
        let plain = sim.run(&start, 3.5, &OutputSpec::final_only()).unwrap();
        let times = vec![1.0, 1.4, 2.1, 2.5];
        let r = sim
            .run(&start, 3.5, &OutputSpec::steps().with_snapshots(times.clone()))
            .unwrap();
        assert_eq!(r.stats.events, plain.stats.events);
        assert_eq!(r.stats.events, 4, "{method:?}: events at 0.7, 1.4, 2.1, 2.8");
        // On during [0, 0.7), [1.4, 2.1), [2.8, 3.5).
        // At the event instants 1.4 and 2.1 the snapshot is the left limit.
        let want = [(0.7, 0.0), (0.7, 0.0), (1.4, 1.0), (1.4, 0.0)];
        for (s, (x, u)) in r.snapshots.iter().zip(want) {
            assert!((s.y[0] - x).abs() < 1e-9, "{method:?}: x at {} = {}", s.t, s.y[0]);
            assert_eq!(s.d[0], u, "{method:?}: u at {}", s.t);
            assert!((s.y[1] - (x + u)).abs() < 1e-9, "{method:?}: z at {} = {}", s.t, s.y[1]);
        }
        assert_eq!(r.snapshots.iter().map(|s| s.t).collect::<Vec<_>>(), times);
        // A snapshot stop ends a step, so `Steps` output has a row there.
        assert!(r.t.contains(&1.0) && r.t.contains(&2.5));
        let x_end = r.final_state.y[0];
        assert!((x_end - 2.1).abs() < 1e-9);
        for s in &r.snapshots {
            let rest = sim.run(s, 3.5, &OutputSpec::final_only()).unwrap();
            assert!((rest.final_state.y[0] - x_end).abs() < 1e-9, "restart from {}", s.t);
            assert_eq!(rest.final_state.d, r.final_state.d);
        }
    }
}

/// Snapshot times outside `(t0, t_end)`, unsorted, repeated or not finite are
/// rejected with `InvalidInput`, and the simulator stays usable.
#[test]
fn bad_snapshot_times_are_invalid_input() {
    let m = Hand::new(Thermostat);
    let mut sim = Simulator::new(&m, &SimOptions::default()).unwrap();
    let start = sim.initial_state(0.0);
    let cases: [(&str, Vec<f64>); 7] = [
        ("at t0", vec![0.0, 5.0]),
        ("before t0", vec![-1.0]),
        ("at t_end", vec![5.0, 10.0]),
        ("after t_end", vec![11.0]),
        ("descending", vec![6.0, 5.0]),
        ("repeated", vec![5.0, 5.0]),
        ("NaN", vec![f64::NAN]),
    ];
    for (what, times) in cases {
        let r = sim.run(&start, 10.0, &OutputSpec::final_only().with_snapshots(times));
        assert!(
            matches!(r, Err(SimError::InvalidInput { .. })),
            "{what}: got {:?}",
            r.map(|r| r.snapshots.len())
        );
    }
    // A zero-length run has no interior, so any snapshot is invalid.
    let r = sim.run(&start, 0.0, &OutputSpec::final_only().with_snapshots(vec![0.0]));
    assert!(matches!(r, Err(SimError::InvalidInput { .. })));
    let ok = sim
        .run(&start, 10.0, &OutputSpec::final_only().with_snapshots(vec![2.5, 7.5]))
        .unwrap();
    assert_eq!(ok.snapshots.len(), 2);
    let _: &StartState = &ok.snapshots[0];
    assert_eq!(m.n(), ok.snapshots[1].y.len());
}
