//! Using Kirchhoff as a library: load a system from a string, compile it,
//! change a parameter without recompiling, simulate, then restart from a
//! saved state, as a tool that embeds Kirchhoff (or a DP over many short
//! runs) would; finally save the compiled model and load it back.
//!
//! `cargo run --release --example embed`

use kirchhoff::sim::{OutputSpec, OutputTimes};
use kirchhoff::{CompiledFormat, Model, Session, SimSpec};

const SYSTEM: &str = r#"
[kirchhoff]
version = 1
uses = ["components/thermal.toml"]

[system]
name = "embedded"
doc = "A warm mass cooling to ambient through a conductor."
parameters.T_amb = { unit = "K", default = 263.15 }
instances.mass = { type = "HeatCapacitor", C = 5.0e4, T.start = { value = 40.0, unit = "degC" } }
instances.wall = { type = "ThermalConductor", G = 25.0 }
instances.amb = { type = "FixedTemperature", T = 'T_amb' }
connect = [["mass.port", "wall.a"], ["wall.b", "amb.port"]]
"#;

fn main() -> Result<(), kirchhoff::Error> {
    let mut session = Session::new();
    // `uses` paths resolve relative to the virtual file's directory.
    let model = session.compile_str("embedded.toml", SYSTEM)?;

    // A parameter change is a new value in the parameter vector: no recompilation.
    let mut p = model.params();
    p.set("T_amb", 273.15 - 7.0)?;
    let spec = SimSpec {
        t_end: 1800.0,
        interval: Some(300.0),
        ..SimSpec::default()
    };
    let run = model.simulate(&p, &spec)?;
    for (t, temp) in run.time().iter().zip(run.series("mass.T")?) {
        println!("t = {t:6.0} s   T = {:.3} °C", temp - 273.15);
    }

    // Restart: six 300 s pieces, each from the previous final state, on one
    // reusable simulator (create one per worker thread for parallel runs).
    let mut sim = model.simulator(&p, &spec)?;
    let out = OutputSpec {
        times: OutputTimes::FinalOnly,
        vars: Some(model.output_indices(&["mass.T".into()])?),
        snapshots: Vec::new(),
    };
    let mut state = sim.initial_state(0.0);
    for k in 1..=6 {
        let r = sim.run(&state, 300.0 * k as f64, &out)?;
        state = r.final_state;
    }
    let continuous = run.final_value("mass.T")?;
    // The model has one state, the mass temperature.
    let pieces = state.y[0];
    println!("continuous run: {continuous:.6} K, six restarted pieces: {pieces:.6} K");

    // A saved model needs no front end or TOML sources to run, and gives the
    // same results bit for bit (JSON is the default; binary is compact).
    let path = std::env::temp_dir().join("embedded.kcm");
    model.save_compiled_as(&path, CompiledFormat::Binary)?;
    let loaded = Model::load_compiled(&path)?;
    let again = loaded.simulate(&p, &spec)?;
    assert_eq!(again.series("mass.T")?, run.series("mass.T")?);
    println!("reloaded from {}: identical results", path.display());
    Ok(())
}
