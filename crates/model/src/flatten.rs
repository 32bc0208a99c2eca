//! Instantiation and flattening: the instance tree, flat names, parameters as
//! runtime expressions, connection sets, and the balance checks.

use crate::codes;
use crate::types::{fmt_dim, CompType, ForT, Hop, Item, OverTarget, RefT, TExpr, WhenT, MAX_FOR_DEPTH};
use kirchhoff_dae::{
    BinOp, Diagnostic, Equation, EquationKind, Expr, ExternalId, FlatDae, Origin, ParamId, Parameter, Span,
    StructuralParameter, Table, TableId, UnOp, VarId, VarKind, Variable, WhenAction, WhenClause,
};
use kirchhoff_syntax::doc::ConnVarKind;
use kirchhoff_syntax::SourceMap;
use std::collections::HashMap;

/// Upper bound on instances, so that a typo in a count cannot exhaust memory.
const MAX_INSTANCES: usize = 1_000_000;

#[derive(Clone, Copy, Debug)]
enum PVal {
    Runtime(ParamId),
    Structural(f64),
    Missing,
}

enum Slot {
    One(usize),
    Many(Vec<usize>),
}

struct Inst {
    ty: usize,
    parent: Option<usize>,
    /// Index of the declaration in the parent's type.
    decl: Option<usize>,
    prefix: String,
    path: Vec<String>,
    vars: Vec<VarId>,
    ports: Vec<usize>,
    params: Vec<PVal>,
    children: Vec<Slot>,
    table_base: u32,
    /// Equations this instance contributes itself (own, `for`, bindings,
    /// connection sets it owns).
    /// Equations counted for this instance's balance; may be negative
    /// transiently where deep connection sets are accounted (see `connections`).
    own_eqs: isize,
}

struct PortInst {
    inst: usize,
    local: usize,
    vars: Vec<VarId>,
}

pub(crate) struct Flattener<'a> {
    types: &'a [CompType],
    sources: &'a SourceMap,
    dae: FlatDae,
    insts: Vec<Inst>,
    ports: Vec<PortInst>,
    externals: HashMap<String, ExternalId>,
    pub diags: Vec<Diagnostic>,
    uf: Vec<u32>,
    /// Like `uf`, but joined only by each component's connections among its
    /// own elements (not through deep ends): the sets a component would own
    /// if nothing reached into it, for its balance count.
    uf_local: Vec<u32>,
    /// Connected elements in the order they were first seen.
    seen: Vec<u32>,
    seen_flag: Vec<bool>,
    elem_owner: Vec<u32>,
    /// The connect statement that first named each element.
    elem_span: Vec<Span>,
    /// The variable of `inStream` of each (port, stream variable) an equation reads, created
    /// on first use; `connections` gives each its mixing equation.
    instream: HashMap<(u32, u32), VarId>,
    /// The keys of `instream` in the order they were created.
    instream_order: Vec<(u32, u32)>,
}

/// Union-find root with path halving.
fn find_in(uf: &mut [u32], mut x: u32) -> u32 {
    while uf[x as usize] != x {
        let p = uf[x as usize];
        uf[x as usize] = uf[p as usize];
        x = p;
    }
    x
}

fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        let mut s = String::with_capacity(prefix.len() + 1 + name.len());
        s.push_str(prefix);
        s.push('.');
        s.push_str(name);
        s
    }
}

/// Values of the enclosing `for` indices, outermost first.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ForVals {
    n: usize,
    v: [f64; MAX_FOR_DEPTH],
}

impl ForVals {
    const NONE: ForVals = ForVals {
        n: 0,
        v: [0.0; MAX_FOR_DEPTH],
    };

    /// These values and one more, innermost (the depth is checked when
    /// `for` blocks are compiled).
    fn with(mut self, x: f64) -> ForVals {
        if self.n < MAX_FOR_DEPTH {
            self.v[self.n] = x;
            self.n += 1;
        }
        self
    }

    fn get(&self, k: usize) -> Option<f64> {
        (k < self.n).then(|| self.v[k])
    }
}

type Ctx = (usize, ForVals);

impl<'a> Flattener<'a> {
    pub fn new(types: &'a [CompType], sources: &'a SourceMap, name: String) -> Self {
        Flattener {
            types,
            sources,
            dae: FlatDae {
                name,
                ..Default::default()
            },
            insts: Vec::new(),
            ports: Vec::new(),
            externals: HashMap::new(),
            diags: Vec::new(),
            uf: Vec::new(),
            uf_local: Vec::new(),
            seen: Vec::new(),
            seen_flag: Vec::new(),
            elem_owner: Vec::new(),
            elem_span: Vec::new(),
            instream: HashMap::new(),
            instream_order: Vec::new(),
        }
    }

    fn location(&self, span: Span) -> String {
        let (l, c) = self.sources.line_col(span);
        format!("{}:{l}:{c}", self.sources.path(span.source).display())
    }

    /// The "while instantiating" note for instance `id`.
    fn note(&self, id: usize) -> Option<String> {
        let inst = &self.insts[id];
        let (p, d) = (inst.parent?, inst.decl?);
        let span = self.types[self.insts[p].ty].insts[d].span;
        Some(format!(
            "while instantiating `{}` ({})",
            inst.prefix,
            self.location(span)
        ))
    }

    fn push_at(&mut self, mut d: Diagnostic, id: usize) {
        // A structural evaluation that failed deep inside has no span of its
        // own: point at the instance declaration instead.
        if d.span.is_dummy() {
            let inst = &self.insts[id];
            d.span = match (inst.parent, inst.decl) {
                (Some(p), Some(dc)) => self.types[self.insts[p].ty].insts[dc].span,
                _ => self.types[inst.ty].span,
            };
        }
        if let Some(n) = self.note(id) {
            d = d.with_note(n);
        }
        self.diags.push(d);
    }

    /// Builds the whole model from the root type.
    pub fn run(mut self, root: usize, skip_balance: bool) -> (FlatDae, Vec<Diagnostic>) {
        self.instantiate(root, None, None, String::new(), Vec::new());
        let n = self.ports.len() * 2;
        self.uf = (0..n as u32).collect();
        self.uf_local = self.uf.clone();
        self.seen_flag = vec![false; n];
        self.elem_owner = vec![u32::MAX; n];
        self.elem_span = vec![Span::DUMMY; n];
        for id in 0..self.insts.len() {
            self.fill(id);
        }
        self.connections();
        self.parameter_cycles();
        self.fixed_without_start();
        if !skip_balance && !self.diags.iter().any(|d| d.is_error()) {
            self.balance();
        }
        (self.dae, self.diags)
    }

