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
