//! Expressions of the flat DAE.

use crate::{ExternalId, ParamId, TableId, VarId};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum UnOp {
    Neg,
    Not,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
    And,
    Or,
}

impl BinOp {
    pub fn is_relation(self) -> bool {
        matches!(
            self,
            BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne
        )
    }

    pub fn is_logical(self) -> bool {
        matches!(self, BinOp::And | BinOp::Or)
    }

    /// The operator on two values; relations and logic give 1 or 0, and a value is true when
    /// it is not 0.
    pub fn apply(self, a: f64, b: f64) -> f64 {
        let t = |c: bool| f64::from(c);
        match self {
            BinOp::Add => a + b,
            BinOp::Sub => a - b,
            BinOp::Mul => a * b,
            BinOp::Div => a / b,
            BinOp::Pow => a.powf(b),
            BinOp::Lt => t(a < b),
            BinOp::Le => t(a <= b),
            BinOp::Gt => t(a > b),
            BinOp::Ge => t(a >= b),
            BinOp::Eq => t(a == b),
            BinOp::Ne => t(a != b),
            BinOp::And => t(a != 0.0 && b != 0.0),
            BinOp::Or => t(a != 0.0 || b != 0.0),
        }
    }

    pub fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
            BinOp::Pow => "^",
            BinOp::Lt => "<",
            BinOp::Le => "<=",
            BinOp::Gt => ">",
            BinOp::Ge => ">=",
            BinOp::Eq => "==",
            BinOp::Ne => "<>",
            BinOp::And => "and",
            BinOp::Or => "or",
        }
    }
}

/// Built-in functions. All are scalar; `Min`/`Max` take two arguments,
/// `Pow` and `Atan2` two, the rest one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Builtin {
    Exp,
    Log,
    Log10,
    Sqrt,
    Abs,
    Sign,
    Min,
    Max,
    Sin,
    Cos,
    Tan,
    Tanh,
    Sinh,
    Cosh,
    Atan,
    Atan2,
    Asin,
    Acos,
    Pow,
    Floor,
    Ceil,
}

impl Builtin {
    pub const ALL: [Builtin; 21] = [
        Builtin::Exp,
        Builtin::Log,
        Builtin::Log10,
        Builtin::Sqrt,
        Builtin::Abs,
        Builtin::Sign,
        Builtin::Min,
        Builtin::Max,
        Builtin::Sin,
        Builtin::Cos,
        Builtin::Tan,
        Builtin::Tanh,
        Builtin::Sinh,
        Builtin::Cosh,
        Builtin::Atan,
        Builtin::Atan2,
        Builtin::Asin,
        Builtin::Acos,
        Builtin::Pow,
        Builtin::Floor,
        Builtin::Ceil,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Builtin::Exp => "exp",
            Builtin::Log => "log",
            Builtin::Log10 => "log10",
            Builtin::Sqrt => "sqrt",
            Builtin::Abs => "abs",
            Builtin::Sign => "sign",
            Builtin::Min => "min",
            Builtin::Max => "max",
            Builtin::Sin => "sin",
            Builtin::Cos => "cos",
            Builtin::Tan => "tan",
            Builtin::Tanh => "tanh",
            Builtin::Sinh => "sinh",
            Builtin::Cosh => "cosh",
            Builtin::Atan => "atan",
            Builtin::Atan2 => "atan2",
            Builtin::Asin => "asin",
            Builtin::Acos => "acos",
            Builtin::Pow => "pow",
            Builtin::Floor => "floor",
            Builtin::Ceil => "ceil",
        }
    }

    pub fn from_name(name: &str) -> Option<Builtin> {
        Builtin::ALL.iter().copied().find(|b| b.name() == name)
    }

    pub fn arity(self) -> usize {
        match self {
            Builtin::Min | Builtin::Max | Builtin::Atan2 | Builtin::Pow => 2,
            _ => 1,
        }
    }

    /// Functions whose value jumps (or whose branch switches) and so create
    /// events when used outside `noEvent`.
    pub fn is_discontinuous(self) -> bool {
        matches!(
            self,
            Builtin::Abs | Builtin::Sign | Builtin::Min | Builtin::Max | Builtin::Floor | Builtin::Ceil
        )
    }
}

