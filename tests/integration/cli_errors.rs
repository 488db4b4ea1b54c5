//! Bad input gets a clear error and nothing is lost: each kind of error through the real
//! binary, checking the exit status and that the message names file, line, key (or step,
//! cell and particle for a run that fails mid-way).

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common::{csph, stderr};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Writes `inputs/sod.toml` with `edit` applied to its text into a scratch file.
fn sod_variant(name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/sod.toml")).expect("sod");
    let path = scratch(name).join("scene.toml");
    std::fs::write(&path, edit(text)).expect("write scene");
    path
}

fn line_of(path: &Path, needle: &str) -> usize {
    let text = std::fs::read_to_string(path).expect("read");
    text.lines().position(|l| l.contains(needle)).expect("needle in scene") + 1
}

#[test]
fn unknown_key_names_file_line_and_key() {
    let path = sod_variant("unknown_key", |t| {
        t.replacen("[method]", "[method]\ncfl_number = 0.3", 1)
    });
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    let line = line_of(&path, "cfl_number");
    assert!(msg.contains("scene.toml"), "{msg}");
    assert!(msg.contains(&format!(":{line}:")), "line {line} not named: {msg}");
    assert!(msg.contains("cfl_number"), "{msg}");
}

#[test]
fn impossible_value_says_which_and_why() {
    let path = sod_variant("bad_cfl", |t| t.replacen("[method]", "[method]\ncfl = 1.5", 1));
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("method.cfl") && msg.contains("1.5"), "{msg}");
    assert!(msg.contains(&format!(":{}:", line_of(&path, "cfl = 1.5"))), "{msg}");
}

#[test]
fn bad_material_parameter_names_material_and_key() {
    let path = sod_variant("bad_gamma", |t| t.replace("gamma = 1.4", "gamma = 0.9"));
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("gamma") && msg.contains("0.9"), "{msg}");
    assert!(
        msg.contains("gas") || msg.contains("materials"),
        "material not named: {msg}"
    );
}

#[test]
fn syntax_error_names_the_line() {
    let path = sod_variant("syntax", |t| t.replacen("t_end = 0.2", "t_end = = 0.2", 1));
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains(&format!(":{}:", line_of(&path, "t_end = = 0.2"))), "{msg}");
}

#[test]
fn bad_override_is_reported_as_such() {
    let o = csph(&["check", "inputs/sod.toml", "--set", "method.no_such_key=1"]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("--set") && msg.contains("no_such_key"), "{msg}");
    let o = csph(&["check", "inputs/sod.toml", "--set", "method.order"]);
    assert!(!o.status.success(), "an override without '=' must be refused");
}

