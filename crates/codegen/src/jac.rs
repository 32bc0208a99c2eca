//! The compiled Jacobian: forward-mode differentiation of the main tape with
//! sparsity patterns precomputed per slot.
//!
//! Each slot that depends on `y` owns a range of derivative entries, one per
//! column of its (sorted) structural pattern. For every such op, `gather`
//! tells where each entry of each operand's pattern lands in the op's own
//! pattern, so evaluation is a fixed sequence of scaled additions: exact,
//! allocation-free, and proportional to the sum of pattern sizes.

use crate::system::{CscPattern, EvalError};
use crate::tape::{self, Ctx, Op, Tape};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct JacProgram {
    /// Derivative entries of slot `s` are `dptr[s]..dptr[s + 1]`.
    pub dptr: Vec<u32>,
    /// Slots with a non-empty pattern, in tape order.
    pub jslots: Vec<u32>,
    pub gptr: Vec<u32>,
    pub gather: Vec<u32>,
    /// Per row of `f`, the start of its entries in `row_pos`.
    pub row_ptr: Vec<u32>,
    /// Position in the CSC value array of each pattern entry of a row's slot.
    pub row_pos: Vec<u32>,
}

/// Operands whose derivatives propagate, in order (with repetitions).
pub(crate) fn diff_operands(op: Op, tape: &Tape, out: &mut Vec<u32>) {
    use kirchhoff_dae::Builtin as B;
    out.clear();
    match op {
        Op::Neg(a) => out.push(a),
        Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) | Op::Pow(a, b) => out.extend([a, b]),
        Op::Select(_, a, b) => out.extend([a, b]),
        Op::F1(B::Sign | B::Floor | B::Ceil, _) => {}
        Op::F1(_, a) => out.push(a),
        Op::F2(_, a, b) => out.extend([a, b]),
        Op::Table(_, x, y) => {
            out.push(x);
            if y != u32::MAX {
                out.push(y);
            }
        }
        Op::Ext(_, start, n) => out.extend_from_slice(&tape.ext_args[start as usize..(start + n) as usize]),
        _ => {}
    }
}

