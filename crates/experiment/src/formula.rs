//! KPI and cost expressions: the model language's expression syntax over the values a run
//! measures, the experiment's constants and the run's metadata, with SI dimensions checked.
//!
//! A formula refers to model variables only through `start(x)`, `final(x)`, `change(x)`
//! (`final(x) − start(x)`), `peak(x)` and `trough(x)` (the greatest and least value, over the
//! output rows and the integrator's accepted steps), evaluated over the run or the DP stage it
//! scores. Integrals are
//! quadrature states of the model (`der(E) = P`), so `change(E)` is ∫P dt as accurate as the
//! integration. Bare names are the experiment's `[constants]` or run metadata: `duration` (s),
//! `t0`, `t_end` (s), `repeat` and `ambient` (K).

use kirchhoff_dae::{BinOp, Diagnostic, Dimension, Span, UnOp};
use kirchhoff_syntax::expr::{parse_expr, Ast, AstKind, StrPos};
use serde::{Deserialize, Serialize};

use crate::codes;

/// Which value of a measured variable a formula reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Access {
    Start,
    Final,
    Change,
    /// The greatest value over the run or stage.
    Peak,
    /// The least value over the run or stage.
    Trough,
}

/// Run metadata a formula can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Meta {
    Duration,
    T0,
    TEnd,
    Repeat,
    Ambient,
}

const META: &[(&str, Meta)] = &[
    ("duration", Meta::Duration),
    ("t0", Meta::T0),
    ("t_end", Meta::TEnd),
    ("repeat", Meta::Repeat),
    ("ambient", Meta::Ambient),
];

/// Functions a formula may call (besides `start`, `final`, `change`).
const FUNCTIONS: &[&str] = &[
    "abs", "sqrt", "exp", "log", "min", "max", "start", "final", "change", "peak", "trough",
];

/// A compiled expression node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Node {
    Num(f64),
    /// An experiment constant, by index into [`Constants`].
    Const(usize),
    Meta(Meta),
    /// A measured variable, by index into the experiment's measured list.
    Var(Access, usize),
    Neg(Box<Node>),
    Not(Box<Node>),
    Bin(BinOp, Box<Node>, Box<Node>),
    Call(String, Vec<Node>),
    If(Box<Node>, Box<Node>, Box<Node>),
}

/// One expression with its text, place and SI dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Formula {
    pub text: String,
    #[serde(skip, default = "crate::schema::dummy_span")]
    pub span: Span,
    pub node: Node,
    /// The variable names it reads with their places (for binding diagnostics).
    #[serde(skip)]
    pub var_spans: Vec<(usize, Span)>,
}

/// The experiment's named constants in SI with their dimensions.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Constants {
    pub names: Vec<String>,
    pub values: Vec<f64>,
    pub dims: Vec<Dimension>,
}

impl Constants {
    /// Appends `other`'s constants after these.
    pub fn extend(&mut self, other: Constants) {
        self.names.extend(other.names);
        self.values.extend(other.values);
        self.dims.extend(other.dims);
    }
}

/// What one evaluation reads.
pub struct Env<'a> {
    pub start: &'a [f64],
    pub end: &'a [f64],
    /// Least and greatest values over the run (empty when no formula reads them).
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    pub consts: &'a [f64],
    pub duration: f64,
    pub t0: f64,
    pub t_end: f64,
    pub repeat: f64,
    pub ambient: f64,
}

/// Parses `text` (a TOML string at `pos`) into a formula; variable names are appended to
/// `measured` (deduplicated) and referred to by index.
pub fn parse(
    text: &str,
    pos: &StrPos,
    consts: &Constants,
    measured: &mut Vec<String>,
    diags: &mut Vec<Diagnostic>,
) -> Option<Formula> {
    parse_in(text, pos, consts, measured, diags, false)
}

/// Parses the condition of a rule (`strategy = "rule"`): as [`parse`], but a bare name that
/// is no constant or metadata is a model variable's value at the sample instant (its `final`
/// over the sample period just simulated), and `time` is that instant.
pub fn parse_condition(
    text: &str,
    pos: &StrPos,
    consts: &Constants,
    measured: &mut Vec<String>,
    diags: &mut Vec<Diagnostic>,
) -> Option<Formula> {
    parse_in(text, pos, consts, measured, diags, true)
}

