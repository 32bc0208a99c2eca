//! Stream connectors (`stream` variables, `inStream`, `actualStream`; docs/language.md):
//! a coolant loop whose pump flow reverses and stops, checked for energy conservation and
//! against a hand-written ODE of the same loop; a four-port junction that mixes by inflow;
//! an unconnected port; the printed mixing equations; and the diagnostics of misuse.

use kirchhoff::{Error, Session, SimOutput, SimSpec};

const LOOP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/stream/reversing_loop.toml");
const TEE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/stream/tee.toml");
const ONE_PORT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/stream/one_port.toml");

/// Coolant properties of components/fluid.toml.
const CP: f64 = 3312.0;
const RHO: f64 = 1065.0;

fn series(out: &SimOutput, name: &str) -> Vec<f64> {
    out.series(name).unwrap_or_else(|e| panic!("{name}: {e}")).to_vec()
}

fn simulate(path: &str, sets: &[(&str, f64)], t_end: f64, interval: f64, rtol: f64) -> SimOutput {
    let model = Session::new()
        .compile_file(path)
        .unwrap_or_else(|e| panic!("{path} does not compile:\n{e}"));
    let mut p = model.params();
    for (n, v) in sets {
        p.set(n, *v).unwrap_or_else(|e| panic!("{n}: {e}"));
    }
    let spec = SimSpec {
        t_end,
        interval: Some(interval),
        rtol,
        atol_scale: rtol,
        ..SimSpec::default()
    };
    model
        .simulate(&p, &spec)
        .unwrap_or_else(|e| panic!("{path} {sets:?} does not simulate:\n{e}"))
}

/// The pump's flow table of reversing_loop.toml, interpolated linearly.
fn pump_flow(t: f64) -> f64 {
    const X: [f64; 8] = [0.0, 100.0, 120.0, 220.0, 240.0, 340.0, 360.0, 400.0];
    const V: [f64; 8] = [0.2, 0.2, 0.0, 0.0, -0.15, -0.15, 0.1, 0.1];
    if t <= X[0] {
        return V[0];
    }
    for k in 1..X.len() {
        if t <= X[k] {
            return V[k - 1] + (V[k] - V[k - 1]) * (t - X[k - 1]) / (X[k] - X[k - 1]);
        }
    }
    V[V.len() - 1]
}

/// The same loop written by hand: volumes v1, heater, v2, v3 in flow order (the massless
/// pump sits between v3 and v1), each fed by its upstream neighbour, which is the one
/// before it for forward flow and the one after it for reversed flow; the three unheated
/// volumes lose G (T - T_amb) to the ambient.
fn loop_rhs(t: f64, temp: &[f64; 4]) -> [f64; 4] {
    let (q, g, t_amb) = (2000.0, 5.0, 280.0);
    let volume = [2.0e-3, 1.0e-3, 3.0e-3, 4.0e-3];
    let m = pump_flow(t);
    let mut d = [0.0; 4];
    for i in 0..4 {
        let upstream = if m >= 0.0 { (i + 3) % 4 } else { (i + 1) % 4 };
        let transport = m.abs() * CP * (temp[upstream] - temp[i]);
        let source = if i == 1 { q } else { -g * (temp[i] - t_amb) };
        d[i] = (transport + source) / (RHO * volume[i] * CP);
    }
    d
}

/// Classical fourth-order Runge-Kutta with step `h` from 0 to each of `times`; the step
/// divides every breakpoint of the flow table, so no step straddles a kink.
fn reference_temperatures(times: &[f64], h: f64) -> Vec<[f64; 4]> {
    let add = |a: &[f64; 4], b: &[f64; 4], s: f64| -> [f64; 4] { std::array::from_fn(|i| a[i] + s * b[i]) };
    let mut y = [300.0, 310.0, 295.0, 290.0];
    let mut t = 0.0;
    let mut out = Vec::with_capacity(times.len());
    for &target in times {
        while t < target - 0.5 * h {
            let k1 = loop_rhs(t, &y);
            let k2 = loop_rhs(t + 0.5 * h, &add(&y, &k1, 0.5 * h));
            let k3 = loop_rhs(t + 0.5 * h, &add(&y, &k2, 0.5 * h));
            let k4 = loop_rhs(t + h, &add(&y, &k3, h));
            y = std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
            t += h;
        }
        out.push(y);
    }
    out
}

