//! Simulation errors with the fields a user needs to act on them.

use kirchhoff_codegen::EvalError;

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The step size fell below the minimum at `time`; `worst` lists the
    /// variables with the largest weighted error contribution there.
    #[error(
        "sim::E001: step size too small at t = {time} (h = {step:e}); worst variables: {}",
        fmt_worst(worst)
    )]
    StepSizeTooSmall {
        time: f64,
        step: f64,
        worst: Vec<(String, f64)>,
    },
    /// Newton's method (or the error test) kept failing at `time`; `worst`
    /// lists the variables with the largest weighted residual contribution.
    #[error(
        "sim::E002: Newton iteration failed at t = {time} (h = {step:e}); worst variables: {}",
        fmt_worst(worst)
    )]
    NewtonFailure {
        time: f64,
        step: f64,
        worst: Vec<(String, f64)>,
    },
    /// More than `steps` steps in one run; `step` is the last step size and
    /// `worst` the variables that kept it small.
    #[error(
        "sim::E003: too many steps ({steps}) before t = {time} (h = {step:e}); worst variables: {}",
        fmt_worst(worst)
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
        "sim::E004: initialisation failed ({reason}); unsatisfied residuals: {}",
        fmt_worst(residuals)
    )]
    Initialisation {
        reason: String,
        residuals: Vec<(String, f64)>,
    },
    /// The model could not be evaluated.
    #[error("sim::E005: {0}")]
    Eval(#[from] EvalError),
    /// Event iteration did not settle.
    #[error("sim::E006: event iteration at t = {time} did not settle after {iterations} iterations (chattering); still changing: {}", changing.join(", "))]
    Chattering {
        time: f64,
        iterations: usize,
        changing: Vec<String>,
    },
    /// Bad input: sizes, times or options.
    #[error("sim::E007: invalid input: {message}")]
    InvalidInput { message: String },
    /// The model's structure could not be prepared for the solver.
    #[error("sim::E008: setup failed: {message}")]
    Setup { message: String },
    /// Any other solver failure (diffsol error text, or a caught panic).
    #[error("sim::E009: solver failure at t = {time}: {message}")]
    Solver { time: f64, message: String },
}

impl SimError {
    /// The stable code (`sim::E00x`) of this error.
    pub fn code(&self) -> &'static str {
        match self {
            SimError::StepSizeTooSmall { .. } => "sim::E001",
            SimError::NewtonFailure { .. } => "sim::E002",
            SimError::TooManySteps { .. } => "sim::E003",
            SimError::Initialisation { .. } => "sim::E004",
            SimError::Eval(_) => "sim::E005",
            SimError::Chattering { .. } => "sim::E006",
            SimError::InvalidInput { .. } => "sim::E007",
            SimError::Setup { .. } => "sim::E008",
            SimError::Solver { .. } => "sim::E009",
        }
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
