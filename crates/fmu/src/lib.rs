//! The FMI 2.0 runtime of exported Kirchhoff models.
//!
//! This shared library is the same for every model. `fmi2Instantiate` reads
//! the compiled model (`resources/model.khc`) and the value-reference layout
//! (`resources/layout.json`) that `kirchhoff export-fmu` wrote, so an FMU is
//! made without a C compiler.
//!
//! - Model Exchange: the FMI states are the model's differential states. The
//!   algebraic unknowns (tear variables, `irreducible` variables) are solved
//!   here, by the simulator's own Newton iteration, before every evaluation;
//!   the event indicators are the model's zero-crossing functions; events are
//!   iterated to a fixed point inside `fmi2NewDiscreteStates`.
//! - Co-Simulation: `fmi2DoStep` runs Kirchhoff's own integrator (diffsol BDF)
//!   over the communication step, with the model's events inside it.
//!
//! No panic crosses the C boundary: every entry point runs under
//! `catch_unwind` and reports a panic as `fmi2Fatal` through the logger.
//! Errors are logged with their Kirchhoff code (`fmu::E1nn` for the
//! runtime's own, the stage's code for model and solver errors).

#![allow(non_snake_case, clippy::missing_safety_doc)]

mod codes;
mod instance;

use instance::{Instance, Phase};
use std::ffi::{c_char, c_int, c_uint, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

pub type Fmi2Status = c_int;
pub const OK: Fmi2Status = 0;
pub const WARNING: Fmi2Status = 1;
pub const DISCARD: Fmi2Status = 2;
pub const ERROR: Fmi2Status = 3;
pub const FATAL: Fmi2Status = 4;

/// `fmi2CallbackLogger`: variadic, called with a `%s` format so that a `%`
/// in a message is never read as a conversion.
pub type Logger = unsafe extern "C" fn(*mut c_void, *const c_char, Fmi2Status, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Option<Logger>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, Fmi2Status)>,
    pub component_environment: *mut c_void,
}

/// `fmi2EventInfo`.
#[repr(C)]
pub struct EventInfo {
    pub new_discrete_states_needed: c_int,
    pub terminate_simulation: c_int,
    pub nominals_of_continuous_states_changed: c_int,
    pub values_of_continuous_states_changed: c_int,
    pub next_event_time_defined: c_int,
    pub next_event_time: f64,
}

/// `fmi2StatusKind`.
const LAST_SUCCESSFUL_TIME: c_int = 2;
const TERMINATED: c_int = 3;

/// Runs `f` on the instance behind `c`; a null instance is an error and a
/// panic is caught, logged and returned as `fmi2Fatal`.
fn with<F>(c: *mut c_void, name: &str, f: F) -> Fmi2Status
where
    F: FnOnce(&mut Instance) -> Result<Fmi2Status, String>,
{
    if c.is_null() {
        return ERROR;
    }
    // SAFETY: a non-null component is a pointer fmi2Instantiate returned and
    // fmi2FreeInstance has not yet freed (the FMI calling contract).
    let inst = unsafe { &mut *(c as *mut Instance) };
    if inst.phase == Phase::Failed && name != "fmi2FreeInstance" {
        inst.log(
            ERROR,
            "logStatusError",
            &format!("{}: {name} called after a fatal error", codes::STATE),
        );
        return ERROR;
    }
    match catch_unwind(AssertUnwindSafe(|| f(inst))) {
        Ok(Ok(status)) => status,
        Ok(Err(message)) => {
            inst.log(ERROR, "logStatusError", &format!("{name}: {message}"));
            ERROR
        }
        Err(panic) => {
            let what = kirchhoff_sim::panic_message(&*panic);
            inst.phase = Phase::Failed;
            inst.log(
                FATAL,
                "logStatusError",
                &format!("{}: {name}: internal error: {what}", codes::INTERNAL),
            );
            FATAL
        }
    }
}

