//! Run-time settings given as text (the command line's `--set`, `--set-table`,
//! `--vars` and `--list-vars`): values with units converted at the boundary
//! by the same unit parser as model files, checked against the model, and
//! rejected with a code and a hint rather than silently misread.

use crate::{codes, Error, Model, ParamSet};
use kirchhoff_dae::{Dimension, TableData, VarKind};
use kirchhoff_syntax::doc::suggest;
use kirchhoff_syntax::units::{parse_unit, UnitDef};
use std::path::Path;

/// Bare numbers below this for an absolute temperature in K are refused:
/// no climate or machine of this framework is that cold, °C is likelier.
const COLDEST_PLAUSIBLE_K: f64 = 200.0;

/// A K-dimension parameter whose default is at least this is an absolute
/// temperature; below it (superheat, a hysteresis band) it is a difference.
const ABSOLUTE_TEMPERATURE_K: f64 = 100.0;

/// What a listed name is, for `--list-vars`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VarKindInfo {
    State,
    Algebraic,
    Discrete,
    Input,
    Parameter,
    /// A structural parameter (fixed when the model was built).
    Structural,
    Table,
}

impl VarKindInfo {
    pub fn as_str(self) -> &'static str {
        match self {
            VarKindInfo::State => "state",
            VarKindInfo::Algebraic => "algebraic",
            VarKindInfo::Discrete => "discrete",
            VarKindInfo::Input => "input",
            VarKindInfo::Parameter => "parameter",
            VarKindInfo::Structural => "structural",
            VarKindInfo::Table => "table",
        }
    }
}

/// One name of the model: a recordable variable, a parameter or a table.
#[derive(Clone, Debug, PartialEq)]
pub struct VarInfo {
    pub name: String,
    pub kind: VarKindInfo,
    /// SI unit text (the table's value unit for a table); empty if dimensionless.
    pub unit: String,
    pub doc: String,
}

/// A glob pattern of variable names (`batt.*`), or `cli::E013` naming what is wrong with it.
pub(crate) fn pattern(pat: &str) -> Result<glob::Pattern, Error> {
    glob::Pattern::new(pat).map_err(|e| {
        Error::input(
            codes::NO_MATCH,
            format!("`{pat}` is not a valid pattern: {e}"),
            Some("patterns use `*` (any text), `?` (one character) and `[abc]`".into()),
        )
    })
}

fn kelvin() -> Dimension {
    parse_unit("K").map(|u| u.dimension).unwrap_or(Dimension::NONE)
}

fn unit_name(dim: Dimension) -> String {
    kirchhoff_syntax::units::dimension_text(dim)
}

/// Splits `-7degC` into `(-7.0, "degC")` and `1e3` into `(1000.0, "")`.
/// An exponent is read only when digits follow, so `3EJ` is 3 exajoule.
fn split_quantity(text: &str) -> Option<(f64, &str)> {
    let b = text.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'-' || b[i] == b'+') {
        i += 1;
    }
    let digits = |i: &mut usize| {
        let s = *i;
        while *i < b.len() && b[*i].is_ascii_digit() {
            *i += 1;
        }
        *i - s
    };
    let mut n = digits(&mut i);
    if i < b.len() && b[i] == b'.' {
        i += 1;
        n += digits(&mut i);
    }
    if n == 0 {
        return None;
    }
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let mut j = i + 1;
        if j < b.len() && (b[j] == b'-' || b[j] == b'+') {
            j += 1;
        }
        if digits(&mut j) > 0 {
            i = j;
        }
    }
    let v: f64 = text[..i].parse().ok()?;
    Some((v, text[i..].trim()))
}

/// Reads `name [unit]` from a CSV header cell.
fn header_unit(cell: &str) -> (&str, Option<&str>) {
    match cell.trim_end().strip_suffix(']').and_then(|c| c.rsplit_once('[')) {
        Some((name, unit)) => (name.trim(), Some(unit.trim())),
        None => (cell.trim(), None),
    }
}

