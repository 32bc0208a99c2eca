//! The causal model to a [`CompiledModel`].
//!
//! Layouts:
//! - `y`: the states (in `FlatDae` order), then the tear variables (in block order);
//! - `d`: the discrete variables (in `FlatDae` order), then one boolean per
//!   event relation, then one per `when` clause (its condition's value);
//! - `p`: the parameters (in `FlatDae` order), then each table's data
//!   (`x`, then `y` for 2-D tables, then the values).
//!
//! Diagnostic codes: `codegen::E001` cycle among parameter defaults,
//! `E002` external function not registered, `E003` external arity mismatch,
//! `E004` parameter value depends on a variable or time, `E005` start value
//! depends on a variable, `E006` invalid table data, `E099` internal
//! inconsistency between analysis and code generation.

use crate::codes;
use crate::model::{ActionTarget, CompiledModel, ParamProgram, RelInfo, StartProgram, Stats, WhenInfo};
use crate::tape::{Builder, Cmp, Op, TableMeta};
use kirchhoff_analysis::{plain, AliasTarget, Block, CAction, CExpr, CausalModel, Unknown};
use kirchhoff_dae::{BinOp, Diagnostic, FlatDae, FunctionRegistry, Interpolation, Span, TableData, VarId, VarKind};
use std::sync::Arc;

const NONE: u32 = u32::MAX;

/// Analysis and code generation in one step.
pub fn compile_dae(dae: &FlatDae, registry: &FunctionRegistry) -> Result<CompiledModel, Vec<Diagnostic>> {
    let cm = kirchhoff_analysis::analyse(dae)?;
    compile(dae, &cm, registry)
}

struct Cg<'a> {
    b: Builder,
    dae: &'a FlatDae,
    tables: &'a [TableMeta],
    var_slot: Vec<u32>,
    der_slot: Vec<u32>,
    y_of_var: Vec<u32>,
    y_of_der: Vec<u32>,
    d_of_var: Vec<u32>,
    n_dvars: u32,
    /// Parameter and start tapes may not read variables.
    params_only: bool,
    time_tables: Vec<u32>,
}

impl<'a> Cg<'a> {
    /// A generator for tapes over `p` alone (parameter defaults, start
    /// values), which may not read variables.
    fn params_only(dae: &'a FlatDae, tables: &'a [TableMeta]) -> Self {
        let nv = dae.variables.len();
        Cg {
            b: Builder::new(),
            dae,
            tables,
            var_slot: vec![NONE; nv],
            der_slot: vec![NONE; nv],
            y_of_var: vec![NONE; nv],
            y_of_der: vec![NONE; nv],
            d_of_var: vec![NONE; nv],
            n_dvars: 0,
            params_only: true,
            time_tables: Vec::new(),
        }
    }

    fn var(&mut self, v: VarId) -> Result<u32, String> {
        let i = v.index();
        if self.params_only {
            return Err(format!("reads the variable `{}`", self.dae.var(v).name));
        }
        if self.var_slot[i] != NONE {
            return Ok(self.var_slot[i]);
        }
        let s = if self.y_of_var[i] != NONE {
            self.b.load(Op::Y(self.y_of_var[i]))
        } else if self.d_of_var[i] != NONE {
            self.b.load(Op::D(self.d_of_var[i]))
        } else {
            return Err(format!("`{}` is read before it is computed", self.dae.var(v).name));
        };
        self.var_slot[i] = s;
        Ok(s)
    }

