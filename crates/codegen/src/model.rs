//! The compiled model: plain serde data implementing [`System`].

use crate::codes;
use crate::jac::JacProgram;
use crate::system::{CscPattern, DomainWarning, EvalError, EventMode, Origin, OriginKind, System};
use crate::tape::{self, Ctx, Op, TableMeta, Tape};
use kirchhoff_dae::{Builtin, Validity};
use kirchhoff_dae::{Diagnostic, ExternalFunction, FunctionRegistry, Span};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::fmt;
use std::sync::Arc;

/// Relative width of the hysteresis band of event relations.
///
/// A relation `g > 0` (with `g = lhs - rhs`, or `rhs - lhs` for `<`/`<=`)
/// switches to true when `g` crosses 0 and back to false only when `g`
/// falls below `-h`, with `h = HYSTERESIS * (1 + |lhs| + |rhs|)`. Its root
/// function is `g` while false and `g + h` while true, so the solver locates
/// exactly the crossings that switch it, and right after a switch the root
/// function is `h` away from zero (no chattering from round-off). At an
/// event, `update_discrete` uses the threshold `-h/2`, in the middle of the
/// band, so a located root (on either side by round-off) always switches.
pub const HYSTERESIS: f64 = 1e-8;

/// An event relation, compiled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct RelInfo {
    pub lhs: u32,
    pub rhs: u32,
    /// `g = lhs - rhs` (for `>`, `>=`), else `rhs - lhs`.
    pub flip: bool,
    /// `>=`/`<=`: true at `g == 0` during initialisation.
    pub inclusive: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) enum ActionTarget {
    D(u32),
    Y(u32),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct WhenInfo {
    pub cond: u32,
    /// Where the condition value is kept in `d`.
    pub d_index: u32,
    pub uses_initial: bool,
    pub actions: Vec<(ActionTarget, u32)>,
}

/// Parameter expressions compiled to a small tape in dependency order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct ParamProgram {
    pub names: Vec<String>,
    pub tape: Tape,
    /// `(parameter, from, to, slot)`: run ops `from..to`, then `p[parameter] = v[slot]`.
    pub segments: Vec<(u32, u32, u32, u32)>,
    /// Values of the constant parameters; the rest are computed.
    pub defaults: Vec<f64>,
    pub tables: Vec<TableMeta>,
    pub n_slots: usize,
}

/// The start-value program: a tape over `p`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct StartProgram {
    pub tape: Tape,
    pub y: Vec<u32>,
    pub d: Vec<u32>,
}

/// Parameter-only part of the main segment, evaluated once per parameter
/// vector instead of on every `rhs`/`jacobian` call (about a third of the
/// main tape of the EV model: parameter loads and the arithmetic and
/// external calls on them).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct Hoist {
    /// Main-segment ops that read only constants and parameters (directly or
    /// through other such ops), ascending. Tables (whose data would widen the
    /// key) and `time`/`initial()` are never among them.
    pub ops: Vec<u32>,
    /// The parameter slots those ops read: their values are the cache key.
    pub keys: Vec<u32>,
    /// The other main-segment ops, ascending.
    pub rest: Vec<u32>,
    /// `root_ops` without `ops`.
    pub root_rest: Vec<u32>,
}

/// Figures for `kirchhoff check`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stats {
    pub n_states: usize,
    pub n_algebraic: usize,
    pub n_discrete: usize,
    pub n_roots: usize,
    pub n_eliminated: usize,
    pub tape_len: usize,
    pub jac_nnz: usize,
}

static DOMAIN_CHECKS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns [`System::check_domains`] of compiled models off or on,
/// process-wide. Only for measuring the checks' cost
/// (`examples/stage_profile.rs --compare-checks`).
#[doc(hidden)]
pub fn set_domain_checks(on: bool) {
    DOMAIN_CHECKS.store(on, std::sync::atomic::Ordering::Relaxed);
}

