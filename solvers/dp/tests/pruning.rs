//! Exact pruning (`PrunedDp`): the same schedules, costs and cost-to-go as the full grid, bit
//! for bit, on several problems, both forward modes and both out-of-grid rules, with fewer
//! stage evaluations; checkpoints resume, thread counts agree, and reads outside the pruned
//! matrix are coded errors.

mod common;

use std::sync::atomic::{AtomicUsize, Ordering};

use common::*;
use kirchhoff_dp::*;

// `wavy` (common): the nonlinear stage function of `determinism.rs`, here on a finer grid so
// that reachability prunes.

fn wavy_problem() -> Problem {
    Problem::new(
        vec![
            Grid::uniform(-2.0, 2.0, 21).unwrap(),
            Grid::from_points(vec![-1.5, -1.1, -0.7, -0.3, 0.0, 0.4, 0.8, 1.1, 1.5, 2.0]).unwrap(),
        ],
        scalar_controls(&[0.0, 0.33, 0.66, 1.0]),
        6,
        3,
    )
    .unwrap()
}

/// A 1-D contraction towards a control-dependent level on a wide grid: from one initial
/// state only a narrow band is reachable.
fn band(q: &StageQuery) -> Result<StageOutcome, String> {
    let (x, u) = (q.x[0], q.u[0]);
    let next = 0.7 * x + 0.3 * u + 0.05 * (q.stage as f64 + x).cos();
    Ok(StageOutcome::feasible(
        vec![next],
        vec![(x - 1.0).powi(2), u * u, (next - x).abs()],
    ))
}

fn band_problem() -> Problem {
    Problem::new(
        vec![Grid::uniform(-10.0, 10.0, 81).unwrap()],
        scalar_controls(&[-2.0, -1.0, 0.0, 1.5, 3.0]),
        8,
        3,
    )
    .unwrap()
}

/// A 2-D integrator with off-grid steps (`0.37 u`) whose boundary is infeasible, as in
/// `optimality.rs`.
fn drift(q: &StageQuery) -> Result<StageOutcome, String> {
    let (a, b, u) = (q.x[0], q.x[1], q.u[0]);
    let na = a + 0.37 * u;
    let nb = 0.5 * b + 0.21 * u.abs();
    Ok(StageOutcome {
        next_x: vec![na, nb],
        cost_terms: vec![na * na + 0.1 * b, u * u, (nb - 0.3).abs()],
        feasible: na > -2.9,
    })
}

fn drift_problem() -> Problem {
    Problem::new(
        vec![
            Grid::uniform(-3.0, 3.0, 25).unwrap(),
            Grid::uniform(0.0, 2.0, 9).unwrap(),
        ],
        scalar_controls(&[-1.0, -0.5, 0.0, 0.5, 1.0]),
        7,
        3,
    )
    .unwrap()
}

/// Dynamics with a kick that vanishes at every grid point (spacing 0.25) but not between them,
/// so the actual off-grid states of a forward pass reach points no grid point reaches.
fn kick(q: &StageQuery) -> Result<StageOutcome, String> {
    let (x, u) = (q.x[0], q.u[0]);
    let next = 0.9 * x + 0.25 * u + 0.6 * (4.0 * std::f64::consts::PI * (x + 5.0)).sin();
    Ok(StageOutcome {
        next_x: vec![next],
        cost_terms: vec![x * x, u * u, (x - 2.0).abs()],
        feasible: next < 4.5,
    })
}

