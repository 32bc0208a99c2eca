//! State grids: one strictly increasing breakpoint vector per dimension, combined into a
//! rectilinear product grid with multilinear interpolation.

use serde::{Deserialize, Serialize};

use crate::error::DpError;

/// Breakpoints of one state dimension (uniform or user-given, strictly increasing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Grid {
    points: Vec<f64>,
}

impl Grid {
    /// `n` equally spaced points from `lo` to `hi` inclusive (`n = 1` gives the single point `lo`).
    pub fn uniform(lo: f64, hi: f64, n: usize) -> Result<Grid, DpError> {
        if n == 0 {
            return Err(DpError::InvalidGrid {
                reason: "a grid needs at least one point".into(),
            });
        }
        if n == 1 {
            return Grid::from_points(vec![lo]);
        }
        // Computing each point from the index (not by accumulation) keeps the end points exact.
        let step = (hi - lo) / (n - 1) as f64;
        let mut points: Vec<f64> = (0..n).map(|i| lo + step * i as f64).collect();
        points[n - 1] = hi;
        Grid::from_points(points)
    }

    /// Grid with the given breakpoints, which must be finite and strictly increasing.
    pub fn from_points(points: Vec<f64>) -> Result<Grid, DpError> {
        if points.is_empty() {
            return Err(DpError::InvalidGrid {
                reason: "a grid needs at least one point".into(),
            });
        }
        if let Some(i) = points.iter().position(|p| !p.is_finite()) {
            return Err(DpError::InvalidGrid {
                reason: format!("point {i} is not finite"),
            });
        }
        if let Some(i) = points.windows(2).position(|w| w[1] <= w[0]) {
            return Err(DpError::InvalidGrid {
                reason: format!(
                    "points must be strictly increasing (point {} = {} follows {})",
                    i + 1,
                    points[i + 1],
                    points[i]
                ),
            });
        }
        Ok(Grid { points })
    }

    /// The breakpoints.
    pub fn points(&self) -> &[f64] {
        &self.points
    }

    /// Number of breakpoints.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Always false: a grid has at least one point.
    pub fn is_empty(&self) -> bool {
        false
    }

    fn lo(&self) -> f64 {
        self.points[0]
    }

    fn hi(&self) -> f64 {
        self.points[self.points.len() - 1]
    }

    /// Absolute tolerance for deciding that a value lies on the boundary rather than outside.
    fn tolerance(&self) -> f64 {
        1e-9 * (self.hi() - self.lo()).abs().max(self.lo().abs()).max(1.0)
    }

    /// Cell `j` and fraction `t` with `x = (1 - t) p[j] + t p[j+1]`, or `None` if `x` is outside
    /// the grid by more than the tolerance and `clamp` is false.
    ///
    /// A value exactly on a breakpoint yields `t = 0` (or `t = 1` on the last point), so
    /// interpolation returns the stored value bit-exactly.
    fn locate(&self, x: f64, clamp: bool) -> Option<(usize, f64)> {
        let n = self.points.len();
        let tol = self.tolerance();
        if !x.is_finite() {
            return None;
        }
        if !clamp && (x < self.lo() - tol || x > self.hi() + tol) {
            return None;
        }
        if n == 1 {
            return Some((0, 0.0));
        }
        if x <= self.lo() {
            return Some((0, 0.0));
        }
        if x >= self.hi() {
            return Some((n - 2, 1.0));
        }
        // First index with p > x, minus one, is the cell whose left point is <= x.
        let j = self.points.partition_point(|p| *p <= x) - 1;
        let j = j.min(n - 2);
        let t = (x - self.points[j]) / (self.points[j + 1] - self.points[j]);
        Some((j, t))
    }

    /// Index of the nearest breakpoint (ties go to the lower index); values outside map to the
    /// nearest end point.
    fn nearest(&self, x: f64) -> usize {
        match self.locate(x, true) {
            None => 0,
            Some((j, t)) => {
                if self.points.len() == 1 || t <= 0.5 {
                    j
                } else {
                    j + 1
                }
            }
        }
    }
}

/// Product of one [`Grid`] per state dimension. Points are numbered in row-major order: the last
/// dimension varies fastest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<Grid>", into = "Vec<Grid>")]
pub struct StateGrid {
    grids: Vec<Grid>,
    strides: Vec<usize>,
    n_points: usize,
}

impl StateGrid {
    /// Combines the per-dimension grids. At least one dimension is required.
    pub fn new(grids: Vec<Grid>) -> Result<StateGrid, DpError> {
        if grids.is_empty() {
            return Err(DpError::InvalidProblem {
                reason: "at least one state dimension is required".into(),
            });
        }
        let mut strides = vec![0; grids.len()];
        let mut n: usize = 1;
        for d in (0..grids.len()).rev() {
            strides[d] = n;
            n = n.checked_mul(grids[d].len()).ok_or_else(|| DpError::InvalidProblem {
                reason: "the number of grid points overflows".into(),
            })?;
        }
        Ok(StateGrid {
            grids,
            strides,
            n_points: n,
        })
    }

