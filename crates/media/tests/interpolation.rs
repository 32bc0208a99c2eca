//! Interpolation error of the fast tables against the equation of state at
//! points between the nodes, over the working range, and C¹ continuity.

use kirchhoff_media::r134a::{fast, saturation_t, Eos};

#[test]
fn saturation_interpolants_track_the_eos() {
    let mut w = [0.0f64; 7];
    let n = 1500;
    for k in 0..n {
        // −50..100 °C, never on a node.
        let t = 223.15 + 150.0 * (k as f64 + 0.377) / n as f64;
        let s = saturation_t(t).unwrap();
        let e = [
            (fast::p_sat(t).0 - s.p) / s.p,
            fast::h_liq(t).0 - s.liq.h,
            fast::h_vap(t).0 - s.vap.h,
            fast::s_liq(t).0 - s.liq.s,
            fast::s_vap(t).0 - s.vap.s,
            (fast::rho_vap(t).0 - s.vap.rho) / s.vap.rho,
            fast::t_sat(s.p).0 - t,
        ];
        for i in 0..7 {
            w[i] = w[i].max(e[i].abs());
        }
    }
    println!(
        "saturation −50..100 °C: p rel {:.1e}, h_liq {:.1e} J/kg, h_vap {:.1e} J/kg, s_liq {:.1e}, s_vap {:.1e} J/(kg·K), rho_vap rel {:.1e}, T_sat(p) {:.1e} K",
        w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    );
    assert!(
        w[0] < 1e-7 && w[1] < 0.5 && w[2] < 0.5 && w[3] < 1e-3 && w[4] < 1e-3 && w[5] < 1e-5 && w[6] < 1e-5,
        "{w:?}"
    );
}

#[test]
fn superheated_interpolants_track_the_eos() {
    let eos = Eos;
    let mut w = [0.0f64; 5];
    for a in 0..41 {
        // Saturation temperature −50..90 °C, off the ln p nodes.
        let ts = 223.15 + 140.0 * (a as f64 + 0.41) / 41.0;
        let p = saturation_t(ts).unwrap().p;
        for b in 0..31 {
            // From 0.1 K superheat to 160 °C.
            let t = ts + 0.1 + (433.15 - ts - 0.1) * (b as f64 + 0.29) / 31.0;
            let st = eos.state_tp(t, p).unwrap();
            let ((h, _, _), (s, _, _)) = fast::hs_tp(t, p);
            let e = [
                h - st.h,
                s - st.s,
                fast::h_ps(p, st.s).0 - st.h,
                fast::t_ph(p, st.h).0 - st.t,
                0.0,
            ];
            for i in 0..4 {
                w[i] = w[i].max(e[i].abs());
            }
        }
        // Subcooled liquid up to 10 K below saturation at the same pressure.
        for dt in [1.0, 3.7, 6.2, 10.0] {
            let t = ts - dt;
            if t < 223.15 {
                continue;
            }
            let st = eos.state_tp(t, p).unwrap();
            w[4] = w[4].max((fast::h_subcooled(t, p).0 - st.h).abs());
        }
    }
    println!(
        "superheated (T_sat −50..90 °C, T to 160 °C): h(T,p) {:.1e} J/kg, s(T,p) {:.1e} J/(kg·K), h(p,s) {:.1e} J/kg, T(p,h) {:.1e} K; subcooled h {:.1e} J/kg",
        w[0], w[1], w[2], w[3], w[4]
    );
    assert!(
        w[0] < 5.0 && w[1] < 1e-2 && w[2] < 0.1 && w[3] < 1e-4 && w[4] < 0.1,
        "{w:?}"
    );
}

#[test]
fn interpolants_are_c1_across_cells_and_table_edges() {
    // Left and right derivatives at a cell boundary agree: compare one-sided
    // differences of the value with the analytic derivative on both sides.
    let tb = fast::tables();
    let g = &tb.sat_t.p.grid;
    for i in [1usize, 100, 399, g.n() - 1] {
        let x = g.x(i);
        let e = 1e-7;
        let (_, dl) = fast::p_sat(x - e);
        let (_, dr) = fast::p_sat(x + e);
        assert!((dl - dr).abs() < 1e-6 * dl.abs(), "node {i}: {dl} vs {dr}");
    }
    // Continuation beyond the table is linear with the boundary slope.
    let (p0, d0) = fast::p_sat(g.x0());
    let (p1, d1) = fast::p_sat(g.x0() - 2.0);
    assert!((d1 - d0).abs() < 1e-9 * d0 && (p1 - (p0 - 2.0 * d0)).abs() < 1e-9 * p0);
    // Below the saturated-vapour line h(p, s) continues with slope T_sat,
    // which is the exact two-phase enthalpy to first order.
    let p = 10e5;
    let sat = Eos.saturation_p(p).unwrap();
    let s = sat.vap.s - 20.0;
    let two_phase = sat.liq.h + sat.t * (s - sat.liq.s);
    let (h, _, dh_ds) = fast::h_ps(p, s);
    assert!((h - two_phase).abs() < 0.5, "{h} vs {two_phase}");
    assert!((dh_ds - sat.t).abs() < 1e-3);
    assert!(fast::h_ps(-1.0, 1700.0).0.is_nan());
}
