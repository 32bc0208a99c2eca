//! Equation strings: a hand-written lexer and a Pratt parser producing an AST
//! whose every node carries its byte span in the file.

use crate::codes;
use kirchhoff_dae::{BinOp, Diagnostic, Span, UnOp};

/// An expression node with its span.
#[derive(Clone, Debug, PartialEq)]
pub struct Ast {
    pub kind: AstKind,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum AstKind {
    Num(f64),
    /// A (possibly dotted and indexed) name such as `a.b[i].T`.
    Name(Name),
    /// `time`.
    Time,
    Unary(UnOp, Box<Ast>),
    Binary(BinOp, Box<Ast>, Box<Ast>),
    /// `if c then a else b`; an `elseif` chain nests in the else branch.
    If(Box<Ast>, Box<Ast>, Box<Ast>),
    /// `f(args)`: builtins, `der`, `pre`, `initial`, `noEvent`, `reinit`,
    /// tables and external functions alike; the model stage tells them apart.
    Call(Ident, Vec<Ast>),
}

/// An identifier with its span.
#[derive(Clone, Debug, PartialEq)]
pub struct Ident {
    pub name: String,
    pub span: Span,
}

/// One segment of a name: `cap[i]` is ident `cap` with index `i`.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub ident: Ident,
    pub index: Option<Box<Ast>>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Name {
    pub segments: Vec<Segment>,
    pub span: Span,
}

impl Name {
    /// The name as written, with indices printed as `[..]` only if they are
    /// plain numbers or names (for messages).
    pub fn text(&self) -> String {
        let mut s = String::new();
        for (i, seg) in self.segments.iter().enumerate() {
            if i > 0 {
                s.push('.');
            }
            s.push_str(&seg.ident.name);
            if let Some(ix) = &seg.index {
                s.push('[');
                s.push_str(&ix.text());
                s.push(']');
            }
        }
        s
    }

    pub fn has_index(&self) -> bool {
        self.segments.iter().any(|s| s.index.is_some())
    }
}

impl Ast {
    /// A short rendering of the expression for messages.
    pub fn text(&self) -> String {
        match &self.kind {
            AstKind::Num(v) => format!("{v}"),
            AstKind::Name(n) => n.text(),
            AstKind::Time => "time".into(),
            AstKind::Unary(UnOp::Neg, a) => format!("-{}", a.text()),
            AstKind::Unary(UnOp::Not, a) => format!("not {}", a.text()),
            AstKind::Binary(op, a, b) => format!("{} {} {}", a.text(), op.symbol(), b.text()),
            AstKind::If(c, a, b) => format!("if {} then {} else {}", c.text(), a.text(), b.text()),
            AstKind::Call(f, args) => {
                let a: Vec<String> = args.iter().map(|a| a.text()).collect();
                format!("{}({})", f.name, a.join(", "))
            }
        }
    }
}

/// `lhs = rhs`.
#[derive(Clone, Debug, PartialEq)]
pub struct EquationAst {
    pub lhs: Ast,
    pub rhs: Ast,
    pub span: Span,
}

/// A statement of a `when` clause's `do` list.
#[derive(Clone, Debug, PartialEq)]
pub enum StatementAst {
    /// `name = expr`.
    Assign { target: Name, value: Ast, span: Span },
    /// `reinit(name, expr)`.
    Reinit { target: Name, value: Ast, span: Span },
}

/// `i in a:b` of a `for` block.
#[derive(Clone, Debug, PartialEq)]
pub struct RangeAst {
    pub var: Ident,
    pub from: Ast,
    pub to: Ast,
    pub span: Span,
}

/// Where the characters of a string sit in the file.
#[derive(Clone, Copy, Debug)]
pub struct StrPos {
    pub source: u32,
    /// File offset of the first content byte.
    pub offset: u32,
    /// False when the TOML string had escapes, so offsets inside it do not map
    /// 1:1 to the file; every span then covers the whole string.
    pub exact: bool,
    /// The whole string including quotes, used when `exact` is false.
    pub whole: Span,
}

impl StrPos {
    /// A string that does not come from a file (spans are all `whole`).
    pub fn detached(whole: Span) -> Self {
        StrPos {
            source: whole.source,
            offset: whole.start,
            exact: false,
            whole,
        }
    }

