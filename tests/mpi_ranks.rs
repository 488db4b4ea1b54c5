//! Cells on MPI ranks (feature `mpi`): the real binary under `mpirun -np 2` gives the final
//! state of a single-process run, writes its outputs once, and fails cleanly (error on every
//! rank, non-zero exit, no hang) when the scene differs between ranks, when a cell fails on
//! one rank and when a rank dies.
//!
//! MPI can be initialised once per process, so every case is a separate `mpirun` of the
//! binary; `cargo test --features mpi --test mpi_ranks` needs `mpirun` (OpenMPI) on PATH.
#![cfg(feature = "mpi")]

#[path = "support/final_csv.rs"]
mod final_csv;

use final_csv::{max_diff, read_csv};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mpi").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// `mpirun` with the flags a root-run, 2-core CI box needs.
fn mpirun() -> Command {
    let mut c = Command::new("mpirun");
    c.args(["--oversubscribe", "--mca", "btl", "self,vader"])
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("RUST_LOG", "warn")
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// Runs `cmd`, killing it after `limit` (a hang is a failure, not a stuck test).
fn run_with_limit(mut cmd: Command, limit: Duration) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mpirun starts (install OpenMPI: apt-get install openmpi-bin libopenmpi-dev)");
    let t0 = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "mpirun hung for more than {:?}\nstdout:\n{}\nstderr:\n{}",
                limit,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn csph() -> &'static str {
    env!("CARGO_BIN_EXE_csph")
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn files(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .expect("output dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect()
}

/// One scene on 2 ranks against the same decomposition in one process and the single-cell
/// driver.
fn same_as_one_process(name: &str, scene: &str, set: &[&str], cells: &str) -> PathBuf {
    same_as_one_process_with(name, scene, set, cells, &[])
}

/// [`same_as_one_process`] with `extra` flags for both decomposed runs; returns the MPI run's
/// output folder.
fn same_as_one_process_with(name: &str, scene: &str, set: &[&str], cells: &str, extra: &[&str]) -> PathBuf {
    let dir = scratch(name);
    let (mpi_out, local_out, single_out) = (dir.join("mpi"), dir.join("local"), dir.join("single"));
    let mut args: Vec<String> = vec!["run".into(), scene.into(), "--quiet".into()];
    for s in set {
        args.push("--set".into());
        args.push((*s).into());
    }
    let with = |out: &Path, extra: &[&str]| {
        let mut a = args.clone();
        a.push("--out".into());
        a.push(out.display().to_string());
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let mut m = mpirun();
    let decomposed: Vec<&str> = ["--cells", cells].iter().chain(extra).copied().collect();
    m.args(["-np", "2", csph()]).args(with(&mpi_out, &decomposed));
    let o = run_with_limit(m, Duration::from_secs(180));
    assert!(o.status.success(), "mpirun -np 2 failed\n{}", text(&o));
    let local = Command::new(csph())
        .args(with(&local_out, &decomposed))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .output()
        .expect("csph runs");
    assert!(local.status.success(), "{}", text(&local));
    let single = Command::new(csph())
        .args(with(&single_out, &[]))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .output()
        .expect("csph runs");
    assert!(single.status.success(), "{}", text(&single));

    // the same decomposition gives the same arithmetic on 1 or 2 ranks
    let d_local = max_diff(&local_out.join("final.csv"), &mpi_out.join("final.csv"));
    assert_eq!(d_local, 0.0, "{name}: 2 ranks differ from one process by {d_local:e}");
    // and the decomposition-invariance tolerance holds against the single-cell driver
    let d_single = max_diff(&single_out.join("final.csv"), &mpi_out.join("final.csv"));
    assert!(d_single <= 1e-10, "{name}: 2 ranks vs single cell: {d_single:e}");
    // outputs written once, by rank 0: the same files as the one-process run
    assert_eq!(files(&mpi_out), files(&local_out), "{name}: output files differ");
    let summary = std::fs::read_to_string(mpi_out.join("summary.json")).expect("summary");
    assert!(
        summary.contains("\"ranks\": 2"),
        "{name}: summary does not say 2 ranks:\n{summary}"
    );
    // one result line on stdout: rank 1 prints nothing
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("particle-steps/s").count(), 1, "{}", text(&o));
    mpi_out
}

#[test]
fn sod_on_two_ranks_matches_one_process() {
    same_as_one_process("sod", "inputs/sod.toml", &["lattice.spacing=0.01", "t_end=0.08"], "4");
}

#[test]
fn probes_on_two_ranks_match_one_process() {
    // a solid scene with a particle probe (free surface) and a point probe: the candidates
    // travel in the cells' reports across ranks, the records are written once, by rank 0,
    // and are bitwise those of the one-process run
    let out = same_as_one_process_with(
        "probes",
        "inputs/al_spall.toml",
        &[
            "lattice.spacing=1.0e-5",
            "t_end=6.0e-7",
            "probes=[{name=\"fs\", kind=\"particle\", at=[3.0e-3], every=2.0e-8}, {name=\"mid\", kind=\"point\", at=[1.5e-3], material=\"al\"}]",
        ],
        "4",
        &["--decomposition", "flow", "--balance-every", "3"],
    );
    let local = out.parent().expect("scratch").join("local");
    for name in ["probe_fs.csv", "probe_mid.csv"] {
        let a = std::fs::read_to_string(local.join(name)).expect("one-process probe");
        let b = std::fs::read_to_string(out.join(name)).expect("2-rank probe");
        assert!(a.lines().count() > 20, "{name}: {} lines", a.lines().count());
        assert_eq!(a, b, "{name} differs between 1 and 2 ranks");
    }
}

#[test]
fn cells_that_move_between_ranks_change_no_number() {
    // Noh 2D in flow mode: the cells follow the matter inwards and their particle counts
    // drift apart; re-placed by particle count (reproducible) whenever the bisection
    // changes, cells move between the two ranks with their whole state, and the result is
    // still bitwise that of one process (where nothing moves)
    let out = same_as_one_process_with(
        "moves",
        "inputs/noh2d.toml",
        &["lattice.spacing=0.02", "t_end=0.03"],
        "6",
        &[
            "--decomposition",
            "flow",
            "--balance-every",
            "2",
            "--replace",
            "0",
            "--replace-by",
            "particles",
        ],
    );
    let (h, rows) = read_csv(&out.join("load.csv"));
    let col = h.iter().position(|c| c == "moved").expect("a moved column");
    let moved: f64 = rows.iter().map(|r| r[col]).sum();
    assert!(moved > 0.0, "no cell moved between the ranks: {rows:?}");
}

/// The small Sedov blast on 2 ranks, 4 flow cells (and `extra` flags), run twice: into
/// `whole` without checkpoints and into `ck` with a checkpoint every 7 steps (whose last
/// checkpoint a test resumes).
fn two_rank_runs(whole: &Path, ck: &Path, extra: &[&str]) {
    let base = [
        "run",
        "inputs/sedov2d.toml",
        "--quiet",
        "--set",
        "lattice.spacing=0.025",
        "--set",
        "t_end=0.01",
        "--cells",
        "4",
        "--decomposition",
        "flow",
    ];
    for (out, ckpt) in [(whole, &[][..]), (ck, &["--checkpoint-every", "7"][..])] {
        let mut m = mpirun();
        m.args(["-np", "2", csph()])
            .args(base)
            .args(ckpt)
            .args(extra)
            .arg("--out")
            .arg(out);
        let o = run_with_limit(m, Duration::from_secs(180));
        assert!(o.status.success(), "mpirun -np 2 run failed\n{}", text(&o));
    }
}

#[test]
fn a_run_resumed_under_mpi_equals_the_uninterrupted_run() {
    let dir = scratch("resume");
    let (whole, ck) = (dir.join("whole"), dir.join("ck"));
    two_rank_runs(&whole, &ck, &["--balance-every", "3"]);
    assert!(ck.join("checkpoint.bin").exists(), "no checkpoint written");
    // the second run's folder holds its last checkpoint; resuming it on 2 ranks redoes the
    // steps after it and rewrites final.csv
    std::fs::remove_file(ck.join("final.csv")).expect("final.csv");
    let mut m = mpirun();
    m.args(["-np", "2", csph(), "resume", &ck.display().to_string()]);
    let o = run_with_limit(m, Duration::from_secs(180));
    assert!(o.status.success(), "mpirun -np 2 resume failed\n{}", text(&o));
    // bitwise: the checkpoint forces no rebuild, and the resumed cells start from their lists
    let d = max_diff(&whole.join("final.csv"), &ck.join("final.csv"));
    assert_eq!(d, 0.0, "resumed under MPI differs from the uninterrupted run by {d:e}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("particle-steps/s").count(), 1, "{}", text(&o));
}

/// A checkpoint written on 2 ranks goes on on 4 ranks and 8 cells: the particles are
/// decomposed afresh, and the result is the uninterrupted run's to the invariance tolerance.
#[test]
fn a_run_checkpointed_on_two_ranks_resumes_on_four() {
    let dir = scratch("resume-2-4");
    let (whole, ck) = (dir.join("whole"), dir.join("ck"));
    two_rank_runs(&whole, &ck, &[]);
    std::fs::remove_file(ck.join("final.csv")).expect("final.csv");
    let mut m = mpirun();
    m.args(["-np", "4", csph(), "resume", &ck.display().to_string(), "--cells", "8"])
        .env("RUST_LOG", "csph_runtime=info");
    let o = run_with_limit(m, Duration::from_secs(180));
    assert!(o.status.success(), "mpirun -np 4 resume --cells 8 failed\n{}", text(&o));
    // no rank holds the whole state: each kept only its new cells' particles
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    let held: Vec<(f64, f64)> = log
        .lines()
        .filter_map(|l| {
            let rest = l.split("read from the checkpoint: ").nth(1)?;
            let mut w = rest.split_whitespace();
            let a: f64 = w.next()?.parse().ok()?;
            let b: f64 = w.nth(1)?.trim_end_matches(',').parse().ok()?;
            Some((a, b))
        })
        .collect();
    assert_eq!(held.len(), 4, "one line per rank\n{log}");
    assert!(held.iter().all(|&(a, b)| a < b), "a rank held every particle: {held:?}");
    let sum: f64 = held.iter().map(|h| h.0).sum();
    assert_eq!(sum, held[0].1, "the ranks' particles add up to the checkpoint's");
    let summary = std::fs::read_to_string(ck.join("summary.json")).expect("summary");
    assert!(summary.contains("\"ranks\": 4"), "{summary}");
    // the order of the pair sums changes, nothing else: the invariance tests' 1e-10
    let d = max_diff(&whole.join("final.csv"), &ck.join("final.csv"));
    assert!(
        d <= 1e-10,
        "resumed on 4 ranks differs from the uninterrupted run by {d:e}"
    );
}

#[test]
fn sedov_2d_on_two_ranks_matches_one_process() {
    // second-order CSPH: gradient halos cross ranks too; particles migrate between cells
    same_as_one_process(
        "sedov2d",
        "inputs/sedov2d.toml",
        &["lattice.spacing=0.025", "t_end=0.01"],
        "8",
    );
}

/// Runs rank 0 and rank 1 with their own arguments (MPMD).
fn mpmd(a: &[&str], b: &[&str]) -> Output {
    let mut m = mpirun();
    m.args(["-np", "1", csph()])
        .args(a)
        .arg(":")
        .args(["-np", "1", csph()])
        .args(b);
    run_with_limit(m, Duration::from_secs(120))
}

#[test]
fn a_scene_that_differs_between_ranks_is_an_error_on_every_rank() {
    let dir = scratch("mismatch");
    let out = dir.display().to_string();
    let base = [
        "run",
        "inputs/sod.toml",
        "--quiet",
        "--cells",
        "4",
        "--out",
        &out,
        "--set",
        "lattice.spacing=0.01",
    ];
    let mut a = base.to_vec();
    a.extend(["--set", "t_end=0.08"]);
    let mut b = base.to_vec();
    b.extend(["--set", "t_end=0.09"]);
    let o = mpmd(&a, &b);
    assert!(!o.status.success(), "mismatched scenes ran\n{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for r in 0..2 {
        assert!(
            err.contains(&format!("error (rank {r} of 2)")) && err.contains("differs between ranks"),
            "rank {r} gave no clear error\n{}",
            text(&o)
        );
    }
}

#[test]
fn a_cell_that_fails_on_one_rank_stops_every_rank() {
    let dir = scratch("fail");
    let mut m = mpirun();
    // cell 3 lives on rank 1 (placement by position, 4 cells on 2 ranks)
    m.env("CSPH_INJECT_FAULT", "fail:3:5")
        .args(["-x", "CSPH_INJECT_FAULT", "-np", "2", csph()])
        .args(["run", "inputs/sod.toml", "--quiet", "--cells", "4", "--out"])
        .arg(&dir)
        .args(["--set", "lattice.spacing=0.01", "--set", "t_end=0.08"]);
    let o = run_with_limit(m, Duration::from_secs(120));
    assert!(!o.status.success(), "a failed cell went unnoticed\n{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for r in 0..2 {
        assert!(
            err.contains(&format!("error (rank {r} of 2)")),
            "rank {r} printed no error\n{}",
            text(&o)
        );
    }
    assert!(err.contains("step 5, cell 3: injected fault"), "{}", text(&o));
}

#[test]
fn a_rank_that_dies_ends_the_job_with_an_error() {
    let dir = scratch("die");
    let mut m = mpirun();
    m.env("CSPH_INJECT_FAULT", "die:3:5")
        .args(["-x", "CSPH_INJECT_FAULT", "-np", "2", csph()])
        .args(["run", "inputs/sod.toml", "--quiet", "--cells", "4", "--out"])
        .arg(&dir)
        .args(["--set", "lattice.spacing=0.01", "--set", "t_end=0.08"]);
    let o = run_with_limit(m, Duration::from_secs(120));
    assert!(!o.status.success(), "a dead rank went unnoticed\n{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("injected fault: the process dies"), "{}", text(&o));
    assert!(
        !dir.join("final.csv").exists(),
        "a final state was written without rank 1"
    );
}

#[test]
fn a_stalled_rank_is_ended_by_the_watchdog() {
    // SIGSTOP on rank 1 (cell 3) at step 5: its progress thread stops beating, rank 0's
    // watchdog names it after CSPH_WATCHDOG_S and aborts the job; without the watchdog the
    // job would wait forever
    let dir = scratch("stall");
    let mut m = mpirun();
    m.env("CSPH_INJECT_FAULT", "stall:3:5")
        .env("CSPH_WATCHDOG_S", "3")
        .args(["-x", "CSPH_INJECT_FAULT", "-x", "CSPH_WATCHDOG_S", "-np", "2", csph()])
        .args(["run", "inputs/sod.toml", "--quiet", "--cells", "4", "--out"])
        .arg(&dir)
        .args(["--set", "lattice.spacing=0.01", "--set", "t_end=0.08"]);
    let t0 = Instant::now();
    let o = run_with_limit(m, Duration::from_secs(90));
    assert!(!o.status.success(), "a stalled rank went unnoticed\n{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the process stops at step 5"), "{}", text(&o));
    assert!(
        err.contains("watchdog: rank 1 has given no sign of life"),
        "{}",
        text(&o)
    );
    assert!(
        !dir.join("final.csv").exists(),
        "a final state was written without rank 1"
    );
    eprintln!("stalled job ended after {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn mpirun_without_cells_runs_one_cell_per_rank() {
    let dir = scratch("default_cells");
    let mut m = mpirun();
    m.args(["-np", "2", csph()])
        .args(["run", "inputs/sod.toml", "--quiet", "--out"])
        .arg(&dir)
        .args(["--set", "lattice.spacing=0.01", "--set", "t_end=0.02"]);
    let o = run_with_limit(m, Duration::from_secs(120));
    assert!(o.status.success(), "{}", text(&o));
    let summary = std::fs::read_to_string(dir.join("summary.json")).expect("summary");
    assert!(summary.contains("\"ranks\": 2"), "{summary}");
    assert!(summary.contains("\"cells\": 2"), "{summary}");
}
