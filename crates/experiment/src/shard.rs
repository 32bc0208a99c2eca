//! Sharded runs for clusters: each shard computes a deterministic share of every DP cost
//! matrix (entry `e` belongs to shard `e mod N`) and writes it as a checkpoint with a
//! `shard.json` record; [`merge_shards`] checks that the shards form one whole study, joins
//! their matrices and runs the rest (backward and forward passes, reconstruction, exhaustive
//! search, outputs) from the complete matrices. Because a run resumed from complete
//! checkpoints is bit-identical to an uninterrupted one, the merged outputs are byte-identical
//! to the unsharded run.
//!
//! The other independent work is shared the same way: the single runs (constant, schedule and
//! rule cases at each ambient; job `j` belongs to shard `j mod N`, though every shard also runs
//! those its DP cases start from) and the schedules of each exhaustive search (schedule `i` to
//! shard `i mod N`). Each shard writes what it ran as a [`RunCheckpoint`]; the merge joins them
//! and the whole run reads the complete ones instead of simulating.
//!
//! Every checkpoint directory carries a stamp of the inputs it was computed from (the model,
//! the recorded input files and the parsed experiment): a run whose inputs differ removes the
//! checkpoints first, so an edited parameter never reuses a stale cost matrix.

use std::path::{Path, PathBuf};

use kirchhoff_dp::CostMatrix;
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::error::ExperimentError;
use crate::output::{fnv1a, OutputDir, MANIFEST};
use crate::runner::{amb_tag, file_stem, run_experiment, Results, RunOptions};
use crate::schema::Experiment;

/// One share of a study: `index` (0-based) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses a shard specification: `I/N` with `I` from 1 to `N`; `auto`, which reads a Slurm
    /// array task (`SLURM_ARRAY_TASK_ID` less `SLURM_ARRAY_TASK_MIN`, of
    /// `SLURM_ARRAY_TASK_COUNT`); or `auto/N`, which reads a Kubernetes Indexed Job's
    /// `JOB_COMPLETION_INDEX` (0-based), or a Slurm task, with `N` shards. `env` looks up an
    /// environment variable (a parameter, so tests need not change the process environment).
    pub fn parse(spec: &str, env: impl Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let num = |what: &str, s: &str| -> Result<usize, String> {
            s.trim()
                .parse::<usize>()
                .map_err(|_| format!("{what} `{s}` is not a whole number"))
        };
        let (head, count) = match spec.split_once('/') {
            Some((h, n)) => (h.trim(), Some(num("shard count", n)?)),
            None => (spec.trim(), None),
        };
        let shard = if head == "auto" {
            let var = |k: &str| env(k).filter(|v| !v.trim().is_empty());
            if let Some(id) = var("SLURM_ARRAY_TASK_ID") {
                let id = num("SLURM_ARRAY_TASK_ID", &id)?;
                let min = var("SLURM_ARRAY_TASK_MIN")
                    .map(|m| num("SLURM_ARRAY_TASK_MIN", &m))
                    .transpose()?
                    .unwrap_or(0);
                let n = match (var("SLURM_ARRAY_TASK_COUNT"), count) {
                    (Some(c), Some(n)) => {
                        let c = num("SLURM_ARRAY_TASK_COUNT", &c)?;
                        if c != n {
                            return Err(format!("SLURM_ARRAY_TASK_COUNT is {c} but the shard count is {n}"));
                        }
                        n
                    }
                    (Some(c), None) => num("SLURM_ARRAY_TASK_COUNT", &c)?,
                    (None, Some(n)) => n,
                    (None, None) => return Err("SLURM_ARRAY_TASK_COUNT is not set; give the count as `auto/N`".into()),
                };
                let index = id
                    .checked_sub(min)
                    .ok_or_else(|| format!("SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}"))?;
                Shard { index, count: n }
            } else if let Some(i) = var("JOB_COMPLETION_INDEX") {
                let n = count.ok_or("a Kubernetes Indexed Job does not tell the shard count; give it as `auto/N`")?;
                Shard {
                    index: num("JOB_COMPLETION_INDEX", &i)?,
                    count: n,
                }
            } else {
                return Err("`auto` found neither SLURM_ARRAY_TASK_ID nor JOB_COMPLETION_INDEX".into());
            }
        } else {
            let n = count.ok_or("a shard is `I/N` (for example `2/3`), `auto` or `auto/N`")?;
            let i = num("shard", head)?;
            if i == 0 {
                return Err("shards are numbered from 1 (`1/N` to `N/N`)".into());
            }
            Shard { index: i - 1, count: n }
        };
        if shard.count == 0 {
            return Err("the shard count must be at least 1".into());
        }
        if shard.index >= shard.count {
            return Err(format!(
                "shard {} of {} does not exist (the index is 0-based from the environment, 1-based in `I/N`)",
                shard.index + 1,
                shard.count
            ));
        }
        Ok(shard)
    }
}

