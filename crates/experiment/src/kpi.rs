//! KPIs and DP cost terms: the experiment's declared formulas evaluated on what a run measured.

use crate::backend::Measured;
use crate::formula::{eval, Env};
use crate::schema::Experiment;

/// 0 °C in K.
pub const ZERO_C: f64 = 273.15;

/// The KPIs of one run, in the experiment's `[kpi]` order and units. An undefined value (a
/// division by zero energy or distance) is NaN and written as an empty cell.
pub type Kpis = Vec<f64>;

/// The run metadata a formula can name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunMeta {
    /// Start time in s.
    pub t0: f64,
    /// End time in s.
    pub t_end: f64,
    /// Cycle repetitions of the scenario.
    pub repeat: f64,
    /// Ambient temperature in K.
    pub ambient_K: f64,
}

fn env<'a>(exp: &'a Experiment, m: &'a Measured, meta: &RunMeta) -> Env<'a> {
    Env {
        start: &m.start,
        end: &m.end,
        lo: &m.lo,
        hi: &m.hi,
        consts: &exp.constants.values,
        duration: meta.t_end - meta.t0,
        t0: meta.t0,
        t_end: meta.t_end,
        repeat: meta.repeat,
        ambient: meta.ambient_K,
    }
}

/// The KPIs of a run, each in its declared unit.
pub fn kpis(exp: &Experiment, m: &Measured, meta: &RunMeta) -> Kpis {
    let e = env(exp, m, meta);
    exp.kpis
        .iter()
        .map(|k| {
            let v = k.unit.from_si(eval(&k.formula.node, &e));
            if v.is_finite() {
                v
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// The cost terms (SI) of a run or DP stage. A terminal term counts only when `last` (the
/// stage that ends the horizon, or a whole run); otherwise it is 0.
pub fn cost_terms(exp: &Experiment, m: &Measured, meta: &RunMeta, last: bool) -> Vec<f64> {
    let e = env(exp, m, meta);
    exp.costs
        .iter()
        .map(|c| {
            if c.terminal && !last {
                0.0
            } else {
                eval(&c.formula.node, &e)
            }
        })
        .collect()
}

/// A KPI of a run by name, in its declared unit.
pub fn kpi_value(exp: &Experiment, k: &Kpis, name: &str) -> Option<f64> {
    exp.kpi_index(name).and_then(|i| k.get(i).copied())
}

/// Whether a rule's condition holds at a sample instant: `m.end` holds the variables' values
/// at the instant (the bare names of a condition), `meta.t_end` the instant (`time`).
pub fn condition_holds(exp: &Experiment, f: &crate::formula::Formula, m: &Measured, meta: &RunMeta) -> bool {
    eval(&f.node, &env(exp, m, meta)) != 0.0
}

/// Whether a run or stage meets each `[constraint]`, in file order.
pub fn constraints_met(exp: &Experiment, m: &Measured, meta: &RunMeta) -> Vec<bool> {
    let e = env(exp, m, meta);
    exp.constraints
        .iter()
        .map(|c| eval(&c.formula.node, &e) != 0.0)
        .collect()
}
