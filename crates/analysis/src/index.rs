//! Index reduction: Pantelides' algorithm to any index, then the choice of
//! dummy derivatives (Mattsson–Söderlind).
//!
//! The working variables are the flat DAE's, followed by derivative
//! variables that index reduction creates: when an equation that already
//! holds `der(x)` is differentiated, `der(x)` becomes a variable `w` of its
//! own (named `x'`, then `x''`), every other occurrence of `der(x)` is replaced by
//! `w`, and a link equation `der(x) = x'` ties the two. Higher derivatives are
//! then `der(w)`, so every expression keeps at most first derivatives of
//! variables, which is all the causal model and code generation know.
//!
//! Pantelides: the equations that have not been differentiated are matched to
//! the highest derivatives of the variables. An equation left unmatched, and
//! every equation its alternating paths reach, is differentiated, and the
//! matching is repeated until it is perfect. A model whose equations cannot
//! all be matched even when a variable and its derivatives count as one
//! (structurally singular) is left to the diagnostics of the caller, since
//! the algorithm would not terminate on it.
//!
//! Dummy derivatives: level by level from the highest, among the
//! differentiated equations of the level, as many highest derivatives as
//! there are equations are chosen so that the equations' Jacobian with
//! respect to them is non-singular; they become algebraic (dummy)
//! derivatives and their variables are not states. The next level has the
//! equations one differentiation lower and, as candidates, the chosen
//! derivatives one differentiation lower. The choice is greedy in order of
//! preference (`state_select`, then no fixed start, then declared last) and
//! numeric: a candidate is taken if it raises the rank of the chosen
//! columns evaluated at the start values (derivatives at zero); candidates
//! that are only singular there are taken on a perturbed point and reported.

use crate::cexpr::{self, CExpr, Relation, Unknown};
use crate::matching::{self, Bipartite, NONE};
use kirchhoff_dae::{Builtin, Dimension, FlatDae, StateSelect, Unit, VarId, VarKind, Variable};

/// An equation of the analysis, possibly derived by index reduction.
pub(crate) struct CEq {
    pub lhs: CExpr,
    pub rhs: CExpr,
    /// The number used in blocks (see [`crate::Assign::equation`]).
    pub index: usize,
    /// The `FlatDae` equation it comes from (itself, or the equation a
    /// differentiated one was derived from), for diagnostics.
    pub origin: usize,
    /// Created by index reduction (a derivative or a link).
    pub derived: bool,
    /// How many times the origin was differentiated to give this equation.
    pub order: u32,
    /// The equation this one is the derivative of.
    pub parent: Option<usize>,
    /// The derivative of this equation, once index reduction made it.
    pub diff: Option<usize>,
    /// A link `der(x) = w` between a variable's derivative and the
    /// derivative variable `w` that stands for it.
    pub link: bool,
}

/// The working variables and their derivative structure.
pub(crate) struct Vars {
    /// Continuous and not eliminated as an alias.
    pub active: Vec<bool>,
    pub discrete: Vec<bool>,
    /// `der(v)` occurs in an equation.
    pub has_der: Vec<bool>,
    /// The derivative variable standing for `der(v)`, or `NONE`.
    pub der_var: Vec<u32>,
    /// For a derivative variable, the variable it is the derivative of.
    pub base: Vec<u32>,
    /// Derivative variables, numbered after the flat DAE's.
    pub extra: Vec<(VarId, Variable)>,
}

impl Vars {
    pub fn len(&self) -> usize {
        self.active.len()
    }

    /// The user's variable a working variable derives from.
    pub fn root(&self, mut v: usize) -> usize {
        while self.base[v] != NONE {
            v = self.base[v] as usize;
        }
        v
    }
}

/// Why index reduction stopped.
pub(crate) enum Failure {
    /// Equation `row` (an index into the equations) must be differentiated
    /// but `what` has no derivative; `start` is the unmatched equation whose
    /// alternating paths reached it.
    Underivable { row: usize, what: CExpr, start: usize },
    /// The differentiation limit was reached starting from `start`.
    Limit { start: usize },
}

