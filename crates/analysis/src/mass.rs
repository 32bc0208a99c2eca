//! Singular constant mass matrices: `M·der(y) = f` with a constant `M` that
//! is structurally regular but numerically singular.
//!
//! Capacitors between two non-ground nodes, written per node, give node
//! equations `C·(der(v1) - der(v2)) = …` and `C·(der(v2) - der(v1)) = …`:
//! every derivative has an equation, so matching succeeds, yet the sum of the
//! two rows has no derivative at all. Integrated as they are, the torn block
//! of the derivatives is singular at every point. Here the rows in which the
//! derivatives enter linearly with coefficients of constants and parameters
//! are grouped by the derivatives they share; in a group whose numeric rank
//! is below its structural rank, Gaussian elimination finds the combinations
//! of rows that cancel every derivative, and each such combination replaces
//! one of its rows. The replaced row is then a constraint like any other, and
//! index reduction makes one state of the group algebraic.
//!
//! The coefficients are evaluated at the parameters' default values and at a
//! second, perturbed set of values: a group is transformed only when both
//! agree that it is singular with the same rows, so a singularity that holds
//! only for particular parameter values (which a run may change without
//! recompiling) is left to the numerical check at compile time.

use crate::cexpr::{self, CExpr, Unknown};
use kirchhoff_dae::{BinOp, Builtin, FlatDae, VarId};
use std::collections::HashMap;

/// Groups larger than this are left alone: their symbolic weights would grow
/// too large to be worth it, and the numerical check still names them.
const MAX_GROUP: usize = 64;

/// One row to replace: `lhs = rhs` is free of the group's derivatives.
pub(crate) struct Combination {
    pub row: usize,
    pub lhs: CExpr,
    pub rhs: CExpr,
    /// The rows combined (the replaced one first), for diagnostics and tests.
    pub rows: Vec<usize>,
}

/// Parameter values: the defaults, or a deterministic perturbation of every
/// parameter given as a number (those defined by expressions follow them).
pub(crate) fn param_values(dae: &FlatDae, perturbed: bool) -> Vec<Option<f64>> {
    let n = dae.parameters.len();
    let mut vals: Vec<Option<Option<f64>>> = vec![None; n];
    let mut on_stack = vec![false; n];
    fn eval_p(
        i: usize,
        dae: &FlatDae,
        perturbed: bool,
        vals: &mut Vec<Option<Option<f64>>>,
        on_stack: &mut Vec<bool>,
    ) -> Option<f64> {
        if let Some(v) = vals[i] {
            return v;
        }
        if on_stack[i] {
            return None;
        }
        on_stack[i] = true;
        let e = crate::plain(&dae.parameters[i].value);
        let v = match e {
            CExpr::Const(c) if perturbed => {
                // A factor in [1.13, 1.87] that differs between parameters.
                let h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
                let f = 1.13 + 0.74 * (h as f64 / (1u64 << 24) as f64);
                Some(if c == 0.0 { 0.31 * f } else { c * f })
            }
            e => {
                let mut lookup = |p: usize| -> Option<f64> {
                    if p >= dae.parameters.len() {
                        None
                    } else {
                        eval_p(p, dae, perturbed, vals, on_stack)
                    }
                };
                eval_const(&e, &mut lookup)
            }
        };
        on_stack[i] = false;
        vals[i] = Some(v);
        v
    }
    (0..n)
        .map(|i| eval_p(i, dae, perturbed, &mut vals, &mut on_stack))
        .collect()
}

/// Evaluates an expression of constants and parameters; `None` for anything
/// else or a non-finite result.
pub(crate) fn eval_const(e: &CExpr, param: &mut dyn FnMut(usize) -> Option<f64>) -> Option<f64> {
    let v = match e {
        CExpr::Const(c) => *c,
        CExpr::Param(p) => param(p.index())?,
        CExpr::Neg(a) => -eval_const(a, param)?,
        CExpr::Bin(op, a, b) => {
            // Arithmetic only: a relation or logic is no coefficient.
            if op.is_relation() || op.is_logical() {
                return None;
            }
            op.apply(eval_const(a, param)?, eval_const(b, param)?)
        }
        CExpr::Call(f, args) => {
            let a: Vec<f64> = args.iter().map(|x| eval_const(x, param)).collect::<Option<_>>()?;
            match (f, a.as_slice()) {
                (Builtin::Exp, [x]) => x.exp(),
                (Builtin::Log, [x]) => x.ln(),
                (Builtin::Log10, [x]) => x.log10(),
                (Builtin::Sqrt, [x]) => x.sqrt(),
                (Builtin::Abs, [x]) => x.abs(),
                (Builtin::Sin, [x]) => x.sin(),
                (Builtin::Cos, [x]) => x.cos(),
                (Builtin::Tan, [x]) => x.tan(),
                (Builtin::Tanh, [x]) => x.tanh(),
                (Builtin::Sinh, [x]) => x.sinh(),
                (Builtin::Cosh, [x]) => x.cosh(),
                (Builtin::Atan, [x]) => x.atan(),
                (Builtin::Asin, [x]) => x.asin(),
                (Builtin::Acos, [x]) => x.acos(),
                (Builtin::Min, [x, y]) => x.min(*y),
                (Builtin::Max, [x, y]) => x.max(*y),
                (Builtin::Pow, [x, y]) => x.powf(*y),
                (Builtin::Atan2, [x, y]) => x.atan2(*y),
                _ => return None,
            }
        }
        _ => return None,
    };
    v.is_finite().then_some(v)
}

