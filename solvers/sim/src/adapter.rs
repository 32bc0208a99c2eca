//! The diffsol view of a [`System`]: `M y' = f(t, y)` with the discrete
//! values `d` and parameters `p` held here and fixed during one integration
//! segment.
//!
//! diffsol's operator traits take `&self` and cannot fail, so the model's
//! workspace sits in a `RefCell`, evaluation errors are parked in `err` (and
//! the output is poisoned with NaN so that the step fails), and the event
//! loop in [`crate::sim`] reads them back.

#![allow(clippy::needless_range_loop)]

use std::cell::{Cell, RefCell};

use diffsol::{
    ConstantOp, FaerContext, FaerSparseMat, FaerVec, LaError, LinearOp, Matrix, MatrixCommon, NonLinearOp,
    NonLinearOpJacobian, OdeEquations, OdeEquationsRef, Op, UnitCallable, Vector, VectorCommon,
};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::sparse::linalg::lu::{factorize_symbolic_lu, LuRef, NumericLu, SymbolicLu};
use faer::sparse::{Pair, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par};
use kirchhoff_codegen::{EvalError, System};

use crate::refactor::Refactor;

pub(crate) type T = f64;
pub(crate) type V = FaerVec<f64>;
pub(crate) type M = FaerSparseMat<f64>;
pub(crate) type C = FaerContext;

/// Evaluation counters, kept in `Cell`s because diffsol calls through `&self`.
#[derive(Default)]
pub(crate) struct Counters {
    pub rhs: Cell<usize>,
    pub jac: Cell<usize>,
}

pub(crate) struct Adapter<'m, S: System> {
    pub model: &'m S,
    pub n: usize,
    /// Written only by [`Adapter::set_params`], which keeps the workspace pinned to it.
    p: Vec<f64>,
    pub d: RefCell<Vec<f64>>,
    pub ws: RefCell<S::Workspace>,
    /// The first evaluation error since the last [`Adapter::take_error`].
    pub err: RefCell<Option<EvalError>>,
    pub counters: Counters,
    /// Initial value handed to diffsol when a state object is created; the
    /// event loop overwrites the state right after, so this is only a shape.
    pub y0: RefCell<Vec<f64>>,
    ctx: C,
    jac_sparsity: SymbolicSparseColMat<usize>,
    /// Position in diffsol's matrix of each entry of the model's pattern, or
    /// `None` if the two orders agree (the usual case: both sorted CSC).
    jac_perm: Option<Vec<usize>>,
    jac_vals: RefCell<Vec<f64>>,
    mass_sparsity: SymbolicSparseColMat<usize>,
    mass_diag: Vec<f64>,
}

/// Builds a faer pattern from the model's CSC pattern and the map from model
/// entries to faer entries.
fn faer_pattern(
    pat: &kirchhoff_codegen::CscPattern,
) -> Result<(SymbolicSparseColMat<usize>, Option<Vec<usize>>), String> {
    let n = pat.n;
    if pat.col_ptr.len() != n + 1 || *pat.col_ptr.last().unwrap_or(&0) != pat.row_idx.len() {
        return Err(format!(
            "malformed Jacobian pattern (n = {n}, col_ptr.len() = {})",
            pat.col_ptr.len()
        ));
    }
    let mut pairs = Vec::with_capacity(pat.nnz());
    for j in 0..n {
        for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
            let i = pat.row_idx[k];
            if i >= n {
                return Err(format!("Jacobian pattern row {i} out of range (n = {n})"));
            }
            pairs.push(Pair::new(i, j));
        }
    }
    let (sym, _) = SymbolicSparseColMat::try_new_from_indices(n, n, &pairs).map_err(|e| format!("{e:?}"))?;
    // Locate every model entry in faer's (sorted, deduplicated) order.
    let cp = sym.col_ptr();
    let ri = sym.row_idx();
    let mut perm = Vec::with_capacity(pairs.len());
    for j in 0..n {
        for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
            let i = pat.row_idx[k];
            let pos = (cp[j]..cp[j + 1]).find(|&q| ri[q] == i).ok_or("pattern entry lost")?;
            perm.push(pos);
        }
    }
    let identity = perm.len() == ri.len() && perm.iter().enumerate().all(|(a, &b)| a == b);
    Ok((sym, if identity { None } else { Some(perm) }))
}

