//! Forward passes from an actual initial state, and exhaustive enumeration for validation.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backward::{argmin, BackwardOptions, BackwardSolution, OutOfGrid, Weighting};
use crate::error::DpError;
use crate::problem::{validate_outcome, Problem, StageFn, StageOutcome, StageQuery};

/// How the forward pass chooses the control at the actual (generally off-grid) state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ForwardMode {
    /// Evaluate the stage function for every control at the actual state and take the one that
    /// minimises stage cost plus interpolated cost-to-go (DPM's forward pass).
    #[default]
    Reevaluate,
    /// Take the stored optimal control of the nearest grid point and evaluate only that one.
    NearestPolicy,
}

/// A control sequence with the states, terms and costs it produces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Control index applied at each stage.
    pub controls: Vec<usize>,
    /// Control vector applied at each stage.
    pub u: Vec<Vec<f64>>,
    /// Visited states x_0, x_1, ... (one more than the stages completed).
    pub states: Vec<Vec<f64>>,
    /// Unweighted cost terms of each completed stage.
    pub terms: Vec<Vec<f64>>,
    /// Weighted cost of each completed stage.
    pub stage_costs: Vec<f64>,
    /// Terminal cost at the final state (zero if the trajectory stopped early). The forward
    /// passes take it from the grid (interpolated `J_N`), the exhaustive search from the
    /// terminal function itself.
    pub terminal_cost: f64,
    /// Sum of the stage costs plus the terminal cost.
    pub total_cost: f64,
    /// Cost predicted by the DP at the initial state (`J_0(x_0)` interpolated); equal to
    /// `total_cost` for the exhaustive search.
    pub predicted_cost: f64,
    /// First stage whose applied transition was infeasible or left the grid; the trajectory
    /// stops there. `Some(N)` (N = number of stages) means the final state's terminal cost
    /// reached the penalty. `None` for a complete, feasible trajectory.
    pub infeasible_stage: Option<usize>,
}

impl Trajectory {
    /// Each cost term summed over the completed stages.
    pub fn term_totals(&self) -> Vec<f64> {
        let n = self.terms.first().map_or(0, |t| t.len());
        let mut totals = vec![0.0; n];
        for t in &self.terms {
            for (acc, v) in totals.iter_mut().zip(t) {
                *acc += v;
            }
        }
        totals
    }
}

fn eval_at<F: StageFn + ?Sized>(
    problem: &Problem,
    stage_fn: &F,
    stage: usize,
    x: &[f64],
    control: usize,
) -> Result<StageOutcome, DpError> {
    let query = StageQuery {
        stage,
        x,
        u_index: control,
        u: &problem.controls()[control],
    };
    // Forward evaluations are not at a grid point; `usize::MAX` marks that in error messages.
    let point = usize::MAX;
    let out = stage_fn.eval(&query).map_err(|message| DpError::StageFailed {
        stage,
        point,
        control,
        message,
    })?;
    validate_outcome(problem, out, stage, point, control)
}

/// Runs the policy of `solution` from the actual initial state `x0`, calling `stage_fn` at the
/// actual state of every stage. In [`ForwardMode::Reevaluate`] all controls of a stage are
/// evaluated in parallel and the first minimiser (lowest index) is applied. A cost-to-go the
/// pass needs but `solution` does not define (a pruned solution) is an error
/// ([`crate::codes::UNREACHED`]); [`crate::PrunedDp::solve`] computes such points instead.
pub fn forward<F: StageFn + ?Sized>(
    problem: &Problem,
    solution: &BackwardSolution,
    x0: &[f64],
    stage_fn: &F,
    mode: ForwardMode,
) -> Result<Trajectory, DpError> {
    forward_with(problem, &mut Fixed(solution), x0, stage_fn, mode)
}

/// Where a forward pass reads its cost-to-go: a fixed solution, or one that a pruned matrix
/// extends on demand.
pub(crate) trait Oracle {
    /// The current solution.
    fn solution(&self) -> &BackwardSolution;
    /// Makes the cost-to-go and policy of `points` at `stage` defined, or fails.
    fn ensure(&mut self, stage: usize, points: &[usize]) -> Result<(), DpError>;
}

struct Fixed<'a>(&'a BackwardSolution);

