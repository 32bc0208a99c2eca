//! The `kirchhoff` Python module: compile TOML systems, change parameters,
//! simulate (with the GIL released) and run experiments from Python.
//!
//! Every error reaches Python as `kirchhoff.KirchhoffError` with the stable
//! code of the diagnostic or simulation error and, for model diagnostics,
//! the file, line and column. Work that can panic runs under
//! `catch_unwind`, so no panic crosses into the interpreter.

mod codes;

use kirchhoff::dae::Severity;
use kirchhoff::StartState;
use kirchhoff::{CompiledFormat, Error, ExperimentSettings, Method, Model, ParamSet, Session, SimOutput, SimSpec};
use numpy::{PyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyException, PyImportError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyString, PyTuple, PyType};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

pyo3::create_exception!(
    kirchhoff,
    KirchhoffError,
    PyException,
    "A Kirchhoff diagnostic or simulation error. `code` is its stable code (`stage::Ennn`, \
     such as a `model::` or `sim::` code), `codes` all codes carried, and `file`, `line` and `column` \
     locate model diagnostics (None otherwise); str() is the rendered report."
);

/// An error as plain data, built where the session (and so the sources its
/// spans point into) is at hand, so that it can leave a `detach` closure
/// and become a Python exception afterwards.
struct Failure {
    message: String,
    code: Option<String>,
    codes: Vec<String>,
    file: Option<String>,
    line: Option<usize>,
    column: Option<usize>,
}

impl Failure {
    fn new(code: &str, message: impl Into<String>) -> Self {
        Failure {
            message: message.into(),
            code: Some(code.to_string()),
            codes: vec![code.to_string()],
            file: None,
            line: None,
            column: None,
        }
    }

    fn from_error(e: &Error, session: Option<&Session>) -> Self {
        let codes: Vec<String> = e.codes().iter().map(|c| c.to_string()).collect();
        let mut f = Failure {
            message: e.to_string(),
            code: codes.first().cloned(),
            codes,
            file: None,
            line: None,
            column: None,
        };
        if let Error::Diagnostics { diagnostics, .. } = e {
            // The first error, not a warning printed with it, is what failed.
            let first = diagnostics
                .iter()
                .find(|d| d.severity == Severity::Error)
                .or(diagnostics.first());
            if let Some(d) = first {
                f.code = Some(d.code.clone());
                if let Some((path, line, column)) = session.and_then(|s| s.locate(d)) {
                    f.file = Some(path.display().to_string());
                    f.line = Some(line);
                    f.column = Some(column);
                }
            }
        }
        f
    }

    fn into_pyerr(self, py: Python<'_>) -> PyErr {
        let err = KirchhoffError::new_err(self.message);
        let v = err.value(py);
        let set = || -> PyResult<()> {
            v.setattr("code", self.code)?;
            v.setattr("codes", PyTuple::new(py, self.codes)?)?;
            v.setattr("file", self.file)?;
            v.setattr("line", self.line)?;
            v.setattr("column", self.column)?;
            Ok(())
        };
        match set() {
            Ok(()) => err,
            Err(e) => e,
        }
    }
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}

/// Runs `f` without the GIL and with panics turned into [`codes::INTERNAL`].
fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Failure> + Send) -> PyResult<T> {
    let r = py.detach(|| match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(Failure::new(
            codes::INTERNAL,
            format!(
                "{}: internal error (a bug in Kirchhoff, please report it): {}",
                codes::INTERNAL,
                panic_text(&*payload)
            ),
        )),
    });
    r.map_err(|f| f.into_pyerr(py))
}

fn method(name: Option<&str>) -> PyResult<Option<Method>> {
    match name {
        None => Ok(None),
        Some("bdf") => Ok(Some(Method::Bdf)),
        Some("esdirk34") => Ok(Some(Method::Esdirk34)),
        Some(other) => Err(PyValueError::new_err(format!(
            "method must be \"bdf\" or \"esdirk34\", got {other:?}"
        ))),
    }
}

/// A read-only numpy copy of `values`.
fn array<'py>(py: Python<'py>, values: &[f64]) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let a = PyArray1::from_slice(py, values);
    let kw = PyDict::new(py);
    kw.set_item("write", false)?;
    a.call_method("setflags", (), Some(&kw))?;
    Ok(a)
}

/// Whether a `compile` argument given as a string is the system's text
/// rather than a path: TOML systems span lines and start with a table.
fn is_toml_text(s: &str) -> bool {
    s.contains('\n') || s.trim_start().starts_with('[')
}