impl<'m, S: System> Adapter<'m, S> {
    pub fn new(model: &'m S, p: Vec<f64>, d: Vec<f64>) -> Result<Self, String> {
        let n = model.n();
        let (jac_sparsity, jac_perm) = faer_pattern(model.jacobian_pattern())?;
        let diag: Vec<Pair<usize, usize>> = (0..n).map(|i| Pair::new(i, i)).collect();
        let (mass_sparsity, _) =
            SymbolicSparseColMat::try_new_from_indices(n, n, &diag).map_err(|e| format!("{e:?}"))?;
        let mass_diag = model
            .differential()
            .iter()
            .map(|&b| if b { 1.0 } else { 0.0 })
            .collect();
        let ws = pinned_workspace(model, &p);
        Ok(Self {
            model,
            n,
            p,
            d: RefCell::new(d),
            ws: RefCell::new(ws),
            err: RefCell::new(None),
            counters: Counters::default(),
            y0: RefCell::new(vec![0.0; n]),
            ctx: FaerContext::default(),
            jac_vals: RefCell::new(vec![0.0; model.jacobian_pattern().nnz()]),
            jac_sparsity,
            jac_perm,
            mass_sparsity,
            mass_diag,
        })
    }

    /// Replaces the parameters, renewing the workspace's promise that every
    /// evaluation gets them ([`System::pin_params`]). Nothing else may write
    /// `p`.
    pub fn set_params(&mut self, p: &[f64]) {
        self.p.clear();
        self.p.extend_from_slice(p);
        self.model.pin_params(self.ws.get_mut(), Some(&self.p));
    }

    pub fn p(&self) -> &[f64] {
        &self.p
    }

    /// A fresh workspace (after a panic left the old one in an unknown
    /// state), pinned to the current parameters.
    pub fn reset_workspace(&mut self) {
        self.ws = RefCell::new(pinned_workspace(self.model, &self.p));
    }

    pub fn has_mass(&self) -> bool {
        self.mass_diag.contains(&0.0)
    }

    pub fn take_error(&self) -> Option<EvalError> {
        self.err.borrow_mut().take()
    }

    /// Keeps the first error and poisons `out`, so the solver rejects the
    /// step. Out of line: the per-evaluation path stays short.
    #[cold]
    #[inline(never)]
    fn fail(&self, e: EvalError, out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = f64::NAN);
        self.park(e);
    }

    fn park(&self, e: EvalError) {
        let mut slot = self.err.borrow_mut();
        if slot.is_none() {
            *slot = Some(e);
        }
    }

    /// `out = f(t, y)` with the current `d`, `p`; NaN-poisoned on error.
    #[inline]
    pub fn eval_rhs(&self, t: f64, y: &[f64], out: &mut [f64]) {
        self.counters.rhs.set(self.counters.rhs.get() + 1);
        let d = self.d.borrow();
        let r = self.model.rhs(t, y, &d, &self.p, &mut self.ws.borrow_mut(), out);
        if let Err(e) = r {
            self.fail(e, out);
        }
    }

    /// Jacobian values in the model's pattern order.
    pub fn eval_jac(&self, t: f64, y: &[f64], vals: &mut [f64]) {
        self.counters.jac.set(self.counters.jac.get() + 1);
        let d = self.d.borrow();
        let r = self.model.jacobian(t, y, &d, &self.p, &mut self.ws.borrow_mut(), vals);
        if let Err(e) = r {
            self.fail(e, vals);
        }
    }

    pub fn eval_roots(&self, t: f64, y: &[f64], out: &mut [f64]) {
        let d = self.d.borrow();
        let r = self.model.roots(t, y, &d, &self.p, &mut self.ws.borrow_mut(), out);
        if let Err(e) = r {
            self.fail(e, out);
        }
    }
}

/// A fresh workspace of `model`, pinned to the parameters `p`.
fn pinned_workspace<S: System>(model: &S, p: &[f64]) -> S::Workspace {
    let mut ws = model.workspace();
    model.pin_params(&mut ws, Some(p));
    ws
}

