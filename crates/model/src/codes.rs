//! Stable diagnostic codes of the model stage (name resolution, units,
//! instantiation and flattening). Each code is defined here and nowhere else;
//! `docs/language.md` lists them.

/// A reference to a component type that does not exist.
pub const UNKNOWN_TYPE: &str = "model::E001";
/// A reference to a connector type that does not exist.
pub const UNKNOWN_CONNECTOR: &str = "model::E002";
/// A connection to a port the instance does not have.
pub const UNKNOWN_PORT: &str = "model::E003";
/// An instance that sets a parameter or attribute its type does not have.
pub const UNKNOWN_OVERRIDE: &str = "model::E004";
/// A required parameter (one without a default) that an instance does not set.
pub const MISSING_PARAM: &str = "model::E005";
/// A connection between ports of different connector types.
pub const CONNECTOR_MISMATCH: &str = "model::E006";
/// Two sides of an equation, or a value and its target, of different dimensions.
pub const UNIT_MISMATCH: &str = "model::E007";
/// `degC` as a declared unit (an offset unit; declare K).
pub const DEGC_DECLARED: &str = "model::E008";
/// Unit text that does not parse or names no known unit.
pub const UNKNOWN_UNIT: &str = "model::E009";
/// A component whose equations do not match its unknowns (the balance rule).
pub const UNBALANCED: &str = "model::E010";
/// A name that refers to nothing usable where it is written (undeclared, a missing member or table).
pub const UNDEFINED_NAME: &str = "model::E011";
/// A call of a function that is neither built in nor registered.
pub const UNKNOWN_FUNCTION: &str = "model::E012";
/// A function called with the wrong number of arguments.
pub const ARITY: &str = "model::E013";
/// `der` or `pre` of something that is not a (continuous) variable.
pub const DER_NOT_VAR: &str = "model::E014";
/// `reinit` outside a `when` block.
pub const REINIT_OUTSIDE_WHEN: &str = "model::E015";
/// A `when` statement whose target is not a variable of the right kind (a continuous one assigned, a discrete one reinitialised).
pub const WHEN_TARGET: &str = "model::E016";
/// Library files whose `uses` form a cycle.
pub const USE_CYCLE: &str = "model::E017";
/// Component types whose `extends` form a cycle.
pub const EXTENDS_CYCLE: &str = "model::E018";
/// A name declared or defined twice.
pub const DUPLICATE: &str = "model::E019";
/// A table with bad data or options (interpolation, shape, a table that cannot drive an input).
pub const BAD_TABLE: &str = "model::E020";
/// A table's CSV file that cannot be read.
pub const CSV_MISSING: &str = "model::E021";
/// A column a table asks for that its CSV file does not have.
pub const CSV_COLUMN: &str = "model::E022";
/// A value needed while building the model (a count, range or index) that reads something not known then.
pub const NOT_STRUCTURAL: &str = "model::E023";
/// An array index outside the array.
pub const INDEX_RANGE: &str = "model::E024";
/// A file named in `uses` that does not exist.
pub const FILE_NOT_FOUND: &str = "model::E025";
/// A whole model whose equations do not match its unknowns.
pub const GLOBAL_BALANCE: &str = "model::E026";
/// A system file without `[system]`.
pub const NO_SYSTEM: &str = "model::E028";
/// A connection between signal ports of different units.
pub const SIGNAL_UNIT: &str = "model::E029";
/// A connection end that names something other than a port.
pub const NOT_A_PORT: &str = "model::E030";
/// An instance count or `for` range that is not a whole number in range, or too many instances.
pub const STRUCT_EVAL: &str = "model::E031";
/// A start or parameter value that depends on variables or time.
pub const BAD_START: &str = "model::E033";
/// A component that contains itself.
pub const RECURSIVE: &str = "model::E034";
/// A value not allowed where it is given (a unit on a non-signal port variable).
pub const BAD_VALUE: &str = "model::E035";
/// An array used without an index, or an index on something that is not an array.
pub const INDEX_MISUSE: &str = "model::E036";
/// A causality other than `input` or `output`.
pub const BAD_CAUSALITY: &str = "model::E037";
/// Parameters whose values are defined by each other in a cycle.
pub const PARAM_CYCLE: &str = "model::E038";
/// `for` blocks nested more than four deep.
pub const FOR_DEPTH: &str = "model::E039";
/// `kirchhoff check` of a library whose file has a `[system]` or a component that cannot be instantiated alone.
pub const NOT_A_LIBRARY: &str = "model::E040";
/// An instance of a `partial` component (a base meant only to be extended).
pub const PARTIAL_INSTANCE: &str = "model::E041";
/// A connector with stream variables that has no flow variable or several.
pub const STREAM_FLOW: &str = "model::E042";
/// `inStream` or `actualStream` of something that is not a stream variable of a port.
pub const NOT_A_STREAM: &str = "model::E043";
/// Warning: a variable that is `fixed` but has no start value.
pub const FIXED_WITHOUT_START: &str = "model::W001";
