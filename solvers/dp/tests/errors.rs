//! Bad input returns specific error codes.

mod common;

use common::*;
use kirchhoff_dp::*;

fn ok_stage(q: &StageQuery) -> Result<StageOutcome, String> {
    Ok(StageOutcome::feasible(vec![q.x[0]], vec![q.u[0]]))
}

fn tiny() -> Problem {
    Problem::new(
        vec![Grid::uniform(0.0, 1.0, 3).unwrap()],
        scalar_controls(&[0.0, 1.0]),
        2,
        1,
    )
    .unwrap()
}

#[test]
fn invalid_grids() {
    assert_eq!(Grid::from_points(vec![0.0, 1.0, 1.0]).unwrap_err().code(), "dp::E001");
    assert_eq!(Grid::from_points(vec![]).unwrap_err().code(), "dp::E001");
    assert_eq!(Grid::from_points(vec![0.0, f64::NAN]).unwrap_err().code(), "dp::E001");
    assert_eq!(Grid::uniform(1.0, 0.0, 3).unwrap_err().code(), "dp::E001");
    assert_eq!(Grid::uniform(0.0, 1.0, 0).unwrap_err().code(), "dp::E001");
    let g = Grid::uniform(-7.0, 3.0, 6).unwrap();
    assert_eq!(g.points(), &[-7.0, -5.0, -3.0, -1.0, 1.0, 3.0]);
}

#[test]
fn invalid_problems() {
    let g = || vec![Grid::uniform(0.0, 1.0, 2).unwrap()];
    let e = Problem::new(g(), vec![vec![0.0], vec![0.0, 1.0]], 2, 1).unwrap_err();
    assert_eq!(e.code(), "dp::E002");
    assert_eq!(Problem::new(g(), vec![], 2, 1).unwrap_err().code(), "dp::E002");
    assert_eq!(Problem::new(g(), vec![vec![0.0]], 0, 1).unwrap_err().code(), "dp::E002");
    assert_eq!(Problem::new(g(), vec![vec![0.0]], 1, 0).unwrap_err().code(), "dp::E002");
    assert_eq!(
        Problem::new(vec![], vec![vec![0.0]], 1, 1).unwrap_err().code(),
        "dp::E002"
    );
}

