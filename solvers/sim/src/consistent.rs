//! Consistent algebraic variables: a damped Newton iteration on the
//! algebraic rows `0 = f_z(t, x, z)` for the algebraic unknowns `z` with the
//! states `x` held fixed, using the model's sparse Jacobian block `df_z/dz`.
//!
//! Written here rather than taken from diffsol's `set_consistent` so that
//! poor start guesses get a line search, a failure can name the residual
//! rows that stayed unsatisfied.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::linalg::lu::{factorize_symbolic_lu, LuRef, NumericLu, SymbolicLu};
use faer::sparse::{Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par};
use kirchhoff_codegen::System;

use crate::adapter::Adapter;
use crate::error::SimError;

pub(crate) struct Consistency {
    /// Algebraic row/variable indices.
    alg: Vec<usize>,
    /// `(model entry, position in J_zz values)`.
    zz_map: Vec<(usize, usize)>,
    zz: Option<SparseColMat<usize, f64>>,
    symbolic: Option<SymbolicLu<usize>>,
    numeric: NumericLu<usize, f64>,
    factor_scratch: MemBuffer,
    solve_scratch: MemBuffer,
    f: Vec<f64>,
    jac: Vec<f64>,
    dz: Vec<f64>,
    z_old: Vec<f64>,
    /// Newton iterations and LU factorisations done (for statistics).
    pub iterations: usize,
    pub factorisations: usize,
}

/// Largest-magnitude entries of `values` as `(name, value)`, at most `k`.
pub(crate) fn worst(names: &[String], idx: &[usize], values: &[f64], k: usize) -> Vec<(String, f64)> {
    let mut v: Vec<(usize, f64)> = idx.iter().map(|&i| (i, values[i])).collect();
    v.sort_by(|a, b| {
        let (x, y) = (a.1.abs(), b.1.abs());
        // NaN sorts first: it is the worst offender.
        y.partial_cmp(&x).unwrap_or_else(|| {
            if x.is_nan() {
                std::cmp::Ordering::Less
            } else {
                std::cmp::Ordering::Greater
            }
        })
    });
    v.into_iter()
        .take(k)
        .map(|(i, x)| (names.get(i).cloned().unwrap_or_else(|| format!("y[{i}]")), x))
        .collect()
}

