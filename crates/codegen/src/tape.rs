//! The SSA tape: a flat list of operations, op `i` writing value slot `i`.
//! Operands are slot indices of earlier ops; inputs (`y`, `d`, `pre(d)`,
//! `p`, time) are read by load ops, constants by `Const` ops. The builder
//! shares common subexpressions (hash-consing) and folds constants.

use crate::system::EvalError;
use kirchhoff_dae::{Builtin, ExternalFunction, Extrapolation, Interpolation};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::collections::HashMap;
use std::sync::Arc;

/// Comparison without events (0.0/1.0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Cmp {
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Op {
    /// `consts[k]`.
    Const(u32),
    Y(u32),
    D(u32),
    /// `d_pre[k]` (equal to `d[k]` outside event iteration).
    Pre(u32),
    P(u32),
    Time,
    Initial,
    Neg(u32),
    Not(u32),
    Add(u32, u32),
    Sub(u32, u32),
    Mul(u32, u32),
    Div(u32, u32),
    Pow(u32, u32),
    Cmp(Cmp, u32, u32),
    And(u32, u32),
    Or(u32, u32),
    /// `if c != 0 then a else b`; both branches are evaluated.
    Select(u32, u32, u32),
    F1(Builtin, u32),
    F2(Builtin, u32, u32),
    /// Table `t` at `x` (and `y` for 2-D tables; `u32::MAX` for 1-D).
    Table(u32, u32, u32),
    /// External `e` with arguments `ext_args[start..start + n]`.
    Ext(u32, u32, u32),
}

/// Where a table's data sits in `p`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableMeta {
    pub name: String,
    pub two_d: bool,
    pub x_off: u32,
    pub nx: u32,
    pub y_off: u32,
    pub ny: u32,
    pub v_off: u32,
    pub interpolation: Interpolation,
    pub extrapolation: Extrapolation,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tape {
    pub ops: Vec<Op>,
    pub consts: Vec<f64>,
    pub ext_args: Vec<u32>,
}

/// A small multiplicative hasher (FxHash style): the keys are small
/// integer tuples built by the compiler itself, so SipHash's protection is
/// not needed and its cost dominated compilation.
#[derive(Default, Clone, Copy)]
pub(crate) struct FxHasher(u64);

