//! Alias elimination: `x = y`, `x = -y`, `x + y = 0`, `x = const`, `x = param`.
//!
//! A signed union-find groups variables that are equal up to sign; each group
//! keeps one representative (states first, then irreducible variables, then variables with fixed starts,
//! then any start, then declaration order). A group bound to a constant or
//! parameter expression is eliminated entirely. Two states, or a state and a
//! binding, are never merged: such an equation is a constraint on states and
//! stays for the index check.

use crate::cexpr::{self, CExpr};
use crate::codes;
use kirchhoff_dae::{Diagnostic, Expr, FlatDae, UnOp, VarId, VarKind};
use serde::{Deserialize, Serialize};

/// What an eliminated variable equals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AliasTarget {
    /// `var = ±target`.
    Var { var: VarId, negated: bool },
    /// `var = value`, an expression of constants and parameters.
    Value(CExpr),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alias {
    pub var: VarId,
    pub target: AliasTarget,
    /// The equation that eliminated it (index into `FlatDae::equations`).
    pub equation: usize,
}

/// The effective start of a kept variable (possibly inherited from aliases).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VarStart {
    pub value: Option<CExpr>,
    pub fixed: bool,
}

pub(crate) struct AliasResult {
    pub map: Vec<Option<AliasTarget>>,
    pub aliases: Vec<Alias>,
    pub kept: Vec<usize>,
    pub starts: Vec<VarStart>,
    pub warnings: Vec<Diagnostic>,
}

enum Term {
    Var(VarId),
    Value(CExpr),
}

/// Splits `e` into `±` terms of variables, constants and parameters; `None`
/// if it has any other shape or too many terms to be an alias.
fn terms(e: &Expr, sign: f64, out: &mut Vec<(f64, Term)>) -> Option<()> {
    if out.len() > 4 {
        return None;
    }
    match e {
        Expr::Var(v) => out.push((sign, Term::Var(*v))),
        Expr::Const(c) if *c == 0.0 => {}
        Expr::Const(c) => out.push((sign, Term::Value(CExpr::Const(*c)))),
        Expr::Param(p) => out.push((sign, Term::Value(CExpr::Param(*p)))),
        Expr::Unary(UnOp::Neg, a) => terms(a, -sign, out)?,
        Expr::Binary(kirchhoff_dae::BinOp::Add, a, b) => {
            terms(a, sign, out)?;
            terms(b, sign, out)?;
        }
        Expr::Binary(kirchhoff_dae::BinOp::Sub, a, b) => {
            terms(a, sign, out)?;
            terms(b, -sign, out)?;
        }
        _ => return None,
    }
    Some(())
}

struct Uf {
    parent: Vec<u32>,
    /// `v = sign * parent`.
    neg: Vec<bool>,
    binding: Vec<Option<(CExpr, usize)>>,
}

impl Uf {
    fn find(&mut self, v: usize) -> (usize, bool) {
        // Two passes: find the root and the sign, then compress the path.
        let mut r = v;
        let mut s = false;
        while self.parent[r] as usize != r {
            s ^= self.neg[r];
            r = self.parent[r] as usize;
        }
        let mut x = v;
        let mut sx = s;
        while self.parent[x] as usize != x {
            let next = self.parent[x] as usize;
            let nsx = sx ^ self.neg[x];
            self.parent[x] = r as u32;
            self.neg[x] = sx;
            x = next;
            sx = nsx;
        }
        (r, s)
    }
}

fn signed(neg: bool, e: CExpr) -> CExpr {
    if neg {
        cexpr::neg(e)
    } else {
        e
    }
}

