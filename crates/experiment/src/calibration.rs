//! Calibration: free parameters fitted so that KPIs of named cases match their targets.
//!
//! The fit is the `levenberg-marquardt` crate (MINPACK's `lmder`) on the weighted residuals
//! `w_i (model_i − target_i)` plus one residual `(x − mean) / sd` per Gaussian prior. Bounds are
//! kept by MINUIT's transforms: the solver moves an unbounded `u` and the model sees
//!
//! - both bounds: `x = lo + (hi − lo) (1 + sin u) / 2`;
//! - a lower bound only: `x = lo + s (√(u² + 1) − 1)`; an upper bound only: `x = hi − s (√(u² + 1) − 1)`;
//! - none: `x = s u`,
//!
//! with `s` the magnitude of the start, so every `x` the model sees is inside its bounds.
//!
//! The solver's Jacobian is forward differences in `u` (step `fd_step · max(|u|, 1)`); the
//! statistics use a Jacobian in the physical parameters at the optimum (step `fd_step · |x|`,
//! taken away from a bound it would cross). Each difference is a batch of runs, one per
//! (parameter, case, ambient), computed in parallel on the caller's rayon pool and collected in
//! a fixed order, so the result does not depend on the thread count.
//!
//! Standard errors: `cov = s² (JᵀJ)⁻¹` with `J` the Jacobian of the weighted residuals and
//! `s² = SSQ / (m − n)` the residual variance (m residuals, n parameters). With `m = n` there is
//! no residual variance and the weights are taken as 1/σ (`s² = 1`); the outputs say which.
//! `(JᵀJ)⁻¹` comes from the SVD of the Jacobian scaled by the fitted values (relative
//! sensitivities), whose singular values also show the directions the targets do not see.

use std::cell::RefCell;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra034::{DMatrix, DVector, Dyn, Owned};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backend::{Backend, RunRequest};
use crate::error::ExperimentError;
use crate::kpi::{kpis, Kpis};
use crate::output::{csv_f, OutputDir};
use crate::schema::{Calibration, Experiment, FreeParameter};

/// Singular values below this fraction of the largest are treated as zero when inverting JᵀJ.
const RANK_CUTOFF: f64 = 1e-13;

/// One fitted parameter, in its declared unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedParameter {
    pub name: String,
    pub unit: String,
    pub start: f64,
    pub fitted: f64,
    /// One standard error (infinite for a direction the targets do not see).
    pub std_error: f64,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    /// Gaussian prior `(mean, sd)` in the declared unit.
    pub prior: Option<(f64, f64)>,
    /// The fitted value in SI, as the model receives it.
    pub fitted_si: f64,
}

/// One row of the residual table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResidualRow {
    /// The target's name, or `prior:NAME` for a prior.
    pub target: String,
    /// The case (empty for a prior).
    pub case: String,
    /// NaN for a prior.
    pub ambient_C: f64,
    /// The KPI name (empty for a prior).
    pub kpi: String,
    /// The model's value at the fit (for a prior: the fitted parameter, declared unit).
    pub model: f64,
    /// The target value (for a prior: its mean).
    pub value: f64,
    /// The weight (for a prior: 1/sd).
    pub weight: f64,
    /// `weight × (model − value)`.
    pub residual: f64,
}

/// Everything a calibration produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRecord {
    pub parameters: Vec<FittedParameter>,
    /// Targets in file order, then the priors in parameter order.
    pub residuals: Vec<ResidualRow>,
    /// Weighted sum of squares at the start and at the fit.
    pub start_ssq: f64,
    pub ssq: f64,
    /// Residuals minus parameters.
    pub dof: usize,
    /// The factor s² of the covariance: SSQ / dof, or 1 when dof = 0.
    pub residual_variance: f64,
    /// Whether the covariance is scaled by the residual variance (dof > 0).
    pub scaled_by_residual_variance: bool,
    /// Correlations of the fitted parameters (NaN where a standard error is infinite).
    pub correlation: Vec<Vec<f64>>,
    /// Singular values of the Jacobian scaled by the fitted values, largest first.
    pub singular_values: Vec<f64>,
    /// The identifiability warnings (empty: none).
    pub warnings: Vec<String>,
    /// Why the solver stopped.
    pub termination: String,
    /// Residual evaluations of the solver.
    pub evaluations: usize,
    /// Simulations run for the whole calibration.
    pub runs: usize,
}

