//! The runtime interface between a compiled model and the solvers.
//!
//! A model is `M y' = f(t, y, d, p)` with a diagonal 0/1 mass matrix `M`:
//! rows with `differential[i] == true` are states (`y_i' = f_i`), the others
//! are algebraic residuals (`0 = f_i`). `d` holds the discrete values
//! (discrete variables and the boolean states of event-generating relations,
//! as 0.0/1.0); it is piecewise constant and only [`System::update_discrete`]
//! changes it. `p` is the full parameter vector (table data included), so a
//! parameter or table change never needs recompiling.
//!
//! The solver crate (`kirchhoff-sim`) is generic over this trait: the code
//! generator's `CompiledModel` implements it, and so can hand-written models
//! (tests and benchmarks use that to compare against the compiled path).

/// Compressed sparse column pattern of the Jacobian `df/dy` (square, `n x n`).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CscPattern {
    pub n: usize,
    /// `col_ptr.len() == n + 1`; column `j` holds entries
    /// `col_ptr[j]..col_ptr[j + 1]`.
    pub col_ptr: Vec<usize>,
    /// Row of each entry; sorted within each column.
    pub row_idx: Vec<usize>,
}

impl CscPattern {
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }
}

/// Why an evaluation could not produce a value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// A value became NaN or infinite; names the variable where it first
    /// appeared and, traced back through the operations that fed it, the
    /// one that produced it.
    #[error("non-finite value of `{variable}` at t = {time}{}", fmt_origin(origin))]
    NonFinite {
        variable: String,
        time: f64,
        origin: Option<Box<Origin>>,
    },
    /// Event iteration did not settle: discrete values kept changing.
    #[error("event iteration at t = {time} did not settle after {iterations} iterations (chattering); still changing: {changing}")]
    Chattering {
        time: f64,
        iterations: usize,
        changing: String,
    },
    /// An external function was called far outside its declared range (or
    /// in the wrong phase) at an accepted step or a recorded point.
    #[error("{} at t = {time}{}", origin.cause, fmt_site(origin))]
    OutOfDomain { time: f64, origin: Box<Origin> },
    /// An external function was called outside its domain.
    #[error("{function} failed at t = {time}: {message}")]
    External {
        function: String,
        message: String,
        time: f64,
    },
}

/// The operation that produced a non-finite value.
#[derive(Clone, Debug, PartialEq)]
pub struct Origin {
    pub kind: OriginKind,
    /// What went wrong, with the operand values: `log of a non-positive
    /// argument (-1)`, `r134a_tsat(p = 0): p = 0 Pa must be positive ...`.
    pub cause: String,
    /// The equation the operation belongs to (as the flat DAE prints it)
    /// and its span; `None` in a loaded model, which keeps no equations.
    pub equation: Option<String>,
    pub span: Option<kirchhoff_dae::Span>,
    /// `file:line:column` of the equation, filled in by a caller that has
    /// the sources.
    pub location: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum OriginKind {
    /// A built-in function or operator outside its domain (`log`, `sqrt`,
    /// division by zero, `pow` of a negative base).
    Domain,
    /// An external function; `code` is the one its validity check gives.
    External {
        function: String,
        code: Option<&'static str>,
    },
    /// An operation whose operands were finite overflowed (`exp(1000)`).
    Overflow,
    /// A value the solver supplied (a state or an algebraic unknown).
    Input,
}

fn fmt_origin(o: &Option<Box<Origin>>) -> String {
    let Some(o) = o else { return String::new() };
    format!(": {}{}", o.cause, fmt_site(o))
}

fn fmt_site(o: &Origin) -> String {
    let mut s = String::new();
    if let Some(e) = &o.equation {
        s.push_str(&format!(" in equation `{e}`"));
    }
    if let Some(l) = &o.location {
        s.push_str(&format!(" at {l}"));
    }
    s
}

/// An external call slightly outside its declared range at accepted steps
/// or recorded points of a run: the function extrapolated. One per call
/// site, with the first time and the number of points.
#[derive(Clone, Debug, PartialEq)]
pub struct DomainWarning {
    /// The warning code the function gives (`media::W001`).
    pub code: &'static str,
    /// The call with its argument values at the first point, and why.
    pub cause: String,
    pub time: f64,
    pub count: usize,
    pub equation: Option<String>,
    pub span: Option<kirchhoff_dae::Span>,
    /// `file:line:column`, filled in by a caller that has the sources.
    pub location: Option<String>,
    /// The call's op in the tape, which tells call sites apart.
    pub op: u32,
}

impl std::fmt::Display for DomainWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let site = Origin {
            kind: OriginKind::Overflow,
            cause: String::new(),
            equation: self.equation.clone(),
            span: self.span,
            location: self.location.clone(),
        };
        write!(f, "{}: {} at t = {}", self.code, self.cause, self.time)?;
        if self.count > 1 {
            write!(f, " (and at {} later points)", self.count - 1)?;
        }
        write!(f, "{}", fmt_site(&site))
    }
}