fn parse_in(
    text: &str,
    pos: &StrPos,
    consts: &Constants,
    measured: &mut Vec<String>,
    diags: &mut Vec<Diagnostic>,
    bare: bool,
) -> Option<Formula> {
    let ast = match parse_expr(text, pos) {
        Ok(a) => a,
        Err(d) => {
            diags.push(d);
            return None;
        }
    };
    let mut var_spans = Vec::new();
    let n0 = diags.len();
    let node = lower(&ast, consts, measured, &mut var_spans, diags, bare);
    (diags.len() == n0).then(|| Formula {
        text: text.to_string(),
        span: pos.whole,
        node: node.expect("no diagnostic means a node"),
        var_spans,
    })
}

fn bad(diags: &mut Vec<Diagnostic>, msg: String, span: Span, help: Option<String>) -> Option<Node> {
    let mut d = Diagnostic::error(codes::BAD_FORMULA, msg, span);
    d.help = help;
    diags.push(d);
    None
}

fn lower(
    a: &Ast,
    consts: &Constants,
    measured: &mut Vec<String>,
    vars: &mut Vec<(usize, Span)>,
    diags: &mut Vec<Diagnostic>,
    bare: bool,
) -> Option<Node> {
    let mut rec = |a: &Ast, d: &mut Vec<Diagnostic>| lower(a, consts, measured, vars, d, bare);
    Some(match &a.kind {
        AstKind::Num(v) => Node::Num(*v),
        AstKind::Time if bare => Node::Meta(Meta::TEnd),
        AstKind::Time => {
            return bad(
                diags,
                "`time` has no single value over a run".into(),
                a.span,
                Some("use `t0`, `t_end` or `duration`".into()),
            )
        }
        AstKind::Name(n) => {
            let name = n.text();
            if let Some(i) = consts.names.iter().position(|c| *c == name) {
                Node::Const(i)
            } else if let Some((_, m)) = META.iter().find(|(k, _)| *k == name) {
                Node::Meta(*m)
            } else if bare {
                let i = measure(measured, name);
                vars.push((i, n.span));
                Node::Var(Access::Final, i)
            } else {
                let mut options: Vec<&str> = consts.names.iter().map(|s| s.as_str()).collect();
                options.extend(META.iter().map(|(k, _)| *k));
                let help = kirchhoff_syntax::doc::suggest(&name, options.iter().copied()).unwrap_or_else(|| {
                    format!("a model variable is read as `start({name})`, `final({name})`, `change({name})`, `peak({name})` or `trough({name})`; other names are [constants] or run metadata (duration, t0, t_end, repeat, ambient)")
                });
                return bad(diags, format!("unknown name `{name}`"), n.span, Some(help));
            }
        }
        AstKind::Unary(UnOp::Neg, x) => Node::Neg(Box::new(rec(x, diags)?)),
        AstKind::Unary(UnOp::Not, x) => Node::Not(Box::new(rec(x, diags)?)),
        AstKind::Binary(op, x, y) => {
            let l = rec(x, diags);
            let r = rec(y, diags);
            Node::Bin(*op, Box::new(l?), Box::new(r?))
        }
        AstKind::If(c, x, y) => {
            let c = rec(c, diags);
            let l = rec(x, diags);
            let r = rec(y, diags);
            Node::If(Box::new(c?), Box::new(l?), Box::new(r?))
        }
        AstKind::Call(f, args) => {
            let access = match f.name.as_str() {
                "start" => Some(Access::Start),
                "final" => Some(Access::Final),
                "change" => Some(Access::Change),
                "peak" => Some(Access::Peak),
                "trough" => Some(Access::Trough),
                _ => None,
            };
            if let Some(access) = access {
                let [arg] = args.as_slice() else {
                    return bad(
                        diags,
                        format!("`{}` takes one model variable", f.name),
                        a.span,
                        Some(format!("write `{}(batt.T)`", f.name)),
                    );
                };
                let AstKind::Name(n) = &arg.kind else {
                    return bad(
                        diags,
                        format!("`{}` takes a model variable's name, not an expression", f.name),
                        arg.span,
                        None,
                    );
                };
                let i = measure(measured, n.text());
                vars.push((i, n.span));
                return Some(Node::Var(access, i));
            }
            let arity = match f.name.as_str() {
                "abs" | "sqrt" | "exp" | "log" => 1,
                "min" | "max" => 2,
                _ => {
                    let help = kirchhoff_syntax::doc::suggest(&f.name, FUNCTIONS.iter().copied())
                        .unwrap_or_else(|| format!("functions: {}", FUNCTIONS.join(", ")));
                    return bad(diags, format!("unknown function `{}`", f.name), f.span, Some(help));
                }
            };
            if args.len() != arity {
                return bad(
                    diags,
                    format!("`{}` takes {arity} argument(s), got {}", f.name, args.len()),
                    a.span,
                    None,
                );
            }
            let mut out = Vec::new();
            for x in args {
                out.push(rec(x, diags));
            }
            Node::Call(f.name.clone(), out.into_iter().collect::<Option<_>>()?)
        }
    })
}