impl CalibrationRecord {
    /// The fitted values as overrides `(name, SI value)`.
    pub fn overrides(&self) -> Vec<(String, f64)> {
        self.parameters.iter().map(|p| (p.name.clone(), p.fitted_si)).collect()
    }
}

/// MINUIT's bound transform of one parameter (see the module documentation).
#[derive(Debug, Clone, Copy)]
enum Transform {
    Box { lo: f64, hi: f64 },
    Lower { lo: f64, s: f64 },
    Upper { hi: f64, s: f64 },
    Free { s: f64 },
}

impl Transform {
    fn of(p: &FreeParameter) -> Self {
        let mag = if p.start != 0.0 { p.start.abs() } else { 1.0 };
        match (p.lo, p.hi) {
            (Some(lo), Some(hi)) => Transform::Box { lo, hi },
            (Some(lo), None) => Transform::Lower {
                lo,
                s: mag.max(p.start - lo),
            },
            (None, Some(hi)) => Transform::Upper {
                hi,
                s: mag.max(hi - p.start),
            },
            (None, None) => Transform::Free { s: mag },
        }
    }

    fn x(&self, u: f64) -> f64 {
        match *self {
            Transform::Box { lo, hi } => lo + (hi - lo) * 0.5 * (1.0 + u.sin()),
            Transform::Lower { lo, s } => lo + s * ((u * u + 1.0).sqrt() - 1.0),
            Transform::Upper { hi, s } => hi - s * ((u * u + 1.0).sqrt() - 1.0),
            Transform::Free { s } => s * u,
        }
    }

    fn u(&self, x: f64) -> f64 {
        match *self {
            Transform::Box { lo, hi } => (2.0 * (x - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0).asin(),
            Transform::Lower { lo, s } => {
                let a = (x - lo) / s + 1.0;
                (a * a - 1.0).max(0.0).sqrt()
            }
            Transform::Upper { hi, s } => {
                let a = (hi - x) / s + 1.0;
                (a * a - 1.0).max(0.0).sqrt()
            }
            Transform::Free { s } => x / s,
        }
    }
}

/// One (case, ambient) the targets need: a single run per parameter vector.
struct Group {
    case: String,
    ambient_C: f64,
    req: RunRequest,
}

/// Runs the groups at given parameter vectors, in parallel, with one simulator per worker.
struct Evaluator<'a, B: Backend> {
    exp: &'a Experiment,
    cal: &'a Calibration,
    backend: &'a B,
    groups: Vec<Group>,
    /// The group of each target.
    target_group: Vec<usize>,
    /// The KPI index of each target, resolved once (the schema checked the names).
    target_kpi: Vec<usize>,
    idle: Mutex<Vec<B::Sim>>,
    runs: AtomicUsize,
}

