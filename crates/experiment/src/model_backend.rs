//! The [`Backend`] over a compiled Kirchhoff model.
//!
//! The experiment names what the back end touches: `[model] ambient`, the parameter each run
//! sets to the scenario's ambient temperature; `[control]`, the time tables (rewritten with a
//! piecewise-constant schedule) and parameters its strategies set; and the model variables its
//! formulas read (`start(x)`, `final(x)`, `change(x)`), which each run measures at its first
//! and last output row. Integrals are quadrature states of the model (`der(E) = ...`), so they
//! are as accurate as the integration itself. Every name is resolved once, when the back end
//! is built.

use crate::backend::{Backend, BackendError, Measured, RunOutcome, RunRequest, Series, StateSnapshot};
use crate::schema::{ControlTarget, Experiment};
use kirchhoff_codegen::{CompiledModel, ParamSet, System};
use kirchhoff_dae::{Dimension, Span};
use kirchhoff_sim::{OutputSpec, OutputTimes, SimOptions, Simulator, StartState};

/// Where a control goes in the parameter vector.
enum Slot {
    /// A time table and its number of breakpoints.
    Table(String, usize),
    Param(String),
}

/// A compiled model plus its default parameters and the experiment's resolved names.
pub struct ModelBackend<'m> {
    model: &'m CompiledModel,
    base: ParamSet,
    ambient: String,
    /// One per `[control]`, with its default in SI.
    controls: Vec<(Slot, f64)>,
    /// Output index of each measured variable (the experiment's `measured` order).
    measured: Vec<usize>,
    /// Whether runs track the measured variables' extremes (a formula reads `peak` or
    /// `trough`).
    extremes: bool,
    opts: SimOptions,
    id: String,
}

/// One name of the experiment that does not fit the compiled model.
#[derive(Debug, Clone, PartialEq)]
pub struct BindingProblem {
    /// Where the name is written; `None` for a missing binding.
    pub span: Option<Span>,
    pub message: String,
    /// A close name of the right kind ("did you mean"), or what to do.
    pub help: Option<String>,
}

use kirchhoff_syntax::units::dimension_text as dim_text;