fn kick_problem() -> Problem {
    Problem::new(
        vec![Grid::uniform(-5.0, 5.0, 41).unwrap()],
        scalar_controls(&[-1.0, 0.0, 1.0]),
        6,
        3,
    )
    .unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Asserts that a pruned trajectory and solution are the full grid's, bit for bit.
fn assert_same(full: &(BackwardSolution, Trajectory), pruned: &(BackwardSolution, Trajectory), what: &str) {
    let (fs, ft) = full;
    let (ps, pt) = pruned;
    assert_eq!(ft.controls, pt.controls, "{what}: controls");
    assert_eq!(ft.infeasible_stage, pt.infeasible_stage, "{what}: infeasible stage");
    for (a, b) in ft.states.iter().zip(&pt.states) {
        assert_eq!(bits(a), bits(b), "{what}: states");
    }
    assert_eq!(ft.states.len(), pt.states.len(), "{what}: state count");
    assert_eq!(bits(&ft.stage_costs), bits(&pt.stage_costs), "{what}: stage costs");
    assert_eq!(ft.total_cost.to_bits(), pt.total_cost.to_bits(), "{what}: total cost");
    assert_eq!(
        ft.terminal_cost.to_bits(),
        pt.terminal_cost.to_bits(),
        "{what}: terminal"
    );
    assert_eq!(
        ft.predicted_cost.to_bits(),
        pt.predicted_cost.to_bits(),
        "{what}: predicted cost"
    );
    // Every point the pruned solution defines has the full grid's value and policy.
    let mut defined = 0;
    for k in 0..ps.policy.len() {
        for p in 0..ps.cost_to_go[k].len() {
            if ps.is_defined(k, p) {
                defined += 1;
                assert_eq!(
                    ps.cost_to_go[k][p].to_bits(),
                    fs.cost_to_go[k][p].to_bits(),
                    "{what}: J"
                );
                assert_eq!(ps.policy[k][p], fs.policy[k][p], "{what}: policy");
            }
        }
    }
    assert!(defined > 0, "{what}: nothing defined");
}

struct Case {
    name: &'static str,
    problem: Problem,
    stage: fn(&StageQuery) -> Result<StageOutcome, String>,
    x0s: Vec<Vec<f64>>,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "wavy",
            problem: wavy_problem(),
            stage: wavy,
            x0s: vec![vec![0.37, -0.21], vec![-1.13, 1.7], vec![1.2, 0.4]],
        },
        Case {
            name: "band",
            problem: band_problem(),
            stage: band,
            x0s: vec![vec![-6.3], vec![2.0], vec![9.1]],
        },
        Case {
            name: "kick",
            problem: kick_problem(),
            stage: kick,
            x0s: vec![vec![0.13], vec![-3.4], vec![2.61]],
        },
        Case {
            name: "drift",
            problem: drift_problem(),
            stage: drift,
            x0s: vec![vec![1.11, 0.93], vec![-2.2, 1.9]],
        },
    ]
}

fn weightings() -> Vec<Weighting> {
    vec![
        Weighting::unscaled(vec![1.0, 0.5, 0.2]).unwrap(),
        Weighting::unscaled(vec![0.1, 2.0, 1.0]).unwrap(),
        Weighting::new(vec![0.3, 0.3, 0.4], vec![2.0, 1.0, 5.0]).unwrap(),
    ]
}

