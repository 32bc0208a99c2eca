//! Shared by the root tests of experiment features (`rules.rs`, `sweeps.rs`,
//! `constraints.rs`): an experiment file's study run on its compiled system into a fresh
//! temporary directory.

use kirchhoff::experiment::{run_experiment, Experiment, ModelBackend, Results, RunOptions};
use kirchhoff::Session;
use std::path::{Path, PathBuf};

/// Runs `exp` (read from `file`) whole into `kirchhoff-{tag}-{pid}` in the temporary
/// directory, which it empties first; returns the results and that directory.
pub fn run_study(file: &str, exp: &Experiment, tag: &str) -> (Results, PathBuf) {
    let mut session = Session::new();
    let model = session
        .compile_file(exp.system_path(Path::new(file)))
        .expect("toy model compiles");
    let backend = ModelBackend::new(model.compiled(), exp, exp.solver.sim_options()).expect("names bind");
    let out = std::env::temp_dir().join(format!("kirchhoff-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let results = run_experiment(exp, &backend, &RunOptions::new(&out)).expect("study runs");
    (results, out)
}
