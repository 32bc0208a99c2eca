//! The `[calibration]` table: free parameters fitted so that KPIs of named cases match targets.
//!
//! ```toml
//! [calibration]
//! max_evaluations = 200        # residual evaluations of the Levenberg-Marquardt solver
//! tolerance = 1e-10            # its relative tolerance on the sum of squares and on the step
//! fd_step = 1e-5               # relative step of the finite-difference Jacobian
//!
//! [[calibration.parameters]]
//! name = "G_cab"               # a runtime parameter of the system
//! unit = "W/K"                 # the unit of start, lo, hi and the prior (default: SI)
//! start = 150.0
//! lo = 20.0                    # optional bounds, both or one
//! hi = 500.0
//! prior = { mean = 100.0, sd = 50.0 }   # optional Gaussian prior: one more residual
//!
//! [[calibration.targets]]
//! case = "none"                # a single-run case of this experiment
//! ambient_C = -7.0             # optional when the case runs at one ambient only
//! kpi = "mean_cabin_C"         # a kpis.csv column
//! value = 9.5
//! tolerance = 0.1              # residual = (model - value) / tolerance; or `weight = w`:
//!                              # residual = w (model - value); neither: weight 1
//! ```
//!
//! Everything that can be checked without the system is checked here; the parameter names and
//! the dimensions of their units are checked against the compiled system by the facade.

use kirchhoff_dae::Span;
use kirchhoff_syntax::units::parse_unit;
use serde::{Deserialize, Serialize};
use toml::de::DeValue;

use super::{suggest, Case, Reader, Scenario, Strategy, V};
use crate::codes;

/// A calibration: free parameters, targets and solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The free parameters, in file order (the order of every output).
    pub parameters: Vec<FreeParameter>,
    /// The targets, in file order.
    pub targets: Vec<Target>,
    /// At most this many residual evaluations of the solver (the Jacobian's are extra).
    pub max_evaluations: usize,
    /// Relative tolerance of the solver on the sum of squares and on the step (`ftol`, `xtol`).
    pub tolerance: f64,
    /// Relative finite-difference step of the Jacobian.
    pub fd_step: f64,
    /// Pairs correlated beyond this (in absolute value) are reported as not identifiable.
    pub correlation_limit: f64,
    /// Singular values of the scaled Jacobian below this fraction of the largest are reported.
    pub singular_limit: f64,
    /// Where the `[calibration]` table starts.
    #[serde(skip, default = "super::dummy_span")]
    pub span: Span,
}

/// One free parameter. Values are SI; `scale` and `offset` convert from the declared unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FreeParameter {
    /// The system's runtime parameter.
    pub name: String,
    /// The declared unit text (empty: SI).
    pub unit: String,
    /// SI value = value in `unit` × `scale` + `offset`.
    pub scale: f64,
    pub offset: f64,
    /// Start value (SI).
    pub start: f64,
    /// Lower bound (SI), if any.
    pub lo: Option<f64>,
    /// Upper bound (SI), if any.
    pub hi: Option<f64>,
    /// Gaussian prior `(mean, sd)` (SI).
    pub prior: Option<(f64, f64)>,
    /// Where the name is written.
    #[serde(skip, default = "super::dummy_span")]
    pub name_span: Span,
    /// Where the unit is written (the name when there is no unit).
    #[serde(skip, default = "super::dummy_span")]
    pub unit_span: Span,
}

impl FreeParameter {
    /// An SI value in the declared unit.
    pub fn from_si(&self, x: f64) -> f64 {
        (x - self.offset) / self.scale
    }
}

/// One target: a KPI of one case at one ambient temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// A label for the outputs (default `case.kpi@ambient`).
    pub name: String,
    pub case: String,
    pub ambient_C: f64,
    /// A KPI declared in `[kpi]`, in its unit.
    pub kpi: String,
    /// The target value, in the KPI's own unit.
    pub value: f64,
    /// The residual is `weight × (model − value)` (a tolerance t gives weight 1/t).
    pub weight: f64,
    /// Where the target is written.
    #[serde(skip, default = "super::dummy_span")]
    pub span: Span,
}

