//! Coolant and air fits against CoolProp 8.0.0 (tests/data), and the
//! MODELLING.md values. The brief asks for 0.5 %.

mod common;
use common::Table;
use kirchhoff_media::{air, coolant};

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

#[test]
fn coolant_matches_coolprop() {
    let tab = Table::load("coolant_reference.csv");
    let mut worst = 0.0f64;
    for row in &tab.rows {
        let t = tab.get(row, "T_K");
        for (got, col) in [
            (coolant::cp(t).0, "cp"),
            (coolant::rho(t).0, "rho"),
            (coolant::mu(t).0, "mu"),
            (coolant::k(t).0, "k"),
        ] {
            worst = worst.max(rel(got, tab.get(row, col)));
        }
    }
    println!("coolant worst relative error {worst:.2e}");
    assert!(tab.rows.len() > 20);
    assert!(worst < 5e-3);
    // MODELLING.md: cp 3146 / 3312 / 3616, ρ 1079 / 1065 / 1019 at −10 / 20 / 90 °C; μ 12.8 mPa·s at −10 °C.
    for (tc, cp, rho) in [(-10.0, 3146.0, 1079.0), (20.0, 3312.0, 1065.0), (90.0, 3616.0, 1019.0)] {
        assert!((coolant::cp(tc + 273.15).0 - cp).abs() < 1.0);
        assert!((coolant::rho(tc + 273.15).0 - rho).abs() < 1.0);
    }
    assert!((coolant::mu(263.15).0 - 12.8e-3).abs() < 0.05e-3);
}

#[test]
fn air_matches_coolprop() {
    let tab = Table::load("air_reference.csv");
    let (mut w_rho, mut w_1atm) = (0.0f64, 0.0f64);
    for row in &tab.rows {
        let (t, p) = (tab.get(row, "T_K"), tab.get(row, "p_Pa"));
        w_rho = w_rho.max(rel(air::rho_tp(t, p).0, tab.get(row, "rho")));
        if p == air::P_ATM {
            w_rho = w_rho.max(rel(air::rho(t).0, tab.get(row, "rho")));
            for (got, col) in [
                (air::cp(t).0, "cp"),
                (air::mu(t).0, "mu"),
                (air::k(t).0, "k"),
                (air::pr(t).0, "Pr"),
            ] {
                w_1atm = w_1atm.max(rel(got, tab.get(row, col)));
            }
        }
    }
    println!("air worst relative error: rho {w_rho:.2e}, cp/mu/k/Pr {w_1atm:.2e}");
    assert!(w_rho < 5e-3 && w_1atm < 5e-3);
    // MODELLING.md: Pr 0.7141 / 0.7108 / 0.7073 and k 0.02281 / 0.02436 / 0.02625 at −20 / 0 / 25 °C.
    for (tc, pr, k) in [
        (-20.0, 0.7141, 0.02281),
        (0.0, 0.7108, 0.02436),
        (25.0, 0.7073, 0.02625),
    ] {
        assert!((air::pr(tc + 273.15).0 - pr).abs() < 2e-4, "Pr({tc})");
        assert!((air::k(tc + 273.15).0 - k).abs() < 2e-5, "k({tc})");
    }
}
