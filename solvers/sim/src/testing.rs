//! Hand-written [`System`]s for tests and benchmarks, so that the engine can
//! be checked without the compiler (and the compiled path compared with
//! them later).
//!
//! A model implements [`HandModel`]; [`Hand`] turns it into a `System`. The
//! Jacobian is written entry by entry through [`JacWriter`] in the same order
//! on every call: the first call (at the start values) records the pattern,
//! later calls store values by that order in O(1).

// Index loops mirror the equations as written in the test set.
#![allow(clippy::needless_range_loop)]

use kirchhoff_codegen::{CscPattern, EvalError, EventMode, System};

/// Receives Jacobian entries `(row, col, value)`.
pub struct JacWriter<'a> {
    mode: WriterMode<'a>,
    k: usize,
}

enum WriterMode<'a> {
    Record(&'a mut Vec<(usize, usize)>),
    Values { perm: &'a [usize], vals: &'a mut [f64] },
}

impl JacWriter<'_> {
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        match &mut self.mode {
            WriterMode::Record(list) => list.push((i, j)),
            WriterMode::Values { perm, vals } => vals[perm[self.k]] += v,
        }
        self.k += 1;
    }
}

/// The equations of a hand-written model.
pub trait HandModel: Send + Sync {
    fn names(&self) -> Vec<String>;
    fn differential(&self) -> Vec<bool>;
    fn nominal(&self) -> Vec<f64> {
        vec![1.0; self.names().len()]
    }
    fn params(&self) -> Vec<f64>;
    fn n_discrete(&self) -> usize {
        0
    }
    fn n_roots(&self) -> usize {
        0
    }
    fn start(&self, p: &[f64], y: &mut [f64], d: &mut [f64]);
    fn rhs(&self, t: f64, y: &[f64], d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError>;
    /// Must emit the same `(row, col)` sequence on every call.
    fn jac(&self, t: f64, y: &[f64], d: &[f64], p: &[f64], w: &mut JacWriter);
    fn roots(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], _out: &mut [f64]) {}
    fn next_time_event(&self, _t: f64, _d: &[f64], _p: &[f64]) -> Option<f64> {
        None
    }
    fn update_discrete(
        &self,
        _mode: EventMode,
        _t: f64,
        _y: &mut [f64],
        _d_pre: &[f64],
        _d: &mut [f64],
        _p: &[f64],
    ) -> bool {
        false
    }
    /// Extra outputs after the `y` entries (names, then values).
    fn extra_output_names(&self) -> Vec<String> {
        vec![]
    }
    fn extra_outputs(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], _out: &mut [f64]) {}
}

/// A [`HandModel`] as a [`System`].
pub struct Hand<H: HandModel> {
    pub model: H,
    names: Vec<String>,
    differential: Vec<bool>,
    nominal: Vec<f64>,
    pattern: CscPattern,
    /// Call order of Jacobian entries to their CSC position.
    perm: Vec<usize>,
    out_names: Vec<String>,
    n_params: usize,
}

impl<H: HandModel> Hand<H> {
    pub fn new(model: H) -> Self {
        let names = model.names();
        let n = names.len();
        let p = model.params();
        let mut y = vec![0.0; n];
        let mut d = vec![0.0; model.n_discrete()];
        model.start(&p, &mut y, &mut d);
        let mut list = Vec::new();
        model.jac(
            0.0,
            &y,
            &d,
            &p,
            &mut JacWriter {
                mode: WriterMode::Record(&mut list),
                k: 0,
            },
        );
        let mut uniq: Vec<(usize, usize)> = list.iter().map(|&(i, j)| (j, i)).collect();
        uniq.sort();
        uniq.dedup();
        let mut col_ptr = vec![0; n + 1];
        for &(j, _) in &uniq {
            col_ptr[j + 1] += 1;
        }
        for j in 0..n {
            col_ptr[j + 1] += col_ptr[j];
        }
        let row_idx: Vec<usize> = uniq.iter().map(|&(_, i)| i).collect();
        let perm = list
            .iter()
            .map(|&(i, j)| uniq.binary_search(&(j, i)).expect("recorded"))
            .collect();
        let mut out_names = names.clone();
        out_names.extend(model.extra_output_names());
        Self {
            differential: model.differential(),
            nominal: model.nominal(),
            names,
            pattern: CscPattern { n, col_ptr, row_idx },
            perm,
            out_names,
            n_params: p.len(),
            model,
        }
    }
}

