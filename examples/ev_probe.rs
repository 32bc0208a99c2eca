//! Probe for the heat-pump EV system: compiles a model file, applies
//! `name=value` parameter overrides, simulates the WLTC and prints the
//! named outputs at the end together with solver statistics.
//!
//! `cargo run --release --example ev_probe -- MODEL [t_end] [name=value ...] [+var ...]`

use kirchhoff::codegen::System;
use kirchhoff::{Session, SimSpec};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .cloned()
        .unwrap_or_else(|| "systems/ev_heat_pump/model.toml".into());
    let mut t_end = 1800.0;
    let mut sets = Vec::new();
    let mut vars = Vec::new();
    let mut trace = Vec::new();
    for a in &args[1..] {
        if let Some((k, v)) = a.split_once('=') {
            sets.push((k.to_string(), v.parse::<f64>()?));
        } else if let Some(v) = a.strip_prefix('+') {
            vars.push(v.to_string());
        } else if let Some(v) = a.strip_prefix('@') {
            trace.push(v.to_string());
        } else {
            t_end = a.parse()?;
        }
    }
    let t = Instant::now();
    let mut s = Session::new();
    let model = s.compile_file(&path)?;
    eprintln!(
        "compile {:.3} s, {} unknowns",
        t.elapsed().as_secs_f64(),
        model.compiled().output_names().len()
    );
    let mut p = model.params();
    for (k, v) in &sets {
        if k == "batt_heat_kW" {
            // The same battery heat request in every 300 s stage.
            let x = [0.0, 300.0, 600.0, 900.0, 1200.0, 1500.0, 1800.0, 2100.0];
            p.set_table("batt_heat", &x, &[*v * 1000.0; 8])?;
        } else {
            p.set(k, *v)?;
        }
    }
    let env = |k: &str, d: f64| std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d);
    let method = if std::env::var("METHOD").as_deref() == Ok("esdirk") {
        kirchhoff::Method::Esdirk34
    } else {
        kirchhoff::Method::Bdf
    };
    let spec = SimSpec {
        t_end,
        interval: Some(if trace.is_empty() { t_end } else { env("DT", 60.0) }),
        rtol: env("RTOL", 1e-4),
        atol_scale: env("ATOL", 1e-6),
        method,
        ..SimSpec::default()
    };
    let t = Instant::now();
    let out = model.simulate(&p, &spec)?;
    let wall = t.elapsed().as_secs_f64();
    let st = &out.stats;
    eprintln!(
        "simulate {wall:.4} s: steps {} rejected {} rhs {} jac {} lu {} events {}",
        st.steps, st.rejected_steps, st.rhs_evals, st.jac_evals, st.lu_factorisations, st.events
    );
    for v in &vars {
        println!("{v} = {:.6}", out.final_value(v)?);
    }
    if !trace.is_empty() {
        print!("t");
        for v in &trace {
            print!("\t{v}");
        }
        println!();
        for (i, tt) in out.time().iter().enumerate() {
            print!("{tt}");
            for v in &trace {
                print!("\t{:.4}", out.series(v)?[i]);
            }
            println!();
        }
    }
    Ok(())
}
