//! A model as an external integrator sees it (FMI Model Exchange): the
//! states are set from outside, the algebraic unknowns (tear variables of
//! algebraic loops, `irreducible` variables) are solved here on every
//! evaluation, and events are iterated here when the integrator reports one.
//!
//! ```text
//! let mut ex = Exchange::new(&model, &SimOptions::default())?;
//! ex.set_params(&p);
//! let (mut y, d) = ex.start();             // start values; d into ex
//! ex.event_iteration(EventMode::Initial, t0, &mut y)?;
//! ex.derivatives(t, &mut y, &mut dy)?;    // solves the algebraics first
//! ex.roots(t, &mut y, &mut g)?;           // event indicators
//! ```
//!
//! It shares the Newton solve and the event iteration with [`crate::Simulator`],
//! so a model behaves the same under an external integrator and under ours.

use kirchhoff_codegen::{EventMode, System};

use crate::adapter::Adapter;
use crate::consistent::Consistency;
use crate::error::SimError;
use crate::sim::{iterate_events, EventScratch};
use crate::types::SimOptions;

/// Evaluation of one model for an external integrator, on one thread.
pub struct Exchange<'m, S: System> {
    adapter: Adapter<'m, S>,
    cons: Consistency,
    ev: EventScratch,
    atol: Vec<f64>,
    rtol: f64,
    max_event_iterations: usize,
    /// `y` indices of the states, in order.
    state_idx: Vec<usize>,
    scratch: Vec<f64>,
}

impl<'m, S: System> Exchange<'m, S> {
    pub fn new(model: &'m S, opts: &SimOptions) -> Result<Self, SimError> {
        let n = model.n();
        if model.differential().len() != n || model.nominal().len() != n || model.jacobian_pattern().n != n {
            return Err(SimError::InvalidInput {
                message: "model metadata lengths differ from n".into(),
            });
        }
        let atol: Vec<f64> = model
            .nominal()
            .iter()
            .map(|&x| opts.atol_scale * if x.is_finite() && x > 0.0 { x } else { 1.0 })
            .collect();
        let adapter = Adapter::new(model, model.default_params(), vec![0.0; model.n_discrete()])
            .map_err(|message| SimError::Setup { message })?;
        Ok(Exchange {
            cons: Consistency::new(model)?,
            ev: EventScratch::new(model),
            adapter,
            atol,
            rtol: opts.rtol,
            max_event_iterations: opts.max_event_iterations,
            state_idx: (0..n).filter(|&i| model.differential()[i]).collect(),
            scratch: vec![0.0; n],
        })
    }

    pub fn model(&self) -> &'m S {
        self.adapter.model
    }

    /// `y` indices of the states (the entries an integrator owns).
    pub fn state_indices(&self) -> &[usize] {
        &self.state_idx
    }

    /// Replaces the parameter vector (length `n_params`).
    pub fn set_params(&mut self, p: &[f64]) {
        self.adapter.set_params(p);
    }

    pub fn params(&self) -> &[f64] {
        self.adapter.p()
    }

    /// The discrete values `d`.
    pub fn discrete(&self) -> Vec<f64> {
        self.adapter.d.borrow().clone()
    }

    pub fn set_discrete(&mut self, d: &[f64]) {
        self.adapter.d.borrow_mut().copy_from_slice(d);
    }

    /// The model's start values under the current parameters; the discrete
    /// start values are taken over, `y` is returned.
    pub fn start(&mut self) -> Vec<f64> {
        let model = self.adapter.model;
        let mut y = vec![0.0; model.n()];
        let mut d = vec![0.0; model.n_discrete()];
        model.start(self.adapter.p(), &mut y, &mut d);
        self.set_discrete(&d);
        y
    }

    /// Solves the algebraic rows for the algebraic entries of `y`, the
    /// states held fixed (their current values are the first guess).
    pub fn solve_algebraic(&mut self, t: f64, y: &mut [f64]) -> Result<(), SimError> {
        self.cons.make_consistent(&self.adapter, t, y, &self.atol, self.rtol)
    }

    /// Solves the algebraics, then writes the state derivatives (in state
    /// order) into `dx`.
    pub fn derivatives(&mut self, t: f64, y: &mut [f64], dx: &mut [f64]) -> Result<(), SimError> {
        self.solve_algebraic(t, y)?;
        self.adapter.take_error();
        self.adapter.eval_rhs(t, y, &mut self.scratch);
        if let Some(e) = self.adapter.take_error() {
            return Err(SimError::Eval(e));
        }
        for (o, &i) in dx.iter_mut().zip(&self.state_idx) {
            *o = self.scratch[i];
        }
        Ok(())
    }

    /// Solves the algebraics, then writes the zero-crossing functions.
    pub fn roots(&mut self, t: f64, y: &mut [f64], out: &mut [f64]) -> Result<(), SimError> {
        self.solve_algebraic(t, y)?;
        self.adapter.take_error();
        self.adapter.eval_roots(t, y, out);
        match self.adapter.take_error() {
            Some(e) => Err(SimError::Eval(e)),
            None => Ok(()),
        }
    }

    /// Every output at `(t, y)`; `y` must be consistent (see
    /// [`Exchange::solve_algebraic`]).
    pub fn outputs(&self, t: f64, y: &[f64], out: &mut [f64]) -> Result<(), SimError> {
        let d = self.adapter.d.borrow();
        self.adapter
            .model
            .outputs(t, y, &d, self.adapter.p(), &mut self.adapter.ws.borrow_mut(), out)
            .map_err(SimError::Eval)
    }

    /// Values of `df/dy` in the model's pattern order.
    pub fn jacobian(&self, t: f64, y: &[f64], values: &mut [f64]) -> Result<(), SimError> {
        self.adapter.take_error();
        self.adapter.eval_jac(t, y, values);
        match self.adapter.take_error() {
            Some(e) => Err(SimError::Eval(e)),
            None => Ok(()),
        }
    }

    /// Event iteration at `(t, y)`: algebraics made consistent, discrete
    /// values and re-initialisations updated until they settle. Returns
    /// whether `d` or `y` changed.
    pub fn event_iteration(&mut self, mode: EventMode, t: f64, y: &mut [f64]) -> Result<bool, SimError> {
        iterate_events(
            &self.adapter,
            &mut self.cons,
            &mut self.ev,
            y,
            (&self.atol, self.rtol),
            self.max_event_iterations,
            mode,
            t,
        )
    }

    /// The first time event strictly after `t`, if any.
    pub fn next_time_event(&self, t: f64) -> Option<f64> {
        let d = self.adapter.d.borrow();
        self.adapter.model.next_time_event(t, &d, self.adapter.p())
    }
}
