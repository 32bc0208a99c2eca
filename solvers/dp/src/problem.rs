//! Problem description and the stage-function interface.

use serde::{Deserialize, Serialize};

use crate::error::DpError;
use crate::grid::{Grid, StateGrid};

/// A DP problem: a state grid, a finite set of control vectors, a number of stages and the number
/// of cost terms the stage function reports.
///
/// The `tag` identifies everything the stage function depends on that the grid does not show
/// (model, parameters, ambient temperature, ...). It is stored in checkpoints so that a
/// checkpoint of another scenario is rejected instead of silently reused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ProblemData", into = "ProblemData")]
pub struct Problem {
    grid: StateGrid,
    controls: Vec<Vec<f64>>,
    n_stages: usize,
    n_terms: usize,
    tag: String,
}

impl Problem {
    /// Builds a problem. `controls` holds one vector per discrete control; all must have the same
    /// length (at least 1) and finite entries.
    pub fn new(grids: Vec<Grid>, controls: Vec<Vec<f64>>, n_stages: usize, n_terms: usize) -> Result<Problem, DpError> {
        let grid = StateGrid::new(grids)?;
        if n_stages == 0 {
            return Err(DpError::InvalidProblem {
                reason: "at least one stage is required".into(),
            });
        }
        if n_terms == 0 {
            return Err(DpError::InvalidProblem {
                reason: "at least one cost term is required".into(),
            });
        }
        if controls.is_empty() {
            return Err(DpError::InvalidProblem {
                reason: "at least one control is required".into(),
            });
        }
        let m = controls[0].len();
        if m == 0 {
            return Err(DpError::InvalidProblem {
                reason: "control vectors must have at least one entry".into(),
            });
        }
        for (i, u) in controls.iter().enumerate() {
            if u.len() != m {
                return Err(DpError::InvalidProblem {
                    reason: format!("control {i} has {} entries, control 0 has {m}", u.len()),
                });
            }
            if u.iter().any(|v| !v.is_finite()) {
                return Err(DpError::InvalidProblem {
                    reason: format!("control {i} has a non-finite entry"),
                });
            }
        }
        let n_entries = n_stages
            .checked_mul(grid.n_points())
            .and_then(|n| n.checked_mul(controls.len()));
        if n_entries.is_none() {
            return Err(DpError::InvalidProblem {
                reason: "the cost matrix size overflows".into(),
            });
        }
        Ok(Problem {
            grid,
            controls,
            n_stages,
            n_terms,
            tag: String::new(),
        })
    }

    /// Sets the identity tag stored in (and checked against) checkpoints.
    pub fn with_tag(mut self, tag: impl Into<String>) -> Problem {
        self.tag = tag.into();
        self
    }

    /// The state grid.
    pub fn grid(&self) -> &StateGrid {
        &self.grid
    }

    /// The discrete controls.
    pub fn controls(&self) -> &[Vec<f64>] {
        &self.controls
    }

    /// Number of discrete controls.
    pub fn n_controls(&self) -> usize {
        self.controls.len()
    }

    /// Number of stages N (states are indexed 0..=N, controls 0..N).
    pub fn n_stages(&self) -> usize {
        self.n_stages
    }

    /// Number of cost terms per stage evaluation.
    pub fn n_terms(&self) -> usize {
        self.n_terms
    }

    /// Number of state dimensions.
    pub fn dims(&self) -> usize {
        self.grid.dims()
    }

    /// The identity tag.
    pub fn tag(&self) -> &str {
        &self.tag
    }

    /// Number of cost-matrix entries: stages × grid points × controls.
    pub fn n_entries(&self) -> usize {
        self.n_stages * self.grid.n_points() * self.controls.len()
    }

    /// Linear entry index; the control varies fastest, then the grid point, then the stage.
    pub(crate) fn entry_index(&self, stage: usize, point: usize, control: usize) -> usize {
        (stage * self.grid.n_points() + point) * self.controls.len() + control
    }

    pub(crate) fn entry_parts(&self, entry: usize) -> (usize, usize, usize) {
        let nu = self.controls.len();
        let np = self.grid.n_points();
        (entry / (np * nu), (entry / nu) % np, entry % nu)
    }

