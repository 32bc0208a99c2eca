//! The DP against exhaustive enumeration and a closed-form optimum.

mod common;

use common::*;
use kirchhoff_dp::*;

fn lq1_stage(q: &StageQuery) -> Result<StageOutcome, String> {
    let (x, u) = (q.x[0], q.u[0]);
    // A stage-dependent target makes the problem time-varying.
    let target = [1.0, -2.0, 0.0, 3.0, -1.0][q.stage];
    Ok(StageOutcome::feasible(
        vec![x + u],
        vec![(x - target) * (x - target), u * u, (x + u).abs()],
    ))
}

#[test]
fn lq_1d_on_grid_matches_exhaustive_for_several_weightings() {
    let problem = Problem::new(
        vec![Grid::uniform(-6.0, 6.0, 13).unwrap()],
        scalar_controls(&[-2.0, -1.0, 0.0, 1.0]),
        5,
        3,
    )
    .unwrap();
    let matrix = compute_cost_matrix(&problem, &lq1_stage, &ComputeOptions::default()).unwrap();
    let weightings = [
        vec![1.0, 1.0, 0.0],
        vec![0.3, 2.0, 0.7],
        vec![0.0, 0.0, 1.0],
        vec![1.0 / 3.0, 1.0 / 6.0, 0.5],
    ];
    let options = BackwardOptions::default();
    for w in weightings {
        let weighting = Weighting::unscaled(w.clone()).unwrap();
        let sol = backward(&matrix, &weighting, &options).unwrap();
        for x0 in [-6.0, -3.0, 0.0, 2.0, 5.0, 6.0] {
            let best = exhaustive(&problem, &weighting, &[x0], &lq1_stage, &options, 10_000)
                .unwrap()
                .expect("a feasible sequence exists");
            for mode in [ForwardMode::Reevaluate, ForwardMode::NearestPolicy] {
                let traj = forward(&problem, &sol, &[x0], &lq1_stage, mode).unwrap();
                assert_eq!(traj.infeasible_stage, None);
                assert!(
                    approx(traj.total_cost, best.total_cost, 1e-12),
                    "w={w:?} x0={x0} {mode:?}: dp {} vs exhaustive {}",
                    traj.total_cost,
                    best.total_cost
                );
                assert!(approx(traj.predicted_cost, best.total_cost, 1e-12));
            }
        }
    }
}

fn lq2_stage(q: &StageQuery) -> Result<StageOutcome, String> {
    let (p, v, u) = (q.x[0], q.x[1], q.u[0]);
    Ok(StageOutcome::feasible(vec![p + v, v + u], vec![p * p, v * v, u * u]))
}

#[test]
fn lq_2d_on_grid_matches_exhaustive() {
    let problem = Problem::new(
        vec![
            Grid::uniform(-10.0, 10.0, 21).unwrap(),
            Grid::from_points(vec![-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0]).unwrap(),
        ],
        scalar_controls(&[-1.0, 0.0, 1.0, 2.0]),
        6,
        3,
    )
    .unwrap();
    let matrix = compute_cost_matrix(&problem, &lq2_stage, &ComputeOptions::default()).unwrap();
    let options = BackwardOptions::default();
    for w in [vec![1.0, 0.5, 0.2], vec![0.1, 1.0, 3.0]] {
        let weighting = Weighting::unscaled(w).unwrap();
        let sol = backward(&matrix, &weighting, &options).unwrap();
        for x0 in [[5.0, -2.0], [-4.0, 1.0], [0.0, 3.0], [8.0, 0.0]] {
            let best = exhaustive(&problem, &weighting, &x0, &lq2_stage, &options, 10_000)
                .unwrap()
                .expect("feasible");
            let traj = forward(&problem, &sol, &x0, &lq2_stage, ForwardMode::Reevaluate).unwrap();
            assert_eq!(traj.infeasible_stage, None);
            assert!(
                approx(traj.total_cost, best.total_cost, 1e-12),
                "x0={x0:?}: dp {} vs exhaustive {}",
                traj.total_cost,
                best.total_cost
            );
            // The visited states are consistent with the dynamics.
            for k in 0..6 {
                let (s, n) = (&traj.states[k], &traj.states[k + 1]);
                assert_eq!(n[0], s[0] + s[1]);
                assert_eq!(n[1], s[1] + traj.u[k][0]);
            }
        }
    }
}

