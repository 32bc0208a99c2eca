//! The [`Backend`] over a compiled Kirchhoff model.
//!
//! An experiment's `[model]` table binds the roles this back end needs to
//! names in the system: parameters it sets per request (`ambient`,
//! `heat_cutoff`, `hvac_mode`, `discharge_current`), the time table it
//! rewrites with the heat schedule (`heat_request`, in W), and the variables
//! whose start and end values give the raw integrals (`ocv_energy`, `soc`,
//! `cabin_T_integral`, `battery_T`, `c_eff`, `distance`, `hvac_energy`,
//! `heat_to_battery`, `heat_to_cabin`, `charge`). Integrals are read from
//! quadrature states of the model (`der(E) = ...`), so they are as accurate
//! as the integration itself.

use crate::backend::{Backend, BackendError, Hvac, Integrals, RunOutcome, RunRequest, Series, StateSnapshot, Test};
use crate::schema::VAR_ROLES;
use kirchhoff_codegen::{CompiledModel, ParamSet, System};
use kirchhoff_sim::{OutputSpec, OutputTimes, SimOptions, Simulator, StartState};
use std::collections::HashMap;

/// A compiled model plus its default parameters and role bindings.
pub struct ModelBackend<'m> {
    model: &'m CompiledModel,
    base: ParamSet,
    roles: HashMap<String, String>,
    /// Output index of each bound variable role (same order as `VAR_ROLES`).
    role_outputs: Vec<Option<usize>>,
    opts: SimOptions,
    id: String,
    /// Number of breakpoints of the heat-request table.
    schedule_len: usize,
}

/// One `[model]` binding that does not fit the compiled model.
#[derive(Debug, Clone, PartialEq)]
pub struct BindingProblem {
    /// Index of the binding in the experiment's `[model]` list; `None` for a missing one.
    pub binding: Option<usize>,
    pub message: String,
    /// A close name of the right kind ("did you mean"), or what to do.
    pub help: Option<String>,
}

/// Every `[model]` binding checked against the model at once: parameter roles name runtime
/// parameters, `heat_request` a table, variable roles outputs; `ambient` must be bound. The
/// drive-cycle role (`cycle`) is checked where the cycle is installed, before compilation.
pub fn check_bindings(model: &CompiledModel, roles: &[(String, String)]) -> Vec<BindingProblem> {
    let base = model.params();
    let outputs = model.output_names();
    let mut problems = Vec::new();
    for (i, (role, name)) in roles.iter().enumerate() {
        let (kind, known, candidates): (&str, bool, Vec<&str>) = match role.as_str() {
            "ambient" | "heat_cutoff" | "hvac_mode" | "discharge_current" => (
                "parameter",
                base.get(name).is_some(),
                base.names().iter().map(|s| s.as_str()).collect(),
            ),
            "heat_request" => ("time table", base.table_x(name).is_some(), base.table_names().collect()),
            "cycle" => continue,
            r if VAR_ROLES.contains(&r) => (
                "variable",
                outputs.iter().any(|n| n == name),
                outputs.iter().map(|s| s.as_str()).collect(),
            ),
            // Unknown roles are refused by the schema with their own code.
            _ => continue,
        };
        if known {
            continue;
        }
        let help = kirchhoff_syntax::doc::suggest(name, candidates.iter().copied()).or_else(|| {
            Some(format!(
                "`{role}` binds a {kind}; `kirchhoff simulate SYSTEM --list-vars` lists the system's names"
            ))
        });
        problems.push(BindingProblem {
            binding: Some(i),
            message: format!("[model] {role} = \"{name}\": the system has no {kind} of that name"),
            help,
        });
    }
    if !roles.iter().any(|(r, _)| r == "ambient") {
        problems.push(BindingProblem {
            binding: None,
            message: "[model] must bind `ambient` to the ambient-temperature parameter (K)".into(),
            help: Some("add `ambient = \"NAME\"` to [model]".into()),
        });
    }
    problems
}

fn failed(msg: impl Into<String>) -> BackendError {
    BackendError::Failed(msg.into())
}

impl<'m> ModelBackend<'m> {
    /// Binds `roles` (from the experiment's `[model]` table) to `model`.
    /// Every name is checked here, so a typo fails before any simulation.
    pub fn new(model: &'m CompiledModel, roles: &[(String, String)], opts: SimOptions) -> Result<Self, BackendError> {
        if let Some(p) = check_bindings(model, roles).into_iter().next() {
            return Err(failed(match p.help {
                Some(h) => format!("{} ({h})", p.message),
                None => p.message,
            }));
        }
        let roles: HashMap<String, String> = roles.iter().cloned().collect();
        let base = model.params();
        let names = model.output_names();
        let role_outputs: Vec<Option<usize>> = VAR_ROLES
            .iter()
            .map(|r| roles.get(*r).and_then(|name| names.iter().position(|n| n == name)))
            .collect();
        let schedule_len = match roles.get("heat_request") {
            Some(t) => {
                let x = base.table_x(t).ok_or_else(|| {
                    failed(format!(
                        "[model] heat_request = \"{t}\": the system has no table of that name"
                    ))
                })?;
                x.len()
            }
            None => 0,
        };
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
            roles,
            role_outputs,
            opts,
            id,
            schedule_len,
        })
    }

    fn role(&self, r: &str) -> Option<&str> {
        self.roles.get(r).map(|s| s.as_str())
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
        set(&mut p, self.role("ambient").expect("checked in new"), req.ambient_K)?;
        if let (Some(name), Some(v)) = (self.role("heat_cutoff"), req.heat_cutoff_K) {
            set(&mut p, name, v)?;
        }
        match req.test {
            Test::Drive { hvac } => {
                if let Some(name) = self.role("hvac_mode") {
                    let mode = match hvac {
                        Hvac::Off => 0.0,
                        Hvac::PtcOnly => 1.0,
                        Hvac::HeatPump => 2.0,
                    };
                    set(&mut p, name, mode)?;
                } else if hvac != Hvac::HeatPump {
                    return Err(failed(
                        "this experiment needs [model] hvac_mode to switch the HVAC equipment",
                    ));
                }
            }
            Test::Discharge { c_rate } => {
                let name = self
                    .role("discharge_current")
                    .ok_or_else(|| failed("a capacity test needs [model] discharge_current"))?;
                // The C-rate is relative to the nominal capacity, which the
                // model exposes as the parameter `<discharge_current>_1C` if
                // it has one; otherwise the request is the current itself.
                let one_c = p.get(&format!("{name}_1C")).unwrap_or(1.0);
                set(&mut p, name, c_rate * one_c)?;
            }
        }
        for (k, v) in &req.overrides {
            set(&mut p, k, *v)?;
        }
        if let Some(table) = self.role("heat_request") {
            let (x, values) = schedule_table(&req.schedule, self.schedule_len, req.t_end)?;
            p.set_table(table, &x, &values).map_err(|e| failed(e.to_string()))?;
        } else if req.schedule.iter().any(|(_, kw)| *kw != 0.0) {
            return Err(failed(
                "a heat schedule needs [model] heat_request bound to a time table",
            ));
        }
        Ok(p)
    }
}

