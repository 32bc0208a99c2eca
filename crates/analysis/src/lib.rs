//! Structural analysis: the flat DAE to a causal model.
//!
//! Steps, in order: validation of ids, alias elimination ([`alias`]), state
//! detection, conversion to [`CExpr`] with event extraction, maximum matching
//! of equations to unknowns ([`matching`]) with structural diagnostics, BLT
//! ordering of the matched dependency graph, explicit solving of scalar
//! linear blocks and tearing of the rest. An equation is solved explicitly
//! only for an unknown whose coefficient cannot vanish
//! ([`cexpr::nonvanishing`]); rows whose derivatives cancel with constant
//! coefficients are combined first (`mass`).
//!
//! Diagnostic codes are in [`codes`].
//!
//! Index reduction is the first step of Pantelides' algorithm with dummy
//! derivatives, for the common case of a constraint between states only
//! (for example two heat capacitors connected directly, `a.T = b.T`): the
//! constraint is differentiated once and one of its states becomes a dummy
//! (algebraic) variable. Constraints that read algebraic variables, tables
//! or external functions, or that need a second differentiation, are
//! reported as [`codes::HIGH_INDEX`].

pub mod alias;
pub mod cexpr;
pub mod codes;
mod index;
mod mass;
pub mod matching;
// Test support (a panicking equation parser) only for the tests that enable it.
#[cfg(feature = "testing")]
pub mod testing;
mod text;

pub use alias::{Alias, AliasTarget, VarStart};
pub use cexpr::{CExpr, Printer, Relation, Unknown};
pub use text::{blt_text, dae_text};

use index::CEq;
use kirchhoff_dae::{BinOp, Builtin, Diagnostic, Expr, FlatDae, Span, UnOp, VarId, VarKind, WhenAction};
use matching::{Bipartite, NONE};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// `unknown := value`, solved from `equation`: an index into
/// `FlatDae::equations`, or `FlatDae::equations.len() + k` for the time
/// derivative of equation `CausalModel::differentiated[k]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assign {
    pub unknown: Unknown,
    pub value: CExpr,
    pub equation: usize,
}

/// `0 = expr`, the residual of `equation` (numbered as in [`Assign`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    pub expr: CExpr,
    pub equation: usize,
}

/// One block of the BLT order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Block {
    /// A scalar block solved explicitly.
    Explicit(Assign),
    /// An algebraic loop (or a nonlinear scalar equation): the tear
    /// variables become algebraic unknowns of the DAE, `assigns` are computed
    /// from them in order, and `residuals` (as many as tears) are DAE rows
    /// with mass 0.
    Torn {
        tears: Vec<Unknown>,
        assigns: Vec<Assign>,
        residuals: Vec<Residual>,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CAction {
    Assign { var: VarId, value: CExpr },
    Reinit { var: VarId, value: CExpr },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CWhen {
    pub condition: CExpr,
    pub actions: Vec<CAction>,
    /// The condition mentions `initial()`, so it may fire at the start.
    pub uses_initial: bool,
    pub span: Span,
}

/// The result of structural analysis: plain data. `Default` is the empty
/// model, which a facade model loaded from a saved compiled form reports as
/// its (absent) causal structure.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CausalModel {
    /// States in `FlatDae` order; `y[0..states.len()]`.
    pub states: Vec<VarId>,
    /// Algebraic unknowns of the DAE (tear variables), in block order; they
    /// follow the states in `y`.
    pub algebraics: Vec<Unknown>,
    /// Discrete variables in `FlatDae` order; `d[0..discrete.len()]`.
    pub discrete: Vec<VarId>,
    /// States that index reduction turned into algebraic variables (dummy
    /// states); their derivatives are algebraic unknowns.
    pub dummy_states: Vec<VarId>,
    /// Equations (indices into `FlatDae::equations`) that index reduction
    /// differentiated once; derivative `k` is equation number
    /// `FlatDae::equations.len() + k` in the blocks.
    pub differentiated: Vec<usize>,
    /// How often each equation of `differentiated` was differentiated
    /// (0 for a link `der(x) = x'` between a derivative and the
    /// derivative variable standing for it).
    #[serde(default)]
    pub derivative_orders: Vec<u32>,
    /// Variables created by index reduction, numbered after the flat
    /// DAE's: `x'` standing for `der(x)` where a second derivative of `x`
    /// is needed. The
    /// blocks refer to them by those numbers; [`CausalModel::extended_dae`]
    /// appends them to the flat DAE.
    #[serde(default)]
    pub derivatives: Vec<DerivativeVar>,
    /// Equations replaced by a linear combination that cancels their
    /// derivatives (a singular constant mass matrix): each list holds
    /// indices into `FlatDae::equations`, the replaced equation first, then
    /// the others combined into it.
    #[serde(default)]
    pub combined: Vec<Vec<usize>>,
    /// Eliminated variables and what they equal.
    pub aliases: Vec<Alias>,
    /// Effective start of every variable (indexed by `VarId`).
    pub starts: Vec<VarStart>,
    /// Blocks in evaluation order.
    pub blocks: Vec<Block>,
    /// Event relations; their booleans follow the discrete variables in `d`.
    pub relations: Vec<Relation>,
    pub whens: Vec<CWhen>,
    /// Equations left after alias elimination.
    pub n_equations: usize,
    pub warnings: Vec<Diagnostic>,
}

impl CausalModel {
    pub fn is_state(&self, v: VarId) -> bool {
        self.states.binary_search(&v).is_ok()
    }

    /// The flat DAE with the derivative variables of index reduction
    /// appended (the DAE itself when there are none), so that every
    /// variable the blocks name has a declaration.
    pub fn extended_dae<'a>(&self, dae: &'a FlatDae) -> std::borrow::Cow<'a, FlatDae> {
        // A DAE that already ends with the derivative variables is extended.
        let n = self.derivatives.len();
        let done = dae.variables.len() >= n
            && dae.variables[dae.variables.len() - n..]
                .iter()
                .zip(&self.derivatives)
                .all(|(a, b)| *a == b.var);
        if done {
            return std::borrow::Cow::Borrowed(dae);
        }
        std::borrow::Cow::Owned(extend(dae, self.derivatives.iter().map(|d| d.var.clone())))
    }

    /// The derivative variable standing for `der(v)`, if index reduction made one.
    pub fn derivative_var(&self, v: VarId, n_dae_vars: usize) -> Option<VarId> {
        self.derivatives
            .iter()
            .position(|d| d.of == v)
            .map(|k| VarId((n_dae_vars + k) as u32))
    }
}

