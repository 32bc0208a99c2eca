//! Drive cycles as scenario data: `[scenario] cycle = NAME | "path.csv"` with
//! `duration_s` and `repeat` becomes the data of the speed table the
//! experiment binds as `[model] cycle`, before the model is compiled (a table's
//! number of points is fixed at compilation).
//!
//! The named cycles are compiled into the binary (their files and sources are
//! in `data/`). A CSV cycle has a time column and a speed column, found by
//! name (`time…`/`t`/`cycSecs`, `speed…`/`v`/`cycMps`) with their units in
//! brackets (`speed [km/h]`) or from the suffix of the name (`_s`, `_kmh`,
//! `_mps`; FASTSim's `cycSecs` and `cycMps`).

use crate::{codes, Error};
use kirchhoff_dae::{Dimension, FlatDae, TableData};
use kirchhoff_syntax::doc::suggest;
use kirchhoff_syntax::units::{parse_unit, UnitDef};
use std::path::Path;

/// m/s, the dimension of a cycle's speed.
const SPEED: Dimension = Dimension([1, 0, -1, 0, 0, 0, 0]);

/// A speed trace in SI units, starting at t = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Cycle {
    pub name: String,
    pub time_s: Vec<f64>,
    pub speed_mps: Vec<f64>,
}

impl Cycle {
    /// The last time point (the cycle's length).
    pub fn duration_s(&self) -> f64 {
        self.time_s.last().copied().unwrap_or(0.0)
    }

    /// Distance by the trapezoidal rule over the trace (the table's linear interpolation), in m.
    pub fn distance_m(&self) -> f64 {
        self.time_s
            .windows(2)
            .zip(self.speed_mps.windows(2))
            .map(|(t, v)| (t[1] - t[0]) * (v[0] + v[1]) / 2.0)
            .sum()
    }

    /// The first `duration` seconds (a point interpolated at the end if it
    /// falls between samples), then that section `repeat` times in a row.
    pub fn section_repeated(&self, duration: f64, repeat: u32) -> Cycle {
        let mut t = Vec::new();
        let mut v = Vec::new();
        for (k, (&tk, &vk)) in self.time_s.iter().zip(&self.speed_mps).enumerate() {
            if tk <= duration {
                t.push(tk);
                v.push(vk);
            } else {
                let (t0, v0) = (self.time_s[k - 1], self.speed_mps[k - 1]);
                if *t.last().unwrap() < duration {
                    t.push(duration);
                    v.push(v0 + (vk - v0) * (duration - t0) / (tk - t0));
                }
                break;
            }
        }
        let (base_t, base_v) = (t.clone(), v.clone());
        for r in 1..repeat {
            let offset = duration * r as f64;
            // The first point of each further copy is the last of the one before.
            for (&tk, &vk) in base_t.iter().zip(&base_v).skip(1) {
                t.push(offset + tk);
                v.push(vk);
            }
        }
        Cycle {
            name: self.name.clone(),
            time_s: t,
            speed_mps: v,
        }
    }
}

/// The cycles shipped with Kirchhoff: name, other names, CSV text.
const BUILTIN: &[(&str, &[&str], &str)] = &[
    (
        "wltc_class3b",
        &["wltc", "wltc3b", "wltp"],
        include_str!("../data/wltc_class3b.csv"),
    ),
    ("udds", &["ftp72", "la4"], include_str!("../data/cycles/udds.csv")),
    ("hwfet", &["hfet"], include_str!("../data/cycles/hwfet.csv")),
    ("us06", &[], include_str!("../data/cycles/us06.csv")),
];

/// Names of the shipped cycles.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, ..)| *n).collect()
}

fn cycle_error(code: &'static str, message: String, help: Option<String>) -> Error {
    Error::input(code, message, help)
}