impl<H: HandModel> System for Hand<H> {
    type Workspace = ();
    fn workspace(&self) {}
    fn n(&self) -> usize {
        self.names.len()
    }
    fn n_discrete(&self) -> usize {
        self.model.n_discrete()
    }
    fn n_params(&self) -> usize {
        self.n_params
    }
    fn n_roots(&self) -> usize {
        self.model.n_roots()
    }
    fn differential(&self) -> &[bool] {
        &self.differential
    }
    fn y_names(&self) -> &[String] {
        &self.names
    }
    fn nominal(&self) -> &[f64] {
        &self.nominal
    }
    fn default_params(&self) -> Vec<f64> {
        self.model.params()
    }
    fn start(&self, p: &[f64], y: &mut [f64], d: &mut [f64]) {
        self.model.start(p, y, d)
    }
    fn rhs(&self, t: f64, y: &[f64], d: &[f64], p: &[f64], _ws: &mut (), out: &mut [f64]) -> Result<(), EvalError> {
        self.model.rhs(t, y, d, p, out)
    }
    fn jacobian_pattern(&self) -> &CscPattern {
        &self.pattern
    }
    fn jacobian(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        _ws: &mut (),
        values: &mut [f64],
    ) -> Result<(), EvalError> {
        values.iter_mut().for_each(|v| *v = 0.0);
        self.model.jac(
            t,
            y,
            d,
            p,
            &mut JacWriter {
                mode: WriterMode::Values {
                    perm: &self.perm,
                    vals: values,
                },
                k: 0,
            },
        );
        Ok(())
    }
    fn roots(&self, t: f64, y: &[f64], d: &[f64], p: &[f64], _ws: &mut (), out: &mut [f64]) -> Result<(), EvalError> {
        self.model.roots(t, y, d, p, out);
        Ok(())
    }
    fn next_time_event(&self, t: f64, d: &[f64], p: &[f64]) -> Option<f64> {
        self.model.next_time_event(t, d, p)
    }
    fn update_discrete(
        &self,
        mode: EventMode,
        t: f64,
        y: &mut [f64],
        d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
        _ws: &mut (),
    ) -> Result<bool, EvalError> {
        Ok(self.model.update_discrete(mode, t, y, d_pre, d, p))
    }
    fn output_names(&self) -> &[String] {
        &self.out_names
    }
    fn outputs(&self, t: f64, y: &[f64], d: &[f64], p: &[f64], _ws: &mut (), out: &mut [f64]) -> Result<(), EvalError> {
        let n = y.len();
        out[..n].copy_from_slice(y);
        self.model.extra_outputs(t, y, d, p, &mut out[n..]);
        Ok(())
    }
}

fn names(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

/// ROBER as an index-1 DAE: `y1' = -k1 y1 + k3 y2 y3`,
/// `y2' = k1 y1 - k3 y2 y3 - k2 y2²`, `0 = y1 + y2 + y3 - 1`.
pub struct Robertson;

impl HandModel for Robertson {
    fn names(&self) -> Vec<String> {
        names("y", 3)
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, true, false]
    }
    fn params(&self) -> Vec<f64> {
        vec![0.04, 3e7, 1e4]
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y.copy_from_slice(&[1.0, 0.0, 0.0]);
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        let (k1, k2, k3) = (p[0], p[1], p[2]);
        out[0] = -k1 * y[0] + k3 * y[1] * y[2];
        out[1] = k1 * y[0] - k3 * y[1] * y[2] - k2 * y[1] * y[1];
        out[2] = y[0] + y[1] + y[2] - 1.0;
        Ok(())
    }
    fn jac(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], w: &mut JacWriter) {
        let (k1, k2, k3) = (p[0], p[1], p[2]);
        w.set(0, 0, -k1);
        w.set(0, 1, k3 * y[2]);
        w.set(0, 2, k3 * y[1]);
        w.set(1, 0, k1);
        w.set(1, 1, -k3 * y[2] - 2.0 * k2 * y[1]);
        w.set(1, 2, -k3 * y[1]);
        w.set(2, 0, 1.0);
        w.set(2, 1, 1.0);
        w.set(2, 2, 1.0);
    }
}

/// Reference solution of ROBER at t = 1e11 (Bari test set).
#[allow(clippy::excessive_precision)]
pub const ROBERTSON_REF: [f64; 3] = [0.2083340149701255e-7, 0.8333360770334713e-13, 0.9999999791665050];

/// Chemical Akzo Nobel problem (Bari test set, CHEMAKZO), index-1 DAE of 6
/// unknowns; parameters `k1 k2 k3 k4 kbig kla ks po2 hen`.
pub struct ChemAkzo;

/// HIRES (Schäfer 1975; Hairer & Wanner, Solving ODEs II, §IV.10) rate
/// constants `k1..k9` and the source term `Oks`, as in the Bari test set
/// (Mazzia & Magherini, `hires.f`).
pub const HIRES_K: [f64; 10] = [1.71, 0.43, 8.32, 0.69, 0.035, 8.32, 280.0, 0.69, 0.69, 0.0007];
/// HIRES initial state (Bari test set).
pub const HIRES_Y0: [f64; 8] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0057];
/// HIRES reference at t = 321.8122 (Bari test set, `hires.f` `solut`).
#[allow(clippy::excessive_precision)]
pub const HIRES_REF: [f64; 8] = [
    0.7371312573325668e-3,
    0.1442485726316185e-3,
    0.5888729740967575e-4,
    0.1175651343283149e-2,
    0.2386356198831331e-2,
    0.6238968252742796e-2,
    0.2849998395185769e-2,
    0.2850001604814231e-2,
];
/// OREGO (Field & Noyes 1974; Hairer & Wanner, Solving ODEs II, §IV.10)
/// reference at t = 360 (Bari test set, `orego.f` `solut`).
#[allow(clippy::excessive_precision)]
pub const OREGO_REF: [f64; 3] = [0.1000814870318523e1, 0.1228178521549917e4, 0.1320554942846706e3];

