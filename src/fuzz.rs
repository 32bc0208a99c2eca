//! Entry points of the fuzz targets (`fuzz/`) and of the replay of their corpora
//! (`tests/fuzz_corpus.rs`), kept here so both run exactly the same code. Each takes arbitrary
//! bytes as a user's file or argument would arrive, runs one parser or loader on them, renders
//! any diagnostics, and must return, whatever the bytes, without panicking. Not a stable API.

use crate::{Model, Session};
use kirchhoff_dae::Span;
use kirchhoff_syntax::expr::{parse_equation, parse_expr, parse_name, parse_range, parse_statement, StrPos};
use kirchhoff_syntax::SourceMap;
use std::sync::OnceLock;

/// Inputs larger than this are skipped: the parsers are linear or close to it, and the
/// interesting inputs are small.
pub const MAX_INPUT: usize = 64 * 1024;

/// The standard registry, built once: every input sees the same external functions.
fn registry() -> &'static crate::FunctionRegistry {
    static REGISTRY: OnceLock<crate::FunctionRegistry> = OnceLock::new();
    REGISTRY.get_or_init(kirchhoff_media::registry)
}

fn text(data: &[u8]) -> Option<&str> {
    if data.len() > MAX_INPUT {
        return None;
    }
    std::str::from_utf8(data).ok()
}

/// An equation string through every expression-level parser, with exact spans into a source
/// map so that rendering the diagnostics checks their byte ranges.
pub fn expression(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let mut sources = SourceMap::new();
    let id = sources.add("fuzz.toml".into(), text.to_string());
    let pos = StrPos {
        source: id,
        offset: 0,
        exact: true,
        whole: Span {
            source: id,
            start: 0,
            end: text.len() as u32,
        },
    };
    let mut diags = Vec::new();
    diags.extend(parse_expr(text, &pos).err());
    diags.extend(parse_equation(text, &pos).err());
    diags.extend(parse_statement(text, &pos).err());
    diags.extend(parse_range(text, &pos).err());
    diags.extend(parse_name(text, &pos).err());
    let _ = kirchhoff_syntax::render(&diags, &sources, false);
}

/// A system file (with its own components) through loading, flattening, analysis and code
/// generation, and the rendering of every diagnostic. `uses` paths resolve against `fuzz/`'s
/// corpus directory name, which holds no libraries, so the input is the whole model.
pub fn model_toml(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let mut session = Session::with_registry(registry().clone());
    match session.compile_str("fuzz/model.toml", text) {
        Ok(model) => {
            let _ = model.variables();
        }
        Err(crate::Error::Diagnostics { diagnostics, .. }) => {
            for d in &diagnostics {
                let _ = session.locate(d);
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
    let _ = session.render(session.warnings());
}

/// An experiment file through the experiment schema, with its diagnostics rendered.
pub fn experiment_toml(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let mut sources = SourceMap::new();
    let id = sources.add("fuzz/experiment.toml".into(), text.to_string());
    match kirchhoff_experiment::parse_experiment(id, text) {
        Ok(exp) => {
            let _ = serde_json::to_string(&exp);
            let _ = exp.system_path(std::path::Path::new("fuzz/experiment.toml"));
        }
        Err(diags) => {
            let _ = kirchhoff_syntax::render(&diags, &sources, false);
        }
    }
}

/// A model with a 1-D time table (4 points) and a 2-D table, compiled once.
fn table_model() -> &'static Option<Model> {
    static MODEL: OnceLock<Option<Model>> = OnceLock::new();
    MODEL.get_or_init(|| {
        let text = r#"
[kirchhoff]
version = 1
[system]
name = "tables"
tables.sched = { x = [0.0, 60.0, 120.0, 180.0], values = [0.0, 1.0, 2.0, 3.0], arg_units = ["s"], unit = "kW" }
tables.eff = { x = [250.0, 350.0], y = [0.0, 1000.0], values = [[0.9, 0.8], [0.95, 0.85]], arg_units = ["K", "W"], unit = "1" }
variables.P = { unit = "W" }
variables.e = { }
equations = ['P = sched(time)', 'e = eff(300, P)']
"#;
        Session::with_registry(registry().clone())
            .compile_str("tables.toml", text)
            .ok()
    })
}

/// CSV text as `tables.*.csv` and `--set-table` read it: the CSV reader, then replacing the
/// data of a 1-D table (units in the header, point count, breakpoints) and of a 2-D table.
pub fn csv_table(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let _ = kirchhoff_model::csv::parse_csv(text);
    if let Some(model) = table_model() {
        for table in ["sched", "eff"] {
            let mut p = model.params();
            if let Err(e) = model.set_table_csv_text(&mut p, table, text, "fuzz.csv") {
                let _ = (e.to_string(), e.codes());
            }
        }
    }
}

/// A saved compiled model, JSON or binary, through decoding and binding; a model that loads
/// gives its parameter set and output names.
pub fn saved_model(data: &[u8]) {
    if data.len() > MAX_INPUT {
        return;
    }
    match Model::from_saved_bytes(data, registry()) {
        Ok(m) => {
            let _ = m.params();
            let _ = m.variables();
        }
        Err(e) => {
            let _ = (e.to_string(), e.codes());
        }
    }
}

/// The postcard body of a binary saved model behind a valid header and checksum, so that the
/// fuzzer reaches the decoder the checksum otherwise guards.
pub fn saved_binary_body(data: &[u8]) {
    if data.len() > MAX_INPUT {
        return;
    }
    saved_model(&crate::saved::with_binary_header(data));
}