#[inline]
fn sl(v: &V) -> &[f64] {
    v.inner().col_as_slice(0)
}
#[inline]
fn sl_mut(v: &mut V) -> &mut [f64] {
    v.inner_mut().col_as_slice_mut(0)
}

macro_rules! impl_op {
    ($t:ty, $nout:expr) => {
        impl<S: System> Op for $t {
            type T = T;
            type V = V;
            type M = M;
            type C = C;
            fn context(&self) -> &C {
                &self.a.ctx
            }
            fn nstates(&self) -> usize {
                self.a.n
            }
            #[allow(clippy::redundant_closure_call)]
            fn nout(&self) -> usize {
                ($nout)(self.a)
            }
            fn nparams(&self) -> usize {
                0
            }
        }
    };
}

pub(crate) struct Rhs<'a, 'm, S: System> {
    a: &'a Adapter<'m, S>,
}
pub(crate) struct Mass<'a, 'm, S: System> {
    a: &'a Adapter<'m, S>,
}
pub(crate) struct Root<'a, 'm, S: System> {
    a: &'a Adapter<'m, S>,
}
pub(crate) struct Init<'a, 'm, S: System> {
    a: &'a Adapter<'m, S>,
}

impl_op!(Rhs<'_, '_, S>, |a: &Adapter<S>| a.n);
impl_op!(Mass<'_, '_, S>, |a: &Adapter<S>| a.n);
impl_op!(Init<'_, '_, S>, |a: &Adapter<S>| a.n);
impl_op!(Root<'_, '_, S>, |a: &Adapter<S>| a.model.n_roots());

impl<S: System> NonLinearOp for Rhs<'_, '_, S> {
    fn call_inplace(&self, x: &V, t: T, y: &mut V) {
        self.a.eval_rhs(t, sl(x), sl_mut(y));
    }
}

impl<S: System> NonLinearOpJacobian for Rhs<'_, '_, S> {
    fn jac_mul_inplace(&self, x: &V, t: T, v: &V, y: &mut V) {
        let mut vals = self.a.jac_vals.borrow_mut();
        self.a.eval_jac(t, sl(x), &mut vals);
        let pat = self.a.model.jacobian_pattern();
        let (v, y) = (sl(v), sl_mut(y));
        y.iter_mut().for_each(|e| *e = 0.0);
        for j in 0..pat.n {
            let vj = v[j];
            for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
                y[pat.row_idx[k]] += vals[k] * vj;
            }
        }
    }

    fn jacobian_sparsity(&self) -> Option<<M as Matrix>::Sparsity> {
        Some(self.a.jac_sparsity.clone())
    }

    fn jacobian_inplace(&self, x: &V, t: T, y: &mut M) {
        let data = &mut y.inner_mut()[0];
        match &self.a.jac_perm {
            None => {
                let dst = data.val_mut();
                if dst.len() == self.a.jac_vals.borrow().len() {
                    self.a.eval_jac(t, sl(x), dst);
                    return;
                }
                // A matrix with some other pattern: fall back to scattering.
                let mut vals = self.a.jac_vals.borrow_mut();
                self.a.eval_jac(t, sl(x), &mut vals);
                scatter(self.a.model.jacobian_pattern(), &vals, data);
            }
            Some(perm) => {
                let mut vals = self.a.jac_vals.borrow_mut();
                self.a.eval_jac(t, sl(x), &mut vals);
                let dst = data.val_mut();
                if dst.len() == self.a.jac_sparsity.row_idx().len() {
                    dst.iter_mut().for_each(|e| *e = 0.0);
                    for (k, &q) in perm.iter().enumerate() {
                        dst[q] += vals[k];
                    }
                } else {
                    scatter(self.a.model.jacobian_pattern(), &vals, data);
                }
            }
        }
    }
}

