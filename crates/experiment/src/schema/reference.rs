//! Reference results as data: published values that a report shows beside its own, read from
//! the file that `[experiment] reference` names. The engine knows nothing about where they come
//! from; a study without a reference file gets reports without reference columns.
//!
//! ```toml
//! [kirchhoff]
//! version = 1
//!
//! [reference]
//! label = "paper"                       # column header in the reports
//! source = "Jeffs et al., Energies 2020, 13(22), 5980"
//! capacity_factor = { temperature_C = [-20.0, 25.0], factor = [0.78, 1.0] }
//!
//! [[reference.kpis]]                    # one row: a baseline strategy or a DP weighting
//! ambient_C = -7.0
//! row = "none"
//! energy_Wh_per_km = 405.8
//! range_km = 111.1
//! mean_cabin_C = 11.2
//!
//! [[reference.schedules]]               # recommended level per third of the run
//! ambient_C = -7.0
//! weights = ["Neutral N", "Neutral E"]
//! thirds = ["None", "None", "Medium"]
//!
//! [[reference.notes]]                   # a sentence printed under the headline table
//! ambient_C = -7.0
//! text = "Neutral N: range +8 % vs no heating"
//! ```

use kirchhoff_dae::{Diagnostic, Span};
use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use super::{Reader, V};
use crate::codes;

/// Reference values of one study.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// Header of the reference columns ("paper", "test bench", ...).
    pub label: String,
    /// Where the values come from (shown once in the report).
    pub source: String,
    /// KPI rows by ambient temperature and row name.
    pub kpis: Vec<ReferenceKpis>,
    /// Recommended control level per third of the run, by ambient and weighting.
    pub schedules: Vec<ReferenceSchedule>,
    /// Sentences shown under the headline comparison at an ambient temperature.
    pub notes: Vec<ReferenceNote>,
    /// Capacity factor by battery temperature, `(°C, factor)`, for the discharge tests.
    pub capacity_factor: Vec<(f64, f64)>,
    /// Every KPI key of the rows where it is written, checked against an experiment's KPIs.
    #[serde(skip)]
    pub kpi_keys: Vec<(String, Span)>,
}

/// One reference row; a KPI the source does not give is `None`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceKpis {
    pub ambient_C: f64,
    /// A case name (`none`, `full`, ...) or a DP weighting.
    pub row: String,
    /// KPI values by the experiment's KPI names, in the KPIs' declared units.
    pub values: Vec<(String, f64)>,
}

impl ReferenceKpis {
    /// The reference value of a KPI, if the source gives it.
    pub fn value(&self, kpi: &str) -> Option<f64> {
        self.values.iter().find(|(k, _)| k == kpi).map(|(_, v)| *v)
    }
}

/// Recommended levels (start, middle and end third of the run) for some weightings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceSchedule {
    pub ambient_C: f64,
    pub weights: Vec<String>,
    pub thirds: [String; 3],
}

/// A sentence of the source, shown at one ambient temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceNote {
    pub ambient_C: f64,
    pub text: String,
}