/// True if `e` holds only constants, parameters and arithmetic on them.
fn is_constant(e: &CExpr) -> bool {
    let mut ok = true;
    e.visit(&mut |x| {
        ok &= matches!(
            x,
            CExpr::Const(_) | CExpr::Param(_) | CExpr::Neg(_) | CExpr::Bin(..) | CExpr::Call(..)
        ) && !matches!(
            x,
            CExpr::Bin(
                BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne | BinOp::And | BinOp::Or,
                ..
            )
        );
    });
    ok
}

/// Replaces `der(v)` by zero for every `v` in `vars`, simplifying as it goes.
fn without_ders(e: &CExpr, vars: &[VarId]) -> CExpr {
    let f = |x: &CExpr| without_ders(x, vars);
    match e {
        CExpr::Der(v) if vars.contains(v) => CExpr::Const(0.0),
        CExpr::Neg(a) => cexpr::neg(f(a)),
        CExpr::Not(a) => CExpr::Not(Box::new(f(a))),
        CExpr::Bin(BinOp::Add, a, b) => cexpr::add(f(a), f(b)),
        CExpr::Bin(BinOp::Sub, a, b) => cexpr::sub(f(a), f(b)),
        CExpr::Bin(BinOp::Mul, a, b) => cexpr::mul(f(a), f(b)),
        CExpr::Bin(BinOp::Div, a, b) => cexpr::div(f(a), f(b)),
        CExpr::Bin(op, a, b) => CExpr::Bin(*op, Box::new(f(a)), Box::new(f(b))),
        CExpr::If(c, a, b) => CExpr::If(Box::new(f(c)), Box::new(f(a)), Box::new(f(b))),
        CExpr::Call(g, args) => CExpr::Call(*g, args.iter().map(f).collect()),
        CExpr::Table(t, args) => CExpr::Table(*t, args.iter().map(f).collect()),
        CExpr::External(x, args) => CExpr::External(*x, args.iter().map(f).collect()),
        e => e.clone(),
    }
}

/// The row's derivatives of states with their constant coefficients, or
/// `None` if some derivative enters otherwise.
fn der_coefficients(lhs: &CExpr, rhs: &CExpr, is_state: &[bool]) -> Option<Vec<(VarId, CExpr)>> {
    let mut vars = Vec::new();
    for side in [lhs, rhs] {
        side.visit(&mut |x| {
            if let CExpr::Der(v) = x {
                if is_state.get(v.index()) == Some(&true) {
                    vars.push(*v);
                }
            }
        });
    }
    vars.sort_unstable();
    vars.dedup();
    let mut out = Vec::with_capacity(vars.len());
    for v in vars {
        let a = cexpr::coefficient(lhs, rhs, Unknown::Der(v))?;
        if !is_constant(&a) {
            return None;
        }
        out.push((v, a));
    }
    Some(out)
}

