//! Test support: build a [`FlatDae`] from short equation strings.
//!
//! ```
//! use kirchhoff_analysis::testing::DaeBuilder;
//! let mut b = DaeBuilder::new("m");
//! b.param("C", 2.0);
//! b.state("T", 300.0);
//! b.var("Q");
//! b.eq("C * der(T) = Q");
//! b.eq("Q = 10 - T");
//! let dae = b.build();
//! assert_eq!(dae.equations.len(), 2);
//! ```
//!
//! The parser knows `+ - * / ^`, relations, `and or not`, `if then else`,
//! `der pre noEvent initial() time`, the built-in functions, tables by name
//! and externals (any other called name is registered as an external).
//! Malformed text panics: this is for tests only.

use kirchhoff_dae::{
    BinOp, Builtin, Dimension, Equation, EquationKind, Expr, ExternalId, Extrapolation, FlatDae, Interpolation, Origin,
    ParamId, Span, Table, TableData, TableId, UnOp, Unit, VarId, VarKind, Variable, WhenAction, WhenClause,
};

pub struct DaeBuilder {
    pub dae: FlatDae,
    next_span: u32,
    // Name lookups, so that building large test models stays linear.
    var_names: std::collections::HashMap<String, VarId>,
    param_names: std::collections::HashMap<String, ParamId>,
}

impl DaeBuilder {
    pub fn new(name: &str) -> Self {
        DaeBuilder {
            dae: FlatDae {
                name: name.to_string(),
                ..FlatDae::default()
            },
            next_span: 0,
            var_names: Default::default(),
            param_names: Default::default(),
        }
    }

    fn span(&mut self) -> Span {
        self.next_span += 1;
        Span::new(0, self.next_span * 10, self.next_span * 10 + 5)
    }

    fn add_var(&mut self, name: &str, kind: VarKind, start: Option<Expr>, fixed: bool) -> VarId {
        let span = self.span();
        self.dae.variables.push(Variable {
            name: name.to_string(),
            kind,
            unit: Unit::dimensionless(),
            start,
            fixed,
            irreducible: false,
            state_select: Default::default(),
            nominal: None,
            min: None,
            max: None,
            input: false,
            doc: String::new(),
            span,
        });
        let id = VarId(self.dae.variables.len() as u32 - 1);
        self.var_names.insert(name.to_string(), id);
        id
    }

    fn find_var(&self, name: &str) -> Option<VarId> {
        self.var_names.get(name).copied().or_else(|| self.dae.var_by_name(name))
    }

    fn find_param(&self, name: &str) -> Option<ParamId> {
        self.param_names
            .get(name)
            .copied()
            .or_else(|| self.dae.param_by_name(name))
    }

    /// A continuous variable without start value.
    pub fn var(&mut self, name: &str) -> VarId {
        self.add_var(name, VarKind::Continuous, None, false)
    }

    /// A continuous variable with a start value (fixed: an initial condition
    /// if it turns out to be a state).
    pub fn state(&mut self, name: &str, start: f64) -> VarId {
        self.add_var(name, VarKind::Continuous, Some(Expr::Const(start)), true)
    }

    /// A continuous variable with a start guess (not fixed).
    pub fn guess(&mut self, name: &str, start: f64) -> VarId {
        self.add_var(name, VarKind::Continuous, Some(Expr::Const(start)), false)
    }

    pub fn discrete(&mut self, name: &str, start: f64) -> VarId {
        self.add_var(name, VarKind::Discrete, Some(Expr::Const(start)), true)
    }

    pub fn param(&mut self, name: &str, value: f64) -> ParamId {
        self.param_expr(name, Expr::Const(value))
    }

    /// A parameter whose default is an expression string of other parameters.
    pub fn param_text(&mut self, name: &str, value: &str) -> ParamId {
        let e = self.parse(value);
        self.param_expr(name, e)
    }

    pub fn param_expr(&mut self, name: &str, value: Expr) -> ParamId {
        let span = self.span();
        self.dae.parameters.push(kirchhoff_dae::Parameter {
            name: name.to_string(),
            unit: Unit::dimensionless(),
            value,
            doc: String::new(),
            span,
        });
        let id = ParamId(self.dae.parameters.len() as u32 - 1);
        self.param_names.insert(name.to_string(), id);
        id
    }

