//! Loading files: `uses` resolution (with cycle detection), the global
//! namespace of connectors and components, and `extends` merging.

use crate::codes;
use kirchhoff_dae::{Diagnostic, Span};
use kirchhoff_syntax::doc::{ComponentAst, ConnectorAst, FileAst, Sp};
use kirchhoff_syntax::{parse_file, SourceMap};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A parsed file and where it lives.
pub(crate) struct LoadedFile {
    pub path: PathBuf,
    pub ast: FileAst,
    /// Syntax diagnostics of this file (reported every time it is used).
    pub diags: Vec<Diagnostic>,
}

/// Parsed files, cached across loads by path.
#[derive(Default)]
pub(crate) struct FileCache {
    pub files: Vec<LoadedFile>,
    by_path: HashMap<PathBuf, usize>,
}

fn normalize(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| {
        let mut out = PathBuf::new();
        for c in p.components() {
            match c {
                std::path::Component::ParentDir => {
                    if !out.pop() {
                        out.push("..");
                    }
                }
                std::path::Component::CurDir => {}
                c => out.push(c),
            }
        }
        out
    })
}

impl FileCache {
    /// Adds (or replaces) a file given as text.
    pub fn add_text(&mut self, sources: &mut SourceMap, path: &Path, text: &str) -> usize {
        let id = sources.add(path.to_path_buf(), text.to_string());
        let (ast, diags) = parse_file(id, text);
        self.files.push(LoadedFile {
            path: path.to_path_buf(),
            ast,
            diags,
        });
        let idx = self.files.len() - 1;
        self.by_path.insert(normalize(path), idx);
        idx
    }

    /// Reads a file from disk unless already cached.
    pub fn load(&mut self, sources: &mut SourceMap, path: &Path) -> Result<usize, String> {
        let key = normalize(path);
        if let Some(&i) = self.by_path.get(&key) {
            return Ok(i);
        }
        let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
        Ok(self.add_text(sources, path, &text))
    }
}

/// Where a component or connector is defined.
#[derive(Clone, Copy, Debug)]
pub(crate) struct DefRef {
    pub file: usize,
    pub index: usize,
}

/// The files reachable from one system file, and their names.
pub(crate) struct Library {
    /// Files in load order; the root first.
    pub files: Vec<usize>,
    pub connectors: HashMap<String, DefRef>,
    pub components: HashMap<String, DefRef>,
}

impl Library {
    /// Follows `uses` from `root`, reporting missing files and cycles.
    pub fn collect(
        cache: &mut FileCache,
        sources: &mut SourceMap,
        root: usize,
        diags: &mut Vec<Diagnostic>,
    ) -> Library {
        let mut lib = Library {
            files: Vec::new(),
            connectors: HashMap::new(),
            components: HashMap::new(),
        };
        let mut state: HashMap<usize, u8> = HashMap::new();
        visit(cache, sources, root, &mut state, &mut Vec::new(), &mut lib.files, diags);
        for &f in &lib.files {
            diags.extend(cache.files[f].diags.iter().cloned());
        }
        for &f in &lib.files {
            let ast = &cache.files[f].ast;
            for (i, c) in ast.connectors.iter().enumerate() {
                register(
                    &mut lib.connectors,
                    &c.name.name,
                    c.name.span,
                    DefRef { file: f, index: i },
                    cache,
                    diags,
                    |d| cache.files[d.file].ast.connectors[d.index].name.span,
                );
            }
            for (i, c) in ast.components.iter().enumerate() {
                let Some(name) = &c.name else { continue };
                register(
                    &mut lib.components,
                    &name.name,
                    name.span,
                    DefRef { file: f, index: i },
                    cache,
                    diags,
                    |d| cache.files[d.file].ast.components[d.index].span,
                );
            }
        }
        lib
    }

    pub fn connector<'a>(&self, cache: &'a FileCache, name: &str) -> Option<&'a ConnectorAst> {
        self.connectors
            .get(name)
            .map(|d| &cache.files[d.file].ast.connectors[d.index])
    }

    pub fn component<'a>(&self, cache: &'a FileCache, name: &str) -> Option<&'a ComponentAst> {
        self.components
            .get(name)
            .map(|d| &cache.files[d.file].ast.components[d.index])
    }
}

fn register(
    map: &mut HashMap<String, DefRef>,
    name: &str,
    span: Span,
    d: DefRef,
    cache: &FileCache,
    diags: &mut Vec<Diagnostic>,
    span_of: impl Fn(DefRef) -> Span,
) {
    let _ = cache;
    if let Some(prev) = map.get(name) {
        diags.push(
            Diagnostic::error(codes::DUPLICATE, format!("`{name}` is defined twice"), span)
                .with_label(span_of(*prev), "first defined here"),
        );
    } else {
        map.insert(name.to_string(), d);
    }
}

fn visit(
    cache: &mut FileCache,
    sources: &mut SourceMap,
    f: usize,
    state: &mut HashMap<usize, u8>,
    stack: &mut Vec<usize>,
    order: &mut Vec<usize>,
    diags: &mut Vec<Diagnostic>,
) {
    state.insert(f, 1);
    stack.push(f);
    order.push(f);
    let uses: Vec<Sp<String>> = cache.files[f].ast.uses.clone();
    let dir = cache.files[f].path.parent().map(Path::to_path_buf).unwrap_or_default();
    for u in uses {
        let p = dir.join(&u.value);
        match cache.load(sources, &p) {
            Ok(g) => match state.get(&g) {
                Some(1) => {
                    let chain: Vec<String> = stack
                        .iter()
                        .skip_while(|&&x| x != g)
                        .chain(std::iter::once(&g))
                        .map(|&x| cache.files[x].path.display().to_string())
                        .collect();
                    diags.push(
                        Diagnostic::error(
                            codes::USE_CYCLE,
                            format!("`uses` cycle: {}", chain.join(" -> ")),
                            u.span,
                        )
                        .with_help("libraries must form a tree or a DAG; move shared items into a third file"),
                    );
                }
                Some(_) => {}
                None => visit(cache, sources, g, state, stack, order, diags),
            },
            Err(e) => diags.push(Diagnostic::error(
                codes::FILE_NOT_FOUND,
                format!("cannot read `{}`: {e}", p.display()),
                u.span,
            )),
        }
    }
    stack.pop();
    state.insert(f, 2);
}
