//! Saved compiled models: a versioned envelope around [`CompiledModel`], as
//! JSON (readable, tolerant of added fields) or as a compact binary
//! (postcard, positional and therefore tied to the layout that wrote it).
//!
//! JSON: `{"format": "kirchhoff-compiled-model", "format_version": 1,
//! "kirchhoff_version": "…", "units": […], "model": {…}}`.
//!
//! Binary: the 8-byte magic `KHCMODEL`, the format version (u32, little
//! endian), a 64-bit FNV-1a checksum of the rest (little endian), then the
//! postcard encoding of (kirchhoff version, units, model). The checksum
//! catches corruption that would still decode (a flipped index), which
//! would otherwise surface as a wrong result or a panic during evaluation.

use crate::codes;
use kirchhoff_codegen::CompiledModel;
use serde::{Deserialize, Serialize};
use std::fmt;

/// The `format` field of the JSON envelope.
pub const FORMAT_NAME: &str = "kirchhoff-compiled-model";

/// Version of the saved form. Bump it whenever the serialised form of
/// [`CompiledModel`] changes incompatibly, so old files are refused with
/// `compiled::E002` instead of decoding into nonsense.
pub const FORMAT_VERSION: u32 = 1;

/// The version of Kirchhoff that writes files.
pub const KIRCHHOFF_VERSION: &str = env!("CARGO_PKG_VERSION");

const MAGIC: &[u8; 8] = b"KHCMODEL";
const BIN_HEADER: usize = 8 + 4 + 8;

/// How a compiled model is encoded on disk.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CompiledFormat {
    /// Self-describing JSON; larger and slower, but diffable.
    #[default]
    Json,
    /// Compact postcard binary with a checksum.
    Binary,
}

/// Why a saved model could not be read. Codes are stable:
/// `compiled::E001` not a compiled model (foreign file), `compiled::E002`
/// written by an incompatible format version, `compiled::E003` corrupt
/// (checksum or decoding failed), `compiled::E004` the file cannot be read
/// or written.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadError {
    pub code: &'static str,
    pub message: String,
    /// What to do about it.
    pub help: String,
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.code, self.message)?;
        if !self.help.is_empty() {
            write!(f, " (help: {})", self.help)?;
        }
        Ok(())
    }
}

impl std::error::Error for LoadError {}

fn err(code: &'static str, message: impl Into<String>, help: impl Into<String>) -> LoadError {
    LoadError {
        code,
        message: message.into(),
        help: help.into(),
    }
}

const RECOMPILE: &str = "recompile the model from its TOML source and save it again";

pub(crate) fn io_error(message: String) -> LoadError {
    err(codes::COMPILED_IO, message, "")
}

/// The envelope fields besides the model, as read from a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SavedInfo {
    pub format_version: u32,
    /// The Kirchhoff version that wrote the file.
    pub kirchhoff_version: String,
}

#[derive(Serialize)]
struct JsonOut<'a> {
    format: &'a str,
    format_version: u32,
    kirchhoff_version: &'a str,
    units: &'a [String],
    model: &'a CompiledModel,
}

/// Read first, so a stale or foreign file is named as such rather than as
/// a decoding error deep inside the model.
#[derive(Deserialize)]
struct JsonHeader {
    format: String,
    format_version: u32,
    kirchhoff_version: String,
}

#[derive(Deserialize)]
struct JsonIn {
    units: Vec<String>,
    model: CompiledModel,
}

#[derive(Serialize)]
struct BinOut<'a> {
    kirchhoff_version: &'a str,
    units: &'a [String],
    model: &'a CompiledModel,
}