/// Compiles a system file or the text of one.
///
/// A `str` holding several lines (or starting with `[`) is the system's text;
/// its `uses` paths resolve against `base` (default: the current directory).
/// Anything else is a path.
#[pyfunction]
#[pyo3(signature = (source, *, base=None))]
fn compile(py: Python<'_>, source: &Bound<'_, PyAny>, base: Option<PathBuf>) -> PyResult<PyModel> {
    enum Src {
        Text(String),
        File(PathBuf),
    }
    let src = match source.cast::<PyString>() {
        Ok(s) => {
            let s = s.to_str()?.to_owned();
            if is_toml_text(&s) {
                Src::Text(s)
            } else {
                Src::File(PathBuf::from(s))
            }
        }
        Err(_) => Src::File(source.extract::<PathBuf>()?),
    };
    let base = match base {
        Some(b) => b,
        None => std::env::current_dir().map_err(|e| PyValueError::new_err(e.to_string()))?,
    };
    let model = detached(py, move || {
        let mut session = Session::new();
        let r = match &src {
            Src::Text(t) => session.compile_str(base.join("<string>"), t),
            Src::File(p) => session.compile_file(p),
        };
        r.map_err(|e| Failure::from_error(&e, Some(&session)))
    })?;
    Ok(PyModel { model })
}

/// Loads a model saved with `Model.save` (JSON or binary).
#[pyfunction]
fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyModel> {
    let model = detached(py, move || {
        Model::load_compiled(&path).map_err(|e| Failure::from_error(&e, None))
    })?;
    Ok(PyModel { model })
}

/// Loads a model from the bytes of `Model.to_bytes` (what pickling uses).
#[pyfunction]
fn load_bytes(py: Python<'_>, data: Vec<u8>) -> PyResult<PyModel> {
    let model = detached(py, move || {
        Model::from_saved_bytes(&data, &kirchhoff::media::registry()).map_err(|e| Failure::from_error(&e, None))
    })?;
    Ok(PyModel { model })
}

/// Runs an experiment file as `kirchhoff run` does; the results are
/// written to `out`. Returns a summary with the runs' KPIs.
#[pyfunction]
#[pyo3(signature = (path, out, *, threads=None, rtol=None, method=None))]
fn run_experiment<'py>(
    py: Python<'py>,
    path: PathBuf,
    out: PathBuf,
    threads: Option<usize>,
    rtol: Option<f64>,
    method: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let settings = ExperimentSettings {
        threads,
        rtol,
        method: self::method(method)?,
        ..ExperimentSettings::default()
    };
    let out2 = out.clone();
    let (summary, runs_json) = detached(py, move || {
        let mut session = Session::new();
        let mut s = session
            .run_experiment(&path, &out2, &settings)
            .map_err(|e| Failure::from_error(&e, Some(&session)))?;
        // Series stay in the output directory; the summary carries the KPIs.
        for r in &mut s.results.runs {
            r.series = None;
        }
        let json = serde_json_runs(&s.experiment, &s.results.runs)?;
        Ok((s, json))
    })?;
    let d = PyDict::new(py);
    d.set_item("name", &summary.name)?;
    d.set_item("out", out)?;
    d.set_item("runs", py.import("json")?.call_method1("loads", (runs_json,))?)?;
    d.set_item("dp_solutions", summary.dp_solutions)?;
    d.set_item("wall_s", summary.wall.as_secs_f64())?;
    Ok(d)
}

/// The runs as JSON, each run's KPIs as an object keyed by the experiment's KPI names.
fn serde_json_runs(
    exp: &kirchhoff::experiment::Experiment,
    runs: &[kirchhoff::experiment::RunRecord],
) -> Result<String, Failure> {
    let encode = |e: serde_json::Error| Failure::new(codes::ENCODE, format!("{}: {e}", codes::ENCODE));
    let mut out = Vec::new();
    for r in runs {
        let mut v = serde_json::to_value(r).map_err(encode)?;
        let kpis: serde_json::Map<String, serde_json::Value> = exp
            .kpis
            .iter()
            .zip(&r.kpis)
            .map(|(k, x)| (k.name.clone(), serde_json::json!(x)))
            .collect();
        v["kpis"] = serde_json::Value::Object(kpis);
        out.push(v);
    }
    serde_json::to_string(&out).map_err(encode)
}

/// A compiled model. Parameter changes never recompile it.
#[pyclass(name = "Model", module = "kirchhoff", frozen)]
struct PyModel {
    model: Model,
}

#[pymethods]
impl PyModel {
    #[getter]
    fn name(&self) -> String {
        self.model.compiled().name.clone()
    }