impl Model {
    /// Every name of the model that a run can record, set or replace, in
    /// model order: variables, then parameters, structural parameters and tables.
    pub fn variables(&self) -> Vec<VarInfo> {
        use kirchhoff_codegen::System;
        let dae = self.dae();
        let mut out = Vec::new();
        for name in self.compiled.output_names() {
            let (kind, unit, doc) = match dae.var_by_name(name) {
                Some(id) => {
                    let v = dae.var(id);
                    let kind = if v.input {
                        VarKindInfo::Input
                    } else if v.kind == VarKind::Discrete {
                        VarKindInfo::Discrete
                    } else if self.causal().is_state(id) {
                        VarKindInfo::State
                    } else {
                        VarKindInfo::Algebraic
                    };
                    (kind, v.unit.text.clone(), v.doc.clone())
                }
                // The derivatives of states that index reduction made algebraic.
                None => match name.strip_prefix("der(").and_then(|n| n.strip_suffix(')')) {
                    Some(x) => {
                        let u = dae
                            .var_by_name(x)
                            .map(|id| dae.var(id).unit.text.as_str())
                            .unwrap_or("");
                        let unit = if u.is_empty() {
                            "1/s".to_string()
                        } else {
                            format!("{u}/s")
                        };
                        (VarKindInfo::Algebraic, unit, format!("time derivative of `{x}`"))
                    }
                    None => (VarKindInfo::Algebraic, String::new(), String::new()),
                },
            };
            out.push(VarInfo {
                name: name.clone(),
                kind,
                unit,
                doc,
            });
        }
        for p in &dae.parameters {
            out.push(VarInfo {
                name: p.name.clone(),
                kind: VarKindInfo::Parameter,
                unit: p.unit.text.clone(),
                doc: p.doc.clone(),
            });
        }
        for p in &dae.structural {
            out.push(VarInfo {
                name: p.name.clone(),
                kind: VarKindInfo::Structural,
                unit: p.unit.text.clone(),
                doc: p.doc.clone(),
            });
        }
        for t in &dae.tables {
            out.push(VarInfo {
                name: t.name.clone(),
                kind: VarKindInfo::Table,
                unit: t.unit.text.clone(),
                doc: String::new(),
            });
        }
        out
    }

    /// Expands glob patterns (`batt.*`, `cabin.?`) among the output names;
    /// a name without `*`, `?` or `[` must exist as written. Order: as given,
    /// each pattern's matches in model order, without repeats.
    pub fn expand_vars(&self, patterns: &[String]) -> Result<Vec<String>, Error> {
        use kirchhoff_codegen::System;
        let all = self.compiled.output_names();
        let mut out: Vec<String> = Vec::new();
        for pat in patterns {
            let pat = pat.trim();
            // An exact name is taken as written even when it has brackets (`rod.cap[2].T`, an
            // array element); only a pattern that names nothing exactly is a glob.
            if !pat.contains(['*', '?', '[']) || all.iter().any(|n| n == pat) {
                self.output_indices(std::slice::from_ref(&pat.to_string()))?;
                if !out.iter().any(|o| o == pat) {
                    out.push(pat.to_string());
                }
                continue;
            }
            let g = pattern(pat)?;
            let before = out.len();
            for n in all.iter().filter(|n| g.matches(n)) {
                if !out.contains(n) {
                    out.push(n.clone());
                }
            }
            if out.len() == before && !all.iter().any(|n| g.matches(n)) {
                let prefix = pat.split(['*', '?', '[']).next().unwrap_or("");
                let help = match suggest(
                    prefix.trim_end_matches('.'),
                    self.instance_prefixes(all).iter().map(|s| s.as_str()),
                ) {
                    Some(s) => s,
                    None => "list the model's variables with --list-vars".to_string(),
                };
                return Err(Error::input(
                    codes::NO_MATCH,
                    format!("the pattern `{pat}` matches no variable of the model"),
                    Some(help),
                ));
            }
        }
        Ok(out)
    }