pub(crate) fn eliminate(dae: &FlatDae, is_state: &[bool], to_c: &dyn Fn(&Expr) -> CExpr) -> AliasResult {
    let n = dae.variables.len();
    let mut uf = Uf {
        parent: (0..n as u32).collect(),
        neg: vec![false; n],
        binding: vec![None; n],
    };
    let mut starts: Vec<VarStart> = dae
        .variables
        .iter()
        .map(|v| VarStart {
            value: v.start.as_ref().map(to_c),
            fixed: v.fixed,
        })
        .collect();
    // Where each root's start came from, for the conflict warning.
    let mut start_src: Vec<usize> = (0..n).collect();
    let mut warnings = Vec::new();
    let mut kept = Vec::new();
    let mut alias_eq = vec![usize::MAX; n];
    let rank = |v: usize, starts: &[VarStart]| -> (bool, bool, bool, bool, std::cmp::Reverse<usize>) {
        (
            is_state[v],
            dae.variables[v].irreducible,
            starts[v].fixed && starts[v].value.is_some(),
            starts[v].value.is_some(),
            std::cmp::Reverse(v),
        )
    };
    let mut buf = Vec::new();
    for (ei, eq) in dae.equations.iter().enumerate() {
        buf.clear();
        let ok = terms(&eq.lhs, 1.0, &mut buf).is_some() && terms(&eq.rhs, -1.0, &mut buf).is_some();
        let continuous = |v: VarId| dae.var(v).kind == VarKind::Continuous;
        let vars: Vec<(f64, VarId)> = buf
            .iter()
            .filter_map(|(s, t)| if let Term::Var(v) = t { Some((*s, *v)) } else { None })
            .collect();
        let all_cont = vars.iter().all(|(_, v)| continuous(*v));
        let distinct = vars.len() != 2 || vars[0].1 != vars[1].1;
        let mut used = false;
        if ok && all_cont && distinct && vars.len() == 2 && buf.len() == 2 {
            // s0*x + s1*y = 0, so x = (-s1/s0) * y.
            let (x, y) = (vars[0].1.index(), vars[1].1.index());
            let neg_xy = vars[0].0 == vars[1].0;
            let (rx, sx) = uf.find(x);
            let (ry, sy) = uf.find(y);
            // rx = sx*x = sx*(±y) = sx*(±)*sy*ry.
            let rel_neg = sx ^ neg_xy ^ sy;
            let both_states = is_state[rx] && is_state[ry];
            let both_bound = uf.binding[rx].is_some() && uf.binding[ry].is_some();
            let state_bound = (is_state[rx] && uf.binding[ry].is_some()) || (is_state[ry] && uf.binding[rx].is_some());
            if rx != ry && !both_states && !both_bound && !state_bound {
                let (root, child) = if rank(rx, &starts) >= rank(ry, &starts) {
                    (rx, ry)
                } else {
                    (ry, rx)
                };
                // Conflicting starts: both roots carry a start that differs.
                if let (Some(a), Some(b)) = (&starts[root].value, &starts[child].value) {
                    let b_signed = signed(rel_neg, b.clone());
                    let differ = match (a, &b_signed) {
                        (CExpr::Const(p), CExpr::Const(q)) => (p - q).abs() > 1e-12 * p.abs().max(q.abs()),
                        (p, q) => starts[root].fixed && starts[child].fixed && p != q,
                    };
                    if differ {
                        let (va, vb) = (&dae.variables[start_src[root]], &dae.variables[start_src[child]]);
                        warnings.push(
                            Diagnostic::warning(
                                codes::CONFLICTING_STARTS,
                                format!(
                                    "conflicting start values for aliases `{}` and `{}`; the start of `{}` is used",
                                    va.name, vb.name, dae.variables[root].name
                                ),
                                eq.span,
                            )
                            .with_label(va.span, format!("start of `{}`", va.name))
                            .with_label(vb.span, format!("start of `{}`", vb.name))
                            .with_help("give the start value on one of the aliased variables only"),
                        );
                    }
                }
                if starts[root].value.is_none() {
                    if let Some(b) = starts[child].value.clone() {
                        starts[root].value = Some(signed(rel_neg, b));
                        starts[root].fixed = starts[child].fixed;
                        start_src[root] = start_src[child];
                    }
                }
                if uf.binding[root].is_none() {
                    if let Some((b, e)) = uf.binding[child].take() {
                        uf.binding[root] = Some((signed(rel_neg, b), e));
                    }
                }
                uf.parent[child] = root as u32;
                uf.neg[child] = rel_neg;
                alias_eq[child] = ei;
                used = true;
            }
        } else if ok && all_cont && vars.len() == 1 && !buf.is_empty() {
            // s*x + rest = 0, so x = -s*rest.
            let (s, x) = vars[0];
            let (rx, sx) = uf.find(x.index());
            if !is_state[rx] && uf.binding[rx].is_none() {
                let mut rest = CExpr::Const(0.0);
                for (ts, t) in &buf {
                    if let Term::Value(v) = t {
                        // Collect `-s * ts * v`.
                        let term = signed((*ts * s) > 0.0, v.clone());
                        rest = cexpr::add(rest, term);
                    }
                }
                // rx = sx * x.
                uf.binding[rx] = Some((signed(sx, rest), ei));
                used = true;
            }
        }
        if !used {
            kept.push(ei);
        }
    }
    let mut map = vec![None; n];
    let mut aliases = Vec::new();
    for v in 0..n {
        if dae.variables[v].kind != VarKind::Continuous {
            continue;
        }
        let (r, s) = uf.find(v);
        let target = if let Some((b, e)) = &uf.binding[r] {
            let eq = if r == v { *e } else { alias_eq[v] };
            Some((AliasTarget::Value(signed(s, b.clone())), eq))
        } else if r != v {
            Some((
                AliasTarget::Var {
                    var: VarId(r as u32),
                    negated: s,
                },
                alias_eq[v],
            ))
        } else {
            None
        };
        if let Some((t, eq)) = target {
            map[v] = Some(t.clone());
            aliases.push(Alias {
                var: VarId(v as u32),
                target: t,
                equation: eq,
            });
        }
    }
    AliasResult {
        map,
        aliases,
        kept,
        starts,
        warnings,
    }
}
