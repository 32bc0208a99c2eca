//! Crash safety and concurrency of `kirchhoff run`, on the real binary and the toy DP study
//! `tests/experiments/toy_dp.toml` (864 cost-matrix entries, of which the pruned DP evaluates
//! 177, some of them on demand in the forward passes; well under a second):
//!
//! - a run killed with SIGKILL at 22 deterministic points across the cost matrix, the
//!   reconstruction and the output phase (the `KIRCHHOFF_TEST_KILL_AT` hook of the experiments
//!   layer) and at a few timed points from outside never leaves a directory that looks complete,
//!   and resuming it gives outputs byte-identical to an uninterrupted run;
//! - a second run into a directory a live run holds refuses with `experiment::E106`, and the lock
//!   dies with its holder;
//! - a full disk (`/dev/full`, a file-size limit) or an unwritable directory is a coded error
//!   with no half-written result.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const TOY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/experiments/toy_dp.toml");
const TWO_MASSES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systems/examples/two_masses.toml");

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kirchhoff-crash-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// `kirchhoff -q run TOY --out DIR --threads 1 --checkpoint-every 64` with extra environment.
/// One thread makes the order of the crash points deterministic.
fn run_cmd(out: &Path, env: &[(&str, &str)]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kirchhoff"));
    c.args(["-q", "run", TOY, "--out"])
        .arg(out)
        .args(["--threads", "1", "--checkpoint-every", "64"])
        .env_remove("KIRCHHOFF_LOG")
        .env_remove("KIRCHHOFF_TEST_KILL_AT")
        .env_remove("KIRCHHOFF_TEST_STALL_AT");
    for (k, v) in env {
        c.env(k, v);
    }
    c
}

fn run(out: &Path, env: &[(&str, &str)]) -> Output {
    run_cmd(out, env).output().expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Every file under `dir` (relative path, bytes), sorted; the lock file's text is a pid.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("readable") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != ".lock") {
                let rel = p.strip_prefix(dir).expect("inside").to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).expect("readable")));
            }
        }
    }
    out.sort();
    out
}

fn assert_same_tree(reference: &[(String, Vec<u8>)], dir: &Path, what: &str) {
    let got = tree(dir);
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(reference), names(&got), "{what}: different files");
    for ((name, a), (_, b)) in reference.iter().zip(&got) {
        assert!(a == b, "{what}: `{name}` differs from the uninterrupted run");
    }
}

#[cfg(unix)]
fn killed_by_sigkill(o: &Output) -> bool {
    use std::os::unix::process::ExitStatusExt;
    o.status.signal() == Some(9)
}