/// POLLU (Verwer 1994; the Bari test set's `pollu.f`) rate constants `k1..k25`.
pub const POLLU_K: [f64; 25] = [
    0.35, 26.6, 1.23e4, 8.6e-4, 8.2e-4, 1.5e4, 1.3e-4, 2.4e4, 1.65e4, 9.0e3, 2.2e-2, 1.2e4, 1.88, 1.63e4, 4.8e6,
    3.5e-4, 1.75e-2, 1.0e8, 4.44e11, 1.24e3, 2.1, 5.78, 4.74e-2, 1.78e3, 3.12,
];
/// POLLU reference at t = 60 (Bari test set, `pollu.f` `solut`).
#[allow(clippy::excessive_precision)]
pub const POLLU_REF: [f64; 20] = [
    0.5646255480022769e-1,
    0.1342484130422339,
    0.4139734331099427e-8,
    0.5523140207484359e-2,
    0.2018977262302196e-6,
    0.1464541863493966e-6,
    0.7784249118997964e-1,
    0.3245075353396018,
    0.7494013383880406e-2,
    0.1622293157301561e-7,
    0.1135863833257075e-7,
    0.2230505975721359e-2,
    0.2087162882798630e-3,
    0.1396921016840158e-4,
    0.8964884856898295e-2,
    0.4352846369330103e-17,
    0.6899219696263405e-2,
    0.1007803037365946e-3,
    0.1772146513969984e-5,
    0.5682943292316392e-4,
];

/// POLLU's 25 reaction rates at `y`, or (with `v` given) their derivatives
/// along `v`: every rate is a product of a constant and one or two species.
fn pollu_rates(k: &[f64], y: &[f64], v: Option<&[f64]>, r: &mut [f64; 25]) {
    // (constant, first species, second species or none), 0-based.
    const TERMS: [(usize, Option<usize>); 25] = [
        (0, None),
        (1, Some(3)),
        (4, Some(1)),
        (6, None),
        (6, None),
        (6, Some(5)),
        (8, None),
        (8, Some(5)),
        (10, Some(1)),
        (10, Some(0)),
        (12, None),
        (9, Some(1)),
        (13, None),
        (0, Some(5)),
        (2, None),
        (3, None),
        (3, None),
        (15, None),
        (15, None),
        (16, Some(5)),
        (18, None),
        (18, None),
        (0, Some(3)),
        (18, Some(0)),
        (19, None),
    ];
    for (j, &(a, b)) in TERMS.iter().enumerate() {
        r[j] = k[j]
            * match (b, v) {
                (None, None) => y[a],
                (None, Some(v)) => v[a],
                (Some(b), None) => y[a] * y[b],
                (Some(b), Some(v)) => v[a] * y[b] + y[a] * v[b],
            };
    }
}

/// POLLU's right-hand side from its rates (linear in them, so from rate
/// derivatives it gives the Jacobian-vector product).
fn pollu_combine(r: &[f64; 25], f: &mut [f64]) {
    let r = |j: usize| r[j - 1];
    f[0] = -r(1) - r(10) - r(14) - r(23) - r(24) + r(2) + r(3) + r(9) + r(11) + r(12) + r(22) + r(25);
    f[1] = -r(2) - r(3) - r(9) - r(12) + r(1) + r(21);
    f[2] = -r(15) + r(1) + r(17) + r(19) + r(22);
    f[3] = -r(2) - r(16) - r(17) - r(23) + r(15);
    f[4] = -r(3) + 2.0 * r(4) + r(6) + r(7) + r(13) + r(20);
    f[5] = -r(6) - r(8) - r(14) - r(20) + r(3) + 2.0 * r(18);
    f[6] = -r(4) - r(5) - r(6) + r(13);
    f[7] = r(4) + r(5) + r(6) + r(7);
    f[8] = -r(7) - r(8);
    f[9] = -r(12) + r(7) + r(9);
    f[10] = -r(9) - r(10) + r(8) + r(11);
    f[11] = r(9);
    f[12] = -r(11) + r(10);
    f[13] = -r(13) + r(12);
    f[14] = r(14);
    f[15] = -r(18) - r(19) + r(16);
    f[16] = -r(20);
    f[17] = r(20);
    f[18] = -r(21) - r(22) - r(24) + r(23) + r(25);
    f[19] = -r(25) + r(24);
}

/// Reference solution of CHEMAKZO at t = 180.
pub const CHEMAKZO_REF: [f64; 6] = [
    0.1150794920661702,
    0.1203831471567715e-2,
    0.1611562887407974,
    0.3656156421249283e-3,
    0.1708010885264404e-1,
    0.4873531310307455e-2,
];

impl ChemAkzo {
    /// Reaction rates `r1..r5` and the oxygen inflow.
    pub fn rates(y: &[f64], p: &[f64]) -> ([f64; 5], f64) {
        let (k1, k2, k3, k4, kbig, kla, po2, hen) = (p[0], p[1], p[2], p[3], p[4], p[5], p[7], p[8]);
        let s2 = y[1].sqrt();
        let r = [
            k1 * y[0].powi(4) * s2,
            k2 * y[2] * y[3],
            k2 / kbig * y[0] * y[4],
            k3 * y[0] * y[3] * y[3],
            k4 * y[5] * y[5] * s2,
        ];
        (r, kla * (po2 / hen - y[1]))
    }
}

/// Stoichiometry of the five differential rows over the five rates.
const AKZO_S: [[f64; 5]; 5] = [
    [-2.0, 1.0, -1.0, -1.0, 0.0],
    [-0.5, 0.0, 0.0, -1.0, -0.5],
    [1.0, -1.0, 1.0, 0.0, 0.0],
    [0.0, -1.0, 1.0, -2.0, 0.0],
    [0.0, 1.0, -1.0, 0.0, 1.0],
];