/// Every name of the experiment checked against the model at once: `[model] ambient` a
/// parameter, each control's table or parameter (with its unit's dimension), each measured
/// variable an output, each DP grid state a state, each recorded series an output, and the
/// dimension of every KPI and cost formula against its declared unit. `dim_of` gives the SI
/// dimension of a model name (variable, parameter, or a table's values) where it is known.
pub fn check_bindings(
    model: &CompiledModel,
    exp: &Experiment,
    dim_of: &dyn Fn(&str) -> Option<Dimension>,
) -> Vec<BindingProblem> {
    let base = model.params();
    let outputs = model.output_names();
    let states = model.y_names();
    let mut problems = Vec::new();
    let params = base.names().to_vec();
    let tables: Vec<String> = base.table_names().map(|s| s.to_string()).collect();
    let missing =
        |problems: &mut Vec<BindingProblem>, span: Option<Span>, what: String, name: &str, candidates: &[String]| {
            let help = kirchhoff_syntax::doc::suggest(name, candidates.iter().map(|s| s.as_str()))
                .or_else(|| Some("`kirchhoff simulate SYSTEM --list-vars` lists the system's names".into()));
            problems.push(BindingProblem {
                span,
                message: what,
                help,
            });
        };
    match exp.model.iter().position(|(r, _)| r == "ambient") {
        Some(i) => {
            let name = &exp.model[i].1;
            if base.get(name).is_none() {
                missing(
                    &mut problems,
                    exp.model_spans.get(i).copied(),
                    format!("[model] ambient = \"{name}\": the system has no parameter of that name"),
                    name,
                    &params,
                );
            }
        }
        None => problems.push(BindingProblem {
            span: exp.model_table,
            message: "[model] must bind `ambient` to the ambient-temperature parameter (K)".into(),
            help: Some("add `ambient = \"NAME\"` to [model]".into()),
        }),
    }
    for c in &exp.controls {
        let (name, known, kind, candidates) = match &c.target {
            ControlTarget::Table(t) => (t, base.table_x(t).is_some(), "time table", &tables),
            ControlTarget::Param(p) => (p, base.get(p).is_some(), "parameter", &params),
        };
        if !known {
            missing(
                &mut problems,
                Some(c.span),
                format!("control `{}`: the system has no {kind} `{name}`", c.name),
                name,
                candidates,
            );
            continue;
        }
        if let Some(d) = dim_of(name) {
            if d != c.unit.dimension {
                problems.push(BindingProblem {
                    span: Some(c.span),
                    message: format!(
                        "control `{}` is in {} but `{name}` is in {}",
                        c.name,
                        if c.unit.text.is_empty() {
                            "no unit".to_string()
                        } else {
                            format!("`{}`", c.unit.text)
                        },
                        dim_text(d)
                    ),
                    help: Some(format!("give the control a unit of {}", dim_text(d))),
                });
            }
        }
    }
    let mut var_dims = Vec::new();
    for (i, v) in exp.measured.iter().enumerate() {
        if !outputs.iter().any(|o| o == v) {
            missing(
                &mut problems,
                exp.measured_spans.get(i).copied(),
                format!("the system has no variable `{v}` to measure"),
                v,
                outputs,
            );
        }
        var_dims.push(dim_of(v));
    }
    for case in &exp.cases {
        if let crate::schema::Strategy::Dp(dp) = &case.strategy {
            for g in &dp.states {
                for v in std::iter::once(&g.var).chain(&g.follow) {
                    if !states.iter().any(|s| s == v) {
                        missing(
                            &mut problems,
                            Some(case.span),
                            format!(
                                "DP case `{}`: `{v}` is not a state of the system, so it cannot be a grid state",
                                case.name
                            ),
                            v,
                            states,
                        );
                    }
                }
                if let Some(d) = dim_of(&g.var) {
                    if d != g.unit.dimension {
                        problems.push(BindingProblem {
                            span: Some(case.span),
                            message: format!(
                                "DP case `{}`: grid state `{}` is in {} but its unit `{}` is {}",
                                case.name,
                                g.var,
                                dim_text(d),
                                g.unit.text,
                                dim_text(g.unit.dimension)
                            ),
                            help: Some(format!("give the state a unit of {}", dim_text(d))),
                        });
                    }
                }
            }
        }
    }
    for s in &exp.outputs.series {
        if !outputs.iter().any(|o| o == s) {
            missing(
                &mut problems,
                exp.outputs.series_span.or(exp.model_table),
                format!("[outputs] series: the system has no variable `{s}`"),
                s,
                outputs,
            );
        }
    }
    for (name, d, span) in &exp.override_units {
        if let Some(pd) = dim_of(name) {
            if pd != *d {
                problems.push(BindingProblem {
                    span: Some(*span),
                    message: format!(
                        "override `{name}` is given in {} but the parameter is in {}",
                        dim_text(*d),
                        dim_text(pd)
                    ),
                    help: Some(format!("give `{name}` in a unit of {}", dim_text(pd))),
                });
            }
        }
    }
    // Formula dimensions, once every measured variable's dimension is known.
    if let Some(vd) = var_dims.iter().copied().collect::<Option<Vec<_>>>() {
        let mut check =
            |what: String, f: &crate::formula::Formula, unit: &crate::schema::Unit| match crate::formula::dimension(
                &f.node,
                &vd,
                &exp.constants,
            ) {
                Err(e) => problems.push(BindingProblem {
                    span: Some(f.span),
                    message: format!("{what}: {}", e.message),
                    help: Some("every variable carries its model unit; constants carry theirs".into()),
                }),
                Ok(d) if d != unit.dimension => problems.push(BindingProblem {
                    span: Some(f.span),
                    message: format!(
                        "{what} is in {} but is declared in {}",
                        dim_text(d),
                        if unit.text.is_empty() {
                            "no unit (dimensionless)".to_string()
                        } else {
                            format!("`{}`", unit.text)
                        }
                    ),
                    help: Some(format!("declare `unit` with the dimension {}", dim_text(d))),
                }),
                Ok(_) => {}
            };
        for k in &exp.kpis {
            check(format!("KPI `{}`", k.name), &k.formula, &k.unit);
        }
        for c in &exp.costs {
            check(format!("cost term `{}`", c.name), &c.formula, &c.unit);
        }
        let one = crate::schema::Unit::one();
        for c in &exp.constraints {
            check(format!("constraint `{}`", c.name), &c.formula, &one);
        }
        for case in &exp.cases {
            if let crate::schema::Strategy::Rule(r) = &case.strategy {
                for (k, rule) in r.rules.iter().enumerate() {
                    check(format!("rule {} of case `{}`", k + 1, case.name), &rule.when, &one);
                }
            }
        }
    }
    problems
}