static TABLE_HINTS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the remembered table intervals off or on, process-wide. They never
/// change a result; this is only for measuring what they save
/// (`examples/stage_profile.rs --compare-hints`).
#[doc(hidden)]
pub fn set_table_hints(on: bool) {
    TABLE_HINTS.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// No equation: the op belongs to a relation, a `when` clause or an output.
pub(crate) const NO_EQUATION: u32 = u32::MAX;

/// Where each op of the main and output tape comes from, to name the
/// equation that produced a non-finite value. Not saved: a loaded model
/// names the variable and the cause but no equation.
#[derive(Clone, Debug, Default)]
pub(crate) struct Sites {
    /// Per op, its index into `equations` (or [`NO_EQUATION`]).
    pub op_eq: Vec<u32>,
    /// Text and span of every equation of the flat DAE.
    pub equations: Vec<(String, Span)>,
}

/// A compiled model. Plain data: serialise it with serde, load it back and
/// re-bind the external functions by name with [`CompiledModel::bind`].
#[derive(Clone, Serialize, Deserialize)]
pub struct CompiledModel {
    #[serde(skip)]
    pub(crate) sites: Arc<Sites>,
    /// Slots of the external calls up to `outputs_end`, ascending; set by
    /// [`CompiledModel::bind`].
    #[serde(skip)]
    pub(crate) ext_ops: Vec<u32>,
    /// Native code of the hot op lists, compiled on first use.
    #[serde(skip)]
    pub(crate) jit: crate::jit::Cache,
    pub name: String,
    pub(crate) tape: Tape,
    /// Ends of the tape segments: main (`f`), roots, outputs, events.
    pub(crate) main_end: u32,
    pub(crate) roots_end: u32,
    pub(crate) outputs_end: u32,
    pub(crate) events_end: u32,
    /// Slot of each `f` row.
    pub(crate) rows: Vec<u32>,
    pub(crate) differential: Vec<bool>,
    pub(crate) y_names: Vec<String>,
    pub(crate) nominal: Vec<f64>,
    pub(crate) n_dvars: u32,
    pub(crate) n_d: u32,
    pub(crate) relations: Vec<RelInfo>,
    /// The ops the root functions read (the relations' operands and what
    /// they depend on), ascending; a small part of the tape up to
    /// `roots_end`, which `roots` would otherwise run whole after every
    /// step. Empty in models saved before this existed: `roots` then runs
    /// the whole prefix.
    #[serde(default)]
    pub(crate) root_ops: Vec<u32>,
    /// `None` in models saved before it existed: every call then runs the
    /// whole main segment.
    #[serde(default)]
    pub(crate) hoist: Option<Hoist>,
    pub(crate) whens: Vec<WhenInfo>,
    pub(crate) output_names: Vec<String>,
    pub(crate) output_slots: Vec<u32>,
    /// `(slot, index into output_names)` of computed values in evaluation
    /// order, to name the first non-finite value.
    pub(crate) named_slots: Vec<(u32, u32)>,
    pub(crate) jac: JacProgram,
    pub(crate) pattern: CscPattern,
    pub(crate) params: Arc<ParamProgram>,
    pub(crate) start: StartProgram,
    /// Constant-interpolation tables whose argument is `time`.
    pub(crate) time_tables: Vec<u32>,
    pub(crate) ext_names: Vec<String>,
    /// `(external, number of arguments)` of every call, for binding checks.
    pub(crate) ext_calls: Vec<(u32, u32)>,
    pub(crate) max_args: usize,
    #[serde(skip)]
    pub(crate) ext: Vec<Option<Arc<dyn ExternalFunction>>>,
    pub(crate) stats: Stats,
    /// Names of the `d` entries: discrete variables, then the event
    /// relations as text, then `when <condition>`.
    pub(crate) d_names: Vec<String>,
    /// Per `y` entry: the start value is a fixed initial condition.
    pub(crate) fixed: Vec<bool>,
}

impl fmt::Debug for CompiledModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CompiledModel")
            .field("name", &self.name)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Scratch memory for one evaluating thread.
pub struct Workspace {
    v: Vec<f64>,
    dv: Vec<f64>,
    args: Vec<f64>,
    grad: Vec<f64>,
    pending: Vec<(bool, u32, f64)>,
    /// Values of the `Hoist::keys` parameters when the hoisted slots of `v`
    /// were last computed, and whether they still hold (a full run of the
    /// tape may have overwritten them from another parameter vector).
    hoist_key: Vec<f64>,
    hoist_valid: bool,
    /// Set by [`System::pin_params`]: the caller promises the same
    /// parameters on every call, so a valid hoist needs no key check.
    pinned: bool,
    /// `Hoist::keys` as runs of consecutive parameters `(first, count)`, so
    /// that the check compares slices (the EV model's 121 keys are 14 runs).
    hoist_runs: Vec<(u32, u32)>,
    /// The last interval of each table coordinate, two per table, for the
    /// lookups of [`crate::tables::eval`].
    hints: Vec<Cell<u32>>,
}

/// Whether the hoisted slots of `ws.v` hold the values for `p`: computed and
/// not overwritten since, for the same key parameters (taken on trust for a
/// pinned workspace).
#[inline]
fn hoist_current(ws: &Workspace, p: &[f64]) -> bool {
    let current = ws.hoist_valid && (ws.pinned || keys_unchanged(&ws.hoist_runs, p, &ws.hoist_key));
    // A broken promise would silently reuse stale values: tests and debug
    // builds check it.
    debug_assert!(
        !current || keys_unchanged(&ws.hoist_runs, p, &ws.hoist_key),
        "parameters changed while pinned"
    );
    current
}

/// Sorted parameter indices as runs `(first, count)` of consecutive ones.
fn key_runs(keys: &[u32]) -> Vec<(u32, u32)> {
    let mut runs: Vec<(u32, u32)> = Vec::new();
    for &k in keys {
        match runs.last_mut() {
            Some((first, count)) if *first + *count == k => *count += 1,
            _ => runs.push((k, 1)),
        }
    }
    runs
}

/// Whether the parameters of `runs` in `p` equal `old` (their values in run
/// order) bit for bit. Each run is compared without an early exit, which
/// the compiler vectorises.
fn keys_unchanged(runs: &[(u32, u32)], p: &[f64], old: &[f64]) -> bool {
    let mut at = 0;
    runs.iter().all(|&(first, count)| {
        let (first, count) = (first as usize, count as usize);
        let diff = p[first..first + count]
            .iter()
            .zip(&old[at..at + count])
            .fold(0u64, |acc, (a, b)| acc | (a.to_bits() ^ b.to_bits()));
        at += count;
        diff == 0
    })
}

/// Calls `f` with the workspace's table hints lent out, so that `f` can
/// build a [`Ctx`] from them while it borrows the rest of the workspace
/// mutably. (A panic inside `f` loses only the hints, which then start
/// afresh.)
#[inline]
fn lend_hints<R>(ws: &mut Workspace, f: impl FnOnce(&[Cell<u32>], &mut Workspace) -> R) -> R {
    // A model without tables has nothing to lend.
    if ws.hints.is_empty() {
        return f(&[], ws);
    }
    let hints = std::mem::take(&mut ws.hints);
    let lent = if TABLE_HINTS.load(std::sync::atomic::Ordering::Relaxed) {
        &hints[..]
    } else {
        &[]
    };
    let r = f(lent, ws);
    ws.hints = hints;
    r
}

/// Why a parameter or table could not be changed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("no parameter named `{0}`")]
    UnknownParameter(String),
    #[error("no table named `{0}`")]
    UnknownTable(String),
    #[error("table `{name}` has {expected} points; got {got} (changing the size needs recompiling)")]
    TableShape { name: String, expected: usize, got: usize },
    #[error("table `{0}`: breakpoints must be strictly increasing and finite")]
    TableBreakpoints(String),
}

impl ParamError {
    /// A stable code, for tools that bind Kirchhoff (the Python package).
    pub fn code(&self) -> &'static str {
        match self {
            ParamError::UnknownParameter(_) => codes::UNKNOWN_PARAMETER,
            ParamError::UnknownTable(_) => codes::UNKNOWN_TABLE,
            ParamError::TableShape { .. } => codes::TABLE_SHAPE,
            ParamError::TableBreakpoints(_) => codes::TABLE_BREAKPOINTS,
        }
    }
}

/// A full parameter vector with its names, able to re-evaluate dependent
/// parameters. Setting a parameter that has an expression overrides the
/// expression (it no longer follows its inputs).
#[derive(Clone, Debug)]
pub struct ParamSet {
    program: Arc<ParamProgram>,
    values: Vec<f64>,
    overridden: Vec<bool>,
}

impl ParamSet {
    pub(crate) fn new(program: Arc<ParamProgram>) -> Self {
        let mut values = program.defaults.clone();
        let n = program.names.len();
        let mut s = ParamSet {
            program,
            values: Vec::new(),
            overridden: vec![false; n],
        };
        s.recompute(&mut values);
        s.values = values;
        s
    }

