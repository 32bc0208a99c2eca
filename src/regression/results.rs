//! Reference results on disk: the series as the CSV `kirchhoff simulate -o` writes (units in
//! the header), the event instants and the KPIs beside it. Numbers are rounded to ten
//! significant digits and printed in Rust's shortest round-trip form, so that blessing the
//! same run twice writes the same bytes and a reference diff shows only what moved.

use std::path::Path;

use crate::{codes, Error};

/// A sampled run: times ascending (an event instant appears twice), one column per variable.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    pub names: Vec<String>,
    pub units: Vec<String>,
    pub time: Vec<f64>,
    pub columns: Vec<Vec<f64>>,
}

impl Series {
    pub fn column(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// `x` rounded to ten significant digits (NaN and infinities as they are).
pub fn round(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return if x == 0.0 { 0.0 } else { x };
    }
    format!("{x:.9e}").parse().unwrap_or(x)
}

fn header_cell(name: &str, unit: &str) -> String {
    if unit.is_empty() {
        name.to_string()
    } else {
        format!("{name} [{unit}]")
    }
}

/// The series as CSV.
pub fn series_csv(s: &Series) -> String {
    let mut out = String::from("time [s]");
    for (n, u) in s.names.iter().zip(&s.units) {
        out.push(',');
        out.push_str(&header_cell(n, u));
    }
    out.push('\n');
    for (i, t) in s.time.iter().enumerate() {
        out.push_str(&format!("{}", round(*t)));
        for c in &s.columns {
            out.push_str(&format!(",{}", round(c[i])));
        }
        out.push('\n');
    }
    out
}

/// Reads a reference series; a malformed one is `regress::E102`, naming the line.
pub fn read_series(path: &Path) -> Result<Series, Error> {
    let text = read(path)?;
    let t = crate::plotcsv::parse_table(
        &text,
        &path.display().to_string(),
        codes::REF_BAD,
        "re-record it with `kirchhoff test --bless` (a reference is the CSV `simulate -o` writes)",
    )?;
    if let Some(i) = t.time.windows(2).position(|w| !(w[1] >= w[0])) {
        return Err(bad(path, format!("line {}: the times go backwards", i + 3)));
    }
    Ok(Series {
        names: t.names,
        units: t.units,
        time: t.time,
        columns: t.columns,
    })
}

fn read(path: &Path) -> Result<String, Error> {
    std::fs::read_to_string(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::input(
                codes::REF_MISSING,
                format!("no reference results `{}`", path.display()),
                Some("record them with `kirchhoff test FILE.test.toml --bless` and commit them".into()),
            )
        } else {
            Error::input(codes::REF_BAD, format!("cannot read `{}`: {e}", path.display()), None)
        }
    })
}

fn bad(path: &Path, msg: String) -> Error {
    Error::input(
        codes::REF_BAD,
        format!("{}: {msg}", path.display()),
        Some("re-record it with `kirchhoff test --bless`".into()),
    )
}

/// The event instants as CSV.
pub fn events_csv(times: &[f64]) -> String {
    let mut out = String::from("event,time [s]\n");
    for (i, t) in times.iter().enumerate() {
        out.push_str(&format!("{},{}\n", i + 1, round(*t)));
    }
    out
}

pub fn read_events(path: &Path) -> Result<Vec<f64>, Error> {
    let text = read(path)?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    if lines.next().map(str::trim) != Some("event,time [s]") {
        return Err(bad(path, "line 1: the header must be `event,time [s]`".into()));
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            l.split_once(',')
                .and_then(|(_, t)| t.trim().parse::<f64>().ok())
                .filter(|t| t.is_finite())
                .ok_or_else(|| bad(path, format!("line {}: `{l}` is not `N,TIME`", i + 2)))
        })
        .collect()
}

/// One KPI of a reference.
#[derive(Clone, Debug, PartialEq)]
pub struct KpiValue {
    pub name: String,
    pub var: String,
    pub of: String,
    pub unit: String,
    pub value: f64,
}

pub fn kpis_csv(kpis: &[KpiValue]) -> String {
    let mut out = String::from("kpi,variable,of,unit,value\n");
    for k in kpis {
        out.push_str(&format!(
            "{},{},{},{},{}\n",
            k.name,
            k.var,
            k.of,
            k.unit,
            round(k.value)
        ));
    }
    out
}

pub fn read_kpis(path: &Path) -> Result<Vec<KpiValue>, Error> {
    let text = read(path)?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    if lines.next().map(str::trim) != Some("kpi,variable,of,unit,value") {
        return Err(bad(
            path,
            "line 1: the header must be `kpi,variable,of,unit,value`".into(),
        ));
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            let c: Vec<&str> = l.split(',').map(str::trim).collect();
            match c[..] {
                [name, var, of, unit, value] => match value.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(KpiValue {
                        name: name.into(),
                        var: var.into(),
                        of: of.into(),
                        unit: unit.into(),
                        value: v,
                    }),
                    _ => Err(bad(path, format!("line {}: `{value}` is not a number", i + 2))),
                },
                _ => Err(bad(
                    path,
                    format!("line {}: {} cells, the header has 5", i + 2, c.len()),
                )),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_keeps_ten_digits_and_prints_short() {
        assert_eq!(format!("{}", round(293.15000000000003)), "293.15");
        assert_eq!(format!("{}", round(1.0 / 3.0)), "0.3333333333");
        assert_eq!(format!("{}", round(-0.0)), "0");
        assert_eq!(round(1e-300), 1e-300);
    }

    #[test]
    fn a_series_written_reads_back() {
        let s = Series {
            names: vec!["a.T".into(), "n".into()],
            units: vec!["K".into(), String::new()],
            time: vec![0.0, 1.0, 1.0, 2.0],
            columns: vec![vec![300.0, 301.0, 301.0, 302.5], vec![0.0, 0.0, 1.0, 1.0]],
        };
        let text = series_csv(&s);
        assert!(text.starts_with("time [s],a.T [K],n\n0,300,0\n"), "{text}");
        let dir = std::env::temp_dir().join(format!("kirchhoff-series-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.csv");
        std::fs::write(&p, &text).unwrap();
        assert_eq!(read_series(&p).unwrap(), s);
        std::fs::write(&p, "time [s],x\n1,0\n0,1\n").unwrap();
        assert_eq!(read_series(&p).unwrap_err().codes(), [codes::REF_BAD]);
        assert_eq!(
            read_series(&dir.join("none.csv")).unwrap_err().codes(),
            [codes::REF_MISSING]
        );
        std::fs::write(&p, events_csv(&[1.5, 2.0])).unwrap();
        assert_eq!(read_events(&p).unwrap(), [1.5, 2.0]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