    /// The instance paths of the output names (`batt`, `hp.cond`), for hints.
    fn instance_prefixes(&self, names: &[String]) -> Vec<String> {
        let mut v: Vec<String> = names
            .iter()
            .filter_map(|n| n.rsplit_once('.').map(|(p, _)| p.to_string()))
            .collect();
        v.sort();
        v.dedup();
        v
    }

    /// Sets a parameter from text such as `266.15`, `-7degC` or `0.4kW`. A
    /// bare number is in SI units; a unit suffix is converted like a value in
    /// a model file and must have the parameter's dimension. Returns the SI value.
    pub fn set_param_text(&self, p: &mut ParamSet, name: &str, text: &str) -> Result<f64, Error> {
        let dae = self.dae();
        let Some(param) = dae.parameters.iter().find(|q| q.name == name) else {
            return Err(self.not_a_parameter(name));
        };
        let shown = format!("{name}={text}");
        let text = text.trim();
        let Some((number, unit_text)) = split_quantity(text) else {
            return Err(Error::input(
                codes::NOT_A_NUMBER,
                format!("`--set {shown}`: `{text}` is not a number"),
                Some(format!(
                    "give a number in {} or a number with a unit, e.g. `{name}=1.5{}`",
                    unit_name(param.unit.dimension),
                    param.unit.text
                )),
            ));
        };
        let dim = param.unit.dimension;
        let unit = if unit_text.is_empty() {
            None
        } else {
            let u = parse_unit(unit_text).map_err(|e| {
                Error::input(
                    codes::UNKNOWN_UNIT,
                    format!("`--set {shown}`: `{unit_text}` is not a unit: {}", e.message),
                    Some("units are written as in model files: kW, degC, km/h, kJ/(kg*K)".into()),
                )
            })?;
            if u.dimension != dim {
                return Err(Error::input(
                    codes::UNIT_MISMATCH,
                    format!(
                        "`--set {shown}`: `{unit_text}` is {} but `{name}` is in {}",
                        unit_name(u.dimension),
                        unit_name(dim)
                    ),
                    Some(format!("give `{name}` in {} or a compatible unit", unit_name(dim))),
                ));
            }
            Some(u)
        };
        let value = unit.map(|u| u.to_si(number)).unwrap_or(number);
        if !value.is_finite() {
            return Err(Error::input(
                codes::NOT_A_NUMBER,
                format!("`--set {shown}`: the value is not finite"),
                None,
            ));
        }
        if dim == kelvin() {
            self.check_temperature(name, &shown, number, unit, value)?;
        }
        p.set(name, value)?;
        Ok(value)
    }

    /// Absolute temperatures cannot be below 0 K and are refused as a bare
    /// number below 200 K; differences cannot take an offset unit.
    fn check_temperature(
        &self,
        name: &str,
        shown: &str,
        number: f64,
        unit: Option<UnitDef>,
        value: f64,
    ) -> Result<(), Error> {
        let default = self.params().get(name).unwrap_or(f64::NAN);
        let absolute = default >= ABSOLUTE_TEMPERATURE_K;
        let as_degc = format!("did you mean `{name}={number}degC` ({} K)?", number + 273.15);
        if absolute && value < 0.0 {
            return Err(Error::input(
                codes::BELOW_ABSOLUTE_ZERO,
                format!("`--set {shown}`: {value} K is below absolute zero (`{name}` is an absolute temperature in K)"),
                Some(if unit.is_none() {
                    as_degc
                } else {
                    "an absolute temperature is at least 0 K (-273.15 degC)".into()
                }),
            ));
        }
        if absolute && unit.is_none() && value < COLDEST_PLAUSIBLE_K {
            return Err(Error::input(
                codes::AMBIGUOUS_TEMPERATURE,
                format!("`--set {shown}`: `{name}` is an absolute temperature in K, and {value} K is implausibly cold"),
                Some(format!("{as_degc} Write `{name}={number}K` if you mean kelvin")),
            ));
        }
        if !absolute && unit.is_some_and(|u| u.offset != 0.0) {
            return Err(Error::input(
                codes::OFFSET_UNIT,
                format!(
                    "`--set {shown}`: `{name}` is a temperature difference (default {default} K), and degC has an offset"
                ),
                Some(format!("give the difference in K: `{name}={number}K`")),
            ));
        }
        Ok(())
    }

