//! Exact pruning of the cost matrix: evaluate only the entries that can matter for the optimal
//! policy from a known initial state, with the same optimal schedules and costs as the full grid.
//!
//! # Why it is exact
//!
//! The backward value `J_k(p)` of a grid point depends only on the entries of row `(k, p)` (all
//! controls) and on `J_{k+1}` at the *stencils* of its feasible next states: the grid points
//! that [`crate::StateGrid::interpolate`] reads, the corners of the cell with a nonzero weight
//! ([`crate::StateGrid::stencil`]). So a set of rows `V_k` that is *closed* — every feasible,
//! in-grid (or clamped) next state of a row in `V_k` has its stencil in `V_{k+1}`, and `V_N` is
//! every point, where the terminal cost is cheap — has exactly the full grid's `J_k` at every
//! point of `V_k`, bit for bit: the same entries, the same corners, summed in the same order.
//!
//! [`PrunedDp::compute`] builds the closed set by forward reachability, stage by stage:
//! `R_0` is the stencil of the initial state; the rows of `R_k` are evaluated (in parallel, in
//! ascending entry order, checkpointed), and `R_{k+1}` is the union of the stencils of their
//! feasible next states. [`PrunedDp::solve`] runs the backward pass over these rows only; a read
//! of any other entry or cost-to-go is an error ([`crate::codes::UNREACHED`]), never a value.
//!
//! The forward pass is where the set is not enough: in [`crate::ForwardMode::Reevaluate`] it
//! simulates from the *actual*, off-grid states, whose next states can have stencils outside
//! `R_{k+1}` (and [`crate::ForwardMode::NearestPolicy`] reads the policy of the nearest grid
//! point of an actual state). Before every such read the pass asks for the points it is about to
//! read; a missing point is added *on demand* together with its reachable closure downstream
//! (the same stage-by-stage reachability, seeded with the missing points), those rows are
//! evaluated and solved from the last stage back, and only then is the value read. Adding rows
//! never changes the value of a row already solved (its inputs are unchanged), so the decisions
//! taken so far stay valid and the whole trajectory equals the full grid's.
//!
//! What is evaluated depends only on the problem, the initial state, the weightings and their
//! order, never on a checkpoint's contents or the thread count: [`PrunedDp::n_needed_entries`]
//! counts the entries the DP needed, whether evaluated or loaded.

use std::sync::atomic::{AtomicUsize, Ordering};

use crate::backward::{BackwardOptions, BackwardSolution, OutOfGrid, Weighting};
use crate::error::DpError;
use crate::forward::{forward_with, ForwardMode, Oracle, Trajectory};
use crate::matrix::{evaluate_pending, load_or_new, ComputeOptions, CostMatrix, Progress};
use crate::problem::{Problem, StageFn};

/// A cost matrix evaluated only where the DP from one initial state needs it, and extended on
/// demand by the forward passes of [`PrunedDp::solve`]. See the [module documentation](self)
/// for why the results equal the full grid's.
pub struct PrunedDp<'a, F: StageFn + ?Sized> {
    problem: &'a Problem,
    entry_fn: &'a F,
    options: ComputeOptions<'a>,
    clamp: bool,
    matrix: CostMatrix,
    /// Rows `stage * n_points + point` the DP needs; every entry of such a row is computed, and
    /// the needed rows are closed under the stencils of their feasible next states.
    needed: Vec<bool>,
    n_needed_rows: usize,
    done: AtomicUsize,
}