/// Writes model-pattern values into a faer matrix of a different pattern
/// (entries missing from the destination are dropped, which only happens if
/// diffsol hands over a matrix that is not ours).
fn scatter(pat: &kirchhoff_codegen::CscPattern, vals: &[f64], m: &mut faer::sparse::SparseColMat<usize, f64>) {
    let (sym, dst) = m.parts_mut();
    let cp = sym.col_ptr();
    let ri = sym.row_idx();
    dst.iter_mut().for_each(|e| *e = 0.0);
    for j in 0..pat.n.min(sym.ncols()) {
        for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
            let i = pat.row_idx[k];
            if let Some(q) = (cp[j]..cp[j + 1]).find(|&q| ri[q] == i) {
                dst[q] += vals[k];
            }
        }
    }
}

impl<S: System> LinearOp for Mass<'_, '_, S> {
    fn gemv_inplace(&self, x: &V, _t: T, beta: T, y: &mut V) {
        let (x, y) = (sl(x), sl_mut(y));
        for ((yi, xi), mi) in y.iter_mut().zip(x).zip(&self.a.mass_diag) {
            *yi = mi * xi + beta * *yi;
        }
    }

    fn sparsity(&self) -> Option<<M as Matrix>::Sparsity> {
        Some(self.a.mass_sparsity.clone())
    }

    fn matrix_inplace(&self, _t: T, y: &mut M) {
        let data = &mut y.inner_mut()[0];
        let (sym, dst) = data.parts_mut();
        if dst.len() == self.a.n && sym.row_idx().iter().enumerate().all(|(k, &i)| i == k) {
            dst.copy_from_slice(&self.a.mass_diag);
        } else {
            let cp = sym.col_ptr();
            let ri = sym.row_idx();
            for j in 0..sym.ncols() {
                for q in cp[j]..cp[j + 1] {
                    dst[q] = if ri[q] == j { self.a.mass_diag[j] } else { 0.0 };
                }
            }
        }
    }
}

impl<S: System> NonLinearOp for Root<'_, '_, S> {
    fn call_inplace(&self, x: &V, t: T, y: &mut V) {
        self.a.eval_roots(t, sl(x), sl_mut(y));
    }
}

impl<S: System> ConstantOp for Init<'_, '_, S> {
    fn call_inplace(&self, _t: T, y: &mut V) {
        sl_mut(y).copy_from_slice(&self.a.y0.borrow());
    }
}

impl<S: System> Op for Adapter<'_, S> {
    type T = T;
    type V = V;
    type M = M;
    type C = C;
    fn context(&self) -> &C {
        &self.ctx
    }
    fn nstates(&self) -> usize {
        self.n
    }
    fn nout(&self) -> usize {
        self.n
    }
    fn nparams(&self) -> usize {
        0
    }
}

impl<'a, 'm, S: System> OdeEquationsRef<'a> for Adapter<'m, S> {
    type Mass = Mass<'a, 'm, S>;
    type Rhs = Rhs<'a, 'm, S>;
    type Root = Root<'a, 'm, S>;
    type Init = Init<'a, 'm, S>;
    type Out = UnitCallable<M>;
    type Reset = UnitCallable<M>;
}

impl<'m, S: System> OdeEquations for Adapter<'m, S> {
    fn rhs(&self) -> Rhs<'_, 'm, S> {
        Rhs { a: self }
    }
    fn mass(&self) -> Option<Mass<'_, 'm, S>> {
        if self.has_mass() {
            Some(Mass { a: self })
        } else {
            None
        }
    }
    fn root(&self) -> Option<Root<'_, 'm, S>> {
        if self.model.n_roots() > 0 {
            Some(Root { a: self })
        } else {
            None
        }
    }
    fn out(&self) -> Option<UnitCallable<M>> {
        None
    }
    fn init(&self) -> Init<'_, 'm, S> {
        Init { a: self }
    }
    fn set_params(&mut self, _p: &V) {
        // Parameters live in `self.p` and are set by the simulator directly;
        // diffsol sees a parameter-free problem.
    }
    fn get_params(&self, _p: &mut V) {}
}

/// Keeps the `Vector` import used (trait methods on `V` above need it).
#[allow(dead_code)]
fn _uses_vector(v: &V) -> usize {
    v.len()
}