fn failed(msg: impl Into<String>) -> BackendError {
    BackendError::Failed(msg.into())
}

impl<'m> ModelBackend<'m> {
    /// Binds the experiment's names to `model`. Every name is checked here (without
    /// dimensions; see [`check_bindings`]), so a typo fails before any simulation.
    pub fn new(model: &'m CompiledModel, exp: &Experiment, opts: SimOptions) -> Result<Self, BackendError> {
        if let Some(p) = check_bindings(model, exp, &|_| None).into_iter().next() {
            return Err(failed(match p.help {
                Some(h) => format!("{} ({h})", p.message),
                None => p.message,
            }));
        }
        let base = model.params();
        let names = model.output_names();
        let ambient = exp
            .model
            .iter()
            .find(|(r, _)| r == "ambient")
            .map(|(_, n)| n.clone())
            .expect("checked");
        let controls = exp
            .controls
            .iter()
            .map(|c| {
                let slot = match &c.target {
                    ControlTarget::Table(t) => Slot::Table(t.clone(), base.table_x(t).map_or(0, |x| x.len())),
                    ControlTarget::Param(p) => Slot::Param(p.clone()),
                };
                (slot, c.unit.to_si(c.default))
            })
            .collect();
        let measured = exp
            .measured
            .iter()
            .map(|v| names.iter().position(|n| n == v).expect("checked"))
            .collect();
        let json = serde_json::to_vec(model).map_err(|e| failed(e.to_string()))?;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in json.iter().chain(
            base.as_slice()
                .iter()
                .flat_map(|v| v.to_bits().to_le_bytes())
                .collect::<Vec<_>>()
                .iter(),
        ) {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        let id = format!("{}-{h:016x}", model.name);
        Ok(ModelBackend {
            model,
            base,
            ambient,
            controls,
            measured,
            extremes: exp.reads_extremes(),
            opts,
            id,
        })
    }

    fn y_index(&self, name: &str) -> Result<usize, BackendError> {
        self.model.y_names().iter().position(|n| n == name).ok_or_else(|| {
            failed(format!(
                "`{name}` is not a state of the model, so it cannot be a DP grid state"
            ))
        })
    }

    /// The parameter vector for a request.
    fn params_for(&self, req: &RunRequest) -> Result<ParamSet, BackendError> {
        let mut p = self.base.clone();
        let set = |p: &mut ParamSet, name: &str, v: f64| p.set(name, v).map_err(|e| failed(e.to_string()));
        set(&mut p, &self.ambient, req.ambient_K)?;
        for (j, (slot, default)) in self.controls.iter().enumerate() {
            match slot {
                Slot::Param(name) => {
                    let v = req.schedule.first().map_or(*default, |(_, u)| u[j]);
                    set(&mut p, name, v)?;
                }
                Slot::Table(name, n) => {
                    let steps: Vec<(f64, f64)> = req.schedule.iter().map(|(t, u)| (*t, u[j])).collect();
                    let (x, values) = schedule_table(&steps, *default, *n, req.t_end)?;
                    p.set_table(name, &x, &values).map_err(|e| failed(e.to_string()))?;
                }
            }
        }
        for (k, v) in &req.overrides {
            set(&mut p, k, *v)?;
        }
        Ok(p)
    }
}

/// Lays a `(start_s, value)` schedule onto a table of fixed length `n` (breakpoints in s,
/// values SI). The value is `default` before the first start: when there is room, a default
/// breakpoint goes first (a schedule that fills the table exactly relies on its first start
/// being the run's start). Unused breakpoints are placed after `t_end`, holding the last value.
fn schedule_table(
    schedule: &[(f64, f64)],
    default: f64,
    n: usize,
    t_end: f64,
) -> Result<(Vec<f64>, Vec<f64>), BackendError> {
    if schedule.len() > n || n == 0 {
        return Err(failed(format!(
            "the schedule has {} steps but the model's control table has {} breakpoints",
            schedule.len(),
            n
        )));
    }
    let mut x = Vec::with_capacity(n);
    let mut v = Vec::with_capacity(n);
    if schedule.len() < n {
        let first = schedule.first().map(|s| s.0).unwrap_or(0.0);
        x.push(first.min(0.0) - 1.0);
        v.push(default);
    }
    for (t, u) in schedule {
        x.push(*t);
        v.push(*u);
    }
    let last = *v.last().expect("non-empty");
    let mut t = x.last().copied().expect("non-empty").max(t_end) + 1.0;
    while x.len() < n {
        x.push(t);
        v.push(last);
        t += 1.0;
    }
    Ok((x, v))
}

impl<'m> Backend for ModelBackend<'m> {
    type Sim = Simulator<'m, CompiledModel>;

