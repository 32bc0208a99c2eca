//! Sparse LU refactorisation with a fixed pivot sequence (as KLU's
//! `klu_refactor`), for the iteration matrices of one integration.
//!
//! diffsol refactorises `M - h*gamma*J` whenever the step size or the
//! Jacobian changes: the same pattern a hundred times per EV stage. faer's
//! numeric LU searches pivots and recomputes the fill pattern (a depth-first
//! search per column) every time, and its solves go through generic
//! permutation and multi-column code; for the n = 43 EV model that
//! bookkeeping was about 50 k instructions per factorisation and 5 k per
//! solve, a third of a stage. Here faer chooses the row pivots and the
//! fill-reducing column order once; this module derives the fill pattern of
//! `L` and `U` for that order once, and then each factorisation is only the
//! left-looking arithmetic on that pattern.
//!
//! A refactorisation keeps the old pivots only while they stay acceptable:
//! every pivot must be nonzero, finite and at least [`PIVOT_TOL`] times the
//! largest entry below it in its column (KLU's default partial-pivoting
//! tolerance). Otherwise [`Refactor::factor`] returns `false` and the caller
//! pivots afresh with faer. The factors only drive Newton iterations, so a
//! different (still stable) pivot order changes the iterates by rounding,
//! never the residual they converge to.

/// The least ratio of a kept pivot to the largest entry below it.
pub(crate) const PIVOT_TOL: f64 = 1e-3;

/// `B = A[p, q]` (rows `p[i]`, columns `q[j]` of `A`) factorised as `L U`,
/// `L` unit lower triangular, on the pattern that `p` and `q` imply.
pub(crate) struct Refactor {
    n: usize,
    /// Row `i` of `B` is row `p[i]` of `A`.
    p: Vec<usize>,
    /// Column `j` of `B` is column `q[j]` of `A`.
    q: Vec<usize>,
    /// Column `j` of `B`: `bmap[bptr[j]..bptr[j + 1]]` holds pairs (index into
    /// `A`'s value array, row in `B`).
    bptr: Vec<usize>,
    bmap: Vec<(usize, usize)>,
    /// Strictly lower part of `L` by columns, rows ascending.
    lp: Vec<usize>,
    li: Vec<usize>,
    lx: Vec<f64>,
    /// The diagonal of `U`: the pivots.
    ud: Vec<f64>,
    /// `U = U' D` with `U'` unit upper triangular and `D` the pivots: the
    /// strictly upper entries of `U'` (row, column, value), columns in
    /// descending order and rows ascending within a column (the order the
    /// left-looking elimination needs). Column `j` is `ubound[j + 1]..ubound[j]`.
    /// A solve is then one flat loop per factor, without per-column
    /// bookkeeping (most columns hold one to three entries).
    urow: Vec<u32>,
    ucol: Vec<u32>,
    uval: Vec<f64>,
    ubound: Vec<usize>,
    /// The column of each strictly lower entry of `L` (rows in `li`).
    lcol: Vec<u32>,
    /// Zero between calls.
    work: Vec<f64>,
}