    /// Names of the variables that can be recorded.
    #[getter]
    fn outputs(&self) -> Vec<String> {
        use kirchhoff::codegen::System;
        self.model.compiled().output_names().to_vec()
    }

    /// Names of the solver unknowns `y` (states first), the order of `State.y`.
    #[getter]
    fn unknowns(&self) -> Vec<String> {
        use kirchhoff::codegen::System;
        self.model.compiled().y_names().to_vec()
    }

    /// The unit text of a variable ("" if dimensionless or unknown).
    fn unit(&self, name: &str) -> String {
        self.model.unit_of(name).to_string()
    }

    /// The default parameter set (a copy: changing it changes no other run).
    fn params(&self) -> PyParams {
        PyParams { p: self.model.params() }
    }

    /// The model's start state at time `start` (before initialisation).
    #[pyo3(signature = (start=0.0, params=None))]
    fn initial_state(&self, py: Python<'_>, start: f64, params: Option<PyRef<'_, PyParams>>) -> PyResult<PyState> {
        let p = params.map(|p| p.p.clone()).unwrap_or_else(|| self.model.params());
        let sim = self
            .model
            .simulator(&p, &SimSpec::default())
            .map_err(|e| Failure::from_error(&e, None).into_pyerr(py))?;
        Ok(PyState {
            state: sim.initial_state(start),
        })
    }

    /// Simulates from `start` (or from `start_state`, whose time is then the
    /// start) to `t_end`; `interval=None` records every accepted step.
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (t_end, start=0.0, interval=None, vars=None, rtol=None, params=None, *, start_state=None, method=None, atol_scale=None, max_steps=None))]
    fn simulate(
        &self,
        py: Python<'_>,
        t_end: f64,
        start: f64,
        interval: Option<f64>,
        vars: Option<Vec<String>>,
        rtol: Option<f64>,
        params: Option<PyRef<'_, PyParams>>,
        start_state: Option<PyRef<'_, PyState>>,
        method: Option<&str>,
        atol_scale: Option<f64>,
        max_steps: Option<usize>,
    ) -> PyResult<PyRun> {
        let defaults = SimSpec::default();
        let spec = SimSpec {
            t0: start_state.as_ref().map_or(start, |s| s.state.t),
            t_end,
            interval,
            rtol: rtol.unwrap_or(defaults.rtol),
            atol_scale: atol_scale.unwrap_or(defaults.atol_scale),
            vars,
            method: self::method(method)?.unwrap_or(defaults.method),
            linear_solver: defaults.linear_solver,
            strict_domains: defaults.strict_domains,
            max_steps: max_steps.unwrap_or(defaults.max_steps),
        };
        let p = params.map(|p| p.p.clone()).unwrap_or_else(|| self.model.params());
        let state = start_state.map(|s| s.state.clone());
        let model = self.model.clone();
        let out = detached(py, move || {
            let r = match &state {
                Some(s) => model.simulate_from(&p, &spec, s),
                None => model.simulate(&p, &spec),
            };
            r.map_err(|e| Failure::from_error(&e, None))
        })?;
        PyRun::new(py, &self.model, out)
    }

    /// Saves the compiled model (JSON by default, or compact binary).
    #[pyo3(signature = (path, *, binary=false))]
    fn save(&self, py: Python<'_>, path: PathBuf, binary: bool) -> PyResult<()> {
        let model = self.model.clone();
        detached(py, move || {
            let format = if binary {
                CompiledFormat::Binary
            } else {
                CompiledFormat::Json
            };
            model
                .save_compiled_as(&path, format)
                .map_err(|e| Failure::from_error(&e, None))
        })
    }

    /// The saved form as bytes (binary unless `binary=False`).
    #[pyo3(signature = (*, binary=true))]
    fn to_bytes<'py>(&self, py: Python<'py>, binary: bool) -> PyResult<Bound<'py, PyBytes>> {
        let format = if binary {
            CompiledFormat::Binary
        } else {
            CompiledFormat::Json
        };
        let bytes = self
            .model
            .to_saved_bytes(format)
            .map_err(|e| Failure::from_error(&e, None).into_pyerr(py))?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// Pickling goes through the saved binary form (for multiprocessing).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let f = py.import("kirchhoff")?.getattr("load_bytes")?;
        Ok((f, (self.to_bytes(py, true)?,)))
    }

    fn __repr__(&self) -> String {
        let st = self.model.compiled().stats();
        format!(
            "<kirchhoff.Model {:?}: {} states, {} algebraic, {} parameters>",
            self.model.compiled().name,
            st.n_states,
            st.n_algebraic,
            self.model.params().names().len()
        )
    }
}

