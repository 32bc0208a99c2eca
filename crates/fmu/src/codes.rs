//! Stable codes of the errors the FMU runtime reports through the FMI
//! logger (errors of the model and the solver keep their own codes). Each
//! code is defined here and nowhere else; `docs/fmu.md` lists them.

/// The FMU's resources (model or layout) cannot be found or read.
pub const RESOURCES: &str = "fmu::E101";
/// The GUID passed to `fmi2Instantiate` is not this FMU's, or the layout is stale.
pub const GUID: &str = "fmu::E102";
/// A value reference the model does not have, or one that cannot be set.
pub const VALUE_REFERENCE: &str = "fmu::E103";
/// A call that is not allowed in the instance's current state.
pub const STATE: &str = "fmu::E104";
/// The model could not be evaluated or integrated (the message carries the stage's code).
pub const EVALUATION: &str = "fmu::E105";
/// A null pointer or a buffer too small.
pub const ARGUMENT: &str = "fmu::E106";
/// A capability this FMU does not declare.
pub const UNSUPPORTED: &str = "fmu::E107";
/// A panic inside the runtime (a bug): the instance is unusable afterwards.
pub const INTERNAL: &str = "fmu::E108";