impl HandModel for ChemAkzo {
    fn names(&self) -> Vec<String> {
        names("y", 6)
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, true, true, true, true, false]
    }
    fn params(&self) -> Vec<f64> {
        vec![18.7, 0.58, 0.09, 0.42, 34.4, 3.3, 115.83, 0.9, 737.0]
    }
    fn start(&self, p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        let ks = p[6];
        y.copy_from_slice(&[0.444, 0.00123, 0.0, 0.007, 0.0, ks * 0.444 * 0.007]);
    }
    fn rhs(&self, t: f64, y: &[f64], _d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        if y[1] < 0.0 {
            return Err(EvalError::External {
                function: "sqrt".into(),
                message: "y2 < 0".into(),
                time: t,
            });
        }
        let (r, fin) = Self::rates(y, p);
        for i in 0..5 {
            out[i] = (0..5).map(|k| AKZO_S[i][k] * r[k]).sum::<f64>();
        }
        out[1] += fin;
        out[5] = p[6] * y[0] * y[3] - y[5];
        Ok(())
    }
    fn jac(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], w: &mut JacWriter) {
        let (kla, ks) = (p[5], p[6]);
        let dr = Self::rate_jac(y, p);
        for i in 0..5 {
            for j in 0..6 {
                let mut v: f64 = (0..5).map(|k| AKZO_S[i][k] * dr[k][j]).sum();
                if i == 1 && j == 1 {
                    v -= kla;
                }
                w.set(i, j, v);
            }
        }
        w.set(5, 0, ks * y[3]);
        w.set(5, 3, ks * y[0]);
        w.set(5, 5, -1.0);
    }
}

impl ChemAkzo {
    /// `dr[k][j]`: derivative of rate `k` with respect to `y_j`.
    pub fn rate_jac(y: &[f64], p: &[f64]) -> [[f64; 6]; 5] {
        let (k1, k2, k3, k4, kbig) = (p[0], p[1], p[2], p[3], p[4]);
        let s2 = y[1].max(0.0).sqrt();
        let inv = if s2 > 0.0 { 0.5 / s2 } else { 0.0 };
        let mut dr = [[0.0; 6]; 5];
        dr[0][0] = 4.0 * k1 * y[0].powi(3) * s2;
        dr[0][1] = k1 * y[0].powi(4) * inv;
        dr[1][2] = k2 * y[3];
        dr[1][3] = k2 * y[2];
        dr[2][0] = k2 / kbig * y[4];
        dr[2][4] = k2 / kbig * y[0];
        dr[3][0] = k3 * y[3] * y[3];
        dr[3][3] = 2.0 * k3 * y[0] * y[3];
        dr[4][5] = 2.0 * k4 * y[5] * s2;
        dr[4][1] = k4 * y[5] * y[5] * inv;
        dr
    }
}

/// Van der Pol oscillator `y1' = y2`, `y2' = mu (1 - y1²) y2 - y1`
/// (period about `(3 - 2 ln 2) mu`).
pub struct VanDerPol;

impl HandModel for VanDerPol {
    fn names(&self) -> Vec<String> {
        names("y", 2)
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, true]
    }
    fn params(&self) -> Vec<f64> {
        vec![1000.0]
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        y.copy_from_slice(&[2.0, 0.0]);
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = y[1];
        out[1] = p[0] * (1.0 - y[0] * y[0]) * y[1] - y[0];
        Ok(())
    }
    fn jac(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], w: &mut JacWriter) {
        w.set(0, 1, 1.0);
        w.set(1, 0, -2.0 * p[0] * y[0] * y[1] - 1.0);
        w.set(1, 1, p[0] * (1.0 - y[0] * y[0]));
    }
}

/// A chain of `nodes` heat capacitors `C T_i' = P [i = 0] + Q_{i-1} - Q_i`
/// with algebraic flows `0 = G (T_i - T_{i+1}) - Q_i` and a last flow to
/// ambient `0 = G_amb (T_last - T_amb) - Q_last`. Unknowns interleaved
/// `T1, Q1, T2, Q2, ...`; parameters `C G G_amb T_amb P`.
pub struct HeatChain {
    pub nodes: usize,
    /// Start temperature of node `i`.
    pub t_start: Vec<f64>,
    pub params: [f64; 5],
}

impl HeatChain {
    pub fn new(nodes: usize, t_start: Vec<f64>, params: [f64; 5]) -> Self {
        Self { nodes, t_start, params }
    }
}

impl HandModel for HeatChain {
    fn names(&self) -> Vec<String> {
        (1..=self.nodes)
            .flat_map(|i| [format!("T{i}"), format!("Q{i}")])
            .collect()
    }
    fn differential(&self) -> Vec<bool> {
        (0..2 * self.nodes).map(|k| k % 2 == 0).collect()
    }
    fn nominal(&self) -> Vec<f64> {
        (0..2 * self.nodes)
            .map(|k| if k % 2 == 0 { 300.0 } else { 100.0 })
            .collect()
    }
    fn params(&self) -> Vec<f64> {
        self.params.to_vec()
    }
    fn start(&self, _p: &[f64], y: &mut [f64], _d: &mut [f64]) {
        for i in 0..self.nodes {
            y[2 * i] = self.t_start[i];
            y[2 * i + 1] = 0.0;
        }
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        let (c, g, g_amb, t_amb, pw) = (p[0], p[1], p[2], p[3], p[4]);
        let n = self.nodes;
        for i in 0..n {
            let q_in = if i == 0 { pw } else { y[2 * i - 1] };
            out[2 * i] = (q_in - y[2 * i + 1]) / c;
            out[2 * i + 1] = if i + 1 < n {
                g * (y[2 * i] - y[2 * i + 2])
            } else {
                g_amb * (y[2 * i] - t_amb)
            } - y[2 * i + 1];
        }
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], p: &[f64], w: &mut JacWriter) {
        let (c, g, g_amb) = (p[0], p[1], p[2]);
        let n = self.nodes;
        for i in 0..n {
            if i > 0 {
                w.set(2 * i, 2 * i - 1, 1.0 / c);
            }
            w.set(2 * i, 2 * i + 1, -1.0 / c);
            if i + 1 < n {
                w.set(2 * i + 1, 2 * i, g);
                w.set(2 * i + 1, 2 * i + 2, -g);
            } else {
                w.set(2 * i + 1, 2 * i, g_amb);
            }
            w.set(2 * i + 1, 2 * i + 1, -1.0);
        }
    }
}

