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

/// A transcript with the machine's checkout path removed, so snapshots are the same everywhere.
fn relative(transcript: &str) -> String {
    transcript.replace(concat!(env!("CARGO_MANIFEST_DIR"), "/"), "")
}

/// What a facade call on a corpus file gave, each diagnostic located as a user sees it
/// rendered alone.
fn outcome(session: &Session, r: Result<(), Error>) -> expect::Outcome {
    match r {
        Ok(()) => Ok(()),
        Err(Error::Diagnostics { diagnostics, rendered }) => {
            let found = diagnostics
                .iter()
                .map(|d| {
                    let (file, line, col) = location(&session.render(std::slice::from_ref(d))).unwrap_or_default();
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
}

#[test]
fn every_corpus_file_gives_its_error_at_its_line() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
    let (ran, transcript) = expect::run_corpus_rendered(
        &dir,
        |_| true,
        |path| {
            let mut session = Session::new();
            let r = session.compile_file(path).map(|_| ());
            outcome(&session, r)
        },
    );
    assert!(ran >= 60, "the corpus has only {ran} files");
    // The rendered messages (code, place, notes, help), so a hint that regresses shows in review.
    insta::assert_snapshot!("corpus_models_rendered", relative(&transcript));
}

/// The broken library files (`tests/corpus/libraries/`) through `check` of a library: every
/// component alone, each file with its code and line.
#[test]
fn every_broken_library_gives_its_error_at_its_line() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus/libraries");
    let (ran, transcript) = expect::run_corpus_rendered(
        &dir,
        |_| true,
        |path| {
            let mut session = Session::new();
            let r = session.check_library(path).map(|_| ());
            outcome(&session, r)
        },
    );
    assert!(ran >= 8, "the library corpus has only {ran} files");
    insta::assert_snapshot!("corpus_libraries_rendered", relative(&transcript));
}

/// Every shipped library passes `check`: each component alone is locally balanced and its
/// units are consistent.
#[test]
fn every_shipped_library_passes_check() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("components");
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in [root.clone(), root.join("examples")] {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "toml") {
                files.push(e.path());
            }
        }
    }
    files.sort();
    let mut summary = String::new();
    for f in &files {
        let mut session = Session::new();
        let c = session
            .check_library(f)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(c.components.iter().all(|k| k.ok), "{}: {c:?}", f.display());
        let partial = c.components.iter().filter(|k| k.partial).count();
        summary += &format!(
            "{}: components {} ({partial} partial), connectors {}\n",
            f.strip_prefix(&root).unwrap().display(),
            c.components.len(),
            c.n_connectors
        );
    }
    assert!(files.len() >= 10, "{files:?}");
    insta::assert_snapshot!("shipped_libraries_checked", summary);
}

/// The broken experiment files (`tests/corpus/experiments/`), each with its code and line.
#[test]
fn every_broken_experiment_gives_its_error_at_its_line() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus/experiments");
    let (ran, transcript) = expect::run_corpus_rendered(
        &dir,
        |_| true,
        |path| {
            let text = std::fs::read_to_string(path).expect("readable");
            let mut sources = kirchhoff::syntax::SourceMap::new();
            let id = sources.add(path.to_path_buf(), text.clone());
            // The included files are read as `kirchhoff check` reads them.
            let parsed = match kirchhoff::load_includes(path, id, &text, &mut sources, false) {
                Ok(includes) => {
                    let with: Vec<(u32, &str)> = includes.iter().map(|(i, _, t)| (*i, t.as_str())).collect();
                    kirchhoff::experiment::parse_experiment_with(id, &text, &with)
                }
                Err(kirchhoff::Error::Diagnostics { diagnostics, .. }) => Err(diagnostics),
                Err(e) => panic!("{e}"),
            };
            match parsed {
                Ok(_) => Ok(()),
                Err(diagnostics) => {
                    let found = diagnostics
                        .iter()
                        .map(|d| {
                            let (line, col) = sources.line_col(d.span);
                            expect::Found {
                                code: d.code.clone(),
                                // A diagnostic in an included file is at that file.
                                file: if (d.span.source as usize) < sources.len() {
                                    sources.path(d.span.source).to_path_buf()
                                } else {
                                    path.to_path_buf()
                                },
                                line,
                                col,
                            }
                        })
                        .collect();
                    Err((found, kirchhoff::syntax::render(&diagnostics, &sources, false)))
                }
            }
        },
    );
    assert!(ran >= 14, "the experiment corpus has only {ran} files");
    insta::assert_snapshot!("corpus_experiments_rendered", relative(&transcript));
}