    fn span(&self, start: usize, end: usize) -> Span {
        if self.exact {
            Span::new(self.source, self.offset + start as u32, self.offset + end as u32)
        } else {
            self.whole
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Op(&'static str),
    LParen,
    RParen,
    LBracket,
    RBracket,
    Comma,
    Dot,
    Colon,
    /// A single `=` (the equation sign).
    Assign,
    Eof,
}

fn tok_text(t: &Tok) -> String {
    match t {
        Tok::Num(v) => format!("number `{v}`"),
        Tok::Ident(s) => format!("`{s}`"),
        Tok::Op(o) => format!("`{o}`"),
        Tok::LParen => "`(`".into(),
        Tok::RParen => "`)`".into(),
        Tok::LBracket => "`[`".into(),
        Tok::RBracket => "`]`".into(),
        Tok::Comma => "`,`".into(),
        Tok::Dot => "`.`".into(),
        Tok::Colon => "`:`".into(),
        Tok::Assign => "`=`".into(),
        Tok::Eof => "end of expression".into(),
    }
}

struct Lexed {
    toks: Vec<(Tok, usize, usize)>,
}

fn lex(text: &str, pos: &StrPos) -> Result<Lexed, Diagnostic> {
    let b = text.as_bytes();
    let mut i = 0;
    let mut toks = Vec::new();
    while i < b.len() {
        let c = b[i];
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        let start = i;
        if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(|d| d.is_ascii_digit())) {
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
                i += 1;
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let s = &text[start..i];
            match s.parse::<f64>() {
                Ok(v) => toks.push((Tok::Num(v), start, i)),
                Err(_) => {
                    return Err(Diagnostic::error(
                        codes::BAD_NUMBER,
                        format!("invalid number `{s}`"),
                        pos.span(start, i),
                    ))
                }
            }
            continue;
        }
        if c.is_ascii_alphabetic() || c == b'_' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            toks.push((Tok::Ident(text[start..i].to_string()), start, i));
            continue;
        }
        let two = b.get(i + 1).copied();
        let (tok, len) = match (c, two) {
            (b'<', Some(b'=')) => (Tok::Op("<="), 2),
            (b'>', Some(b'=')) => (Tok::Op(">="), 2),
            (b'=', Some(b'=')) => (Tok::Op("=="), 2),
            (b'<', Some(b'>')) => (Tok::Op("<>"), 2),
            (b'!', Some(b'=')) => (Tok::Op("<>"), 2),
            (b'<', _) => (Tok::Op("<"), 1),
            (b'>', _) => (Tok::Op(">"), 1),
            (b'=', _) => (Tok::Assign, 1),
            (b'+', _) => (Tok::Op("+"), 1),
            (b'-', _) => (Tok::Op("-"), 1),
            (b'*', _) => (Tok::Op("*"), 1),
            (b'/', _) => (Tok::Op("/"), 1),
            (b'^', _) => (Tok::Op("^"), 1),
            (b'(', _) => (Tok::LParen, 1),
            (b')', _) => (Tok::RParen, 1),
            (b'[', _) => (Tok::LBracket, 1),
            (b']', _) => (Tok::RBracket, 1),
            (b',', _) => (Tok::Comma, 1),
            (b'.', _) => (Tok::Dot, 1),
            (b':', _) => (Tok::Colon, 1),
            _ => {
                let ch = text[i..].chars().next().unwrap_or('?');
                let end = i + ch.len_utf8();
                return Err(Diagnostic::error(
                    codes::BAD_CHARACTER,
                    format!("unexpected character `{ch}`"),
                    pos.span(i, end),
                ));
            }
        };
        toks.push((tok, i, i + len));
        i += len;
    }
    toks.push((Tok::Eof, b.len(), b.len()));
    Ok(Lexed { toks })
}

/// Deep nesting beyond this is rejected rather than risking the stack.
const MAX_DEPTH: usize = 200;

struct Parser<'a> {
    toks: Vec<(Tok, usize, usize)>,
    i: usize,
    pos: &'a StrPos,
    depth: usize,
    /// Open parentheses: (position) for an "unclosed" message.
    open: Vec<usize>,
}

type PResult<T> = Result<T, Diagnostic>;

impl<'a> Parser<'a> {
    fn peek(&self) -> &Tok {
        &self.toks[self.i.min(self.toks.len() - 1)].0
    }

