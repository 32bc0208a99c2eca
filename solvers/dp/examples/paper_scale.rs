//! Times the DP passes on a problem of the paper's size with a cheap analytic stage function:
//! 2 states (cabin 1 K steps, battery 2 K steps), 4 heating levels, 6 stages of 300 s, 3 cost
//! terms and the 9 weightings of the paper's Table 7. Run with
//! `cargo run --release -p kirchhoff-dp --example paper_scale`.

use std::time::Instant;

use kirchhoff_dp::*;

fn main() -> Result<(), DpError> {
    let problem = Problem::new(
        vec![Grid::uniform(-15.0, 25.0, 41)?, Grid::uniform(-15.0, 41.0, 29)?],
        vec![vec![0.0], vec![3333.3], vec![6666.7], vec![10000.0]],
        6,
        3,
    )?;
    // A toy stand-in for a 300 s simulation: heat split between cabin and battery.
    let stage = |q: &StageQuery| -> Result<StageOutcome, String> {
        let (tc, tb, p) = (q.x[0], q.x[1], q.u[0]);
        let q_cabin = 10000.0 - p;
        let tc1 = tc + 300.0 * (q_cabin - 400.0 * (tc + 7.0)) / 400000.0;
        let tb1 = tb + 300.0 * (p - 300.0 * (tb + 7.0)) / 500000.0;
        let energy = 300.0 * (3000.0 + 0.1 * p);
        let dod = 0.01 * (1.0 + 0.05 * (20.0 - tb).max(0.0));
        let discomfort = 300.0 * (22.0 - 0.5 * (tc + tc1));
        Ok(StageOutcome::feasible(vec![tc1, tb1], vec![energy, dod, discomfort]))
    };
    let t = Instant::now();
    let matrix = compute_cost_matrix(&problem, &stage, &ComputeOptions::default())?;
    println!("cost matrix: {} entries in {:?}", problem.n_entries(), t.elapsed());
    let weights = [
        [0.25, 0.25, 0.5],
        [0.375, 0.125, 0.5],
        [0.125, 0.375, 0.5],
        [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
        [0.5, 1.0 / 6.0, 1.0 / 3.0],
        [1.0 / 6.0, 0.5, 1.0 / 3.0],
        [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0],
        [0.25, 1.0 / 12.0, 2.0 / 3.0],
        [1.0 / 12.0, 0.25, 2.0 / 3.0],
    ];
    let t = Instant::now();
    for w in weights {
        let weighting = Weighting::normalised(w.to_vec(), &[5.6e6, 0.061, 1.0e5])?;
        let sol = backward(&matrix, &weighting, &BackwardOptions::default())?;
        let path = forward(&problem, &sol, &[-7.0, -7.0], &stage, ForwardMode::Reevaluate)?;
        println!(
            "w = {w:.3?}: controls {:?}, cost {:.4}, infeasible at {:?}",
            path.controls, path.total_cost, path.infeasible_stage
        );
    }
    println!("9 backward + forward passes in {:?}", t.elapsed());
    Ok(())
}