/// Experiment files whose `[model]` bindings do not fit their system (`tests/corpus/bindings/`):
/// every unresolved name at its place in the file, with a close name where there is one.
#[test]
fn every_broken_binding_gives_its_error_at_its_place() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus/bindings");
    let (ran, transcript) = expect::run_corpus_rendered(
        &dir,
        |_| true,
        |path| {
            let mut session = Session::new();
            match session.check_experiment(path) {
                Ok(_) => Ok(()),
                Err(Error::Diagnostics { diagnostics, rendered }) => {
                    // One `┌─ path:line:col` header per diagnostic, in order.
                    let places: Vec<&str> = rendered.lines().filter(|l| l.trim_start().starts_with("┌─ ")).collect();
                    let found = diagnostics
                        .iter()
                        .zip(places)
                        .map(|(d, l)| {
                            let (file, line, col) = location(l).unwrap_or_default();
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
    assert!(ran >= 5, "the binding corpus has only {ran} files");
    insta::assert_snapshot!("corpus_bindings_rendered", relative(&transcript));
}

/// Every code of the form `stage::Ennn` or `stage::Wnnn` in the libraries' and the CLI's source
/// is listed in `docs/language.md`, so a new code cannot ship undocumented.
#[test]
fn every_code_in_the_source_is_documented() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let docs = std::fs::read_to_string(root.join("docs/language.md")).expect("docs/language.md");
    let mut missing = std::collections::BTreeSet::new();
    let mut seen = 0;
    for p in source_files(&root) {
        let text = std::fs::read_to_string(&p).expect("readable");
        for code in codes_in(&text) {
            seen += 1;
            if !docs.contains(&format!("`{code}`")) {
                missing.insert(format!("{code} ({})", p.strip_prefix(&root).unwrap().display()));
            }
        }
    }
    assert!(seen > 100, "only {seen} codes found: the scan is broken");
    assert!(missing.is_empty(), "codes missing from docs/language.md: {missing:#?}");
}

/// Every code is a constant of its crate's `codes.rs` (`src/codes.rs` of a crate, where it is
/// documented) and defined exactly once across the workspace, so a code cannot drift between
/// the places that raise it and the places that match on it. Outside the `codes.rs` modules the
/// libraries' and the CLI's source may name a code only in comments and doc comments, which
/// explain codes rather than raise them; the tests under `tests/` are not scanned, because they
/// spell codes out on purpose to pin their stable values.
#[test]
fn every_code_is_defined_once_in_a_codes_module() {
    // The comment stripper is what lets comments name codes, so it is checked first.
    let sample = "// \"a::E001\"\nlet s = \"b::E002 // c::E003\"; /* /* d::E004 */ */ let q = '\"'; // e::E005\n";
    assert_eq!(codes_in(&without_comments(sample)), ["b::E002", "c::E003"]);

    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut defined = std::collections::BTreeMap::<String, Vec<String>>::new();
    let mut stray = std::collections::BTreeSet::new();
    for p in source_files(&root) {
        let text = std::fs::read_to_string(&p).expect("readable");
        let rel = p.strip_prefix(&root).unwrap().display().to_string();
        let is_codes_module = p.file_name().is_some_and(|n| n == "codes.rs")
            && p.parent().and_then(|d| d.file_name()).is_some_and(|n| n == "src");
        for code in codes_in(&without_comments(&text)) {
            if is_codes_module {
                defined.entry(code).or_default().push(rel.clone());
            } else {
                stray.insert(format!("{code} ({rel})"));
            }
        }
    }
    assert!(
        defined.len() > 100,
        "only {} codes defined: the scan is broken",
        defined.len()
    );
    assert!(
        stray.is_empty(),
        "codes written outside a crate's codes.rs (use its constant): {stray:#?}"
    );
    let twice: Vec<_> = defined.iter().filter(|(_, places)| places.len() > 1).collect();
    assert!(twice.is_empty(), "codes defined more than once: {twice:#?}");
}

/// The `.rs` files under `src/` of the root package and of every crate in `crates/` and `solvers/`.
fn source_files(root: &std::path::Path) -> Vec<PathBuf> {
    let mut dirs = vec![root.join("src")];
    for group in ["crates", "solvers"] {
        for e in std::fs::read_dir(root.join(group)).expect("readable").flatten() {
            dirs.push(e.path().join("src"));
        }
    }
    let mut files = Vec::new();
    while let Some(d) = dirs.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

/// Rust source with its comments (line, block and doc comments) blanked out, strings and
/// everything else kept. A small lexer rather than a line filter, because a `//` inside a
/// string or a `"` inside a character literal must not start or end anything.
fn without_comments(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let ident = |k: usize| c[k].is_alphanumeric() || c[k] == '_';
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < c.len() {
        let next = c.get(i + 1).copied();
        if c[i] == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && next == Some('*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    // Newlines stay, so nothing after the comment moves to another line.
                    out.push(if c[i] == '\n' { '\n' } else { ' ' });
                    i += 1;
                }
            }
        } else if c[i] == 'r' && (i == 0 || !ident(i - 1) || (c[i - 1] == 'b' && (i < 2 || !ident(i - 2)))) && {
            let mut k = i + 1;
            while c.get(k) == Some(&'#') {
                k += 1;
            }
            c.get(k) == Some(&'"')
        } {
            // A raw string: it ends at a `"` followed by as many `#` as it opened with.
            let mut k = i + 1;
            while c[k] == '#' {
                k += 1;
            }
            let hashes = k - i - 1;
            let mut end = k + 1;
            while end < c.len() && !(c[end] == '"' && (1..=hashes).all(|h| c.get(end + h) == Some(&'#'))) {
                end += 1;
            }
            let end = (end + 1 + hashes).min(c.len());
            out.extend(&c[i..end]);
            i = end;
        } else if c[i] == '"' {
            let mut k = i + 1;
            while k < c.len() && c[k] != '"' {
                k += if c[k] == '\\' { 2 } else { 1 };
            }
            let end = (k + 1).min(c.len());
            out.extend(&c[i..end]);
            i = end;
        } else if c[i] == '\'' && (next == Some('\\') || c.get(i + 2) == Some(&'\'')) {
            // A character literal (a lone `'` is a lifetime and falls through); an escaped
            // character is skipped, so `'\''` ends at its last quote.
            let mut k = if next == Some('\\') { i + 3 } else { i + 2 };
            while k < c.len() && c[k] != '\'' {
                k += 1;
            }
            let end = (k + 1).min(c.len());
            out.extend(&c[i..end]);
            i = end;
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

/// The `stage::Ennn`/`stage::Wnnn` strings in a text.
fn codes_in(text: &str) -> Vec<String> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while let Some(k) = text[i..].find("::") {
        let at = i + k;
        let mut s = at;
        while s > 0 && (b[s - 1].is_ascii_lowercase() || b[s - 1] == b'_') {
            s -= 1;
        }
        let rest = &b[at + 2..];
        let is_code = rest.len() >= 4
            && (rest[0] == b'E' || rest[0] == b'W')
            && rest[1..4].iter().all(u8::is_ascii_digit)
            && rest.get(4).is_none_or(|c| !c.is_ascii_alphanumeric());
        if s < at && is_code && (s == 0 || !(b[s - 1].is_ascii_alphanumeric())) {
            out.push(text[s..at + 6].to_string());
        }
        i = at + 2;
    }
    out
}