/// Finds the rows to replace. `rows[i]` is `(lhs, rhs)` of equation `i`.
pub(crate) fn combinations(dae: &FlatDae, rows: &[(&CExpr, &CExpr)], is_state: &[bool]) -> Vec<Combination> {
    // Coefficients of every row with derivatives; derivatives that enter any
    // row nonlinearly (or with a variable coefficient) taint their group.
    // Only derivatives that share a row can cancel: a cheap pass finds them,
    // so that models with one derivative per row (the common case) pay one
    // traversal and nothing else.
    let mut shared: std::collections::HashSet<VarId> = std::collections::HashSet::new();
    let mut ders: Vec<VarId> = Vec::new();
    for (lhs, rhs) in rows {
        ders.clear();
        for side in [*lhs, *rhs] {
            side.visit(&mut |x| {
                if let CExpr::Der(v) = x {
                    if is_state.get(v.index()) == Some(&true) && !ders.contains(v) {
                        ders.push(*v);
                    }
                }
            });
        }
        if ders.len() >= 2 {
            shared.extend(ders.iter().copied());
        }
    }
    if shared.is_empty() {
        return Vec::new();
    }
    let mut coefs: Vec<Option<Vec<(VarId, CExpr)>>> = Vec::with_capacity(rows.len());
    let mut tainted: Vec<VarId> = Vec::new();
    for (lhs, rhs) in rows {
        let mut touches = false;
        for side in [*lhs, *rhs] {
            side.visit(&mut |x| touches |= matches!(x, CExpr::Der(v) if shared.contains(v)));
        }
        if !touches {
            coefs.push(None);
            continue;
        }
        match der_coefficients(lhs, rhs, is_state) {
            Some(c) => coefs.push(Some(c)),
            None => {
                for side in [*lhs, *rhs] {
                    side.visit(&mut |x| {
                        if let CExpr::Der(v) = x {
                            tainted.push(*v);
                        }
                    });
                }
                coefs.push(None);
            }
        }
    }
    // Union-find over the derivatives, joined by the rows they share.
    let mut parent: HashMap<VarId, VarId> = HashMap::new();
    fn find(p: &mut HashMap<VarId, VarId>, v: VarId) -> VarId {
        let mut r = v;
        while let Some(&q) = p.get(&r) {
            if q == r {
                break;
            }
            r = q;
        }
        p.insert(v, r);
        r
    }
    let mut multi = false;
    for c in coefs.iter().flatten() {
        for (v, _) in c {
            parent.entry(*v).or_insert(*v);
        }
        for w in c.windows(2) {
            multi = true;
            let (a, b) = (find(&mut parent, w[0].0), find(&mut parent, w[1].0));
            if a != b {
                parent.insert(a, b);
            }
        }
    }
    // Only rows sharing derivatives can cancel them (a group of rows with a
    // single derivative each is regular unless a coefficient is zero).
    if !multi {
        return Vec::new();
    }
    let mut groups: HashMap<VarId, Vec<usize>> = HashMap::new();
    for (i, c) in coefs.iter().enumerate() {
        if let Some(c) = c {
            if let Some((v, _)) = c.first() {
                let r = find(&mut parent, *v);
                groups.entry(r).or_default().push(i);
            }
        }
    }
    let tainted: Vec<VarId> = tainted.into_iter().map(|v| find(&mut parent, v)).collect();
    let mut keys: Vec<VarId> = groups.keys().copied().collect();
    keys.sort_unstable();
    let p0 = param_values(dae, false);
    let p1 = param_values(dae, true);
    let mut out = Vec::new();
    for k in keys {
        let g = &groups[&k];
        if g.len() < 2 || g.len() > MAX_GROUP || tainted.contains(&k) {
            continue;
        }
        if let Some(mut c) = group(rows, &coefs, g, &p0, &p1) {
            out.append(&mut c);
        }
    }
    out
}

/// Structural rank of a small pattern by augmenting paths.
fn structural_rank(pattern: &[Vec<usize>], n_cols: usize) -> usize {
    let mut col_row = vec![usize::MAX; n_cols];
    fn augment(r: usize, pattern: &[Vec<usize>], col_row: &mut [usize], seen: &mut [bool]) -> bool {
        for &c in &pattern[r] {
            if !seen[c] {
                seen[c] = true;
                if col_row[c] == usize::MAX || augment(col_row[c], pattern, col_row, seen) {
                    col_row[c] = r;
                    return true;
                }
            }
        }
        false
    }
    let mut rank = 0;
    for r in 0..pattern.len() {
        let mut seen = vec![false; n_cols];
        if augment(r, pattern, &mut col_row, &mut seen) {
            rank += 1;
        }
    }
    rank
}

