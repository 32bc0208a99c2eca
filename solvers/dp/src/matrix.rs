//! The cost matrix: every (stage, grid point, control) entry evaluated once, in parallel, with
//! optional atomic checkpointing so that an interrupted run resumes where it stopped.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::DpError;
use crate::grid::Grid;
use crate::problem::{validate_outcome, Problem, StageFn, StageOutcome, StageQuery};

/// Version of the on-disk cost-matrix format.
pub const FORMAT_VERSION: u32 = 1;
const FORMAT_NAME: &str = "kirchhoff-dp-cost-matrix";

/// All stage outcomes of a problem: for every stage k, grid point x and control u the next state,
/// the unweighted cost terms and feasibility.
///
/// Because the terms are stored unweighted, any number of weightings can be applied afterwards
/// by [`crate::backward`] without evaluating the stage function again. Serialisation (serde)
/// stores floats by their bit patterns, so a saved and reloaded matrix is bit-identical.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    problem: Problem,
    next_x: Vec<f64>,
    terms: Vec<f64>,
    feasible: Vec<bool>,
    computed: Vec<bool>,
}

/// Read-only view of one cost-matrix entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry<'a> {
    /// State at the end of the stage.
    pub next_x: &'a [f64],
    /// Unweighted cost terms of the stage.
    pub cost_terms: &'a [f64],
    /// Whether the stage function reported the entry feasible.
    pub feasible: bool,
}

/// Progress report passed to the progress callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Entries available so far (including those loaded from a checkpoint).
    pub done: usize,
    /// Total number of entries.
    pub total: usize,
}

/// Options of [`compute_cost_matrix`].
#[derive(Clone, Copy)]
pub struct ComputeOptions<'a> {
    /// Checkpoint file. If it exists it is loaded (and must match the problem, tag included) and
    /// only the missing entries are computed; the file is rewritten atomically after every
    /// `checkpoint_every` new entries, when a stage evaluation fails, and at the end.
    pub checkpoint: Option<&'a Path>,
    /// Number of entries computed between two checkpoint writes (ignored without a checkpoint).
    pub checkpoint_every: usize,
    /// Called from worker threads after every computed entry, and once at the start.
    pub progress: Option<&'a (dyn Fn(Progress) + Sync)>,
    /// `(index, count)`: compute only the entries whose index is `index` modulo `count`, one
    /// deterministic share of the matrix for a sharded run (merged with [`CostMatrix::merge`]).
    /// Interleaving spreads every stage over all shards, so their work is about equal.
    pub shard: Option<(usize, usize)>,
}

impl Default for ComputeOptions<'_> {
    fn default() -> Self {
        ComputeOptions {
            checkpoint: None,
            checkpoint_every: 256,
            progress: None,
            shard: None,
        }
    }
}

impl std::fmt::Debug for ComputeOptions<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ComputeOptions")
            .field("checkpoint", &self.checkpoint)
            .field("checkpoint_every", &self.checkpoint_every)
            .field("progress", &self.progress.is_some())
            .field("shard", &self.shard)
            .finish()
    }
}

impl CostMatrix {
    /// An empty matrix (no entry computed) for `problem`.
    pub fn new(problem: &Problem) -> CostMatrix {
        let n = problem.n_entries();
        CostMatrix {
            next_x: vec![0.0; n * problem.dims()],
            terms: vec![0.0; n * problem.n_terms()],
            feasible: vec![false; n],
            computed: vec![false; n],
            problem: problem.clone(),
        }
    }

    /// The problem this matrix belongs to.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// Number of computed entries.
    pub fn n_computed(&self) -> usize {
        self.computed.iter().filter(|c| **c).count()
    }

    /// How many computed entries are infeasible (the stage function said so, or it failed and
    /// the caller chose to count the failure as infeasible).
    pub fn n_infeasible(&self) -> usize {
        self.computed
            .iter()
            .zip(&self.feasible)
            .filter(|(c, f)| **c && !**f)
            .count()
    }