/// A heated room with an on/off thermostat and hysteresis:
/// `C T' = P u - G (T - T_a)`; `u` (discrete `d[0]`) switches off when
/// `T >= T_hi` and on when `T <= T_lo`. Parameters `C G P T_a T_lo T_hi T0`.
pub struct Thermostat;

impl HandModel for Thermostat {
    fn names(&self) -> Vec<String> {
        vec!["T".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true]
    }
    fn nominal(&self) -> Vec<f64> {
        vec![20.0]
    }
    fn params(&self) -> Vec<f64> {
        vec![100.0, 1.0, 40.0, 0.0, 19.0, 21.0, 15.0]
    }
    fn n_discrete(&self) -> usize {
        1
    }
    fn n_roots(&self) -> usize {
        2
    }
    fn start(&self, p: &[f64], y: &mut [f64], d: &mut [f64]) {
        y[0] = p[6];
        d[0] = 1.0;
    }
    fn rhs(&self, _t: f64, y: &[f64], d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = (p[2] * d[0] - p[1] * (y[0] - p[3])) / p[0];
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], p: &[f64], w: &mut JacWriter) {
        w.set(0, 0, -p[1] / p[0]);
    }
    fn roots(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], out: &mut [f64]) {
        out[0] = y[0] - p[4];
        out[1] = y[0] - p[5];
    }
    fn update_discrete(
        &self,
        _mode: EventMode,
        _t: f64,
        y: &mut [f64],
        d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
    ) -> bool {
        let on = d_pre[0] != 0.0;
        let new = if on && y[0] >= p[5] {
            0.0
        } else if !on && y[0] <= p[4] {
            1.0
        } else {
            d_pre[0]
        };
        let changed = new != d[0];
        d[0] = new;
        changed
    }
    fn extra_output_names(&self) -> Vec<String> {
        vec!["u".into()]
    }
    fn extra_outputs(&self, _t: f64, _y: &[f64], d: &[f64], _p: &[f64], out: &mut [f64]) {
        out[0] = d[0];
    }
}

/// A ball dropped from `h0` bouncing with restitution `e`: `h' = v`,
/// `v' = -g`; at `h <= 0` while falling, `v := -e v`. `d[0]` counts impacts.
/// Parameters `g e h0`.
pub struct BouncingBall;

impl HandModel for BouncingBall {
    fn names(&self) -> Vec<String> {
        vec!["h".into(), "v".into()]
    }
    fn differential(&self) -> Vec<bool> {
        vec![true, true]
    }
    fn params(&self) -> Vec<f64> {
        vec![9.81, 0.8, 1.0]
    }
    fn n_discrete(&self) -> usize {
        1
    }
    fn n_roots(&self) -> usize {
        1
    }
    fn start(&self, p: &[f64], y: &mut [f64], d: &mut [f64]) {
        y[0] = p[2];
        y[1] = 0.0;
        d[0] = 0.0;
    }
    fn rhs(&self, _t: f64, y: &[f64], _d: &[f64], p: &[f64], out: &mut [f64]) -> Result<(), EvalError> {
        out[0] = y[1];
        out[1] = -p[0];
        Ok(())
    }
    fn jac(&self, _t: f64, _y: &[f64], _d: &[f64], _p: &[f64], w: &mut JacWriter) {
        w.set(0, 1, 1.0);
    }
    fn roots(&self, _t: f64, y: &[f64], _d: &[f64], _p: &[f64], out: &mut [f64]) {
        out[0] = y[0];
    }
    fn update_discrete(
        &self,
        _mode: EventMode,
        _t: f64,
        y: &mut [f64],
        _d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
    ) -> bool {
        if y[0] <= 0.0 && y[1] < 0.0 {
            y[1] *= -p[1];
            d[0] += 1.0;
            true
        } else {
            false
        }
    }
    fn extra_output_names(&self) -> Vec<String> {
        vec!["impacts".into()]
    }
    fn extra_outputs(&self, _t: f64, _y: &[f64], d: &[f64], _p: &[f64], out: &mut [f64]) {
        out[0] = d[0];
    }
}

/// The same problems written directly as diffsol closures (`OdeBuilder`
/// with rhs, Jacobian-vector product and mass), the baseline the generic
/// adapter is measured against. diffsol detects the Jacobian's sparsity from
/// the products; the iteration matrix is factorised by the simulator's own
/// sparse or dense LU ([`crate::LinearSolverChoice`]), so that a comparison
/// with a compiled model uses the same linear algebra on both sides.
pub mod baseline {
    use crate::adapter::{DenseLu, SparseLu};
    use crate::LinearSolverChoice;
    use diffsol::{FaerSparseMat, OdeBuilder, OdeSolverMethod, OdeSolverStopReason, VectorCommon};
    // `faer::Mat` is the inner type of `FaerVec`.

    type M = FaerSparseMat<f64>;