impl<B: Backend> Evaluator<'_, B> {
    fn run(&self, g: &Group, x: &[f64]) -> Result<Kpis, String> {
        let mut req = g.req.clone();
        // Last, so that the free values win over the scenario's and the case's overrides.
        req.overrides
            .extend(self.cal.parameters.iter().zip(x).map(|(p, v)| (p.name.clone(), *v)));
        let taken = self.idle.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut sim = match taken {
            Some(s) => s,
            None => self.backend.new_sim().map_err(|e| e.to_string())?,
        };
        let r = self.backend.run(&mut sim, &req);
        self.idle.lock().unwrap_or_else(|e| e.into_inner()).push(sim);
        self.runs.fetch_add(1, Ordering::Relaxed);
        let out = r.map_err(|e| {
            let at: Vec<String> = self
                .cal
                .parameters
                .iter()
                .zip(x)
                .map(|(p, v)| format!("{} = {}", p.name, p.from_si(*v)))
                .collect();
            format!(
                "case `{}` at {} °C failed at {}: {e}",
                g.case,
                g.ambient_C,
                at.join(", ")
            )
        })?;
        let meta = crate::kpi::RunMeta {
            t0: req.t0,
            t_end: out.final_state.t,
            repeat: self.exp.scenario.repeat as f64,
            ambient_K: req.ambient_K,
        };
        Ok(kpis(self.exp, &out.measured, &meta))
    }

    /// The model value of every target at each parameter vector of `xs` (SI).
    fn values(&self, xs: &[Vec<f64>]) -> Result<Vec<Vec<f64>>, String> {
        let ng = self.groups.len();
        let jobs: Vec<(usize, usize)> = (0..xs.len()).flat_map(|i| (0..ng).map(move |g| (i, g))).collect();
        let results: Vec<Result<Kpis, String>> = jobs
            .par_iter()
            .map(|&(i, g)| self.run(&self.groups[g], &xs[i]))
            .collect();
        // The first failure in job order, not in completion order, so the message is deterministic.
        let k: Vec<Kpis> = results.into_iter().collect::<Result<_, _>>()?;
        (0..xs.len())
            .map(|i| {
                self.cal
                    .targets
                    .iter()
                    .zip(self.target_group.iter().zip(&self.target_kpi))
                    .map(|(t, (&g, &j))| {
                        Some(k[i * ng + g][j]).filter(|v| v.is_finite()).ok_or_else(|| {
                            format!(
                                "target `{}`: the KPI `{}` is not defined for case `{}` (no distance or energy?)",
                                t.name, t.kpi, t.case
                            )
                        })
                    })
                    .collect()
            })
            .collect()
    }

    /// Weighted residuals of the targets, then of the priors.
    fn residuals(&self, x: &[f64], values: &[f64]) -> Vec<f64> {
        let mut r: Vec<f64> = self
            .cal
            .targets
            .iter()
            .zip(values)
            .map(|(t, v)| t.weight * (v - t.value))
            .collect();
        for (p, xi) in self.cal.parameters.iter().zip(x) {
            if let Some((mean, sd)) = p.prior {
                r.push((xi - mean) / sd);
            }
        }
        r
    }

    /// Residuals at each of `xs`.
    fn residuals_at(&self, xs: &[Vec<f64>]) -> Result<Vec<Vec<f64>>, String> {
        let values = self.values(xs)?;
        Ok(xs.iter().zip(&values).map(|(x, v)| self.residuals(x, v)).collect())
    }
}

/// The problem the solver sees: residuals over the transformed parameters `u`.
struct Problem<'e, 'a, B: Backend> {
    ev: &'e Evaluator<'a, B>,
    tf: Vec<Transform>,
    u: DVector<f64>,
    fd_step: f64,
    /// The residuals at the last point evaluated, so the Jacobian there costs n runs, not n + 1.
    last: RefCell<Option<(DVector<f64>, DVector<f64>)>>,
    /// The first failure; the solver then stops (it sees `None`).
    error: RefCell<Option<String>>,
    evaluations: RefCell<usize>,
}

impl<B: Backend> Problem<'_, '_, B> {
    fn x_of(&self, u: &[f64]) -> Vec<f64> {
        self.tf.iter().zip(u).map(|(t, u)| t.x(*u)).collect()
    }

    fn fail(&self, e: String) {
        self.error.borrow_mut().get_or_insert(e);
    }
}

