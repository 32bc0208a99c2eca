//! Saved compiled models (`Model::save_compiled_as` / `Model::load_compiled`):
//! a loaded model simulates bit for bit like the freshly compiled one, in
//! both encodings, and stale, foreign or corrupt files are coded errors.

use kirchhoff::{CompiledFormat, Method, Model, Session, SimOutput, SimSpec};
use std::path::{Path, PathBuf};

const FORMATS: [CompiledFormat; 2] = [CompiledFormat::Json, CompiledFormat::Binary];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-saved-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Results compared bitwise (so even a last-bit difference or a NaN fails).
fn assert_identical(what: &str, a: &SimOutput, b: &SimOutput) {
    let bits = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(a.names(), b.names(), "{what}: output names");
    assert_eq!(bits(a.time()), bits(b.time()), "{what}: time points");
    for n in a.names() {
        assert_eq!(
            bits(a.series(n).unwrap()),
            bits(b.series(n).unwrap()),
            "{what}: series `{n}`"
        );
    }
    assert_eq!(bits(&a.final_state.y), bits(&b.final_state.y), "{what}: final y");
    assert_eq!(bits(&a.final_state.d), bits(&b.final_state.d), "{what}: final d");
    let counts = |o: &SimOutput| {
        let s = &o.stats;
        (
            s.steps,
            s.rejected_steps,
            s.rhs_evals,
            s.jac_evals,
            s.lu_factorisations,
            s.events,
        )
    };
    assert_eq!(counts(a), counts(b), "{what}: solver statistics");
}