fn union_into(a: &[u32], b: &[u32], out: &mut Vec<u32>) {
    out.clear();
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if a[i] < b[j] {
            out.push(a[i]);
            i += 1;
        } else if b[j] < a[i] {
            out.push(b[j]);
            j += 1;
        } else {
            out.push(a[i]);
            i += 1;
            j += 1;
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
}

/// Builds the program for the first `n_main` ops; `rows[r]` is the slot of
/// `f_r`. The CSC pattern also holds every diagonal entry, so that solvers
/// can form `M - h J` in place.
pub(crate) fn build(tape: &Tape, n_main: usize, rows: &[u32], n: usize) -> (JacProgram, CscPattern) {
    let mut dptr = Vec::with_capacity(n_main + 1);
    dptr.push(0u32);
    let mut dcols: Vec<u32> = Vec::new();
    let mut jslots = Vec::new();
    let mut gptr = Vec::new();
    let mut gather = Vec::new();
    let mut ops = Vec::new();
    let mut acc: Vec<u32> = Vec::new();
    let mut tmp: Vec<u32> = Vec::new();
    for i in 0..n_main {
        let op = tape.ops[i];
        acc.clear();
        if let Op::Y(k) = op {
            acc.push(k);
        } else {
            diff_operands(op, tape, &mut ops);
            for &o in &ops {
                let pat = &dcols[dptr[o as usize] as usize..dptr[o as usize + 1] as usize];
                if !pat.is_empty() {
                    union_into(&acc, pat, &mut tmp);
                    std::mem::swap(&mut acc, &mut tmp);
                }
            }
        }
        if !acc.is_empty() {
            jslots.push(i as u32);
            gptr.push(gather.len() as u32);
            if !matches!(op, Op::Y(_)) {
                for &o in &ops {
                    let pat = &dcols[dptr[o as usize] as usize..dptr[o as usize + 1] as usize];
                    for c in pat {
                        let pos = acc.binary_search(c).expect("operand pattern is a subset");
                        gather.push(pos as u32);
                    }
                }
            }
        }
        dcols.extend_from_slice(&acc);
        dptr.push(dcols.len() as u32);
    }
    gptr.push(gather.len() as u32);
    // CSC pattern: every row's slot pattern plus the diagonal.
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for (r, &s) in rows.iter().enumerate() {
        for &c in &dcols[dptr[s as usize] as usize..dptr[s as usize + 1] as usize] {
            pairs.push((c, r as u32));
        }
        if r < n {
            pairs.push((r as u32, r as u32));
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let mut col_ptr = vec![0usize; n + 1];
    for &(c, _) in &pairs {
        col_ptr[c as usize + 1] += 1;
    }
    for j in 0..n {
        col_ptr[j + 1] += col_ptr[j];
    }
    let row_idx: Vec<usize> = pairs.iter().map(|&(_, r)| r as usize).collect();
    let mut row_ptr = vec![0u32];
    let mut row_pos = Vec::new();
    for (r, &s) in rows.iter().enumerate() {
        for &c in &dcols[dptr[s as usize] as usize..dptr[s as usize + 1] as usize] {
            let (a, b) = (col_ptr[c as usize], col_ptr[c as usize + 1]);
            let k = row_idx[a..b].binary_search(&r).expect("entry in pattern");
            row_pos.push((a + k) as u32);
        }
        row_ptr.push(row_pos.len() as u32);
    }
    (
        JacProgram {
            dptr,
            jslots,
            gptr,
            gather,
            row_ptr,
            row_pos,
        },
        CscPattern { n, col_ptr, row_idx },
    )
}

#[inline]
fn acc(dc: &mut [f64], head: &[f64], dptr: &[u32], gather: &[u32], o: u32, w: f64, g: &mut usize) {
    let (o0, o1) = (dptr[o as usize] as usize, dptr[o as usize + 1] as usize);
    let len = o1 - o0;
    if w != 0.0 {
        let gs = &gather[*g..*g + len];
        for (m, &t) in gs.iter().enumerate() {
            dc[t as usize] += w * head[o0 + m];
        }
    }
    *g += len;
}

/// Fills `values` (CSC order) from the values `v` of the main tape.
#[allow(clippy::too_many_arguments)]
pub(crate) fn eval(
    jp: &JacProgram,
    tape: &Tape,
    rows: &[u32],
    cx: &Ctx,
    v: &[f64],
    dv: &mut [f64],
    args: &mut [f64],
    grad: &mut [f64],
    values: &mut [f64],
) -> Result<(), EvalError> {
    let dptr = &jp.dptr;
    for (j, &s) in jp.jslots.iter().enumerate() {
        let (c0, c1) = (dptr[s as usize] as usize, dptr[s as usize + 1] as usize);
        let (head, tail) = dv.split_at_mut(c0);
        let dc = &mut tail[..c1 - c0];
        // Most patterns are tiny: zero them inline rather than through a
        // `memset` call per op.
        match dc.len() {
            1 => dc[0] = 0.0,
            2 => {
                dc[0] = 0.0;
                dc[1] = 0.0;
            }
            3 => {
                dc[0] = 0.0;
                dc[1] = 0.0;
                dc[2] = 0.0;
            }
            _ => dc.fill(0.0),
        }
        let mut g = jp.gptr[j] as usize;
        let gather = &jp.gather;
        let val = |k: u32| v[k as usize];
        match tape.ops[s as usize] {
            Op::Y(_) => dc[0] = 1.0,
            Op::Neg(a) => acc(dc, head, dptr, gather, a, -1.0, &mut g),
            Op::Add(a, b) => {
                acc(dc, head, dptr, gather, a, 1.0, &mut g);
                acc(dc, head, dptr, gather, b, 1.0, &mut g);
            }
            Op::Sub(a, b) => {
                acc(dc, head, dptr, gather, a, 1.0, &mut g);
                acc(dc, head, dptr, gather, b, -1.0, &mut g);
            }
            Op::Mul(a, b) => {
                acc(dc, head, dptr, gather, a, val(b), &mut g);
                acc(dc, head, dptr, gather, b, val(a), &mut g);
            }
            Op::Div(a, b) => {
                let (x, y) = (val(a), val(b));
                acc(dc, head, dptr, gather, a, 1.0 / y, &mut g);
                acc(dc, head, dptr, gather, b, -x / (y * y), &mut g);
            }
            Op::Pow(a, b) => {
                let (da, db) = tape::dpow(val(a), val(b));
                acc(dc, head, dptr, gather, a, da, &mut g);
                acc(dc, head, dptr, gather, b, db, &mut g);
            }
            Op::Select(c, a, b) => {
                let t = val(c) != 0.0;
                acc(dc, head, dptr, gather, a, if t { 1.0 } else { 0.0 }, &mut g);
                acc(dc, head, dptr, gather, b, if t { 0.0 } else { 1.0 }, &mut g);
            }
            Op::F1(f, a) => acc(dc, head, dptr, gather, a, tape::df1(f, val(a)), &mut g),
            Op::F2(f, a, b) => {
                let (da, db) = tape::df2(f, val(a), val(b));
                acc(dc, head, dptr, gather, a, da, &mut g);
                acc(dc, head, dptr, gather, b, db, &mut g);
            }
            Op::Table(t, x, y) => {
                let m = &cx.tables[t as usize];
                let yv = if m.two_d { val(y) } else { 0.0 };
                let (_, da, db) = crate::tables::eval(m, cx.p, val(x), yv, cx.table_hints(t));
                acc(dc, head, dptr, gather, x, da, &mut g);
                if m.two_d {
                    acc(dc, head, dptr, gather, y, db, &mut g);
                }
            }
            Op::Ext(e, start, n) => {
                let f = match cx.ext.get(e as usize).and_then(|f| f.as_ref()) {
                    Some(f) => f,
                    None => return Err(tape::unbound(cx, e)),
                };
                let n = n as usize;
                let arg_slots = &tape.ext_args[start as usize..start as usize + n];
                for k in 0..n {
                    args[k] = v[arg_slots[k] as usize];
                }
                f.eval_grad(&args[..n], &mut grad[..n]);
                for k in 0..n {
                    acc(dc, head, dptr, gather, arg_slots[k], grad[k], &mut g);
                }
            }
            _ => {}
        }
    }
    values.fill(0.0);
    for (r, &s) in rows.iter().enumerate() {
        let c0 = dptr[s as usize] as usize;
        let (p0, p1) = (jp.row_ptr[r] as usize, jp.row_ptr[r + 1] as usize);
        for (m, &pos) in jp.row_pos[p0..p1].iter().enumerate() {
            values[pos as usize] = dv[c0 + m];
        }
    }
    Ok(())
}