    /// Final state, step count and mean wall time of one solve (problem
    /// construction, including diffsol's sparsity detection, excluded), or
    /// the diffsol error text.
    pub type Outcome = Result<(Vec<f64>, usize, std::time::Duration), String>;

    /// Solves `reps` times from the problem's initial state (state creation
    /// and consistent initialisation included in the timing) with the LU
    /// `lin` resolves to for `n` unknowns (`Auto` as for a full Jacobian).
    fn solve_reps<E>(
        problem: &diffsol::OdeSolverProblem<E>,
        t_end: f64,
        reps: usize,
        lin: LinearSolverChoice,
    ) -> Outcome
    where
        E: diffsol::OdeEquationsImplicit<T = f64, V = diffsol::FaerVec<f64>, M = M, C = diffsol::FaerContext>,
    {
        let n = diffsol::Op::nstates(&problem.eqn);
        if lin.resolve(n, n * n) {
            solve_reps_with::<E, DenseLu>(problem, t_end, reps)
        } else {
            solve_reps_with::<E, SparseLu>(problem, t_end, reps)
        }
    }

    fn solve_reps_with<E, LS>(problem: &diffsol::OdeSolverProblem<E>, t_end: f64, reps: usize) -> Outcome
    where
        E: diffsol::OdeEquationsImplicit<T = f64, V = diffsol::FaerVec<f64>, M = M, C = diffsol::FaerContext>,
        LS: diffsol_la::LinearSolver<M> + Default,
    {
        let reps = reps.max(1);
        let t0 = std::time::Instant::now();
        let mut last = None;
        for _ in 0..reps {
            let mut s = problem.bdf::<LS>().map_err(|e| e.to_string())?;
            s.set_stop_time(t_end).map_err(|e| e.to_string())?;
            loop {
                match s.step().map_err(|e| e.to_string())? {
                    OdeSolverStopReason::TstopReached => break,
                    _ => continue,
                }
            }
            let st = s.state();
            last = Some((
                st.y.inner().col_as_slice(0).to_vec(),
                s.get_statistics().number_of_steps,
            ));
        }
        let (y, steps) = last.expect("reps >= 1");
        Ok((y, steps, t0.elapsed() / reps as u32))
    }

    pub fn robertson(rtol: f64, atol: &[f64], t_end: f64, reps: usize, lin: LinearSolverChoice) -> Outcome {
        let problem = OdeBuilder::<M>::new()
            .rtol(rtol)
            .atol(atol.to_vec())
            .p([0.04, 3e7, 1e4])
            .rhs_implicit(
                |y, p, _t, f| {
                    f[0] = -p[0] * y[0] + p[2] * y[1] * y[2];
                    f[1] = p[0] * y[0] - p[2] * y[1] * y[2] - p[1] * y[1] * y[1];
                    f[2] = y[0] + y[1] + y[2] - 1.0;
                },
                |y, p, _t, v, f| {
                    f[0] = -p[0] * v[0] + p[2] * (y[2] * v[1] + y[1] * v[2]);
                    f[1] = p[0] * v[0] - p[2] * (y[2] * v[1] + y[1] * v[2]) - 2.0 * p[1] * y[1] * v[1];
                    f[2] = v[0] + v[1] + v[2];
                },
            )
            .mass(|v, _p, _t, beta, y| {
                y[0] = v[0] + beta * y[0];
                y[1] = v[1] + beta * y[1];
                y[2] *= beta;
            })
            .init(|_p, _t, y| y.copy_from_slice(&[1.0, 0.0, 0.0]), 3)
            .build()
            .map_err(|e| e.to_string())?;
        let mut problem = problem;
        problem.ode_options.max_number_timesteps = usize::MAX;
        solve_reps(&problem, t_end, reps, lin)
    }

    pub fn van_der_pol(rtol: f64, atol: f64, t_end: f64, reps: usize, lin: LinearSolverChoice) -> Outcome {
        let problem = OdeBuilder::<M>::new()
            .rtol(rtol)
            .atol([atol])
            .p([1000.0])
            .rhs_implicit(
                |y, p, _t, f| {
                    f[0] = y[1];
                    f[1] = p[0] * (1.0 - y[0] * y[0]) * y[1] - y[0];
                },
                |y, p, _t, v, f| {
                    f[0] = v[1];
                    f[1] = (-2.0 * p[0] * y[0] * y[1] - 1.0) * v[0] + p[0] * (1.0 - y[0] * y[0]) * v[1];
                },
            )
            .init(|_p, _t, y| y.copy_from_slice(&[2.0, 0.0]), 2)
            .build()
            .map_err(|e| e.to_string())?;
        let mut problem = problem;
        problem.ode_options.max_number_timesteps = usize::MAX;
        solve_reps(&problem, t_end, reps, lin)
    }