/// A variable created by index reduction: `var` stands for `der(of)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DerivativeVar {
    pub of: VarId,
    pub var: kirchhoff_dae::Variable,
}

fn extend(dae: &FlatDae, extra: impl Iterator<Item = kirchhoff_dae::Variable>) -> FlatDae {
    let mut d = dae.clone();
    d.variables.extend(extra);
    d
}

struct Conv<'a> {
    map: &'a [Option<AliasTarget>],
    discrete: &'a [bool],
    relations: Vec<Relation>,
    keys: HashMap<String, u32>,
}

fn signed(neg: bool, e: CExpr) -> CExpr {
    if neg {
        cexpr::neg(e)
    } else {
        e
    }
}

impl Conv<'_> {
    fn rel(&mut self, op: BinOp, lhs: CExpr, rhs: CExpr) -> CExpr {
        let key = format!("{op:?}|{lhs:?}|{rhs:?}");
        let n = self.relations.len() as u32;
        let k = *self.keys.entry(key).or_insert(n);
        if k == n {
            self.relations.push(Relation { op, lhs, rhs });
        }
        CExpr::Rel(k)
    }

    fn expr(&mut self, e: &Expr, events: bool) -> CExpr {
        match e {
            Expr::Const(c) => CExpr::Const(*c),
            Expr::Param(p) => CExpr::Param(*p),
            Expr::Time => CExpr::Time,
            Expr::Initial => CExpr::Initial,
            Expr::Var(v) => match &self.map[v.index()] {
                None => CExpr::Var(*v),
                Some(AliasTarget::Var { var, negated }) => signed(*negated, CExpr::Var(*var)),
                Some(AliasTarget::Value(x)) => x.clone(),
            },
            Expr::Der(v) => match &self.map[v.index()] {
                None => CExpr::Der(*v),
                Some(AliasTarget::Var { var, negated }) => signed(*negated, CExpr::Der(*var)),
                Some(AliasTarget::Value(_)) => CExpr::Const(0.0),
            },
            // `pre()` of a continuous variable is its value: outside events
            // they agree, and at events the actions read values from before
            // any re-initialisation anyway.
            Expr::Pre(v) if !self.discrete[v.index()] => self.expr(&Expr::Var(*v), events),
            Expr::Pre(v) => CExpr::Pre(*v),
            Expr::Unary(UnOp::Neg, a) => cexpr::neg(self.expr(a, events)),
            Expr::Unary(UnOp::Not, a) => CExpr::Not(Box::new(self.expr(a, events))),
            Expr::Binary(op, a, b) => {
                let (l, r) = (self.expr(a, events), self.expr(b, events));
                if events && matches!(op, BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge) {
                    self.rel(*op, l, r)
                } else {
                    CExpr::Bin(*op, Box::new(l), Box::new(r))
                }
            }
            Expr::If(c, a, b) => CExpr::If(
                Box::new(self.expr(c, events)),
                Box::new(self.expr(a, events)),
                Box::new(self.expr(b, events)),
            ),
            Expr::Call(f, args) => {
                let args: Vec<CExpr> = args.iter().map(|a| self.expr(a, events)).collect();
                if !events {
                    return CExpr::Call(*f, args);
                }
                let b = |e: CExpr| Box::new(e);
                match (f, args.as_slice()) {
                    (Builtin::Abs, [x]) => {
                        let r = self.rel(BinOp::Ge, x.clone(), CExpr::Const(0.0));
                        CExpr::If(b(r), b(x.clone()), b(cexpr::neg(x.clone())))
                    }
                    (Builtin::Sign, [x]) => {
                        let pos = self.rel(BinOp::Gt, x.clone(), CExpr::Const(0.0));
                        let negr = self.rel(BinOp::Lt, x.clone(), CExpr::Const(0.0));
                        let inner = CExpr::If(b(negr), b(CExpr::Const(-1.0)), b(CExpr::Const(0.0)));
                        CExpr::If(b(pos), b(CExpr::Const(1.0)), b(inner))
                    }
                    (Builtin::Min, [x, y]) => {
                        let r = self.rel(BinOp::Le, x.clone(), y.clone());
                        CExpr::If(b(r), b(x.clone()), b(y.clone()))
                    }
                    (Builtin::Max, [x, y]) => {
                        let r = self.rel(BinOp::Ge, x.clone(), y.clone());
                        CExpr::If(b(r), b(x.clone()), b(y.clone()))
                    }
                    _ => CExpr::Call(*f, args),
                }
            }
            Expr::Table(t, args) => CExpr::Table(*t, args.iter().map(|a| self.expr(a, events)).collect()),
            Expr::External(x, args) => CExpr::External(*x, args.iter().map(|a| self.expr(a, events)).collect()),
            Expr::NoEvent(a) => self.expr(a, false),
        }
    }
}

