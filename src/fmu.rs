//! FMI 2.0 export: a compiled model packed as a Functional Mock-up Unit.
//!
//! An FMU is a zip archive:
//!
//! ```text
//! modelDescription.xml               generated here (fmi-schema types)
//! binaries/<platform>/<id>.so        the one generic runtime, crates/fmu (a cdylib)
//! resources/model.khc                the compiled model, saved as postcard binary
//! resources/layout.json              value reference → parameter, output or derivative
//! ```
//!
//! The runtime is the same shared library for every model: it reads the
//! model from `resources/` when it is instantiated, so exporting never runs
//! a C compiler. Value references are positions in one list of Real
//! variables: the parameters (inputs are the parameters a top-level input is
//! bound to), then every named variable, then the state derivatives.

use crate::{codes, saved, CompiledFormat, Error, Model};
use fmi_schema::fmi2 as md;
use kirchhoff_codegen::System;
use kirchhoff_dae::VarKind;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The `format` field of `resources/layout.json`.
pub const LAYOUT_FORMAT: &str = "kirchhoff-fmu-layout";
/// Version of the layout file; the runtime refuses other versions.
pub const LAYOUT_VERSION: u32 = 1;
/// File names inside the FMU's `resources/` folder.
pub const MODEL_FILE: &str = "model.khc";
pub const LAYOUT_FILE: &str = "layout.json";
/// The runtime library's file name as cargo builds it.
pub const RUNTIME_FILE: &str = if cfg!(target_os = "windows") {
    "kirchhoff_fmu.dll"
} else if cfg!(target_os = "macos") {
    "libkirchhoff_fmu.dylib"
} else {
    "libkirchhoff_fmu.so"
};

/// What one FMI value reference stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RealRef {
    /// Entry of the parameter vector (a parameter, or the parameter a top-level input is bound to).
    Param(usize),
    /// Entry of the model's outputs (every named variable).
    Output(usize),
    /// Derivative of the k-th state (in state order).
    Derivative(usize),
}

/// How the runtime maps FMI calls onto the compiled model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FmuLayout {
    pub format: String,
    pub format_version: u32,
    pub guid: String,
    pub model_identifier: String,
    /// By value reference.
    pub reals: Vec<RealRef>,
    /// Value references that may be set after initialisation (inputs and tunable parameters).
    pub settable: Vec<bool>,
    /// The relative tolerance of the default experiment (Co-Simulation uses it unless told otherwise).
    pub rtol: f64,
}

/// Which FMI interfaces the FMU provides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FmuKind {
    ModelExchange,
    CoSimulation,
    /// Both in one archive.
    #[default]
    Both,
}

/// Export settings.
#[derive(Clone, Debug)]
pub struct FmuOptions {
    pub kind: FmuKind,
    /// FMI major version; only 2 is implemented.
    pub fmi_version: u32,
    /// The runtime library to pack; by default [`find_runtime`].
    pub runtime: Option<PathBuf>,
    /// Default experiment: relative tolerance and (optional) stop time.
    pub rtol: f64,
    pub stop_time: Option<f64>,
}

impl Default for FmuOptions {
    fn default() -> Self {
        FmuOptions {
            kind: FmuKind::Both,
            fmi_version: 2,
            runtime: None,
            rtol: 1e-6,
            stop_time: None,
        }
    }
}

/// What was written.
#[derive(Clone, Debug)]
pub struct FmuSummary {
    pub model_identifier: String,
    pub guid: String,
    pub variables: usize,
    pub states: usize,
    pub event_indicators: usize,
    pub bytes: usize,
}

