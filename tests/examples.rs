//! The example systems end to end through the facade: the flat, `--emit dae`
//! and `--emit blt` dumps are reviewed in snapshots, the compiled Jacobian is
//! checked against central finite differences, and every example simulates.

use kirchhoff::codegen::System;
use kirchhoff::{Model, Session, SimSpec};
use std::path::PathBuf;

const EXAMPLES: [&str; 7] = [
    "two_masses",
    "rc_circuit",
    "chain",
    "algebraic_loop",
    "thermostat",
    "features",
    "grid",
];

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("systems/examples")
        .join(format!("{name}.toml"))
}

fn compile(name: &str) -> Model {
    let mut s = Session::new();
    match s.compile_file(path(name)) {
        Ok(m) => m,
        Err(e) => panic!("{name}: {e}"),
    }
}

/// The three dumps a person reads to review what the compiler did.
fn dumps(m: &Model) -> String {
    format!(
        "=== flat ===\n{}\n=== dae ===\n{}\n=== blt ===\n{}",
        m.dae(),
        kirchhoff::analysis::dae_text(m.causal(), m.dae()),
        kirchhoff::analysis::blt_text(m.causal(), m.dae())
    )
}

#[test]
fn dumps_of_every_example() {
    let mut settings = insta::Settings::clone_current();
    settings.set_prepend_module_to_snapshot(false);
    settings.bind(|| {
        for name in EXAMPLES {
            insta::assert_snapshot!(name, dumps(&compile(name)));
        }
    });
}

/// Compares the analytic Jacobian at `y` with central differences of `rhs`;
/// returns the largest error relative to the row's scale.
fn jacobian_error(m: &Model, t: f64, y: &[f64], d: &[f64], p: &[f64]) -> f64 {
    let c = m.compiled();
    let n = c.n();
    let mut ws = c.workspace();
    let pat = c.jacobian_pattern().clone();
    let mut vals = vec![0.0; pat.nnz()];
    c.jacobian(t, y, d, p, &mut ws, &mut vals).expect("jacobian");
    // Dense analytic Jacobian, zero outside the pattern.
    let mut jac = vec![vec![0.0; n]; n];
    for j in 0..n {
        for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
            jac[pat.row_idx[k]][j] = vals[k];
        }
    }
    let mut fd = vec![vec![0.0; n]; n];
    let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
    let nominal = c.nominal().to_vec();
    for j in 0..n {
        let h = 1e-6 * y[j].abs().max(nominal[j].abs()).max(1e-3);
        let mut yp = y.to_vec();
        yp[j] += h;
        c.rhs(t, &yp, d, p, &mut ws, &mut fp).expect("rhs");
        yp[j] = y[j] - h;
        c.rhs(t, &yp, d, p, &mut ws, &mut fm).expect("rhs");
        for i in 0..n {
            fd[i][j] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let mut worst: f64 = 0.0;
    for i in 0..n {
        // Entries are compared relative to the largest entry of their row,
        // so that structural zeros next to large entries are not judged
        // against zero.
        let scale = jac[i]
            .iter()
            .chain(&fd[i])
            .fold(0.0f64, |a, v| a.max(v.abs()))
            .max(1e-12);
        for j in 0..n {
            let e = (jac[i][j] - fd[i][j]).abs() / scale;
            if e > 1e-6 {
                eprintln!(
                    "J[{i}][{j}] ({} / {}): analytic {} vs fd {}",
                    c.y_names()[i],
                    c.y_names()[j],
                    jac[i][j],
                    fd[i][j]
                );
            }
            worst = worst.max(e);
        }
    }
    worst
}

#[test]
fn jacobians_match_finite_differences() {
    for name in EXAMPLES {
        let m = compile(name);
        let c = m.compiled();
        let p = c.default_params();
        let mut y = vec![0.0; c.n()];
        let mut d = vec![0.0; c.n_discrete()];
        c.start(&p, &mut y, &mut d);
        let e0 = jacobian_error(&m, 0.0, &y, &d, &p);
        assert!(e0 <= 1e-6, "{name}: Jacobian error {e0:e} at the start point");
        // A perturbed point away from the start values, at a later time.
        let nominal = c.nominal().to_vec();
        let yp: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(j, v)| v * (1.0 + 0.05 * ((j + 1) as f64).sin()) + 0.1 * nominal[j] * ((j + 2) as f64).cos())
            .collect();
        let e1 = jacobian_error(&m, 0.7, &yp, &d, &p);
        assert!(e1 <= 1e-6, "{name}: Jacobian error {e1:e} at a perturbed point");
    }
}

