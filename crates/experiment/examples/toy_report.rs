//! Runs the toy DP experiment of the tests and writes its outputs:
//! `cargo run -p kirchhoff-experiment --example toy_report -- OUT_DIR [THREADS] [coupled] [EXPERIMENT.toml]`
//! (the toy knows the variables `cabin.T`, `battery.T`, `heater.T`, `battery.SOC`).

#[path = "../tests/common/mod.rs"]
mod common;

use kirchhoff_experiment::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or_else(|| "toy_out".into());
    let threads = args.get(2).and_then(|s| s.parse().ok());
    let coupled = args.get(3).is_some_and(|s| s == "coupled");
    let text = match args.get(4) {
        Some(path) => std::fs::read_to_string(path).unwrap_or_else(|e| {
            eprintln!("{path}: {e}");
            std::process::exit(1);
        }),
        None => common::TOY_DP.to_string(),
    };
    let exp = match parse_experiment(0, &text) {
        Ok(e) => e,
        Err(d) => {
            eprintln!("{d:#?}");
            std::process::exit(1);
        }
    };
    let toy = common::Toy::new(coupled);
    let progress = |e: &ProgressEvent| {
        if let ProgressEvent::Step(s) = e {
            eprintln!("{s}");
        }
    };
    let mut opts = RunOptions::new(&out);
    opts.threads = threads;
    opts.progress = Some(&progress);
    let t = std::time::Instant::now();
    match run_experiment(&exp, &toy, &opts) {
        Ok(r) => eprintln!(
            "{} runs, {} DP solutions, {} back-end runs in {:.2} s -> {out}",
            r.runs.len(),
            r.dp.len(),
            toy.runs(),
            t.elapsed().as_secs_f64()
        ),
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
