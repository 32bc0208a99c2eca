//! Functions that Rust libraries provide to equations (refrigerant
//! properties, say). The DAE refers to them by name only; a
//! [`FunctionRegistry`] binds names to implementations when a model is
//! checked, compiled or loaded, so a saved model stays plain data.

use crate::Dimension;
use std::collections::BTreeMap;
use std::fmt;
use std::sync::Arc;

/// A scalar function of scalar arguments with exact first derivatives.
///
/// Implementations must be pure and thread-safe: the solvers call them from
/// several threads at once.
pub trait ExternalFunction: Send + Sync {
    /// The name used in equation strings, for example `r134a_psat`.
    fn name(&self) -> &str;
    /// One line for the library reference.
    fn doc(&self) -> &str {
        ""
    }
    /// SI dimensions of the arguments; their number is the arity.
    fn arg_dims(&self) -> &[Dimension];
    /// SI dimension of the result.
    fn result_dim(&self) -> Dimension;
    /// The value at `args` (all in SI).
    fn eval(&self, args: &[f64]) -> f64;
    /// The value and the partial derivatives with respect to every argument
    /// (`grad.len() == args.len()`).
    fn eval_grad(&self, args: &[f64], grad: &mut [f64]) -> f64;
    /// Where each argument is accurate, for the library reference; empty if
    /// the function declares no range.
    fn ranges(&self) -> &[ArgRange] {
        &[]
    }
    /// Whether `args` lie in the accurate range, and if not why. `eval`
    /// still returns the function's extrapolation there (a Newton iterate
    /// may pass outside); the solvers check the calls at accepted steps and
    /// recorded points, warn about [`Validity::Extrapolated`] and stop on
    /// [`Validity::Outside`], and use this to explain a non-finite value.
    fn validity(&self, _args: &[f64]) -> Validity {
        Validity::Inside
    }
    /// `validity(args) == Validity::Inside`, without building a message:
    /// the solvers call it for every external call at every step.
    fn in_range(&self, _args: &[f64]) -> bool {
        true
    }
}

/// The accurate range `lo..=hi` of one argument, in SI units, and the wider
/// range `warn_lo..=warn_hi` where the function's own extrapolation is still
/// tolerated (with a warning).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArgRange {
    /// The argument's name in the reference, for example `T` or `p`.
    pub name: &'static str,
    /// The SI unit, for messages and the reference.
    pub unit: &'static str,
    pub warn_lo: f64,
    pub lo: f64,
    pub hi: f64,
    pub warn_hi: f64,
}

/// How an argument set relates to a function's declared range.
#[derive(Clone, Debug, PartialEq)]
pub enum Validity {
    /// Inside the accurate range.
    Inside,
    /// Slightly outside: the function's extrapolation is used, with a
    /// warning (`code` is a warning code such as `media::W001`).
    Extrapolated { code: &'static str, reason: String },
    /// Far outside, or the wrong phase: the value is NaN and the run stops
    /// with the error `code`.
    Outside { code: &'static str, reason: String },
}

/// Name → implementation. Cloning is cheap (shared pointers).
#[derive(Clone, Default)]
pub struct FunctionRegistry {
    functions: BTreeMap<String, Arc<dyn ExternalFunction>>,
}

impl FunctionRegistry {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces a function under its own name.
    pub fn register(&mut self, f: Arc<dyn ExternalFunction>) {
        self.functions.insert(f.name().to_string(), f);
    }

    pub fn get(&self, name: &str) -> Option<&Arc<dyn ExternalFunction>> {
        self.functions.get(name)
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.functions.keys().map(|s| s.as_str())
    }

    pub fn iter(&self) -> impl Iterator<Item = &Arc<dyn ExternalFunction>> {
        self.functions.values()
    }
}

impl fmt::Debug for FunctionRegistry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.functions.keys()).finish()
    }
}
