//! Native code for the tape's hot op lists, with Cranelift.
//!
//! An op list (the right-hand side's ops without the hoisted ones, the root
//! functions' ops) is compiled on its first evaluation into straight-line
//! functions `extern "C" fn(env, v)` that store every op's value to its slot
//! of `v`, as [`tape::eval_list`] does. The arithmetic the JIT emits itself
//! (`+ - * /`, negation, `abs`, `sqrt`, comparisons, selects) is IEEE-exact,
//! so its results are the interpreter's to the bit; everything else calls the
//! interpreter's own Rust functions (`tape::f1`, `f2`, `pow`) or, for tables
//! and external functions, `tape::op_value` itself through a shim that keeps
//! the first error and any panic for the caller.
//!
//! The interpreter stays the portable fallback: without the `jit` feature,
//! where Cranelift does not support the host, when compilation fails, for
//! lists above [`MAX_OPS`], when the inputs are shorter than the ops read, and
//! when switched off with [`set_jit`] or `KIRCHHOFF_JIT=0`.

use crate::system::EvalError;
use crate::tape::{self, Ctx, Tape};
use std::sync::atomic::{AtomicU8, Ordering};
#[cfg(feature = "jit")]
use std::sync::{Arc, OnceLock};

/// Lists longer than this stay interpreted: Cranelift takes about 4 us per
/// op in a release build (0.27 s for the 70 000 ops of a 10 000-capacitor
/// chain, 0.6 s in the dev profile), and a first evaluation should not wait
/// much longer than that.
pub const MAX_OPS: usize = 100_000;

/// 0: not yet read from the environment; 1: off; 2: on.
static MODE: AtomicU8 = AtomicU8::new(0);

/// Turns the JIT of compiled models off or on, process-wide (the default is
/// on, or off if the environment variable `KIRCHHOFF_JIT` is `0`). Models
/// keep the code they compiled; while off, every list is interpreted.
pub fn set_jit(on: bool) {
    MODE.store(if on { 2 } else { 1 }, Ordering::Relaxed);
}

/// Whether compiled models evaluate their hot lists as native code (false
/// without the `jit` feature).
#[inline]
pub fn jit_enabled() -> bool {
    if !cfg!(feature = "jit") {
        return false;
    }
    match MODE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => read_jit_env(),
    }
}

/// The first [`jit_enabled`]: reads `KIRCHHOFF_JIT` once.
#[cold]
fn read_jit_env() -> bool {
    let on = std::env::var("KIRCHHOFF_JIT").map_or(true, |v| v.trim() != "0");
    MODE.store(if on { 2 } else { 1 }, Ordering::Relaxed);
    on
}

/// Which hot list of a model a cache entry holds.
#[derive(Clone, Copy)]
pub(crate) enum Hot {
    /// `Hoist::rest`, the right-hand side.
    Rest = 0,
    /// `Hoist::root_rest`, the root functions.
    Roots = 1,
}

/// A model's compiled lists, made on first use. Not saved; a clone shares
/// the code already compiled.
#[derive(Clone, Default)]
pub(crate) struct Cache {
    #[cfg(feature = "jit")]
    lists: [OnceLock<Option<Arc<native::Program>>>; 2],
}

impl Cache {
    /// The compiled form of `list`, compiling it on the first call for
    /// `which` (each `which` must always be given the same list).
    #[cfg(feature = "jit")]
    #[inline]
    fn program(&self, which: Hot, tape: &Tape, list: &[u32]) -> Option<&native::Program> {
        self.lists[which as usize]
            .get_or_init(|| native::compile(tape, list).map(Arc::new))
            .as_deref()
    }

    /// The compiled form for `which`, if an earlier [`Cache::program`] made one.
    #[cfg(feature = "jit")]
    #[inline]
    fn compiled(&self, which: Hot) -> Option<&native::Program> {
        self.lists[which as usize].get().and_then(|p| p.as_deref())
    }
}

/// [`tape::eval_list`], as native code where it is available and enabled.
#[inline]
pub(crate) fn eval_list(
    cache: &Cache,
    which: Hot,
    tape: &Tape,
    list: &[u32],
    cx: &Ctx,
    v: &mut [f64],
    args: &mut [f64],
) -> Result<(), EvalError> {
    #[cfg(feature = "jit")]
    if jit_enabled() {
        if let Some(r) = cache.program(which, tape, list).and_then(|p| p.run(tape, cx, v, args)) {
            return r;
        }
    }
    #[cfg(not(feature = "jit"))]
    let _ = (cache, which);
    tape::eval_list(tape, list, cx, v, args)
}

/// The right-hand side's rest list ([`Hot::Rest`]) as native code, for a
/// list without tables or external calls that an earlier [`eval_list`] has
/// compiled: the inputs go straight to the code. The call is `rhs` at
/// `initial() = false`, whose `pre` is `d`. False, with nothing evaluated,
/// where that path does not apply; the caller then takes [`eval_list`].
#[inline]
pub(crate) fn run_pure_rest(cache: &Cache, y: &[f64], d: &[f64], p: &[f64], t: f64, v: &mut [f64]) -> bool {
    #[cfg(feature = "jit")]
    if jit_enabled() {
        if let Some(prog) = cache.compiled(Hot::Rest) {
            return prog.run_pure(y, d, p, t, v);
        }
    }
    #[cfg(not(feature = "jit"))]
    let _ = (cache, y, d, p, t, v);
    false
}

/// Whether the right-hand side's rest list has been compiled, and if so
/// whether it is pure (the direct path of `CompiledModel::rhs` applies).
#[cfg(test)]
pub(crate) fn rest_is_pure(cache: &Cache) -> Option<bool> {
    #[cfg(feature = "jit")]
    return cache.compiled(Hot::Rest).map(|prog| prog.pure);
    #[cfg(not(feature = "jit"))]
    {
        let _ = cache;
        None
    }
}