    fn recompute(&self, p: &mut [f64]) {
        let pr = &self.program;
        let mut v = vec![0.0; pr.n_slots];
        let cx_tables = &pr.tables;
        for &(param, from, to, slot) in &pr.segments {
            let cx = Ctx {
                t: 0.0,
                y: &[],
                d: &[],
                pre: &[],
                p,
                initial: false,
                tables: cx_tables,
                hints: &[],
                ext: &[],
                ext_names: &[],
            };
            // Parameter tapes hold no externals, so evaluation cannot fail.
            let _ = tape::eval(&pr.tape, from as usize, to as usize, &cx, &mut v, &mut []);
            if !self.overridden[param as usize] {
                p[param as usize] = v[slot as usize];
            }
        }
    }

    /// The parameter vector `p` for the solver.
    pub fn as_slice(&self) -> &[f64] {
        &self.values
    }

    pub fn names(&self) -> &[String] {
        &self.program.names
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.program
            .names
            .iter()
            .position(|n| n == name)
            .map(|i| self.values[i])
    }

    /// Sets a parameter and re-evaluates every parameter that depends on it.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        let i = self
            .program
            .names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| ParamError::UnknownParameter(name.to_string()))?;
        self.values[i] = value;
        self.overridden[i] = true;
        let mut values = std::mem::take(&mut self.values);
        self.recompute(&mut values);
        self.values = values;
        Ok(())
    }

    /// The names of the tables, in declaration order.
    pub fn table_names(&self) -> impl Iterator<Item = &str> + '_ {
        self.program.tables.iter().map(|t| t.name.as_str())
    }

    /// The first breakpoint vector of a table (its `x`), if the table exists.
    pub fn table_x(&self, name: &str) -> Option<&[f64]> {
        let m = self.program.tables.iter().find(|t| t.name == name)?;
        Some(&self.values[m.x_off as usize..(m.x_off + m.nx) as usize])
    }

    /// Replaces a table's data (breakpoints and values, same sizes). For a
    /// 2-D table `x` is the concatenation of both breakpoint vectors.
    pub fn set_table(&mut self, name: &str, x: &[f64], values: &[f64]) -> Result<(), ParamError> {
        let m = self
            .program
            .tables
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| ParamError::UnknownTable(name.to_string()))?
            .clone();
        let nbp = (m.nx + if m.two_d { m.ny } else { 0 }) as usize;
        let nv = if m.two_d { (m.nx * m.ny) as usize } else { m.nx as usize };
        if x.len() != nbp {
            return Err(ParamError::TableShape {
                name: name.to_string(),
                expected: nbp,
                got: x.len(),
            });
        }
        if values.len() != nv {
            return Err(ParamError::TableShape {
                name: name.to_string(),
                expected: nv,
                got: values.len(),
            });
        }
        let (xs, ys) = x.split_at(m.nx as usize);
        let increasing = |s: &[f64]| s.iter().all(|v| v.is_finite()) && s.windows(2).all(|w| w[0] < w[1]);
        if !increasing(xs) || !increasing(ys) {
            return Err(ParamError::TableBreakpoints(name.to_string()));
        }
        self.values[m.x_off as usize..(m.x_off + m.nx) as usize].copy_from_slice(xs);
        if m.two_d {
            self.values[m.y_off as usize..(m.y_off + m.ny) as usize].copy_from_slice(ys);
        }
        self.values[m.v_off as usize..m.v_off as usize + nv].copy_from_slice(values);
        Ok(())
    }
}

/// Structural dependencies of a compiled model's `f` rows and outputs on the
/// unknowns `y` and on chosen parameter slots, read off the tape (what an
/// expression reads, not whether its derivative happens to vanish).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dependencies {
    /// Per `f` row: the `y` entries it reads, ascending.
    pub rows_y: Vec<Vec<usize>>,
    /// Per `f` row: positions in the requested parameter list it reads.
    pub rows_p: Vec<Vec<usize>>,
    /// Per output: the `y` entries it reads, ascending.
    pub outputs_y: Vec<Vec<usize>>,
    /// Per output: positions in the requested parameter list it reads.
    pub outputs_p: Vec<Vec<usize>>,
}

impl ParamSet {
    /// Per parameter: whether its value is computed from other parameters
    /// (an expression default) rather than a constant.
    pub fn computed(&self) -> Vec<bool> {
        let mut c = vec![false; self.program.names.len()];
        for &(param, ..) in &self.program.segments {
            c[param as usize] = true;
        }
        c
    }

    /// Whether the parameter at `index` was set explicitly, so it no longer
    /// follows its expression.
    pub fn is_overridden(&self, index: usize) -> bool {
        self.overridden.get(index).copied().unwrap_or(false)
    }

    /// Sets the parameter at `index` (see [`ParamSet::set`]).
    pub fn set_index(&mut self, index: usize, value: f64) -> Result<(), ParamError> {
        let name = self
            .program
            .names
            .get(index)
            .ok_or_else(|| ParamError::UnknownParameter(format!("#{index}")))?
            .clone();
        self.set(&name, value)
    }
}

impl CompiledModel {
    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// Names of the `d` entries (for chattering and event reports).
    pub fn d_names(&self) -> &[String] {
        &self.d_names
    }

