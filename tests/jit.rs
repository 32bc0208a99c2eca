//! The tape's native code (issue 14) against the interpreter on a whole
//! simulation: a 300 s stage of the heat-pump EV model at -7 degC with
//! battery heating gives the same recorded values, event times, solver
//! statistics and final state, to the bit, both ways.

use kirchhoff::{Method, Session, SimSpec};

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/ev_heat_pump/model.toml");

#[test]
fn an_ev_stage_is_bit_identical_with_the_jit_and_the_interpreter() {
    let mut s = Session::new();
    let model = s.compile_file(MODEL).unwrap_or_else(|e| panic!("{e}"));
    let mut p = model.params();
    p.set("T_amb", -7.0 + 273.15).unwrap();
    let x = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];
    p.set_table("batt_heat", &x, &[10e3; 8]).unwrap();
    let spec = SimSpec {
        t_end: 300.0,
        interval: Some(5.0),
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        ..SimSpec::default()
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut runs = Vec::new();
    // This binary's only test, so switching the process-wide flag is safe.
    for on in [true, false] {
        kirchhoff::codegen::set_jit(on);
        let out = model.simulate(&p, &spec).unwrap_or_else(|e| panic!("{e}"));
        let columns: Vec<Vec<u64>> = out.names().iter().map(|n| bits(out.series(n).unwrap())).collect();
        runs.push((
            bits(out.time()),
            columns,
            bits(out.event_times()),
            // Everything but the wall-clock time.
            kirchhoff::Stats {
                wall: Default::default(),
                ..out.stats.clone()
            },
            bits(&out.final_state.y),
            bits(&out.final_state.d),
        ));
    }
    kirchhoff::codegen::set_jit(true);
    // On the hosts CI runs on, the native code really ran.
    if cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) {
        assert!(kirchhoff::codegen::jit::compile_time(model.compiled()).is_some());
    }
    assert!(runs[0].0.len() > 50, "recorded rows: {}", runs[0].0.len());
    assert_eq!(runs[0].3, runs[1].3, "solver statistics");
    assert_eq!(runs[0].0, runs[1].0, "times");
    assert_eq!(runs[0].2, runs[1].2, "event times");
    assert!(runs[0].1 == runs[1].1, "recorded values differ");
    assert_eq!(runs[0].4, runs[1].4, "final y");
    assert_eq!(runs[0].5, runs[1].5, "final d");
}