#[test]
#[cfg(unix)]
fn killed_runs_never_look_complete_and_resume_byte_identically() {
    let t = Instant::now();
    let root = temp_dir("kill");
    let reference_dir = root.join("reference");
    let o = run(&reference_dir, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = tree(&reference_dir);
    assert!(reference.iter().any(|(n, _)| n == "manifest.json"));
    // Spread over each phase: the first and last of the 177 entries, around checkpoint writes
    // (every 64 entries of a stage, and at its end), each kind of reconstruction point, staged files, moves and the manifest.
    let points: &[(&str, usize)] = &[
        ("matrix", 1),
        ("matrix", 50),
        ("matrix", 64),
        ("matrix", 65),
        ("matrix", 100),
        ("matrix", 128),
        ("matrix", 129),
        ("matrix", 170),
        ("matrix", 176),
        ("matrix", 177),
        ("reconstruction", 1),
        ("reconstruction", 4),
        ("reconstruction", 7),
        ("reconstruction", 10),
        ("reconstruction", 12),
        ("output", 1),
        ("output", 9),
        ("output", 26),
        ("output", 27),
        ("output", 40),
        ("output", 52),
        ("output", 53),
    ];
    for (i, (phase, n)) in points.iter().enumerate() {
        let dir = root.join(format!("k{i}"));
        let at = format!("{phase}:{n}");
        let o = run(&dir, &[("KIRCHHOFF_TEST_KILL_AT", &at)]);
        assert!(
            killed_by_sigkill(&o),
            "{at}: the run was not killed: {:?} {}",
            o.status,
            stderr(&o)
        );
        assert!(!dir.join("manifest.json").exists(), "{at}: a killed run looks complete");
        let o = run(&dir, &[]);
        assert!(o.status.success(), "{at}: resume failed: {}", stderr(&o));
        assert_same_tree(&reference, &dir, &at);
    }
    // Kills from outside at times spread over a run, twice into the same directory before the
    // resume, as a user's `kill -9` would land.
    for (i, ms) in [40u64, 120, 250].into_iter().enumerate() {
        let dir = root.join(format!("timed{i}"));
        for _ in 0..2 {
            let mut child = run_cmd(&dir, &[])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("spawns");
            std::thread::sleep(Duration::from_millis(ms));
            let _ = child.kill();
            let _ = child.wait();
            // A kill that lands after the manifest was written finds a complete result; a
            // directory with a manifest must then hold exactly the uninterrupted run's files.
            if dir.join("manifest.json").exists() {
                assert_same_tree(&reference, &dir, &format!("complete-looking after {ms} ms"));
            }
        }
        let o = run(&dir, &[]);
        assert!(o.status.success(), "{ms} ms: resume failed: {}", stderr(&o));
        assert_same_tree(&reference, &dir, &format!("killed after {ms} ms"));
    }
    let _ = std::fs::remove_dir_all(&root);
    eprintln!("kill test: {:.1} s", t.elapsed().as_secs_f64());
}

#[test]
#[cfg(unix)]
fn a_second_run_into_a_held_directory_refuses_and_the_lock_dies_with_its_holder() {
    let dir = temp_dir("lock");
    let out = dir.join("out");
    let mut first = run_cmd(&out, &[("KIRCHHOFF_TEST_STALL_AT", "matrix:10")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawns");
    // The holder writes its pid into the lock file once it holds the lock, and the cost matrix
    // (where it stalls) starts after the checkpoint directory exists.
    let t = Instant::now();
    let pid = first.id().to_string();
    while !(std::fs::read_to_string(out.join(".lock")).is_ok_and(|s| s.trim() == pid)
        && out.join("checkpoints").is_dir())
    {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the first run never took the lock"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = run(&out, &[]);
    let e = stderr(&o);
    assert!(!o.status.success(), "the second run went ahead");
    assert!(e.contains("experiment::E106: "), "{e}");
    assert!(e.contains(&format!("is in use by another run (process {pid})")), "{e}");
    assert!(e.contains("help: wait for that run to finish"), "{e}");
    assert!(!out.join("manifest.json").exists());
    // The holder's staging area is untouched by the refused run.
    assert!(
        out.join(format!(".tmp-{pid}")).is_dir(),
        "the refused run touched the holder's files"
    );
    first.kill().expect("kill -9");
    let _ = first.wait();
    // The operating system released the lock of the killed holder.
    let o = run(&out, &[]);
    assert!(o.status.success(), "after the holder died: {}", stderr(&o));
    assert!(out.join("manifest.json").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `kirchhoff ARGS` under `sh` with a file-size limit of `blocks` and SIGXFSZ ignored, so
/// that writes beyond the limit fail with EFBIG: a full disk that works without root or a
/// dedicated file system, and also for root, whom permission bits do not stop.
fn with_file_size_limit(blocks: u32, args: &[&str]) -> Output {
    let mut script = format!("trap '' XFSZ; ulimit -f {blocks}; exec \"$0\"");
    for i in 1..=args.len() {
        script.push_str(&format!(" \"${i}\""));
    }
    Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_kirchhoff"))
        .args(args)
        .env_remove("KIRCHHOFF_TEST_KILL_AT")
        .env_remove("KIRCHHOFF_TEST_STALL_AT")
        .output()
        .expect("sh runs")
}

#[test]
#[cfg(unix)]
fn simulate_to_a_full_device_is_a_coded_error_and_keeps_the_device() {
    use std::os::unix::fs::FileTypeExt;
    let o = Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
        .args(["simulate", TWO_MASSES, "--stop", "10", "-o", "/dev/full"])
        .output()
        .expect("runs");
    let e = stderr(&o);
    assert!(!o.status.success(), "writing to /dev/full succeeded");
    assert!(e.contains("cli::E016: cannot write `/dev/full`"), "{e}");
    assert!(e.contains("help: free space"), "{e}");
    // Written in place, not replaced by a renamed temporary file.
    let ft = std::fs::metadata("/dev/full").expect("/dev/full").file_type();
    assert!(ft.is_char_device(), "/dev/full was replaced");
}

#[test]
#[cfg(unix)]
fn simulate_into_an_unwritable_place_leaves_no_file() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("ro");
    let ro = dir.join("ro");
    std::fs::create_dir_all(&ro).expect("dir");
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).expect("chmod");
    let csv = ro.join("out.csv");
    let args = ["simulate", TWO_MASSES, "--stop", "10", "-o", csv.to_str().unwrap()];
    // Permission bits do not stop root; then the kernel's file-size limit refuses the write.
    let bits_bind = std::fs::write(ro.join("probe"), b"x").is_err();
    let o = if bits_bind {
        Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args(args)
            .output()
            .expect("runs")
    } else {
        with_file_size_limit(0, &args)
    };
    let e = stderr(&o);
    assert!(!o.status.success(), "the write succeeded");
    assert!(e.contains("cli::E016: cannot write"), "{e}");
    let left: Vec<_> = std::fs::read_dir(&ro)
        .expect("dir")
        .flatten()
        .map(|e| e.file_name())
        .filter(|n| n != "probe")
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg(unix)]
fn run_on_a_full_disk_is_a_coded_error_and_leaves_no_result() {
    let dir = temp_dir("full");
    let out = dir.join("out");
    let o = run(&out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Rerun with room for the lock and the complete checkpoint (which is only read) but not for
    // the results: the previous result is withdrawn and no new one completes.
    let o = with_file_size_limit(1, &["-q", "run", TOY, "--out", out.to_str().unwrap(), "--threads", "1"]);
    let e = stderr(&o);
    assert!(!o.status.success(), "the run succeeded on a full disk");
    assert!(e.contains("experiment::E103: "), "{e}");
    assert!(e.contains("help: free space"), "{e}");
    assert!(!out.join("manifest.json").exists(), "a failed run looks complete");
    assert!(
        !out.join("kpis.csv").exists(),
        "the previous result was left without its manifest"
    );
    let staged = std::fs::read_dir(&out)
        .expect("dir")
        .flatten()
        .any(|e| e.file_name().to_string_lossy().starts_with(".tmp-"));
    assert!(!staged, "a staging area was left behind");
    // With the room back the run completes.
    let o = run(&out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("manifest.json").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg(unix)]
fn run_into_an_unwritable_directory_is_a_coded_error() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("run-ro");
    let ro = dir.join("ro");
    std::fs::create_dir_all(&ro).expect("dir");
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).expect("chmod");
    let out = ro.join("out");
    let bits_bind = std::fs::write(ro.join("probe"), b"x").is_err();
    let o = if bits_bind {
        run(&out, &[])
    } else {
        // Root: the directory can be created, but no file can be written into it.
        with_file_size_limit(0, &["-q", "run", TOY, "--out", out.to_str().unwrap()])
    };
    let e = stderr(&o);
    assert!(!o.status.success(), "the run succeeded");
    assert!(e.contains("experiment::E103: "), "{e}");
    assert!(!out.join("manifest.json").exists());
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `run --shard` (from the flag, a Slurm array task and a Kubernetes completion index) and
/// `merge` on the real binary: five shards of 864 entries (an uneven split) merge into a
/// directory byte-identical to the unsharded run; an incomplete set and an impossible shard
/// are refused with their codes.
#[test]
fn sharded_runs_merge_byte_identically() {
    let root = temp_dir("shard");
    let whole = root.join("whole");
    let o = run(&whole, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = tree(&whole);
    let mut dirs = Vec::new();
    for i in 1..=5 {
        let d = root.join(format!("s{i}"));
        let mut c = run_cmd(&d, &[]);
        c.env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX");
        match i {
            2 => {
                c.args(["--shard", "auto"])
                    .env("SLURM_ARRAY_TASK_ID", "1")
                    .env("SLURM_ARRAY_TASK_MIN", "0")
                    .env("SLURM_ARRAY_TASK_COUNT", "5");
            }
            3 => {
                c.args(["--shard", "auto/5"]).env("JOB_COMPLETION_INDEX", "2");
            }
            _ => {
                c.args(["--shard", &format!("{i}/5")]);
            }
        }
        let o = c.output().expect("the binary runs");
        assert!(o.status.success(), "shard {i}: {}", stderr(&o));
        assert!(d.join("shard.json").exists() && !d.join("kpis.csv").exists());
        dirs.push(d);
    }
    let merge = |dirs: &[PathBuf], out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_kirchhoff"))
            .args(["-q", "merge"])
            .args(dirs)
            .arg("--out")
            .arg(out)
            .args(["--threads", "1"])
            .env_remove("KIRCHHOFF_LOG")
            .output()
            .expect("the binary runs")
    };
    let merged = root.join("merged");
    let o = merge(&dirs, &merged);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_tree(&reference, &merged, "merged shards");

    let o = merge(&dirs[..4], &root.join("incomplete"));
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("experiment::E107") && stderr(&o).contains("missing shard 5/5"),
        "{}",
        stderr(&o)
    );
    let mut c = run_cmd(&root.join("bad"), &[]);
    let o = c.args(["--shard", "6/5"]).output().expect("the binary runs");
    assert!(!o.status.success());
    assert!(stderr(&o).contains("cli::E019"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&root);
}