impl Oracle for Fixed<'_> {
    fn solution(&self) -> &BackwardSolution {
        self.0
    }

    fn ensure(&mut self, stage: usize, points: &[usize]) -> Result<(), DpError> {
        match points.iter().find(|&&p| !self.0.is_defined(stage, p)) {
            None => Ok(()),
            Some(p) => Err(DpError::Unreached {
                reason: format!(
                    "the forward pass needs point {p} of stage {stage}, which the solution does not define"
                ),
            }),
        }
    }
}

/// The forward pass of [`forward`], asking `oracle` for every grid point whose cost-to-go or
/// policy it is about to read: the stencil of `x0` at stage 0, the stencils of all feasible
/// next states of a stage in [`ForwardMode::Reevaluate`] (after evaluating them, before
/// comparing them), and the nearest grid point in [`ForwardMode::NearestPolicy`].
pub(crate) fn forward_with<F: StageFn + ?Sized>(
    problem: &Problem,
    oracle: &mut dyn Oracle,
    x0: &[f64],
    stage_fn: &F,
    mode: ForwardMode,
) -> Result<Trajectory, DpError> {
    problem.check_state(x0)?;
    let np = problem.grid().n_points();
    {
        let solution = oracle.solution();
        if solution.policy.len() != problem.n_stages()
            || solution.cost_to_go.len() != problem.n_stages() + 1
            || solution.cost_to_go.iter().any(|j| j.len() != np)
            || solution
                .policy
                .iter()
                .any(|p| p.len() != np || p.iter().any(|&c| c >= problem.n_controls()))
            || solution.weighting.check(problem).is_err()
        {
            return Err(DpError::IncompleteMatrix {
                reason: "the backward solution does not belong to this problem".into(),
            });
        }
    }
    let clamp = oracle.solution().out_of_grid == OutOfGrid::Clamp;
    let unreached = |stage: usize, q: usize| DpError::Unreached {
        reason: format!("the forward pass read point {q} of stage {stage} after it was ensured"),
    };
    if let Some(stencil) = problem.grid().stencil(x0, clamp) {
        oracle.ensure(0, &stencil)?;
    }
    let predicted_cost = oracle.solution().cost_to_go_at(problem, 0, x0);
    let mut traj = Trajectory {
        controls: Vec::new(),
        u: Vec::new(),
        states: vec![x0.to_vec()],
        terms: Vec::new(),
        stage_costs: Vec::new(),
        terminal_cost: 0.0,
        total_cost: 0.0,
        predicted_cost,
        infeasible_stage: None,
    };
    let mut x = x0.to_vec();
    for k in 0..problem.n_stages() {
        let (control, out) = match mode {
            ForwardMode::Reevaluate => {
                let outs: Vec<Result<StageOutcome, DpError>> = (0..problem.n_controls())
                    .into_par_iter()
                    .map(|u| eval_at(problem, stage_fn, k, &x, u))
                    .collect();
                let outs: Vec<StageOutcome> = outs.into_iter().collect::<Result<_, _>>()?;
                let mut needed: Vec<usize> = outs
                    .iter()
                    .filter(|o| o.feasible)
                    .filter_map(|o| problem.grid().stencil(&o.next_x, clamp))
                    .flatten()
                    .collect();
                needed.sort_unstable();
                needed.dedup();
                oracle.ensure(k + 1, &needed)?;
                let solution = oracle.solution();
                let costs = outs
                    .iter()
                    .map(|o| solution.transition_cost(problem, k, o.feasible, &o.cost_terms, &o.next_x))
                    .collect::<Result<Vec<f64>, usize>>()
                    .map_err(|q| unreached(k + 1, q))?;
                let (best, _) = argmin(costs);
                let out = outs.into_iter().nth(best).expect("argmin is in range");
                (best, out)
            }
            ForwardMode::NearestPolicy => {
                let p = problem.grid().nearest(&x);
                oracle.ensure(k, &[p])?;
                let c = oracle.solution().policy[k][p];
                (c, eval_at(problem, stage_fn, k, &x, c)?)
            }
        };
        let solution = oracle.solution();
        let leaves = solution.out_of_grid == OutOfGrid::Infeasible && !problem.grid().contains(&out.next_x);
        if !out.feasible || leaves {
            traj.infeasible_stage = Some(k);
            break;
        }
        let cost = solution.weighting.stage_cost(k, &out.cost_terms);
        traj.controls.push(control);
        traj.u.push(problem.controls()[control].clone());
        traj.stage_costs.push(cost);
        traj.terms.push(out.cost_terms);
        traj.states.push(out.next_x.clone());
        x = out.next_x;
    }
    let solution = oracle.solution();
    if traj.infeasible_stage.is_none() {
        // The terminal cost is defined at every grid point, so this needs no ensure.
        traj.terminal_cost = solution.cost_to_go_at(problem, problem.n_stages(), &x);
        if traj.terminal_cost >= solution.penalty {
            traj.infeasible_stage = Some(problem.n_stages());
        }
    }
    traj.total_cost = traj.stage_costs.iter().sum::<f64>() + traj.terminal_cost;
    Ok(traj)
}