    fn instantiate(
        &mut self,
        ty: usize,
        parent: Option<usize>,
        decl: Option<usize>,
        prefix: String,
        path: Vec<String>,
    ) -> usize {
        let types = self.types;
        let t = &types[ty];
        let id = self.insts.len();
        self.insts.push(Inst {
            ty,
            parent,
            decl,
            prefix: prefix.clone(),
            path,
            vars: Vec::with_capacity(t.vars.len()),
            ports: Vec::with_capacity(t.ports.len()),
            params: Vec::with_capacity(t.params.len()),
            children: Vec::with_capacity(t.insts.len()),
            table_base: self.dae.tables.len() as u32,
            own_eqs: 0,
        });
        for (i, p) in t.params.iter().enumerate() {
            let v = if p.structural {
                let value = match self.override_of(id, |o| matches!(o, OverTarget::Param(q) if *q == i)) {
                    Some((e, pctx)) => self.eval_struct(e, pctx),
                    None => match &p.default {
                        Some(e) => self.eval_struct(e, (id, ForVals::NONE)),
                        None => {
                            self.missing_param(id, i);
                            Err(None)
                        }
                    },
                };
                match value {
                    Ok(v) => {
                        self.dae.structural.push(StructuralParameter {
                            name: join(&prefix, &p.name),
                            value: v,
                            unit: p.dunit.clone(),
                            doc: p.doc.clone(),
                            span: p.span,
                        });
                        PVal::Structural(v)
                    }
                    Err(Some(d)) => {
                        self.push_at(d, id);
                        PVal::Missing
                    }
                    Err(None) => PVal::Missing,
                }
            } else {
                let pid = ParamId(self.dae.parameters.len() as u32);
                self.dae.parameters.push(Parameter {
                    name: join(&prefix, &p.name),
                    unit: p.dunit.clone(),
                    value: Expr::Const(0.0),
                    doc: p.doc.clone(),
                    span: p.span,
                });
                PVal::Runtime(pid)
            };
            self.insts[id].params.push(v);
        }
        for v in &t.vars {
            let vid = VarId(self.dae.variables.len() as u32);
            self.dae.variables.push(Variable {
                name: join(&prefix, &v.name),
                kind: if v.discrete {
                    VarKind::Discrete
                } else {
                    VarKind::Continuous
                },
                unit: v.dunit.clone(),
                start: None,
                fixed: v.fixed,
                irreducible: v.irreducible,
                state_select: v.state_select,
                nominal: v.nominal,
                min: v.min,
                max: v.max,
                input: v.input,
                doc: v.doc.clone(),
                span: v.span,
            });
            self.insts[id].vars.push(vid);
        }
        for (k, p) in t.ports.iter().enumerate() {
            let pprefix = join(&prefix, &p.name);
            let mut vars = Vec::with_capacity(p.vars.len());
            for (j, pv) in p.vars.iter().enumerate() {
                let vid = VarId(self.dae.variables.len() as u32);
                // An instance's `port.var.start` wins over the connector's.
                let start =
                    match self.override_of(id, |o| matches!(o, OverTarget::PortStart(q, r) if *q == k && *r == j)) {
                        Some((e, pctx)) => self.tr_or_report(e, pctx, id),
                        None => pv.start.map(Expr::Const),
                    };
                self.dae.variables.push(Variable {
                    name: join(&pprefix, &pv.name),
                    kind: VarKind::Continuous,
                    unit: pv.unit.clone(),
                    start,
                    fixed: false,
                    irreducible: false,
                    state_select: Default::default(),
                    nominal: pv.nominal,
                    min: None,
                    max: None,
                    input: false,
                    doc: String::new(),
                    span: p.span,
                });
                vars.push(vid);
            }
            self.ports.push(PortInst {
                inst: id,
                local: k,
                vars,
            });
            let pi = self.ports.len() - 1;
            self.insts[id].ports.push(pi);
        }
        for tb in &t.tables {
            self.dae.tables.push(Table {
                name: join(&prefix, &tb.name),
                data: tb.data.clone(),
                interpolation: tb.interpolation,
                extrapolation: tb.extrapolation,
                arg_units: tb.arg_units.clone(),
                unit: tb.unit.clone(),
                span: tb.span,
            });
        }
        for (k, decl) in t.insts.iter().enumerate() {
            let base_path = &self.insts[id].path;
            let slot = match &decl.count {
                None if decl.array => Slot::Many(Vec::new()),
                None => {
                    let mut path = base_path.clone();
                    path.push(decl.name.clone());
                    Slot::One(self.instantiate(decl.ty, Some(id), Some(k), join(&prefix, &decl.name), path))
                }
                Some((e, span)) => {
                    let n = match self.eval_struct(e, (id, ForVals::NONE)) {
                        Ok(v) if v.fract() == 0.0 && (0.0..=1e6).contains(&v) => v as usize,
                        Ok(v) => {
                            let d = Diagnostic::error(
                                codes::STRUCT_EVAL,
                                format!("an instance count must be a whole number from 0 to 1000000, not {v}"),
                                *span,
                            );
                            self.push_at(d, id);
                            0
                        }
                        Err(Some(d)) => {
                            self.push_at(d, id);
                            0
                        }
                        Err(None) => 0,
                    };
                    if self.insts.len() + n > MAX_INSTANCES {
                        let d = Diagnostic::error(
                            codes::STRUCT_EVAL,
                            format!("the model would have more than {MAX_INSTANCES} instances"),
                            *span,
                        );
                        self.push_at(d, id);
                        self.insts[id].children.push(Slot::Many(Vec::new()));
                        continue;
                    }
                    let mut v = Vec::with_capacity(n);
                    for i in 1..=n {
                        let seg = format!("{}[{i}]", decl.name);
                        let mut path = self.insts[id].path.clone();
                        path.push(seg.clone());
                        let c = self.instantiate(decl.ty, Some(id), Some(k), join(&prefix, &seg), path);
                        v.push(c);
                    }
                    Slot::Many(v)
                }
            };
            self.insts[id].children.push(slot);
        }
        id
    }

