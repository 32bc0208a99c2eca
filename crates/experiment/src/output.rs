//! Writing results: an interrupted run never leaves a complete-looking result.
//!
//! Layout of the output directory `DIR`:
//!
//! - `checkpoints/`: DP cost-matrix checkpoints (kept, so a re-run resumes or reuses them);
//! - `.tmp-<pid>/`: staging area of the running process;
//! - result files (`kpis.csv`, `kpis.md`, `schedules.csv`, `reconstruction.csv`, `exhaustive.csv`, `report.md`,
//!   `series/`, `plots/`, `inputs/`), moved from the staging area only after all were written;
//! - `manifest.json`, written last (temporary file + rename): its presence marks a complete run.
//!
//! A new run first deletes the previous `manifest.json` and the files it lists, so that stale
//! results never sit next to a missing manifest.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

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

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> ExperimentError + '_ {
    move |e| ExperimentError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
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
}

impl OutputDir {
    /// Prepares `root`: creates it and `checkpoints/`, removes a previous complete result and
    /// creates the staging directory.
    pub fn begin(root: &Path) -> Result<OutputDir, ExperimentError> {
        fs::create_dir_all(root).map_err(io_err(root))?;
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
        let checkpoints = root.join("checkpoints");
        fs::create_dir_all(&checkpoints).map_err(io_err(&checkpoints))?;
        let staging = root.join(format!(".tmp-{}", std::process::id()));
        if staging.exists() {
            fs::remove_dir_all(&staging).map_err(io_err(&staging))?;
        }
        fs::create_dir_all(&staging).map_err(io_err(&staging))?;
        Ok(OutputDir {
            root: root.to_path_buf(),
            staging,
            checkpoints,
            files: Vec::new(),
            finished: false,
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
        fs::write(&tmp, &json).map_err(io_err(&tmp))?;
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

/// `kpis.csv`.
pub fn kpis_csv(results: &Results) -> String {
    let mut s = String::from(
        "case,strategy,weights,ambient_C,energy_Wh_per_km,range_km,mean_cabin_C,final_battery_C,final_soc,\
         j1_ocv_energy_J,j2_soc_drop,j3_discomfort_Ks,hvac_energy_J,heat_to_battery_J,heat_to_cabin_J,distance_m,charge_Ah\n",
    );
    for r in &results.runs {
        let k = &r.kpis;
        let nums = [
            r.ambient_C,
            k.energy_Wh_per_km,
            k.range_km,
            k.mean_cabin_C,
            k.final_battery_C,
            k.final_soc,
            k.j1_ocv_energy_J,
            k.j2_soc_drop,
            k.j3_discomfort_Ks,
            k.hvac_energy_J,
            k.heat_to_battery_J,
            k.heat_to_cabin_J,
            k.distance_m,
            k.charge_Ah,
        ];
        let nums: Vec<String> = nums.iter().map(|x| csv_f(*x)).collect();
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

/// `schedules.csv`: staged strategies (`schedule`, `dp`) only.
pub fn schedules_csv(results: &Results, t_end: f64) -> String {
    let mut s = String::from("case,weights,ambient_C,stage,start_s,heat_kW\n");
    for r in results
        .runs
        .iter()
        .filter(|r| r.strategy == "dp" || r.strategy == "schedule")
    {
        for (k, (t, q)) in r.schedule.iter().enumerate().filter(|(_, (t, _))| *t < t_end) {
            s += &format!(
                "{},{},{},{k},{},{}\n",
                csv_s(&r.case),
                csv_s(&r.weights),
                csv_f(r.ambient_C),
                csv_f(*t),
                csv_f(*q)
            );
        }
    }
    s
}

/// `exhaustive.csv`: every schedule of every exhaustive search, sorted by cost; the schedule is
/// the heat request per stage in kW separated by spaces, the cost empty for infeasible runs.
pub fn exhaustive_csv(results: &Results) -> String {
    let mut s = String::from("case,ambient_C,weights,rank,schedule,cost\n");
    for e in &results.exhaustive {
        for (r, sch) in e.ranked.iter().enumerate() {
            let kw: Vec<String> = e.heat_kW(&sch.controls).iter().map(|q| csv_f(*q)).collect();
            s += &format!(
                "{},{},{},{},{},{}\n",
                csv_s(&e.case),
                csv_f(e.ambient_C),
                csv_s(&e.weights),
                r + 1,
                kw.join(" "),
                sch.cost.map_or(String::new(), csv_f)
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
    out.write("kpis.csv", kpis_csv(results).into_bytes())?;
    out.write("kpis.md", report::kpis_md(results).into_bytes())?;
    out.write("schedules.csv", schedules_csv(results, t_end).into_bytes())?;
    if !results.dp.is_empty() {
        let mut s = String::from(
            "case,weights,ambient_C,var,max_abs_gap_K,mean_abs_gap_K,predicted_cost,forward_cost,resimulated_cost\n",
        );
        for d in &results.dp {
            for (j, v) in d.vars.iter().enumerate() {
                s += &format!(
                    "{},{},{},{},{},{},{},{},{}\n",
                    csv_s(&d.case),
                    csv_s(&d.weights),
                    csv_f(d.ambient_C),
                    csv_s(v),
                    csv_f(d.max_gap_K[j]),
                    csv_f(d.mean_gap_K[j]),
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
            let names: Vec<String> = d.vars.iter().map(|v| format!("{v}_C")).collect();
            out.write(
                &format!("series/{stem}_{label}.csv"),
                series_csv(&names, &s.t, &cols).into_bytes(),
            )?;
        }
    }
    for (name, svg) in report::plots(exp, results)? {
        out.write(&format!("plots/{name}"), svg.into_bytes())?;
    }
    out.write("report.md", report::report_md(exp, model_id, results).into_bytes())?;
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