/// A slice from a C array, empty for `n == 0` whatever the pointer.
unsafe fn slice<'a, T>(p: *const T, n: usize) -> Result<&'a [T], String> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(format!("{}: null array of length {n}", codes::ARGUMENT));
    }
    Ok(std::slice::from_raw_parts(p, n))
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Result<&'a mut [T], String> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(format!("{}: null array of length {n}", codes::ARGUMENT));
    }
    Ok(std::slice::from_raw_parts_mut(p, n))
}

unsafe fn text(p: *const c_char) -> String {
    if p.is_null() {
        String::new()
    } else {
        CStr::from_ptr(p).to_string_lossy().into_owned()
    }
}

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let name = text(instance_name);
    let (logger, env) = if functions.is_null() {
        (None, std::ptr::null_mut())
    } else {
        ((*functions).logger, (*functions).component_environment)
    };
    let guid = text(guid);
    let resources = text(resource_location);
    let result = catch_unwind(AssertUnwindSafe(|| {
        Instance::new(
            name.clone(),
            fmu_type == 1,
            &guid,
            &resources,
            logger,
            env,
            logging_on != 0,
        )
    }));
    match result {
        Ok(Ok(inst)) => Box::into_raw(Box::new(inst)) as *mut c_void,
        Ok(Err(message)) => {
            instance::log_with(logger, env, &name, ERROR, "logStatusError", &message);
            std::ptr::null_mut()
        }
        Err(_) => {
            instance::log_with(
                logger,
                env,
                &name,
                FATAL,
                "logStatusError",
                &format!("{}: fmi2Instantiate: internal error", codes::INTERNAL),
            );
            std::ptr::null_mut()
        }
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    if !c.is_null() {
        let _ = catch_unwind(AssertUnwindSafe(|| drop(Box::from_raw(c as *mut Instance))));
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: *mut c_void,
    logging_on: c_int,
    _n: usize,
    _categories: *const *const c_char,
) -> Fmi2Status {
    with(c, "fmi2SetDebugLogging", |i| {
        i.logging = logging_on != 0;
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: *mut c_void,
    tolerance_defined: c_int,
    tolerance: f64,
    start_time: f64,
    stop_time_defined: c_int,
    stop_time: f64,
) -> Fmi2Status {
    with(c, "fmi2SetupExperiment", |i| {
        i.setup(
            (tolerance_defined != 0).then_some(tolerance),
            start_time,
            (stop_time_defined != 0).then_some(stop_time),
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2EnterInitializationMode", |i| i.enter_initialization())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2ExitInitializationMode", |i| i.exit_initialization())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2Terminate", |i| {
        i.phase = Phase::Terminated;
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2Reset", |i| i.reset())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(c: *mut c_void, vr: *const c_uint, nvr: usize, value: *mut f64) -> Fmi2Status {
    with(c, "fmi2GetReal", |i| {
        let (vr, value) = (slice(vr, nvr)?, slice_mut(value, nvr)?);
        i.get_real(vr, value)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(c: *mut c_void, vr: *const c_uint, nvr: usize, value: *const f64) -> Fmi2Status {
    with(c, "fmi2SetReal", |i| {
        let (vr, value) = (slice(vr, nvr)?, slice(value, nvr)?);
        i.set_real(vr, value)
    })
}

/// The model has only Real variables: other types exist only as empty calls.
fn no_variables(nvr: usize, what: &str) -> Result<Fmi2Status, String> {
    if nvr == 0 {
        Ok(OK)
    } else {
        Err(format!("{}: the model has no {what} variables", codes::VALUE_REFERENCE))
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut c_int) -> Fmi2Status {
    with(c, "fmi2GetInteger", |_| no_variables(nvr, "Integer"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut c_int) -> Fmi2Status {
    with(c, "fmi2GetBoolean", |_| no_variables(nvr, "Boolean"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _v: *mut *const c_char,
) -> Fmi2Status {
    with(c, "fmi2GetString", |_| no_variables(nvr, "String"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _v: *const c_int,
) -> Fmi2Status {
    with(c, "fmi2SetInteger", |_| no_variables(nvr, "Integer"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _v: *const c_int,
) -> Fmi2Status {
    with(c, "fmi2SetBoolean", |_| no_variables(nvr, "Boolean"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _v: *const *const c_char,
) -> Fmi2Status {
    with(c, "fmi2SetString", |_| no_variables(nvr, "String"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Fmi2Status {
    with(c, "fmi2GetFMUstate", |i| {
        if state.is_null() {
            return Err(format!("{}: null FMU state pointer", codes::ARGUMENT));
        }
        let snap = i.snapshot();
        if (*state).is_null() {
            *state = Box::into_raw(Box::new(snap)) as *mut c_void;
        } else {
            *((*state) as *mut instance::Snapshot) = snap;
        }
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, state: *mut c_void) -> Fmi2Status {
    with(c, "fmi2SetFMUstate", |i| {
        if state.is_null() {
            return Err(format!("{}: null FMU state", codes::ARGUMENT));
        }
        let snap = &*(state as *const instance::Snapshot);
        i.restore(snap)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Fmi2Status {
    with(c, "fmi2FreeFMUstate", |_| {
        if !state.is_null() && !(*state).is_null() {
            drop(Box::from_raw((*state) as *mut instance::Snapshot));
            *state = std::ptr::null_mut();
        }
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: *mut c_void,
    state: *mut c_void,
    size: *mut usize,
) -> Fmi2Status {
    with(c, "fmi2SerializedFMUstateSize", |_| {
        if state.is_null() || size.is_null() {
            return Err(format!("{}: null argument", codes::ARGUMENT));
        }
        *size = (*(state as *const instance::Snapshot)).to_bytes().len();
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: *mut c_void,
    state: *mut c_void,
    bytes: *mut c_char,
    size: usize,
) -> Fmi2Status {
    with(c, "fmi2SerializeFMUstate", |_| {
        if state.is_null() {
            return Err(format!("{}: null FMU state", codes::ARGUMENT));
        }
        let data = (*(state as *const instance::Snapshot)).to_bytes();
        if data.len() > size {
            return Err(format!(
                "{}: buffer of {size} bytes, state needs {}",
                codes::ARGUMENT,
                data.len()
            ));
        }
        slice_mut(bytes as *mut u8, data.len())?.copy_from_slice(&data);
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: *mut c_void,
    bytes: *const c_char,
    size: usize,
    state: *mut *mut c_void,
) -> Fmi2Status {
    with(c, "fmi2DeSerializeFMUstate", |i| {
        if state.is_null() {
            return Err(format!("{}: null FMU state pointer", codes::ARGUMENT));
        }
        let snap = instance::Snapshot::from_bytes(slice(bytes as *const u8, size)?, i)?;
        if (*state).is_null() {
            *state = Box::into_raw(Box::new(snap)) as *mut c_void;
        } else {
            *((*state) as *mut instance::Snapshot) = snap;
        }
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: *mut c_void,
    unknown: *const c_uint,
    n_unknown: usize,
    known: *const c_uint,
    n_known: usize,
    dv_known: *const f64,
    dv_unknown: *mut f64,
) -> Fmi2Status {
    with(c, "fmi2GetDirectionalDerivative", |i| {
        let (unknown, known) = (slice(unknown, n_unknown)?, slice(known, n_known)?);
        let (dv_known, dv_unknown) = (slice(dv_known, n_known)?, slice_mut(dv_unknown, n_unknown)?);
        i.directional_derivative(unknown, known, dv_known, dv_unknown)
    })
}

// ---- Model Exchange ------------------------------------------------------

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterEventMode(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2EnterEventMode", |i| {
        i.require_me()?;
        i.phase = Phase::Event;
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2NewDiscreteStates(c: *mut c_void, info: *mut EventInfo) -> Fmi2Status {
    with(c, "fmi2NewDiscreteStates", |i| {
        if info.is_null() {
            return Err(format!("{}: null event info", codes::ARGUMENT));
        }
        i.new_discrete_states(&mut *info)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2EnterContinuousTimeMode", |i| {
        i.require_me()?;
        i.phase = Phase::Continuous;
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: *mut c_void,
    _no_set_prior: c_int,
    enter_event_mode: *mut c_int,
    terminate: *mut c_int,
) -> Fmi2Status {
    with(c, "fmi2CompletedIntegratorStep", |i| {
        i.require_me()?;
        // Events come only from the indicators and time events; a step never asks for one.
        if !enter_event_mode.is_null() {
            *enter_event_mode = 0;
        }
        if !terminate.is_null() {
            *terminate = 0;
        }
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetTime(c: *mut c_void, t: f64) -> Fmi2Status {
    with(c, "fmi2SetTime", |i| {
        i.require_me()?;
        i.set_time(t);
        Ok(OK)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetContinuousStates(c: *mut c_void, x: *const f64, nx: usize) -> Fmi2Status {
    with(c, "fmi2SetContinuousStates", |i| {
        i.require_me()?;
        i.set_states(slice(x, nx)?)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDerivatives(c: *mut c_void, dx: *mut f64, nx: usize) -> Fmi2Status {
    with(c, "fmi2GetDerivatives", |i| i.get_derivatives(slice_mut(dx, nx)?))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetEventIndicators(c: *mut c_void, g: *mut f64, ni: usize) -> Fmi2Status {
    with(c, "fmi2GetEventIndicators", |i| {
        i.get_event_indicators(slice_mut(g, ni)?)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetContinuousStates(c: *mut c_void, x: *mut f64, nx: usize) -> Fmi2Status {
    with(c, "fmi2GetContinuousStates", |i| i.get_states(slice_mut(x, nx)?))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(c: *mut c_void, x: *mut f64, nx: usize) -> Fmi2Status {
    with(c, "fmi2GetNominalsOfContinuousStates", |i| {
        i.get_nominals(slice_mut(x, nx)?)
    })
}

// ---- Co-Simulation -------------------------------------------------------

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _order: *const c_int,
    _value: *const f64,
) -> Fmi2Status {
    with(c, "fmi2SetRealInputDerivatives", |_| {
        if nvr == 0 {
            Ok(OK)
        } else {
            Err(format!(
                "{}: inputs are held constant over a step (canInterpolateInputs = false)",
                codes::UNSUPPORTED
            ))
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _order: *const c_int,
    _value: *mut f64,
) -> Fmi2Status {
    with(c, "fmi2GetRealOutputDerivatives", |_| {
        if nvr == 0 {
            Ok(OK)
        } else {
            Err(format!(
                "{}: output derivatives are not provided (maxOutputDerivativeOrder = 0)",
                codes::UNSUPPORTED
            ))
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(c: *mut c_void, t: f64, h: f64, _no_set_prior: c_int) -> Fmi2Status {
    with(c, "fmi2DoStep", |i| i.do_step(t, h))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2CancelStep", |_| {
        Err(format!(
            "{}: steps run synchronously; nothing to cancel",
            codes::UNSUPPORTED
        ))
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: *mut c_void, _kind: c_int, _value: *mut Fmi2Status) -> Fmi2Status {
    with(c, "fmi2GetStatus", |_| Ok(DISCARD))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: *mut c_void, kind: c_int, value: *mut f64) -> Fmi2Status {
    with(c, "fmi2GetRealStatus", |i| {
        if kind == LAST_SUCCESSFUL_TIME && !value.is_null() {
            *value = i.time();
            Ok(OK)
        } else {
            Ok(DISCARD)
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(c: *mut c_void, _kind: c_int, _value: *mut c_int) -> Fmi2Status {
    with(c, "fmi2GetIntegerStatus", |_| Ok(DISCARD))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(c: *mut c_void, kind: c_int, value: *mut c_int) -> Fmi2Status {
    with(c, "fmi2GetBooleanStatus", |i| {
        if kind == TERMINATED && !value.is_null() {
            *value = (i.phase == Phase::Terminated) as c_int;
            Ok(OK)
        } else {
            Ok(DISCARD)
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(c: *mut c_void, _kind: c_int, _value: *mut *const c_char) -> Fmi2Status {
    with(c, "fmi2GetStringStatus", |_| Ok(DISCARD))
}