/// Compiles a model's right-hand-side list again and reports the time it
/// took and the list's length, or `None` where the JIT does not compile it.
/// For measurements (`examples/stage_profile.rs`) and tests.
#[doc(hidden)]
pub fn compile_time(model: &crate::CompiledModel) -> Option<(std::time::Duration, usize)> {
    #[cfg(feature = "jit")]
    {
        let h = model.hoist.as_ref()?;
        let t = std::time::Instant::now();
        native::compile(&model.tape, &h.rest)?;
        Some((t.elapsed(), h.rest.len()))
    }
    #[cfg(not(feature = "jit"))]
    {
        let _ = model;
        None
    }
}

#[cfg(feature = "jit")]
mod native {
    use super::MAX_OPS;
    use crate::system::EvalError;
    use crate::tape::{self, Cmp, Ctx, Op, Tape};
    use cranelift_codegen::ir::condcodes::FloatCC;
    use cranelift_codegen::ir::immediates::Ieee64;
    use cranelift_codegen::ir::{types, AbiParam, InstBuilder, MemFlagsData, SigRef, Signature, UserFuncName, Value};
    use cranelift_codegen::settings::{self, Configurable};
    use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
    use cranelift_jit::{JITBuilder, JITModule};
    use cranelift_module::{default_libcall_names, Linkage, Module};
    use kirchhoff_dae::Builtin;
    use std::any::Any;
    use std::mem::offset_of;
    use std::panic::{catch_unwind, AssertUnwindSafe};

    /// Ops per native function: Cranelift's time grows faster than linearly
    /// with the size of one function, and a value used in a later chunk is
    /// simply reloaded from `v`.
    const CHUNK: usize = 2000;

    /// What the native code itself reads, at fixed offsets.
    #[repr(C)]
    struct Head {
        y: *const f64,
        d: *const f64,
        pre: *const f64,
        p: *const f64,
        t: f64,
        initial: f64,
    }

    /// The native code's inputs (`head`, first) and what the shims need.
    #[repr(C)]
    struct Env<'a, 'c> {
        head: Head,
        tape: &'a Tape,
        cx: &'a Ctx<'c>,
        v: *mut f64,
        v_len: usize,
        args: *mut f64,
        args_len: usize,
        /// The first failure, after which the shims evaluate nothing more
        /// (the interpreter stops there).
        err: Option<EvalError>,
        panic: Option<Box<dyn Any + Send>>,
    }

    impl Env<'_, '_> {
        /// Whether an earlier shim failed: the interpreter would have stopped
        /// there, so the shims evaluate nothing more.
        fn failed(&self) -> bool {
            self.err.is_some() || self.panic.is_some()
        }
    }

    type NativeFn = unsafe extern "C" fn(*mut u8, *mut f64);

    pub(crate) struct Program {
        fns: Vec<NativeFn>,
        /// Owns the code; freed on drop.
        module: Option<JITModule>,
        /// The input lengths the direct loads need.
        need: [usize; 4],
        need_v: usize,
        /// No table or external call in the list: the code calls no shim
        /// that reads the environment past its `Head`.
        pub pure: bool,
    }

    // SAFETY: after `finalize_definitions` the module is only kept to free
    // its memory on drop; the code is immutable and reentrant (it keeps no
    // state of its own), so calling it from several threads is sound.
    unsafe impl Send for Program {}
    // SAFETY: as for `Send`: shared references only call the immutable code.
    unsafe impl Sync for Program {}

    impl Drop for Program {
        fn drop(&mut self) {
            if let Some(m) = self.module.take() {
                // SAFETY: `fns` dies with `self`, and no call can be running,
                // since a call borrows the program.
                unsafe { m.free_memory() };
            }
        }
    }

    impl Program {
        /// Runs the list; `None` (nothing evaluated) if the inputs are
        /// shorter than the list reads, which the interpreter then reports
        /// as it always did.
        #[inline]
        pub fn run(&self, tape: &Tape, cx: &Ctx, v: &mut [f64], args: &mut [f64]) -> Option<Result<(), EvalError>> {
            if !self.reads_within([cx.y.len(), cx.d.len(), cx.pre.len(), cx.p.len()], v.len()) {
                return None;
            }
            let vp = v.as_mut_ptr();
            let mut env = Env {
                head: Head {
                    y: cx.y.as_ptr(),
                    d: cx.d.as_ptr(),
                    pre: cx.pre.as_ptr(),
                    p: cx.p.as_ptr(),
                    t: cx.t,
                    initial: if cx.initial { 1.0 } else { 0.0 },
                },
                tape,
                cx,
                v: vp,
                v_len: v.len(),
                args: args.as_mut_ptr(),
                args_len: args.len(),
                err: None,
                panic: None,
            };
            let e = (&mut env as *mut Env).cast::<u8>();
            for f in &self.fns {
                // SAFETY: the code was compiled from `tape` for this list;
                // it reads `y`, `d`, `pre` and `p` only below the lengths
                // checked above and `v` only below `need_v` (the tape's
                // length), and writes only the list's slots of `v`; the
                // shims it calls get `env`, which outlives the call.
                unsafe { f(e, vp) };
            }
            if let Some(p) = env.panic.take() {
                std::panic::resume_unwind(p);
            }
            Some(env.err.take().map_or(Ok(()), Err))
        }

        /// Whether inputs of these lengths (`y`, `d`, `pre`, `p`) and a `v`
        /// of `v_len` hold everything the code reads.
        #[inline]
        fn reads_within(&self, lens: [usize; 4], v_len: usize) -> bool {
            lens.iter().zip(&self.need).all(|(have, need)| have >= need) && v_len >= self.need_v
        }

