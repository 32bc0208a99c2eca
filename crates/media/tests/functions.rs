//! The registry's external functions: metadata, exact partials against
//! central finite differences, and the cycle against MODELLING.md and the
//! CoolProp cycle table.

mod common;
use common::Table;
use kirchhoff_dae::Dimension;
use kirchhoff_media::cycle::{quasi_steady, CycleInput};
use kirchhoff_media::{registry, MediaError};

const K0: f64 = 273.15;

/// Argument sets per function, inside the working ranges (and a few just
/// outside, where the C¹ continuation must still differentiate exactly).
fn points(name: &str) -> Vec<Vec<f64>> {
    let temps = [
        K0 - 45.3,
        K0 - 20.1,
        K0 + 0.37,
        K0 + 33.3,
        K0 + 61.7,
        K0 + 89.9,
        // Inside the tolerated extrapolation above the 100 °C table end.
        K0 + 100.8,
    ];
    let pressures = [0.5e5, 1.3e5, 2.9e5, 6.1e5, 11.7e5, 21.9e5, 31.0e5];
    let t1 = || temps.iter().map(|&t| vec![t]).collect();
    match name {
        "r134a_tsat" => pressures.iter().map(|&p| vec![p]).collect(),
        "r134a_h_ps" => vec![
            vec![2.0e5, 1740.0],
            vec![10.2e5, 1750.0],
            vec![16.8e5, 1800.0],
            vec![3.3e5, 1900.0],
            vec![25e5, 1705.0],
        ],
        "r134a_T_ph" => vec![
            vec![2.0e5, 400e3],
            vec![10.2e5, 440e3],
            vec![16.8e5, 470e3],
            vec![3.3e5, 500e3],
            vec![25e5, 430e3],
        ],
        "r134a_h_tp" | "r134a_s_tp" => vec![
            vec![K0, 2.0e5],
            vec![K0 + 70.0, 10.2e5],
            vec![K0 + 110.0, 16.8e5],
            vec![K0 - 5.0, 1.2e5],
        ],
        "r134a_h_subcooled" => vec![
            vec![K0 + 35.0, 10.2e5],
            vec![K0 + 55.0, 16.8e5],
            vec![K0 + 70.0, 26.3e5],
        ],
        "r134a_h_evap_out" => vec![vec![K0 - 10.0, 5.0], vec![K0 - 27.3, 8.0], vec![K0 + 7.0, 3.0]],
        "r134a_h_cond_out" => vec![vec![K0 + 40.0, 5.0], vec![K0 + 62.1, 8.0], vec![K0 + 77.0, 3.0]],
        "r134a_h_compressor_out" | "r134a_T_compressor_out" => {
            vec![
                vec![K0 - 10.0, K0 + 40.0, 5.0, 0.7],
                vec![K0 - 20.0, K0 + 75.0, 5.0, 0.7],
                vec![K0 + 3.1, K0 + 55.5, 9.0, 0.62],
            ]
        }
        "r134a_cop_heating" => vec![
            vec![K0 - 10.0, K0 + 40.0, 5.0, 5.0, 0.7],
            vec![K0 - 20.0, K0 + 75.0, 5.0, 5.0, 0.7],
            vec![K0 + 3.1, K0 + 55.5, 9.0, 2.0, 0.62],
        ],
        "r134a_mdot" => vec![
            vec![K0 - 10.0, K0 + 60.0, 5.0, 0.7, 2500.0],
            vec![K0 - 20.0, K0 + 75.0, 8.0, 0.65, 4000.0],
        ],
        "air_rho_p" => vec![vec![K0 - 20.0, 101325.0], vec![K0 + 25.0, 80e3], vec![K0 + 90.0, 140e3]],
        n if n.starts_with("air_") || n.starts_with("coolant_") => {
            vec![vec![K0 - 30.0], vec![K0 - 1.3], vec![K0 + 25.0], vec![K0 + 88.8]]
        }
        _ => t1(),
    }
}