    /// Indices in `d` of the stored `when` conditions (the value each
    /// condition had at the last event; a `when` fires on a false → true edge).
    pub fn when_slots(&self) -> impl Iterator<Item = usize> + '_ {
        self.whens.iter().map(|w| w.d_index as usize)
    }

    /// Per `y` entry: whether the start value must hold at initialisation
    /// (fixed state starts); algebraic entries are always guesses.
    pub fn fixed(&self) -> &[bool] {
        &self.fixed
    }

    /// Which `y` entries and which of `p_slots` each `f` row and each output
    /// reads, directly or through intermediate values (tables read their
    /// data from `p`, which is not reported). Used for FMI's
    /// `ModelStructure`.
    pub fn dependencies(&self, p_slots: &[usize]) -> Dependencies {
        let n = self.rows.len();
        let width = n + p_slots.len();
        let words = width.div_ceil(64).max(1);
        let mut p_pos = std::collections::HashMap::new();
        for (k, &s) in p_slots.iter().enumerate() {
            p_pos.insert(s as u32, k);
        }
        let ops = &self.tape.ops;
        let end = (self.outputs_end as usize).min(ops.len());
        let mut bits = vec![0u64; end * words];
        for i in 0..end {
            let mut set = vec![0u64; words];
            let mut mark = |b: usize| set[b / 64] |= 1u64 << (b % 64);
            let mut operands: Vec<u32> = Vec::new();
            match ops[i] {
                Op::Y(k) => mark(k as usize),
                Op::P(k) => {
                    if let Some(&pos) = p_pos.get(&k) {
                        mark(n + pos);
                    }
                }
                Op::Table(_, x, y) => {
                    operands.push(x);
                    if y != u32::MAX {
                        operands.push(y);
                    }
                }
                Op::Ext(_, start, len) => {
                    operands.extend_from_slice(&self.tape.ext_args[start as usize..(start + len) as usize])
                }
                // Leaves read nothing; the arithmetic ops read their operands.
                op => {
                    let (args, k) = tape::pure_operands(op);
                    operands.extend_from_slice(&args[..k]);
                }
            }
            for a in operands {
                let a = a as usize;
                if a < i {
                    for w in 0..words {
                        set[w] |= bits[a * words + w];
                    }
                }
            }
            bits[i * words..(i + 1) * words].copy_from_slice(&set);
        }
        let read = |slot: u32| -> (Vec<usize>, Vec<usize>) {
            let s = slot as usize;
            let (mut ys, mut ps) = (Vec::new(), Vec::new());
            if s < end {
                for b in 0..width {
                    if bits[s * words + b / 64] >> (b % 64) & 1 == 1 {
                        if b < n {
                            ys.push(b);
                        } else {
                            ps.push(b - n);
                        }
                    }
                }
            }
            (ys, ps)
        };
        let (rows_y, rows_p) = self.rows.iter().map(|&s| read(s)).unzip();
        let (outputs_y, outputs_p) = self.output_slots.iter().map(|&s| read(s)).unzip();
        Dependencies {
            rows_y,
            rows_p,
            outputs_y,
            outputs_p,
        }
    }

    /// Default parameters with names, for changing values at runtime.
    pub fn params(&self) -> ParamSet {
        ParamSet::new(self.params.clone())
    }

    /// Binds the external functions by name (after loading a saved model,
    /// or to swap implementations).
    pub fn bind(&mut self, registry: &FunctionRegistry) -> Result<(), Vec<Diagnostic>> {
        let mut errs = Vec::new();
        let mut ext = Vec::with_capacity(self.ext_names.len());
        for name in &self.ext_names {
            match registry.get(name) {
                Some(f) => ext.push(Some(f.clone())),
                None => {
                    let known: Vec<&str> = registry.names().collect();
                    errs.push(
                        Diagnostic::error(
                            codes::UNREGISTERED_FUNCTION,
                            format!("external function `{name}` is not registered"),
                            Span::DUMMY,
                        )
                        .with_help(format!("registered functions: {}", known.join(", "))),
                    );
                    ext.push(None);
                }
            }
        }
        for &(e, n) in &self.ext_calls {
            if let Some(Some(f)) = ext.get(e as usize) {
                if f.arg_dims().len() != n as usize {
                    errs.push(Diagnostic::error(
                        codes::EXTERNAL_ARITY,
                        format!(
                            "external function `{}` takes {} arguments, called with {n}",
                            self.ext_names[e as usize],
                            f.arg_dims().len()
                        ),
                        Span::DUMMY,
                    ));
                }
            }
        }
        errs.dedup();
        self.ext = ext;
        let end = (self.outputs_end as usize).min(self.tape.ops.len());
        self.ext_ops = (0..end as u32)
            .filter(|&i| matches!(self.tape.ops[i as usize], Op::Ext(..)))
            .collect();
        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs)
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn ctx<'a>(
        &'a self,
        t: f64,
        y: &'a [f64],
        d: &'a [f64],
        pre: &'a [f64],
        p: &'a [f64],
        initial: bool,
        hints: &'a [Cell<u32>],
    ) -> Ctx<'a> {
        Ctx {
            t,
            y,
            d,
            pre,
            p,
            initial,
            tables: &self.params.tables,
            hints,
            ext: &self.ext,
            ext_names: &self.ext_names,
        }
    }

    /// [`System::rhs`] through the evaluation context: kept out of line, so
    /// that the direct path of `rhs` stays a short function.
    #[inline(never)]
    fn rhs_general(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError> {
        self.after_main(t, y, d, p, ws, |_, ws| self.rhs_rows(t, ws, out))
    }

    /// Runs the main segment at `(t, y, d, p)` through the evaluation context
    /// (the right-hand side's, whose `pre` is `d`), then `then` with that
    /// context and the evaluated workspace.
    #[inline]
    fn after_main<R>(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Workspace,
        then: impl FnOnce(&Ctx, &mut Workspace) -> Result<R, EvalError>,
    ) -> Result<R, EvalError> {
        lend_hints(ws, |hints, ws| {
            let cx = self.ctx(t, y, d, d, p, false, hints);
            self.run_main(&cx, ws)?;
            then(&cx, ws)
        })
    }

    /// The right-hand side's rows from an evaluated `ws.v`, and the error for
    /// the first one that is not finite.
    #[inline]
    fn rhs_rows(&self, t: f64, ws: &Workspace, out: &mut [f64]) -> Result<(), EvalError> {
        // The finiteness test rides along the copy, without a branch; the
        // first bad row is searched for only when there is one.
        let mut finite = true;
        for (o, &s) in out.iter_mut().zip(&self.rows) {
            let x = ws.v[s as usize];
            *o = x;
            finite &= x.is_finite();
        }
        if finite {
            return Ok(());
        }
        let i = out.iter().position(|x| !x.is_finite()).unwrap_or(0);
        Err(self.non_finite(t, ws, i))
    }

    /// Runs the tape prefix `0..to` (all ops, hoisted ones included).
    fn run(&self, to: u32, cx: &Ctx, ws: &mut Workspace) -> Result<(), EvalError> {
        // The hoisted slots get this call's parameters, which need not be
        // the ones in `hoist_key`.
        ws.hoist_valid = false;
        tape::eval(&self.tape, 0, to as usize, cx, &mut ws.v, &mut ws.args)
    }

    /// Makes the hoisted slots of `ws.v` hold their values for `cx.p`,
    /// evaluating them only if a parameter they read changed (compared
    /// bitwise, so NaN parameters are handled like any other value).
    #[inline]
    fn ensure_hoisted(&self, h: &Hoist, cx: &Ctx, ws: &mut Workspace) -> Result<(), EvalError> {
        if hoist_current(ws, cx.p) {
            return Ok(());
        }
        self.compute_hoisted(h, cx, ws)
    }

    /// The hoisted ops for `cx.p`, and their keys: once per parameter set,
    /// so kept out of line from the per-evaluation path.
    #[cold]
    #[inline(never)]
    fn compute_hoisted(&self, h: &Hoist, cx: &Ctx, ws: &mut Workspace) -> Result<(), EvalError> {
        ws.hoist_valid = false;
        tape::eval_list(&self.tape, &h.ops, cx, &mut ws.v, &mut ws.args)?;
        for (old, &k) in ws.hoist_key.iter_mut().zip(&h.keys) {
            *old = cx.p[k as usize];
        }
        ws.hoist_valid = true;
        Ok(())
    }

    /// Runs the main segment (`f`), skipping the hoisted ops when their
    /// values are current.
    #[inline]
    fn run_main(&self, cx: &Ctx, ws: &mut Workspace) -> Result<(), EvalError> {
        match &self.hoist {
            None => self.run(self.main_end, cx, ws),
            Some(h) => {
                self.ensure_hoisted(h, cx, ws)?;
                let hot = crate::jit::Hot::Rest;
                crate::jit::eval_list(&self.jit, hot, &self.tape, &h.rest, cx, &mut ws.v, &mut ws.args)
            }
        }
    }

    /// [`System::check_domains`] for a model with external calls.
    #[inline(never)]
    fn check_external_domains(
        &self,
        t: f64,
        ws: &Workspace,
        outputs: bool,
        warnings: &mut Vec<DomainWarning>,
    ) -> Result<(), EvalError> {
        let end = if outputs { self.outputs_end } else { self.main_end };
        let mut args = [0.0; 16];
        for &op in &self.ext_ops {
            if op >= end {
                break;
            }
            let Op::Ext(e, start, n) = self.tape.ops[op as usize] else {
                continue;
            };
            let Some(Some(f)) = self.ext.get(e as usize) else {
                continue;
            };
            let n = n as usize;
            // A call with more arguments than the buffer holds is left
            // unchecked rather than truncated into a false verdict.
            if n > args.len() {
                continue;
            }
            for (a, &k) in args[..n].iter_mut().zip(&self.tape.ext_args[start as usize..]) {
                *a = ws.v[k as usize];
            }
            if f.in_range(&args[..n]) {
                continue;
            }
            match f.validity(&args[..n]) {
                Validity::Inside => {}
                Validity::Extrapolated { code, reason } => {
                    if let Some(w) = warnings.iter_mut().find(|w| w.op == op) {
                        w.count += 1;
                        continue;
                    }
                    let (equation, span) = self.site(op);
                    warnings.push(DomainWarning {
                        code,
                        cause: format!("{}: {reason}", self.call_text(op, &ws.v)),
                        time: t,
                        count: 1,
                        equation,
                        span,
                        location: None,
                        op,
                    });
                }
                Validity::Outside { code, reason } => {
                    let (equation, span) = self.site(op);
                    return Err(EvalError::OutOfDomain {
                        time: t,
                        origin: Box::new(Origin {
                            kind: OriginKind::External {
                                function: f.name().to_string(),
                                code: Some(code),
                            },
                            cause: format!("{}: {reason}", self.call_text(op, &ws.v)),
                            equation,
                            span,
                            location: None,
                        }),
                    });
                }
            }
        }
        Ok(())
    }

    fn rel_g(&self, k: usize, v: &[f64]) -> (f64, f64) {
        let r = &self.relations[k];
        let (l, rh) = (v[r.lhs as usize], v[r.rhs as usize]);
        let g = if r.flip { rh - l } else { l - rh };
        (g, HYSTERESIS * (1.0 + l.abs() + rh.abs()))
    }

    #[cold]
    #[inline(never)]
    fn non_finite(&self, t: f64, ws: &Workspace, row: usize) -> EvalError {
        let named = self.named_slots.iter().find(|(s, _)| !ws.v[*s as usize].is_finite());
        let (variable, slot) = match named {
            Some(&(s, n)) => (self.output_names[n as usize].clone(), s),
            None if self.differential[row] => (format!("der({})", self.y_names[row]), self.rows[row]),
            None => (format!("residual for {}", self.y_names[row]), self.rows[row]),
        };
        EvalError::NonFinite {
            variable,
            time: t,
            origin: self.origin(&ws.v, slot).map(Box::new),
        }
    }

    /// Traces a non-finite slot back through the operands that carry the
    /// non-finite value (the taken branch of a select) to the op whose
    /// operands were all finite, and says why that op failed. Only called
    /// once a run has failed, so it may take its time.
    pub(crate) fn origin(&self, v: &[f64], slot: u32) -> Option<Origin> {
        let bad = |k: u32| v.get(k as usize).is_some_and(|x| !x.is_finite());
        let mut s = slot;
        if !bad(s) {
            return None;
        }
        loop {
            let op = *self.tape.ops.get(s as usize)?;
            let next = match op {
                Op::Select(c, a, b) => {
                    let taken = if v[c as usize] != 0.0 { a } else { b };
                    [taken, c].into_iter().find(|&k| bad(k))
                }
                Op::Ext(_, start, n) => self
                    .tape
                    .ext_args
                    .get(start as usize..(start + n) as usize)?
                    .iter()
                    .copied()
                    .find(|&k| bad(k)),
                Op::Table(_, x, y) => [x, y].into_iter().find(|&k| k != u32::MAX && bad(k)),
                op => {
                    let (ops, n) = tape::pure_operands(op);
                    ops[..n].iter().copied().find(|&k| bad(k))
                }
            };
            match next {
                Some(k) if k < s => s = k,
                _ => break,
            }
        }
        let op = self.tape.ops[s as usize];
        let x = |k: u32| kirchhoff_dae::print::fmt_f64(v[k as usize]);
        let (kind, cause) = match op {
            Op::F1(f @ (Builtin::Log | Builtin::Log10), a) if v[a as usize] <= 0.0 => (
                OriginKind::Domain,
                format!("{} of a non-positive argument ({})", f.name(), x(a)),
            ),
            Op::F1(Builtin::Sqrt, a) if v[a as usize] < 0.0 => {
                (OriginKind::Domain, format!("sqrt of a negative argument ({})", x(a)))
            }
            Op::F1(f @ (Builtin::Asin | Builtin::Acos), a) if v[a as usize].abs() > 1.0 => (
                OriginKind::Domain,
                format!("{} of an argument outside -1..1 ({})", f.name(), x(a)),
            ),
            Op::Div(a, b) if v[b as usize] == 0.0 => (OriginKind::Domain, format!("division by zero ({} / 0)", x(a))),
            Op::Pow(a, b) | Op::F2(Builtin::Pow, a, b) if v[a as usize] < 0.0 && v[b as usize].fract() != 0.0 => (
                OriginKind::Domain,
                format!("a negative base to a fractional power ({} ^ {})", x(a), x(b)),
            ),
            Op::Pow(a, b) | Op::F2(Builtin::Pow, a, b) if v[a as usize] == 0.0 && v[b as usize] < 0.0 => {
                (OriginKind::Domain, format!("zero to a negative power (0 ^ {})", x(b)))
            }
            Op::Ext(e, start, n) => {
                let function = self.ext_names.get(e as usize).cloned().unwrap_or_default();
                let args: Vec<f64> = self.tape.ext_args[start as usize..(start + n) as usize]
                    .iter()
                    .map(|&k| v[k as usize])
                    .collect();
                let f = self.ext.get(e as usize).and_then(|f| f.as_ref());
                let call = self.call_text(s, v);
                let (code, why) = match f.map(|f| f.validity(&args)) {
                    Some(Validity::Outside { code, reason }) => (Some(code), reason),
                    _ => (None, "the function returned a non-finite value".to_string()),
                };
                (OriginKind::External { function, code }, format!("{call}: {why}"))
            }
            Op::Y(k) => (
                OriginKind::Input,
                format!(
                    "the solver's value of `{}` is not finite",
                    self.y_names.get(k as usize).map_or("?", |s| s.as_str())
                ),
            ),
            Op::D(_) | Op::Pre(_) | Op::P(_) | Op::Time | Op::Const(_) => {
                (OriginKind::Input, "an input value is not finite".to_string())
            }
            _ => (OriginKind::Overflow, "the result overflowed".to_string()),
        };
        let (equation, span) = self.site(s);
        Some(Origin {
            kind,
            cause,
            equation,
            span,
            location: None,
        })
    }

    /// The equation op `op` belongs to, as text, and its span.
    fn site(&self, op: u32) -> (Option<String>, Option<Span>) {
        let site = self
            .sites
            .op_eq
            .get(op as usize)
            .and_then(|&k| self.sites.equations.get(k as usize));
        (site.map(|(text, _)| text.clone()), site.map(|(_, span)| *span))
    }

    /// An external call with its argument values, named by the function's
    /// declared ranges: `r134a_h_tp(T = 300.0, p = -1.0)`.
    fn call_text(&self, op: u32, v: &[f64]) -> String {
        let Some(Op::Ext(e, start, n)) = self.tape.ops.get(op as usize).copied() else {
            return String::new();
        };
        let function = self.ext_names.get(e as usize).map_or("?", |s| s.as_str());
        let args: Vec<f64> = self
            .tape
            .ext_args
            .get(start as usize..(start + n) as usize)
            .unwrap_or(&[])
            .iter()
            .map(|&k| v.get(k as usize).copied().unwrap_or(f64::NAN))
            .collect();
        let ranges = self
            .ext
            .get(e as usize)
            .and_then(|f| f.as_ref())
            .map_or(&[][..], |f| f.ranges());
        let shown: Vec<String> = args
            .iter()
            .enumerate()
            .map(|(i, a)| match ranges.get(i) {
                Some(r) if ranges.len() == args.len() => format!("{} = {}", r.name, kirchhoff_dae::print::fmt_f64(*a)),
                _ => kirchhoff_dae::print::fmt_f64(*a),
            })
            .collect();
        format!("{function}({})", shown.join(", "))
    }
}

