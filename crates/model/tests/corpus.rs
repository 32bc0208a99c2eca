//! The broken-model corpus through the front end alone: the files whose
//! expected error comes from later stages are left to the root package's
//! `tests/corpus.rs`, which runs every file through the whole pipeline.

#[path = "../../../tests/corpus/expect.rs"]
mod expect;

use kirchhoff_dae::FunctionRegistry;
use kirchhoff_model::Frontend;
use std::path::PathBuf;

#[test]
fn front_end_corpus_files_give_their_error_at_their_line() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/corpus");
    let ran = expect::run_corpus(
        &dir,
        |code| code.starts_with("model::") || code.starts_with("syntax::"),
        |path| {
            let mut fe = Frontend::new(FunctionRegistry::new());
            match fe.load_file(path) {
                Ok(_) => Ok(()),
                Err(diags) => {
                    let found = diags
                        .iter()
                        .map(|d| {
                            let (line, col) = fe.sources().line_col(d.span);
                            expect::Found {
                                code: d.code.clone(),
                                file: fe.sources().path(d.span.source).to_path_buf(),
                                line,
                                col,
                            }
                        })
                        .collect();
                    Err((found, kirchhoff_syntax::render_plain(&diags, fe.sources())))
                }
            }
        },
    );
    assert!(ran >= 30, "the corpus has only {ran} front-end files");
}
