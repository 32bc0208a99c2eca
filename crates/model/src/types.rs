//! Component types: `extends` merged, declarations resolved, units parsed,
//! equations compiled once into templates (`TExpr`) with every name resolved
//! and every dimension checked. Flattening only substitutes.

use crate::codes;
use crate::csv::{read_csv, Csv, CsvError};
use crate::library::{FileCache, Library};
use kirchhoff_dae::{
    BinOp, Builtin, Diagnostic, Dimension, Extrapolation, FunctionRegistry, Interpolation, Span, TableData, UnOp, Unit,
};
use kirchhoff_syntax::doc::{suggest, Column, ComponentAst, ConnVarKind, ConnectAst, Sp, TableAst, ValueAst};
use kirchhoff_syntax::expr::{Ast, AstKind, Name, StatementAst};
use kirchhoff_syntax::units::{parse_unit, si_text, UnitDef};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A dimension, or `None` for a numeric literal that adopts its context.
pub(crate) type Dim = Option<Dimension>;

/// Built-in constants (the names of Modelica.Constants where they do not
/// collide with common variable names): value in SI and dimension as
/// exponents of m, kg, s, A, K, mol, cd. A declaration of the same name in
/// the component shadows the constant, so adding one never breaks a model.
pub(crate) const CONSTANTS: [(&str, f64, [i8; 7], &str); 7] = [
    ("pi", std::f64::consts::PI, [0; 7], "π"),
    ("e", std::f64::consts::E, [0; 7], "Euler's number"),
    (
        "g_n",
        9.80665,
        [1, 0, -2, 0, 0, 0, 0],
        "standard acceleration of gravity, m/s^2",
    ),
    (
        "sigma",
        5.670374419e-8,
        [0, 1, -3, 0, -4, 0, 0],
        "Stefan-Boltzmann constant, W/(m^2*K^4)",
    ),
    (
        "R_gas",
        8.314462618,
        [2, 1, -2, 0, -1, -1, 0],
        "molar gas constant, J/(mol*K)",
    ),
    ("k_B", 1.380649e-23, [2, 1, -2, 0, -1, 0, 0], "Boltzmann constant, J/K"),
    ("N_A", 6.02214076e23, [0, 0, 0, 0, 0, -1, 0], "Avogadro constant, 1/mol"),
];

fn constant(name: &str) -> Option<(f64, [i8; 7])> {
    CONSTANTS.iter().find(|c| c.0 == name).map(|c| (c.1, c.2))
}

/// An expression template: names resolved to paths through the instance tree.
#[derive(Clone, Debug)]
pub(crate) enum TExpr {
    Const(f64),
    Time,
    Initial,
    /// The index of the enclosing `for` block at this nesting depth (0 = outermost).
    ForIndex(usize),
    Ref(Box<RefT>),
    Der(Box<RefT>),
    Pre(Box<RefT>),
    Unary(UnOp, Box<TExpr>),
    Binary(BinOp, Box<TExpr>, Box<TExpr>),
    If(Box<TExpr>, Box<TExpr>, Box<TExpr>),
    Call(Builtin, Vec<TExpr>),
    /// A table of the component itself (local index).
    Table(usize, Vec<TExpr>),
    External(String, Vec<TExpr>),
    NoEvent(Box<TExpr>),
    /// `inStream(port.h)` of a stream variable of a port.
    InStream(Box<RefT>),
    /// `actualStream(port.h)` of a stream variable of a port.
    ActualStream(Box<RefT>),
}

