//! Human-readable text of the flat DAE, for `--emit flat` and snapshots.
//! Stable: no ids, no addresses, one item per line, in declaration order.

use crate::{BinOp, EquationKind, Expr, FlatDae, UnOp, VarKind, WhenAction};
use std::fmt::{self, Write};

/// Formats a float so that it reads back to the same value and stays short.
pub fn fmt_f64(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e15 {
        format!("{v:.1}")
    } else {
        let s = format!("{v}");
        let e = format!("{v:e}");
        if e.len() < s.len() {
            e
        } else {
            s
        }
    }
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

/// Prints expressions with the names of a DAE.
pub struct ExprPrinter<'a> {
    pub dae: &'a FlatDae,
}

impl<'a> ExprPrinter<'a> {
    pub fn new(dae: &'a FlatDae) -> Self {
        ExprPrinter { dae }
    }

    pub fn to_string(&self, e: &Expr) -> String {
        let mut s = String::new();
        self.write(&mut s, e, 0).expect("writing to a String cannot fail");
        s
    }

    fn write(&self, w: &mut String, e: &Expr, outer: u8) -> fmt::Result {
        match e {
            Expr::Const(v) => {
                if *v < 0.0 && outer > 0 {
                    write!(w, "({})", fmt_f64(*v))
                } else {
                    write!(w, "{}", fmt_f64(*v))
                }
            }
            Expr::Var(v) => write!(w, "{}", self.dae.var(*v).name),
            Expr::Param(p) => write!(w, "{}", self.dae.param(*p).name),
            Expr::Time => write!(w, "time"),
            Expr::Initial => write!(w, "initial()"),
            Expr::Der(v) => write!(w, "der({})", self.dae.var(*v).name),
            Expr::Pre(v) => write!(w, "pre({})", self.dae.var(*v).name),
            Expr::Unary(UnOp::Neg, a) => {
                let p = 6;
                if outer > p {
                    w.push('(');
                }
                w.push('-');
                self.write(w, a, p)?;
                if outer > p {
                    w.push(')');
                }
                Ok(())
            }
            Expr::Unary(UnOp::Not, a) => {
                w.push_str("not ");
                self.write(w, a, 6)
            }
            Expr::Binary(op, a, b) => {
                let p = prec(*op);
                let paren = outer > p;
                if paren {
                    w.push('(');
                }
                // Left-associative operators need parentheses on the right
                // for equal precedence; `^` is right-associative.
                let (lp, rp) = if *op == BinOp::Pow { (p + 1, p) } else { (p, p + 1) };
                self.write(w, a, lp)?;
                write!(w, " {} ", op.symbol())?;
                self.write(w, b, rp)?;
                if paren {
                    w.push(')');
                }
                Ok(())
            }
            Expr::If(c, a, b) => {
                if outer > 0 {
                    w.push('(');
                }
                w.push_str("if ");
                self.write(w, c, 0)?;
                w.push_str(" then ");
                self.write(w, a, 0)?;
                w.push_str(" else ");
                self.write(w, b, 0)?;
                if outer > 0 {
                    w.push(')');
                }
                Ok(())
            }
            Expr::Call(f, args) => {
                write!(w, "{}(", f.name())?;
                self.args(w, args)?;
                w.push(')');
                Ok(())
            }
            Expr::Table(t, args) => {
                write!(w, "{}(", self.dae.tables[t.index()].name)?;
                self.args(w, args)?;
                w.push(')');
                Ok(())
            }
            Expr::External(x, args) => {
                write!(w, "{}(", self.dae.externals[x.index()])?;
                self.args(w, args)?;
                w.push(')');
                Ok(())
            }
            Expr::NoEvent(a) => {
                w.push_str("noEvent(");
                self.write(w, a, 0)?;
                w.push(')');
                Ok(())
            }
        }
    }

    fn args(&self, w: &mut String, args: &[Expr]) -> fmt::Result {
        for (i, a) in args.iter().enumerate() {
            if i > 0 {
                w.push_str(", ");
            }
            self.write(w, a, 0)?;
        }
        Ok(())
    }
}

impl fmt::Display for FlatDae {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = ExprPrinter::new(self);
        let (ne, nu) = self.balance();
        writeln!(f, "model {}  // {} equations, {} unknowns", self.name, ne, nu)?;
        if !self.parameters.is_empty() {
            writeln!(f, "parameters")?;
            for par in &self.parameters {
                let unit = if par.unit.text.is_empty() {
                    String::new()
                } else {
                    format!(" [{}]", par.unit.text)
                };
                writeln!(f, "  {}{} = {}", par.name, unit, p.to_string(&par.value))?;
            }
        }
        if !self.tables.is_empty() {
            writeln!(f, "tables")?;
            for t in &self.tables {
                let shape = match &t.data {
                    crate::TableData::OneD { x, .. } => format!("1-D, {} points", x.len()),
                    crate::TableData::TwoD { x, y, .. } => format!("2-D, {}x{} points", x.len(), y.len()),
                };
                writeln!(f, "  {} ({shape}, {:?})", t.name, t.interpolation)?;
            }
        }
        writeln!(f, "variables")?;
        for v in &self.variables {
            let kind = match v.kind {
                VarKind::Continuous => "",
                VarKind::Discrete => "discrete ",
            };
            let unit = if v.unit.text.is_empty() {
                String::new()
            } else {
                format!(" [{}]", v.unit.text)
            };
            let start = match &v.start {
                Some(s) => format!(" start {}{}", p.to_string(s), if v.fixed { " fixed" } else { "" }),
                None => String::new(),
            };
            let input = if v.input { "input " } else { "" };
            writeln!(f, "  {input}{kind}{}{unit}{start}", v.name)?;
        }
        writeln!(f, "equations")?;
        for e in self.equations.iter().filter(|e| e.kind != EquationKind::ConnectStream) {
            writeln!(f, "  {} = {}", p.to_string(&e.lhs), p.to_string(&e.rhs))?;
        }
        // Stream mixing gets a section of its own: its equations are generated by the
        // front end (docs/language.md, stream variables), not written by the user.
        let mut streams = self
            .equations
            .iter()
            .filter(|e| e.kind == EquationKind::ConnectStream)
            .peekable();
        if streams.peek().is_some() {
            writeln!(
                f,
                "stream mixing  // (D^2 sum w_j h_j + eps^3 sum h_j) / (D^3 + n eps^3), w_j = max(inflow_j, 0), D = sum w_j"
            )?;
            for e in streams {
                writeln!(f, "  {} = {}", p.to_string(&e.lhs), p.to_string(&e.rhs))?;
            }
        }
        if !self.whens.is_empty() {
            writeln!(f, "when")?;
            for wc in &self.whens {
                writeln!(f, "  when {}", p.to_string(&wc.condition))?;
                for a in &wc.actions {
                    match a {
                        WhenAction::Assign { var, value, .. } => {
                            writeln!(f, "    {} := {}", self.var(*var).name, p.to_string(value))?
                        }
                        WhenAction::Reinit { var, value, .. } => {
                            writeln!(f, "    reinit({}, {})", self.var(*var).name, p.to_string(value))?
                        }
                    }
                }
            }
        }
        Ok(())
    }
}
