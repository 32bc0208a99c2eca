//! Events: hysteresis switching, state resets, and an analytic linear DAE.

use kirchhoff_sim::testing::{BouncingBall, Hand, HeatChain, Thermostat};
use kirchhoff_sim::{simulate, Method, OutputSpec, OutputTimes, SimOptions, SimResult, System};

/// Times where the output `name` jumps (two rows at the same time).
fn jumps(r: &SimResult, name: &str) -> Vec<f64> {
    let col = r.column(name).unwrap();
    let mut out = vec![];
    for k in 1..r.t.len() {
        if r.t[k] == r.t[k - 1] && col[k] != col[k - 1] {
            out.push(r.t[k]);
        }
    }
    out
}

fn thermostat_switch_times(t_end: f64) -> Vec<f64> {
    // C = 100, G = 1, P = 40, T_a = 0, T_lo = 19, T_hi = 21, T0 = 15.
    let tau = 100.0;
    let mut t = tau * ((15.0f64 - 40.0) / (21.0 - 40.0)).ln();
    // Cooling 21 -> 19 towards 0 and heating 19 -> 21 towards 40 take the same time.
    let half = tau * (21.0f64 / 19.0).ln();
    let mut v = vec![];
    while t < t_end {
        v.push(t);
        t += half;
    }
    v
}

#[test]
fn thermostat_switching_times_match_analytic() {
    let m = Hand::new(Thermostat);
    // ESDIRK34's dense output is a cubic Hermite interpolant, less accurate
    // between steps than BDF's, so it needs a tighter tolerance for the
    // same root-time accuracy.
    for (method, rtol) in [(Method::Bdf, 1e-10), (Method::Esdirk34, 1e-12)] {
        let opts = SimOptions {
            method,
            rtol,
            atol_scale: rtol / 10.0,
            ..Default::default()
        };
        let r = simulate(&m, &m.default_params(), 0.0, 200.0, &opts, &OutputSpec::steps()).unwrap();
        let got = jumps(&r, "u");
        let want = thermostat_switch_times(200.0);
        assert_eq!(got.len(), want.len(), "{method:?}: {got:?} vs {want:?}");
        let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        eprintln!(
            "thermostat {method:?}: {} switches, max time error {err:e}, stats {:?}",
            got.len(),
            r.stats
        );
        assert!(err < 1e-6, "{method:?}: switching time error {err}");
        assert_eq!(r.stats.events, want.len());
        // Hysteresis: u alternates starting from off (it starts on).
        let u = r.column("u").unwrap();
        assert_eq!(u[0], 1.0);
        assert_eq!(*u.last().unwrap(), if want.len() & 1 == 0 { 1.0 } else { 0.0 });
    }
}

#[test]
fn bouncing_ball_resets_velocity_at_impacts() {
    let m = Hand::new(BouncingBall);
    let (g, e, h0): (f64, f64, f64) = (9.81, 0.8, 1.0);
    let opts = SimOptions {
        rtol: 1e-10,
        atol_scale: 1e-12,
        ..Default::default()
    };
    let r = simulate(&m, &m.default_params(), 0.0, 3.0, &opts, &OutputSpec::steps()).unwrap();
    let got = jumps(&r, "impacts");
    let t1 = (2.0 * h0 / g).sqrt();
    let v1 = g * t1;
    let mut want = vec![t1];
    let mut k = 1;
    while *want.last().unwrap() + 2.0 * e.powi(k) * v1 / g < 3.0 {
        let next = want.last().unwrap() + 2.0 * e.powi(k) * v1 / g;
        want.push(next);
        k += 1;
    }
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!(
        "ball: {} impacts, max time error {err:e}, stats {:?}",
        got.len(),
        r.stats
    );
    assert!(err < 1e-6, "impact time error {err}");
    // Right after impact k the velocity is e^k v1 upwards.
    let v = r.column("v").unwrap();
    for (i, &ti) in got.iter().enumerate() {
        let row = (1..r.t.len()).find(|&j| r.t[j] == ti && r.t[j - 1] == ti).unwrap();
        let want_v = e.powi(i as i32 + 1) * v1;
        assert!(
            (v[row] - want_v).abs() < 1e-6,
            "impact {i}: v = {} want {want_v}",
            v[row]
        );
        assert!(
            (v[row - 1] + want_v / e).abs() < 1e-6,
            "impact {i}: pre-impact v = {}",
            v[row - 1]
        );
    }
    assert_eq!(r.final_state.d, vec![want.len() as f64]);
}

