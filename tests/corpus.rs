//! The whole broken-model corpus through the facade (`Session::compile_file`):
//! front-end, analysis and code-generation errors, each with its code and the
//! file, line and column a user sees in the rendered message.

#[path = "corpus/expect.rs"]
mod expect;

use kirchhoff::{Error, Session};
use std::path::PathBuf;

/// The location of a diagnostic rendered alone: codespan's `┌─ path:line:col`.
fn location(rendered: &str) -> Option<(PathBuf, usize, usize)> {
    let loc = rendered.lines().find_map(|l| l.trim_start().strip_prefix("┌─ "))?;
    let mut parts = loc.trim().rsplitn(3, ':');
    let col = parts.next()?.parse().ok()?;
    let line = parts.next()?.parse().ok()?;
    Some((PathBuf::from(parts.next()?), line, col))
}

#[test]
fn every_corpus_file_gives_its_error_at_its_line() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let ran = expect::run_corpus(
        &dir,
        |_| true,
        |path| {
            let mut session = Session::new();
            match session.compile_file(path) {
                Ok(_) => Ok(()),
                Err(Error::Diagnostics { diagnostics, rendered }) => {
                    let found = diagnostics
                        .iter()
                        .map(|d| {
                            let (file, line, col) =
                                location(&session.render(std::slice::from_ref(d))).unwrap_or_default();
                            expect::Found {
                                code: d.code.clone(),
                                file,
                                line,
                                col,
                            }
                        })
                        .collect();
                    Err((found, rendered))
                }
                Err(e) => Err((Vec::new(), format!("not a diagnostic: {e}"))),
            }
        },
    );
    assert!(ran >= 60, "the corpus has only {ran} files");
}