/// No equation is differentiated more often than this (a mechanism's
/// index is at most 3; higher orders point at a modelling error).
pub(crate) const MAX_ORDER: u32 = 12;
/// No more equations than this are derived.
const MAX_DERIVED: usize = 100_000;

fn unknown_of(e: &CExpr, vars: &Vars) -> Option<(usize, bool)> {
    match e {
        CExpr::Var(v) if vars.active[v.index()] && !vars.has_der[v.index()] => Some((v.index(), false)),
        CExpr::Der(v) if vars.active[v.index()] && vars.has_der[v.index()] => Some((v.index(), true)),
        _ => None,
    }
}

/// The bipartite graph of the equations not yet differentiated against the
/// highest derivatives; returns it with the equation of each row.
fn highest_graph(eqs: &[CEq], vars: &Vars) -> (Bipartite, Vec<usize>) {
    let n = vars.len();
    // A column per variable: its highest derivative.
    let rows: Vec<usize> = (0..eqs.len()).filter(|&i| eqs[i].diff.is_none()).collect();
    let mut row_ptr = vec![0u32];
    let mut cols = Vec::new();
    let mut row = Vec::new();
    for &i in &rows {
        row.clear();
        for side in [&eqs[i].lhs, &eqs[i].rhs] {
            side.visit(&mut |x| {
                if let Some((v, _)) = unknown_of(x, vars) {
                    row.push(v as u32);
                }
            });
        }
        row.sort_unstable();
        row.dedup();
        cols.extend_from_slice(&row);
        row_ptr.push(cols.len() as u32);
    }
    let g = Bipartite {
        n_rows: rows.len(),
        n_cols: n,
        row_ptr,
        cols,
    };
    (g, rows)
}

/// True if every equation can be matched to a distinct variable when a
/// variable and its derivatives count as one (Pantelides terminates then).
fn merged_nonsingular(eqs: &[CEq], vars: &Vars) -> bool {
    let mut row_ptr = vec![0u32];
    let mut cols = Vec::new();
    let mut row = Vec::new();
    for e in eqs {
        row.clear();
        for side in [&e.lhs, &e.rhs] {
            side.visit(&mut |x| match x {
                CExpr::Var(v) | CExpr::Der(v) if vars.active[v.index()] => row.push(vars.root(v.index()) as u32),
                _ => {}
            });
        }
        row.sort_unstable();
        row.dedup();
        cols.extend_from_slice(&row);
        row_ptr.push(cols.len() as u32);
    }
    let g = Bipartite {
        n_rows: eqs.len(),
        n_cols: vars.len(),
        row_ptr,
        cols,
    };
    let (mr, _) = matching::hopcroft_karp(&g);
    mr.iter().all(|&c| c != NONE)
}

/// Replaces `der(v)` by `Var(w)` (the derivative variable standing for it).
fn replace_der(e: &mut CExpr, v: VarId, w: VarId) {
    match e {
        CExpr::Der(x) if *x == v => *e = CExpr::Var(w),
        CExpr::Neg(a) | CExpr::Not(a) => replace_der(a, v, w),
        CExpr::Bin(_, a, b) => {
            replace_der(a, v, w);
            replace_der(b, v, w);
        }
        CExpr::If(c, a, b) => {
            replace_der(c, v, w);
            replace_der(a, v, w);
            replace_der(b, v, w);
        }
        CExpr::Call(_, args) | CExpr::Table(_, args) | CExpr::External(_, args) => {
            for a in args {
                replace_der(a, v, w);
            }
        }
        _ => {}
    }
}

fn contains_der(e: &CExpr, v: VarId) -> bool {
    let mut found = false;
    e.visit(&mut |x| found |= matches!(x, CExpr::Der(y) if *y == v));
    found
}