        /// Runs a [`pure`](Self::pure) list with only the inputs the code
        /// reads: no evaluation context, no shims' state, nothing that can
        /// fail. False (nothing evaluated) for a list that is not pure or
        /// inputs shorter than it reads.
        #[inline]
        pub fn run_pure(&self, y: &[f64], d: &[f64], p: &[f64], t: f64, v: &mut [f64]) -> bool {
            // The right-hand side's `pre` is its `d` (as in `CompiledModel::rhs`).
            if !self.pure || !self.reads_within([y.len(), d.len(), d.len(), p.len()], v.len()) {
                return false;
            }
            let mut head = Head {
                y: y.as_ptr(),
                d: d.as_ptr(),
                pre: d.as_ptr(),
                p: p.as_ptr(),
                t,
                initial: 0.0,
            };
            let (e, vp) = ((&mut head as *mut Head).cast::<u8>(), v.as_mut_ptr());
            for f in &self.fns {
                // SAFETY: as in `run`, for the lengths checked here; the code
                // of a pure list reads only `head` of its environment, since
                // it calls no shim that takes the environment.
                unsafe { f(e, vp) };
            }
            true
        }
    }

    /// Tables and external calls: the interpreter's own evaluation of op `i`.
    extern "C" fn slow(env: *mut u8, i: u32) -> f64 {
        // SAFETY: the native code passes the `Env` that `Program::run` made
        // and is borrowing for the call; nothing else references it now.
        let env = unsafe { &mut *env.cast::<Env>() };
        if env.failed() {
            return f64::NAN;
        }
        // SAFETY: `v` and `args` are the caller's slices, which the native
        // code does not touch while this shim runs.
        let v = unsafe { std::slice::from_raw_parts(env.v, env.v_len) };
        // SAFETY: as above.
        let args = unsafe { std::slice::from_raw_parts_mut(env.args, env.args_len) };
        // A panic must not unwind through native frames: it is kept and
        // resumed by `Program::run`.
        match catch_unwind(AssertUnwindSafe(|| {
            tape::op_value(env.tape, i as usize, env.cx, v, args)
        })) {
            Ok(Ok(x)) => x,
            Ok(Err(e)) => {
                env.err = Some(e);
                f64::NAN
            }
            Err(p) => {
                env.panic = Some(p);
                f64::NAN
            }
        }
    }

    /// Table `t` at `(a, b)` (op `i`): the interpreter's own interpolation,
    /// called directly. A table whose data does not fit the parameter vector
    /// goes through [`slow`], which keeps the interpreter's panic for it.
    extern "C" fn table(env: *mut u8, i: u32, t: u32, a: f64, b: f64) -> f64 {
        // SAFETY: as in `slow`; this shim only reads through `env`.
        let e = unsafe { &*env.cast::<Env>() };
        if e.failed() {
            return f64::NAN;
        }
        let cx = e.cx;
        match cx.tables.get(t as usize) {
            Some(m) if crate::tables::fits(m, cx.p.len()) => {
                let b = if m.two_d { b } else { 0.0 };
                crate::tables::value(m, cx.p, a, b, cx.table_hints(t))
            }
            _ => slow(env, i),
        }
    }

    extern "C" fn pow(a: f64, b: f64) -> f64 {
        tape::pow(a, b)
    }

    /// The shim of a one-argument builtin.
    fn f1_fn(f: Builtin) -> extern "C" fn(f64) -> f64 {
        macro_rules! shims {
            ($($b:ident),*) => {
                match f {
                    $(Builtin::$b => {
                        extern "C" fn s(a: f64) -> f64 {
                            tape::f1(Builtin::$b, a)
                        }
                        s
                    })*
                }
            };
        }
        shims!(
            Exp, Log, Log10, Sqrt, Abs, Sign, Min, Max, Sin, Cos, Tan, Tanh, Sinh, Cosh, Atan, Atan2, Asin, Acos, Pow,
            Floor, Ceil
        )
    }

    /// The shim of a two-argument builtin.
    fn f2_fn(f: Builtin) -> extern "C" fn(f64, f64) -> f64 {
        macro_rules! shims {
            ($($b:ident),*) => {
                match f {
                    $(Builtin::$b => {
                        extern "C" fn s(a: f64, b: f64) -> f64 {
                            tape::f2(Builtin::$b, a, b)
                        }
                        s
                    })*
                }
            };
        }
        shims!(
            Exp, Log, Log10, Sqrt, Abs, Sign, Min, Max, Sin, Cos, Tan, Tanh, Sinh, Cosh, Atan, Atan2, Asin, Acos, Pow,
            Floor, Ceil
        )
    }

    /// Compiles `list`, or `None` (with a warning where that is unexpected)
    /// if the interpreter must run it.
    pub(crate) fn compile(tape: &Tape, list: &[u32]) -> Option<Program> {
        if list.is_empty() || list.len() > MAX_OPS || list.iter().any(|&i| i as usize >= tape.ops.len()) {
            return None;
        }
        // Cranelift reports errors as values, but a panic inside it must
        // not take the model down either: the interpreter can always run.
        match catch_unwind(AssertUnwindSafe(|| try_compile(tape, list))) {
            Ok(Ok(p)) => Some(p),
            Ok(Err(e)) => {
                tracing::warn!("JIT compilation failed, interpreting the tape: {e}");
                None
            }
            Err(_) => {
                tracing::warn!("JIT compilation panicked, interpreting the tape");
                None
            }
        }
    }