    /// The error for a name that is not a runtime parameter: structural,
    /// a table, a variable, or unknown with a close match.
    fn not_a_parameter(&self, name: &str) -> Error {
        let dae = self.dae();
        if let Some(i) = dae.structural.iter().position(|s| s.name == name) {
            let s = &dae.structural[i];
            let at = &self.structural_at[i];
            let place = if at.is_empty() {
                String::new()
            } else {
                format!(" (declared at {at})")
            };
            return Error::input(
                codes::STRUCTURAL_PARAMETER,
                format!(
                    "`{name}` is a structural parameter{place}: its value ({}) shaped the model when it was compiled, so it cannot be set at run time",
                    s.value
                ),
                Some(
                    "structural parameters need a recompile: change the value in the model file (the instance's override or the default) and run again"
                        .into(),
                ),
            );
        }
        if dae.tables.iter().any(|t| t.name == name) {
            return Error::input(
                codes::UNKNOWN_PARAMETER,
                format!("`{name}` is a table, not a parameter"),
                Some(format!("replace its data with `--set-table {name}=FILE.csv`")),
            );
        }
        if dae.var_by_name(name).is_some() {
            return Error::input(
                codes::UNKNOWN_PARAMETER,
                format!("`{name}` is a variable, not a parameter"),
                Some("its start value is set in the model file".into()),
            );
        }
        let names = dae
            .parameters
            .iter()
            .map(|p| p.name.as_str())
            .chain(dae.structural.iter().map(|p| p.name.as_str()));
        Error::input(
            codes::UNKNOWN_PARAMETER,
            format!("no parameter named `{name}` in the model"),
            Some(suggest(name, names).unwrap_or_else(|| "list the parameters with --list-vars".into())),
        )
    }

