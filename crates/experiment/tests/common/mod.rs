//! A cheap deterministic toy back end: cabin, battery and heater-core temperatures plus SOC,
//! integrated with fixed-step RK4 (10 s steps from start times that are multiples of 10 s, so a run split
//! into stages at whole seconds reproduces the continuous run exactly).
//!
//! What it understands of a request:
//! - controls: `schedule` rows with control 0 the battery heat (W) and, if the experiment
//!   declares a second control, control 1 an extra cabin heater (W, electrical = heat);
//! - parameter overrides: `hvac_mode` (2 heat pump, the default; 1 PTC only; 0 HVAC off),
//!   `T_cut` (K, battery heating stops above it; default 293.15 K) and `I_dis` (A: a
//!   capacity test, a soaked pack discharged at this current until it is empty, which ends the
//!   run early);
//! - measured variables (the experiment's `measured` list, see [`Toy::measuring`]): the
//!   states `cabin.T`, `battery.T`, `heater.T`, `battery.SOC`, the derived `battery.C_eff` and
//!   the quadratures `E_ocv` (J), `T_cab_int` (K·s), `E_hvac` (J), `Q_batt_in` (J), `Q_cab_in`
//!   (J), `dist` (m) and `charge` (C), which start at 0 in every run. Every value is SI.
#![allow(dead_code, non_snake_case)]

use std::sync::atomic::{AtomicUsize, Ordering};

use kirchhoff_experiment::*;

pub struct Toy {
    /// Cabin heat depends on the heater core (a non-grid state re-initialised from the
    /// baseline profile), as in the paper's Sec. 7 weakness; otherwise it depends on the request.
    pub coupled: bool,
    /// Fail with `BackendError::Failed` once this many runs have started.
    pub fail_after: Option<usize>,
    /// Fail with `BackendError::Failed` every run that starts at this time (s) with this
    /// first control (SI, W): a solver failure confined to one DP stage and one control level.
    pub fail_stage: Option<(f64, f64)>,
    /// The variables each run measures at its start and end, in this order.
    pub measured: Vec<String>,
    pub runs: AtomicUsize,
}

impl Toy {
    pub fn new(coupled: bool) -> Toy {
        Toy {
            coupled,
            fail_after: None,
            fail_stage: None,
            measured: Vec::new(),
            runs: AtomicUsize::new(0),
        }
    }
    /// The toy measuring `names` (usually `&exp.measured`).
    pub fn measuring(mut self, names: &[String]) -> Toy {
        self.measured = names.to_vec();
        self
    }
    /// The toy for an experiment: `Toy::new(coupled).measuring(&exp.measured)`.
    pub fn for_exp(coupled: bool, exp: &Experiment) -> Toy {
        Toy::new(coupled).measuring(&exp.measured)
    }
    pub fn runs(&self) -> usize {
        self.runs.load(Ordering::SeqCst)
    }
}

const NAMES: [&str; 4] = ["cabin.T", "battery.T", "heater.T", "battery.SOC"];
const E_CAP_J: f64 = 48_000.0 * 3600.0;
const SPEED: f64 = 23_250.0 / 1800.0;

pub fn c_eff(t_k: f64) -> f64 {
    let pts = [(-20.0, 0.780), (-10.0, 0.842), (0.0, 0.918), (25.0, 1.0)];
    let t = t_k - 273.15;
    if t <= pts[0].0 {
        return pts[0].1;
    }
    for w in pts.windows(2) {
        if t <= w[1].0 {
            let f = (t - w[0].0) / (w[1].0 - w[0].0);
            return w[0].1 + f * (w[1].1 - w[0].1);
        }
    }
    1.0
}

/// The quadratures of a run (all start at 0).
#[derive(Debug, Clone, Copy, Default)]
struct Quad {
    e_ocv: f64,
    t_cab_int: f64,
    e_hvac: f64,
    q_batt: f64,
    q_cab: f64,
    dist: f64,
    charge: f64,
}