/// A full parameter vector with names; dependent parameters follow changes.
#[pyclass(name = "Params", module = "kirchhoff")]
struct PyParams {
    p: ParamSet,
}

fn unknown_parameter(py: Python<'_>, p: &ParamSet, name: &str) -> PyErr {
    let e = Error::Param(kirchhoff::ParamError::UnknownParameter(name.to_string()));
    let mut f = Failure::from_error(&e, None);
    if let Some(s) = kirchhoff::syntax::doc::suggest(name, p.names().iter().map(|s| s.as_str())) {
        f.message.push_str(&format!("; {s}"));
    }
    f.message = format!("{}: {}", f.code.as_deref().unwrap_or(""), f.message);
    f.into_pyerr(py)
}

fn param_error(py: Python<'_>, e: kirchhoff::ParamError) -> PyErr {
    let code = e.code();
    Failure {
        message: format!("{code}: {e}"),
        ..Failure::new(code, "")
    }
    .into_pyerr(py)
}

#[pymethods]
impl PyParams {
    /// The value of a parameter.
    fn get(&self, py: Python<'_>, name: &str) -> PyResult<f64> {
        self.p.get(name).ok_or_else(|| unknown_parameter(py, &self.p, name))
    }

    /// Sets a parameter and re-evaluates the parameters that depend on it.
    fn set(&mut self, py: Python<'_>, name: &str, value: f64) -> PyResult<()> {
        if self.p.get(name).is_none() {
            return Err(unknown_parameter(py, &self.p, name));
        }
        self.p.set(name, value).map_err(|e| param_error(py, e))
    }

    /// Replaces a table's breakpoints and values (same sizes as compiled).
    fn set_table(&mut self, py: Python<'_>, name: &str, x: Vec<f64>, values: Vec<f64>) -> PyResult<()> {
        self.p.set_table(name, &x, &values).map_err(|e| param_error(py, e))
    }

    /// The first breakpoint vector of a table.
    fn table_x<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        match self.p.table_x(name) {
            Some(x) => array(py, x),
            None => Err(param_error(py, kirchhoff::ParamError::UnknownTable(name.to_string()))),
        }
    }

    #[getter]
    fn names(&self) -> Vec<String> {
        self.p.names().to_vec()
    }

    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (n, v) in self.p.names().iter().zip(self.p.as_slice()) {
            d.set_item(n, v)?;
        }
        Ok(d)
    }

    fn copy(&self) -> PyParams {
        PyParams { p: self.p.clone() }
    }

    fn __getitem__(&self, py: Python<'_>, name: &str) -> PyResult<f64> {
        self.get(py, name)
    }

    fn __setitem__(&mut self, py: Python<'_>, name: &str, value: f64) -> PyResult<()> {
        self.set(py, name, value)
    }

    fn __contains__(&self, name: &str) -> bool {
        self.p.get(name).is_some()
    }

    fn __len__(&self) -> usize {
        self.p.names().len()
    }

    fn __repr__(&self) -> String {
        format!("<kirchhoff.Params: {} parameters>", self.p.names().len())
    }
}

/// A point to start or continue a simulation from (`Result.final_state`).
#[pyclass(name = "State", module = "kirchhoff", frozen)]
struct PyState {
    state: StartState,
}

#[pymethods]
impl PyState {
    /// `y` in `Model.unknowns` order (or the states only); `d` the discrete
    /// values. `initial=True` starts an experiment (initial events run).
    #[new]
    #[pyo3(signature = (t, y, d, initial=false))]
    fn new(t: f64, y: Vec<f64>, d: Vec<f64>, initial: bool) -> Self {
        PyState {
            state: StartState { t, y, d, initial },
        }
    }

    #[getter]
    fn t(&self) -> f64 {
        self.state.t
    }

    #[getter]
    fn y<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        array(py, &self.state.y)
    }

    #[getter]
    fn d<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        array(py, &self.state.d)
    }

    #[getter]
    fn initial(&self) -> bool {
        self.state.initial
    }

    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyType>, (f64, Vec<f64>, Vec<f64>, bool))> {
        let s = &self.state;
        Ok((py.get_type::<PyState>(), (s.t, s.y.clone(), s.d.clone(), s.initial)))
    }

    fn __repr__(&self) -> String {
        format!(
            "<kirchhoff.State t={} ({} unknowns, {} discrete)>",
            self.state.t,
            self.state.y.len(),
            self.state.d.len()
        )
    }
}

/// The recorded results of one run, by column.
#[pyclass(name = "Result", module = "kirchhoff", frozen)]
struct PyRun {
    t: Py<PyArray1<f64>>,
    names: Vec<String>,
    columns: Vec<Py<PyArray1<f64>>>,
    units: Vec<String>,
    final_state: StartState,
    stats: kirchhoff::Stats,
}