/// `x` as the column-major `n x 1` right-hand side of a factorised
/// `nrows x ncols` matrix, or the shape mismatch as an error.
fn rhs_column(x: &mut V, nrows: usize, ncols: usize) -> Result<MatMut<'_, f64>, LaError> {
    let x = x.inner_mut();
    let n = x.nrows();
    if x.ncols() != 1 || n != nrows {
        return Err(LaError::Other(format!(
            "right-hand side is {n} x {}, matrix is {nrows} x {ncols}",
            x.ncols()
        )));
    }
    Ok(MatMut::from_column_major_slice_mut(x.col_as_slice_mut(0), n, 1))
}

/// Sparse LU of the iteration matrix for diffsol's Newton solves.
///
/// faer chooses the fill-reducing column order (once, in `set_sparsity`) and
/// the row pivots (at the first factorisation, and again whenever the kept
/// pivots stop being acceptable); [`Refactor`] then refactorises on that
/// pivot sequence and solves, without faer's per-call pivot search and fill
/// analysis (see [`crate::refactor`] for the measured reason). If even fresh
/// pivots fail its tolerance (a NaN-poisoned matrix, or one so ill-conditioned
/// that faer's own choice is below it), faer's factors solve instead.
///
/// faer's solve is called with the right-hand side as a column-major `n x 1`
/// matrix: diffsol's `FaerSparseLU` hands it a one-column matrix with column
/// stride 0, which sends faer's row permutations down a per-row copy path
/// that cost more than both triangular solves together.
#[derive(Default)]
pub(crate) struct SparseLu {
    lu: Option<SparseLuState>,
}

struct SparseLuState {
    a: M,
    symbolic: SymbolicLu<usize>,
    numeric: NumericLu<usize, f64>,
    factor_scratch: MemBuffer,
    solve_scratch: RefCell<MemBuffer>,
    /// The refactorisation on faer's last pivots, once there are any.
    refactor: Option<Refactor>,
    /// Whether `refactor` holds the current factors (else `numeric` does).
    own: bool,
    /// Scratch vector for `refactor`'s solves.
    work: RefCell<Vec<f64>>,
    /// Factorisations that pivoted afresh with faer (for tests).
    repivots: usize,
}

impl SparseLuState {
    /// faer's factorisation with pivoting, then a refactorisation on its pivots.
    fn pivot(&mut self) {
        let a = self.a.inner()[0].as_ref();
        // As in diffsol's `FaerSparseLU`: a failed factorisation panics, and
        // the simulator reports the caught panic as an error (sim::E009).
        self.symbolic
            .factorize_numeric_lu(
                &mut self.numeric,
                a,
                Par::Seq,
                MemStack::new(&mut self.factor_scratch),
                Default::default(),
            )
            .expect("Failed to factorise matrix");
        self.repivots += 1;
        let f = LuRef::new_unchecked(&self.symbolic, &self.numeric);
        let (p, _) = f.row_perm().arrays();
        let (q, _) = f.col_perm().arrays();
        let sym = a.symbolic();
        let mut r = Refactor::new(sym.col_ptr(), sym.row_idx(), p, q);
        self.own = r.factor(a.val());
        self.refactor = Some(r);
    }
}

impl SparseLu {
    fn solve_impl(&self, x: &mut V, transpose: bool) -> Result<(), LaError> {
        let Some(lu) = self.lu.as_ref() else {
            return Err(LaError::Other("LU not initialised".into()));
        };
        let rhs = rhs_column(x, lu.a.nrows(), lu.a.ncols())?;
        if let (true, Some(r)) = (lu.own, lu.refactor.as_ref()) {
            let x = rhs
                .col_mut(0)
                .try_as_col_major_mut()
                .expect("a contiguous column")
                .as_slice_mut();
            let mut c = lu.work.borrow_mut();
            if transpose {
                r.solve_transpose(x, &mut c);
            } else {
                r.solve(x, &mut c);
            }
            return Ok(());
        }
        let f = LuRef::new_unchecked(&lu.symbolic, &lu.numeric);
        let mut scratch = lu.solve_scratch.borrow_mut();
        let stack = MemStack::new(&mut scratch);
        if transpose {
            f.solve_transpose_in_place_with_conj(Conj::No, rhs, Par::Seq, stack);
        } else {
            f.solve_in_place_with_conj(Conj::No, rhs, Par::Seq, stack);
        }
        Ok(())
    }