    /// Number of state dimensions.
    pub fn dims(&self) -> usize {
        self.grids.len()
    }

    /// Total number of grid points.
    pub fn n_points(&self) -> usize {
        self.n_points
    }

    /// The per-dimension grids.
    pub fn grids(&self) -> &[Grid] {
        &self.grids
    }

    /// Coordinates of grid point `index` written into `out` (length `dims()`).
    pub fn point_into(&self, index: usize, out: &mut [f64]) {
        for (d, g) in self.grids.iter().enumerate() {
            let i = (index / self.strides[d]) % g.len();
            out[d] = g.points[i];
        }
    }

    /// Coordinates of grid point `index`.
    pub fn point(&self, index: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.dims()];
        self.point_into(index, &mut out);
        out
    }

    /// Linear index of the grid point nearest to `x` (per dimension; outside values clamp).
    pub fn nearest(&self, x: &[f64]) -> usize {
        self.grids
            .iter()
            .zip(x)
            .zip(&self.strides)
            .map(|((g, &xd), &s)| g.nearest(xd) * s)
            .sum()
    }

    /// Whether `x` lies inside the grid box (within a relative tolerance of 1e-9).
    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dims() && self.grids.iter().zip(x).all(|(g, &xd)| g.locate(xd, false).is_some())
    }

    /// Multilinear interpolation of `values` (one per grid point) at `x`.
    ///
    /// Returns `None` when `x` is outside the grid and `clamp` is false; with `clamp` the value
    /// at the nearest boundary is used. Corners with zero weight are skipped, so a value that
    /// lies exactly on a grid point reproduces the stored value bit-exactly. The corner sum is
    /// taken in a fixed order, so the result does not depend on threading.
    pub fn interpolate(&self, values: &[f64], x: &[f64], clamp: bool) -> Option<f64> {
        debug_assert_eq!(values.len(), self.n_points);
        let mut sum = 0.0;
        self.corners(x, clamp, |index, weight| sum += weight * values[index])?;
        Some(sum)
    }

    /// The stencil of `x`: the grid points that [`StateGrid::interpolate`] reads at `x` (the
    /// corners of its cell with a nonzero weight), in the order it reads them; `None` when `x`
    /// is outside the grid and `clamp` is false. A value on a grid point has a stencil of one.
    pub fn stencil(&self, x: &[f64], clamp: bool) -> Option<Vec<usize>> {
        let mut points = Vec::new();
        self.corners(x, clamp, |index, _| points.push(index))?;
        Some(points)
    }

    /// Calls `visit(index, weight)` for every corner of the cell of `x` with a nonzero weight,
    /// in a fixed order; `None` (and no call) when `x` is outside and `clamp` is false. Both
    /// the interpolation and the stencil go through here, so they can never disagree.
    pub(crate) fn corners(&self, x: &[f64], clamp: bool, mut visit: impl FnMut(usize, f64)) -> Option<()> {
        let dims = self.dims();
        if x.len() != dims {
            return None;
        }
        // Small fixed-size buffers would be faster, but the dimension count is a runtime value.
        let mut cell = Vec::with_capacity(dims);
        for (g, &xd) in self.grids.iter().zip(x) {
            cell.push(g.locate(xd, clamp)?);
        }
        for corner in 0..(1usize << dims) {
            let mut weight = 1.0;
            let mut index = 0;
            for (d, &(j, t)) in cell.iter().enumerate() {
                let upper = (corner >> d) & 1 == 1;
                let w = if upper { t } else { 1.0 - t };
                if w == 0.0 {
                    weight = 0.0;
                    break;
                }
                weight *= w;
                index += if upper { j + 1 } else { j } * self.strides[d];
            }
            if weight != 0.0 {
                visit(index, weight);
            }
        }
        Some(())
    }
}

// Deserialisation goes through the validating constructors, so a hand-edited file can never
// produce an inconsistent grid.
impl TryFrom<Vec<f64>> for Grid {
    type Error = DpError;
    fn try_from(points: Vec<f64>) -> Result<Grid, DpError> {
        Grid::from_points(points)
    }
}

impl From<Grid> for Vec<f64> {
    fn from(g: Grid) -> Vec<f64> {
        g.points
    }
}

impl TryFrom<Vec<Grid>> for StateGrid {
    type Error = DpError;
    fn try_from(grids: Vec<Grid>) -> Result<StateGrid, DpError> {
        StateGrid::new(grids)
    }
}

impl From<StateGrid> for Vec<Grid> {
    fn from(g: StateGrid) -> Vec<Grid> {
        g.grids
    }
}
