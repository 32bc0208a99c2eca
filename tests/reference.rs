//! The committed library reference `docs/components.md` must equal the one
//! generated from `components/*.toml` now, so that it never drifts.

use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The library files in the order a shell expands `components/*.toml`.
fn library_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("components"))
        .expect("components/ exists")
        .map(|e| e.expect("readable directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

fn generated() -> String {
    let registry = kirchhoff::media::registry();
    match kirchhoff::library_reference_files(&library_files(), &registry) {
        Ok(text) => text,
        Err(e) => panic!("the libraries must parse:\n{e}"),
    }
}

#[test]
fn committed_reference_is_up_to_date() {
    let fresh = generated();
    let committed = std::fs::read_to_string(root().join("docs/components.md")).unwrap_or_default();
    if committed != fresh {
        let line = committed
            .lines()
            .zip(fresh.lines())
            .position(|(a, b)| a != b)
            .map(|i| i + 1)
            .unwrap_or(committed.lines().count().min(fresh.lines().count()) + 1);
        panic!(
            "docs/components.md is out of date (first difference at line {line}); \
             run `cargo run -- doc components/*.toml -o docs/components.md` and commit it"
        );
    }
}

#[test]
fn reference_lists_every_declaration_and_function() {
    let text = generated();
    for path in library_files() {
        let src = std::fs::read_to_string(&path).unwrap();
        let (ast, diags) = kirchhoff::syntax::parse_file(0, &src);
        assert!(diags.is_empty(), "{}: {diags:?}", path.display());
        for c in &ast.connectors {
            assert!(
                text.contains(&format!("### `{}`\n", c.name.name)),
                "connector {}",
                c.name.name
            );
        }
        for c in &ast.components {
            let name = &c.name.as_ref().unwrap().name;
            assert!(text.contains(&format!("### `{name}`\n")), "component {name}");
            // Every equation appears verbatim (its first line, for multi-line ones).
            for e in &c.equations {
                let eq = src[e.span.start as usize..e.span.end as usize]
                    .lines()
                    .next()
                    .unwrap()
                    .trim();
                assert!(text.contains(eq), "{name}: equation `{eq}` missing");
            }
        }
    }
    for f in kirchhoff::media::registry().iter() {
        assert!(text.contains(&format!("| `{}` |", f.name())), "function {}", f.name());
    }
}

#[test]
fn parse_errors_are_reported_not_rendered() {
    let files = vec![(
        "bad.toml".to_string(),
        "[kirchhoff]\nversion = 1\n[components.X]\nequations = ['x = ']\n".to_string(),
    )];
    let err = kirchhoff::library_reference(&files, &kirchhoff::FunctionRegistry::new()).unwrap_err();
    assert!(err.codes().contains(&"syntax::E103"), "{:?}", err.codes());
}
