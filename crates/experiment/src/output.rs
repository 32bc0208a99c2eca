//! Writing results: an interrupted run never leaves a complete-looking result.
//!
//! Layout of the output directory `DIR`:
//!
//! - `checkpoints/`: DP cost-matrix checkpoints (kept, so a re-run resumes or reuses them);
//! - `.tmp-<pid>/`: staging area of the running process;
//! - result files (`kpis.csv`, `kpis.md`, `schedules.csv`, `reconstruction.csv`, `exhaustive.csv`, `report.md`,
//!   `series/`, `plots/`, `inputs/`), moved from the staging area only after all were written;
//! - `manifest.json`, written last (temporary file + rename): its presence marks a complete run;
//! - `.lock`: the advisory lock (`flock`) a run holds on the directory from start to finish, with
//!   the holder's process id as its text. A second run into the same directory refuses with
//!   `experiment::E106` instead of interleaving; the operating system releases the lock when the
//!   holder exits, however it dies, so a killed run leaves no stale lock.
//!
//! A new run first takes the lock, then deletes the previous `manifest.json` and the files it
//! lists, so that stale results never sit next to a missing manifest, and the staging areas of
//! killed runs (under the lock no other run can own them).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::crashpoint::{self, Phase};
use crate::error::ExperimentError;
use crate::report;
use crate::runner::{amb_tag, file_stem, Results};
use crate::schema::Experiment;

/// Name of the completion marker.
pub const MANIFEST: &str = "manifest.json";

/// The manifest: every result file with its size and FNV-1a 64 hash (an integrity check, not
/// a cryptographic one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Crate version that wrote the results.
    pub version: String,
    /// Back-end model id.
    pub model_id: String,
    /// `(relative path, bytes, hash as 16 hex digits)`, sorted by path.
    pub files: Vec<(String, u64, String)>,
}

/// Name of the lock file.
pub const LOCK: &str = ".lock";

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> ExperimentError + '_ {
    move |e| ExperimentError::Io {
        path: path.to_path_buf(),
        reason: with_hint(&e),
    }
}

/// The error text with a help line for the failures a user can fix (full disk, permissions).
fn with_hint(e: &std::io::Error) -> String {
    use std::io::ErrorKind;
    let hint = match e.kind() {
        ErrorKind::StorageFull | ErrorKind::FileTooLarge | ErrorKind::QuotaExceeded => {
            "free space on that file system or write to another directory; no result was completed"
        }
        ErrorKind::PermissionDenied | ErrorKind::ReadOnlyFilesystem => {
            "the directory is not writable; choose another output directory"
        }
        _ => return e.to_string(),
    };
    format!("{e}\n  help: {hint}")
}

/// Takes the directory's lock without waiting, or reports who holds it.
fn lock(root: &Path) -> Result<fs::File, ExperimentError> {
    let path = root.join(LOCK);
    // Not truncated on open: the holder's pid stays readable for the error message.
    let mut f = fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io_err(&path))?;
    if !try_lock(&f).map_err(io_err(&path))? {
        let holder = fs::read_to_string(&path).unwrap_or_default().trim().to_string();
        return Err(ExperimentError::Locked {
            dir: root.to_path_buf(),
            holder: if holder.is_empty() {
                String::new()
            } else {
                format!(" (process {holder})")
            },
        });
    }
    f.set_len(0).map_err(io_err(&path))?;
    f.write_all(format!("{}\n", std::process::id()).as_bytes())
        .map_err(io_err(&path))?;
    Ok(f)
}

