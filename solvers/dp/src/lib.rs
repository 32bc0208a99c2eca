//! Generic deterministic dynamic programming in the style of DPM (Sundström & Guzzella 2009).
//!
//! A [`Problem`] has a rectilinear state grid (any number of dimensions, uniform or given
//! breakpoints), a finite set of control vectors and N stages. The workflow has three passes:
//!
//! 1. [`compute_cost_matrix`] evaluates a user stage function once for every stage, grid point
//!    and control, in one rayon parallel pass, storing the next state, several *unweighted*
//!    cost terms and feasibility. It can checkpoint to a file and resume bit-identically.
//! 2. [`backward`] applies a [`Weighting`] (stage cost `Σ w_i s_i term_i`) and computes the
//!    optimal cost-to-go and policy, interpolating the cost-to-go multilinearly at off-grid next
//!    states and charging a large finite penalty (DPM's `myInf`) for infeasible transitions and
//!    next states outside the grid. One matrix serves any number of weightings.
//! 3. [`forward`] runs from the actual initial state, either re-evaluating every control at the
//!    actual state ([`ForwardMode::Reevaluate`]) or applying the stored control of the nearest
//!    grid point ([`ForwardMode::NearestPolicy`]).
//!
//! [`PrunedDp`] does the same from a known initial state while evaluating only the entries
//! that can matter for it (forward reachability with the interpolation stencils, extended on
//! demand by the forward pass), with results identical to the full grid.
//!
//! [`exhaustive`] enumerates all control sequences of small problems to validate the DP.
//! [`Workers`] gives a stage function per-thread mutable state (for example one ODE solver per
//! thread) while the function itself stays `Sync`.
//!
//! All results are deterministic: entries are written by index, reductions run in a fixed
//! order, and ties go to the lowest control index, so any thread count gives the same bits.
//!
//! # Example
//!
//! Move a point on the integer line to zero in three stages with controls −1, 0, +1, paying
//! `x²` per stage and `u²` per move, weighted 1 and 0.5:
//!
//! ```
//! use kirchhoff_dp::*;
//!
//! let problem = Problem::new(
//!     vec![Grid::uniform(-5.0, 5.0, 11)?],
//!     vec![vec![-1.0], vec![0.0], vec![1.0]],
//!     3, // stages
//!     2, // cost terms
//! )?;
//! let stage = |q: &StageQuery| -> Result<StageOutcome, String> {
//!     let (x, u) = (q.x[0], q.u[0]);
//!     Ok(StageOutcome::feasible(vec![x + u], vec![x * x, u * u]))
//! };
//! let matrix = compute_cost_matrix(&problem, &stage, &ComputeOptions::default())?;
//! let weighting = Weighting::unscaled(vec![1.0, 0.5])?;
//! let solution = backward(&matrix, &weighting, &BackwardOptions::default())?;
//! let path = forward(&problem, &solution, &[2.0], &stage, ForwardMode::Reevaluate)?;
//! assert_eq!(path.controls, vec![0, 0, 1]); // −1, −1, 0
//! assert_eq!(path.states, vec![vec![2.0], vec![1.0], vec![0.0], vec![0.0]]);
//! assert_eq!(path.total_cost, 4.0 + 0.5 + 1.0 + 0.5 + 0.0);
//! # Ok::<(), DpError>(())
//! ```

mod backward;
pub mod codes;
mod error;
mod forward;
mod grid;
mod matrix;
mod problem;
mod prune;
mod workers;

pub use backward::{backward, BackwardOptions, BackwardSolution, OutOfGrid, Weighting, DEFAULT_PENALTY};
pub use error::DpError;
pub use forward::{exhaustive, forward, ForwardMode, Trajectory};
pub use grid::{Grid, StateGrid};
pub use matrix::{compute_cost_matrix, ComputeOptions, CostMatrix, Entry, Progress, FORMAT_VERSION};
pub use problem::{Problem, StageFn, StageOutcome, StageQuery};
pub use prune::PrunedDp;
pub use workers::Workers;
