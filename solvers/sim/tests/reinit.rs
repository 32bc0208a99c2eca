//! Restarting from a previous run's final state, and reusing a simulator.

use kirchhoff_sim::testing::{Hand, HeatChain, Robertson, Thermostat};
use kirchhoff_sim::{OutputSpec, SimOptions, Simulator, StartState, System};

/// An 1800 s thermostat run equals six 300 s runs, each started from the
/// previous final state (discrete hysteresis state included).
#[test]
fn six_restarts_equal_one_continuous_run() {
    let m = Hand::new(Thermostat);
    let opts = SimOptions {
        rtol: 1e-9,
        atol_scale: 1e-10,
        ..Default::default()
    };
    let mut sim = Simulator::new(&m, &opts).unwrap();
    let start = sim.initial_state(0.0);
    let boundaries: Vec<f64> = (1..=6).map(|k| 300.0 * k as f64).collect();
    let whole = sim
        .run(
            &start,
            1800.0,
            &OutputSpec {
                times: kirchhoff_sim::OutputTimes::At(boundaries.clone()),
                vars: None,
                snapshots: Vec::new(),
            },
        )
        .unwrap();
    let mut state = start.clone();
    let mut events = 0;
    for (k, &tb) in boundaries.iter().enumerate() {
        let piece = sim.run(&state, tb, &OutputSpec::final_only()).unwrap();
        events += piece.stats.events;
        state = piece.final_state.clone();
        assert!(!state.initial);
        assert_eq!(state.t, tb);
        let (a, b) = (piece.values[0][0], whole.values[k][0]);
        assert!((a - b).abs() < 1e-6, "T at {tb}: pieces {a}, continuous {b}");
        assert_eq!(piece.values[0][1], whole.values[k][1], "u at {tb}");
    }
    assert_eq!(events, whole.stats.events);
    // The same run sampled on a regular grid: rows at 0, 300, ..., 1800.
    let grid = sim.run(&start, 1800.0, &OutputSpec::interval(300.0)).unwrap();
    assert_eq!(grid.t, vec![0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0]);
    assert_eq!(grid.names, vec!["T".to_string(), "u".to_string()]);
    for k in 0..6 {
        assert!((grid.values[k + 1][0] - whole.values[k][0]).abs() < 1e-6);
    }
    assert_eq!(state.d, whole.final_state.d);
    eprintln!(
        "restart: {} events; final T {} vs {}",
        events, state.y[0], whole.final_state.y[0]
    );
}

/// Restarting with only the states (algebraics re-solved from the model's
/// guesses) continues the heat chain smoothly.
#[test]
fn restart_from_states_only_resolves_algebraics() {
    let n = 4;
    let m = Hand::new(HeatChain::new(
        n,
        vec![350.0, 300.0, 300.0, 290.0],
        [10.0, 2.0, 1.0, 280.0, 50.0],
    ));
    let opts = SimOptions {
        rtol: 1e-9,
        atol_scale: 1e-10,
        ..Default::default()
    };
    let mut sim = Simulator::new(&m, &opts).unwrap();
    let start = sim.initial_state(0.0);
    let whole = sim.run(&start, 20.0, &OutputSpec::final_only()).unwrap();
    let half = sim.run(&start, 10.0, &OutputSpec::final_only()).unwrap();
    let states: Vec<f64> = (0..n).map(|i| half.final_state.y[2 * i]).collect();
    let resumed = StartState {
        t: 10.0,
        y: states,
        d: vec![],
        initial: false,
    };
    let rest = sim.run(&resumed, 20.0, &OutputSpec::final_only()).unwrap();
    for i in 0..2 * n {
        let (a, b) = (rest.final_state.y[i], whole.final_state.y[i]);
        assert!((a - b).abs() < 1e-5 * (1.0 + b.abs()), "{}: {a} vs {b}", m.y_names()[i]);
    }
}

/// A simulator reused many times never hits diffsol's lifetime step limit:
/// the step budget applies per run.
#[test]
fn reused_simulator_keeps_a_per_run_step_budget() {
    let m = Hand::new(Robertson);
    let opts = SimOptions {
        rtol: 1e-6,
        atol: Some(vec![1e-8, 1e-10, 1e-8]),
        max_steps: 700,
        ..Default::default()
    };
    let mut sim = Simulator::new(&m, &opts).unwrap();
    let start = sim.initial_state(0.0);
    let first = sim.run(&start, 1e11, &OutputSpec::final_only()).unwrap();
    assert!(first.stats.steps > 350, "needs more than half the budget per run");
    for _ in 0..3 {
        let again = sim.run(&start, 1e11, &OutputSpec::final_only()).unwrap();
        assert_eq!(again.final_state.y, first.final_state.y);
        assert_eq!(again.stats.steps, first.stats.steps);
    }
}

/// `set_params` takes effect on the next run.
#[test]
fn set_params_changes_the_solution() {
    let m = Hand::new(HeatChain::new(2, vec![300.0, 300.0], [10.0, 2.0, 1.0, 280.0, 0.0]));
    let mut sim = Simulator::new(&m, &SimOptions::default()).unwrap();
    let start = sim.initial_state(0.0);
    let cold = sim.run(&start, 100.0, &OutputSpec::final_only()).unwrap();
    let mut p = m.default_params();
    p[4] = 100.0;
    sim.set_params(&p);
    let heated = sim.run(&start, 100.0, &OutputSpec::final_only()).unwrap();
    assert!(heated.final_state.y[0] > cold.final_state.y[0] + 1.0);
}

/// One simulator per worker thread: it must be `Send`.
#[test]
fn simulators_run_on_worker_threads() {
    fn assert_send<T: Send>(_: &T) {}
    let m = Hand::new(Thermostat);
    let sim = Simulator::new(&m, &SimOptions::default()).unwrap();
    assert_send(&sim);
    let finals: Vec<f64> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..2)
            .map(|k| {
                let m = &m;
                s.spawn(move || {
                    let mut sim = Simulator::new(m, &SimOptions::default()).unwrap();
                    let mut st = sim.initial_state(0.0);
                    st.y[0] = 15.0 + k as f64;
                    sim.run(&st, 100.0, &OutputSpec::final_only()).unwrap().final_state.y[0]
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(finals.iter().all(|t| (18.9..21.1).contains(t)), "{finals:?}");
}