impl Shard {
    /// Whether job `j` of a list of independent jobs is this shard's (`j mod N`).
    pub fn owns(&self, j: usize) -> bool {
        j % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index + 1, self.count)
    }
}

/// Name of the record a finished shard writes (listed in its `manifest.json`).
pub const SHARD_FILE: &str = "shard.json";

/// What a shard computed, for [`merge_shards`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    /// Experiment name.
    pub experiment: String,
    /// The experiment file the shard ran, if the caller said (the CLI's `merge` reads it).
    pub experiment_file: Option<PathBuf>,
    /// Back-end model id.
    pub model_id: String,
    pub shard: Shard,
    /// FNV-1a of the recorded input files (names and text), so shards of edited inputs are
    /// never merged.
    pub inputs_hash: String,
    /// Checkpoint files (under `checkpoints/`) with the entries this shard computed.
    pub matrices: Vec<(String, usize)>,
    /// Run checkpoints (single runs, exhaustive schedules) with the runs this shard computed.
    #[serde(default)]
    pub runs: Vec<(String, usize)>,
}

fn inputs_hash(inputs: &[(String, String)]) -> String {
    let mut bytes = Vec::new();
    for (name, text) in inputs {
        bytes.extend_from_slice(name.as_bytes());
        bytes.push(0);
        bytes.extend_from_slice(text.as_bytes());
        bytes.push(0);
    }
    format!("{:016x}", fnv1a(&bytes))
}

/// The checkpoint file of a DP case at an ambient temperature.
pub(crate) fn checkpoint_name(case: &str, ambient_C: f64) -> String {
    format!("{}_{}.json", file_stem(case), amb_tag(ambient_C))
}

/// The file of the single runs' checkpoint.
pub(crate) const SINGLES_FILE: &str = "singles.runs.json";

/// The run checkpoint of an exhaustive search at an ambient temperature (a DP's checkpoint
/// name has no `.` in its stem, so the two never collide).
pub(crate) fn exhaustive_checkpoint_name(case: &str, ambient_C: f64) -> String {
    format!("{}_{}.exhaustive.json", file_stem(case), amb_tag(ambient_C))
}

/// The file in a checkpoint directory that names the inputs its checkpoints belong to.
const STAMP_FILE: &str = "inputs.stamp";

/// What the checkpoints of a run depend on: the back end's model, the recorded input files and
/// the parsed experiment (with any `--set` overrides).
pub(crate) fn checkpoint_stamp(exp: &Experiment, model_id: &str, inputs: &[(String, String)]) -> String {
    let exp_bytes = serde_json::to_vec(exp).unwrap_or_default();
    format!(
        "model {model_id}\ninputs {}\nexperiment {:016x}\n",
        inputs_hash(inputs),
        fnv1a(&exp_bytes)
    )
}

/// Keeps the checkpoints in `dir` only if they carry `stamp`; otherwise removes them and
/// stamps the directory, so that a run never resumes from results of other inputs.
pub(crate) fn stamp_checkpoints(dir: &Path, stamp: &str) -> Result<(), ExperimentError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |e: std::io::Error| ExperimentError::Io {
            path,
            reason: e.to_string(),
        }
    };
    let path = dir.join(STAMP_FILE);
    if std::fs::read_to_string(&path).ok().as_deref() == Some(stamp) {
        return Ok(());
    }
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut removed = 0usize;
    for entry in std::fs::read_dir(dir).map_err(io(dir))?.flatten() {
        let p = entry.path();
        if p.is_file() && p.extension().is_some_and(|e| e == "json" || e == "tmp") {
            std::fs::remove_file(&p).map_err(io(&p))?;
            removed += 1;
        }
    }
    if removed > 0 {
        tracing::warn!(
            dir = %dir.display(),
            removed,
            "checkpoints computed from other inputs were removed"
        );
    }
    let tmp = dir.join(format!("{STAMP_FILE}.tmp"));
    std::fs::write(&tmp, stamp).map_err(io(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io(&path))
}

/// Runs of one kind of independent work (the single runs, or the schedules of one
/// exhaustive search): `runs[j]` is `None` until job `j` has run. `key` says which work it is
/// (the job list, or the stage count and control set), so a checkpoint of other work is never
/// read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RunCheckpoint<K, T> {
    pub key: K,
    pub runs: Vec<Option<T>>,
}