    fn here(&self) -> (usize, usize) {
        let t = &self.toks[self.i.min(self.toks.len() - 1)];
        (t.1, t.2)
    }

    fn bump(&mut self) -> (Tok, usize, usize) {
        let t = self.toks[self.i.min(self.toks.len() - 1)].clone();
        if self.i < self.toks.len() - 1 {
            self.i += 1;
        }
        t
    }

    fn err_here(&self, what: &str) -> Diagnostic {
        let (s, e) = self.here();
        let tok = self.peek();
        if *tok == Tok::Eof {
            if let Some(&open) = self.open.last() {
                return Diagnostic::error(
                    codes::UNCLOSED_PAREN,
                    "unclosed parenthesis",
                    self.pos.span(open, open + 1),
                )
                .with_help("add the matching `)`");
            }
            return Diagnostic::error(
                codes::UNEXPECTED_END,
                format!("unexpected end of expression, expected {what}"),
                self.pos.span(s, e),
            )
            .with_help("an operator is missing its right operand");
        }
        Diagnostic::error(
            codes::UNEXPECTED_TOKEN,
            format!("expected {what}, found {}", tok_text(tok)),
            self.pos.span(s, e),
        )
    }

    fn expect(&mut self, t: Tok, what: &str) -> PResult<usize> {
        if *self.peek() == t {
            let (_, _, e) = self.bump();
            Ok(e)
        } else {
            Err(self.err_here(what))
        }
    }

    fn span(&self, s: usize, e: usize) -> Span {
        self.pos.span(s, e)
    }