fn group(
    rows: &[(&CExpr, &CExpr)],
    coefs: &[Option<Vec<(VarId, CExpr)>>],
    g: &[usize],
    p0: &[Option<f64>],
    p1: &[Option<f64>],
) -> Option<Vec<Combination>> {
    let mut vars: Vec<VarId> = g
        .iter()
        .flat_map(|&r| coefs[r].as_ref().into_iter().flatten().map(|(v, _)| *v))
        .collect();
    vars.sort_unstable();
    vars.dedup();
    let col = |v: VarId| vars.binary_search(&v).ok();
    let (m, n) = (g.len(), vars.len());
    let pattern: Vec<Vec<usize>> = g
        .iter()
        .map(|&r| {
            coefs[r]
                .as_ref()
                .map_or(Vec::new(), |c| c.iter().filter_map(|(v, _)| col(*v)).collect())
        })
        .collect();
    let srank = structural_rank(&pattern, n);
    // Numeric coefficient matrices at both parameter points.
    let numeric = |p: &[Option<f64>]| -> Option<Vec<Vec<f64>>> {
        let mut a = vec![vec![0.0; n]; m];
        for (i, &r) in g.iter().enumerate() {
            for (v, e) in coefs[r].as_ref()? {
                let mut look = |k: usize| p.get(k).copied().flatten();
                a[i][col(*v)?] = eval_const(e, &mut look)?;
            }
        }
        Some(a)
    };
    let (mut a0, mut a1) = (numeric(p0)?, numeric(p1)?);
    let scale = |a: &[Vec<f64>]| a.iter().flatten().fold(0.0f64, |s, x| s.max(x.abs()));
    let (tol0, tol1) = (1e-10 * scale(&a0), 1e-10 * scale(&a1));
    // Row weights: numeric at both points, and symbolic.
    let mut w0: Vec<Vec<f64>> = (0..m).map(|i| (0..m).map(|j| f64::from(i == j)).collect()).collect();
    let mut w1 = w0.clone();
    let mut ws: Vec<Vec<CExpr>> = (0..m)
        .map(|i| (0..m).map(|j| CExpr::Const(f64::from(i == j))).collect())
        .collect();
    let mut sym: Vec<Vec<CExpr>> = g
        .iter()
        .map(|&r| {
            let mut row = vec![CExpr::Const(0.0); n];
            for (v, e) in coefs[r].iter().flatten() {
                if let Some(c) = col(*v) {
                    row[c] = e.clone();
                }
            }
            row
        })
        .collect();
    let mut used = vec![false; m];
    let mut rank = 0;
    for c in 0..n {
        let Some(p) = (0..m)
            .filter(|&i| !used[i] && a0[i][c].abs() > tol0)
            .max_by(|&i, &j| a0[i][c].abs().total_cmp(&a0[j][c].abs()))
        else {
            continue;
        };
        if a1[p][c].abs() <= tol1 {
            return None;
        }
        used[p] = true;
        rank += 1;
        for i in 0..m {
            if used[i] || (a0[i][c] == 0.0 && a1[i][c] == 0.0) {
                continue;
            }
            let (f0, f1) = (a0[i][c] / a0[p][c], a1[i][c] / a1[p][c]);
            let fs = cexpr::div(sym[i][c].clone(), sym[p][c].clone());
            for k in 0..n {
                a0[i][k] -= f0 * a0[p][k];
                a1[i][k] -= f1 * a1[p][k];
                sym[i][k] = cexpr::sub(sym[i][k].clone(), cexpr::mul(fs.clone(), sym[p][k].clone()));
            }
            for j in 0..m {
                w0[i][j] -= f0 * w0[p][j];
                w1[i][j] -= f1 * w1[p][j];
                ws[i][j] = cexpr::sub(ws[i][j].clone(), cexpr::mul(fs.clone(), ws[p][j].clone()));
            }
            a0[i][c] = 0.0;
            a1[i][c] = 0.0;
        }
    }
    if rank >= srank {
        return None;
    }
    let zero0: Vec<bool> = (0..m)
        .map(|i| !used[i] && a0[i].iter().all(|x| x.abs() <= tol0))
        .collect();
    let zero1: Vec<bool> = (0..m)
        .map(|i| !used[i] && a1[i].iter().all(|x| x.abs() <= tol1))
        .collect();
    if zero0 != zero1 {
        return None;
    }
    let mut out = Vec::new();
    for i in (0..m).filter(|&i| zero0[i]) {
        let mut lhs = CExpr::Const(0.0);
        let mut rhs = CExpr::Const(0.0);
        let mut combined = vec![g[i]];
        for j in 0..m {
            if w0[i][j] == 0.0 && w1[i][j] == 0.0 {
                continue;
            }
            // Weights equal at both points are taken as numbers, so the
            // combined equation reads like a hand-written one.
            let same = (w0[i][j] - w1[i][j]).abs() <= 1e-12 * w0[i][j].abs().max(1.0);
            let w = if same { CExpr::Const(w0[i][j]) } else { ws[i][j].clone() };
            let (l, r) = rows[g[j]];
            lhs = cexpr::add(lhs, cexpr::mul(w.clone(), without_ders(l, &vars)));
            rhs = cexpr::add(rhs, cexpr::mul(w, without_ders(r, &vars)));
            if j != i {
                combined.push(g[j]);
            }
        }
        out.push(Combination {
            row: g[i],
            lhs,
            rhs,
            rows: combined,
        });
    }
    Some(out)
}