    fn new_sim(&self) -> Result<Self::Sim, BackendError> {
        let mut sim = Simulator::new(self.model, &self.opts).map_err(|e| failed(e.to_string()))?;
        if self.extremes {
            sim.track_extremes(self.measured.clone());
        }
        Ok(sim)
    }

    fn run(&self, sim: &mut Self::Sim, req: &RunRequest) -> Result<RunOutcome, BackendError> {
        let p = self.params_for(req)?;
        sim.set_params(p.as_slice());
        let start = match &req.start {
            Some(s) => StartState {
                t: req.t0,
                y: s.y.clone(),
                d: s.d.clone(),
                initial: false,
            },
            None => sim.initial_state(req.t0),
        };
        // Output columns: the measured variables, then the requested series.
        let mut cols: Vec<usize> = self.measured.clone();
        let n_roles = cols.len();
        let (series_names, dt) = match &req.series {
            Some((names, dt)) => (names.clone(), Some(*dt)),
            None => (Vec::new(), None),
        };
        for n in &series_names {
            let i = self
                .model
                .output_names()
                .iter()
                .position(|o| o == n)
                .ok_or_else(|| failed(format!("no variable `{n}` to record")))?;
            cols.push(i);
        }
        // Snapshot times strictly inside the run are captured by the integrator in one
        // continuous integration (it stops exactly there without restarting); one at `t0`
        // is the start state itself.
        let snap_times: Vec<f64> = req
            .snapshot_times
            .iter()
            .copied()
            .filter(|t| *t > req.t0 && *t < req.t_end)
            .collect();
        let mut times = vec![req.t0];
        if let Some(dt) = dt {
            let mut k = (req.t0 / dt).floor() + 1.0;
            while k * dt < req.t_end - 1e-9 {
                times.push(k * dt);
                k += 1.0;
            }
        }
        times.push(req.t_end);
        let out = OutputSpec {
            times: OutputTimes::At(times),
            vars: Some(cols.clone()),
            snapshots: snap_times,
        };
        let mut snapshots = Vec::new();
        if req.snapshot_times.first().is_some_and(|t| (*t - req.t0).abs() < 1e-9) {
            snapshots.push(StateSnapshot {
                t: req.t0,
                y: start.y.clone(),
                d: start.d.clone(),
            });
        }
        let r = sim
            .run(&start, req.t_end, &out)
            .map_err(|e| failed(format!("simulation failed: {e}")))?;
        snapshots.extend(
            r.snapshots
                .into_iter()
                .map(|s| StateSnapshot { t: s.t, y: s.y, d: s.d }),
        );
        let start = r.final_state;
        let mut rows_t: Vec<f64> = Vec::new();
        let mut rows: Vec<Vec<f64>> = Vec::new();
        for (t, row) in r.t.iter().zip(r.values) {
            if rows_t.last().is_some_and(|l| (l - t).abs() < 1e-12) {
                continue;
            }
            rows_t.push(*t);
            rows.push(row);
        }
        let first = rows.first().ok_or_else(|| failed("the run produced no output"))?;
        let last = rows.last().expect("non-empty");
        let (lo, hi) = r.extremes.iter().copied().unzip();
        let measured = Measured {
            start: first[..n_roles].to_vec(),
            end: last[..n_roles].to_vec(),
            lo,
            hi,
        };
        let series = req.series.as_ref().map(|_| Series {
            names: series_names.clone(),
            t: rows_t.clone(),
            values: (0..series_names.len())
                .map(|j| rows.iter().map(|r| r[n_roles + j]).collect())
                .collect(),
        });
        Ok(RunOutcome {
            measured,
            final_state: StateSnapshot {
                t: start.t,
                y: start.y,
                d: start.d,
            },
            series,
            snapshots,
        })
    }

