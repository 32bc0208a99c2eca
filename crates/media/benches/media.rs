//! Nanoseconds per call of the media functions: 10⁶ calls each (ten
//! batches; the fastest and the median batch are printed), inputs
//! varied so that branch prediction and caches see a realistic pattern,
//! results fed through `black_box`. Run with
//! `cargo bench -p kirchhoff-media --bench media`.

use kirchhoff_media::r134a::{fast, saturation_t, Eos};
use std::hint::black_box;
use std::time::Instant;

const N: usize = 1_000_000;

fn bench(name: &str, n: usize, mut f: impl FnMut(usize) -> f64) {
    // Warm up (and build the tables outside the timed loop).
    let mut acc = 0.0;
    for i in 0..1000 {
        acc += f(i);
    }
    // Ten batches; the fastest is the least disturbed by other processes on
    // a shared machine, the median shows the spread.
    let batch = n / 10;
    let mut per_call: Vec<f64> = (0..10)
        .map(|b| {
            let t0 = Instant::now();
            for i in b * batch..(b + 1) * batch {
                acc += f(black_box(i));
            }
            t0.elapsed().as_secs_f64() * 1e9 / batch as f64
        })
        .collect();
    black_box(acc);
    per_call.sort_by(f64::total_cmp);
    println!("{name:<42} {:>9.1} ns/call (median {:.1})", per_call[0], per_call[5]);
}

fn main() {
    let t0 = Instant::now();
    fast::tables();
    println!(
        "{:<40} {:>10.1} ms",
        "table construction (first use)",
        t0.elapsed().as_secs_f64() * 1e3
    );
    let reg = kirchhoff_media::registry();
    // Inputs sweep the working range in a scrambled order (4096 values
    // precomputed, so that the loop overhead stays small).
    let ts: Vec<f64> = (0..4096)
        .map(|i| 233.15 + ((i * 7919) % 4096) as f64 * 0.0293)
        .collect();
    let ps: Vec<f64> = (0..4096).map(|i| 1.5e5 + ((i * 7919) % 4096) as f64 * 488.0).collect();
    let t = |i: usize| ts[i & 4095];
    let p = |i: usize| ps[i & 4095];
    // Calibration: the cost of one libm logarithm on this machine right now.
    bench("calibration: f64::ln", N, |i| p(i).ln());
    bench("fast::p_sat(T)", N, |i| fast::p_sat(t(i)).0);
    bench("fast::h_vap(T) + derivative", N, |i| {
        let (h, d) = fast::h_vap(t(i));
        h + d
    });
    bench("fast::t_sat(p)", N, |i| fast::t_sat(p(i)).0);
    bench("fast::h_ps(p, s)", N, |i| fast::h_ps(p(i), 1750.0 + (i % 97) as f64).0);
    bench("fast::t_ph(p, h)", N, |i| {
        fast::t_ph(p(i), 440e3 + (i % 97) as f64 * 100.0).0
    });
    let f = reg.get("r134a_psat").unwrap().clone();
    bench("ExternalFunction r134a_psat eval_grad", N, |i| {
        let mut g = [0.0];
        f.eval_grad(&[t(i)], &mut g) + g[0]
    });
    let f = reg.get("r134a_cop_heating").unwrap().clone();
    bench("ExternalFunction r134a_cop_heating eval", N, |i| {
        f.eval(&[t(i) - 30.0, t(i) + 20.0, 5.0, 5.0, 0.7])
    });
    bench("ExternalFunction r134a_cop_heating grad", N, |i| {
        let mut g = [0.0; 5];
        f.eval_grad(&[t(i) - 30.0, t(i) + 20.0, 5.0, 5.0, 0.7], &mut g) + g[0]
    });
    let f = reg.get("coolant_mu").unwrap().clone();
    bench("ExternalFunction coolant_mu eval_grad", N, |i| {
        let mut g = [0.0];
        f.eval_grad(&[t(i)], &mut g) + g[0]
    });
    // The equation of state itself, for comparison (fewer calls).
    bench("EOS saturation_t(T) (Maxwell solve)", 20_000, |i| {
        saturation_t(t(i)).unwrap().p
    });
    bench("EOS state_ps(p, s) (nested Newton)", 5_000, |i| {
        Eos.state_ps(p(i), 1760.0).unwrap().h
    });
}
