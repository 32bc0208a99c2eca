//! The library reference page (`docs/components.md`): every connector and
//! component of the given library files, generated from their TOML, followed
//! by the external functions of a registry.

use crate::{Error, FunctionRegistry};
use kirchhoff_dae::Severity;
use kirchhoff_syntax::{file_reference, parse_file, render, SourceMap};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The Markdown reference of library files given as `(title, text)` pairs, in
/// the order given, plus a section on the functions of `registry` (sorted by
/// name). Fails with the rendered diagnostics if a file does not parse.
pub fn library_reference(files: &[(String, String)], registry: &FunctionRegistry) -> Result<String, Error> {
    let mut sources = SourceMap::new();
    let mut sections = Vec::new();
    let mut errors = Vec::new();
    for (title, text) in files {
        let id = sources.add(PathBuf::from(title), text.clone());
        let (ast, diags) = parse_file(id, text);
        errors.extend(diags.into_iter().filter(|d| d.severity == Severity::Error));
        sections.push(file_reference(title, text, &ast));
    }
    if !errors.is_empty() {
        let rendered = render(&errors, &sources, false);
        return Err(Error::Diagnostics {
            diagnostics: errors,
            rendered,
        });
    }
    let mut out = String::new();
    out.push_str("# Component library reference\n\n");
    out.push_str(
        "<!-- Generated from the library files by `cargo run -- doc components/*.toml -o docs/components.md`; \
         do not edit by hand. -->\n\n",
    );
    out.push_str(
        "Every connector and component of the standard libraries with its ports, parameters, variables and \
         equations, as declared in the TOML files (values are quoted as written; units are those of the \
         declaration), followed by the external functions available to equations.\n\n",
    );
    for (title, _) in files {
        let _ = writeln!(out, "- [`{title}`](#{})", heading_anchor(title));
    }
    out.push_str("- [External functions](#external-functions)\n\n");
    for s in sections {
        out.push_str(&s);
    }
    out.push_str("## External functions\n\n");
    let c = |code: &str| format!("`{code}`");
    let _ = write!(
        out,
        "Arguments and results in SI units. *Valid* is each argument's accurate range and, in \
         brackets, how far the function extrapolates: a simulation warns ({}) when an accepted \
         step or recorded point uses the extrapolation and stops with an error ({} far outside, \
         {} wrong phase, {} non-positive pressure or temperature) beyond it.\n\n",
        c(kirchhoff_media::codes::EXTRAPOLATED),
        c(kirchhoff_media::codes::OUT_OF_RANGE),
        c(kirchhoff_media::codes::WRONG_PHASE),
        c(kirchhoff_media::codes::NON_POSITIVE),
    );
    out.push_str("| Function | Arguments | Result | Valid | Description |\n|---|---|---|---|---|\n");
    for f in registry.iter() {
        let args: Vec<String> = f.arg_dims().iter().map(|d| format!("`{d}`")).collect();
        let valid: Vec<String> = f
            .ranges()
            .iter()
            .map(|r| {
                format!(
                    "{} {}..{} {} ({}..{})",
                    r.name, r.lo, r.hi, r.unit, r.warn_lo, r.warn_hi
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "| `{}` | {} | `{}` | {} | {} |",
            f.name(),
            args.join(", "),
            f.result_dim(),
            valid.join("; ").replace('|', "\\|"),
            f.doc().replace('|', "\\|")
        );
    }
    Ok(out)
}

/// [`library_reference`] of files on disk, titled by their file names.
pub fn library_reference_files(paths: &[PathBuf], registry: &FunctionRegistry) -> Result<String, Error> {
    let mut files = Vec::new();
    for p in paths {
        let text = std::fs::read_to_string(p).map_err(|e| Error::Io(format!("cannot read `{}`: {e}", p.display())))?;
        files.push((title_of(p), text));
    }
    library_reference(&files, registry)
}

/// The title of a library file in the reference: its file name.
pub fn title_of(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// GitHub's anchor of a heading consisting of one code span such as
/// `` `thermal.toml` ``: lower case with the dots removed.
fn heading_anchor(title: &str) -> String {
    title
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == '-' || *c == '_')
        .collect()
}