/// Free-ended chain of equal capacitors: `T' = -(G/C) L T` with the path
/// Laplacian `L`, eigenvalues `2 (1 - cos(k pi / N))`, eigenvectors
/// `cos(k pi (i + 1/2) / N)`.
#[test]
fn heat_chain_matches_eigen_solution() {
    let n = 5;
    let t0: Vec<f64> = (0..n)
        .map(|i| 300.0 + 10.0 * i as f64 + if i == 2 { 25.0 } else { 0.0 })
        .collect();
    let (c, g) = (2.0, 3.0);
    let m = Hand::new(HeatChain::new(n, t0.clone(), [c, g, 0.0, 0.0, 0.0]));
    let times = vec![0.1, 0.5, 1.0, 2.0, 5.0];
    let out = OutputSpec {
        times: OutputTimes::At(times.clone()),
        vars: None,
        snapshots: Vec::new(),
    };
    let opts = SimOptions {
        rtol: 1e-9,
        atol_scale: 1e-10,
        ..Default::default()
    };
    let r = simulate(&m, &m.default_params(), 0.0, 5.0, &opts, &out).unwrap();
    assert_eq!(r.t, times);
    let pi = std::f64::consts::PI;
    let v = |k: usize, i: usize| (k as f64 * pi * (i as f64 + 0.5) / n as f64).cos();
    let coef: Vec<f64> = (0..n)
        .map(|k| {
            let num: f64 = (0..n).map(|i| t0[i] * v(k, i)).sum();
            let den: f64 = (0..n).map(|i| v(k, i) * v(k, i)).sum();
            num / den
        })
        .collect();
    let mut worst: f64 = 0.0;
    for (row, &t) in r.values.iter().zip(&times) {
        let exact: Vec<f64> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|k| coef[k] * (-(g / c) * 2.0 * (1.0 - (k as f64 * pi / n as f64).cos()) * t).exp() * v(k, i))
                    .sum()
            })
            .collect();
        for i in 0..n {
            worst = worst.max((row[2 * i] - exact[i]).abs());
            let q = if i + 1 < n { g * (exact[i] - exact[i + 1]) } else { 0.0 };
            worst = worst.max((row[2 * i + 1] - q).abs() / g);
        }
    }
    eprintln!("heat chain: worst abs error {worst:e}, stats {:?}", r.stats);
    assert!(worst < 1e-5, "worst {worst}");
}

/// `x' = u` with `u` toggled at sample instants every 0.7 s (time events).
struct Pulse;

impl kirchhoff_sim::testing::HandModel for Pulse {
    fn names(&self) -> Vec<String> {
        vec!["x".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true]
    }
    fn params(&self) -> Vec<f64> {
        vec![0.7]
    }
    fn n_discrete(&self) -> usize {
        1
    }
    fn start(&self, _p: &[f64], y: &mut [f64], d: &mut [f64]) {
        y[0] = 0.0;
        d[0] = 1.0;
    }
    fn rhs(&self, _t: f64, _y: &[f64], d: &[f64], _p: &[f64], out: &mut [f64]) -> Result<(), kirchhoff_sim::EvalError> {
        out[0] = d[0];
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], w: &mut kirchhoff_sim::testing::JacWriter) {
        w.set(0, 0, 0.0);
    }
    fn next_time_event(&self, t: f64, _d: &[f64], p: &[f64]) -> Option<f64> {
        Some(((t / p[0] + 1e-9).floor() + 1.0) * p[0])
    }
    fn update_discrete(
        &self,
        mode: kirchhoff_sim::EventMode,
        t: f64,
        _y: &mut [f64],
        d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
    ) -> bool {
        let k = t / p[0];
        let at_sample = t > 0.0 && (k - k.round()).abs() < 1e-9;
        if mode == kirchhoff_sim::EventMode::Event && at_sample && d[0] == d_pre[0] {
            d[0] = 1.0 - d_pre[0];
            return true;
        }
        false
    }
    fn extra_output_names(&self) -> Vec<String> {
        vec!["u".into()]
    }
    fn extra_outputs(&self, _t: f64, _y: &[f64], d: &[f64], _p: &[f64], out: &mut [f64]) {
        out[0] = d[0];
    }
}

#[test]
fn time_events_toggle_at_sample_instants() {
    let m = Hand::new(Pulse);
    let out = OutputSpec {
        times: OutputTimes::At(vec![1.0, 2.0, 2.8, 3.5]),
        vars: None,
        snapshots: Vec::new(),
    };
    let r = simulate(&m, &m.default_params(), 0.0, 3.5, &SimOptions::default(), &out).unwrap();
    assert_eq!(r.t, vec![1.0, 2.0, 2.8, 3.5]);
    let x = r.column("x").unwrap();
    // On during [0, 0.7), [1.4, 2.1), [2.8, 3.5).
    for (got, want) in x.iter().zip([0.7, 1.3, 1.4, 2.1]) {
        assert!((got - want).abs() < 1e-9, "x = {got}, want {want}");
    }
    // The row at the event instant 2.8 shows the post-event value.
    assert_eq!(r.column("u").unwrap(), vec![0.0, 1.0, 1.0, 1.0]);
    assert_eq!(r.stats.events, 4);
    let steps = simulate(
        &m,
        &m.default_params(),
        0.0,
        3.5,
        &SimOptions::default(),
        &OutputSpec::steps(),
    )
    .unwrap();
    let sw = jumps(&steps, "u");
    assert_eq!(sw.len(), 4);
    for (k, t) in sw.iter().enumerate() {
        assert!((t - 0.7 * (k + 1) as f64).abs() < 1e-12, "{sw:?}");
    }
}