    pub fn table1(
        &mut self,
        name: &str,
        x: &[f64],
        values: &[f64],
        interp: Interpolation,
        extrap: Extrapolation,
    ) -> TableId {
        self.table(
            name,
            TableData::OneD {
                x: x.to_vec(),
                values: values.to_vec(),
            },
            interp,
            extrap,
        )
    }

    pub fn table2(&mut self, name: &str, x: &[f64], y: &[f64], values: &[f64], extrap: Extrapolation) -> TableId {
        self.table(
            name,
            TableData::TwoD {
                x: x.to_vec(),
                y: y.to_vec(),
                values: values.to_vec(),
            },
            Interpolation::Linear,
            extrap,
        )
    }

    fn table(
        &mut self,
        name: &str,
        data: TableData,
        interpolation: Interpolation,
        extrapolation: Extrapolation,
    ) -> TableId {
        let span = self.span();
        let n_args = match data {
            TableData::OneD { .. } => 1,
            TableData::TwoD { .. } => 2,
        };
        self.dae.tables.push(Table {
            name: name.to_string(),
            data,
            interpolation,
            extrapolation,
            arg_units: vec![Unit::dimensionless(); n_args],
            unit: Unit::dimensionless(),
            span,
        });
        TableId(self.dae.tables.len() as u32 - 1)
    }

    /// Adds `lhs = rhs` from text; returns the equation index.
    pub fn eq(&mut self, text: &str) -> usize {
        self.eq_kind(text, EquationKind::User)
    }

    pub fn eq_kind(&mut self, text: &str, kind: EquationKind) -> usize {
        let (l, r) = split_eq(text).unwrap_or_else(|| panic!("no `=` in equation `{text}`"));
        let lhs = self.parse(l);
        let rhs = self.parse(r);
        self.eq_expr(lhs, rhs, kind)
    }

    pub fn eq_expr(&mut self, lhs: Expr, rhs: Expr, kind: EquationKind) -> usize {
        let span = self.span();
        self.dae.equations.push(Equation {
            lhs,
            rhs,
            kind,
            origin: Origin::default(),
            span,
        });
        self.dae.equations.len() - 1
    }

    /// `when cond then ...`: `assigns` are `(variable, value)` pairs;
    /// `reinits` likewise.
    pub fn when(&mut self, cond: &str, assigns: &[(&str, &str)], reinits: &[(&str, &str)]) {
        let condition = self.parse(cond);
        let mut actions = Vec::new();
        for (v, e) in assigns {
            let var = self.find_var(v).unwrap_or_else(|| panic!("unknown variable `{v}`"));
            let value = self.parse(e);
            let span = self.span();
            actions.push(WhenAction::Assign { var, value, span });
        }
        for (v, e) in reinits {
            let var = self.find_var(v).unwrap_or_else(|| panic!("unknown variable `{v}`"));
            let value = self.parse(e);
            let span = self.span();
            actions.push(WhenAction::Reinit { var, value, span });
        }
        let span = self.span();
        self.dae.whens.push(WhenClause {
            condition,
            actions,
            origin: Origin::default(),
            span,
        });
    }

    pub fn build(self) -> FlatDae {
        self.dae
    }

    /// Parses an expression with the names declared so far.
    pub fn parse(&mut self, text: &str) -> Expr {
        let toks = lex(text);
        let mut p = Parser { toks, pos: 0, b: self };
        let e = p.expr();
        assert!(p.pos == p.toks.len(), "trailing input in `{text}` at token {}", p.pos);
        e
    }

    fn external(&mut self, name: &str) -> ExternalId {
        match self.dae.externals.iter().position(|n| n == name) {
            Some(i) => ExternalId(i as u32),
            None => {
                self.dae.externals.push(name.to_string());
                ExternalId(self.dae.externals.len() as u32 - 1)
            }
        }
    }
}