impl<K, T> RunCheckpoint<K, T>
where
    K: Serialize + serde::de::DeserializeOwned + PartialEq,
    T: Serialize + serde::de::DeserializeOwned,
{
    /// The checkpoint at `path` if it exists, is readable, is of `key`'s work and is complete.
    pub fn load_complete(path: &Path, key: &K, len: usize) -> Option<Vec<T>> {
        let bytes = std::fs::read(path).ok()?;
        let c: RunCheckpoint<K, T> = serde_json::from_slice(&bytes).ok()?;
        if &c.key != key || c.runs.len() != len || c.runs.iter().any(Option::is_none) {
            return None;
        }
        Some(c.runs.into_iter().flatten().collect())
    }

    /// Writes the checkpoint atomically (a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> Result<(), ExperimentError> {
        let err = |reason: String| ExperimentError::Io {
            path: path.to_path_buf(),
            reason,
        };
        let json = serde_json::to_vec(self).map_err(|e| err(e.to_string()))?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, json).map_err(|e| err(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
    }

    /// How many runs are present.
    pub fn n_computed(&self) -> usize {
        self.runs.iter().filter(|r| r.is_some()).count()
    }

    /// A shard's share: writes `own()` to `path` unless a complete checkpoint of `cached`
    /// runs was read (then it is already there), and returns how many runs the file holds.
    pub fn write_share(
        path: &Path,
        cached: Option<usize>,
        own: impl FnOnce() -> Self,
    ) -> Result<usize, ExperimentError> {
        match cached {
            Some(n) => Ok(n),
            None => {
                let c = own();
                c.save(path)?;
                Ok(c.n_computed())
            }
        }
    }
}

/// Joins the run checkpoints `name` of the shard directories into `to` (read as JSON values,
/// so that one function serves every kind; numbers round-trip exactly).
fn merge_run_checkpoints(name: &str, dirs: &[PathBuf], to: &Path) -> Result<(), ExperimentError> {
    let mut merged: Option<RunCheckpoint<serde_json::Value, serde_json::Value>> = None;
    for d in dirs {
        let path = d.join("checkpoints").join(name);
        let bytes =
            std::fs::read(&path).map_err(|e| shard_err(format!("{}: {e}", path.display()), "run that shard again"))?;
        let c: RunCheckpoint<serde_json::Value, serde_json::Value> = serde_json::from_slice(&bytes)
            .map_err(|e| shard_err(format!("{}: {e}", path.display()), "run that shard again"))?;
        match &mut merged {
            None => merged = Some(c),
            Some(acc) => {
                if acc.key != c.key || acc.runs.len() != c.runs.len() {
                    return Err(shard_err(
                        format!("{}: the shards ran different work under `{name}`", d.display()),
                        "run every shard again with the current files",
                    ));
                }
                for (a, b) in acc.runs.iter_mut().zip(c.runs) {
                    if a.is_none() {
                        *a = b;
                    }
                }
            }
        }
    }
    let merged = merged.expect("at least one shard");
    if merged.runs.iter().any(Option::is_none) {
        return Err(shard_err(
            format!("the shards' runs `{name}` leave runs undone"),
            "run every shard again with the current files",
        ));
    }
    merged.save(&to.join(name))
}

/// Writes a finished shard's record (the staged result of a sharded run).
pub(crate) fn write_shard(
    out: &mut OutputDir,
    exp: &Experiment,
    model_id: &str,
    shard: Shard,
    results: &Results,
    options: &RunOptions<'_>,
) -> Result<(), ExperimentError> {
    let m = ShardManifest {
        experiment: exp.name.clone(),
        experiment_file: options.experiment_file.clone(),
        model_id: model_id.to_string(),
        shard,
        inputs_hash: inputs_hash(&options.inputs),
        matrices: results
            .matrix_entries
            .iter()
            .map(|r| (checkpoint_name(&r.case, r.ambient_C), r.entries))
            .collect(),
        runs: results.shard_runs.clone(),
    };
    let json = serde_json::to_vec_pretty(&m).map_err(|e| ExperimentError::Io {
        path: PathBuf::from(SHARD_FILE),
        reason: e.to_string(),
    })?;
    out.write(SHARD_FILE, json)
}

fn shard_err(reason: impl Into<String>, help: impl Into<String>) -> ExperimentError {
    ExperimentError::Shard {
        reason: reason.into(),
        help: help.into(),
    }
}

