//! KPIs (paper Eqs. 8–10) and DP cost terms (Eqs. 12–14) from a back end's raw integrals.

use serde::{Deserialize, Serialize};

use crate::backend::Integrals;
use crate::schema::KpiSettings;

/// 0 °C in K.
pub const ZERO_C: f64 = 273.15;

/// KPIs of one run. Derived here, never by the back end, so all strategies share the formulas.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct Kpis {
    /// Eq. 8: ∫ I·V_OCV dt / D, in Wh/km.
    pub energy_Wh_per_km: f64,
    /// Eq. 9: D · E_cap · C_eff(T_battery,final) / ∫ I·V_OCV dt, in km.
    pub range_km: f64,
    /// Eq. 10: ∫ T_cabin dt / (t_end − t0), in °C.
    pub mean_cabin_C: f64,
    /// Battery temperature at the end, in °C.
    pub final_battery_C: f64,
    /// State of charge at the end.
    pub final_soc: f64,
    /// Eq. 12 over the run: ∫ V_OCV·I dt in J.
    pub j1_ocv_energy_J: f64,
    /// Eq. 13 over the run: SOC(t0) − SOC(t_end).
    pub j2_soc_drop: f64,
    /// Eq. 14 over the run: ∫ (T_target − T_cabin) dt in K·s.
    pub j3_discomfort_Ks: f64,
    /// HVAC electrical energy in J.
    pub hvac_energy_J: f64,
    /// Heat delivered to the battery in J.
    pub heat_to_battery_J: f64,
    /// Heat delivered to the cabin in J.
    pub heat_to_cabin_J: f64,
    /// Distance driven (as simulated) in m.
    pub distance_m: f64,
    /// Charge delivered in A·h.
    pub charge_Ah: f64,
}

/// The three DP cost terms of a run or stage of length `duration_s` (Eqs. 12–14).
pub fn cost_terms(i: &Integrals, duration_s: f64, settings: &KpiSettings) -> [f64; 3] {
    let target_K = settings.comfort_target_C + ZERO_C;
    [
        i.ocv_energy_J,
        i.soc_start - i.soc_end,
        target_K * duration_s - i.cabin_T_integral_Ks,
    ]
}

/// Derives the KPIs of a run of length `duration_s`. With `distance_km = None` the simulated
/// distance is used for D. Quantities that are undefined (zero energy or distance) are NaN and
/// are written as empty cells.
pub fn kpis(i: &Integrals, duration_s: f64, settings: &KpiSettings) -> Kpis {
    let d_m = settings.distance_km.map(|d| d * 1000.0).unwrap_or(i.distance_m);
    let energy_Wh = i.ocv_energy_J / 3600.0;
    let finite_or_nan = |x: f64| if x.is_finite() { x } else { f64::NAN };
    let [j1, j2, j3] = cost_terms(i, duration_s, settings);
    Kpis {
        energy_Wh_per_km: finite_or_nan(energy_Wh / (d_m / 1000.0)),
        range_km: finite_or_nan(d_m / 1000.0 * settings.capacity_kWh * 1000.0 * i.final_c_eff / energy_Wh),
        mean_cabin_C: finite_or_nan(i.cabin_T_integral_Ks / duration_s - ZERO_C),
        final_battery_C: i.final_battery_K - ZERO_C,
        final_soc: i.soc_end,
        j1_ocv_energy_J: j1,
        j2_soc_drop: j2,
        j3_discomfort_Ks: j3,
        hvac_energy_J: i.hvac_energy_J,
        heat_to_battery_J: i.heat_to_battery_J,
        heat_to_cabin_J: i.heat_to_cabin_J,
        distance_m: i.distance_m,
        charge_Ah: i.charge_Ah,
    }
}

/// The KPI names a calibration target may use: the `kpis.csv` column names of [`Kpis`].
pub const KPI_NAMES: &[&str] = &[
    "energy_Wh_per_km",
    "range_km",
    "mean_cabin_C",
    "final_battery_C",
    "final_soc",
    "j1_ocv_energy_J",
    "j2_soc_drop",
    "j3_discomfort_Ks",
    "hvac_energy_J",
    "heat_to_battery_J",
    "heat_to_cabin_J",
    "distance_m",
    "charge_Ah",
];

/// A KPI of a run by its `kpis.csv` column name; `None` for a name not in [`KPI_NAMES`]. The one
/// place where calibration reads KPIs, so that declared KPIs can replace the fixed struct.
pub fn kpi_value(k: &Kpis, name: &str) -> Option<f64> {
    Some(match name {
        "energy_Wh_per_km" => k.energy_Wh_per_km,
        "range_km" => k.range_km,
        "mean_cabin_C" => k.mean_cabin_C,
        "final_battery_C" => k.final_battery_C,
        "final_soc" => k.final_soc,
        "j1_ocv_energy_J" => k.j1_ocv_energy_J,
        "j2_soc_drop" => k.j2_soc_drop,
        "j3_discomfort_Ks" => k.j3_discomfort_Ks,
        "hvac_energy_J" => k.hvac_energy_J,
        "heat_to_battery_J" => k.heat_to_battery_J,
        "heat_to_cabin_J" => k.heat_to_cabin_J,
        "distance_m" => k.distance_m,
        "charge_Ah" => k.charge_Ah,
        _ => return None,
    })
}