/// The index of `name` in the measured list, appended if it is not there yet.
fn measure(measured: &mut Vec<String>, name: String) -> usize {
    match measured.iter().position(|m| *m == name) {
        Some(i) => i,
        None => {
            measured.push(name);
            measured.len() - 1
        }
    }
}

/// Why a formula's dimensions do not agree.
#[derive(Debug, Clone, PartialEq)]
pub struct DimError {
    pub message: String,
}

use kirchhoff_syntax::units::dimension_text as dim_text;

/// The SI dimension of `node`, given the dimensions of the measured variables and constants.
pub fn dimension(node: &Node, vars: &[Dimension], consts: &Constants) -> Result<Dimension, DimError> {
    let err = |m: String| Err(DimError { message: m });
    let same = |a: Dimension, b: Dimension, what: &str| -> Result<Dimension, DimError> {
        if a == b {
            Ok(a)
        } else {
            err(format!("{what} mixes {} and {}", dim_text(a), dim_text(b)))
        }
    };
    Ok(match node {
        Node::Num(_) => Dimension::NONE,
        Node::Const(i) => consts.dims[*i],
        Node::Meta(Meta::Duration | Meta::T0 | Meta::TEnd) => Dimension::TIME,
        Node::Meta(Meta::Repeat) => Dimension::NONE,
        Node::Meta(Meta::Ambient) => Dimension::TEMPERATURE,
        Node::Var(_, i) => vars[*i],
        Node::Neg(x) => dimension(x, vars, consts)?,
        Node::Not(x) => {
            dimension(x, vars, consts)?;
            Dimension::NONE
        }
        Node::Bin(op, a, b) => {
            // A literal 0 fits any dimension only where the operands must agree.
            let (da, db) = if matches!(op, BinOp::Add | BinOp::Sub) || op.is_relation() {
                zero_fits(a, b, vars, consts)?
            } else {
                (dimension(a, vars, consts)?, dimension(b, vars, consts)?)
            };
            match op {
                BinOp::Add | BinOp::Sub => same(da, db, "a sum")?,
                BinOp::Mul => da.checked_mul(db).ok_or(DimError {
                    message: "a product's unit exponents overflow".into(),
                })?,
                BinOp::Div => da.checked_div(db).ok_or(DimError {
                    message: "a quotient's unit exponents overflow".into(),
                })?,
                BinOp::Pow => {
                    if !db.is_none() {
                        return err(format!("an exponent must be dimensionless, it is {}", dim_text(db)));
                    }
                    if da.is_none() {
                        Dimension::NONE
                    } else {
                        match &**b {
                            Node::Num(n) if n.fract() == 0.0 && n.abs() < 100.0 => {
                                da.checked_powi(*n as i32).ok_or(DimError {
                                    message: "a power's unit exponents overflow".into(),
                                })?
                            }
                            _ => {
                                return err(format!(
                                    "a quantity in {} can only be raised to an integer literal",
                                    dim_text(da)
                                ))
                            }
                        }
                    }
                }
                r if r.is_relation() => {
                    same(da, db, "a comparison")?;
                    Dimension::NONE
                }
                _ => Dimension::NONE,
            }
        }
        Node::Call(f, args) if args.len() == 2 => {
            let (da, db) = zero_fits(&args[0], &args[1], vars, consts)?;
            same(da, db, &format!("`{f}`"))?
        }
        Node::Call(f, args) => {
            let d: Vec<Dimension> = args
                .iter()
                .map(|a| dimension(a, vars, consts))
                .collect::<Result<_, _>>()?;
            match f.as_str() {
                "abs" => d[0],
                "sqrt" => d[0].pow_ratio(1, 2).ok_or(DimError {
                    message: format!("the square root of {} is not a unit", dim_text(d[0])),
                })?,
                "exp" | "log" => {
                    if !d[0].is_none() {
                        return err(format!(
                            "`{f}` needs a dimensionless argument, it is {}",
                            dim_text(d[0])
                        ));
                    }
                    Dimension::NONE
                }
                _ => same(d[0], d[1], &format!("`{f}`"))?,
            }
        }
        Node::If(c, a, b) => {
            dimension(c, vars, consts)?;
            let da = dimension(a, vars, consts)?;
            same(da, dimension(b, vars, consts)?, "an if-expression's branches")?
        }
    })
}