impl<'a, F: StageFn + ?Sized> PrunedDp<'a, F> {
    /// Evaluates the rows reachable from `x0` (see the module documentation), with `entry_fn` as
    /// the stage function of the matrix entries. `out_of_grid` is the rule of the backward
    /// passes to come: with [`OutOfGrid::Infeasible`] a next state outside the grid needs no
    /// cost-to-go. The checkpoint of `options` is loaded and written as by
    /// [`crate::compute_cost_matrix`]; `options.shard` must be `None`, because stage `k + 1`'s
    /// rows are known only once all of stage `k` is evaluated.
    pub fn compute(
        problem: &'a Problem,
        entry_fn: &'a F,
        x0: &[f64],
        out_of_grid: OutOfGrid,
        options: ComputeOptions<'a>,
    ) -> Result<PrunedDp<'a, F>, DpError> {
        if options.shard.is_some() {
            return Err(DpError::InvalidProblem {
                reason: "a pruned cost matrix cannot be sharded (each stage's rows follow from the previous stage's entries); shard the full matrix".into(),
            });
        }
        problem.check_state(x0)?;
        let matrix = load_or_new(problem, &options)?;
        let mut dp = PrunedDp {
            problem,
            entry_fn,
            options,
            clamp: out_of_grid == OutOfGrid::Clamp,
            matrix,
            needed: vec![false; problem.n_stages() * problem.grid().n_points()],
            n_needed_rows: 0,
            done: AtomicUsize::new(0),
        };
        dp.report();
        let seeds = problem.grid().stencil(x0, dp.clamp).unwrap_or_default();
        dp.reach(0, seeds)?;
        if let Some(path) = options.checkpoint {
            // As for the full matrix: a checkpoint exists after the computation, even when
            // every entry was loaded.
            if !path.exists() {
                dp.matrix.save(path)?;
            }
        }
        Ok(dp)
    }

    /// The matrix: every needed entry, plus any other entry a loaded checkpoint held.
    pub fn matrix(&self) -> &CostMatrix {
        &self.matrix
    }

    /// Number of entries the DP has needed so far (evaluated or loaded from a checkpoint).
    pub fn n_needed_entries(&self) -> usize {
        self.n_needed_rows * self.problem.n_controls()
    }

    /// How many of the needed entries are infeasible.
    pub fn n_needed_infeasible(&self) -> usize {
        let (np, nu) = (self.problem.grid().n_points(), self.problem.n_controls());
        (0..self.needed.len())
            .filter(|&r| self.needed[r])
            .flat_map(|r| (0..nu).map(move |u| (r / np, r % np, u)))
            .filter(|&(k, p, u)| self.matrix.entry(k, p, u).is_some_and(|e| !e.feasible))
            .count()
    }

    /// The matrix restricted to the needed entries. A checkpoint loaded from a full or merged
    /// matrix holds more; saving this one instead makes the checkpoint a pruned study leaves
    /// depend only on the study.
    pub fn needed_matrix(&self) -> CostMatrix {
        // Entry `e` belongs to row `e / n_controls` (the control varies fastest).
        let nu = self.problem.n_controls();
        self.matrix.restricted(|e| self.needed[e / nu])
    }

    /// Backward pass for `weighting` over the needed rows, then the forward pass from `x0`
    /// (calling `stage_fn` at the actual states), which adds and evaluates the rows it needs
    /// beyond them. Equal to [`crate::backward`] and [`crate::forward`] on the full matrix, at
    /// every grid point the returned solution defines ([`BackwardSolution::is_defined`]; the
    /// others hold NaN) and for the whole trajectory.
    pub fn solve<G: StageFn + ?Sized>(
        &mut self,
        stage_fn: &G,
        weighting: &Weighting,
        options: &BackwardOptions<'_>,
        x0: &[f64],
        mode: ForwardMode,
    ) -> Result<(BackwardSolution, Trajectory), DpError> {
        let problem = self.problem;
        let np = problem.grid().n_points();
        let mut sol = BackwardSolution::terminal_only(problem, weighting, options)?;
        for k in (0..problem.n_stages()).rev() {
            let rows: Vec<usize> = (0..np).filter(|&p| self.needed[k * np + p]).collect();
            sol.solve_rows(&self.matrix, k, &rows)?;
        }
        let mut oracle = Extending { dp: self, sol };
        let traj = forward_with(problem, &mut oracle, x0, stage_fn, mode)?;
        Ok((oracle.sol, traj))
    }

    fn report(&self) {
        if let Some(cb) = self.options.progress {
            cb(Progress {
                done: self.done.load(Ordering::Relaxed),
                total: self.n_needed_entries(),
            });
        }
    }

    /// Adds the rows `seeds` of stage `s` and their reachable closure downstream to the needed
    /// rows, evaluating the entries not yet computed, one stage at a time. Returns the rows
    /// added per stage (`added[j - s]` for stage `j`), each in ascending order.
    fn reach(&mut self, s: usize, mut frontier: Vec<usize>) -> Result<Vec<Vec<usize>>, DpError> {
        let problem = self.problem;
        let (n, np, nu) = (problem.n_stages(), problem.grid().n_points(), problem.n_controls());
        let mut added = vec![Vec::new(); n.saturating_sub(s)];
        for j in s..n {
            frontier.sort_unstable();
            frontier.dedup();
            let rows: Vec<usize> = frontier.drain(..).filter(|&p| !self.needed[j * np + p]).collect();
            // Rows already needed have their closure needed too, so nothing new lies beyond.
            if rows.is_empty() {
                break;
            }
            for &p in &rows {
                self.needed[j * np + p] = true;
            }
            self.n_needed_rows += rows.len();
            let pending: Vec<usize> = rows
                .iter()
                .flat_map(|&p| (0..nu).map(move |u| problem.entry_index(j, p, u)))
                .filter(|&e| !self.matrix.is_computed(e))
                .collect();
            self.done.fetch_add(rows.len() * nu - pending.len(), Ordering::Relaxed);
            self.report();
            let total = self.n_needed_entries();
            evaluate_pending(
                &mut self.matrix,
                self.entry_fn,
                &pending,
                &self.options,
                &self.done,
                total,
            )?;
            if j + 1 < n {
                for &p in &rows {
                    for u in 0..nu {
                        let e = self.matrix.entry(j, p, u).ok_or_else(|| DpError::Unreached {
                            reason: format!("entry (stage {j}, point {p}, control {u}) was not evaluated"),
                        })?;
                        if e.feasible {
                            if let Some(st) = problem.grid().stencil(e.next_x, self.clamp) {
                                frontier.extend(st);
                            }
                        }
                    }
                }
            }
            added[j - s] = rows;
        }
        Ok(added)
    }
}

/// The forward pass's view of a pruned DP: a missing point is added with its closure, whose
/// rows are then solved from the last stage back.
struct Extending<'s, 'a, F: StageFn + ?Sized> {
    dp: &'s mut PrunedDp<'a, F>,
    sol: BackwardSolution,
}

impl<F: StageFn + ?Sized> Oracle for Extending<'_, '_, F> {
    fn solution(&self) -> &BackwardSolution {
        &self.sol
    }

    fn ensure(&mut self, stage: usize, points: &[usize]) -> Result<(), DpError> {
        let n = self.dp.problem.n_stages();
        // The terminal cost is defined at every point.
        if stage >= n {
            return Ok(());
        }
        let missing: Vec<usize> = points
            .iter()
            .copied()
            .filter(|&p| !self.sol.is_defined(stage, p))
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        let added = self.dp.reach(stage, missing)?;
        for (j, rows) in added.iter().enumerate().rev() {
            self.sol.solve_rows(&self.dp.matrix, stage + j, rows)?;
        }
        match points.iter().find(|&&p| !self.sol.is_defined(stage, p)) {
            None => Ok(()),
            Some(p) => Err(DpError::Unreached {
                reason: format!("point {p} of stage {stage} is still undefined after extending the matrix"),
            }),
        }
    }
}
