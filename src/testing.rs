//! Helpers for teams that test their models in Rust (feature `testing`): an assertion that a
//! run stays inside the tube around a stored reference, and a rounded, human-readable digest
//! of a run for `insta::assert_snapshot!`, whose diffs stay reviewable because solver noise
//! below the rounding never shows.
//!
//! ```no_run
//! use kirchhoff::testing::{assert_reference, digest, Tolerance};
//! let model = kirchhoff::Session::new().compile_file("systems/examples/thermostat.toml")?;
//! let spec = kirchhoff::SimSpec { t_end: 7200.0, interval: Some(60.0), ..Default::default() };
//! let out = model.simulate_rows(&model.params(), &spec, true)?;
//! // KIRCHHOFF_BLESS=1 cargo test writes the reference instead of comparing with it.
//! assert_reference(&out, &model, "tests/references/thermostat.csv", Tolerance { rel: 1e-3, abs: 1e-6, time: 10.0 });
//! println!("{}", digest(&out, &model));
//! # Ok::<(), kirchhoff::Error>(())
//! ```

use std::fmt::Write as _;
use std::path::Path;

use crate::regression::results;
use crate::regression::run::{compare_series, series_of};
use crate::{Model, SimOutput};

pub use crate::regression::Tolerance;

/// Compares every recorded variable of `out` with the reference CSV at `reference` under the
/// tube `tol`; `Err` holds a report of what differs (worst first). With the environment
/// variable `KIRCHHOFF_BLESS=1` the reference is written (atomically) instead.
pub fn check_reference(
    out: &SimOutput,
    model: &Model,
    reference: impl AsRef<Path>,
    tol: Tolerance,
) -> Result<(), String> {
    let path = reference.as_ref();
    let actual = series_of(out, model, out.names()).map_err(|e| e.to_string())?;
    if std::env::var("KIRCHHOFF_BLESS").is_ok_and(|v| v == "1") {
        return crate::atomic_write(path, results::series_csv(&actual).as_bytes())
            .map_err(|e| format!("cannot write `{}`: {e}", path.display()));
    }
    let stored = results::read_series(path).map_err(|e| e.to_string())?;
    let tols = vec![tol; actual.names.len()];
    let (_, findings) = compare_series(&stored, &actual, &tols);
    if findings.is_empty() {
        return Ok(());
    }
    let mut s = format!("the run differs from `{}`:\n", path.display());
    for f in &findings {
        let _ = writeln!(s, "  {} {}", f.subject, f.text);
    }
    s.push_str("  (KIRCHHOFF_BLESS=1 re-records the reference once the change is intended)");
    Err(s)
}

/// [`check_reference`] that panics with its report.
#[track_caller]
pub fn assert_reference(out: &SimOutput, model: &Model, reference: impl AsRef<Path>, tol: Tolerance) {
    if let Err(report) = check_reference(out, model, reference, tol) {
        panic!("{report}");
    }
}

/// `x` rounded to `digits` significant digits, in its shortest form (`-0` as `0`).
pub fn round_to(x: f64, digits: usize) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return if x == 0.0 { 0.0 } else { x };
    }
    let r: f64 = format!("{x:.*e}", digits.clamp(1, 17) - 1).parse().unwrap_or(x);
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// A digest of a run to four significant digits: see [`digest_with`].
pub fn digest(out: &SimOutput, model: &Model) -> String {
    digest_with(out, model, 4, &[])
}

/// A rounded, line-per-variable digest of a run: the time span, the event instants, each
/// variable's initial and final value and extrema, and the given KPIs
/// `(name, value, unit)`; every number to `digits` significant digits.
pub fn digest_with(out: &SimOutput, model: &Model, digits: usize, kpis: &[(&str, f64, &str)]) -> String {
    let r = |x: f64| format!("{}", round_to(x, digits));
    let t = out.time();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "time {} s to {} s, {} samples, {} events",
        r(*t.first().unwrap_or(&0.0)),
        r(*t.last().unwrap_or(&0.0)),
        t.len(),
        out.event_times().len()
    );
    if !out.event_times().is_empty() {
        const SHOWN: usize = 20;
        let ev: Vec<String> = out.event_times().iter().take(SHOWN).map(|x| r(*x)).collect();
        let more = out.event_times().len().saturating_sub(SHOWN);
        let tail = if more > 0 {
            format!(" ... ({more} more)")
        } else {
            String::new()
        };
        let _ = writeln!(s, "events [s]: {}{tail}", ev.join(", "));
    }
    for name in out.names() {
        let v = out.series(name).expect("a recorded name");
        let unit = model.unit_of(name);
        let label = if unit.is_empty() {
            name.clone()
        } else {
            format!("{name} [{unit}]")
        };
        if v.is_empty() {
            let _ = writeln!(s, "{label}: no samples");
            continue;
        }
        // Extrema without their times: a value reached again and again (a thermostat's band)
        // would make the time of the first one hang on solver noise.
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let _ = writeln!(
            s,
            "{label}: initial {}, final {}, min {}, max {}",
            r(v[0]),
            r(v[v.len() - 1]),
            r(min),
            r(max)
        );
    }
    for (name, value, unit) in kpis {
        let u = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let _ = writeln!(s, "kpi {name} = {}{u}", r(*value));
    }
    s
}