#[test]
fn every_gradient_matches_central_differences() {
    let reg = registry();
    let mut n = 0;
    for f in reg.iter() {
        let pts = points(f.name());
        assert!(!pts.is_empty());
        for x in pts {
            assert_eq!(x.len(), f.arg_dims().len(), "{}", f.name());
            let mut g = vec![0.0; x.len()];
            let v = f.eval_grad(&x, &mut g);
            assert!(v.is_finite(), "{} at {x:?}", f.name());
            // Bit for bit: the cycle functions' values have a path of their own.
            assert_eq!(
                v.to_bits(),
                f.eval(&x).to_bits(),
                "{}: eval and eval_grad differ",
                f.name()
            );
            for i in 0..x.len() {
                let h = 1e-5 * x[i].abs().max(1e-3);
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[i] += h;
                xm[i] -= h;
                let fd = (f.eval(&xp) - f.eval(&xm)) / (2.0 * h);
                // Relative 1e-6, with a floor for partials that nearly vanish
                // against the function's own scale.
                let tol = 1e-6 * g[i].abs().max(1e-4 * v.abs() / x[i].abs());
                assert!(
                    (fd - g[i]).abs() <= tol,
                    "{} ∂/∂x{i} at {x:?}: exact {} vs fd {fd}",
                    f.name(),
                    g[i]
                );
                n += 1;
            }
        }
    }
    assert!(n > 100, "{n} partials checked");
}

#[test]
fn registry_metadata() {
    let reg = registry();
    let names: Vec<&str> = reg.names().collect();
    for want in [
        "r134a_psat",
        "r134a_tsat",
        "r134a_h_vap",
        "r134a_h_liq",
        "r134a_s_vap",
        "r134a_h_ps",
        "r134a_T_ph",
        "r134a_h_compressor_out",
        "r134a_cop_heating",
        "coolant_cp",
        "coolant_rho",
        "coolant_mu",
        "air_rho",
        "air_rho_p",
        "air_mu",
        "air_k",
        "air_cp",
        "air_pr",
    ] {
        assert!(names.contains(&want), "{want} missing");
    }
    for f in reg.iter() {
        assert!(!f.doc().is_empty() && !f.doc().contains('\n'), "{} doc", f.name());
        assert!(f.doc().contains('['), "{}: doc names the result unit", f.name());
    }
    let psat = reg.get("r134a_psat").unwrap();
    assert_eq!(psat.arg_dims(), &[Dimension::TEMPERATURE]);
    assert_eq!(psat.result_dim(), Dimension([-1, 1, -2, 0, 0, 0, 0]));
    assert_eq!(reg.get("r134a_cop_heating").unwrap().arg_dims().len(), 5);
    assert!(reg.get("r134a_cop_heating").unwrap().result_dim().is_none());
    // A wrong arity is NaN, not a panic.
    assert!(psat.eval(&[]).is_nan());
    let mut g = [0.0; 2];
    assert!(psat.eval_grad(&[300.0, 1.0], &mut g).is_nan() && g[0].is_nan());
}

#[test]
fn cop_matches_modelling_md() {
    let cop = registry().get("r134a_cop_heating").unwrap().clone();
    for (te, tc, want) in [
        (-10.0, 40.0, 3.98),
        (-10.0, 60.0, 2.80),
        (-10.0, 75.0, 2.23),
        (-15.0, 75.0, 2.10),
        (-20.0, 75.0, 1.98),
    ] {
        let got = cop.eval(&[te + K0, tc + K0, 5.0, 5.0, 0.7]);
        // MODELLING.md rounds to two decimals.
        assert!((got - want).abs() <= 0.005 + 1e-9, "COP at {te}/{tc}: {got} vs {want}");
        let r = quasi_steady(&CycleInput {
            t_evap: te + K0,
            t_cond: tc + K0,
            superheat: 5.0,
            subcooling: 5.0,
            eta_is: 0.7,
        })
        .unwrap();
        assert!((r.cop_heating - got).abs() < 1e-12);
        assert!((r.cop_cooling - (got - 1.0)).abs() < 1e-12);
    }
    // At −10/60 a 2.5 kW compressor moves about 0.038 kg/s.
    let r = quasi_steady(&CycleInput {
        t_evap: K0 - 10.0,
        t_cond: K0 + 60.0,
        superheat: 5.0,
        subcooling: 5.0,
        eta_is: 0.7,
    })
    .unwrap();
    assert!((r.mass_flow(2500.0) - 0.0383).abs() < 5e-4, "{}", r.mass_flow(2500.0));
    let m = registry()
        .get("r134a_mdot")
        .unwrap()
        .eval(&[K0 - 10.0, K0 + 60.0, 5.0, 0.7, 2500.0]);
    assert!((m - r.mass_flow(2500.0)).abs() < 1e-12);
}