impl Refactor {
    /// The symbolic factorisation of `A` (CSC pattern `col_ptr`, `row_idx`)
    /// with row order `p` and column order `q` (`B[i, j] = A[p[i], q[j]]`).
    /// The pattern of `L` and `U` is the structural one: every entry that
    /// elimination in this order can fill, whatever the values.
    pub(crate) fn new(col_ptr: &[usize], row_idx: &[usize], p: &[usize], q: &[usize]) -> Self {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        let n = p.len();
        let mut p_inv = vec![0; n];
        for (i, &r) in p.iter().enumerate() {
            p_inv[r] = i;
        }
        let mut bptr = Vec::with_capacity(n + 1);
        let mut bmap = Vec::with_capacity(row_idx.len());
        bptr.push(0);
        for &c in q {
            for k in col_ptr[c]..col_ptr[c + 1] {
                bmap.push((k, p_inv[row_idx[k]]));
            }
            bptr.push(bmap.len());
        }
        let (mut lp, mut li) = (vec![0], Vec::new());
        let mut upper: Vec<Vec<u32>> = Vec::with_capacity(n);
        // `mark[r] == j + 1`: row `r` is already in column `j`'s pattern.
        let mut mark = vec![0usize; n];
        let mut heap = BinaryHeap::new();
        let mut lower = Vec::new();
        for j in 0..n {
            let stamp = j + 1;
            mark[j] = stamp;
            lower.clear();
            let add = |r: usize, mark: &mut [usize], heap: &mut BinaryHeap<Reverse<usize>>, lower: &mut Vec<usize>| {
                if mark[r] != stamp {
                    mark[r] = stamp;
                    if r < j {
                        heap.push(Reverse(r));
                    } else {
                        lower.push(r);
                    }
                }
            };
            for &(_, r) in &bmap[bptr[j]..bptr[j + 1]] {
                add(r, &mut mark, &mut heap, &mut lower);
            }
            // Rows above the diagonal in ascending order: column `i` of `L`
            // only reaches rows below `i`, so a row joins the heap before it
            // is popped.
            let mut rows = Vec::new();
            while let Some(Reverse(i)) = heap.pop() {
                rows.push(i as u32);
                for s in lp[i]..lp[i + 1] {
                    add(li[s], &mut mark, &mut heap, &mut lower);
                }
            }
            upper.push(rows);
            lower.sort_unstable();
            li.extend_from_slice(&lower);
            lp.push(li.len());
        }
        let mut lcol = Vec::with_capacity(li.len());
        for j in 0..n {
            lcol.extend(std::iter::repeat_n(j as u32, lp[j + 1] - lp[j]));
        }
        let (mut urow, mut ucol) = (Vec::new(), Vec::new());
        let mut ubound = vec![0; n + 1];
        for (j, rows) in upper.iter().enumerate().rev() {
            urow.extend_from_slice(rows);
            ucol.extend(std::iter::repeat_n(j as u32, rows.len()));
            ubound[j] = urow.len();
        }
        Self {
            n,
            uval: vec![0.0; urow.len()],
            urow,
            ucol,
            ubound,
            lcol,
            p: p.to_vec(),
            q: q.to_vec(),
            bptr,
            bmap,
            lx: vec![0.0; li.len()],
            lp,
            li,
            ud: vec![0.0; n],
            work: vec![0.0; n],
        }
    }

    /// Entries of `L` and `U` together, the diagonal included.
    #[cfg(test)]
    pub(crate) fn nnz(&self) -> usize {
        self.li.len() + self.urow.len() + self.n
    }

    /// Factorises `A` with values `vals` (in the order of the pattern given
    /// to [`Refactor::new`]) on the stored pivots. `false` if a pivot is
    /// zero, not finite or below [`PIVOT_TOL`] of its column: the factors
    /// are then unusable until the next successful call.
    pub(crate) fn factor(&mut self, vals: &[f64]) -> bool {
        let w = &mut self.work;
        for j in 0..self.n {
            for &(k, r) in &self.bmap[self.bptr[j]..self.bptr[j + 1]] {
                w[r] += vals[k];
            }
            let (u0, u1) = (self.ubound[j + 1], self.ubound[j]);
            for (&i, u) in self.urow[u0..u1].iter().zip(&mut self.uval[u0..u1]) {
                let i = i as usize;
                let xi = w[i];
                w[i] = 0.0;
                *u = xi;
                let (l0, l1) = (self.lp[i], self.lp[i + 1]);
                for (&r, &l) in self.li[l0..l1].iter().zip(&self.lx[l0..l1]) {
                    w[r] -= l * xi;
                }
            }
            let pivot = w[j];
            w[j] = 0.0;
            let (l0, l1) = (self.lp[j], self.lp[j + 1]);
            let below = &self.li[l0..l1];
            let largest = below.iter().fold(0.0f64, |m, &r| m.max(w[r].abs()));
            // Written so that a NaN anywhere fails the test (`max` drops NaN).
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            let bad = pivot == 0.0
                || !pivot.is_finite()
                || !(pivot.abs() >= PIVOT_TOL * largest)
                || below.iter().any(|&r| w[r].is_nan());
            if bad {
                for &r in below {
                    w[r] = 0.0;
                }
                return false;
            }
            self.ud[j] = pivot;
            for (&r, lx) in below.iter().zip(&mut self.lx[l0..l1]) {
                *lx = w[r] / pivot;
                w[r] = 0.0;
            }
            // Column j of U', now that its pivot is known.
            for u in &mut self.uval[u0..u1] {
                *u /= pivot;
            }
        }
        true
    }