fn split_eq(text: &str) -> Option<(&str, &str)> {
    let b = text.as_bytes();
    for i in 0..b.len() {
        if b[i] == b'=' {
            let prev = if i > 0 { b[i - 1] } else { b' ' };
            let next = if i + 1 < b.len() { b[i + 1] } else { b' ' };
            if !matches!(prev, b'<' | b'>' | b'=' | b'!') && next != b'=' {
                return Some((&text[..i], &text[i + 1..]));
            }
        }
    }
    None
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Sym(&'static str),
}

fn lex(s: &str) -> Vec<Tok> {
    let c: Vec<char> = s.chars().collect();
    let mut i = 0;
    let mut out = Vec::new();
    while i < c.len() {
        let ch = c[i];
        if ch.is_whitespace() {
            i += 1;
        } else if ch.is_ascii_digit() || (ch == '.' && i + 1 < c.len() && c[i + 1].is_ascii_digit()) {
            let st = i;
            while i < c.len() && (c[i].is_ascii_digit() || c[i] == '.') {
                i += 1;
            }
            if i < c.len() && (c[i] == 'e' || c[i] == 'E') {
                i += 1;
                if i < c.len() && (c[i] == '-' || c[i] == '+') {
                    i += 1;
                }
                while i < c.len() && c[i].is_ascii_digit() {
                    i += 1;
                }
            }
            let t: String = c[st..i].iter().collect();
            out.push(Tok::Num(t.parse().unwrap_or_else(|_| panic!("bad number `{t}`"))));
        } else if ch.is_alphabetic() || ch == '_' {
            let st = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.') {
                i += 1;
            }
            out.push(Tok::Ident(c[st..i].iter().collect()));
        } else {
            let two: String = c[i..(i + 2).min(c.len())].iter().collect();
            let sym = ["<=", ">=", "==", "<>"].into_iter().find(|s| *s == two);
            if let Some(s) = sym {
                out.push(Tok::Sym(s));
                i += 2;
            } else {
                let s = ["+", "-", "*", "/", "^", "(", ")", ",", "<", ">"]
                    .into_iter()
                    .find(|s| s.starts_with(ch))
                    .unwrap_or_else(|| panic!("unexpected character `{ch}`"));
                out.push(Tok::Sym(s));
                i += 1;
            }
        }
    }
    out
}