/// A scalar expression. Booleans are represented as 0.0 / 1.0 where a value
/// is needed; relations and logical operators yield booleans.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Expr {
    Const(f64),
    /// Value of a continuous or discrete variable.
    Var(VarId),
    Param(ParamId),
    Time,
    /// Time derivative of a continuous variable.
    Der(VarId),
    /// Value of a discrete variable (or a continuous one) just before the
    /// current event; outside events the same as the value.
    Pre(VarId),
    /// True only during initialisation.
    Initial,
    Unary(UnOp, Box<Expr>),
    Binary(BinOp, Box<Expr>, Box<Expr>),
    If(Box<Expr>, Box<Expr>, Box<Expr>),
    Call(Builtin, Vec<Expr>),
    /// Table lookup; the arguments are the table's coordinates.
    Table(TableId, Vec<Expr>),
    /// A function provided by a Rust library (refrigerant properties, say).
    External(ExternalId, Vec<Expr>),
    /// The inner relations switch without creating events.
    NoEvent(Box<Expr>),
}

impl Expr {
    pub fn constant(v: f64) -> Expr {
        Expr::Const(v)
    }

    pub fn binary(op: BinOp, a: Expr, b: Expr) -> Expr {
        Expr::Binary(op, Box::new(a), Box::new(b))
    }

    pub fn neg(a: Expr) -> Expr {
        Expr::Unary(UnOp::Neg, Box::new(a))
    }

    /// Calls `f` on every sub-expression, this one first (pre-order).
    pub fn visit<'a>(&'a self, f: &mut impl FnMut(&'a Expr)) {
        f(self);
        match self {
            Expr::Const(_)
            | Expr::Var(_)
            | Expr::Param(_)
            | Expr::Time
            | Expr::Der(_)
            | Expr::Pre(_)
            | Expr::Initial => {}
            Expr::Unary(_, a) | Expr::NoEvent(a) => a.visit(f),
            Expr::Binary(_, a, b) => {
                a.visit(f);
                b.visit(f);
            }
            Expr::If(c, a, b) => {
                c.visit(f);
                a.visit(f);
                b.visit(f);
            }
            Expr::Call(_, args) | Expr::Table(_, args) | Expr::External(_, args) => {
                for a in args {
                    a.visit(f);
                }
            }
        }
    }

    /// Rebuilds the expression bottom-up, letting `f` replace any node after
    /// its children have been rebuilt.
    pub fn map(self, f: &mut impl FnMut(Expr) -> Expr) -> Expr {
        let e = match self {
            Expr::Unary(op, a) => Expr::Unary(op, Box::new(a.map(f))),
            Expr::NoEvent(a) => Expr::NoEvent(Box::new(a.map(f))),
            Expr::Binary(op, a, b) => Expr::Binary(op, Box::new(a.map(f)), Box::new(b.map(f))),
            Expr::If(c, a, b) => Expr::If(Box::new(c.map(f)), Box::new(a.map(f)), Box::new(b.map(f))),
            Expr::Call(b, args) => Expr::Call(b, args.into_iter().map(|a| a.map(f)).collect()),
            Expr::Table(t, args) => Expr::Table(t, args.into_iter().map(|a| a.map(f)).collect()),
            Expr::External(x, args) => Expr::External(x, args.into_iter().map(|a| a.map(f)).collect()),
            leaf => leaf,
        };
        f(e)
    }

    /// Variables whose value the expression reads (not through `der` or `pre`).
    pub fn vars(&self, out: &mut Vec<crate::VarId>) {
        self.visit(&mut |e| {
            if let Expr::Var(v) = e {
                out.push(*v);
            }
        });
    }

    /// True if the expression contains `der()` anywhere.
    pub fn has_der(&self) -> bool {
        let mut found = false;
        self.visit(&mut |e| found |= matches!(e, Expr::Der(_)));
        found
    }
}
