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
    x0: f64,
    dx: f64,
    n: usize,
    inv_dx: f64,
}

impl Grid {
    /// `n` ≥ 2 points from `x0` to `x1`.
    pub fn new(x0: f64, x1: f64, n: usize) -> Grid {
        assert!(n >= 2 && x1 > x0, "a grid needs two increasing points");
        let dx = (x1 - x0) / (n - 1) as f64;
        Grid {
            x0,
            dx,
            n,
            inv_dx: 1.0 / dx,
        }
    }

    pub fn x0(&self) -> f64 {
        self.x0
    }

    pub fn dx(&self) -> f64 {
        self.dx
    }

    pub fn n(&self) -> usize {
        self.n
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
        let t = (xc - self.x0) * self.inv_dx;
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
    /// Node data, row-major, index i·ny + j.
    pub nodes: Vec<Node2>,
    /// Per cell, the monomial coefficients c[k·4 + l] of
    /// f = Σ c_kl a^k b^l in the local coordinates a, b ∈ [0, 1].
    coef: Vec<[f64; 16]>,
    /// Every coefficient finite and small enough that no partial of a cell
    /// polynomial on [0, 1]² can overflow: then, inside the grid, the value
    /// needs none of the partials ([`Hermite2::value`]).
    tame: bool,
}

/// `[1, t, t², t³]`.
#[inline(always)]
fn powers(t: f64) -> [f64; 4] {
    [1.0, t, t * t, t * t * t]
}

/// The cell polynomial summed over the powers of `a` with weights `w`: per
/// power `l` of `b`, `Σ_k c[k·4 + l] w[k]` (in ascending `k`, which every
/// caller relies on for identical rounding).
#[inline(always)]
fn in_a(c: &[f64; 16], w: &[f64; 4]) -> [f64; 4] {
    let mut r = [0.0; 4];
    for k in 0..4 {
        for l in 0..4 {
            r[l] += c[k * 4 + l] * w[k];
        }
    }
    r
}

/// `Σ_l r[l] w[l]`, in ascending `l`.
#[inline(always)]
fn dot4(r: &[f64; 4], w: &[f64; 4]) -> f64 {
    let mut s = 0.0;
    for l in 0..4 {
        s += r[l] * w[l];
    }
    s
}

// Monomial coefficients of h00, h10, h01, h11.
const HB: [[f64; 4]; 4] = [
    [1.0, 0.0, -3.0, 2.0],
    [0.0, 1.0, -2.0, 1.0],
    [0.0, 0.0, 3.0, -2.0],
    [0.0, 0.0, -1.0, 1.0],
];

impl Hermite2 {
    /// Builds the table from node data (f, f_x, f_y, f_xy), row-major.
    pub fn new(gx: Grid, gy: Grid, nodes: Vec<Node2>) -> Hermite2 {
        assert_eq!(nodes.len(), gx.n * gy.n);
        let ny = gy.n;
        let mut coef = Vec::with_capacity((gx.n - 1) * (ny - 1));
        for i in 0..gx.n - 1 {
            for j in 0..ny - 1 {
                let mut c = [0.0; 16];
                for p in 0..2 {
                    for q in 0..2 {
                        let n = nodes[(i + p) * ny + j + q];
                        // Basis index: value h00/h01 (2p), slope h10/h11 (2p + 1).
                        let terms = [
                            (2 * p, 1.0, 2 * q, 1.0, n[0]),
                            (2 * p + 1, gx.dx, 2 * q, 1.0, n[1]),
                            (2 * p, 1.0, 2 * q + 1, gy.dx, n[2]),
                            (2 * p + 1, gx.dx, 2 * q + 1, gy.dx, n[3]),
                        ];
                        for (bx, sx, by, sy, v) in terms {
                            // HB is ordered h00, h10, h01, h11 = basis 0, 1, 2, 3.
                            for k in 0..4 {
                                for l in 0..4 {
                                    c[k * 4 + l] += HB[bx][k] * sx * HB[by][l] * sy * v;
                                }
                            }
                        }
                    }
                }
                coef.push(c);
            }
        }
        let biggest = coef.iter().flatten().fold(0.0f64, |m, c| m.max(c.abs()));
        let scale = 48.0 * (1.0 / gx.dx).max(1.0) * (1.0 / gy.dx).max(1.0);
        let tame = coef.iter().flatten().all(|c| c.is_finite()) && biggest * scale < 1e300;
        Hermite2 {
            gx,
            gy,
            nodes,
            coef,
            tame,
        }
    }

    /// Builds the table from a node function.
    pub fn build(gx: Grid, gy: Grid, mut node: impl FnMut(usize, usize) -> Node2) -> Hermite2 {
        let mut nodes = Vec::with_capacity(gx.n * gy.n);
        for i in 0..gx.n {
            for j in 0..gy.n {
                nodes.push(node(i, j));
            }
        }
        Hermite2::new(gx, gy, nodes)
    }