    fn expr(&mut self, min_bp: u8) -> PResult<Ast> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            let (s, e) = self.here();
            return Err(Diagnostic::error(
                codes::UNEXPECTED_TOKEN,
                "expression nested too deeply",
                self.span(s, e),
            ));
        }
        let r = self.expr_inner(min_bp);
        self.depth -= 1;
        r
    }

    fn expr_inner(&mut self, min_bp: u8) -> PResult<Ast> {
        let (start, _) = self.here();
        let mut lhs = self.prefix()?;
        loop {
            let op = match self.peek() {
                Tok::Op(o) => *o,
                Tok::Ident(s) if s == "and" => "and",
                Tok::Ident(s) if s == "or" => "or",
                _ => break,
            };
            let (op, l_bp, r_bp) = match op {
                "or" => (BinOp::Or, 1, 2),
                "and" => (BinOp::And, 3, 4),
                "<" => (BinOp::Lt, 7, 8),
                "<=" => (BinOp::Le, 7, 8),
                ">" => (BinOp::Gt, 7, 8),
                ">=" => (BinOp::Ge, 7, 8),
                "==" => (BinOp::Eq, 7, 8),
                "<>" => (BinOp::Ne, 7, 8),
                "+" => (BinOp::Add, 9, 10),
                "-" => (BinOp::Sub, 9, 10),
                "*" => (BinOp::Mul, 11, 12),
                "/" => (BinOp::Div, 11, 12),
                // Right-associative: the right side binds at the same level.
                "^" => (BinOp::Pow, 16, 15),
                _ => break,
            };
            if l_bp < min_bp {
                break;
            }
            self.bump();
            let rhs = self.expr(r_bp)?;
            let end = self.span_end(&rhs);
            lhs = Ast {
                kind: AstKind::Binary(op, Box::new(lhs), Box::new(rhs)),
                span: self.span(start, end),
            };
        }
        Ok(lhs)
    }

    /// The string offset where an AST ends (recovered from its span).
    fn span_end(&self, a: &Ast) -> usize {
        if self.pos.exact {
            (a.span.end - self.pos.offset) as usize
        } else {
            self.toks[self.i.saturating_sub(1)].2
        }
    }

    fn prefix(&mut self) -> PResult<Ast> {
        let (s, e) = self.here();
        match self.peek().clone() {
            Tok::Num(v) => {
                self.bump();
                Ok(Ast {
                    kind: AstKind::Num(v),
                    span: self.span(s, e),
                })
            }
            Tok::Op("-") => {
                self.bump();
                // Unary minus binds tighter than * but looser than ^.
                let a = self.expr(13)?;
                let end = self.span_end(&a);
                Ok(Ast {
                    kind: AstKind::Unary(UnOp::Neg, Box::new(a)),
                    span: self.span(s, end),
                })
            }
            Tok::Op("+") => {
                self.bump();
                self.expr(13)
            }
            Tok::LParen => {
                self.bump();
                self.open.push(s);
                let mut a = self.expr(0)?;
                let end = self.expect(Tok::RParen, "`)`")?;
                self.open.pop();
                a.span = self.span(s, end);
                Ok(a)
            }
            Tok::Ident(name) => match name.as_str() {
                "not" => {
                    self.bump();
                    let a = self.expr(5)?;
                    let end = self.span_end(&a);
                    Ok(Ast {
                        kind: AstKind::Unary(UnOp::Not, Box::new(a)),
                        span: self.span(s, end),
                    })
                }
                "if" => {
                    self.bump();
                    self.if_rest(s)
                }
                "time" => {
                    self.bump();
                    Ok(Ast {
                        kind: AstKind::Time,
                        span: self.span(s, e),
                    })
                }
                "then" | "else" | "elseif" | "and" | "or" | "in" => Err(self.err_here("an operand")),
                _ => self.name_or_call(),
            },
            _ => Err(self.err_here("an operand")),
        }
    }

    fn if_rest(&mut self, start: usize) -> PResult<Ast> {
        let c = self.expr(0)?;
        self.keyword("then")?;
        let a = self.expr(0)?;
        let b = match self.peek() {
            Tok::Ident(k) if k == "elseif" => {
                let (s2, _) = self.here();
                self.bump();
                self.if_rest(s2)?
            }
            _ => {
                self.keyword("else")?;
                self.expr(0)?
            }
        };
        let end = self.span_end(&b);
        Ok(Ast {
            kind: AstKind::If(Box::new(c), Box::new(a), Box::new(b)),
            span: self.span(start, end),
        })
    }

    fn keyword(&mut self, k: &str) -> PResult<()> {
        match self.peek() {
            Tok::Ident(s) if s == k => {
                self.bump();
                Ok(())
            }
            _ => Err(self.err_here(&format!("`{k}`"))),
        }
    }

    fn ident(&mut self) -> PResult<Ident> {
        match self.peek().clone() {
            Tok::Ident(name) => {
                let (_, s, e) = self.bump();
                Ok(Ident {
                    name,
                    span: self.span(s, e),
                })
            }
            _ => Err(self.err_here("a name")),
        }
    }

    fn name_or_call(&mut self) -> PResult<Ast> {
        let (start, _) = self.here();
        let first = self.ident()?;
        if *self.peek() == Tok::LParen {
            let (ps, _) = self.here();
            self.bump();
            self.open.push(ps);
            let mut args = Vec::new();
            if *self.peek() != Tok::RParen {
                loop {
                    args.push(self.expr(0)?);
                    if *self.peek() == Tok::Comma {
                        self.bump();
                        continue;
                    }
                    break;
                }
            }
            let end = self.expect(Tok::RParen, "`,` or `)`")?;
            self.open.pop();
            return Ok(Ast {
                kind: AstKind::Call(first, args),
                span: self.span(start, end),
            });
        }
        let name = self.name_rest(start, first)?;
        let span = name.span;
        Ok(Ast {
            kind: AstKind::Name(name),
            span,
        })
    }

    fn name_rest(&mut self, start: usize, first: Ident) -> PResult<Name> {
        let mut segments = Vec::new();
        let mut ident = first;
        let mut end;
        loop {
            end = self.toks[self.i - 1].2;
            let mut index = None;
            if *self.peek() == Tok::LBracket {
                let (bs, _) = self.here();
                self.bump();
                self.open.push(bs);
                index = Some(Box::new(self.expr(0)?));
                end = self.expect(Tok::RBracket, "`]`")?;
                self.open.pop();
            }
            segments.push(Segment { ident, index });
            if *self.peek() == Tok::Dot {
                self.bump();
                ident = self.ident()?;
            } else {
                break;
            }
        }
        Ok(Name {
            segments,
            span: self.span(start, end),
        })
    }

    fn finish(&mut self) -> PResult<()> {
        if *self.peek() == Tok::Eof {
            Ok(())
        } else if *self.peek() == Tok::RParen {
            let (s, e) = self.here();
            Err(Diagnostic::error(
                codes::UNEXPECTED_TOKEN,
                "unmatched `)`",
                self.span(s, e),
            ))
        } else {
            Err(self.err_here("an operator or the end of the expression"))
        }
    }
}