impl<B: Backend> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, '_, B> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, u: &DVector<f64>) {
        self.u.copy_from(u);
    }

    fn params(&self) -> DVector<f64> {
        self.u.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        if self.error.borrow().is_some() {
            return None;
        }
        *self.evaluations.borrow_mut() += 1;
        let x = self.x_of(self.u.as_slice());
        match self.ev.residuals_at(&[x]) {
            Ok(mut r) => {
                let r = DVector::from_vec(r.remove(0));
                *self.last.borrow_mut() = Some((self.u.clone(), r.clone()));
                Some(r)
            }
            Err(e) => {
                self.fail(e);
                None
            }
        }
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        if self.error.borrow().is_some() {
            return None;
        }
        let n = self.u.len();
        let steps: Vec<f64> = self.u.iter().map(|u| self.fd_step * u.abs().max(1.0)).collect();
        let mut points: Vec<Vec<f64>> = (0..n)
            .map(|j| {
                let mut u = self.u.clone();
                u[j] += steps[j];
                self.x_of(u.as_slice())
            })
            .collect();
        let cached = self
            .last
            .borrow()
            .as_ref()
            .filter(|(u, _)| u == &self.u)
            .map(|(_, r)| r.clone());
        if cached.is_none() {
            points.push(self.x_of(self.u.as_slice()));
        }
        let mut rs = match self.ev.residuals_at(&points) {
            Ok(rs) => rs,
            Err(e) => {
                self.fail(e);
                return None;
            }
        };
        let r0 = match cached {
            Some(r) => r,
            None => DVector::from_vec(rs.pop().unwrap_or_default()),
        };
        let mut jac = DMatrix::zeros(r0.len(), n);
        for (j, r) in rs.iter().enumerate() {
            for (i, ri) in r.iter().enumerate() {
                jac[(i, j)] = (ri - r0[i]) / steps[j];
            }
        }
        Some(jac)
    }
}

