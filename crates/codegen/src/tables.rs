//! Table interpolation with derivatives. Data is read from `p`, so a table
//! can be replaced at runtime.

use crate::tape::TableMeta;
use kirchhoff_dae::{Extrapolation, Interpolation};
use std::cell::Cell;

/// The number of breakpoints at or before `a` (`xs.partition_point(|&x| x <= a)`,
/// exactly), starting from the count found last time. Integration moves in
/// small steps, so the count is usually the same or a neighbour of the last
/// one, and a 1 Hz drive cycle of 1800 points then costs two comparisons
/// instead of a binary search on every evaluation.
fn count_le(xs: &[f64], a: f64, hint: Option<&Cell<u32>>) -> usize {
    let Some(hint) = hint else {
        return xs.partition_point(|&x| x <= a);
    };
    let n = xs.len();
    // `c` is the count if the predicate holds at `c - 1` and fails at `c`
    // (the predicate is true on a prefix, as the breakpoints are sorted).
    let is_count = |c: usize| c <= n && (c == 0 || xs[c - 1] <= a) && (c == n || !(xs[c] <= a));
    let h = hint.get() as usize;
    let c = if is_count(h) {
        h
    } else if is_count(h + 1) {
        h + 1
    } else if h > 0 && is_count(h - 1) {
        h - 1
    } else {
        xs.partition_point(|&x| x <= a)
    };
    hint.set(c as u32);
    c
}

/// Position of `a` among the breakpoints `xs`: `(i0, i1, w)` such that the
/// interpolated value is `(1 - w) * v[i0] + w * v[i1]`.
#[inline]
fn position(
    xs: &[f64],
    a: f64,
    interp: Interpolation,
    extrap: Extrapolation,
    hint: Option<&Cell<u32>>,
) -> (usize, usize, f64) {
    let n = xs.len();
    if n <= 1 {
        return (0, 0, 0.0);
    }
    if interp == Interpolation::Constant {
        // The last breakpoint at or before `a`; before the first, the first.
        let i = count_le(xs, a, hint).saturating_sub(1);
        return (i, i, 0.0);
    }
    if extrap == Extrapolation::Hold {
        if a < xs[0] {
            return (0, 0, 0.0);
        }
        if a > xs[n - 1] {
            return (n - 1, n - 1, 0.0);
        }
    }
    // Segment i with xs[i] <= a < xs[i+1], clamped to the end segments.
    let i = count_le(xs, a, hint).clamp(1, n - 1) - 1;
    let h = xs[i + 1] - xs[i];
    (i, i + 1, (a - xs[i]) / h)
}

/// [`position`] and `dw = dw/da`: the reciprocal of the segment's width
/// where the value interpolates between two breakpoints, zero where it holds.
fn locate(
    xs: &[f64],
    a: f64,
    interp: Interpolation,
    extrap: Extrapolation,
    hint: Option<&Cell<u32>>,
) -> (usize, usize, f64, f64) {
    let (i0, i1, w) = position(xs, a, interp, extrap, hint);
    let dw = if i1 > i0 { 1.0 / (xs[i1] - xs[i0]) } else { 0.0 };
    (i0, i1, w, dw)
}

/// The value of [`eval`] alone, bit for bit, for the evaluations that need
/// no derivative (the right-hand side, roots and outputs).
#[inline]
pub fn value(m: &TableMeta, p: &[f64], a: f64, b: f64, hints: &[Cell<u32>]) -> f64 {
    let xs = &p[m.x_off as usize..(m.x_off + m.nx) as usize];
    let vs = &p[m.v_off as usize..];
    let (i0, i1, w) = position(xs, a, m.interpolation, m.extrapolation, hints.first());
    if !m.two_d {
        let (v0, v1) = (vs[i0], vs[i1]);
        return v0 + w * (v1 - v0);
    }
    let ys = &p[m.y_off as usize..(m.y_off + m.ny) as usize];
    let (j0, j1, u) = position(ys, b, m.interpolation, m.extrapolation, hints.get(1));
    let ny = m.ny as usize;
    let v = |i: usize, j: usize| vs[i * ny + j];
    let (v00, v10, v01, v11) = (v(i0, j0), v(i1, j0), v(i0, j1), v(i1, j1));
    let f0 = v00 + w * (v10 - v00);
    let f1 = v01 + w * (v11 - v01);
    f0 + u * (f1 - f0)
}