/// The single-run strategies whose KPIs a target may use.
fn single_run(s: &Strategy) -> bool {
    !matches!(s, Strategy::Dp(_) | Strategy::Exhaustive(_))
}

impl Reader {
    /// Reads `[calibration]`; `cases` and `scenario` resolve the targets.
    pub(super) fn calibration(
        &mut self,
        key_span: Span,
        v: &V,
        cases: &[Case],
        scenario: &Option<Scenario>,
        kpis: &[super::Kpi],
    ) -> Option<Calibration> {
        let ctx = "[calibration]";
        let f = self.fields(
            v,
            ctx,
            &[
                "parameters",
                "targets",
                "max_evaluations",
                "tolerance",
                "fd_step",
                "correlation_limit",
                "singular_limit",
            ],
        )?;
        let errors_before = self.diags.len();
        let max_evaluations = match f.get("max_evaluations") {
            Some((_, v)) => self.count(v, "max_evaluations").map(|n| n as usize),
            None => Some(200),
        };
        let fraction = |r: &mut Reader, key: &str, default: f64| match f.get(key) {
            Some((_, v)) => {
                let x = r.positive(v, key)?;
                if x >= 1.0 {
                    let span = r.span(v.span());
                    r.invalid(format!("{key} must be below 1, got {x}"), span, "use e.g. 1e-6");
                    return None;
                }
                Some(x)
            }
            None => Some(default),
        };
        let tolerance = fraction(self, "tolerance", 1e-10);
        let fd_step = fraction(self, "fd_step", 1e-5);
        let correlation_limit = fraction(self, "correlation_limit", 0.95);
        let singular_limit = fraction(self, "singular_limit", 1e-3);

        let mut parameters = Vec::new();
        match f.get("parameters") {
            None => self.missing("parameters", ctx, key_span),
            Some((_, v)) => match v.get_ref() {
                DeValue::Array(a) if !a.is_empty() => {
                    for item in a.iter() {
                        if let Some(p) = self.free_parameter(item) {
                            if let Some(first) = parameters.iter().find(|q: &&FreeParameter| q.name == p.name) {
                                let d = kirchhoff_dae::Diagnostic::error(
                                    codes::CALIBRATION_DUPLICATE,
                                    format!("free parameter `{}` is declared twice", p.name),
                                    p.name_span,
                                )
                                .with_label(first.name_span, "first declared here")
                                .with_help("declare each free parameter once");
                                self.diags.push(d);
                                continue;
                            }
                            parameters.push(p);
                        }
                    }
                }
                DeValue::Array(_) => {
                    let span = self.span(v.span());
                    self.invalid("no free parameters", span, "add a `[[calibration.parameters]]` entry");
                }
                _ => self.type_err("an array of tables (`[[calibration.parameters]]`)", v),
            },
        }
        let mut targets = Vec::new();
        match f.get("targets") {
            None => self.missing("targets", ctx, key_span),
            Some((_, v)) => match v.get_ref() {
                DeValue::Array(a) if !a.is_empty() => {
                    for item in a.iter() {
                        if let Some(t) = self.target(item, cases, scenario, kpis) {
                            targets.push(t);
                        }
                    }
                }
                DeValue::Array(_) => {
                    let span = self.span(v.span());
                    self.invalid("no targets", span, "add a `[[calibration.targets]]` entry");
                }
                _ => self.type_err("an array of tables (`[[calibration.targets]]`)", v),
            },
        }
        // Levenberg-Marquardt needs at least as many residuals as unknowns; a prior is one. Only
        // counted when every entry was read, so a broken target does not also report this.
        let residuals = targets.len() + parameters.iter().filter(|p| p.prior.is_some()).count();
        let complete = self.diags.len() == errors_before;
        if complete && !parameters.is_empty() && !targets.is_empty() && residuals < parameters.len() {
            self.err(
                codes::CALIBRATION_UNDERDETERMINED,
                format!(
                    "{} free parameters but only {residuals} residuals (targets and priors)",
                    parameters.len()
                ),
                key_span,
                Some("add targets, give some parameters a prior, or free fewer parameters".into()),
            );
        }
        Some(Calibration {
            parameters,
            targets,
            max_evaluations: max_evaluations?,
            tolerance: tolerance?,
            fd_step: fd_step?,
            correlation_limit: correlation_limit?,
            singular_limit: singular_limit?,
            span: key_span,
        })
    }