#[test]
fn every_example_simulates() {
    for name in EXAMPLES {
        let m = compile(name);
        let t_end = match name {
            "thermostat" => 7200.0,
            "rc_circuit" => 0.5,
            "grid" => 2000.0,
            _ => 60.0,
        };
        let spec = SimSpec {
            t_end,
            interval: Some(t_end / 20.0),
            ..SimSpec::default()
        };
        let out = match m.simulate(&m.params(), &spec) {
            Ok(o) => o,
            Err(e) => panic!("{name}: {e}"),
        };
        assert!(out.time().len() >= 21, "{name}: {} samples", out.time().len());
        for v in out.names() {
            let s = out.series(v).unwrap();
            assert!(s.iter().all(|x| x.is_finite()), "{name}: `{v}` is not finite");
        }
    }
}

#[test]
fn examples_behave_physically() {
    // Two bodies through a wall: energy is conserved and the temperatures
    // approach each other.
    let m = compile("two_masses");
    let out = m
        .simulate(
            &m.params(),
            &SimSpec {
                t_end: 600.0,
                interval: Some(60.0),
                ..SimSpec::default()
            },
        )
        .unwrap();
    let (h, c) = (out.series("hot.T").unwrap(), out.series("cold.T").unwrap());
    let energy = |i: usize| 1000.0 * h[i] + 2000.0 * c[i];
    let last = h.len() - 1;
    assert!((energy(last) - energy(0)).abs() < 1e-4 * energy(0));
    assert!(h[last] - c[last] < 0.5 * (h[0] - c[0]));

    // RC circuit: v(t) = V (1 - exp(-t / tau)) with tau = 100 ms.
    let m = compile("rc_circuit");
    let out = m
        .simulate(
            &m.params(),
            &SimSpec {
                t_end: 0.3,
                interval: Some(0.1),
                ..SimSpec::default()
            },
        )
        .unwrap();
    let v = out.final_value("c.v").unwrap();
    assert!((v - 12.0 * (1.0 - (-3.0f64).exp())).abs() < 1e-3, "c.v = {v}");

    // Thermostat: the room stays within the hysteresis band once inside it.
    let m = compile("thermostat");
    let out = m
        .simulate(
            &m.params(),
            &SimSpec {
                t_end: 20000.0,
                interval: Some(100.0),
                ..SimSpec::default()
            },
        )
        .unwrap();
    let t = out.series("room.T").unwrap();
    assert!(
        t.iter().all(|&x| x > 292.15 - 0.1 && x < 294.15 + 0.1),
        "room.T left the band"
    );

    // Plate: 20 W into cell 6 (row 2, cell 2), which leaks to the edge
    // through one conductor (G = 1 W/K) and settles near 320 K; cells
    // 7 and 8 beyond it follow; row 1 is not heated and stays at 300 K.
    let m = compile("grid");
    let out = m
        .simulate(
            &m.params(),
            &SimSpec {
                t_end: 5000.0,
                interval: Some(50.0),
                ..SimSpec::default()
            },
        )
        .unwrap();
    let hot = out.final_value("plate.cap[6].T").unwrap();
    assert!((hot - 320.0).abs() < 0.5, "plate.cap[6].T = {hot}");
    let far = out.final_value("plate.cap[8].T").unwrap();
    assert!((far - hot).abs() < 1.0, "plate.cap[8].T = {far}");
    let cool = out.series("plate.cap[3].T").unwrap();
    assert!(cool.iter().all(|&x| (x - 300.0).abs() < 1e-6));
    // The reset generated for cell 6 fires once it passes T_max.
    let mut p = m.params();
    p.set("plate.T_max", 310.0).unwrap();
    let out = m
        .simulate(
            &p,
            &SimSpec {
                t_end: 5000.0,
                interval: Some(10.0),
                ..SimSpec::default()
            },
        )
        .unwrap();
    let t6 = out.series("plate.cap[6].T").unwrap();
    let peak = t6.iter().cloned().fold(f64::MIN, f64::max);
    assert!(peak < 310.5, "peak {peak}");
    assert!(t6.windows(2).any(|w| w[0] - w[1] > 20.0), "no reset seen");
}