    fn try_compile(tape: &Tape, list: &[u32]) -> Result<Program, String> {
        let s = |e: &dyn std::fmt::Display| e.to_string();
        let mut flags = settings::builder();
        // Long-range calls (the shims are anywhere in the address space),
        // and no PIC, which cranelift-jit requires.
        flags.set("use_colocated_libcalls", "false").map_err(|e| s(&e))?;
        flags.set("is_pic", "false").map_err(|e| s(&e))?;
        flags.set("opt_level", "speed").map_err(|e| s(&e))?;
        // A long list spills many values: its frame may exceed a guard page.
        flags.set("enable_probestack", "true").map_err(|e| s(&e))?;
        flags.set("probestack_strategy", "inline").map_err(|e| s(&e))?;
        let isa = cranelift_native::builder()
            .map_err(|e| format!("host not supported: {e}"))?
            .finish(settings::Flags::new(flags))
            .map_err(|e| s(&e))?;
        let mut module = JITModule::new(JITBuilder::with_isa(isa, default_libcall_names()));
        let ptr = module.target_config().pointer_type();
        let mut sig = module.make_signature();
        sig.params.push(AbiParam::new(ptr));
        sig.params.push(AbiParam::new(ptr));
        let conv = module.isa().default_call_conv();
        let f64s = |n: usize, extra: Option<types::Type>| {
            let mut g = Signature::new(conv);
            if let Some(t) = extra {
                g.params.push(AbiParam::new(t));
            }
            for _ in 0..n {
                g.params.push(AbiParam::new(types::F64));
            }
            g.returns.push(AbiParam::new(types::F64));
            g
        };
        let mut sig_slow = Signature::new(conv);
        sig_slow.params.push(AbiParam::new(ptr));
        sig_slow.params.push(AbiParam::new(types::I32));
        sig_slow.returns.push(AbiParam::new(types::F64));
        let mut sig_table = sig_slow.clone();
        sig_table.params.push(AbiParam::new(types::I32));
        sig_table.params.push(AbiParam::new(types::F64));
        sig_table.params.push(AbiParam::new(types::F64));

        let mut ctx = module.make_context();
        let mut fbc = FunctionBuilderContext::new();
        let mut ids = Vec::new();
        // The value of each slot in the function being built, if it has one.
        let mut vals: Vec<Option<Value>> = vec![None; tape.ops.len()];
        let mut set: Vec<u32> = Vec::new();
        let mut need = [0usize; 4];
        for (ci, chunk) in list.chunks(CHUNK).enumerate() {
            let id = module
                .declare_function(&format!("tape{ci}"), Linkage::Local, &sig)
                .map_err(|e| s(&e))?;
            ctx.func.signature = sig.clone();
            ctx.func.name = UserFuncName::user(0, id.as_u32());
            {
                let mut b = FunctionBuilder::new(&mut ctx.func, &mut fbc);
                let block = b.create_block();
                b.append_block_params_for_function_params(block);
                b.switch_to_block(block);
                let env = b.block_params(block)[0];
                let vptr = b.block_params(block)[1];
                let mut em = Emitter {
                    sig1: b.import_signature(f64s(1, None)),
                    sig2: b.import_signature(f64s(2, None)),
                    sig_slow: b.import_signature(sig_slow.clone()),
                    sig_table: b.import_signature(sig_table.clone()),
                    b,
                    ptr,
                    env,
                    vptr,
                    bases: [None; 4],
                    initial: None,
                    vals: &mut vals,
                    set: &mut set,
                    need: &mut need,
                    tape,
                };
                for &i in chunk {
                    let x = em.op(i)?;
                    em.b.ins().store(MemFlagsData::trusted(), x, vptr, slot_offset(i)?);
                    em.vals[i as usize] = Some(x);
                    em.set.push(i);
                }
                em.b.ins().return_(&[]);
                em.b.seal_all_blocks();
                em.b.finalize(module.target_config());
            }
            module.define_function(id, &mut ctx).map_err(|e| format!("{e:?}"))?;
            module.clear_context(&mut ctx);
            for i in set.drain(..) {
                vals[i as usize] = None;
            }
            ids.push(id);
        }
        module.finalize_definitions().map_err(|e| s(&e))?;
        let fns = ids
            .iter()
            .map(|&id| {
                let code = module.get_finalized_function(id);
                // SAFETY: the function was built with the signature
                // `(pointer, pointer) -> ()` in the host's default calling
                // convention, which is `extern "C"`.
                unsafe { std::mem::transmute::<*const u8, NativeFn>(code) }
            })
            .collect();
        Ok(Program {
            fns,
            module: Some(module),
            need,
            need_v: tape.ops.len(),
            pure: list
                .iter()
                .all(|&i| !matches!(tape.ops[i as usize], Op::Table(..) | Op::Ext(..))),
        })
    }

    fn slot_offset(i: u32) -> Result<i32, String> {
        i32::try_from(i as u64 * 8).map_err(|_| "tape too long for 32-bit offsets".to_string())
    }

    struct Emitter<'b, 'f> {
        b: FunctionBuilder<'f>,
        ptr: types::Type,
        env: Value,
        vptr: Value,
        /// `y`, `d`, `pre`, `p`, loaded from `env` on first use.
        bases: [Option<Value>; 4],
        initial: Option<Value>,
        vals: &'b mut Vec<Option<Value>>,
        set: &'b mut Vec<u32>,
        need: &'b mut [usize; 4],
        tape: &'b Tape,
        sig1: SigRef,
        sig2: SigRef,
        sig_slow: SigRef,
        sig_table: SigRef,
    }

    impl Emitter<'_, '_> {
        /// The value of slot `s`: computed in this function, or loaded from
        /// `v` (a hoisted op, or one of an earlier chunk).
        fn val(&mut self, s: u32) -> Result<Value, String> {
            if let Some(x) = self.vals[s as usize] {
                return Ok(x);
            }
            let x = self
                .b
                .ins()
                .load(types::F64, MemFlagsData::trusted(), self.vptr, slot_offset(s)?);
            self.vals[s as usize] = Some(x);
            self.set.push(s);
            Ok(x)
        }

