//! Kirchhoff front end, second half: resolves names across component
//! libraries, merges `extends`, checks units, instantiates the component tree
//! and flattens connections into a [`kirchhoff_dae::FlatDae`].
//!
//! Component types are compiled once (names resolved, dimensions checked,
//! equations turned into templates); instances only substitute, so
//! flattening is linear in the size of the model.
//!
//! ```no_run
//! use kirchhoff_model::Frontend;
//! let mut fe = Frontend::new(kirchhoff_dae::FunctionRegistry::new());
//! match fe.load_file(std::path::Path::new("systems/examples/two_masses.toml")) {
//!     Ok(dae) => println!("{dae}"),
//!     Err(diags) => eprintln!("{}", kirchhoff_syntax::render(&diags, fe.sources(), false)),
//! }
//! ```

// Diagnostics are large, but they are the error path and carry spans,
// notes and help that callers want; boxing them would only add noise.
#![allow(clippy::result_large_err)]

pub mod codes;
pub mod csv;
mod flatten;
mod library;
mod types;

use kirchhoff_dae::{Diagnostic, FlatDae, FunctionRegistry, Span};
use kirchhoff_syntax::SourceMap;
use library::{FileCache, Library};
use std::path::Path;

/// The front end: a source map, the external functions equations may call,
/// and a cache of parsed library files (shared across loads).
pub struct Frontend {
    sources: SourceMap,
    registry: FunctionRegistry,
    cache: FileCache,
    warnings: Vec<Diagnostic>,
}

impl Frontend {
    pub fn new(registry: FunctionRegistry) -> Self {
        Frontend {
            sources: SourceMap::new(),
            registry,
            cache: FileCache::default(),
            warnings: Vec::new(),
        }
    }

    /// Loads a system file from disk and flattens it.
    pub fn load_file(&mut self, path: &Path) -> Result<FlatDae, Vec<Diagnostic>> {
        match std::fs::read_to_string(path) {
            Ok(text) => self.load_str(path, &text),
            Err(e) => Err(vec![Diagnostic::error(
                codes::FILE_NOT_FOUND,
                format!("cannot read `{}`: {e}", path.display()),
                Span::DUMMY,
            )]),
        }
    }

    /// Flattens a system given as text. `uses` paths are resolved relative to
    /// the directory of `virtual_path` on disk.
    pub fn load_str(&mut self, virtual_path: &Path, text: &str) -> Result<FlatDae, Vec<Diagnostic>> {
        self.warnings.clear();
        let root = self.cache.add_text(&mut self.sources, virtual_path, text);
        let mut diags = Vec::new();
        let lib = Library::collect(&mut self.cache, &mut self.sources, root, &mut diags);
        let syntax_failed = diags
            .iter()
            .any(|d| d.code == "syntax::E001" || d.code == "syntax::E005" || d.code == "syntax::E006");
        let Some(system) = self.cache.files[root].ast.system.as_ref() else {
            if !syntax_failed {
                diags.push(
                    Diagnostic::error(
                        codes::NO_SYSTEM,
                        "this file has no [system]",
                        Span::new(self.cache.files[root].ast.source, 0, 0),
                    )
                    .with_help("a system file has a [system] table with instances and connections"),
                );
            }
            return Err(split(diags, &mut self.warnings));
        };
        if syntax_failed {
            return Err(split(diags, &mut self.warnings));
        }
        let mut env = types::Env::new(&self.cache, &lib, &self.registry);
        let root_ty = env.system(system, &mut diags);
        let type_errors = diags.iter().any(|d| d.is_error());
        let name = env.types[root_ty].name.clone();
        let fl = flatten::Flattener::new(&env.types, &self.sources, name);
        let (dae, more) = fl.run(root_ty, type_errors);
        diags.extend(more);
        if diags.iter().any(|d| d.is_error()) {
            Err(split(diags, &mut self.warnings))
        } else {
            self.warnings = diags;
            Ok(dae)
        }
    }

    /// Every source read so far, for rendering diagnostics.
    pub fn sources(&self) -> &SourceMap {
        &self.sources
    }

    /// Warnings of the last load.
    pub fn warnings(&self) -> &[Diagnostic] {
        &self.warnings
    }
}

/// Keeps errors to return, moves warnings aside.
fn split(diags: Vec<Diagnostic>, warnings: &mut Vec<Diagnostic>) -> Vec<Diagnostic> {
    let (errors, warns): (Vec<_>, Vec<_>) = diags.into_iter().partition(|d| d.is_error());
    *warnings = warns;
    errors
}
