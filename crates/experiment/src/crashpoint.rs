//! Deterministic crash points for the crash-safety tests (`tests/crash.rs`).
//!
//! A test cannot kill a process at an exact moment by timing, so the runner counts the points
//! where a crash matters: every cost-matrix stage evaluation (`matrix`), every reconstructed
//! stage and re-simulation (`reconstruction`) and every output file staged, moved or marked
//! complete (`output`). With `KIRCHHOFF_TEST_KILL_AT=<phase>:<n>` the process kills itself
//! with SIGKILL (no destructors, no flushing: exactly `kill -9`) when it reaches the `n`-th
//! point of that phase; with `KIRCHHOFF_TEST_STALL_AT=<phase>:<n>` it sleeps there instead,
//! so a test can act while a run holds its output directory. Without these variables a crash
//! point is one relaxed atomic increment.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// The phases whose points are counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Phase {
    Matrix,
    Reconstruction,
    Output,
}

impl Phase {
    fn index(self) -> usize {
        match self {
            Phase::Matrix => 0,
            Phase::Reconstruction => 1,
            Phase::Output => 2,
        }
    }

    fn parse(s: &str) -> Option<Phase> {
        match s {
            "matrix" => Some(Phase::Matrix),
            "reconstruction" => Some(Phase::Reconstruction),
            "output" => Some(Phase::Output),
            _ => None,
        }
    }
}

#[derive(Clone, Copy)]
enum Action {
    Kill,
    Stall,
}

static COUNTS: [AtomicUsize; 3] = [AtomicUsize::new(0), AtomicUsize::new(0), AtomicUsize::new(0)];

fn target() -> Option<(Phase, usize, Action)> {
    static TARGET: OnceLock<Option<(Phase, usize, Action)>> = OnceLock::new();
    *TARGET.get_or_init(|| {
        let parse = |var: &str, action| {
            let v = std::env::var(var).ok()?;
            let (phase, n) = v.split_once(':')?;
            Some((Phase::parse(phase.trim())?, n.trim().parse().ok()?, action))
        };
        parse("KIRCHHOFF_TEST_KILL_AT", Action::Kill).or_else(|| parse("KIRCHHOFF_TEST_STALL_AT", Action::Stall))
    })
}

/// Counts a point of `phase` and crashes or stalls there if a test asked for it.
pub(crate) fn reached(phase: Phase) {
    let n = COUNTS[phase.index()].fetch_add(1, Ordering::Relaxed) + 1;
    match target() {
        Some((p, at, Action::Kill)) if p == phase && at == n => kill_self(),
        Some((p, at, Action::Stall)) if p == phase && at == n => {
            std::thread::sleep(std::time::Duration::from_secs(120))
        }
        _ => {}
    }
}

fn kill_self() -> ! {
    #[cfg(unix)]
    // SAFETY: kill(2) on the own process id has no memory-safety preconditions.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGKILL);
    }
    std::process::abort()
}
