//! `kirchhoff plot`: line charts of a simulation's CSV (`simulate -o`), with variables chosen
//! by name or glob and one chart per unit, so that kelvin and watts never share an axis.

use crate::codes;
use crate::Error;
use kirchhoff_experiment::plot::{stacked, Line};

/// A CSV written by `simulate`: the time column, then one column per variable.
pub(crate) struct Table {
    pub(crate) names: Vec<String>,
    pub(crate) units: Vec<String>,
    pub(crate) time: Vec<f64>,
    pub(crate) columns: Vec<Vec<f64>>,
}

fn header_cell(cell: &str) -> (String, String) {
    let cell = cell.trim();
    match cell.strip_suffix(']').and_then(|c| c.rsplit_once(" [")) {
        Some((n, u)) => (n.trim().to_string(), u.trim().to_string()),
        None => (cell.to_string(), String::new()),
    }
}

fn parse(text: &str, file: &str) -> Result<Table, Error> {
    parse_table(
        text,
        file,
        codes::BAD_PLOT_DATA,
        "plot a CSV written by `kirchhoff simulate ... -o FILE.csv` or an experiment's `series/*.csv` (a time column, then one column per variable)",
    )
}

/// A simulation CSV, or `code` with the line and cell that is wrong and `hint` as help.
pub(crate) fn parse_table(text: &str, file: &str, code: &'static str, hint: &str) -> Result<Table, Error> {
    let bad = |msg: String| Error::input(code, format!("{file}: {msg}"), Some(hint.to_string()));
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| bad("the file is empty".into()))?;
    let cells: Vec<(String, String)> = header.split(',').map(header_cell).collect();
    // `t_s` is the time column of an experiment's `series/*.csv` (no units in its header).
    if cells.len() < 2 || (cells[0].0 != "time" && cells[0].0 != "t_s") {
        return Err(bad("line 1: the first column must be `time [s]` (or `t_s`)".into()));
    }
    let mut t = Table {
        names: cells[1..].iter().map(|c| c.0.clone()).collect(),
        units: cells[1..].iter().map(|c| c.1.clone()).collect(),
        time: Vec::new(),
        columns: vec![Vec::new(); cells.len() - 1],
    };
    for (i, line) in lines {
        let vals: Vec<&str> = line.split(',').collect();
        if vals.len() != cells.len() {
            return Err(bad(format!(
                "line {}: {} cells, the header has {}",
                i + 1,
                vals.len(),
                cells.len()
            )));
        }
        for (j, v) in vals.iter().enumerate() {
            let x: f64 = v.trim().parse().map_err(|_| {
                bad(format!(
                    "line {}, column {}: `{}` is not a number",
                    i + 1,
                    j + 1,
                    v.trim()
                ))
            })?;
            if j == 0 {
                t.time.push(x);
            } else {
                t.columns[j - 1].push(x);
            }
        }
    }
    if t.time.is_empty() {
        return Err(bad("no data rows".into()));
    }
    Ok(t)
}

/// The columns chosen by `patterns` (names or globs), in the order given; all if none.
fn select(t: &Table, patterns: &[String]) -> Result<Vec<usize>, Error> {
    if patterns.is_empty() {
        return Ok((0..t.names.len()).collect());
    }
    let mut out = Vec::new();
    for pat in patterns.iter().map(|p| p.trim()) {
        if !pat.contains(['*', '?', '[']) {
            let i = t.names.iter().position(|n| n == pat).ok_or_else(|| {
                Error::input(
                    codes::UNKNOWN_VARIABLE,
                    format!("no column named `{pat}` in the file"),
                    kirchhoff_syntax::doc::suggest(pat, t.names.iter().map(|s| s.as_str())),
                )
            })?;
            if !out.contains(&i) {
                out.push(i);
            }
            continue;
        }
        let g = crate::settings::pattern(pat)?;
        let hits: Vec<usize> = (0..t.names.len()).filter(|i| g.matches(&t.names[*i])).collect();
        if hits.is_empty() {
            return Err(Error::input(
                codes::NO_MATCH,
                format!("the pattern `{pat}` matches no column of the file"),
                Some(format!("the columns are {}", t.names.join(", "))),
            ));
        }
        for i in hits {
            if !out.contains(&i) {
                out.push(i);
            }
        }
    }
    Ok(out)
}

/// The SVG of `patterns`' columns of the CSV `text` (named `file` in messages), one chart per
/// unit in the order the units first appear.
pub fn plot_csv(text: &str, file: &str, patterns: &[String], title: &str) -> Result<String, Error> {
    let t = parse(text, file)?;
    let chosen = select(&t, patterns)?;
    let mut units: Vec<&str> = Vec::new();
    for &i in &chosen {
        if !units.contains(&t.units[i].as_str()) {
            units.push(&t.units[i]);
        }
    }
    let groups: Vec<(String, Vec<Line>)> = units
        .iter()
        .map(|u| {
            let lines = chosen
                .iter()
                .filter(|&&i| t.units[i] == *u)
                .map(|&i| Line {
                    label: &t.names[i],
                    points: t.time.iter().copied().zip(t.columns[i].iter().copied()).collect(),
                    dashed: false,
                    colour: None,
                })
                .collect();
            let label = if u.is_empty() {
                "value".to_string()
            } else {
                format!("[{u}]")
            };
            (label, lines)
        })
        .collect();
    stacked(title, "time (s)", &groups).map_err(|e| Error::input(codes::IO, format!("cannot draw the plot: {e}"), None))
}

#[cfg(test)]
mod tests {
    use super::*;

    const CSV: &str = "time [s],a.T [K],b.T [K],P [W]\n0,300,290,10\n1,301,291,12\n2,302,292,11\n";

    #[test]
    fn an_experiment_series_file_plots_with_its_t_s_column() {
        let t = parse("t_s,cabinAir.T,batt.T\n0,266.15,266.15\n10,270,266.2\n", "s.csv").unwrap();
        assert_eq!(t.names, ["cabinAir.T", "batt.T"]);
        assert_eq!(t.time, [0.0, 10.0]);
    }

    #[test]
    fn one_chart_per_unit_with_the_chosen_columns() {
        let svg = plot_csv(CSV, "x.csv", &["*.T".into(), "P".into()], "run").unwrap();
        for s in ["a.T", "b.T", "P", "[K]", "[W]", "time (s)"] {
            assert!(svg.contains(&format!(">{s}<")) || svg.contains(s), "{s}");
        }
    }

    #[test]
    fn bad_names_and_files_have_codes() {
        let code = |r: Result<String, Error>| r.unwrap_err().codes()[0].to_string();
        assert_eq!(
            code(plot_csv(CSV, "x.csv", &["a.t".into()], "")),
            codes::UNKNOWN_VARIABLE
        );
        assert_eq!(code(plot_csv(CSV, "x.csv", &["c.*".into()], "")), codes::NO_MATCH);
        assert_eq!(code(plot_csv("t,x\n0,1\n", "x.csv", &[], "")), codes::BAD_PLOT_DATA);
        assert_eq!(
            code(plot_csv("time [s],x\n0,a\n", "x.csv", &[], "")),
            codes::BAD_PLOT_DATA
        );
        assert_eq!(
            code(plot_csv("time [s],x\n0,1,2\n", "x.csv", &[], "")),
            codes::BAD_PLOT_DATA
        );
    }
}
