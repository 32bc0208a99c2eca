//! Shared helpers of the DP integration tests.
#![allow(dead_code)]

use kirchhoff_dp::*;

pub fn approx(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// A nonlinear 2-D stage function whose floats exercise rounding (sin, exp, division), with an
/// infeasible region and next states that can leave the grid.
pub fn wavy(q: &StageQuery) -> Result<StageOutcome, String> {
    let (a, b, u) = (q.x[0], q.x[1], q.u[0]);
    let k = q.stage as f64;
    let na = 0.8 * a + 0.3 * (b + k).sin() + 0.2 * u;
    let nb = 0.9 * b - 0.1 * a + 0.05 * u * u;
    let feasible = !(na > 1.5 && nb < -0.5);
    Ok(StageOutcome {
        next_x: vec![na, nb],
        cost_terms: vec![(a * a + 1.0).ln(), (-b).exp() / 3.0, u.abs()],
        feasible,
    })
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