    /// The override of a child's item given in the parent's declaration, with
    /// the parent context to translate it in.
    fn override_of(&self, id: usize, pick: impl Fn(&OverTarget) -> bool) -> Option<(&'a TExpr, Ctx)> {
        let inst = &self.insts[id];
        let (p, d) = (inst.parent?, inst.decl?);
        let types = self.types;
        let decl = &types[self.insts[p].ty].insts[d];
        decl.overrides
            .iter()
            .rev()
            .find(|o| pick(&o.target))
            .map(|o| (&o.value, (p, ForVals::NONE)))
    }

    fn missing_param(&mut self, id: usize, i: usize) {
        let t = &self.types[self.insts[id].ty];
        let p = &t.params[i];
        let inst = &self.insts[id];
        let d = match (inst.parent, inst.decl) {
            (Some(par), Some(dc)) => {
                let decl = &self.types[self.insts[par].ty].insts[dc];
                Diagnostic::error(
                    codes::MISSING_PARAM,
                    format!("parameter `{}` of `{}` has no default and is not set", p.name, t.name),
                    decl.span,
                )
                .with_label(p.span, "declared here without a default")
                .with_help(format!(
                    "set it in the instance: {{ type = \"{}\", {} = ... }}",
                    t.name, p.name
                ))
            }
            _ => Diagnostic::error(
                codes::MISSING_PARAM,
                format!("parameter `{}` has no value", p.name),
                p.span,
            )
            .with_help("give it a `default`"),
        };
        self.push_at(d, id);
    }

    /// Follows hops from instance `id`.
    fn walk(&self, id: usize, hops: &[Hop], fv: ForVals) -> Result<usize, Option<Diagnostic>> {
        let mut cur = id;
        for h in hops {
            match self.insts[cur].children.get(h.child) {
                Some(Slot::One(c)) => cur = *c,
                Some(Slot::Many(v)) => {
                    let Some((ix, span)) = &h.index else { return Err(None) };
                    let i = self.eval_struct(ix, (id, fv))?;
                    if i.fract() != 0.0 || i < 1.0 || i > v.len() as f64 {
                        let name = &self.types[self.insts[cur].ty].insts[h.child].name;
                        return Err(Some(
                            Diagnostic::error(
                                codes::INDEX_RANGE,
                                format!("index {i} is out of range for `{name}`, which has {} elements", v.len()),
                                *span,
                            )
                            .with_help(format!("valid indices are 1 to {}", v.len())),
                        ));
                    }
                    cur = v[i as usize - 1];
                }
                None => {
                    // Only possible while counts are evaluated: the instance is built later.
                    return Err(Some(Diagnostic::error(
                        codes::NOT_STRUCTURAL,
                        "this value reads an instance that is built later; declare that instance first",
                        Span::DUMMY,
                    )));
                }
            }
        }
        Ok(cur)
    }

    /// Evaluates a structural expression (constants and structural parameters).
    fn eval_struct(&self, e: &TExpr, ctx: Ctx) -> Result<f64, Option<Diagnostic>> {
        let ev = |x: &TExpr| self.eval_struct(x, ctx);
        Ok(match e {
            TExpr::Const(v) => *v,
            TExpr::ForIndex(k) => ctx.1.get(*k).ok_or(None)?,
            TExpr::Ref(r) => {
                let t = self.walk(ctx.0, &r.hops, ctx.1).map_err(|e| {
                    e.map(|d| {
                        if d.span.is_dummy() {
                            Diagnostic { span: r.span, ..d }
                        } else {
                            d
                        }
                    })
                })?;
                match r.item {
                    Item::Param(p) => match self.insts[t].params.get(p) {
                        Some(PVal::Structural(v)) => *v,
                        Some(PVal::Missing) => return Err(None),
                        _ => {
                            let name = &self.types[self.insts[t].ty].params[p].name;
                            return Err(Some(Diagnostic::error(
                                codes::NOT_STRUCTURAL,
                                format!("`{name}` is not a structural parameter, but this value is needed while building the model"),
                                r.span,
                            ).with_help(format!("declare it with `structural = true`: parameters.{name} = {{ default = ..., structural = true }}"))));
                        }
                    },
                    _ => {
                        return Err(Some(Diagnostic::error(
                            codes::NOT_STRUCTURAL,
                            "a variable cannot be used while building the model (instance counts, ranges, indices)",
                            r.span,
                        )))
                    }
                }
            }
            TExpr::Unary(UnOp::Neg, a) => -ev(a)?,
            TExpr::Unary(UnOp::Not, a) => f64::from(ev(a)? == 0.0),
            TExpr::Binary(op, a, b) => {
                let (a, b) = (ev(a)?, ev(b)?);
                op.apply(a, b)
            }
            TExpr::If(c, a, b) => {
                if ev(c)? != 0.0 {
                    ev(a)?
                } else {
                    ev(b)?
                }
            }
            TExpr::Call(b, args) => {
                let v: Vec<f64> = args.iter().map(ev).collect::<Result<_, _>>()?;
                use kirchhoff_dae::Builtin as B;
                match b {
                    B::Min => v[0].min(v[1]),
                    B::Max => v[0].max(v[1]),
                    B::Floor => v[0].floor(),
                    B::Ceil => v[0].ceil(),
                    B::Abs => v[0].abs(),
                    B::Sqrt => v[0].sqrt(),
                    B::Exp => v[0].exp(),
                    B::Log => v[0].ln(),
                    B::Log10 => v[0].log10(),
                    B::Pow => v[0].powf(v[1]),
                    B::Sign => v[0].signum(),
                    _ => {
                        return Err(Some(Diagnostic::error(
                            codes::NOT_STRUCTURAL,
                            format!("`{}` cannot be used in a structural value", b.name()),
                            Span::DUMMY,
                        )))
                    }
                }
            }
            TExpr::NoEvent(a) => ev(a)?,
            TExpr::Time
            | TExpr::Initial
            | TExpr::Der(_)
            | TExpr::Pre(_)
            | TExpr::Table(..)
            | TExpr::External(..)
            | TExpr::InStream(_)
            | TExpr::ActualStream(_) => {
                return Err(Some(Diagnostic::error(
                    codes::NOT_STRUCTURAL,
                    "this value must be known while building the model",
                    Span::DUMMY,
                )))
            }
        })
    }