/// Spend a resource R in N stages, at most 3 units per stage, paying u² per stage, with the
/// terminal constraint "nothing left". The optimum spreads R evenly: with R = qN + r the cost is
/// r (q+1)² + (N−r) q².
#[test]
fn resource_allocation_has_closed_form_optimum() {
    let n = 5;
    let problem = Problem::new(
        vec![Grid::uniform(0.0, 18.0, 19).unwrap()],
        scalar_controls(&[0.0, 1.0, 2.0, 3.0]),
        n,
        1,
    )
    .unwrap();
    let stage = |q: &StageQuery| -> Result<StageOutcome, String> {
        let (x, u) = (q.x[0], q.u[0]);
        if u > x {
            return Ok(StageOutcome::infeasible(1, 1));
        }
        Ok(StageOutcome::feasible(vec![x - u], vec![u * u]))
    };
    let terminal = |x: &[f64]| if x[0] == 0.0 { 0.0 } else { f64::INFINITY };
    let options = BackwardOptions {
        terminal: Some(&terminal),
        ..Default::default()
    };
    let weighting = Weighting::unscaled(vec![1.0]).unwrap();
    let matrix = compute_cost_matrix(&problem, &stage, &ComputeOptions::default()).unwrap();
    let sol = backward(&matrix, &weighting, &options).unwrap();
    for r in 0..=15usize {
        let (q, rem) = (r / n, r % n);
        let expected = (rem * (q + 1) * (q + 1) + (n - rem) * q * q) as f64;
        let traj = forward(&problem, &sol, &[r as f64], &stage, ForwardMode::Reevaluate).unwrap();
        assert_eq!(traj.infeasible_stage, None, "R = {r}");
        assert_eq!(traj.total_cost, expected, "R = {r}");
        assert_eq!(sol.cost_to_go[0][r], expected);
        assert_eq!(traj.u.iter().map(|u| u[0]).sum::<f64>(), r as f64);
    }
    // More than 3 N units cannot be spent: the cost-to-go is the penalty and the forward pass
    // reports the violated terminal constraint.
    for r in 16..=18usize {
        assert_eq!(sol.cost_to_go[0][r], DEFAULT_PENALTY);
        assert!(!sol.is_feasible(0, r));
        let traj = forward(&problem, &sol, &[r as f64], &stage, ForwardMode::Reevaluate).unwrap();
        assert_eq!(traj.infeasible_stage, Some(n));
        let none = exhaustive(&problem, &weighting, &[r as f64], &stage, &options, 10_000).unwrap();
        assert!(none.is_none());
    }
}

/// Off-grid next states: the DP's forward trajectory is a real sequence, so it can never beat
/// the exhaustive optimum, and with a fine grid it must come close to it.
#[test]
fn off_grid_dynamics_come_close_to_the_exhaustive_optimum() {
    let stage = |q: &StageQuery| -> Result<StageOutcome, String> {
        let (x, u) = (q.x[0], q.u[0]);
        Ok(StageOutcome::feasible(vec![0.9 * x + 0.37 * u], vec![x * x, u * u]))
    };
    let problem = Problem::new(
        vec![Grid::uniform(-3.0, 3.0, 61).unwrap()],
        scalar_controls(&[-1.0, -0.5, 0.0, 0.5]),
        6,
        2,
    )
    .unwrap();
    let weighting = Weighting::unscaled(vec![1.0, 0.3]).unwrap();
    let options = BackwardOptions::default();
    for x0 in [2.13, -1.71, 0.444] {
        let best = exhaustive(&problem, &weighting, &[x0], &stage, &options, 10_000)
            .unwrap()
            .unwrap();
        for mode in [ForwardMode::Reevaluate, ForwardMode::NearestPolicy] {
            let (_, traj) = solve(&problem, &stage, &weighting, &options, &[x0], mode);
            assert_eq!(traj.infeasible_stage, None);
            assert!(traj.total_cost >= best.total_cost - 1e-12);
            assert!(
                traj.total_cost <= best.total_cost * 1.01,
                "x0={x0} {mode:?}: dp {} vs exhaustive {}",
                traj.total_cost,
                best.total_cost
            );
            // Stage costs are re-simulated at the actual states, not read from the grid.
            let resim: f64 = traj
                .states
                .iter()
                .zip(&traj.u)
                .map(|(x, u)| x[0] * x[0] + 0.3 * u[0] * u[0])
                .sum();
            assert!(approx(traj.total_cost, resim, 1e-12));
        }
    }
}