#[derive(Deserialize)]
struct BinIn {
    kirchhoff_version: String,
    units: Vec<String>,
    model: CompiledModel,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Encodes a model with the unit text of each of its outputs.
pub(crate) fn encode(model: &CompiledModel, units: &[String], format: CompiledFormat) -> Result<Vec<u8>, LoadError> {
    match format {
        CompiledFormat::Json => serde_json::to_vec(&JsonOut {
            format: FORMAT_NAME,
            format_version: FORMAT_VERSION,
            kirchhoff_version: KIRCHHOFF_VERSION,
            units,
            model,
        })
        .map_err(|e| io_error(format!("cannot encode the model as JSON: {e}"))),
        CompiledFormat::Binary => {
            let body = postcard::to_stdvec(&BinOut {
                kirchhoff_version: KIRCHHOFF_VERSION,
                units,
                model,
            })
            .map_err(|e| io_error(format!("cannot encode the model: {e}")))?;
            Ok(with_binary_header(&body))
        }
    }
}

/// A binary saved model around a postcard `body` with a valid header and checksum (also used
/// by the fuzz target that reaches the decoder behind the checksum).
pub(crate) fn with_binary_header(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(BIN_HEADER + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&fnv1a(body).to_le_bytes());
    out.extend_from_slice(body);
    out
}

/// Decodes either encoding (told apart by the binary magic). The external
/// functions are not bound yet.
pub(crate) fn decode(bytes: &[u8]) -> Result<(CompiledModel, Vec<String>, SavedInfo), LoadError> {
    let decoded = if bytes.starts_with(MAGIC) {
        decode_binary(bytes)?
    } else {
        decode_json(bytes)?
    };
    // A decoded model is evaluated without index checks, so one that is inconsistent (a
    // hand-edited JSON file, a binary whose checksum was recomputed) is refused here.
    decoded.0.check_consistency().map_err(|e| {
        err(
            codes::COMPILED_CORRUPT,
            format!("the model is inconsistent: {e}"),
            RECOMPILE,
        )
    })?;
    Ok(decoded)
}

fn stale(found: u32, by: &str) -> LoadError {
    err(
        codes::COMPILED_STALE,
        format!(
            "the model was saved in format version {found}{by}; this Kirchhoff ({KIRCHHOFF_VERSION}) reads version {FORMAT_VERSION}"
        ),
        RECOMPILE,
    )
}

fn decode_binary(bytes: &[u8]) -> Result<(CompiledModel, Vec<String>, SavedInfo), LoadError> {
    if bytes.len() < BIN_HEADER {
        return Err(err(
            codes::COMPILED_CORRUPT,
            format!("the file is truncated ({} bytes, shorter than the header)", bytes.len()),
            RECOMPILE,
        ));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(stale(version, ""));
    }
    let sum = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let body = &bytes[BIN_HEADER..];
    if fnv1a(body) != sum {
        return Err(err(
            codes::COMPILED_CORRUPT,
            "the file is corrupt (checksum mismatch)",
            RECOMPILE,
        ));
    }
    match postcard::take_from_bytes::<BinIn>(body) {
        Ok((b, rest)) if rest.is_empty() => Ok((
            b.model,
            b.units,
            SavedInfo {
                format_version: version,
                kirchhoff_version: b.kirchhoff_version,
            },
        )),
        Ok((_, rest)) => Err(err(
            codes::COMPILED_CORRUPT,
            format!("the file has {} bytes after the model", rest.len()),
            RECOMPILE,
        )),
        Err(e) => {
            // The layout is positional: a file from another Kirchhoff version
            // with the same format version fails here, which is staleness,
            // not corruption (the checksum matched).
            let by = postcard::take_from_bytes::<String>(body).map(|(v, _)| v).ok();
            match by {
                Some(v) if v != KIRCHHOFF_VERSION => Err(stale(version, &format!(" by Kirchhoff {v}"))),
                _ => Err(err(
                    codes::COMPILED_CORRUPT,
                    format!("the model cannot be decoded: {e}"),
                    RECOMPILE,
                )),
            }
        }
    }
}

fn decode_json(bytes: &[u8]) -> Result<(CompiledModel, Vec<String>, SavedInfo), LoadError> {
    let foreign = |why: String| {
        err(
            codes::COMPILED_FOREIGN,
            format!("not a saved Kirchhoff model: {why}"),
            "load a file written by `Model::save_compiled` (JSON) or `save_compiled_as` (binary); files saved before the versioned envelope need recompiling",
        )
    };
    // The header is read first: anything that is not a JSON object with the
    // envelope's fields is foreign, and only then is the model decoded.
    let h: JsonHeader = serde_json::from_slice(bytes).map_err(|e| match e.classify() {
        serde_json::error::Category::Data => foreign(format!("the JSON has no envelope header ({e})")),
        _ if looks_like_json(bytes) => err(
            codes::COMPILED_CORRUPT,
            format!("the JSON is malformed: {e}"),
            RECOMPILE,
        ),
        _ => foreign("neither the binary magic nor JSON".into()),
    })?;
    if h.format != FORMAT_NAME {
        return Err(foreign(format!("its format is `{}`", h.format)));
    }
    if h.format_version != FORMAT_VERSION {
        return Err(stale(
            h.format_version,
            &format!(" by Kirchhoff {}", h.kirchhoff_version),
        ));
    }
    let b: JsonIn = serde_json::from_slice(bytes).map_err(|e| {
        err(
            codes::COMPILED_CORRUPT,
            format!("the model cannot be decoded: {e}"),
            RECOMPILE,
        )
    })?;
    Ok((
        b.model,
        b.units,
        SavedInfo {
            format_version: h.format_version,
            kirchhoff_version: h.kirchhoff_version,
        },
    ))
}

/// Whether the bytes start like a JSON object (after white space), to tell
/// a damaged JSON file from a foreign one.
fn looks_like_json(bytes: &[u8]) -> bool {
    bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{')
}