/// The runtime library: `KIRCHHOFF_FMU_RUNTIME` if set, else the library
/// next to the running executable (cargo puts `target/<profile>/kirchhoff`
/// and `target/<profile>/libkirchhoff_fmu.so` side by side), else one level up
/// (test executables live in `target/<profile>/deps`).
pub fn find_runtime() -> Result<PathBuf, Error> {
    if let Some(p) = std::env::var_os("KIRCHHOFF_FMU_RUNTIME") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(Error::input(
                codes::FMU_RUNTIME_MISSING,
                format!("KIRCHHOFF_FMU_RUNTIME names `{}`, which is not a file", p.display()),
                Some("build it with `cargo build --release -p kirchhoff-fmu`".into()),
            ))
        };
    }
    let exe = std::env::current_exe().map_err(|e| Error::Io(format!("cannot locate the executable: {e}")))?;
    let mut tried = Vec::new();
    let mut dir = exe.parent();
    for _ in 0..2 {
        let Some(d) = dir else { break };
        let candidate = d.join(RUNTIME_FILE);
        if candidate.is_file() {
            return Ok(candidate);
        }
        tried.push(candidate.display().to_string());
        dir = d.parent();
    }
    Err(Error::input(
        codes::FMU_RUNTIME_MISSING,
        format!("the FMU runtime library is not built (looked for {})", tried.join(", ")),
        Some(
            "build it with `cargo build --release -p kirchhoff-fmu` (same profile as this executable), \
             or pass `--runtime PATH`"
                .into(),
        ),
    ))
}

/// The FMI platform folder of this machine.
fn platform() -> &'static str {
    match (std::env::consts::OS, std::env::consts::ARCH) {
        ("windows", "x86") => "win32",
        ("windows", _) => "win64",
        ("macos", _) => "darwin64",
        ("linux", "x86") => "linux32",
        _ => "linux64",
    }
}

/// A C identifier from the model name (FMI's `modelIdentifier` names the binary).
fn identifier(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphabetic()) {
        s.insert_str(0, "m_");
    }
    s
}

