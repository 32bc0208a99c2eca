//! Backward recursion over a computed cost matrix for one weighting.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::DpError;
use crate::matrix::CostMatrix;
use crate::problem::Problem;

/// Default penalty for infeasible states (DPM's `myInf`): large, but finite so that
/// interpolation between feasible and infeasible neighbours still orders the choices.
pub const DEFAULT_PENALTY: f64 = 1e10;

/// Weighting of the cost terms: the stage cost is `Σ_i w_i · s_i · term_i` (summed in term
/// order), with weights `w` and scale factors `s`.
///
/// The paper (Eqs. 15–16) uses `J(k) = Σ_i w_i j_i(k) n_i` with `n_i = 1 / j_i^baseline`, the
/// reciprocal of the term's total over the cycle for the no-heating baseline:
/// [`Weighting::normalised`] builds exactly that. Eq. 15 writes `n_i(k)`; should a per-stage
/// normalisation be wanted, [`Weighting::per_stage`] takes one scale vector per stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Weighting {
    weights: Vec<f64>,
    scales: Scales,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Scales {
    PerTerm(Vec<f64>),
    PerStage(Vec<Vec<f64>>),
}

fn check_finite(what: &str, v: &[f64]) -> Result<(), DpError> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err(DpError::InvalidWeighting {
            reason: format!("{what} must be finite"),
        });
    }
    Ok(())
}

impl Weighting {
    /// Weights with scale factor 1 for every term.
    pub fn unscaled(weights: Vec<f64>) -> Result<Weighting, DpError> {
        let n = weights.len();
        Weighting::new(weights, vec![1.0; n])
    }

    /// Weights `w` and per-term scale factors `s` (same length).
    pub fn new(weights: Vec<f64>, scales: Vec<f64>) -> Result<Weighting, DpError> {
        check_finite("weights", &weights)?;
        check_finite("scale factors", &scales)?;
        if weights.len() != scales.len() {
            return Err(DpError::InvalidWeighting {
                reason: format!("{} weights but {} scale factors", weights.len(), scales.len()),
            });
        }
        Ok(Weighting {
            weights,
            scales: Scales::PerTerm(scales),
        })
    }

    /// The paper's normalisation (Eq. 16, `1 = n_i j_i^baseline`): scale factor
    /// `s_i = 1 / baseline_i`, where `baseline_i` is term i accumulated over the baseline run.
    /// A zero or non-finite baseline is an error.
    pub fn normalised(weights: Vec<f64>, baseline: &[f64]) -> Result<Weighting, DpError> {
        if let Some(i) = baseline.iter().position(|b| *b == 0.0 || !b.is_finite()) {
            return Err(DpError::InvalidWeighting {
                reason: format!("baseline term {i} is {}, cannot normalise", baseline[i]),
            });
        }
        Weighting::new(weights, baseline.iter().map(|b| 1.0 / b).collect())
    }

    /// Weights with a separate scale vector for every stage.
    pub fn per_stage(weights: Vec<f64>, scales: Vec<Vec<f64>>) -> Result<Weighting, DpError> {
        check_finite("weights", &weights)?;
        for (k, s) in scales.iter().enumerate() {
            check_finite("scale factors", s)?;
            if s.len() != weights.len() {
                return Err(DpError::InvalidWeighting {
                    reason: format!("stage {k} has {} scale factors for {} weights", s.len(), weights.len()),
                });
            }
        }
        Ok(Weighting {
            weights,
            scales: Scales::PerStage(scales),
        })
    }

    /// The weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Weighted stage cost `Σ_i w_i · s_i · term_i` of stage `stage`.
    pub fn stage_cost(&self, stage: usize, terms: &[f64]) -> f64 {
        let scales = match &self.scales {
            Scales::PerTerm(s) => s.as_slice(),
            Scales::PerStage(s) => s[stage].as_slice(),
        };
        let mut c = 0.0;
        for ((w, s), t) in self.weights.iter().zip(scales).zip(terms) {
            c += w * s * t;
        }
        c
    }

    pub(crate) fn check(&self, problem: &Problem) -> Result<(), DpError> {
        if self.weights.len() != problem.n_terms() {
            return Err(DpError::InvalidWeighting {
                reason: format!("{} weights for {} cost terms", self.weights.len(), problem.n_terms()),
            });
        }
        if let Scales::PerStage(s) = &self.scales {
            if s.len() != problem.n_stages() {
                return Err(DpError::InvalidWeighting {
                    reason: format!("{} per-stage scale vectors for {} stages", s.len(), problem.n_stages()),
                });
            }
        }
        Ok(())
    }
}