/// The value of a measured variable from the state and the quadratures.
fn value(name: &str, y: &[f64; 3], soc: f64, q: &Quad) -> Result<f64, BackendError> {
    Ok(match name {
        "cabin.T" => y[0],
        "battery.T" => y[1],
        "heater.T" => y[2],
        "battery.SOC" => soc,
        "battery.C_eff" => c_eff(y[1]),
        "E_ocv" => q.e_ocv,
        "T_cab_int" => q.t_cab_int,
        "E_hvac" => q.e_hvac,
        "Q_batt_in" => q.q_batt,
        "Q_cab_in" => q.q_cab,
        "dist" => q.dist,
        "charge" => q.charge,
        _ => return Err(BackendError::Failed(format!("unknown variable {name}"))),
    })
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Hvac {
    Off,
    PtcOnly,
    HeatPump,
}

struct Rates {
    dy: [f64; 3],
    p_elec: f64,
    q_cab: f64,
    hvac: f64,
}

impl Toy {
    fn rates(&self, t: f64, y: &[f64; 3], u_w: f64, cab_w: f64, amb: f64, hvac_mode: Hvac) -> Rates {
        let [tc, tb, h] = *y;
        let p_drive = 8000.0 + 4000.0 * (2.0 * std::f64::consts::PI * t / 600.0).sin();
        let q_cab = match hvac_mode {
            Hvac::Off => 0.0,
            _ if self.coupled => 40.0 * (h - tc),
            _ => 2500.0 - 0.02 * u_w,
        } + cab_w;
        // Heat pump COP 2.5 for the cabin and 2 for the battery; the PTC has COP 1; the extra
        // cabin heater (control 1) is resistive.
        let cop = if hvac_mode == Hvac::PtcOnly { 1.0 } else { 2.5 };
        let hvac = u_w / 2.0 + (q_cab - cab_w).max(0.0) / cop + cab_w;
        let p_elec = p_drive * (1.0 + 0.01 * (293.15 - tb)) + hvac;
        Rates {
            dy: [
                (q_cab - 60.0 * (tc - amb)) / 70e3,
                (u_w + 200.0 - 20.0 * (tb - amb)) / 150e3,
                0.003 * ((363.15 - 0.001 * u_w) - h) - if self.coupled { (q_cab - cab_w) / 20e3 } else { 0.0 },
            ],
            p_elec,
            q_cab,
            hvac,
        }
    }

    fn measure(&self, y: &[f64; 3], soc: f64, q: &Quad) -> Result<Vec<f64>, BackendError> {
        self.measured.iter().map(|n| value(n, y, soc, q)).collect()
    }
}

/// Control `j` (SI) at time `t`: the last row starting at or before `t`, 0 before the first.
fn request_at(schedule: &[(f64, Vec<f64>)], t: f64, j: usize) -> f64 {
    let mut q = 0.0;
    for (s, v) in schedule {
        if *s <= t + 1e-9 {
            q = v.get(j).copied().unwrap_or(0.0);
        }
    }
    q
}

fn overridden(req: &RunRequest, name: &str) -> Option<f64> {
    req.overrides.iter().rev().find(|(n, _)| n == name).map(|(_, v)| *v)
}

impl Backend for Toy {
    type Sim = ();

    fn new_sim(&self) -> Result<(), BackendError> {
        Ok(())
    }

    fn run(&self, _: &mut (), req: &RunRequest) -> Result<RunOutcome, BackendError> {
        let n = self.runs.fetch_add(1, Ordering::SeqCst);
        if self.fail_after.is_some_and(|f| n >= f) {
            return Err(BackendError::Failed(format!("injected failure at run {n}")));
        }
        if let Some((t0, u)) = self.fail_stage {
            let first = req.schedule.first().and_then(|s| s.1.first().copied()).unwrap_or(0.0);
            if (req.t0 - t0).abs() < 1e-9 && (first - u).abs() < 1e-9 {
                return Err(BackendError::Failed(format!(
                    "injected step-size failure at t = {t0} s with {u} W"
                )));
            }
        }
        for (name, _) in &req.overrides {
            if !["hvac_mode", "T_cut", "I_dis"].contains(&name.as_str()) {
                return Err(BackendError::Failed(format!("unknown parameter {name}")));
            }
        }
        let amb = req.ambient_K;
        if let Some(i) = overridden(req, "I_dis").filter(|i| *i > 0.0) {
            // A soaked pack discharged at I: the charge is C_eff(T_amb) × 120 A·h.
            let charge = 120.0 * c_eff(amb);
            let t = (req.t0 + charge / i * 3600.0).min(req.t_end);
            let y = [amb, amb, amb];
            let start = self.measure(&y, 1.0, &Quad::default())?;
            let q = Quad {
                charge: i * (t - req.t0),
                ..Default::default()
            };
            let soc = 1.0 - q.charge / (120.0 * 3600.0);
            return Ok(RunOutcome {
                measured: Measured {
                    start,
                    end: self.measure(&y, soc, &q)?,
                    ..Default::default()
                },
                final_state: StateSnapshot {
                    t,
                    y: vec![amb, amb, amb, soc],
                    d: vec![],
                },
                series: None,
                snapshots: vec![],
            });
        }
        let mode = match overridden(req, "hvac_mode").map(|m| m.round() as i64) {
            None | Some(2) => Hvac::HeatPump,
            Some(1) => Hvac::PtcOnly,
            Some(0) => Hvac::Off,
            Some(m) => return Err(BackendError::Failed(format!("hvac_mode {m} is not 0, 1 or 2"))),
        };
        let cutoff = overridden(req, "T_cut").unwrap_or(293.15);
        let (mut y, mut soc) = match &req.start {
            Some(s) => ([s.y[0], s.y[1], s.y[2]], s.y[3]),
            None => ([amb, amb, 363.15], 0.9),
        };
        let mut t = req.t0;
        let mut integ = Quad::default();
        let start = self.measure(&y, soc, &integ)?;
        let mut series = req.series.as_ref().map(|(names, _)| Series {
            names: names.clone(),
            ..Default::default()
        });
        let mut snapshots = Vec::new();
        let mut next_snap = 0;
        let record =
            |t: f64, y: &[f64; 3], soc: f64, q: &Quad, series: &mut Option<Series>| -> Result<(), BackendError> {
                if let (Some(s), Some((_, dt))) = (series.as_mut(), &req.series) {
                    let k = t / dt;
                    if (k - k.round()).abs() < 1e-9 {
                        s.t.push(t);
                        if s.values.is_empty() {
                            s.values = vec![Vec::new(); s.names.len()];
                        }
                        for (j, name) in s.names.iter().enumerate() {
                            s.values[j].push(value(name, y, soc, q)?);
                        }
                    }
                }
                Ok(())
            };
        let dt = 10.0;
        loop {
            while next_snap < req.snapshot_times.len() && req.snapshot_times[next_snap] <= t + 1e-9 {
                snapshots.push(StateSnapshot {
                    t,
                    y: vec![y[0], y[1], y[2], soc],
                    d: vec![],
                });
                next_snap += 1;
            }
            record(t, &y, soc, &integ, &mut series)?;
            if t >= req.t_end - 1e-9 {
                break;
            }
            let u = if y[1] < cutoff {
                request_at(&req.schedule, t, 0)
            } else {
                0.0
            };
            let cab = request_at(&req.schedule, t, 1);
            let add = |y: &[f64; 3], k: &[f64; 3], f: f64| [y[0] + f * k[0], y[1] + f * k[1], y[2] + f * k[2]];
            let k1 = self.rates(t, &y, u, cab, amb, mode);
            let k2 = self.rates(t + dt / 2.0, &add(&y, &k1.dy, dt / 2.0), u, cab, amb, mode);
            let k3 = self.rates(t + dt / 2.0, &add(&y, &k2.dy, dt / 2.0), u, cab, amb, mode);
            let k4 = self.rates(t + dt, &add(&y, &k3.dy, dt), u, cab, amb, mode);
            let avg = |f: fn(&Rates) -> f64| (f(&k1) + 2.0 * f(&k2) + 2.0 * f(&k3) + f(&k4)) / 6.0 * dt;
            let tc_int = (y[0] + 4.0 * add(&y, &k2.dy, dt / 2.0)[0] + add(&y, &k3.dy, dt)[0]) / 6.0 * dt;
            for (i, yi) in y.iter_mut().enumerate() {
                *yi += (k1.dy[i] + 2.0 * k2.dy[i] + 2.0 * k3.dy[i] + k4.dy[i]) / 6.0 * dt;
            }
            let e = avg(|r| r.p_elec);
            integ.e_ocv += e;
            integ.t_cab_int += tc_int;
            integ.e_hvac += avg(|r| r.hvac);
            integ.q_cab += avg(|r| r.q_cab);
            integ.q_batt += u * dt;
            integ.dist += SPEED * dt;
            soc -= e / E_CAP_J;
            t += dt;
            if y[1] > 340.0 {
                return Err(BackendError::Infeasible("battery above 340 K".into()));
            }
        }
        Ok(RunOutcome {
            measured: Measured {
                start,
                end: self.measure(&y, soc, &integ)?,
                ..Default::default()
            },
            final_state: StateSnapshot {
                t,
                y: vec![y[0], y[1], y[2], soc],
                d: vec![],
            },
            series,
            snapshots,
        })
    }

    fn grid_x(&self, s: &StateSnapshot, names: &[String]) -> Result<Vec<f64>, BackendError> {
        names
            .iter()
            .map(|n| match NAMES.iter().position(|m| m == n) {
                Some(i) if i < 3 => Ok(s.y[i]),
                _ => Err(BackendError::Failed(format!("`{n}` is not a grid state"))),
            })
            .collect()
    }

    fn reinit(&self, profile: &StateSnapshot, names: &[String], x: &[f64]) -> Result<StateSnapshot, BackendError> {
        let mut s = profile.clone();
        for (n, v) in names.iter().zip(x) {
            let i = NAMES
                .iter()
                .position(|m| m == n)
                .ok_or_else(|| BackendError::Failed(n.clone()))?;
            s.y[i] = *v;
        }
        Ok(s)
    }

    fn model_id(&self) -> String {
        format!("toy-{}", if self.coupled { "coupled" } else { "decoupled" })
    }
}

/// A small DP experiment on the toy: 3 stages of 600 s, 4 controls, coarse grids.
pub const TOY_DP: &str = r#"
[kirchhoff]
version = 2

[experiment]
name = "toy_dp"
system = "../toy.toml"
doc = "DP on the analytic toy."

[scenario]
ambient_C = [-7.0]
cycle = "toy"
duration_s = 1800.0

[constants]
E_cap = "48 kWh"
D = "23.25 km"
T_target = "22 degC"

[kpi]
energy_Wh_per_km = { expr = "change(E_ocv) / (D * repeat)", unit = "Wh/km" }
range_km = { expr = "D * repeat * E_cap * final(battery.C_eff) / change(E_ocv)", unit = "km" }
mean_cabin_C = { expr = "change(T_cab_int) / duration", unit = "degC" }
final_battery_C = { expr = "final(battery.T)", unit = "degC" }
final_soc = { expr = "final(battery.SOC)", digits = 3 }
j1_ocv_energy_J = { expr = "change(E_ocv)", unit = "J", digits = 0 }
j2_soc_drop = { expr = "start(battery.SOC) - final(battery.SOC)", digits = 4 }
j3_discomfort_Ks = { expr = "T_target * duration - change(T_cab_int)", unit = "K*s", digits = 0 }

[cost]
j1 = { expr = "change(E_ocv)", unit = "J", normalise = "baseline" }
j2 = { expr = "start(battery.SOC) - final(battery.SOC)", normalise = "baseline" }
j3 = { expr = "T_target * duration - change(T_cab_int)", unit = "K*s", normalise = "baseline" }

[control]
heat = { table = "batt_heat", unit = "kW", min = 0.0, max = 10.0 }

[report]
kpis = ["energy_Wh_per_km", "range_km", "mean_cabin_C"]

[case.none]
strategy = "constant"

[case.full]
strategy = "constant"
controls = { heat = 10.0 }
overrides = { T_cut = "20 degC" }

[case.dp]
strategy = "dp"
controls = { heat = [0.0, 3.33, 6.67, 10.0] }
stage_s = 600.0
sample_s = 60.0
states = [{ var = "cabin.T", step = 2.0, unit = "degC" }, { var = "battery.T", step = 2.0, unit = "degC" }]
baseline = "none"
bounds_from = ["none", "full"]
forward = "reevaluate"

[case.dp.weights]
"Neutral N" = [0.25, 0.25, 0.5]
"Battery E" = [0.5, 0.16666666666666666, 0.3333333333333333]
"Cabin N" = [0.16666666666666666, 0.16666666666666666, 0.6666666666666666]

[outputs]
series = ["cabin.T", "battery.T"]
interval = 300.0
"#;
