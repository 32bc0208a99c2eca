//! The numerical check of the torn blocks at compile time.
//!
//! Matching proves a block structurally regular; its Jacobian may still be
//! singular everywhere (two node equations whose derivative terms cancel,
//! `x + y = a` beside `2 x + 2 y = b`), and then the first Newton iteration
//! fails with nothing to name the block. Each torn block's Jacobian with
//! respect to its tear variables is evaluated at the start values with the
//! default parameters; a block that is singular there and also at a second,
//! perturbed point (so that a start value that happens to sit on a fold, such
//! as a zero flow in `m·|m|`, is not reported) is [`codes::SINGULAR_BLOCK`].

use crate::codes;
use crate::model::CompiledModel;
use crate::system::{EventMode, System};
use kirchhoff_analysis::{Block, CausalModel, Unknown};
use kirchhoff_dae::{Diagnostic, FlatDae, Span};

/// Blocks with more tears than this are not checked (a dense LU per block).
const MAX_TEARS: usize = 400;

/// Relative pivot below which an equilibrated block counts as singular.
const PIVOT_TOL: f64 = 1e-10;

/// Returns a diagnostic for every torn block that is numerically singular.
pub(crate) fn check(model: &CompiledModel, dae: &FlatDae, cm: &CausalModel) -> Vec<Diagnostic> {
    let ns = cm.states.len();
    let mut ranges = Vec::new();
    let mut off = ns;
    for (b, block) in cm.blocks.iter().enumerate() {
        if let Block::Torn { tears, .. } = block {
            if !tears.is_empty() && tears.len() <= MAX_TEARS {
                ranges.push((b, off, tears.len()));
            }
            off += tears.len();
        }
    }
    if ranges.is_empty() || off != model.n() {
        return Vec::new();
    }
    let p = model.default_params();
    let n = model.n();
    let mut y = vec![0.0; n];
    let mut d = vec![0.0; model.n_discrete()];
    model.start(&p, &mut y, &mut d);
    let mut ws = model.workspace();
    let d_pre = d.clone();
    // The relations take the values the start implies; a failing evaluation
    // (a start outside a function's domain) is left to the simulation, which
    // names it properly.
    if model
        .update_discrete(EventMode::Initial, 0.0, &mut y, &d_pre, &mut d, &p, &mut ws)
        .is_err()
    {
        return Vec::new();
    }
    let Some(j0) = jacobian(model, &y, &d, &p, &mut ws) else {
        return Vec::new();
    };
    let nominal = model.nominal();
    let y1: Vec<f64> = y
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            // A deterministic offset in [-0.1, 0.1] of the entry's scale, never zero.
            let h = ((i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as f64 / (1u64 << 24) as f64;
            let s = if h < 0.5 { -1.0 } else { 1.0 };
            v + s * (0.03 + 0.07 * h) * v.abs().max(nominal[i])
        })
        .collect();
    let mut j1 = None;
    let mut out = Vec::new();
    for (b, off, k) in ranges {
        if !singular(&dense(model, &j0, off, k)) {
            continue;
        }
        if j1.is_none() {
            j1 = Some(jacobian(model, &y1, &d, &p, &mut ws));
        }
        match &j1 {
            Some(Some(j)) if singular(&dense(model, j, off, k)) => {}
            _ => continue,
        }
        out.push(diagnostic(dae, cm, &cm.blocks[b]));
    }
    out
}

fn jacobian(
    model: &CompiledModel,
    y: &[f64],
    d: &[f64],
    p: &[f64],
    ws: &mut crate::model::Workspace,
) -> Option<Vec<f64>> {
    let mut values = vec![0.0; model.jacobian_pattern().nnz()];
    model.jacobian(0.0, y, d, p, ws, &mut values).ok()?;
    values.iter().all(|v| v.is_finite()).then_some(values)
}

/// The `k x k` block at rows and columns `off..off + k`, row-major.
fn dense(model: &CompiledModel, values: &[f64], off: usize, k: usize) -> Vec<Vec<f64>> {
    let pat = model.jacobian_pattern();
    let mut a = vec![vec![0.0; k]; k];
    for jc in 0..k {
        let c = off + jc;
        for e in pat.col_ptr[c]..pat.col_ptr[c + 1] {
            let r = pat.row_idx[e];
            if (off..off + k).contains(&r) {
                a[r - off][jc] = values[e];
            }
        }
    }
    a
}