/// A step into a child instance, with the array index if the child is an array.
#[derive(Clone, Debug)]
pub(crate) struct Hop {
    pub child: usize,
    pub index: Option<(TExpr, Span)>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Item {
    Var(usize),
    PortVar(usize, usize),
    Param(usize),
}

/// A resolved reference: hops through children, then an item of the last type.
#[derive(Clone, Debug)]
pub(crate) struct RefT {
    pub hops: Vec<Hop>,
    pub item: Item,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct PortVarT {
    pub name: String,
    pub kind: ConnVarKind,
    pub unit: Unit,
    /// The declared unit, in which start values are given.
    pub ud: UnitDef,
    pub nominal: Option<f64>,
    /// The connector's start guess, in SI.
    pub start: Option<f64>,
}

#[derive(Clone, Debug)]
pub(crate) struct PortT {
    pub name: String,
    pub connector: String,
    pub vars: Vec<PortVarT>,
    /// Signal variables of an output port are unknowns the component must define.
    pub output: bool,
    /// The flow variable that carries the port's stream variables (a stream connector has
    /// exactly one flow variable).
    pub stream_flow: Option<usize>,
    /// The flow below which stream mixing is regularised, in SI.
    pub eps: f64,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct ParamT {
    pub name: String,
    pub unit: UnitDef,
    pub dunit: Unit,
    pub default: Option<TExpr>,
    pub structural: bool,
    pub doc: String,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct VarT {
    pub name: String,
    pub discrete: bool,
    pub unit: UnitDef,
    pub dunit: Unit,
    pub start: Option<TExpr>,
    pub fixed: bool,
    pub irreducible: bool,
    pub state_select: kirchhoff_dae::StateSelect,
    pub nominal: Option<f64>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub input: bool,
    pub doc: String,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct TableT {
    pub name: String,
    pub data: TableData,
    pub interpolation: Interpolation,
    pub extrapolation: Extrapolation,
    pub arg_units: Vec<Unit>,
    pub unit: Unit,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) enum OverTarget {
    Param(usize),
    Start(usize),
    Fixed(usize),
    /// The start value of variable `.1` of port `.0`.
    PortStart(usize, usize),
}

#[derive(Clone, Debug)]
pub(crate) struct OverT {
    pub target: OverTarget,
    pub value: TExpr,
}

#[derive(Clone, Debug)]
pub(crate) struct InstT {
    pub name: String,
    pub ty: usize,
    /// Declared with `count` (an array of instances).
    pub array: bool,
    pub count: Option<(TExpr, Span)>,
    pub overrides: Vec<OverT>,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct EqT {
    pub lhs: TExpr,
    pub rhs: TExpr,
    pub span: Span,
}

/// One end of a connection: an own port (`hop == None`) or a child's port.
#[derive(Clone, Debug)]
pub(crate) struct EndT {
    /// The instances walked from the connecting component to the port's
    /// owner: empty for its own port, one hop for a child's port, more for a
    /// port deeper down (`a.b.port`).
    pub hops: Vec<Hop>,
    pub port: usize,
}

#[derive(Clone, Debug)]
pub(crate) struct ConnectT {
    pub ends: Vec<EndT>,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct ForT {
    pub from: TExpr,
    pub to: TExpr,
    pub connects: Vec<ConnectT>,
    pub equations: Vec<EqT>,
    pub fors: Vec<ForT>,
    pub whens: Vec<WhenT>,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct ActT {
    pub reinit: bool,
    pub target: RefT,
    pub value: TExpr,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct WhenT {
    pub cond: TExpr,
    pub actions: Vec<ActT>,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub(crate) struct InputT {
    pub var: usize,
    pub default: Option<TExpr>,
    pub table: Option<usize>,
    pub span: Span,
}

#[derive(Clone, Copy, Debug)]
enum Sym {
    Var(usize),
    Param(usize),
    Port(usize),
    Inst(usize),
    Table(usize),
}

/// A compiled component type.
#[derive(Debug)]
pub(crate) struct CompType {
    pub name: String,
    pub span: Span,
    pub ports: Vec<PortT>,
    pub params: Vec<ParamT>,
    pub vars: Vec<VarT>,
    pub tables: Vec<TableT>,
    pub insts: Vec<InstT>,
    pub eqs: Vec<EqT>,
    pub connects: Vec<ConnectT>,
    pub fors: Vec<ForT>,
    pub whens: Vec<WhenT>,
    pub inputs: Vec<InputT>,
    syms: HashMap<String, Sym>,
}

impl CompType {
    fn new(name: String, span: Span) -> Self {
        CompType {
            name,
            span,
            ports: Vec::new(),
            params: Vec::new(),
            vars: Vec::new(),
            tables: Vec::new(),
            insts: Vec::new(),
            eqs: Vec::new(),
            connects: Vec::new(),
            fors: Vec::new(),
            whens: Vec::new(),
            inputs: Vec::new(),
            syms: HashMap::new(),
        }
    }

    fn sym_names(&self) -> impl Iterator<Item = &str> {
        self.syms.keys().map(|s| s.as_str())
    }
}

/// Formats a dimension for messages, with the derived unit name if any.
pub(crate) fn fmt_dim(d: Dimension) -> String {
    if d.is_none() {
        return "1 (dimensionless)".into();
    }
    let named = si_text(d);
    let base = d.to_string();
    if named != base {
        format!("{named} ({base})")
    } else {
        base
    }
}

/// Converts a unit string's error to a diagnostic pointing into the string.
fn unit_error(unit: &Sp<String>, at: usize, len: usize, msg: String) -> Diagnostic {
    let s = unit.span;
    let span = if s.end >= s.start + 2 {
        let st = (s.start + 1 + at as u32).min(s.end - 1);
        Span::new(s.source, st, (st + len.max(1) as u32).min(s.end - 1).max(st + 1))
    } else {
        s
    };
    Diagnostic::error(codes::UNKNOWN_UNIT, msg, span)
}

/// Parses a declared unit (no `degC`).
pub(crate) fn declared_unit(unit: &Option<Sp<String>>, diags: &mut Vec<Diagnostic>) -> (UnitDef, Unit) {
    let Some(u) = unit else {
        return (UnitDef::ONE, Unit::dimensionless());
    };
    match parse_unit(&u.value) {
        Ok(d) if d.offset != 0.0 => {
            diags.push(
                Diagnostic::error(codes::DEGC_DECLARED, "`degC` cannot be a declared unit", u.span)
                    .with_help("declare K, give values as { value = 20, unit = \"degC\" }"),
            );
            (
                UnitDef { offset: 0.0, ..d },
                Unit {
                    dimension: Dimension::TEMPERATURE,
                    text: "K".into(),
                },
            )
        }
        Ok(d) => {
            let text = if d.scale == 1.0 && u.value.trim() != "1" {
                u.value.trim().to_string()
            } else {
                si_text(d.dimension)
            };
            (
                d,
                Unit {
                    dimension: d.dimension,
                    text,
                },
            )
        }
        Err(e) => {
            diags.push(unit_error(u, e.at, e.len, e.message));
            (UnitDef::ONE, Unit::dimensionless())
        }
    }
}

/// Parses a unit for values (tables, `{ value, unit }`): `degC` allowed.
fn value_unit(u: &Sp<String>, diags: &mut Vec<Diagnostic>) -> Option<UnitDef> {
    match parse_unit(&u.value) {
        Ok(d) => Some(d),
        Err(e) => {
            diags.push(unit_error(u, e.at, e.len, e.message));
            None
        }
    }
}

fn si_unit(d: &UnitDef) -> Unit {
    Unit {
        dimension: d.dimension,
        text: si_text(d.dimension),
    }
}

/// Everything needed to compile types.
pub(crate) struct Env<'a> {
    pub cache: &'a FileCache,
    pub lib: &'a Library,
    pub registry: &'a FunctionRegistry,
    pub types: Vec<CompType>,
    pub by_name: HashMap<String, usize>,
    in_progress: Vec<String>,
    csv: HashMap<PathBuf, Result<Csv, CsvError>>,
    /// Connectors whose stream declaration was already reported, so that each is reported
    /// once however many ports use it.
    stream_reported: std::collections::HashSet<String>,
}

/// How deep `for` blocks may nest (the index values travel in a fixed array).
pub(crate) const MAX_FOR_DEPTH: usize = 4;

struct Scope<'t> {
    t: &'t CompType,
    /// Index names of the enclosing `for` blocks, outermost first.
    for_var: Vec<&'t str>,
    in_when: bool,
}

impl<'a> Env<'a> {
    pub fn new(cache: &'a FileCache, lib: &'a Library, registry: &'a FunctionRegistry) -> Self {
        Env {
            cache,
            lib,
            registry,
            types: Vec::new(),
            by_name: HashMap::new(),
            in_progress: Vec::new(),
            csv: HashMap::new(),
            stream_reported: std::collections::HashSet::new(),
        }
    }

    fn file_dir(&self, source: u32) -> PathBuf {
        self.lib
            .files
            .iter()
            .map(|&f| &self.cache.files[f])
            .find(|f| f.ast.source == source)
            .and_then(|f| f.path.parent().map(Path::to_path_buf))
            .unwrap_or_default()
    }

    /// `extends` merged into one declaration list (bases first).
    fn merged(&self, ast: &ComponentAst, stack: &mut Vec<String>, diags: &mut Vec<Diagnostic>) -> ComponentAst {
        if ast.extends.is_empty() {
            return ast.clone();
        }
        let mut out = ComponentAst {
            name: ast.name.clone(),
            doc: ast.doc.clone(),
            span: ast.span,
            ..Default::default()
        };
        for b in &ast.extends {
            if stack.contains(&b.name) {
                diags.push(
                    Diagnostic::error(
                        codes::EXTENDS_CYCLE,
                        format!("`extends` cycle: {} -> {}", stack.join(" -> "), b.name),
                        b.span,
                    )
                    .with_help("a component cannot extend itself, directly or through its bases"),
                );
                continue;
            }
            let Some(base) = self.lib.component(self.cache, &b.name) else {
                let mut d = Diagnostic::error(
                    codes::UNKNOWN_TYPE,
                    format!("unknown component type `{}`", b.name),
                    b.span,
                );
                if let Some(h) = suggest(&b.name, self.lib.components.keys().map(|s| s.as_str())) {
                    d = d.with_help(h);
                }
                diags.push(d);
                continue;
            };
            stack.push(b.name.clone());
            let m = self.merged(base, stack, diags);
            stack.pop();
            out.ports.extend(m.ports);
            out.parameters.extend(m.parameters);
            out.variables.extend(m.variables);
            out.discrete.extend(m.discrete);
            out.equations.extend(m.equations);
            out.tables.extend(m.tables);
            out.instances.extend(m.instances);
            out.connects.extend(m.connects);
            out.fors.extend(m.fors);
            out.whens.extend(m.whens);
            out.inputs.extend(m.inputs);
        }
        out.ports.extend(ast.ports.iter().cloned());
        out.parameters.extend(ast.parameters.iter().cloned());
        out.variables.extend(ast.variables.iter().cloned());
        out.discrete.extend(ast.discrete.iter().cloned());
        out.equations.extend(ast.equations.iter().cloned());
        out.tables.extend(ast.tables.iter().cloned());
        out.instances.extend(ast.instances.iter().cloned());
        out.connects.extend(ast.connects.iter().cloned());
        out.fors.extend(ast.fors.iter().cloned());
        out.whens.extend(ast.whens.iter().cloned());
        out.inputs.extend(ast.inputs.iter().cloned());
        out
    }

    /// Compiles a component type by name (memoised). `use_span` is where it is
    /// referenced, for the "unknown type" error.
    pub fn type_by_name(&mut self, name: &str, use_span: Span, diags: &mut Vec<Diagnostic>) -> Option<usize> {
        if let Some(&i) = self.by_name.get(name) {
            return Some(i);
        }
        if self.in_progress.iter().any(|n| n == name) {
            diags.push(Diagnostic::error(
                codes::RECURSIVE,
                format!(
                    "component `{name}` contains itself: {} -> {name}",
                    self.in_progress.join(" -> ")
                ),
                use_span,
            ));
            return None;
        }
        let Some(ast) = self.lib.component(self.cache, name) else {
            let mut d = Diagnostic::error(
                codes::UNKNOWN_TYPE,
                format!("unknown component type `{name}`"),
                use_span,
            );
            if let Some(h) = suggest(name, self.lib.components.keys().map(|s| s.as_str())) {
                d = d.with_help(h);
            }
            diags.push(d);
            return None;
        };
        if ast.partial {
            diags.push(
                Diagnostic::error(
                    codes::PARTIAL_INSTANCE,
                    format!("component `{name}` is partial: a base to extend, not to instantiate"),
                    use_span,
                )
                .with_help(format!("instantiate a component that has `extends = [\"{name}\"]`")),
            );
            return None;
        }
        self.in_progress.push(name.to_string());
        let t = self.compile(ast, name.to_string(), diags);
        self.in_progress.pop();
        self.types.push(t);
        let i = self.types.len() - 1;
        self.by_name.insert(name.to_string(), i);
        Some(i)
    }

    /// Compiles the system of a system file.
    pub fn system(&mut self, ast: &ComponentAst, diags: &mut Vec<Diagnostic>) -> usize {
        let name = ast
            .name
            .as_ref()
            .map(|n| n.name.clone())
            .unwrap_or_else(|| "system".into());
        let t = self.compile(ast, name, diags);
        self.types.push(t);
        self.types.len() - 1
    }

    fn declare(
        &self,
        t: &mut CompType,
        name: &str,
        span: Span,
        sym: Sym,
        first_spans: &mut HashMap<String, Span>,
        diags: &mut Vec<Diagnostic>,
    ) -> bool {
        if let Some(&prev) = first_spans.get(name) {
            // Report at whichever of the two comes later in the file.
            let (later, earlier) = if (prev.source, prev.start) > (span.source, span.start) {
                (prev, span)
            } else {
                (span, prev)
            };
            diags.push(
                Diagnostic::error(
                    codes::DUPLICATE,
                    format!("`{name}` is declared twice in `{}`", t.name),
                    later,
                )
                .with_label(earlier, "first declared here"),
            );
            return false;
        }
        first_spans.insert(name.to_string(), span);
        t.syms.insert(name.to_string(), sym);
        true
    }

    fn compile(&mut self, ast0: &ComponentAst, name: String, diags: &mut Vec<Diagnostic>) -> CompType {
        let mut stack = vec![name.clone()];
        let ast = self.merged(ast0, &mut stack, diags);
        let mut t = CompType::new(name, ast.span);
        let mut first: HashMap<String, Span> = HashMap::new();

        // Declarations first, so that equations can refer to anything.
        for p in &ast.ports {
            let Some(conn) = self.lib.connector(self.cache, &p.ty.name) else {
                let mut d = Diagnostic::error(
                    codes::UNKNOWN_CONNECTOR,
                    format!("unknown connector type `{}`", p.ty.name),
                    p.ty.span,
                );
                if let Some(h) = suggest(&p.ty.name, self.lib.connectors.keys().map(|s| s.as_str())) {
                    d = d.with_help(h);
                }
                diags.push(d);
                continue;
            };
            let mut vars = Vec::new();
            for v in &conn.vars {
                let (ud, mut unit) = declared_unit(&v.unit, diags);
                if let Some((_, u)) = p.units.iter().find(|(n, _)| n.name == v.name.name) {
                    if v.kind != ConnVarKind::Signal {
                        diags.push(Diagnostic::error(
                            codes::BAD_VALUE,
                            "only signal variables can be given a unit by the port",
                            u.span,
                        ));
                    }
                    unit = declared_unit(&Some(u.clone()), diags).1;
                }
                vars.push(PortVarT {
                    name: v.name.name.clone(),
                    kind: v.kind,
                    unit,
                    ud,
                    nominal: v.nominal.as_ref().map(|n| ud.to_si(n.value)),
                    start: v.start.as_ref().map(|n| ud.to_si(n.value)),
                });
            }
            let (stream_flow, eps) = self.stream_flow(conn, &vars, diags);
            for (n, _) in &p.units {
                if !conn.vars.iter().any(|v| v.name.name == n.name) {
                    diags.push(Diagnostic::error(
                        codes::UNDEFINED_NAME,
                        format!("connector `{}` has no variable `{}`", conn.name.name, n.name),
                        n.span,
                    ));
                }
            }
            let dir = p.direction.as_ref().or(conn.causality.as_ref());
            let output = match dir.map(|d| d.value.as_str()) {
                None | Some("input") => false,
                Some("output") => true,
                Some(other) => {
                    diags.push(Diagnostic::error(
                        codes::BAD_CAUSALITY,
                        format!("causality must be \"input\" or \"output\", not \"{other}\""),
                        dir.map(|d| d.span).unwrap_or(p.span),
                    ));
                    false
                }
            };
            let idx = t.ports.len();
            if self.declare(&mut t, &p.name.name, p.name.span, Sym::Port(idx), &mut first, diags) {
                t.ports.push(PortT {
                    name: p.name.name.clone(),
                    connector: conn.name.name.clone(),
                    vars,
                    output,
                    stream_flow,
                    eps,
                    span: p.name.span,
                });
            }
        }
        for p in &ast.parameters {
            let (unit, dunit) = declared_unit(&p.unit, diags);
            let idx = t.params.len();
            if self.declare(&mut t, &p.name.name, p.name.span, Sym::Param(idx), &mut first, diags) {
                t.params.push(ParamT {
                    name: p.name.name.clone(),
                    unit,
                    dunit,
                    default: None,
                    structural: p.structural,
                    doc: p.doc.clone(),
                    span: p.name.span,
                });
            }
        }
        for (discrete, list) in [(false, &ast.variables), (true, &ast.discrete)] {
            for v in list {
                let (unit, dunit) = declared_unit(&v.unit, diags);
                let idx = t.vars.len();
                if self.declare(&mut t, &v.name.name, v.name.span, Sym::Var(idx), &mut first, diags) {
                    t.vars.push(VarT {
                        name: v.name.name.clone(),
                        discrete,
                        unit,
                        dunit,
                        start: None,
                        fixed: v.fixed.unwrap_or(false),
                        irreducible: v.irreducible.unwrap_or(false),
                        state_select: v.state_select.unwrap_or_default(),
                        nominal: v.nominal.as_ref().map(|n| unit.to_si(n.value)),
                        min: v.min.as_ref().map(|n| unit.to_si(n.value)),
                        max: v.max.as_ref().map(|n| unit.to_si(n.value)),
                        input: false,
                        doc: v.doc.clone(),
                        span: v.name.span,
                    });
                }
            }
        }
        for inp in &ast.inputs {
            let (unit, dunit) = declared_unit(&inp.unit, diags);
            let idx = t.vars.len();
            if self.declare(&mut t, &inp.name.name, inp.name.span, Sym::Var(idx), &mut first, diags) {
                t.vars.push(VarT {
                    name: inp.name.name.clone(),
                    discrete: false,
                    unit,
                    dunit,
                    start: None,
                    fixed: false,
                    irreducible: false,
                    state_select: Default::default(),
                    nominal: None,
                    min: None,
                    max: None,
                    input: true,
                    doc: inp.doc.clone(),
                    span: inp.name.span,
                });
            }
        }
        for tb in &ast.tables {
            if let Some(tt) = self.table(tb, diags) {
                let idx = t.tables.len();
                if self.declare(&mut t, &tb.name.name, tb.name.span, Sym::Table(idx), &mut first, diags) {
                    t.tables.push(tt);
                }
            }
        }
        // Child types, then the instance declarations.
        let mut inst_asts = Vec::new();
        for inst in &ast.instances {
            let Some(ty) = self.type_by_name(&inst.ty.name, inst.ty.span, diags) else {
                continue;
            };
            let idx = t.insts.len();
            if self.declare(
                &mut t,
                &inst.name.name,
                inst.name.span,
                Sym::Inst(idx),
                &mut first,
                diags,
            ) {
                t.insts.push(InstT {
                    name: inst.name.name.clone(),
                    ty,
                    array: inst.count.is_some(),
                    count: None,
                    overrides: Vec::new(),
                    span: inst.name.span,
                });
                inst_asts.push(inst);
            }
        }

        // Values, which may refer to any declaration.
        let mut defaults = Vec::new();
        for p in &ast.parameters {
            let Some(&Sym::Param(i)) = t.syms.get(&p.name.name) else {
                continue;
            };
            if let Some(v) = &p.default {
                let target = (t.params[i].unit, t.params[i].dunit.dimension);
                let sc = Scope {
                    t: &t,
                    for_var: Vec::new(),
                    in_when: false,
                };
                if let Some(e) = self.value(&sc, v, target, "a parameter value", diags) {
                    if refers_to_vars(&e) {
                        diags.push(not_constant(v.span(), "a parameter value"));
                        continue;
                    }
                    defaults.push((i, e));
                }
            }
        }
        for (i, e) in defaults {
            t.params[i].default = Some(e);
        }
        let mut starts = Vec::new();
        for v in ast.variables.iter().chain(&ast.discrete) {
            let Some(&Sym::Var(i)) = t.syms.get(&v.name.name) else {
                continue;
            };
            if let Some(s) = &v.start {
                let target = (t.vars[i].unit, t.vars[i].dunit.dimension);
                let sc = Scope {
                    t: &t,
                    for_var: Vec::new(),
                    in_when: false,
                };
                if let Some(e) = self.value(&sc, s, target, "a start value", diags) {
                    if refers_to_vars(&e) {
                        diags.push(Diagnostic::error(
                            codes::BAD_START,
                            "a start value may depend only on parameters",
                            s.span(),
                        ));
                    } else {
                        starts.push((i, e));
                    }
                }
            }
        }
        for (i, e) in starts {
            t.vars[i].start = Some(e);
        }
        for inp in &ast.inputs {
            let Some(&Sym::Var(var)) = t.syms.get(&inp.name.name) else {
                continue;
            };
            let target = (t.vars[var].unit, t.vars[var].dunit.dimension);
            let sc = Scope {
                t: &t,
                for_var: Vec::new(),
                in_when: false,
            };
            let default = match &inp.default {
                Some(v) => self.value(&sc, v, target, "an input value", diags),
                None => None,
            };
            let table = match &inp.table {
                Some(name) => match t.syms.get(&name.value) {
                    Some(&Sym::Table(ti)) => {
                        let tt = &t.tables[ti];
                        let ok = matches!(tt.data, TableData::OneD { .. })
                            && tt.arg_units.first().is_some_and(|u| u.dimension == Dimension::TIME);
                        if !ok {
                            diags.push(Diagnostic::error(
                                codes::BAD_TABLE,
                                format!(
                                    "table `{}` must be 1-D with arg_units = [\"s\"] to drive an input",
                                    name.value
                                ),
                                name.span,
                            ));
                        } else if tt.unit.dimension != target.1 {
                            diags.push(Diagnostic::error(
                                codes::UNIT_MISMATCH,
                                format!(
                                    "table `{}` gives {} but input `{}` is {}",
                                    name.value,
                                    fmt_dim(tt.unit.dimension),
                                    inp.name.name,
                                    fmt_dim(target.1)
                                ),
                                name.span,
                            ));
                        }
                        Some(ti)
                    }
                    _ => {
                        diags.push(Diagnostic::error(
                            codes::UNDEFINED_NAME,
                            format!("no table `{}` in this system", name.value),
                            name.span,
                        ));
                        None
                    }
                },
                None => None,
            };
            if default.is_none() && table.is_none() && inp.default.is_none() {
                diags.push(Diagnostic::error(
                    codes::MISSING_PARAM,
                    format!("input `{}` needs a `default` or a `table`", inp.name.name),
                    inp.name.span,
                ));
            }
            t.inputs.push(InputT {
                var,
                default,
                table,
                span: inp.name.span,
            });
        }
        let mut compiled_insts = Vec::new();
        for (k, inst) in inst_asts.iter().enumerate() {
            let sc = Scope {
                t: &t,
                for_var: Vec::new(),
                in_when: false,
            };
            let count = inst.count.as_ref().and_then(|c| {
                let e = self.value(&sc, c, (UnitDef::ONE, Dimension::NONE), "an instance count", diags)?;
                Some((e, c.span()))
            });
            let child = &self.types[t.insts[k].ty];
            let mut overs = Vec::new();
            for o in &inst.overrides {
                let target = match (child.syms.get(&o.target.name), o.attr.as_ref().map(|a| a.name.as_str())) {
                    (Some(&Sym::Port(p)), attr) if o.member.is_some() => {
                        let m = o.member.as_ref().expect("checked");
                        let port = &child.ports[p];
                        match (port.vars.iter().position(|v| v.name == m.name), attr) {
                            (Some(k), Some("start")) => {
                                let pv = &port.vars[k];
                                Some((OverTarget::PortStart(p, k), pv.ud, pv.unit.dimension))
                            }
                            (Some(_), _) => {
                                let span = o.attr.as_ref().map(|a| a.span).unwrap_or(o.span);
                                diags.push(
                                    Diagnostic::error(
                                        codes::UNKNOWN_OVERRIDE,
                                        format!(
                                            "cannot set `{}` of port variable `{}.{}`",
                                            attr.unwrap_or(""),
                                            o.target.name,
                                            m.name
                                        ),
                                        span,
                                    )
                                    .with_help("instances may set `start` of a port variable"),
                                );
                                None
                            }
                            (None, _) => {
                                let vars: Vec<&str> = port.vars.iter().map(|v| v.name.as_str()).collect();
                                diags.push(
                                    Diagnostic::error(
                                        codes::UNKNOWN_OVERRIDE,
                                        format!("port `{}` has no variable `{}`", o.target.name, m.name),
                                        m.span,
                                    )
                                    .with_help(format!(
                                        "variables of `{}`: {}",
                                        port.connector,
                                        vars.join(", ")
                                    )),
                                );
                                None
                            }
                        }
                    }
                    (Some(&Sym::Param(p)), None) => Some((
                        OverTarget::Param(p),
                        child.params[p].unit,
                        child.params[p].dunit.dimension,
                    )),
                    (Some(&Sym::Var(v)), Some("start")) => {
                        Some((OverTarget::Start(v), child.vars[v].unit, child.vars[v].dunit.dimension))
                    }
                    (Some(&Sym::Var(v)), Some("fixed")) => Some((OverTarget::Fixed(v), UnitDef::ONE, Dimension::NONE)),
                    (Some(&Sym::Var(_)), Some(a)) => {
                        let span = o.attr.as_ref().map(|a| a.span).unwrap_or(o.span);
                        diags.push(
                            Diagnostic::error(
                                codes::UNKNOWN_OVERRIDE,
                                format!("cannot set `{a}` of variable `{}`", o.target.name),
                                span,
                            )
                            .with_help("instances may set `start` and `fixed` of a variable"),
                        );
                        None
                    }
                    (Some(&Sym::Var(_)), None) => {
                        diags.push(
                            Diagnostic::error(
                                codes::UNKNOWN_OVERRIDE,
                                format!("`{}` is a variable of `{}`, not a parameter", o.target.name, child.name),
                                o.target.span,
                            )
                            .with_help(format!("set its start value with `{}.start = ...`", o.target.name)),
                        );
                        None
                    }
                    _ => {
                        let params: Vec<&str> = child.params.iter().map(|p| p.name.as_str()).collect();
                        let mut d = Diagnostic::error(
                            codes::UNKNOWN_OVERRIDE,
                            format!("`{}` has no parameter `{}`", child.name, o.target.name),
                            o.target.span,
                        );
                        d = match suggest(&o.target.name, params.iter().copied()) {
                            Some(h) => d.with_help(h),
                            None if params.is_empty() => d.with_help(format!("`{}` has no parameters", child.name)),
                            None => d.with_help(format!("parameters of `{}`: {}", child.name, params.join(", "))),
                        };
                        diags.push(d);
                        None
                    }
                };
                let Some((target, unit, dim)) = target else { continue };
                if let Some(value) = self.value(&sc, &o.value, (unit, dim), "an override", diags) {
                    if refers_to_vars(&value) {
                        diags.push(not_constant(o.value.span(), "an instance's parameter or start value"));
                        continue;
                    }
                    overs.push(OverT { target, value });
                }
            }
            compiled_insts.push((k, count, overs));
        }
        for (k, count, overs) in compiled_insts {
            t.insts[k].count = count;
            t.insts[k].overrides = overs;
        }

        // Equations, connections, `for` blocks and `when` clauses.
        let mut eqs = Vec::new();
        {
            let sc = Scope {
                t: &t,
                for_var: Vec::new(),
                in_when: false,
            };
            for e in &ast.equations {
                if let Some(eq) = self.equation(&sc, &e.lhs, &e.rhs, e.span, diags) {
                    eqs.push(eq);
                }
            }
        }
        t.eqs = eqs;
        let connects: Vec<ConnectT> = {
            let sc = Scope {
                t: &t,
                for_var: Vec::new(),
                in_when: false,
            };
            ast.connects
                .iter()
                .filter_map(|c| self.connect(&sc, c, diags))
                .collect()
        };
        t.connects = connects;
        let fors = ast
            .fors
            .iter()
            .filter_map(|f| self.for_block(&t, &[], f, diags))
            .collect();
        t.fors = fors;
        let whens = ast
            .whens
            .iter()
            .filter_map(|w| self.when_block(&t, &[], w, diags))
            .collect();
        t.whens = whens;
        t
    }

    /// The flow variable that carries a connector's streams and the regularisation flow
    /// `eps` of its mixing (in SI: the flow's `eps`, or 1e-4 of its `nominal`, or 1e-4).
    /// A connector with streams needs exactly one flow variable; that and a misplaced or
    /// non-positive `eps` are reported once per connector.
    fn stream_flow(
        &mut self,
        conn: &kirchhoff_syntax::doc::ConnectorAst,
        vars: &[PortVarT],
        diags: &mut Vec<Diagnostic>,
    ) -> (Option<usize>, f64) {
        let flows: Vec<usize> = (0..vars.len()).filter(|&i| vars[i].kind == ConnVarKind::Flow).collect();
        let has_stream = vars.iter().any(|v| v.kind == ConnVarKind::Stream);
        let first = self.stream_reported.insert(conn.name.name.clone());
        let mut eps = 1.0e-4;
        for (v, ast) in vars.iter().zip(&conn.vars) {
            let Some(e) = &ast.eps else { continue };
            if v.kind != ConnVarKind::Flow || !has_stream {
                if first {
                    diags.push(
                        Diagnostic::error(
                            codes::BAD_VALUE,
                            format!(
                                "`eps` of `{}`: only the flow variable of a stream connector has one",
                                v.name
                            ),
                            e.span,
                        )
                        .with_help("`eps` is the flow below which the mixing of stream variables is regularised"),
                    );
                }
            } else if !(e.value > 0.0 && e.value.is_finite()) {
                if first {
                    diags.push(Diagnostic::error(
                        codes::BAD_VALUE,
                        format!("`eps` must be a positive flow, not {}", e.value),
                        e.span,
                    ));
                }
            } else {
                eps = v.ud.to_si(e.value) - v.ud.to_si(0.0);
            }
        }
        if !has_stream {
            return (None, eps);
        }
        if flows.len() == 1 {
            let f = &vars[flows[0]];
            if conn.vars[flows[0]].eps.is_none() {
                eps = 1.0e-4 * f.nominal.unwrap_or(1.0).abs();
                if eps == 0.0 {
                    eps = 1.0e-4;
                }
            }
            return (Some(flows[0]), eps);
        }
        if first {
            let streams: Vec<String> = vars
                .iter()
                .filter(|v| v.kind == ConnVarKind::Stream)
                .map(|v| format!("`{}`", v.name))
                .collect();
            let mut d = Diagnostic::error(
                codes::STREAM_FLOW,
                format!(
                    "connector `{}` has stream variables but {} flow variables; a stream connector has exactly one",
                    conn.name.name,
                    if flows.is_empty() {
                        "no".to_string()
                    } else {
                        flows.len().to_string()
                    }
                ),
                conn.name.span,
            )
            .with_note(format!("its streams: {}", streams.join(", ")));
            for &i in &flows {
                d = d.with_label(conn.vars[i].span, "a flow variable");
            }
            d = d.with_help(if flows.is_empty() {
                "declare the flow that carries the streams, e.g. flow.m_flow = { unit = \"kg/s\" }"
            } else {
                "keep one flow per stream connector (an enthalpy flow follows from m_flow * actualStream(h))"
            });
            diags.push(d);
        }
        (None, eps)
    }

    /// Compiles a `for` block inside the blocks whose indices are `outer`.
    fn for_block<'t>(
        &self,
        t: &'t CompType,
        outer: &[&'t str],
        f: &'t kirchhoff_syntax::doc::ForAst,
        diags: &mut Vec<Diagnostic>,
    ) -> Option<ForT> {
        if outer.len() >= MAX_FOR_DEPTH {
            diags.push(Diagnostic::error(
                codes::FOR_DEPTH,
                format!("`for` blocks nest at most {MAX_FOR_DEPTH} deep"),
                f.range.span,
            ));
            return None;
        }
        // The bounds see the outer indices only.
        let sc0 = Scope {
            t,
            for_var: outer.to_vec(),
            in_when: false,
        };
        let from = self.expr(&sc0, &f.range.from, diags).map(|x| x.0);
        let to = self.expr(&sc0, &f.range.to, diags).map(|x| x.0);
        let mut vars = outer.to_vec();
        vars.push(f.range.var.name.as_str());
        let sc = Scope {
            t,
            for_var: vars.clone(),
            in_when: false,
        };
        let connects = f.connects.iter().filter_map(|c| self.connect(&sc, c, diags)).collect();
        let equations = f
            .equations
            .iter()
            .filter_map(|e| self.equation(&sc, &e.lhs, &e.rhs, e.span, diags))
            .collect();
        let fors = f
            .fors
            .iter()
            .filter_map(|g| self.for_block(t, &vars, g, diags))
            .collect();
        let whens = f
            .whens
            .iter()
            .filter_map(|w| self.when_block(t, &vars, w, diags))
            .collect();
        Some(ForT {
            from: from?,
            to: to?,
            connects,
            equations,
            fors,
            whens,
            span: f.range.span,
        })
    }

    /// Compiles a `when` clause inside the `for` blocks whose indices are `outer`.
    fn when_block<'t>(
        &self,
        t: &'t CompType,
        outer: &[&'t str],
        w: &kirchhoff_syntax::doc::WhenAst,
        diags: &mut Vec<Diagnostic>,
    ) -> Option<WhenT> {
        let sc = Scope {
            t,
            for_var: outer.to_vec(),
            in_when: true,
        };
        let cond = self.expr(&sc, &w.condition, diags);
        let mut actions = Vec::new();
        for a in &w.actions {
            if let Some(act) = self.action(&sc, a, diags) {
                actions.push(act);
            }
        }
        let (cond, _) = cond?;
        Some(WhenT {
            cond,
            actions,
            span: w.condition.span,
        })
    }

    fn table(&mut self, tb: &TableAst, diags: &mut Vec<Diagnostic>) -> Option<TableT> {
        let nd0 = diags.len();
        let arg_units: Vec<UnitDef> = tb
            .arg_units
            .iter()
            .map(|u| value_unit(u, diags).unwrap_or(UnitDef::ONE))
            .collect();
        let unit = match &tb.unit {
            Some(u) => value_unit(u, diags).unwrap_or(UnitDef::ONE),
            None => UnitDef::ONE,
        };
        let interpolation = match tb.interpolation.as_ref().map(|s| s.value.as_str()) {
            None | Some("linear") => Interpolation::Linear,
            Some("constant") => Interpolation::Constant,
            Some(o) => {
                let s = tb.interpolation.as_ref().map(|s| s.span).unwrap_or(tb.span);
                diags.push(
                    Diagnostic::error(codes::BAD_TABLE, format!("unknown interpolation `{o}`"), s)
                        .with_help("use \"linear\" or \"constant\""),
                );
                Interpolation::Linear
            }
        };
        let extrapolation = match tb.extrapolation.as_ref().map(|s| s.value.as_str()) {
            None | Some("hold") => Extrapolation::Hold,
            Some("linear") => Extrapolation::Linear,
            Some(o) => {
                let s = tb.extrapolation.as_ref().map(|s| s.span).unwrap_or(tb.span);
                diags.push(
                    Diagnostic::error(codes::BAD_TABLE, format!("unknown extrapolation `{o}`"), s)
                        .with_help("use \"hold\" or \"linear\""),
                );
                Extrapolation::Hold
            }
        };
        let csv = match &tb.csv {
            Some(p) => {
                let path = self.file_dir(p.span.source).join(&p.value);
                let entry = self.csv.entry(path.clone()).or_insert_with(|| read_csv(&path));
                match entry {
                    Ok(c) => Some(c as &Csv),
                    Err(e) => {
                        diags.push(Diagnostic::error(
                            codes::CSV_MISSING,
                            format!("cannot read CSV `{}`: {e}", path.display()),
                            p.span,
                        ));
                        return None;
                    }
                }
            }
            None => None,
        };
        let column = |c: &Option<Column>, what: &str, diags: &mut Vec<Diagnostic>| -> Option<(Vec<f64>, Span)> {
            match c {
                None => {
                    diags.push(Diagnostic::error(
                        codes::BAD_TABLE,
                        format!("table `{}` needs `{what}`", tb.name.name),
                        tb.name.span,
                    ));
                    None
                }
                Some(Column::Numbers(v, s)) => Some((v.clone(), *s)),
                Some(Column::Matrix(_, s)) => {
                    diags.push(Diagnostic::error(
                        codes::BAD_TABLE,
                        format!("`{what}` must be a list of numbers"),
                        *s,
                    ));
                    None
                }
                Some(Column::Name(n)) => match csv {
                    None => {
                        diags.push(Diagnostic::error(
                            codes::BAD_TABLE,
                            format!("`{what}` names a CSV column but the table has no `csv` file"),
                            n.span,
                        ));
                        None
                    }
                    Some(csv) => match csv.header.iter().position(|h| *h == n.value) {
                        Some(i) => Some((csv.columns[i].clone(), n.span)),
                        None => {
                            let mut d = Diagnostic::error(
                                codes::CSV_COLUMN,
                                format!("the CSV file has no column `{}`", n.value),
                                n.span,
                            );
                            d = match suggest(&n.value, csv.header.iter().map(|s| s.as_str())) {
                                Some(h) => d.with_help(h),
                                None => d.with_help(format!("columns: {}", csv.header.join(", "))),
                            };
                            diags.push(d);
                            None
                        }
                    },
                },
            }
        };
        let check_axis = |x: &[f64], s: Span, diags: &mut Vec<Diagnostic>| {
            if x.is_empty() {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    "a table axis needs at least one point",
                    s,
                ));
            } else if let Some(i) = x
                .windows(2)
                .position(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
            {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    format!("breakpoints must be strictly increasing: {} then {}", x[i], x[i + 1]),
                    s,
                ));
            }
        };
        let conv = |v: &mut [f64], u: &UnitDef| v.iter_mut().for_each(|x| *x = u.to_si(*x));
        let data = if tb.y.is_some() {
            let (mut x, xs) = column(&tb.x, "x", diags)?;
            let (mut y, ys) = column(&tb.y, "y", diags)?;
            let Some(Column::Matrix(rows, vs)) = &tb.values else {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    "a 2-D table needs `values` as rows [[...], [...]]",
                    tb.values.as_ref().map(|v| v.span()).unwrap_or(tb.name.span),
                ));
                return None;
            };
            if rows.len() != x.len() || rows.iter().any(|r| r.len() != y.len()) {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    format!("`values` must have {} rows of {} numbers (x by y)", x.len(), y.len()),
                    *vs,
                ));
                return None;
            }
            if arg_units.len() != 2 && !tb.arg_units.is_empty() {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    "a 2-D table needs two `arg_units`",
                    tb.arg_units[0].span,
                ));
            }
            check_axis(&x, xs, diags);
            check_axis(&y, ys, diags);
            conv(&mut x, arg_units.first().unwrap_or(&UnitDef::ONE));
            conv(&mut y, arg_units.get(1).unwrap_or(&UnitDef::ONE));
            let mut values: Vec<f64> = rows.iter().flatten().copied().collect();
            conv(&mut values, &unit);
            TableData::TwoD { x, y, values }
        } else {
            let (mut x, xs) = column(&tb.x, "x", diags)?;
            let (mut values, vs) = column(&tb.values, "values", diags)?;
            if values.len() != x.len() {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    format!("`values` has {} entries but `x` has {}", values.len(), x.len()),
                    vs,
                ));
                return None;
            }
            if arg_units.len() > 1 {
                diags.push(Diagnostic::error(
                    codes::BAD_TABLE,
                    "a 1-D table needs one `arg_units` entry",
                    tb.arg_units[1].span,
                ));
            }
            check_axis(&x, xs, diags);
            conv(&mut x, arg_units.first().unwrap_or(&UnitDef::ONE));
            conv(&mut values, &unit);
            TableData::OneD { x, values }
        };
        if diags.len() > nd0 {
            return None;
        }
        let n_args = if matches!(data, TableData::TwoD { .. }) { 2 } else { 1 };
        let mut au: Vec<Unit> = arg_units.iter().map(si_unit).collect();
        au.resize(n_args, Unit::dimensionless());
        Some(TableT {
            name: tb.name.name.clone(),
            data,
            interpolation,
            extrapolation,
            arg_units: au,
            unit: si_unit(&unit),
            span: tb.name.span,
        })
    }

    /// A value for a target of unit `unit` (dimension `dim`).
    fn value(
        &self,
        sc: &Scope,
        v: &ValueAst,
        target: (UnitDef, Dimension),
        what: &str,
        diags: &mut Vec<Diagnostic>,
    ) -> Option<TExpr> {
        let (unit, dim) = target;
        match v {
            ValueAst::Number(x, _) => Some(TExpr::Const(unit.to_si(*x))),
            ValueAst::Bool(b, _) => Some(TExpr::Const(if *b { 1.0 } else { 0.0 })),
            ValueAst::WithUnit { value, unit: u, span } => {
                let ud = value_unit(u, diags)?;
                if ud.dimension != dim {
                    diags.push(Diagnostic::error(
                        codes::UNIT_MISMATCH,
                        format!(
                            "{what} in `{}` is {}, but the target is {}",
                            u.value,
                            fmt_dim(ud.dimension),
                            fmt_dim(dim)
                        ),
                        *span,
                    ));
                    return None;
                }
                Some(TExpr::Const(ud.to_si(*value)))
            }
            ValueAst::Expr(a, _) => {
                let (e, d) = self.expr(sc, a, diags)?;
                if let Some(d) = d {
                    if d != dim {
                        diags.push(Diagnostic::error(
                            codes::UNIT_MISMATCH,
                            format!(
                                "{what} `{}` is {}, but the target is {}",
                                a.text(),
                                fmt_dim(d),
                                fmt_dim(dim)
                            ),
                            a.span,
                        ));
                        return None;
                    }
                }
                Some(e)
            }
        }
    }

    fn equation(&self, sc: &Scope, lhs: &Ast, rhs: &Ast, span: Span, diags: &mut Vec<Diagnostic>) -> Option<EqT> {
        let l = self.expr(sc, lhs, diags);
        let r = self.expr(sc, rhs, diags);
        let ((l, ld), (r, rd)) = (l?, r?);
        if let (Some(a), Some(b)) = (ld, rd) {
            if a != b {
                diags.push(
                    Diagnostic::error(
                        codes::UNIT_MISMATCH,
                        format!(
                            "unit mismatch: the left side is {} but the right side is {}",
                            fmt_dim(a),
                            fmt_dim(b)
                        ),
                        span,
                    )
                    .with_label(lhs.span, fmt_dim(a))
                    .with_label(rhs.span, fmt_dim(b)),
                );
                return None;
            }
        }
        Some(EqT { lhs: l, rhs: r, span })
    }

    fn connect(&self, sc: &Scope, c: &ConnectAst, diags: &mut Vec<Diagnostic>) -> Option<ConnectT> {
        let mut ends = Vec::new();
        let mut info: Vec<(&PortT, Span)> = Vec::new();
        let mut ok = true;
        for n in &c.ends {
            match self.port_ref(sc, n, diags) {
                Some((end, port)) => {
                    ends.push(end);
                    info.push((port, n.span));
                }
                None => ok = false,
            }
        }
        if !ok {
            return None;
        }
        let (p0, s0) = info[0];
        for &(p, s) in &info[1..] {
            if p.connector != p0.connector && !signals_compatible(p0, p) {
                let mut d = Diagnostic::error(
                    codes::CONNECTOR_MISMATCH,
                    format!("cannot connect a `{}` port to a `{}` port", p0.connector, p.connector),
                    s,
                )
                .with_label(s0, format!("this is a `{}`", p0.connector));
                if is_signal(p0) && is_signal(p) {
                    d = d.with_note(format!(
                        "signal connectors connect when they have the same variables in the same order; \
                         `{}` has {} and `{}` has {}",
                        p0.connector,
                        var_list(p0),
                        p.connector,
                        var_list(p)
                    ));
                }
                diags.push(d);
                return None;
            }
            for (a, b) in p0.vars.iter().zip(&p.vars) {
                let da = a.unit.dimension;
                let db = b.unit.dimension;
                // A dimensionless signal is generic and connects to any unit.
                if a.kind == ConnVarKind::Signal && da != db && !da.is_none() && !db.is_none() {
                    diags.push(
                        Diagnostic::error(
                            codes::SIGNAL_UNIT,
                            format!(
                                "signal `{}` is {} here but {} on the other side",
                                a.name,
                                fmt_dim(db),
                                fmt_dim(da)
                            ),
                            s,
                        )
                        .with_label(s0, fmt_dim(da)),
                    );
                    return None;
                }
            }
        }
        Some(ConnectT { ends, span: c.span })
    }

    /// Resolves `port`, `child.port`, `child[i].port` or a port deeper down
    /// (`a.b[i].port`).
    fn port_ref<'t>(&'t self, sc: &Scope<'t>, n: &Name, diags: &mut Vec<Diagnostic>) -> Option<(EndT, &'t PortT)> {
        let segs = &n.segments;
        let first = &segs[0];
        let mut t = sc.t;
        let mut hops = Vec::new();
        for (i, seg) in segs.iter().enumerate() {
            let last = i + 1 == segs.len();
            match t.syms.get(&seg.ident.name) {
                Some(&Sym::Port(p)) if last && seg.index.is_none() => {
                    return Some((EndT { hops, port: p }, &t.ports[p]));
                }
                Some(&Sym::Inst(c)) if !last => {
                    hops.push(self.hop_in(sc, t, c, seg, diags)?);
                    t = &self.types[t.insts[c].ty];
                }
                Some(&Sym::Inst(c)) => {
                    let child = &self.types[t.insts[c].ty];
                    let ports: Vec<&str> = child.ports.iter().map(|p| p.name.as_str()).collect();
                    diags.push(
                        Diagnostic::error(codes::NOT_A_PORT, format!("`{}` is not a port", n.text()), n.span)
                            .with_help(format!("connect a port of `{}`: {}", seg.ident.name, ports.join(", "))),
                    );
                    return None;
                }
                Some(_) => {
                    diags.push(Diagnostic::error(
                        codes::NOT_A_PORT,
                        format!("`{}` is not a port", n.text()),
                        n.span,
                    ));
                    return None;
                }
                None if i > 0 => {
                    // A name inside a child: the child's ports (and, on the
                    // way to a deeper port, its instances) are what fits.
                    let prev = &segs[i - 1].ident.name;
                    let ports: Vec<&str> = t.ports.iter().map(|p| p.name.as_str()).collect();
                    let mut d = Diagnostic::error(
                        codes::UNKNOWN_PORT,
                        format!("`{}` (a `{}`) has no port `{}`", prev, t.name, seg.ident.name),
                        seg.ident.span,
                    );
                    d = if ports.is_empty() {
                        d.with_help(format!("`{}` has no ports", t.name))
                    } else {
                        d.with_help(format!("available ports: {}", ports.join(", ")))
                    };
                    diags.push(d);
                    return None;
                }
                None => {
                    let mut d = Diagnostic::error(
                        codes::UNKNOWN_PORT,
                        format!("no port or instance `{}` in `{}`", first.ident.name, sc.t.name),
                        first.ident.span,
                    );
                    let names =
                        sc.t.ports
                            .iter()
                            .map(|p| p.name.as_str())
                            .chain(sc.t.insts.iter().map(|i| i.name.as_str()));
                    if let Some(h) = suggest(&first.ident.name, names) {
                        d = d.with_help(h);
                    }
                    diags.push(d);
                    return None;
                }
            }
        }
        None
    }

    /// A hop into child `c` of type `t`; index expressions are compiled in `sc`
    /// (they are always written in the outer scope).
    fn hop_in(
        &self,
        sc: &Scope,
        t: &CompType,
        c: usize,
        seg: &kirchhoff_syntax::expr::Segment,
        diags: &mut Vec<Diagnostic>,
    ) -> Option<Hop> {
        let inst = &t.insts[c];
        match (&seg.index, inst.array) {
            (None, false) => Some(Hop { child: c, index: None }),
            (Some(ix), true) => {
                let (e, _) = self.expr(sc, ix, diags)?;
                Some(Hop {
                    child: c,
                    index: Some((e, ix.span)),
                })
            }
            (Some(ix), false) => {
                diags.push(Diagnostic::error(
                    codes::INDEX_MISUSE,
                    format!("`{}` is not an array", inst.name),
                    ix.span,
                ));
                None
            }
            (None, true) => {
                diags.push(
                    Diagnostic::error(
                        codes::INDEX_MISUSE,
                        format!("`{}` is an array of instances; give an index", inst.name),
                        seg.ident.span,
                    )
                    .with_help(format!(
                        "write `{}[1]`, or `{}[i]` inside a `for` block",
                        inst.name, inst.name
                    )),
                );
                None
            }
        }
    }

    /// Resolves a name to a reference and its dimension; the bool says
    /// whether the item is a discrete variable.
    fn name(&self, sc: &Scope, n: &Name, diags: &mut Vec<Diagnostic>) -> Option<(TExpr, Dim, Option<bool>)> {
        let segs = &n.segments;
        if segs.len() == 1 && segs[0].index.is_none() {
            // The innermost `for` index of that name shadows outer ones.
            if let Some(k) = sc.for_var.iter().rposition(|v| *v == segs[0].ident.name) {
                return Some((TExpr::ForIndex(k), None, None));
            }
        }
        let mut t = sc.t;
        let mut hops = Vec::new();
        let mut i = 0;
        loop {
            let seg = &segs[i];
            let last = i + 1 == segs.len();
            let no_index = |diags: &mut Vec<Diagnostic>| {
                if let Some(ix) = &seg.index {
                    diags.push(Diagnostic::error(
                        codes::INDEX_MISUSE,
                        format!("`{}` is not an array", seg.ident.name),
                        ix.span,
                    ));
                    return false;
                }
                true
            };
            let too_long = |diags: &mut Vec<Diagnostic>, what: &str| {
                diags.push(Diagnostic::error(
                    codes::UNDEFINED_NAME,
                    format!("`{}` is {what} and has no members", seg.ident.name),
                    segs[i + 1].ident.span,
                ));
            };
            match t.syms.get(&seg.ident.name) {
                Some(&Sym::Var(v)) => {
                    if !no_index(diags) {
                        return None;
                    }
                    if !last {
                        too_long(diags, "a variable");
                        return None;
                    }
                    let var = &t.vars[v];
                    let r = RefT {
                        hops,
                        item: Item::Var(v),
                        span: n.span,
                    };
                    return Some((TExpr::Ref(Box::new(r)), Some(var.dunit.dimension), Some(var.discrete)));
                }
                Some(&Sym::Param(p)) => {
                    if !no_index(diags) {
                        return None;
                    }
                    if !last {
                        too_long(diags, "a parameter");
                        return None;
                    }
                    let r = RefT {
                        hops,
                        item: Item::Param(p),
                        span: n.span,
                    };
                    return Some((TExpr::Ref(Box::new(r)), Some(t.params[p].dunit.dimension), None));
                }
                Some(&Sym::Port(p)) => {
                    if !no_index(diags) {
                        return None;
                    }
                    let port = &t.ports[p];
                    if last {
                        let vars: Vec<&str> = port.vars.iter().map(|v| v.name.as_str()).collect();
                        diags.push(
                            Diagnostic::error(
                                codes::UNDEFINED_NAME,
                                format!("`{}` is a port, not a value", seg.ident.name),
                                seg.ident.span,
                            )
                            .with_help(format!(
                                "use one of its variables: {}",
                                vars.iter()
                                    .map(|v| format!("{}.{v}", seg.ident.name))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            )),
                        );
                        return None;
                    }
                    let vseg = &segs[i + 1];
                    let Some(k) = port.vars.iter().position(|v| v.name == vseg.ident.name) else {
                        let vars: Vec<&str> = port.vars.iter().map(|v| v.name.as_str()).collect();
                        let mut d = Diagnostic::error(
                            codes::UNDEFINED_NAME,
                            format!("connector `{}` has no variable `{}`", port.connector, vseg.ident.name),
                            vseg.ident.span,
                        );
                        d = match suggest(&vseg.ident.name, vars.iter().copied()) {
                            Some(h) => d.with_help(h),
                            None => d.with_help(format!("variables of `{}`: {}", port.connector, vars.join(", "))),
                        };
                        diags.push(d);
                        return None;
                    };
                    if vseg.index.is_some() || i + 2 != segs.len() {
                        diags.push(Diagnostic::error(
                            codes::UNDEFINED_NAME,
                            format!("`{}` has no members", n.text()),
                            n.span,
                        ));
                        return None;
                    }
                    let dim = port.vars[k].unit.dimension;
                    let r = RefT {
                        hops,
                        item: Item::PortVar(p, k),
                        span: n.span,
                    };
                    return Some((TExpr::Ref(Box::new(r)), Some(dim), Some(false)));
                }
                Some(&Sym::Inst(c)) => {
                    let hop = self.hop_in(sc, t, c, seg, diags)?;
                    if last {
                        diags.push(Diagnostic::error(
                            codes::UNDEFINED_NAME,
                            format!("`{}` is an instance, not a value", seg.ident.name),
                            seg.ident.span,
                        ));
                        return None;
                    }
                    hops.push(hop);
                    t = &self.types[t.insts[c].ty];
                    i += 1;
                }
                Some(&Sym::Table(_)) => {
                    diags.push(Diagnostic::error(
                        codes::UNDEFINED_NAME,
                        format!("`{}` is a table; call it like `{}(x)`", seg.ident.name, seg.ident.name),
                        seg.ident.span,
                    ));
                    return None;
                }
                None if i == 0 && segs.len() == 1 && seg.index.is_none() && constant(&seg.ident.name).is_some() => {
                    let (value, dim) = constant(&seg.ident.name)?;
                    return Some((TExpr::Const(value), Some(Dimension(dim)), None));
                }
                None => {
                    let what = if i == 0 {
                        format!("unknown name `{}`", seg.ident.name)
                    } else {
                        format!("`{}` has no member `{}`", t.name, seg.ident.name)
                    };
                    let mut d = Diagnostic::error(codes::UNDEFINED_NAME, what, seg.ident.span);
                    let mut names: Vec<&str> = t.sym_names().collect();
                    names.extend(sc.for_var.iter().copied());
                    names.sort_unstable();
                    if let Some(h) = suggest(&seg.ident.name, names.iter().copied()) {
                        d = d.with_help(h);
                    }
                    diags.push(d);
                    return None;
                }
            }
        }
    }

    fn unify(&self, a: Dim, b: Dim, la: &Ast, lb: &Ast, whole: Span, diags: &mut Vec<Diagnostic>) -> Dim {
        match (a, b) {
            (Some(x), Some(y)) if x != y => {
                diags.push(
                    Diagnostic::error(
                        codes::UNIT_MISMATCH,
                        format!(
                            "unit mismatch: `{}` is {} but `{}` is {}",
                            la.text(),
                            fmt_dim(x),
                            lb.text(),
                            fmt_dim(y)
                        ),
                        whole,
                    )
                    .with_label(la.span, fmt_dim(x))
                    .with_label(lb.span, fmt_dim(y)),
                );
                Some(x)
            }
            (Some(x), _) => Some(x),
            (_, y) => y,
        }
    }

    /// The dimension of a product, quotient or derivative `a`, or, when a base-unit exponent
    /// left the range a dimension holds (`x^100*x^100` with `x` in metres), an error; the
    /// expression then counts as a pure number, so that no mismatch follows from it.
    fn in_range(&self, d: Option<Dimension>, a: &Ast, diags: &mut Vec<Diagnostic>) -> Dim {
        if d.is_none() {
            diags.push(Diagnostic::error(
                codes::UNIT_MISMATCH,
                format!(
                    "the unit of `{}` has a base-unit exponent beyond ±{}",
                    a.text(),
                    Dimension::MAX_EXPONENT
                ),
                a.span,
            ));
        }
        d
    }

    fn dimensionless_arg(&self, f: &str, d: Dim, a: &Ast, diags: &mut Vec<Diagnostic>) {
        if let Some(d) = d {
            if !d.is_none() {
                diags.push(Diagnostic::error(
                    codes::UNIT_MISMATCH,
                    format!(
                        "the argument of `{f}` must be dimensionless, but `{}` is {}",
                        a.text(),
                        fmt_dim(d)
                    ),
                    a.span,
                ));
            }
        }
    }

    fn pow_dim(&self, base: Dim, exp: &TExpr, ba: &Ast, ea: &Ast, diags: &mut Vec<Diagnostic>) -> Dim {
        let bd = base?;
        if bd.is_none() {
            return Some(bd);
        }
        let Some(p) = const_value(exp) else {
            diags.push(
                Diagnostic::error(
                    codes::UNIT_MISMATCH,
                    format!(
                        "`{}` has unit {}, so the exponent must be a constant",
                        ba.text(),
                        fmt_dim(bd)
                    ),
                    ea.span,
                )
                .with_label(ba.span, fmt_dim(bd)),
            );
            return Some(bd);
        };
        for den in 1..=6 {
            let num = p * den as f64;
            if (num - num.round()).abs() < 1e-9 && num.abs() < 1000.0 {
                if let Some(d) = bd.pow_ratio(num.round() as i32, den) {
                    return Some(d);
                }
                if den == 1 {
                    // An integer power always divides: the exponents left the range.
                    diags.push(Diagnostic::error(
                        codes::UNIT_MISMATCH,
                        format!(
                            "{} to the power {p} has a base-unit exponent beyond ±{}",
                            fmt_dim(bd),
                            Dimension::MAX_EXPONENT
                        ),
                        ea.span,
                    ));
                    return None;
                }
            }
        }
        diags.push(Diagnostic::error(
            codes::UNIT_MISMATCH,
            format!("{} to the power {p} has no SI dimension", fmt_dim(bd)),
            ea.span,
        ));
        Some(bd)
    }

    /// Compiles an expression: resolves names, checks dimensions.
    fn expr(&self, sc: &Scope, a: &Ast, diags: &mut Vec<Diagnostic>) -> Option<(TExpr, Dim)> {
        match &a.kind {
            AstKind::Num(v) => Some((TExpr::Const(*v), None)),
            AstKind::Time => Some((TExpr::Time, Some(Dimension::TIME))),
            AstKind::Name(n) => self.name(sc, n, diags).map(|(e, d, _)| (e, d)),
            AstKind::Unary(UnOp::Neg, x) => {
                let (e, d) = self.expr(sc, x, diags)?;
                Some((TExpr::Unary(UnOp::Neg, Box::new(e)), d))
            }
            AstKind::Unary(UnOp::Not, x) => {
                let (e, _) = self.expr(sc, x, diags)?;
                Some((TExpr::Unary(UnOp::Not, Box::new(e)), Some(Dimension::NONE)))
            }
            AstKind::Binary(op, x, y) => {
                let l = self.expr(sc, x, diags);
                let r = self.expr(sc, y, diags);
                let ((le, ld), (re, rd)) = (l?, r?);
                let d = match op {
                    BinOp::Add | BinOp::Sub => self.unify(ld, rd, x, y, a.span, diags),
                    BinOp::Mul => match (ld, rd) {
                        (None, None) => None,
                        (l, r) => self.in_range(
                            l.unwrap_or(Dimension::NONE).checked_mul(r.unwrap_or(Dimension::NONE)),
                            a,
                            diags,
                        ),
                    },
                    BinOp::Div => match (ld, rd) {
                        (None, None) => None,
                        (l, r) => self.in_range(
                            l.unwrap_or(Dimension::NONE).checked_div(r.unwrap_or(Dimension::NONE)),
                            a,
                            diags,
                        ),
                    },
                    BinOp::Pow => {
                        self.dimensionless_arg("^ (exponent)", rd, y, diags);
                        self.pow_dim(ld, &re, x, y, diags)
                    }
                    op if op.is_relation() => {
                        self.unify(ld, rd, x, y, a.span, diags);
                        Some(Dimension::NONE)
                    }
                    _ => Some(Dimension::NONE),
                };
                Some((TExpr::Binary(*op, Box::new(le), Box::new(re)), d))
            }
            AstKind::If(c, x, y) => {
                let c = self.expr(sc, c, diags);
                let l = self.expr(sc, x, diags);
                let r = self.expr(sc, y, diags);
                let ((ce, _), (le, ld), (re, rd)) = (c?, l?, r?);
                let d = self.unify(ld, rd, x, y, a.span, diags);
                Some((TExpr::If(Box::new(ce), Box::new(le), Box::new(re)), d))
            }
            AstKind::Call(f, args) => self.call(sc, a, f, args, diags),
        }
    }

    fn arity(
        &self,
        f: &kirchhoff_syntax::Ident,
        call: &Ast,
        args: &[Ast],
        n: usize,
        diags: &mut Vec<Diagnostic>,
    ) -> bool {
        if args.len() != n {
            diags.push(Diagnostic::error(
                codes::ARITY,
                format!(
                    "`{}` takes {n} argument{}, found {}",
                    f.name,
                    if n == 1 { "" } else { "s" },
                    args.len()
                ),
                call.span,
            ));
            return false;
        }
        true
    }

    fn var_arg(
        &self,
        sc: &Scope,
        f: &str,
        call: &Ast,
        arg: &Ast,
        diags: &mut Vec<Diagnostic>,
    ) -> Option<(RefT, Dim, bool)> {
        let AstKind::Name(n) = &arg.kind else {
            diags.push(Diagnostic::error(
                codes::DER_NOT_VAR,
                format!("`{f}()` needs a variable, not an expression"),
                arg.span,
            ));
            return None;
        };
        let (e, d, disc) = self.name(sc, n, diags)?;
        match (e, disc) {
            (TExpr::Ref(r), Some(disc)) => Some((*r, d, disc)),
            _ => {
                diags.push(
                    Diagnostic::error(
                        codes::DER_NOT_VAR,
                        format!("`{f}({})`: `{}` is not a variable", n.text(), n.text()),
                        call.span,
                    )
                    .with_help("parameters are constant in time; declare it under `variables` if it changes"),
                );
                None
            }
        }
    }

    /// The argument of `inStream`/`actualStream`: a stream variable of a port whose
    /// connector has its one flow variable.
    fn stream_arg(&self, sc: &Scope, f: &str, arg: &Ast, diags: &mut Vec<Diagnostic>) -> Option<(RefT, Dim)> {
        let not_stream = |what: String| {
            Diagnostic::error(codes::NOT_A_STREAM, format!("`{f}()` of {what}"), arg.span).with_help(format!(
                "`{f}` takes a stream variable of a port, such as `{f}(a.h_outflow)`"
            ))
        };
        let AstKind::Name(n) = &arg.kind else {
            diags.push(not_stream("an expression".into()));
            return None;
        };
        let (e, d, _) = self.name(sc, n, diags)?;
        let TExpr::Ref(r) = e else {
            diags.push(not_stream(format!("`{}`, which is not a variable", n.text())));
            return None;
        };
        // The port's type is that of the last instance the reference walks into.
        let mut t = sc.t;
        for h in &r.hops {
            t = &self.types[t.insts[h.child].ty];
        }
        let Item::PortVar(p, k) = r.item else {
            diags.push(not_stream(format!("`{}`, which is not a port variable", n.text())));
            return None;
        };
        let port = &t.ports[p];
        let v = &port.vars[k];
        if v.kind != ConnVarKind::Stream {
            let kind = match v.kind {
                ConnVarKind::Potential => "a potential",
                ConnVarKind::Flow => "a flow",
                ConnVarKind::Signal => "a signal",
                ConnVarKind::Stream => "a stream",
            };
            let streams: Vec<&str> = port
                .vars
                .iter()
                .filter(|v| v.kind == ConnVarKind::Stream)
                .map(|v| v.name.as_str())
                .collect();
            let mut d = Diagnostic::error(
                codes::NOT_A_STREAM,
                format!(
                    "`{f}()` of `{}`, {kind} variable of connector `{}`",
                    n.text(),
                    port.connector
                ),
                arg.span,
            );
            d = if streams.is_empty() {
                d.with_help(format!("connector `{}` has no stream variables", port.connector))
            } else {
                d.with_help(format!(
                    "stream variables of `{}`: {}",
                    port.connector,
                    streams.join(", ")
                ))
            };
            diags.push(d);
            return None;
        }
        // A connector without its one flow was reported where it is declared.
        port.stream_flow?;
        Some((*r, d))
    }

    fn call(
        &self,
        sc: &Scope,
        a: &Ast,
        f: &kirchhoff_syntax::Ident,
        args: &[Ast],
        diags: &mut Vec<Diagnostic>,
    ) -> Option<(TExpr, Dim)> {
        match f.name.as_str() {
            "der" => {
                if !self.arity(f, a, args, 1, diags) {
                    return None;
                }
                let (r, d, disc) = self.var_arg(sc, "der", a, &args[0], diags)?;
                if disc {
                    diags.push(
                        Diagnostic::error(codes::DER_NOT_VAR, "`der()` of a discrete variable", a.span)
                            .with_help("discrete variables change only in `when` clauses"),
                    );
                    return None;
                }
                let d = match d {
                    None => None,
                    Some(d) => self.in_range(d.checked_div(Dimension::TIME), a, diags),
                };
                return Some((TExpr::Der(Box::new(r)), d));
            }
            "pre" => {
                if !self.arity(f, a, args, 1, diags) {
                    return None;
                }
                let (r, d, _) = self.var_arg(sc, "pre", a, &args[0], diags)?;
                return Some((TExpr::Pre(Box::new(r)), d));
            }
            "initial" => {
                if !self.arity(f, a, args, 0, diags) {
                    return None;
                }
                return Some((TExpr::Initial, Some(Dimension::NONE)));
            }
            "noEvent" => {
                if !self.arity(f, a, args, 1, diags) {
                    return None;
                }
                let (e, d) = self.expr(sc, &args[0], diags)?;
                return Some((TExpr::NoEvent(Box::new(e)), d));
            }
            "inStream" | "actualStream" => {
                if !self.arity(f, a, args, 1, diags) {
                    return None;
                }
                let (r, d) = self.stream_arg(sc, &f.name, &args[0], diags)?;
                let r = Box::new(r);
                let e = if f.name == "inStream" {
                    TExpr::InStream(r)
                } else {
                    TExpr::ActualStream(r)
                };
                return Some((e, d));
            }
            "reinit" => {
                diags.push(
                    Diagnostic::error(
                        codes::REINIT_OUTSIDE_WHEN,
                        "`reinit` is allowed only in the `do` list of a `when` clause",
                        f.span,
                    )
                    .with_help("write it as a statement: do = ['reinit(x, 0.0)']"),
                );
                return None;
            }
            _ => {}
        }
        let mut compiled = Vec::with_capacity(args.len());
        let mut ok = true;
        for x in args {
            match self.expr(sc, x, diags) {
                Some(c) => compiled.push(c),
                None => ok = false,
            }
        }
        if let Some(b) = Builtin::from_name(&f.name) {
            if !self.arity(f, a, args, b.arity(), diags) || !ok {
                return None;
            }
            let dims: Vec<Dim> = compiled.iter().map(|c| c.1).collect();
            let d = match b {
                Builtin::Exp
                | Builtin::Log
                | Builtin::Log10
                | Builtin::Sin
                | Builtin::Cos
                | Builtin::Tan
                | Builtin::Tanh
                | Builtin::Sinh
                | Builtin::Cosh
                | Builtin::Atan
                | Builtin::Asin
                | Builtin::Acos => {
                    self.dimensionless_arg(&f.name, dims[0], &args[0], diags);
                    Some(Dimension::NONE)
                }
                Builtin::Sqrt => match dims[0] {
                    None => None,
                    Some(d) => match d.pow_ratio(1, 2) {
                        Some(r) => Some(r),
                        None => {
                            diags.push(Diagnostic::error(
                                codes::UNIT_MISMATCH,
                                format!("`sqrt` of {} has no SI dimension", fmt_dim(d)),
                                args[0].span,
                            ));
                            None
                        }
                    },
                },
                Builtin::Abs | Builtin::Floor | Builtin::Ceil => dims[0],
                Builtin::Sign => Some(Dimension::NONE),
                Builtin::Min | Builtin::Max => self.unify(dims[0], dims[1], &args[0], &args[1], a.span, diags),
                Builtin::Atan2 => {
                    self.unify(dims[0], dims[1], &args[0], &args[1], a.span, diags);
                    Some(Dimension::NONE)
                }
                Builtin::Pow => {
                    self.dimensionless_arg("pow (exponent)", dims[1], &args[1], diags);
                    self.pow_dim(dims[0], &compiled[1].0, &args[0], &args[1], diags)
                }
            };
            return Some((TExpr::Call(b, compiled.into_iter().map(|c| c.0).collect()), d));
        }
        if let Some(&Sym::Table(ti)) = sc.t.syms.get(&f.name) {
            let tb = &sc.t.tables[ti];
            if !self.arity(f, a, args, tb.arg_units.len(), diags) || !ok {
                return None;
            }
            for (k, (c, u)) in compiled.iter().zip(&tb.arg_units).enumerate() {
                if let Some(d) = c.1 {
                    if d != u.dimension {
                        diags.push(Diagnostic::error(
                            codes::UNIT_MISMATCH,
                            format!(
                                "argument {} of table `{}` must be {}, but `{}` is {}",
                                k + 1,
                                f.name,
                                fmt_dim(u.dimension),
                                args[k].text(),
                                fmt_dim(d)
                            ),
                            args[k].span,
                        ));
                    }
                }
            }
            return Some((
                TExpr::Table(ti, compiled.into_iter().map(|c| c.0).collect()),
                Some(tb.unit.dimension),
            ));
        }
        if let Some(ext) = self.registry.get(&f.name) {
            let ad = ext.arg_dims();
            if !self.arity(f, a, args, ad.len(), diags) || !ok {
                return None;
            }
            for (k, (c, d0)) in compiled.iter().zip(ad).enumerate() {
                if let Some(d) = c.1 {
                    if d != *d0 {
                        diags.push(Diagnostic::error(
                            codes::UNIT_MISMATCH,
                            format!(
                                "argument {} of `{}` must be {}, but `{}` is {}",
                                k + 1,
                                f.name,
                                fmt_dim(*d0),
                                args[k].text(),
                                fmt_dim(d)
                            ),
                            args[k].span,
                        ));
                    }
                }
            }
            return Some((
                TExpr::External(f.name.clone(), compiled.into_iter().map(|c| c.0).collect()),
                Some(ext.result_dim()),
            ));
        }
        let mut names: Vec<&str> = Builtin::ALL.iter().map(|b| b.name()).collect();
        names.extend(["der", "pre", "initial", "noEvent", "inStream", "actualStream"]);
        names.extend(sc.t.tables.iter().map(|t| t.name.as_str()));
        names.extend(self.registry.names());
        let mut d = Diagnostic::error(
            codes::UNKNOWN_FUNCTION,
            format!("unknown function `{}`", f.name),
            f.span,
        );
        if let Some(h) = suggest(&f.name, names) {
            d = d.with_help(h);
        }
        diags.push(d);
        None
    }

    fn action(&self, sc: &Scope, a: &StatementAst, diags: &mut Vec<Diagnostic>) -> Option<ActT> {
        let (reinit, target, value, span) = match a {
            StatementAst::Assign { target, value, span } => (false, target, value, *span),
            StatementAst::Reinit { target, value, span } => (true, target, value, *span),
        };
        let (e, d, disc) = self.name(sc, target, diags)?;
        let v = self.expr(sc, value, diags);
        let (TExpr::Ref(r), Some(disc)) = (e, disc) else {
            diags.push(Diagnostic::error(
                codes::WHEN_TARGET,
                format!("`{}` is not a variable", target.text()),
                target.span,
            ));
            return None;
        };
        if !reinit && !disc {
            diags.push(
                Diagnostic::error(
                    codes::WHEN_TARGET,
                    format!(
                        "`{}` is a continuous variable and cannot be assigned in `when`",
                        target.text()
                    ),
                    target.span,
                )
                .with_help(format!(
                    "declare it under `discrete`, or use `reinit({}, ...)` to reset a state",
                    target.text()
                )),
            );
            return None;
        }
        if reinit && disc {
            diags.push(
                Diagnostic::error(
                    codes::WHEN_TARGET,
                    format!("`reinit` resets continuous states; `{}` is discrete", target.text()),
                    target.span,
                )
                .with_help(format!("assign it: `{} = ...`", target.text())),
            );
            return None;
        }
        let (ve, vd) = v?;
        if let (Some(a), Some(b)) = (d, vd) {
            if a != b {
                diags.push(Diagnostic::error(
                    codes::UNIT_MISMATCH,
                    format!(
                        "unit mismatch: `{}` is {} but the value is {}",
                        target.text(),
                        fmt_dim(a),
                        fmt_dim(b)
                    ),
                    value.span,
                ));
                return None;
            }
        }
        let _ = sc.in_when;
        Some(ActT {
            reinit,
            target: *r,
            value: ve,
            span,
        })
    }
}