fn parser<'a>(text: &str, pos: &'a StrPos) -> PResult<Parser<'a>> {
    let lexed = lex(text, pos)?;
    Ok(Parser {
        toks: lexed.toks,
        i: 0,
        pos,
        depth: 0,
        open: Vec::new(),
    })
}

fn empty_check(text: &str, pos: &StrPos, what: &str) -> PResult<()> {
    if text.trim().is_empty() {
        Err(Diagnostic::error(
            codes::UNEXPECTED_END,
            format!("empty {what}"),
            pos.span(0, text.len()),
        ))
    } else {
        Ok(())
    }
}

/// Parses a single expression.
pub fn parse_expr(text: &str, pos: &StrPos) -> PResult<Ast> {
    empty_check(text, pos, "expression")?;
    let mut p = parser(text, pos)?;
    let e = p.expr(0)?;
    p.finish()?;
    Ok(e)
}

/// Parses `lhs = rhs`.
pub fn parse_equation(text: &str, pos: &StrPos) -> PResult<EquationAst> {
    empty_check(text, pos, "equation")?;
    let mut p = parser(text, pos)?;
    let lhs = p.expr(0)?;
    if *p.peek() != Tok::Assign {
        if *p.peek() == Tok::Eof && p.open.is_empty() {
            return Err(
                Diagnostic::error(codes::NO_EQUALS, "an equation needs `=`", pos.span(0, text.len()))
                    .with_help("write `lhs = rhs`; `==` is the comparison operator"),
            );
        }
        return Err(p.err_here("`=`"));
    }
    p.bump();
    let rhs = p.expr(0)?;
    p.finish()?;
    Ok(EquationAst {
        lhs,
        rhs,
        span: pos.span(0, text.len()),
    })
}

/// Parses a `when` statement: `x = e` or `reinit(x, e)`.
pub fn parse_statement(text: &str, pos: &StrPos) -> PResult<StatementAst> {
    empty_check(text, pos, "statement")?;
    let mut p = parser(text, pos)?;
    let lhs = p.expr(0)?;
    let span = pos.span(0, text.len());
    if *p.peek() == Tok::Assign {
        p.bump();
        let value = p.expr(0)?;
        p.finish()?;
        return match lhs.kind {
            AstKind::Name(target) => Ok(StatementAst::Assign { target, value, span }),
            _ => Err(Diagnostic::error(
                codes::BAD_WHEN_STATEMENT,
                "the left side of an assignment must be a variable name",
                lhs.span,
            )),
        };
    }
    p.finish()?;
    if let AstKind::Call(f, mut args) = lhs.kind {
        if f.name == "reinit" {
            if args.len() != 2 {
                return Err(Diagnostic::error(
                    codes::BAD_WHEN_STATEMENT,
                    "`reinit` takes two arguments: reinit(x, value)",
                    lhs.span,
                ));
            }
            let value = args.pop().expect("two arguments");
            let target = args.pop().expect("two arguments");
            return match target.kind {
                AstKind::Name(target) => Ok(StatementAst::Reinit { target, value, span }),
                _ => Err(Diagnostic::error(
                    codes::BAD_WHEN_STATEMENT,
                    "the first argument of `reinit` must be a variable",
                    target.span,
                )),
            };
        }
    }
    Err(Diagnostic::error(
        codes::BAD_WHEN_STATEMENT,
        "a `when` statement is `variable = value` or `reinit(x, value)`",
        span,
    ))
}

