//! `kirchhoff::fmu::export_fmu`: the archive's layout, the model description
//! (snapshot, one element per line so that a change is reviewable) and the
//! coded errors. FMPy checks the FMUs themselves (`tests/fmu/test_fmu.py`).

use kirchhoff::fmu::{export_fmu, FmuKind, FmuLayout, FmuOptions, RealRef};
use kirchhoff::Session;
use std::io::Read;
use std::path::PathBuf;

const ROOM: &str = r#"
[kirchhoff]
version = 1
[system]
name = "room"
parameters.C = { unit = "J/K", default = 1000.0, doc = "Heat capacity." }
parameters.tau = { unit = "s", default = 100.0 }
parameters.G = { unit = "W/K", default = 'C / tau', doc = "Conductance to outside." }
inputs.T_amb = { unit = "K", default = { value = 5.0, unit = "degC" } }
variables.T = { unit = "K", start = 293.15, fixed = true, doc = "Room temperature." }
variables.Q = { unit = "W", doc = "Heat loss." }
variables.x = { unit = "1", start = 0.5 }
variables.z = { unit = "1" }
equations = ['Q = G * (T - T_amb)', 'C * der(T) = -Q', 'der(x) = -z / tau', 'z = x + 0.1 * sin(z)']
"#;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-fmu-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A stand-in runtime: the archive packs whatever file it is given.
fn fake_runtime(dir: &std::path::Path) -> PathBuf {
    let p = dir.join("libfake.so");
    std::fs::write(&p, b"not a real library").unwrap();
    p
}

fn entries(fmu: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut z = zip::ZipArchive::new(std::fs::File::open(fmu).unwrap()).unwrap();
    (0..z.len())
        .map(|i| {
            let mut f = z.by_index(i).unwrap();
            let mut b = Vec::new();
            f.read_to_end(&mut b).unwrap();
            (f.name().to_string(), b)
        })
        .collect()
}

#[test]
fn the_archive_holds_description_binary_model_and_layout() {
    let dir = tmp("layout");
    let model = Session::new().compile_str("room.toml", ROOM).unwrap();
    let opts = FmuOptions {
        runtime: Some(fake_runtime(&dir)),
        rtol: 1e-8,
        stop_time: Some(3600.0),
        ..FmuOptions::default()
    };
    let out = dir.join("room.fmu");
    let s = export_fmu(&model, &out, &opts).unwrap();
    assert_eq!((s.states, s.model_identifier.as_str()), (2, "room"));
    let files = entries(&out);
    let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "modelDescription.xml",
            "binaries/linux64/room.so",
            "resources/model.khc",
            "resources/layout.json"
        ]
    );
    assert_eq!(files[1].1, b"not a real library");
    let layout: FmuLayout = serde_json::from_slice(&files[3].1).unwrap();
    assert_eq!(layout.guid, s.guid);
    // Inputs and constant parameters are settable; the computed parameter and outputs are not.
    let settable: Vec<(RealRef, bool)> = layout
        .reals
        .iter()
        .copied()
        .zip(layout.settable.iter().copied())
        .collect();
    assert!(settable.contains(&(RealRef::Param(0), true)));
    assert!(settable
        .iter()
        .filter(|(r, _)| matches!(r, RealRef::Output(_)))
        .all(|(_, s)| !s));
    // The saved model loads back.
    kirchhoff::Model::from_saved_bytes(&files[2].1, Session::new().registry()).unwrap();
    let xml = String::from_utf8(files[0].1.clone()).unwrap();
    insta::assert_snapshot!("room_model_description", xml.replace("><", ">\n<"));
    // Exporting again gives the same archive (content GUID, no time stamp).
    let again = dir.join("again.fmu");
    export_fmu(&model, &again, &opts).unwrap();
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn kinds_select_the_interfaces() {
    let dir = tmp("kinds");
    let model = Session::new().compile_str("room.toml", ROOM).unwrap();
    for (kind, me, cs) in [
        (FmuKind::ModelExchange, true, false),
        (FmuKind::CoSimulation, false, true),
        (FmuKind::Both, true, true),
    ] {
        let out = dir.join("k.fmu");
        let opts = FmuOptions {
            kind,
            runtime: Some(fake_runtime(&dir)),
            ..FmuOptions::default()
        };
        export_fmu(&model, &out, &opts).unwrap();
        let xml = String::from_utf8(entries(&out)[0].1.clone()).unwrap();
        assert_eq!(xml.contains("<ModelExchange "), me, "{kind:?}");
        assert_eq!(xml.contains("<CoSimulation "), cs, "{kind:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unsupported_version_missing_runtime_and_loaded_models_are_coded_errors() {
    let dir = tmp("errors");
    let model = Session::new().compile_str("room.toml", ROOM).unwrap();
    let out = dir.join("x.fmu");
    let v3 = FmuOptions {
        fmi_version: 3,
        runtime: Some(fake_runtime(&dir)),
        ..FmuOptions::default()
    };
    assert_eq!(export_fmu(&model, &out, &v3).unwrap_err().codes(), ["fmu::E001"]);
    let missing = FmuOptions {
        runtime: Some(dir.join("nope.so")),
        ..FmuOptions::default()
    };
    assert_eq!(export_fmu(&model, &out, &missing).unwrap_err().codes(), ["fmu::E002"]);
    let saved = dir.join("room.khc");
    model.save_compiled(&saved).unwrap();
    let loaded = kirchhoff::Model::load_compiled(&saved).unwrap();
    let opts = FmuOptions {
        runtime: Some(fake_runtime(&dir)),
        ..FmuOptions::default()
    };
    assert_eq!(export_fmu(&loaded, &out, &opts).unwrap_err().codes(), ["fmu::E003"]);
    assert!(!out.exists(), "no FMU is written on an error");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cli_names_the_missing_runtime_with_a_code_and_a_hint() {
    let dir = tmp("cli");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
        .args(["export-fmu", "systems/examples/rc_circuit.toml", "-o"])
        .arg(dir.join("rc.fmu"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("KIRCHHOFF_FMU_RUNTIME", dir.join("missing.so"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("fmu::E002") && err.contains("cargo build --release -p kirchhoff-fmu"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
