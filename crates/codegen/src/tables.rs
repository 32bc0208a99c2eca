//! Table interpolation with derivatives. Data is read from `p`, so a table
//! can be replaced at runtime.

use crate::tape::TableMeta;
use kirchhoff_dae::{Extrapolation, Interpolation};

/// Position of `a` among the breakpoints `xs`: `(i0, i1, w, dw)` such that
/// the interpolated value is `(1 - w) * v[i0] + w * v[i1]` and `dw = dw/da`.
fn locate(xs: &[f64], a: f64, interp: Interpolation, extrap: Extrapolation) -> (usize, usize, f64, f64) {
    let n = xs.len();
    if n <= 1 {
        return (0, 0, 0.0, 0.0);
    }
    if interp == Interpolation::Constant {
        // The last breakpoint at or before `a`; before the first, the first.
        let i = xs.partition_point(|&x| x <= a);
        return (i.saturating_sub(1), i.saturating_sub(1), 0.0, 0.0);
    }
    if a < xs[0] && extrap == Extrapolation::Hold {
        return (0, 0, 0.0, 0.0);
    }
    if a > xs[n - 1] && extrap == Extrapolation::Hold {
        return (n - 1, n - 1, 0.0, 0.0);
    }
    // Segment i with xs[i] <= a < xs[i+1], clamped to the end segments.
    let i = xs.partition_point(|&x| x <= a).clamp(1, n - 1) - 1;
    let h = xs[i + 1] - xs[i];
    ((i), i + 1, (a - xs[i]) / h, 1.0 / h)
}

/// Value and partial derivatives `(f, df/da, df/db)`; `b` is ignored for 1-D tables.
pub fn eval(m: &TableMeta, p: &[f64], a: f64, b: f64) -> (f64, f64, f64) {
    let xs = &p[m.x_off as usize..(m.x_off + m.nx) as usize];
    let vs = &p[m.v_off as usize..];
    let (i0, i1, w, dw) = locate(xs, a, m.interpolation, m.extrapolation);
    if !m.two_d {
        let (v0, v1) = (vs[i0], vs[i1]);
        return (v0 + w * (v1 - v0), dw * (v1 - v0), 0.0);
    }
    let ys = &p[m.y_off as usize..(m.y_off + m.ny) as usize];
    let (j0, j1, u, du) = locate(ys, b, m.interpolation, m.extrapolation);
    let ny = m.ny as usize;
    let v = |i: usize, j: usize| vs[i * ny + j];
    let (v00, v10, v01, v11) = (v(i0, j0), v(i1, j0), v(i0, j1), v(i1, j1));
    let f0 = v00 + w * (v10 - v00);
    let f1 = v01 + w * (v11 - v01);
    let f = f0 + u * (f1 - f0);
    let dfa = dw * ((1.0 - u) * (v10 - v00) + u * (v11 - v01));
    let dfb = du * (f1 - f0);
    (f, dfa, dfb)
}
