//! A cheap deterministic toy back end: cabin, battery and heater-core temperatures plus SOC,
//! integrated with fixed-step RK4 (10 s steps from start times that are multiples of 10 s, so a run split
//! into stages at whole seconds reproduces the continuous run exactly).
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
    /// control (kW): a solver failure confined to one DP stage and one control level.
    pub fail_stage: Option<(f64, f64)>,
    pub runs: AtomicUsize,
}

impl Toy {
    pub fn new(coupled: bool) -> Toy {
        Toy {
            coupled,
            fail_after: None,
            fail_stage: None,
            runs: AtomicUsize::new(0),
        }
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

struct Rates {
    dy: [f64; 3],
    p_elec: f64,
    q_cab: f64,
    hvac: f64,
}

impl Toy {
    fn rates(&self, t: f64, y: &[f64; 3], u_w: f64, amb: f64, hvac_mode: Hvac) -> Rates {
        let [tc, tb, h] = *y;
        let p_drive = 8000.0 + 4000.0 * (2.0 * std::f64::consts::PI * t / 600.0).sin();
        let q_cab = match hvac_mode {
            Hvac::Off => 0.0,
            _ if self.coupled => 40.0 * (h - tc),
            _ => 2500.0 - 0.02 * u_w,
        };
        // Heat pump COP 2.5 for the cabin and 2 for the battery; the PTC has COP 1.
        let cop = if hvac_mode == Hvac::PtcOnly { 1.0 } else { 2.5 };
        let hvac = u_w / 2.0 + q_cab.max(0.0) / cop;
        let p_elec = p_drive * (1.0 + 0.01 * (293.15 - tb)) + hvac;
        Rates {
            dy: [
                (q_cab - 60.0 * (tc - amb)) / 70e3,
                (u_w + 200.0 - 20.0 * (tb - amb)) / 150e3,
                0.003 * ((363.15 - 0.001 * u_w) - h) - if self.coupled { q_cab / 20e3 } else { 0.0 },
            ],
            p_elec,
            q_cab,
            hvac,
        }
    }
}

fn request_at(schedule: &[(f64, f64)], t: f64) -> f64 {
    let mut q = 0.0;
    for &(s, kw) in schedule {
        if s <= t + 1e-9 {
            q = kw;
        }
    }
    q * 1000.0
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
        if let Some((t0, kw)) = self.fail_stage {
            let first = req.schedule.first().map_or(0.0, |s| s.1);
            if (req.t0 - t0).abs() < 1e-9 && (first - kw).abs() < 1e-9 {
                return Err(BackendError::Failed(format!(
                    "injected step-size failure at t = {t0} s with {kw} kW"
                )));
            }
        }
        let amb = req.ambient_K;
        let mode = match req.test {
            Test::Drive { hvac } => hvac,
            Test::Discharge { c_rate } => {
                // A soaked pack discharged at c_rate: the charge is C_eff(T_amb) × 120 A·h.
                let q = 120.0 * c_eff(amb);
                let t = q / (120.0 * c_rate) * 3600.0;
                let integrals = Integrals {
                    charge_Ah: q,
                    final_battery_K: amb,
                    final_c_eff: c_eff(amb),
                    soc_start: 1.0,
                    ..Default::default()
                };
                let state = StateSnapshot {
                    t,
                    y: vec![amb, amb, amb, 0.0],
                    d: vec![],
                };
                return Ok(RunOutcome {
                    integrals,
                    final_state: state,
                    series: None,
                    snapshots: vec![],
                });
            }
        };
        let cutoff = req.heat_cutoff_K.unwrap_or(293.15);
        let (mut y, mut soc) = match &req.start {
            Some(s) => ([s.y[0], s.y[1], s.y[2]], s.y[3]),
            None => ([amb, amb, 363.15], 0.9),
        };
        let soc_start = soc;
        let mut t = req.t0;
        let mut integ = Integrals {
            soc_start,
            ..Default::default()
        };
        let mut series = req.series.as_ref().map(|(names, _)| Series {
            names: names.clone(),
            ..Default::default()
        });
        let mut snapshots = Vec::new();
        let mut next_snap = 0;
        let record = |t: f64, y: &[f64; 3], soc: f64, series: &mut Option<Series>| -> Result<(), BackendError> {
            if let (Some(s), Some((_, dt))) = (series.as_mut(), &req.series) {
                let k = t / dt;
                if (k - k.round()).abs() < 1e-9 {
                    s.t.push(t);
                    if s.values.is_empty() {
                        s.values = vec![Vec::new(); s.names.len()];
                    }
                    for (j, name) in s.names.iter().enumerate() {
                        let i = NAMES
                            .iter()
                            .position(|n| n == name)
                            .ok_or_else(|| BackendError::Failed(format!("unknown variable {name}")))?;
                        let v = if i < 3 { y[i] } else { soc };
                        s.values[j].push(v);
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
            record(t, &y, soc, &mut series)?;
            if t >= req.t_end - 1e-9 {
                break;
            }
            let u = if y[1] < cutoff {
                request_at(&req.schedule, t)
            } else {
                0.0
            };
            let add = |y: &[f64; 3], k: &[f64; 3], f: f64| [y[0] + f * k[0], y[1] + f * k[1], y[2] + f * k[2]];
            let k1 = self.rates(t, &y, u, amb, mode);
            let k2 = self.rates(t + dt / 2.0, &add(&y, &k1.dy, dt / 2.0), u, amb, mode);
            let k3 = self.rates(t + dt / 2.0, &add(&y, &k2.dy, dt / 2.0), u, amb, mode);
            let k4 = self.rates(t + dt, &add(&y, &k3.dy, dt), u, amb, mode);
            let avg = |f: fn(&Rates) -> f64| (f(&k1) + 2.0 * f(&k2) + 2.0 * f(&k3) + f(&k4)) / 6.0 * dt;
            let tc_int = (y[0] + 4.0 * add(&y, &k2.dy, dt / 2.0)[0] + add(&y, &k3.dy, dt)[0]) / 6.0 * dt;
            for (i, yi) in y.iter_mut().enumerate() {
                *yi += (k1.dy[i] + 2.0 * k2.dy[i] + 2.0 * k3.dy[i] + k4.dy[i]) / 6.0 * dt;
            }
            let e = avg(|r| r.p_elec);
            integ.ocv_energy_J += e;
            integ.cabin_T_integral_Ks += tc_int;
            integ.hvac_energy_J += avg(|r| r.hvac);
            integ.heat_to_cabin_J += avg(|r| r.q_cab);
            integ.heat_to_battery_J += u * dt;
            integ.distance_m += SPEED * dt;
            soc -= e / E_CAP_J;
            t += dt;
            if y[1] > 340.0 {
                return Err(BackendError::Infeasible("battery above 340 K".into()));
            }
        }
        integ.soc_end = soc;
        integ.final_battery_K = y[1];
        integ.final_c_eff = c_eff(y[1]);
        Ok(RunOutcome {
            integrals: integ,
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
version = 1

[experiment]
name = "toy_dp"
system = "../toy.toml"
doc = "DP on the analytic toy."

[scenario]
ambient_C = [-7.0]
cycle = "toy"
duration_s = 1800.0

[strategy.none]

[strategy.full]
power_kW = 10.0
target_C = 20.0

[strategy.dp]
controls_kW = [0.0, 3.33, 6.67, 10.0]
stage_s = 600.0
sample_s = 60.0
states = [{ var = "cabin.T", step_K = 2.0 }, { var = "battery.T", step_K = 2.0 }]
forward = "reevaluate"

[strategy.dp.weights]
"Neutral N" = [0.25, 0.25, 0.5]
"Battery E" = [0.5, 0.16666666666666666, 0.3333333333333333]
"Cabin N" = [0.16666666666666666, 0.16666666666666666, 0.6666666666666666]

[outputs]
series = ["cabin.T", "battery.T"]
interval = 300.0
"#;