#[cfg(unix)]
fn try_lock(f: &fs::File) -> std::io::Result<bool> {
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock(2) on a descriptor that `f` keeps open.
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

/// Without `flock` the directory is not locked (the workspace's minimum Rust has no portable
/// file lock in `std`).
#[cfg(not(unix))]
fn try_lock(_: &fs::File) -> std::io::Result<bool> {
    Ok(true)
}

/// FNV-1a 64-bit hash.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// An output directory being written.
pub struct OutputDir {
    root: PathBuf,
    staging: PathBuf,
    checkpoints: PathBuf,
    files: Vec<(String, Vec<u8>)>,
    finished: bool,
    /// Held until the output directory is dropped; closing it releases the lock.
    _lock: fs::File,
}

impl OutputDir {
    /// Prepares `root`: creates it, takes its lock (`experiment::E106` if another run holds
    /// it), removes a previous complete result and killed runs' staging areas, and creates
    /// `checkpoints/` and the staging directory.
    pub fn begin(root: &Path) -> Result<OutputDir, ExperimentError> {
        fs::create_dir_all(root).map_err(io_err(root))?;
        let lock = lock(root)?;
        let manifest = root.join(MANIFEST);
        if manifest.exists() {
            let old: Option<Manifest> = fs::read(&manifest).ok().and_then(|b| serde_json::from_slice(&b).ok());
            fs::remove_file(&manifest).map_err(io_err(&manifest))?;
            for (rel, _, _) in old.map(|m| m.files).unwrap_or_default() {
                // Only paths this crate wrote (relative, no parent components) are removed.
                if Path::new(&rel)
                    .components()
                    .all(|c| matches!(c, std::path::Component::Normal(_)))
                {
                    let _ = fs::remove_file(root.join(rel));
                }
            }
        }
        // Staging areas left by killed runs: the lock says no live run owns them.
        for entry in fs::read_dir(root).map_err(io_err(root))?.flatten() {
            if entry.file_name().to_string_lossy().starts_with(".tmp-") && entry.path().is_dir() {
                let p = entry.path();
                fs::remove_dir_all(&p).map_err(io_err(&p))?;
            }
        }
        let checkpoints = root.join("checkpoints");
        fs::create_dir_all(&checkpoints).map_err(io_err(&checkpoints))?;
        let staging = root.join(format!(".tmp-{}", std::process::id()));
        fs::create_dir_all(&staging).map_err(io_err(&staging))?;
        Ok(OutputDir {
            root: root.to_path_buf(),
            staging,
            checkpoints,
            files: Vec::new(),
            finished: false,
            _lock: lock,
        })
    }

    /// Where DP checkpoints go.
    pub fn checkpoint_dir(&self) -> &Path {
        &self.checkpoints
    }

    /// Writes a result file (relative path with `/` separators) into the staging area.
    pub fn write(&mut self, rel: &str, bytes: Vec<u8>) -> Result<(), ExperimentError> {
        let path = self.staging.join(rel);
        if let Some(parent) = path.parent() {
            fs::create_dir_all(parent).map_err(io_err(parent))?;
        }
        let mut f = fs::File::create(&path).map_err(io_err(&path))?;
        f.write_all(&bytes).map_err(io_err(&path))?;
        f.sync_all().map_err(io_err(&path))?;
        self.files.push((rel.to_string(), bytes));
        crashpoint::reached(Phase::Output);
        Ok(())
    }

    /// Moves the staged files into place and writes the manifest last.
    pub fn finish(mut self, model_id: &str) -> Result<(), ExperimentError> {
        let mut entries = Vec::new();
        for (rel, bytes) in &self.files {
            let from = self.staging.join(rel);
            let to = self.root.join(rel);
            if let Some(parent) = to.parent() {
                fs::create_dir_all(parent).map_err(io_err(parent))?;
            }
            fs::rename(&from, &to).map_err(io_err(&to))?;
            crashpoint::reached(Phase::Output);
            entries.push((rel.clone(), bytes.len() as u64, format!("{:016x}", fnv1a(bytes))));
        }
        entries.sort();
        let manifest = Manifest {
            version: env!("CARGO_PKG_VERSION").to_string(),
            model_id: model_id.to_string(),
            files: entries,
        };
        let json = serde_json::to_vec_pretty(&manifest).map_err(|e| ExperimentError::Io {
            path: self.root.join(MANIFEST),
            reason: e.to_string(),
        })?;
        let tmp = self.staging.join(MANIFEST);
        {
            let mut f = fs::File::create(&tmp).map_err(io_err(&tmp))?;
            f.write_all(&json).map_err(io_err(&tmp))?;
            f.sync_all().map_err(io_err(&tmp))?;
        }
        crashpoint::reached(Phase::Output);
        let dst = self.root.join(MANIFEST);
        fs::rename(&tmp, &dst).map_err(io_err(&dst))?;
        let _ = fs::remove_dir_all(&self.staging);
        self.finished = true;
        Ok(())
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        // An abandoned run leaves nothing but its checkpoints.
        if !self.finished {
            let _ = fs::remove_dir_all(&self.staging);
        }
    }
}

/// Formats a float for CSV: shortest round-trip representation, empty for NaN.
pub fn csv_f(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

fn csv_s(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A CSV column title: the name, with the unit in brackets when there is one.
pub fn titled(name: &str, unit: &crate::schema::Unit) -> String {
    if unit.text.is_empty() {
        name.to_string()
    } else {
        format!("{name} [{}]", unit.text)
    }
}

/// `kpis.csv`: one row per run, one column per declared KPI (named as declared, in its unit).
pub fn kpis_csv(exp: &Experiment, results: &Results) -> String {
    let mut s = String::from("case,strategy,weights,ambient_C");
    // One column per swept parameter (in the unit of its sweep), when there are sweeps.
    let swept = exp.swept_params();
    for p in &swept {
        s += ",";
        s += &csv_s(&p.title());
    }
    for k in &exp.kpis {
        s += ",";
        s += &csv_s(&k.name);
    }
    // One column per path constraint: 1 where the run meets it, 0 where it breaks it.
    for c in &exp.constraints {
        s += ",";
        s += &csv_s(&format!("meets {}", c.name));
    }
    s += "\n";
    for r in &results.runs {
        let case = exp.cases.iter().find(|c| c.name == r.case);
        let point = swept.iter().map(|p| {
            case.and_then(|c| c.sweep.iter().find(|q| q.name == p.name))
                .map_or(f64::NAN, |q| p.unit.from_si(q.si))
        });
        let nums: Vec<String> = std::iter::once(r.ambient_C)
            .chain(point)
            .chain(r.kpis.iter().copied())
            .chain(r.constraints.iter().map(|m| f64::from(u8::from(*m))))
            .map(csv_f)
            .collect();
        s += &format!(
            "{},{},{},{}\n",
            csv_s(&r.case),
            r.strategy,
            csv_s(&r.weights),
            nums.join(",")
        );
    }
    s
}

/// `schedules.csv`: strategies whose controls change during a run (`schedule`, `dp`, `rule`:
/// one row per change) only, one column per control.
pub fn schedules_csv(exp: &Experiment, results: &Results, t_end: f64) -> String {
    let mut s = String::from("case,weights,ambient_C,stage,start_s");
    for c in &exp.controls {
        s += ",";
        s += &csv_s(&titled(&c.name, &c.unit));
    }
    s += "\n";
    for r in results
        .runs
        .iter()
        .filter(|r| matches!(r.strategy.as_str(), "dp" | "schedule" | "rule"))
    {
        for (k, (t, q)) in r.schedule.iter().enumerate().filter(|(_, (t, _))| *t < t_end) {
            let q: Vec<String> = q.iter().map(|x| csv_f(*x)).collect();
            s += &format!(
                "{},{},{},{k},{},{}\n",
                csv_s(&r.case),
                csv_s(&r.weights),
                csv_f(r.ambient_C),
                csv_f(*t),
                q.join(",")
            );
        }
    }
    s
}

/// A schedule as text: stages separated by spaces, the controls of a stage by `/`.
pub fn schedule_text(values: &[Vec<f64>]) -> String {
    let stages: Vec<String> = values
        .iter()
        .map(|v| v.iter().map(|x| csv_f(*x)).collect::<Vec<_>>().join("/"))
        .collect();
    stages.join(" ")
}

/// `exhaustive.csv`: every schedule of every exhaustive search, sorted by cost; the schedule is
/// written as [`schedule_text`], the cost empty for infeasible runs.
pub fn exhaustive_csv(results: &Results) -> String {
    let mut s = String::from("case,ambient_C,weights,rank,schedule,cost\n");
    for e in &results.exhaustive {
        for (r, sch) in e.ranked.iter().enumerate() {
            s += &format!(
                "{},{},{},{},{},{}\n",
                csv_s(&e.case),
                csv_f(e.ambient_C),
                csv_s(&e.weights),
                r + 1,
                schedule_text(&e.values(&sch.controls)),
                sch.cost.map_or(String::new(), csv_f)
            );
        }
    }
    s
}

/// `profile_iterations.csv`: with `profile_iterations`, one row per solution of each
/// weighting (the first from the `profile` case), its schedule as [`schedule_text`], and
/// whether the weighting reached a fixed point.
pub fn profile_iterations_csv(exp: &Experiment, results: &Results) -> String {
    let mut s = String::from("case,ambient_C,weights,solution,schedule,fixed_point\n");
    for d in results.dp.iter().filter(|d| !d.profile_schedules.is_empty()) {
        let set = exp
            .cases
            .iter()
            .find(|c| c.name == d.case)
            .and_then(|c| match &c.strategy {
                crate::schema::Strategy::Dp(dp) => Some(dp.control_set()),
                _ => None,
            });
        for (i, controls) in d.profile_schedules.iter().enumerate() {
            let schedule = match &set {
                Some(set) => schedule_text(&controls.iter().map(|c| set[*c].clone()).collect::<Vec<_>>()),
                None => controls.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(" "),
            };
            s += &format!(
                "{},{},{},{},{},{}\n",
                csv_s(&d.case),
                csv_f(d.ambient_C),
                csv_s(&d.weights),
                i + 1,
                schedule,
                u8::from(d.profile_converged == Some(true))
            );
        }
    }
    s
}

fn run_stem(case: &str, weights: &str, ambient_C: f64) -> String {
    if weights.is_empty() {
        format!("{}_{}", file_stem(case), amb_tag(ambient_C))
    } else {
        format!("{}_{}_{}", file_stem(case), file_stem(weights), amb_tag(ambient_C))
    }
}

fn series_csv(names: &[String], t: &[f64], cols: &[Vec<f64>]) -> String {
    let mut s = String::from("t_s");
    for n in names {
        s += ",";
        s += &csv_s(n);
    }
    s += "\n";
    for (i, t) in t.iter().enumerate() {
        s += &csv_f(*t);
        for c in cols {
            s += ",";
            s += &csv_f(c.get(i).copied().unwrap_or(f64::NAN));
        }
        s += "\n";
    }
    s
}

/// Writes every result file into the staging area of `out`.
pub fn write_all(
    out: &mut OutputDir,
    exp: &Experiment,
    model_id: &str,
    results: &Results,
    inputs: &[(String, String)],
) -> Result<(), ExperimentError> {
    let t_end = exp.scenario.t_end();
    out.write("kpis.csv", kpis_csv(exp, results).into_bytes())?;
    out.write("kpis.md", report::kpis_md(exp, results).into_bytes())?;
    out.write("schedules.csv", schedules_csv(exp, results, t_end).into_bytes())?;
    if !results.dp.is_empty() {
        let mut s = String::from(
            "case,weights,ambient_C,var,unit,max_abs_gap,mean_abs_gap,predicted_cost,forward_cost,resimulated_cost\n",
        );
        for d in &results.dp {
            for (j, v) in d.vars.iter().enumerate() {
                s += &format!(
                    "{},{},{},{},{},{},{},{},{},{}\n",
                    csv_s(&d.case),
                    csv_s(&d.weights),
                    csv_f(d.ambient_C),
                    csv_s(v),
                    csv_s(&d.units[j].text),
                    csv_f(d.max_gap[j]),
                    csv_f(d.mean_gap[j]),
                    csv_f(d.predicted_cost),
                    csv_f(d.forward_cost),
                    csv_f(d.resimulated_cost)
                );
            }
        }
        out.write("reconstruction.csv", s.into_bytes())?;
    }
    if !results.exhaustive.is_empty() {
        out.write("exhaustive.csv", exhaustive_csv(results).into_bytes())?;
    }
    if results.dp.iter().any(|d| !d.profile_schedules.is_empty()) {
        out.write(
            "profile_iterations.csv",
            profile_iterations_csv(exp, results).into_bytes(),
        )?;
    }
    for r in &results.runs {
        if let Some(series) = &r.series {
            let name = format!("series/{}.csv", run_stem(&r.case, &r.weights, r.ambient_C));
            out.write(&name, series_csv(&series.names, &series.t, &series.values).into_bytes())?;
        }
    }
    for d in &results.dp {
        let stem = run_stem(&d.case, &d.weights, d.ambient_C);
        for (label, s) in [("reconstructed", &d.reconstructed), ("resimulated", &d.resimulated)] {
            let cols: Vec<Vec<f64>> = (0..d.vars.len()).map(|j| s.x.iter().map(|x| x[j]).collect()).collect();
            let names: Vec<String> = d.vars.iter().zip(&d.units).map(|(v, u)| titled(v, u)).collect();
            out.write(
                &format!("series/{stem}_{label}.csv"),
                series_csv(&names, &s.t, &cols).into_bytes(),
            )?;
        }
    }
    for (name, svg) in report::plots(exp, results)? {
        out.write(&format!("plots/{name}"), svg.into_bytes())?;
    }
    let mut report_text = report::report_md(exp, model_id, results);
    if let Some(c) = &results.calibration {
        report_text += &crate::calibration::report_section(c);
        crate::calibration::write(out, c)?;
    }
    out.write("report.md", report_text.into_bytes())?;
    // Inputs: the resolved experiment, versions and the caller's verbatim files.
    let resolved = serde_json::to_string_pretty(exp).map_err(|e| ExperimentError::Io {
        path: PathBuf::from("inputs/experiment.json"),
        reason: e.to_string(),
    })?;
    out.write("inputs/experiment.json", resolved.into_bytes())?;
    let build = serde_json::json!({
        "crate": "kirchhoff-experiment",
        "version": env!("CARGO_PKG_VERSION"),
        "model_id": model_id,
        "dp_matrix_format": kirchhoff_dp::FORMAT_VERSION,
    });
    out.write(
        "inputs/build.json",
        serde_json::to_string_pretty(&build).unwrap_or_default().into_bytes(),
    )?;
    for (name, text) in inputs {
        out.write(&format!("inputs/{}", safe_name(name)), text.clone().into_bytes())?;
    }
    Ok(())
}

fn safe_name(name: &str) -> String {
    let base = Path::new(name)
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    if base.is_empty() || base.starts_with('.') {
        format!("input_{}", file_stem(name))
    } else {
        base
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codes;

    #[test]
    fn a_held_directory_refuses_a_second_run_until_released() {
        let dir = tempfile::tempdir().expect("temp dir");
        let first = OutputDir::begin(dir.path()).expect("first run");
        let e = OutputDir::begin(dir.path()).err().expect("the second run must refuse");
        assert_eq!(e.code(), codes::LOCKED);
        let text = e.to_string();
        assert!(
            text.contains(&format!("in use by another run (process {})", std::process::id())),
            "{text}"
        );
        assert!(text.contains("help: wait for that run to finish"), "{text}");
        drop(first);
        OutputDir::begin(dir.path()).expect("free again once the first run is gone");
    }

    #[test]
    fn killed_runs_staging_areas_are_removed() {
        let dir = tempfile::tempdir().expect("temp dir");
        let dead = dir.path().join(".tmp-999999999");
        fs::create_dir_all(dead.join("series")).expect("staging");
        fs::write(dead.join("kpis.csv"), b"half").expect("file");
        let out = OutputDir::begin(dir.path()).expect("begins");
        assert!(!dead.exists(), "a dead run's staging area was kept");
        drop(out);
    }
}