/// Fits the calibration of `exp` on `backend`, on the current rayon pool.
pub fn calibrate<B: Backend>(
    exp: &Experiment,
    cal: &Calibration,
    backend: &B,
) -> Result<CalibrationRecord, ExperimentError> {
    let err = |reason: String| ExperimentError::Calibration { reason };
    let mut groups: Vec<Group> = Vec::new();
    let mut target_group = Vec::new();
    for t in &cal.targets {
        let found = groups
            .iter()
            .position(|g| g.case == t.case && (g.ambient_C - t.ambient_C).abs() < 1e-9);
        let g = match found {
            Some(g) => g,
            None => {
                let case = exp
                    .cases
                    .iter()
                    .find(|c| c.name == t.case)
                    .ok_or_else(|| err(format!("target `{}` names no case `{}`", t.name, t.case)))?;
                let req = crate::runner::single_request(exp, backend, case, t.ambient_C);
                groups.push(Group {
                    case: t.case.clone(),
                    ambient_C: t.ambient_C,
                    req,
                });
                groups.len() - 1
            }
        };
        target_group.push(g);
    }
    let ev = Evaluator {
        exp,
        cal,
        backend,
        groups,
        target_group,
        target_kpi: cal
            .targets
            .iter()
            .map(|t| {
                exp.kpi_index(&t.kpi)
                    .ok_or_else(|| err(format!("target `{}` names no KPI `{}`", t.name, t.kpi)))
            })
            .collect::<Result<_, _>>()?,
        idle: Mutex::new(Vec::new()),
        runs: AtomicUsize::new(0),
    };
    let tf: Vec<Transform> = cal.parameters.iter().map(Transform::of).collect();
    let x0: Vec<f64> = cal.parameters.iter().map(|p| p.start).collect();
    let u0 = DVector::from_iterator(tf.len(), tf.iter().zip(&x0).map(|(t, x)| t.u(*x)));
    let n = tf.len();
    let problem = Problem {
        ev: &ev,
        tf: tf.clone(),
        u: u0,
        fd_step: cal.fd_step,
        last: RefCell::new(None),
        error: RefCell::new(None),
        evaluations: RefCell::new(0),
    };
    let start_r = ev.residuals_at(std::slice::from_ref(&x0)).map_err(err)?;
    let start_ssq = ssq(&start_r[0]);
    let patience = cal.max_evaluations.div_ceil(n + 1).max(1);
    let solver = LevenbergMarquardt::new()
        .with_ftol(cal.tolerance)
        .with_xtol(cal.tolerance)
        .with_patience(patience);
    let (problem, report) = solver.minimize(problem);
    if let Some(e) = problem.error.borrow_mut().take() {
        return Err(err(e));
    }
    if let TerminationReason::User(what) | TerminationReason::WrongDimensions(what) = report.termination {
        return Err(err(format!("the solver stopped: {what}")));
    }
    let termination = termination_text(&report.termination);
    let evaluations = *problem.evaluations.borrow();
    let x: Vec<f64> = problem.x_of(problem.u.as_slice());

    // The residuals and the physical Jacobian at the fit, in one parallel batch.
    let scale: Vec<f64> = x.iter().map(|v| if *v != 0.0 { v.abs() } else { 1.0 }).collect();
    let steps: Vec<f64> = cal
        .parameters
        .iter()
        .zip(&x)
        .zip(&scale)
        .map(|((p, xi), s)| {
            let h = cal.fd_step * s;
            if p.hi.is_some_and(|hi| xi + h > hi) {
                -h
            } else {
                h
            }
        })
        .collect();
    let mut points = vec![x.clone()];
    for j in 0..n {
        let mut xj = x.clone();
        xj[j] += steps[j];
        points.push(xj);
    }
    let values = ev.values(&points).map_err(err)?;
    let rs: Vec<Vec<f64>> = points.iter().zip(&values).map(|(p, v)| ev.residuals(p, v)).collect();
    let r = &rs[0];
    let m = r.len();
    let mut js = DMatrix::zeros(m, n);
    for j in 0..n {
        for i in 0..m {
            // Scaled by the parameter's magnitude: the sensitivity to a relative change.
            js[(i, j)] = (rs[j + 1][i] - r[i]) / steps[j] * scale[j];
        }
    }
    let fit_ssq = ssq(r);
    let dof = m.saturating_sub(n);
    let scaled = dof > 0;
    let s2 = if scaled { fit_ssq / dof as f64 } else { 1.0 };

    let stats = statistics(&js, &scale, s2);
    let names: Vec<&str> = cal.parameters.iter().map(|p| p.name.as_str()).collect();
    let mut warnings = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let c = stats.correlation[i][j];
            if c.abs() > cal.correlation_limit {
                warnings.push(format!(
                    "`{}` and `{}` are correlated {c:+.4}: the targets cannot separate them",
                    names[i], names[j]
                ));
            }
        }
    }
    let smax = stats.singular_values.first().copied().unwrap_or(0.0);
    for (k, sv) in stats.singular_values.iter().enumerate() {
        if smax == 0.0 || *sv < cal.singular_limit * smax {
            let dir: Vec<String> = stats.directions[k]
                .iter()
                .zip(&names)
                .filter(|(c, _)| c.abs() > 0.1)
                .map(|(c, n)| format!("{c:+.3}·{n}"))
                .collect();
            warnings.push(format!(
                "singular value {} of the scaled Jacobian is {:.3e} of the largest: the targets do not see the relative change {}",
                k + 1,
                if smax > 0.0 { sv / smax } else { 0.0 },
                dir.join(" ")
            ));
        }
    }
    for (j, p) in cal.parameters.iter().enumerate() {
        if js.column(j).iter().all(|v| *v == 0.0) {
            warnings.push(format!(
                "`{}` changes no target: it is not identifiable from them",
                p.name
            ));
        }
        if let (Some(lo), Some(hi)) = (p.lo, p.hi) {
            let near = 1e-6 * (hi - lo);
            if x[j] - lo < near || hi - x[j] < near {
                warnings.push(format!(
                    "`{}` ends at a bound: the targets push it beyond its range",
                    p.name
                ));
            }
        }
    }

    let parameters = cal
        .parameters
        .iter()
        .zip(&x)
        .zip(&stats.std_error)
        .map(|((p, xi), se)| FittedParameter {
            name: p.name.clone(),
            unit: p.unit.clone(),
            start: p.from_si(p.start),
            fitted: p.from_si(*xi),
            std_error: se / p.scale,
            lo: p.lo.map(|v| p.from_si(v)),
            hi: p.hi.map(|v| p.from_si(v)),
            prior: p.prior.map(|(m, sd)| (p.from_si(m), sd / p.scale)),
            fitted_si: *xi,
        })
        .collect::<Vec<_>>();
    let mut residuals: Vec<ResidualRow> = cal
        .targets
        .iter()
        .zip(&values[0])
        .zip(r)
        .map(|((t, v), ri)| ResidualRow {
            target: t.name.clone(),
            case: t.case.clone(),
            ambient_C: t.ambient_C,
            kpi: t.kpi.clone(),
            model: *v,
            value: t.value,
            weight: t.weight,
            residual: *ri,
        })
        .collect();
    let mut k = cal.targets.len();
    for (p, f) in cal.parameters.iter().zip(&parameters) {
        if let Some((mean, sd)) = f.prior {
            residuals.push(ResidualRow {
                target: format!("prior:{}", p.name),
                case: String::new(),
                ambient_C: f64::NAN,
                kpi: String::new(),
                model: f.fitted,
                value: mean,
                weight: 1.0 / sd,
                residual: r[k],
            });
            k += 1;
        }
    }
    Ok(CalibrationRecord {
        parameters,
        residuals,
        start_ssq,
        ssq: fit_ssq,
        dof,
        residual_variance: s2,
        scaled_by_residual_variance: scaled,
        correlation: stats.correlation,
        singular_values: stats.singular_values,
        warnings,
        termination,
        evaluations,
        runs: ev.runs.load(Ordering::Relaxed),
    })
}