/// Lays a `(start_s, kW)` schedule onto a table of fixed length `n`
/// (breakpoints in s, values in W). The request is 0 before the first start:
/// when there is room, a zero breakpoint goes first (a schedule that fills the
/// table exactly relies on its first start being the run's start). Unused
/// breakpoints are placed after `t_end`, holding the last value.
fn schedule_table(schedule: &[(f64, f64)], n: usize, t_end: f64) -> Result<(Vec<f64>, Vec<f64>), BackendError> {
    if schedule.len() > n || n == 0 {
        return Err(failed(format!(
            "the heat schedule has {} steps but the model's heat_request table has {} breakpoints",
            schedule.len(),
            n
        )));
    }
    let mut x = Vec::with_capacity(n);
    let mut v = Vec::with_capacity(n);
    if schedule.len() < n {
        let first = schedule.first().map(|s| s.0).unwrap_or(0.0);
        x.push(first.min(0.0) - 1.0);
        v.push(0.0);
    }
    for (t, kw) in schedule {
        x.push(*t);
        v.push(kw * 1e3);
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
        Simulator::new(self.model, &self.opts).map_err(|e| failed(e.to_string()))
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
        // Output columns: the bound roles, then the requested series.
        let mut cols: Vec<usize> = self.role_outputs.iter().flatten().copied().collect();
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
        let mut k = 0;
        let mut val = |role_i: usize| -> Option<(f64, f64)> {
            self.role_outputs[role_i].map(|_| {
                let r = (first[k], last[k]);
                k += 1;
                r
            })
        };
        let diff = |v: Option<(f64, f64)>| v.map(|(a, b)| b - a).unwrap_or(0.0);
        let ocv = val(0);
        let soc = val(1);
        let cabin = val(2);
        let batt = val(3);
        let ceff = val(4);
        let dist = val(5);
        let hvac = val(6);
        let qb = val(7);
        let qc = val(8);
        let charge = val(9);
        debug_assert_eq!(k, n_roles);
        let integrals = Integrals {
            ocv_energy_J: diff(ocv),
            soc_start: soc.map(|v| v.0).unwrap_or(f64::NAN),
            soc_end: soc.map(|v| v.1).unwrap_or(f64::NAN),
            cabin_T_integral_Ks: diff(cabin),
            final_battery_K: batt.map(|v| v.1).unwrap_or(f64::NAN),
            final_c_eff: ceff.map(|v| v.1).unwrap_or(f64::NAN),
            distance_m: diff(dist),
            hvac_energy_J: diff(hvac),
            heat_to_battery_J: diff(qb),
            heat_to_cabin_J: diff(qc),
            charge_Ah: diff(charge) / 3600.0,
        };
        let series = req.series.as_ref().map(|_| Series {
            names: series_names.clone(),
            t: rows_t.clone(),
            values: (0..series_names.len())
                .map(|j| rows.iter().map(|r| r[n_roles + j]).collect())
                .collect(),
        });
        Ok(RunOutcome {
            integrals,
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
    use super::{schedule_table, VAR_ROLES};

    /// `run` reads the role outputs by position in this order.
    #[test]
    fn variable_roles_are_the_outputs_run_reads() {
        assert_eq!(
            VAR_ROLES,
            [
                "ocv_energy",
                "soc",
                "cabin_T_integral",
                "battery_T",
                "c_eff",
                "distance",
                "hvac_energy",
                "heat_to_battery",
                "heat_to_cabin",
                "charge"
            ]
        );
    }

    #[test]
    fn schedule_is_laid_onto_a_fixed_table() {
        let (x, v) = schedule_table(&[(0.0, 10.0), (300.0, 3.33)], 5, 1800.0).unwrap();
        assert_eq!(x, vec![-1.0, 0.0, 300.0, 1801.0, 1802.0]);
        assert_eq!(v, vec![0.0, 10000.0, 3330.0, 3330.0, 3330.0]);
        let (x, v) = schedule_table(&[(0.0, 1.0), (300.0, 2.0)], 2, 1800.0).unwrap();
        assert_eq!((x, v), (vec![0.0, 300.0], vec![1000.0, 2000.0]));
        assert!(schedule_table(&[(0.0, 1.0); 6], 5, 1800.0).is_err());
    }
}
