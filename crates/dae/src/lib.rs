//! The flat DAE: variables, parameters, equations, discrete updates and tables.
//!
//! This is the stable contract between the front end (`kirchhoff-syntax`,
//! `kirchhoff-model`) and the back ends (`kirchhoff-analysis`,
//! `kirchhoff-codegen`, the solvers). It knows nothing of TOML or files: a
//! [`Span`] is an opaque source id and byte range that only the front end can
//! turn back into a file, line and column.

pub mod diagnostic;
pub mod expr;
pub mod external;
pub mod print;
pub mod units;

pub use diagnostic::{Diagnostic, Label, Severity};
pub use expr::{BinOp, Builtin, Expr, UnOp};
pub use external::{ArgRange, ExternalFunction, FunctionRegistry, Validity};
pub use units::Dimension;

use serde::{Deserialize, Serialize};

/// A source location: which source (an id the front end assigned) and which
/// byte range inside it. `Span::DUMMY` marks generated items.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Span {
    pub source: u32,
    pub start: u32,
    pub end: u32,
}

impl Span {
    /// The span of generated items that have no place in any source.
    pub const DUMMY: Span = Span {
        source: u32::MAX,
        start: 0,
        end: 0,
    };

    pub fn new(source: u32, start: u32, end: u32) -> Self {
        Span { source, start, end }
    }

    pub fn is_dummy(&self) -> bool {
        self.source == u32::MAX
    }
}

macro_rules! id_type {
    ($(#[$m:meta])* $name:ident) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub struct $name(pub u32);
        impl $name {
            pub fn index(self) -> usize { self.0 as usize }
        }
    };
}

id_type!(
    /// Index into [`FlatDae::variables`].
    VarId
);
id_type!(
    /// Index into [`FlatDae::parameters`].
    ParamId
);
id_type!(
    /// Index into [`FlatDae::tables`].
    TableId
);
id_type!(
    /// Index into [`FlatDae::externals`].
    ExternalId
);

/// Whether a variable changes continuously or only at events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum VarKind {
    /// Continuous-time: a state (if `der()` of it appears) or an algebraic unknown.
    Continuous,
    /// Piecewise constant: changes only through `when` updates at events.
    Discrete,
}

/// A physical unit as the DAE sees it: an SI dimension plus the text the user
/// wrote, kept for display. Values inside the DAE are always in SI base units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    pub dimension: Dimension,
    /// Canonical display text in SI (for example `"W/K"`); empty for dimensionless.
    pub text: String,
}

impl Unit {
    pub fn dimensionless() -> Self {
        Unit {
            dimension: Dimension::NONE,
            text: String::new(),
        }
    }
}

/// How strongly a variable should stay a state when index reduction picks
/// dummy derivatives (Modelica's `stateSelect`): `Never` and `Avoid` are
/// made dummies first, `Prefer` and `Always` last (`Always` only if no other
/// choice gives a non-singular selection).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StateSelect {
    Never,
    Avoid,
    #[default]
    Default,
    Prefer,
    Always,
}

impl StateSelect {
    /// The values as written in a model file, in order of preference.
    pub const NAMES: [&'static str; 5] = ["never", "avoid", "default", "prefer", "always"];

    pub fn is_default(&self) -> bool {
        *self == StateSelect::Default
    }

    pub fn parse(s: &str) -> Option<StateSelect> {
        Some(match s {
            "never" => StateSelect::Never,
            "avoid" => StateSelect::Avoid,
            "default" => StateSelect::Default,
            "prefer" => StateSelect::Prefer,
            "always" => StateSelect::Always,
            _ => return None,
        })
    }
}

/// One scalar unknown of the flat model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variable {
    /// Hierarchical name, for example `hp.condenser.T`.
    pub name: String,
    pub kind: VarKind,
    pub unit: Unit,
    /// Start value (an expression of parameters and constants), in SI.
    pub start: Option<Expr>,
    /// For states: the start value is an initial condition that must hold
    /// (`true`), or only a guess (`false`). For algebraics it is always a guess.
    pub fixed: bool,
    /// Keep this variable a solver unknown: analysis never solves an equation
    /// for it explicitly or eliminates it as an alias, so its error enters the
    /// integrator's error norm (like ModelingToolkit's `irreducible`).
    #[serde(default)]
    pub irreducible: bool,
    /// Preference of index reduction when it chooses which variables stay
    /// states (Modelica's `stateSelect`).
    #[serde(default, skip_serializing_if = "StateSelect::is_default")]
    pub state_select: StateSelect,
    /// Typical magnitude, used for absolute tolerances and scaling.
    pub nominal: Option<f64>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// Top-level input. The front end always gives an input a binding
    /// equation (to a parameter or a table), so it counts as an ordinary
    /// unknown; the flag tells tools which variables are meant to be driven.
    pub input: bool,
    pub doc: String,
    pub span: Span,
}

