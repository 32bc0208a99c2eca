//! The paper's published results (Jeffs et al. 2020), transcribed in
//! `systems/ev_heat_pump/PAPER_NOTES.md`, for side-by-side comparison in reports.

/// One row of Tables 8–10: (weighting or baseline, Wh/km, km, mean cabin °C).
pub type Row = (&'static str, f64, f64, f64);

/// Table 8 (−7 °C), Table 9 (−15 °C) and Table 10 (0 °C). Tables 9–10 print "C" where Table 7
/// says "R"; they are listed here under the Table 7 names. Only Table 8 has baseline rows.
pub fn table(ambient_C: f64) -> Option<&'static [Row]> {
    const T8: &[Row] = &[
        ("none", 405.8, 111.1, 11.2),
        ("full", 373.8, 127.1, 9.0),
        ("Neutral N", 404.3, 117.1, 9.7),
        ("Neutral E", 401.7, 118.0, 9.5),
        ("Neutral R", 404.3, 117.1, 9.7),
        ("Cabin N", 405.5, 116.5, 9.8),
        ("Cabin E", 408.8, 112.1, 9.9),
        ("Cabin R", 405.5, 116.5, 9.8),
        ("Battery N", 402.2, 117.9, 9.3),
        ("Battery E", 402.2, 117.9, 9.3),
        ("Battery R", 403.2, 117.7, 9.3),
    ];
    const T9: &[Row] = &[
        ("Neutral N", 383.9, 123.8, 2.9),
        ("Neutral E", 383.9, 123.8, 2.9),
        ("Neutral R", 389.6, 122.0, 3.1),
        ("Cabin N", 383.9, 123.8, 2.9),
        ("Cabin E", 396.8, 119.6, 3.5),
        ("Cabin R", 386.4, 123.0, 3.1),
        ("Battery N", 387.8, 122.5, 3.2),
        ("Battery E", 383.9, 123.8, 2.9),
        ("Battery R", 389.6, 122.0, 3.1),
    ];
    const T10: &[Row] = &[
        ("Neutral N", 384.2, 123.7, 14.4),
        ("Neutral E", 383.8, 123.8, 14.4),
        ("Neutral R", 383.3, 124.0, 14.4),
        ("Cabin N", 380.8, 124.8, 14.5),
        ("Cabin E", 382.9, 123.9, 14.7),
        ("Cabin R", 380.7, 124.8, 14.5),
        ("Battery N", 389.0, 122.1, 13.7),
        ("Battery E", 383.8, 123.8, 14.4),
        ("Battery R", 389.1, 122.1, 13.7),
    ];
    let close = |t: f64| (ambient_C - t).abs() < 1e-6;
    if close(-7.0) {
        Some(T8)
    } else if close(-15.0) {
        Some(T9)
    } else if close(0.0) {
        Some(T10)
    } else {
        None
    }
}

/// Table 11: recommended heating level (start, middle, end third) by priority and ambient.
pub fn table11(priority: &str, ambient_C: f64) -> Option<[&'static str; 3]> {
    const ROWS: &[(&str, f64, [&str; 3])] = &[
        ("Neutral", -15.0, ["High", "Medium", "None"]),
        ("Neutral", -7.0, ["None", "None", "Medium"]),
        ("Neutral", 0.0, ["Low", "None", "Medium"]),
        ("Cabin", -15.0, ["Medium", "None", "Medium"]),
        ("Cabin", -7.0, ["None", "None", "Low"]),
        ("Cabin", 0.0, ["None", "None", "Medium"]),
        ("Battery", -15.0, ["High", "Medium", "None"]),
        ("Battery", -7.0, ["None", "None", "High"]),
        ("Battery", 0.0, ["Low", "None", "Medium"]),
    ];
    ROWS.iter()
        .find(|(p, t, _)| *p == priority && (t - ambient_C).abs() < 1e-6)
        .map(|r| r.2)
}

/// Headline claims at −7 °C as stated by the paper (Sec. 6.3, abstract).
pub const CLAIMS: &[&str] = &[
    "Neutral N: range +8 % vs no heating, comfort +4 % vs full heating (Sec. 6.3)",
    "Cabin N: range +6 %, comfort +6 % (Sec. 6.3)",
    "Abstract: +6.2 % range, +5.5 % comfort at −7 °C",
];

/// Table 6: range in km with the heat pump off and a 6.5 kW PTC, by ambient temperature.
pub fn table6_range_km(ambient_C: f64) -> Option<f64> {
    const ROWS: &[(f64, f64)] = &[
        (-15.0, 119.0),
        (-5.0, 126.0),
        (5.0, 133.0),
        (15.0, 170.0),
        (23.0, 201.0),
    ];
    ROWS.iter().find(|r| (r.0 - ambient_C).abs() < 1e-6).map(|r| r.1)
}

/// Sec. 4.2: consumption at 23 °C without HVAC, Wh/km.
pub const NO_HVAC_23C_WH_PER_KM: f64 = 243.0;

/// Table 3: capacity factor C_eff at 0.1 C by battery temperature (°C).
pub const TABLE3_C_EFF: &[(f64, f64)] = &[(-20.0, 0.780), (-10.0, 0.842), (0.0, 0.918), (25.0, 1.000)];

/// Table 3 interpolated linearly between its points and held outside them.
pub fn table3_c_eff(t_c: f64) -> f64 {
    let t = TABLE3_C_EFF;
    if t_c <= t[0].0 {
        return t[0].1;
    }
    for w in t.windows(2) {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        if t_c <= x1 {
            return y0 + (t_c - x0) / (x1 - x0) * (y1 - y0);
        }
    }
    t[t.len() - 1].1
}