    /// f, f_x, f_y, f_xy of the cell polynomial at local (a, b).
    #[inline]
    fn cell(&self, i: usize, a: f64, j: usize, b: f64) -> [f64; 4] {
        let c = &self.coef[i * (self.gy.n - 1) + j];
        let (ix, iy) = (1.0 / self.gx.dx, 1.0 / self.gy.dx);
        let da = [0.0, ix, 2.0 * a * ix, 3.0 * a * a * ix];
        let db = [0.0, iy, 2.0 * b * iy, 3.0 * b * b * iy];
        let (pa, pb) = (powers(a), powers(b));
        let (r, dr) = (in_a(c, &pa), in_a(c, &da));
        [dot4(&r, &pb), dot4(&dr, &pb), dot4(&r, &db), dot4(&dr, &db)]
    }

    /// `eval(x, y).0`, bit for bit, computing the partials only where the
    /// value needs them (outside the grid, or for a zero value, whose sign
    /// the partials' zero terms decide).
    #[inline]
    pub fn value(&self, x: f64, y: f64) -> f64 {
        let (i, a, xc) = self.gx.locate(x);
        let (j, b, yc) = self.gy.locate(y);
        if self.tame && x - xc == 0.0 && y - yc == 0.0 {
            // `cell`'s first entry alone.
            let c = &self.coef[i * (self.gy.n - 1) + j];
            let f = dot4(&in_a(c, &powers(a)), &powers(b));
            // With finite partials, `f + f_x·0 + f_y·0` is `f` unless `f` is a zero.
            if f != 0.0 {
                return f;
            }
        }
        self.eval(x, y).0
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

#[cfg(test)]
mod tests {
    use super::*;

    // A bicubic polynomial is reproduced exactly from exact node data.
    fn poly(x: f64, y: f64) -> Node2 {
        let f = 1.0 + 2.0 * x - x * y + 0.5 * x * x * x * y * y - 0.3 * y * y * y;
        let fx = 2.0 - y + 1.5 * x * x * y * y;
        let fy = -x + x * x * x * y - 0.9 * y * y;
        let fxy = -1.0 + 3.0 * x * x * y;
        [f, fx, fy, fxy]
    }

    #[test]
    fn bicubic_reproduces_bicubic_polynomials() {
        let (gx, gy) = (Grid::new(-1.0, 2.0, 7), Grid::new(0.5, 3.0, 5));
        let t = Hermite2::build(gx.clone(), gy.clone(), |i, j| poly(gx.x(i), gy.x(j)));
        for k in 0..50 {
            let x = -1.0 + 3.0 * (k as f64 * 0.61803).fract();
            let y = 0.5 + 2.5 * (k as f64 * 0.41421).fract();
            let (f, fx, fy) = t.eval(x, y);
            let e = poly(x, y);
            assert!((f - e[0]).abs() < 1e-12 && (fx - e[1]).abs() < 1e-11 && (fy - e[2]).abs() < 1e-11);
        }
        // Outside: first-order continuation from the boundary point.
        let (f, fx, fy) = t.eval(2.5, 1.0);
        let e = poly(2.0, 1.0);
        assert!((f - (e[0] + 0.5 * e[1])).abs() < 1e-12 && (fx - e[1]).abs() < 1e-11);
        assert!((fy - (e[2] + 0.5 * e[3])).abs() < 1e-11);
    }

    #[test]
    fn the_value_alone_is_evals_bit_for_bit() {
        let (gx, gy) = (Grid::new(-1.0, 2.0, 7), Grid::new(0.5, 3.0, 5));
        let t = Hermite2::build(gx.clone(), gy.clone(), |i, j| poly(gx.x(i), gy.x(j)));
        // Zero node values make zero cell values somewhere inside.
        let z = Hermite2::build(gx.clone(), gy.clone(), |i, j| {
            if (i + j) % 2 == 0 {
                [0.0; 4]
            } else {
                poly(gx.x(i), gy.x(j))
            }
        });
        let mut probes: Vec<(f64, f64)> = (0..400)
            .map(|k| {
                (
                    -1.5 + 4.0 * (k as f64 * 0.61803).fract(),
                    0.0 + 3.5 * (k as f64 * 0.41421).fract(),
                )
            })
            .collect();
        // Nodes and cell edges, both ends, outside, NaN and infinities.
        for i in 0..7 {
            for j in 0..5 {
                probes.push((gx.x(i), gy.x(j)));
            }
        }
        probes.extend([
            (f64::NAN, 1.0),
            (1.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (0.3, f64::NEG_INFINITY),
            (2.0, 3.0),
        ]);
        for tab in [&t, &z] {
            assert!(tab.tame);
            for &(x, y) in &probes {
                assert_eq!(tab.value(x, y).to_bits(), tab.eval(x, y).0.to_bits(), "({x}, {y})");
            }
        }
    }

    #[test]
    fn hermite1_reproduces_cubics() {
        let g = Grid::new(0.0, 4.0, 5);
        let f = |x: f64| [x * x * x - 2.0 * x + 1.0, 3.0 * x * x - 2.0];
        let h = Hermite1 {
            grid: g.clone(),
            nodes: (0..5).map(|i| f(g.x(i))).collect(),
        };
        for x in [0.1, 1.5, 2.999, 3.7] {
            let (v, d) = h.eval(x);
            assert!((v - f(x)[0]).abs() < 1e-12 && (d - f(x)[1]).abs() < 1e-12);
        }
        let (v, d) = h.eval(5.0);
        assert!((d - f(4.0)[1]).abs() < 1e-12 && (v - (f(4.0)[0] + d)).abs() < 1e-12);
    }
}