/// Whether discrete updates run at the start of a simulation or at an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventMode {
    /// `initial()` is true; `when` clauses marked for the start fire.
    Initial,
    /// An ordinary event (a root or a time event).
    Event,
}

/// A compiled (or hand-written) DAE as the solvers see it. Every method is
/// allocation-free given a workspace from [`System::workspace`].
pub trait System: Send + Sync {
    /// Scratch memory for one evaluating thread.
    type Workspace: Send;

    fn workspace(&self) -> Self::Workspace;

    /// Number of unknowns `y` (states then algebraics in any order).
    fn n(&self) -> usize;
    /// Number of discrete values `d`.
    fn n_discrete(&self) -> usize;
    /// Number of parameter slots `p`.
    fn n_params(&self) -> usize;
    /// Number of zero-crossing functions.
    fn n_roots(&self) -> usize;

    /// `true` for rows with mass 1 (states), `false` for algebraic rows.
    fn differential(&self) -> &[bool];
    /// Names of the `y` entries, for diagnostics and outputs.
    fn y_names(&self) -> &[String];
    /// Typical magnitude of each `y` entry (for absolute tolerances).
    fn nominal(&self) -> &[f64];

    /// Default parameter vector.
    fn default_params(&self) -> Vec<f64>;
    /// Start values: states exact (where fixed), algebraics as guesses; and
    /// the discrete start values. Evaluated from `p`.
    fn start(&self, p: &[f64], y: &mut [f64], d: &mut [f64]);

    /// `out = f(t, y, d, p)`.
    fn rhs(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Self::Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError>;
    /// Sparsity pattern of `df/dy`, fixed for the model's life.
    fn jacobian_pattern(&self) -> &CscPattern;
    /// Values of `df/dy` in the order of [`System::jacobian_pattern`].
    fn jacobian(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Self::Workspace,
        values: &mut [f64],
    ) -> Result<(), EvalError>;

    /// Zero-crossing functions; an event is a sign change of any entry.
    fn roots(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Self::Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError>;
    /// The first time event strictly after `t` (table breakpoints of time
    /// tables, sample instants), if any.
    fn next_time_event(&self, t: f64, d: &[f64], p: &[f64]) -> Option<f64>;
    /// One pass of event iteration at `(t, y)`: re-evaluates relations and
    /// `when` conditions with `d` as the current discrete values and `d_pre`
    /// as the values before the event, writes the new discrete values into
    /// `d` and state re-initialisations into `y`. Returns `true` if `d` or
    /// `y` changed, in which case the solver makes the algebraics consistent
    /// again and calls it once more (with the same `d_pre`) until it returns
    /// `false`.
    fn update_discrete(
        &self,
        mode: EventMode,
        t: f64,
        y: &mut [f64],
        d_pre: &[f64],
        d: &mut [f64],
        p: &[f64],
        ws: &mut Self::Workspace,
    ) -> Result<bool, EvalError>;

    /// Names of the output values (every named variable of the model,
    /// eliminated ones included).
    fn output_names(&self) -> &[String];
    /// Evaluates all outputs at `(t, y, d)`.
    fn outputs(
        &self,
        t: f64,
        y: &[f64],
        d: &[f64],
        p: &[f64],
        ws: &mut Self::Workspace,
        out: &mut [f64],
    ) -> Result<(), EvalError>;

    /// Promises (`Some(p)`) that every evaluation with `ws` until the next
    /// call gets parameters equal to `p`, bit for bit, or withdraws the
    /// promise (`None`). A model may then skip checking which parameters
    /// changed between calls; the caller that owns the parameter vector (the
    /// simulator's adapter) makes the promise again whenever it replaces it.
    fn pin_params(&self, ws: &mut Self::Workspace, p: Option<&[f64]>) {
        let _ = (ws, p);
    }

    /// Names of the `d` entries, for event and chattering reports; empty if
    /// the model does not name them.
    fn d_names(&self) -> &[String] {
        &[]
    }

    /// Whether some `when` condition reads `initial()`: leaving initialisation
    /// then changes a condition, and the solver runs one event pass at the
    /// start time after the initial one.
    fn has_initial_conditions(&self) -> bool {
        false
    }

    /// Checks the external calls of the last evaluation in `ws` against
    /// their declared ranges, at an accepted step (`outputs == false`: the
    /// calls of `f`) or right after [`System::outputs`] (every call): one
    /// far outside is an error, one slightly outside a warning, merged per
    /// call site into `warnings`. Hand-written systems have no externals.
    fn check_domains(
        &self,
        _t: f64,
        _ws: &Self::Workspace,
        _outputs: bool,
        _warnings: &mut Vec<DomainWarning>,
    ) -> Result<(), EvalError> {
        Ok(())
    }
}