impl System for CompiledModel {
    type Workspace = Workspace;

    fn workspace(&self) -> Workspace {
        Workspace {
            v: vec![0.0; self.tape.ops.len()],
            dv: vec![0.0; *self.jac.dptr.last().unwrap_or(&0) as usize],
            args: vec![0.0; self.max_args],
            grad: vec![0.0; self.max_args],
            pending: Vec::with_capacity(self.whens.iter().map(|w| w.actions.len()).sum()),
            hoist_key: vec![0.0; self.hoist.as_ref().map_or(0, |h| h.keys.len())],
            hoist_valid: false,
            pinned: false,
            hoist_runs: self.hoist.as_ref().map_or_else(Vec::new, |h| key_runs(&h.keys)),
            hints: (0..2 * self.params.tables.len()).map(|_| Cell::new(0)).collect(),
        }
    }

    fn n(&self) -> usize {
        self.rows.len()
    }
    fn n_discrete(&self) -> usize {
        self.n_d as usize
    }
    fn n_params(&self) -> usize {
        self.params.defaults.len()
    }
    fn n_roots(&self) -> usize {
        self.relations.len()
    }
    fn differential(&self) -> &[bool] {
        &self.differential
    }
    fn y_names(&self) -> &[String] {
        &self.y_names
    }
    fn nominal(&self) -> &[f64] {
        &self.nominal
    }

