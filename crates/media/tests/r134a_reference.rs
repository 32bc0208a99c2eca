//! R134a against CoolProp 8.0.0 (tests/data/r134a_reference.csv) and the
//! values quoted in MODELLING.md, for the equation of state itself and for
//! the fast interpolants.

mod common;
use common::Table;
use kirchhoff_media::r134a::{fast, saturation_p, saturation_t, Eos};

// Tolerances of the brief: 0.05 % in pressure, 0.1 kJ/kg in enthalpy,
// 0.1 J/(kg·K) in entropy, 0.05 % in density.
const P_REL: f64 = 5e-4;
const H_ABS: f64 = 100.0;
const S_ABS: f64 = 0.1;
const RHO_REL: f64 = 5e-4;

struct Worst(&'static str, f64);
impl Worst {
    fn see(&mut self, e: f64) {
        self.1 = self.1.max(e.abs());
    }
    fn check(&self, tol: f64) {
        println!("{}: worst {:.3e} (tolerance {tol:.1e})", self.0, self.1);
        assert!(self.1 <= tol, "{} worst error {} above {}", self.0, self.1, tol);
    }
}

#[test]
fn saturation_matches_coolprop() {
    let tab = Table::load("r134a_reference.csv");
    let mut n = 0;
    let (mut ep, mut eh, mut es, mut er) = (
        Worst("eos p", 0.0),
        Worst("eos h", 0.0),
        Worst("eos s", 0.0),
        Worst("eos rho", 0.0),
    );
    let (mut fp, mut fh, mut fs, mut fr) = (
        Worst("fast p", 0.0),
        Worst("fast h", 0.0),
        Worst("fast s", 0.0),
        Worst("fast rho", 0.0),
    );
    let mut ft = Worst("fast T_sat(p)", 0.0);
    for row in &tab.rows {
        let liquid = match row[0].as_str() {
            "sat_liq" => true,
            "sat_vap" => false,
            _ => continue,
        };
        n += 1;
        let t = tab.get(row, "T_K");
        let (p, h, s, rho) = (
            tab.get(row, "p_Pa"),
            tab.get(row, "h_J_kg"),
            tab.get(row, "s_J_kgK"),
            tab.get(row, "rho_kg_m3"),
        );
        let sat = saturation_t(t).unwrap();
        let ph = if liquid { sat.liq } else { sat.vap };
        ep.see((sat.p - p) / p);
        eh.see(ph.h - h);
        es.see(ph.s - s);
        er.see((ph.rho - rho) / rho);
        fp.see((fast::p_sat(t).0 - p) / p);
        let (fh_, fs_, fr_) = if liquid {
            (fast::h_liq(t).0, fast::s_liq(t).0, fast::rho_liq(t).0)
        } else {
            (fast::h_vap(t).0, fast::s_vap(t).0, fast::rho_vap(t).0)
        };
        fh.see(fh_ - h);
        fs.see(fs_ - s);
        fr.see((fr_ - rho) / rho);
        ft.see(fast::t_sat(p).0 - t);
        // The inverse solve returns the same temperature.
        assert!((saturation_p(p).unwrap().t - t).abs() < 1e-6);
    }
    assert_eq!(n, 98);
    ep.check(P_REL);
    eh.check(H_ABS);
    es.check(S_ABS);
    er.check(RHO_REL);
    fp.check(P_REL);
    fh.check(H_ABS);
    fs.check(S_ABS);
    fr.check(RHO_REL);
    ft.check(1e-3);
}

#[test]
fn superheated_and_inverse_functions_match_coolprop() {
    let tab = Table::load("r134a_reference.csv");
    let eos = Eos;
    let mut counts = (0, 0);
    let (mut eh, mut es, mut fh, mut fs) = (
        Worst("eos h(T,p)", 0.0),
        Worst("eos s(T,p)", 0.0),
        Worst("fast h(T,p)", 0.0),
        Worst("fast s(T,p)", 0.0),
    );
    let (mut ehps, mut etph, mut fhps, mut ftph) = (
        Worst("eos h(p,s)", 0.0),
        Worst("eos T(p,h)", 0.0),
        Worst("fast h(p,s)", 0.0),
        Worst("fast T(p,h)", 0.0),
    );
    for row in &tab.rows {
        let (t, p, h, s) = (
            tab.get(row, "T_K"),
            tab.get(row, "p_Pa"),
            tab.get(row, "h_J_kg"),
            tab.get(row, "s_J_kgK"),
        );
        match row[0].as_str() {
            "superheated" => {
                counts.0 += 1;
                let st = eos.state_tp(t, p).unwrap();
                eh.see(st.h - h);
                es.see(st.s - s);
                let ((h1, _, _), (s1, _, _)) = fast::hs_tp(t, p);
                fh.see(h1 - h);
                fs.see(s1 - s);
            }
            "isentropic" => counts.1 += 1,
            _ => continue,
        }
        // Every superheated and isentropic row checks the inverse pair.
        ehps.see(eos.h_ps(p, s).unwrap() - h);
        etph.see(eos.t_ph(p, h).unwrap() - t);
        fhps.see(fast::h_ps(p, s).0 - h);
        ftph.see(fast::t_ph(p, h).0 - t);
    }
    assert!(counts.0 > 100 && counts.1 == 105, "{counts:?}");
    eh.check(H_ABS);
    es.check(S_ABS);
    fh.check(H_ABS);
    fs.check(S_ABS);
    ehps.check(H_ABS);
    fhps.check(H_ABS);
    etph.check(0.01);
    ftph.check(0.01);
}

#[test]
fn modelling_md_values() {
    // (T °C, p_sat, h_liq, h_vap, s_vap) from MODELLING.md.
    let table = [
        (-10.0, 200603.3, 186696.6, 392664.9, 1733.35),
        (0.0, 292803.2, 200000.0, 398603.5, 1727.09),
        (20.0, 571706.9, 227467.7, 409748.3, 1718.04),
        (40.0, 1016593.0, 256409.2, 419428.5, 1711.06),
        (60.0, 1681784.2, 287504.7, 426629.6, 1702.42),
    ];
    for (tc, p, hl, hv, sv) in table {
        let t = tc + 273.15;
        let sat = saturation_t(t).unwrap();
        // The quoted values are rounded to their last digit.
        assert!((sat.p - p).abs() < 0.1, "p_sat({tc}) = {}", sat.p);
        assert!(
            (sat.liq.h - hl).abs() < 0.1 && (sat.vap.h - hv).abs() < 0.1,
            "h at {tc}"
        );
        assert!((sat.vap.s - sv).abs() < 0.01, "s_vap({tc}) = {}", sat.vap.s);
        assert!((fast::p_sat(t).0 - p).abs() < 0.1);
        assert!((fast::h_liq(t).0 - hl).abs() < 0.2 && (fast::h_vap(t).0 - hv).abs() < 0.2);
        assert!((fast::s_vap(t).0 - sv).abs() < 0.01);
    }
    // IIR reference state: s = 1 kJ/(kg·K) for saturated liquid at 0 °C.
    assert!((saturation_t(273.15).unwrap().liq.s - 1000.0).abs() < 1e-3);
    // Isentropic compression of saturated vapour at 0 °C to p_sat(40 °C).
    let s1 = saturation_t(273.15).unwrap().vap.s;
    let p2 = saturation_t(313.15).unwrap().p;
    let st = Eos.state_ps(p2, s1).unwrap();
    assert!((st.h - 424484.1).abs() < 0.1, "h2s = {}", st.h);
    assert!((st.t - 273.15 - 44.49).abs() < 0.005, "T2s = {}", st.t);
    let (h_fast, _, _) = fast::h_ps(p2, fast::s_vap(273.15).0);
    assert!((h_fast - 424484.1).abs() < 1.0, "fast h2s = {h_fast}");
    assert!((fast::t_ph(p2, h_fast).0 - 273.15 - 44.49).abs() < 0.005);
    // Saturation temperature at 30 bar: 86.2 °C.
    assert!((saturation_p(30e5).unwrap().t - 273.15 - 86.2).abs() < 0.01);
    assert!((fast::t_sat(30e5).0 - 273.15 - 86.2).abs() < 0.01);
    // Critical constants as CoolProp has them.
    assert_eq!(kirchhoff_media::r134a::T_CRIT, 374.21);
    assert!((kirchhoff_media::r134a::MOLAR_MASS - 0.102032).abs() < 1e-12);
}

#[test]
fn bad_inputs_are_errors() {
    use kirchhoff_media::MediaError;
    assert!(matches!(saturation_t(400.0), Err(MediaError::OutOfRange(_))));
    assert!(matches!(saturation_t(f64::NAN), Err(MediaError::OutOfRange(_))));
    assert!(matches!(saturation_p(-1.0), Err(MediaError::OutOfRange(_))));
    assert!(matches!(saturation_p(5e6), Err(MediaError::OutOfRange(_))));
    assert!(matches!(Eos.state_tp(300.0, -5.0), Err(MediaError::OutOfRange(_))));
    // Entropy below the saturated vapour at that pressure is not superheated.
    assert!(matches!(Eos.state_ps(1e6, 1200.0), Err(MediaError::OutOfRange(_))));
    // Below the saturated liquid there is no two-phase answer either.
    assert!(matches!(Eos.h_ps(1e6, 500.0), Err(MediaError::OutOfRange(_))));
}