    /// Adds the computed entries of `other` (a share of the same problem, from another shard)
    /// to this matrix. An entry computed in both must be bit-identical, since every entry is a
    /// deterministic function of its stage, state and control.
    pub fn merge(&mut self, other: &CostMatrix) -> Result<(), DpError> {
        if let Some(reason) = mismatch(&other.problem, &self.problem) {
            return Err(DpError::MergeMismatch { reason });
        }
        for e in 0..other.computed.len() {
            if !other.computed[e] {
                continue;
            }
            let theirs = other.entry_unchecked(e);
            if self.computed[e] {
                let mine = self.entry_unchecked(e);
                let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
                if mine.feasible != theirs.feasible
                    || !same(mine.next_x, theirs.next_x)
                    || !same(mine.cost_terms, theirs.cost_terms)
                {
                    let (stage, point, control) = self.problem.entry_parts(e);
                    return Err(DpError::MergeMismatch {
                        reason: format!(
                            "entry (stage {stage}, point {point}, control {control}) differs between shards"
                        ),
                    });
                }
                continue;
            }
            let out = StageOutcome {
                next_x: theirs.next_x.to_vec(),
                cost_terms: theirs.cost_terms.to_vec(),
                feasible: theirs.feasible,
            };
            self.store(e, &out);
        }
        Ok(())
    }

    /// Whether every entry has been computed.
    pub fn is_complete(&self) -> bool {
        self.computed.iter().all(|c| *c)
    }