    /// CHEMAKZO with the parameters of [`super::ChemAkzo`].
    pub fn chemakzo(rtol: f64, atol: f64, t_end: f64, reps: usize, lin: LinearSolverChoice) -> Outcome {
        use super::HandModel;
        let p = super::ChemAkzo.params();
        let mut y0 = vec![0.0; 6];
        super::ChemAkzo.start(&p, &mut y0, &mut []);
        let problem = OdeBuilder::<M>::new()
            .rtol(rtol)
            .atol([atol])
            .p(p)
            .rhs_implicit(
                |y, p, _t, f| {
                    let (r, fin) = super::ChemAkzo::rates(y, p);
                    f[0] = -2.0 * r[0] + r[1] - r[2] - r[3];
                    f[1] = -0.5 * r[0] - r[3] - 0.5 * r[4] + fin;
                    f[2] = r[0] - r[1] + r[2];
                    f[3] = -r[1] + r[2] - 2.0 * r[3];
                    f[4] = r[1] - r[2] + r[4];
                    f[5] = p[6] * y[0] * y[3] - y[5];
                },
                |y, p, _t, v, f| {
                    let dr = super::ChemAkzo::rate_jac(y, p);
                    let drv: Vec<f64> = (0..5).map(|k| (0..6).map(|j| dr[k][j] * v[j]).sum()).collect();
                    f[0] = -2.0 * drv[0] + drv[1] - drv[2] - drv[3];
                    f[1] = -0.5 * drv[0] - drv[3] - 0.5 * drv[4] - p[5] * v[1];
                    f[2] = drv[0] - drv[1] + drv[2];
                    f[3] = -drv[1] + drv[2] - 2.0 * drv[3];
                    f[4] = drv[1] - drv[2] + drv[4];
                    f[5] = p[6] * (y[3] * v[0] + y[0] * v[3]) - v[5];
                },
            )
            .mass(|v, _p, _t, beta, y| {
                for i in 0..5 {
                    y[i] = v[i] + beta * y[i];
                }
                y[5] *= beta;
            })
            .init(move |_p, _t, y| y.copy_from_slice(&y0), 6)
            .build()
            .map_err(|e| e.to_string())?;
        let mut problem = problem;
        problem.ode_options.max_number_timesteps = usize::MAX;
        solve_reps(&problem, t_end, reps, lin)
    }

    /// HIRES with the rate constants of [`super::HIRES_K`], to `t_end` from
    /// the test set's initial state.
    pub fn hires(rtol: f64, atol: f64, t_end: f64, reps: usize, lin: LinearSolverChoice) -> Outcome {
        let problem = OdeBuilder::<M>::new()
            .rtol(rtol)
            .atol([atol])
            .p(super::HIRES_K)
            .rhs_implicit(
                |y, k, _t, f| {
                    f[0] = -k[0] * y[0] + k[1] * y[1] + k[5] * y[2] + k[9];
                    f[1] = k[0] * y[0] - (k[1] + k[2]) * y[1];
                    f[2] = -(k[5] + k[0]) * y[2] + k[1] * y[3] + k[4] * y[4];
                    f[3] = k[2] * y[1] + k[0] * y[2] - (k[3] + k[1]) * y[3];
                    f[4] = -(k[4] + k[0]) * y[4] + k[1] * (y[5] + y[6]);
                    f[5] = -k[6] * y[5] * y[7] + k[7] * y[3] + k[0] * y[4] - k[1] * y[5] + k[7] * y[6];
                    f[6] = k[6] * y[5] * y[7] - (k[1] + k[7] + k[8]) * y[6];
                    f[7] = -k[6] * y[5] * y[7] + (k[1] + k[7] + k[8]) * y[6];
                },
                |y, k, _t, v, f| {
                    let bind = k[6] * (y[7] * v[5] + y[5] * v[7]);
                    f[0] = -k[0] * v[0] + k[1] * v[1] + k[5] * v[2];
                    f[1] = k[0] * v[0] - (k[1] + k[2]) * v[1];
                    f[2] = -(k[5] + k[0]) * v[2] + k[1] * v[3] + k[4] * v[4];
                    f[3] = k[2] * v[1] + k[0] * v[2] - (k[3] + k[1]) * v[3];
                    f[4] = -(k[4] + k[0]) * v[4] + k[1] * (v[5] + v[6]);
                    f[5] = -bind + k[7] * v[3] + k[0] * v[4] - k[1] * v[5] + k[7] * v[6];
                    f[6] = bind - (k[1] + k[7] + k[8]) * v[6];
                    f[7] = -bind + (k[1] + k[7] + k[8]) * v[6];
                },
            )
            .init(|_p, _t, y| y.copy_from_slice(&super::HIRES_Y0), 8)
            .build()
            .map_err(|e| e.to_string())?;
        let mut problem = problem;
        problem.ode_options.max_number_timesteps = usize::MAX;
        solve_reps(&problem, t_end, reps, lin)
    }

    /// POLLU with the constants of [`super::POLLU_K`], from the test set's initial state.
    pub fn pollution(rtol: f64, atol: f64, t_end: f64, reps: usize, lin: LinearSolverChoice) -> Outcome {
        let mut y0 = [0.0; 20];
        for (i, v) in [(1, 0.2), (3, 0.04), (6, 0.1), (7, 0.3), (8, 0.01), (16, 0.007)] {
            y0[i] = v;
        }
        let problem = OdeBuilder::<M>::new()
            .rtol(rtol)
            .atol([atol])
            .p(super::POLLU_K)
            .rhs_implicit(
                |y, k, _t, f| {
                    let mut r = [0.0; 25];
                    super::pollu_rates(k, y, None, &mut r);
                    super::pollu_combine(&r, f);
                },
                |y, k, _t, v, f| {
                    let mut r = [0.0; 25];
                    super::pollu_rates(k, y, Some(v), &mut r);
                    super::pollu_combine(&r, f);
                },
            )
            .init(move |_p, _t, y| y.copy_from_slice(&y0), 20)
            .build()
            .map_err(|e| e.to_string())?;
        let mut problem = problem;
        problem.ode_options.max_number_timesteps = usize::MAX;
        solve_reps(&problem, t_end, reps, lin)
    }

