//! The event loop: consistent initialisation, stepping, root and time
//! events, event iteration and integrator restarts.

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;
use std::time::Instant;

thread_local! {
    /// Set while this thread runs solver code whose panics become a [`SimError`].
    static IN_SOLVER: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f`, turning a panic (diffsol panics on some singular matrices) into
/// `Err` without the default hook's message on stderr: the caller reports it
/// as `sim::E009`. Panics on other threads, or outside solver code, still
/// reach the previous hook unchanged.
fn quiet_unwind<R>(f: impl FnOnce() -> R) -> std::thread::Result<R> {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_SOLVER.with(Cell::get) {
                previous(info);
            }
        }));
    });
    let was = IN_SOLVER.with(|c| c.replace(true));
    let r = catch_unwind(AssertUnwindSafe(f));
    IN_SOLVER.with(|c| c.set(was));
    r
}

use diffsol::error::OdeSolverError;
use diffsol::{
    BdfState, DiffsolError, OdeBuilder, OdeSolverConfig, OdeSolverMethod, OdeSolverProblem, OdeSolverState,
    OdeSolverStopReason, RkState, Tableau, Vector, VectorCommon,
};
use kirchhoff_codegen::{DomainWarning, EventMode, System};

use crate::adapter::{Adapter, M, V};
use crate::consistent::{worst, Consistency};
use crate::error::SimError;
use crate::types::*;

/// The sparse LU that refactorises on kept pivots (see [`crate::adapter::SparseLu`]).
type SparseLs = crate::adapter::SparseLu;
/// The dense LU (see [`crate::adapter::DenseLu`]).
type DenseLs = crate::adapter::DenseLu;

/// Buffers and helpers of one simulator, separate from the diffsol problem so
/// that a solver can borrow the problem while these are mutated.
struct Work {
    cons: Consistency,
    atol: Vec<f64>,
    rtol: f64,
    y: Vec<f64>,
    dy: Vec<f64>,
    ev: EventScratch,
    outs: Vec<f64>,
    interp: V,
    n_states: usize,
    state_idx: Vec<usize>,
}

/// A reusable simulator for one model on one thread.
///
/// Set-up work (pattern conversion, symbolic factorisation of the algebraic
/// block, tolerance vectors) happens once in [`Simulator::new`]; each
/// [`Simulator::run`] only builds a fresh diffsol solver on the stored
/// problem, so a run's step budget never carries over to the next.
pub struct Simulator<'m, S: System> {
    model: &'m S,
    problem: OdeSolverProblem<Adapter<'m, S>>,
    work: Work,
    opts: SimOptions,
    /// `opts.linear_solver` resolved for this model: the dense LU, or the sparse one.
    dense_lu: bool,
    /// Outputs whose least and greatest values each run tracks ([`Simulator::track_extremes`]).
    extremes: Vec<usize>,
}

/// Outcome of the stepping loop before statistics are attached.
struct Recorded {
    t: Vec<f64>,
    values: Vec<Vec<f64>>,
    events: usize,
    /// The instant of every counted event, in order.
    event_times: Vec<f64>,
    steps: usize,
    rejected: usize,
    setups: usize,
    snapshots: Vec<StartState>,
    warnings: Vec<DomainWarning>,
    /// `SimOptions::strict_domains`: a new warning is an error.
    strict_domains: bool,
    /// Tracked outputs and their `(least, greatest)` values so far.
    ext_vars: Vec<usize>,
    ext: Vec<(f64, f64)>,
}

impl Recorded {
    /// Updates the tracked extremes from the full output vector at one point.
    fn track(&mut self, outs: &[f64]) {
        for (e, &i) in self.ext.iter_mut().zip(&self.ext_vars) {
            let v = outs[i];
            e.0 = e.0.min(v);
            e.1 = e.1.max(v);
        }
    }
}

/// Updates the tracked extremes at an accepted point that is not a recorded row.
fn track_point<S: System>(
    a: &Adapter<'_, S>,
    w: &mut Work,
    t: f64,
    y: Option<&[f64]>,
    rec: &mut Recorded,
) -> Result<(), SimError> {
    if rec.ext_vars.is_empty() {
        return Ok(());
    }
    let d = a.d.borrow();
    let y = y.unwrap_or(&w.y);
    a.model.outputs(t, y, &d, a.p(), &mut a.ws.borrow_mut(), &mut w.outs)?;
    rec.track(&w.outs);
    Ok(())
}

/// The domain checks of the model's external calls at an accepted point: an error far
/// outside a range; slightly outside, a warning per call site, or under the strict policy
/// `sim::E011` at the first call site that extrapolates.
#[inline]
fn check_domains<S: System>(
    model: &S,
    t: f64,
    ws: &S::Workspace,
    outputs: bool,
    rec: &mut Recorded,
) -> Result<(), SimError> {
    let before = rec.warnings.len();
    model.check_domains(t, ws, outputs, &mut rec.warnings)?;
    if rec.strict_domains && rec.warnings.len() > before {
        let warning = rec.warnings[before].clone();
        return Err(SimError::Extrapolated {
            warning: Box::new(warning),
        });
    }
    Ok(())
}

impl<'m, S: System> Simulator<'m, S> {
    pub fn new(model: &'m S, opts: &SimOptions) -> Result<Self, SimError> {
        let n = model.n();
        let invalid = |message: String| SimError::InvalidInput { message };
        if model.differential().len() != n || model.nominal().len() != n || model.y_names().len() != n {
            return Err(invalid("model metadata lengths differ from n".into()));
        }
        if model.jacobian_pattern().n != n {
            return Err(invalid("Jacobian pattern size differs from n".into()));
        }
        if opts.rtol.is_nan() || opts.rtol <= 0.0 {
            return Err(invalid(format!("rtol must be positive, got {}", opts.rtol)));
        }
        let atol: Vec<f64> = match &opts.atol {
            Some(a) if a.len() != n => {
                return Err(invalid(format!("atol has {} entries, model has {n} unknowns", a.len())))
            }
            Some(a) => a.clone(),
            None => model
                .nominal()
                .iter()
                .map(|&x| opts.atol_scale * if x.is_finite() && x > 0.0 { x } else { 1.0 })
                .collect(),
        };
        if atol.iter().any(|&a| a.is_nan() || a <= 0.0 || !a.is_finite()) {
            return Err(invalid("absolute tolerances must be positive and finite".into()));
        }
        let p = model.default_params();
        if p.len() != model.n_params() {
            return Err(invalid("default_params length differs from n_params".into()));
        }
        let adapter =
            Adapter::new(model, p, vec![0.0; model.n_discrete()]).map_err(|message| SimError::Setup { message })?;
        let mut problem = OdeBuilder::<M>::new()
            .rtol(opts.rtol)
            .atol(atol.clone())
            .p(Vec::<f64>::new())
            .build_from_eqn(adapter)
            .map_err(|e| SimError::Setup { message: e.to_string() })?;
        problem.ode_options.max_number_timesteps = opts.max_steps;
        if let Some(h) = opts.min_step {
            problem.ode_options.min_timestep = h.max(f64::EPSILON);
        }
        let state_idx: Vec<usize> = (0..n).filter(|&i| model.differential()[i]).collect();
        let work = Work {
            cons: Consistency::new(model)?,
            atol,
            rtol: opts.rtol,
            y: vec![0.0; n],
            dy: vec![0.0; n],
            ev: EventScratch::new(model),
            outs: vec![0.0; model.output_names().len()],
            interp: V::zeros(n, Default::default()),
            n_states: state_idx.len(),
            state_idx,
        };
        Ok(Self {
            model,
            problem,
            work,
            opts: opts.clone(),
            dense_lu: opts.linear_solver.resolve(n, model.jacobian_pattern().nnz()),
            extremes: Vec::new(),
        })
    }

    /// Whether runs factorise the iteration matrix with the dense LU
    /// (`SimOptions::linear_solver` resolved for this model's size).
    pub fn dense_lu(&self) -> bool {
        self.dense_lu
    }

    pub fn model(&self) -> &'m S {
        self.model
    }

    /// Makes every following run track the least and greatest values of these outputs
    /// (indices into `System::output_names()`) over its recorded rows and accepted steps, in
    /// [`SimResult::extremes`]. Empty (the default) tracks nothing and costs nothing.
    pub fn track_extremes(&mut self, outputs: Vec<usize>) {
        self.extremes = outputs;
    }

    /// Replaces the parameter vector (length `n_params`).
    pub fn set_params(&mut self, p: &[f64]) {
        self.problem.eqn_mut().set_params(p);
    }

    pub fn params(&self) -> &[f64] {
        self.problem.eqn().p()
    }

    /// The model's start values at `t0` under the current parameters.
    pub fn initial_state(&self, t0: f64) -> StartState {
        let mut y = vec![0.0; self.model.n()];
        let mut d = vec![0.0; self.model.n_discrete()];
        self.model.start(self.params(), &mut y, &mut d);
        StartState {
            t: t0,
            y,
            d,
            initial: true,
        }
    }

    /// Integrates from `start` to `t_end`, recording `out`.
    pub fn run(&mut self, start: &StartState, t_end: f64, out: &OutputSpec) -> Result<SimResult, SimError> {
        let wall = Instant::now();
        let c0 = (
            self.problem.eqn().counters.rhs.get(),
            self.problem.eqn().counters.jac.get(),
            self.work.cons.factorisations,
        );
        let r = quiet_unwind(|| self.run_inner(start, t_end, out));
        let rec = match r {
            Ok(r) => r?,
            Err(panic) => {
                let message = panic_message(&*panic);
                // The adapter's RefCells may be mid-borrow; a fresh one keeps the simulator usable.
                self.reset_after_panic();
                return Err(SimError::Solver {
                    time: f64::NAN,
                    message: format!("internal panic: {message}"),
                });
            }
        };
        let a = self.problem.eqn();
        let names = match &out.vars {
            None => self.model.output_names().to_vec(),
            Some(v) => v.iter().map(|&i| self.model.output_names()[i].clone()).collect(),
        };
        let stats = Stats {
            steps: rec.steps,
            rejected_steps: rec.rejected,
            rhs_evals: a.counters.rhs.get() - c0.0,
            jac_evals: a.counters.jac.get() - c0.1,
            lu_factorisations: rec.setups + self.work.cons.factorisations - c0.2,
            events: rec.events,
            wall: wall.elapsed(),
        };
        let final_state = StartState {
            t: t_end,
            y: self.work.y.clone(),
            d: a.d.borrow().clone(),
            initial: false,
        };
        Ok(SimResult {
            t: rec.t,
            names,
            values: rec.values,
            final_state,
            snapshots: rec.snapshots,
            event_times: rec.event_times,
            warnings: rec.warnings,
            extremes: rec.ext,
            stats,
        })
    }

    fn reset_after_panic(&mut self) {
        let a = self.problem.eqn_mut();
        a.reset_workspace();
        a.err = std::cell::RefCell::new(None);
    }

    fn run_inner(&mut self, start: &StartState, t_end: f64, out: &OutputSpec) -> Result<Recorded, SimError> {
        let model = self.model;
        let n = model.n();
        let invalid = |message: String| SimError::InvalidInput { message };
        if !start.t.is_finite() || !t_end.is_finite() || t_end < start.t {
            return Err(invalid(format!(
                "need finite t0 <= t_end, got t0 = {}, t_end = {t_end}",
                start.t
            )));
        }
        if start.d.len() != model.n_discrete() {
            return Err(invalid(format!(
                "start d has {} entries, model has {}",
                start.d.len(),
                model.n_discrete()
            )));
        }
        if self.params().len() != model.n_params() {
            return Err(invalid(format!(
                "parameter vector has {} entries, model has {}",
                self.params().len(),
                model.n_params()
            )));
        }
        check_snapshot_times(&out.snapshots, start.t, t_end)?;
        if let Some(v) = &out.vars {
            if let Some(&bad) = v.iter().find(|&&i| i >= model.output_names().len()) {
                return Err(invalid(format!(
                    "output index {bad} out of range ({} outputs)",
                    model.output_names().len()
                )));
            }
        }
        let w = &mut self.work;
        if start.y.len() == n {
            w.y.copy_from_slice(&start.y);
        } else if start.y.len() == w.n_states {
            // Algebraic guesses from the model's start values.
            let mut dd = vec![0.0; model.n_discrete()];
            model.start(self.problem.eqn().p(), &mut w.y, &mut dd);
            for (k, &i) in w.state_idx.iter().enumerate() {
                w.y[i] = start.y[k];
            }
        } else {
            return Err(invalid(format!(
                "start y has {} entries; expected {n} (all) or {} (states)",
                start.y.len(),
                w.n_states
            )));
        }
        if let Some(i) = w.y.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!(
                "start value of `{}` is not finite",
                model.y_names()[i]
            )));
        }
        let problem = &self.problem;
        let a = problem.eqn();
        a.d.borrow_mut().copy_from_slice(&start.d);
        a.take_error();

        let mut t = start.t;
        let mode = if start.initial {
            EventMode::Initial
        } else {
            EventMode::Event
        };
        let mut rec = Recorded {
            t: vec![],
            values: vec![],
            events: 0,
            event_times: Vec::new(),
            steps: 0,
            rejected: 0,
            setups: 0,
            snapshots: Vec::with_capacity(out.snapshots.len()),
            warnings: Vec::new(),
            strict_domains: self.opts.strict_domains,
            ext_vars: self.extremes.clone(),
            ext: vec![(f64::INFINITY, f64::NEG_INFINITY); self.extremes.len()],
        };
        event_iteration(a, w, &self.opts, mode, t)?;
        if mode == EventMode::Initial && model.has_initial_conditions() {
            // Leaving initialisation is itself an event: `initial()` turns false, so a
            // `when initial() or c` condition must store its post-initial value, or its
            // next rising edge (c becoming true) would go unseen.
            event_iteration(a, w, &self.opts, EventMode::Event, t)?;
        }
        let columns = out.vars.as_ref().map_or(model.output_names().len(), Vec::len);
        let mut sched = Schedule::new(&out.times, t, t_end, columns)?;
        let mut snaps = Snapshots::new(&out.snapshots, t, t_end);
        // A snapshot within rounding of `t0` cannot be a stop time; it is the start state.
        snaps.take(a, w, t, &mut rec);

        if t_end == t {
            sched.emit_at(a, w, out, t, &mut rec)?;
            return Ok(rec);
        }
        w.cons.derivatives(a, t, &w.y, &mut w.dy)?;
        a.y0.borrow_mut().copy_from_slice(&w.y);
        sched.emit_start(a, w, out, t, &mut rec)?;

        // One monomorphised solver per linear solver: diffsol creates the
        // linear solver by `Default`, so the choice is a type.
        macro_rules! solve_with {
            ($ls:ty) => {
                match self.opts.method {
                    Method::Bdf => {
                        let mut state: BdfState<V> =
                            BdfState::new_without_initialise(problem).map_err(|e| map_err(e, a, w, t, 0.0))?;
                        init_state(&mut state, problem, w, t, self.opts.h0);
                        let solver = problem
                            .bdf_solver::<$ls>(state)
                            .map_err(|e| map_err(e, a, w, t, 0.0))?;
                        drive(
                            solver, problem, w, &self.opts, out, &mut sched, &mut snaps, &mut t, t_end, &mut rec,
                        )?;
                    }
                    Method::Esdirk34 => {
                        let mut state: RkState<V> =
                            RkState::new_without_initialise(problem).map_err(|e| map_err(e, a, w, t, 0.0))?;
                        init_state(&mut state, problem, w, t, self.opts.h0);
                        let solver = problem
                            .sdirk_solver::<$ls, _>(state, Tableau::esdirk34())
                            .map_err(|e| map_err(e, a, w, t, 0.0))?;
                        drive(
                            solver, problem, w, &self.opts, out, &mut sched, &mut snaps, &mut t, t_end, &mut rec,
                        )?;
                    }
                }
            };
        }
        if self.dense_lu {
            solve_with!(DenseLs);
        } else {
            solve_with!(SparseLs);
        }
        // Snapshots within rounding of `t_end` are the final state.
        snaps.take(a, w, t_end, &mut rec);
        if rec.snapshots.len() != out.snapshots.len() {
            return Err(SimError::Solver {
                time: t_end,
                message: format!(
                    "internal: {} of {} snapshots captured",
                    rec.snapshots.len(),
                    out.snapshots.len()
                ),
            });
        }
        Ok(rec)
    }
}

/// One-shot simulation from the model's start values.
pub fn simulate<S: System>(
    model: &S,
    p: &[f64],
    t0: f64,
    t_end: f64,
    opts: &SimOptions,
    out: &OutputSpec,
) -> Result<SimResult, SimError> {
    let mut sim = Simulator::new(model, opts)?;
    if p.len() != model.n_params() {
        return Err(SimError::InvalidInput {
            message: format!(
                "parameter vector has {} entries, model has {}",
                p.len(),
                model.n_params()
            ),
        });
    }
    sim.set_params(p);
    let start = sim.initial_state(t0);
    sim.run(&start, t_end, out)
}

fn init_state<St: OdeSolverState<V>, S: System>(
    state: &mut St,
    problem: &OdeSolverProblem<Adapter<'_, S>>,
    w: &Work,
    t: f64,
    h0: Option<f64>,
) {
    let mut s = state.as_mut();
    s.y.inner_mut().col_as_slice_mut(0).copy_from_slice(&w.y);
    s.dy.inner_mut().col_as_slice_mut(0).copy_from_slice(&w.dy);
    *s.t = t;
    match h0 {
        Some(h) => *s.h = h,
        None => s.set_step_size(1.0, &problem.atol, problem.rtol, &problem.eqn, 1),
    }
}

/// The text a panic carried (`panic!` with a message or a format string).
pub fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "panic".into())
}

/// Runs event iteration at `(t, w.y)` with `d` in the adapter (see
/// [`iterate_events`]). Returns whether anything changed.
fn event_iteration<S: System>(
    a: &Adapter<'_, S>,
    w: &mut Work,
    opts: &SimOptions,
    mode: EventMode,
    t: f64,
) -> Result<bool, SimError> {
    iterate_events(
        a,
        &mut w.cons,
        &mut w.ev,
        &mut w.y,
        (&w.atol, w.rtol),
        opts.max_event_iterations,
        mode,
        t,
    )
}

/// The scratch vectors of event iteration.
pub(crate) struct EventScratch {
    d_pre: Vec<f64>,
    d_before: Vec<f64>,
    y_before: Vec<f64>,
}

impl EventScratch {
    pub(crate) fn new<S: System>(model: &S) -> Self {
        EventScratch {
            d_pre: vec![0.0; model.n_discrete()],
            d_before: vec![0.0; model.n_discrete()],
            y_before: vec![0.0; model.n()],
        }
    }
}

/// Event iteration at `(t, y)` with `d` in the adapter: makes the algebraics
/// consistent, then calls `update_discrete` (with `pre` the values on entry)
/// and re-solves the algebraics until nothing changes. Returns whether
/// anything changed; a loop that never settles is `SimError::Chattering`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn iterate_events<S: System>(
    a: &Adapter<'_, S>,
    cons: &mut Consistency,
    ev: &mut EventScratch,
    y: &mut [f64],
    (atol, rtol): (&[f64], f64),
    max_iterations: usize,
    mode: EventMode,
    t: f64,
) -> Result<bool, SimError> {
    ev.d_pre.copy_from_slice(&a.d.borrow());
    cons.make_consistent(a, t, y, atol, rtol)?;
    let mut any = false;
    for _ in 0..max_iterations {
        ev.d_before.copy_from_slice(&a.d.borrow());
        ev.y_before.copy_from_slice(y);
        let changed = {
            let mut d = a.d.borrow_mut();
            a.model
                .update_discrete(mode, t, y, &ev.d_pre, &mut d, a.p(), &mut a.ws.borrow_mut())?
        };
        if !changed {
            return Ok(any);
        }
        any = true;
        cons.make_consistent(a, t, y, atol, rtol)?;
    }
    let d = a.d.borrow();
    let d_names = a.model.d_names();
    let mut changing: Vec<String> = (0..d.len())
        .filter(|&i| d[i] != ev.d_before[i])
        .map(|i| d_names.get(i).cloned().unwrap_or_else(|| format!("d[{i}]")))
        .collect();
    changing.extend(
        (0..y.len())
            .filter(|&i| a.model.differential()[i] && y[i] != ev.y_before[i])
            .map(|i| a.model.y_names()[i].clone()),
    );
    Err(SimError::Chattering {
        time: t,
        iterations: max_iterations,
        changing,
    })
}

/// Output times still to be written.
struct Schedule {
    times: Vec<f64>,
    next: usize,
    steps: bool,
    /// Both sides of each event are recorded (`Steps` and `IntervalAndEvents`).
    event_rows: bool,
    t_end: f64,
}

impl Schedule {
    /// The next output time if it lies before `t_hi` (or at it, if `inclusive`).
    #[inline]
    fn due(&self, t_hi: f64, inclusive: bool) -> Option<f64> {
        let tk = *self.times.get(self.next)?;
        if tk > t_hi || (!inclusive && tk == t_hi) {
            None
        } else {
            Some(tk)
        }
    }

    /// Recorded values (rows times variables) beyond which an output grid is
    /// refused before the run: the results live in memory (about 2.4 GB for
    /// this many, with the CSV text), and a run that would be killed for
    /// memory should say so at once instead.
    const MAX_VALUES: usize = 100_000_000;

    fn new(spec: &OutputTimes, t0: f64, t_end: f64, columns: usize) -> Result<Self, SimError> {
        let tol = 1e-12 * (t_end.abs().max(t0.abs()).max(1.0));
        let mut times = Vec::new();
        let mut steps = false;
        let mut event_rows = false;
        match spec {
            OutputTimes::Interval(dt) | OutputTimes::IntervalAndEvents(dt) => {
                event_rows = matches!(spec, OutputTimes::IntervalAndEvents(_));
                if dt.is_nan() || *dt <= 0.0 || !dt.is_finite() {
                    return Err(SimError::InvalidInput {
                        message: format!("output interval must be positive, got {dt}"),
                    });
                }
                let k_max = ((t_end - t0) / dt + 1e-9).floor() as usize;
                if k_max > 10_000_000 {
                    return Err(SimError::InvalidInput {
                        message: format!("output interval {dt} gives more than 10^7 rows"),
                    });
                }
                let values = (k_max + 2).saturating_mul(columns.max(1));
                if values > Self::MAX_VALUES {
                    return Err(SimError::InvalidInput {
                        message: format!(
                            "output interval {dt} s over {} s records {} rows of {columns} variables ({:.1e} values, \
                             more than the {:.0e} a run keeps in memory); record fewer variables (`--vars`) or use a longer interval",
                            t_end - t0,
                            k_max + 1,
                            values as f64,
                            Self::MAX_VALUES as f64
                        ),
                    });
                }
                times.extend((0..=k_max).map(|k| t0 + k as f64 * dt));
                if *times.last().unwrap() < t_end - tol {
                    times.push(t_end);
                } else {
                    *times.last_mut().unwrap() = times.last().unwrap().min(t_end);
                }
            }
            OutputTimes::At(v) => {
                if v.windows(2).any(|w| w[1] < w[0]) || v.iter().any(|x| !x.is_finite()) {
                    return Err(SimError::InvalidInput {
                        message: "output times must be finite and ascending".into(),
                    });
                }
                times.extend(
                    v.iter()
                        .copied()
                        .filter(|&x| x >= t0 - tol && x <= t_end + tol)
                        .map(|x| x.clamp(t0, t_end)),
                );
            }
            OutputTimes::Steps => {
                steps = true;
                event_rows = true;
            }
            OutputTimes::FinalOnly => times.push(t_end),
        }
        Ok(Self {
            times,
            next: 0,
            steps,
            event_rows,
            t_end,
        })
    }

    fn emit_start<S: System>(
        &mut self,
        a: &Adapter<'_, S>,
        w: &mut Work,
        out: &OutputSpec,
        t: f64,
        rec: &mut Recorded,
    ) -> Result<(), SimError> {
        if self.steps {
            push_row(a, w, out, t, None, rec)?;
        }
        self.emit_at(a, w, out, t, rec)
    }

    /// Writes every pending time equal to `t` from the current `w.y`.
    fn emit_at<S: System>(
        &mut self,
        a: &Adapter<'_, S>,
        w: &mut Work,
        out: &OutputSpec,
        t: f64,
        rec: &mut Recorded,
    ) -> Result<(), SimError> {
        while self.next < self.times.len() && self.times[self.next] <= t {
            push_row(a, w, out, self.times[self.next], None, rec)?;
            self.next += 1;
        }
        if self.steps && t == self.t_end && rec.t.last() != Some(&t) {
            push_row(a, w, out, t, None, rec)?;
        }
        Ok(())
    }
}

/// The selected outputs at `t` from `w.y`.
fn row_values<S: System>(a: &Adapter<'_, S>, w: &mut Work, out: &OutputSpec, t: f64) -> Result<Vec<f64>, SimError> {
    let d = a.d.borrow();
    a.model
        .outputs(t, &w.y, &d, a.p(), &mut a.ws.borrow_mut(), &mut w.outs)?;
    Ok(match &out.vars {
        None => w.outs.clone(),
        Some(v) => v.iter().map(|&i| w.outs[i]).collect(),
    })
}

/// Records the outputs at `t` from `w.y` (or from `y` if given).
fn push_row<S: System>(
    a: &Adapter<'_, S>,
    w: &mut Work,
    out: &OutputSpec,
    t: f64,
    y: Option<&[f64]>,
    rec: &mut Recorded,
) -> Result<(), SimError> {
    let d = a.d.borrow();
    let y = y.unwrap_or(&w.y);
    a.model.outputs(t, y, &d, a.p(), &mut a.ws.borrow_mut(), &mut w.outs)?;
    check_domains(a.model, t, &a.ws.borrow(), true, rec)?;
    let row = match &out.vars {
        None => w.outs.clone(),
        Some(v) => v.iter().map(|&i| w.outs[i]).collect(),
    };
    rec.track(&w.outs);
    rec.t.push(t);
    rec.values.push(row);
    Ok(())
}

/// Writes interpolated rows for pending times `< t_hi` (or `<= t_hi` if `inclusive`).
/// Called only when [`Schedule::due`] has one, so that the step loop's usual
/// case (none due) stays a short inlined check.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn emit_interpolated<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(
    solver: &Sol,
    a: &Adapter<'_, S>,
    w: &mut Work,
    out: &OutputSpec,
    sched: &mut Schedule,
    t_hi: f64,
    inclusive: bool,
    rec: &mut Recorded,
) -> Result<(), SimError> {
    while let Some(tk) = sched.due(t_hi, inclusive) {
        let mut v = std::mem::replace(&mut w.interp, V::zeros(0, Default::default()));
        let r = solver.interpolate_inplace(tk, &mut v);
        let res = match r {
            Ok(()) => push_row(a, w, out, tk, Some(v.inner().col_as_slice(0)), rec),
            Err(e) => Err(SimError::Solver {
                time: tk,
                message: format!("interpolation failed: {e}"),
            }),
        };
        w.interp = v;
        res?;
        sched.next += 1;
    }
    Ok(())
}

/// Arrival at the end `tn` of the solver's last step, treated as a stop:
/// the output times before it (interpolated), then `w.y` and the externals'
/// range tracking at it. Returns `tn`.
fn arrive_at_step_end<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(
    solver: &Sol,
    a: &Adapter<'_, S>,
    w: &mut Work,
    out: &OutputSpec,
    sched: &mut Schedule,
    rec: &mut Recorded,
) -> Result<f64, SimError> {
    let tn = solver.state().t;
    if sched.due(tn, false).is_some() {
        emit_interpolated(solver, a, w, out, sched, tn, false, rec)?;
    }
    w.y.copy_from_slice(solver.state().y.inner().col_as_slice(0));
    track_point(a, w, tn, None, rec)?;
    Ok(tn)
}

#[allow(clippy::too_many_arguments)]
fn drive<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(
    mut solver: Sol,
    problem: &'a OdeSolverProblem<Adapter<'m, S>>,
    w: &mut Work,
    opts: &SimOptions,
    out: &OutputSpec,
    sched: &mut Schedule,
    snaps: &mut Snapshots,
    t: &mut f64,
    t_end: f64,
    rec: &mut Recorded,
) -> Result<(), SimError> {
    let a = problem.eqn();
    *solver.config_mut().as_base_mut().maximum_number_timesteps = opts.max_steps;
    let (mut stop, mut stop_is_event) = next_stop(a, *t, t_end, snaps);
    set_stop(&mut solver, stop, a, w)?;
    loop {
        let h_before = solver.state().h.abs();
        let reason = match solver.step() {
            Ok(r) => r,
            Err(e) => {
                let st = solver.state();
                let (tt, h) = (st.t, st.h);
                w.y.copy_from_slice(st.y.inner().col_as_slice(0));
                fill_stats(&solver, rec);
                return Err(map_err(e, a, w, tt, h));
            }
        };
        // A successful step may still have met (and recovered from) an
        // evaluation error in a rejected trial; that is not a failure.
        a.take_error();
        let tn = solver.state().t;
        // The external calls of the step's last evaluation (its converged
        // iterate) against their declared ranges.
        if let Err(e) = check_domains(a.model, tn, &a.ws.borrow(), false, rec) {
            w.y.copy_from_slice(solver.state().y.inner().col_as_slice(0));
            fill_stats(&solver, rec);
            return Err(e);
        }
        match reason {
            OdeSolverStopReason::InternalTimestep => {
                if sched.due(tn, true).is_some() {
                    emit_interpolated(&solver, a, w, out, sched, tn, true, rec)?;
                }
                if sched.steps {
                    let y = solver.state().y.inner().col_as_slice(0).to_vec();
                    push_row(a, w, out, tn, Some(&y), rec)?;
                } else if !rec.ext_vars.is_empty() {
                    let y = solver.state().y.inner().col_as_slice(0).to_vec();
                    track_point(a, w, tn, Some(&y), rec)?;
                }
            }
            OdeSolverStopReason::TstopReached => {
                *t = arrive_at_step_end(&solver, a, w, out, sched, rec)?;
                if tn >= t_end {
                    sched.emit_at(a, w, out, tn, rec)?;
                    break;
                }
                // Snapshots first: they hold the left limit at an event instant.
                snaps.take(a, w, tn, rec);
                if stop_is_event {
                    handle_event(&mut solver, problem, w, opts, out, sched, rec, tn, h_before, true)?;
                } else {
                    // Only a snapshot time: a step ended here and stepping goes on
                    // with the solver's history untouched.
                    if sched.steps {
                        push_row(a, w, out, tn, None, rec)?;
                    }
                    sched.emit_at(a, w, out, tn, rec)?;
                }
                (stop, stop_is_event) = next_stop(a, tn, t_end, snaps);
                set_stop(&mut solver, stop, a, w)?;
            }
            OdeSolverStopReason::RootFound(tr, _idx) => {
                if sched.due(tr, false).is_some() {
                    emit_interpolated(&solver, a, w, out, sched, tr, false, rec)?;
                }
                let mut v = std::mem::replace(&mut w.interp, V::zeros(0, Default::default()));
                let r = solver.interpolate_inplace(tr, &mut v);
                w.y.copy_from_slice(v.inner().col_as_slice(0));
                w.interp = v;
                r.map_err(|e| map_err(e, a, w, tr, h_before))?;
                *t = tr;
                snaps.take(a, w, tr, rec);
                let mut changed = handle_event(&mut solver, problem, w, opts, out, sched, rec, tr, h_before, false)?;
                if tr >= t_end {
                    break;
                }
                if !changed {
                    // The consistent state at the root is still on the
                    // relation's old side (its algebraics moved when made
                    // consistent), so nothing changed, and the solver stays at
                    // the end of its step. That step's later outputs are due
                    // now, and the relations are evaluated again there, as at
                    // a stop: else a crossing the step made would never switch
                    // its relation, since the next step starts past it.
                    let tn = arrive_at_step_end(&solver, a, w, out, sched, rec)?;
                    *t = tn;
                    snaps.take(a, w, tn, rec);
                    changed = handle_event(&mut solver, problem, w, opts, out, sched, rec, tn, h_before, true)?;
                    if tn >= t_end {
                        break;
                    }
                }
                if changed {
                    // Discrete changes can move the next time event.
                    (stop, stop_is_event) = next_stop(a, *t, t_end, snaps);
                    set_stop(&mut solver, stop, a, w)?;
                }
            }
        }
    }
    fill_stats(&solver, rec);
    Ok(())
}

fn fill_stats<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(solver: &Sol, rec: &mut Recorded) {
    let s = solver.get_statistics();
    rec.steps = s.number_of_steps;
    rec.rejected = s.number_of_error_test_failures + s.number_of_nonlinear_solver_fails;
    rec.setups = s.number_of_linear_solver_setups;
}

/// Earliest of the next time event, the next snapshot time and `t_end`, and
/// whether it is a time event. A snapshot within rounding of the time event
/// or `t_end` after it is merged into that stop.
fn next_stop<S: System>(a: &Adapter<'_, S>, t: f64, t_end: f64, snaps: &Snapshots) -> (f64, bool) {
    let d = a.d.borrow();
    let te = match a.model.next_time_event(t, &d, a.p()) {
        Some(te) if te > t && te < t_end => Some(te),
        _ => None,
    };
    let limit = te.unwrap_or(t_end);
    match snaps.pending() {
        Some(ts) if ts < limit - snaps.tol => (ts, false),
        _ => (limit, te.is_some()),
    }
}

/// Rejects snapshot times that are not finite, not strictly ascending or not
/// strictly inside `(t0, t_end)`.
fn check_snapshot_times(times: &[f64], t0: f64, t_end: f64) -> Result<(), SimError> {
    let invalid = |message: String| Err(SimError::InvalidInput { message });
    if let Some(x) = times.iter().find(|x| !x.is_finite()) {
        return invalid(format!("snapshot time {x} is not finite"));
    }
    if let Some(w) = times.windows(2).find(|w| w[1] <= w[0]) {
        return invalid(format!(
            "snapshot times must be strictly ascending, got {} after {}",
            w[1], w[0]
        ));
    }
    if let Some(x) = times.iter().find(|&&x| x <= t0 || x >= t_end) {
        return invalid(format!(
            "snapshot time {x} is not strictly inside the run ({t0}, {t_end})"
        ));
    }
    Ok(())
}

/// Snapshot times still to be captured.
struct Snapshots {
    times: Vec<f64>,
    next: usize,
    /// Snapshots this close to a stop are taken at that stop: the integrator
    /// cannot stop again within its time rounding.
    tol: f64,
}

impl Snapshots {
    fn new(times: &[f64], t0: f64, t_end: f64) -> Self {
        Self {
            times: times.to_vec(),
            next: 0,
            tol: 1e-11 * t_end.abs().max(t0.abs()).max(t_end - t0).max(1.0),
        }
    }

    fn pending(&self) -> Option<f64> {
        self.times.get(self.next).copied()
    }

    /// Captures every pending snapshot due at `t` from `w.y` and the current `d`.
    fn take<S: System>(&mut self, a: &Adapter<'_, S>, w: &Work, t: f64, rec: &mut Recorded) {
        while let Some(ts) = self.pending().filter(|&ts| ts <= t + self.tol) {
            rec.snapshots.push(StartState {
                t: ts,
                y: w.y.clone(),
                d: a.d.borrow().clone(),
                initial: false,
            });
            self.next += 1;
        }
    }
}

fn set_stop<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(
    solver: &mut Sol,
    stop: f64,
    a: &Adapter<'_, S>,
    w: &Work,
) -> Result<(), SimError> {
    let t = solver.state().t;
    if stop <= t {
        return Ok(());
    }
    solver.set_stop_time(stop).map_err(|e| map_err(e, a, w, t, 0.0))
}

/// Event iteration at `te` with the pre-event state in `w.y`. Only if
/// something changed is the integrator restarted (order 1, new step size)
/// and the event counted; a root crossing that changes nothing (e.g. a
/// relation crossing back right after it switched) leaves the solver's
/// history intact.
#[allow(clippy::too_many_arguments)]
fn handle_event<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(
    solver: &mut Sol,
    problem: &'a OdeSolverProblem<Adapter<'m, S>>,
    w: &mut Work,
    opts: &SimOptions,
    out: &OutputSpec,
    sched: &mut Schedule,
    rec: &mut Recorded,
    te: f64,
    h_before: f64,
    at_stop: bool,
) -> Result<bool, SimError> {
    let a = problem.eqn();
    let pre = if sched.event_rows {
        Some(row_values(a, w, out, te)?)
    } else {
        None
    };
    let changed = event_iteration(a, w, opts, EventMode::Event, te)?;
    if changed {
        rec.events += 1;
        rec.event_times.push(te);
        if let Some(row) = pre {
            rec.t.push(te);
            rec.values.push(row);
            push_row(a, w, out, te, None, rec)?;
        }
        if !at_stop {
            solver.state_mut_back(te).map_err(|e| map_err(e, a, w, te, h_before))?;
        }
        restart(solver, problem, w, te, h_before, opts)?;
    } else if at_stop && sched.steps {
        // A time event that changed nothing still ended a step.
        push_row(a, w, out, te, None, rec)?;
    }
    sched.emit_at(a, w, out, te, rec)?;
    Ok(changed)
}

/// Restarts the integrator at `t` from `w.y` after an event.
#[allow(clippy::too_many_arguments)]
fn restart<'a, 'm: 'a, S: System + 'm, Sol: OdeSolverMethod<'a, Adapter<'m, S>>>(
    solver: &mut Sol,
    problem: &'a OdeSolverProblem<Adapter<'m, S>>,
    w: &mut Work,
    t: f64,
    h_before: f64,
    opts: &SimOptions,
) -> Result<(), SimError> {
    let a = problem.eqn();
    w.cons.derivatives(a, t, &w.y, &mut w.dy)?;
    let mut s = solver.state_mut();
    s.y.inner_mut().col_as_slice_mut(0).copy_from_slice(&w.y);
    s.dy.inner_mut().col_as_slice_mut(0).copy_from_slice(&w.dy);
    *s.t = t;
    match opts.h0 {
        Some(h) => *s.h = h,
        None => {
            s.set_step_size(1.0, &problem.atol, problem.rtol, &problem.eqn, 1);
            if h_before > 0.0 && *s.h > h_before {
                *s.h = h_before;
            }
        }
    }
    Ok(())
}

/// Maps a diffsol error to a [`SimError`], preferring a parked model
/// evaluation error (the root cause of most step failures).
fn map_err<S: System>(e: DiffsolError, a: &Adapter<'_, S>, w: &Work, time: f64, step: f64) -> SimError {
    if let Some(ev) = a.take_error() {
        return SimError::Eval(ev);
    }
    match e {
        DiffsolError::OdeSolverError(OdeSolverError::TooManyTimesteps { time, num_steps }) => SimError::TooManySteps {
            time,
            steps: num_steps,
            step,
            worst: worst_contributions(a, w, time, step),
        },
        DiffsolError::OdeSolverError(OdeSolverError::StepSizeTooSmall { time }) => SimError::StepSizeTooSmall {
            time,
            step,
            worst: worst_contributions(a, w, time, step),
        },
        DiffsolError::OdeSolverError(OdeSolverError::TooManyNonlinearSolverFailures { time, .. })
        | DiffsolError::OdeSolverError(OdeSolverError::TooManyErrorTestFailures { time, .. }) => {
            SimError::NewtonFailure {
                time,
                step,
                worst: worst_contributions(a, w, time, step),
            }
        }
        DiffsolError::NonLinearSolverError(_) => SimError::NewtonFailure {
            time,
            step,
            worst: worst_contributions(a, w, time, step),
        },
        other => SimError::Solver {
            time,
            message: other.to_string(),
        },
    }
}

/// Variables ranked by weighted contribution at the last accepted state:
/// algebraic residual / atol, and for states the change over one step
/// relative to the error weight.
fn worst_contributions<S: System>(a: &Adapter<'_, S>, w: &Work, t: f64, h: f64) -> Vec<(String, f64)> {
    let n = w.y.len();
    let mut f = vec![0.0; n];
    a.eval_rhs(t, &w.y, &mut f);
    a.take_error();
    let diff = a.model.differential();
    for i in 0..n {
        let wt = w.atol[i] + w.rtol * w.y[i].abs();
        f[i] = if diff[i] {
            f[i] * h.max(f64::EPSILON) / wt
        } else {
            f[i] / w.atol[i]
        };
    }
    let idx: Vec<usize> = (0..n).collect();
    worst(a.model.y_names(), &idx, &f, 5)
}

impl<'m, S: System> Simulator<'m, S> {
    /// Absolute tolerances in use (per unknown).
    pub fn atol(&self) -> &[f64] {
        &self.work.atol
    }
}

#[cfg(test)]
mod tests {
    use super::quiet_unwind;

    /// An output grid is refused by its recorded values (rows times
    /// variables), not its rows alone: the same grid passes for a few
    /// variables.
    #[test]
    fn an_output_grid_too_large_for_memory_is_refused_before_the_run() {
        use super::{OutputTimes, Schedule};
        let grid = OutputTimes::Interval(5e-4);
        let ok = Schedule::new(&grid, 0.0, 1480.0, 3).expect("3 variables fit");
        assert_eq!(ok.times.len(), 2_960_001);
        let err = Schedule::new(&grid, 0.0, 1480.0, 326).map(|_| ()).unwrap_err();
        assert_eq!(err.code(), crate::codes::INVALID_INPUT);
        let text = err.to_string();
        assert!(
            text.contains("2960001 rows of 326 variables") && text.contains("--vars"),
            "{text}"
        );
    }

    #[test]
    fn solver_panics_become_errors_and_the_flag_is_restored() {
        let r: std::thread::Result<()> = quiet_unwind(|| panic!("singular"));
        assert!(r.is_err());
        assert!(!super::IN_SOLVER.with(std::cell::Cell::get));
        assert_eq!(quiet_unwind(|| 3).ok(), Some(3));
    }
}