/// A runtime parameter. Its default value is an expression of constants and
/// other parameters; the compiled model re-evaluates dependent parameters
/// whenever one is changed, so a change never needs recompiling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    pub name: String,
    pub unit: Unit,
    pub value: Expr,
    pub doc: String,
    pub span: Span,
}

/// Where a flattened item came from: the chain of instances that produced it,
/// outermost first (for example `["hp", "condenser"]`), and the file span.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Origin {
    pub instance_path: Vec<String>,
    /// Name of the component type that declared the item, if any.
    pub component: Option<String>,
}

/// The kind of an equation, which decides how it is printed and explained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum EquationKind {
    /// Written by the user in a component or system.
    User,
    /// Potentials of a connection set are equal.
    ConnectPotential,
    /// Flows of a connection set sum to zero.
    ConnectFlow,
    /// A flow variable of an unconnected port is zero.
    UnconnectedFlow,
    /// Stream mixing of a connection set: `inStream` of a port as the mixture of what the
    /// other ports of its set deliver, or the outflow of a composite's port from the ports
    /// inside it.
    ConnectStream,
    /// A binding made by a system or experiment (an input set to a value).
    Binding,
}

/// `lhs = rhs`, both continuous-time expressions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Equation {
    pub lhs: Expr,
    pub rhs: Expr,
    pub kind: EquationKind,
    pub origin: Origin,
    pub span: Span,
}

/// An action of a `when` clause, run at the event instant the condition becomes true.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WhenAction {
    /// Set a discrete variable.
    Assign { var: VarId, value: Expr, span: Span },
    /// Re-initialise a continuous state.
    Reinit { var: VarId, value: Expr, span: Span },
}

/// `when condition then actions`: the actions run when `condition` changes
/// from false to true (and, if `initial` is set, at the start too).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WhenClause {
    pub condition: Expr,
    pub actions: Vec<WhenAction>,
    pub origin: Origin,
    pub span: Span,
}

/// How a table interpolates between its breakpoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Interpolation {
    Linear,
    /// Piecewise constant: the value of the last breakpoint at or before `x`
    /// (a schedule). Breakpoints of a time table become time events.
    Constant,
}

/// What a table does outside its breakpoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Extrapolation {
    /// Hold the end value.
    Hold,
    /// Extend the end segments linearly.
    Linear,
}

/// Table data. `x` (and `y` for 2-D) are strictly increasing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TableData {
    /// `values[i]` at `x[i]`.
    OneD { x: Vec<f64>, values: Vec<f64> },
    /// `values[i * y.len() + j]` at `(x[i], y[j])`; bilinear.
    TwoD { x: Vec<f64>, y: Vec<f64>, values: Vec<f64> },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Hierarchical name; runtime code may replace the data by this name.
    pub name: String,
    pub data: TableData,
    pub interpolation: Interpolation,
    pub extrapolation: Extrapolation,
    /// Units of the arguments and of the result.
    pub arg_units: Vec<Unit>,
    pub unit: Unit,
    pub span: Span,
}

/// A structural parameter (a count, a range, a choice): its value was used
/// while the model was built, so it is not in the parameter vector and
/// changing it needs a recompile. Kept so that tools can say so by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StructuralParameter {
    pub name: String,
    pub value: f64,
    pub unit: Unit,
    pub doc: String,
    /// The declaration of the parameter.
    pub span: Span,
}

/// The flat model: everything needed to analyse and compile, nothing of the
/// hierarchy except names and origins.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FlatDae {
    pub name: String,
    pub variables: Vec<Variable>,
    pub parameters: Vec<Parameter>,
    pub equations: Vec<Equation>,
    pub whens: Vec<WhenClause>,
    pub tables: Vec<Table>,
    /// Names of the external (Rust-provided) functions the equations call,
    /// indexed by [`ExternalId`]. They are bound through a [`FunctionRegistry`].
    pub externals: Vec<String>,
    /// Structural parameters with the values the model was built with.
    #[serde(default)]
    pub structural: Vec<StructuralParameter>,
}

impl FlatDae {
    pub fn var(&self, id: VarId) -> &Variable {
        &self.variables[id.index()]
    }

    pub fn param(&self, id: ParamId) -> &Parameter {
        &self.parameters[id.index()]
    }

    pub fn var_by_name(&self, name: &str) -> Option<VarId> {
        self.variables
            .iter()
            .position(|v| v.name == name)
            .map(|i| VarId(i as u32))
    }

    pub fn param_by_name(&self, name: &str) -> Option<ParamId> {
        self.parameters
            .iter()
            .position(|p| p.name == name)
            .map(|i| ParamId(i as u32))
    }

    /// Number of continuous-time equations against continuous unknowns: a
    /// quick global balance figure.
    pub fn balance(&self) -> (usize, usize) {
        let unknowns = self.variables.iter().filter(|v| v.kind == VarKind::Continuous).count();
        (self.equations.len(), unknowns)
    }
}