/// What happens to a next state outside the grid box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum OutOfGrid {
    /// The transition is infeasible and charged the penalty (DPM's behaviour).
    #[default]
    Infeasible,
    /// The cost-to-go is taken at the nearest point of the grid box.
    Clamp,
}

/// A terminal cost function `F(x_N)`.
pub type TerminalFn = dyn Fn(&[f64]) -> f64 + Sync;

/// Options of the backward pass (also used by the forward and exhaustive passes).
#[derive(Clone, Copy)]
pub struct BackwardOptions<'a> {
    /// Cost charged for infeasible transitions; every cost-to-go is capped at this value.
    pub penalty: f64,
    /// Treatment of next states outside the grid.
    pub out_of_grid: OutOfGrid,
    /// Terminal cost `F(x_N)`; values that are not finite or reach the penalty mark the final
    /// state infeasible. `None` means zero.
    pub terminal: Option<&'a TerminalFn>,
}

impl Default for BackwardOptions<'_> {
    fn default() -> Self {
        BackwardOptions {
            penalty: DEFAULT_PENALTY,
            out_of_grid: OutOfGrid::Infeasible,
            terminal: None,
        }
    }
}

impl std::fmt::Debug for BackwardOptions<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BackwardOptions")
            .field("penalty", &self.penalty)
            .field("out_of_grid", &self.out_of_grid)
            .field("terminal", &self.terminal.is_some())
            .finish()
    }
}

impl BackwardOptions<'_> {
    pub(crate) fn terminal_cost(&self, x: &[f64]) -> f64 {
        match self.terminal {
            None => 0.0,
            Some(f) => {
                let v = f(x);
                if v.is_finite() && v < self.penalty {
                    v
                } else {
                    self.penalty
                }
            }
        }
    }
}

/// Result of the backward pass: the optimal cost-to-go `J_k` and the optimal control index at
/// every grid point of every stage, plus what the forward passes need to reuse them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackwardSolution {
    /// `cost_to_go[k][p]` for k in 0..=N; `cost_to_go[N]` is the terminal cost.
    pub cost_to_go: Vec<Vec<f64>>,
    /// `policy[k][p]`: index of the minimising control at stage k, grid point p (the lowest
    /// index among equal costs).
    pub policy: Vec<Vec<usize>>,
    /// The weighting used.
    pub weighting: Weighting,
    /// The penalty used.
    pub penalty: f64,
    /// The out-of-grid rule used.
    pub out_of_grid: OutOfGrid,
}

impl BackwardSolution {
    /// Interpolated cost-to-go `J_k(x)` (the penalty outside the grid unless clamping). NaN if
    /// the interpolation would read a grid point the solution does not define (a point a
    /// pruned matrix did not reach; see [`crate::PrunedDp`]).
    pub fn cost_to_go_at(&self, problem: &Problem, stage: usize, x: &[f64]) -> f64 {
        match self.lookup(problem, stage, x) {
            Ok(Some(v)) => v.min(self.penalty),
            Ok(None) => self.penalty,
            Err(_) => f64::NAN,
        }
    }

    /// Whether grid point `point` at stage `stage` has a cost-to-go below the penalty.
    pub fn is_feasible(&self, stage: usize, point: usize) -> bool {
        self.cost_to_go[stage][point] < self.penalty
    }

    /// Whether the cost-to-go and policy of grid point `point` at stage `stage` are defined.
    /// A full-grid solution defines every point; a pruned one only those it reached, and
    /// stores NaN as the cost-to-go of the others.
    pub fn is_defined(&self, stage: usize, point: usize) -> bool {
        !self.cost_to_go[stage][point].is_nan()
    }

    /// `J_k` interpolated at `x`: `Ok(None)` outside the grid (unless clamping) and
    /// `Err(point)` naming the first stencil point whose value is undefined. The arithmetic is
    /// that of [`crate::StateGrid::interpolate`], corner for corner.
    pub(crate) fn lookup(&self, problem: &Problem, stage: usize, x: &[f64]) -> Result<Option<f64>, usize> {
        let clamp = self.out_of_grid == OutOfGrid::Clamp;
        let values = &self.cost_to_go[stage];
        let mut sum = 0.0;
        let mut undefined = None;
        let inside = problem.grid().corners(x, clamp, |index, weight| {
            let v = values[index];
            if v.is_nan() {
                undefined.get_or_insert(index);
            }
            sum += weight * v;
        });
        match (inside, undefined) {
            (None, _) => Ok(None),
            (Some(()), Some(p)) => Err(p),
            (Some(()), None) => Ok(Some(sum)),
        }
    }