#[test]
fn malformed_and_failing_stage_functions() {
    let wrong_terms = |q: &StageQuery| Ok(StageOutcome::feasible(vec![q.x[0]], vec![1.0, 2.0]));
    let e = compute_cost_matrix(&tiny(), &wrong_terms, &ComputeOptions::default()).unwrap_err();
    assert_eq!(e.code(), "dp::E003");
    let nan = |_: &StageQuery| Ok(StageOutcome::feasible(vec![f64::NAN], vec![1.0]));
    let e = compute_cost_matrix(&tiny(), &nan, &ComputeOptions::default()).unwrap_err();
    assert_eq!(e.code(), "dp::E003");
    // NaN is fine in an infeasible outcome: it is never used.
    let nan_infeasible = |_: &StageQuery| {
        Ok(StageOutcome {
            next_x: vec![f64::NAN],
            cost_terms: vec![f64::NAN],
            feasible: false,
        })
    };
    let m = compute_cost_matrix(&tiny(), &nan_infeasible, &ComputeOptions::default()).unwrap();
    assert_eq!(m.entry(0, 0, 0).unwrap().next_x, &[0.0]);
    let failing = |q: &StageQuery| {
        if q.stage == 1 && q.u_index == 1 {
            Err("boom".to_string())
        } else {
            ok_stage(q)
        }
    };
    match compute_cost_matrix(&tiny(), &failing, &ComputeOptions::default()).unwrap_err() {
        DpError::StageFailed {
            stage,
            point,
            control,
            message,
        } => {
            // The lowest failing entry index is reported, whatever the thread timing.
            assert_eq!((stage, point, control), (1, 0, 1));
            assert_eq!(message, "boom");
        }
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn invalid_weighting_state_and_matrix() {
    let problem = tiny();
    let matrix = compute_cost_matrix(&problem, &ok_stage, &ComputeOptions::default()).unwrap();
    let w2 = Weighting::unscaled(vec![1.0, 1.0]).unwrap();
    let e = backward(&matrix, &w2, &BackwardOptions::default()).unwrap_err();
    assert_eq!(e.code(), "dp::E005");
    assert_eq!(Weighting::new(vec![1.0], vec![]).unwrap_err().code(), "dp::E005");
    assert_eq!(Weighting::unscaled(vec![f64::INFINITY]).unwrap_err().code(), "dp::E005");

    let w = Weighting::unscaled(vec![1.0]).unwrap();
    let empty = CostMatrix::new(&problem);
    let e = backward(&empty, &w, &BackwardOptions::default()).unwrap_err();
    assert_eq!(e.code(), "dp::E009");
    let bad_penalty = BackwardOptions {
        penalty: f64::INFINITY,
        ..Default::default()
    };
    assert_eq!(backward(&matrix, &w, &bad_penalty).unwrap_err().code(), "dp::E002");

    let sol = backward(&matrix, &w, &BackwardOptions::default()).unwrap();
    let e = forward(&problem, &sol, &[0.0, 1.0], &ok_stage, ForwardMode::Reevaluate).unwrap_err();
    assert_eq!(e.code(), "dp::E008");
    let e = forward(&problem, &sol, &[f64::NAN], &ok_stage, ForwardMode::NearestPolicy).unwrap_err();
    assert_eq!(e.code(), "dp::E008");

    let big = Problem::new(
        vec![Grid::uniform(0.0, 1.0, 2).unwrap()],
        scalar_controls(&[0.0, 1.0, 2.0, 3.0]),
        20,
        1,
    )
    .unwrap();
    let e = exhaustive(&big, &w, &[0.0], &ok_stage, &BackwardOptions::default(), 1_000_000).unwrap_err();
    assert_eq!(e.code(), "dp::E010");
}

#[test]
fn interpolation_is_exact_for_multilinear_functions() {
    let grid = StateGrid::new(vec![
        Grid::from_points(vec![-1.0, 0.5, 2.0, 4.5]).unwrap(),
        Grid::uniform(0.0, 3.0, 4).unwrap(),
        Grid::from_points(vec![7.0]).unwrap(),
    ])
    .unwrap();
    let f = |x: &[f64]| 1.0 + 2.0 * x[0] - 0.5 * x[1] + 0.25 * x[0] * x[1];
    let values: Vec<f64> = (0..grid.n_points()).map(|p| f(&grid.point(p))).collect();
    for x in [
        [0.0, 0.0, 7.0],
        [1.3, 2.7, 7.0],
        [-1.0, 3.0, 7.0],
        [4.5, 1.1, 7.0],
        [3.99, 0.01, 7.0],
    ] {
        let v = grid.interpolate(&values, &x, false).unwrap();
        assert!(approx(v, f(&x), 1e-14), "{x:?}: {v} vs {}", f(&x));
    }
    // On grid points the stored value comes back bit-exactly.
    for p in 0..grid.n_points() {
        assert_eq!(grid.interpolate(&values, &grid.point(p), false), Some(values[p]));
    }
    // Outside the box: none, unless clamped to the boundary.
    assert_eq!(grid.interpolate(&values, &[5.0, 1.0, 7.0], false), None);
    assert_eq!(grid.interpolate(&values, &[0.0, 1.0, 7.1], false), None);
    let clamped = grid.interpolate(&values, &[5.0, 1.0, 7.0], true).unwrap();
    assert!(approx(clamped, f(&[4.5, 1.0, 7.0]), 1e-14));
    // A value within the relative tolerance of the boundary counts as inside.
    assert!(grid.contains(&[4.5 + 1e-12, 3.0, 7.0]));
    assert_eq!(grid.point(grid.nearest(&[1.3, 2.6, 7.0])), vec![2.0, 3.0, 7.0]);
}

#[test]
fn deserialising_an_invalid_problem_fails_cleanly() {
    let good = serde_json::to_string(&tiny()).unwrap();
    let back: Problem = serde_json::from_str(&good).unwrap();
    assert_eq!(back, tiny());
    let bad = good.replace("[0.0,0.5,1.0]", "[0.0,1.0,0.5]");
    assert_ne!(bad, good);
    let err = serde_json::from_str::<Problem>(&bad).unwrap_err();
    assert!(err.to_string().contains("dp::E001"), "{err}");
}

#[test]
fn forward_rejects_a_solution_of_another_problem() {
    let problem = tiny();
    let matrix = compute_cost_matrix(&problem, &ok_stage, &ComputeOptions::default()).unwrap();
    let w = Weighting::unscaled(vec![1.0]).unwrap();
    let mut sol = backward(&matrix, &w, &BackwardOptions::default()).unwrap();
    sol.policy[0][1] = 7;
    let e = forward(&problem, &sol, &[0.5], &ok_stage, ForwardMode::NearestPolicy).unwrap_err();
    assert_eq!(e.code(), "dp::E009");
}