#[test]
fn infeasible_transitions_and_grid_boundaries_are_avoided() {
    // Starting at x = 0 the cheapest route would pass through x = 2, which is forbidden, and the
    // grid ends at 4: leaving it is infeasible as well.
    let stage = |q: &StageQuery| -> Result<StageOutcome, String> {
        let (x, u) = (q.x[0], q.u[0]);
        if x == 2.0 {
            return Ok(StageOutcome::infeasible(1, 1));
        }
        let reward = if q.stage == 3 { -10.0 * x } else { 0.0 };
        Ok(StageOutcome::feasible(vec![x + u], vec![u * u + reward]))
    };
    let problem = Problem::new(
        vec![Grid::uniform(-4.0, 4.0, 9).unwrap()],
        scalar_controls(&[-1.0, 0.0, 1.0, 3.0]),
        4,
        1,
    )
    .unwrap();
    let weighting = Weighting::unscaled(vec![1.0]).unwrap();
    let options = BackwardOptions::default();
    let matrix = compute_cost_matrix(&problem, &stage, &ComputeOptions::default()).unwrap();
    let sol = backward(&matrix, &weighting, &options).unwrap();
    let best = exhaustive(&problem, &weighting, &[0.0], &stage, &options, 10_000)
        .unwrap()
        .unwrap();
    let traj = forward(&problem, &sol, &[0.0], &stage, ForwardMode::Reevaluate).unwrap();
    assert_eq!(traj.total_cost, best.total_cost);
    assert!(traj.states.iter().all(|x| x[0] != 2.0 && x[0].abs() <= 4.0));
    // Grid point x = 2 is infeasible at every stage.
    for k in 0..4 {
        assert_eq!(sol.cost_to_go[k][6], DEFAULT_PENALTY);
    }
    // Starting on the forbidden point, the forward pass stops at once.
    let stuck = forward(&problem, &sol, &[2.0], &stage, ForwardMode::Reevaluate).unwrap();
    assert_eq!(stuck.infeasible_stage, Some(0));
    assert!(stuck.controls.is_empty());
    assert!(exhaustive(&problem, &weighting, &[2.0], &stage, &options, 10_000)
        .unwrap()
        .is_none());
}

#[test]
fn clamping_keeps_out_of_grid_transitions_feasible() {
    let stage = |q: &StageQuery| -> Result<StageOutcome, String> {
        Ok(StageOutcome::feasible(vec![q.x[0] + q.u[0]], vec![-q.u[0]]))
    };
    let problem = Problem::new(
        vec![Grid::uniform(0.0, 2.0, 3).unwrap()],
        scalar_controls(&[0.0, 1.0]),
        3,
        1,
    )
    .unwrap();
    let weighting = Weighting::unscaled(vec![1.0]).unwrap();
    let matrix = compute_cost_matrix(&problem, &stage, &ComputeOptions::default()).unwrap();
    let strict = backward(&matrix, &weighting, &BackwardOptions::default()).unwrap();
    let clamp = backward(
        &matrix,
        &weighting,
        &BackwardOptions {
            out_of_grid: OutOfGrid::Clamp,
            ..Default::default()
        },
    )
    .unwrap();
    // Strictly, at most two steps up fit into the grid from 0; clamping allows three.
    assert_eq!(strict.cost_to_go[0][0], -2.0);
    assert_eq!(clamp.cost_to_go[0][0], -3.0);
}

#[test]
fn normalised_and_per_stage_weightings() {
    let w = Weighting::normalised(vec![0.25, 0.25, 0.5], &[2.0, 0.5, -4.0]).unwrap();
    // 0.25·3/2 + 0.25·1/0.5 + 0.5·(−8)/(−4)
    assert_eq!(w.stage_cost(0, &[3.0, 1.0, -8.0]), 0.375 + 0.5 + 1.0);
    let e = Weighting::normalised(vec![1.0], &[0.0]).unwrap_err();
    assert_eq!(e.code(), "dp::E005");
    let p = Weighting::per_stage(vec![1.0, 2.0], vec![vec![1.0, 1.0], vec![0.5, 0.1]]).unwrap();
    assert_eq!(p.stage_cost(0, &[1.0, 1.0]), 3.0);
    assert!(approx(p.stage_cost(1, &[1.0, 1.0]), 0.7, 1e-15));
    // A per-stage weighting must cover every stage of the problem.
    let problem = Problem::new(vec![Grid::uniform(0.0, 1.0, 2).unwrap()], vec![vec![0.0]], 3, 2).unwrap();
    let matrix = compute_cost_matrix(
        &problem,
        &|_: &StageQuery| Ok(StageOutcome::feasible(vec![0.0], vec![0.0, 0.0])),
        &ComputeOptions::default(),
    )
    .unwrap();
    let e = backward(&matrix, &p, &BackwardOptions::default()).unwrap_err();
    assert_eq!(e.code(), "dp::E005");
}