    /// Solves `A x = b` in place (`x` holds `b`); `c` is scratch of length n.
    pub(crate) fn solve(&self, x: &mut [f64], c: &mut [f64]) {
        assert!(x.len() == self.n && c.len() == self.n, "vectors of the matrix's size");
        for (ci, &r) in c.iter_mut().zip(&self.p) {
            *ci = x[r];
        }
        // L y = c: column j's entries come after every entry that changes c[j].
        for ((&r, &j), &l) in self.li.iter().zip(&self.lcol).zip(&self.lx) {
            // SAFETY: every row and column index of the pattern is below n
            // (`new` takes them from `p`'s inverse, from `0..n` and from other
            // columns), and `c.len() == n` was asserted above.
            unsafe {
                let cj = *c.get_unchecked(j as usize);
                *c.get_unchecked_mut(r) -= l * cj;
            }
        }
        // U' z = y, columns descending, then x = D^-1 z.
        for ((&i, &j), &u) in self.urow.iter().zip(&self.ucol).zip(&self.uval) {
            // SAFETY: as above.
            unsafe {
                let cj = *c.get_unchecked(j as usize);
                *c.get_unchecked_mut(i as usize) -= u * cj;
            }
        }
        for ((&cj, &d), &col) in c.iter().zip(&self.ud).zip(&self.q) {
            x[col] = cj / d;
        }
    }

