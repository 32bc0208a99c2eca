//! Thread-count independence, checkpoint/resume and serialisation.

mod common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use common::*;
use kirchhoff_dp::*;

fn wavy_problem() -> Problem {
    Problem::new(
        vec![
            Grid::uniform(-2.0, 2.0, 9).unwrap(),
            Grid::from_points(vec![-1.5, -0.7, 0.0, 0.4, 1.1, 2.0]).unwrap(),
        ],
        scalar_controls(&[0.0, 0.33, 0.66, 1.0]),
        5,
        3,
    )
    .unwrap()
    .with_tag("wavy v1")
}

fn json(m: &CostMatrix) -> String {
    serde_json::to_string(m).unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Matrix JSON, cost-to-go bits, policy, forward-state bits and forward controls.
type Fingerprint = (String, Vec<Vec<u64>>, Vec<Vec<usize>>, Vec<u64>, Vec<usize>);

fn run_all(threads: usize) -> Fingerprint {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let problem = wavy_problem();
        let matrix = compute_cost_matrix(&problem, &wavy, &ComputeOptions::default()).unwrap();
        let weighting = Weighting::normalised(vec![0.25, 0.25, 0.5], &[3.0, 1.7, 2.2]).unwrap();
        let sol = backward(&matrix, &weighting, &BackwardOptions::default()).unwrap();
        let traj = forward(&problem, &sol, &[0.37, -0.21], &wavy, ForwardMode::Reevaluate).unwrap();
        (
            json(&matrix),
            sol.cost_to_go.iter().map(|j| bits(j)).collect(),
            sol.policy.clone(),
            traj.states.iter().flat_map(|s| bits(s)).collect(),
            traj.controls.clone(),
        )
    })
}

#[test]
fn results_are_bit_identical_with_one_and_two_threads() {
    let one = run_all(1);
    let two = run_all(2);
    assert_eq!(one.0, two.0, "cost matrix differs");
    assert_eq!(one.1, two.1, "cost-to-go differs");
    assert_eq!(one.2, two.2, "policy differs");
    assert_eq!(one.3, two.3, "forward states differ");
    assert_eq!(one.4, two.4, "forward controls differ");
}

#[test]
fn checkpoint_resume_is_bit_identical_and_skips_saved_entries() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("matrix.json");
    let problem = wavy_problem();
    let total = problem.n_entries();
    let reference = compute_cost_matrix(&problem, &wavy, &ComputeOptions::default()).unwrap();

    // First run: the stage function fails after 100 calls (a crashed simulation).
    let calls = AtomicUsize::new(0);
    let failing = |q: &StageQuery| {
        if calls.fetch_add(1, Ordering::SeqCst) >= 100 {
            return Err("solver diverged".to_string());
        }
        wavy(q)
    };
    let options = ComputeOptions {
        checkpoint: Some(&path),
        checkpoint_every: 16,
        progress: None,
        ..Default::default()
    };
    let err = compute_cost_matrix(&problem, &failing, &options).unwrap_err();
    assert_eq!(err.code(), "dp::E004");
    let partial = CostMatrix::load(&path).unwrap();
    let saved = partial.n_computed();
    assert!((96..=100).contains(&saved), "saved {saved}");
    assert!(!dir.path().join("matrix.json.tmp").exists());

    // Second run resumes: only the missing entries are evaluated.
    let calls = AtomicUsize::new(0);
    let counting = |q: &StageQuery| {
        calls.fetch_add(1, Ordering::SeqCst);
        wavy(q)
    };
    let resumed = compute_cost_matrix(&problem, &counting, &options).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), total - saved);
    assert!(resumed.is_complete());
    assert_eq!(json(&resumed), json(&reference));

    // A third run finds the complete checkpoint and evaluates nothing.
    let calls = AtomicUsize::new(0);
    let counting = |q: &StageQuery| {
        calls.fetch_add(1, Ordering::SeqCst);
        wavy(q)
    };
    let again = compute_cost_matrix(&problem, &counting, &options).unwrap();
    assert_eq!(calls.load(Ordering::SeqCst), 0);
    assert_eq!(json(&again), json(&reference));

    // The reloaded matrix gives the same backward solution as the in-memory one.
    let w = Weighting::unscaled(vec![1.0, 1.0, 1.0]).unwrap();
    let a = backward(&again, &w, &BackwardOptions::default()).unwrap();
    let b = backward(&reference, &w, &BackwardOptions::default()).unwrap();
    assert_eq!(a, b);
}