fn ssq(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

fn termination_text(t: &TerminationReason) -> String {
    match t {
        TerminationReason::ResidualsZero => "the residuals are zero".into(),
        TerminationReason::Orthogonal => "converged (the residuals are orthogonal to the Jacobian)".into(),
        TerminationReason::Converged { ftol, xtol } => match (ftol, xtol) {
            (true, true) => "converged (sum of squares and step within the tolerance)".into(),
            (true, false) => "converged (sum of squares within the tolerance)".into(),
            _ => "converged (step within the tolerance)".into(),
        },
        TerminationReason::LostPatience => "stopped at max_evaluations before converging".into(),
        TerminationReason::NoImprovementPossible(what) => {
            format!("no further improvement possible ({what} below machine precision)")
        }
        other => format!("{other:?}"),
    }
}

/// Standard errors, correlations and singular values from the scaled Jacobian.
struct Stats {
    std_error: Vec<f64>,
    correlation: Vec<Vec<f64>>,
    /// Largest first.
    singular_values: Vec<f64>,
    /// The right singular vector of each singular value (a direction in relative changes).
    directions: Vec<Vec<f64>>,
}

fn statistics(js: &DMatrix<f64>, scale: &[f64], s2: f64) -> Stats {
    let n = js.ncols();
    let svd = js.clone().svd(false, true);
    let v_t = svd.v_t.unwrap_or_else(|| DMatrix::identity(n, n));
    // nalgebra does not promise an order; sort largest first, ties by index.
    let k = svd.singular_values.len();
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|a, b| {
        svd.singular_values[*b]
            .total_cmp(&svd.singular_values[*a])
            .then(a.cmp(b))
    });
    let singular_values: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    let directions: Vec<Vec<f64>> = order
        .iter()
        .map(|&i| {
            let mut d: Vec<f64> = (0..n).map(|j| v_t[(i, j)]).collect();
            // A fixed sign: the largest component positive.
            let big = d
                .iter()
                .copied()
                .fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
            if big < 0.0 {
                d.iter_mut().for_each(|c| *c = -*c);
            }
            d
        })
        .collect();
    let smax = singular_values.first().copied().unwrap_or(0.0);
    // cov (relative) = s² V Σ⁻² Vᵀ over the singular values that are not zero; a parameter with a
    // part in a dropped direction has an infinite standard error.
    // The correlations use the dropped directions too, with their singular value raised to the
    // cutoff, so that a pair the targets see only together is correlated ±1 rather than undefined.
    let mut cov = vec![vec![0.0; n]; n];
    let mut unseen = vec![false; n];
    for (sv, d) in singular_values.iter().zip(&directions) {
        let mut sv = *sv;
        if smax == 0.0 {
            unseen.iter_mut().for_each(|u| *u = true);
            break;
        }
        if sv <= RANK_CUTOFF * smax {
            for j in 0..n {
                if d[j].abs() > 1e-8 {
                    unseen[j] = true;
                }
            }
            sv = RANK_CUTOFF * smax;
        }
        for a in 0..n {
            for b in 0..n {
                cov[a][b] += s2 * d[a] * d[b] / (sv * sv);
            }
        }
    }
    // Directions beyond the SVD's rank (more parameters than residuals cannot happen: the schema
    // refuses it) are covered by `k == n`.
    let std_rel: Vec<f64> = (0..n).map(|j| cov[j][j].max(0.0).sqrt()).collect();
    let std_error: Vec<f64> = std_rel
        .iter()
        .zip(scale)
        .zip(&unseen)
        .map(|((s, x), u)| if *u { f64::INFINITY } else { s * x })
        .collect();
    let correlation = (0..n)
        .map(|a| {
            (0..n)
                .map(|b| {
                    if a == b {
                        1.0
                    } else if std_rel[a].is_finite() && std_rel[b].is_finite() && std_rel[a] > 0.0 && std_rel[b] > 0.0 {
                        (cov[a][b] / (std_rel[a] * std_rel[b])).clamp(-1.0, 1.0)
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        })
        .collect();
    Stats {
        std_error,
        correlation,
        singular_values,
        directions,
    }
}

/// Formats a float for CSV: the shortest representation that reads back exactly, with an
/// exponent for very small and very large magnitudes, empty for NaN and `inf` for infinity.
fn num(x: f64) -> String {
    if x.is_infinite() {
        if x > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        }
    } else if x != 0.0 && (x.abs() < 1e-4 || x.abs() >= 1e15) {
        format!("{x:e}")
    } else {
        csv_f(x)
    }
}

fn opt(x: Option<f64>) -> String {
    x.map(num).unwrap_or_default()
}

/// `calibration/residuals.csv`.
pub fn residuals_csv(c: &CalibrationRecord) -> String {
    let mut s = String::from("target,case,ambient_C,kpi,model,value,weight,weighted_residual\n");
    for r in &c.residuals {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            r.target,
            r.case,
            num(r.ambient_C),
            r.kpi,
            num(r.model),
            num(r.value),
            num(r.weight),
            num(r.residual)
        );
    }
    s
}

/// `calibration/parameters.csv` (values in each parameter's declared unit).
pub fn parameters_csv(c: &CalibrationRecord) -> String {
    let mut s = String::from("name,unit,start,fitted,std_error,lo,hi,prior_mean,prior_sd,fitted_SI\n");
    for p in &c.parameters {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{}",
            p.name,
            p.unit,
            num(p.start),
            num(p.fitted),
            num(p.std_error),
            opt(p.lo),
            opt(p.hi),
            opt(p.prior.map(|q| q.0)),
            opt(p.prior.map(|q| q.1)),
            num(p.fitted_si)
        );
    }
    s
}

