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
use kirchhoff_syntax::{codes as syntax_codes, SourceMap};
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
        let syntax_failed = diags.iter().any(|d| {
            [
                syntax_codes::TOML,
                syntax_codes::MISSING_VERSION,
                syntax_codes::UNSUPPORTED_VERSION,
            ]
            .contains(&d.code.as_str())
        });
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

    /// Checks every component a library file defines, each in isolation: one instance with
    /// its ports unconnected and placeholder values (1) for parameters without a default,
    /// through name resolution, unit checks and the local balance of flattening. The count of
    /// the whole (which fails for almost any lone component, its potentials being set by
    /// connections) is not checked. Errors are those located in the library's files.
    pub fn check_library(&mut self, path: &Path) -> Result<LibraryCheck, Vec<Diagnostic>> {
        self.warnings.clear();
        let idx = self
            .cache
            .load(&mut self.sources, path)
            .map_err(|e| vec![Diagnostic::error(codes::FILE_NOT_FOUND, e, Span::DUMMY)])?;
        let file = &self.cache.files[idx];
        if file.diags.iter().any(|d| d.is_error()) {
            return Err(file.diags.clone());
        }
        let n_connectors = file.ast.connectors.len();
        let comps: Vec<(String, Span, bool)> = file
            .ast
            .components
            .iter()
            .filter_map(|c| c.name.as_ref().map(|n| (n.name.clone(), c.span, c.partial)))
            .collect();
        if file.ast.system.is_some() {
            return Err(vec![Diagnostic::error(
                codes::NOT_A_LIBRARY,
                "this file has a [system]; `check` of a library takes a file of connectors and components",
                file.ast.system.as_ref().map_or(Span::DUMMY, |s| s.span),
            )
            .with_help(
                "run `kirchhoff check` on it as a system, or move the [system] into its own file",
            )]);
        }
        let file_name = path
            .file_name()
            .map(|f| f.to_string_lossy().to_string())
            .unwrap_or_default();
        let mut errors = Vec::new();
        let mut warnings = Vec::new();
        let mut components = Vec::new();
        for (name, span, partial) in comps {
            if partial {
                // A partial base is checked through the components that extend it.
                components.push(ComponentCheck {
                    name,
                    placeholders: Vec::new(),
                    counts: None,
                    ok: true,
                    partial: true,
                });
                continue;
            }
            let placeholders = self.params_without_default(&name);
            let mut inst = format!("{{ type = {} ", toml_string(&name));
            for p in &placeholders {
                inst += &format!(", {} = 1.0", toml_key(p));
            }
            inst += "}";
            let text = format!(
                "[kirchhoff]\nversion = 1\nuses = [{}]\n\n[system]\nname = \"check\"\ninstances.c = {inst}\n",
                toml_string(&file_name)
            );
            // A virtual system beside the library, so `uses` resolves to the same cached file.
            let virtual_path = path.with_file_name(format!("<check {name}>.toml"));
            let virtual_id = self.sources.len() as u32;
            let result = self.load_str(&virtual_path, &text);
            let (diags, flat) = match result {
                Ok(dae) => (std::mem::take(&mut self.warnings), Some(dae.balance())),
                Err(d) => {
                    let mut d = d;
                    d.append(&mut self.warnings);
                    (d, None)
                }
            };
            let mut own_errors = 0;
            let mut instantiation = Vec::new();
            for mut d in diags {
                if d.code == codes::GLOBAL_BALANCE {
                    continue;
                }
                // The generated system is not the user's file: no note may point into it, and
                // labels there are dropped.
                d.notes.retain(|n| !n.starts_with("while instantiating `c`"));
                d.labels.retain(|l| l.span.source != virtual_id);
                if d.span.source == virtual_id {
                    // Only reachable if the placeholders themselves are refused.
                    if d.is_error() {
                        instantiation.push(d.message.clone());
                    }
                    continue;
                }
                if d.is_error() {
                    own_errors += 1;
                    errors.push(d);
                } else {
                    warnings.push(d);
                }
            }
            if own_errors == 0 && !instantiation.is_empty() {
                own_errors += 1;
                errors.push(
                    Diagnostic::error(
                        codes::NOT_A_LIBRARY,
                        format!(
                            "component `{name}` cannot be instantiated alone: {}",
                            instantiation.join("; ")
                        ),
                        span,
                    )
                    .with_help("give its parameters defaults, so a lone instance can be checked"),
                );
            }
            components.push(ComponentCheck {
                name,
                placeholders,
                counts: flat,
                ok: own_errors == 0,
                partial: false,
            });
        }
        // Diagnostics of a type used by several components are reported once.
        dedup(&mut errors);
        dedup(&mut warnings);
        self.warnings = warnings;
        if errors.is_empty() {
            Ok(LibraryCheck {
                n_connectors,
                components,
            })
        } else {
            Err(errors)
        }
    }

    /// Parameters of a component (and of what it extends) that have no default.
    fn params_without_default(&self, name: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut todo = vec![name.to_string()];
        let mut seen = std::collections::HashSet::new();
        while let Some(n) = todo.pop() {
            if !seen.insert(n.clone()) {
                continue;
            }
            let Some(c) = self
                .cache
                .files
                .iter()
                .flat_map(|f| &f.ast.components)
                .find(|c| c.name.as_ref().is_some_and(|i| i.name == n))
            else {
                continue;
            };
            for p in &c.parameters {
                if p.default.is_none() && !out.contains(&p.name.name) {
                    out.push(p.name.name.clone());
                }
            }
            todo.extend(c.extends.iter().map(|e| e.name.clone()));
        }
        out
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

/// What [`Frontend::check_library`] found in a library file without errors.
#[derive(Clone, Debug, PartialEq)]
pub struct LibraryCheck {
    pub n_connectors: usize,
    pub components: Vec<ComponentCheck>,
}

/// One component of a checked library.
#[derive(Clone, Debug, PartialEq)]
pub struct ComponentCheck {
    pub name: String,
    /// Parameters without a default, given the placeholder value 1 for the check.
    pub placeholders: Vec<String>,
    /// Flat equations and unknowns of a lone instance, when it flattened as a whole.
    pub counts: Option<(usize, usize)>,
    /// No error is located in this component (its own or its types').
    pub ok: bool,
    /// A partial base: not checked alone, only through what extends it.
    pub partial: bool,
}

fn toml_string(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

fn toml_key(s: &str) -> String {
    if s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') && !s.is_empty() {
        s.to_string()
    } else {
        toml_string(s)
    }
}

fn dedup(diags: &mut Vec<Diagnostic>) {
    let mut seen = std::collections::HashSet::new();
    diags.retain(|d| seen.insert((d.code.clone(), d.span, d.message.clone())));
}

/// Keeps errors to return, moves warnings aside.
fn split(diags: Vec<Diagnostic>, warnings: &mut Vec<Diagnostic>) -> Vec<Diagnostic> {
    let (errors, warns): (Vec<_>, Vec<_>) = diags.into_iter().partition(|d| d.is_error());
    *warnings = warns;
    errors
}