/// Resolves `spec`: a shipped cycle's name (case-insensitive), or a CSV file
/// (a path ending in `.csv`, relative to `base`).
pub fn load(spec: &str, base: &Path) -> Result<Cycle, Error> {
    let key = spec.trim().to_ascii_lowercase();
    if let Some((name, _, text)) = BUILTIN
        .iter()
        .find(|(n, aliases, _)| *n == key || aliases.contains(&key.as_str()))
    {
        return parse(name, text, &format!("the shipped cycle `{name}`"));
    }
    if key.ends_with(".csv") {
        let path = base.join(spec.trim());
        let text = std::fs::read_to_string(&path).map_err(|e| {
            cycle_error(
                codes::CYCLE_UNKNOWN,
                format!("cannot read the drive cycle `{}`: {e}", path.display()),
                Some("give a path relative to the experiment file".into()),
            )
        })?;
        return parse(spec, &text, &path.display().to_string());
    }
    let names = builtin_names();
    let help = suggest(&key, names.iter().copied())
        .map(|s| {
            format!(
                "{s}; shipped cycles: {}; or a CSV file `path.csv`; or `none`",
                names.join(", ")
            )
        })
        .unwrap_or_else(|| {
            format!(
                "shipped cycles: {}; or a CSV file `path.csv`; or `none`",
                names.join(", ")
            )
        });
    Err(cycle_error(
        codes::CYCLE_UNKNOWN,
        format!("no drive cycle named `{spec}`"),
        Some(help),
    ))
}

/// The unit of a column: in brackets, or from the name's suffix.
fn column_unit(header: &str, want: Dimension, what: &str, place: &str) -> Result<UnitDef, Error> {
    let bad = |m: String, help: Option<String>| cycle_error(codes::CYCLE_DATA, m, help);
    let h = header.trim();
    let text = if let (Some(a), Some(b)) = (h.find('['), h.rfind(']')) {
        Some(h[a + 1..b].trim().to_string())
    } else {
        let lower = h.to_ascii_lowercase();
        [
            ("cycsecs", "s"),
            ("cycmps", "m/s"),
            ("_kmh", "km/h"),
            ("_mps", "m/s"),
            ("_s", "s"),
        ]
        .iter()
        .find(|(suffix, _)| lower.ends_with(suffix))
        .map(|(_, u)| u.to_string())
    };
    let Some(text) = text else {
        return Err(bad(
            format!("{place}: the {what} column `{h}` has no unit"),
            Some(format!(
                "write it in the header, e.g. `{what} [{}]`",
                if what == "time" { "s" } else { "km/h" }
            )),
        ));
    };
    let u = parse_unit(&text).map_err(|e| bad(format!("{place}: `{text}` is not a unit: {}", e.message), None))?;
    if u.dimension != want {
        return Err(bad(
            format!("{place}: the {what} column `{h}` is in `{text}`, which is not a {what}"),
            None,
        ));
    }
    Ok(u)
}

fn parse(name: &str, text: &str, place: &str) -> Result<Cycle, Error> {
    let bad = |m: String| cycle_error(codes::CYCLE_DATA, m, None);
    let csv = kirchhoff_model::csv::parse_csv(text).map_err(|e| bad(format!("{place}: {e}")))?;
    let find = |keys: &[&str]| {
        csv.header.iter().position(|h| {
            let l = h.trim().to_ascii_lowercase();
            keys.iter()
                .any(|k| l == *k || l.starts_with(&format!("{k}_")) || l.starts_with(&format!("{k} ")))
                || (keys.contains(&"time") && l == "cycsecs")
                || (keys.contains(&"speed") && l == "cycmps")
        })
    };
    let (Some(ti), Some(vi)) = (find(&["time", "t"]), find(&["speed", "v"])) else {
        return Err(cycle_error(
            codes::CYCLE_DATA,
            format!("{place}: no time and speed columns among `{}`", csv.header.join(", ")),
            Some("name them `time [s]` and `speed [km/h]` (or m/s)".into()),
        ));
    };
    let tu = column_unit(&csv.header[ti], Dimension::TIME, "time", place)?;
    let vu = column_unit(&csv.header[vi], SPEED, "speed", place)?;
    let time_s: Vec<f64> = csv.columns[ti].iter().map(|&v| tu.to_si(v)).collect();
    let speed_mps: Vec<f64> = csv.columns[vi].iter().map(|&v| vu.to_si(v)).collect();
    if time_s.len() < 2 || time_s[0] != 0.0 {
        return Err(bad(format!(
            "{place}: a cycle starts at time 0 and has at least two points"
        )));
    }
    if let Some(k) = time_s.windows(2).position(|w| !(w[1] > w[0])) {
        return Err(bad(format!(
            "{place}:{}: time {} is not after {}; times must increase",
            csv.lines[k + 1],
            csv.columns[ti][k + 1],
            csv.columns[ti][k]
        )));
    }
    if let Some(k) = speed_mps.iter().position(|v| !v.is_finite() || *v < 0.0) {
        return Err(bad(format!(
            "{place}:{}: speed {} is negative or not finite",
            csv.lines[k], csv.columns[vi][k]
        )));
    }
    Ok(Cycle {
        name: name.to_string(),
        time_s,
        speed_mps,
    })
}