/// Checks ids and arities so later stages can index without panicking.
fn validate(dae: &FlatDae) -> Vec<Diagnostic> {
    let mut diags = Vec::new();
    let mut check = |e: &Expr, span: Span, what: &str| {
        let mut bad: Option<String> = None;
        e.visit(&mut |x| {
            let msg = match x {
                Expr::Var(v) | Expr::Der(v) | Expr::Pre(v) if v.index() >= dae.variables.len() => {
                    Some(format!("variable id {}", v.0))
                }
                Expr::Param(p) if p.index() >= dae.parameters.len() => Some(format!("parameter id {}", p.0)),
                Expr::Table(t, args) => match dae.tables.get(t.index()) {
                    None => Some(format!("table id {}", t.0)),
                    Some(tab) => {
                        let want = match tab.data {
                            kirchhoff_dae::TableData::OneD { .. } => 1,
                            kirchhoff_dae::TableData::TwoD { .. } => 2,
                        };
                        (args.len() != want).then(|| {
                            format!(
                                "table `{}` called with {} arguments, expects {want}",
                                tab.name,
                                args.len()
                            )
                        })
                    }
                },
                Expr::External(x, _) if x.index() >= dae.externals.len() => Some(format!("external id {}", x.0)),
                Expr::Call(f, args) if args.len() != f.arity() => Some(format!(
                    "`{}` called with {} arguments, expects {}",
                    f.name(),
                    args.len(),
                    f.arity()
                )),
                _ => None,
            };
            if bad.is_none() {
                bad = msg;
            }
        });
        if let Some(m) = bad {
            diags.push(Diagnostic::error(
                codes::INVALID_DAE,
                format!("invalid {what}: {m}"),
                span,
            ));
        }
    };
    for eq in &dae.equations {
        check(&eq.lhs, eq.span, "equation");
        check(&eq.rhs, eq.span, "equation");
    }
    for w in &dae.whens {
        check(&w.condition, w.span, "when condition");
        for a in &w.actions {
            match a {
                WhenAction::Assign { var, value, span } | WhenAction::Reinit { var, value, span } => {
                    if var.index() >= dae.variables.len() {
                        check(&Expr::Var(*var), *span, "when action target");
                    }
                    check(value, *span, "when action");
                }
            }
        }
    }
    for p in &dae.parameters {
        check(&p.value, p.span, "parameter value");
    }
    for v in &dae.variables {
        if let Some(s) = &v.start {
            check(s, v.span, "start value");
        }
    }
    diags
}

fn discrete_flags(dae: &FlatDae) -> Vec<bool> {
    dae.variables.iter().map(|v| v.kind == VarKind::Discrete).collect()
}

fn list(names: &[String], max: usize) -> String {
    let mut s: Vec<String> = names.iter().take(max).map(|n| format!("`{n}`")).collect();
    if names.len() > max {
        s.push(format!("and {} more", names.len() - max));
    }
    s.join(", ")
}