struct Parser<'a> {
    toks: Vec<Tok>,
    pos: usize,
    b: &'a mut DaeBuilder,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos)
    }
    fn eat_sym(&mut self, s: &str) -> bool {
        if self.peek()
            == Some(&Tok::Sym(match s {
                "+" => "+",
                "-" => "-",
                "*" => "*",
                "/" => "/",
                "^" => "^",
                "(" => "(",
                ")" => ")",
                "," => ",",
                "<" => "<",
                ">" => ">",
                "<=" => "<=",
                ">=" => ">=",
                "==" => "==",
                _ => "<>",
            }))
        {
            self.pos += 1;
            true
        } else {
            false
        }
    }
    fn eat_word(&mut self, w: &str) -> bool {
        if matches!(self.peek(), Some(Tok::Ident(s)) if s == w) {
            self.pos += 1;
            true
        } else {
            false
        }
    }
    fn expect(&mut self, s: &str) {
        assert!(self.eat_sym(s), "expected `{s}` at token {}", self.pos);
    }
    fn expr(&mut self) -> Expr {
        if self.eat_word("if") {
            let c = self.expr();
            assert!(self.eat_word("then"), "expected `then`");
            let a = self.expr();
            assert!(self.eat_word("else"), "expected `else`");
            let b = self.expr();
            return Expr::If(Box::new(c), Box::new(a), Box::new(b));
        }
        let mut a = self.and();
        while self.eat_word("or") {
            let b = self.and();
            a = Expr::binary(BinOp::Or, a, b);
        }
        a
    }
    fn and(&mut self) -> Expr {
        let mut a = self.not();
        while self.eat_word("and") {
            let b = self.not();
            a = Expr::binary(BinOp::And, a, b);
        }
        a
    }
    fn not(&mut self) -> Expr {
        if self.eat_word("not") {
            let a = self.not();
            return Expr::Unary(UnOp::Not, Box::new(a));
        }
        let a = self.add();
        for (s, op) in [
            ("<=", BinOp::Le),
            (">=", BinOp::Ge),
            ("==", BinOp::Eq),
            ("<>", BinOp::Ne),
            ("<", BinOp::Lt),
            (">", BinOp::Gt),
        ] {
            if self.eat_sym(s) {
                let b = self.add();
                return Expr::binary(op, a, b);
            }
        }
        a
    }
    fn add(&mut self) -> Expr {
        let mut a = self.mul();
        loop {
            if self.eat_sym("+") {
                let b = self.mul();
                a = Expr::binary(BinOp::Add, a, b);
            } else if self.eat_sym("-") {
                let b = self.mul();
                a = Expr::binary(BinOp::Sub, a, b);
            } else {
                return a;
            }
        }
    }
    fn mul(&mut self) -> Expr {
        let mut a = self.unary();
        loop {
            if self.eat_sym("*") {
                let b = self.unary();
                a = Expr::binary(BinOp::Mul, a, b);
            } else if self.eat_sym("/") {
                let b = self.unary();
                a = Expr::binary(BinOp::Div, a, b);
            } else {
                return a;
            }
        }
    }
    fn unary(&mut self) -> Expr {
        if self.eat_sym("-") {
            let a = self.unary();
            return Expr::neg(a);
        }
        let a = self.primary();
        if self.eat_sym("^") {
            let b = self.unary();
            return Expr::binary(BinOp::Pow, a, b);
        }
        a
    }
    fn args(&mut self) -> Vec<Expr> {
        self.expect("(");
        let mut v = Vec::new();
        if self.eat_sym(")") {
            return v;
        }
        loop {
            v.push(self.expr());
            if self.eat_sym(")") {
                return v;
            }
            self.expect(",");
        }
    }
    fn var(&self, name: &str) -> VarId {
        self.b
            .find_var(name)
            .unwrap_or_else(|| panic!("unknown variable `{name}`"))
    }
    fn primary(&mut self) -> Expr {
        match self.toks.get(self.pos).cloned() {
            Some(Tok::Num(v)) => {
                self.pos += 1;
                Expr::Const(v)
            }
            Some(Tok::Sym("(")) => {
                self.pos += 1;
                let e = self.expr();
                self.expect(")");
                e
            }
            Some(Tok::Ident(name)) => {
                self.pos += 1;
                let call = self.peek() == Some(&Tok::Sym("("));
                if !call {
                    if name == "time" {
                        return Expr::Time;
                    }
                    if let Some(v) = self.b.find_var(&name) {
                        return Expr::Var(v);
                    }
                    if let Some(p) = self.b.find_param(&name) {
                        return Expr::Param(p);
                    }
                    panic!("unknown name `{name}`");
                }
                match name.as_str() {
                    "initial" => {
                        self.args();
                        Expr::Initial
                    }
                    "der" | "pre" => {
                        self.expect("(");
                        let Some(Tok::Ident(v)) = self.toks.get(self.pos).cloned() else {
                            panic!("der/pre of a non-name")
                        };
                        self.pos += 1;
                        self.expect(")");
                        let id = self.var(&v);
                        if name == "der" {
                            Expr::Der(id)
                        } else {
                            Expr::Pre(id)
                        }
                    }
                    "noEvent" => {
                        let mut a = self.args();
                        Expr::NoEvent(Box::new(a.remove(0)))
                    }
                    _ => {
                        let args = self.args();
                        if let Some(f) = Builtin::from_name(&name) {
                            Expr::Call(f, args)
                        } else if let Some(t) = self.b.dae.tables.iter().position(|t| t.name == name) {
                            Expr::Table(TableId(t as u32), args)
                        } else {
                            Expr::External(self.b.external(&name), args)
                        }
                    }
                }
            }
            t => panic!("unexpected token {t:?}"),
        }
    }
}

/// A dimensionless-argument helper for test externals.
pub fn dims(n: usize) -> Vec<Dimension> {
    vec![Dimension::NONE; n]
}