/// Puts `cycle` into the 1-D table `table` of `dae` (argument time in s, value speed in m/s).
pub fn install(dae: &mut FlatDae, table: &str, cycle: &Cycle) -> Result<(), Error> {
    let names: Vec<&str> = dae.tables.iter().map(|t| t.name.as_str()).collect();
    let help = suggest(table, names.iter().copied());
    let Some(t) = dae.tables.iter_mut().find(|t| t.name == table) else {
        return Err(cycle_error(
            codes::CYCLE_BINDING,
            format!("[model] cycle = \"{table}\": the system has no table of that name"),
            help,
        ));
    };
    let fits = matches!(t.data, TableData::OneD { .. })
        && t.arg_units.first().map(|u| u.dimension) == Some(Dimension::TIME)
        && t.unit.dimension == SPEED;
    if !fits {
        return Err(cycle_error(
            codes::CYCLE_BINDING,
            format!("[model] cycle = \"{table}\": not a 1-D table of speed over time"),
            Some("bind the speed table of the drive-cycle component (for example `cycle.speed`)".into()),
        ));
    }
    t.data = TableData::OneD {
        x: cycle.time_s.clone(),
        values: cycle.speed_mps.clone(),
    };
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_cycles_have_their_published_lengths_and_distances() {
        let base = Path::new(".");
        // (name, duration s, distance km) from the cycles' definitions.
        for (name, dur, km) in [
            ("wltc_class3b", 1800.0, 23.27),
            ("udds", 1369.0, 11.99),
            ("hwfet", 765.0, 16.51),
            ("us06", 600.0, 12.89),
        ] {
            let c = load(name, base).unwrap();
            assert_eq!(c.duration_s(), dur, "{name}");
            assert!(
                (c.distance_m() / 1000.0 - km).abs() < 0.01 * km,
                "{name}: {} km",
                c.distance_m() / 1000.0
            );
        }
        assert_eq!(load("WLTC", base).unwrap().name, "wltc_class3b");
    }

    #[test]
    fn repetition_concatenates_and_a_section_ends_on_its_duration() {
        let c = Cycle {
            name: "x".into(),
            time_s: vec![0.0, 10.0, 20.0],
            speed_mps: vec![0.0, 10.0, 0.0],
        };
        let r = c.section_repeated(20.0, 3);
        assert_eq!(r.time_s, [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]);
        assert_eq!(r.distance_m(), 3.0 * c.distance_m());
        let s = c.section_repeated(15.0, 2);
        assert_eq!(s.time_s, [0.0, 10.0, 15.0, 25.0, 30.0]);
        assert_eq!(s.speed_mps, [0.0, 10.0, 5.0, 10.0, 5.0]);
    }

    #[test]
    fn unknown_names_and_bad_files_are_coded() {
        let e = load("nedc", Path::new(".")).unwrap_err();
        assert_eq!(e.codes(), [codes::CYCLE_UNKNOWN]);
        assert!(e.to_string().contains("udds"), "{e}");
        let e = load("udd", Path::new(".")).unwrap_err();
        assert!(e.to_string().contains("did you mean `udds`"), "{e}");
        let e = parse("x", "time,speed\n0,0\n1,2\n", "x.csv").unwrap_err();
        assert_eq!(e.codes(), [codes::CYCLE_DATA]);
        let e = parse("x", "time [s],speed [km/h]\n0,0\n0,2\n", "x.csv").unwrap_err();
        assert_eq!(e.codes(), [codes::CYCLE_DATA]);
        let ok = parse("x", "time [min],speed [km/h]\n0,0\n1,36\n", "x.csv").unwrap();
        assert_eq!((ok.time_s[1], ok.speed_mps[1]), (60.0, 10.0));
    }
}