fn same(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

impl Reference {
    /// The row named `row` at `ambient_C`, if the source gives one.
    pub fn row(&self, ambient_C: f64, row: &str) -> Option<&ReferenceKpis> {
        self.kpis.iter().find(|k| same(k.ambient_C, ambient_C) && k.row == row)
    }

    /// Whether the source gives any row at `ambient_C`.
    pub fn has_rows(&self, ambient_C: f64) -> bool {
        self.kpis.iter().any(|k| same(k.ambient_C, ambient_C))
    }

    /// The recommended thirds for `weights` at `ambient_C`.
    pub fn schedule(&self, ambient_C: f64, weights: &str) -> Option<&[String; 3]> {
        self.schedules
            .iter()
            .find(|s| same(s.ambient_C, ambient_C) && s.weights.iter().any(|w| w == weights))
            .map(|s| &s.thirds)
    }

    /// The notes at `ambient_C`, in file order.
    pub fn notes_at(&self, ambient_C: f64) -> Vec<&str> {
        self.notes
            .iter()
            .filter(|n| same(n.ambient_C, ambient_C))
            .map(|n| n.text.as_str())
            .collect()
    }
}

/// Parses a reference file. `source` is the caller's source id, put into every span.
pub fn parse_reference(source: u32, text: &str) -> Result<Reference, Vec<Diagnostic>> {
    let mut r = Reader::new(source);
    let mut out = r.reference_document(text);
    if let Some(o) = &mut out {
        o.kpi_keys = std::mem::take(&mut r.reference_keys);
    }
    r.finish(out, "reference")
}

impl Reader {
    fn reference_document(&mut self, text: &str) -> Option<Reference> {
        let (doc, errors) = DeTable::parse_recoverable(text);
        if let Some(e) = errors.into_iter().next() {
            let span = e.span().map(|s| self.span(s)).unwrap_or(Span::new(self.source, 0, 0));
            let msg = e.message().lines().next().unwrap_or("invalid TOML").to_string();
            self.err(codes::TOML, format!("TOML syntax error: {msg}"), span, None);
            return None;
        }
        let root = Spanned::new(doc.span(), DeValue::Table(doc.into_inner()));
        let top = self.fields(&root, "the reference file", &["kirchhoff", "reference"])?;
        let file_start = Span::new(self.source, 0, 0);
        self.version(&top, file_start, "reference", super::REFERENCE_VERSION);
        let Some((_, v)) = top.get("reference") else {
            self.missing("reference", "the reference file", file_start);
            return None;
        };
        let f = self.fields(
            v,
            "[reference]",
            &["label", "source", "kpis", "schedules", "notes", "capacity_factor"],
        )?;
        let mut out = Reference {
            label: "reference".into(),
            ..Reference::default()
        };
        if let Some((_, v)) = f.get("label") {
            out.label = self.string(v)?;
        }
        if let Some((_, v)) = f.get("source") {
            out.source = self.string(v)?;
        }
        for item in self.items(f.get("kpis").map(|x| x.1), "[[reference.kpis]]") {
            if let Some(k) = self.reference_kpis(item) {
                if out.row(k.ambient_C, &k.row).is_some() {
                    let span = self.span(item.span());
                    self.err(
                        codes::DUPLICATE_CASE,
                        format!("two reference rows `{}` at {} °C", k.row, k.ambient_C),
                        span,
                        Some("keep one row per name and ambient temperature".into()),
                    );
                }
                out.kpis.push(k);
            }
        }
        for item in self.items(f.get("schedules").map(|x| x.1), "[[reference.schedules]]") {
            let Some(g) = self.fields(item, "[[reference.schedules]]", &["ambient_C", "weights", "thirds"]) else {
                continue;
            };
            let ambient = self.required(&g, "ambient_C", "[[reference.schedules]]", |r, v| r.number(v));
            let weights = self.required(&g, "weights", "[[reference.schedules]]", |r, v| r.strings(v));
            let thirds = self.required(&g, "thirds", "[[reference.schedules]]", |r, v| {
                let s = r.strings(v)?;
                match <[String; 3]>::try_from(s) {
                    Ok(t) => Some(t),
                    Err(s) => {
                        let span = r.span(v.span());
                        r.invalid(
                            format!("`thirds` needs 3 levels (start, middle, end), got {}", s.len()),
                            span,
                            "write three words, e.g. [\"None\", \"None\", \"High\"]",
                        );
                        None
                    }
                }
            });
            if let (Some(ambient_C), Some(weights), Some(thirds)) = (ambient, weights, thirds) {
                out.schedules.push(ReferenceSchedule {
                    ambient_C,
                    weights,
                    thirds,
                });
            }
        }
        for item in self.items(f.get("notes").map(|x| x.1), "[[reference.notes]]") {
            let Some(g) = self.fields(item, "[[reference.notes]]", &["ambient_C", "text"]) else {
                continue;
            };
            let ambient = self.required(&g, "ambient_C", "[[reference.notes]]", |r, v| r.number(v));
            let text = self.required(&g, "text", "[[reference.notes]]", |r, v| r.string(v));
            if let (Some(ambient_C), Some(text)) = (ambient, text) {
                out.notes.push(ReferenceNote { ambient_C, text });
            }
        }
        if let Some((_, v)) = f.get("capacity_factor") {
            if let Some(g) = self.fields(v, "[reference] capacity_factor", &["temperature_C", "factor"]) {
                let ctx = "[reference] capacity_factor";
                let t = self.required(&g, "temperature_C", ctx, |r, v| r.numbers(v));
                let c = self.required(&g, "factor", ctx, |r, v| r.numbers(v));
                if let (Some(t), Some(c)) = (t, c) {
                    if t.len() != c.len() || t.is_empty() {
                        self.invalid(
                            format!(
                                "`temperature_C` has {} values and `factor` {}; they must pair up",
                                t.len(),
                                c.len()
                            ),
                            g.span,
                            "give one factor per temperature",
                        );
                    } else if t.windows(2).any(|w| w[1] <= w[0]) {
                        let span = g.get("temperature_C").map_or(g.span, |(_, v)| self.span(v.span()));
                        self.invalid(
                            "`temperature_C` must increase strictly",
                            span,
                            "sort the points by temperature",
                        );
                    } else {
                        out.capacity_factor = t.into_iter().zip(c).collect();
                    }
                }
            }
        }
        Some(out)
    }

    /// The tables of an array of tables (`[[x]]`); anything else is a type error.
    fn items<'t, 'i>(&mut self, v: Option<&'t V<'i>>, ctx: &str) -> Vec<&'t V<'i>> {
        match v.map(|v| (v, v.get_ref())) {
            None => Vec::new(),
            Some((_, DeValue::Array(a))) => a.iter().collect(),
            Some((v, _)) => {
                self.type_err(&format!("an array of tables (`{ctx}`)"), v);
                Vec::new()
            }
        }
    }

    fn reference_kpis(&mut self, item: &V) -> Option<ReferenceKpis> {
        let ctx = "[[reference.kpis]]";
        // Every key besides `ambient_C` and `row` is a KPI of the experiment, checked against
        // its `[kpi]` names where both are known (`kirchhoff check`, a run).
        let DeValue::Table(t) = item.get_ref() else {
            self.type_err(&format!("a table for {ctx}"), item);
            return None;
        };
        let g = super::Fields {
            table: t,
            span: self.span(item.span()),
        };
        let ambient_C = self.required(&g, "ambient_C", ctx, |r, v| r.number(v));
        let row = self.required(&g, "row", ctx, |r, v| r.string(v));
        let mut values = Vec::new();
        for (k, v) in t.iter() {
            let key = k.get_ref().as_ref();
            if key == "ambient_C" || key == "row" {
                continue;
            }
            if let Some(x) = self.number(v) {
                values.push((key.to_string(), x));
                self.reference_keys.push((key.to_string(), self.span(k.span())));
            }
        }
        if values.is_empty() && t.len() <= 2 {
            self.err(
                codes::MISSING_KEY,
                "a reference row gives no KPI",
                g.span,
                Some("give KPI values by the experiment's KPI names, e.g. `range_km = 111.1`".into()),
            );
        }
        Some(ReferenceKpis {
            ambient_C: ambient_C?,
            row: row?,
            values,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn code(text: &str) -> String {
        match parse_reference(0, text) {
            Ok(_) => "ok".into(),
            Err(d) => d[0].code.clone(),
        }
    }

    #[test]
    fn a_reference_file_reads_and_answers_lookups() {
        let r = parse_reference(
            0,
            r#"
[kirchhoff]
version = 1
[reference]
label = "paper"
source = "somewhere"
capacity_factor = { temperature_C = [-20.0, 25.0], factor = [0.78, 1.0] }
[[reference.kpis]]
ambient_C = -7.0
row = "none"
range_km = 111.1
[[reference.schedules]]
ambient_C = -7.0
weights = ["A", "B"]
thirds = ["None", "Low", "High"]
[[reference.notes]]
ambient_C = -7.0
text = "a claim"
"#,
        )
        .unwrap();
        assert_eq!(r.label, "paper");
        assert_eq!(r.row(-7.0, "none").and_then(|k| k.value("range_km")), Some(111.1));
        assert!(r.row(-7.0, "none").unwrap().value("energy_Wh_per_km").is_none());
        assert!(r.row(0.0, "none").is_none());
        assert_eq!(r.schedule(-7.0, "B").map(|t| t[2].as_str()), Some("High"));
        assert_eq!(r.notes_at(-7.0), vec!["a claim"]);
        assert_eq!(r.capacity_factor, vec![(-20.0, 0.78), (25.0, 1.0)]);
    }

    #[test]
    fn bad_reference_files_get_their_codes() {
        let head = "[kirchhoff]\nversion = 1\n[reference]\n";
        assert_eq!(code("[reference]\n"), codes::MISSING_VERSION);
        assert_eq!(code(&format!("{head}lable = \"x\"\n")), codes::UNKNOWN_KEY);
        assert_eq!(
            code(&format!("{head}[[reference.kpis]]\nambient_C = -7.0\nrow = \"none\"\n")),
            codes::MISSING_KEY
        );
        assert_eq!(
            code(&format!(
                "{head}[[reference.kpis]]\nambient_C = -7.0\nrow = \"none\"\nrange_km = \"111\"\n"
            )),
            codes::WRONG_TYPE
        );
        assert_eq!(
            code(&format!(
                "{head}[[reference.schedules]]\nambient_C = 0.0\nweights = [\"A\"]\nthirds = [\"None\"]\n"
            )),
            codes::INVALID_VALUE
        );
        assert_eq!(
            code(&format!(
                "{head}capacity_factor = {{ temperature_C = [0.0, -1.0], factor = [1.0, 1.0] }}\n"
            )),
            codes::INVALID_VALUE
        );
        let dup = "[[reference.kpis]]\nambient_C = 0.0\nrow = \"a\"\nrange_km = 1.0\n";
        assert_eq!(code(&format!("{head}{dup}{dup}")), codes::DUPLICATE_CASE);
        assert_eq!(code("[kirchhoff\n"), codes::TOML);
    }
}
