//! The regression test file (`NAME.test.toml`, beside the systems it tests), read with the
//! span of every key and value so that each problem is a diagnostic at its place.
//!
//! ```toml
//! [kirchhoff]
//! version = 1
//!
//! [tolerance]                    # defaults of every case of the file
//! rel = 1e-3                     # of the reference's range (max - min)
//! abs = 1e-6                     # floor, in the variable's SI unit
//! time = 5.0                     # s, the tube's half-width in time
//!
//! [[regression]]
//! name = "thermostat"            # also the reference's file name
//! system = "thermostat.toml"     # relative to this file
//! stop = 7200.0                  # s (start = 0.0 by default)
//! interval = 20.0                # s between reference samples (default: 1/200 of the run)
//! vars = ["room.T", { name = "heater.on", abs = 0.5 }, "loss.*"]
//! set = { T_out = "-5degC" }     # parameter values, as `simulate --set`
//! events = true                  # compare the event instants too
//! kpis = { E_heat = { var = "heater.E", of = "final" } }
//! tolerance = { time = 10.0 }    # this case's own tolerances
//! # rtol = 1e-6, atol = 1e-6, method = "bdf", reference = "references/thermostat.csv"
//! ```

use std::ops::Range;
use std::path::{Path, PathBuf};

use kirchhoff_dae::{Diagnostic, Span};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use super::tube::Tolerance;
use crate::codes;
use crate::Method;

/// The file format version this build reads.
pub const SUPPORTED_VERSION: i64 = 1;

/// The default tolerances: a thousandth of each variable's range, and in time a thousandth of
/// the run.
pub const DEFAULT_REL: f64 = 1e-3;
pub const DEFAULT_ABS: f64 = 1e-6;
pub const DEFAULT_TIME_FRACTION: f64 = 1e-3;

/// A parsed test file.
#[derive(Clone, Debug)]
pub struct TestFile {
    pub path: PathBuf,
    pub cases: Vec<Case>,
}

/// Tolerances as written, each optional so a case can override some of the file's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TolSpec {
    pub rel: Option<f64>,
    pub abs: Option<f64>,
    pub time: Option<f64>,
}

impl TolSpec {
    /// `self` where set, else `base`.
    pub fn over(self, base: TolSpec) -> TolSpec {
        TolSpec {
            rel: self.rel.or(base.rel),
            abs: self.abs.or(base.abs),
            time: self.time.or(base.time),
        }
    }

    /// The tolerance with the defaults filled in, for a run of `duration` seconds.
    pub fn resolve(self, duration: f64) -> Tolerance {
        Tolerance {
            rel: self.rel.unwrap_or(DEFAULT_REL),
            abs: self.abs.unwrap_or(DEFAULT_ABS),
            time: self.time.unwrap_or(DEFAULT_TIME_FRACTION * duration),
        }
    }
}

/// One entry of `vars`: a name or glob, with its own tolerances.
#[derive(Clone, Debug, PartialEq)]
pub struct VarSpec {
    pub pattern: String,
    pub tol: TolSpec,
    pub span: Span,
}

/// What a KPI takes of its variable's curve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KpiOf {
    Initial,
    Final,
    Min,
    Max,
    Mean,
    Integral,
}

impl KpiOf {
    pub const ALL: [(&'static str, KpiOf); 6] = [
        ("final", KpiOf::Final),
        ("initial", KpiOf::Initial),
        ("min", KpiOf::Min),
        ("max", KpiOf::Max),
        ("mean", KpiOf::Mean),
        ("integral", KpiOf::Integral),
    ];

    pub fn as_str(self) -> &'static str {
        KpiOf::ALL.iter().find(|(_, k)| *k == self).map_or("", |(w, _)| w)
    }
}

/// A key performance indicator: one number of a variable's curve, compared with
/// `|actual - reference| <= max(abs, rel · |reference|)`.
#[derive(Clone, Debug, PartialEq)]
pub struct KpiSpec {
    pub name: String,
    pub var: String,
    pub of: KpiOf,
    pub rel: Option<f64>,
    pub abs: Option<f64>,
    pub span: Span,
}

