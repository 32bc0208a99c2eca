//! The TOML schema: a library or system file read into a typed AST that keeps
//! the span of every key and value.

use crate::codes;
use crate::expr::{self, Ast, EquationAst, Ident, Name, RangeAst, StatementAst, StrPos};
use kirchhoff_dae::{Diagnostic, Span, StateSelect};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// The file format versions this front end reads.
pub const SUPPORTED_VERSIONS: &[i64] = &[1];

/// A value with its span.
#[derive(Clone, Debug, PartialEq)]
pub struct Sp<T> {
    pub value: T,
    pub span: Span,
}

/// A value in a file: a number (in the target's declared unit), an
/// expression string, a number with an explicit unit, or a boolean.
#[derive(Clone, Debug, PartialEq)]
pub enum ValueAst {
    Number(f64, Span),
    Expr(Ast, Span),
    WithUnit { value: f64, unit: Sp<String>, span: Span },
    Bool(bool, Span),
}

impl ValueAst {
    pub fn span(&self) -> Span {
        match self {
            ValueAst::Number(_, s) | ValueAst::Expr(_, s) | ValueAst::Bool(_, s) => *s,
            ValueAst::WithUnit { span, .. } => *span,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConnVarKind {
    Potential,
    Flow,
    Stream,
    Signal,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ConnVarAst {
    pub name: Ident,
    pub kind: ConnVarKind,
    pub unit: Option<Sp<String>>,
    pub nominal: Option<Sp<f64>>,
    /// A start guess for the variable of every port of this connector.
    pub start: Option<Sp<f64>>,
    /// On the flow variable of a stream connector: the flow below which stream mixing is
    /// regularised (in the variable's unit).
    pub eps: Option<Sp<f64>>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ConnectorAst {
    pub name: Ident,
    pub doc: String,
    /// `"input"` or `"output"` for signal connectors.
    pub causality: Option<Sp<String>>,
    pub vars: Vec<ConnVarAst>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct PortAst {
    pub name: Ident,
    pub ty: Ident,
    pub doc: String,
    /// Units fixed for signal variables: `units = { u = "W" }`.
    pub units: Vec<(Ident, Sp<String>)>,
    /// `"input"` or `"output"` (signal ports only; see the language reference).
    pub direction: Option<Sp<String>>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ParamAst {
    pub name: Ident,
    pub unit: Option<Sp<String>>,
    pub default: Option<ValueAst>,
    pub structural: bool,
    pub doc: String,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct VarAst {
    pub name: Ident,
    pub unit: Option<Sp<String>>,
    pub start: Option<ValueAst>,
    pub fixed: Option<bool>,
    /// Keep the variable as a solver unknown (never solved for explicitly).
    pub irreducible: Option<bool>,
    /// Index reduction's preference for keeping the variable a state.
    pub state_select: Option<StateSelect>,
    pub nominal: Option<Sp<f64>>,
    pub min: Option<Sp<f64>>,
    pub max: Option<Sp<f64>>,
    pub doc: String,
    pub span: Span,
}

/// A table column: inline numbers, a CSV column name, or a 2-D matrix.
#[derive(Clone, Debug, PartialEq)]
pub enum Column {
    Numbers(Vec<f64>, Span),
    Matrix(Vec<Vec<f64>>, Span),
    Name(Sp<String>),
}

impl Column {
    pub fn span(&self) -> Span {
        match self {
            Column::Numbers(_, s) | Column::Matrix(_, s) => *s,
            Column::Name(n) => n.span,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct TableAst {
    pub name: Ident,
    pub x: Option<Column>,
    pub y: Option<Column>,
    pub values: Option<Column>,
    pub csv: Option<Sp<String>>,
    pub arg_units: Vec<Sp<String>>,
    pub unit: Option<Sp<String>>,
    pub interpolation: Option<Sp<String>>,
    pub extrapolation: Option<Sp<String>>,
    pub doc: String,
    pub span: Span,
}

/// `name = value`, `name.attr = value` or `port.var.attr = value` in an
/// instance declaration.
#[derive(Clone, Debug, PartialEq)]
pub struct OverrideAst {
    pub target: Ident,
    /// The variable of the port `target` (`port.T.start`).
    pub member: Option<Ident>,
    pub attr: Option<Ident>,
    pub value: ValueAst,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct InstanceAst {
    pub name: Ident,
    pub ty: Ident,
    pub count: Option<ValueAst>,
    pub overrides: Vec<OverrideAst>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ConnectAst {
    pub ends: Vec<Name>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ForAst {
    pub range: RangeAst,
    pub connects: Vec<ConnectAst>,
    pub equations: Vec<EquationAst>,
    /// Nested `for` blocks (`[[components.X.for.for]]`), which see this
    /// block's index too.
    pub fors: Vec<ForAst>,
    /// `when` clauses generated once per index value.
    pub whens: Vec<WhenAst>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct WhenAst {
    pub condition: Ast,
    pub actions: Vec<StatementAst>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct InputAst {
    pub name: Ident,
    pub unit: Option<Sp<String>>,
    pub default: Option<ValueAst>,
    pub table: Option<Sp<String>>,
    pub doc: String,
    pub span: Span,
}

/// A component, or the system of a system file (which has no ports but may
/// have inputs).
#[derive(Clone, Debug, PartialEq)]
pub struct ComponentAst {
    pub name: Option<Ident>,
    pub doc: String,
    /// A base to extend, never instantiated itself (nor balanced on its own).
    pub partial: bool,
    pub extends: Vec<Ident>,
    pub ports: Vec<PortAst>,
    pub parameters: Vec<ParamAst>,
    pub variables: Vec<VarAst>,
    pub discrete: Vec<VarAst>,
    pub equations: Vec<EquationAst>,
    pub tables: Vec<TableAst>,
    pub instances: Vec<InstanceAst>,
    pub connects: Vec<ConnectAst>,
    pub fors: Vec<ForAst>,
    pub whens: Vec<WhenAst>,
    pub inputs: Vec<InputAst>,
    /// The span of the component's header key (where it is defined).
    pub span: Span,
}

impl Default for ComponentAst {
    fn default() -> Self {
        ComponentAst {
            name: None,
            doc: String::new(),
            partial: false,
            extends: Vec::new(),
            ports: Vec::new(),
            parameters: Vec::new(),
            variables: Vec::new(),
            discrete: Vec::new(),
            equations: Vec::new(),
            tables: Vec::new(),
            instances: Vec::new(),
            connects: Vec::new(),
            fors: Vec::new(),
            whens: Vec::new(),
            inputs: Vec::new(),
            span: Span::DUMMY,
        }
    }
}

/// One parsed file.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct FileAst {
    pub source: u32,
    pub uses: Vec<Sp<String>>,
    pub connectors: Vec<ConnectorAst>,
    pub components: Vec<ComponentAst>,
    pub system: Option<ComponentAst>,
}

type V<'i> = Spanned<DeValue<'i>>;

struct Reader<'a> {
    source: u32,
    text: &'a str,
    diags: Vec<Diagnostic>,
}

fn close_match<'a>(name: &str, options: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let mut best: Option<(&str, usize)> = None;
    for o in options {
        // A difference only in case (`batt.t` for `batt.T`) beats any other
        // option at the same edit distance.
        let d = if o.eq_ignore_ascii_case(name) {
            0
        } else {
            edit_distance(name, o)
        };
        if d <= 2.max(name.len() / 3) && best.is_none_or(|(_, bd)| d < bd) {
            best = Some((o, d));
        }
    }
    best.map(|(o, _)| o)
}

/// Levenshtein distance (for "did you mean" help).
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for i in 1..=a.len() {
        cur[0] = i;
        for j in 1..=b.len() {
            let sub = prev[j - 1] + usize::from(a[i - 1] != b[j - 1]);
            cur[j] = sub.min(prev[j] + 1).min(cur[j - 1] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// A "did you mean" help line, if some option is close.
pub fn suggest<'a>(name: &str, options: impl IntoIterator<Item = &'a str>) -> Option<String> {
    close_match(name, options).map(|o| format!("did you mean `{o}`?"))
}

impl<'a> Reader<'a> {
    fn span(&self, r: std::ops::Range<usize>) -> Span {
        Span::new(self.source, r.start as u32, r.end as u32)
    }

    fn err(&mut self, code: &str, msg: impl Into<String>, span: Span) {
        self.diags.push(Diagnostic::error(code, msg, span));
    }

    fn type_err(&mut self, what: &str, v: &V) {
        let span = self.span(v.span());
        self.err(
            codes::WRONG_TYPE,
            format!("expected {what}, found {}", v.get_ref().type_str()),
            span,
        );
    }

    fn unknown_key(&mut self, key: &Spanned<std::borrow::Cow<str>>, allowed: &[&str], ctx: &str) {
        let span = self.span(key.span());
        let mut d = Diagnostic::error(
            codes::UNKNOWN_KEY,
            format!("unknown key `{}` in {ctx}", key.get_ref()),
            span,
        );
        d = match suggest(key.get_ref(), allowed.iter().copied()) {
            Some(h) => d.with_help(h),
            None => d.with_help(format!("allowed keys: {}", allowed.join(", "))),
        };
        self.diags.push(d);
    }

    fn table<'v, 'i>(&mut self, v: &'v V<'i>, what: &str) -> Option<&'v DeTable<'i>> {
        match v.get_ref() {
            DeValue::Table(t) => Some(t),
            _ => {
                self.type_err(what, v);
                None
            }
        }
    }

    fn string(&mut self, v: &V) -> Option<Sp<String>> {
        match v.get_ref() {
            DeValue::String(s) => Some(Sp {
                value: s.to_string(),
                span: self.span(v.span()),
            }),
            _ => {
                self.type_err("a string", v);
                None
            }
        }
    }

    fn ident(&mut self, v: &V) -> Option<Ident> {
        self.string(v).map(|s| Ident {
            name: s.value,
            span: s.span,
        })
    }

    fn key_ident(&self, k: &Spanned<std::borrow::Cow<str>>) -> Ident {
        Ident {
            name: k.get_ref().to_string(),
            span: self.span(k.span()),
        }
    }

    fn bool(&mut self, v: &V) -> Option<bool> {
        match v.get_ref() {
            DeValue::Boolean(b) => Some(*b),
            _ => {
                self.type_err("true or false", v);
                None
            }
        }
    }

    fn number_of(&self, v: &DeValue) -> Option<f64> {
        match v {
            DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix())
                .ok()
                .map(|x| x as f64),
            DeValue::Float(f) => f.as_str().replace('_', "").parse::<f64>().ok(),
            _ => None,
        }
    }

    fn number(&mut self, v: &V) -> Option<Sp<f64>> {
        match self.number_of(v.get_ref()) {
            Some(x) => Some(Sp {
                value: x,
                span: self.span(v.span()),
            }),
            None => {
                self.type_err("a number", v);
                None
            }
        }
    }

    fn numbers(&mut self, v: &V) -> Option<Vec<f64>> {
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of numbers", v);
            return None;
        };
        let mut out = Vec::with_capacity(a.len());
        for x in a.iter() {
            out.push(self.number(x)?.value);
        }
        Some(out)
    }

    /// Where the content of a string value starts, and whether offsets map 1:1.
    fn str_pos(&self, v: &V, content: &str) -> StrPos {
        let r = v.span();
        let whole = self.span(r.clone());
        let raw = self.text.get(r.clone()).unwrap_or("");
        let (open, close) = if raw.starts_with("'''") || raw.starts_with("\"\"\"") {
            (3, 3)
        } else {
            (1, 1)
        };
        if raw.len() < open + close {
            return StrPos::detached(whole);
        }
        let mut start = r.start + open;
        let inner = self.text.get(start..r.end - close).unwrap_or("");
        // A newline right after a multi-line opening quote is not content.
        let inner = if open == 3 {
            if let Some(rest) = inner.strip_prefix("\r\n") {
                start += 2;
                rest
            } else if let Some(rest) = inner.strip_prefix('\n') {
                start += 1;
                rest
            } else {
                inner
            }
        } else {
            inner
        };
        if inner == content {
            StrPos {
                source: self.source,
                offset: start as u32,
                exact: true,
                whole,
            }
        } else {
            StrPos::detached(whole)
        }
    }

    fn expr_string(&mut self, v: &V) -> Option<(String, StrPos)> {
        let s = self.string(v)?;
        let pos = self.str_pos(v, &s.value);
        Some((s.value, pos))
    }

    fn value(&mut self, v: &V) -> Option<ValueAst> {
        let span = self.span(v.span());
        match v.get_ref() {
            DeValue::Integer(_) | DeValue::Float(_) => self.number(v).map(|n| ValueAst::Number(n.value, span)),
            DeValue::Boolean(b) => Some(ValueAst::Bool(*b, span)),
            DeValue::String(_) => {
                let (text, pos) = self.expr_string(v)?;
                match expr::parse_expr(&text, &pos) {
                    Ok(a) => Some(ValueAst::Expr(a, span)),
                    Err(d) => {
                        self.diags.push(d);
                        None
                    }
                }
            }
            DeValue::Table(t) => {
                let mut value = None;
                let mut unit = None;
                for (k, x) in t.iter() {
                    match k.get_ref().as_ref() {
                        "value" => value = self.number(x),
                        "unit" => unit = self.string(x),
                        _ => self.unknown_key(k, &["value", "unit"], "a value with unit"),
                    }
                }
                match (value, unit) {
                    (Some(value), Some(unit)) => Some(ValueAst::WithUnit {
                        value: value.value,
                        unit,
                        span,
                    }),
                    _ => {
                        self.err(
                            codes::MISSING_KEY,
                            "a value with unit needs `value` (a number) and `unit` (a string)",
                            span,
                        );
                        None
                    }
                }
            }
            _ => {
                self.type_err("a number, an expression string or { value, unit }", v);
                None
            }
        }
    }

    fn str_array(&mut self, v: &V) -> Vec<Sp<String>> {
        match v.get_ref() {
            DeValue::Array(a) => a.iter().filter_map(|x| self.string(x)).collect(),
            DeValue::String(_) => self.string(v).into_iter().collect(),
            _ => {
                self.type_err("an array of strings", v);
                Vec::new()
            }
        }
    }

    fn equations(&mut self, v: &V) -> Vec<EquationAst> {
        let mut out = Vec::new();
        let items: Vec<&V> = match v.get_ref() {
            DeValue::Array(a) => a.iter().collect(),
            DeValue::String(_) => vec![v],
            _ => {
                self.type_err("an array of equation strings", v);
                return out;
            }
        };
        for x in items {
            if let Some((text, pos)) = self.expr_string(x) {
                match expr::parse_equation(&text, &pos) {
                    Ok(e) => out.push(e),
                    Err(d) => self.diags.push(d),
                }
            }
        }
        out
    }

    fn connects(&mut self, v: &V) -> Vec<ConnectAst> {
        let mut out = Vec::new();
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of connections like [[\"a.p\", \"b.p\"]]", v);
            return out;
        };
        for c in a.iter() {
            let span = self.span(c.span());
            let DeValue::Array(ends) = c.get_ref() else {
                self.type_err("a connection: an array of port names", c);
                continue;
            };
            let mut names = Vec::new();
            for e in ends.iter() {
                if let Some((text, pos)) = self.expr_string(e) {
                    match expr::parse_name(&text, &pos) {
                        Ok(n) => names.push(n),
                        Err(d) => self.diags.push(d),
                    }
                }
            }
            if ends.len() < 2 {
                self.err(codes::MISSING_KEY, "a connection needs at least two ports", span);
                continue;
            }
            if names.len() == ends.len() {
                out.push(ConnectAst { ends: names, span });
            }
        }
        out
    }

    fn connector(&mut self, name: Ident, v: &V) -> Option<ConnectorAst> {
        let t = self.table(v, "a connector table")?;
        let mut c = ConnectorAst {
            name,
            doc: String::new(),
            causality: None,
            vars: Vec::new(),
            span: self.span(v.span()),
        };
        c.span = c.name.span;
        for (k, x) in t.iter() {
            let kind = match k.get_ref().as_ref() {
                "doc" => {
                    c.doc = self.string(x).map(|s| s.value).unwrap_or_default();
                    continue;
                }
                "causality" => {
                    c.causality = self.string(x);
                    continue;
                }
                "potential" => ConnVarKind::Potential,
                "flow" => ConnVarKind::Flow,
                "stream" => ConnVarKind::Stream,
                "signal" => ConnVarKind::Signal,
                _ => {
                    self.unknown_key(
                        k,
                        &["doc", "causality", "potential", "flow", "stream", "signal"],
                        "a connector",
                    );
                    continue;
                }
            };
            let Some(vars) = self.table(x, "a table of variables") else {
                continue;
            };
            for (vk, vv) in vars.iter() {
                let mut var = ConnVarAst {
                    name: self.key_ident(vk),
                    kind,
                    unit: None,
                    nominal: None,
                    start: None,
                    eps: None,
                    span: self.span(vk.span()),
                };
                if let Some(vt) = self.table(vv, "{ unit = \"...\" }") {
                    for (ak, av) in vt.iter() {
                        match ak.get_ref().as_ref() {
                            "unit" => var.unit = self.string(av),
                            "nominal" => var.nominal = self.number(av),
                            "start" => var.start = self.number(av),
                            "eps" => var.eps = self.number(av),
                            "doc" => {
                                self.string(av);
                            }
                            _ => self.unknown_key(
                                ak,
                                &["unit", "nominal", "start", "eps", "doc"],
                                "a connector variable",
                            ),
                        }
                    }
                }
                c.vars.push(var);
            }
        }
        Some(c)
    }

    fn port(&mut self, name: Ident, v: &V) -> Option<PortAst> {
        let span = name.span;
        match v.get_ref() {
            DeValue::String(_) => {
                let ty = self.ident(v)?;
                Some(PortAst {
                    name,
                    ty,
                    doc: String::new(),
                    units: Vec::new(),
                    direction: None,
                    span,
                })
            }
            DeValue::Table(t) => {
                let mut ty = None;
                let mut p = PortAst {
                    name,
                    ty: Ident {
                        name: String::new(),
                        span,
                    },
                    doc: String::new(),
                    units: Vec::new(),
                    direction: None,
                    span,
                };
                for (k, x) in t.iter() {
                    match k.get_ref().as_ref() {
                        "type" => ty = self.ident(x),
                        "doc" => p.doc = self.string(x).map(|s| s.value).unwrap_or_default(),
                        "direction" => p.direction = self.string(x),
                        "units" => {
                            if let Some(ut) = self.table(x, "a table of units") {
                                for (uk, uv) in ut.iter() {
                                    let id = self.key_ident(uk);
                                    if let Some(u) = self.string(uv) {
                                        p.units.push((id, u));
                                    }
                                }
                            }
                        }
                        _ => self.unknown_key(k, &["type", "doc", "units", "direction"], "a port"),
                    }
                }
                match ty {
                    Some(ty) => {
                        p.ty = ty;
                        Some(p)
                    }
                    None => {
                        self.err(
                            codes::MISSING_KEY,
                            format!("port `{}` needs a `type`", p.name.name),
                            span,
                        );
                        None
                    }
                }
            }
            _ => {
                self.type_err("a connector type name or { type = \"...\" }", v);
                None
            }
        }
    }

    fn parameter(&mut self, name: Ident, v: &V) -> Option<ParamAst> {
        let t = self.table(v, "{ unit = \"...\", default = ... }")?;
        let mut p = ParamAst {
            span: name.span,
            name,
            unit: None,
            default: None,
            structural: false,
            doc: String::new(),
        };
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "unit" => p.unit = self.string(x),
                "default" | "value" => p.default = self.value(x),
                "structural" => p.structural = self.bool(x).unwrap_or(false),
                "doc" => p.doc = self.string(x).map(|s| s.value).unwrap_or_default(),
                "min" | "max" | "nominal" => {
                    self.number(x);
                }
                _ => self.unknown_key(
                    k,
                    &["unit", "default", "structural", "doc", "min", "max", "nominal"],
                    "a parameter",
                ),
            }
        }
        Some(p)
    }

    fn variable(&mut self, name: Ident, v: &V) -> Option<VarAst> {
        let t = self.table(v, "{ unit = \"...\", start = ... }")?;
        let mut p = VarAst {
            span: name.span,
            name,
            unit: None,
            start: None,
            fixed: None,
            irreducible: None,
            state_select: None,
            nominal: None,
            min: None,
            max: None,
            doc: String::new(),
        };
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "unit" => p.unit = self.string(x),
                "start" => p.start = self.value(x),
                "fixed" => p.fixed = self.bool(x),
                "irreducible" => p.irreducible = self.bool(x),
                "state_select" => p.state_select = self.state_select(x),
                "nominal" => p.nominal = self.number(x),
                "min" => p.min = self.number(x),
                "max" => p.max = self.number(x),
                "doc" => p.doc = self.string(x).map(|s| s.value).unwrap_or_default(),
                _ => self.unknown_key(
                    k,
                    &[
                        "unit",
                        "start",
                        "fixed",
                        "irreducible",
                        "state_select",
                        "nominal",
                        "min",
                        "max",
                        "doc",
                    ],
                    "a variable",
                ),
            }
        }
        Some(p)
    }

    fn state_select(&mut self, v: &V) -> Option<StateSelect> {
        let s = self.string(v)?;
        let parsed = StateSelect::parse(&s.value);
        if parsed.is_none() {
            let mut d = Diagnostic::error(
                codes::BAD_STATE_SELECT,
                format!("`state_select = \"{}\"` is not a state selection", s.value),
                s.span,
            );
            d = match suggest(&s.value, StateSelect::NAMES.iter().copied()) {
                Some(h) => d.with_help(h),
                None => d.with_help(format!("use one of {}", StateSelect::NAMES.join(", "))),
            };
            self.diags.push(d);
        }
        parsed
    }

    fn column(&mut self, v: &V) -> Option<Column> {
        let span = self.span(v.span());
        match v.get_ref() {
            DeValue::String(_) => self.string(v).map(Column::Name),
            DeValue::Array(a) => {
                if a.iter().any(|x| matches!(x.get_ref(), DeValue::Array(_))) {
                    let mut rows = Vec::new();
                    for r in a.iter() {
                        rows.push(self.numbers(r)?);
                    }
                    Some(Column::Matrix(rows, span))
                } else {
                    self.numbers(v).map(|n| Column::Numbers(n, span))
                }
            }
            _ => {
                self.type_err("an array of numbers or a CSV column name", v);
                None
            }
        }
    }

    fn table_decl(&mut self, name: Ident, v: &V) -> Option<TableAst> {
        let t = self.table(v, "a table definition")?;
        let mut tb = TableAst {
            span: name.span,
            name,
            x: None,
            y: None,
            values: None,
            csv: None,
            arg_units: Vec::new(),
            unit: None,
            interpolation: None,
            extrapolation: None,
            doc: String::new(),
        };
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "x" => tb.x = self.column(x),
                "y" => tb.y = self.column(x),
                "values" => tb.values = self.column(x),
                "csv" => tb.csv = self.string(x),
                "arg_units" => tb.arg_units = self.str_array(x),
                "unit" => tb.unit = self.string(x),
                "interpolation" => tb.interpolation = self.string(x),
                "extrapolation" => tb.extrapolation = self.string(x),
                "doc" => tb.doc = self.string(x).map(|s| s.value).unwrap_or_default(),
                _ => self.unknown_key(
                    k,
                    &[
                        "x",
                        "y",
                        "values",
                        "csv",
                        "arg_units",
                        "unit",
                        "interpolation",
                        "extrapolation",
                        "doc",
                    ],
                    "a table",
                ),
            }
        }
        Some(tb)
    }

    fn instance(&mut self, name: Ident, v: &V) -> Option<InstanceAst> {
        let span = name.span;
        if let DeValue::String(_) = v.get_ref() {
            let ty = self.ident(v)?;
            return Some(InstanceAst {
                name,
                ty,
                count: None,
                overrides: Vec::new(),
                span,
            });
        }
        let t = self.table(v, "{ type = \"...\", ... }")?;
        let mut ty = None;
        let mut inst = InstanceAst {
            name,
            ty: Ident {
                name: String::new(),
                span,
            },
            count: None,
            overrides: Vec::new(),
            span,
        };
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "type" => ty = self.ident(x),
                "count" => inst.count = self.value(x),
                _ => {
                    let target = self.key_ident(k);
                    let kspan = target.span;
                    // `T.start = ...` arrives as a table `T` of attributes,
                    // unlike `C = { value, unit }`.
                    if let DeValue::Table(at) = x.get_ref() {
                        if !at.contains_key("value") && !at.contains_key("unit") {
                            for (ak, av) in at.iter() {
                                let attr = self.key_ident(ak);
                                // `port.T.start = ...`: a table of a port
                                // variable's attributes.
                                if let DeValue::Table(mt) = av.get_ref() {
                                    if !mt.contains_key("value") && !mt.contains_key("unit") {
                                        for (mk, mv) in mt.iter() {
                                            let mattr = self.key_ident(mk);
                                            if let Some(value) = self.value(mv) {
                                                let end = value.span().end.max(kspan.end);
                                                inst.overrides.push(OverrideAst {
                                                    target: target.clone(),
                                                    member: Some(attr.clone()),
                                                    attr: Some(mattr),
                                                    value,
                                                    span: Span::new(self.source, kspan.start, end),
                                                });
                                            }
                                        }
                                        continue;
                                    }
                                }
                                if let Some(value) = self.value(av) {
                                    let span = Span::new(self.source, kspan.start, value.span().end.max(kspan.end));
                                    inst.overrides.push(OverrideAst {
                                        target: target.clone(),
                                        member: None,
                                        attr: Some(attr),
                                        value,
                                        span,
                                    });
                                }
                            }
                            continue;
                        }
                    }
                    if let Some(value) = self.value(x) {
                        let span = Span::new(self.source, kspan.start, value.span().end.max(kspan.end));
                        inst.overrides.push(OverrideAst {
                            target,
                            member: None,
                            attr: None,
                            value,
                            span,
                        });
                    }
                }
            }
        }
        match ty {
            Some(ty) => {
                inst.ty = ty;
                Some(inst)
            }
            None => {
                self.err(
                    codes::MISSING_KEY,
                    format!("instance `{}` needs a `type`", inst.name.name),
                    span,
                );
                None
            }
        }
    }

    fn for_block(&mut self, v: &V) -> Option<ForAst> {
        let t = self.table(v, "a `for` block")?;
        let span = self.span(v.span());
        let mut range = None;
        let mut connects = Vec::new();
        let mut equations = Vec::new();
        let mut fors = Vec::new();
        let mut whens = Vec::new();
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "range" => {
                    if let Some((text, pos)) = self.expr_string(x) {
                        match expr::parse_range(&text, &pos) {
                            Ok(r) => range = Some(r),
                            Err(d) => self.diags.push(d),
                        }
                    }
                }
                "connect" => connects = self.connects(x),
                "equations" => equations = self.equations(x),
                "for" => fors = self.blocks(x, |r, v| r.for_block(v)),
                "when" => whens = self.blocks(x, |r, v| r.when_block(v)),
                _ => self.unknown_key(k, &["range", "connect", "equations", "for", "when"], "a `for` block"),
            }
        }
        match range {
            Some(range) => Some(ForAst {
                range,
                connects,
                equations,
                fors,
                whens,
                span,
            }),
            None => {
                if !t.contains_key("range") {
                    self.err(codes::MISSING_KEY, "a `for` block needs `range = 'i in 1:N'`", span);
                }
                None
            }
        }
    }

    fn when_block(&mut self, v: &V) -> Option<WhenAst> {
        let t = self.table(v, "a `when` block")?;
        let span = self.span(v.span());
        let mut condition = None;
        let mut actions = Vec::new();
        let mut ok = true;
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "condition" => {
                    if let Some((text, pos)) = self.expr_string(x) {
                        match expr::parse_expr(&text, &pos) {
                            Ok(c) => condition = Some(c),
                            Err(d) => {
                                ok = false;
                                self.diags.push(d)
                            }
                        }
                    } else {
                        ok = false;
                    }
                }
                "do" => {
                    let items: Vec<&V> = match x.get_ref() {
                        DeValue::Array(a) => a.iter().collect(),
                        _ => vec![x],
                    };
                    for it in items {
                        if let Some((text, pos)) = self.expr_string(it) {
                            match expr::parse_statement(&text, &pos) {
                                Ok(s) => actions.push(s),
                                Err(d) => self.diags.push(d),
                            }
                        }
                    }
                }
                _ => self.unknown_key(k, &["condition", "do"], "a `when` block"),
            }
        }
        match condition {
            Some(condition) => Some(WhenAst {
                condition,
                actions,
                span,
            }),
            None => {
                if ok {
                    self.err(codes::MISSING_KEY, "a `when` block needs a `condition`", span);
                }
                None
            }
        }
    }

    fn blocks<T>(&mut self, v: &V, mut f: impl FnMut(&mut Self, &V) -> Option<T>) -> Vec<T> {
        match v.get_ref() {
            DeValue::Array(a) => a.iter().filter_map(|x| f(self, x)).collect(),
            DeValue::Table(_) => f(self, v).into_iter().collect(),
            _ => {
                self.type_err("an array of tables", v);
                Vec::new()
            }
        }
    }

    fn named<T>(&mut self, v: &V, what: &str, mut f: impl FnMut(&mut Self, Ident, &V) -> Option<T>) -> Vec<T> {
        let Some(t) = self.table(v, what) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (k, x) in t.iter() {
            let id = self.key_ident(k);
            if let Some(item) = f(self, id, x) {
                out.push(item);
            }
        }
        out
    }

    fn component(&mut self, name: Option<Ident>, v: &V, system: bool) -> Option<ComponentAst> {
        let t = self.table(v, "a component table")?;
        let span = name.as_ref().map(|n| n.span).unwrap_or_else(|| self.span(v.span()));
        let mut c = ComponentAst {
            name,
            span,
            ..Default::default()
        };
        let allowed: &[&str] = if system {
            &[
                "name",
                "doc",
                "extends",
                "parameters",
                "variables",
                "discrete",
                "equations",
                "tables",
                "instances",
                "connect",
                "for",
                "when",
                "inputs",
            ]
        } else {
            &[
                "doc",
                "partial",
                "extends",
                "ports",
                "parameters",
                "variables",
                "discrete",
                "equations",
                "tables",
                "instances",
                "connect",
                "for",
                "when",
            ]
        };
        for (k, x) in t.iter() {
            let key = k.get_ref().as_ref();
            if !allowed.contains(&key) {
                self.unknown_key(k, allowed, if system { "the system" } else { "a component" });
                continue;
            }
            match key {
                "name" => {
                    if let Some(s) = self.ident(x) {
                        c.name = Some(s);
                    }
                }
                "doc" => c.doc = self.string(x).map(|s| s.value).unwrap_or_default(),
                "partial" => c.partial = self.bool(x).unwrap_or(false),
                "extends" => {
                    c.extends = self
                        .str_array(x)
                        .into_iter()
                        .map(|s| Ident {
                            name: s.value,
                            span: s.span,
                        })
                        .collect()
                }
                "ports" => c.ports = self.named(x, "a table of ports", |r, n, v| r.port(n, v)),
                "parameters" => c.parameters = self.named(x, "a table of parameters", |r, n, v| r.parameter(n, v)),
                "variables" => c.variables = self.named(x, "a table of variables", |r, n, v| r.variable(n, v)),
                "discrete" => c.discrete = self.named(x, "a table of discrete variables", |r, n, v| r.variable(n, v)),
                "equations" => c.equations = self.equations(x),
                "tables" => c.tables = self.named(x, "a table of tables", |r, n, v| r.table_decl(n, v)),
                "instances" => c.instances = self.named(x, "a table of instances", |r, n, v| r.instance(n, v)),
                "connect" => c.connects = self.connects(x),
                "for" => c.fors = self.blocks(x, |r, v| r.for_block(v)),
                "when" => c.whens = self.blocks(x, |r, v| r.when_block(v)),
                "inputs" => c.inputs = self.named(x, "a table of inputs", |r, n, v| r.input(n, v)),
                _ => {}
            }
        }
        Some(c)
    }

    fn input(&mut self, name: Ident, v: &V) -> Option<InputAst> {
        let t = self.table(v, "{ unit = \"...\", default = ... }")?;
        let mut p = InputAst {
            span: name.span,
            name,
            unit: None,
            default: None,
            table: None,
            doc: String::new(),
        };
        for (k, x) in t.iter() {
            match k.get_ref().as_ref() {
                "unit" => p.unit = self.string(x),
                "default" => p.default = self.value(x),
                "table" => p.table = self.string(x),
                "doc" => p.doc = self.string(x).map(|s| s.value).unwrap_or_default(),
                _ => self.unknown_key(k, &["unit", "default", "table", "doc"], "an input"),
            }
        }
        Some(p)
    }
}

/// TOML syntax errors reported per file. After the first few they are mostly consequences of
/// the first (an unclosed bracket makes every later line an error), and rendering hundreds of
/// them costs more than it tells.
pub const MAX_TOML_ERRORS: usize = 10;

/// The note on the last shown TOML syntax error when `more` were left out.
pub fn more_toml_errors(more: usize) -> String {
    format!("{more} further TOML syntax errors not shown; fix the first ones, the rest often follow from them")
}

/// Parses a file. Always returns what could be read, plus diagnostics; the
/// caller should treat the AST as unreliable if any diagnostic is an error.
pub fn parse_file(source: u32, text: &str) -> (FileAst, Vec<Diagnostic>) {
    let mut r = Reader {
        source,
        text,
        diags: Vec::new(),
    };
    let mut file = FileAst {
        source,
        ..Default::default()
    };
    let (doc, errors) = DeTable::parse_recoverable(text);
    if !errors.is_empty() {
        let n = errors.len();
        for e in errors.into_iter().take(MAX_TOML_ERRORS) {
            let span = e.span().map(|s| r.span(s)).unwrap_or(Span::new(source, 0, 0));
            let msg = e.message().lines().next().unwrap_or("invalid TOML").to_string();
            r.err(codes::TOML, format!("TOML syntax error: {msg}"), span);
        }
        if let (true, Some(last)) = (n > MAX_TOML_ERRORS, r.diags.last_mut()) {
            last.notes.push(more_toml_errors(n - MAX_TOML_ERRORS));
        }
        return (file, r.diags);
    }
    let doc = doc.into_inner();
    let mut version_seen = false;
    for (k, v) in doc.iter() {
        match k.get_ref().as_ref() {
            "kirchhoff" => {
                let Some(t) = r.table(v, "the [kirchhoff] table") else {
                    continue;
                };
                for (hk, hv) in t.iter() {
                    match hk.get_ref().as_ref() {
                        "version" => {
                            version_seen = true;
                            if let Some(n) = r.number(hv) {
                                if !SUPPORTED_VERSIONS.contains(&(n.value as i64)) || n.value.fract() != 0.0 {
                                    r.diags.push(
                                        Diagnostic::error(
                                            codes::UNSUPPORTED_VERSION,
                                            format!("unsupported file format version {}", n.value),
                                            n.span,
                                        )
                                        .with_help("this front end reads `version = 1`"),
                                    );
                                }
                            }
                        }
                        "uses" => file.uses.extend(r.str_array(hv)),
                        _ => r.unknown_key(hk, &["version", "uses"], "[kirchhoff]"),
                    }
                }
            }
            "uses" => file.uses.extend(r.str_array(v)),
            "connectors" => file.connectors = r.named(v, "a table of connectors", |r, n, v| r.connector(n, v)),
            "components" => {
                file.components = r.named(v, "a table of components", |r, n, v| r.component(Some(n), v, false))
            }
            "system" => {
                let span = r.span(k.span());
                file.system = r.component(None, v, true).map(|mut c| {
                    c.span = c.name.as_ref().map(|n| n.span).unwrap_or(span);
                    c
                });
            }
            _ => r.unknown_key(
                k,
                &["kirchhoff", "uses", "connectors", "components", "system"],
                "the file",
            ),
        }
    }
    if !version_seen {
        r.diags.push(
            Diagnostic::error(
                codes::MISSING_VERSION,
                "missing file format version",
                Span::new(source, 0, 0),
            )
            .with_help("start the file with\n[kirchhoff]\nversion = 1"),
        );
    }
    (file, r.diags)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIB: &str = r#"
[kirchhoff]
version = 1

[connectors.HeatPort]
potential.T = { unit = "K" }
flow.Q_flow = { unit = "W" }

[components.Cap]
ports.port = "HeatPort"
parameters.C = { unit = "J/K", default = 1000.0 }
variables.T = { unit = "K", start = 293.15 }
equations = ['T = port.T', 'C * der(T) = port.Q_flow']
"#;

    #[test]
    fn reads_a_library_with_spans() {
        let (f, d) = parse_file(0, LIB);
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(f.connectors[0].vars.len(), 2);
        let c = &f.components[0];
        assert_eq!(c.name.as_ref().unwrap().name, "Cap");
        let eq = &c.equations[1];
        let s = eq.rhs.span;
        assert_eq!(&LIB[s.start as usize..s.end as usize], "port.Q_flow");
    }

    #[test]
    fn missing_version_and_unknown_key() {
        let (_, d) = parse_file(0, "[components.X]\nequationz = []\n");
        let found: Vec<&str> = d.iter().map(|d| d.code.as_str()).collect();
        assert!(found.contains(&codes::UNKNOWN_KEY));
        assert!(found.contains(&codes::MISSING_VERSION));
        assert_eq!(d[0].help.as_deref(), Some("did you mean `equations`?"));
    }

    #[test]
    fn toml_errors_are_reported() {
        let (_, d) = parse_file(0, "[kirchhoff\nversion = 1\n");
        assert_eq!(d[0].code, codes::TOML);
    }

    #[test]
    fn multiline_and_basic_string_spans() {
        let text =
            "[kirchhoff]\nversion = 1\n[components.X]\nequations = [\n'''\na = b\n''', \"c = d\", \"e = \\u0066\"]\n";
        let (f, d) = parse_file(3, text);
        assert!(d.is_empty(), "{d:?}");
        let eqs = &f.components[0].equations;
        let at = |s: Span| &text[s.start as usize..s.end as usize];
        assert_eq!(at(eqs[0].rhs.span), "b");
        assert_eq!(at(eqs[1].lhs.span), "c");
        // Escapes break the 1:1 mapping: spans cover the whole string.
        assert_eq!(at(eqs[2].rhs.span), "\"e = \\u0066\"");
        assert_eq!(eqs[2].rhs.span.source, 3);
    }

    #[test]
    fn source_map_lines_and_columns() {
        let mut sm = crate::SourceMap::new();
        sm.add("a.toml".into(), "x\n".into());
        let id = sm.add("b.toml".into(), "ab\ncdé f\n".into());
        assert_eq!(id, 1);
        assert_eq!(sm.line_col(Span::new(1, 0, 1)), (1, 1));
        assert_eq!(sm.line_col(Span::new(1, 3, 4)), (2, 1));
        // Columns count characters, not bytes.
        assert_eq!(sm.line_col(Span::new(1, 8, 9)), (2, 5));
        assert_eq!(sm.line_col(Span::DUMMY), (0, 0));
        assert_eq!(sm.path(1), std::path::Path::new("b.toml"));
        let d =
            kirchhoff_dae::Diagnostic::error(codes::UNEXPECTED_TOKEN, "boom", Span::new(1, 3, 5)).with_help("fix it");
        let r = crate::render_plain(&[d], &sm);
        assert!(r.contains("b.toml:2:1") && r.contains("help: fix it"), "{r}");
    }
}