    /// How many factorisations pivoted afresh (the rest kept the pivots).
    #[cfg(test)]
    fn repivots(&self) -> usize {
        self.lu.as_ref().map_or(0, |l| l.repivots)
    }
}

impl diffsol_la::LinearSolver<M> for SparseLu {
    fn set_linearisation<L: diffsol_la::LinearOp<T = T, V = V, M = M, C = C>>(&mut self, op: &L) {
        let lu = self.lu.as_mut().expect("set_sparsity before set_linearisation");
        op.matrix_inplace(&mut lu.a);
        if let Some(r) = lu.refactor.as_mut() {
            if r.factor(lu.a.inner()[0].val()) {
                lu.own = true;
                return;
            }
        }
        lu.pivot();
    }

    fn set_sparsity<L: diffsol_la::LinearOp<T = T, V = V, M = M, C = C>>(&mut self, op: &L) {
        let a = M::new_from_sparsity(op.nrows(), op.ncols(), op.sparsity(), *op.context());
        let symbolic =
            factorize_symbolic_lu(a.inner()[0].symbolic(), Default::default()).expect("Failed to create symbolic LU");
        let factor_scratch = MemBuffer::new(symbolic.factorize_numeric_lu_scratch::<f64>(Par::Seq, Default::default()));
        let solve_scratch = RefCell::new(MemBuffer::new(StackReq::any_of(&[
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
            symbolic.solve_transpose_in_place_scratch::<f64>(1, Par::Seq),
        ])));
        let n = op.nrows();
        self.lu = Some(SparseLuState {
            a,
            symbolic,
            numeric: NumericLu::new(),
            factor_scratch,
            solve_scratch,
            refactor: None,
            own: false,
            work: RefCell::new(vec![0.0; n]),
            repivots: 0,
        });
    }

    fn solve_in_place(&self, x: &mut V) -> Result<(), LaError> {
        self.solve_impl(x, false)
    }

    fn solve_transpose_in_place(&self, x: &mut V) -> Result<(), LaError> {
        self.solve_impl(x, true)
    }
}

/// Dense LU of the iteration matrix: diffsol keeps writing the sparse matrix
/// `M`, and each factorisation scatters its values into a preallocated dense
/// matrix and factors that with faer's partial-pivoting LU. For mid-sized
/// systems whose sparse factors fill in, this is cheaper than the sparse LU
/// (see [`crate::types::LinearSolverChoice`] for the measured crossover).
/// Nothing is allocated after `set_sparsity`.
#[derive(Default)]
pub(crate) struct DenseLu {
    lu: Option<DenseLuState>,
}

struct DenseLuState {
    a: M,
    /// The packed factors: `L` (unit diagonal) below, `U` on and above the diagonal.
    lu: faer::Mat<f64>,
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    factor_scratch: MemBuffer,
    solve_scratch: RefCell<MemBuffer>,
}

impl DenseLu {
    fn solve_impl(&self, x: &mut V, transpose: bool) -> Result<(), LaError> {
        use faer::linalg::lu::partial_pivoting::solve;
        let Some(lu) = self.lu.as_ref() else {
            return Err(LaError::Other("LU not initialised".into()));
        };
        let rhs = rhs_column(x, lu.lu.nrows(), lu.lu.ncols())?;
        let n = rhs.nrows();
        let perm = faer::perm::PermRef::new_checked(&lu.perm, &lu.perm_inv, n);
        let mut scratch = lu.solve_scratch.borrow_mut();
        let stack = MemStack::new(&mut scratch);
        let f = lu.lu.as_ref();
        if transpose {
            solve::solve_transpose_in_place_with_conj(f, f, perm, Conj::No, rhs, Par::Seq, stack);
        } else {
            solve::solve_in_place_with_conj(f, f, perm, Conj::No, rhs, Par::Seq, stack);
        }
        Ok(())
    }
}

