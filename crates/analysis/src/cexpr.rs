//! Expressions of the causal model.
//!
//! A [`CExpr`] is a flat-DAE expression after alias substitution and event
//! extraction: relations that generate events are replaced by [`CExpr::Rel`]
//! (their boolean lives in `d`), and `abs`/`sign`/`min`/`max` outside
//! `noEvent` are rewritten into `if`s driven by such relations. What remains
//! of `noEvent` is implicit: a relation still present as [`CExpr::Bin`]
//! switches without an event.

use kirchhoff_dae::print::fmt_f64;
use kirchhoff_dae::{BinOp, Builtin, ExternalId, FlatDae, ParamId, TableId, VarId};
use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// An unknown of the continuous part: an algebraic variable or the
/// derivative of a state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Unknown {
    Var(VarId),
    Der(VarId),
}

impl Unknown {
    pub fn name(&self, dae: &FlatDae) -> String {
        match self {
            Unknown::Var(v) => dae.var(*v).name.clone(),
            Unknown::Der(v) => format!("der({})", dae.var(*v).name),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CExpr {
    Const(f64),
    Var(VarId),
    Param(ParamId),
    Time,
    Initial,
    Der(VarId),
    Pre(VarId),
    /// The boolean (0/1) of event relation `k` of [`crate::CausalModel::relations`].
    Rel(u32),
    Neg(Box<CExpr>),
    Not(Box<CExpr>),
    Bin(BinOp, Box<CExpr>, Box<CExpr>),
    If(Box<CExpr>, Box<CExpr>, Box<CExpr>),
    Call(Builtin, Vec<CExpr>),
    Table(TableId, Vec<CExpr>),
    External(ExternalId, Vec<CExpr>),
}

/// An event-generating relation `lhs op rhs` (op one of `< <= > >=`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Relation {
    pub op: BinOp,
    pub lhs: CExpr,
    pub rhs: CExpr,
}

impl CExpr {
    pub fn is_const(&self, v: f64) -> bool {
        matches!(self, CExpr::Const(c) if *c == v)
    }

    /// Calls `f` on every node, pre-order.
    pub fn visit<'a>(&'a self, f: &mut impl FnMut(&'a CExpr)) {
        f(self);
        match self {
            CExpr::Neg(a) | CExpr::Not(a) => a.visit(f),
            CExpr::Bin(_, a, b) => {
                a.visit(f);
                b.visit(f);
            }
            CExpr::If(c, a, b) => {
                c.visit(f);
                a.visit(f);
                b.visit(f);
            }
            CExpr::Call(_, args) | CExpr::Table(_, args) | CExpr::External(_, args) => {
                for a in args {
                    a.visit(f);
                }
            }
            _ => {}
        }
    }

    /// True if the unknown occurs in the expression.
    pub fn contains(&self, u: Unknown) -> bool {
        let mut found = false;
        self.visit(&mut |e| {
            found |= match (e, u) {
                (CExpr::Var(v), Unknown::Var(w)) => *v == w,
                (CExpr::Der(v), Unknown::Der(w)) => *v == w,
                _ => false,
            }
        });
        found
    }

    /// True if the expression is a plain `Var`/`Der` equal to the unknown.
    fn is_unknown(&self, u: Unknown) -> bool {
        match (self, u) {
            (CExpr::Var(v), Unknown::Var(w)) => *v == w,
            (CExpr::Der(v), Unknown::Der(w)) => *v == w,
            _ => false,
        }
    }
}

// Simplifying constructors: they fold constants and drop neutral elements so
// that solved assignments read like hand-written ones.

pub fn neg(a: CExpr) -> CExpr {
    match a {
        CExpr::Const(c) => CExpr::Const(-c),
        CExpr::Neg(x) => *x,
        a => CExpr::Neg(Box::new(a)),
    }
}

pub fn add(a: CExpr, b: CExpr) -> CExpr {
    match (a, b) {
        (CExpr::Const(x), CExpr::Const(y)) => CExpr::Const(x + y),
        (a, b) if b.is_const(0.0) => a,
        (a, b) if a.is_const(0.0) => b,
        (a, CExpr::Neg(b)) => CExpr::Bin(BinOp::Sub, Box::new(a), b),
        (a, b) => CExpr::Bin(BinOp::Add, Box::new(a), Box::new(b)),
    }
}

pub fn sub(a: CExpr, b: CExpr) -> CExpr {
    match (a, b) {
        (CExpr::Const(x), CExpr::Const(y)) => CExpr::Const(x - y),
        (a, b) if b.is_const(0.0) => a,
        (a, b) if a.is_const(0.0) => neg(b),
        (a, CExpr::Neg(b)) => add(a, *b),
        (a, b) => CExpr::Bin(BinOp::Sub, Box::new(a), Box::new(b)),
    }
}

pub fn mul(a: CExpr, b: CExpr) -> CExpr {
    match (a, b) {
        (CExpr::Const(x), CExpr::Const(y)) => CExpr::Const(x * y),
        (a, b) if a.is_const(0.0) || b.is_const(0.0) => CExpr::Const(0.0),
        (a, b) if a.is_const(1.0) => b,
        (a, b) if b.is_const(1.0) => a,
        (a, b) if a.is_const(-1.0) => neg(b),
        (a, b) if b.is_const(-1.0) => neg(a),
        (a, b) => CExpr::Bin(BinOp::Mul, Box::new(a), Box::new(b)),
    }
}

pub fn div(a: CExpr, b: CExpr) -> CExpr {
    match (a, b) {
        (a, b) if b.is_const(1.0) => a,
        (a, b) if b.is_const(-1.0) => neg(a),
        (a, _) if a.is_const(0.0) => CExpr::Const(0.0),
        (CExpr::Neg(a), b) => neg(div(*a, b)),
        (a, b) => CExpr::Bin(BinOp::Div, Box::new(a), Box::new(b)),
    }
}

fn if_(c: CExpr, a: CExpr, b: CExpr) -> CExpr {
    if a == b {
        a
    } else {
        CExpr::If(Box::new(c), Box::new(a), Box::new(b))
    }
}

/// `e = a * u + b` with `a`, `b` free of `u`.
struct Lin {
    a: CExpr,
    b: CExpr,
}

fn linear(e: &CExpr, u: Unknown) -> Option<Lin> {
    if e.is_unknown(u) {
        return Some(Lin {
            a: CExpr::Const(1.0),
            b: CExpr::Const(0.0),
        });
    }
    if !e.contains(u) {
        return Some(Lin {
            a: CExpr::Const(0.0),
            b: e.clone(),
        });
    }
    match e {
        CExpr::Neg(x) => {
            let l = linear(x, u)?;
            Some(Lin {
                a: neg(l.a),
                b: neg(l.b),
            })
        }
        CExpr::Bin(BinOp::Add, x, y) => {
            let (l, r) = (linear(x, u)?, linear(y, u)?);
            Some(Lin {
                a: add(l.a, r.a),
                b: add(l.b, r.b),
            })
        }
        CExpr::Bin(BinOp::Sub, x, y) => {
            let (l, r) = (linear(x, u)?, linear(y, u)?);
            Some(Lin {
                a: sub(l.a, r.a),
                b: sub(l.b, r.b),
            })
        }
        CExpr::Bin(BinOp::Mul, x, y) => {
            if x.contains(u) && y.contains(u) {
                return None;
            }
            if x.contains(u) {
                let l = linear(x, u)?;
                Some(Lin {
                    a: mul(l.a, (**y).clone()),
                    b: mul(l.b, (**y).clone()),
                })
            } else {
                let l = linear(y, u)?;
                Some(Lin {
                    a: mul((**x).clone(), l.a),
                    b: mul((**x).clone(), l.b),
                })
            }
        }
        CExpr::Bin(BinOp::Div, x, y) => {
            if y.contains(u) {
                return None;
            }
            let l = linear(x, u)?;
            Some(Lin {
                a: div(l.a, (**y).clone()),
                b: div(l.b, (**y).clone()),
            })
        }
        CExpr::If(c, x, y) => {
            if c.contains(u) {
                return None;
            }
            let (l, r) = (linear(x, u)?, linear(y, u)?);
            Some(Lin {
                a: if_((**c).clone(), l.a, r.a),
                b: if_((**c).clone(), l.b, r.b),
            })
        }
        _ => None,
    }
}

/// The time derivative of an expression (for index reduction). `leaf`
/// gives the derivative of a variable, of a derivative or of a `pre()`
/// value, or `None` where there is none. On failure the error is the
/// sub-expression that cannot be differentiated: a table, an external
/// function, or a leaf without a derivative.
pub fn time_derivative(e: &CExpr, leaf: &mut dyn FnMut(&CExpr) -> Option<CExpr>) -> Result<CExpr, CExpr> {
    let b = |x: &CExpr| Box::new(x.clone());
    let call = |f: Builtin, x: &CExpr| CExpr::Call(f, vec![x.clone()]);
    let sq = |x: &CExpr| CExpr::Bin(BinOp::Pow, Box::new(x.clone()), Box::new(CExpr::Const(2.0)));
    Ok(match e {
        CExpr::Const(_) | CExpr::Param(_) | CExpr::Initial | CExpr::Rel(_) | CExpr::Not(_) => CExpr::Const(0.0),
        CExpr::Time => CExpr::Const(1.0),
        CExpr::Var(_) | CExpr::Der(_) | CExpr::Pre(_) => return leaf(e).ok_or_else(|| e.clone()),
        CExpr::Neg(a) => neg(time_derivative(a, leaf)?),
        CExpr::Bin(op, x, y) => match op {
            BinOp::Add => add(time_derivative(x, leaf)?, time_derivative(y, leaf)?),
            BinOp::Sub => sub(time_derivative(x, leaf)?, time_derivative(y, leaf)?),
            BinOp::Mul => {
                let (dx, dy) = (time_derivative(x, leaf)?, time_derivative(y, leaf)?);
                add(mul(dx, (**y).clone()), mul((**x).clone(), dy))
            }
            BinOp::Div => {
                let (dx, dy) = (time_derivative(x, leaf)?, time_derivative(y, leaf)?);
                let num = sub(mul(dx, (**y).clone()), mul((**x).clone(), dy));
                div(num, sq(y))
            }
            BinOp::Pow => pow_derivative(x, y, leaf)?,
            // Relations and logic are piecewise constant.
            _ => CExpr::Const(0.0),
        },
        CExpr::If(c, x, y) => if_((**c).clone(), time_derivative(x, leaf)?, time_derivative(y, leaf)?),
        CExpr::Call(f, args) if args.len() == 1 => {
            let a = &args[0];
            let da = time_derivative(a, leaf)?;
            let one = CExpr::Const(1.0);
            let outer = match f {
                Builtin::Exp => call(Builtin::Exp, a),
                Builtin::Log => div(one, a.clone()),
                Builtin::Log10 => div(one, mul(a.clone(), CExpr::Const(std::f64::consts::LN_10))),
                Builtin::Sqrt => div(CExpr::Const(0.5), call(Builtin::Sqrt, a)),
                Builtin::Sin => call(Builtin::Cos, a),
                Builtin::Cos => neg(call(Builtin::Sin, a)),
                Builtin::Tan => div(one, sq(&call(Builtin::Cos, a))),
                Builtin::Tanh => sub(one, sq(&call(Builtin::Tanh, a))),
                Builtin::Sinh => call(Builtin::Cosh, a),
                Builtin::Cosh => call(Builtin::Sinh, a),
                Builtin::Atan => div(one, add(CExpr::Const(1.0), sq(a))),
                Builtin::Asin => div(one, call(Builtin::Sqrt, &sub(CExpr::Const(1.0), sq(a)))),
                Builtin::Acos => neg(div(one, call(Builtin::Sqrt, &sub(CExpr::Const(1.0), sq(a))))),
                Builtin::Abs => call(Builtin::Sign, a),
                Builtin::Sign | Builtin::Floor | Builtin::Ceil => CExpr::Const(0.0),
                _ => return Err(e.clone()),
            };
            mul(outer, da)
        }
        CExpr::Call(f, args) if args.len() == 2 => {
            let (x, y) = (&args[0], &args[1]);
            match f {
                // The branch is chosen without an event, as `min`/`max` inside `noEvent` are.
                Builtin::Min | Builtin::Max => {
                    let op = if *f == Builtin::Min { BinOp::Le } else { BinOp::Ge };
                    let c = CExpr::Bin(op, b(x), b(y));
                    if_(c, time_derivative(x, leaf)?, time_derivative(y, leaf)?)
                }
                // d/dt atan2(x, y) = (y dx - x dy) / (x^2 + y^2).
                Builtin::Atan2 => {
                    let (dx, dy) = (time_derivative(x, leaf)?, time_derivative(y, leaf)?);
                    div(sub(mul(y.clone(), dx), mul(x.clone(), dy)), add(sq(x), sq(y)))
                }
                Builtin::Pow => pow_derivative(x, y, leaf)?,
                _ => return Err(e.clone()),
            }
        }
        CExpr::Call(..) | CExpr::Table(..) | CExpr::External(..) => return Err(e.clone()),
    })
}

/// d/dt x^y: `y x^(y-1) dx` for a constant exponent, else
/// `x^y (dy log(x) + y dx / x)`.
fn pow_derivative(x: &CExpr, y: &CExpr, leaf: &mut dyn FnMut(&CExpr) -> Option<CExpr>) -> Result<CExpr, CExpr> {
    let dx = time_derivative(x, leaf)?;
    let dy = time_derivative(y, leaf)?;
    let p = |a: CExpr, b: CExpr| CExpr::Bin(BinOp::Pow, Box::new(a), Box::new(b));
    if dy.is_const(0.0) {
        return Ok(match y {
            CExpr::Const(c) if *c == 1.0 => dx,
            CExpr::Const(c) if *c == 2.0 => mul(mul(CExpr::Const(2.0), x.clone()), dx),
            _ => {
                let e1 = p(x.clone(), sub(y.clone(), CExpr::Const(1.0)));
                mul(mul(y.clone(), e1), dx)
            }
        });
    }
    let inner = add(
        mul(dy, CExpr::Call(Builtin::Log, vec![x.clone()])),
        div(mul(y.clone(), dx), x.clone()),
    );
    Ok(mul(p(x.clone(), y.clone()), inner))
}

/// The coefficient of `u` in `lhs - rhs` if `u` occurs linearly.
pub fn coefficient(lhs: &CExpr, rhs: &CExpr, u: Unknown) -> Option<CExpr> {
    let (l, r) = (linear(lhs, u)?, linear(rhs, u)?);
    Some(sub(l.a, r.a))
}

/// True if `a` cannot vanish: a nonzero constant; an expression of
/// constants and parameters only (their values are the modeller's, as in
/// `C * der(T)`); a product, quotient or power whose factors (numerators)
/// cannot vanish; `exp` and `cosh` of anything; a variable that `bounded`
/// declares away from zero (a `min` above or a `max` below it); an `if`
/// whose branches cannot vanish. Anything else, a flow or a temperature
/// difference, may pass through zero.
pub fn nonvanishing(a: &CExpr, bounded: &dyn Fn(VarId) -> bool) -> bool {
    let rec = |x: &CExpr| nonvanishing(x, bounded);
    match a {
        CExpr::Const(c) => *c != 0.0,
        CExpr::Var(v) => bounded(*v),
        CExpr::Param(_) => true,
        CExpr::Neg(x) => rec(x),
        CExpr::Bin(BinOp::Mul, x, y) => rec(x) && rec(y),
        CExpr::Bin(BinOp::Div | BinOp::Pow, x, _) => rec(x),
        CExpr::Call(Builtin::Exp | Builtin::Cosh, _) => true,
        CExpr::If(_, x, y) => rec(x) && rec(y),
        e => {
            let mut params_only = true;
            e.visit(&mut |x| {
                params_only &= matches!(x, CExpr::Const(_) | CExpr::Param(_) | CExpr::Neg(_) | CExpr::Call(..))
                    || matches!(
                        x,
                        CExpr::Bin(BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div | BinOp::Pow, ..)
                    );
            });
            params_only
        }
    }
}

/// Solves `lhs = rhs` for `u` if `u` occurs linearly with a coefficient that
/// cannot vanish ([`nonvanishing`]); otherwise the equation stays a residual
/// that Newton's method solves, which never divides by zero.
pub fn solve_for(lhs: &CExpr, rhs: &CExpr, u: Unknown, bounded: &dyn Fn(VarId) -> bool) -> Option<CExpr> {
    let (l, r) = (linear(lhs, u)?, linear(rhs, u)?);
    let a = sub(l.a, r.a);
    if a.is_const(0.0) || !nonvanishing(&a, bounded) {
        return None;
    }
    // a*u + b = 0 with b = l.b - r.b, so u = (r.b - l.b) / a.
    let num = sub(r.b, l.b);
    Some(div(num, a))
}

fn prec(op: BinOp) -> u8 {
    match op {
        BinOp::Or => 1,
        BinOp::And => 2,
        BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne => 3,
        BinOp::Add | BinOp::Sub => 4,
        BinOp::Mul | BinOp::Div => 5,
        BinOp::Pow => 7,
    }
}

/// Prints causal expressions with the names of the DAE. Event relations are
/// printed as the relation they stand for; relations without events (from
/// `noEvent`) are wrapped in `noEvent(...)` to tell them apart.
pub struct Printer<'a> {
    pub dae: &'a FlatDae,
    pub relations: &'a [Relation],
}

impl<'a> Printer<'a> {
    pub fn print(&self, e: &CExpr) -> String {
        let mut s = String::new();
        self.write(&mut s, e, 0);
        s
    }