    fn expr(&mut self, e: &CExpr) -> Result<u32, String> {
        Ok(match e {
            CExpr::Const(c) => self.b.constant(*c),
            CExpr::Var(v) => self.var(*v)?,
            CExpr::Param(p) => self.b.load(Op::P(p.0)),
            CExpr::Time => {
                if self.params_only {
                    return Err("reads `time`".into());
                }
                self.b.load(Op::Time)
            }
            CExpr::Initial => self.b.load(Op::Initial),
            CExpr::Der(v) => {
                if self.params_only {
                    return Err(format!("reads `der({})`", self.dae.var(*v).name));
                }
                let i = v.index();
                if self.der_slot[i] != NONE {
                    self.der_slot[i]
                } else if self.y_of_der[i] != NONE {
                    let s = self.b.load(Op::Y(self.y_of_der[i]));
                    self.der_slot[i] = s;
                    s
                } else {
                    return Err(format!(
                        "`der({})` is read before it is computed",
                        self.dae.var(*v).name
                    ));
                }
            }
            CExpr::Pre(v) => {
                if !self.params_only && self.d_of_var[v.index()] != NONE {
                    self.b.load(Op::Pre(self.d_of_var[v.index()]))
                } else {
                    self.var(*v)?
                }
            }
            CExpr::Rel(k) => {
                if self.params_only {
                    return Err("contains an event relation".into());
                }
                self.b.load(Op::D(self.n_dvars + k))
            }
            CExpr::Neg(a) => {
                let a = self.expr(a)?;
                self.b.push(Op::Neg(a))
            }
            CExpr::Not(a) => {
                let a = self.expr(a)?;
                self.b.push(Op::Not(a))
            }
            CExpr::Bin(op, a, b) => {
                let (a, b) = (self.expr(a)?, self.expr(b)?);
                self.b.push(match op {
                    BinOp::Add => Op::Add(a, b),
                    BinOp::Sub => Op::Sub(a, b),
                    BinOp::Mul => Op::Mul(a, b),
                    BinOp::Div => Op::Div(a, b),
                    BinOp::Pow => Op::Pow(a, b),
                    BinOp::Lt => Op::Cmp(Cmp::Lt, a, b),
                    BinOp::Le => Op::Cmp(Cmp::Le, a, b),
                    BinOp::Gt => Op::Cmp(Cmp::Gt, a, b),
                    BinOp::Ge => Op::Cmp(Cmp::Ge, a, b),
                    BinOp::Eq => Op::Cmp(Cmp::Eq, a, b),
                    BinOp::Ne => Op::Cmp(Cmp::Ne, a, b),
                    BinOp::And => Op::And(a, b),
                    BinOp::Or => Op::Or(a, b),
                })
            }
            CExpr::If(c, a, b) => {
                let (c, a, b) = (self.expr(c)?, self.expr(a)?, self.expr(b)?);
                self.b.push(Op::Select(c, a, b))
            }
            CExpr::Call(f, args) => {
                let s: Vec<u32> = args.iter().map(|a| self.expr(a)).collect::<Result<_, _>>()?;
                match s.as_slice() {
                    [a] => self.b.push(Op::F1(*f, *a)),
                    [a, b] if *f == kirchhoff_dae::Builtin::Pow => self.b.push(Op::Pow(*a, *b)),
                    [a, b] => self.b.push(Op::F2(*f, *a, *b)),
                    _ => return Err(format!("`{}` with {} arguments", f.name(), s.len())),
                }
            }
            CExpr::Table(t, args) => {
                let m = &self.tables[t.index()];
                let s: Vec<u32> = args.iter().map(|a| self.expr(a)).collect::<Result<_, _>>()?;
                let (x, y) = match (m.two_d, s.as_slice()) {
                    (false, [x]) => (*x, NONE),
                    (true, [x, y]) => (*x, *y),
                    _ => return Err(format!("table `{}` with {} arguments", m.name, s.len())),
                };
                if !m.two_d
                    && m.interpolation == Interpolation::Constant
                    && matches!(args[0], CExpr::Time)
                    && !self.time_tables.contains(&t.0)
                {
                    self.time_tables.push(t.0);
                }
                self.b.table(t.0, x, y)
            }
            CExpr::External(x, args) => {
                if self.params_only {
                    return Err(format!("calls the external `{}`", self.dae.externals[x.index()]));
                }
                let s: Vec<u32> = args.iter().map(|a| self.expr(a)).collect::<Result<_, _>>()?;
                self.b.ext(x.0, s)
            }
        })
    }
}

fn internal(msg: String) -> Vec<Diagnostic> {
    vec![
        Diagnostic::error(codes::INTERNAL, format!("internal error: {msg}"), Span::DUMMY)
            .with_help("this is a bug in Kirchhoff; please report it with the model"),
    ]
}