/// One `[[regression]]` case.
#[derive(Clone, Debug)]
pub struct Case {
    pub name: String,
    pub doc: Option<String>,
    /// The system file, resolved against the test file's directory.
    pub system: PathBuf,
    pub start: f64,
    pub stop: f64,
    pub interval: f64,
    pub vars: Vec<VarSpec>,
    /// Parameter values as text (`-5degC`), with the span of each name.
    pub set: Vec<(String, String, Span)>,
    pub events: bool,
    pub kpis: Vec<KpiSpec>,
    /// The case's tolerances over the file's.
    pub tol: TolSpec,
    pub rtol: f64,
    pub atol: f64,
    pub method: Method,
    /// The reference series (CSV), resolved against the test file's directory; the events
    /// and KPIs go beside it (`NAME.events.csv`, `NAME.kpis.csv`).
    pub reference: PathBuf,
    /// An experiment case: the experiment file, whose KPI table (`kpis.csv`) is compared cell
    /// by cell with the reference; the system-run fields above are then unused.
    pub experiment: Option<PathBuf>,
    pub span: Span,
}

impl Case {
    pub fn events_file(&self) -> PathBuf {
        sibling(&self.reference, "events.csv")
    }

    pub fn kpis_file(&self) -> PathBuf {
        sibling(&self.reference, "kpis.csv")
    }
}

/// `dir/NAME.csv` → `dir/NAME.{suffix}`.
fn sibling(reference: &Path, suffix: &str) -> PathBuf {
    let stem = reference
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    reference.with_file_name(format!("{stem}.{suffix}"))
}

/// Parses a test file; `source` is the id put into every span, `path` the file (for resolving
/// the systems and references). Returns every problem found if the file is not usable.
pub fn parse_test_file(source: u32, path: &Path, text: &str) -> Result<TestFile, Vec<Diagnostic>> {
    let mut r = Reader {
        source,
        diags: Vec::new(),
    };
    let dir = path.parent().unwrap_or(Path::new("")).to_path_buf();
    let cases = r.document(text, &dir);
    match cases {
        Some(cases) if r.diags.is_empty() => Ok(TestFile {
            path: path.to_path_buf(),
            cases,
        }),
        _ => {
            if r.diags.is_empty() {
                r.diags.push(Diagnostic::error(
                    codes::TEST_TOML,
                    "the test file could not be read",
                    Span::new(source, 0, 0),
                ));
            }
            Err(r.diags)
        }
    }
}

type V<'i> = Spanned<DeValue<'i>>;

struct Reader {
    source: u32,
    diags: Vec<Diagnostic>,
}

/// The keys of a table, looked up by name.
struct Fields<'t, 'i> {
    table: &'t DeTable<'i>,
    span: Span,
}

impl<'t, 'i> Fields<'t, 'i> {
    fn get(&self, name: &str) -> Option<&'t V<'i>> {
        self.table.iter().find(|(k, _)| k.get_ref() == name).map(|(_, v)| v)
    }
}

const CASE_KEYS: &[&str] = &[
    "name",
    "doc",
    "system",
    "experiment",
    "start",
    "stop",
    "interval",
    "vars",
    "set",
    "events",
    "kpis",
    "tolerance",
    "rtol",
    "atol",
    "method",
    "reference",
];

impl Reader {
    fn span(&self, r: Range<usize>) -> Span {
        Span::new(self.source, r.start as u32, r.end as u32)
    }

    fn err(&mut self, code: &str, msg: impl Into<String>, span: Span, help: Option<String>) {
        let mut d = Diagnostic::error(code, msg, span);
        d.help = help;
        self.diags.push(d);
    }

    fn type_err(&mut self, what: &str, v: &V) {
        let span = self.span(v.span());
        self.err(
            codes::TEST_TYPE,
            format!("expected {what}, found {}", v.get_ref().type_str()),
            span,
            None,
        );
    }

    fn invalid(&mut self, msg: impl Into<String>, span: Span, help: impl Into<String>) {
        self.err(codes::TEST_INVALID, msg, span, Some(help.into()));
    }