impl std::hash::Hasher for FxHasher {
    fn finish(&self) -> u64 {
        // A final avalanche (murmur3's fmix64): the table indexes by the low
        // bits, and keys such as the bits of round floats differ only in
        // their high bits.
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u8(&mut self, i: u8) {
        self.write_u64(i as u64)
    }
    fn write_u32(&mut self, i: u32) {
        self.write_u64(i as u64)
    }
    fn write_usize(&mut self, i: usize) {
        self.write_u64(i as u64)
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

pub(crate) type FxBuild = std::hash::BuildHasherDefault<FxHasher>;

pub(crate) struct Builder {
    pub tape: Tape,
    map: HashMap<Op, u32, FxBuild>,
    const_map: HashMap<u64, u32, FxBuild>,
    ext_map: HashMap<(u32, Vec<u32>), u32, FxBuild>,
}

impl Builder {
    pub fn new() -> Self {
        Builder {
            tape: Tape::default(),
            map: HashMap::default(),
            const_map: HashMap::default(),
            ext_map: HashMap::default(),
        }
    }

    pub fn len(&self) -> u32 {
        self.tape.ops.len() as u32
    }

    pub fn constant(&mut self, v: f64) -> u32 {
        // -0.0 and 0.0 share a slot; NaN constants keep their own bits.
        let key = if v == 0.0 { 0 } else { v.to_bits() };
        if let Some(&s) = self.const_map.get(&key) {
            return s;
        }
        let k = self.tape.consts.len() as u32;
        self.tape.consts.push(v);
        let s = self.raw(Op::Const(k));
        self.const_map.insert(key, s);
        s
    }

    fn raw(&mut self, op: Op) -> u32 {
        if let Some(&s) = self.map.get(&op) {
            return s;
        }
        let s = self.tape.ops.len() as u32;
        self.tape.ops.push(op);
        self.map.insert(op, s);
        s
    }

    fn const_of(&self, s: u32) -> Option<f64> {
        match self.tape.ops[s as usize] {
            Op::Const(k) => Some(self.tape.consts[k as usize]),
            _ => None,
        }
    }

    /// Pushes a pure op, folding it if all operands are constants and
    /// applying a few identities (`x*1`, `x+0`, `x*0` is *not* folded: it
    /// would hide a NaN of `x`).
    pub fn push(&mut self, op: Op) -> u32 {
        let (ops3, n) = pure_operands(op);
        let operands = &ops3[..n];
        if !operands.is_empty() && operands.iter().all(|&s| self.const_of(s).is_some()) {
            let v = scalar(op, &|s| self.const_of(s).unwrap_or(f64::NAN));
            return self.constant(v);
        }
        match op {
            Op::Add(a, b) if self.const_of(b) == Some(0.0) => return a,
            Op::Add(a, b) if self.const_of(a) == Some(0.0) => return b,
            Op::Sub(a, b) if self.const_of(b) == Some(0.0) => return a,
            Op::Mul(a, b) if self.const_of(b) == Some(1.0) => return a,
            Op::Mul(a, b) if self.const_of(a) == Some(1.0) => return b,
            Op::Div(a, b) if self.const_of(b) == Some(1.0) => return a,
            Op::Select(c, a, b) => {
                if a == b {
                    return a;
                }
                if let Some(cv) = self.const_of(c) {
                    return if cv != 0.0 { a } else { b };
                }
            }
            _ => {}
        }
        self.raw(op)
    }

    pub fn ext(&mut self, e: u32, args: Vec<u32>) -> u32 {
        if let Some(&s) = self.ext_map.get(&(e, args.clone())) {
            return s;
        }
        let start = self.tape.ext_args.len() as u32;
        self.tape.ext_args.extend_from_slice(&args);
        let s = self.tape.ops.len() as u32;
        self.tape.ops.push(Op::Ext(e, start, args.len() as u32));
        self.ext_map.insert((e, args), s);
        s
    }

    pub fn table(&mut self, t: u32, x: u32, y: u32) -> u32 {
        self.raw(Op::Table(t, x, y))
    }

    pub fn load(&mut self, op: Op) -> u32 {
        self.raw(op)
    }
}

fn b2f(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

pub(crate) fn f1(f: Builtin, a: f64) -> f64 {
    match f {
        Builtin::Exp => a.exp(),
        Builtin::Log => a.ln(),
        Builtin::Log10 => a.log10(),
        Builtin::Sqrt => a.sqrt(),
        Builtin::Abs => a.abs(),
        Builtin::Sign => {
            if a > 0.0 {
                1.0
            } else if a < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        Builtin::Sin => a.sin(),
        Builtin::Cos => a.cos(),
        Builtin::Tan => a.tan(),
        Builtin::Tanh => a.tanh(),
        Builtin::Sinh => a.sinh(),
        Builtin::Cosh => a.cosh(),
        Builtin::Atan => a.atan(),
        Builtin::Asin => a.asin(),
        Builtin::Acos => a.acos(),
        Builtin::Floor => a.floor(),
        Builtin::Ceil => a.ceil(),
        Builtin::Min | Builtin::Max | Builtin::Atan2 | Builtin::Pow => f64::NAN,
    }
}

/// Derivative of a one-argument builtin.
pub(crate) fn df1(f: Builtin, a: f64) -> f64 {
    match f {
        Builtin::Exp => a.exp(),
        Builtin::Log => 1.0 / a,
        Builtin::Log10 => 1.0 / (a * std::f64::consts::LN_10),
        Builtin::Sqrt => 0.5 / a.sqrt(),
        Builtin::Abs => {
            if a >= 0.0 {
                1.0
            } else {
                -1.0
            }
        }
        Builtin::Sin => a.cos(),
        Builtin::Cos => -a.sin(),
        Builtin::Tan => 1.0 + a.tan().powi(2),
        Builtin::Tanh => 1.0 - a.tanh().powi(2),
        Builtin::Sinh => a.cosh(),
        Builtin::Cosh => a.sinh(),
        Builtin::Atan => 1.0 / (1.0 + a * a),
        Builtin::Asin => 1.0 / (1.0 - a * a).sqrt(),
        Builtin::Acos => -1.0 / (1.0 - a * a).sqrt(),
        _ => 0.0,
    }
}

pub(crate) fn f2(f: Builtin, a: f64, b: f64) -> f64 {
    match f {
        Builtin::Min => min(a, b),
        Builtin::Max => max(a, b),
        Builtin::Atan2 => a.atan2(b),
        Builtin::Pow => pow(a, b),
        _ => f64::NAN,
    }
}

/// `min(a, b)`: the other operand if one is NaN (as `f64::min`), and `a`
/// for equal operands, so that the sign of a zero result is defined (it is
/// not for `f64::min`) and the native code can do exactly the same with
/// comparisons and selects.
pub(crate) fn min(a: f64, b: f64) -> f64 {
    if b < a || a.is_nan() {
        b
    } else {
        a
    }
}

/// `max(a, b)`, as [`min`]: the other operand if one is NaN, `a` if equal.
pub(crate) fn max(a: f64, b: f64) -> f64 {
    if b > a || a.is_nan() {
        b
    } else {
        a
    }
}

pub(crate) fn pow(a: f64, b: f64) -> f64 {
    if b == 2.0 {
        a * a
    } else if b == b.trunc() && b.abs() < 64.0 {
        a.powi(b as i32)
    } else {
        a.powf(b)
    }
}

/// Partial derivatives of `a^b`.
pub(crate) fn dpow(a: f64, b: f64) -> (f64, f64) {
    let da = if b == 0.0 { 0.0 } else { b * pow(a, b - 1.0) };
    let db = if a > 0.0 { pow(a, b) * a.ln() } else { 0.0 };
    (da, db)
}

/// Partial derivatives of a two-argument builtin.
pub(crate) fn df2(f: Builtin, a: f64, b: f64) -> (f64, f64) {
    match f {
        Builtin::Min => {
            if a <= b {
                (1.0, 0.0)
            } else {
                (0.0, 1.0)
            }
        }
        Builtin::Max => {
            if a >= b {
                (1.0, 0.0)
            } else {
                (0.0, 1.0)
            }
        }
        Builtin::Atan2 => {
            let r = a * a + b * b;
            (b / r, -a / r)
        }
        Builtin::Pow => dpow(a, b),
        _ => (0.0, 0.0),
    }
}

/// Evaluates a pure op on values (constant folding).
fn scalar(op: Op, v: &dyn Fn(u32) -> f64) -> f64 {
    match op {
        Op::Neg(a) => -v(a),
        Op::Not(a) => b2f(v(a) == 0.0),
        Op::Add(a, b) => v(a) + v(b),
        Op::Sub(a, b) => v(a) - v(b),
        Op::Mul(a, b) => v(a) * v(b),
        Op::Div(a, b) => v(a) / v(b),
        Op::Pow(a, b) => pow(v(a), v(b)),
        Op::Cmp(c, a, b) => cmp(c, v(a), v(b)),
        Op::And(a, b) => b2f(v(a) != 0.0 && v(b) != 0.0),
        Op::Or(a, b) => b2f(v(a) != 0.0 || v(b) != 0.0),
        Op::Select(c, a, b) => {
            if v(c) != 0.0 {
                v(a)
            } else {
                v(b)
            }
        }
        Op::F1(f, a) => f1(f, v(a)),
        Op::F2(f, a, b) => f2(f, v(a), v(b)),
        _ => f64::NAN,
    }
}

fn cmp(c: Cmp, a: f64, b: f64) -> f64 {
    b2f(match c {
        Cmp::Lt => a < b,
        Cmp::Le => a <= b,
        Cmp::Gt => a > b,
        Cmp::Ge => a >= b,
        Cmp::Eq => a == b,
        Cmp::Ne => a != b,
    })
}

/// Inputs of one evaluation.
pub(crate) struct Ctx<'a> {
    pub t: f64,
    pub y: &'a [f64],
    pub d: &'a [f64],
    pub pre: &'a [f64],
    pub p: &'a [f64],
    pub initial: bool,
    pub tables: &'a [TableMeta],
    /// The remembered interval of each table coordinate, two per table (see
    /// [`Ctx::table_hints`]); empty where nothing is remembered.
    pub hints: &'a [Cell<u32>],
    pub ext: &'a [Option<Arc<dyn ExternalFunction>>],
    pub ext_names: &'a [String],
}

impl Ctx<'_> {
    /// The hints of table `t`'s two coordinates, or none.
    #[inline]
    pub fn table_hints(&self, t: u32) -> &[Cell<u32>] {
        let k = 2 * t as usize;
        self.hints.get(k..k + 2).unwrap_or(&[])
    }
}

/// Runs ops `from..to`, writing `v[from..to]`. `args` is scratch for
/// external arguments.
pub(crate) fn eval(
    tape: &Tape,
    from: usize,
    to: usize,
    cx: &Ctx,
    v: &mut [f64],
    args: &mut [f64],
) -> Result<(), EvalError> {
    for i in from..to {
        v[i] = op_value(tape, i, cx, v, args)?;
    }
    Ok(())
}

/// Runs only the ops listed in `list` (ascending, closed under operands, as
/// built by [`cone`]), writing their slots of `v`; other slots are untouched.
pub(crate) fn eval_list(tape: &Tape, list: &[u32], cx: &Ctx, v: &mut [f64], args: &mut [f64]) -> Result<(), EvalError> {
    for &i in list {
        let i = i as usize;
        v[i] = op_value(tape, i, cx, v, args)?;
    }
    Ok(())
}

/// Every slot that op `op` reads (conditions included, unlike the
/// differentiable operands of the Jacobian builder).
fn operands(op: Op, tape: &Tape, out: &mut Vec<u32>) {
    out.clear();
    match op {
        Op::Table(_, x, y) => {
            out.push(x);
            if y != u32::MAX {
                out.push(y);
            }
        }
        Op::Ext(_, start, n) => out.extend_from_slice(&tape.ext_args[start as usize..(start + n) as usize]),
        _ => {
            let (ops3, n) = pure_operands(op);
            out.extend_from_slice(&ops3[..n]);
        }
    }
}

/// The operand slots of a pure arithmetic op (none for leaves, tables and
/// external calls), without allocating.
pub(crate) fn pure_operands(op: Op) -> ([u32; 3], usize) {
    match op {
        Op::Neg(a) | Op::Not(a) | Op::F1(_, a) => ([a, 0, 0], 1),
        Op::Add(a, b)
        | Op::Sub(a, b)
        | Op::Mul(a, b)
        | Op::Div(a, b)
        | Op::Pow(a, b)
        | Op::Cmp(_, a, b)
        | Op::And(a, b)
        | Op::Or(a, b)
        | Op::F2(_, a, b) => ([a, b, 0], 2),
        Op::Select(c, a, b) => ([c, a, b], 3),
        _ => ([0, 0, 0], 0),
    }
}

/// The ops that the values of `slots` depend on (the slots included), in
/// ascending order: evaluating just these with [`eval_list`] gives `slots`
/// the same values as running the whole tape up to them.
pub(crate) fn cone(tape: &Tape, slots: &[u32]) -> Vec<u32> {
    let mut need = vec![false; tape.ops.len()];
    let mut stack: Vec<u32> = slots.to_vec();
    let mut ops = Vec::new();
    while let Some(s) = stack.pop() {
        if std::mem::replace(&mut need[s as usize], true) {
            continue;
        }
        operands(tape.ops[s as usize], tape, &mut ops);
        stack.extend(ops.iter().copied().filter(|&o| !need[o as usize]));
    }
    (0..tape.ops.len() as u32).filter(|&i| need[i as usize]).collect()
}

/// Which of the first `n` ops depend only on constants and parameters
/// (through other such ops), never on `y`, `d`, time, `initial()` or a
/// table; and the parameter slots those ops read, ascending.
pub(crate) fn param_only(tape: &Tape, n: usize) -> (Vec<bool>, Vec<u32>) {
    let mut only = vec![false; n];
    let mut keys = Vec::new();
    let mut ops = Vec::new();
    for i in 0..n {
        only[i] = match tape.ops[i] {
            Op::Const(_) => true,
            Op::P(k) => {
                keys.push(k);
                true
            }
            Op::Y(_) | Op::D(_) | Op::Pre(_) | Op::Time | Op::Initial | Op::Table(..) => false,
            op => {
                operands(op, tape, &mut ops);
                ops.iter().all(|&o| (o as usize) < i && only[o as usize])
            }
        };
    }
    keys.sort_unstable();
    keys.dedup();
    (only, keys)
}

/// The value of op `i`, reading its operands from `v`.
#[inline(always)]
pub(crate) fn op_value(tape: &Tape, i: usize, cx: &Ctx, v: &[f64], args: &mut [f64]) -> Result<f64, EvalError> {
    Ok(match tape.ops[i] {
        Op::Const(k) => tape.consts[k as usize],
        Op::Y(k) => cx.y[k as usize],
        Op::D(k) => cx.d[k as usize],
        Op::Pre(k) => cx.pre[k as usize],
        Op::P(k) => cx.p[k as usize],
        Op::Time => cx.t,
        Op::Initial => b2f(cx.initial),
        Op::Neg(a) => -v[a as usize],
        Op::Not(a) => b2f(v[a as usize] == 0.0),
        Op::Add(a, b) => v[a as usize] + v[b as usize],
        Op::Sub(a, b) => v[a as usize] - v[b as usize],
        Op::Mul(a, b) => v[a as usize] * v[b as usize],
        Op::Div(a, b) => v[a as usize] / v[b as usize],
        Op::Pow(a, b) => pow(v[a as usize], v[b as usize]),
        Op::Cmp(c, a, b) => cmp(c, v[a as usize], v[b as usize]),
        Op::And(a, b) => b2f(v[a as usize] != 0.0 && v[b as usize] != 0.0),
        Op::Or(a, b) => b2f(v[a as usize] != 0.0 || v[b as usize] != 0.0),
        Op::Select(c, a, b) => {
            if v[c as usize] != 0.0 {
                v[a as usize]
            } else {
                v[b as usize]
            }
        }
        Op::F1(f, a) => f1(f, v[a as usize]),
        Op::F2(f, a, b) => f2(f, v[a as usize], v[b as usize]),
        Op::Table(t, x, y) => {
            let m = &cx.tables[t as usize];
            let yv = if m.two_d { v[y as usize] } else { 0.0 };
            crate::tables::value(m, cx.p, v[x as usize], yv, cx.table_hints(t))
        }
        Op::Ext(e, start, n) => {
            let f = match cx.ext.get(e as usize).and_then(|f| f.as_ref()) {
                Some(f) => f,
                None => return Err(unbound(cx, e)),
            };
            let n = n as usize;
            for k in 0..n {
                args[k] = v[tape.ext_args[start as usize + k] as usize];
            }
            f.eval(&args[..n])
        }
    })
}

pub(crate) fn unbound(cx: &Ctx, e: u32) -> EvalError {
    EvalError::External {
        function: cx.ext_names.get(e as usize).cloned().unwrap_or_default(),
        message: "not bound to an implementation (call CompiledModel::bind with a registry)".into(),
        time: cx.t,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cone_of_a_slot_evaluates_it_like_the_whole_tape() {
        let mut b = Builder::new();
        let y0 = b.load(Op::Y(0));
        let y1 = b.load(Op::Y(1));
        let unrelated = b.push(Op::Mul(y0, y0));
        let two = b.constant(2.0);
        let sum = b.push(Op::Add(y1, two));
        let cond = b.push(Op::Cmp(Cmp::Gt, y0, y1));
        let sel = b.push(Op::Select(cond, sum, y1));
        let after = b.push(Op::Sub(sel, unrelated));
        let tape = b.tape;
        let list = cone(&tape, &[sel]);
        // The condition of a select is an operand too; later and unrelated ops are not.
        let mut want = vec![y0, y1, two, sum, cond, sel];
        want.sort_unstable();
        assert_eq!(list, want);
        let cx = Ctx {
            t: 0.0,
            y: &[3.0, 1.0],
            d: &[],
            pre: &[],
            p: &[],
            initial: false,
            tables: &[],
            hints: &[],
            ext: &[],
            ext_names: &[],
        };
        let mut full = vec![f64::NAN; tape.ops.len()];
        eval(&tape, 0, tape.ops.len(), &cx, &mut full, &mut []).unwrap();
        let mut part = vec![f64::NAN; tape.ops.len()];
        eval_list(&tape, &list, &cx, &mut part, &mut []).unwrap();
        assert_eq!(part[sel as usize], 3.0);
        assert_eq!(part[sel as usize], full[sel as usize]);
        assert!(part[unrelated as usize].is_nan() && part[after as usize].is_nan());
    }

    #[test]
    fn min_and_max_pass_over_nan_and_keep_the_first_of_equal_operands() {
        let bits = |x: f64| x.to_bits();
        for (f, lo) in [(min as fn(f64, f64) -> f64, true), (max, false)] {
            let (small, large) = (-1.5, 2.0);
            assert_eq!(f(small, large), if lo { small } else { large });
            assert_eq!(f(large, small), if lo { small } else { large });
            assert_eq!(f(f64::NAN, 3.0), 3.0);
            assert_eq!(f(3.0, f64::NAN), 3.0);
            assert!(f(f64::NAN, f64::NAN).is_nan());
            // Equal operands, signed zeros included: the first.
            assert_eq!(bits(f(0.0, -0.0)), bits(0.0));
            assert_eq!(bits(f(-0.0, 0.0)), bits(-0.0));
            assert_eq!(
                f(f64::NEG_INFINITY, f64::INFINITY),
                if lo { f64::NEG_INFINITY } else { f64::INFINITY }
            );
        }
    }
}
