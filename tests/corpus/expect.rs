//! Shared by the corpus tests of `kirchhoff-model` (front end only) and of the
//! root package (the whole pipeline): every file in `tests/corpus/` names the
//! error it must produce in a header `# expect: <code> line <n> [col <c>] [file <path>]`.

use std::path::{Path, PathBuf};

pub struct Expect {
    pub code: String,
    pub line: usize,
    pub col: Option<usize>,
    pub file: Option<String>,
}

pub fn parse_header(text: &str) -> Option<Expect> {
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
    (e.line > 0 && i == words.len()).then_some(e)
}

/// One diagnostic as a loader reports it.
pub struct Found {
    pub code: String,
    pub file: PathBuf,
    pub line: usize,
    pub col: usize,
}

/// What loading a corpus file gave: `Ok` if it compiled, otherwise the
/// diagnostics and their rendering (shown when a check fails).
pub type Outcome = Result<(), (Vec<Found>, String)>;

/// Checks one corpus file; returns a description of what went wrong.
fn check(path: &Path, exp: &Expect, outcome: Outcome) -> Result<(), String> {
    let (found, rendered) = match outcome {
        Ok(()) => return Err("the model compiled without errors".into()),
        Err(f) => f,
    };
    let want_file = match &exp.file {
        Some(f) => path.parent().unwrap().join(f),
        None => path.to_path_buf(),
    };
    let want_file = std::fs::canonicalize(&want_file).map_err(|e| format!("{}: {e}", want_file.display()))?;
    let mut same_code = found.iter().filter(|f| f.code == exp.code).peekable();
    if same_code.peek().is_none() {
        return Err(format!("expected {}, got:\n{rendered}", exp.code));
    }
    let mut places = Vec::new();
    for f in same_code {
        let same_file = std::fs::canonicalize(&f.file).ok().as_ref() == Some(&want_file);
        if same_file && f.line == exp.line && exp.col.is_none_or(|c| c == f.col) {
            return Ok(());
        }
        places.push(format!("{}:{}:{}", f.file.display(), f.line, f.col));
    }
    Err(format!(
        "{} at {}, expected line {} col {:?}:\n{rendered}",
        exp.code,
        places.join(", "),
        exp.line,
        exp.col
    ))
}

/// Runs every corpus file whose expected code satisfies `wanted` through
/// `load` and panics with all failures at once; returns how many files ran.
#[allow(dead_code)]
pub fn run_corpus(dir: &Path, wanted: impl Fn(&str) -> bool, load: impl FnMut(&Path) -> Outcome) -> usize {
    run_corpus_rendered(dir, wanted, load).0
}

/// Like [`run_corpus`], and also returns the transcript of every rendered
/// diagnostic (file name, then its rendering), for a snapshot a person reviews.
pub fn run_corpus_rendered(
    dir: &Path,
    wanted: impl Fn(&str) -> bool,
    mut load: impl FnMut(&Path) -> Outcome,
) -> (usize, String) {
    let mut transcript = String::new();
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let mut failures = Vec::new();
    let mut ran = 0;
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(f).unwrap();
        let Some(exp) = parse_header(&text) else {
            failures.push(format!("{name}: no valid `# expect:` header"));
            continue;
        };
        if !wanted(&exp.code) {
            continue;
        }
        ran += 1;
        let outcome = load(f);
        if let Err((_, rendered)) = &outcome {
            transcript += &format!("── {name}\n{}\n", rendered.trim_end());
        }
        if let Err(e) = check(f, &exp, outcome) {
            failures.push(format!("{name}: {e}"));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} corpus files failed:\n\n{}",
        failures.len(),
        ran,
        failures.join("\n\n")
    );
    (ran, transcript)
}