#[test]
fn pruned_results_equal_the_full_grid_with_fewer_evaluations() {
    let mut extended = 0;
    for case in cases() {
        let problem = &case.problem;
        let full = compute_cost_matrix(problem, &case.stage, &ComputeOptions::default()).unwrap();
        for out_of_grid in [OutOfGrid::Infeasible, OutOfGrid::Clamp] {
            let options = BackwardOptions {
                out_of_grid,
                ..BackwardOptions::default()
            };
            for mode in [ForwardMode::Reevaluate, ForwardMode::NearestPolicy] {
                for x0 in &case.x0s {
                    let what = format!("{} {out_of_grid:?} {mode:?} from {x0:?}", case.name);
                    let calls = AtomicUsize::new(0);
                    let counted = |q: &StageQuery| {
                        calls.fetch_add(1, Ordering::Relaxed);
                        (case.stage)(q)
                    };
                    let mut dp =
                        PrunedDp::compute(problem, &counted, x0, out_of_grid, ComputeOptions::default()).unwrap();
                    let reachable = dp.n_needed_entries();
                    // Without a checkpoint every needed entry is evaluated exactly once.
                    assert_eq!(calls.load(Ordering::Relaxed), reachable, "{what}");
                    for (i, w) in weightings().iter().enumerate() {
                        let sol = backward(&full, w, &options).unwrap();
                        let traj = forward(problem, &sol, x0, &case.stage, mode).unwrap();
                        let pruned = dp.solve(&case.stage, w, &options, x0, mode).unwrap();
                        assert_same(&(sol, traj), &pruned, &format!("{what}, weighting {i}"));
                    }
                    let needed = dp.n_needed_entries();
                    assert_eq!(
                        calls.load(Ordering::Relaxed),
                        needed,
                        "{what}: an entry evaluated twice"
                    );
                    assert!(needed < problem.n_entries(), "{what}: {needed} entries, nothing pruned");
                    assert_eq!(dp.matrix().n_computed(), needed, "{what}");
                    assert_eq!(dp.needed_matrix().n_computed(), needed, "{what}");
                    extended += usize::from(needed > reachable);
                }
            }
        }
    }
    // The on-demand extension of the forward pass is exercised, not only the reachable set.
    assert!(
        extended > 0,
        "no forward pass needed an entry outside the reachable set"
    );
}

#[test]
fn the_band_study_evaluates_a_small_fraction() {
    let problem = band_problem();
    let mut dp = PrunedDp::compute(
        &problem,
        &band,
        &[2.0],
        OutOfGrid::Infeasible,
        ComputeOptions::default(),
    )
    .unwrap();
    for w in weightings() {
        dp.solve(&band, &w, &BackwardOptions::default(), &[2.0], ForwardMode::Reevaluate)
            .unwrap();
    }
    let fraction = dp.n_needed_entries() as f64 / problem.n_entries() as f64;
    assert!(fraction < 0.35, "fraction {fraction}");
}