/// A GUID from the content (FNV-1a over the saved model and the layout), so
/// exporting the same model twice gives the same FMU, and any change a new GUID.
fn guid(parts: &[&[u8]]) -> String {
    let mut h = [0xcbf2_9ce4_8422_2325u64, 0x84222325cbf29ce4u64];
    for (k, seed) in h.iter_mut().enumerate() {
        *seed ^= k as u64;
        for part in parts {
            for &b in *part {
                *seed ^= b as u64;
                *seed = seed.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    let x = ((h[0] as u128) << 64) | h[1] as u128;
    let s = format!("{x:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &s[0..8],
        &s[8..12],
        &s[12..16],
        &s[16..20],
        &s[20..32]
    )
}

/// FMI's base-unit exponents from a Kirchhoff dimension (m, kg, s, A, K, mol, cd).
fn base_unit(dim: &kirchhoff_dae::Dimension) -> md::BaseUnit {
    let e = |i: usize| (dim.0[i] != 0).then_some(dim.0[i] as i32);
    md::BaseUnit {
        m: e(0),
        kg: e(1),
        s: e(2),
        a: e(3),
        k: e(4),
        mol: e(5),
        cd: e(6),
        ..Default::default()
    }
}

/// One Real variable before it becomes XML.
struct Var {
    name: String,
    reference: RealRef,
    causality: md::Causality,
    variability: md::Variability,
    initial: Option<md::Initial>,
    start: Option<f64>,
    derivative_of: Option<u32>,
    unit: Option<(String, kirchhoff_dae::Dimension)>,
    doc: String,
    settable: bool,
}

/// Writes `model` as an FMU at `path` (atomically).
pub fn export_fmu(model: &Model, path: &Path, opts: &FmuOptions) -> Result<FmuSummary, Error> {
    if opts.fmi_version != 2 {
        return Err(Error::input(
            codes::FMU_VERSION,
            format!("FMI {} export is not implemented", opts.fmi_version),
            Some("export FMI 2.0 (`--fmi 2`), which every FMI 3 importer of this field also reads".into()),
        ));
    }
    if !model.has_source() {
        return Err(Error::input(
            codes::FMU_NO_SOURCE,
            "the model was loaded from a compiled file, which lacks the documentation, units and inputs an FMU \
             describes",
            Some("export from the system's TOML file".into()),
        ));
    }
    let runtime = match &opts.runtime {
        Some(p) => p.clone(),
        None => find_runtime()?,
    };
    let binary = std::fs::read(&runtime).map_err(|e| {
        Error::input(
            codes::FMU_RUNTIME_MISSING,
            format!("cannot read the FMU runtime `{}`: {e}", runtime.display()),
            Some("build it with `cargo build --release -p kirchhoff-fmu`, or pass `--runtime PATH`".into()),
        )
    })?;

    let dae = model.dae();
    let compiled = model.compiled();
    let params = compiled.params();
    let computed = params.computed();
    let p_default = params.as_slice();
    let var_of: HashMap<&str, &kirchhoff_dae::Variable> = dae.variables.iter().map(|v| (v.name.as_str(), v)).collect();
    let param_of: HashMap<&str, &kirchhoff_dae::Parameter> =
        dae.parameters.iter().map(|p| (p.name.as_str(), p)).collect();

    let mut vars: Vec<Var> = Vec::new();
    // Parameters; a parameter with the name of a top-level input is that input's value.
    let mut input_slots = Vec::new();
    for (i, name) in params.names().iter().enumerate() {
        let input = var_of.get(name.as_str()).is_some_and(|v| v.input);
        let p = param_of.get(name.as_str());
        let (causality, variability, initial, start) = if input {
            input_slots.push(i);
            (
                md::Causality::Input,
                md::Variability::Continuous,
                None,
                Some(p_default[i]),
            )
        } else if computed[i] {
            (
                md::Causality::CalculatedParameter,
                md::Variability::Tunable,
                Some(md::Initial::Calculated),
                None,
            )
        } else {
            (
                md::Causality::Parameter,
                md::Variability::Tunable,
                Some(md::Initial::Exact),
                Some(p_default[i]),
            )
        };
        let source = if input {
            var_of.get(name.as_str()).map(|v| (&v.unit, &v.doc))
        } else {
            None
        };
        let (unit, doc) = match (source, p) {
            (Some((u, d)), _) => (u.clone(), d.clone()),
            (None, Some(p)) => (p.unit.clone(), p.doc.clone()),
            (None, None) => (kirchhoff_dae::Unit::dimensionless(), String::new()),
        };
        vars.push(Var {
            name: name.clone(),
            reference: RealRef::Param(i),
            settable: !matches!(causality, md::Causality::CalculatedParameter),
            causality,
            variability,
            initial,
            start,
            derivative_of: None,
            unit: (!unit.text.is_empty()).then(|| (unit.text.clone(), unit.dimension)),
            doc,
        });
    }
    let input_names: std::collections::HashSet<&str> =
        input_slots.iter().map(|&i| params.names()[i].as_str()).collect();
    // Every named variable (an input bound to a parameter is already there).
    let outputs = compiled.output_names();
    let mut output_var = vec![None; outputs.len()];
    for (k, name) in outputs.iter().enumerate() {
        if input_names.contains(name.as_str()) {
            continue;
        }
        let v = var_of.get(name.as_str());
        let top_level = !name.contains('.') && !v.is_some_and(|v| v.input);
        let discrete = v.is_some_and(|v| v.kind == VarKind::Discrete);
        let mut doc = v.map(|v| v.doc.clone()).unwrap_or_default();
        if v.is_some_and(|v| v.input) {
            doc = if doc.is_empty() {
                "top-level input driven by a table of the model".into()
            } else {
                format!("{doc} (top-level input driven by a table of the model)")
            };
        }
        output_var[k] = Some(vars.len());
        vars.push(Var {
            name: name.clone(),
            reference: RealRef::Output(k),
            causality: if top_level {
                md::Causality::Output
            } else {
                md::Causality::Local
            },
            variability: if discrete {
                md::Variability::Discrete
            } else {
                md::Variability::Continuous
            },
            initial: Some(md::Initial::Calculated),
            start: None,
            derivative_of: None,
            unit: v.and_then(|v| (!v.unit.text.is_empty()).then(|| (v.unit.text.clone(), v.unit.dimension))),
            doc,
            settable: false,
        });
    }
    // State derivatives.
    let y_names = compiled.y_names();
    let states: Vec<usize> = (0..compiled.n()).filter(|&i| compiled.differential()[i]).collect();
    let mut state_var = Vec::with_capacity(states.len());
    let mut der_var = Vec::with_capacity(states.len());
    for (k, &i) in states.iter().enumerate() {
        let name = &y_names[i];
        let Some(sv) = outputs.iter().position(|o| o == name).and_then(|o| output_var[o]) else {
            return Err(Error::input(
                codes::FMU_NO_SOURCE,
                format!("state `{name}` is not among the model's named variables"),
                None,
            ));
        };
        state_var.push(sv);
        let unit = var_of.get(name.as_str()).map(|v| {
            let mut d = v.unit.dimension;
            d.0[2] -= 1;
            let text = if v.unit.text.is_empty() {
                "1/s".to_string()
            } else if v.unit.text.contains('/') {
                format!("({})/s", v.unit.text)
            } else {
                format!("{}/s", v.unit.text)
            };
            (text, d)
        });
        // The model may name the derivative among its outputs already.
        let der_name = format!("der({name})");
        if let Some(dv) = outputs.iter().position(|o| *o == der_name).and_then(|o| output_var[o]) {
            vars[dv].derivative_of = Some(sv as u32 + 1);
            if vars[dv].unit.is_none() {
                vars[dv].unit = unit;
            }
            der_var.push(dv);
            continue;
        }
        der_var.push(vars.len());
        vars.push(Var {
            name: der_name,
            reference: RealRef::Derivative(k),
            causality: md::Causality::Local,
            variability: md::Variability::Continuous,
            initial: Some(md::Initial::Calculated),
            start: None,
            derivative_of: Some(sv as u32 + 1),
            unit,
            doc: String::new(),
            settable: false,
        });
    }

    // Structural dependencies on the states and inputs, algebraic unknowns
    // resolved through the connected blocks of algebraic rows they belong to.
    let deps = compiled.dependencies(&input_slots);
    let n = compiled.n();
    let state_pos: HashMap<usize, usize> = states.iter().enumerate().map(|(k, &i)| (i, k)).collect();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for r in (0..n).filter(|&r| !compiled.differential()[r]) {
        for &c in deps.rows_y[r].iter().filter(|&&c| !compiled.differential()[c]) {
            let (a, b) = (find(&mut parent, r), find(&mut parent, c));
            parent[a] = b;
        }
    }
    // Knowns (1-based variable indices) each algebraic block depends on.
    let known_index = |y: &[usize], p: &[usize], out: &mut std::collections::BTreeSet<u32>| {
        for c in y {
            if let Some(&k) = state_pos.get(c) {
                out.insert(state_var[k] as u32 + 1);
            }
        }
        for &q in p {
            out.insert(input_slots[q] as u32 + 1);
        }
    };
    let mut block: BTreeMap<usize, std::collections::BTreeSet<u32>> = BTreeMap::new();
    for r in (0..n).filter(|&r| !compiled.differential()[r]) {
        let root = find(&mut parent, r);
        let entry = block.entry(root).or_default();
        known_index(&deps.rows_y[r], &deps.rows_p[r], entry);
    }
    let mut closure = |y: &[usize], p: &[usize]| -> Vec<u32> {
        let mut s = std::collections::BTreeSet::new();
        known_index(y, p, &mut s);
        for &c in y.iter().filter(|&&c| !compiled.differential()[c]) {
            let root = find(&mut parent, c);
            if let Some(b) = block.get(&root) {
                s.extend(b.iter().copied());
            }
        }
        s.into_iter().collect()
    };
    let dependency = |index: usize, dependencies: Vec<u32>| md::Fmi2VariableDependency {
        index: index as u32 + 1,
        dependencies,
        dependencies_kind: Vec::new(),
    };
    let mut output_unknowns = Vec::new();
    for (k, slot) in output_var.iter().enumerate() {
        if let Some(v) = *slot {
            if vars[v].causality == md::Causality::Output {
                output_unknowns.push(dependency(v, closure(&deps.outputs_y[k], &deps.outputs_p[k])));
            }
        }
    }
    let derivative_unknowns: Vec<_> = states
        .iter()
        .zip(&der_var)
        .map(|(&i, &v)| dependency(v, closure(&deps.rows_y[i], &deps.rows_p[i])))
        .collect();
    // Initialisation unknowns: outputs, calculated parameters, states and
    // derivatives, in index order; their dependencies on parameters are not
    // listed (the attribute absent means "may depend on every known").
    let mut initial: Vec<usize> = vars
        .iter()
        .enumerate()
        .filter(|(_, v)| matches!(v.causality, md::Causality::Output | md::Causality::CalculatedParameter))
        .map(|(i, _)| i)
        .chain(state_var.iter().copied())
        .chain(der_var.iter().copied())
        .collect();
    initial.sort_unstable();
    initial.dedup();
    let initial_unknowns: Vec<_> = initial.into_iter().map(|i| dependency(i, Vec::new())).collect();

    // Units: one unit definition and one declared type per unit text.
    let mut units: BTreeMap<String, kirchhoff_dae::Dimension> = BTreeMap::new();
    for v in &vars {
        if let Some((text, dim)) = &v.unit {
            units.insert(text.clone(), *dim);
        }
    }
    let unit_definitions = md::UnitDefinitions {
        units: units
            .iter()
            .map(|(text, dim)| md::Fmi2Unit {
                name: text.clone(),
                base_unit: Some(base_unit(dim)),
                display_unit: if text == "K" {
                    vec![md::DisplayUnit {
                        name: "degC".into(),
                        factor: None,
                        offset: Some(-273.15),
                        inverse: None,
                    }]
                } else {
                    Vec::new()
                },
            })
            .collect(),
    };
    let type_name = |text: &str| format!("kirchhoff.{text}");
    let type_definitions = md::TypeDefinitions {
        types: units
            .keys()
            .map(|text| md::SimpleType {
                name: type_name(text),
                description: None,
                elem: md::SimpleTypeElement::Real(md::RealAttributes {
                    unit: Some(text.clone()),
                    display_unit: (text == "K").then(|| "degC".to_string()),
                    ..Default::default()
                }),
            })
            .collect(),
    };

    let model_identifier = identifier(&compiled.name);
    let saved_bytes = model.to_saved_bytes(CompiledFormat::Binary)?;
    let reals: Vec<RealRef> = vars.iter().map(|v| v.reference).collect();
    let settable: Vec<bool> = vars.iter().map(|v| v.settable).collect();
    let kind_tag = format!("{:?}", opts.kind);
    let guid = guid(&[&saved_bytes, format!("{reals:?}").as_bytes(), kind_tag.as_bytes()]);
    let layout = FmuLayout {
        format: LAYOUT_FORMAT.into(),
        format_version: LAYOUT_VERSION,
        guid: guid.clone(),
        model_identifier: model_identifier.clone(),
        reals,
        settable,
        rtol: opts.rtol,
    };

    let scalar_variables = vars
        .iter()
        .enumerate()
        .map(|(vr, v)| md::ScalarVariable {
            name: v.name.clone(),
            value_reference: vr as u32,
            description: (!v.doc.is_empty()).then(|| v.doc.clone()),
            causality: v.causality.clone(),
            variability: Some(v.variability),
            initial: v.initial.clone(),
            elem: md::ScalarVariableElement::Real(md::Real {
                declared_type: v.unit.as_ref().map(|(t, _)| type_name(t)),
                start: v.start,
                derivative: v.derivative_of,
                reinit: None,
            }),
        })
        .collect();
    let me = matches!(opts.kind, FmuKind::ModelExchange | FmuKind::Both).then(|| md::ModelExchange {
        model_identifier: model_identifier.clone(),
        completed_integrator_step_not_needed: Some(true),
        can_get_and_set_fmu_state: Some(true),
        can_serialize_fmu_state: Some(true),
        provides_directional_derivative: Some(true),
        can_not_use_memory_management_functions: Some(true),
        ..Default::default()
    });
    let cs = matches!(opts.kind, FmuKind::CoSimulation | FmuKind::Both).then(|| md::CoSimulation {
        model_identifier: model_identifier.clone(),
        can_handle_variable_communication_step_size: Some(true),
        can_get_and_set_fmu_state: Some(true),
        can_serialize_fmu_state: Some(true),
        provides_directional_derivative: Some(true),
        can_not_use_memory_management_functions: Some(true),
        ..Default::default()
    });
    let description = md::Fmi2ModelDescription {
        fmi_version: "2.0".into(),
        model_name: compiled.name.clone(),
        guid: guid.clone(),
        description: Some(format!("{} (exported by Kirchhoff)", compiled.name)),
        generation_tool: Some(format!("Kirchhoff {}", saved::KIRCHHOFF_VERSION)),
        variable_naming_convention: Some("flat".into()),
        number_of_event_indicators: Some(compiled.n_roots() as u32),
        model_exchange: me,
        co_simulation: cs,
        unit_definitions: (!unit_definitions.units.is_empty()).then_some(unit_definitions),
        type_definitions: (!type_definitions.types.is_empty()).then_some(type_definitions),
        model_variables: md::ModelVariables {
            variables: scalar_variables,
        },
        model_structure: md::ModelStructure {
            outputs: md::Outputs {
                unknowns: output_unknowns,
            },
            derivatives: md::Derivatives {
                unknowns: derivative_unknowns,
            },
            initial_unknowns: md::InitialUnknowns {
                unknowns: initial_unknowns,
            },
        },
        ..Default::default()
    };
    let log_categories = md::LogCategories {
        categories: ["logEvents", "logStatusError"]
            .iter()
            .map(|c| md::Category {
                name: c.to_string(),
                description: None,
            })
            .collect(),
    };
    let default_experiment = md::DefaultExperiment {
        start_time: Some(0.0),
        stop_time: opts.stop_time,
        tolerance: Some(opts.rtol),
        step_size: None,
    };
    let xml_error = |e: fmi_schema::Error| Error::Io(format!("cannot write the model description: {e}"));
    let xml = fmi_schema::serialize(&description, false).map_err(xml_error)?;
    // fmi-schema 0.8 writes `LogCategories` and `DefaultExperiment` before
    // `UnitDefinitions`, against the FMI 2.0 schema's sequence; they are
    // serialised separately and put where the schema wants them, right
    // before `ModelVariables`.
    let tail = format!(
        "{}{}",
        fmi_schema::serialize(&log_categories, true).map_err(xml_error)?,
        fmi_schema::serialize(&default_experiment, true).map_err(xml_error)?
    );
    let at = xml
        .find("<ModelVariables")
        .ok_or_else(|| Error::Io("the model description has no ModelVariables".into()))?;
    let mut xml = format!("{}{tail}{}", &xml[..at], &xml[at..]);
    // It also writes an empty list as `<Outputs></Outputs>`, which the schema
    // forbids (a list has at least one `Unknown` or is absent).
    for list in ["Outputs", "Derivatives", "InitialUnknowns"] {
        xml = xml
            .replace(&format!("<{list}></{list}>"), "")
            .replace(&format!("<{list}/>"), "");
    }
    let layout_json = serde_json::to_vec_pretty(&layout).map_err(|e| Error::Io(e.to_string()))?;

    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let deflate = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let entries: [(String, &[u8]); 4] = [
        ("modelDescription.xml".into(), xml.as_bytes()),
        (
            format!("binaries/{}/{model_identifier}{}", platform(), shared_suffix()),
            &binary,
        ),
        (format!("resources/{MODEL_FILE}"), &saved_bytes),
        (format!("resources/{LAYOUT_FILE}"), &layout_json),
    ];
    for (k, (name, bytes)) in entries.into_iter().enumerate() {
        // The runtime library is large (debug information) and compresses well
        // enough at the fastest level; the small files get the default one.
        let options = if k == 1 {
            deflate.compression_level(Some(1))
        } else {
            deflate
        };
        zip.start_file(name, options)
            .and_then(|_| zip.write_all(bytes).map_err(Into::into))
            .map_err(|e| Error::Io(format!("cannot write the FMU archive: {e}")))?;
    }
    let bytes = zip
        .finish()
        .map_err(|e| Error::Io(format!("cannot write the FMU archive: {e}")))?
        .into_inner();
    crate::atomic_write(path, &bytes).map_err(|e| Error::Io(format!("cannot write `{}`: {e}", path.display())))?;
    Ok(FmuSummary {
        model_identifier,
        guid,
        variables: vars.len(),
        states: states.len(),
        event_indicators: compiled.n_roots(),
        bytes: bytes.len(),
    })
}

fn shared_suffix() -> &'static str {
    if cfg!(target_os = "windows") {
        ".dll"
    } else if cfg!(target_os = "macos") {
        ".dylib"
    } else {
        ".so"
    }
}