    /// OREGO (the Oregonator) with the test set's constants, from (1, 2, 3).
    pub fn orego(rtol: f64, atol: f64, t_end: f64, reps: usize, lin: LinearSolverChoice) -> Outcome {
        let problem = OdeBuilder::<M>::new()
            .rtol(rtol)
            .atol([atol])
            .p([77.27, 8.375e-6, 0.161])
            .rhs_implicit(
                |y, p, _t, f| {
                    f[0] = p[0] * (y[1] + y[0] * (1.0 - p[1] * y[0] - y[1]));
                    f[1] = (y[2] - (1.0 + y[0]) * y[1]) / p[0];
                    f[2] = p[2] * (y[0] - y[2]);
                },
                |y, p, _t, v, f| {
                    f[0] = p[0] * ((1.0 - 2.0 * p[1] * y[0] - y[1]) * v[0] + (1.0 - y[0]) * v[1]);
                    f[1] = (v[2] - y[1] * v[0] - (1.0 + y[0]) * v[1]) / p[0];
                    f[2] = p[2] * (v[0] - v[2]);
                },
            )
            .init(|_p, _t, y| y.copy_from_slice(&[1.0, 2.0, 3.0]), 3)
            .build()
            .map_err(|e| e.to_string())?;
        let mut problem = problem;
        problem.ode_options.max_number_timesteps = usize::MAX;
        solve_reps(&problem, t_end, reps, lin)
    }
}

/// Mixed error significant correct digits (Bari test set):
/// `-log10 max_i |y_i - ref_i| / (atol/rtol + |ref_i|)`.
pub fn mescd(y: &[f64], reference: &[f64], atol: f64, rtol: f64) -> f64 {
    let m = y
        .iter()
        .zip(reference)
        .map(|(a, r)| (a - r).abs() / (atol / rtol + r.abs()))
        .fold(0.0, f64::max);
    -m.log10()
}

/// The 100-unknown thermal chain of the restart benchmark: 50 capacitors
/// (5 kJ/K) joined by 20 W/K, the last one losing heat to 273.15 K
/// ambient through 5 W/K, heated at node 1 by `P` (parameter 4).
pub fn bench_chain() -> HeatChain {
    let nodes = 50;
    let t_start = (0..nodes).map(|i| 293.15 + 0.2 * i as f64).collect();
    HeatChain::new(nodes, t_start, [5.0e3, 20.0, 5.0, 273.15, 500.0])
}

/// Mean times of one numeric factorisation plus one solve, and of one solve
/// alone, of an `n x n` matrix with the Jacobian pattern `pat` (and the full
/// diagonal, as in the iteration matrix `M - h*gamma*J`), with the sparse and
/// with the dense LU of the simulator: `[(sparse, dense); 2]`, factorisation
/// first. A run solves several times per factorisation (once per Newton
/// iteration), so both matter. The symbolic analysis and all
/// allocation happen once, outside the timing, as in a run. The values are
/// fixed pseudo-random numbers with a dominant diagonal, so that pivoting
/// keeps the natural order; the cost of either LU depends on the pattern,
/// not on the values.
pub fn lu_times(pat: &CscPattern, reps: usize) -> [(std::time::Duration, std::time::Duration); 2] {
    use crate::adapter::{DenseLu, FixedOp, SparseLu, C, M, V};
    use diffsol::{Matrix, Vector, VectorCommon};
    use diffsol_la::LinearSolver;
    use faer::sparse::{Pair, SymbolicSparseColMat};

    let n = pat.n;
    let mut pairs: Vec<Pair<usize, usize>> = (0..n).map(|i| Pair::new(i, i)).collect();
    for j in 0..n {
        for k in pat.col_ptr[j]..pat.col_ptr[j + 1] {
            pairs.push(Pair::new(pat.row_idx[k], j));
        }
    }
    let (sym, _) = SymbolicSparseColMat::try_new_from_indices(n, n, &pairs).expect("valid pattern");
    let mut a = M::new_from_sparsity(n, n, Some(sym.clone()), C::default());
    let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
    {
        let (cp, ri) = (sym.col_ptr(), sym.row_idx());
        let vals = a.inner_mut()[0].val_mut();
        for j in 0..n {
            for q in cp[j]..cp[j + 1] {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                let r = (seed >> 11) as f64 / (1u64 << 53) as f64;
                vals[q] = if ri[q] == j { 2.0 * n as f64 } else { r - 0.5 };
            }
        }
    }
    let op = FixedOp(a);
    fn time<LS: LinearSolver<M> + Default>(
        op: &FixedOp,
        n: usize,
        reps: usize,
    ) -> (std::time::Duration, std::time::Duration) {
        let mut lu = LS::default();
        lu.set_sparsity(op);
        let mut x = V::zeros(n, C::default());
        let reps = reps.max(1);
        let t0 = std::time::Instant::now();
        for _ in 0..reps {
            lu.set_linearisation(op);
            x.inner_mut().col_as_slice_mut(0).fill(1.0);
            lu.solve_in_place(&mut x).expect("solves");
        }
        let factor = t0.elapsed() / reps as u32;
        let t0 = std::time::Instant::now();
        for _ in 0..reps {
            x.inner_mut().col_as_slice_mut(0).fill(1.0);
            lu.solve_in_place(&mut x).expect("solves");
        }
        let solve = t0.elapsed() / reps as u32;
        assert!(
            x.inner().col_as_slice(0).iter().all(|v| v.is_finite()),
            "finite solution"
        );
        (factor, solve)
    }
    let (sf, ss) = time::<SparseLu>(&op, n, reps);
    let (df, ds) = time::<DenseLu>(&op, n, reps);
    [(sf, df), (ss, ds)]
}