    /// Entry for (stage, grid point, control), or `None` if out of range or not yet computed.
    pub fn entry(&self, stage: usize, point: usize, control: usize) -> Option<Entry<'_>> {
        let p = &self.problem;
        if stage >= p.n_stages() || point >= p.grid().n_points() || control >= p.n_controls() {
            return None;
        }
        let e = p.entry_index(stage, point, control);
        if !self.computed[e] {
            return None;
        }
        Some(self.entry_unchecked(e))
    }

    /// A copy holding only the entries for which `keep` is true.
    pub(crate) fn restricted(&self, keep: impl Fn(usize) -> bool) -> CostMatrix {
        let mut m = CostMatrix::new(&self.problem);
        for e in (0..self.computed.len()).filter(|&e| self.computed[e] && keep(e)) {
            let en = self.entry_unchecked(e);
            let out = StageOutcome {
                next_x: en.next_x.to_vec(),
                cost_terms: en.cost_terms.to_vec(),
                feasible: en.feasible,
            };
            m.store(e, &out);
        }
        m
    }

    pub(crate) fn entry_unchecked(&self, e: usize) -> Entry<'_> {
        let d = self.problem.dims();
        let t = self.problem.n_terms();
        Entry {
            next_x: &self.next_x[e * d..(e + 1) * d],
            cost_terms: &self.terms[e * t..(e + 1) * t],
            feasible: self.feasible[e],
        }
    }

    pub(crate) fn is_computed(&self, e: usize) -> bool {
        self.computed[e]
    }

    fn store(&mut self, e: usize, out: &StageOutcome) {
        let d = self.problem.dims();
        let t = self.problem.n_terms();
        self.next_x[e * d..(e + 1) * d].copy_from_slice(&out.next_x);
        self.terms[e * t..(e + 1) * t].copy_from_slice(&out.cost_terms);
        self.feasible[e] = out.feasible;
        self.computed[e] = true;
    }

    /// Writes the matrix to `path` atomically (a temporary file in the same directory, synced,
    /// then renamed over `path`), so a crash never leaves a truncated file behind.
    pub fn save(&self, path: &Path) -> Result<(), DpError> {
        let io = |e: std::io::Error| DpError::CheckpointIo {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let tmp = temp_path(path);
        let json = serde_json::to_vec(self).map_err(|e| DpError::CheckpointIo {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        {
            let mut f = fs::File::create(&tmp).map_err(io)?;
            f.write_all(&json).map_err(io)?;
            f.sync_all().map_err(io)?;
        }
        fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a matrix written by [`CostMatrix::save`].
    pub fn load(path: &Path) -> Result<CostMatrix, DpError> {
        let bytes = fs::read(path).map_err(|e| DpError::CheckpointIo {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        serde_json::from_slice(&bytes).map_err(|e| DpError::CheckpointIo {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Evaluates the stage function for every (stage, grid point, control) entry not yet computed.
///
/// All entries are independent (each depends only on its stage, start state and control), so
/// they are evaluated in one rayon parallel pass over the current thread pool; run it inside
/// `ThreadPool::install` to choose the thread count. Results are written by entry index, so the
/// matrix is bit-identical whatever the thread count and whether or not it was resumed from a
/// checkpoint. If the stage function fails, the entries finished so far are saved to the
/// checkpoint (if any) and the error of the lowest failing entry index is returned.
pub fn compute_cost_matrix<F: StageFn + ?Sized>(
    problem: &Problem,
    stage_fn: &F,
    options: &ComputeOptions<'_>,
) -> Result<CostMatrix, DpError> {
    let mut matrix = load_or_new(problem, options)?;
    let total = problem.n_entries();
    let mine = |e: usize| options.shard.is_none_or(|(i, n)| e % n.max(1) == i);
    let pending: Vec<usize> = (0..total).filter(|&e| !matrix.computed[e] && mine(e)).collect();
    let done = AtomicUsize::new(total - pending.len());
    if let Some(cb) = options.progress {
        cb(Progress {
            done: done.load(Ordering::Relaxed),
            total,
        });
    }
    evaluate_pending(&mut matrix, stage_fn, &pending, options, &done, total)?;
    if let (Some(path), true) = (options.checkpoint, pending.is_empty()) {
        // Rewriting a complete loaded checkpoint is unnecessary; only ensure it exists.
        if !path.exists() {
            matrix.save(path)?;
        }
    }
    Ok(matrix)
}

/// The checkpoint of `options` if it exists (it must belong to `problem`), else an empty matrix.
pub(crate) fn load_or_new(problem: &Problem, options: &ComputeOptions<'_>) -> Result<CostMatrix, DpError> {
    match options.checkpoint {
        Some(path) if path.exists() => {
            let m = CostMatrix::load(path)?;
            if let Some(reason) = mismatch(&m.problem, problem) {
                return Err(DpError::CheckpointMismatch {
                    path: path.to_path_buf(),
                    reason,
                });
            }
            Ok(m)
        }
        _ => Ok(CostMatrix::new(problem)),
    }
}

/// Evaluates the entries `pending` (none of them computed yet) in parallel, in blocks of
/// `checkpoint_every` when checkpointing, saving the checkpoint after every block. `done`
/// counts entries for the progress callback, which reports `total`. On a failure the block's
/// other results are kept and saved, and the error of the lowest failing entry is returned.
pub(crate) fn evaluate_pending<F: StageFn + ?Sized>(
    matrix: &mut CostMatrix,
    stage_fn: &F,
    pending: &[usize],
    options: &ComputeOptions<'_>,
    done: &AtomicUsize,
    total: usize,
) -> Result<(), DpError> {
    let problem = matrix.problem.clone();
    let chunk = match options.checkpoint {
        Some(_) => options.checkpoint_every.max(1),
        None => pending.len().max(1),
    };
    for block in pending.chunks(chunk) {
        let results: Vec<Result<StageOutcome, DpError>> = block
            .par_iter()
            .map(|&e| {
                let r = evaluate_entry(&problem, stage_fn, e);
                let now = done.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(cb) = options.progress {
                    cb(Progress { done: now, total });
                }
                r
            })
            .collect();
        let mut first_error = None;
        for (&e, r) in block.iter().zip(results) {
            match r {
                Ok(out) => matrix.store(e, &out),
                Err(err) => {
                    if first_error.is_none() {
                        first_error = Some(err);
                    }
                }
            }
        }
        if let Some(path) = options.checkpoint {
            matrix.save(path)?;
        }
        if let Some(err) = first_error {
            return Err(err);
        }
    }
    Ok(())
}

fn evaluate_entry<F: StageFn + ?Sized>(problem: &Problem, stage_fn: &F, e: usize) -> Result<StageOutcome, DpError> {
    let (stage, point, control) = problem.entry_parts(e);
    let x = problem.grid().point(point);
    let u = &problem.controls()[control];
    let query = StageQuery {
        stage,
        x: &x,
        u_index: control,
        u,
    };
    let out = stage_fn.eval(&query).map_err(|message| DpError::StageFailed {
        stage,
        point,
        control,
        message,
    })?;
    validate_outcome(problem, out, stage, point, control)
}

/// Describes the first difference between two problems, comparing floats by bit pattern.
fn mismatch(stored: &Problem, wanted: &Problem) -> Option<String> {
    if stored.tag() != wanted.tag() {
        // The tags are long JSON; their hashes tell a person that they differ.
        let h = |t: &str| {
            t.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
            })
        };
        return Some(format!(
            "its problem tag (model, case, grid, costs, controls) differs: {:016x} on file, {:016x} here; delete the checkpoint to recompute it",
            h(stored.tag()),
            h(wanted.tag())
        ));
    }
    if stored.n_stages() != wanted.n_stages() {
        return Some(format!("{} stages, expected {}", stored.n_stages(), wanted.n_stages()));
    }
    if stored.n_terms() != wanted.n_terms() {
        return Some(format!(
            "{} cost terms, expected {}",
            stored.n_terms(),
            wanted.n_terms()
        ));
    }
    let same = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let (sg, wg) = (stored.grid().grids(), wanted.grid().grids());
    if sg.len() != wg.len() || !sg.iter().zip(wg).all(|(a, b)| same(a.points(), b.points())) {
        return Some("state grids differ".into());
    }
    let (sc, wc) = (stored.controls(), wanted.controls());
    if sc.len() != wc.len() || !sc.iter().zip(wc).all(|(a, b)| same(a, b)) {
        return Some("controls differ".into());
    }
    None
}

// ---- On-disk representation -------------------------------------------------------------
//
// Floats are written as their IEEE-754 bit patterns (u64) because decimal round trips through
// JSON parsers are not guaranteed to be exact, and resumed runs must be bit-identical.

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn unbits(v: &[u64]) -> Vec<f64> {
    v.iter().map(|b| f64::from_bits(*b)).collect()
}

fn flags(v: &[bool]) -> String {
    v.iter().map(|b| if *b { '1' } else { '0' }).collect()
}

fn unflags(s: &str) -> Result<Vec<bool>, String> {
    s.chars()
        .map(|c| match c {
            '1' => Ok(true),
            '0' => Ok(false),
            other => Err(format!("invalid flag character {other:?}")),
        })
        .collect()
}

#[derive(Serialize, Deserialize)]
struct MatrixFile {
    format: String,
    version: u32,
    tag: String,
    n_stages: usize,
    n_terms: usize,
    grids: Vec<Vec<u64>>,
    controls: Vec<Vec<u64>>,
    next_x: Vec<u64>,
    terms: Vec<u64>,
    feasible: String,
    computed: String,
}

impl Serialize for CostMatrix {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let p = &self.problem;
        MatrixFile {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            tag: p.tag().into(),
            n_stages: p.n_stages(),
            n_terms: p.n_terms(),
            grids: p.grid().grids().iter().map(|g| bits(g.points())).collect(),
            controls: p.controls().iter().map(|u| bits(u)).collect(),
            next_x: bits(&self.next_x),
            terms: bits(&self.terms),
            feasible: flags(&self.feasible),
            computed: flags(&self.computed),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for CostMatrix {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<CostMatrix, D::Error> {
        let f = MatrixFile::deserialize(d)?;
        from_file(f).map_err(serde::de::Error::custom)
    }
}

fn from_file(f: MatrixFile) -> Result<CostMatrix, String> {
    if f.format != FORMAT_NAME {
        return Err(format!("not a cost-matrix file (format {:?})", f.format));
    }
    if f.version != FORMAT_VERSION {
        return Err(format!(
            "unsupported version {} (this build reads {FORMAT_VERSION})",
            f.version
        ));
    }
    let grids = f
        .grids
        .iter()
        .map(|g| Grid::from_points(unbits(g)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let controls = f.controls.iter().map(|u| unbits(u)).collect();
    let problem = Problem::new(grids, controls, f.n_stages, f.n_terms)
        .map_err(|e| e.to_string())?
        .with_tag(f.tag);
    let n = problem.n_entries();
    let feasible = unflags(&f.feasible)?;
    let computed = unflags(&f.computed)?;
    if f.next_x.len() != n * problem.dims()
        || f.terms.len() != n * problem.n_terms()
        || feasible.len() != n
        || computed.len() != n
    {
        return Err("entry arrays do not match the problem size".into());
    }
    Ok(CostMatrix {
        problem,
        next_x: unbits(&f.next_x),
        terms: unbits(&f.terms),
        feasible,
        computed,
    })
}