/// Parameters in dependency order, or the cycle.
fn param_order(dae: &FlatDae) -> Result<Vec<usize>, Vec<Diagnostic>> {
    let n = dae.parameters.len();
    let deps: Vec<Vec<usize>> = dae
        .parameters
        .iter()
        .map(|p| {
            let mut d = Vec::new();
            p.value.visit(&mut |e| {
                if let kirchhoff_dae::Expr::Param(q) = e {
                    d.push(q.index());
                }
            });
            d
        })
        .collect();
    // Iterative DFS with colours: 0 new, 1 on the stack, 2 done.
    let mut colour = vec![0u8; n];
    let mut order = Vec::with_capacity(n);
    let mut errs = Vec::new();
    for root in 0..n {
        if colour[root] != 0 {
            continue;
        }
        let mut stack: Vec<(usize, usize)> = vec![(root, 0)];
        colour[root] = 1;
        while let Some(&mut (v, ref mut k)) = stack.last_mut() {
            if *k < deps[v].len() {
                let w = deps[v][*k];
                *k += 1;
                if colour[w] == 0 {
                    colour[w] = 1;
                    stack.push((w, 0));
                } else if colour[w] == 1 {
                    let pos = stack.iter().position(|&(x, _)| x == w).unwrap_or(0);
                    let names: Vec<String> = stack[pos..]
                        .iter()
                        .map(|&(x, _)| format!("`{}`", dae.parameters[x].name))
                        .collect();
                    let mut d = Diagnostic::error(
                        codes::PARAMETER_CYCLE,
                        format!(
                            "parameter defaults form a cycle: {} -> `{}`",
                            names.join(" -> "),
                            dae.parameters[w].name
                        ),
                        dae.parameters[w].span,
                    );
                    for &(x, _) in &stack[pos..] {
                        if x != w {
                            d = d.with_label(
                                dae.parameters[x].span,
                                format!("`{}` is defined here", dae.parameters[x].name),
                            );
                        }
                    }
                    errs.push(d.with_help("give one of these parameters a value that does not depend on the others"));
                }
            } else {
                colour[v] = 2;
                order.push(v);
                stack.pop();
            }
        }
    }
    if errs.is_empty() {
        Ok(order)
    } else {
        Err(errs)
    }
}

