//! Shared helpers of the DP integration tests.
#![allow(dead_code)]

use kirchhoff_dp::*;

pub fn approx(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

pub fn scalar_controls(values: &[f64]) -> Vec<Vec<f64>> {
    values.iter().map(|v| vec![*v]).collect()
}

/// Runs the whole DP chain for one weighting and initial state.
pub fn solve<F: StageFn>(
    problem: &Problem,
    stage: &F,
    weighting: &Weighting,
    options: &BackwardOptions<'_>,
    x0: &[f64],
    mode: ForwardMode,
) -> (BackwardSolution, Trajectory) {
    let matrix = compute_cost_matrix(problem, stage, &ComputeOptions::default()).unwrap();
    let sol = backward(&matrix, weighting, options).unwrap();
    let traj = forward(problem, &sol, x0, stage, mode).unwrap();
    (sol, traj)
}