/// `calibration/correlation.csv`: the matrix with the parameter names as header and first column.
pub fn correlation_csv(c: &CalibrationRecord) -> String {
    let names: Vec<&str> = c.parameters.iter().map(|p| p.name.as_str()).collect();
    let mut s = format!("parameter,{}\n", names.join(","));
    for (name, row) in names.iter().zip(&c.correlation) {
        let cells: Vec<String> = row.iter().map(|v| num(*v)).collect();
        let _ = writeln!(s, "{name},{}", cells.join(","));
    }
    s
}

/// Writes the calibration's files into the staging area of `out`.
pub fn write(out: &mut OutputDir, c: &CalibrationRecord) -> Result<(), ExperimentError> {
    out.write("calibration/residuals.csv", residuals_csv(c).into_bytes())?;
    out.write("calibration/parameters.csv", parameters_csv(c).into_bytes())?;
    out.write("calibration/correlation.csv", correlation_csv(c).into_bytes())?;
    let json = serde_json::to_string_pretty(c).map_err(|e| ExperimentError::Io {
        path: "calibration/calibration.json".into(),
        reason: e.to_string(),
    })?;
    out.write("calibration/calibration.json", json.into_bytes())
}

/// A number for Markdown with 6 significant digits.
fn g6(x: f64) -> String {
    if !x.is_finite() {
        return if x.is_nan() { "—".into() } else { "∞".into() };
    }
    if x == 0.0 {
        return "0".into();
    }
    let e = x.abs().log10().floor() as i32;
    if (-4..6).contains(&e) {
        let decimals = (5 - e).max(0) as usize;
        let s = format!("{x:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.5e}")
    }
}