/// Compiles an analysed model. The registry binds the external functions
/// (missing ones are an error).
pub fn compile(dae: &FlatDae, cm: &CausalModel, registry: &FunctionRegistry) -> Result<CompiledModel, Vec<Diagnostic>> {
    // The derivative variables of index reduction are variables like the
    // others from here on (outputs, starts, the layout of `y`).
    let extended = cm.extended_dae(dae);
    let dae: &FlatDae = &extended;
    let nv = dae.variables.len();
    let np = dae.parameters.len();
    let mut errs = Vec::new();

    // Tables after the parameters in `p`.
    let mut defaults = vec![0.0; np];
    let mut tables = Vec::new();
    for t in &dae.tables {
        let off = defaults.len() as u32;
        let increasing =
            |s: &[f64]| !s.is_empty() && s.iter().all(|v| v.is_finite()) && s.windows(2).all(|w| w[0] < w[1]);
        let meta = match &t.data {
            TableData::OneD { x, values } => {
                if !increasing(x) || values.len() != x.len() {
                    errs.push(Diagnostic::error(
                        codes::BAD_TABLE,
                        format!(
                            "table `{}`: breakpoints must be strictly increasing, one value per breakpoint",
                            t.name
                        ),
                        t.span,
                    ));
                }
                defaults.extend_from_slice(x);
                defaults.extend_from_slice(values);
                defaults.resize(off as usize + 2 * x.len(), 0.0);
                TableMeta {
                    name: t.name.clone(),
                    two_d: false,
                    x_off: off,
                    nx: x.len() as u32,
                    y_off: off,
                    ny: 0,
                    v_off: off + x.len() as u32,
                    interpolation: t.interpolation,
                    extrapolation: t.extrapolation,
                }
            }
            TableData::TwoD { x, y, values } => {
                if !increasing(x) || !increasing(y) || values.len() != x.len() * y.len() {
                    errs.push(Diagnostic::error(
                        codes::BAD_TABLE,
                        format!(
                            "table `{}`: breakpoints must be strictly increasing, with {}x{} values",
                            t.name,
                            x.len(),
                            y.len()
                        ),
                        t.span,
                    ));
                }
                defaults.extend_from_slice(x);
                defaults.extend_from_slice(y);
                defaults.extend_from_slice(values);
                defaults.resize(off as usize + x.len() + y.len() + x.len() * y.len(), 0.0);
                TableMeta {
                    name: t.name.clone(),
                    two_d: true,
                    x_off: off,
                    nx: x.len() as u32,
                    y_off: off + x.len() as u32,
                    ny: y.len() as u32,
                    v_off: off + (x.len() + y.len()) as u32,
                    interpolation: t.interpolation,
                    extrapolation: t.extrapolation,
                }
            }
        };
        tables.push(meta);
    }
    if !errs.is_empty() {
        return Err(errs);
    }

    // Parameter program.
    let order = param_order(dae)?;
    let mut pg = Cg::params_only(dae, &tables);
    let mut segments = Vec::new();
    for &i in &order {
        let par = &dae.parameters[i];
        if let kirchhoff_dae::Expr::Const(c) = par.value {
            defaults[i] = c;
            continue;
        }
        let from = pg.b.len();
        match pg.expr(&plain(&par.value)) {
            Ok(s) => {
                if let Op::Const(k) = pg.b.tape.ops[s as usize] {
                    defaults[i] = pg.b.tape.consts[k as usize];
                } else {
                    segments.push((i as u32, from, pg.b.len(), s));
                }
            }
            Err(m) => errs.push(
                Diagnostic::error(
                    codes::BAD_PARAMETER_VALUE,
                    format!("the value of parameter `{}` {m}", par.name),
                    par.span,
                )
                .with_help("parameter values may only use constants and other parameters"),
            ),
        }
    }
    if !errs.is_empty() {
        return Err(errs);
    }
    let n_pslots = pg.b.tape.ops.len();
    let params = Arc::new(ParamProgram {
        names: dae.parameters.iter().map(|p| p.name.clone()).collect(),
        tape: std::mem::take(&mut pg.b.tape),
        segments,
        defaults,
        tables: tables.clone(),
        n_slots: n_pslots,
    });

    // Layout of y and d.
    let mut y_names = Vec::new();
    let mut differential = Vec::new();
    let mut nominal = Vec::new();
    let mut y_of_var = vec![NONE; nv];
    let mut y_of_der = vec![NONE; nv];
    let nominal_of = |v: VarId| -> f64 { dae.var(v).nominal.filter(|n| n.is_finite() && *n > 0.0).unwrap_or(1.0) };
    for &x in &cm.states {
        y_of_var[x.index()] = y_names.len() as u32;
        y_names.push(dae.var(x).name.clone());
        differential.push(true);
        nominal.push(nominal_of(x));
    }
    for u in &cm.algebraics {
        let k = y_names.len() as u32;
        match u {
            Unknown::Var(v) => {
                y_of_var[v.index()] = k;
                nominal.push(nominal_of(*v));
            }
            Unknown::Der(v) => {
                y_of_der[v.index()] = k;
                nominal.push(nominal_of(*v));
            }
        }
        y_names.push(u.name(dae));
        differential.push(false);
    }
    let has_nominal: Vec<bool> = cm
        .states
        .iter()
        .map(|&x| Some(x))
        .chain(cm.algebraics.iter().map(|u| match u {
            Unknown::Var(v) => Some(*v),
            Unknown::Der(_) => None,
        }))
        .map(|v| v.is_some_and(|v| dae.var(v).nominal.is_some_and(|n| n.is_finite() && n > 0.0)))
        .collect();
    let mut d_of_var = vec![NONE; nv];
    for (k, &v) in cm.discrete.iter().enumerate() {
        d_of_var[v.index()] = k as u32;
    }
    let n_dvars = cm.discrete.len() as u32;
    let n_d = n_dvars + cm.relations.len() as u32 + cm.whens.len() as u32;
    let printer = kirchhoff_analysis::Printer {
        dae,
        relations: &cm.relations,
    };
    let mut d_names: Vec<String> = cm.discrete.iter().map(|v| dae.var(*v).name.clone()).collect();
    for k in 0..cm.relations.len() {
        d_names.push(printer.print(&CExpr::Rel(k as u32)));
    }
    for w in &cm.whens {
        d_names.push(format!("when {}", printer.print(&w.condition)));
    }
    let mut fixed: Vec<bool> = cm.states.iter().map(|x| cm.starts[x.index()].fixed).collect();
    fixed.resize(y_names.len(), false);

    // Main tape: blocks in order, then the rows of f.
    let mut g = Cg {
        b: Builder::new(),
        dae,
        tables: &tables,
        var_slot: vec![NONE; nv],
        der_slot: vec![NONE; nv],
        y_of_var: y_of_var.clone(),
        y_of_der: y_of_der.clone(),
        d_of_var: d_of_var.clone(),
        n_dvars,
        params_only: false,
        time_tables: Vec::new(),
    };
    let mut named_slots = Vec::new();
    let mut residual_slots = Vec::new();
    // Computed values are named by their index among the outputs (the
    // variables in FlatDae order, then der() of the states).
    let mut state_pos = vec![NONE; nv];
    // der() outputs: the states, then the dummy states of index reduction.
    let der_outputs: Vec<VarId> = cm.states.iter().chain(&cm.dummy_states).copied().collect();
    for (k, x) in der_outputs.iter().enumerate() {
        state_pos[x.index()] = k as u32;
    }
    let out_index = |u: Unknown| -> u32 {
        match u {
            Unknown::Var(v) => v.0,
            Unknown::Der(v) => nv as u32 + state_pos[v.index()],
        }
    };
    let assign = |g: &mut Cg, u: Unknown, s: u32, named: &mut Vec<(u32, u32)>| {
        match u {
            Unknown::Var(v) => g.var_slot[v.index()] = s,
            Unknown::Der(v) => g.der_slot[v.index()] = s,
        }
        named.push((s, out_index(u)));
    };
    // (first op, end, equation) of the ops each equation added to the tape.
    let mut eq_ops: Vec<(u32, u32, usize)> = Vec::new();
    let n_eqs = dae.equations.len();
    let source_eq = |k: usize| if k < n_eqs { k } else { cm.differentiated[k - n_eqs] };
    for block in &cm.blocks {
        match block {
            Block::Explicit(a) => {
                let from = g.b.len();
                let s = g.expr(&a.value).map_err(internal)?;
                eq_ops.push((from, g.b.len(), source_eq(a.equation)));
                assign(&mut g, a.unknown, s, &mut named_slots);
            }
            Block::Torn {
                tears,
                assigns,
                residuals,
            } => {
                for u in tears {
                    let s = match u {
                        Unknown::Var(v) => g.var(*v),
                        Unknown::Der(v) => g.expr(&CExpr::Der(*v)),
                    }
                    .map_err(internal)?;
                    named_slots.push((s, out_index(*u)));
                }
                for a in assigns {
                    let from = g.b.len();
                    let s = g.expr(&a.value).map_err(internal)?;
                    eq_ops.push((from, g.b.len(), source_eq(a.equation)));
                    assign(&mut g, a.unknown, s, &mut named_slots);
                }
                for r in residuals {
                    let from = g.b.len();
                    residual_slots.push(g.expr(&r.expr).map_err(internal)?);
                    eq_ops.push((from, g.b.len(), source_eq(r.equation)));
                }
            }
        }
    }
    let mut rows = Vec::with_capacity(y_names.len());
    for &x in &cm.states {
        rows.push(g.expr(&CExpr::Der(x)).map_err(internal)?);
    }
    rows.extend_from_slice(&residual_slots);
    if rows.len() != y_names.len() {
        return Err(internal(format!("{} rows for {} unknowns", rows.len(), y_names.len())));
    }
    let main_end = g.b.len();

    // Roots.
    let mut relations = Vec::new();
    for r in &cm.relations {
        let lhs = g.expr(&r.lhs).map_err(internal)?;
        let rhs = g.expr(&r.rhs).map_err(internal)?;
        relations.push(RelInfo {
            lhs,
            rhs,
            flip: matches!(r.op, BinOp::Lt | BinOp::Le),
            inclusive: matches!(r.op, BinOp::Le | BinOp::Ge),
        });
    }
    let roots_end = g.b.len();

    // Outputs: every variable in FlatDae order, then der() of the states.
    let mut alias_of: Vec<Option<&AliasTarget>> = vec![None; nv];
    for a in &cm.aliases {
        alias_of[a.var.index()] = Some(&a.target);
    }
    let mut output_names = Vec::with_capacity(nv + der_outputs.len());
    let mut output_slots = Vec::with_capacity(nv + der_outputs.len());
    let alias_eq: std::collections::HashMap<usize, usize> =
        cm.aliases.iter().map(|a| (a.var.index(), a.equation)).collect();
    for (i, var) in dae.variables.iter().enumerate() {
        let v = VarId(i as u32);
        let from = g.b.len();
        let s = match alias_of[i] {
            Some(AliasTarget::Var { var: r, negated }) => {
                let s = g.var(*r).map_err(internal)?;
                if *negated {
                    g.b.push(Op::Neg(s))
                } else {
                    s
                }
            }
            Some(AliasTarget::Value(e)) => g.expr(e).map_err(internal)?,
            None => g.var(v).map_err(internal)?,
        };
        if let Some(&k) = alias_eq.get(&i) {
            eq_ops.push((from, g.b.len(), k));
        }
        output_names.push(var.name.clone());
        output_slots.push(s);
    }
    for &x in &der_outputs {
        output_names.push(format!("der({})", dae.var(x).name));
        output_slots.push(g.expr(&CExpr::Der(x)).map_err(internal)?);
    }
    let outputs_end = g.b.len();

    // Event tape: when conditions and action values.
    let mut whens = Vec::new();
    for (k, w) in cm.whens.iter().enumerate() {
        let cond = g.expr(&w.condition).map_err(internal)?;
        let mut actions = Vec::new();
        for a in &w.actions {
            match a {
                CAction::Assign { var, value } => {
                    let s = g.expr(value).map_err(internal)?;
                    let di = d_of_var[var.index()];
                    if di == NONE {
                        return Err(internal(format!("`{}` assigned but not discrete", dae.var(*var).name)));
                    }
                    actions.push((ActionTarget::D(di), s));
                }
                CAction::Reinit { var, value } => {
                    let s = g.expr(value).map_err(internal)?;
                    let yi = y_of_var[var.index()];
                    if yi == NONE || !differential.get(yi as usize).copied().unwrap_or(false) {
                        return Err(internal(format!("reinit of non-state `{}`", dae.var(*var).name)));
                    }
                    actions.push((ActionTarget::Y(yi), s));
                }
            }
        }
        whens.push(WhenInfo {
            cond,
            d_index: n_dvars + cm.relations.len() as u32 + k as u32,
            uses_initial: w.uses_initial,
            actions,
        });
    }
    let events_end = g.b.len();
    let time_tables = std::mem::take(&mut g.time_tables);
    let tape = std::mem::take(&mut g.b.tape);

    let (jac, pattern) = crate::jac::build(&tape, main_end as usize, &rows, rows.len());

    // Start values over p.
    let mut sg = Cg::params_only(dae, &tables);
    let mut start_y = Vec::new();
    let start_expr = |sg: &mut Cg, v: Option<VarId>, errs: &mut Vec<Diagnostic>| -> u32 {
        let e = v
            .and_then(|v| cm.starts[v.index()].value.clone())
            .unwrap_or(CExpr::Const(0.0));
        match sg.expr(&e) {
            Ok(s) => s,
            Err(m) => {
                let var = dae.var(v.unwrap_or(VarId(0)));
                errs.push(
                    Diagnostic::error(
                        codes::BAD_START_VALUE,
                        format!("the start value of `{}` {m}", var.name),
                        var.span,
                    )
                    .with_help("start values may only use constants and parameters"),
                );
                sg.b.constant(0.0)
            }
        }
    };
    for &x in &cm.states {
        start_y.push(start_expr(&mut sg, Some(x), &mut errs));
    }
    for u in &cm.algebraics {
        let v = match u {
            Unknown::Var(v) => Some(*v),
            Unknown::Der(_) => None,
        };
        start_y.push(start_expr(&mut sg, v, &mut errs));
    }
    let mut start_d = Vec::new();
    for &v in &cm.discrete {
        start_d.push(start_expr(&mut sg, Some(v), &mut errs));
    }
    if !errs.is_empty() {
        return Err(errs);
    }
    let start = StartProgram {
        tape: std::mem::take(&mut sg.b.tape),
        y: start_y,
        d: start_d,
    };
    // Entries without an explicit nominal take the magnitude of their
    // default start value (parameter starts included).
    {
        let p = crate::model::ParamSet::new(params.clone());
        let mut v = vec![0.0; start.tape.ops.len()];
        let cx = crate::tape::Ctx {
            t: 0.0,
            y: &[],
            d: &[],
            pre: &[],
            p: p.as_slice(),
            initial: true,
            tables: &tables,
            hints: &[],
            ext: &[],
            ext_names: &[],
        };
        if crate::tape::eval(&start.tape, 0, start.tape.ops.len(), &cx, &mut v, &mut []).is_ok() {
            for (k, &s) in start.y.iter().enumerate() {
                let x = v[s as usize];
                if nominal[k] == 1.0 && !has_nominal[k] && x.is_finite() && x != 0.0 {
                    nominal[k] = x.abs();
                }
            }
        }
    }

    let mut ext_calls: Vec<(u32, u32)> = tape
        .ops
        .iter()
        .filter_map(|op| {
            if let Op::Ext(e, _, n) = op {
                Some((*e, *n))
            } else {
                None
            }
        })
        .collect();
    ext_calls.sort_unstable();
    ext_calls.dedup();
    let max_args = ext_calls.iter().map(|&(_, n)| n as usize).max().unwrap_or(0);

    let stats = Stats {
        n_states: cm.states.len(),
        n_algebraic: cm.algebraics.len(),
        n_discrete: dae.variables.iter().filter(|v| v.kind == VarKind::Discrete).count(),
        n_roots: relations.len(),
        n_eliminated: cm.aliases.len(),
        tape_len: tape.ops.len(),
        jac_nnz: pattern.nnz(),
    };
    let rel_slots: Vec<u32> = relations.iter().flat_map(|r: &RelInfo| [r.lhs, r.rhs]).collect();
    let root_ops = crate::tape::cone(&tape, &rel_slots);
    let (only, keys) = crate::tape::param_only(&tape, main_end as usize);
    let hoist = crate::model::Hoist {
        ops: (0..main_end).filter(|&i| only[i as usize]).collect(),
        keys,
        rest: (0..main_end).filter(|&i| !only[i as usize]).collect(),
        root_rest: root_ops
            .iter()
            .copied()
            .filter(|&i| i >= main_end || !only[i as usize])
            .collect(),
    };
    let mut op_eq = vec![crate::model::NO_EQUATION; tape.ops.len()];
    for &(from, to, k) in &eq_ops {
        for e in &mut op_eq[from as usize..to as usize] {
            *e = k as u32;
        }
    }
    let printer = kirchhoff_dae::print::ExprPrinter::new(dae);
    let sites = crate::model::Sites {
        op_eq,
        equations: dae
            .equations
            .iter()
            .map(|e| {
                (
                    format!("{} = {}", printer.to_string(&e.lhs), printer.to_string(&e.rhs)),
                    e.span,
                )
            })
            .collect(),
    };
    let mut model = CompiledModel {
        sites: Arc::new(sites),
        name: dae.name.clone(),
        tape,
        main_end,
        roots_end,
        outputs_end,
        events_end,
        rows,
        differential,
        y_names,
        nominal,
        n_dvars,
        n_d,
        relations,
        root_ops,
        hoist: Some(hoist),
        whens,
        output_names,
        output_slots,
        named_slots,
        jac,
        pattern,
        params,
        start,
        time_tables,
        ext_names: dae.externals.clone(),
        ext_ops: Vec::new(),
        jit: Default::default(),
        ext_calls,
        max_args,
        ext: Vec::new(),
        stats,
        d_names,
        fixed,
    };
    model.bind(registry)?;
    let singular = crate::singular::check(&model, dae, cm);
    if !singular.is_empty() {
        return Err(singular);
    }
    Ok(model)
}