impl PyRun {
    fn new(py: Python<'_>, model: &Model, out: SimOutput) -> PyResult<Self> {
        let names = out.names().to_vec();
        let mut columns = Vec::with_capacity(names.len());
        for n in &names {
            let s = out
                .series(n)
                .map_err(|e| Failure::from_error(&e, None).into_pyerr(py))?;
            columns.push(array(py, s)?.unbind());
        }
        Ok(PyRun {
            t: array(py, out.time())?.unbind(),
            units: names.iter().map(|n| model.unit_of(n).to_string()).collect(),
            names,
            columns,
            final_state: out.final_state.clone(),
            stats: out.stats.clone(),
        })
    }

    fn column(&self, py: Python<'_>, name: &str) -> PyResult<&Py<PyArray1<f64>>> {
        match self.names.iter().position(|n| n == name) {
            Some(j) => Ok(&self.columns[j]),
            None => {
                let e = Error::UnknownVariable {
                    name: name.to_string(),
                    place: "outputs",
                    help: kirchhoff::syntax::doc::suggest(name, self.names.iter().map(|s| s.as_str())),
                };
                let f = Failure::from_error(&e, None);
                Err(f.into_pyerr(py))
            }
        }
    }
}

#[pymethods]
impl PyRun {
    /// Output times (s).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.t.bind(py).clone()
    }

    /// Names of the recorded variables.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// Unit text per recorded variable.
    #[getter]
    fn units<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (n, u) in self.names.iter().zip(&self.units) {
            d.set_item(n, u)?;
        }
        Ok(d)
    }

    /// The state at the end of the run, to continue from with
    /// `Model.simulate(..., start_state=state)`.
    #[getter]
    fn final_state(&self) -> PyState {
        PyState {
            state: self.final_state.clone(),
        }
    }

    /// Solver statistics (steps, rejected_steps, rhs_evals, jac_evals,
    /// lu_factorisations, events, wall_s).
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.stats;
        let d = PyDict::new(py);
        d.set_item("steps", s.steps)?;
        d.set_item("rejected_steps", s.rejected_steps)?;
        d.set_item("rhs_evals", s.rhs_evals)?;
        d.set_item("jac_evals", s.jac_evals)?;
        d.set_item("lu_factorisations", s.lu_factorisations)?;
        d.set_item("events", s.events)?;
        d.set_item("wall_s", s.wall.as_secs_f64())?;
        Ok(d)
    }

    fn __getitem__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(self.column(py, name)?.bind(py).clone())
    }

    fn __contains__(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }

    /// Number of output times.
    fn __len__(&self, py: Python<'_>) -> usize {
        self.t.bind(py).len()
    }

    /// `{"time": t, name: values, ...}`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("time", self.t.bind(py))?;
        for (n, c) in self.names.iter().zip(&self.columns) {
            d.set_item(n, c.bind(py))?;
        }
        Ok(d)
    }

    /// A pandas DataFrame indexed by time (pandas is imported only here).
    fn to_pandas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pd = py
            .import("pandas")
            .map_err(|_| PyImportError::new_err("Result.to_pandas() needs pandas: pip install pandas"))?;
        let data = PyDict::new(py);
        for (n, c) in self.names.iter().zip(&self.columns) {
            data.set_item(n, c.bind(py))?;
        }
        let kw = PyDict::new(py);
        kw.set_item("name", "time")?;
        let index = pd.getattr("Index")?.call((self.t.bind(py),), Some(&kw))?;
        let kw = PyDict::new(py);
        kw.set_item("index", index)?;
        pd.getattr("DataFrame")?.call((data,), Some(&kw))
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "<kirchhoff.Result: {} times x {} variables>",
            self.t.bind(py).len(),
            self.names.len()
        )
    }
}

#[pymodule(name = "kirchhoff")]
fn kirchhoff_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let err = py.get_type::<KirchhoffError>();
    // Class-level defaults, so every instance has the attributes.
    for a in ["code", "file", "line", "column"] {
        err.setattr(a, py.None())?;
    }
    err.setattr("codes", PyTuple::empty(py))?;
    m.add("KirchhoffError", err)?;
    m.add_class::<PyModel>()?;
    m.add_class::<PyParams>()?;
    m.add_class::<PyState>()?;
    m.add_class::<PyRun>()?;
    m.add_function(wrap_pyfunction!(compile, m)?)?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(load_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(run_experiment, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("FORMAT_VERSION", kirchhoff::saved::FORMAT_VERSION)?;
    Ok(())
}