/// Reads the record of a finished shard directory.
pub fn read_shard(dir: &Path) -> Result<ShardManifest, ExperimentError> {
    if !dir.join(MANIFEST).exists() {
        return Err(shard_err(
            format!("{} is not a finished shard (no {MANIFEST})", dir.display()),
            "run that shard again (`kirchhoff run EXP --shard I/N --out DIR`); a killed shard resumes from its checkpoints",
        ));
    }
    let path = dir.join(SHARD_FILE);
    let bytes = std::fs::read(&path).map_err(|e| {
        shard_err(
            format!("{}: {e}", path.display()),
            "this directory holds a whole run's results, not a shard's; give the shards' output directories",
        )
    })?;
    serde_json::from_slice(&bytes).map_err(|e| shard_err(format!("{}: {e}", path.display()), "run that shard again"))
}

/// Checks that `dirs` are the finished shards of one study (this experiment, model and inputs;
/// every index from 1 to N exactly once), joins their cost matrices into
/// `options.out_dir/checkpoints/`, and runs the experiment there from the complete matrices.
pub fn merge_shards<B: Backend>(
    exp: &Experiment,
    backend: &B,
    dirs: &[PathBuf],
    options: &RunOptions<'_>,
) -> Result<Results, ExperimentError> {
    if dirs.is_empty() {
        return Err(shard_err(
            "no shard directories given",
            "name every shard's output directory",
        ));
    }
    let shards: Vec<ShardManifest> = dirs.iter().map(|d| read_shard(d)).collect::<Result<_, _>>()?;
    let model_id = backend.model_id();
    let hash = inputs_hash(&options.inputs);
    let count = shards[0].shard.count;
    let mut seen = vec![None; count];
    for (d, s) in dirs.iter().zip(&shards) {
        let at = d.display();
        if s.experiment != exp.name {
            return Err(shard_err(
                format!("{at} is a shard of experiment `{}`, not `{}`", s.experiment, exp.name),
                "merge the shards of one experiment",
            ));
        }
        if s.model_id != model_id || s.inputs_hash != hash {
            return Err(shard_err(
                format!("{at} was computed from other inputs (the experiment or system file changed since)"),
                "run every shard again with the current files",
            ));
        }
        if s.shard.count != count {
            return Err(shard_err(
                format!(
                    "{at} is shard {} but {} is shard {}",
                    s.shard,
                    dirs[0].display(),
                    shards[0].shard
                ),
                "merge shards of one split (the same N)",
            ));
        }
        if let Some(other) = seen[s.shard.index].replace(d) {
            return Err(shard_err(
                format!("shard {} is given twice: {} and {at}", s.shard, other.display()),
                "give each shard's directory once",
            ));
        }
    }
    let missing: Vec<String> = (0..count)
        .filter(|i| seen[*i].is_none())
        .map(|i| Shard { index: i, count }.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(shard_err(
            format!(
                "missing shard{} {}",
                if missing.len() == 1 { "" } else { "s" },
                missing.join(", ")
            ),
            "run the missing shards, then merge all of them",
        ));
    }
    let ckpt_dir = options.out_dir.join("checkpoints");
    // The merged checkpoints carry the stamp the whole run below checks.
    stamp_checkpoints(&ckpt_dir, &checkpoint_stamp(exp, &model_id, &options.inputs))?;
    for (name, _) in &shards[0].runs {
        merge_run_checkpoints(name, dirs, &ckpt_dir)?;
    }
    for (name, _) in &shards[0].matrices {
        let mut merged: Option<CostMatrix> = None;
        for d in dirs {
            let m = CostMatrix::load(&d.join("checkpoints").join(name))
                .map_err(|e| shard_err(format!("{}: {e}", d.display()), "run that shard again"))?;
            match &mut merged {
                None => merged = Some(m),
                Some(acc) => acc
                    .merge(&m)
                    .map_err(|e| shard_err(e.to_string(), "run every shard again with the current files"))?,
            }
        }
        let merged = merged.expect("at least one shard");
        if !merged.is_complete() {
            return Err(shard_err(
                format!("the shards' matrices `{name}` leave entries uncomputed"),
                "run every shard again with the current files",
            ));
        }
        let to = ckpt_dir.join(name);
        merged.save(&to).map_err(|e| ExperimentError::Io {
            path: to.clone(),
            reason: e.to_string(),
        })?;
    }
    let mut whole = RunOptions::new(&options.out_dir);
    whole.threads = options.threads;
    whole.progress = options.progress;
    whole.inputs = options.inputs.clone();
    whole.checkpoint_every = options.checkpoint_every;
    whole.experiment_file = options.experiment_file.clone();
    let results = run_experiment(exp, backend, &whole)?;
    // The joined runs carried the shards' work to this run; an unsharded run leaves no such
    // file, so neither does the merge (its directory then equals the unsharded one).
    for (name, _) in &shards[0].runs {
        let path = ckpt_dir.join(name);
        std::fs::remove_file(&path).map_err(|e| ExperimentError::Io {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    }
    Ok(results)
}