impl diffsol_la::LinearSolver<M> for DenseLu {
    fn set_linearisation<L: diffsol_la::LinearOp<T = T, V = V, M = M, C = C>>(&mut self, op: &L) {
        use faer::linalg::lu::partial_pivoting::factor;
        let st = self.lu.as_mut().expect("set_sparsity before set_linearisation");
        op.matrix_inplace(&mut st.a);
        // The whole matrix is cleared because the factors of the last call
        // fill entries outside the pattern.
        st.lu.fill(0.0);
        let sp = st.a.inner()[0].as_ref();
        let (cp, ri, vals) = (sp.symbolic().col_ptr(), sp.symbolic().row_idx(), sp.val());
        for j in 0..st.lu.ncols() {
            let col = st.lu.col_as_slice_mut(j);
            for q in cp[j]..cp[j + 1] {
                col[ri[q]] += vals[q];
            }
        }
        factor::lu_in_place(
            st.lu.as_mut(),
            &mut st.perm,
            &mut st.perm_inv,
            Par::Seq,
            MemStack::new(&mut st.factor_scratch),
            Default::default(),
        );
        // Partial pivoting reports no failure; an exactly zero pivot is the
        // singular matrix the sparse LU rejects, and it panics the same way
        // (sim::E009). Non-finite values go through, as with the sparse LU,
        // so that a NaN-poisoned evaluation fails the step instead.
        let n = st.lu.nrows();
        if (0..n).any(|i| st.lu[(i, i)] == 0.0) {
            panic!("Failed to factorise matrix");
        }
    }

    fn set_sparsity<L: diffsol_la::LinearOp<T = T, V = V, M = M, C = C>>(&mut self, op: &L) {
        use faer::linalg::lu::partial_pivoting::{factor, solve};
        let n = op.nrows();
        let a = M::new_from_sparsity(n, op.ncols(), op.sparsity(), *op.context());
        let factor_scratch = MemBuffer::new(factor::lu_in_place_scratch::<usize, f64>(
            n,
            n,
            Par::Seq,
            Default::default(),
        ));
        let solve_scratch = RefCell::new(MemBuffer::new(StackReq::any_of(&[
            solve::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq),
            solve::solve_transpose_in_place_scratch::<usize, f64>(n, 1, Par::Seq),
        ])));
        self.lu = Some(DenseLuState {
            a,
            lu: faer::Mat::zeros(n, n),
            perm: vec![0; n],
            perm_inv: vec![0; n],
            factor_scratch,
            solve_scratch,
        });
    }

    fn solve_in_place(&self, x: &mut V) -> Result<(), LaError> {
        self.solve_impl(x, false)
    }

    fn solve_transpose_in_place(&self, x: &mut V) -> Result<(), LaError> {
        self.solve_impl(x, true)
    }
}

/// A fixed sparse matrix as a diffsol linear operator, for feeding the LUs
/// directly (their unit tests and `testing::lu_times`).
#[cfg(any(test, feature = "testing"))]
pub(crate) struct FixedOp(pub(crate) M);

#[cfg(any(test, feature = "testing"))]
impl diffsol_la::LinearOp for FixedOp {
    type T = T;
    type V = V;
    type M = M;
    type C = C;
    fn nrows(&self) -> usize {
        self.0.nrows()
    }
    fn ncols(&self) -> usize {
        self.0.ncols()
    }
    fn context(&self) -> &C {
        self.0.context()
    }
    fn matrix_inplace(&self, y: &mut M) {
        y.inner_mut()[0].val_mut().copy_from_slice(self.0.inner()[0].val());
    }
    fn sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
        self.0.inner()[0].symbolic().to_owned().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsol_la::LinearSolver as _;

    /// The operator of a 3 x 3 matrix given by rows, zeros left out of its pattern.
    fn fixed3(dense: &[[f64; 3]; 3]) -> FixedOp {
        let mut pairs = Vec::new();
        let mut vals = Vec::new();
        for j in 0..3 {
            for (i, row) in dense.iter().enumerate() {
                if row[j] != 0.0 {
                    pairs.push(Pair::new(i, j));
                    vals.push(row[j]);
                }
            }
        }
        let (sym, _) = SymbolicSparseColMat::try_new_from_indices(3, 3, &pairs).unwrap();
        let mut a = M::new_from_sparsity(3, 3, Some(sym), C::default());
        a.inner_mut()[0].val_mut().copy_from_slice(&vals);
        FixedOp(a)
    }