    fn var_of(&self, r: &RefT, ctx: Ctx) -> Result<VarId, Option<Diagnostic>> {
        let t = self.walk(ctx.0, &r.hops, ctx.1)?;
        let inst = &self.insts[t];
        match r.item {
            Item::Var(v) => inst.vars.get(v).copied().ok_or(None),
            Item::PortVar(p, k) => inst
                .ports
                .get(p)
                .and_then(|&pi| self.ports[pi].vars.get(k))
                .copied()
                .ok_or(None),
            Item::Param(_) => Err(None),
        }
    }

    fn tr(&mut self, e: &TExpr, ctx: Ctx) -> Result<Expr, Option<Diagnostic>> {
        Ok(match e {
            TExpr::Const(v) => Expr::Const(*v),
            TExpr::Time => Expr::Time,
            TExpr::Initial => Expr::Initial,
            TExpr::ForIndex(k) => Expr::Const(ctx.1.get(*k).ok_or(None)?),
            TExpr::Ref(r) => match r.item {
                Item::Param(p) => {
                    let t = self.walk(ctx.0, &r.hops, ctx.1)?;
                    match self.insts[t].params.get(p) {
                        Some(PVal::Runtime(id)) => Expr::Param(*id),
                        Some(PVal::Structural(v)) => Expr::Const(*v),
                        _ => return Err(None),
                    }
                }
                _ => Expr::Var(self.var_of(r, ctx)?),
            },
            TExpr::Der(r) => Expr::Der(self.var_of(r, ctx)?),
            TExpr::Pre(r) => Expr::Pre(self.var_of(r, ctx)?),
            TExpr::Unary(op, a) => Expr::Unary(*op, Box::new(self.tr(a, ctx)?)),
            TExpr::Binary(op, a, b) => Expr::Binary(*op, Box::new(self.tr(a, ctx)?), Box::new(self.tr(b, ctx)?)),
            TExpr::If(c, a, b) => Expr::If(
                Box::new(self.tr(c, ctx)?),
                Box::new(self.tr(a, ctx)?),
                Box::new(self.tr(b, ctx)?),
            ),
            TExpr::Call(b, args) => Expr::Call(*b, args.iter().map(|a| self.tr(a, ctx)).collect::<Result<_, _>>()?),
            TExpr::Table(ti, args) => {
                let id = TableId(self.insts[ctx.0].table_base + *ti as u32);
                Expr::Table(id, args.iter().map(|a| self.tr(a, ctx)).collect::<Result<_, _>>()?)
            }
            TExpr::External(name, args) => {
                let id = match self.externals.get(name) {
                    Some(id) => *id,
                    None => {
                        let id = ExternalId(self.dae.externals.len() as u32);
                        self.dae.externals.push(name.clone());
                        self.externals.insert(name.clone(), id);
                        id
                    }
                };
                Expr::External(id, args.iter().map(|a| self.tr(a, ctx)).collect::<Result<_, _>>()?)
            }
            TExpr::NoEvent(a) => Expr::NoEvent(Box::new(self.tr(a, ctx)?)),
            TExpr::InStream(r) => {
                let (pi, k) = self.stream_of(r, ctx)?;
                Expr::Var(self.instream_var(pi, k))
            }
            TExpr::ActualStream(r) => {
                let (pi, k) = self.stream_of(r, ctx)?;
                self.actual_stream(pi, k)
            }
        })
    }

    /// The port (global index) and the variable of a stream reference.
    fn stream_of(&self, r: &RefT, ctx: Ctx) -> Result<(usize, usize), Option<Diagnostic>> {
        let t = self.walk(ctx.0, &r.hops, ctx.1)?;
        match r.item {
            Item::PortVar(p, k) => Ok((*self.insts[t].ports.get(p).ok_or(None)?, k)),
            _ => Err(None),
        }
    }

