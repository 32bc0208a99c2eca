//! Rendering diagnostics with file, line and column through `codespan-reporting`.

use crate::SourceMap;
use codespan_reporting::diagnostic as cs;
use codespan_reporting::files::{Error as FilesError, Files};
use codespan_reporting::term;
use kirchhoff_dae::{Diagnostic, Severity, Span};

impl<'a> Files<'a> for SourceMap {
    type FileId = u32;
    type Name = String;
    type Source = &'a str;

    fn name(&'a self, id: u32) -> Result<String, FilesError> {
        if (id as usize) < self.len() {
            Ok(self.path(id).display().to_string())
        } else {
            Err(FilesError::FileMissing)
        }
    }

    fn source(&'a self, id: u32) -> Result<&'a str, FilesError> {
        if (id as usize) < self.len() {
            Ok(self.text(id))
        } else {
            Err(FilesError::FileMissing)
        }
    }

    fn line_index(&'a self, id: u32, byte_index: usize) -> Result<usize, FilesError> {
        SourceMap::line_index(self, id, byte_index).ok_or(FilesError::FileMissing)
    }

    fn line_range(&'a self, id: u32, line_index: usize) -> Result<std::ops::Range<usize>, FilesError> {
        SourceMap::line_range(self, id, line_index).ok_or(FilesError::LineTooLarge {
            given: line_index,
            max: 0,
        })
    }
}

fn valid(span: Span, sources: &SourceMap) -> bool {
    !span.is_dummy()
        && (span.source as usize) < sources.len()
        && span.start <= span.end
        && (span.end as usize) <= sources.text(span.source).len()
        && sources.text(span.source).is_char_boundary(span.start as usize)
        && sources.text(span.source).is_char_boundary(span.end as usize)
}

fn to_codespan(d: &Diagnostic, sources: &SourceMap) -> cs::Diagnostic<u32> {
    let severity = match d.severity {
        Severity::Error => cs::Severity::Error,
        Severity::Warning => cs::Severity::Warning,
        Severity::Note => cs::Severity::Note,
    };
    let mut labels = Vec::new();
    if valid(d.span, sources) {
        labels.push(cs::Label::primary(
            d.span.source,
            d.span.start as usize..d.span.end as usize,
        ));
    }
    for l in &d.labels {
        if valid(l.span, sources) {
            labels.push(
                cs::Label::secondary(l.span.source, l.span.start as usize..l.span.end as usize)
                    .with_message(l.message.clone()),
            );
        }
    }
    let mut notes = d.notes.clone();
    if let Some(h) = &d.help {
        notes.push(format!("help: {h}"));
    }
    cs::Diagnostic::new(severity)
        .with_code(d.code.clone())
        .with_message(d.message.clone())
        .with_labels(labels)
        .with_notes(notes)
}

/// Renders diagnostics as a compiler would print them (ANSI colours if `color`).
pub fn render(diags: &[Diagnostic], sources: &SourceMap, color: bool) -> String {
    let config = term::Config::default();
    let mut out = String::new();
    for d in diags {
        let cd = to_codespan(d, sources);
        if color {
            let mut buf = term::termcolor::Buffer::ansi();
            let styles = term::Styles::default();
            let mut w = term::StylesWriter::new(&mut buf, &styles);
            if term::emit_to_write_style(&mut w, &config, sources, &cd).is_ok() {
                out.push_str(&String::from_utf8_lossy(buf.as_slice()));
                continue;
            }
        } else {
            let mut s = String::new();
            if term::emit_to_string(&mut s, &config, sources, &cd).is_ok() {
                out.push_str(&s);
                continue;
            }
        }
        // The source map cannot place the span: fall back to a bare line.
        out.push_str(&format!("{}[{}]: {}\n", severity_word(d.severity), d.code, d.message));
    }
    out
}

/// [`render`] without colours, for tests and logs.
pub fn render_plain(diags: &[Diagnostic], sources: &SourceMap) -> String {
    render(diags, sources, false)
}

fn severity_word(s: Severity) -> &'static str {
    match s {
        Severity::Error => "error",
        Severity::Warning => "warning",
        Severity::Note => "note",
    }
}