/// Parses `i in a:b`.
pub fn parse_range(text: &str, pos: &StrPos) -> PResult<RangeAst> {
    empty_check(text, pos, "range")?;
    let mut p = parser(text, pos)?;
    let var = p.ident()?;
    p.keyword("in")?;
    let from = p.expr(0)?;
    p.expect(Tok::Colon, "`:`")?;
    let to = p.expr(0)?;
    p.finish()?;
    Ok(RangeAst {
        var,
        from,
        to,
        span: pos.span(0, text.len()),
    })
}

/// Parses a name such as `cap[i].port` (used by `connect`).
pub fn parse_name(text: &str, pos: &StrPos) -> PResult<Name> {
    empty_check(text, pos, "name")?;
    let mut p = parser(text, pos)?;
    let (start, _) = p.here();
    let first = p.ident()?;
    let n = p.name_rest(start, first)?;
    p.finish()?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pos() -> StrPos {
        StrPos {
            source: 0,
            offset: 100,
            exact: true,
            whole: Span::new(0, 99, 200),
        }
    }

    #[test]
    fn precedence_and_spans() {
        let e = parse_expr("a + b*c^2^3", &pos()).unwrap();
        assert_eq!(e.text(), "a + b * c ^ 2 ^ 3");
        let AstKind::Binary(BinOp::Add, _, r) = &e.kind else {
            panic!("not add")
        };
        assert_eq!((r.span.start, r.span.end), (104, 111));
        let AstKind::Binary(BinOp::Mul, _, p) = &r.kind else {
            panic!("not mul")
        };
        let AstKind::Binary(BinOp::Pow, _, p2) = &p.kind else {
            panic!("not pow")
        };
        assert!(matches!(p2.kind, AstKind::Binary(BinOp::Pow, _, _)));
    }

    #[test]
    fn unary_minus_and_power() {
        let e = parse_expr("-x^2", &pos()).unwrap();
        assert!(matches!(e.kind, AstKind::Unary(UnOp::Neg, _)));
        let e = parse_expr("2*-x", &pos()).unwrap();
        assert!(matches!(e.kind, AstKind::Binary(BinOp::Mul, _, _)));
    }

    #[test]
    fn names_calls_if() {
        let e = parse_expr(
            "if a.b[i+1].T > 3 and not c then der(x) elseif y then 1 else noEvent(max(p, q))",
            &pos(),
        )
        .unwrap();
        assert!(matches!(e.kind, AstKind::If(..)));
        let eq = parse_equation("C*der(T) = port.Q_flow", &pos()).unwrap();
        assert_eq!(eq.rhs.text(), "port.Q_flow");
        assert_eq!((eq.rhs.span.start, eq.rhs.span.end), (111, 122));
    }

    #[test]
    fn errors() {
        assert_eq!(parse_expr("(a + b", &pos()).unwrap_err().code, codes::UNCLOSED_PAREN);
        assert_eq!(parse_expr("a +", &pos()).unwrap_err().code, codes::UNEXPECTED_END);
        assert_eq!(parse_expr("a b", &pos()).unwrap_err().code, codes::UNEXPECTED_TOKEN);
        assert_eq!(parse_expr("a $ b", &pos()).unwrap_err().code, codes::BAD_CHARACTER);
        assert_eq!(parse_equation("a + b", &pos()).unwrap_err().code, codes::NO_EQUALS);
        let d = parse_expr("a * * b", &pos()).unwrap_err();
        assert_eq!((d.span.start, d.span.end), (104, 105));
    }

    #[test]
    fn statements_and_ranges() {
        assert!(matches!(
            parse_statement("on = 0", &pos()).unwrap(),
            StatementAst::Assign { .. }
        ));
        assert!(matches!(
            parse_statement("reinit(x, 0.0)", &pos()).unwrap(),
            StatementAst::Reinit { .. }
        ));
        let r = parse_range("i in 1:N-1", &pos()).unwrap();
        assert_eq!(r.to.text(), "N - 1");
        assert_eq!(parse_name("cap[3].port", &pos()).unwrap().text(), "cap[3].port");
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_crash() {
        let s = "(".repeat(5000) + "1" + &")".repeat(5000);
        assert!(parse_expr(&s, &pos()).is_err());
    }
}
