//! Cluster runs that cannot go wrong silently (issue 30, point 4): each mistake a user can
//! make on a cluster ends with a clear error, and what a run writes does not depend on where
//! it ran.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::stderr;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cluster").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// The binary with `args` and extra environment variables.
fn csph_with(args: &[&str], vars: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_csph"));
    c.args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn");
    for (k, v) in vars {
        c.env(k, v);
    }
    c.output().expect("the csph binary runs")
}

#[test]
fn a_build_without_mpi_refuses_several_launcher_tasks() {
    if cfg!(feature = "mpi") {
        return; // this binary joins the launcher's world instead (tests/mpi_ranks.rs)
    }
    for vars in [
        &[("SLURM_STEP_NUM_TASKS", "4"), ("SLURM_PROCID", "1")][..],
        &[("OMPI_COMM_WORLD_SIZE", "2"), ("OMPI_COMM_WORLD_RANK", "0")][..],
        &[("PMI_SIZE", "8"), ("PMI_RANK", "3")][..],
    ] {
        let out = scratch("refused").join("out");
        let o = csph_with(
            &[
                "run",
                "inputs/sod.toml",
                "--out",
                out.to_str().expect("utf8"),
                "--quiet",
            ],
            vars,
        );
        assert!(!o.status.success(), "{vars:?}: exit 0");
        let msg = stderr(&o);
        assert!(
            msg.contains("built without MPI") && msg.contains("of "),
            "{vars:?}: {msg}"
        );
        assert!(!out.exists(), "{vars:?}: the refused run wrote {}", out.display());
    }
    // one task of a launcher, or a batch script's own environment, runs as usual
    let out = scratch("one_task").join("out");
    let o = csph_with(
        &[
            "run",
            "inputs/sod.toml",
            "--out",
            out.to_str().expect("utf8"),
            "--quiet",
            "--set",
            "t_end=0.01",
        ],
        &[
            ("SLURM_STEP_NUM_TASKS", "1"),
            ("SLURM_PROCID", "0"),
            ("SLURM_NTASKS", "64"),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("summary.json").exists());
}

/// The step numbers of `ranks.csv` (one row per step and rank).
fn ranks_csv_steps(dir: &Path) -> Vec<(u64, u64)> {
    let text = std::fs::read_to_string(dir.join("ranks.csv")).expect("ranks.csv");
    text.lines()
        .skip(1)
        .map(|l| {
            let mut f = l.split(',');
            let step = f.next().and_then(|v| v.parse().ok()).expect("step");
            let rank = f.next().and_then(|v| v.parse().ok()).expect("rank");
            (step, rank)
        })
        .collect()
}

#[test]
fn a_resumed_emulated_run_keeps_its_emulation_and_its_records() {
    let dir = scratch("resume_emulated");
    let out = dir.join("run");
    let o = csph_with(
        &[
            "run",
            "inputs/sedov2d.toml",
            "--quiet",
            "--out",
            out.to_str().expect("utf8"),
            "--set",
            "lattice.spacing=0.04",
            "--set",
            "t_end=0.01",
            "--cells",
            "4",
            "--emulate-ranks",
            "2",
            "--network",
            "ethernet-10g",
            "--checkpoint-every",
            "6",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let whole_final = std::fs::read(out.join("final.csv")).expect("final.csv");
    let whole_steps = ranks_csv_steps(&out);
    let whole_json = std::fs::read_to_string(out.join("emulation.json")).expect("emulation.json");
    let last = whole_steps.iter().map(|s| s.0).max().expect("steps");
    assert!(last > 6, "the run has {last} steps: no checkpoint before its end");
    // the run is resumed from its last checkpoint with no flags: on the same emulated ranks
    for f in ["final.csv", "ranks.csv", "emulation.json"] {
        std::fs::remove_file(out.join(f)).expect("remove");
    }
    let o = csph_with(&["resume", out.to_str().expect("utf8")], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(out.join("final.csv")).expect("resumed final.csv"),
        whole_final,
        "the resumed emulated run differs from the uninterrupted one"
    );
    // ranks.csv holds every step once per rank, from step 0: the rows before the
    // checkpoint came with it
    assert_eq!(ranks_csv_steps(&out), whole_steps, "ranks.csv of the resumed run");
    let json = std::fs::read_to_string(out.join("emulation.json")).expect("resumed emulation.json");
    for key in ["\"ranks\": 2", "\"cells\": 4", "ethernet-10g"] {
        assert!(json.contains(key) && whole_json.contains(key), "{key}:\n{json}");
    }
    let steps = |j: &str| {
        let v: serde_json::Value = serde_json::from_str(j).expect("json");
        v["steps"].as_u64().expect("steps")
    };
    assert_eq!(steps(&json), steps(&whole_json));
    // the coordinator's own work is booked per step, plain and rebuild steps apart
    let v: serde_json::Value = serde_json::from_str(&whole_json).expect("json");
    let (plain, rebuild) = (
        v["coordinator_s_plain_median"].as_f64().expect("plain"),
        v["coordinator_s_rebuild_median"].as_f64().expect("rebuild"),
    );
    assert!(
        rebuild > 0.0 && plain > 0.0,
        "coordinator s: plain {plain}, rebuild {rebuild}"
    );
}

/// Runs an `examples/slurm` script under a fake Slurm (`srun`, `squeue`, `scontrol` and
/// `sbatch` that print what they were asked), with `SLURM_NTASKS` tasks; returns the
/// commands the script ran.
fn fake_slurm(script: &str, args: &[&str], vars: &[(&str, &str)]) -> String {
    let bin = scratch(&format!("slurm-{}", script.replace('.', "-"))).join("bin");
    std::fs::create_dir_all(&bin).expect("bin");
    for (name, body) in [
        ("srun", "echo \"srun $*\""),
        ("squeue", "echo 1:00:00"),
        ("scontrol", "true"),
        ("sbatch", "echo \"sbatch $*\""),
    ] {
        let p = bin.join(name);
        std::fs::write(&p, format!("#!/bin/bash\n{body}\n")).expect("stub");
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let mut c = Command::new("bash");
    c.arg(format!("examples/slurm/{script}"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("PATH", path)
        .env("CSPH", env!("CARGO_BIN_EXE_csph"))
        .env("SLURM_JOB_ID", "1")
        .env("RUST_LOG", "warn");
    for (k, v) in vars {
        c.env(k, v);
    }
    let o = c.output().expect("bash runs");
    assert!(o.status.success(), "{script} {args:?}: {}", stderr(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn the_slurm_scripts_pass_any_mode_and_size_cells_from_the_scene() {
    // the static test's 40 000 particles on 2 ranks: 2 cells (20 000 per cell); the user's
    // mode flags replace the defaults instead of clashing with them
    let out = fake_slurm(
        "csph.sbatch",
        &[
            "inputs/balance_static.toml",
            "out/static-2",
            "--decomposition",
            "static",
        ],
        &[("SLURM_NTASKS", "2")],
    );
    let srun = out.lines().find(|l| l.starts_with("srun ")).expect("an srun line");
    assert!(srun.contains("--mpi=pmix"), "{srun}");
    assert!(srun.contains("--cells 2 "), "{srun}");
    assert_eq!(srun.matches("--decomposition").count(), 1, "{srun}");
    assert!(
        srun.contains("--decomposition static") && !srun.contains("--sigma"),
        "{srun}"
    );
    // no mode flags: the defaults; a finer lattice: more cells, at most 8 per rank
    let out = fake_slurm(
        "csph.sbatch",
        &["inputs/balance_static.toml", "out/x", "--set", "lattice.spacing=2.5e-6"],
        &[("SLURM_NTASKS", "2"), ("SRUN_MPI", "pmi2")],
    );
    let srun = out.lines().find(|l| l.starts_with("srun ")).expect("an srun line");
    assert!(
        srun.contains("--mpi=pmi2") && srun.contains("--decomposition balance"),
        "{srun}"
    );
    let cells: usize = srun
        .split_whitespace()
        .skip_while(|w| *w != "--cells")
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect("--cells N");
    assert!((3..=16).contains(&cells), "{cells} cells for 2 ranks: {srun}");
    // the chain: the same cell count, and the job's time limit passed on
    let out = fake_slurm(
        "csph-chain.sbatch",
        &["inputs/balance_static.toml", "out/chain"],
        &[("SLURM_NTASKS", "4")],
    );
    let srun = out.lines().find(|l| l.starts_with("srun ")).expect("an srun line");
    assert!(
        srun.contains("--cells 4 ") && srun.contains("--time-limit 3540"),
        "{srun}"
    );
}

/// One emulated run of Noh 2D in flow mode on 6 cells and 2 ranks, with `replace` for
/// `--replace`, into `out`.
fn noh_on_two_ranks(out: &Path, replace: &str) {
    let o = csph_with(
        &[
            "run",
            "inputs/noh2d.toml",
            "--quiet",
            "--out",
            out.to_str().expect("utf8"),
            "--set",
            "lattice.spacing=0.02",
            "--set",
            "t_end=0.03",
            "--cells",
            "6",
            "--emulate-ranks",
            "2",
            "--decomposition",
            "flow",
            "--balance-every",
            "2",
            "--replace",
            replace,
            "--replace-by",
            "particles",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn moving_cells_between_ranks_changes_no_number() {
    // the cells follow the matter inwards and their particle counts drift apart: with
    // re-placement on, cells move between the ranks; the moves wait for rebuilds the run
    // takes anyway, so the result is bitwise that of the run that never moves a cell
    let dir = scratch("replace");
    let (moving, fixed) = (dir.join("moving"), dir.join("fixed"));
    noh_on_two_ranks(&moving, "0");
    noh_on_two_ranks(&fixed, "off");
    let json = std::fs::read_to_string(moving.join("emulation.json")).expect("emulation.json");
    let v: serde_json::Value = serde_json::from_str(&json).expect("json");
    assert!(v["moves"].as_u64().expect("moves") > 0, "no cell moved:\n{json}");
    assert_eq!(
        std::fs::read(moving.join("final.csv")).expect("final.csv"),
        std::fs::read(fixed.join("final.csv")).expect("final.csv"),
        "moving cells between ranks changed the final state"
    );
    let steps = |d: &Path| {
        std::fs::read_to_string(d.join("steps.csv"))
            .expect("steps")
            .lines()
            .count()
    };
    assert_eq!(steps(&moving), steps(&fixed), "the runs took different steps");
}
