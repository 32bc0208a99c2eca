//! Nothing may panic: every prefix of valid files and many random mutations
//! go through the whole front end.

use kirchhoff_dae::FunctionRegistry;
use kirchhoff_model::Frontend;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A small deterministic generator (xorshift), so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn load_all(name: &str, texts: impl Iterator<Item = String>) -> (usize, usize) {
    let path = root().join("systems/examples").join(name);
    let (mut ok, mut err) = (0, 0);
    let mut fe = Frontend::new(FunctionRegistry::new());
    for (i, t) in texts.enumerate() {
        // A fresh front end now and then keeps the source map small.
        if i % 200 == 0 {
            fe = Frontend::new(FunctionRegistry::new());
        }
        match fe.load_str(&path, &t) {
            Ok(_) => ok += 1,
            Err(d) => {
                assert!(!d.is_empty(), "an error result without diagnostics");
                // Rendering must not panic either.
                let _ = kirchhoff_syntax::render_plain(&d, fe.sources());
                err += 1;
            }
        }
    }
    (ok, err)
}

#[test]
fn every_prefix_of_the_example_systems() {
    for name in ["features.toml", "chain.toml", "thermostat.toml", "grid.toml"] {
        let text = std::fs::read_to_string(root().join("systems/examples").join(name)).unwrap();
        let prefixes: Vec<String> = (0..=text.len())
            .filter(|&i| text.is_char_boundary(i))
            .map(|i| text[..i].to_string())
            .collect();
        let (ok, err) = load_all(name, prefixes.into_iter());
        assert!(ok >= 1, "the whole file must load");
        assert!(err > 0);
    }
}

#[test]
fn random_byte_flips_and_line_edits() {
    let text = std::fs::read_to_string(root().join("systems/examples/features.toml")).unwrap();
    let lib = std::fs::read_to_string(root().join("components/examples/thermal.toml")).unwrap();
    let alphabet = b"[]{}()'\"=.,:;#+-*/^<> \n0123456789eaNTxi_";
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut mutants = Vec::new();
    for base in [&text, &lib] {
        let lines: Vec<&str> = base.lines().collect();
        for _ in 0..600 {
            let mut b = base.as_bytes().to_vec();
            for _ in 0..1 + rng.below(3) {
                let i = rng.below(b.len());
                b[i] = alphabet[rng.below(alphabet.len())];
            }
            mutants.push(String::from_utf8_lossy(&b).into_owned());
        }
        for _ in 0..200 {
            let mut l = lines.clone();
            let i = rng.below(l.len());
            if rng.below(2) == 0 {
                l.remove(i);
            } else {
                let j = rng.below(l.len());
                l.swap(i, j);
            }
            mutants.push(l.join("\n"));
        }
    }
    // Mutated libraries are loaded as systems: that exercises the parser and
    // the "no [system]" path as well.
    let (_, err) = load_all("features.toml", mutants.into_iter());
    assert!(err > 0);
}
