//! Runs that cannot finish end with a structured error, never a panic and
//! never a truncated result: `x' = k x²` from `x(0) = 1` has the solution
//! `1 / (1 − k t)`, which leaves every bound at `t = 1/k`.

use kirchhoff::{Method, Session, SimError, SimSpec};

const BLOWUP: &str = r#"
[kirchhoff]
version = 1

[system]
name = "blowup"
parameters.k = { default = 1.0, unit = "1/s" }
variables.x = { start = 1.0, fixed = true }
equations = ['der(x) = k*x^2']
"#;

#[test]
fn finite_time_blow_up_is_step_size_too_small_at_the_singularity() {
    let mut s = Session::new();
    let m = s.compile_str("blowup.toml", BLOWUP).expect("compiles");
    for method in [Method::Bdf, Method::Esdirk34] {
        for k in [1.0, 0.5] {
            let mut p = m.params();
            p.set("k", k).expect("parameter k");
            let spec = SimSpec {
                t_end: 4.0,
                method,
                ..SimSpec::default()
            };
            let e = m.simulate(&p, &spec).expect_err("cannot pass the singularity");
            assert_eq!(e.codes(), vec!["sim::E001"], "{method:?}, k = {k}: {e}");
            let kirchhoff::Error::Sim(SimError::StepSizeTooSmall { time: t, step, worst }) = &e else {
                panic!("{method:?}, k = {k}: not E001: {e}");
            };
            // The reported time is the singularity's, to the step control's resolution,
            // with the step that failed and the variable that blew up.
            let t = *t;
            assert!(*step > 0.0 && *step < 1e-6, "{method:?}, k = {k}: h = {step}");
            assert_eq!(worst.first().map(|w| w.0.as_str()), Some("x"), "{e}");
            assert!((t - 1.0 / k).abs() < 1e-3 / k, "{method:?}, k = {k}: t = {t}");
        }
    }
}

#[test]
fn the_cli_writes_no_output_file_for_a_failed_run() {
    let dir = std::env::temp_dir().join(format!("kirchhoff-failures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let model = dir.join("blowup.toml");
    std::fs::write(&model, BLOWUP).expect("write model");
    let csv = dir.join("out.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
        .args([
            "simulate",
            model.to_str().unwrap(),
            "--stop",
            "2",
            "-o",
            csv.to_str().unwrap(),
        ])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("sim::E001"), "{stderr}");
    assert!(!csv.exists(), "a failed run must not leave a result file");
    let _ = std::fs::remove_dir_all(&dir);
}