/// A thermal chain of `n` capacitors and `n - 1` conductors, flattened the
/// way the front end does it: per capacitor `T = port.T` and
/// `C * der(T) = port.Q_flow`; per conductor `a.Q_flow = G * (a.T - b.T)`
/// and `a.Q_flow + b.Q_flow = 0`; per connection set the potentials equal
/// and the flows summing to zero. Capacitor `i` starts at `300 + i` K.
pub fn thermal_chain(n: usize) -> FlatDae {
    use kirchhoff_dae::Parameter;
    let mut dae = FlatDae {
        name: format!("chain{n}"),
        ..FlatDae::default()
    };
    let mut span = 0u32;
    let mut next_span = || {
        span += 1;
        Span::new(0, span * 4, span * 4 + 3)
    };
    let var = |dae: &mut FlatDae, name: String, start: Option<f64>, span: Span| -> Expr {
        dae.variables.push(Variable {
            name,
            kind: VarKind::Continuous,
            unit: Unit::dimensionless(),
            start: start.map(Expr::Const),
            fixed: start.is_some(),
            irreducible: false,
            state_select: Default::default(),
            nominal: None,
            min: None,
            max: None,
            input: false,
            doc: String::new(),
            span,
        });
        Expr::Var(VarId(dae.variables.len() as u32 - 1))
    };
    let param = |dae: &mut FlatDae, name: String, value: f64, span: Span| -> Expr {
        dae.parameters.push(Parameter {
            name,
            unit: Unit::dimensionless(),
            value: Expr::Const(value),
            doc: String::new(),
            span,
        });
        Expr::Param(ParamId(dae.parameters.len() as u32 - 1))
    };
    let eq = |dae: &mut FlatDae, lhs: Expr, rhs: Expr, kind: EquationKind, span: Span| {
        dae.equations.push(Equation {
            lhs,
            rhs,
            kind,
            origin: Origin::default(),
            span,
        });
    };
    let der = |e: &Expr| match e {
        Expr::Var(v) => Expr::Der(*v),
        _ => unreachable!("variables are Var"),
    };
    // (port T, port Q) of every capacitor, and of both ends of every conductor.
    let mut caps = Vec::with_capacity(n);
    for i in 0..n {
        let c = param(&mut dae, format!("c{i}.C"), 1000.0 + i as f64, next_span());
        let t = var(&mut dae, format!("c{i}.T"), Some(300.0 + i as f64), next_span());
        let pt = var(&mut dae, format!("c{i}.port.T"), None, next_span());
        let pq = var(&mut dae, format!("c{i}.port.Q_flow"), None, next_span());
        let s = next_span();
        eq(&mut dae, t.clone(), pt.clone(), EquationKind::User, s);
        let s = next_span();
        eq(
            &mut dae,
            Expr::binary(BinOp::Mul, c, der(&t)),
            pq.clone(),
            EquationKind::User,
            s,
        );
        caps.push((pt, pq));
    }
    let mut conds = Vec::with_capacity(n.saturating_sub(1));
    for i in 0..n.saturating_sub(1) {
        let g = param(&mut dae, format!("g{i}.G"), 10.0, next_span());
        let at = var(&mut dae, format!("g{i}.a.T"), None, next_span());
        let aq = var(&mut dae, format!("g{i}.a.Q_flow"), None, next_span());
        let bt = var(&mut dae, format!("g{i}.b.T"), None, next_span());
        let bq = var(&mut dae, format!("g{i}.b.Q_flow"), None, next_span());
        let s = next_span();
        let dt = Expr::binary(BinOp::Sub, at.clone(), bt.clone());
        eq(
            &mut dae,
            aq.clone(),
            Expr::binary(BinOp::Mul, g, dt),
            EquationKind::User,
            s,
        );
        let s = next_span();
        eq(
            &mut dae,
            Expr::binary(BinOp::Add, aq.clone(), bq.clone()),
            Expr::Const(0.0),
            EquationKind::User,
            s,
        );
        conds.push(((at, aq), (bt, bq)));
    }
    // Connection set i: capacitor i, the b end of conductor i-1, the a end of conductor i.
    for i in 0..n {
        let mut members = vec![caps[i].clone()];
        if i > 0 {
            members.push(conds[i - 1].1.clone());
        }
        if i + 1 < n {
            members.push(conds[i].0.clone());
        }
        for m in &members[1..] {
            let s = next_span();
            eq(
                &mut dae,
                members[0].0.clone(),
                m.0.clone(),
                EquationKind::ConnectPotential,
                s,
            );
        }
        let mut sum = members[0].1.clone();
        for m in &members[1..] {
            sum = Expr::binary(BinOp::Add, sum, m.1.clone());
        }
        let s = next_span();
        eq(&mut dae, sum, Expr::Const(0.0), EquationKind::ConnectFlow, s);
    }
    dae
}
