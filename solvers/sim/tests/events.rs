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
        assert_eq!(*u.last().unwrap(), if want.len() % 2 == 0 { 1.0 } else { 0.0 });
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