    fn free_parameter(&mut self, v: &V) -> Option<FreeParameter> {
        let ctx = "a calibration parameter";
        let f = self.fields(v, ctx, &["name", "unit", "start", "lo", "hi", "prior"])?;
        let name = self.required(&f, "name", ctx, |r, v| r.string(v))?;
        let name_span = f.get("name").map(|(_, v)| self.span(v.span())).unwrap_or(f.span);
        let (unit, unit_span, def) = match f.get("unit") {
            Some((_, v)) => {
                let text = self.string(v)?;
                let span = self.span(v.span());
                match parse_unit(&text) {
                    Ok(u) => (text, span, u),
                    Err(e) => {
                        self.err(
                            codes::CALIBRATION_UNIT,
                            format!("`{text}` is not a unit: {}", e.message),
                            span,
                            Some("units are written as in model files: W/K, kJ/K, kg/s, degC".into()),
                        );
                        return None;
                    }
                }
            }
            None => (String::new(), name_span, kirchhoff_syntax::units::UnitDef::ONE),
        };
        let si = |x: f64| def.to_si(x);
        let start = self.required(&f, "start", ctx, |r, v| r.number(v)).map(si);
        let lo = f.get("lo").and_then(|(_, v)| self.number(v)).map(si);
        let hi = f.get("hi").and_then(|(_, v)| self.number(v)).map(si);
        let prior = match f.get("prior") {
            None => None,
            Some((_, pv)) => {
                let pf = self.fields(pv, "a prior", &["mean", "sd"])?;
                let mean = self.required(&pf, "mean", "a prior", |r, v| r.number(v)).map(si);
                let sd = self.required(&pf, "sd", "a prior", |r, v| r.number(v));
                let sd_span = pf.get("sd").map(|(_, v)| self.span(v.span())).unwrap_or(pf.span);
                match (mean, sd) {
                    (Some(m), Some(sd)) if sd > 0.0 => Some((m, sd * def.scale)),
                    (_, Some(sd)) => {
                        self.err(
                            codes::CALIBRATION_BOUNDS,
                            format!("prior of `{name}`: sd must be positive, got {sd}"),
                            sd_span,
                            Some("the prior's standard deviation is a spread, in the parameter's unit".into()),
                        );
                        return None;
                    }
                    _ => return None,
                }
            }
        };
        let start = start?;
        let bounds_msg = match (lo, hi) {
            (Some(l), Some(h)) if h <= l => Some(format!(
                "bounds of `{name}`: hi {} is not above lo {}",
                def_back(&def, h),
                def_back(&def, l)
            )),
            (Some(l), _) if start <= l => Some(format!(
                "start {} of `{name}` is not above its lower bound {}",
                def_back(&def, start),
                def_back(&def, l)
            )),
            (_, Some(h)) if start >= h => Some(format!(
                "start {} of `{name}` is not below its upper bound {}",
                def_back(&def, start),
                def_back(&def, h)
            )),
            _ => None,
        };
        if let Some(msg) = bounds_msg {
            // At the value that is out of place: `hi` for reversed bounds, else `start`.
            let reversed = lo.zip(hi).is_some_and(|(l, h)| h <= l);
            let key = if reversed { "hi" } else { "start" };
            let span = f.get(key).map(|(_, v)| self.span(v.span())).unwrap_or(f.span);
            self.err(
                codes::CALIBRATION_BOUNDS,
                msg,
                span,
                Some(if reversed {
                    "give `lo` below `hi`".into()
                } else {
                    "the start must lie strictly inside the bounds (on a bound the transformed problem has no gradient)"
                        .into()
                }),
            );
            return None;
        }
        Some(FreeParameter {
            name,
            unit,
            scale: def.scale,
            offset: def.offset,
            start,
            lo,
            hi,
            prior,
            name_span,
            unit_span,
        })
    }