/// The derivative variable of `v`, created on first use with its link
/// equation (numbered with the derived equations, attributed to `origin`).
fn derivative_var(
    v: usize,
    origin: usize,
    dae: &FlatDae,
    eqs: &mut Vec<CEq>,
    vars: &mut Vars,
    numbering: &mut Numbering,
) -> VarId {
    if vars.der_var[v] != NONE {
        return VarId(vars.der_var[v]);
    }
    let id = VarId(vars.len() as u32);
    let of = if v < dae.variables.len() {
        &dae.variables[v]
    } else {
        &vars.extra[v - dae.variables.len()].1
    };
    let dimension = of
        .unit
        .dimension
        .checked_div(Dimension::TIME)
        .unwrap_or(of.unit.dimension);
    let var = Variable {
        name: format!("{}'", of.name),
        kind: VarKind::Continuous,
        unit: Unit {
            dimension,
            text: if dimension.is_none() {
                String::new()
            } else {
                dimension.to_string()
            },
        },
        start: None,
        fixed: false,
        irreducible: false,
        // A derivative variable is preferably algebraic: the states are the
        // variables the modeller wrote.
        state_select: StateSelect::Avoid,
        nominal: None,
        min: None,
        max: None,
        input: false,
        doc: String::new(),
        span: of.span,
    };
    vars.extra.push((VarId(v as u32), var));
    vars.active.push(true);
    vars.discrete.push(false);
    vars.has_der.push(false);
    vars.der_var.push(NONE);
    vars.base.push(v as u32);
    vars.der_var[v] = id.0;
    let x = VarId(v as u32);
    for e in eqs.iter_mut().filter(|e| !e.link) {
        replace_der(&mut e.lhs, x, id);
        replace_der(&mut e.rhs, x, id);
    }
    let index = numbering.next(origin, 0);
    eqs.push(CEq {
        lhs: CExpr::Der(x),
        rhs: CExpr::Var(id),
        index,
        origin,
        derived: true,
        order: 0,
        parent: None,
        diff: None,
        link: true,
    });
    id
}

/// Numbers derived equations after the flat DAE's, recording their origin
/// and differentiation order.
pub(crate) struct Numbering {
    pub n_dae: usize,
    pub differentiated: Vec<usize>,
    pub orders: Vec<u32>,
}

impl Numbering {
    fn next(&mut self, origin: usize, order: u32) -> usize {
        self.differentiated.push(origin);
        self.orders.push(order);
        self.n_dae + self.differentiated.len() - 1
    }
}

/// Differentiates equation `i`, appending its derivative.
fn differentiate(
    i: usize,
    dae: &FlatDae,
    eqs: &mut Vec<CEq>,
    vars: &mut Vars,
    numbering: &mut Numbering,
) -> Result<(), CExpr> {
    let origin = eqs[i].origin;
    let sides = [eqs[i].lhs.clone(), eqs[i].rhs.clone()];
    let mut out = Vec::with_capacity(2);
    for side in &sides {
        let mut leaf = |e: &CExpr| -> Option<CExpr> {
            match e {
                CExpr::Var(v) if vars.discrete[v.index()] => Some(CExpr::Const(0.0)),
                CExpr::Pre(_) => Some(CExpr::Const(0.0)),
                CExpr::Var(v) if vars.active[v.index()] => Some(match vars.der_var[v.index()] {
                    NONE => {
                        vars.has_der[v.index()] = true;
                        CExpr::Der(*v)
                    }
                    w => CExpr::Var(VarId(w)),
                }),
                CExpr::Der(v) if vars.active[v.index()] => {
                    let w = derivative_var(v.index(), origin, dae, eqs, vars, numbering);
                    vars.has_der[w.index()] = true;
                    Some(CExpr::Der(w))
                }
                _ => None,
            }
        };
        out.push(cexpr::time_derivative(side, &mut leaf)?);
    }
    let (mut dl, mut dr) = (out.remove(0), out.remove(0));
    // The product rule keeps first derivatives that now have variables.
    for (k, &w) in vars.der_var.iter().enumerate() {
        if w != NONE && (contains_der(&dl, VarId(k as u32)) || contains_der(&dr, VarId(k as u32))) {
            replace_der(&mut dl, VarId(k as u32), VarId(w));
            replace_der(&mut dr, VarId(k as u32), VarId(w));
        }
    }
    let order = eqs[i].order + 1;
    let index = numbering.next(origin, order);
    eqs[i].diff = Some(eqs.len());
    eqs.push(CEq {
        lhs: dl,
        rhs: dr,
        index,
        origin,
        derived: true,
        order,
        parent: Some(i),
        diff: None,
        link: false,
    });
    Ok(())
}

