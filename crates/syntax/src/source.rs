//! The source map: which file a [`Span`]'s source id stands for, and line and
//! column lookup.

use kirchhoff_dae::Span;
use std::path::{Path, PathBuf};

struct SourceFile {
    path: PathBuf,
    text: String,
    /// Byte offsets at which lines start (the first is 0).
    line_starts: Vec<usize>,
}

/// All sources a front end has read, indexed by the `source` field of a span.
#[derive(Default)]
pub struct SourceMap {
    files: Vec<SourceFile>,
}

impl SourceMap {
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers a source and returns its id (to put into spans).
    pub fn add(&mut self, path: PathBuf, text: String) -> u32 {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        self.files.push(SourceFile {
            path,
            text,
            line_starts,
        });
        (self.files.len() - 1) as u32
    }

    /// The path of a source; an empty path for unknown ids.
    pub fn path(&self, id: u32) -> &Path {
        self.files
            .get(id as usize)
            .map(|f| f.path.as_path())
            .unwrap_or(Path::new(""))
    }

    /// The text of a source; empty for unknown ids.
    pub fn text(&self, id: u32) -> &str {
        self.files.get(id as usize).map(|f| f.text.as_str()).unwrap_or("")
    }

    /// Number of sources.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// 1-based line and column (in characters) of the start of `span`;
    /// `(0, 0)` for dummy spans or unknown sources.
    pub fn line_col(&self, span: Span) -> (usize, usize) {
        let Some(f) = self.files.get(span.source as usize) else {
            return (0, 0);
        };
        let pos = (span.start as usize).min(f.text.len());
        let line = match f.line_starts.binary_search(&pos) {
            Ok(i) => i,
            Err(i) => i - 1,
        };
        let start = f.line_starts[line];
        let col = f.text.get(start..pos).map(|s| s.chars().count()).unwrap_or(pos - start);
        (line + 1, col + 1)
    }

    /// The byte range of a 0-based line, without the line break.
    pub(crate) fn line_range(&self, id: u32, line: usize) -> Option<std::ops::Range<usize>> {
        let f = self.files.get(id as usize)?;
        let start = *f.line_starts.get(line)?;
        let end = f.line_starts.get(line + 1).copied().unwrap_or(f.text.len());
        Some(start..end)
    }

    pub(crate) fn line_index(&self, id: u32, byte: usize) -> Option<usize> {
        let f = self.files.get(id as usize)?;
        Some(match f.line_starts.binary_search(&byte) {
            Ok(i) => i,
            Err(i) => i - 1,
        })
    }
}