/// The report's calibration section.
pub fn report_section(c: &CalibrationRecord) -> String {
    let mut s = String::from("## Calibration\n\n");
    let _ = writeln!(
        s,
        "Levenberg-Marquardt (`levenberg-marquardt` crate, MINPACK's algorithm), {} residual evaluations, {} simulations; {}. Weighted sum of squares {} at the start, {} at the fit, over {} residuals and {} parameters. The cases above ran at the fitted values.\n",
        c.evaluations,
        c.runs,
        c.termination,
        g6(c.start_ssq),
        g6(c.ssq),
        c.residuals.len(),
        c.parameters.len()
    );
    s += "| parameter | unit | start | fitted | ± (1 σ) | bounds | prior |\n|---|---|---|---|---|---|---|\n";
    for p in &c.parameters {
        let bounds = match (p.lo, p.hi) {
            (None, None) => String::new(),
            (lo, hi) => format!(
                "{} … {}",
                lo.map(g6).unwrap_or_default(),
                hi.map(g6).unwrap_or_default()
            ),
        };
        let prior = p
            .prior
            .map(|(m, sd)| format!("{} ± {}", g6(m), g6(sd)))
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} | {} | {bounds} | {prior} |",
            p.name,
            p.unit,
            g6(p.start),
            g6(p.fitted),
            g6(p.std_error)
        );
    }
    let _ = writeln!(
        s,
        "\nStandard errors: {}.\n",
        if c.scaled_by_residual_variance {
            format!(
                "from J^T J of the weighted residuals, scaled by the residual variance s² = SSQ / {} = {}",
                c.dof,
                g6(c.residual_variance)
            )
        } else {
            "from J^T J of the weighted residuals, not scaled (as many residuals as parameters: the weights are taken as 1/σ)".to_string()
        }
    );
    s += "| target | case | ambient (°C) | KPI | model | target | weighted residual |\n|---|---|---|---|---|---|---|\n";
    for r in &c.residuals {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:+.3e} |",
            r.target,
            r.case,
            if r.ambient_C.is_nan() {
                String::new()
            } else {
                g6(r.ambient_C)
            },
            r.kpi,
            g6(r.model),
            g6(r.value),
            r.residual
        );
    }
    if c.parameters.len() > 1 {
        s += "\nCorrelations of the fitted parameters:\n\n| |";
        for p in &c.parameters {
            let _ = write!(s, " `{}` |", p.name);
        }
        s += "\n|---";
        s += &"|---".repeat(c.parameters.len());
        s += "|\n";
        for (p, row) in c.parameters.iter().zip(&c.correlation) {
            let _ = write!(s, "| `{}` |", p.name);
            for v in row {
                if v.is_nan() {
                    s += " — |";
                } else {
                    let _ = write!(s, " {v:+.3} |");
                }
            }
            s += "\n";
        }
    }
    let sv: Vec<String> = c.singular_values.iter().map(|v| format!("{v:.3e}")).collect();
    let _ = writeln!(
        s,
        "\nSingular values of the Jacobian scaled by the fitted values: {}.\n",
        sv.join(", ")
    );
    if c.warnings.is_empty() {
        s += "Identifiability: no pair correlated beyond the limit and no near-zero singular value.\n\n";
    } else {
        s += "**Identifiability warning:**\n\n";
        for w in &c.warnings {
            let _ = writeln!(s, "- {w}");
        }
        s += "\n";
    }
    s += "Fitted values as TOML (in the declared units):\n\n```toml\n";
    for p in &c.parameters {
        if p.unit.is_empty() {
            let _ = writeln!(s, "{} = {}", p.name, g6(p.fitted));
        } else {
            let _ = writeln!(s, "{} = {}  # {}", p.name, g6(p.fitted), p.unit);
        }
    }
    s += "```\n";
    s
}