        fn input(&mut self, which: usize, k: u32) -> Result<Value, String> {
            let off = [
                offset_of!(Env, head.y),
                offset_of!(Env, head.d),
                offset_of!(Env, head.pre),
                offset_of!(Env, head.p),
            ][which];
            let base = match self.bases[which] {
                Some(b) => b,
                None => {
                    let b = self
                        .b
                        .ins()
                        .load(self.ptr, MemFlagsData::trusted(), self.env, off as i32);
                    self.bases[which] = Some(b);
                    b
                }
            };
            self.need[which] = self.need[which].max(k as usize + 1);
            Ok(self
                .b
                .ins()
                .load(types::F64, MemFlagsData::trusted(), base, slot_offset(k)?))
        }

        fn env_f64(&mut self, off: usize) -> Value {
            self.b
                .ins()
                .load(types::F64, MemFlagsData::trusted(), self.env, off as i32)
        }

        /// 1.0 or 0.0 from an `i8` condition.
        fn b2f(&mut self, c: Value) -> Value {
            let one = self.b.ins().f64const(1.0);
            let zero = self.b.ins().f64const(0.0);
            self.b.ins().select(c, one, zero)
        }

        /// `x != 0.0`, true for NaN as in Rust.
        fn truthy(&mut self, x: Value) -> Value {
            let zero = self.b.ins().f64const(0.0);
            self.b.ins().fcmp(FloatCC::NotEqual, x, zero)
        }

        fn call(&mut self, sig: SigRef, f: usize, args: &[Value]) -> Value {
            let callee = self.b.ins().iconst(self.ptr, f as i64);
            let inst = self.b.ins().call_indirect(sig, callee, args);
            self.b.inst_results(inst)[0]
        }

        fn op(&mut self, i: u32) -> Result<Value, String> {
            let op = self.tape.ops[i as usize];
            Ok(match op {
                Op::Const(k) => {
                    let c = *self.tape.consts.get(k as usize).ok_or("constant out of range")?;
                    self.b.ins().f64const(Ieee64::with_bits(c.to_bits()))
                }
                Op::Y(k) => self.input(0, k)?,
                Op::D(k) => self.input(1, k)?,
                Op::Pre(k) => self.input(2, k)?,
                Op::P(k) => self.input(3, k)?,
                Op::Time => self.env_f64(offset_of!(Env, head.t)),
                Op::Initial => match self.initial {
                    Some(x) => x,
                    None => {
                        let x = self.env_f64(offset_of!(Env, head.initial));
                        self.initial = Some(x);
                        x
                    }
                },
                Op::Neg(a) => {
                    let a = self.val(a)?;
                    self.b.ins().fneg(a)
                }
                Op::Not(a) => {
                    let a = self.val(a)?;
                    let zero = self.b.ins().f64const(0.0);
                    let c = self.b.ins().fcmp(FloatCC::Equal, a, zero);
                    self.b2f(c)
                }
                Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => {
                    let (a, b) = (self.val(a)?, self.val(b)?);
                    let ins = self.b.ins();
                    match op {
                        Op::Add(..) => ins.fadd(a, b),
                        Op::Sub(..) => ins.fsub(a, b),
                        Op::Mul(..) => ins.fmul(a, b),
                        _ => ins.fdiv(a, b),
                    }
                }
                // `tape::pow` squares by one multiplication: so does this,
                // for a constant exponent 2.
                Op::Pow(a, b)
                    if matches!(self.tape.ops.get(b as usize), Some(&Op::Const(k))
                        if self.tape.consts.get(k as usize).is_some_and(|&c| c == 2.0)) =>
                {
                    let a = self.val(a)?;
                    self.b.ins().fmul(a, a)
                }
                Op::Pow(a, b) => {
                    let (a, b) = (self.val(a)?, self.val(b)?);
                    self.call(self.sig2, pow as extern "C" fn(f64, f64) -> f64 as usize, &[a, b])
                }
                Op::Cmp(c, a, b) => {
                    let (a, b) = (self.val(a)?, self.val(b)?);
                    // Rust's float comparisons: ordered, except `!=`.
                    let cc = match c {
                        Cmp::Lt => FloatCC::LessThan,
                        Cmp::Le => FloatCC::LessThanOrEqual,
                        Cmp::Gt => FloatCC::GreaterThan,
                        Cmp::Ge => FloatCC::GreaterThanOrEqual,
                        Cmp::Eq => FloatCC::Equal,
                        Cmp::Ne => FloatCC::NotEqual,
                    };
                    let c = self.b.ins().fcmp(cc, a, b);
                    self.b2f(c)
                }
                Op::And(a, b) | Op::Or(a, b) => {
                    let (a, b) = (self.val(a)?, self.val(b)?);
                    let (ca, cb) = (self.truthy(a), self.truthy(b));
                    let c = if matches!(op, Op::And(..)) {
                        self.b.ins().band(ca, cb)
                    } else {
                        self.b.ins().bor(ca, cb)
                    };
                    self.b2f(c)
                }
                Op::Select(c, a, b) => {
                    let (c, a, b) = (self.val(c)?, self.val(a)?, self.val(b)?);
                    let c = self.truthy(c);
                    self.b.ins().select(c, a, b)
                }
                // IEEE-exact in hardware, as Rust's `abs` and `sqrt` are.
                Op::F1(Builtin::Abs, a) => {
                    let a = self.val(a)?;
                    self.b.ins().fabs(a)
                }
                Op::F1(Builtin::Sqrt, a) => {
                    let a = self.val(a)?;
                    self.b.ins().sqrt(a)
                }
                Op::F1(f, a) => {
                    let a = self.val(a)?;
                    self.call(self.sig1, f1_fn(f) as usize, &[a])
                }
                // `tape::min` and `tape::max`: `b` if it is strictly beyond
                // `a` or `a` is NaN, else `a`.
                Op::F2(f @ (Builtin::Min | Builtin::Max), a, b) => {
                    let (a, b) = (self.val(a)?, self.val(b)?);
                    let cc = if f == Builtin::Min {
                        FloatCC::LessThan
                    } else {
                        FloatCC::GreaterThan
                    };
                    let beyond = self.b.ins().fcmp(cc, b, a);
                    let nan = self.b.ins().fcmp(FloatCC::Unordered, a, a);
                    let take_b = self.b.ins().bor(beyond, nan);
                    self.b.ins().select(take_b, b, a)
                }
                Op::F2(f, a, b) => {
                    let (a, b) = (self.val(a)?, self.val(b)?);
                    self.call(self.sig2, f2_fn(f) as usize, &[a, b])
                }
                Op::Table(t, x, y) => {
                    // A 1-D table has no second operand (`u32::MAX`).
                    let x = self.val(x)?;
                    let y = if y == u32::MAX {
                        self.b.ins().f64const(0.0)
                    } else {
                        self.val(y)?
                    };
                    let idx = self.b.ins().iconst(types::I32, i as i64);
                    let t = self.b.ins().iconst(types::I32, t as i64);
                    self.call(
                        self.sig_table,
                        table as extern "C" fn(*mut u8, u32, u32, f64, f64) -> f64 as usize,
                        &[self.env, idx, t, x, y],
                    )
                }
                Op::Ext(..) => {
                    let idx = self.b.ins().iconst(types::I32, i as i64);
                    self.call(
                        self.sig_slow,
                        slow as extern "C" fn(*mut u8, u32) -> f64 as usize,
                        &[self.env, idx],
                    )
                }
            })
        }
    }
}