    /// Solves `A^T x = b` in place; `c` is scratch of length n.
    pub(crate) fn solve_transpose(&self, x: &mut [f64], c: &mut [f64]) {
        assert!(x.len() == self.n && c.len() == self.n, "vectors of the matrix's size");
        // A^T = Q^T U'^T D L^T P: D^-1 first, then U'^T (columns of U'
        // ascending, so the reversed order), then L^T (columns descending).
        for ((cj, &col), &d) in c.iter_mut().zip(&self.q).zip(&self.ud) {
            *cj = x[col] / d;
        }
        for ((&i, &j), &u) in self.urow.iter().zip(&self.ucol).zip(&self.uval).rev() {
            // SAFETY: as in `solve`.
            unsafe {
                let ci = *c.get_unchecked(i as usize);
                *c.get_unchecked_mut(j as usize) -= u * ci;
            }
        }
        for ((&r, &j), &l) in self.li.iter().zip(&self.lcol).zip(&self.lx).rev() {
            // SAFETY: as in `solve`.
            unsafe {
                let cr = *c.get_unchecked(r);
                *c.get_unchecked_mut(j as usize) -= l * cr;
            }
        }
        for (&ci, &r) in c.iter().zip(&self.p) {
            x[r] = ci;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CSC matrix from dense rows, zeros left out of the pattern.
    fn csc(dense: &[Vec<f64>]) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let n = dense.len();
        let (mut cp, mut ri, mut v) = (vec![0], Vec::new(), Vec::new());
        for j in 0..n {
            for (i, row) in dense.iter().enumerate() {
                if row[j] != 0.0 {
                    ri.push(i);
                    v.push(row[j]);
                }
            }
            cp.push(ri.len());
        }
        (cp, ri, v)
    }

    fn matvec(dense: &[Vec<f64>], x: &[f64], transpose: bool) -> Vec<f64> {
        let n = dense.len();
        (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| if transpose { dense[j][i] } else { dense[i][j] } * x[j])
                    .sum()
            })
            .collect()
    }

    /// A pseudo-random sparse matrix: a few off-diagonal entries per column,
    /// a diagonal that is sometimes small (so that pivoting matters) and
    /// sometimes structurally absent.
    fn random(n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut s = seed | 1;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut a = vec![vec![0.0; n]; n];
        for j in 0..n {
            a[(j + 1) % n][j] = 1.0 + next();
            for _ in 0..3 {
                let i = (next() * n as f64) as usize % n;
                a[i][j] = next() - 0.5;
            }
            let d = next();
            a[j][j] = if d < 0.2 { 0.0 } else { d - 0.5 };
        }
        a
    }

    #[test]
    fn solves_and_transpose_solves_any_permuted_order() {
        for (n, seed) in [(1, 3), (5, 7), (12, 11), (30, 13), (43, 17)] {
            let a = random(n, seed);
            let (cp, ri, v) = csc(&a);
            // Partial pivoting by hand, in a fixed column order, gives a `p`
            // whose pivots pass the tolerance.
            let q: Vec<usize> = (0..n).rev().collect();
            let mut work: Vec<Vec<f64>> = (0..n).map(|i| q.iter().map(|&c| a[i][c]).collect()).collect();
            let mut p: Vec<usize> = (0..n).collect();
            for k in 0..n {
                let m = (k..n)
                    .max_by(|&x, &y| work[x][k].abs().total_cmp(&work[y][k].abs()))
                    .unwrap();
                work.swap(k, m);
                p.swap(k, m);
                for i in k + 1..n {
                    let f = work[i][k] / work[k][k];
                    for c in k..n {
                        work[i][c] -= f * work[k][c];
                    }
                }
            }
            let mut lu = Refactor::new(&cp, &ri, &p, &q);
            assert!(lu.factor(&v), "n = {n}: the pivots of partial pivoting are kept");
            let b: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
            let mut c = vec![0.0; n];
            for transpose in [false, true] {
                let mut x = b.clone();
                if transpose {
                    lu.solve_transpose(&mut x, &mut c);
                } else {
                    lu.solve(&mut x, &mut c);
                }
                let r = matvec(&a, &x, transpose);
                for i in 0..n {
                    assert!(
                        (r[i] - b[i]).abs() < 1e-9 * (1.0 + b[i].abs()),
                        "n = {n}, row {i}: {} vs {}",
                        r[i],
                        b[i]
                    );
                }
            }
            assert!(lu.work.iter().all(|&w| w == 0.0), "the work vector is left clean");
        }
    }

    #[test]
    fn refactorises_new_values_on_the_same_pivots() {
        let a = vec![vec![4.0, 1.0, 0.0], vec![1.0, 4.0, 1.0], vec![0.0, 1.0, 4.0]];
        let (cp, ri, v) = csc(&a);
        let mut lu = Refactor::new(&cp, &ri, &[0, 1, 2], &[0, 1, 2]);
        assert!(lu.factor(&v));
        let scaled: Vec<f64> = v.iter().map(|x| 3.0 * x).collect();
        assert!(lu.factor(&scaled));
        let mut x = vec![3.0, 6.0, 5.0];
        lu.solve(&mut x, &mut [0.0; 3]);
        // The factors are those of 3 A.
        let r = matvec(&a, &x, false);
        for (ri, bi) in r.iter().zip([3.0, 6.0, 5.0]) {
            assert!((3.0 * ri - bi).abs() < 1e-12);
        }
    }

    #[test]
    fn a_pivot_that_became_small_or_zero_or_nan_is_refused() {
        // Pivots in the natural order suit the first values...
        let a = vec![vec![2.0, 1.0], vec![1.0, 2.0]];
        let (cp, ri, v) = csc(&a);
        let mut lu = Refactor::new(&cp, &ri, &[0, 1], &[0, 1]);
        assert!(lu.factor(&v));
        // ...not a matrix whose (0, 0) entry fell far below the one under it,
        let small = vec![1e-6, 1.0, 1.0, 2.0];
        assert!(!lu.factor(&small));
        assert!(lu.work.iter().all(|&w| w == 0.0));
        // nor an exactly singular one (the second pivot is zero),
        assert!(!lu.factor(&[1.0, 1.0, 1.0, 1.0]));
        // nor values poisoned with NaN.
        assert!(!lu.factor(&[2.0, f64::NAN, 1.0, 2.0]));
        assert!(!lu.factor(&[f64::NAN, 1.0, 1.0, 2.0]));
        // The old pivots serve again once the values suit them.
        assert!(lu.factor(&v));
        assert!(lu.work.iter().all(|&w| w == 0.0));
    }

    #[test]
    fn the_pattern_holds_the_fill() {
        // An arrow matrix with the dense row and column first fills in
        // completely; the symbolic pattern must say so.
        let n = 5;
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            a[i][i] = 10.0;
            a[0][i] = 1.0;
            a[i][0] = 1.0;
        }
        let (cp, ri, v) = csc(&a);
        let order: Vec<usize> = (0..n).collect();
        let mut lu = Refactor::new(&cp, &ri, &order, &order);
        assert_eq!(lu.nnz(), n * n);
        assert!(lu.factor(&v));
        let mut x = vec![1.0; n];
        lu.solve(&mut x, &mut vec![0.0; n]);
        let r = matvec(&a, &x, false);
        assert!(r.iter().all(|ri| (ri - 1.0).abs() < 1e-12));
    }
}