    fn target(&mut self, v: &V, cases: &[Case], scenario: &Option<Scenario>, kpis: &[super::Kpi]) -> Option<Target> {
        let names: Vec<&str> = kpis.iter().map(|k| k.name.as_str()).collect();
        let ctx = "a calibration target";
        let f = self.fields(
            v,
            ctx,
            &["name", "case", "ambient_C", "kpi", "value", "tolerance", "weight"],
        )?;
        let span = f.span;
        let label = match f.get("name") {
            Some((_, v)) => Some(self.string(v)?),
            None => None,
        };
        let case_name = self.required(&f, "case", ctx, |r, v| r.string(v));
        let kpi = self.required(&f, "kpi", ctx, |r, v| r.string(v));
        let value = self.required(&f, "value", ctx, |r, v| r.number(v));
        let weight = match (f.get("tolerance"), f.get("weight")) {
            (Some(_), Some((_, w))) => {
                let wspan = self.span(w.span());
                self.invalid(
                    "a target has a `tolerance` or a `weight`, not both",
                    wspan,
                    "keep one: the residual is (model - value) / tolerance or weight * (model - value)",
                );
                None
            }
            (Some((_, t)), None) => self.positive(t, "tolerance").map(|t| 1.0 / t),
            (None, Some((_, w))) => self.positive(w, "weight"),
            (None, None) => Some(1.0),
        };
        if let (Some(k), Some((_, kv))) = (&kpi, f.get("kpi")) {
            if !names.contains(&k.as_str()) {
                let kspan = self.span(kv.span());
                let help = suggest(k, &names).unwrap_or_else(|| format!("KPIs of [kpi]: {}", names.join(", ")));
                self.err(codes::UNKNOWN_KPI, format!("unknown KPI `{k}`"), kspan, Some(help));
            }
        }
        let case_name = case_name?;
        let cspan = f.get("case").map(|(_, v)| self.span(v.span())).unwrap_or(span);
        let Some(case) = cases.iter().find(|c| c.name == case_name) else {
            let names: Vec<&str> = cases.iter().map(|c| c.name.as_str()).collect();
            let help = suggest(&case_name, &names).unwrap_or_else(|| format!("cases: {}", names.join(", ")));
            self.err(
                codes::UNKNOWN_CASE,
                format!("calibration target refers to unknown case `{case_name}`"),
                cspan,
                Some(help),
            );
            return None;
        };
        if !single_run(&case.strategy) {
            self.err(
                codes::UNKNOWN_CASE,
                format!(
                    "calibration target refers to case `{case_name}`, whose strategy `{}` is not a single run",
                    case.strategy.keyword()
                ),
                cspan,
                Some(
                    "targets take KPIs of single-run cases (none, full, schedule, ptc_only, no_hvac, capacity)".into(),
                ),
            );
            return None;
        }
        let runs_at: Vec<f64> = match (&case.ambient_C, scenario) {
            (Some(a), _) => a.clone(),
            (None, Some(s)) => s.ambient_C.clone(),
            (None, None) => return None,
        };
        let listed = runs_at.iter().map(|a| a.to_string()).collect::<Vec<_>>().join(", ");
        let ambient_C = match f.get("ambient_C") {
            Some((_, av)) => {
                let a = self.number(av)?;
                if !runs_at.iter().any(|r| (r - a).abs() < 1e-9) {
                    let aspan = self.span(av.span());
                    self.err(
                        codes::CALIBRATION_AMBIENT,
                        format!("case `{case_name}` does not run at {a} °C"),
                        aspan,
                        Some(format!("`{case_name}` runs at {listed} °C")),
                    );
                    return None;
                }
                a
            }
            None if runs_at.len() == 1 => runs_at[0],
            None => {
                self.err(
                    codes::CALIBRATION_AMBIENT,
                    format!("case `{case_name}` runs at several ambients ({listed} °C): say which"),
                    span,
                    Some("add `ambient_C = ...` to the target".into()),
                );
                return None;
            }
        };
        let kpi = kpi?;
        Some(Target {
            name: label.unwrap_or_else(|| format!("{case_name}.{kpi}@{ambient_C}")),
            case: case_name,
            ambient_C,
            kpi,
            value: value?,
            weight: weight?,
            span,
        })
    }
}

/// An SI value back in a unit, for messages.
fn def_back(def: &kirchhoff_syntax::units::UnitDef, x: f64) -> f64 {
    (x - def.offset) / def.scale
}