#[cfg(all(test, feature = "jit"))]
mod tests {
    use super::native;
    use crate::system::System;
    use crate::tape::{self, Builder, Cmp, Ctx, Op, Tape};
    use kirchhoff_analysis::testing::{dims, DaeBuilder};
    use kirchhoff_dae::{Builtin, Dimension, ExternalFunction, Extrapolation, FunctionRegistry, Interpolation};
    use std::sync::Arc;

    /// Values where IEEE semantics, `pow`'s special cases and the builtins'
    /// domains differ: signed zeros, NaNs of both signs (which of two NaN
    /// operands an op passes on must match too), infinities, integers, halves,
    /// subnormals, huge values and the integer-exponent limit of `pow`.
    const SPECIAL: [f64; 19] = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        2.0,
        -2.5,
        0.5,
        3.0,
        f64::NAN,
        -f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e308,
        5e-324,
        63.0,
        64.0,
        -64.0,
        0.7,
        -1e-300,
    ];

    fn ctx<'a>(y: &'a [f64], d: &'a [f64], p: &'a [f64], t: f64, initial: bool) -> Ctx<'a> {
        Ctx {
            t,
            y,
            d,
            pre: d,
            p,
            initial,
            tables: &[],
            hints: &[],
            ext: &[],
            ext_names: &[],
        }
    }

    /// Runs `list` with the interpreter and the native code from the same
    /// `v` and asserts every slot is bit-identical.
    fn assert_same(tape: &Tape, list: &[u32], cx: &Ctx, v0: &[f64], args: usize) -> Vec<f64> {
        let prog = native::compile(tape, list).expect("the host is supported");
        let (mut vi, mut vj) = (v0.to_vec(), v0.to_vec());
        let (mut ai, mut aj) = (vec![0.0; args], vec![0.0; args]);
        let ri = tape::eval_list(tape, list, cx, &mut vi, &mut ai);
        let rj = prog.run(tape, cx, &mut vj, &mut aj).expect("inputs long enough");
        assert_eq!(ri, rj);
        for (i, (a, b)) in vi.iter().zip(&vj).enumerate() {
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "slot {i} ({:?}): interpreter {a}, JIT {b}",
                tape.ops[i]
            );
        }
        vj
    }

    /// Every op kind and builtin on every pair of special values, in a list
    /// long enough to span several native functions.
    #[test]
    fn every_op_is_bit_identical_to_the_interpreter() {
        let mut b = Builder::new();
        let y: Vec<u32> = (0..SPECIAL.len() as u32).map(|k| b.load(Op::Y(k))).collect();
        let leaves = [
            b.load(Op::D(0)),
            b.load(Op::Pre(1)),
            b.load(Op::P(2)),
            b.load(Op::Time),
            b.load(Op::Initial),
            b.constant(f64::NAN),
            b.constant(-0.0),
            b.constant(1.5),
            // The exponent the native code squares for.
            b.constant(2.0),
        ];
        let mut ins = y.clone();
        ins.extend_from_slice(&leaves);
        for &a in &ins {
            b.push(Op::Neg(a));
            b.push(Op::Not(a));
            for f in Builtin::ALL {
                b.push(Op::F1(f, a));
            }
            for &c in &ins {
                for op in [
                    Op::Add(a, c),
                    Op::Sub(a, c),
                    Op::Mul(a, c),
                    Op::Div(a, c),
                    Op::Pow(a, c),
                    Op::And(a, c),
                    Op::Or(a, c),
                    Op::Select(a, c, y[2]),
                    Op::Select(c, y[3], a),
                ] {
                    b.push(op);
                }
                for cmp in [Cmp::Lt, Cmp::Le, Cmp::Gt, Cmp::Ge, Cmp::Eq, Cmp::Ne] {
                    b.push(Op::Cmp(cmp, a, c));
                }
                for f in Builtin::ALL {
                    b.push(Op::F2(f, a, c));
                }
            }
        }
        let tape = b.tape;
        let list: Vec<u32> = (0..tape.ops.len() as u32).collect();
        assert!(list.len() > 5 * 2000, "several native functions: {}", list.len());
        let d = [f64::NAN, -0.0];
        let p = [0.0, 0.0, f64::INFINITY];
        for (t, initial) in [(0.25, false), (f64::NAN, true)] {
            let cx = ctx(&SPECIAL, &d, &p, t, initial);
            assert_same(&tape, &list, &cx, &vec![0.0; tape.ops.len()], 0);
        }
    }

    /// A list that reads slots it does not compute (as `Hoist::rest` reads
    /// the hoisted ones) reads them from `v`.
    #[test]
    fn slots_outside_the_list_are_read_from_v() {
        let mut b = Builder::new();
        let p0 = b.load(Op::P(0));
        let y0 = b.load(Op::Y(0));
        let e = b.push(Op::F1(Builtin::Exp, p0));
        let s = b.push(Op::Add(e, y0));
        let tape = b.tape;
        let cx = ctx(&[0.5], &[], &[1.0], 0.0, false);
        let mut v0 = vec![f64::NAN; tape.ops.len()];
        v0[p0 as usize] = 1.0;
        v0[e as usize] = 3.25;
        let v = assert_same(&tape, &[y0, s], &cx, &v0, 0);
        assert_eq!(v[s as usize], 3.75);
    }

    /// `f(x, y) = x * sin(y) + x^2 / (1 + y^2)`; panics at `y = -500`.
    struct TestFn {
        dims: Vec<Dimension>,
    }

    impl ExternalFunction for TestFn {
        fn name(&self) -> &str {
            "testfn"
        }
        fn arg_dims(&self) -> &[Dimension] {
            &self.dims
        }
        fn result_dim(&self) -> Dimension {
            Dimension::NONE
        }
        fn eval(&self, a: &[f64]) -> f64 {
            assert!(a[1] != -500.0, "testfn: argument far out of range");
            a[0] * a[1].sin() + a[0] * a[0] / (1.0 + a[1] * a[1])
        }
        fn eval_grad(&self, a: &[f64], g: &mut [f64]) -> f64 {
            g[0] = 0.0;
            g[1] = 0.0;
            self.eval(a)
        }
    }

    /// A context on a compiled model's tables and externals.
    fn model_ctx<'a>(m: &'a crate::CompiledModel, t: f64, y: &'a [f64], d: &'a [f64], p: &'a [f64]) -> Ctx<'a> {
        Ctx {
            t,
            y,
            d,
            pre: d,
            p,
            initial: false,
            tables: &m.params.tables,
            hints: &[],
            ext: &m.ext,
            ext_names: &m.ext_names,
        }
    }

    struct Scratch {
        v: Vec<f64>,
        args: Vec<f64>,
    }

    fn model() -> crate::CompiledModel {
        let mut b = DaeBuilder::new("jit");
        b.table1(
            "lin",
            &[0.0, 1.0, 2.5, 4.0],
            &[1.0, 3.0, 2.0, 5.0],
            Interpolation::Linear,
            Extrapolation::Linear,
        );
        b.table1(
            "steps",
            &[0.0, 1.0, 2.0],
            &[0.0, 2.0, 1.0],
            Interpolation::Constant,
            Extrapolation::Hold,
        );
        b.table2(
            "map",
            &[0.0, 1.0, 3.0],
            &[-1.0, 0.0, 2.0],
            &[1.0, 2.0, 0.5, 3.0, 1.5, 2.5, 0.0, 4.0, 1.0],
            Extrapolation::Linear,
        );
        b.param("k", 0.7);
        b.param("n", 2.0);
        b.state("x", 0.4);
        b.state("w", 1.3);
        b.var("u");
        b.var("q");
        b.var("r");
        b.eq("u = lin(x + w) * steps(w) + sqrt(abs(x)) ^ n + max(x, w) - min(x, 0)");
        b.eq("q = map(x, w - 1) + testfn(u, x) + (if noEvent(x > w and w >= 0 or x == 0) then exp(-x) else log(abs(w) + 1))");
        b.eq("r = sign(x) * x ^ 3 + w ^ 0.5 + k ^ x + atan2(x, w) + floor(w) - ceil(x) + tanh(x) * cosh(w)");
        b.eq("der(x) = -q / (1 + x * x) + r * 1e-3");
        b.eq("der(w) = u - w * testfn(w, q) + sin(x) * cos(w) + tan(x) + sinh(x) - asin(x / 10) + acos(w / 10) + atan(x) + log10(1 + w * w)");
        let mut reg = FunctionRegistry::new();
        reg.register(Arc::new(TestFn { dims: dims(2) }));
        match crate::compile_dae(&b.build(), &reg) {
            Ok(m) => m,
            Err(d) => panic!("compile failed: {d:#?}"),
        }
    }

    /// The test model with its hoisted lists, default parameters, discrete
    /// values and an evaluation scratch.
    fn fixture() -> (crate::CompiledModel, crate::model::Hoist, Vec<f64>, Vec<f64>, Scratch) {
        let m = model();
        let h = m.hoist.clone().expect("hoisted");
        let p = m.default_params();
        let d = vec![0.0; m.n_discrete()];
        let ws = Scratch {
            v: vec![0.0; m.tape.ops.len()],
            args: vec![0.0; m.max_args],
        };
        (m, h, p, d, ws)
    }

    /// The right-hand side's list of a model with tables, an external,
    /// selects, comparisons and builtins, at ordinary and special states.
    #[test]
    fn a_models_rest_list_is_bit_identical() {
        let (m, h, p, d, mut ws) = fixture();
        let states: Vec<[f64; 2]> = vec![
            [0.4, 1.3],
            [2.2, 2.7],
            [-0.7, 0.35],
            [0.0, -0.0],
            [f64::NAN, 1.0],
            [1.0, f64::INFINITY],
            [5.0, 5.0],
        ];
        for y in states {
            let cx = model_ctx(&m, 0.3, &y, &d, &p);
            // The hoisted slots, as `ensure_hoisted` leaves them.
            tape::eval(&m.tape, 0, m.main_end as usize, &cx, &mut ws.v, &mut ws.args).unwrap();
            let mut v0 = ws.v.clone();
            for &i in &h.rest {
                v0[i as usize] = f64::NAN;
            }
            assert_same(&m.tape, &h.rest, &cx, &v0, m.max_args);
            assert_same(&m.tape, &h.root_rest, &cx, &v0, m.max_args);
        }
        // Through the model, both ways.
        let y = [0.4, 1.3];
        let mut out = [[0.0; 2]; 2];
        let mut res = Vec::new();
        for (k, on) in [false, true].into_iter().enumerate() {
            super::set_jit(on);
            res.push(m.rhs(0.3, &y, &d, &p, &mut m.workspace(), &mut out[k]));
        }
        super::set_jit(true);
        assert_eq!(res[0], res[1]);
        assert_eq!(out[0].map(f64::to_bits), out[1].map(f64::to_bits));
    }

    /// A table whose data lies beyond the parameter vector is not read by
    /// the direct table shim: it panics as the interpreter does, and the
    /// panic reaches the caller.
    #[test]
    fn a_table_outside_the_parameters_panics_as_in_the_interpreter() {
        let (m, h, p, d, mut ws) = fixture();
        // The scalar parameters stay (the list's own loads need them); the
        // table data after them is cut off.
        let first_table = m.params.tables.iter().map(|t| t.x_off as usize).min().unwrap();
        let short = &p[..first_table];
        let y = [0.4, 1.3];
        let cx = model_ctx(&m, 0.3, &y, &d, short);
        assert!(m.params.tables.iter().all(|t| !crate::tables::fits(t, short.len())));
        let prog = native::compile(&m.tape, &h.rest).unwrap();
        let (mut v, mut args) = (ws.v.clone(), ws.args.clone());
        let native = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            prog.run(&m.tape, &cx, &mut v, &mut args)
        }));
        let interpreted = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            tape::eval_list(&m.tape, &h.rest, &cx, &mut ws.v, &mut ws.args)
        }));
        assert!(native.is_err() && interpreted.is_err());
    }

    /// An unbound external gives the interpreter's error, and a panic in an
    /// external reaches the caller as a panic.
    #[test]
    fn errors_and_panics_of_externals_are_the_interpreters() {
        let (m, h, p, d, mut ws) = fixture();
        let y = [-500.0, 1.0];
        let cx = model_ctx(&m, 0.3, &y, &d, &p);
        let prog = native::compile(&m.tape, &h.rest).unwrap();
        let mut v = ws.v.clone();
        let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            prog.run(&m.tape, &cx, &mut v, &mut ws.args)
        }));
        let msg = caught.expect_err("the external panics");
        assert!(
            msg.downcast_ref::<String>()
                .is_some_and(|s| s.contains("far out of range"))
                || msg
                    .downcast_ref::<&str>()
                    .is_some_and(|s| s.contains("far out of range"))
        );

        let unbound = vec![None; m.ext.len()];
        let y = [0.4, 1.3];
        let cx = Ctx {
            y: &y,
            ext: &unbound,
            ..cx
        };
        let want = tape::eval_list(&m.tape, &h.rest, &cx, &mut ws.v.clone(), &mut ws.args.clone()).unwrap_err();
        let got = prog.run(&m.tape, &cx, &mut ws.v, &mut ws.args).unwrap().unwrap_err();
        assert_eq!(want, got);
    }

    /// Compile time and evaluation time of a large model (`cargo test -p
    /// kirchhoff-codegen --lib -- --ignored --nocapture large`).
    #[test]
    #[ignore = "a measurement, not a check"]
    fn large_chain_compile_time() {
        let n = std::env::var("CHAIN_N")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(10_000);
        let m = crate::compile_dae(&kirchhoff_analysis::testing::thermal_chain(n), &FunctionRegistry::new()).unwrap();
        let h = m.hoist.clone().expect("hoisted");
        let t = std::time::Instant::now();
        let prog = native::compile(&m.tape, &h.rest).expect("compiles");
        let compile = t.elapsed();
        let p = m.default_params();
        let (mut y, mut d) = (vec![0.0; m.n()], vec![0.0; m.n_discrete()]);
        m.start(&p, &mut y, &mut d);
        let cx = model_ctx(&m, 0.0, &y, &d, &p);
        let mut v = vec![0.0; m.tape.ops.len()];
        tape::eval(&m.tape, 0, m.main_end as usize, &cx, &mut v, &mut []).unwrap();
        let reps = 200;
        let t = std::time::Instant::now();
        for _ in 0..reps {
            tape::eval_list(&m.tape, &h.rest, &cx, &mut v, &mut []).unwrap();
        }
        let interp = t.elapsed() / reps;
        let t = std::time::Instant::now();
        for _ in 0..reps {
            prog.run(&m.tape, &cx, &mut v, &mut []).unwrap().unwrap();
        }
        let native = t.elapsed() / reps;
        println!(
            "chain of {n}: rest list {} ops of a tape of {}; JIT compile {:.1} ms; one evaluation: interpreter {:.1} us, JIT {:.1} us",
            h.rest.len(),
            m.tape.ops.len(),
            compile.as_secs_f64() * 1e3,
            interp.as_secs_f64() * 1e6,
            native.as_secs_f64() * 1e6
        );
    }
}