/// Pantelides' algorithm. Returns `Ok(false)` without changes when the
/// model needs no reduction or is structurally singular.
pub(crate) fn pantelides(
    dae: &FlatDae,
    eqs: &mut Vec<CEq>,
    vars: &mut Vars,
    numbering: &mut Numbering,
) -> Result<bool, Failure> {
    let mut changed = false;
    let mut checked = false;
    loop {
        let (g, rows) = highest_graph(eqs, vars);
        let (mr, mc) = matching::hopcroft_karp(&g);
        let free: Vec<usize> = (0..g.n_rows).filter(|&r| mr[r] == NONE).collect();
        if free.is_empty() {
            return Ok(changed);
        }
        if !checked {
            if !merged_nonsingular(eqs, vars) {
                return Ok(changed);
            }
            checked = true;
        }
        // Each free row's alternating tree; trees that share no equation
        // and no variable are independent and are differentiated together.
        let mut row_seen = vec![false; g.n_rows];
        let mut var_used = vec![false; vars.len()];
        let mut col_seen = vec![false; g.n_cols];
        let mut batch: Vec<(usize, Vec<usize>)> = Vec::new();
        for &r in &free {
            let mut tree = vec![r];
            let mut local_cols = Vec::new();
            let mut k = 0;
            let mut clash = false;
            let mut in_tree = std::collections::HashSet::new();
            in_tree.insert(r);
            while k < tree.len() {
                let row = tree[k];
                k += 1;
                for &c in g.row(row) {
                    if col_seen[c as usize] || local_cols.contains(&c) {
                        continue;
                    }
                    local_cols.push(c);
                    let m = mc[c as usize];
                    if m != NONE && in_tree.insert(m as usize) {
                        tree.push(m as usize);
                    }
                }
            }
            let mut touched = Vec::new();
            for &row in &tree {
                clash |= row_seen[row];
                let e = &eqs[rows[row]];
                for side in [&e.lhs, &e.rhs] {
                    side.visit(&mut |x| {
                        if let CExpr::Var(v) | CExpr::Der(v) = x {
                            touched.push(vars.root(v.index()));
                        }
                    });
                }
            }
            clash |= touched.iter().any(|&v| var_used[v]);
            if clash && !batch.is_empty() {
                continue;
            }
            for &row in &tree {
                row_seen[row] = true;
            }
            for &c in &local_cols {
                col_seen[c as usize] = true;
            }
            for v in touched {
                var_used[v] = true;
            }
            batch.push((rows[r], tree.iter().map(|&row| rows[row]).collect()));
        }
        for (start, tree) in batch {
            for i in tree {
                if eqs[i].order >= MAX_ORDER || numbering.differentiated.len() >= MAX_DERIVED {
                    return Err(Failure::Limit { start });
                }
                differentiate(i, dae, eqs, vars, numbering).map_err(|what| Failure::Underivable {
                    row: i,
                    what,
                    start,
                })?;
                changed = true;
            }
        }
    }
}

/// Values of the variables, derivatives and parameters at which the
/// dummy-derivative Jacobians are evaluated.
pub(crate) struct Point<'a> {
    pub vars: Vec<f64>,
    pub ders: Vec<f64>,
    pub params: Vec<Option<f64>>,
    pub time: f64,
    pub relations: &'a [Relation],
}