    pub(crate) fn check_state(&self, x: &[f64]) -> Result<(), DpError> {
        if x.len() != self.dims() {
            return Err(DpError::InvalidState {
                reason: format!("expected {} entries, got {}", self.dims(), x.len()),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(DpError::InvalidState {
                reason: "state has a non-finite entry".into(),
            });
        }
        Ok(())
    }
}

/// Serialised form of a [`Problem`]; deserialisation re-runs the validation of [`Problem::new`].
#[derive(Serialize, Deserialize)]
struct ProblemData {
    grids: Vec<Grid>,
    controls: Vec<Vec<f64>>,
    n_stages: usize,
    n_terms: usize,
    tag: String,
}

impl TryFrom<ProblemData> for Problem {
    type Error = DpError;
    fn try_from(d: ProblemData) -> Result<Problem, DpError> {
        Ok(Problem::new(d.grids, d.controls, d.n_stages, d.n_terms)?.with_tag(d.tag))
    }
}

impl From<Problem> for ProblemData {
    fn from(p: Problem) -> ProblemData {
        ProblemData {
            grids: p.grid.grids().to_vec(),
            controls: p.controls,
            n_stages: p.n_stages,
            n_terms: p.n_terms,
            tag: p.tag,
        }
    }
}

/// One stage evaluation request: start the system at state `x` at the beginning of stage `stage`
/// and apply control `u` (the `u_index`-th control) for the whole stage.
#[derive(Debug, Clone, Copy)]
pub struct StageQuery<'a> {
    /// Stage index k in 0..N.
    pub stage: usize,
    /// Start state (a grid point during cost-matrix generation, the actual state in forward passes).
    pub x: &'a [f64],
    /// Index of the control in [`Problem::controls`].
    pub u_index: usize,
    /// The control vector.
    pub u: &'a [f64],
}

/// Result of one stage evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageOutcome {
    /// State at the end of the stage (length = number of state dimensions).
    pub next_x: Vec<f64>,
    /// Unweighted cost components of this stage (length = [`Problem::n_terms`]).
    pub cost_terms: Vec<f64>,
    /// False if the stage violates a constraint; the DP then charges the penalty and ignores
    /// `next_x` and `cost_terms` (they may be anything, even NaN).
    pub feasible: bool,
}

impl StageOutcome {
    /// A feasible outcome.
    pub fn feasible(next_x: Vec<f64>, cost_terms: Vec<f64>) -> StageOutcome {
        StageOutcome {
            next_x,
            cost_terms,
            feasible: true,
        }
    }

    /// An infeasible outcome of the given shape, filled with zeros.
    pub fn infeasible(dims: usize, n_terms: usize) -> StageOutcome {
        StageOutcome {
            next_x: vec![0.0; dims],
            cost_terms: vec![0.0; n_terms],
            feasible: false,
        }
    }
}

/// The stage function: a pure function of the query (the same query must give the same outcome,
/// whichever thread evaluates it). An `Err` is a hard failure (for example a solver crash) and
/// aborts the pass; constraint violations should be reported as infeasible outcomes instead.
pub trait StageFn: Sync {
    /// Evaluates one stage.
    fn eval(&self, query: &StageQuery<'_>) -> Result<StageOutcome, String>;
}

impl<F> StageFn for F
where
    F: Fn(&StageQuery<'_>) -> Result<StageOutcome, String> + Sync,
{
    fn eval(&self, query: &StageQuery<'_>) -> Result<StageOutcome, String> {
        self(query)
    }
}

/// Checks the shape and finiteness of an outcome; infeasible outcomes are normalised to zeros so
/// that stored matrices never contain NaN.
pub(crate) fn validate_outcome(
    problem: &Problem,
    mut out: StageOutcome,
    stage: usize,
    point: usize,
    control: usize,
) -> Result<StageOutcome, DpError> {
    let malformed = |reason: String| DpError::MalformedOutcome {
        stage,
        point,
        control,
        reason,
    };
    if out.next_x.len() != problem.dims() {
        return Err(malformed(format!(
            "next_x has {} entries, the grid has {} dimensions",
            out.next_x.len(),
            problem.dims()
        )));
    }
    if out.cost_terms.len() != problem.n_terms() {
        return Err(malformed(format!(
            "cost_terms has {} entries, the problem declares {}",
            out.cost_terms.len(),
            problem.n_terms()
        )));
    }
    if out.feasible {
        if out.next_x.iter().any(|v| !v.is_finite()) {
            return Err(malformed("feasible outcome with non-finite next_x".into()));
        }
        if out.cost_terms.iter().any(|v| !v.is_finite()) {
            return Err(malformed("feasible outcome with non-finite cost term".into()));
        }
    } else {
        out.next_x.iter_mut().for_each(|v| *v = 0.0);
        out.cost_terms.iter_mut().for_each(|v| *v = 0.0);
    }
    Ok(out)
}