    fn grid_x(&self, state: &StateSnapshot, names: &[String]) -> Result<Vec<f64>, BackendError> {
        names.iter().map(|n| Ok(state.y[self.y_index(n)?])).collect()
    }

    fn reinit(&self, profile: &StateSnapshot, names: &[String], x: &[f64]) -> Result<StateSnapshot, BackendError> {
        let mut s = profile.clone();
        for (n, v) in names.iter().zip(x) {
            let i = self.y_index(n)?;
            s.y[i] = *v;
        }
        // A grid state can lie across a latch's threshold from the profile's state (a
        // battery re-initialised above the thermal switch's 20 degC while the profile's
        // switch is closed). Clearing the stored `when` conditions makes every condition
        // that holds at the new state fire once at the restart, so latches follow it.
        for k in self.model.when_slots() {
            if let Some(c) = s.d.get_mut(k) {
                *c = 0.0;
            }
        }
        Ok(s)
    }

    fn model_id(&self) -> String {
        self.id.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::schedule_table;

    #[test]
    fn schedule_is_laid_onto_a_fixed_table() {
        let (x, v) = schedule_table(&[(0.0, 10e3), (300.0, 3.33e3)], 0.0, 5, 1800.0).unwrap();
        assert_eq!(x, vec![-1.0, 0.0, 300.0, 1801.0, 1802.0]);
        assert_eq!(v, vec![0.0, 10000.0, 3330.0, 3330.0, 3330.0]);
        let (x, v) = schedule_table(&[(0.0, 1.0), (300.0, 2.0)], 0.0, 2, 1800.0).unwrap();
        assert_eq!((x, v), (vec![0.0, 300.0], vec![1.0, 2.0]));
        let (_, v) = schedule_table(&[], 5.0, 3, 1800.0).unwrap();
        assert_eq!(v, vec![5.0, 5.0, 5.0]);
        assert!(schedule_table(&[(0.0, 1.0); 6], 0.0, 5, 1800.0).is_err());
    }
}