#[test]
fn thread_counts_and_checkpoint_resume_give_identical_bits() {
    let problem = wavy_problem().with_tag("prune");
    let x0 = [0.37, -0.21];
    let run = |threads: usize, checkpoint: Option<&std::path::Path>, stage: &dyn StageFn| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| -> Result<_, DpError> {
            let options = ComputeOptions {
                checkpoint,
                checkpoint_every: 7,
                ..ComputeOptions::default()
            };
            let mut dp = PrunedDp::compute(&problem, stage, &x0, OutOfGrid::Infeasible, options)?;
            let mut out = Vec::new();
            for w in weightings() {
                out.push(dp.solve(&wavy, &w, &BackwardOptions::default(), &x0, ForwardMode::Reevaluate)?);
            }
            Ok((out, dp.n_needed_entries(), serde_json::to_string(dp.matrix()).unwrap()))
        })
    };
    let (one, n_one, m_one) = run(1, None, &wavy).unwrap();
    let (three, n_three, m_three) = run(3, None, &wavy).unwrap();
    assert_eq!(n_one, n_three);
    assert_eq!(m_one, m_three);
    for (a, b) in one.iter().zip(&three) {
        assert_same(a, b, "1 vs 3 threads");
    }

    // Interrupted after 40 evaluations, then resumed: the same results and needed entries,
    // and the resumed run evaluates only what the first one had not saved.
    let dir = std::env::temp_dir().join(format!("kirchhoff-dp-prune-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ckpt = dir.join("pruned.json");
    let _ = std::fs::remove_file(&ckpt);
    let calls = AtomicUsize::new(0);
    let failing = |q: &StageQuery| {
        if calls.fetch_add(1, Ordering::SeqCst) >= 40 {
            return Err("interrupted".to_string());
        }
        wavy(q)
    };
    let e = run(1, Some(&ckpt), &failing).expect_err("the first run fails");
    assert_eq!(e.code(), codes::STAGE_FAILED);
    let saved = CostMatrix::load(&ckpt).unwrap().n_computed();
    assert!(saved > 0 && saved <= 40, "{saved}");
    let resumed_calls = AtomicUsize::new(0);
    let counting = |q: &StageQuery| {
        resumed_calls.fetch_add(1, Ordering::SeqCst);
        wavy(q)
    };
    let (resumed, n_resumed, _) = run(2, Some(&ckpt), &counting).unwrap();
    assert_eq!(n_resumed, n_one);
    assert_eq!(resumed_calls.load(Ordering::SeqCst), n_one - saved);
    for (a, b) in one.iter().zip(&resumed) {
        assert_same(a, b, "resumed");
    }
    // The checkpoint holds exactly the needed entries, bit-identical to the in-memory matrix.
    assert_eq!(serde_json::to_string(&CostMatrix::load(&ckpt).unwrap()).unwrap(), m_one);

    // From a complete (for example merged) checkpoint nothing is evaluated, the same entries
    // are needed, and the needed matrix is the one a pruned run saves.
    let full = compute_cost_matrix(&problem, &wavy, &ComputeOptions::default()).unwrap();
    full.save(&ckpt).unwrap();
    let never = |_: &StageQuery| -> Result<StageOutcome, String> { Err("must not run".into()) };
    let options = ComputeOptions {
        checkpoint: Some(&ckpt),
        ..ComputeOptions::default()
    };
    let mut dp = PrunedDp::compute(&problem, &never, &x0, OutOfGrid::Infeasible, options).unwrap();
    for (w, expected) in weightings().iter().zip(&one) {
        let r = dp
            .solve(&wavy, w, &BackwardOptions::default(), &x0, ForwardMode::Reevaluate)
            .unwrap();
        assert_same(expected, &r, "from a full checkpoint");
    }
    assert_eq!(dp.n_needed_entries(), n_one);
    assert_eq!(serde_json::to_string(&dp.needed_matrix()).unwrap(), m_one);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reads_outside_the_pruned_matrix_are_coded_errors() {
    let problem = band_problem();
    let mut dp = PrunedDp::compute(
        &problem,
        &band,
        &[2.0],
        OutOfGrid::Infeasible,
        ComputeOptions::default(),
    )
    .unwrap();
    let w = Weighting::unscaled(vec![1.0, 1.0, 1.0]).unwrap();
    let (sol, _) = dp
        .solve(&band, &w, &BackwardOptions::default(), &[2.0], ForwardMode::Reevaluate)
        .unwrap();
    // The plain forward pass cannot extend the matrix: from a far state it must refuse.
    let e = forward(&problem, &sol, &[-9.0], &band, ForwardMode::Reevaluate).unwrap_err();
    assert_eq!(e.code(), codes::UNREACHED);
    let e = forward(&problem, &sol, &[-9.0], &band, ForwardMode::NearestPolicy).unwrap_err();
    assert_eq!(e.code(), codes::UNREACHED);
    assert!(sol.cost_to_go_at(&problem, 0, &[-9.0]).is_nan());
    // From the pruned state itself the plain pass reads only defined points.
    let again = forward(&problem, &sol, &[2.0], &band, ForwardMode::Reevaluate).unwrap();
    assert!(again.infeasible_stage.is_none());
    // The full backward pass still refuses an incomplete matrix.
    let e = backward(dp.matrix(), &w, &BackwardOptions::default()).unwrap_err();
    assert_eq!(e.code(), codes::INCOMPLETE_MATRIX);
    // A pruned matrix cannot be sharded.
    let sharded = ComputeOptions {
        shard: Some((0, 2)),
        ..ComputeOptions::default()
    };
    let e = PrunedDp::compute(&problem, &band, &[2.0], OutOfGrid::Infeasible, sharded)
        .err()
        .expect("refused");
    assert_eq!(e.code(), codes::INVALID_PROBLEM);
    let e = PrunedDp::compute(
        &problem,
        &band,
        &[f64::NAN],
        OutOfGrid::Infeasible,
        ComputeOptions::default(),
    )
    .err()
    .expect("refused");
    assert_eq!(e.code(), codes::INVALID_STATE);
}
