//! One FMU instance: the loaded model, its parameters, the current time,
//! unknowns and discrete values, and the two engines (an [`Exchange`] for
//! Model Exchange and for evaluations, a [`Simulator`] for Co-Simulation).

use crate::{codes, EventInfo, Fmi2Status, Logger, OK, WARNING};
use kirchhoff::fmu::{FmuLayout, RealRef, LAYOUT_FILE, LAYOUT_FORMAT, LAYOUT_VERSION, MODEL_FILE};
use kirchhoff::{CompiledModel, Model, ParamSet, Session};
use kirchhoff_sim::{EventMode, Exchange, OutputSpec, SimOptions, Simulator, StartState, System};
use serde::{Deserialize, Serialize};
use std::ffi::{c_void, CString};
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    Instantiated,
    Initialization,
    Event,
    Continuous,
    Step,
    Terminated,
    /// After a panic: every call but `fmi2FreeInstance` is refused.
    Failed,
}

/// Writes one message through the importer's logger.
pub fn log_with(logger: Option<Logger>, env: *mut c_void, name: &str, status: Fmi2Status, category: &str, msg: &str) {
    let Some(logger) = logger else { return };
    let c = |s: &str| CString::new(s.replace('\0', " ")).unwrap_or_default();
    let (name, category, msg) = (c(name), c(category), c(msg));
    // SAFETY: the logger is the importer's fmi2CallbackLogger; every string
    // passed is NUL-terminated and lives for the call.
    unsafe {
        logger(
            env,
            name.as_ptr(),
            status,
            category.as_ptr(),
            c"%s".as_ptr(),
            msg.as_ptr(),
        )
    };
}