/// Gaussian elimination with full pivoting after equilibrating rows and
/// columns; a zero row or column is singular at once.
fn singular(a: &[Vec<f64>]) -> bool {
    let k = a.len();
    let mut a: Vec<Vec<f64>> = a.to_vec();
    for row in a.iter_mut() {
        let m = row.iter().fold(0.0f64, |s, x| s.max(x.abs()));
        if m == 0.0 {
            return true;
        }
        row.iter_mut().for_each(|x| *x /= m);
    }
    for c in 0..k {
        let m = a.iter().fold(0.0f64, |s, r| s.max(r[c].abs()));
        if m == 0.0 {
            return true;
        }
        a.iter_mut().for_each(|r| r[c] /= m);
    }
    let mut rows: Vec<usize> = (0..k).collect();
    let mut cols: Vec<usize> = (0..k).collect();
    for step in 0..k {
        let mut best = (0.0, step, step);
        for (ri, &r) in rows.iter().enumerate().skip(step) {
            for (ci, &c) in cols.iter().enumerate().skip(step) {
                if a[r][c].abs() > best.0 {
                    best = (a[r][c].abs(), ri, ci);
                }
            }
        }
        if best.0 <= PIVOT_TOL {
            return true;
        }
        rows.swap(step, best.1);
        cols.swap(step, best.2);
        let (pr, pc) = (rows[step], cols[step]);
        for &r in &rows[step + 1..] {
            let f = a[r][pc] / a[pr][pc];
            if f != 0.0 {
                for &c in &cols[step..] {
                    a[r][c] -= f * a[pr][c];
                }
            }
        }
    }
    false
}

fn diagnostic(dae: &FlatDae, cm: &CausalModel, block: &Block) -> Diagnostic {
    let Block::Torn {
        tears,
        assigns,
        residuals,
    } = block
    else {
        unreachable!("only torn blocks are checked")
    };
    let n_eqs = dae.equations.len();
    let source = |k: usize| {
        if k < n_eqs {
            Some(k)
        } else {
            cm.differentiated.get(k - n_eqs).copied()
        }
    };
    let mut eqs: Vec<usize> = Vec::new();
    for k in residuals
        .iter()
        .map(|r| r.equation)
        .chain(assigns.iter().map(|a| a.equation))
    {
        if let Some(i) = source(k).filter(|&i| i < n_eqs) {
            if !eqs.contains(&i) {
                eqs.push(i);
            }
        }
    }
    let unknowns: Vec<Unknown> = tears.iter().copied().chain(assigns.iter().map(|a| a.unknown)).collect();
    let names: Vec<String> = unknowns.iter().map(|u| format!("`{}`", u.name(dae))).collect();
    let printer = kirchhoff_dae::print::ExprPrinter::new(dae);
    let text = |i: usize| {
        let e = &dae.equations[i];
        format!("`{} = {}`", printer.to_string(&e.lhs), printer.to_string(&e.rhs))
    };
    let list = |items: Vec<String>| {
        let n = items.len();
        let mut s: Vec<String> = items.into_iter().take(6).collect();
        if n > 6 {
            s.push(format!("and {} more", n - 6));
        }
        s.join(", ")
    };
    let span = eqs.first().map_or(Span::DUMMY, |&i| dae.equations[i].span);
    let mut d = Diagnostic::error(
        codes::SINGULAR_BLOCK,
        format!(
            "the equations {} cannot be solved for {}: they are numerically singular at the start values",
            list(eqs.iter().map(|&i| text(i)).collect()),
            list(names)
        ),
        span,
    );
    for &i in eqs.iter().skip(1).take(8) {
        d = d.with_label(dae.equations[i].span, "in the singular block");
    }
    for u in unknowns.iter().take(8) {
        let v = match u {
            Unknown::Var(v) | Unknown::Der(v) => *v,
        };
        d = d.with_label(dae.var(v).span, format!("`{}` is an unknown of the block", u.name(dae)));
    }
    d.with_note(
        "the Jacobian of the block is singular at the start values and near them: \
         the equations are dependent, or do not determine these variables",
    )
    .with_help(
        "remove the dependent equation or replace it with the missing one; derivative terms that \
         cancel between equations (a capacitor between two nodes written per node) need a \
         constant coefficient so that the analysis can combine them",
    )
}