    /// Cost of moving to `next_x` with the given stage terms: weighted stage cost plus the
    /// interpolated cost-to-go, capped at the penalty; `Err(point)` if that reads an undefined
    /// point of stage `stage + 1`.
    pub(crate) fn transition_cost(
        &self,
        problem: &Problem,
        stage: usize,
        feasible: bool,
        terms: &[f64],
        next_x: &[f64],
    ) -> Result<f64, usize> {
        if !feasible {
            return Ok(self.penalty);
        }
        Ok(match self.lookup(problem, stage + 1, next_x)? {
            None => self.penalty,
            Some(j) => (self.weighting.stage_cost(stage, terms) + j).min(self.penalty),
        })
    }

    /// A solution with only the terminal cost `J_N` (at every grid point) defined.
    pub(crate) fn terminal_only(
        problem: &Problem,
        weighting: &Weighting,
        options: &BackwardOptions<'_>,
    ) -> Result<BackwardSolution, DpError> {
        weighting.check(problem)?;
        if !(options.penalty.is_finite() && options.penalty > 0.0) {
            return Err(DpError::InvalidProblem {
                reason: format!("penalty must be finite and positive, got {}", options.penalty),
            });
        }
        let np = problem.grid().n_points();
        let n = problem.n_stages();
        let terminal: Vec<f64> = (0..np)
            .into_par_iter()
            .map(|p| options.terminal_cost(&problem.grid().point(p)))
            .collect();
        let mut cost_to_go = vec![vec![f64::NAN; np]; n + 1];
        cost_to_go[n] = terminal;
        Ok(BackwardSolution {
            cost_to_go,
            policy: vec![vec![0; np]; n],
            weighting: weighting.clone(),
            penalty: options.penalty,
            out_of_grid: options.out_of_grid,
        })
    }

    /// Computes `J_k` and the policy at the grid points `rows` of stage `k` (in parallel, each
    /// value by one thread in a fixed order). Every entry of these rows must be computed and
    /// every cost-to-go they read at stage `k + 1` defined; anything else is an error, never a
    /// value, so an unreached point can never leak into a result.
    pub(crate) fn solve_rows(&mut self, matrix: &CostMatrix, k: usize, rows: &[usize]) -> Result<(), DpError> {
        let problem = matrix.problem();
        let nu = problem.n_controls();
        let this = &*self;
        let solved: Vec<Result<(usize, f64), DpError>> = rows
            .par_iter()
            .map(|&p| {
                let mut costs = Vec::with_capacity(nu);
                for u in 0..nu {
                    let e = matrix.entry(k, p, u).ok_or_else(|| DpError::Unreached {
                        reason: format!("entry (stage {k}, point {p}, control {u}) is not computed"),
                    })?;
                    let c = this
                        .transition_cost(problem, k, e.feasible, e.cost_terms, e.next_x)
                        .map_err(|q| DpError::Unreached {
                            reason: format!(
                                "stage {k}, point {p}, control {u} reaches point {q} of stage {}, whose cost-to-go is not computed",
                                k + 1
                            ),
                        })?;
                    costs.push(c);
                }
                Ok(argmin(costs))
            })
            .collect();
        for (&p, r) in rows.iter().zip(solved) {
            let (u, j) = r?;
            self.policy[k][p] = u;
            self.cost_to_go[k][p] = j;
        }
        Ok(())
    }
}

/// Index and value of the smallest cost; the first index wins ties, so the choice is
/// deterministic.
pub(crate) fn argmin(costs: impl IntoIterator<Item = f64>) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    for (i, c) in costs.into_iter().enumerate() {
        if c < best.1 {
            best = (i, c);
        }
    }
    best
}

/// Backward recursion `J_k(x) = min_u [ w·s·terms(k, x, u) + J_{k+1}(f(k, x, u)) ]`, with
/// `J_N = F` and multilinear interpolation of `J_{k+1}` at off-grid next states. Infeasible
/// entries and next states outside the grid cost the penalty; every `J_k` is capped at the
/// penalty. Grid points of a stage are processed in parallel; each value is computed by one
/// thread in a fixed order, so results do not depend on the thread count.
pub fn backward(
    matrix: &CostMatrix,
    weighting: &Weighting,
    options: &BackwardOptions<'_>,
) -> Result<BackwardSolution, DpError> {
    let problem = matrix.problem();
    weighting.check(problem)?;
    if !matrix.is_complete() {
        return Err(DpError::IncompleteMatrix {
            reason: format!("{} of {} entries computed", matrix.n_computed(), problem.n_entries()),
        });
    }
    let np = problem.grid().n_points();
    let mut sol = BackwardSolution::terminal_only(problem, weighting, options)?;
    let all: Vec<usize> = (0..np).collect();
    for k in (0..problem.n_stages()).rev() {
        sol.solve_rows(matrix, k, &all)?;
    }
    Ok(sol)
}
