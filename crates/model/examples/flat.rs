//! Prints the flat model of a system file, or its diagnostics.
fn main() {
    let path = std::env::args().nth(1).expect("usage: flat <system.toml>");
    let mut fe = kirchhoff_model::Frontend::new(kirchhoff_dae::FunctionRegistry::new());
    let t = std::time::Instant::now();
    match fe.load_file(std::path::Path::new(&path)) {
        Ok(dae) => {
            let el = t.elapsed();
            if std::env::var("QUIET").is_err() {
                print!("{dae}");
            }
            eprintln!(
                "{} equations, {} variables in {:?}",
                dae.equations.len(),
                dae.variables.len(),
                el
            );
        }
        Err(d) => print!("{}", kirchhoff_syntax::render_plain(&d, fe.sources())),
    }
}