/// Whether [`eval`] of `m` reads only inside a parameter vector of length
/// `len` (so cannot panic). The native code's table shim asks it.
#[cfg_attr(not(feature = "jit"), allow(dead_code))]
pub fn fits(m: &TableMeta, len: usize) -> bool {
    let (nx, ny) = (m.nx as usize, m.ny as usize);
    let values = if m.two_d { nx * ny } else { nx };
    m.x_off as usize + nx <= len
        && (!m.two_d || m.y_off as usize + ny <= len)
        && m.v_off as usize + values.max(1) <= len
}

/// Value and partial derivatives `(f, df/da, df/db)`; `b` is ignored for
/// 1-D tables. `hints` are the interval counts remembered for this table's
/// two coordinates (an empty slice remembers nothing); they change the speed
/// of the lookup, never its result.
pub fn eval(m: &TableMeta, p: &[f64], a: f64, b: f64, hints: &[Cell<u32>]) -> (f64, f64, f64) {
    let xs = &p[m.x_off as usize..(m.x_off + m.nx) as usize];
    let vs = &p[m.v_off as usize..];
    let (i0, i1, w, dw) = locate(xs, a, m.interpolation, m.extrapolation, hints.first());
    if !m.two_d {
        let (v0, v1) = (vs[i0], vs[i1]);
        return (v0 + w * (v1 - v0), dw * (v1 - v0), 0.0);
    }
    let ys = &p[m.y_off as usize..(m.y_off + m.ny) as usize];
    let (j0, j1, u, du) = locate(ys, b, m.interpolation, m.extrapolation, hints.get(1));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_remembered_interval_finds_exactly_what_a_fresh_search_finds() {
        let xs: Vec<f64> = (0..50).map(|i| (i as f64).powf(1.3)).collect();
        let hint = Cell::new(0);
        // Small steps, large jumps both ways, breakpoints hit exactly, points
        // outside both ends, and NaN, in one sequence against one hint.
        let mut probes: Vec<f64> = (0..400).map(|k| k as f64 * 0.37 - 5.0).collect();
        probes.extend(xs.iter().rev().copied());
        probes.extend([1e9, -1e9, f64::NAN, 3.0, f64::INFINITY, 40.0, f64::NEG_INFINITY, 12.5]);
        for &a in &probes {
            let want = xs.partition_point(|&x| x <= a);
            assert_eq!(count_le(&xs, a, Some(&hint)), want, "a = {a}");
            assert_eq!(hint.get() as usize, want);
            for interp in [Interpolation::Linear, Interpolation::Constant] {
                for extrap in [Extrapolation::Hold, Extrapolation::Linear] {
                    let fresh = locate(&xs, a, interp, extrap, None);
                    let hinted = locate(&xs, a, interp, extrap, Some(&hint));
                    assert_eq!(
                        (fresh.0, fresh.1, fresh.2.to_bits(), fresh.3.to_bits()),
                        (hinted.0, hinted.1, hinted.2.to_bits(), hinted.3.to_bits()),
                        "a = {a}"
                    );
                }
            }
        }
        // The value alone is `eval`'s, bit for bit, 1-D and 2-D, with and without hints.
        let ys: Vec<f64> = vec![-1.0, 0.5, 2.0, 2.0, 7.0];
        let mut p: Vec<f64> = xs.clone();
        p.extend(&ys);
        let nv = xs.len() * ys.len();
        p.extend((0..nv).map(|k| ((k * 37) % 11) as f64 - 4.5));
        let v_off = (xs.len() + ys.len()) as u32;
        for two_d in [false, true] {
            for interpolation in [Interpolation::Linear, Interpolation::Constant] {
                for extrapolation in [Extrapolation::Hold, Extrapolation::Linear] {
                    let m = TableMeta {
                        name: "t".into(),
                        two_d,
                        x_off: 0,
                        nx: xs.len() as u32,
                        y_off: xs.len() as u32,
                        ny: if two_d { ys.len() as u32 } else { 0 },
                        v_off,
                        interpolation,
                        extrapolation,
                    };
                    let hints = [Cell::new(0), Cell::new(0)];
                    for (k, &a) in probes.iter().enumerate() {
                        let b = probes[(k * 7) % probes.len()] * 0.1;
                        for h in [&hints[..], &[]] {
                            let want = eval(&m, &p, a, b, h).0;
                            assert_eq!(value(&m, &p, a, b, h).to_bits(), want.to_bits(), "a = {a}, b = {b}");
                        }
                    }
                }
            }
        }
        // A hint beyond the table (left by a longer table) is only a bad guess.
        hint.set(1000);
        assert_eq!(count_le(&xs, 2.0, Some(&hint)), xs.partition_point(|&x| x <= 2.0));
    }
}