#[test]
fn reversing_loop_conserves_energy_through_reversal_and_standstill() {
    let out = simulate(LOOP, &[], 400.0, 1.0, 1e-9);
    let t = out.time().to_vec();
    assert!((t[t.len() - 1] - 400.0).abs() < 1e-9, "the run reaches 400 s");
    let (e_heat, e_loss, u) = (series(&out, "E_heat"), series(&out, "E_loss"), series(&out, "U"));
    // The heater's integral is what it supplied: Q t.
    let supplied = e_heat[e_heat.len() - 1];
    assert!(
        (supplied - 2000.0 * 400.0).abs() < 1e-6 * supplied,
        "heat supplied {supplied} J"
    );
    let mut worst: f64 = 0.0;
    for k in 0..t.len() {
        let imbalance = e_heat[k] - e_loss[k] - (u[k] - u[0]);
        worst = worst.max(imbalance.abs());
    }
    eprintln!(
        "reversing loop: energy imbalance {:e} of the heat supplied",
        worst / supplied
    );
    assert!(
        worst <= 1e-8 * supplied,
        "heat in - losses - stored differs by {worst} J of {supplied} J"
    );
    // The losses are real, so the balance is not trivially heat in = stored.
    assert!(e_loss[e_loss.len() - 1] > 1e4);
    // The flow reverses and stands still for 100 s.
    let m = series(&out, "pump.a.m_flow");
    assert!(m.iter().any(|&x| x > 0.15) && m.iter().any(|&x| x < -0.1));
    for (k, &tk) in t.iter().enumerate() {
        if (120.0..=220.0).contains(&tk) {
            assert!(m[k].abs() < 1e-12, "flow {} at t = {tk} s during the standstill", m[k]);
        }
    }
}

#[test]
fn reversing_loop_matches_a_hand_written_ode() {
    let out = simulate(LOOP, &[], 400.0, 1.0, 1e-9);
    let t = out.time().to_vec();
    let names = ["v1.T", "heater.T", "v2.T", "v3.T"];
    let model: Vec<Vec<f64>> = names.iter().map(|n| series(&out, n)).collect();
    let reference = reference_temperatures(&t, 0.01);
    let mut worst: f64 = 0.0;
    for (k, r) in reference.iter().enumerate() {
        for i in 0..4 {
            let d = (model[i][k] - r[i]).abs();
            assert!(
                d < 1e-4,
                "{} at t = {} s: model {} K, reference {} K",
                names[i],
                t[k],
                model[i][k],
                r[i]
            );
            worst = worst.max(d);
        }
    }
    // During the standstill the heater only heats itself: 2000 W into 1 L for 100 s.
    let at = |time: f64| t.iter().position(|&x| (x - time).abs() < 1e-9).expect("output time");
    let rise = model[1][at(220.0)] - model[1][at(120.0)];
    let want = 2000.0 * 100.0 / (RHO * 1.0e-3 * CP);
    assert!(
        (rise - want).abs() < 1e-6 * want,
        "heater rise {rise} K at rest, want {want} K"
    );
    eprintln!("reversing loop: largest temperature difference to the RK4 reference {worst:e} K");
    assert!(worst > 0.0, "the comparison compared something");
}

#[test]
fn a_four_port_junction_mixes_by_inflow() {
    // Both sources feed: the sensor and the volume see the inflow-weighted mixture.
    for (m1, m2, want) in [
        (0.2, 0.05, (0.2 * 350.0 + 0.05 * 290.0) / 0.25),
        (0.05, 0.2, (0.05 * 350.0 + 0.2 * 290.0) / 0.25),
        // Source 2 draws from the junction: only source 1 flows in.
        (0.2, -0.05, 350.0),
    ] {
        let out = simulate(TEE, &[("m1", m1), ("m2", m2)], 20.0, 1.0, 1e-9);
        let sensor = series(&out, "sensor.T.u");
        let mixer = series(&out, "mixer.T");
        for &s in &sensor {
            assert!((s - want).abs() < 1e-8, "m1 {m1}, m2 {m2}: sensor {s} K, want {want} K");
        }
        let settled = mixer[mixer.len() - 1];
        assert!(
            (settled - want).abs() < 1e-6,
            "m1 {m1}, m2 {m2}: mixer {settled} K, want {want} K"
        );
        // What enters the volume is the same mixture.
        let inflow = series(&out, "inStream(mixer.a.h_outflow)");
        assert!(
            inflow.iter().all(|h| (h / CP - want).abs() < 1e-8),
            "m1 {m1}, m2 {m2}: {inflow:?}"
        );
    }
}