/// The directory a `fmuResourceLocation` URI names (`file:///dir`,
/// `file:/dir`, `file://localhost/dir`, or a plain path), percent-decoded.
pub fn resource_dir(uri: &str) -> PathBuf {
    let path = if let Some(rest) = uri.strip_prefix("file://") {
        rest.strip_prefix("localhost").unwrap_or(rest)
    } else if let Some(rest) = uri.strip_prefix("file:") {
        rest
    } else {
        uri
    };
    let bytes = path.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = |b: u8| (b as char).to_digit(16);
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            if let (Some(h), Some(l)) = (hex(bytes[i + 1]), hex(bytes[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    PathBuf::from(String::from_utf8_lossy(&out).into_owned())
}

/// A saved instance state (`fmi2GetFMUstate`), serialisable.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Snapshot {
    guid: String,
    t: f64,
    y: Vec<f64>,
    d: Vec<f64>,
    /// Parameters set explicitly, `(index, value)`; the others follow their expressions.
    overrides: Vec<(usize, f64)>,
    phase: Phase,
    init: Option<(Vec<f64>, Vec<f64>)>,
}

impl Snapshot {
    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn from_bytes(bytes: &[u8], inst: &Instance) -> Result<Snapshot, String> {
        let s: Snapshot = serde_json::from_slice(bytes)
            .map_err(|e| format!("{}: not a serialised state of this FMU: {e}", codes::ARGUMENT))?;
        if s.guid != inst.layout.guid || s.y.len() != inst.y.len() {
            return Err(format!("{}: the serialised state belongs to another FMU", codes::GUID));
        }
        Ok(s)
    }
}

pub struct Instance {
    // The engines borrow the compiled model inside `model`, declared last so
    // that it is dropped after them.
    ex: Exchange<'static, CompiledModel>,
    sim: Option<Simulator<'static, CompiledModel>>,
    pub phase: Phase,
    pub logging: bool,
    name: String,
    logger: Option<Logger>,
    env: *mut c_void,
    cs: bool,
    layout: FmuLayout,
    params: ParamSet,
    t: f64,
    y: Vec<f64>,
    /// Start values and discrete values before the initial event iteration:
    /// the first Co-Simulation step starts from them with `initial()` true,
    /// exactly as `kirchhoff simulate` does.
    init: Option<(Vec<f64>, Vec<f64>)>,
    init_dirty: bool,
    consistent: bool,
    outputs: Vec<f64>,
    outputs_ok: bool,
    dx: Vec<f64>,
    dx_ok: bool,
    rtol: f64,
    model: Model,
}

fn compiled_static(model: &Model) -> &'static CompiledModel {
    // SAFETY: the compiled model sits behind an `Arc` inside `model`, which
    // the instance owns and drops after everything holding this reference.
    unsafe { &*(model.compiled() as *const CompiledModel) }
}

/// FMI gives one tolerance: it is the relative tolerance, and the absolute
/// tolerance of each unknown is that fraction of its nominal value.
fn options(rtol: f64) -> SimOptions {
    SimOptions {
        rtol,
        atol_scale: rtol,
        ..SimOptions::default()
    }
}

fn sim_error(e: impl std::fmt::Display) -> String {
    format!("{}: {e}", codes::EVALUATION)
}

impl Instance {
    pub fn new(
        name: String,
        cs: bool,
        guid: &str,
        resource_uri: &str,
        logger: Option<Logger>,
        env: *mut c_void,
        logging: bool,
    ) -> Result<Instance, String> {
        let dir = resource_dir(resource_uri);
        let read = |file: &str| {
            std::fs::read(dir.join(file)).map_err(|e| {
                format!(
                    "{}: cannot read `{}` from the resource location `{resource_uri}`: {e}",
                    codes::RESOURCES,
                    file
                )
            })
        };
        let layout: FmuLayout = serde_json::from_slice(&read(LAYOUT_FILE)?).map_err(|e| {
            format!(
                "{}: `{LAYOUT_FILE}` is not a Kirchhoff FMU layout: {e}",
                codes::RESOURCES
            )
        })?;
        if layout.format != LAYOUT_FORMAT || layout.format_version != LAYOUT_VERSION {
            return Err(format!(
                "{}: layout format {} v{} (this runtime reads {LAYOUT_FORMAT} v{LAYOUT_VERSION}); export the FMU again",
                codes::GUID,
                layout.format,
                layout.format_version
            ));
        }
        if layout.guid != guid {
            return Err(format!(
                "{}: GUID {guid} does not match this FMU's {} (modelDescription.xml and resources from different exports)",
                codes::GUID,
                layout.guid
            ));
        }
        let model = Model::from_saved_bytes(&read(MODEL_FILE)?, Session::new().registry())
            .map_err(|e| format!("{}: {e}", codes::RESOURCES))?;
        let cm = compiled_static(&model);
        let params = model.params();
        let n_states = cm.differential().iter().filter(|&&s| s).count();
        let fits = layout.reals.iter().all(|r| match *r {
            RealRef::Param(i) => i < params.names().len(),
            RealRef::Output(k) => k < cm.output_names().len(),
            RealRef::Derivative(k) => k < n_states,
        });
        if !fits || layout.settable.len() != layout.reals.len() {
            return Err(format!(
                "{}: the layout does not fit the model; export the FMU again",
                codes::GUID
            ));
        }
        let rtol = layout.rtol;
        let opts = options(rtol);
        let mut ex = Exchange::new(cm, &opts).map_err(sim_error)?;
        let sim = if cs {
            Some(Simulator::new(cm, &opts).map_err(sim_error)?)
        } else {
            None
        };
        ex.set_params(params.as_slice());
        let y = ex.start();
        Ok(Instance {
            outputs: vec![0.0; cm.output_names().len()],
            dx: vec![0.0; n_states],
            ex,
            sim,
            phase: Phase::Instantiated,
            logging,
            name,
            logger,
            env,
            cs,
            layout,
            params,
            t: 0.0,
            y,
            init: None,
            init_dirty: true,
            consistent: false,
            outputs_ok: false,
            dx_ok: false,
            rtol,
            model,
        })
    }

    pub fn log(&self, status: Fmi2Status, category: &str, msg: &str) {
        if status > WARNING || self.logging {
            log_with(self.logger, self.env, &self.name, status, category, msg);
        }
    }

    fn cm(&self) -> &'static CompiledModel {
        compiled_static(&self.model)
    }

    pub fn time(&self) -> f64 {
        self.t
    }

    pub fn require_me(&self) -> Result<(), String> {
        if self.cs {
            Err(format!(
                "{}: a Model Exchange call on a Co-Simulation instance",
                codes::STATE
            ))
        } else {
            Ok(())
        }
    }

    fn invalidate(&mut self) {
        self.consistent = false;
        self.outputs_ok = false;
        self.dx_ok = false;
    }

    pub fn setup(&mut self, tolerance: Option<f64>, start: f64, _stop: Option<f64>) -> Result<Fmi2Status, String> {
        if self.phase != Phase::Instantiated {
            return Err(format!("{}: fmi2SetupExperiment after instantiation", codes::STATE));
        }
        if !start.is_finite() {
            return Err(format!("{}: start time {start}", codes::ARGUMENT));
        }
        if let Some(tol) = tolerance {
            if !(tol.is_finite() && tol > 0.0) {
                return Err(format!("{}: tolerance {tol} must be positive", codes::ARGUMENT));
            }
            if tol != self.rtol {
                self.rtol = tol;
                let opts = options(tol);
                let cm = self.cm();
                let d = self.ex.discrete();
                self.ex = Exchange::new(cm, &opts).map_err(sim_error)?;
                self.ex.set_params(self.params.as_slice());
                self.ex.set_discrete(&d);
                if self.cs {
                    self.sim = Some(Simulator::new(cm, &opts).map_err(sim_error)?);
                }
            }
        }
        self.t = start;
        self.invalidate();
        Ok(OK)
    }

    pub fn enter_initialization(&mut self) -> Result<Fmi2Status, String> {
        if self.phase != Phase::Instantiated {
            return Err(format!("{}: fmi2EnterInitializationMode twice", codes::STATE));
        }
        self.phase = Phase::Initialization;
        self.init_dirty = true;
        Ok(OK)
    }

    /// Start values under the current parameters, then the initial event
    /// iteration (algebraics consistent, `initial()` true).
    fn initialize(&mut self) -> Result<(), String> {
        self.ex.set_params(self.params.as_slice());
        let mut y = self.ex.start();
        self.init = Some((y.clone(), self.ex.discrete()));
        self.ex
            .event_iteration(EventMode::Initial, self.t, &mut y)
            .map_err(sim_error)?;
        self.y = y;
        self.init_dirty = false;
        self.invalidate();
        self.consistent = true;
        Ok(())
    }

    pub fn exit_initialization(&mut self) -> Result<Fmi2Status, String> {
        if self.phase != Phase::Initialization {
            return Err(format!(
                "{}: fmi2ExitInitializationMode outside initialisation",
                codes::STATE
            ));
        }
        if self.init_dirty {
            self.initialize()?;
        }
        self.phase = if self.cs { Phase::Step } else { Phase::Event };
        Ok(OK)
    }

    pub fn reset(&mut self) -> Result<Fmi2Status, String> {
        self.params = self.model.params();
        self.ex.set_params(self.params.as_slice());
        self.y = self.ex.start();
        self.t = 0.0;
        self.init = None;
        self.init_dirty = true;
        self.phase = Phase::Instantiated;
        self.invalidate();
        Ok(OK)
    }

    fn ensure_consistent(&mut self) -> Result<(), String> {
        if self.phase == Phase::Initialization && self.init_dirty {
            self.initialize()?;
        }
        if !self.consistent {
            self.ex.solve_algebraic(self.t, &mut self.y).map_err(sim_error)?;
            self.consistent = true;
        }
        Ok(())
    }

    fn ensure_outputs(&mut self) -> Result<(), String> {
        if !self.outputs_ok {
            self.ensure_consistent()?;
            self.ex.outputs(self.t, &self.y, &mut self.outputs).map_err(sim_error)?;
            self.outputs_ok = true;
        }
        Ok(())
    }

    fn ensure_derivatives(&mut self) -> Result<(), String> {
        if !self.dx_ok {
            self.ensure_consistent()?;
            self.ex
                .derivatives(self.t, &mut self.y, &mut self.dx)
                .map_err(sim_error)?;
            self.dx_ok = true;
        }
        Ok(())
    }

    fn reference(&self, vr: u32) -> Result<RealRef, String> {
        self.layout
            .reals
            .get(vr as usize)
            .copied()
            .ok_or_else(|| format!("{}: no Real variable with value reference {vr}", codes::VALUE_REFERENCE))
    }

    pub fn get_real(&mut self, vr: &[u32], value: &mut [f64]) -> Result<Fmi2Status, String> {
        for (&r, v) in vr.iter().zip(value.iter_mut()) {
            *v = match self.reference(r)? {
                RealRef::Param(i) => self.params.as_slice()[i],
                RealRef::Output(k) => {
                    self.ensure_outputs()?;
                    self.outputs[k]
                }
                RealRef::Derivative(k) => {
                    self.ensure_derivatives()?;
                    self.dx[k]
                }
            };
        }
        Ok(OK)
    }

    pub fn set_real(&mut self, vr: &[u32], value: &[f64]) -> Result<Fmi2Status, String> {
        if matches!(self.phase, Phase::Terminated) {
            return Err(format!("{}: fmi2SetReal after fmi2Terminate", codes::STATE));
        }
        for (&r, &v) in vr.iter().zip(value) {
            match self.reference(r)? {
                RealRef::Param(i) if self.layout.settable[r as usize] => {
                    self.params.set_index(i, v).map_err(|e| format!("{}: {e}", e.code()))?;
                }
                _ => {
                    return Err(format!(
                        "{}: value reference {r} is not an input or a parameter and cannot be set",
                        codes::VALUE_REFERENCE
                    ))
                }
            }
        }
        self.ex.set_params(self.params.as_slice());
        match self.phase {
            Phase::Instantiated => self.y = self.ex.start(),
            Phase::Initialization => self.init_dirty = true,
            _ => {}
        }
        self.invalidate();
        Ok(OK)
    }

    pub fn snapshot(&self) -> Snapshot {
        let p = self.params.as_slice();
        Snapshot {
            guid: self.layout.guid.clone(),
            t: self.t,
            y: self.y.clone(),
            d: self.ex.discrete(),
            overrides: (0..self.params.names().len())
                .filter(|&i| self.params.is_overridden(i))
                .map(|i| (i, p[i]))
                .collect(),
            phase: self.phase,
            init: self.init.clone(),
        }
    }

    pub fn restore(&mut self, s: &Snapshot) -> Result<Fmi2Status, String> {
        if s.y.len() != self.y.len() || s.d.len() != self.ex.discrete().len() {
            return Err(format!("{}: the FMU state belongs to another FMU", codes::GUID));
        }
        let mut params = self.model.params();
        for &(i, v) in &s.overrides {
            params.set_index(i, v).map_err(|e| format!("{}: {e}", e.code()))?;
        }
        self.params = params;
        self.ex.set_params(self.params.as_slice());
        self.ex.set_discrete(&s.d);
        self.y = s.y.clone();
        self.t = s.t;
        self.phase = s.phase;
        self.init = s.init.clone();
        self.init_dirty = false;
        self.invalidate();
        self.consistent = true;
        Ok(OK)
    }

    // ---- Model Exchange ----

    pub fn new_discrete_states(&mut self, info: &mut EventInfo) -> Result<Fmi2Status, String> {
        self.require_me()?;
        let states = self.ex.state_indices().to_vec();
        let before: Vec<f64> = states.iter().map(|&i| self.y[i]).collect();
        self.ex
            .event_iteration(EventMode::Event, self.t, &mut self.y)
            .map_err(sim_error)?;
        self.invalidate();
        self.consistent = true;
        let moved = states.iter().zip(&before).any(|(&i, &b)| self.y[i] != b);
        info.new_discrete_states_needed = 0;
        info.terminate_simulation = 0;
        info.nominals_of_continuous_states_changed = 0;
        info.values_of_continuous_states_changed = moved as i32;
        match self.ex.next_time_event(self.t) {
            Some(te) => {
                info.next_event_time_defined = 1;
                info.next_event_time = te;
            }
            None => {
                info.next_event_time_defined = 0;
                info.next_event_time = 0.0;
            }
        }
        if self.logging {
            self.log(OK, "logEvents", &format!("event iteration at t = {}", self.t));
        }
        Ok(OK)
    }

    pub fn set_time(&mut self, t: f64) {
        self.t = t;
        self.invalidate();
    }

    pub fn set_states(&mut self, x: &[f64]) -> Result<Fmi2Status, String> {
        let idx = self.ex.state_indices();
        if x.len() != idx.len() {
            return Err(format!(
                "{}: {} states given, the model has {}",
                codes::ARGUMENT,
                x.len(),
                idx.len()
            ));
        }
        for (&i, &v) in idx.iter().zip(x) {
            self.y[i] = v;
        }
        self.invalidate();
        Ok(OK)
    }

    pub fn get_states(&mut self, x: &mut [f64]) -> Result<Fmi2Status, String> {
        self.ensure_consistent()?;
        let idx = self.ex.state_indices();
        if x.len() != idx.len() {
            return Err(format!(
                "{}: {} states asked, the model has {}",
                codes::ARGUMENT,
                x.len(),
                idx.len()
            ));
        }
        for (v, &i) in x.iter_mut().zip(idx) {
            *v = self.y[i];
        }
        Ok(OK)
    }

    pub fn get_nominals(&mut self, x: &mut [f64]) -> Result<Fmi2Status, String> {
        let idx = self.ex.state_indices();
        let nominal = self.cm().nominal();
        if x.len() != idx.len() {
            return Err(format!(
                "{}: {} nominals asked, the model has {}",
                codes::ARGUMENT,
                x.len(),
                idx.len()
            ));
        }
        for (v, &i) in x.iter_mut().zip(idx) {
            *v = if nominal[i].is_finite() && nominal[i] > 0.0 {
                nominal[i]
            } else {
                1.0
            };
        }
        Ok(OK)
    }

    pub fn get_derivatives(&mut self, dx: &mut [f64]) -> Result<Fmi2Status, String> {
        if dx.len() != self.dx.len() {
            return Err(format!(
                "{}: {} derivatives asked, the model has {}",
                codes::ARGUMENT,
                dx.len(),
                self.dx.len()
            ));
        }
        self.ensure_derivatives()?;
        dx.copy_from_slice(&self.dx);
        Ok(OK)
    }

    pub fn get_event_indicators(&mut self, g: &mut [f64]) -> Result<Fmi2Status, String> {
        let n = self.cm().n_roots();
        if g.len() != n {
            return Err(format!(
                "{}: {} event indicators asked, the model has {n}",
                codes::ARGUMENT,
                g.len()
            ));
        }
        self.ensure_consistent()?;
        self.ex.roots(self.t, &mut self.y, g).map_err(sim_error)?;
        Ok(OK)
    }

    // ---- Co-Simulation ----

    pub fn do_step(&mut self, t: f64, h: f64) -> Result<Fmi2Status, String> {
        if !self.cs {
            return Err(format!("{}: fmi2DoStep on a Model Exchange instance", codes::STATE));
        }
        if self.phase != Phase::Step {
            return Err(format!(
                "{}: fmi2DoStep before fmi2ExitInitializationMode",
                codes::STATE
            ));
        }
        if !(h.is_finite() && h >= 0.0) || !t.is_finite() {
            return Err(format!("{}: communication step {h} at t = {t}", codes::ARGUMENT));
        }
        if h == 0.0 {
            return Ok(OK);
        }
        let start = match self.init.take() {
            Some((y, d)) => StartState { t, y, d, initial: true },
            None => StartState {
                t,
                y: self.y.clone(),
                d: self.ex.discrete(),
                initial: false,
            },
        };
        let sim = self.sim.as_mut().expect("a Co-Simulation instance has a simulator");
        sim.set_params(self.params.as_slice());
        let r = sim.run(&start, t + h, &OutputSpec::final_only());
        match r {
            Ok(r) => {
                self.y = r.final_state.y;
                self.ex.set_discrete(&r.final_state.d);
                self.t = t + h;
                self.invalidate();
                self.consistent = true;
                Ok(OK)
            }
            Err(e) => {
                // The instance stays at the start of the failed step.
                if start.initial {
                    self.init = Some((start.y, start.d));
                }
                Err(sim_error(e))
            }
        }
    }

    // ---- Directional derivatives ----

    /// Directional derivatives of derivative or output unknowns with respect
    /// to state or input knowns. States → derivatives uses the symbolic
    /// Jacobian, with the algebraic unknowns eliminated through their block
    /// (`dz = -J_zz⁻¹ J_zx dx`); every other pair uses central differences
    /// of the same reduced map.
    pub fn directional_derivative(
        &mut self,
        unknown: &[u32],
        known: &[u32],
        dv_known: &[f64],
        dv_unknown: &mut [f64],
    ) -> Result<Fmi2Status, String> {
        self.ensure_consistent()?;
        let cm = self.cm();
        let states = self.ex.state_indices().to_vec();
        let outputs = cm.output_names();
        let state_of_output: std::collections::HashMap<usize, usize> = states
            .iter()
            .enumerate()
            .filter_map(|(k, &i)| outputs.iter().position(|o| *o == cm.y_names()[i]).map(|o| (o, k)))
            .collect();
        enum Known {
            State(usize),
            Param(usize),
        }
        let mut knowns = Vec::with_capacity(known.len());
        for &r in known {
            knowns.push(match self.reference(r)? {
                RealRef::Output(o) if state_of_output.contains_key(&o) => Known::State(state_of_output[&o]),
                RealRef::Param(i) => Known::Param(i),
                _ => {
                    return Err(format!(
                        "{}: value reference {r} is neither a state nor an input or parameter",
                        codes::VALUE_REFERENCE
                    ))
                }
            });
        }
        // A derivative the model names among its outputs (`der(x)`) is a derivative unknown too.
        let der_of_output: std::collections::HashMap<usize, usize> = states
            .iter()
            .enumerate()
            .filter_map(|(k, &i)| {
                let name = format!("der({})", cm.y_names()[i]);
                outputs.iter().position(|o| *o == name).map(|o| (o, k))
            })
            .collect();
        let refs: Vec<RealRef> = unknown
            .iter()
            .map(|&r| {
                self.reference(r).map(|x| match x {
                    RealRef::Output(o) if der_of_output.contains_key(&o) => RealRef::Derivative(der_of_output[&o]),
                    other => other,
                })
            })
            .collect::<Result<_, _>>()?;
        let symbolic = knowns.iter().all(|k| matches!(k, Known::State(_)))
            && refs.iter().all(|r| matches!(r, RealRef::Derivative(_)));
        if symbolic {
            let n = cm.n();
            let mut v = vec![0.0; n];
            for (k, &dv) in knowns.iter().zip(dv_known) {
                if let Known::State(s) = k {
                    v[states[*s]] += dv;
                }
            }
            let pat = cm.jacobian_pattern();
            let mut vals = vec![0.0; pat.nnz()];
            self.ex.jacobian(self.t, &self.y, &mut vals).map_err(sim_error)?;
            let alg: Vec<usize> = (0..n).filter(|&i| !cm.differential()[i]).collect();
            let jv = |v: &[f64]| {
                let mut out = vec![0.0; n];
                for j in 0..n {
                    if v[j] != 0.0 {
                        for e in pat.col_ptr[j]..pat.col_ptr[j + 1] {
                            out[pat.row_idx[e]] += vals[e] * v[j];
                        }
                    }
                }
                out
            };
            if !alg.is_empty() {
                let mut pos = vec![usize::MAX; n];
                for (k, &i) in alg.iter().enumerate() {
                    pos[i] = k;
                }
                let mut jzz = nalgebra::DMatrix::<f64>::zeros(alg.len(), alg.len());
                for (c, &j) in alg.iter().enumerate() {
                    for e in pat.col_ptr[j]..pat.col_ptr[j + 1] {
                        let r = pos[pat.row_idx[e]];
                        if r != usize::MAX {
                            jzz[(r, c)] = vals[e];
                        }
                    }
                }
                let r = jv(&v);
                let rhs = nalgebra::DVector::from_iterator(alg.len(), alg.iter().map(|&i| -r[i]));
                let dz = jzz
                    .lu()
                    .solve(&rhs)
                    .ok_or_else(|| format!("{}: the algebraic Jacobian block is singular", codes::EVALUATION))?;
                for (k, &i) in alg.iter().enumerate() {
                    v[i] = dz[k];
                }
            }
            let out = jv(&v);
            for (o, r) in dv_unknown.iter_mut().zip(&refs) {
                if let RealRef::Derivative(k) = r {
                    *o = out[states[*k]];
                }
            }
            return Ok(OK);
        }
        // Central differences: perturb the knowns along the direction, re-solve, evaluate.
        let (y0, p0) = (self.y.clone(), self.params.clone());
        let nominal = cm.nominal();
        // The step moves no known by more than cbrt(eps) of its own magnitude.
        let mut h = f64::INFINITY;
        for (k, &dv) in knowns.iter().zip(dv_known) {
            if dv != 0.0 {
                let x = match k {
                    Known::State(s) => y0[states[*s]].abs().max(nominal[states[*s]].abs()),
                    Known::Param(i) => p0.as_slice()[*i].abs(),
                };
                h = h.min(f64::EPSILON.cbrt() * x.max(1.0) / dv.abs());
            }
        }
        if !h.is_finite() {
            dv_unknown.iter_mut().for_each(|o| *o = 0.0);
            return Ok(OK);
        }
        let eval = |this: &mut Instance, sign: f64| -> Result<Vec<f64>, String> {
            this.y.copy_from_slice(&y0);
            this.params = p0.clone();
            for (k, &dv) in knowns.iter().zip(dv_known) {
                match k {
                    Known::State(s) => this.y[states[*s]] += sign * h * dv,
                    Known::Param(i) => {
                        let v = this.params.as_slice()[*i] + sign * h * dv;
                        this.params.set_index(*i, v).map_err(|e| format!("{}: {e}", e.code()))?;
                    }
                }
            }
            this.ex.set_params(this.params.as_slice());
            this.invalidate();
            let mut out = vec![0.0; unknown.len()];
            this.get_real(unknown, &mut out)?;
            Ok(out)
        };
        let plus = eval(self, 1.0);
        let minus = plus.as_ref().ok().map(|_| eval(self, -1.0));
        // Back to the unperturbed point whatever happened.
        self.y = y0;
        self.params = p0;
        self.ex.set_params(self.params.as_slice());
        self.invalidate();
        let (plus, minus) = (plus?, minus.expect("evaluated after a success")?);
        for ((o, a), b) in dv_unknown.iter_mut().zip(&plus).zip(&minus) {
            *o = (a - b) / (2.0 * h);
        }
        Ok(OK)
    }
}

#[cfg(test)]
mod tests {
    use super::resource_dir;
    use std::path::PathBuf;

    #[test]
    fn resource_uris_become_paths() {
        assert_eq!(
            resource_dir("file:///tmp/a%20b/resources"),
            PathBuf::from("/tmp/a b/resources")
        );
        assert_eq!(resource_dir("file:/tmp/x"), PathBuf::from("/tmp/x"));
        assert_eq!(resource_dir("file://localhost/tmp/x"), PathBuf::from("/tmp/x"));
        assert_eq!(resource_dir("/plain/path"), PathBuf::from("/plain/path"));
        // A stray percent sign stays as it is.
        assert_eq!(resource_dir("file:///tmp/100%"), PathBuf::from("/tmp/100%"));
    }
}