impl Consistency {
    pub fn new<S: System>(model: &S) -> Result<Self, SimError> {
        let n = model.n();
        let diff = model.differential();
        let alg: Vec<usize> = (0..n).filter(|&i| !diff[i]).collect();
        let mut pos = vec![None; n];
        for (k, &i) in alg.iter().enumerate() {
            pos[i] = Some(k);
        }
        let pat = model.jacobian_pattern();
        let mut pairs = Vec::new();
        let mut entries = Vec::new();
        for j in 0..n {
            for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
                let i = pat.row_idx[k];
                if let (Some(r), Some(c)) = (pos[i], pos[j]) {
                    pairs.push(Pair::new(r, c));
                    entries.push((k, r, c));
                }
            }
        }
        let na = alg.len();
        // Every algebraic column needs at least its diagonal slot so that the
        // symbolic LU sees a square structure even where df_z/dz has a hole.
        for c in 0..na {
            if !entries.iter().any(|&(_, r, cc)| cc == c && r == c) {
                pairs.push(Pair::new(c, c));
            }
        }
        let (mut zz, mut symbolic, mut factor_scratch, mut solve_scratch) = (
            None,
            None,
            MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
        );
        let mut zz_map = Vec::new();
        if na > 0 {
            let (sym, _) = SymbolicSparseColMat::try_new_from_indices(na, na, &pairs).map_err(|e| SimError::Setup {
                message: format!("algebraic Jacobian block: {e:?}"),
            })?;
            let cp = sym.col_ptr();
            let ri = sym.row_idx();
            for &(k, r, c) in &entries {
                let q = (cp[c]..cp[c + 1])
                    .find(|&q| ri[q] == r)
                    .expect("entry present by construction");
                zz_map.push((k, q));
            }
            let s = factorize_symbolic_lu(sym.rb(), Default::default()).map_err(|e| SimError::Setup {
                message: format!("symbolic LU of the algebraic block: {e:?}"),
            })?;
            factor_scratch = MemBuffer::new(s.factorize_numeric_lu_scratch::<f64>(Par::Seq, Default::default()));
            solve_scratch = MemBuffer::new(s.solve_in_place_scratch::<f64>(1, Par::Seq));
            let nnz = sym.row_idx().len();
            zz = Some(SparseColMat::new(sym, vec![0.0; nnz]));
            symbolic = Some(s);
        }
        Ok(Self {
            alg,
            zz_map,
            zz,
            symbolic,
            numeric: NumericLu::new(),
            factor_scratch,
            solve_scratch,
            f: vec![0.0; n],
            jac: vec![0.0; pat.nnz()],
            dz: vec![0.0; na],
            z_old: vec![0.0; na],
            iterations: 0,
            factorisations: 0,
        })
    }

    /// Factorises `df_z/dz` at `(t, y)`; false if it is singular or not finite.
    fn factor<S: System>(&mut self, a: &Adapter<'_, S>, t: f64, y: &[f64]) -> bool {
        a.eval_jac(t, y, &mut self.jac);
        let zz = self.zz.as_mut().expect("algebraic block exists");
        let vals = zz.val_mut();
        vals.iter_mut().for_each(|v| *v = 0.0);
        for &(k, q) in &self.zz_map {
            vals[q] += self.jac[k];
        }
        if vals.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.factorisations += 1;
        let s = self.symbolic.as_ref().expect("symbolic LU exists");
        let r = s.factorize_numeric_lu(
            &mut self.numeric,
            zz.as_ref(),
            Par::Seq,
            MemStack::new(&mut self.factor_scratch),
            Default::default(),
        );
        r.is_ok()
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        let s = self.symbolic.as_ref().expect("symbolic LU exists");
        let lu = LuRef::new_unchecked(s, &self.numeric);
        let n = rhs.len();
        let mut m = MatMut::from_column_major_slice_mut(rhs, n, 1);
        lu.solve_in_place_with_conj(Conj::No, m.rb_mut(), Par::Seq, MemStack::new(&mut self.solve_scratch));
    }

    /// Scaled RMS of the algebraic residuals with weights `atol_i`.
    fn res_norm(&self, atol: &[f64]) -> f64 {
        let mut s = 0.0;
        for &i in &self.alg {
            let r = self.f[i] / atol[i];
            s += r * r;
        }
        (s / self.alg.len().max(1) as f64).sqrt()
    }

    /// Solves the algebraic rows for the algebraic entries of `y` (states
    /// fixed). `atol`/`rtol` set the convergence test.
    pub fn make_consistent<S: System>(
        &mut self,
        a: &Adapter<'_, S>,
        t: f64,
        y: &mut [f64],
        atol: &[f64],
        rtol: f64,
    ) -> Result<(), SimError> {
        if self.alg.is_empty() {
            return Ok(());
        }
        a.take_error();
        a.eval_rhs(t, y, &mut self.f);
        if let Some(e) = a.take_error() {
            return Err(SimError::Eval(e));
        }
        let mut norm = self.res_norm(atol);
        // Residuals well below the tolerance need no Newton step at all (the
        // common case when restarting from a previous run's final state).
        if norm < 1e-3 {
            return Ok(());
        }
        let max_iter = 100;
        let mut refactor = true;
        for _ in 0..max_iter {
            self.iterations += 1;
            if refactor && !self.factor(a, t, y) {
                a.take_error();
                return Err(self.failure(a, "the algebraic Jacobian block is singular"));
            }
            for (k, &i) in self.alg.iter().enumerate() {
                self.dz[k] = -self.f[i];
                self.z_old[k] = y[i];
            }
            let mut dz = std::mem::take(&mut self.dz);
            self.solve(&mut dz);
            self.dz = dz;
            // Newton step size relative to the error weights.
            let mut step = 0.0;
            for (k, &i) in self.alg.iter().enumerate() {
                let w = atol[i] + rtol * y[i].abs();
                step += (self.dz[k] / w).powi(2);
            }
            let step = (step / self.alg.len() as f64).sqrt();
            // A Newton step far below the error weights means the point is consistent, whatever
            // the residual says: residuals carry the units of their equations (pascal, watt),
            // not of the variables whose atol scales them, and near a closed valve they sit at
            // a round-off floor the line search cannot lower.
            if step < 1e-4 {
                for (k, &i) in self.alg.iter().enumerate() {
                    y[i] = self.z_old[k] + self.dz[k];
                }
                return Ok(());
            }
            // Backtracking on the scaled residual norm.
            let mut lambda = 1.0;
            let mut accepted = false;
            for _ in 0..30 {
                for (k, &i) in self.alg.iter().enumerate() {
                    y[i] = self.z_old[k] + lambda * self.dz[k];
                }
                a.eval_rhs(t, y, &mut self.f);
                let bad = a.take_error().is_some();
                let new = self.res_norm(atol);
                if !bad && new.is_finite() && (new < norm * (1.0 - 1e-4 * lambda) || new < 1e-3) {
                    norm = new;
                    accepted = true;
                    break;
                }
                lambda *= 0.5;
            }
            if !accepted {
                for (k, &i) in self.alg.iter().enumerate() {
                    y[i] = self.z_old[k];
                }
                a.eval_rhs(t, y, &mut self.f);
                a.take_error();
                return Err(self.failure(a, "the line search made no progress"));
            }
            if (lambda == 1.0 && step * lambda < 1e-4) || norm < 1e-3 {
                return Ok(());
            }
            refactor = true;
        }
        Err(self.failure(a, "Newton iteration limit reached"))
    }

    fn failure<S: System>(&self, a: &Adapter<'_, S>, why: &str) -> SimError {
        SimError::Initialisation {
            reason: why.to_string(),
            residuals: worst(a.model.y_names(), &self.alg, &self.f, 5),
        }
    }

    /// Fills `dy`: `f` for states and 0 for algebraics, diffsol's own
    /// convention. (An estimate of `z'` from differentiating `0 = f_z` was
    /// tried: it costs a factorisation per restart and changed CHEMAKZO's
    /// accuracy only by step-sequence luck, 6.53 -> 6.31 mescd.)
    pub fn derivatives<S: System>(
        &mut self,
        a: &Adapter<'_, S>,
        t: f64,
        y: &[f64],
        dy: &mut [f64],
    ) -> Result<(), SimError> {
        a.take_error();
        a.eval_rhs(t, y, dy);
        if let Some(e) = a.take_error() {
            return Err(SimError::Eval(e));
        }
        for &i in &self.alg {
            dy[i] = 0.0;
        }
        Ok(())
    }
}
