//! Soak run (issue 13, item 5): one experiment run several times in one process through the
//! library API, with the peak resident memory of each repetition. The kernel's high-water mark
//! (`VmHWM`) is reset before each repetition (`/proc/self/clear_refs`), so each figure is that
//! repetition's own peak; the resident size after it (`VmRSS`) shows what stays behind.
//!
//! Run with `cargo bench --bench soak`. Environment: `SOAK_EXPERIMENT` (default the ambient
//! sweep, `systems/ev_heat_pump/experiments/paper_sweep.toml`), `SOAK_REPS` (default 3),
//! `SOAK_THREADS` (default 2). It fails (exit 1) when a later repetition's peak exceeds the
//! first's by more than 5 % plus 4 MiB: memory that grows from run to run is a leak.

use kirchhoff::{ExperimentSettings, Session};
use std::path::PathBuf;
use std::time::Instant;

/// A field of `/proc/self/status` in KiB.
fn status_kib(field: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn reset_peak() -> bool {
    // "5" resets the peak RSS to the current RSS (Linux 4.0 and later).
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let exp = std::env::var("SOAK_EXPERIMENT")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join("systems/ev_heat_pump/experiments/paper_sweep.toml"));
    let reps: usize = std::env::var("SOAK_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let threads: usize = std::env::var("SOAK_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let out = std::env::temp_dir().join(format!("kirchhoff-soak-{}", std::process::id()));
    let settings = ExperimentSettings {
        threads: Some(threads),
        ..ExperimentSettings::default()
    };
    println!("soak: {} x {reps}, {threads} threads", exp.display());
    println!("before: RSS {} KiB", status_kib("VmRSS:").unwrap_or(0));
    println!("| repetition | wall (s) | peak RSS (MiB) | RSS after (MiB) | runs |");
    println!("|---:|---:|---:|---:|---:|");
    let mut peaks = Vec::new();
    let mut first_kpis: Option<Vec<u8>> = None;
    for r in 1..=reps {
        let dir = out.join(format!("rep{r}"));
        if !reset_peak() {
            eprintln!("cannot reset the peak RSS (/proc/self/clear_refs); figures are cumulative");
        }
        let t = Instant::now();
        // A new session each time, as an embedding tool would open one per study.
        let mut session = Session::new();
        let s = match session.run_experiment(&exp, &dir, &settings) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("repetition {r}: {e}");
                std::process::exit(2);
            }
        };
        drop(session);
        let wall = t.elapsed().as_secs_f64();
        let peak = status_kib("VmHWM:").unwrap_or(0);
        let after = status_kib("VmRSS:").unwrap_or(0);
        println!(
            "| {r} | {wall:.1} | {:.1} | {:.1} | {} |",
            peak as f64 / 1024.0,
            after as f64 / 1024.0,
            s.runs
        );
        // Every repetition must give the same results, or the comparison means nothing.
        let kpis = std::fs::read(dir.join("kpis.csv")).unwrap_or_default();
        match &first_kpis {
            None => first_kpis = Some(kpis),
            Some(k) if *k != kpis => {
                eprintln!("repetition {r} wrote a different kpis.csv");
                std::process::exit(1);
            }
            _ => {}
        }
        let _ = std::fs::remove_dir_all(&dir);
        peaks.push(peak);
    }
    let _ = std::fs::remove_dir_all(&out);
    let first = peaks[0] as f64;
    let worst = peaks.iter().skip(1).copied().max().unwrap_or(peaks[0]) as f64;
    let limit = first * 1.05 + 4.0 * 1024.0;
    println!(
        "peak of repetitions 2..{reps} / repetition 1: {:.3} (limit {:.3})",
        worst / first,
        limit / first
    );
    if worst > limit {
        eprintln!("memory grows from run to run");
        std::process::exit(1);
    }
}
