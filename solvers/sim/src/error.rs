//! Simulation errors with the fields a user needs to act on them.

use kirchhoff_codegen::{EvalError, OriginKind};

use crate::codes;

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The step size fell below the minimum at `time`; `worst` lists the
    /// variables with the largest weighted error contribution there.
    #[error(
        "{code}: step size too small at t = {time} (h = {step:e}); worst variables: {}",
        fmt_worst(worst),
        code = codes::STEP_SIZE_TOO_SMALL
    )]
    StepSizeTooSmall {
        time: f64,
        step: f64,
        worst: Vec<(String, f64)>,
    },
    /// Newton's method (or the error test) kept failing at `time`; `worst`
    /// lists the variables with the largest weighted residual contribution.
    #[error(
        "{code}: Newton iteration failed at t = {time} (h = {step:e}); worst variables: {}",
        fmt_worst(worst),
        code = codes::NEWTON_FAILURE
    )]
    NewtonFailure {
        time: f64,
        step: f64,
        worst: Vec<(String, f64)>,
    },
    /// More than `steps` steps in one run; `step` is the last step size and
    /// `worst` the variables that kept it small.
    #[error(
        "{code}: too many steps ({steps}) before t = {time} (h = {step:e}); worst variables: {}\n  \
         help: raise the step budget (`--max-steps`, `SimSpec::max_steps`), relax the tolerances, or try \
         `--method esdirk34`, which steps through input kinks (a 1 Hz drive cycle) in fewer steps than BDF",
        fmt_worst(worst),
        code = codes::TOO_MANY_STEPS
    )]
    TooManySteps {
        time: f64,
        steps: usize,
        step: f64,
        worst: Vec<(String, f64)>,
    },
    /// The algebraic equations could not be satisfied at the start or after
    /// an event; `residuals` names the worst rows.
    #[error(
        "{code}: initialisation failed ({reason}); unsatisfied residuals: {}",
        fmt_worst(residuals),
        code = codes::INITIALISATION
    )]
    Initialisation {
        reason: String,
        residuals: Vec<(String, f64)>,
    },
    /// The model could not be evaluated; the code is that of the cause
    /// (see [`SimError::code`]).
    #[error("{code}: {0}", code = eval_code(.0))]
    Eval(#[from] EvalError),
    /// Event iteration did not settle.
    #[error("{code}: event iteration at t = {time} did not settle after {iterations} iterations (chattering); still changing: {}", changing.join(", "), code = codes::CHATTERING)]
    Chattering {
        time: f64,
        iterations: usize,
        changing: Vec<String>,
    },
    /// Bad input: sizes, times or options.
    #[error("{code}: invalid input: {message}", code = codes::INVALID_INPUT)]
    InvalidInput { message: String },
    /// The model's structure could not be prepared for the solver.
    #[error("{code}: setup failed: {message}", code = codes::SETUP)]
    Setup { message: String },
    /// Any other solver failure (diffsol error text, or a caught panic).
    #[error("{code}: solver failure at t = {time}: {message}", code = codes::SOLVER)]
    Solver { time: f64, message: String },
    /// Under the strict domain policy, an external call extrapolated beyond its accurate range
    /// (what the default policy reports as a warning).
    #[error("{code}: {warning} (the strict domain policy makes this extrapolation an error)", code = codes::EXTRAPOLATED)]
    Extrapolated {
        warning: Box<kirchhoff_codegen::DomainWarning>,
    },
}

impl SimError {
    /// The stable code (`sim::E00x`, one of [`codes`]) of this error.
    pub fn code(&self) -> &'static str {
        match self {
            SimError::StepSizeTooSmall { .. } => codes::STEP_SIZE_TOO_SMALL,
            SimError::NewtonFailure { .. } => codes::NEWTON_FAILURE,
            SimError::TooManySteps { .. } => codes::TOO_MANY_STEPS,
            SimError::Initialisation { .. } => codes::INITIALISATION,
            SimError::Eval(e) => eval_code(e),
            SimError::Chattering { .. } => codes::CHATTERING,
            SimError::InvalidInput { .. } => codes::INVALID_INPUT,
            SimError::Setup { .. } => codes::SETUP,
            SimError::Solver { .. } => codes::SOLVER,
            SimError::Extrapolated { .. } => codes::EXTRAPOLATED,
        }
    }
}

/// A non-finite value traced to a built-in's domain is `sim::E010`, to an
/// external function the code its validity check gives (`media::E00x`);
/// anything else `sim::E005`.
fn eval_code(e: &EvalError) -> &'static str {
    match e {
        EvalError::NonFinite { origin: Some(o), .. } | EvalError::OutOfDomain { origin: o, .. } => match &o.kind {
            OriginKind::Domain => codes::DOMAIN,
            OriginKind::External { code: Some(c), .. } => c,
            _ => codes::EVAL,
        },
        _ => codes::EVAL,
    }
}

fn fmt_worst(w: &[(String, f64)]) -> String {
    if w.is_empty() {
        return "(none)".into();
    }
    w.iter()
        .map(|(n, v)| format!("{n} ({v:.3e})"))
        .collect::<Vec<_>>()
        .join(", ")
}