    /// The type's declaration of port `pi`.
    fn port_type(&self, pi: usize) -> &'a crate::types::PortT {
        let types = self.types;
        let p = &self.ports[pi];
        &types[self.insts[p.inst].ty].ports[p.local]
    }

    /// The variable that stands for `inStream` of variable `k` of port `pi` (created on
    /// first use; its equation comes from the port's connection set).
    fn instream_var(&mut self, pi: usize, k: usize) -> VarId {
        let key = (pi as u32, k as u32);
        if let Some(&v) = self.instream.get(&key) {
            return v;
        }
        let own = self.dae.variables[self.ports[pi].vars[k].index()].clone();
        let vid = VarId(self.dae.variables.len() as u32);
        self.dae.variables.push(Variable {
            name: format!("inStream({})", own.name),
            start: None,
            doc: format!(
                "the mixture of `{}` flowing into the port from its connection set",
                own.name
            ),
            ..own
        });
        self.instream.insert(key, vid);
        self.instream_order.push(key);
        vid
    }

    /// `actualStream` of variable `k` of port `pi`: inStream for inflow (m > 0), the port's
    /// own outflow value for outflow, blended smoothly over |m| < eps:
    /// (in + h)/2 + m (in - h) / (2 sqrt(m^2 + eps^2)). For a two-port connection the
    /// products m actualStream of the two sides cancel exactly.
    fn actual_stream(&mut self, pi: usize, k: usize) -> Expr {
        let pt = self.port_type(pi);
        let (Some(fk), eps) = (pt.stream_flow, pt.eps) else {
            return Expr::Const(0.0);
        };
        let inflow = Expr::Var(self.instream_var(pi, k));
        let h = Expr::Var(self.ports[pi].vars[k]);
        let m = Expr::Var(self.ports[pi].vars[fk]);
        let mean = Expr::binary(
            BinOp::Div,
            Expr::binary(BinOp::Add, inflow.clone(), h.clone()),
            Expr::Const(2.0),
        );
        let s = Expr::Call(
            kirchhoff_dae::Builtin::Sqrt,
            vec![Expr::binary(
                BinOp::Add,
                Expr::binary(BinOp::Pow, m.clone(), Expr::Const(2.0)),
                Expr::binary(BinOp::Pow, Expr::Const(eps), Expr::Const(2.0)),
            )],
        );
        let blend = Expr::binary(
            BinOp::Div,
            Expr::binary(BinOp::Mul, m, Expr::binary(BinOp::Sub, inflow, h)),
            Expr::binary(BinOp::Mul, Expr::Const(2.0), s),
        );
        Expr::binary(BinOp::Add, mean, blend)
    }

    /// What element `e` of a connection set delivers into the set for stream variable
    /// `k` when fluid enters the set through it, and the flow through it into the set. A
    /// port seen from outside delivers its own outflow value, with the flow -m (m being
    /// its flow into its component); a composite's port seen from inside delivers what
    /// flows into the composite, which is the port's `inStream` in the set above, with m.
    fn delivery(&mut self, e: u32, k: usize) -> (Expr, Expr) {
        let pi = (e / 2) as usize;
        let fk = self.port_type(pi).stream_flow.unwrap_or(0);
        let m = Expr::Var(self.ports[pi].vars[fk]);
        if e % 2 == 1 {
            (Expr::Var(self.instream_var(pi, k)), m)
        } else {
            (Expr::Var(self.ports[pi].vars[k]), Expr::neg(m))
        }
    }

    /// The mixture of stream variable `k` flowing out of set `g` into element `except`.
    /// With one other element it is exactly what that one delivers. With n >= 2 others,
    /// whose inflows into the set are w_j = max(f_j, 0) with D = sum w_j, it is
    /// (D^2 sum w_j h_j + eps^3 sum h_j) / (D^3 + n eps^3): the inflow-weighted mean of
    /// the deliveries h_j up to a relative eps^3/D^3, blending smoothly into their plain
    /// mean when nothing flows in. An element without inflow gets no weight while others
    /// flow, so a port at rest (a pressure reference, a sensor) does not disturb the
    /// mixture. `None` for a set of `except` alone.
    fn mixture(&mut self, g: &[u32], except: u32, k: usize, eps: f64) -> Option<Expr> {
        let others: Vec<u32> = g.iter().copied().filter(|&e| e != except).collect();
        match others.len() {
            0 => return None,
            1 => return Some(self.delivery(others[0], k).0),
            _ => {}
        }
        let add = |acc: Option<Expr>, x: Expr| {
            Some(match acc {
                None => x,
                Some(a) => Expr::binary(BinOp::Add, a, x),
            })
        };
        let (mut weighted, mut plain, mut total) = (None, None, None);
        let n = others.len();
        for e in others {
            let (value, inflow) = self.delivery(e, k);
            let w = Expr::NoEvent(Box::new(Expr::Call(
                kirchhoff_dae::Builtin::Max,
                vec![inflow, Expr::Const(0.0)],
            )));
            weighted = add(weighted, Expr::binary(BinOp::Mul, w.clone(), value.clone()));
            plain = add(plain, value);
            total = add(total, w);
        }
        let (weighted, plain, total) = (weighted?, plain?, total?);
        // Written as powers of eps, so that the printed equation shows the connector's eps.
        let eps3 = || Expr::binary(BinOp::Pow, Expr::Const(eps), Expr::Const(3.0));
        let num = Expr::binary(
            BinOp::Add,
            Expr::binary(
                BinOp::Mul,
                Expr::binary(BinOp::Pow, total.clone(), Expr::Const(2.0)),
                weighted,
            ),
            Expr::binary(BinOp::Mul, eps3(), plain),
        );
        let den = Expr::binary(
            BinOp::Add,
            Expr::binary(BinOp::Pow, total, Expr::Const(3.0)),
            Expr::binary(BinOp::Mul, Expr::Const(n as f64), eps3()),
        );
        Some(Expr::binary(BinOp::Div, num, den))
    }

    /// Translates, reporting failures with the instance note.
    fn tr_or_report(&mut self, e: &TExpr, ctx: Ctx, at: usize) -> Option<Expr> {
        match self.tr(e, ctx) {
            Ok(x) => Some(x),
            Err(Some(d)) => {
                self.push_at(d, at);
                None
            }
            Err(None) => None,
        }
    }

    fn origin(&self, id: usize) -> Origin {
        let inst = &self.insts[id];
        Origin {
            instance_path: inst.path.clone(),
            component: Some(self.types[inst.ty].name.clone()),
        }
    }

    fn push_eq(&mut self, lhs: Expr, rhs: Expr, kind: EquationKind, owner: usize, span: Span) {
        let origin = self.origin(owner);
        self.dae.equations.push(Equation {
            lhs,
            rhs,
            kind,
            origin,
            span,
        });
        self.insts[owner].own_eqs += 1;
    }

    fn fill(&mut self, id: usize) {
        let types = self.types;
        let t = &types[self.insts[id].ty];
        for (i, p) in t.params.iter().enumerate() {
            let PVal::Runtime(pid) = self.insts[id].params[i] else {
                continue;
            };
            let value = match self.override_of(id, |o| matches!(o, OverTarget::Param(q) if *q == i)) {
                Some((e, pctx)) => self.tr_or_report(e, pctx, id),
                None => match &p.default {
                    Some(e) => self.tr_or_report(e, (id, ForVals::NONE), id),
                    None => {
                        self.missing_param(id, i);
                        None
                    }
                },
            };
            if let Some(v) = value {
                self.dae.parameters[pid.index()].value = v;
            }
        }
        for (i, v) in t.vars.iter().enumerate() {
            let vid = self.insts[id].vars[i];
            let start = match self.override_of(id, |o| matches!(o, OverTarget::Start(q) if *q == i)) {
                Some((e, pctx)) => self.tr_or_report(e, pctx, id),
                None => match &v.start {
                    Some(e) => self.tr_or_report(e, (id, ForVals::NONE), id),
                    None => None,
                },
            };
            self.dae.variables[vid.index()].start = start;
            if let Some((e, pctx)) = self.override_of(id, |o| matches!(o, OverTarget::Fixed(q) if *q == i)) {
                if let Ok(f) = self.eval_struct(e, pctx) {
                    self.dae.variables[vid.index()].fixed = f != 0.0;
                }
            }
        }
        for eq in &t.eqs {
            let l = self.tr_or_report(&eq.lhs, (id, ForVals::NONE), id);
            let r = self.tr_or_report(&eq.rhs, (id, ForVals::NONE), id);
            if let (Some(l), Some(r)) = (l, r) {
                self.push_eq(l, r, EquationKind::User, id, eq.span);
            }
        }
        for inp in &t.inputs {
            let vid = self.insts[id].vars[inp.var];
            let name = self.dae.variables[vid.index()].name.clone();
            let rhs = if let Some(ti) = inp.table {
                Expr::Table(TableId(self.insts[id].table_base + ti as u32), vec![Expr::Time])
            } else {
                let value = inp
                    .default
                    .as_ref()
                    .and_then(|e| self.tr_or_report(e, (id, ForVals::NONE), id))
                    .unwrap_or(Expr::Const(0.0));
                let pid = ParamId(self.dae.parameters.len() as u32);
                let unit = self.dae.variables[vid.index()].unit.clone();
                self.dae.parameters.push(Parameter {
                    name,
                    unit,
                    value,
                    doc: format!("value of input `{}`", t.vars[inp.var].name),
                    span: inp.span,
                });
                Expr::Param(pid)
            };
            self.push_eq(Expr::Var(vid), rhs, EquationKind::Binding, id, inp.span);
        }
        for c in &t.connects {
            self.connect(id, c, ForVals::NONE);
        }
        for f in &t.fors {
            self.expand_for(id, f, ForVals::NONE);
        }
        for w in &t.whens {
            self.add_when(id, w, ForVals::NONE);
        }
    }

    /// Generates a `for` block's connections, equations, nested blocks and
    /// `when` clauses once per index value; `outer` holds the indices of the
    /// enclosing blocks.
    fn expand_for(&mut self, id: usize, f: &ForT, outer: ForVals) {
        let range = (
            self.eval_struct(&f.from, (id, outer)),
            self.eval_struct(&f.to, (id, outer)),
        );
        let (from, to) = match range {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => {
                if let Some(d) = e {
                    let d = if d.span.is_dummy() {
                        Diagnostic { span: f.span, ..d }
                    } else {
                        d
                    };
                    self.push_at(d, id);
                }
                return;
            }
        };
        if from.fract() != 0.0 || to.fract() != 0.0 || from.abs() > 1e9 || to.abs() > 1e9 || (to - from) > 1e7 {
            let d = Diagnostic::error(
                codes::STRUCT_EVAL,
                format!("a `for` range needs whole-number bounds, found {from}:{to}"),
                f.span,
            );
            self.push_at(d, id);
            return;
        }
        let mut i = from;
        while i <= to {
            let fv = outer.with(i);
            for c in &f.connects {
                self.connect(id, c, fv);
            }
            for eq in &f.equations {
                let l = self.tr_or_report(&eq.lhs, (id, fv), id);
                let r = self.tr_or_report(&eq.rhs, (id, fv), id);
                if let (Some(l), Some(r)) = (l, r) {
                    self.push_eq(l, r, EquationKind::User, id, eq.span);
                }
            }
            for g in &f.fors {
                self.expand_for(id, g, fv);
            }
            for w in &f.whens {
                self.add_when(id, w, fv);
            }
            i += 1.0;
        }
    }

    fn add_when(&mut self, id: usize, w: &WhenT, fv: ForVals) {
        let Some(cond) = self.tr_or_report(&w.cond, (id, fv), id) else {
            return;
        };
        let mut actions = Vec::new();
        for a in &w.actions {
            let var = match self.var_of(&a.target, (id, fv)) {
                Ok(v) => v,
                Err(e) => {
                    if let Some(d) = e {
                        self.push_at(d, id);
                    }
                    continue;
                }
            };
            let Some(value) = self.tr_or_report(&a.value, (id, fv), id) else {
                continue;
            };
            actions.push(if a.reinit {
                WhenAction::Reinit {
                    var,
                    value,
                    span: a.span,
                }
            } else {
                WhenAction::Assign {
                    var,
                    value,
                    span: a.span,
                }
            });
        }
        let origin = self.origin(id);
        self.dae.whens.push(WhenClause {
            condition: cond,
            actions,
            origin,
            span: w.span,
        });
    }

    fn find(&mut self, x: u32) -> u32 {
        find_in(&mut self.uf, x)
    }

    fn connect(&mut self, id: usize, c: &crate::types::ConnectT, fv: ForVals) {
        let mut elems = Vec::with_capacity(c.ends.len());
        let mut local = Vec::with_capacity(c.ends.len());
        for end in &c.ends {
            let inst = match self.walk(id, &end.hops, fv) {
                Ok(t) => t,
                Err(e) => {
                    if let Some(d) = e {
                        self.push_at(d, id);
                    }
                    return;
                }
            };
            let inside = end.hops.is_empty();
            let Some(&p) = self.insts[inst].ports.get(end.port) else {
                return;
            };
            elems.push((p * 2 + usize::from(inside)) as u32);
            local.push(end.hops.len() <= 1);
        }
        // Ends of this component's own ports and of its children's ports are
        // its own elements; deeper ones belong to the set of an inner component.
        let own: Vec<u32> = elems.iter().zip(&local).filter(|(_, &l)| l).map(|(&e, _)| e).collect();
        for w in own.windows(2) {
            let (a, b) = (find_in(&mut self.uf_local, w[0]), find_in(&mut self.uf_local, w[1]));
            if a != b {
                self.uf_local[a as usize] = b;
            }
        }
        for &e in &elems {
            if !self.seen_flag[e as usize] {
                self.seen_flag[e as usize] = true;
                self.seen.push(e);
                self.elem_span[e as usize] = c.span;
            }
            self.elem_owner[e as usize] = self.elem_owner[e as usize].min(id as u32);
        }
        for w in elems.windows(2) {
            let (a, b) = (self.find(w[0]), self.find(w[1]));
            if a != b {
                self.uf[a as usize] = b;
            }
        }
    }

    fn connections(&mut self) {
        let types = self.types;
        let mut groups: Vec<Vec<u32>> = Vec::new();
        let mut group_of: HashMap<u32, usize> = HashMap::new();
        let seen = std::mem::take(&mut self.seen);
        for &e in &seen {
            let r = self.find(e);
            let g = *group_of.entry(r).or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            });
            groups[g].push(e);
        }
        // The owner and the connect statement of each set, for the stream equations below.
        let mut set_of: Vec<(usize, Span)> = vec![(0, Span::DUMMY); groups.len()];
        for (gi, g) in groups.iter().enumerate() {
            if g.len() < 2 {
                continue;
            }
            // Sets joined through a deep end (`a.b.port`) are owned by the
            // highest component involved (parents have smaller ids).
            let owner = g.iter().map(|&e| self.elem_owner[e as usize]).min().unwrap_or(0) as usize;
            let p0 = &self.ports[(g[0] / 2) as usize];
            let pt = &types[self.insts[p0.inst].ty].ports[p0.local];
            // A set joined through a deep end (`a.b.port`) is owned higher up
            // than the components whose elements it holds. Each such
            // component is counted as if it held the equations of its own
            // part of the set (as it does when nothing reaches into it), and
            // the owner that many fewer, so that connecting a port from
            // outside leaves inner balances unchanged.
            // A set gives one equation per flow and, per potential, one fewer than its
            // members; per stream, one for each composite port seen from inside (its
            // outflow, the mixture of what the inside delivers), none for the others.
            let flows = pt.vars.iter().filter(|v| v.kind == ConnVarKind::Flow).count();
            let streams = pt.vars.iter().filter(|v| v.kind == ConnVarKind::Stream).count();
            let others = pt.vars.len() - flows - streams;
            let mut natural: Vec<(usize, u32)> = Vec::new();
            let mut inside_of: Vec<usize> = Vec::new();
            for &e in g {
                let inst = self.ports[(e / 2) as usize].inst;
                let n = if e % 2 == 1 {
                    inst
                } else {
                    self.insts[inst].parent.unwrap_or(inst)
                };
                if n != owner {
                    natural.push((n, find_in(&mut self.uf_local, e)));
                    if e % 2 == 1 {
                        inside_of.push(n);
                    }
                }
            }
            natural.sort_unstable();
            let mut credits: Vec<(usize, isize)> = Vec::new();
            let mut i = 0;
            while i < natural.len() {
                let n = natural[i].0;
                let (mut members, mut sets) = (0, 0);
                while i < natural.len() && natural[i].0 == n {
                    members += 1;
                    if i == 0 || natural[i - 1] != natural[i] {
                        sets += 1;
                    }
                    i += 1;
                }
                let inside = inside_of.iter().filter(|&&x| x == n).count();
                credits.push((
                    n,
                    (flows * sets + others * (members - sets) + streams * inside) as isize,
                ));
            }
            let span = self.elem_span[g[0] as usize];
            set_of[gi] = (owner, span);
            for (k, pv) in pt.vars.iter().enumerate() {
                let var = |f: &Self, e: u32| f.ports[(e / 2) as usize].vars[k];
                match pv.kind {
                    ConnVarKind::Flow => {
                        let mut lhs: Option<Expr> = None;
                        for &e in g {
                            let v = Expr::Var(var(self, e));
                            let inside = e % 2 == 1;
                            lhs = Some(match (lhs, inside) {
                                (None, false) => v,
                                (None, true) => Expr::neg(v),
                                (Some(l), false) => Expr::binary(BinOp::Add, l, v),
                                (Some(l), true) => Expr::binary(BinOp::Sub, l, v),
                            });
                        }
                        if let Some(l) = lhs {
                            self.push_eq(l, Expr::Const(0.0), EquationKind::ConnectFlow, owner, span);
                        }
                    }
                    ConnVarKind::Stream => {
                        // Stream variables are not equated: only a composite's port seen
                        // from inside gets an equation, its outflow value.
                        let eps = pt.eps;
                        if pt.stream_flow.is_none() {
                            continue;
                        }
                        for &e in g.iter().filter(|&&e| e % 2 == 1) {
                            let Some(mix) = self.mixture(g, e, k, eps) else {
                                continue;
                            };
                            let v = Expr::Var(var(self, e));
                            self.push_eq(v, mix, EquationKind::ConnectStream, owner, span);
                        }
                    }
                    _ => {
                        let first = var(self, g[0]);
                        for &e in &g[1..] {
                            let v = var(self, e);
                            self.push_eq(
                                Expr::Var(first),
                                Expr::Var(v),
                                EquationKind::ConnectPotential,
                                owner,
                                span,
                            );
                        }
                    }
                }
            }
            for (n, c) in credits {
                self.insts[n].own_eqs += c;
                self.insts[owner].own_eqs -= c;
            }
        }
        let set_index: HashMap<u32, usize> = groups
            .iter()
            .enumerate()
            .filter(|(_, g)| g.len() >= 2)
            .flat_map(|(gi, g)| g.iter().map(move |&e| (e, gi)))
            .collect();
        // Unconnected outside flows are zero (the parent owns the equation).
        for p in 0..self.ports.len() {
            if self.seen_flag[p * 2] {
                continue;
            }
            let (inst, local) = (self.ports[p].inst, self.ports[p].local);
            let Some(owner) = self.insts[inst].parent else { continue };
            let pt = &types[self.insts[inst].ty].ports[local];
            for (k, pv) in pt.vars.iter().enumerate() {
                if pv.kind == ConnVarKind::Flow {
                    let v = self.ports[p].vars[k];
                    self.push_eq(
                        Expr::Var(v),
                        Expr::Const(0.0),
                        EquationKind::UnconnectedFlow,
                        owner,
                        pt.span,
                    );
                }
            }
        }
        // `inStream` of each port an equation reads, including those the equations above
        // asked for (which may ask for more): the mixture its set delivers into it, or for
        // a port outside every set its own outflow value. These variables and equations
        // are generated in pairs, so they are left out of the balance counts.
        let mut i = 0;
        while i < self.instream_order.len() {
            let (pi, k) = self.instream_order[i];
            i += 1;
            let (pi, k) = (pi as usize, k as usize);
            let aux = self.instream[&(pi as u32, k as u32)];
            let e = (pi * 2) as u32;
            let eps = self.port_type(pi).eps;
            let (rhs, owner, span) = match set_index.get(&e) {
                Some(&gi) => {
                    let (owner, span) = set_of[gi];
                    let mix = self.mixture(&groups[gi], e, k, eps);
                    if groups[gi].len() > 2 {
                        // A mixture is a guess's worth away from the port's own value.
                        let own = self.ports[pi].vars[k];
                        self.dae.variables[aux.index()].start = self.dae.variables[own.index()].start.clone();
                    }
                    (mix, owner, span)
                }
                None => {
                    let inst = self.ports[pi].inst;
                    let owner = self.insts[inst].parent.unwrap_or(inst);
                    (None, owner, self.port_type(pi).span)
                }
            };
            let rhs = rhs.unwrap_or(Expr::Var(self.ports[pi].vars[k]));
            let origin = self.origin(owner);
            self.dae.equations.push(Equation {
                lhs: Expr::Var(aux),
                rhs,
                kind: EquationKind::ConnectStream,
                origin,
                span,
            });
        }
    }

    /// A fixed start value that was never given is almost always an
    /// oversight (it silently means 0); warn once per declaration.
    fn fixed_without_start(&mut self) {
        let mut seen = std::collections::HashSet::new();
        for v in &self.dae.variables {
            if v.fixed && v.start.is_none() && seen.insert(v.span) {
                self.diags.push(
                    Diagnostic::warning(
                        codes::FIXED_WITHOUT_START,
                        format!("`{}` is fixed but has no start value, so it starts at 0", v.name),
                        v.span,
                    )
                    .with_help("give a `start`, or drop `fixed = true`"),
                );
            }
        }
    }

    /// Parameters are evaluated from each other at run time, so their
    /// dependencies must not form a cycle.
    fn parameter_cycles(&mut self) {
        let n = self.dae.parameters.len();
        let deps: Vec<Vec<u32>> = self
            .dae
            .parameters
            .iter()
            .map(|p| {
                let mut v = Vec::new();
                p.value.visit(&mut |e| {
                    if let Expr::Param(q) = e {
                        v.push(q.0);
                    }
                });
                v
            })
            .collect();
        // 0 = unvisited, 1 = on the stack, 2 = done.
        let mut state = vec![0u8; n];
        for s in 0..n {
            if state[s] != 0 {
                continue;
            }
            let mut stack: Vec<(u32, usize)> = vec![(s as u32, 0)];
            state[s] = 1;
            while let Some(&mut (u, ref mut k)) = stack.last_mut() {
                if let Some(&w) = deps[u as usize].get(*k) {
                    *k += 1;
                    match state[w as usize] {
                        0 => {
                            state[w as usize] = 1;
                            stack.push((w, 0));
                        }
                        1 => {
                            let start = stack.iter().position(|&(x, _)| x == w).unwrap_or(0);
                            let mut names: Vec<&str> = stack[start..]
                                .iter()
                                .map(|&(x, _)| self.dae.parameters[x as usize].name.as_str())
                                .collect();
                            names.push(&self.dae.parameters[w as usize].name);
                            let d = Diagnostic::error(
                                codes::PARAM_CYCLE,
                                format!("parameters depend on each other in a cycle: {}", names.join(" -> ")),
                                self.dae.parameters[w as usize].span,
                            );
                            self.diags.push(d);
                            return;
                        }
                        _ => {}
                    }
                } else {
                    state[u as usize] = 2;
                    stack.pop();
                }
            }
        }
    }

    /// Local balance per component (reported at the definition, once per
    /// type), then the global count.
    fn balance(&mut self) {
        let types = self.types;
        let n = self.insts.len();
        let mut e_sub = vec![0isize; n];
        let mut u_sub = vec![0usize; n];
        let mut ok = vec![true; n];
        let mut reported = vec![false; types.len()];
        let mut any = false;
        // Children have larger ids than their parents (pre-order).
        for id in (0..n).rev() {
            let inst = &self.insts[id];
            let t = &types[inst.ty];
            let own_vars = t.vars.iter().filter(|v| !v.discrete).count();
            let port_vars: usize = t.ports.iter().map(|p| p.vars.len()).sum();
            let required_ports: usize = t
                .ports
                .iter()
                .map(|p| {
                    p.vars
                        .iter()
                        .filter(|v| {
                            matches!(v.kind, ConnVarKind::Flow | ConnVarKind::Stream)
                                || (v.kind == ConnVarKind::Signal && p.output)
                        })
                        .count()
                })
                .sum();
            e_sub[id] += inst.own_eqs;
            u_sub[id] += own_vars + port_vars;
            let required = u_sub[id] - (port_vars - required_ports);
            let balanced = e_sub[id] == required as isize;
            if let Some(p) = inst.parent {
                e_sub[p] += e_sub[id];
                u_sub[p] += u_sub[id];
                if !balanced || !ok[id] {
                    ok[p] = false;
                }
                if !balanced && ok[id] && !reported[inst.ty] {
                    reported[inst.ty] = true;
                    any = true;
                    let leaf = t.insts.is_empty();
                    let mut d = Diagnostic::error(
                        codes::UNBALANCED,
                        format!(
                            "component `{}` has {} equation{} for {} unknown{}",
                            t.name,
                            e_sub[id],
                            if e_sub[id] == 1 { "" } else { "s" },
                            required,
                            if required == 1 { "" } else { "s" }
                        ),
                        t.span,
                    );
                    if leaf {
                        let mut unknowns: Vec<String> =
                            t.vars.iter().filter(|v| !v.discrete).map(|v| v.name.clone()).collect();
                        for p in &t.ports {
                            for v in &p.vars {
                                if matches!(v.kind, ConnVarKind::Flow | ConnVarKind::Stream)
                                    || (v.kind == ConnVarKind::Signal && p.output)
                                {
                                    unknowns.push(format!("{}.{}", p.name, v.name));
                                }
                            }
                        }
                        d = d.with_note(format!("unknowns: {}", unknowns.join(", ")));
                        d = d.with_note("a component provides one equation per variable and per flow, stream (its outflow value) and output signal of its ports; potentials are set by connections");
                    } else {
                        d = d.with_note("counted over its own equations, its instances and its connections, against its variables, its instances' unknowns and the flows of its ports");
                    }
                    d = d.with_help(if e_sub[id] > required as isize {
                        "remove an equation or declare the missing unknown"
                    } else {
                        "add the missing equation(s)"
                    });
                    self.push_at(d, id);
                }
            }
        }
        let (ne, nu) = self.dae.balance();
        if !any && ne != nu {
            let root = &types[self.insts[0].ty];
            let mut d = Diagnostic::error(
                codes::GLOBAL_BALANCE,
                format!("the model has {ne} equations for {nu} unknowns"),
                root.span,
            );
            // A likely cause: an input signal nobody drives.
            let inputs: Vec<String> = self
                .ports
                .iter()
                .filter(|p| {
                    let pt = &types[self.insts[p.inst].ty].ports[p.local];
                    !pt.output && pt.vars.iter().all(|v| v.kind == ConnVarKind::Signal)
                })
                .filter(|p| !self.seen_flag[self.insts[p.inst].ports[p.local] * 2])
                .map(|p| {
                    let pt = &types[self.insts[p.inst].ty].ports[p.local];
                    join(&self.insts[p.inst].prefix, &pt.name)
                })
                .take(10)
                .collect();
            if !inputs.is_empty() {
                d = d.with_note(format!("unconnected input signals: {}", inputs.join(", ")));
            }
            let _ = fmt_dim;
            self.diags.push(d);
        }
    }
}