#[test]
fn missing_file_is_a_clear_error() {
    let o = csph(&["run", "inputs/no_such_scene.toml", "--out", "target/none"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no_such_scene.toml"), "{}", stderr(&o));
}

/// A run that becomes impossible mid-way (tin at 60 km/s into a wall: the first particle is
/// squeezed beyond the Mie–Grüneisen fit's range at t ≈ 8.8e-11, step 35, measured; its time
/// step collapsed at step ~8 900 before the wall's energy step limit) exits non-zero, names
/// the step, cell and particle, and leaves what it had written (used.toml, the snapshots so
/// far: one every 2e-11) intact.
#[test]
fn failure_mid_run_reports_step_cell_particle_and_keeps_outputs() {
    let out = scratch("midrun");
    let o = csph(&[
        "run",
        "inputs/tin_wall.toml",
        "--quiet",
        "--out",
        out.to_str().expect("utf8"),
        "--set",
        "regions.0.velocity=[-60000.0]",
        "--set",
        "lattice.spacing=1e-5",
        "--set",
        "output.snapshot_every=2e-11",
    ]);
    assert!(!o.status.success(), "the run must fail");
    let msg = stderr(&o);
    assert!(
        msg.contains("step ") && msg.contains("cell 0") && msg.contains("particle "),
        "{msg}"
    );
    assert!(out.join("used.toml").is_file());
    assert!(!out.join("summary.json").exists(), "a failed run writes no summary");
    let pvd = std::fs::read_to_string(out.join("snapshots.pvd")).expect("the series written so far");
    let n = pvd.matches("<DataSet").count();
    assert!(n >= 2, "snapshots before the failure are kept ({n})");
    for k in 0..n {
        let vtu = out.join(format!("snap_{k:05}.vtu"));
        let text = std::fs::read_to_string(&vtu).expect("snapshot readable");
        assert!(text.trim_end().ends_with("</VTKFile>"), "{} is complete", vtu.display());
    }
}

/// The README's main command works and writes every promised output.
#[test]
fn sod_run_writes_every_output() {
    let out = scratch("sod");
    let o = csph(&[
        "run",
        "inputs/sod.toml",
        "--quiet",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "used.toml",
        "summary.json",
        "final.csv",
        "snapshots.pvd",
        "profile_final.csv",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary")).expect("json");
    for key in [
        "n_particles",
        "steps",
        "wall_s",
        "particle_steps_per_s",
        "t_end",
        "mass_drift",
        "momentum_drift",
        "energy_drift",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    let header = std::fs::read_to_string(out.join("final.csv")).expect("csv");
    assert!(
        header.lines().next().expect("header").starts_with("x,rho,vx,p,e,m,h"),
        "{header:.80}"
    );
    // used.toml loads again and describes the same run
    let again = csph(&["check", out.join("used.toml").to_str().expect("utf8")]);
    assert!(again.status.success(), "{}", stderr(&again));
}

/// Distinct values of the `cell` column of a run's final.csv.
fn cells_in_final_csv(dir: &Path) -> usize {
    let text = std::fs::read_to_string(dir.join("final.csv")).expect("final.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = header.iter().position(|h| *h == "cell").expect("a cell column");
    let mut cells: Vec<String> = lines
        .map(|l| l.split(',').nth(col).expect("cell value").to_string())
        .collect();
    cells.sort();
    cells.dedup();
    cells.len()
}

#[test]
fn decomposition_table_runs_the_runtime_and_a_flag_overrides_it() {
    let path = sod_variant("decomposition", |t| {
        t + "\n[decomposition]\ncells = 4\nmode = \"flow\"\nthreads = 2\n"
    });
    let scene = path.to_str().expect("utf8");
    for (extra, want) in [(vec![], 4), (vec!["--cells", "2"], 2)] {
        let out = scratch(&format!("decomposition_out_{want}"));
        let mut args = vec!["run", scene, "--out", out.to_str().expect("utf8"), "--quiet"];
        args.extend(extra);
        let o = csph(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(out.join("load.csv").exists(), "the parallel runtime writes load.csv");
        assert_eq!(cells_in_final_csv(&out), want, "cells used with {args:?}");
    }
}

#[test]
fn bad_decomposition_key_names_file_line_and_key() {
    let path = sod_variant("bad_decomposition", |t| {
        t + "\n[decomposition]\ncells = 4\nmode = \"balance\"\nsigma = 1.3\n"
    });
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("decomposition.sigma") && msg.contains("1.3"), "{msg}");
    assert!(msg.contains(&format!(":{}:", line_of(&path, "sigma = 1.3"))), "{msg}");
    // the pairs load's weights are >= 0
    let path = sod_variant("bad_weights", |t| {
        t + "\n[decomposition]\ncells = 4\nbalance_weights = [1.0, -2.0]\n"
    });
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(
        msg.contains("decomposition.balance_weights") && msg.contains("-2"),
        "{msg}"
    );
    assert!(
        msg.contains(&format!(":{}:", line_of(&path, "balance_weights = [1.0, -2.0]"))),
        "{msg}"
    );
    // the re-placement threshold is a fraction in [0, 1), in the scene and on the CLI
    let path = sod_variant("bad_replace", |t| t + "\n[decomposition]\ncells = 4\nreplace = 1.5\n");
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("decomposition.replace") && msg.contains("1.5"), "{msg}");
    assert!(msg.contains(&format!(":{}:", line_of(&path, "replace = 1.5"))), "{msg}");
    let sod = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/sod.toml");
    let out = std::env::temp_dir().join(format!("csph-bad-replace-{}", std::process::id()));
    let o = csph(&[
        "run",
        sod.to_str().expect("utf8"),
        "--cells",
        "2",
        "--out",
        out.to_str().expect("utf8"),
        "--replace",
        "2",
    ]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("--replace") && msg.contains("[0, 1)"), "{msg}");
    // a wave placement needs its amplitude in [0, 1): at 1 the edge cells vanish
    let path = sod_variant("bad_wave", |t| {
        t + "\n[decomposition]\ncells = 4\nplacement = \"wave:1.0\"\n"
    });
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(
        msg.contains("decomposition.placement") && msg.contains("wave:A with A in [0, 1)"),
        "{msg}"
    );
    assert!(
        msg.contains(&format!(":{}:", line_of(&path, "placement = \"wave:1.0\""))),
        "{msg}"
    );
}

/// `csph run SCENE --quiet --out OUT ARGS...` from the crate root.
fn run_into(out: &Path, args: &[&str]) -> Output {
    let mut all = vec![
        "run",
        "inputs/sod.toml",
        "--quiet",
        "--out",
        out.to_str().expect("utf8"),
    ];
    all.extend(["--set", "lattice.spacing=0.02"]);
    all.extend(args);
    csph(&all)
}

/// The file names listed by a `.pvd` series, in order.
fn pvd_files(out: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(out.join("snapshots.pvd")).expect("snapshots.pvd");
    text.lines()
        .filter_map(|l| l.split("file=\"").nth(1))
        .map(|r| r.split('"').next().expect("closing quote").to_string())
        .collect()
}

#[test]
fn a_second_run_into_a_used_folder_is_refused_and_overwrite_clears_it() {
    let out = scratch("reuse");
    let o = run_into(&out, &["--set", "output.snapshot_every=0.05"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("snap_00004.vtu").is_file() && out.join("profile_00004.csv").is_file());
    let used = std::fs::read_to_string(out.join("used.toml")).expect("used.toml");
    std::fs::write(out.join("notes.txt"), "mine").expect("a file of the user's");

    let o = run_into(&out, &["--set", "t_end=0.1"]);
    assert!(!o.status.success(), "a second run into the folder must be refused");
    let msg = stderr(&o);
    assert!(
        msg.contains(out.to_str().expect("utf8")) && msg.contains("another run") && msg.contains("--overwrite"),
        "{msg}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("used.toml")).expect("used.toml"),
        used,
        "the refused run wrote into the folder"
    );

    let o = run_into(
        &out,
        &["--overwrite", "--set", "t_end=0.1", "--set", "output.snapshot_every=0"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let names: Vec<String> = std::fs::read_dir(&out)
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !names
            .iter()
            .any(|n| n.starts_with("snap_") || n.starts_with("profile_0")),
        "the first run's snapshots survived --overwrite: {names:?}"
    );
    assert!(
        names.contains(&"notes.txt".to_string()),
        "--overwrite removed a file it does not write"
    );
    assert!(
        std::fs::read_to_string(out.join("used.toml"))
            .expect("used")
            .contains("t_end = 0.1")
    );
}

#[test]
fn output_folders_that_are_not_a_runs_own_are_refused() {
    for (dir, why) in [
        ("/", "filesystem root"),
        ("..", "working folder or a folder above it"),
        (".", "working folder or a folder above it"),
        ("src", "does not look like a csph output folder"),
    ] {
        let o = csph(&[
            "run",
            "inputs/sod.toml",
            "--quiet",
            "--out",
            dir,
            "--set",
            "lattice.spacing=0.02",
        ]);
        assert!(!o.status.success(), "--out {dir} was accepted");
        let msg = stderr(&o);
        assert!(msg.contains(why), "--out {dir}: {msg}");
        assert!(!Path::new(env!("CARGO_MANIFEST_DIR")).join("used.toml").exists());
        assert!(!Path::new(env!("CARGO_MANIFEST_DIR")).join("src/used.toml").exists());
        // --overwrite does not make them acceptable
        let o = csph(&["run", "inputs/sod.toml", "--quiet", "--overwrite", "--out", dir]);
        assert!(!o.status.success(), "--out {dir} --overwrite was accepted");
    }
}

#[test]
fn resume_continues_the_series_and_refuses_another_scenes_checkpoint() {
    let out = scratch("resume_series");
    let args = [
        "--cells",
        "2",
        "--checkpoint-every",
        "20",
        "--set",
        "output.snapshot_every=0.02",
    ];
    let o = run_into(&out, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let whole = pvd_files(&out);
    assert_eq!(whole.len(), 11, "{whole:?}");
    let o = csph(&["resume", out.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        pvd_files(&out),
        whole,
        "the resumed series must list the earlier snapshots too"
    );
    let o = csph(&["resume", out.to_str().expect("utf8"), "--threads", "100000"]);
    assert!(!o.status.success(), "resume --threads 100000 was accepted");
    assert!(stderr(&o).contains("1024"), "{}", stderr(&o));

    // the scene changed under the checkpoint: refused, naming both files
    let used = out.join("used.toml");
    let text = std::fs::read_to_string(&used).expect("used.toml");
    std::fs::write(&used, text.replace("t_end = 0.2", "t_end = 0.3")).expect("edit");
    let o = csph(&["resume", out.to_str().expect("utf8")]);
    assert!(!o.status.success(), "a checkpoint of another scene was resumed");
    let msg = stderr(&o);
    assert!(
        msg.contains("checkpoint.bin") && msg.contains("used.toml") && msg.contains("does not belong"),
        "{msg}"
    );

    // a truncated checkpoint is named so, in words
    std::fs::write(&used, &text).expect("restore");
    let ck = out.join("checkpoint.bin");
    let bytes = std::fs::read(&ck).expect("checkpoint");
    std::fs::write(&ck, &bytes[..bytes.len() / 2]).expect("truncate");
    let o = csph(&["resume", out.to_str().expect("utf8")]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("truncated") && !msg.contains("UnexpectedEnd"), "{msg}");
}

#[test]
fn decomposition_flags_without_cells_are_refused() {
    let out = scratch("flags_without_cells");
    for flags in [
        &["--threads", "0"][..],
        &["--sigma", "5"],
        &["--placement", "counts", "--threads", "2"],
    ] {
        let o = run_into(&out.join("x"), flags);
        assert!(!o.status.success(), "{flags:?} without --cells was accepted");
        let msg = stderr(&o);
        assert!(msg.contains(flags[0]) && msg.contains("--cells"), "{flags:?}: {msg}");
    }
    let o = run_into(&out.join("x"), &["--network", "shm"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--emulate-ranks"), "{}", stderr(&o));
    assert!(!out.join("x").exists(), "a refused run wrote its folder");
}

#[test]
fn thread_counts_beyond_the_limit_are_refused() {
    let out = scratch("threads");
    let o = run_into(&out.join("x"), &["--cells", "2", "--threads", "100000"]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(msg.contains("--threads 100000") && msg.contains("1024"), "{msg}");
    let path = sod_variant("threads_scene", |t| {
        t + "\n[decomposition]\ncells = 2\nthreads = 100000\n"
    });
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(!o.status.success(), "threads = 100000 passed check");
    let msg = stderr(&o);
    assert!(msg.contains("decomposition.threads") && msg.contains("1024"), "{msg}");
    assert!(
        msg.contains(&format!(":{}:", line_of(&path, "threads = 100000"))),
        "{msg}"
    );
}

/// A snapshot that cannot be written (a folder sits where its temporary file goes, which
/// stops root as well) fails the run with the writer's own error, said once; the snapshots
/// before it are kept.
#[test]
fn a_failed_snapshot_write_reports_its_cause_once() {
    let out = scratch("writer_error");
    std::fs::write(out.join("used.toml"), "# an earlier run\n").expect("used.toml");
    std::fs::create_dir_all(out.join("snap_00002.vtu.tmp")).expect("blocking folder");
    let o = run_into(&out, &["--overwrite", "--set", "output.snapshot_every=0.02"]);
    assert!(!o.status.success(), "the run must fail");
    let msg = stderr(&o);
    assert!(msg.contains("snap_00002.vtu.tmp"), "the cause is not named: {msg}");
    assert!(!msg.contains("see its error"), "{msg}");
    assert_eq!(
        msg.matches("os error").count(),
        1,
        "the OS error must be said once: {msg}"
    );
    assert!(out.join("snap_00001.vtu").is_file(), "earlier snapshots are kept");
    assert!(out.join("used.toml").is_file());
}

/// A probe on a material that no region is filled with used to pass `check` and fail the
/// run while plotting, after the run, losing summary.json: it is a scene error now; and a
/// late optional output that cannot be written (probes.png, blocked by a folder where its
/// temporary file goes) is a warning: the run succeeds and writes its summary.
#[test]
fn late_outputs_never_lose_the_summary() {
    let path = sod_variant("probe_material", |t| {
        t.replacen(
            "[[regions]]",
            "[[materials]]\nname = \"air\"\neos = { kind = \"ideal_gas\", gamma = 1.4 }\n\n[[regions]]",
            1,
        ) + "\n[[probes]]\nname = \"mid\"\nat = [0.1]\nmaterial = \"air\"\n"
    });
    let o = csph(&["check", path.to_str().expect("utf8")]);
    assert!(
        !o.status.success(),
        "a probe on a material without particles passed check"
    );
    let msg = stderr(&o);
    assert!(msg.contains("probes[0].material") && msg.contains("air"), "{msg}");
    assert!(
        msg.contains(&format!(":{}:", line_of(&path, "material = \"air\""))),
        "{msg}"
    );

    let path = sod_variant("probe_plot", |t| t + "\n[[probes]]\nname = \"mid\"\nat = [0.1]\n");
    for cells in [None, Some("2")] {
        let out = scratch(&format!("late_plot_{}", cells.unwrap_or("1")));
        std::fs::write(out.join("used.toml"), "# an earlier run\n").expect("used.toml");
        std::fs::create_dir_all(out.join("probes.png.tmp")).expect("blocking folder");
        let mut args = vec![
            "run",
            path.to_str().expect("utf8"),
            "--quiet",
            "--overwrite",
            "--out",
            out.to_str().expect("utf8"),
            "--set",
            "lattice.spacing=0.02",
        ];
        if let Some(c) = cells {
            args.extend(["--cells", c]);
        }
        let o = csph(&args);
        assert!(
            o.status.success(),
            "{cells:?}: a failed plot failed the run: {}",
            stderr(&o)
        );
        assert!(
            stderr(&o).contains("probes.png"),
            "{cells:?}: no warning: {}",
            stderr(&o)
        );
        assert!(out.join("summary.json").is_file(), "{cells:?}: summary.json lost");
        assert!(
            out.join("probe_mid.csv").is_file(),
            "{cells:?}: the probe's records lost"
        );
    }
}

#[test]
fn control_characters_in_user_strings_are_escaped() {
    let o = csph(&["check", "inputs/sod.toml", "--set", "materials.0.name=a\u{1b}[31mb"]);
    assert!(!o.status.success());
    let msg = stderr(&o);
    assert!(!msg.contains('\u{1b}'), "a raw escape character was echoed: {msg:?}");
    assert!(msg.contains("a\\u{1b}[31mb"), "{msg}");
}
