//! Piecewise-cubic Hermite interpolation on uniform grids, in one and two
//! dimensions. Node values and node derivatives come from the equation of
//! state, so every cell is a local cubic and the interpolant is C¹ across
//! cells; its own derivatives are evaluated analytically. Outside the grid
//! the interpolant continues linearly with its boundary slope (C¹ too).

/// Cubic Hermite basis at local coordinate `s` ∈ [0, 1]: values and
/// derivatives of (h00, h10, h01, h11).
#[inline(always)]
fn basis(s: f64) -> ([f64; 4], [f64; 4]) {
    let s2 = s * s;
    let s3 = s2 * s;
    (
        [
            2.0 * s3 - 3.0 * s2 + 1.0,
            s3 - 2.0 * s2 + s,
            -2.0 * s3 + 3.0 * s2,
            s3 - s2,
        ],
        [
            6.0 * s2 - 6.0 * s,
            3.0 * s2 - 4.0 * s + 1.0,
            -6.0 * s2 + 6.0 * s,
            3.0 * s2 - 2.0 * s,
        ],
    )
}

/// Uniform grid x_i = x0 + i·dx, i = 0..n.
#[derive(Clone, Debug)]
pub struct Grid {
    pub x0: f64,
    pub dx: f64,
    pub n: usize,
}

impl Grid {
    pub fn new(x0: f64, x1: f64, n: usize) -> Grid {
        Grid {
            x0,
            dx: (x1 - x0) / (n - 1) as f64,
            n,
        }
    }

    pub fn x(&self, i: usize) -> f64 {
        self.x0 + i as f64 * self.dx
    }

    pub fn x_max(&self) -> f64 {
        self.x(self.n - 1)
    }

    /// Clamps `x` into the grid; returns (cell index, local coordinate,
    /// clamped x). NaN stays NaN through the local coordinate.
    #[inline(always)]
    fn locate(&self, x: f64) -> (usize, f64, f64) {
        let xc = x.clamp(self.x0, self.x_max());
        let t = (xc - self.x0) / self.dx;
        let i = (t as usize).min(self.n - 2);
        (i, t - i as f64, if x.is_nan() { x } else { xc })
    }
}

/// One-dimensional cubic Hermite interpolant.
#[derive(Clone, Debug)]
pub struct Hermite1 {
    pub grid: Grid,
    /// (value, derivative) at each node.
    pub nodes: Vec<[f64; 2]>,
}

impl Hermite1 {
    /// Value and derivative at `x`.
    #[inline]
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let (i, s, xc) = self.grid.locate(x);
        let (b, db) = basis(s);
        let h = self.grid.dx;
        let [f0, m0] = self.nodes[i];
        let [f1, m1] = self.nodes[i + 1];
        let f = b[0] * f0 + b[1] * h * m0 + b[2] * f1 + b[3] * h * m1;
        let d = (db[0] * f0 + db[2] * f1) / h + db[1] * m0 + db[3] * m1;
        // Linear continuation outside the grid.
        (f + d * (x - xc), d)
    }
}

/// Node data of a bicubic Hermite interpolant: f, f_x, f_y, f_xy.
pub type Node2 = [f64; 4];

/// Two-dimensional bicubic Hermite interpolant on a uniform grid.
#[derive(Clone, Debug)]
pub struct Hermite2 {
    pub gx: Grid,
    pub gy: Grid,
    /// Row-major, index i·ny + j.
    pub nodes: Vec<Node2>,
}

impl Hermite2 {
    /// Builds the table from a node function.
    pub fn build(gx: Grid, gy: Grid, mut node: impl FnMut(usize, usize) -> Node2) -> Hermite2 {
        let mut nodes = Vec::with_capacity(gx.n * gy.n);
        for i in 0..gx.n {
            for j in 0..gy.n {
                nodes.push(node(i, j));
            }
        }
        Hermite2 { gx, gy, nodes }
    }

    /// f, f_x, f_y, f_xy of the cell polynomial at (x, y) inside the grid.
    #[inline]
    fn cell(&self, i: usize, a: f64, j: usize, b: f64) -> [f64; 4] {
        let (bx, dbx) = basis(a);
        let (by, dby) = basis(b);
        let (hx, hy) = (self.gx.dx, self.gy.dx);
        let ny = self.gy.n;
        // Weights of f, h·f_x... for the corners (p, q) with p, q ∈ {0, 1}.
        let wx = [[bx[0], hx * bx[1]], [bx[2], hx * bx[3]]];
        let dwx = [[dbx[0] / hx, dbx[1]], [dbx[2] / hx, dbx[3]]];
        let wy = [[by[0], hy * by[1]], [by[2], hy * by[3]]];
        let dwy = [[dby[0] / hy, dby[1]], [dby[2] / hy, dby[3]]];
        let mut out = [0.0; 4];
        for p in 0..2 {
            for q in 0..2 {
                let n = &self.nodes[(i + p) * ny + j + q];
                // Value-type and slope-type weights in x and y.
                let (x0, x1, dx0, dx1) = (wx[p][0], wx[p][1], dwx[p][0], dwx[p][1]);
                let (y0, y1, dy0, dy1) = (wy[q][0], wy[q][1], dwy[q][0], dwy[q][1]);
                out[0] += x0 * y0 * n[0] + x1 * y0 * n[1] + x0 * y1 * n[2] + x1 * y1 * n[3];
                out[1] += dx0 * y0 * n[0] + dx1 * y0 * n[1] + dx0 * y1 * n[2] + dx1 * y1 * n[3];
                out[2] += x0 * dy0 * n[0] + x1 * dy0 * n[1] + x0 * dy1 * n[2] + x1 * dy1 * n[3];
                out[3] += dx0 * dy0 * n[0] + dx1 * dy0 * n[1] + dx0 * dy1 * n[2] + dx1 * dy1 * n[3];
            }
        }
        out
    }

    /// Value and the partials (f, f_x, f_y) at (x, y). Outside the grid the
    /// table continues to first order from the nearest boundary point.
    #[inline]
    pub fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (i, a, xc) = self.gx.locate(x);
        let (j, b, yc) = self.gy.locate(y);
        let [f, fx, fy, fxy] = self.cell(i, a, j, b);
        let (ex, ey) = (x - xc, y - yc);
        // f(xc, yc) + f_x·ex + f_y·ey; the partial along a coordinate that is
        // inside the grid picks up the cross term of the other's offset.
        let val = f + fx * ex + fy * ey;
        let dx = if ex != 0.0 { fx } else { fx + fxy * ey };
        let dy = if ey != 0.0 { fy } else { fy + fxy * ex };
        (val, dx, dy)
    }
}