    fn fields<'t, 'i>(&mut self, v: &'t V<'i>, ctx: &str, allowed: &[&str]) -> Option<Fields<'t, 'i>> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err(&format!("a table for {ctx}"), v);
            return None;
        };
        for (k, _) in t.iter() {
            if !allowed.contains(&k.get_ref().as_ref()) {
                let span = self.span(k.span());
                let help = kirchhoff_syntax::doc::suggest(k.get_ref(), allowed.iter().copied())
                    .unwrap_or_else(|| format!("allowed keys: {}", allowed.join(", ")));
                self.err(
                    codes::TEST_UNKNOWN_KEY,
                    format!("unknown key `{}` in {ctx}", k.get_ref()),
                    span,
                    Some(help),
                );
            }
        }
        Some(Fields {
            table: t,
            span: self.span(v.span()),
        })
    }

    fn missing(&mut self, key: &str, ctx: &str, span: Span) {
        self.err(
            codes::TEST_MISSING_KEY,
            format!("missing key `{key}` in {ctx}"),
            span,
            Some(format!("add `{key} = ...` to {ctx}")),
        );
    }

    fn string(&mut self, v: &V) -> Option<String> {
        match v.get_ref() {
            DeValue::String(s) => Some(s.to_string()),
            _ => {
                self.type_err("a string", v);
                None
            }
        }
    }

    fn boolean(&mut self, v: &V) -> Option<bool> {
        match v.get_ref() {
            DeValue::Boolean(b) => Some(*b),
            _ => {
                self.type_err("true or false", v);
                None
            }
        }
    }

    fn number(&mut self, v: &V) -> Option<f64> {
        let x = match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix())
                .ok()
                .map(|x| x as f64),
            DeValue::Float(f) => f.as_str().replace('_', "").parse::<f64>().ok(),
            _ => {
                self.type_err("a number", v);
                return None;
            }
        };
        match x {
            Some(x) if x.is_finite() => Some(x),
            _ => {
                let span = self.span(v.span());
                self.invalid("the number is not finite", span, "use a finite number");
                None
            }
        }
    }

    /// A number `>= 0` (`> 0` if `strict`).
    fn non_negative(&mut self, v: &V, what: &str, strict: bool) -> Option<f64> {
        let x = self.number(v)?;
        if x < 0.0 || (strict && x == 0.0) {
            let span = self.span(v.span());
            let bound = if strict { "> 0" } else { ">= 0" };
            self.invalid(
                format!("{what} must be {bound}, got {x}"),
                span,
                format!("use a value {bound}"),
            );
            return None;
        }
        Some(x)
    }

    fn tolerance(&mut self, v: &V, ctx: &str) -> TolSpec {
        let Some(f) = self.fields(v, ctx, &["rel", "abs", "time"]) else {
            return TolSpec::default();
        };
        self.tol_fields(&f)
    }

    /// `rel`, `abs` and `time` of a table (other keys are the caller's to check).
    fn tol_fields(&mut self, f: &Fields) -> TolSpec {
        let mut t = TolSpec::default();
        for (key, slot) in [("rel", &mut t.rel), ("abs", &mut t.abs), ("time", &mut t.time)] {
            if let Some(v) = f.get(key) {
                *slot = self.non_negative(v, &format!("tolerance `{key}`"), false);
            }
        }
        t
    }

    fn document(&mut self, text: &str, dir: &Path) -> Option<Vec<Case>> {
        let (doc, errors) = DeTable::parse_recoverable(text);
        if !errors.is_empty() {
            use kirchhoff_syntax::doc::{more_toml_errors, MAX_TOML_ERRORS};
            let n = errors.len();
            for e in errors.into_iter().take(MAX_TOML_ERRORS) {
                let span = e.span().map(|s| self.span(s)).unwrap_or(Span::new(self.source, 0, 0));
                let msg = e.message().lines().next().unwrap_or("invalid TOML").to_string();
                self.err(codes::TEST_TOML, format!("TOML syntax error: {msg}"), span, None);
            }
            if let (true, Some(last)) = (n > MAX_TOML_ERRORS, self.diags.last_mut()) {
                last.notes.push(more_toml_errors(n - MAX_TOML_ERRORS));
            }
            return None;
        }
        let root = Spanned::new(doc.span(), DeValue::Table(doc.into_inner()));
        let top = self.fields(&root, "the test file", &["kirchhoff", "tolerance", "regression"])?;
        let file_start = Span::new(self.source, 0, 0);
        match top.get("kirchhoff") {
            None => self.err(
                codes::TEST_VERSION,
                "missing `[kirchhoff]` table with the format version",
                file_start,
                Some("start the file with `[kirchhoff]` and `version = 1`".into()),
            ),
            Some(v) => {
                if let Some(f) = self.fields(v, "[kirchhoff]", &["version"]) {
                    match f.get("version") {
                        None => self.missing("version", "[kirchhoff]", f.span),
                        Some(v) => {
                            if let Some(n) = self.number(v) {
                                if n != SUPPORTED_VERSION as f64 {
                                    let span = self.span(v.span());
                                    self.err(
                                        codes::TEST_VERSION,
                                        format!("unsupported test file version {n}"),
                                        span,
                                        Some("this build reads `version = 1`".into()),
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
        let file_tol = match top.get("tolerance") {
            Some(v) => self.tolerance(v, "[tolerance]"),
            None => TolSpec::default(),
        };
        let Some(list) = top.get("regression") else {
            self.err(
                codes::TEST_MISSING_KEY,
                "the test file declares no `[[regression]]` case",
                file_start,
                Some("add a case: `[[regression]]` with `name`, `system`, `stop` and `vars`".into()),
            );
            return None;
        };
        let DeValue::Array(items) = list.get_ref() else {
            self.type_err("an array of tables (`[[regression]]`)", list);
            return None;
        };
        let mut cases: Vec<Case> = Vec::new();
        for item in items.iter() {
            if let Some(c) = self.case(item, dir, file_tol) {
                if let Some(first) = cases.iter().find(|o| o.name == c.name) {
                    let d = Diagnostic::error(
                        codes::TEST_DUPLICATE,
                        format!("a second case named `{}`", c.name),
                        c.span,
                    )
                    .with_label(first.span, "the first one")
                    .with_help("give every case of a file its own name (it names the reference file)");
                    self.diags.push(d);
                    continue;
                }
                cases.push(c);
            }
        }
        Some(cases)
    }

    fn case(&mut self, v: &V, dir: &Path, file_tol: TolSpec) -> Option<Case> {
        let f = self.fields(v, "[[regression]]", CASE_KEYS)?;
        let before = self.diags.len();
        let name_v = f.get("name");
        let name = match name_v {
            Some(v) => self.string(v),
            None => {
                self.missing("name", "[[regression]]", f.span);
                None
            }
        };
        let ctx = match &name {
            Some(n) => format!("case `{n}`"),
            None => "[[regression]]".into(),
        };
        if let (Some(n), Some(v)) = (&name, name_v) {
            let ok = !n.is_empty() && n.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
            if !ok || n.starts_with('.') {
                let span = self.span(v.span());
                self.invalid(
                    format!("case name `{n}` is not a plain file name"),
                    span,
                    "use letters, digits, `_`, `-` and `.` (the name is the reference's file name)",
                );
            }
        }
        if let Some(v) = f.get("experiment") {
            return self.experiment_case(&f, v, name, dir, file_tol, before);
        }
        let system = match f.get("system") {
            Some(v) => self.string(v),
            None => {
                self.missing("system", &ctx, f.span);
                None
            }
        };
        let start = f.get("start").and_then(|v| self.number(v)).unwrap_or(0.0);
        let stop = match f.get("stop") {
            Some(v) => {
                let s = self.number(v);
                if let Some(s) = s.filter(|s| *s <= start) {
                    let span = self.span(v.span());
                    self.invalid(
                        format!("stop = {s} is not after start = {start}"),
                        span,
                        "give a stop time after the start time, in seconds",
                    );
                }
                s
            }
            None => {
                self.missing("stop", &ctx, f.span);
                None
            }
        };
        let duration = stop.map_or(1.0, |s| (s - start).max(0.0));
        let interval = match f.get("interval") {
            Some(v) => {
                let dt = self.non_negative(v, "interval", true);
                if let Some(dt) = dt.filter(|dt| duration / dt > 1e6) {
                    let span = self.span(v.span());
                    self.invalid(
                        format!("interval = {dt} s gives more than 10^6 samples"),
                        span,
                        "a reference needs a few hundred samples; use a longer interval",
                    );
                }
                dt
            }
            None => Some(duration / 200.0),
        };
        let vars = match f.get("vars") {
            Some(v) => self.vars(v),
            None => {
                self.missing("vars", &ctx, f.span);
                None
            }
        };
        let set = f.get("set").map(|v| self.set(v)).unwrap_or_default();
        let events = f.get("events").and_then(|v| self.boolean(v)).unwrap_or(false);
        let kpis = f.get("kpis").map(|v| self.kpis(v)).unwrap_or_default();
        let tol = f
            .get("tolerance")
            .map(|v| self.tolerance(v, &format!("the tolerance of {ctx}")))
            .unwrap_or_default()
            .over(file_tol);
        let rtol = f
            .get("rtol")
            .and_then(|v| self.non_negative(v, "rtol", true))
            .unwrap_or(1e-6);
        let atol = f
            .get("atol")
            .and_then(|v| self.non_negative(v, "atol", true))
            .unwrap_or(1e-6);
        let method = match f.get("method") {
            None => Method::Bdf,
            Some(v) => match self.string(v).as_deref() {
                Some("bdf") => Method::Bdf,
                Some("esdirk34") => Method::Esdirk34,
                Some(other) => {
                    let span = self.span(v.span());
                    self.invalid(format!("unknown method `{other}`"), span, "use \"bdf\" or \"esdirk34\"");
                    Method::Bdf
                }
                None => Method::Bdf,
            },
        };
        let doc = f.get("doc").and_then(|v| self.string(v));
        let reference = match f.get("reference") {
            Some(v) => self.string(v).map(|r| {
                if !r.ends_with(".csv") {
                    let span = self.span(v.span());
                    self.invalid(
                        format!("reference `{r}` is not a .csv file"),
                        span,
                        "name the reference series `DIR/NAME.csv`",
                    );
                }
                dir.join(r)
            }),
            None => name.as_ref().map(|n| dir.join("references").join(format!("{n}.csv"))),
        };
        if self.diags.len() > before {
            return None;
        }
        Some(Case {
            name: name?,
            doc,
            system: dir.join(system?),
            start,
            stop: stop?,
            interval: interval?,
            vars: vars?,
            set,
            events,
            kpis,
            tol,
            rtol,
            atol,
            method,
            reference: reference?,
            experiment: None,
            span: f.span,
        })
    }

    /// A case that runs an experiment file and compares its KPI table: only `name`, `doc`,
    /// `tolerance` and `reference` go with `experiment`.
    fn experiment_case(
        &mut self,
        f: &Fields,
        v: &V,
        name: Option<String>,
        dir: &Path,
        file_tol: TolSpec,
        before: usize,
    ) -> Option<Case> {
        let path = self.string(v);
        for (k, _) in f.table.iter() {
            let key = k.get_ref().as_ref();
            if !["name", "doc", "experiment", "tolerance", "reference"].contains(&key) && CASE_KEYS.contains(&key) {
                let span = self.span(k.span());
                self.invalid(
                    format!("`{key}` does not apply to an experiment case"),
                    span,
                    "an experiment case compares the experiment's KPI table under `tolerance` (`rel`, `abs`); \
                     its system, scenario and solver are the experiment's",
                );
            }
        }
        let tol = f
            .get("tolerance")
            .map(|v| self.tolerance(v, "the tolerance of an experiment case"))
            .unwrap_or_default()
            .over(file_tol);
        let doc = f.get("doc").and_then(|v| self.string(v));
        let reference = match f.get("reference") {
            Some(v) => self.string(v).map(|r| dir.join(r)),
            None => name.as_ref().map(|n| dir.join("references").join(format!("{n}.csv"))),
        };
        if self.diags.len() > before {
            return None;
        }
        let experiment = dir.join(path?);
        Some(Case {
            name: name?,
            doc,
            system: experiment.clone(),
            start: 0.0,
            stop: 0.0,
            interval: 0.0,
            vars: Vec::new(),
            set: Vec::new(),
            events: false,
            kpis: Vec::new(),
            tol,
            rtol: 0.0,
            atol: 0.0,
            method: Method::Bdf,
            reference: reference?,
            experiment: Some(experiment),
            span: f.span,
        })
    }

    fn vars(&mut self, v: &V) -> Option<Vec<VarSpec>> {
        let DeValue::Array(a) = v.get_ref() else {
            self.type_err("an array of names or `{ name = ..., abs = ... }` tables", v);
            return None;
        };
        if a.is_empty() {
            let span = self.span(v.span());
            self.invalid("`vars` is empty", span, "name at least one variable to compare");
            return None;
        }
        let mut out = Vec::new();
        for x in a.iter() {
            let span = self.span(x.span());
            match x.get_ref() {
                DeValue::String(s) => out.push(VarSpec {
                    pattern: s.to_string(),
                    tol: TolSpec::default(),
                    span,
                }),
                DeValue::Table(_) => {
                    let f = self.fields(x, "a `vars` entry", &["name", "rel", "abs", "time"])?;
                    let tol = self.tol_fields(&f);
                    match f.get("name") {
                        Some(n) => {
                            let pattern = self.string(n)?;
                            out.push(VarSpec {
                                pattern,
                                tol,
                                span: self.span(n.span()),
                            });
                        }
                        None => self.missing("name", "a `vars` entry", span),
                    }
                }
                _ => self.type_err("a variable name or a `{ name = ..., abs = ... }` table", x),
            }
        }
        Some(out)
    }

    /// `set = { NAME = VALUE }`: a number (SI) or text with a unit (`"-5degC"`), checked
    /// against the system when the case runs.
    fn set(&mut self, v: &V) -> Vec<(String, String, Span)> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of parameter values (`set = { T_out = \"-5degC\" }`)", v);
            return Vec::new();
        };
        let mut out = Vec::new();
        for (k, x) in t.iter() {
            let text = match x.get_ref() {
                DeValue::String(s) => Some(s.to_string()),
                DeValue::Integer(_) | DeValue::Float(_) => self.number(x).map(|n| format!("{n}")),
                _ => {
                    self.type_err("a number or a value with a unit such as \"-5degC\"", x);
                    None
                }
            };
            if let Some(text) = text {
                out.push((k.get_ref().to_string(), text, self.span(k.span())));
            }
        }
        out
    }

    fn kpis(&mut self, v: &V) -> Vec<KpiSpec> {
        let DeValue::Table(t) = v.get_ref() else {
            self.type_err("a table of KPIs (`NAME = { var = ..., of = ... }`)", v);
            return Vec::new();
        };
        let mut out = Vec::new();
        for (k, x) in t.iter() {
            let ctx = format!("KPI `{}`", k.get_ref());
            let Some(f) = self.fields(x, &ctx, &["var", "of", "rel", "abs"]) else {
                continue;
            };
            let var = match f.get("var") {
                Some(v) => self.string(v),
                None => {
                    self.missing("var", &ctx, f.span);
                    None
                }
            };
            let of = match f.get("of") {
                Some(v) => self
                    .string(v)
                    .and_then(|w| match KpiOf::ALL.iter().find(|(n, _)| *n == w) {
                        Some((_, k)) => Some(*k),
                        None => {
                            let span = self.span(v.span());
                            let words: Vec<&str> = KpiOf::ALL.iter().map(|(n, _)| *n).collect();
                            let help = kirchhoff_syntax::doc::suggest(&w, words.iter().copied())
                                .unwrap_or_else(|| format!("use one of {}", words.join(", ")));
                            self.invalid(format!("unknown KPI kind `{w}`"), span, help);
                            None
                        }
                    }),
                None => Some(KpiOf::Final),
            };
            let rel = f.get("rel").and_then(|v| self.non_negative(v, "KPI `rel`", false));
            let abs = f.get("abs").and_then(|v| self.non_negative(v, "KPI `abs`", false));
            if let (Some(var), Some(of)) = (var, of) {
                out.push(KpiSpec {
                    name: k.get_ref().to_string(),
                    var,
                    of,
                    rel,
                    abs,
                    span: self.span(k.span()),
                });
            }
        }
        out
    }
}