impl Point<'_> {
    pub fn eval(&self, e: &CExpr) -> Option<f64> {
        let r = |x: &CExpr| self.eval(x);
        let v = match e {
            CExpr::Const(c) => *c,
            CExpr::Var(v) | CExpr::Pre(v) => *self.vars.get(v.index())?,
            CExpr::Der(v) => *self.ders.get(v.index())?,
            CExpr::Param(p) => (*self.params.get(p.index())?)?,
            CExpr::Time => self.time,
            CExpr::Initial => 1.0,
            CExpr::Rel(k) => {
                let rel = self.relations.get(*k as usize)?;
                rel.op.apply(r(&rel.lhs)?, r(&rel.rhs)?)
            }
            CExpr::Neg(a) => -r(a)?,
            CExpr::Not(a) => f64::from(r(a)? == 0.0),
            CExpr::Bin(op, a, b) => op.apply(r(a)?, r(b)?),
            CExpr::If(c, a, b) => {
                if r(c)? != 0.0 {
                    r(a)?
                } else {
                    r(b)?
                }
            }
            CExpr::Call(f, args) => {
                let a: Vec<f64> = args.iter().map(r).collect::<Option<_>>()?;
                match (f, a.as_slice()) {
                    (Builtin::Sign, [x]) => {
                        if *x > 0.0 {
                            1.0
                        } else if *x < 0.0 {
                            -1.0
                        } else {
                            0.0
                        }
                    }
                    (Builtin::Floor, [x]) => x.floor(),
                    (Builtin::Ceil, [x]) => x.ceil(),
                    _ => {
                        let args: Vec<CExpr> = a.iter().map(|&x| CExpr::Const(x)).collect();
                        crate::mass::eval_const(&CExpr::Call(*f, args), &mut |_| None)?
                    }
                }
            }
            CExpr::Table(..) | CExpr::External(..) => return None,
        };
        v.is_finite().then_some(v)
    }
}

/// A deterministic factor in [0.6, 1.4] and offset in [0.1, 0.3] per index,
/// for the perturbed point.
fn perturb(i: usize, x: f64) -> f64 {
    let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
    let u = h as f64 / (1u64 << 24) as f64;
    x * (0.6 + 0.8 * u) + 0.1 + 0.2 * u
}

/// Builds the start point (start values, derivatives zero) and a perturbed
/// one.
pub(crate) fn points<'a>(
    dae: &FlatDae,
    starts: &[crate::VarStart],
    n: usize,
    relations: &'a [Relation],
) -> [Point<'a>; 2] {
    let pa = crate::mass::param_values(dae, false);
    let pb = crate::mass::param_values(dae, true);
    let start_of = |params: &[Option<f64>], i: usize| -> f64 {
        let e = starts.get(i).and_then(|s| s.value.as_ref());
        e.and_then(|e| crate::mass::eval_const(e, &mut |p| params.get(p).copied().flatten()))
            .unwrap_or(0.0)
    };
    let va: Vec<f64> = (0..n).map(|i| start_of(&pa, i)).collect();
    let vb: Vec<f64> = (0..n).map(|i| perturb(i, start_of(&pb, i))).collect();
    let db: Vec<f64> = (0..n).map(|i| perturb(i + n, 0.0)).collect();
    [
        Point {
            vars: va,
            ders: vec![0.0; n],
            params: pa,
            time: 0.0,
            relations,
        },
        Point {
            vars: vb,
            ders: db,
            params: pb,
            time: 0.31,
            relations,
        },
    ]
}

/// The partial derivative of `lhs - rhs` with respect to `u` at `pt`: the
/// symbolic coefficient where `u` enters linearly, else a central
/// difference; `None` where the equation cannot be evaluated.
fn partial(lhs: &CExpr, rhs: &CExpr, u: Unknown, pt: &mut Point) -> Option<f64> {
    if let Some(c) = cexpr::coefficient(lhs, rhs, u) {
        return pt.eval(&c);
    }
    let k = match u {
        Unknown::Var(v) | Unknown::Der(v) => v.index(),
    };
    let get = |pt: &Point| match u {
        Unknown::Var(_) => pt.vars[k],
        Unknown::Der(_) => pt.ders[k],
    };
    let set = |pt: &mut Point, x: f64| match u {
        Unknown::Var(_) => pt.vars[k] = x,
        Unknown::Der(_) => pt.ders[k] = x,
    };
    let x0 = get(pt);
    let h = 1e-6 * x0.abs().max(1.0);
    set(pt, x0 + h);
    let fp = pt.eval(lhs).zip(pt.eval(rhs)).map(|(a, b)| a - b);
    set(pt, x0 - h);
    let fm = pt.eval(lhs).zip(pt.eval(rhs)).map(|(a, b)| a - b);
    set(pt, x0);
    Some((fp? - fm?) / (2.0 * h))
}

