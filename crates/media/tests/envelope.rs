//! The R134a functions as equations call them (the registry), against
//! CoolProp over the heat pump's whole operating envelope
//! (tests/data/r134a_envelope_reference.csv, written by
//! `tools/media/gen_reference.py envelope`): saturation from −50 to 100 °C,
//! superheated vapour up to 40 bar and 150 °C, subcooled liquid down to 60 K
//! below saturation. Issue 17's tolerances: 0.1 kJ/kg in h, 0.05 % in p.

mod common;
use common::Table;
use kirchhoff_media::registry;

const P_REL: f64 = 5e-4;
const H_ABS: f64 = 100.0;
const S_ABS: f64 = 0.1;
const T_ABS: f64 = 0.01;

struct Worst {
    name: &'static str,
    err: f64,
    at: String,
}

impl Worst {
    fn new(name: &'static str) -> Worst {
        Worst {
            name,
            err: 0.0,
            at: String::new(),
        }
    }
    fn see(&mut self, e: f64, at: impl FnOnce() -> String) {
        // NaN counts as the worst error of all.
        if e.is_nan() || e.abs() > self.err {
            self.err = if e.is_nan() { f64::INFINITY } else { e.abs() };
            self.at = at();
        }
    }
    fn check(&self, tol: f64) {
        println!(
            "{}: worst {:.3e} at {} (tolerance {tol:.1e})",
            self.name, self.err, self.at
        );
        assert!(
            self.err <= tol,
            "{} worst error {} at {} above {tol}",
            self.name,
            self.err,
            self.at
        );
    }
}

fn call(name: &str, args: &[f64]) -> f64 {
    let r = registry();
    let f = r.get(name).unwrap_or_else(|| panic!("{name} registered"));
    let mut g = vec![0.0; args.len()];
    let v = f.eval_grad(args, &mut g);
    assert_eq!(
        v.to_bits(),
        f.eval(args).to_bits(),
        "{name}{args:?}: eval and eval_grad differ"
    );
    v
}

#[test]
fn the_registry_functions_match_coolprop_over_the_operating_envelope() {
    let tab = Table::load("r134a_envelope_reference.csv");
    let mut w: Vec<Worst> = [
        "p_sat(T)",
        "T_sat(p)",
        "h_liq(T)",
        "h_vap(T)",
        "h(T,p)",
        "s(T,p)",
        "h(p,s)",
        "T(p,h)",
        "h_subcooled(T,p)",
    ]
    .into_iter()
    .map(Worst::new)
    .collect();
    let mut counts = [0usize; 3];
    for row in &tab.rows {
        let (t, p, h, s) = (
            tab.get(row, "T_K"),
            tab.get(row, "p_Pa"),
            tab.get(row, "h_J_kg"),
            tab.get(row, "s_J_kgK"),
        );
        let at = || format!("T = {t:.2} K, p = {p:.0} Pa");
        match row[0].as_str() {
            kind @ ("sat_liq" | "sat_vap") => {
                counts[0] += 1;
                w[0].see((call("r134a_psat", &[t]) - p) / p, at);
                w[1].see(call("r134a_tsat", &[p]) - t, at);
                if kind == "sat_liq" {
                    w[2].see(call("r134a_h_liq", &[t]) - h, at);
                } else {
                    w[3].see(call("r134a_h_vap", &[t]) - h, at);
                }
            }
            "superheated" => {
                counts[1] += 1;
                w[4].see(call("r134a_h_tp", &[t, p]) - h, at);
                w[5].see(call("r134a_s_tp", &[t, p]) - s, at);
                w[6].see(call("r134a_h_ps", &[p, s]) - h, at);
                w[7].see(call("r134a_T_ph", &[p, h]) - t, at);
            }
            "subcooled" => {
                counts[2] += 1;
                w[8].see(call("r134a_h_subcooled", &[t, p]) - h, at);
            }
            other => panic!("unknown row kind {other}"),
        }
    }
    assert_eq!(counts, [242, 175, 47], "rows per kind");
    w[0].check(P_REL);
    w[1].check(T_ABS);
    w[2].check(H_ABS);
    w[3].check(H_ABS);
    w[4].check(H_ABS);
    w[5].check(S_ABS);
    w[6].check(H_ABS);
    w[7].check(T_ABS);
    w[8].check(H_ABS);
}