#[test]
fn cycle_matches_coolprop_table() {
    let tab = Table::load("r134a_cycle_reference.csv");
    let mut worst = [0.0f64; 5];
    for row in &tab.rows {
        let g = |c: &str| tab.get(row, c);
        let inp = CycleInput {
            t_evap: g("T_evap_K"),
            t_cond: g("T_cond_K"),
            superheat: g("dT_sh_K"),
            subcooling: g("dT_sc_K"),
            eta_is: g("eta_is"),
        };
        let r = quasi_steady(&inp).unwrap();
        let e = [
            r.h[0] - g("h1"),
            r.h[1] - g("h2"),
            r.h[2] - g("h3"),
            r.t2 - g("T2_K"),
            (r.cop_heating - g("cop_heating")) / g("cop_heating"),
        ];
        for i in 0..5 {
            worst[i] = worst[i].max(e[i].abs());
        }
        assert_eq!(r.h[3], r.h[2]);
    }
    println!(
        "cycle worst |Δh1| {:.3e} |Δh2| {:.3e} |Δh3| {:.3e} J/kg, |ΔT2| {:.3e} K, COP rel {:.3e}",
        worst[0], worst[1], worst[2], worst[3], worst[4]
    );
    assert!(worst[0] < 1.0 && worst[1] < 1.0 && worst[2] < 1.0, "{worst:?}");
    assert!(worst[3] < 1e-3 && worst[4] < 1e-5, "{worst:?}");
}

#[test]
fn cycle_rejects_meaningless_operating_points() {
    let base = CycleInput {
        t_evap: K0 - 10.0,
        t_cond: K0 + 40.0,
        superheat: 5.0,
        subcooling: 5.0,
        eta_is: 0.7,
    };
    for bad in [
        CycleInput {
            t_cond: K0 - 20.0,
            ..base
        },
        CycleInput { eta_is: 0.0, ..base },
        CycleInput { eta_is: 1.2, ..base },
        CycleInput {
            superheat: -1.0,
            ..base
        },
        CycleInput {
            t_evap: K0 - 80.0,
            ..base
        },
        CycleInput {
            t_cond: K0 + 99.0,
            ..base
        },
        CycleInput {
            eta_is: f64::NAN,
            ..base
        },
    ] {
        assert!(matches!(quasi_steady(&bad), Err(MediaError::OutOfRange(_))), "{bad:?}");
    }
}

/// The value-only R134a functions give the full functions' values to the bit
/// over and beyond the tables: superheated vapour, subcooled liquid in the
/// table and in its blend into the equation of state, the pressure blend at
/// the top, and outside the grids.
#[test]
fn value_only_refrigerant_functions_are_the_full_ones_to_the_bit() {
    use kirchhoff_media::r134a::fast;
    let mut n = 0;
    for i in 0..60 {
        // 0.2 to 45 bar on a log scale, so the top blend and beyond are hit.
        let p = 0.2e5 * (225.0f64).powf(i as f64 / 59.0);
        let ts = fast::t_sat(p).0;
        for k in 0..40 {
            let dt = -60.0 + 4.0 * k as f64;
            let t = ts + dt;
            let (h, s) = fast::hs_tp(t, p);
            let (hv, sv) = fast::hs_tp_value(t, p);
            assert_eq!(
                (hv.to_bits(), sv.to_bits()),
                (h.0.to_bits(), s.0.to_bits()),
                "hs_tp({t}, {p})"
            );
            let hl = fast::h_subcooled(t, p).0;
            assert_eq!(
                fast::h_subcooled_value(t, p).to_bits(),
                hl.to_bits(),
                "h_subcooled({t}, {p})"
            );
            let s = 900.0 + 30.0 * k as f64;
            assert_eq!(
                fast::h_ps_value(p, s).to_bits(),
                fast::h_ps(p, s).0.to_bits(),
                "h_ps({p}, {s})"
            );
            n += 1;
        }
    }
    assert_eq!(n, 2400);
}