/// Incremental rank of a set of columns (Gaussian elimination with the
/// pivots kept in insertion order).
struct Basis {
    pivots: Vec<(usize, Vec<f64>)>,
}

impl Basis {
    /// Adds `c` if it raises the rank; a remainder below `1e-9` of the
    /// column's size counts as zero.
    fn try_add(&mut self, mut c: Vec<f64>) -> bool {
        let scale = c.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if scale == 0.0 || !scale.is_finite() {
            return false;
        }
        for (p, b) in &self.pivots {
            let f = c[*p];
            if f != 0.0 {
                for (x, y) in c.iter_mut().zip(b) {
                    *x -= f * y;
                }
            }
        }
        let (p, m) = c.iter().enumerate().fold(
            (0, 0.0f64),
            |(bp, bm), (i, x)| if x.abs() > bm { (i, x.abs()) } else { (bp, bm) },
        );
        if m <= 1e-9 * scale {
            return false;
        }
        let piv = c[p];
        for x in &mut c {
            *x /= piv;
        }
        self.pivots.push((p, c));
        true
    }
}

/// The outcome of the dummy-derivative choice.
pub(crate) struct Selection {
    /// Working variables whose derivative became a dummy (algebraic).
    pub dummy: Vec<bool>,
    /// For each dummy, the equations of the group it was chosen in.
    pub groups: Vec<(usize, Vec<usize>)>,
    /// Groups chosen only on the perturbed point: singular at the start values.
    pub singular_at_start: Vec<Vec<usize>>,
}

/// Order of preference for becoming a dummy: lower first.
fn dummy_rank(
    v: usize,
    dae: &FlatDae,
    vars: &Vars,
    starts: &[crate::VarStart],
) -> (u8, bool, std::cmp::Reverse<usize>) {
    let nv = dae.variables.len();
    let ss = if v < nv {
        dae.variables[v].state_select
    } else {
        vars.extra[v - nv].1.state_select
    };
    let r = match ss {
        StateSelect::Never => 0,
        StateSelect::Avoid => 1,
        StateSelect::Default => 2,
        StateSelect::Prefer => 3,
        StateSelect::Always => 4,
    };
    let fixed = starts.get(v).is_some_and(|s| s.fixed);
    (r, fixed, std::cmp::Reverse(v))
}

