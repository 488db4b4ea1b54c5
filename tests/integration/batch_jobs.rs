//! Batch jobs that survive their time limit: a signal or a wall-clock budget makes a run
//! checkpoint and exit with status 75, and `csph resume` continues it, on the same
//! decomposition bitwise, on another one (cells, the single-cell driver) to the
//! decomposition-invariance tolerance; a corrupt or foreign checkpoint is refused.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::final_csv::max_diff as final_csv_diff;
use crate::common::{csph, stderr};
use csph::output::Snapshot;
use csph::parallel::{ParallelOptions, run_parallel_loaded};
use csph::resume::{ResumeOptions, resume};
use csph::run::{RunOptions, run_loaded};
use csph::scene::{LoadedScene, load_scene};
use csph_runtime::stop::EXIT_CHECKPOINTED;
use csph_runtime::{DecompositionConfig, Mode};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("csph-batch-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf8 path")
}

/// The Sedov blast of `inputs/sedov2d.toml` (10 000 particles, ~250 steps) with snapshots:
/// long enough for a signal to land mid-run.
const SEDOV: &[&str] = &["inputs/sedov2d.toml", "--quiet", "--set", "output.snapshot_every=0.01"];

/// Runs `csph run SEDOV --out dir extra…` and sends SIGTERM once it is stepping (its first
/// snapshot is written); returns the output and the run's wall time.
fn run_and_signal(dir: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&str> = vec!["run"];
    args.extend(SEDOV);
    args.extend(["--out", s(dir)]);
    args.extend(extra);
    let mut child = Command::new(env!("CARGO_BIN_EXE_csph"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the csph binary starts");
    // the log says when stepping starts; the signal comes a little later
    let err = child.stderr.take().expect("stderr");
    let mut lines = BufReader::new(err).lines();
    let mut log = String::new();
    for line in lines.by_ref() {
        let line = line.expect("log line");
        log.push_str(&line);
        log.push('\n');
        if line.contains("run starts") || line.contains("parallel run starts") {
            break;
        }
    }
    std::thread::sleep(Duration::from_millis(400));
    let pid = child.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status().expect("kill runs");
    assert!(killed.success(), "kill -TERM {pid} failed");
    for line in lines {
        log.push_str(&line.expect("log line"));
        log.push('\n');
    }
    let mut o = child.wait_with_output().expect("the run ends");
    o.stderr = log.into_bytes();
    o
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The snapshot files a folder's series lists, with their bytes.
fn series(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let pvd = String::from_utf8(read(&dir.join("snapshots.pvd"))).expect("utf8");
    pvd.split("file=\"")
        .skip(1)
        .filter_map(|r| r.split('"').next())
        .map(|f| (f.to_string(), read(&dir.join(f))))
        .collect()
}

#[test]
fn sigterm_checkpoints_a_single_cell_run_and_the_resume_is_bitwise() {
    let whole = scratch("sig-whole");
    let mut args = vec!["run"];
    args.extend(SEDOV);
    args.extend(["--out", s(&whole)]);
    let o = csph(&args);
    assert!(o.status.success(), "{}", stderr(&o));

    let dir = scratch("sig-cut");
    let o = run_and_signal(&dir, &[]);
    assert_eq!(
        o.status.code(),
        Some(EXIT_CHECKPOINTED as i32),
        "the signalled run must exit 75: {}",
        stderr(&o)
    );
    let msg = stderr(&o);
    assert!(
        msg.contains("a signal stopped the run") && msg.contains("csph resume"),
        "{msg}"
    );
    assert!(dir.join("checkpoint.bin").is_file());
    assert!(
        !dir.join("final.csv").exists(),
        "an interrupted run wrote its final state"
    );

    let o = csph(&["resume", s(&dir)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        read(&whole.join("final.csv")) == read(&dir.join("final.csv")),
        "the resumed final state differs from the uninterrupted run's"
    );
    // the snapshot series continues as one run would have written it
    assert_eq!(series(&whole), series(&dir), "the snapshot series differ");
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_time_limit_stops_in_time_and_the_run_resumes() {
    // finer than SEDOV (~16 000 particles, ~330 steps): several seconds, whatever the machine
    let finer = ["--set", "lattice.spacing=0.008"];
    let whole = scratch("limit-whole");
    let mut args = vec!["run"];
    args.extend(SEDOV);
    args.extend(finer);
    args.extend(["--out", s(&whole)]);
    let t0 = Instant::now();
    let o = csph(&args);
    let full_s = t0.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", stderr(&o));

    // a budget of about half the run: it must stop before its end, with a checkpoint
    let limit = (0.5 * full_s).max(1.5);
    let dir = scratch("limit-cut");
    let mut args = vec!["run"];
    args.extend(SEDOV);
    args.extend(finer);
    let limit_arg = format!("{limit:.3}");
    args.extend(["--out", s(&dir), "--time-limit", &limit_arg]);
    let t0 = Instant::now();
    let o = csph(&args);
    let took = t0.elapsed().as_secs_f64();
    eprintln!("uninterrupted {full_s:.2} s; limit {limit:.2} s, stopped after {took:.2} s");
    assert_eq!(o.status.code(), Some(EXIT_CHECKPOINTED as i32), "{}", stderr(&o));
    assert!(stderr(&o).contains("the time limit stopped the run"), "{}", stderr(&o));
    assert!(took < limit, "the run took {took:.2} s against a limit of {limit:.2} s");
    let o = csph(&["resume", s(&dir), "--time-limit", "1h"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        read(&whole.join("final.csv")) == read(&dir.join("final.csv")),
        "the resumed final state differs from the uninterrupted run's"
    );
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A parallel run stopped by a signal continues bitwise on its own decomposition: the
/// checkpoint carries the cells' lists and forces no rebuild.
#[test]
fn sigterm_checkpoints_a_parallel_run_and_the_resume_is_bitwise() {
    let cells = ["--cells", "4", "--threads", "2", "--decomposition", "flow"];
    let whole = scratch("psig-whole");
    let mut args = vec!["run"];
    args.extend(SEDOV);
    args.extend(["--out", s(&whole)]);
    args.extend(cells);
    let o = csph(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = scratch("psig-cut");
    let o = run_and_signal(&dir, &cells);
    assert_eq!(o.status.code(), Some(EXIT_CHECKPOINTED as i32), "{}", stderr(&o));
    let o = csph(&["resume", s(&dir)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        read(&whole.join("final.csv")) == read(&dir.join("final.csv")),
        "the resumed final state differs from the uninterrupted run's"
    );
    // the step history continues: one row per step, as in the uninterrupted run
    let rows = |d: &Path| {
        String::from_utf8(read(&d.join("steps.csv")))
            .expect("utf8")
            .lines()
            .count()
    };
    assert_eq!(rows(&whole), rows(&dir), "steps.csv rows");
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&dir);
}

fn sedov_small() -> LoadedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/sedov2d.toml");
    let set: Vec<String> = ["lattice.spacing=0.02", "t_end=0.02", "output.snapshot_every=0"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    load_scene(&path, &set).expect("scene")
}

/// Largest relative difference in ρ and e, and in |v| against the largest speed (the
/// measure of tests/integration/runtime_invariance.rs).
fn max_diff(a: &Snapshot, b: &Snapshot) -> f64 {
    assert_eq!(a.n_particles(), b.n_particles());
    let vmax =
        a.v.iter()
            .map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt())
            .fold(1e-300, f64::max);
    let mut worst: f64 = 0.0;
    for name in ["rho", "e"] {
        let (x, y) = (a.scalar(name).expect(name), b.scalar(name).expect(name));
        for (p, q) in x.iter().zip(y) {
            worst = worst.max((p - q).abs() / p.abs().max(1e-300));
        }
    }
    for (u, w) in a.v.iter().zip(&b.v) {
        worst = worst.max(((u[0] - w[0]).powi(2) + (u[1] - w[1]).powi(2)).sqrt() / vmax);
    }
    worst
}

/// Copies the run folder `from` to a fresh folder `name`.
fn copy_run(from: &Path, name: &str) -> PathBuf {
    let to = scratch(name);
    std::fs::create_dir_all(&to).expect("folder");
    for e in std::fs::read_dir(from).expect("run folder") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
    }
    to
}

/// Resumed on other decompositions, a run equals the uninterrupted one to the tolerance of
/// the decomposition-invariance tests (1e-10: the order of the pair sums changes, nothing
/// else; the differences start at 1 ulp and grow over the steps).
#[test]
fn resume_onto_other_cells_and_drivers_is_within_the_invariance_tolerance() {
    let loaded = sedov_small();
    let cfg = DecompositionConfig {
        cells: 4,
        threads: 2,
        mode: Mode::Flow,
        checkpoint_every: 10,
        ..Default::default()
    };
    let popts = |out: Option<PathBuf>, cfg: DecompositionConfig| ParallelOptions {
        run: RunOptions {
            no_output: out.is_none(),
            out: out.unwrap_or_default(),
            ..Default::default()
        },
        decomposition: cfg,
        halo_delay: None,
        emulate: None,
    };
    let whole = run_parallel_loaded(&loaded, &popts(None, cfg.clone())).expect("uninterrupted run");
    let steps = whole.outcome.summary.steps;
    assert!(steps > 20, "{steps} steps: the checkpoint must leave steps to resume");
    let dir = scratch("redecompose");
    run_parallel_loaded(&loaded, &popts(Some(dir.clone()), cfg)).expect("run with checkpoints");
    let tol = 1e-10;
    let onto = |name: &str, opts: ResumeOptions| {
        let d = copy_run(&dir, name);
        let r = resume(&d, &opts).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let o = r.outcome().expect("rank 0").clone();
        let _ = std::fs::remove_dir_all(&d);
        assert_eq!(o.summary.steps, steps, "{name}: steps");
        let diff = max_diff(&whole.outcome.snapshot, &o.snapshot);
        assert!(diff <= tol, "{name}: differs from the uninterrupted run by {diff:e}");
        o
    };
    let o16 = onto(
        "onto16",
        ResumeOptions {
            cells: Some(16),
            ..Default::default()
        },
    );
    assert_eq!(o16.summary.extra.get("cells").and_then(|v| v.as_u64()), Some(16));
    onto(
        "onto1",
        ResumeOptions {
            cells: Some(1),
            ..Default::default()
        },
    );
    let single = onto(
        "single",
        ResumeOptions {
            single_cell: true,
            ..Default::default()
        },
    );
    assert_eq!(single.summary.extra.get("cells").and_then(|v| v.as_u64()), Some(1));

    // a single-cell run's checkpoint goes on on 4 cells
    let serial = scratch("serial-ck");
    let run = RunOptions {
        out: serial.clone(),
        checkpoint_every: 10,
        ..Default::default()
    };
    let s_whole = run_loaded(&loaded, &run).expect("single-cell run with checkpoints");
    assert_eq!(s_whole.summary.steps, steps);
    let d = copy_run(&serial, "serial-onto4");
    let r = resume(
        &d,
        &ResumeOptions {
            cells: Some(4),
            threads: Some(2),
            ..Default::default()
        },
    )
    .expect("resume on 4 cells")
    .into_parallel()
    .expect("on the runtime");
    let diff = max_diff(&s_whole.snapshot, &r.outcome.snapshot);
    assert!(diff <= tol, "single cell onto 4 cells: differs by {diff:e}");
    // and by default it stays on the single-cell driver, bitwise
    let d1 = copy_run(&serial, "serial-again");
    let again = resume(&d1, &ResumeOptions::default())
        .expect("resume")
        .into_single_cell()
        .expect("single-cell driver");
    assert_eq!(again.snapshot.x, s_whole.snapshot.x, "positions differ after resume");
    assert_eq!(again.snapshot.scalar("rho"), s_whole.snapshot.scalar("rho"));
    for p in [dir, serial, d, d1] {
        let _ = std::fs::remove_dir_all(p);
    }
}

/// A checkpoint that is not this run's, of another format version, or corrupt, is refused
/// with an error naming the file and saying what is wrong.
#[test]
fn a_corrupt_or_foreign_checkpoint_is_refused() {
    let a = scratch("foreign-a");
    let o = csph(&[
        "run",
        "inputs/sedov2d.toml",
        "--quiet",
        "--out",
        s(&a),
        "--set",
        "lattice.spacing=0.04",
        "--set",
        "t_end=0.01",
        "--checkpoint-every",
        "5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let b = scratch("foreign-b");
    let o = csph(&[
        "run",
        "inputs/sod.toml",
        "--quiet",
        "--out",
        s(&b),
        "--checkpoint-every",
        "5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ck = a.join("checkpoint.bin");
    let good = read(&ck);
    // foreign: the other run's checkpoint in this folder
    std::fs::copy(b.join("checkpoint.bin"), &ck).expect("copy");
    let o = csph(&["resume", s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("does not belong"), "{}", stderr(&o));
    // another format version
    let mut other = good.clone();
    other[0] = other[0].wrapping_add(1);
    std::fs::write(&ck, &other).expect("write");
    let o = csph(&["resume", s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("checkpoint version"), "{}", stderr(&o));
    // corrupt: cut short, and garbage in the particles
    std::fs::write(&ck, &good[..good.len() - 100]).expect("write");
    let o = csph(&["resume", s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("truncated") && stderr(&o).contains("checkpoint.bin"),
        "{}",
        stderr(&o)
    );
    std::fs::write(&ck, b"not a checkpoint at all").expect("write");
    let o = csph(&["resume", s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("checkpoint.bin"), "{}", stderr(&o));
    // one flipped bit among the particles (near the end: the last cell's block), and one in
    // the head: refused by the checksums, not resumed with a changed number
    for at in [good.len() - 40, good.len() / 3, 40] {
        let mut flipped = good.clone();
        flipped[at] ^= 0x10;
        std::fs::write(&ck, &flipped).expect("write");
        let o = csph(&["resume", s(&a)]);
        assert_eq!(o.status.code(), Some(1), "byte {at}: {}", stderr(&o));
        assert!(stderr(&o).contains("checkpoint.bin"), "byte {at}: {}", stderr(&o));
    }
    // the good one still resumes
    std::fs::write(&ck, &good).expect("write");
    let o = csph(&["resume", s(&a)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn bad_batch_flags_are_clear_errors() {
    let out = scratch("badflags");
    for (flags, want) in [
        (&["--time-limit", "soon"][..], "not a duration"),
        (&["--time-limit", "0"], "must be positive"),
        (&["--checkpoint-signal", "KILL"], "not a signal"),
        (&["--checkpoint-signal", "9"], "cannot be caught"),
    ] {
        let mut args = vec!["run", "inputs/sod.toml", "--quiet", "--out", s(&out)];
        args.extend(flags);
        let o = csph(&args);
        assert_eq!(o.status.code(), Some(2), "{flags:?} accepted");
        assert!(stderr(&o).contains(want), "{flags:?}: {}", stderr(&o));
    }
}

/// The Slurm example chains jobs: with stand-ins for `srun`, `squeue`, `scontrol` and
/// `sbatch` (the first job is given 1 s, the next an hour), the first job checkpoints and
/// exits 75, submits the second, which resumes and finishes the run.
#[test]
fn the_slurm_chain_script_resumes_until_the_run_finishes() {
    let root = scratch("slurm");
    let bin = root.join("bin");
    std::fs::create_dir_all(&bin).expect("shim folder");
    let shim = |name: &str, body: &str| {
        let p = bin.join(name);
        std::fs::write(&p, format!("#!/bin/bash\n{body}\n")).expect("shim");
        let ok = Command::new("chmod").arg("+x").arg(&p).status().expect("chmod");
        assert!(ok.success());
    };
    shim("srun", "while [[ $1 == -* ]]; do shift; done\nexec \"$@\"");
    let calls = root.join("squeue_calls");
    shim(
        "squeue",
        &format!(
            "echo x >> {0}\nif [ $(wc -l < {0}) -eq 1 ]; then echo 01:01; else echo 01:00:00; fi",
            calls.display()
        ),
    );
    shim("scontrol", "exit 1");
    shim(
        "sbatch",
        "for a in \"$@\"; do case $a in --export=*) IFS=, read -r -a kv <<< \"${a#--export=}\"; \
         for p in \"${kv[@]}\"; do [[ $p == *=* ]] && export \"$p\"; done; shift ;; esac; done\n\
         echo \"sbatch $*\" >> \"$SHIM_LOG\"\nbash \"$@\"",
    );
    let out = root.join("run");
    let set = ["--set", "lattice.spacing=0.02", "--set", "t_end=0.02"];
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/slurm/csph-chain.sbatch");
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let o = Command::new("bash")
        .arg(&script)
        .arg("inputs/sedov2d.toml")
        .arg(&out)
        .args(set)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("PATH", path)
        .env("SLURM_NTASKS", "1")
        .env("SLURM_JOB_ID", "1")
        .env("SLURM_SUBMIT_DIR", env!("CARGO_MANIFEST_DIR"))
        .env("CSPH", env!("CARGO_BIN_EXE_csph"))
        .env("CELLS", "2")
        .env("CHAIN_SCRIPT", &script)
        .env("SHIM_LOG", root.join("sbatch.log"))
        .env("RUST_LOG", "warn")
        .output()
        .expect("bash runs");
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    // the first job's status is its own: checkpointed
    assert_eq!(o.status.code(), Some(EXIT_CHECKPOINTED as i32), "{log}");
    assert!(log.contains("checkpointed: submitting job 2"), "{log}");
    assert!(
        log.contains("resuming") && log.contains("the run finished (job 2)"),
        "{log}"
    );
    let submitted = String::from_utf8(read(&root.join("sbatch.log"))).expect("utf8");
    assert_eq!(submitted.lines().count(), 1, "{submitted}");
    // the chain's result is one run's
    let whole = root.join("whole");
    let mut args = vec![
        "run",
        "inputs/sedov2d.toml",
        "--quiet",
        "--out",
        s(&whole),
        "--cells",
        "2",
    ];
    args.extend(set);
    let o = csph(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = final_csv_diff(&whole.join("final.csv"), &out.join("final.csv"));
    assert!(d <= 1e-10, "the chained run differs from one run by {d:e}");
    let _ = std::fs::remove_dir_all(&root);
}