/// Saves `model` in both encodings through files and checks that the loaded
/// models simulate `spec` with `p` identically.
fn check_round_trip(what: &str, model: &Model, p: &kirchhoff::ParamSet, spec: &SimSpec) {
    let fresh = model.simulate(p, spec).unwrap_or_else(|e| panic!("{what}: {e}"));
    let dir = tmp_dir(what);
    for format in FORMATS {
        let path = dir.join(format!("{what}.{format:?}"));
        model.save_compiled_as(&path, format).unwrap();
        let loaded = Model::load_compiled(&path).unwrap_or_else(|e| panic!("{what} ({format:?}): {e}"));
        assert!(!loaded.has_source());
        // Parameters are rebuilt from the saved program: same names and defaults.
        assert_eq!(loaded.params().names(), model.params().names());
        assert_eq!(loaded.params().as_slice(), model.params().as_slice());
        let run = |m: &Model| {
            m.simulate(p, spec)
                .unwrap_or_else(|e| panic!("{what} ({format:?}): {e}"))
        };
        assert_identical(&format!("{what} ({format:?})"), &fresh, &run(&loaded));
        assert_eq!(
            fresh.to_csv(model),
            run(&loaded).to_csv(&loaded),
            "{what}: CSV with units"
        );
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn examples_simulate_identically_after_loading() {
    let mut names: Vec<PathBuf> = std::fs::read_dir(root().join("systems/examples"))
        .unwrap()
        .map(|e| e.unwrap().path())
        // `examples.test.toml` holds the examples' regression cases, not a system.
        .filter(|p| p.extension().is_some_and(|x| x == "toml") && !p.to_string_lossy().ends_with(".test.toml"))
        .collect();
    names.sort();
    assert!(names.len() >= 7, "{names:?}");
    for path in names {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let model = Session::new().compile_file(&path).unwrap();
        let t_end = match name.as_str() {
            "thermostat" => 7200.0,
            "rc_circuit" => 0.5,
            "grid" => 2000.0,
            _ => 60.0,
        };
        // Every accepted step is recorded: the strictest comparison.
        let spec = SimSpec {
            t_end,
            ..SimSpec::default()
        };
        check_round_trip(&name, &model, &model.params(), &spec);
    }
}

/// The EV model over the 1800 s WLTC at -7 °C with a battery heating
/// schedule (tables and externals included), every step recorded.
#[test]
fn ev_model_simulates_identically_after_loading() {
    let model = Session::new()
        .compile_file(root().join("systems/ev_heat_pump/model.toml"))
        .unwrap();
    let mut p = model.params();
    p.set("T_amb", 273.15 - 7.0).unwrap();
    let stages = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];
    p.set_table("batt_heat", &stages, &[0.0, 2000.0, 2000.0, 0.0, 1000.0, 0.0, 0.0, 0.0])
        .unwrap();
    let spec = SimSpec {
        t_end: 1800.0,
        rtol: 1e-4,
        atol_scale: 1e-5,
        method: Method::Esdirk34,
        ..SimSpec::default()
    };
    check_round_trip("ev_heat_pump", &model, &p, &spec);
}

fn decay() -> Model {
    let text = r#"
[kirchhoff]
version = 1
[system]
name = "decay"
parameters.k = { default = 0.5, unit = "1/s" }
variables.x = { start = 1.0, fixed = true, unit = "K" }
equations = ['der(x) = -k * x']
"#;
    Session::new().compile_str("decay.toml", text).unwrap()
}

fn load_code(bytes: &[u8]) -> String {
    match Session::new().load_compiled_bytes(bytes) {
        Ok(_) => panic!("loaded a bad file"),
        Err(e) => {
            let codes = e.codes();
            assert_eq!(codes.len(), 1, "{e}");
            assert!(e.to_string().contains(codes[0]), "the message names its code: {e}");
            codes[0].to_string()
        }
    }
}

#[test]
fn foreign_stale_and_corrupt_files_are_coded_errors() {
    let m = decay();
    let json = m.to_saved_bytes(CompiledFormat::Json).unwrap();
    let bin = m.to_saved_bytes(CompiledFormat::Binary).unwrap();
    assert!(
        bin.len() < json.len() / 2,
        "binary {} vs JSON {} bytes",
        bin.len(),
        json.len()
    );

    // Foreign: not a model at all, another JSON document, or the bare model
    // JSON that `save_compiled` wrote before the envelope existed.
    assert_eq!(load_code(b""), "compiled::E001");
    assert_eq!(load_code(b"[kirchhoff]\nversion = 1\n"), "compiled::E001");
    assert_eq!(load_code(&[0xff, 0x00, 0x13, 0x37]), "compiled::E001");
    assert_eq!(load_code(br#"{"name": "x"}"#), "compiled::E001");
    let bare = serde_json::to_vec(m.compiled()).unwrap();
    assert_eq!(load_code(&bare), "compiled::E001");
    let mut other: serde_json::Value = serde_json::from_slice(&json).unwrap();
    other["format"] = "something-else".into();
    assert_eq!(load_code(&serde_json::to_vec(&other).unwrap()), "compiled::E001");

    // Stale: another format version, in either encoding.
    let mut old: serde_json::Value = serde_json::from_slice(&json).unwrap();
    old["format_version"] = 0.into();
    assert_eq!(load_code(&serde_json::to_vec(&old).unwrap()), "compiled::E002");
    let mut old_bin = bin.clone();
    old_bin[8..12].copy_from_slice(&(kirchhoff::saved::FORMAT_VERSION + 1).to_le_bytes());
    assert_eq!(load_code(&old_bin), "compiled::E002");

    // Corrupt: truncated or altered.
    assert_eq!(load_code(&json[..json.len() / 2]), "compiled::E003");
    assert_eq!(load_code(&bin[..bin.len() / 2]), "compiled::E003");
    assert_eq!(load_code(&bin[..10]), "compiled::E003");
    for at in [20, bin.len() / 2, bin.len() - 1] {
        let mut flipped = bin.clone();
        flipped[at] ^= 0x40;
        assert_eq!(load_code(&flipped), "compiled::E003", "byte {at} flipped");
    }
    let mut broken: serde_json::Value = serde_json::from_slice(&json).unwrap();
    broken["model"]["rows"] = "not a list".into();
    assert_eq!(load_code(&serde_json::to_vec(&broken).unwrap()), "compiled::E003");

    // A missing file.
    let e = Model::load_compiled(Path::new("/nonexistent/model.kcm")).err().unwrap();
    assert_eq!(e.codes(), ["compiled::E004"]);

    // Both encodings of the real thing load, and units survive.
    for bytes in [&json, &bin] {
        let l = Session::new().load_compiled_bytes(bytes).unwrap();
        assert_eq!(l.unit_of("x"), "K");
        assert_eq!(l.compiled().name, "decay");
    }
}

/// A model that calls external functions needs them registered on load.
#[test]
fn unregistered_external_functions_are_reported_on_load() {
    let text = r#"
[kirchhoff]
version = 1
[system]
name = "probe"
parameters.rate = { default = 0.01, unit = "K/s" }
variables.T = { start = 263.15, fixed = true, unit = "K" }
variables.p = { unit = "Pa" }
equations = ['der(T) = rate', 'p = r134a_psat(T)']
"#;
    let model = Session::new().compile_str("probe.toml", text).unwrap();
    let bytes = model.to_saved_bytes(CompiledFormat::Binary).unwrap();
    let empty = Session::with_registry(kirchhoff::FunctionRegistry::new());
    let e = empty.load_compiled_bytes(&bytes).err().expect("must not bind");
    assert!(e.codes().contains(&"codegen::E002"), "{e}");
    let spec = SimSpec {
        t_end: 10.0,
        ..SimSpec::default()
    };
    let loaded = Session::new().load_compiled_bytes(&bytes).unwrap();
    assert_identical(
        "probe",
        &model.simulate(&model.params(), &spec).unwrap(),
        &loaded.simulate(&loaded.params(), &spec).unwrap(),
    );
}