/// Chooses the dummy derivatives; `Err` holds the equations of a group
/// for which no non-singular choice exists.
pub(crate) fn select_dummies(
    dae: &FlatDae,
    eqs: &[CEq],
    vars: &Vars,
    starts: &[crate::VarStart],
    pts: &mut [Point; 2],
) -> Result<Selection, Vec<usize>> {
    let n = vars.len();
    let mut sel = Selection {
        dummy: vec![false; n],
        groups: Vec::new(),
        singular_at_start: Vec::new(),
    };
    // Level 1: the differentiated equations at their highest order, and the
    // highest derivatives.
    let mut level: Vec<usize> = (0..eqs.len())
        .filter(|&i| eqs[i].diff.is_none() && eqs[i].order >= 1)
        .collect();
    // Candidate quantity per owner variable: the owner becomes a dummy.
    let mut cand: Vec<Option<Unknown>> = (0..n)
        .map(|v| {
            (vars.active[v] && vars.has_der[v] && vars.der_var[v] == NONE).then_some(Unknown::Der(VarId(v as u32)))
        })
        .collect();
    while !level.is_empty() {
        // Candidates of each row of the level.
        let row_cands: Vec<Vec<usize>> = level
            .iter()
            .map(|&i| {
                let mut c = Vec::new();
                for side in [&eqs[i].lhs, &eqs[i].rhs] {
                    side.visit(&mut |x| {
                        let owner = match x {
                            CExpr::Der(v) => Some(v.index()),
                            CExpr::Var(v) if vars.base[v.index()] != NONE => Some(vars.base[v.index()] as usize),
                            _ => None,
                        };
                        if let Some(o) = owner {
                            let q = match x {
                                CExpr::Der(v) => Unknown::Der(*v),
                                CExpr::Var(v) => Unknown::Var(*v),
                                _ => unreachable!(),
                            };
                            if cand[o] == Some(q) {
                                c.push(o);
                            }
                        }
                    });
                }
                c.sort_unstable();
                c.dedup();
                c
            })
            .collect();
        // Groups: rows connected through shared candidates.
        let mut parent: Vec<usize> = (0..level.len()).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        let mut owner_row: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
        for (k, cs) in row_cands.iter().enumerate() {
            for &o in cs {
                if let Some(&j) = owner_row.get(&o) {
                    let (a, b) = (find(&mut parent, j), find(&mut parent, k));
                    parent[a] = b;
                } else {
                    owner_row.insert(o, k);
                }
            }
        }
        let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
        for k in 0..level.len() {
            let root = find(&mut parent, k);
            groups.entry(root).or_default().push(k);
        }
        let mut chosen: Vec<usize> = Vec::new();
        for ks in groups.values() {
            let mut owners: Vec<usize> = ks.iter().flat_map(|&k| row_cands[k].iter().copied()).collect();
            owners.sort_unstable();
            owners.dedup();
            owners.sort_by_key(|&o| dummy_rank(o, dae, vars, starts));
            let rows: Vec<usize> = ks.iter().map(|&k| level[k]).collect();
            let column = |o: usize, pt: &mut Point| -> Vec<f64> {
                let q = cand[o].expect("a candidate");
                rows.iter()
                    .map(|&i| {
                        if !eqs[i].lhs.contains(q) && !eqs[i].rhs.contains(q) {
                            return 0.0;
                        }
                        // An entry that cannot be evaluated (a table, an
                        // external function) counts as a generic nonzero.
                        partial(&eqs[i].lhs, &eqs[i].rhs, q, pt).unwrap_or(1.0 + 0.1 * (o % 7) as f64)
                    })
                    .collect()
            };
            // The first owners, in rank order, whose columns at `pt` are independent.
            let pick = |pt: &mut Point| {
                let mut picked: Vec<usize> = Vec::new();
                let mut basis = Basis { pivots: Vec::new() };
                for &o in &owners {
                    if picked.len() == rows.len() {
                        break;
                    }
                    if basis.try_add(column(o, pt)) {
                        picked.push(o);
                    }
                }
                picked
            };
            let mut picked = pick(&mut pts[0]);
            if picked.len() < rows.len() {
                // Singular at the start values: choose on the perturbed
                // point instead, and report it.
                picked = pick(&mut pts[1]);
                if picked.len() < rows.len() {
                    return Err(rows);
                }
                sel.singular_at_start.push(rows.clone());
            }
            for &o in &picked {
                sel.dummy[o] = true;
                sel.groups.push((o, rows.clone()));
            }
            chosen.extend_from_slice(&picked);
        }
        // One level down: the parents that are still derived equations,
        // and the chosen derivatives one differentiation lower.
        level = level
            .iter()
            .filter_map(|&i| eqs[i].parent)
            .filter(|&p| eqs[p].order >= 1)
            .collect();
        let mut next: Vec<Option<Unknown>> = vec![None; n];
        for &o in &chosen {
            let b = vars.base[o];
            if b != NONE {
                next[b as usize] = Some(Unknown::Var(VarId(o as u32)));
            }
        }
        cand = next;
    }
    Ok(sel)
}