/// The dimensions of two operands that must agree, where a literal 0 takes the other's
/// dimension (`max(T_min - final(T), 0)` needs no `0 K`).
fn zero_fits(a: &Node, b: &Node, vars: &[Dimension], consts: &Constants) -> Result<(Dimension, Dimension), DimError> {
    let zero = |n: &Node| matches!(n, Node::Num(x) if *x == 0.0);
    let da = dimension(a, vars, consts)?;
    let db = dimension(b, vars, consts)?;
    Ok(match (zero(a), zero(b)) {
        (true, false) => (db, db),
        (false, true) => (da, da),
        _ => (da, db),
    })
}

fn truth(x: f64) -> bool {
    x != 0.0
}

/// Evaluates `node` in SI.
pub fn eval(node: &Node, env: &Env) -> f64 {
    match node {
        Node::Num(v) => *v,
        Node::Const(i) => env.consts[*i],
        Node::Meta(m) => match m {
            Meta::Duration => env.duration,
            Meta::T0 => env.t0,
            Meta::TEnd => env.t_end,
            Meta::Repeat => env.repeat,
            Meta::Ambient => env.ambient,
        },
        Node::Var(a, i) => match a {
            Access::Start => env.start[*i],
            Access::Final => env.end[*i],
            Access::Change => env.end[*i] - env.start[*i],
            Access::Peak => env.hi.get(*i).copied().unwrap_or(f64::NAN),
            Access::Trough => env.lo.get(*i).copied().unwrap_or(f64::NAN),
        },
        Node::Neg(x) => -eval(x, env),
        Node::Not(x) => (!truth(eval(x, env))) as u8 as f64,
        Node::Bin(op, a, b) => op.apply(eval(a, env), eval(b, env)),
        Node::Call(f, args) => {
            let x = eval(&args[0], env);
            match f.as_str() {
                "abs" => x.abs(),
                "sqrt" => x.sqrt(),
                "exp" => x.exp(),
                "log" => x.ln(),
                "min" => x.min(eval(&args[1], env)),
                _ => x.max(eval(&args[1], env)),
            }
        }
        Node::If(c, a, b) => {
            if truth(eval(c, env)) {
                eval(a, env)
            } else {
                eval(b, env)
            }
        }
    }
}

/// Whether a formula reads `peak` or `trough` of a variable (the run must track extremes).
pub fn reads_extremes(node: &Node) -> bool {
    match node {
        Node::Var(a, _) => matches!(a, Access::Peak | Access::Trough),
        Node::Neg(x) | Node::Not(x) => reads_extremes(x),
        Node::Bin(_, a, b) => reads_extremes(a) || reads_extremes(b),
        Node::Call(_, args) => args.iter().any(reads_extremes),
        Node::If(c, a, b) => reads_extremes(c) || reads_extremes(a) || reads_extremes(b),
        _ => false,
    }
}
