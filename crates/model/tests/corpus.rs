//! The broken-model corpus: every file in `tests/corpus/` names the error it
//! must produce in a header `# expect: <code> line <n> [col <c>] [file <path>]`.

use kirchhoff_dae::FunctionRegistry;
use kirchhoff_model::Frontend;
use std::path::{Path, PathBuf};

struct Expect {
    code: String,
    line: usize,
    col: Option<usize>,
    file: Option<String>,
}

fn parse_header(text: &str) -> Option<Expect> {
    let line = text.lines().find(|l| l.starts_with("# expect:"))?;
    let words: Vec<&str> = line["# expect:".len()..].split_whitespace().collect();
    let mut e = Expect {
        code: words.first()?.to_string(),
        line: 0,
        col: None,
        file: None,
    };
    let mut i = 1;
    while i + 1 < words.len() {
        match words[i] {
            "line" => e.line = words[i + 1].parse().ok()?,
            "col" => e.col = Some(words[i + 1].parse().ok()?),
            "file" => e.file = Some(words[i + 1].to_string()),
            _ => return None,
        }
        i += 2;
    }
    Some(e)
}

pub fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/corpus")
}

/// Checks one corpus file; returns a description of what went wrong.
fn check(path: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let exp = parse_header(&text).ok_or("no valid `# expect:` header")?;
    let mut fe = Frontend::new(FunctionRegistry::new());
    let diags = match fe.load_file(path) {
        Ok(_) => return Err("the model loaded without errors".into()),
        Err(d) => d,
    };
    let rendered = kirchhoff_syntax::render_plain(&diags, fe.sources());
    let Some(d) = diags.iter().find(|d| d.code == exp.code) else {
        return Err(format!("expected {}, got:\n{rendered}", exp.code));
    };
    let (line, col) = fe.sources().line_col(d.span);
    let file = fe.sources().path(d.span.source).to_path_buf();
    let want_file = match &exp.file {
        Some(f) => path.parent().unwrap().join(f),
        None => path.to_path_buf(),
    };
    let same_file = std::fs::canonicalize(&file).ok() == std::fs::canonicalize(&want_file).ok();
    if !same_file || line != exp.line || exp.col.is_some_and(|c| c != col) {
        return Err(format!(
            "{} at {}:{line}:{col}, expected line {} col {:?}:\n{rendered}",
            exp.code,
            file.display(),
            exp.line,
            exp.col
        ));
    }
    Ok(())
}

#[test]
fn every_corpus_file_gives_its_error_at_its_line() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(corpus_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 30, "the corpus has only {} files", files.len());
    let mut failures = Vec::new();
    for f in &files {
        if let Err(e) = check(f) {
            failures.push(format!("{}: {e}", f.file_name().unwrap().to_string_lossy()));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} corpus files failed:\n\n{}",
        failures.len(),
        files.len(),
        failures.join("\n\n")
    );
}