#[test]
fn a_junction_at_rest_stays_well_posed_and_keeps_its_heat() {
    // Nothing flows: the mixture is the plain mean of what the three other ports would
    // deliver (350 K, 290 K and the volume's 300 K), and the volume keeps its temperature.
    let out = simulate(TEE, &[("m1", 0.0), ("m2", 0.0)], 100.0, 10.0, 1e-9);
    let sensor = series(&out, "sensor.T.u");
    let mixer = series(&out, "mixer.T");
    let mean = (350.0 + 290.0 + 300.0) / 3.0;
    assert!(sensor.iter().all(|s| (s - mean).abs() < 1e-8), "sensor {sensor:?}");
    assert!(mixer.iter().all(|t| (t - 300.0).abs() < 1e-9), "mixer {mixer:?}");
}

#[test]
fn an_unconnected_port_streams_its_own_outflow() {
    let mut s = Session::new();
    let dae = s.flatten_file(ONE_PORT).unwrap_or_else(|e| panic!("{e}"));
    let rhs_of = |lhs: &str| {
        let v = dae.var_by_name(lhs).unwrap_or_else(|| panic!("no variable {lhs}"));
        let eq = dae
            .equations
            .iter()
            .find(|e| e.lhs == kirchhoff_dae::Expr::Var(v))
            .unwrap_or_else(|| panic!("no equation for {lhs}"));
        assert_eq!(eq.kind, kirchhoff_dae::EquationKind::ConnectStream);
        match &eq.rhs {
            kirchhoff_dae::Expr::Var(w) => dae.var(*w).name.clone(),
            other => panic!("{lhs} = {other:?}, not a variable"),
        }
    };
    // One port alone: its own outflow; two ports: exactly the other's.
    assert_eq!(rhs_of("inStream(vol.b.h_outflow)"), "vol.b.h_outflow");
    assert_eq!(rhs_of("inStream(vol.a.h_outflow)"), "ref.port.h_outflow");
    // Nothing flows through the dead end, so the heat stays in the volume.
    let out = simulate(ONE_PORT, &[], 10.0, 1.0, 1e-9);
    let t = series(&out, "vol.T");
    let want = 300.0 + 500.0 * 10.0 / (RHO * 1.0e-3 * CP);
    assert!(
        (t[t.len() - 1] - want).abs() < 1e-6,
        "volume {} K, want {want} K",
        t[t.len() - 1]
    );
}

#[test]
fn flat_text_lists_the_mixing_equations_in_their_own_section() {
    let text = Session::new().flatten_text(TEE).unwrap_or_else(|e| panic!("{e}"));
    let section = text
        .split_once("stream mixing")
        .map(|(_, s)| s)
        .expect("a stream mixing section");
    let line = |lhs: &str| {
        section
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{lhs} = ")))
            .unwrap_or_else(|| panic!("no mixing equation for {lhs} in\n{section}"))
            .to_string()
    };
    // The sensor's inflow mixes the three other ports, not its own outflow.
    let sensor = line("inStream(sensor.port.h_outflow)");
    for other in ["src1.port.h_outflow", "src2.port.h_outflow", "mixer.a.h_outflow"] {
        assert!(sensor.contains(other), "{sensor}");
    }
    assert!(
        !sensor.split_once(" = ").unwrap().1.contains("sensor.port.h_outflow"),
        "{sensor}"
    );
    // The two-port set is an exact alias.
    assert_eq!(
        line("inStream(mixer.b.h_outflow)").trim(),
        "inStream(mixer.b.h_outflow) = drain.port.h_outflow"
    );
    // No generated equation is printed among the ordinary ones (which do read inStream).
    let (before, _) = text.split_once("stream mixing").unwrap();
    let equations = before.split_once("\nequations\n").expect("an equations section").1;
    assert!(equations.contains("inStream("));
    assert!(
        !equations.lines().any(|l| l.trim_start().starts_with("inStream(")),
        "{equations}"
    );
    insta::assert_snapshot!("stream_tee_flat", text);
}