    fn write(&self, w: &mut String, e: &CExpr, outer: u8) {
        match e {
            CExpr::Const(v) => {
                if *v < 0.0 && outer > 0 {
                    let _ = write!(w, "({})", fmt_f64(*v));
                } else {
                    w.push_str(&fmt_f64(*v));
                }
            }
            CExpr::Var(v) => w.push_str(&self.dae.var(*v).name),
            CExpr::Param(p) => w.push_str(&self.dae.param(*p).name),
            CExpr::Time => w.push_str("time"),
            CExpr::Initial => w.push_str("initial()"),
            CExpr::Der(v) => {
                let _ = write!(w, "der({})", self.dae.var(*v).name);
            }
            CExpr::Pre(v) => {
                let _ = write!(w, "pre({})", self.dae.var(*v).name);
            }
            CExpr::Rel(k) => match self.relations.get(*k as usize) {
                Some(r) => {
                    let p = prec(r.op);
                    if outer > p {
                        w.push('(');
                    }
                    self.write(w, &r.lhs, p);
                    let _ = write!(w, " {} ", r.op.symbol());
                    self.write(w, &r.rhs, p + 1);
                    if outer > p {
                        w.push(')');
                    }
                }
                None => {
                    let _ = write!(w, "rel#{k}");
                }
            },
            CExpr::Neg(a) => {
                if outer > 6 {
                    w.push('(');
                }
                w.push('-');
                self.write(w, a, 6);
                if outer > 6 {
                    w.push(')');
                }
            }
            CExpr::Not(a) => {
                w.push_str("not ");
                self.write(w, a, 6);
            }
            CExpr::Bin(op, a, b) => {
                let p = prec(*op);
                let no_event = matches!(op, BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge);
                if no_event {
                    w.push_str("noEvent(");
                }
                let paren = outer > p && !no_event;
                if paren {
                    w.push('(');
                }
                let (lp, rp) = if *op == BinOp::Pow { (p + 1, p) } else { (p, p + 1) };
                self.write(w, a, lp);
                let _ = write!(w, " {} ", op.symbol());
                self.write(w, b, rp);
                if paren {
                    w.push(')');
                }
                if no_event {
                    w.push(')');
                }
            }
            CExpr::If(c, a, b) => {
                if outer > 0 {
                    w.push('(');
                }
                w.push_str("if ");
                self.write(w, c, 0);
                w.push_str(" then ");
                self.write(w, a, 0);
                w.push_str(" else ");
                self.write(w, b, 0);
                if outer > 0 {
                    w.push(')');
                }
            }
            CExpr::Call(f, args) => {
                w.push_str(f.name());
                self.args(w, args);
            }
            CExpr::Table(t, args) => {
                w.push_str(&self.dae.tables[t.index()].name);
                self.args(w, args);
            }
            CExpr::External(x, args) => {
                w.push_str(&self.dae.externals[x.index()]);
                self.args(w, args);
            }
        }
    }

    fn args(&self, w: &mut String, args: &[CExpr]) {
        w.push('(');
        for (i, a) in args.iter().enumerate() {
            if i > 0 {
                w.push_str(", ");
            }
            self.write(w, a, 0);
        }
        w.push(')');
    }
}