    fn default_params(&self) -> Vec<f64> {
        self.params().values
    }

    fn start(&self, p: &[f64], y: &mut [f64], d: &mut [f64]) {
        let sp = &self.start;
        let mut v = vec![0.0; sp.tape.ops.len()];
        let cx = self.ctx(0.0, &[], &[], &[], p, true, &[]);
        // Start tapes hold no externals, so evaluation cannot fail.
        let _ = tape::eval(&sp.tape, 0, sp.tape.ops.len(), &cx, &mut v, &mut []);
        for (yi, &s) in y.iter_mut().zip(&sp.y) {
            *yi = v[s as usize];
        }
        d.fill(0.0);
        for (di, &s) in d.iter_mut().zip(&sp.d) {
            *di = v[s as usize];
        }
    }

    fn rhs(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError> {
        // With the hoisted values current and a native list that needs no
        // context (no tables or external calls), the inputs go straight to
        // the code: for a small model the layers cost more than its
        // arithmetic. The values are those of the general path, bit for bit.
        if hoist_current(ws, p) && crate::jit::run_pure_rest(&self.jit, y, d, p, t, &mut ws.v) {
            return self.rhs_rows(t, ws, out);
        }
        self.rhs_general(t, y, d, p, ws, out)
    }

    fn jacobian_pattern(&self) -> &CscPattern {
        &self.pattern
    }

    fn pin_params(&self, ws: &mut Workspace, p: Option<&[f64]>) {
        // The next evaluation computes the hoisted values afresh (for the
        // pinned parameters) and records their keys.
        ws.hoist_valid = false;
        ws.pinned = p.is_some();
    }

    fn jacobian(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Workspace,
        values: &mut [f64],
    ) -> Result<(), EvalError> {
        self.after_main(t, y, d, p, ws, |cx, ws| {
            let Workspace { v, dv, args, grad, .. } = ws;
            crate::jac::eval(&self.jac, &self.tape, &self.rows, cx, v, dv, args, grad, values)
        })
    }

    fn roots(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError> {
        lend_hints(ws, |hints, ws| {
            let cx = self.ctx(t, y, d, d, p, false, hints);
            if let Some(h) = &self.hoist {
                self.ensure_hoisted(h, &cx, ws)?;
                let hot = crate::jit::Hot::Roots;
                crate::jit::eval_list(&self.jit, hot, &self.tape, &h.root_rest, &cx, &mut ws.v, &mut ws.args)?;
            } else if self.root_ops.is_empty() {
                self.run(self.roots_end, &cx, ws)?;
            } else {
                tape::eval_list(&self.tape, &self.root_ops, &cx, &mut ws.v, &mut ws.args)?;
            }
            for (k, o) in out.iter_mut().enumerate().take(self.relations.len()) {
                let (g, h) = self.rel_g(k, &ws.v);
                let on = d[(self.n_dvars as usize) + k] != 0.0;
                *o = if on { g + h } else { g };
            }
            Ok(())
        })
    }

    fn next_time_event(&self, t: f64, _d: &[f64], p: &[f64]) -> Option<f64> {
        let mut best: Option<f64> = None;
        for &k in &self.time_tables {
            let m = &self.params.tables[k as usize];
            let xs = &p[m.x_off as usize..(m.x_off + m.nx) as usize];
            let i = xs.partition_point(|&x| x <= t);
            if let Some(&x) = xs.get(i) {
                best = Some(best.map_or(x, |b: f64| b.min(x)));
            }
        }
        best
    }

    fn update_discrete(
        &self,
        mode: EventMode,
        t: f64,
        y: &mut [f64],
        d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
        ws: &mut Workspace,
    ) -> Result<bool, EvalError> {
        lend_hints(ws, |hints, ws| {
            let initial = mode == EventMode::Initial;
            let mut changed = false;
            {
                let cx = self.ctx(t, y, d, d_pre, p, initial, hints);
                self.run(self.roots_end, &cx, ws)?;
            }
            let nd = self.n_dvars as usize;
            for k in 0..self.relations.len() {
                let (g, h) = self.rel_g(k, &ws.v);
                let new = if initial {
                    if self.relations[k].inclusive {
                        g >= 0.0
                    } else {
                        g > 0.0
                    }
                } else {
                    g > -0.5 * h
                };
                let new = if new { 1.0 } else { 0.0 };
                if d[nd + k] != new {
                    d[nd + k] = new;
                    changed = true;
                }
            }
            // Re-run everything with the new relation values: `when`
            // conditions read them, and action values read algebraics that may
            // depend on them.
            {
                let cx = self.ctx(t, y, d, d_pre, p, initial, hints);
                self.run(self.events_end, &cx, ws)?;
            }
            ws.pending.clear();
            for w in &self.whens {
                let c = ws.v[w.cond as usize] != 0.0;
                let prev = d[w.d_index as usize] != 0.0;
                let fire = c && !prev && (!initial || w.uses_initial);
                let cv = if c { 1.0 } else { 0.0 };
                if d[w.d_index as usize] != cv {
                    d[w.d_index as usize] = cv;
                    changed = true;
                }
                if fire {
                    for (target, slot) in &w.actions {
                        let val = ws.v[*slot as usize];
                        match target {
                            ActionTarget::D(i) => ws.pending.push((false, *i, val)),
                            ActionTarget::Y(i) => ws.pending.push((true, *i, val)),
                        }
                    }
                }
            }
            // Assignments take effect together, after all conditions are read.
            for &(is_y, i, val) in &ws.pending {
                let slot = if is_y { &mut y[i as usize] } else { &mut d[i as usize] };
                if *slot != val {
                    *slot = val;
                    changed = true;
                }
            }
            Ok(changed)
        })
    }

    fn output_names(&self) -> &[String] {
        &self.output_names
    }

    fn has_initial_conditions(&self) -> bool {
        self.whens.iter().any(|w| w.uses_initial)
    }

    fn d_names(&self) -> &[String] {
        &self.d_names
    }

    #[inline]
    fn check_domains(
        &self,
        t: f64,
        ws: &Workspace,
        outputs: bool,
        warnings: &mut Vec<DomainWarning>,
    ) -> Result<(), EvalError> {
        // After every accepted step: the common case, nothing to check, stays inline.
        if self.ext_ops.is_empty() || !DOMAIN_CHECKS.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(());
        }
        self.check_external_domains(t, ws, outputs, warnings)
    }

    fn outputs(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError> {
        lend_hints(ws, |hints, ws| {
            let cx = self.ctx(t, y, d, d, p, false, hints);
            self.run(self.outputs_end, &cx, ws)?;
            let mut bad = None;
            for (i, (o, &s)) in out.iter_mut().zip(&self.output_slots).enumerate() {
                *o = ws.v[s as usize];
                if !o.is_finite() && bad.is_none() {
                    bad = Some(i);
                }
            }
            // A recorded value is never NaN or infinite: the first one stops the run.
            match bad {
                Some(i) => Err(EvalError::NonFinite {
                    variable: self.output_names[i].clone(),
                    time: t,
                    origin: self.origin(&ws.v, self.output_slots[i]).map(Box::new),
                }),
                None => Ok(()),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::system::{EventMode, System};
    use kirchhoff_analysis::testing::DaeBuilder;
    use kirchhoff_dae::FunctionRegistry;

    #[test]
    fn the_hoisting_key_check_compares_runs_of_parameters_bit_for_bit() {
        use super::{key_runs, keys_unchanged};
        assert_eq!(key_runs(&[]), vec![]);
        assert_eq!(key_runs(&[0, 1, 2, 5, 7, 8]), vec![(0, 3), (5, 1), (7, 2)]);
        let keys = [1, 2, 3, 6, 9, 10];
        let runs = key_runs(&keys);
        let p: Vec<f64> = (0..12).map(|i| i as f64 * 0.5).collect();
        let old: Vec<f64> = keys.iter().map(|&k| p[k as usize]).collect();
        assert!(keys_unchanged(&runs, &p, &old));
        // A parameter outside the keys may change.
        let mut q = p.clone();
        q[4] = 99.0;
        assert!(keys_unchanged(&runs, &q, &old));
        // Any key, in any run, may not; nor may its sign of zero or NaN payload.
        for k in keys {
            let mut q = p.clone();
            q[k as usize] = f64::from_bits(q[k as usize].to_bits() ^ 1);
            assert!(!keys_unchanged(&runs, &q, &old), "key {k}");
        }
        let (mut q, mut old0) = (p.clone(), old.clone());
        q[1] = -0.0;
        old0[0] = 0.0;
        assert!(!keys_unchanged(&runs, &q, &old0));
        q[1] = f64::NAN;
        old0[0] = f64::NAN;
        assert!(keys_unchanged(&runs, &q, &old0), "the same NaN bits are unchanged");
    }

    /// The right-hand side's direct native path (no context, for a list
    /// without tables or external calls) gives the interpreter's values to
    /// the bit, pinned or not, and its non-finite error names the same
    /// variable; a list with a table keeps the general path.
    #[test]
    fn the_direct_native_rhs_matches_the_interpreter() {
        use kirchhoff_dae::{Extrapolation, Interpolation};
        let build = |with_table: bool| {
            let mut b = DaeBuilder::new("direct");
            b.param("a", 2.0);
            b.param("g", 0.5);
            if with_table {
                b.table1(
                    "lin",
                    &[0.0, 1.0, 3.0],
                    &[1.0, 0.5, 2.0],
                    Interpolation::Linear,
                    Extrapolation::Linear,
                );
            }
            b.state("x", 1.0);
            b.state("z", 0.3);
            b.var("u");
            b.eq("u = a * g + exp(a) / (1 + g) + x ^ 2 - max(z, 0.1) * time");
            b.eq(if with_table {
                "der(x) = u * x - lin(z) / x"
            } else {
                "der(x) = u * x - a / x"
            });
            b.eq("der(z) = -z * (if x > a * g then 1 else 2) + sqrt(abs(x))");
            crate::compile_dae(&b.build(), &FunctionRegistry::new()).unwrap()
        };
        for with_table in [false, true] {
            let m = build(with_table);
            let p = m.default_params();
            // Every relation's mode on (`abs`, `max` and `if` become selects on
            // them), so that `abs(x)` is `x` for the points below.
            let d = vec![1.0; m.n_discrete()];
            // The interpreter over the whole prefix, on a fresh workspace.
            let reference = |y: &[f64], p: &[f64]| {
                let mut ws = m.workspace();
                let cx = m.ctx(0.7, y, &d, &d, p, false, &[]);
                m.run(m.main_end, &cx, &mut ws)
                    .map(|_| m.rows.iter().map(|&s| ws.v[s as usize].to_bits()).collect::<Vec<_>>())
            };
            let mut pinned = m.workspace();
            m.pin_params(&mut pinned, Some(&p));
            let mut free = m.workspace();
            let mut q = p.clone();
            q[0] = 0.75;
            // The unknowns in the model's order (an algebraic `u`, if kept, gets 0.3).
            let at = |x: f64, z: f64| -> Vec<f64> {
                let pick = |n: &String| match n.as_str() {
                    "x" => x,
                    "z" => z,
                    _ => 0.3,
                };
                m.y_names().iter().map(pick).collect()
            };
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let mut out = vec![0.0; m.n()];
            for (k, y) in [at(0.8, 0.2), at(1.5, -0.4), at(0.8, 0.2)].iter().enumerate() {
                m.rhs(0.7, y, &d, &p, &mut pinned, &mut out).unwrap();
                assert_eq!(bits(&out), reference(y, &p).unwrap(), "pinned, point {k}");
                // Unpinned, with a hoisted parameter changing between calls.
                for pv in [&q, &p] {
                    m.rhs(0.7, y, &d, pv, &mut free, &mut out).unwrap();
                    assert_eq!(bits(&out), reference(y, pv).unwrap(), "free, point {k}");
                }
            }
            // x = 0 divides by zero: the same error both ways.
            let y0 = at(0.0, 0.2);
            let direct = m.rhs(0.7, &y0, &d, &p, &mut pinned, &mut out).unwrap_err();
            let general = m.rhs(0.7, &y0, &d, &p, &mut m.workspace(), &mut out).unwrap_err();
            assert_eq!(direct.to_string(), general.to_string());
            assert!(direct.to_string().contains("der(x)"), "{direct}");
            if cfg!(all(
                feature = "jit",
                any(target_arch = "x86_64", target_arch = "aarch64")
            )) && crate::jit::jit_enabled()
            {
                assert_eq!(
                    crate::jit::rest_is_pure(&m.jit),
                    Some(!with_table),
                    "table {with_table}"
                );
            }
        }
    }

    /// Hoisted parameter expressions stay correct when the parameters change
    /// between calls on one workspace, also across full runs of the tape.
    #[test]
    fn hoisted_parameter_ops_follow_parameter_changes() {
        let mut b = DaeBuilder::new("hoist");
        b.param("a", 2.0);
        b.param("g", 0.5);
        b.state("x", 1.0);
        b.var("u");
        b.eq("u = a * g + exp(a) / (1 + g)");
        b.eq("der(x) = u * x - a + (if x > a * g then 1 else 2)");
        let m = crate::compile_dae(&b.build(), &FunctionRegistry::new()).unwrap();
        let h = m.hoist.as_ref().expect("compiled models hoist");
        assert!(h.ops.len() >= 6 && !h.keys.is_empty(), "{h:?}");
        let p1 = m.default_params();
        let mut p2 = p1.clone();
        let ia = m.params().names().iter().position(|n| n == "a").unwrap();
        p2[ia] = 0.25;
        let y = [0.8];
        let d = vec![0.0; m.n_discrete()];
        let eval = |ws: &mut super::Workspace, p: &[f64]| {
            let (mut f, mut j, mut r) = ([0.0], vec![0.0; m.jacobian_pattern().nnz()], vec![0.0; m.n_roots()]);
            m.rhs(0.1, &y, &d, p, ws, &mut f).unwrap();
            m.jacobian(0.1, &y, &d, p, ws, &mut j).unwrap();
            m.roots(0.1, &y, &d, p, ws, &mut r).unwrap();
            (f[0], j, r)
        };
        let mut shared = m.workspace();
        let mut results = Vec::new();
        // Parameter changes between calls.
        for p in [&p1, &p2, &p1, &p2] {
            let got = eval(&mut shared, p);
            assert_eq!(got, eval(&mut m.workspace(), p));
            results.push(got);
        }
        // Full runs of the tape with other parameters in between.
        let mut out = vec![0.0; m.output_names().len()];
        let (mut yy, mut dd) = (y.to_vec(), d.clone());
        for p in [&p1, &p2] {
            let other = if std::ptr::eq(p, &p1) { &p2 } else { &p1 };
            eval(&mut shared, p);
            m.outputs(0.1, &y, &d, other, &mut shared, &mut out).unwrap();
            assert_eq!(eval(&mut shared, p), eval(&mut m.workspace(), p));
            m.update_discrete(EventMode::Event, 0.1, &mut yy, &d, &mut dd, other, &mut shared)
                .unwrap();
            assert_eq!(eval(&mut shared, p), eval(&mut m.workspace(), p));
        }
        assert_ne!(results[0].0, results[1].0, "the parameter change must matter");
        assert_ne!(results[0].2, results[1].2, "and move the root function");
    }
}