    fn solves_and_transpose_solves_with_pivoting<LS: diffsol_la::LinearSolver<M> + Default>() {
        // A zero (1,1) pivot forces a row exchange.
        let dense = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]];
        let op = fixed3(&dense);
        let mut lu = LS::default();
        let mut x = V::zeros(3, C::default());
        assert!(lu.solve_in_place(&mut x).is_err(), "no factorisation yet");
        lu.set_sparsity(&op);
        lu.set_linearisation(&op);
        let want = [1.0, -2.0, 3.0];
        for transpose in [false, true] {
            let mut b = V::zeros(3, C::default());
            for i in 0..3 {
                sl_mut(&mut b)[i] = (0..3)
                    .map(|j| if transpose { dense[j][i] } else { dense[i][j] } * want[j])
                    .sum();
            }
            if transpose {
                lu.solve_transpose_in_place(&mut b).unwrap();
            } else {
                lu.solve_in_place(&mut b).unwrap();
            }
            for i in 0..3 {
                assert!(
                    (sl(&b)[i] - want[i]).abs() < 1e-12,
                    "transpose {transpose}: {:?}",
                    sl(&b)
                );
            }
        }
    }

    #[test]
    fn sparse_lu_solves_and_transpose_solves_with_pivoting() {
        solves_and_transpose_solves_with_pivoting::<SparseLu>();
    }

    #[test]
    fn dense_lu_solves_and_transpose_solves_with_pivoting() {
        solves_and_transpose_solves_with_pivoting::<DenseLu>();
    }

    #[test]
    #[should_panic(expected = "Failed to factorise matrix")]
    fn dense_lu_rejects_a_singular_matrix() {
        // The third row is the sum of the first two.
        let op = fixed3(&[[1.0, 2.0, 0.0], [0.0, 1.0, 1.0], [1.0, 3.0, 1.0]]);
        let mut lu = DenseLu::default();
        lu.set_sparsity(&op);
        lu.set_linearisation(&op);
    }

    /// The residual `max |A x - b|` after solving with `lu`.
    fn residual(lu: &SparseLu, dense: &[[f64; 3]; 3], b: [f64; 3]) -> f64 {
        let mut x = V::zeros(3, C::default());
        sl_mut(&mut x).copy_from_slice(&b);
        lu.solve_in_place(&mut x).unwrap();
        let x = sl(&x);
        (0..3)
            .map(|i| ((0..3).map(|j| dense[i][j] * x[j]).sum::<f64>() - b[i]).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn sparse_lu_keeps_its_pivots_until_they_fail_and_then_pivots_afresh() {
        let first = [[4.0, 1.0, 0.5], [1.0, 3.0, 1.0], [0.5, 1.0, 5.0]];
        let mut lu = SparseLu::default();
        let op = fixed3(&first);
        lu.set_sparsity(&op);
        lu.set_linearisation(&op);
        assert_eq!(lu.repivots(), 1);
        assert!(residual(&lu, &first, [1.0, 2.0, 3.0]) < 1e-12);
        // New values on the same pattern: the old pivots still serve.
        let second = [[8.0, 1.5, 0.5], [1.0, 6.0, 2.0], [0.5, 1.0, 9.0]];
        lu.set_linearisation(&fixed3(&second));
        assert_eq!(lu.repivots(), 1, "refactorised on the kept pivots");
        assert!(residual(&lu, &second, [1.0, 2.0, 3.0]) < 1e-12);
        // Every diagonal entry far below the entries under it: faer pivots again.
        let third = [[1e-9, 1.0, 0.5], [1.0, 1e-9, 1.0], [0.5, 1.0, 1e-9]];
        lu.set_linearisation(&fixed3(&third));
        assert_eq!(lu.repivots(), 2, "pivoted afresh");
        assert!(residual(&lu, &third, [1.0, 2.0, 3.0]) < 1e-9);
        // And the first matrix again, on whatever pivots are current.
        lu.set_linearisation(&fixed3(&first));
        assert!(residual(&lu, &first, [1.0, 2.0, 3.0]) < 1e-12);
    }
}