struct Node {
    parent: usize,
    control: usize,
    x: Vec<f64>,
    terms: Vec<f64>,
    cost: f64,
    cumulative: f64,
}

/// Enumerates every control sequence from `x0` (a tree search sharing common prefixes, one
/// parallel sweep per stage) and returns the cheapest feasible one, with ties going to the
/// lexicographically smallest sequence. The same rules as the DP apply: infeasible outcomes,
/// next states outside the grid (unless clamping) and terminal costs at or above the penalty
/// discard a sequence. Returns `Ok(None)` if no sequence is feasible, and an error if
/// `n_controls^n_stages` exceeds `max_sequences`.
pub fn exhaustive<F: StageFn + ?Sized>(
    problem: &Problem,
    weighting: &Weighting,
    x0: &[f64],
    stage_fn: &F,
    options: &BackwardOptions<'_>,
    max_sequences: usize,
) -> Result<Option<Trajectory>, DpError> {
    problem.check_state(x0)?;
    weighting.check(problem)?;
    let sequences = (problem.n_controls() as f64).powi(problem.n_stages() as i32);
    if sequences > max_sequences as f64 {
        return Err(DpError::TooLarge {
            sequences,
            limit: max_sequences,
        });
    }
    let nu = problem.n_controls();
    let mut levels: Vec<Vec<Node>> = vec![vec![Node {
        parent: 0,
        control: 0,
        x: x0.to_vec(),
        terms: Vec::new(),
        cost: 0.0,
        cumulative: 0.0,
    }]];
    for k in 0..problem.n_stages() {
        let parents = &levels[k];
        let children: Vec<Result<Option<Node>, DpError>> = (0..parents.len() * nu)
            .into_par_iter()
            .map(|i| {
                let (pi, u) = (i / nu, i % nu);
                let parent = &parents[pi];
                let out = eval_at(problem, stage_fn, k, &parent.x, u)?;
                let inside = options.out_of_grid == OutOfGrid::Clamp || problem.grid().contains(&out.next_x);
                if !out.feasible || !inside {
                    return Ok(None);
                }
                let cost = weighting.stage_cost(k, &out.cost_terms);
                Ok(Some(Node {
                    parent: pi,
                    control: u,
                    x: out.next_x,
                    terms: out.cost_terms,
                    cost,
                    cumulative: parent.cumulative + cost,
                }))
            })
            .collect();
        let mut next = Vec::new();
        for c in children {
            if let Some(node) = c? {
                next.push(node);
            }
        }
        levels.push(next);
    }
    let last = &levels[problem.n_stages()];
    let totals: Vec<f64> = last
        .par_iter()
        .map(|n| {
            let t = options.terminal_cost(&n.x);
            if t >= options.penalty {
                f64::INFINITY
            } else {
                n.cumulative + t
            }
        })
        .collect();
    let (best, total) = argmin(totals.iter().copied());
    if !total.is_finite() {
        return Ok(None);
    }
    let mut path = Vec::with_capacity(problem.n_stages());
    let mut i = best;
    for k in (1..=problem.n_stages()).rev() {
        let node = &levels[k][i];
        path.push(node);
        i = node.parent;
    }
    path.reverse();
    let mut traj = Trajectory {
        controls: path.iter().map(|n| n.control).collect(),
        u: path.iter().map(|n| problem.controls()[n.control].clone()).collect(),
        states: std::iter::once(x0.to_vec())
            .chain(path.iter().map(|n| n.x.clone()))
            .collect(),
        terms: path.iter().map(|n| n.terms.clone()).collect(),
        stage_costs: path.iter().map(|n| n.cost).collect(),
        terminal_cost: options.terminal_cost(&last[best].x),
        total_cost: 0.0,
        predicted_cost: 0.0,
        infeasible_stage: None,
    };
    traj.total_cost = traj.stage_costs.iter().sum::<f64>() + traj.terminal_cost;
    traj.predicted_cost = traj.total_cost;
    Ok(Some(traj))
}