    /// Replaces a 1-D table's data from a CSV file with two columns, the
    /// argument and the value. A header cell may give a unit in brackets
    /// (`time [min]`, `P [kW]`), converted like table units in model files;
    /// without one the column is in SI units. The number of points is fixed
    /// when the model is compiled.
    pub fn set_table_csv(&self, p: &mut ParamSet, name: &str, path: &Path) -> Result<(), Error> {
        // The table is checked first, so a wrong name is reported before a missing file.
        self.csv_table(name)?;
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::Io(format!("cannot read `{}`: {e}", path.display())))?;
        self.set_table_csv_text(p, name, &text, &path.display().to_string())
    }

    /// The 1-D table `name` with its number of points, or why its data cannot come from a CSV
    /// file.
    fn csv_table(&self, name: &str) -> Result<(&kirchhoff_dae::Table, usize), Error> {
        let dae = self.dae();
        let Some(table) = dae.tables.iter().find(|t| t.name == name) else {
            let help = if dae.param_by_name(name).is_some() {
                format!("`{name}` is a parameter: set it with `--set {name}=VALUE`")
            } else {
                suggest(name, dae.tables.iter().map(|t| t.name.as_str()))
                    .unwrap_or_else(|| "list the model's tables with --list-vars".into())
            };
            return Err(Error::input(
                codes::UNKNOWN_TABLE,
                format!("no table named `{name}` in the model"),
                Some(help),
            ));
        };
        match &table.data {
            TableData::OneD { x, .. } => Ok((table, x.len())),
            _ => Err(Error::input(
                codes::BAD_TABLE_DATA,
                format!("`{name}` is a 2-D table; only 1-D tables can be read from CSV"),
                Some("change a 2-D table in the model file".into()),
            )),
        }
    }

    /// [`Model::set_table_csv`] for CSV text; `file` names it in messages.
    pub fn set_table_csv_text(&self, p: &mut ParamSet, name: &str, text: &str, file: &str) -> Result<(), Error> {
        let (table, n_points) = self.csv_table(name)?;
        let bad = |message: String, help: Option<String>| Error::input(codes::BAD_TABLE_DATA, message, help);
        let csv = kirchhoff_model::csv::parse_csv(text).map_err(|e| match e.line {
            // Line 0: about the file as a whole (no header line).
            0 => bad(format!("{file}: {}", e.message), None),
            _ => bad(format!("{file}:{}:{}: {}", e.line, e.column, e.message), None),
        })?;
        if csv.header.len() != 2 {
            return Err(bad(
                format!(
                    "{file}:1:1: {} columns ({}); table `{name}` needs two, its argument and its value",
                    csv.header.len(),
                    csv.header.join(", ")
                ),
                None,
            ));
        }
        let mut cols = Vec::with_capacity(2);
        for (k, want) in [table.arg_units[0].dimension, table.unit.dimension]
            .into_iter()
            .enumerate()
        {
            let (_, unit) = header_unit(&csv.header[k]);
            let u = match unit {
                None => UnitDef {
                    dimension: want,
                    ..UnitDef::ONE
                },
                Some(t) => parse_unit(t).map_err(|e| {
                    Error::input(
                        codes::UNKNOWN_UNIT,
                        format!("{file}: header `{}`: `{t}` is not a unit: {}", csv.header[k], e.message),
                        None,
                    )
                })?,
            };
            if u.dimension != want {
                return Err(Error::input(
                    codes::UNIT_MISMATCH,
                    format!(
                        "{file}: column `{}` is {} but table `{name}` needs {}",
                        csv.header[k],
                        unit_name(u.dimension),
                        unit_name(want)
                    ),
                    Some(format!("write the unit in the header: `name [{}]`", unit_name(want))),
                ));
            }
            cols.push(csv.columns[k].iter().map(|v| u.to_si(*v)).collect::<Vec<f64>>());
        }
        let (x, values) = (&cols[0], &cols[1]);
        if x.len() != n_points {
            return Err(bad(
                format!("{file}: {} rows, but table `{name}` has {n_points} points", x.len()),
                Some("the number of points is fixed when the model is compiled; change it in the model file".into()),
            ));
        }
        if let Some(i) = x
            .windows(2)
            .position(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
        {
            return Err(bad(
                format!(
                    "{file}:{}:1: breakpoint {} is not above the one before ({}); they must increase strictly",
                    csv.lines[i + 1],
                    csv.columns[0][i + 1],
                    csv.columns[0][i]
                ),
                None,
            ));
        }
        p.set_table(name, x, values)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantities_split_into_number_and_unit() {
        assert_eq!(split_quantity("-7degC"), Some((-7.0, "degC")));
        assert_eq!(split_quantity("0.4kW"), Some((0.4, "kW")));
        assert_eq!(split_quantity("1e3"), Some((1000.0, "")));
        assert_eq!(split_quantity("2.5e-3 km/h"), Some((2.5e-3, "km/h")));
        assert_eq!(split_quantity("3EJ"), Some((3.0, "EJ")));
        assert_eq!(split_quantity(".5"), Some((0.5, "")));
        assert_eq!(split_quantity("kW"), None);
        assert_eq!(split_quantity("-"), None);
    }

    #[test]
    fn header_cells_carry_units_in_brackets() {
        assert_eq!(header_unit("time [min]"), ("time", Some("min")));
        assert_eq!(header_unit("P"), ("P", None));
    }
}