/// The value of a constant expression (literals and arithmetic only).
pub(crate) fn const_value(e: &TExpr) -> Option<f64> {
    match e {
        TExpr::Const(v) => Some(*v),
        TExpr::Unary(UnOp::Neg, a) => const_value(a).map(|v| -v),
        TExpr::Binary(op, a, b) => {
            let (a, b) = (const_value(a)?, const_value(b)?);
            match op {
                BinOp::Add => Some(a + b),
                BinOp::Sub => Some(a - b),
                BinOp::Mul => Some(a * b),
                BinOp::Div => Some(a / b),
                BinOp::Pow => Some(a.powf(b)),
                _ => None,
            }
        }
        _ => None,
    }
}

fn not_constant(span: Span, what: &str) -> Diagnostic {
    Diagnostic::error(
        codes::BAD_START,
        format!("{what} may depend only on parameters and constants"),
        span,
    )
    .with_help("variables and `time` change during a run; compute such values with an equation")
}

/// True if the expression reads variables or time (so it is not a parameter value).
fn refers_to_vars(e: &TExpr) -> bool {
    match e {
        TExpr::Ref(r) => !matches!(r.item, Item::Param(_)),
        TExpr::Der(_) | TExpr::Pre(_) | TExpr::InStream(_) | TExpr::ActualStream(_) => true,
        TExpr::Time | TExpr::Initial => true,
        TExpr::Const(_) | TExpr::ForIndex(_) => false,
        TExpr::Unary(_, a) | TExpr::NoEvent(a) => refers_to_vars(a),
        TExpr::Binary(_, a, b) => refers_to_vars(a) || refers_to_vars(b),
        TExpr::If(c, a, b) => refers_to_vars(c) || refers_to_vars(a) || refers_to_vars(b),
        TExpr::Call(_, args) | TExpr::Table(_, args) | TExpr::External(_, args) => args.iter().any(refers_to_vars),
    }
}

/// True for a port whose connector holds only signal variables (such as
/// `RealInput` and `RealOutput`).
fn is_signal(p: &PortT) -> bool {
    !p.vars.is_empty() && p.vars.iter().all(|v| v.kind == ConnVarKind::Signal)
}

/// Two signal connectors of different names still connect when their
/// variables have the same names in the same order: a `RealOutput` drives a
/// `RealInput`. Connection equations pair variables by position, hence the
/// order; units are checked per variable by the caller.
fn signals_compatible(a: &PortT, b: &PortT) -> bool {
    is_signal(a)
        && is_signal(b)
        && a.vars.len() == b.vars.len()
        && a.vars.iter().zip(&b.vars).all(|(x, y)| x.name == y.name)
}

fn var_list(p: &PortT) -> String {
    let names: Vec<String> = p.vars.iter().map(|v| format!("`{}`", v.name)).collect();
    names.join(", ")
}
