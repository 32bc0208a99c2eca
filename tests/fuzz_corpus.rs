//! Replays the committed fuzz corpora (`fuzz/corpus/<target>/`) through the entry functions
//! the cargo-fuzz targets call (`kirchhoff::fuzz`), so that every input the fuzzers kept, and
//! every regression input of a fixed bug, runs in CI on the stable toolchain without a panic.

use std::path::{Path, PathBuf};

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{}: empty corpus", dir.display());
    files
}

/// Runs `entry` on every file of the target's corpus; a panic names the file.
fn replay(target: &str, entry: fn(&[u8])) {
    for path in corpus(target) {
        let data = std::fs::read(&path).expect("readable");
        let r = std::panic::catch_unwind(|| entry(&data));
        assert!(r.is_ok(), "{target}: {} panicked", path.display());
    }
}

#[test]
fn expression_corpus() {
    replay("expr", kirchhoff::fuzz::expression);
}

#[test]
fn model_corpus() {
    replay("model", kirchhoff::fuzz::model_toml);
}

#[test]
fn experiment_corpus() {
    replay("experiment", kirchhoff::fuzz::experiment_toml);
}

#[test]
fn csv_corpus() {
    replay("csv", kirchhoff::fuzz::csv_table);
}

#[test]
fn saved_model_corpus() {
    replay("saved", kirchhoff::fuzz::saved_model);
}

#[test]
fn saved_binary_body_corpus() {
    replay("saved_binary", kirchhoff::fuzz::saved_binary_body);
}

/// Writes the seeds of the saved-model targets (small models saved in both encodings); run
/// with `cargo test --locked --test fuzz_corpus -- --ignored` after a format change.
#[test]
#[ignore]
fn write_saved_model_seeds() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut session = kirchhoff::Session::new();
    for name in ["thermostat", "two_masses", "features"] {
        let model = session
            .compile_file(root.join(format!("systems/examples/{name}.toml")))
            .expect("compiles");
        let json = model.to_saved_bytes(kirchhoff::CompiledFormat::Json).expect("json");
        let bin = model.to_saved_bytes(kirchhoff::CompiledFormat::Binary).expect("binary");
        std::fs::write(root.join(format!("fuzz/corpus/saved/{name}.json")), &json).expect("write");
        std::fs::write(root.join(format!("fuzz/corpus/saved/{name}.bin")), &bin).expect("write");
        std::fs::write(root.join(format!("fuzz/corpus/saved_binary/{name}.body")), &bin[20..]).expect("write");
    }
}

/// A binary saved model around a postcard body, with the header and checksum the format wants.
fn with_binary_header(body: &[u8]) -> Vec<u8> {
    let mut bytes = b"KHCMODEL".to_vec();
    bytes.extend_from_slice(&1u32.to_le_bytes());
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in body {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    bytes.extend_from_slice(&h.to_le_bytes());
    bytes.extend_from_slice(body);
    bytes
}

/// Loads a regression input of the `saved_binary` target; it must be refused as corrupt.
fn assert_refused(name: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus/saved_binary")
        .join(name);
    let body = std::fs::read(path).expect("regression input");
    let e = kirchhoff::Model::from_saved_bytes(&with_binary_header(&body), &kirchhoff::media::registry())
        .err()
        .expect("refused");
    assert_eq!(e.codes(), vec!["compiled::E003"], "{e}");
    assert!(e.to_string().contains("the model is inconsistent"), "{e}");
}

/// Found by the `saved_binary` target: a binary model whose checksum matches but whose tape
/// reads a parameter that does not exist panicked in `params()` (index out of bounds).
#[test]
fn an_inconsistent_model_behind_a_valid_checksum_is_refused_on_load() {
    assert_refused("regression-index-out-of-range");
}

/// Found by the `saved_binary` target after the consistency check existed: a 1-D table op
/// with a second argument slot past the tape made the Jacobian builder index out of bounds.
#[test]
fn a_one_d_table_with_a_bad_second_argument_is_refused_on_load() {
    assert_refused("regression-1d-table-second-argument");
}

/// Found by the `csv` target: a header unit multiplying 64 henries (`[H*H^5*…]`) saturated the
/// current exponent at -128, and printing that dimension in the mismatch message overflowed
/// when negated. Units whose base-unit exponents leave ±127 are now refused as not a unit.
#[test]
fn a_header_unit_with_an_exponent_beyond_the_range_is_refused() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("fuzz/corpus/csv/regression-unit-exponent-overflow")).expect("input");
    let model = kirchhoff::Session::new()
        .compile_str(
            "tables.toml",
            r#"
[kirchhoff]
version = 1
[system]
name = "tables"
tables.sched = { x = [0.0, 60.0], values = [0.0, 1.0], arg_units = ["s"], unit = "kW" }
variables.P = { unit = "W" }
equations = ['P = sched(time)']
"#,
        )
        .expect("compiles");
    let mut p = model.params();
    let e = model
        .set_table_csv_text(&mut p, "sched", &text, "fuzz.csv")
        .err()
        .expect("refused");
    assert_eq!(e.codes(), vec!["cli::E003"], "{e}");
    assert!(e.to_string().contains("exponent beyond ±127"), "{e}");
}

/// Found by the `experiment` target as a timeout: a TOML syntax error early in a file made every
/// later line an error, and rendering all of them took over a second. At most ten are reported,
/// the last with a note on how many more there were.
#[test]
fn a_cascade_of_toml_syntax_errors_is_cut_at_ten() {
    let mut text = String::from("[kirchhoff]\nversion = 1\nxs = [1.0\n");
    for i in 0..200 {
        text.push_str(&format!("key{i} = {i}\n"));
    }
    let diags = kirchhoff::experiment::parse_experiment(0, &text)
        .err()
        .expect("refused");
    assert_eq!(diags.len(), 10, "{diags:#?}");
    assert!(diags.iter().all(|d| d.code == "experiment::E001"));
    assert!(diags[9]
        .notes
        .iter()
        .any(|n| n.contains("further TOML syntax errors not shown")));
    let mut session = kirchhoff::Session::new();
    let Err(kirchhoff::Error::Diagnostics { diagnostics, .. }) = session.compile_str("cascade.toml", &text) else {
        panic!("the model must not load");
    };
    assert_eq!(diagnostics.len(), 10);
    assert!(diagnostics.iter().all(|d| d.code == "syntax::E001"));
}