/// Runs the structural analysis. Errors are returned all at once; warnings
/// of a successful run are in [`CausalModel::warnings`].
pub fn analyse(dae: &FlatDae) -> Result<CausalModel, Vec<Diagnostic>> {
    let diags = validate(dae);
    if !diags.is_empty() {
        return Err(diags);
    }
    let nv = dae.variables.len();
    let mut errors = Vec::new();
    // States: continuous variables whose derivative appears.
    let mut is_state = vec![false; nv];
    for eq in &dae.equations {
        for side in [&eq.lhs, &eq.rhs] {
            side.visit(&mut |e| {
                if let Expr::Der(v) = e {
                    if dae.var(*v).kind == VarKind::Discrete && !is_state[v.index()] {
                        errors.push(
                            Diagnostic::error(
                                codes::DER_OF_DISCRETE,
                                format!("`der({})` of a discrete variable", dae.var(*v).name),
                                eq.span,
                            )
                            .with_label(dae.var(*v).span, "declared discrete here")
                            .with_help("discrete variables change only at events; their derivative is zero"),
                        );
                    }
                    is_state[v.index()] = true;
                }
            });
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    // Bindings and starts hold no variables: convert them plainly.
    let to_c = |e: &Expr| plain(e);
    let mut ar = alias::eliminate(dae, &is_state, &to_c);
    let disc = discrete_flags(dae);
    let mut conv = Conv {
        map: &ar.map,
        discrete: &disc,
        relations: Vec::new(),
        keys: HashMap::new(),
    };

    let eqs: Vec<CEq> = ar
        .kept
        .iter()
        .map(|&i| {
            let e = &dae.equations[i];
            CEq {
                lhs: conv.expr(&e.lhs, true),
                rhs: conv.expr(&e.rhs, true),
                index: i,
                origin: i,
                derived: false,
                order: 0,
                parent: None,
                diff: None,
                link: false,
            }
        })
        .collect();
    let mut whens = Vec::new();
    for w in &dae.whens {
        let condition = conv.expr(&w.condition, true);
        let mut uses_initial = false;
        w.condition.visit(&mut |e| uses_initial |= matches!(e, Expr::Initial));
        let mut actions = Vec::new();
        for a in &w.actions {
            match a {
                WhenAction::Assign { var, value, span } => {
                    if dae.var(*var).kind != VarKind::Discrete {
                        errors.push(
                            Diagnostic::error(
                                codes::WHEN_ASSIGNS_CONTINUOUS,
                                format!("`when` assigns the continuous variable `{}`", dae.var(*var).name),
                                *span,
                            )
                            .with_help("declare it discrete, or use `reinit` for a state"),
                        );
                        continue;
                    }
                    actions.push(CAction::Assign {
                        var: *var,
                        value: conv.expr(value, false),
                    });
                }
                WhenAction::Reinit { var, value, span } => {
                    // A reinit of an eliminated alias of a state goes to the state.
                    let (target, negated) = match &ar.map[var.index()] {
                        Some(AliasTarget::Var { var: r, negated }) => (*r, *negated),
                        _ => (*var, false),
                    };
                    if !is_state[target.index()] || ar.map[target.index()].is_some() {
                        errors.push(
                            Diagnostic::error(
                                codes::REINIT_NOT_STATE,
                                format!("`reinit` of `{}`, which is not a state", dae.var(*var).name),
                                *span,
                            )
                            .with_help("only variables whose `der()` appears in an equation can be re-initialised"),
                        );
                        continue;
                    }
                    let v = conv.expr(value, false);
                    actions.push(CAction::Reinit {
                        var: target,
                        value: signed(negated, v),
                    });
                }
            }
        }
        whens.push(CWhen {
            condition,
            actions,
            uses_initial,
            span: w.span,
        });
    }
    if !errors.is_empty() {
        return Err(errors);
    }

    // Unknowns: der(x) for states, x for other kept continuous variables;
    // a dummy state (from index reduction) contributes both x and der(x).
    // The loop repeats after each index-reduction step.
    let mut eqs = eqs;
    // A singular constant mass matrix: rows whose derivatives cancel in a
    // linear combination are replaced by that combination (see `mass`).
    let mut combined: Vec<Vec<usize>> = Vec::new();
    let combos = {
        let rows: Vec<(&CExpr, &CExpr)> = eqs.iter().map(|e| (&e.lhs, &e.rhs)).collect();
        mass::combinations(dae, &rows, &is_state)
    };
    let mut combined_rows: Vec<usize> = Vec::new();
    for c in combos {
        combined_rows.push(c.row);
        combined.push(c.rows.iter().map(|&r| eqs[r].origin).collect());
        eqs[c.row].lhs = c.lhs;
        eqs[c.row].rhs = c.rhs;
    }
    let mut discrete = Vec::new();
    for (i, v) in dae.variables.iter().enumerate() {
        if v.kind == VarKind::Discrete {
            discrete.push(VarId(i as u32));
        }
    }
    // Index reduction (see `index`): Pantelides' differentiations, then the
    // choice of dummy derivatives.
    let mut vars = index::Vars {
        active: (0..nv)
            .map(|i| dae.variables[i].kind == VarKind::Continuous && ar.map[i].is_none())
            .collect(),
        discrete: disc.clone(),
        has_der: vec![false; nv],
        der_var: vec![NONE; nv],
        base: vec![NONE; nv],
        extra: Vec::new(),
    };
    for (i, st) in is_state.iter().enumerate() {
        vars.has_der[i] = *st && vars.active[i];
    }
    for e in &eqs {
        for side in [&e.lhs, &e.rhs] {
            side.visit(&mut |x| {
                if let CExpr::Der(v) = x {
                    if vars.active[v.index()] {
                        vars.has_der[v.index()] = true;
                    }
                }
            });
        }
    }
    let mut numbering = index::Numbering {
        n_dae: dae.equations.len(),
        differentiated: Vec::new(),
        orders: Vec::new(),
    };
    let reduced = index::pantelides(dae, &mut eqs, &mut vars, &mut numbering);
    let relations = std::mem::take(&mut conv.relations);
    let nw = vars.len();
    ar.map.resize(nw, None);
    ar.starts.resize(
        nw,
        VarStart {
            value: None,
            fixed: false,
        },
    );
    // The flat DAE with the derivative variables appended, for names.
    let extended;
    let dae: &FlatDae = if vars.extra.is_empty() {
        dae
    } else {
        extended = extend(dae, vars.extra.iter().map(|(_, v)| v.clone()));
        &extended
    };
    let orig_state = is_state.clone();
    let printer = kirchhoff_dae::print::ExprPrinter::new(dae);
    let dae_eq_text = |i: usize| match dae.equations.get(i) {
        Some(e) => format!("{} = {}", printer.to_string(&e.lhs), printer.to_string(&e.rhs)),
        None => String::from("?"),
    };
    let dae_eq_span = |i: usize| dae.equations.get(i).map_or(Span::DUMMY, |e| e.span);
    // The user's states an equation reads, for messages.
    let states_of = |e: &index::CEq| -> Vec<usize> {
        let mut st: Vec<usize> = Vec::new();
        for side in [&e.lhs, &e.rhs] {
            side.visit(&mut |x| {
                if let CExpr::Var(v) | CExpr::Der(v) = x {
                    let r = vars.root(v.index());
                    if r < nv && orig_state[r] {
                        st.push(r);
                    }
                }
            });
        }
        st.sort_unstable();
        st.dedup();
        st
    };
    let selection = match reduced {
        Ok(false) => None,
        Ok(true) => {
            let mut pts = index::points(dae, &ar.starts, nw, &relations);
            match index::select_dummies(dae, &eqs, &vars, &ar.starts, &mut pts) {
                Ok(sel) => Some(sel),
                Err(rows) => {
                    let mut origins: Vec<usize> = rows.iter().map(|&r| eqs[r].origin).collect();
                    origins.dedup();
                    let texts: Vec<String> = origins.iter().map(|&i| dae_eq_text(i)).collect();
                    let mut d = Diagnostic::error(
                        codes::HIGH_INDEX,
                        format!(
                            "index reduction finds no choice of dummy derivatives that makes the \
                             differentiated equations {} solvable",
                            list(&texts, 6)
                        ),
                        dae_eq_span(origins[0]),
                    );
                    for &i in origins.iter().skip(1).take(8) {
                        d = d.with_label(dae_eq_span(i), "differentiated with it");
                    }
                    return Err(vec![d.with_help(
                        "the constraints are dependent where they are differentiated: remove a redundant \
                         constraint, or write it with fewer variables",
                    )]);
                }
            }
        }
        Err(index::Failure::Underivable { row, what, start }) => {
            let pr = Printer {
                dae,
                relations: &relations,
            };
            let why = match &what {
                CExpr::Table(t, _) => format!(
                    "table `{}`, whose derivative is not available",
                    dae.tables[t.index()].name
                ),
                CExpr::External(x, _) => format!(
                    "external function `{}`, whose derivative is not available",
                    dae.externals[x.index()]
                ),
                CExpr::Call(f, _) => format!("`{}`, which has no derivative here", f.name()),
                _ => String::from("a value without a derivative"),
            };
            let origin = eqs[row].origin;
            let input = dae
                .equations
                .get(origin)
                .filter(|e| e.kind == kirchhoff_dae::EquationKind::Binding)
                .and_then(|e| match &e.lhs {
                    Expr::Var(v) if dae.var(*v).input => Some(dae.var(*v).name.clone()),
                    _ => None,
                });
            let what_eq = match &input {
                Some(n) => format!("the input `{n}` (`{}`)", dae_eq_text(origin)),
                None => format!("`{}`", dae_eq_text(origin)),
            };
            let state_ids = states_of(&eqs[start]);
            let states: Vec<String> = state_ids.iter().map(|&v| dae.variables[v].name.clone()).collect();
            let constrains = if states.is_empty() {
                String::new()
            } else {
                format!(", a constraint on the states {}", list(&states, 8))
            };
            let mut d = Diagnostic::error(
                codes::HIGH_INDEX,
                format!(
                    "index reduction must differentiate {what_eq}{constrains}, but `{}` calls {why}",
                    pr.print(&what)
                ),
                dae_eq_span(origin),
            );
            if eqs[start].origin != origin {
                d = d.with_label(
                    dae_eq_span(eqs[start].origin),
                    "the constraint that needs the derivative",
                );
            }
            for &v in state_ids.iter().take(8) {
                d = d.with_label(dae.variables[v].span, format!("state `{}`", dae.variables[v].name));
            }
            return Err(vec![d.with_help(
                "these variables are not independent: write the constraint without the table or function, \
                 merge the coupled states into one, or put a dynamic element (a conductance, a resistance) \
                 between them",
            )]);
        }
        Err(index::Failure::Limit { start }) => {
            let origin = eqs[start].origin;
            return Err(vec![Diagnostic::error(
                codes::HIGH_INDEX,
                format!(
                    "index reduction stopped: `{}` would need more than {} differentiations",
                    dae_eq_text(origin),
                    index::MAX_ORDER
                ),
                dae_eq_span(origin),
            )
            .with_help("check the constraint: a mechanism's index is at most 3")]);
        }
    };
    let is_dummy: Vec<bool> = match &selection {
        Some(sel) => sel.dummy.clone(),
        None => vec![false; nw],
    };
    let is_state: Vec<bool> = (0..nw)
        .map(|v| vars.active[v] && vars.has_der[v] && !is_dummy[v])
        .collect();
    let dummies: Vec<VarId> = (0..nw).filter(|&v| is_dummy[v]).map(|v| VarId(v as u32)).collect();
    let differentiated = numbering.differentiated.clone();

    // Unknowns: der(x) for states, x for other kept continuous variables;
    // a dummy state contributes both x and der(x).
    let (unknowns, states, g, eq_states, mr, mc) = {
        let mut unknowns: Vec<Unknown> = Vec::new();
        let mut unk_var = vec![NONE; nw];
        let mut unk_der = vec![NONE; nw];
        let mut states = Vec::new();
        for i in 0..nw {
            let id = VarId(i as u32);
            if !vars.active[i] {
                continue;
            }
            if is_state[i] {
                states.push(id);
            } else {
                unk_var[i] = unknowns.len() as u32;
                unknowns.push(Unknown::Var(id));
            }
            if is_state[i] || is_dummy[i] {
                unk_der[i] = unknowns.len() as u32;
                unknowns.push(Unknown::Der(id));
            }
        }
        // Incidence; also which states each equation reads.
        let mut row_ptr = vec![0u32];
        let mut cols = Vec::new();
        let mut eq_states: Vec<Vec<VarId>> = Vec::with_capacity(eqs.len());
        let mut row = Vec::new();
        for e in &eqs {
            row.clear();
            let mut st = Vec::new();
            for side in [&e.lhs, &e.rhs] {
                side.visit(&mut |x| match x {
                    CExpr::Var(v) if is_state[v.index()] => st.push(*v),
                    CExpr::Var(v) if unk_var[v.index()] != NONE => row.push(unk_var[v.index()]),
                    CExpr::Der(v) if unk_der[v.index()] != NONE => row.push(unk_der[v.index()]),
                    _ => {}
                });
            }
            row.sort_unstable();
            row.dedup();
            st.sort_unstable();
            st.dedup();
            cols.extend_from_slice(&row);
            row_ptr.push(cols.len() as u32);
            eq_states.push(st);
        }
        let g = Bipartite {
            n_rows: eqs.len(),
            n_cols: unknowns.len(),
            row_ptr,
            cols,
        };
        let (mr, mc) = matching::hopcroft_karp(&g);
        (unknowns, states, g, eq_states, mr, mc)
    };
    // A dummy state is no longer a state: its start value is only a guess
    // and it cannot be re-initialised. Only a fixed start that disagrees
    // with a state it is coupled to is reported.
    if let Some(sel) = &selection {
        for (d, rows) in &sel.groups {
            let d = *d;
            if d >= nv || !orig_state[d] {
                continue;
            }
            let mut peers: Vec<VarId> = Vec::new();
            for &r in rows {
                for side in [&eqs[r].lhs, &eqs[r].rhs] {
                    side.visit(&mut |x| {
                        if let CExpr::Var(v) | CExpr::Der(v) = x {
                            let root = vars.root(v.index());
                            if root != d && root < nv && is_state[root] {
                                peers.push(VarId(root as u32));
                            }
                        }
                    });
                }
            }
            peers.sort_unstable();
            peers.dedup();
            let v = dae.var(VarId(d as u32));
            let st = &ar.starts[d];
            let conflicting = st.fixed
                && match &st.value {
                    Some(CExpr::Const(c)) => peers.iter().any(|p| {
                        let ps = &ar.starts[p.index()];
                        ps.fixed && !matches!(ps.value, Some(CExpr::Const(q)) if q == *c)
                    }),
                    Some(_) => true,
                    None => false,
                };
            if conflicting
                && !ar
                    .warnings
                    .iter()
                    .any(|w| w.code == codes::UNUSED_START && w.span == v.span)
            {
                ar.warnings.push(
                    Diagnostic::warning(
                        codes::UNUSED_START,
                        format!(
                            "the start value of `{}` is not used: index reduction made it an algebraic variable, \
                             determined by the states it is constrained to, whose start differs",
                            v.name
                        ),
                        v.span,
                    )
                    .with_help("give the start value on one state of the rigidly coupled group only"),
                );
            }
        }
        for rows in &sel.singular_at_start {
            let mut origins: Vec<usize> = rows.iter().map(|&r| eqs[r].origin).collect();
            origins.dedup();
            let texts: Vec<String> = origins.iter().map(|&i| dae_eq_text(i)).collect();
            ar.warnings.push(
                Diagnostic::warning(
                    codes::DUMMY_SINGULAR_AT_START,
                    format!(
                        "the dummy derivatives of {} are chosen structurally: every choice is singular at \
                         the start values",
                        list(&texts, 6)
                    ),
                    dae_eq_span(origins[0]),
                )
                .with_help("give start values away from the singular configuration, or set `state_select`"),
            );
        }
    }
    // Read the actions from the DAE (not `whens`) for their spans; the
    // alias resolution repeats the one done when converting them.
    for w in &dae.whens {
        for a in &w.actions {
            if let WhenAction::Reinit { var, span, .. } = a {
                let target = match &ar.map[var.index()] {
                    Some(AliasTarget::Var { var: r, .. }) => *r,
                    _ => *var,
                };
                if is_dummy[target.index()] {
                    let name = if target == *var {
                        format!("`{}`", dae.var(*var).name)
                    } else {
                        format!("`{}` (an alias of `{}`)", dae.var(*var).name, dae.var(target).name)
                    };
                    errors.push(
                        Diagnostic::error(
                            codes::REINIT_NOT_STATE,
                            format!("`reinit` of {name}, which index reduction made an algebraic variable"),
                            *span,
                        )
                        .with_help("re-initialise another state of the rigidly coupled group"),
                    );
                }
            }
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }

    let free_rows: Vec<u32> = (0..g.n_rows as u32).filter(|&r| mr[r as usize] == NONE).collect();
    let free_cols = mc.iter().filter(|&&r| r == NONE).count();
    // Diagnostics name rows by their origin, an index into
    // `dae.equations`; `get` keeps a bad index from panicking regardless.
    let eq_text = |r: usize| match dae.equations.get(eqs[r].origin) {
        Some(e) => format!("{} = {}", printer.to_string(&e.lhs), printer.to_string(&e.rhs)),
        None => String::from("?"),
    };
    let eq_span = |r: usize| dae.equations.get(eqs[r].origin).map_or(Span::DUMMY, |e| e.span);
    let balance_note = format!("after alias elimination: {} equations, {} unknowns", g.n_rows, g.n_cols);
    if !free_rows.is_empty() || free_cols > 0 {
        // A combination whose constraint still leaves the model singular
        // reads algebraic variables, which index reduction cannot
        // differentiate: name the combined equations first.
        let pr = Printer {
            dae,
            relations: &relations,
        };
        for (c, &row) in combined.iter().zip(&combined_rows) {
            let texts: Vec<String> = c
                .iter()
                .filter_map(|&i| dae.equations.get(i))
                .map(|e| format!("{} = {}", printer.to_string(&e.lhs), printer.to_string(&e.rhs)))
                .collect();
            let span = c
                .first()
                .and_then(|&i| dae.equations.get(i))
                .map_or(Span::DUMMY, |e| e.span);
            let mut d = Diagnostic::error(
                codes::HIGH_INDEX,
                format!(
                    "the derivative terms of {} cancel in a linear combination (a singular mass matrix); \
                     the constraint left, `{} = {}`, reads algebraic variables and needs an index \
                     reduction that is not implemented",
                    list(&texts, 6),
                    pr.print(&eqs[row].lhs),
                    pr.print(&eqs[row].rhs)
                ),
                span,
            );
            for e in c.iter().skip(1).filter_map(|&i| dae.equations.get(i)).take(8) {
                d = d.with_label(e.span, "combined with this equation");
            }
            errors.push(d.with_help(
                "write the element between the two nodes as a component with a state of its own \
                 (`C * der(v) = i` with `v = p.v - n.v`), or write the node equations with the \
                 currents as expressions of the states",
            ));
        }
        let mut high_index = false;
        let mut over_rows: Vec<u32> = Vec::new();
        for &r in free_rows.iter() {
            let (rows, _) = matching::over_determined(&g, &mc, &[r]);
            let mut st: Vec<VarId> = eq_states[r as usize].clone();
            if st.is_empty() {
                for &r2 in &rows {
                    st.extend_from_slice(&eq_states[r2 as usize]);
                }
                st.sort_unstable();
                st.dedup();
            }
            // The combination's own diagnostic above already names it.
            let origin = eqs[r as usize].origin;
            if !st.is_empty() && combined.iter().any(|c| c.contains(&origin)) {
                high_index = true;
                continue;
            }
            if !st.is_empty() {
                high_index = true;
                if errors.len() < 20 {
                    let names: Vec<String> = st.iter().map(|v| dae.var(*v).name.clone()).collect();
                    // A differentiated constraint left unmatched needs a
                    // second differentiation, which is not implemented.
                    let message = if eqs[r as usize].derived {
                        format!(
                            "equation `{}` constrains states {} algebraically even after one \
                             differentiation (index > 2)",
                            eq_text(r as usize),
                            list(&names, 8)
                        )
                    } else {
                        format!(
                            "equation `{}` constrains states {} algebraically (index > 1)",
                            eq_text(r as usize),
                            list(&names, 8)
                        )
                    };
                    let mut d = Diagnostic::error(codes::HIGH_INDEX, message, eq_span(r as usize));
                    for v in st.iter().take(8) {
                        d = d.with_label(dae.var(*v).span, format!("state `{}`", dae.var(*v).name));
                    }
                    let origin = eqs[r as usize].origin;
                    for &r2 in rows
                        .iter()
                        .filter(|&&r2| r2 != r && eqs[r2 as usize].origin != origin)
                        .take(8)
                    {
                        d = d.with_label(eq_span(r2 as usize), "coupled through this equation");
                    }
                    errors.push(d.with_note(balance_note.clone()).with_help(
                        "these states are not independent: merge them into one state, or put a dynamic \
                         element (a conductance, a resistance) between them",
                    ));
                }
            } else {
                over_rows.push(r);
            }
        }
        if !over_rows.is_empty() {
            let (rows, _) = matching::over_determined(&g, &mc, &over_rows);
            let first = eqs[over_rows[0] as usize].origin;
            // A constraint and its derivative share one origin: name it once.
            let mut origins: Vec<usize> = Vec::new();
            let mut names: Vec<String> = Vec::new();
            for &r in &rows {
                if !origins.contains(&eqs[r as usize].origin) {
                    origins.push(eqs[r as usize].origin);
                    names.push(eq_text(r as usize));
                }
            }
            let mut d = Diagnostic::error(
                codes::OVER_DETERMINED,
                format!(
                    "the model is over-determined: {} equation(s) too many among {}",
                    over_rows.len(),
                    list(&names, 6)
                ),
                eq_span(over_rows[0] as usize),
            );
            for &r in rows.iter().filter(|&&r| eqs[r as usize].origin != first).take(10) {
                d = d.with_label(eq_span(r as usize), "involved in the over-determined part");
            }
            errors.push(
                d.with_note(balance_note.clone())
                    .with_help("remove the redundant equation, or turn a parameter it fixes into a variable"),
            );
        }
        if free_cols > 0 && !high_index {
            let gt = g.transpose();
            let (rows, ucols) = matching::under_determined(&g, &gt, &mr, &mc);
            let names: Vec<String> = ucols.iter().map(|&c| unknowns[c as usize].name(dae)).collect();
            let var_of = |u: Unknown| match u {
                Unknown::Var(v) | Unknown::Der(v) => v,
            };
            let span = rows
                .first()
                .map(|&r| eq_span(r as usize))
                .unwrap_or_else(|| dae.var(var_of(unknowns[ucols[0] as usize])).span);
            let mut d = Diagnostic::error(
                codes::UNDER_DETERMINED,
                format!(
                    "the model is under-determined: {} equation(s) missing; no equation can determine {}",
                    free_cols,
                    list(&names, 8)
                ),
                span,
            );
            for &c in ucols.iter().take(8) {
                let v = var_of(unknowns[c as usize]);
                d = d.with_label(
                    dae.var(v).span,
                    format!("`{}` is not determined", unknowns[c as usize].name(dae)),
                );
            }
            for &r in rows.iter().take(8) {
                d = d.with_label(eq_span(r as usize), "involves these variables");
            }
            errors.push(d.with_note(balance_note.clone()).with_help(
                "add an equation (a binding, a boundary condition) for one of these variables, \
                 or connect the port they belong to",
            ));
        }
        return Err(errors);
    }

    // BLT: equation e depends on the equation matched to each unknown it reads.
    let mut graph = petgraph::graph::DiGraph::<(), ()>::with_capacity(g.n_rows, g.cols.len());
    for _ in 0..g.n_rows {
        graph.add_node(());
    }
    for r in 0..g.n_rows {
        for &c in g.row(r) {
            let dep = mc[c as usize] as usize;
            if dep != r {
                graph.add_edge(
                    petgraph::graph::NodeIndex::new(r),
                    petgraph::graph::NodeIndex::new(dep),
                    (),
                );
            }
        }
    }
    // `kosaraju_scc` is iterative (petgraph's `tarjan_scc` recurses and
    // overflows the stack on long dependency chains) and, like it, returns
    // the components in reverse topological order: dependencies first.
    let sccs = petgraph::algo::kosaraju_scc(&graph);
    // Irreducible variables are never assigned explicitly, so they end up as
    // tears: DAE unknowns whose error the integrator controls.
    let keep = |u: Unknown| matches!(u, Unknown::Var(v) if dae.var(v).irreducible);
    // Variables declared away from zero may be divided by when solving.
    let bounded = |v: VarId| {
        let var = dae.var(v);
        var.min.is_some_and(|m| m > 0.0) || var.max.is_some_and(|m| m < 0.0)
    };
    let mut blocks = Vec::with_capacity(sccs.len());
    let mut algebraics = Vec::new();
    for scc in sccs {
        let mut rows: Vec<usize> = scc.iter().map(|n| n.index()).collect();
        rows.sort_unstable();
        if rows.len() == 1 {
            let r = rows[0];
            let u = unknowns[mr[r] as usize];
            if let Some(value) = cexpr::solve_for(&eqs[r].lhs, &eqs[r].rhs, u, &bounded).filter(|_| !keep(u)) {
                blocks.push(Block::Explicit(Assign {
                    unknown: u,
                    value,
                    equation: eqs[r].index,
                }));
                continue;
            }
        }
        let block = tear(&rows, &g, &mr, &unknowns, &keep, &bounded, &|r| {
            (&eqs[r].lhs, &eqs[r].rhs, eqs[r].index)
        });
        if let Block::Torn { tears, .. } = &block {
            algebraics.extend_from_slice(tears);
        }
        blocks.push(block);
    }
    let mut warnings = ar.warnings;
    warnings.extend(errors);
    Ok(CausalModel {
        states,
        algebraics,
        discrete,
        dummy_states: dummies,
        differentiated,
        derivative_orders: numbering.orders,
        derivatives: vars
            .extra
            .iter()
            .map(|(of, var)| DerivativeVar {
                of: *of,
                var: var.clone(),
            })
            .collect(),
        combined,
        aliases: ar.aliases,
        starts: ar.starts,
        blocks,
        relations,
        whens,
        n_equations: eqs.len(),
        warnings,
    })
}

/// Converts a flat-DAE expression without alias substitution or events
/// (for parameter values, starts and bindings).
pub fn plain(e: &Expr) -> CExpr {
    let f = |x: &Expr| plain(x);
    match e {
        Expr::Const(c) => CExpr::Const(*c),
        Expr::Param(p) => CExpr::Param(*p),
        Expr::Time => CExpr::Time,
        Expr::Initial => CExpr::Initial,
        Expr::Var(v) => CExpr::Var(*v),
        Expr::Der(v) => CExpr::Der(*v),
        Expr::Pre(v) => CExpr::Pre(*v),
        Expr::Unary(UnOp::Neg, a) => cexpr::neg(f(a)),
        Expr::Unary(UnOp::Not, a) => CExpr::Not(Box::new(f(a))),
        Expr::Binary(op, a, b) => CExpr::Bin(*op, Box::new(f(a)), Box::new(f(b))),
        Expr::If(c, a, b) => CExpr::If(Box::new(f(c)), Box::new(f(a)), Box::new(f(b))),
        Expr::Call(g, args) => CExpr::Call(*g, args.iter().map(f).collect()),
        Expr::Table(t, args) => CExpr::Table(*t, args.iter().map(f).collect()),
        Expr::External(x, args) => CExpr::External(*x, args.iter().map(f).collect()),
        Expr::NoEvent(a) => f(a),
    }
}

/// Greedy tearing of one block: repeatedly assign every equation that has a
/// single unknown left and can be solved for it explicitly; when stuck, tear
/// the unknown whose tearing lets the most equations be assigned (a one-step
/// look-ahead, for blocks up to `LOOKAHEAD_MAX` equations), ties broken by
/// the number of remaining equations it occurs in (Cellier's rule).
fn tear<'a>(
    rows: &[usize],
    g: &Bipartite,
    mr: &[u32],
    unknowns: &[Unknown],
    keep: &dyn Fn(Unknown) -> bool,
    bounded: &dyn Fn(VarId) -> bool,
    eq: &dyn Fn(usize) -> (&'a CExpr, &'a CExpr, usize),
) -> Block {
    const LOOKAHEAD_MAX: usize = 200;
    let mut local: HashMap<u32, usize> = HashMap::new();
    let mut cols: Vec<u32> = Vec::new();
    for &r in rows {
        local.insert(mr[r], cols.len());
        cols.push(mr[r]);
    }
    let ne = rows.len();
    let nu = cols.len();
    let row_vars: Vec<Vec<usize>> = rows
        .iter()
        .map(|&r| g.row(r).iter().filter_map(|c| local.get(c).copied()).collect())
        .collect();
    // Whether equation e can be solved explicitly for its k-th unknown.
    let solvable: Vec<Vec<bool>> = rows
        .iter()
        .enumerate()
        .map(|(e, &r)| {
            let (lhs, rhs, _) = eq(r);
            row_vars[e]
                .iter()
                .map(|&v| {
                    let u = unknowns[cols[v] as usize];
                    !keep(u) && cexpr::solve_for(lhs, rhs, u, bounded).is_some()
                })
                .collect()
        })
        .collect();
    let mut var_rows: Vec<Vec<usize>> = vec![Vec::new(); nu];
    for (i, vs) in row_vars.iter().enumerate() {
        for &v in vs {
            var_rows[v].push(i);
        }
    }
    #[derive(Clone)]
    struct State {
        count: Vec<usize>,
        known: Vec<bool>,
        done: Vec<bool>,
        n_done: usize,
    }
    let mut st = State {
        count: row_vars.iter().map(|v| v.len()).collect(),
        known: vec![false; nu],
        done: vec![false; ne],
        n_done: 0,
    };
    // Marks `v` known, then assigns every equation that becomes explicit;
    // equations left without unknowns become residuals. Records the order
    // in `log` as (equation, Some(var)) for assignments, (equation, None)
    // for residuals.
    let propagate = |st: &mut State, v: usize, log: &mut Vec<(usize, Option<usize>)>| {
        let mut stack = vec![v];
        while let Some(v) = stack.pop() {
            st.known[v] = true;
            for &e in &var_rows[v] {
                if st.done[e] {
                    continue;
                }
                st.count[e] -= 1;
                if st.count[e] == 0 {
                    st.done[e] = true;
                    st.n_done += 1;
                    log.push((e, None));
                } else if st.count[e] == 1 {
                    // The count may be stale while a claimed unknown waits on
                    // the stack; its decrement later turns `e` into a residual.
                    let Some(k) = row_vars[e].iter().position(|&w| !st.known[w]) else {
                        continue;
                    };
                    if solvable[e][k] {
                        let w = row_vars[e][k];
                        st.done[e] = true;
                        st.n_done += 1;
                        log.push((e, Some(w)));
                        // Mark before pushing so other equations do not claim it.
                        st.known[w] = true;
                        stack.push(w);
                    }
                }
            }
        }
    };
    let mut log: Vec<(usize, Option<usize>)> = Vec::new();
    let mut tears = Vec::new();
    // Equations explicit from the start (one unknown, solvable).
    for e in 0..ne {
        if !st.done[e] && st.count[e] == 1 && solvable[e][0] {
            let w = row_vars[e][0];
            if !st.known[w] {
                st.done[e] = true;
                st.n_done += 1;
                log.push((e, Some(w)));
                st.known[w] = true;
                propagate(&mut st, w, &mut log);
            }
        }
    }
    while st.n_done < ne {
        let candidates: Vec<usize> = (0..nu).filter(|&v| !st.known[v]).collect();
        if candidates.is_empty() {
            break;
        }
        let occ = |v: usize, st: &State| var_rows[v].iter().filter(|&&e| !st.done[e]).count();
        let best = if ne <= LOOKAHEAD_MAX {
            let mut best = (0usize, 0usize, usize::MAX);
            for &v in &candidates {
                let mut trial = st.clone();
                let mut tl = Vec::new();
                propagate(&mut trial, v, &mut tl);
                let assigned = tl.iter().filter(|(_, w)| w.is_some()).count();
                let key = (assigned, occ(v, &st));
                if best.2 == usize::MAX || key > (best.0, best.1) {
                    best = (key.0, key.1, v);
                }
            }
            best.2
        } else {
            let mut best = candidates[0];
            for &v in &candidates {
                if occ(v, &st) > occ(best, &st) {
                    best = v;
                }
            }
            best
        };
        tears.push(unknowns[cols[best] as usize]);
        propagate(&mut st, best, &mut log);
    }
    let mut assigns = Vec::new();
    let mut residuals = Vec::new();
    for (e, w) in log {
        let (lhs, rhs, index) = eq(rows[e]);
        match w {
            Some(w) => {
                let u = unknowns[cols[w] as usize];
                let value = cexpr::solve_for(lhs, rhs, u, bounded).expect("checked solvable");
                assigns.push(Assign {
                    unknown: u,
                    value,
                    equation: index,
                });
            }
            None => residuals.push(Residual {
                expr: cexpr::sub(lhs.clone(), rhs.clone()),
                equation: index,
            }),
        }
    }
    if tears.is_empty() && assigns.len() == 1 && residuals.is_empty() {
        return Block::Explicit(assigns.pop().expect("one assignment"));
    }
    Block::Torn {
        tears,
        assigns,
        residuals,
    }
}