fn codes_of(text: &str) -> Vec<String> {
    match Session::new().compile_str("stream_case.toml", text) {
        Ok(_) => panic!("compiled, but it should not:\n{text}"),
        Err(e @ Error::Diagnostics { .. }) => e.codes().into_iter().map(String::from).collect(),
        Err(e) => panic!("not a diagnostic: {e}"),
    }
}

const HEADER: &str = "[kirchhoff]\nversion = 1\n";

#[test]
fn in_stream_of_anything_but_a_stream_is_model_e043() {
    let port = "[connectors.P]\npotential.p = { unit = \"Pa\" }\nflow.m_flow = { unit = \"kg/s\" }\nstream.h = { unit = \"J/kg\" }\n";
    for (arg, unit) in [("a.p", "Pa"), ("a.m_flow", "kg/s"), ("x", "J/kg"), ("2 * a.h", "J/kg")] {
        for f in ["inStream", "actualStream"] {
            let text = format!(
                "{HEADER}{port}[components.C]\nports.a = \"P\"\nvariables.x = {{ unit = \"J/kg\" }}\nvariables.y = {{ unit = \"{unit}\" }}\n\
                 equations = ['a.m_flow = 0', 'a.h = x', 'y = {f}({arg})']\n[system]\nname = \"s\"\ninstances.c = \"C\"\n"
            );
            let codes = codes_of(&text);
            assert!(codes.contains(&"model::E043".to_string()), "{f}({arg}): {codes:?}");
        }
    }
}

#[test]
fn a_stream_connector_needs_exactly_one_flow_and_says_so_once() {
    // Two components use the connector; the connector is reported once.
    let text = format!(
        "{HEADER}[connectors.P]\npotential.p = {{ unit = \"Pa\" }}\nstream.h = {{ unit = \"J/kg\" }}\n\
         [components.A]\nports.a = \"P\"\nequations = ['a.h = 1']\n[components.B]\nports.b = \"P\"\nequations = ['b.h = 1']\n\
         [system]\nname = \"s\"\ninstances.x = \"A\"\ninstances.y = \"B\"\n"
    );
    let codes = codes_of(&text);
    assert_eq!(codes.iter().filter(|c| *c == "model::E042").count(), 1, "{codes:?}");
    // `eps` belongs to the flow of a stream connector and must be positive.
    for flow in [
        "flow.m_flow = { unit = \"kg/s\", eps = -1.0 }",
        "flow.m_flow = { unit = \"kg/s\", eps = 0.0 }",
    ] {
        let text = format!(
            "{HEADER}[connectors.P]\npotential.p = {{ unit = \"Pa\" }}\n{flow}\nstream.h = {{ unit = \"J/kg\" }}\n\
             [components.A]\nports.a = \"P\"\nequations = ['a.m_flow = 0', 'a.h = 1']\n[system]\nname = \"s\"\ninstances.x = \"A\"\n"
        );
        assert!(codes_of(&text).contains(&"model::E035".to_string()), "{flow}");
    }
    let text = format!(
        "{HEADER}[connectors.P]\npotential.T = {{ unit = \"K\", eps = 1.0 }}\nflow.Q = {{ unit = \"W\" }}\n\
         [components.A]\nports.a = \"P\"\nequations = ['a.Q = 0']\n[system]\nname = \"s\"\ninstances.x = \"A\"\n"
    );
    assert!(codes_of(&text).contains(&"model::E035".to_string()));
}

#[test]
fn a_composite_port_passes_streams_between_inside_and_outside() {
    // HeatPump's port `ea` is joined inside to its evaporator's `a` and outside to a pump:
    // seen from outside, the composite delivers what its inside delivers, and the part
    // inside receives what flows into the composite (Modelica's inside/outside rule).
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/components/heatpump_loops.toml");
    let dae = Session::new().flatten_file(path).unwrap_or_else(|e| panic!("{e}"));
    let p = kirchhoff_dae::print::ExprPrinter::new(&dae);
    let generated: Vec<String> = dae
        .equations
        .iter()
        .filter(|e| e.kind == kirchhoff_dae::EquationKind::ConnectStream)
        .map(|e| format!("{} = {}", p.to_string(&e.lhs), p.to_string(&e.rhs)))
        .collect();
    for want in [
        "hp.ea.h_outflow = hp.evaporator.a.h_outflow",
        "inStream(hp.evaporator.a.h_outflow) = inStream(hp.ea.h_outflow)",
    ] {
        assert!(generated.iter().any(|g| g == want), "no `{want}` among {generated:#?}");
    }
}