#[test]
fn checkpoint_of_another_problem_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    let options = ComputeOptions {
        checkpoint: Some(&path),
        ..Default::default()
    };
    compute_cost_matrix(&wavy_problem(), &wavy, &options).unwrap();
    let other = wavy_problem().with_tag("wavy at -15 degC");
    let err = compute_cost_matrix(&other, &wavy, &options).unwrap_err();
    assert_eq!(err.code(), "dp::E007");
    let fewer_stages = Problem::new(
        wavy_problem().grid().grids().to_vec(),
        scalar_controls(&[0.0, 0.33, 0.66, 1.0]),
        4,
        3,
    )
    .unwrap()
    .with_tag("wavy v1");
    let err = compute_cost_matrix(&fewer_stages, &wavy, &options).unwrap_err();
    assert_eq!(err.code(), "dp::E007");
    // A corrupt file is an I/O error, not a panic.
    std::fs::write(&path, b"{ not json").unwrap();
    let err = compute_cost_matrix(&wavy_problem(), &wavy, &options).unwrap_err();
    assert_eq!(err.code(), "dp::E006");
}

/// Three shards (an uneven split) merged give the matrix of one unsharded computation, bit for
/// bit; merging a shard twice is harmless, a shard of another problem is `dp::E011`.
#[test]
fn merged_shards_equal_the_whole_matrix() {
    let problem = Problem::new(
        vec![
            Grid::uniform(-2.0, 2.0, 7).unwrap(),
            Grid::uniform(-1.5, 2.0, 5).unwrap(),
        ],
        scalar_controls(&[0.0, 0.33, 0.66, 1.0]),
        5,
        3,
    )
    .unwrap()
    .with_tag("wavy shards");
    let whole = compute_cost_matrix(&problem, &wavy, &ComputeOptions::default()).unwrap();
    let total = problem.n_entries();
    assert_ne!(total % 3, 0, "{total} entries split evenly");
    let shards: Vec<CostMatrix> = (0..3)
        .map(|i| {
            let o = ComputeOptions {
                shard: Some((i, 3)),
                ..Default::default()
            };
            compute_cost_matrix(&problem, &wavy, &o).unwrap()
        })
        .collect();
    for (i, s) in shards.iter().enumerate() {
        assert!(!s.is_complete());
        let share = s.n_computed();
        assert!(
            share == total / 3 || share == total / 3 + 1,
            "shard {i}: {share} of {total}"
        );
    }
    let mut merged = shards[0].clone();
    merged.merge(&shards[2]).unwrap();
    merged.merge(&shards[1]).unwrap();
    merged.merge(&shards[1]).unwrap();
    assert!(merged.is_complete());
    assert_eq!(json(&merged), json(&whole));
    let other = compute_cost_matrix(&wavy_problem().with_tag("other"), &wavy, &ComputeOptions::default()).unwrap();
    assert_eq!(merged.merge(&other).unwrap_err().code(), "dp::E011");
}

#[test]
fn progress_reaches_the_total() {
    let problem = wavy_problem();
    let seen = Mutex::new(Vec::new());
    let cb = |p: Progress| seen.lock().unwrap().push(p);
    let options = ComputeOptions {
        progress: Some(&cb),
        ..Default::default()
    };
    compute_cost_matrix(&problem, &wavy, &options).unwrap();
    let seen = seen.into_inner().unwrap();
    let total = problem.n_entries();
    assert_eq!(seen.len(), total + 1);
    assert_eq!(seen[0], Progress { done: 0, total });
    assert_eq!(seen.iter().map(|p| p.done).max(), Some(total));
}

/// A stage function with mutable per-thread scratch state gives the same matrix as a pure one.
#[test]
fn workers_give_stateful_stage_functions_deterministic_results() {
    let created = std::sync::Arc::new(AtomicUsize::new(0));
    let counter = created.clone();
    let workers = Workers::new(move || {
        counter.fetch_add(1, Ordering::SeqCst);
        Ok(Vec::<f64>::with_capacity(8))
    });
    let stateful = |q: &StageQuery| {
        workers
            .with(|scratch: &mut Vec<f64>| {
                // Re-initialised on every call, as a re-started simulation would be.
                scratch.clear();
                scratch.extend_from_slice(q.x);
                wavy(&StageQuery { x: scratch, ..*q })
            })
            .and_then(|r| r)
    };
    let problem = wavy_problem();
    let pure = compute_cost_matrix(&problem, &wavy, &ComputeOptions::default()).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let with_state = pool
        .install(|| compute_cost_matrix(&problem, &stateful, &ComputeOptions::default()))
        .unwrap();
    assert_eq!(json(&pure), json(&with_state));
    let n = created.load(Ordering::SeqCst);
    assert!((1..=2).contains(&n), "{n} workers created");
    assert_eq!(workers.idle_count(), n);
}
