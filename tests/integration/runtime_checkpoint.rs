//! Checkpoint and restart give the numbers of an uninterrupted run (bitwise), and bad
//! decomposition parameters are clear errors, never a hang or a panic.

use csph::parallel::{ParallelOptions, run_parallel_loaded};
use csph::resume::resume_parallel as resume;
use csph::run::RunOptions;
use csph::scene::{LoadedScene, load_scene};
use csph_runtime::{DecompositionConfig, LateRebuild, Mode, Placement};
use std::path::{Path, PathBuf};

fn sedov() -> LoadedScene {
    sedov_with(&[])
}

fn sedov_with(extra: &[&str]) -> LoadedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/sedov2d.toml");
    let set: Vec<String> = ["lattice.spacing=0.025", "t_end=0.01", "output.snapshot_every=0"]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect();
    load_scene(&path, &set).expect("scene")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("csph-rt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(out: Option<PathBuf>, cfg: DecompositionConfig) -> ParallelOptions {
    let no_output = out.is_none();
    ParallelOptions {
        run: RunOptions {
            out: out.unwrap_or_default(),
            no_output,
            ..Default::default()
        },
        decomposition: cfg,
        halo_delay: None,
        emulate: None,
    }
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    resumes_exactly(&sedov(), "resume", LateRebuild::Off);
}

/// The pipelined time step decides the checkpoint's command before the step's end reports
/// are in; the checkpoint still holds the whole state.
#[test]
fn resumed_pipelined_run_equals_uninterrupted_run() {
    resumes_exactly(
        &sedov_with(&["method.pipelined_dt=true"]),
        "resume-pipelined",
        LateRebuild::Off,
    );
}

/// With late rebuilds the generator moves are rebuilt at the end of a step, so the step
/// before a checkpoint can end with one; a checkpoint step still rebuilds after its drift,
/// as the resumed run's first step does.
#[test]
fn resumed_run_with_late_rebuilds_equals_uninterrupted_run() {
    resumes_exactly(
        &sedov_with(&["method.pipelined_dt=true"]),
        "resume-late",
        LateRebuild::Moves,
    );
}

/// A solid scene with the anisotropic stretch-following kernel: the stress, the plastic
/// strain and the kernel's stretch tensors (pending and in effect) are in the checkpoint, so
/// the resumed Taylor bar (6 across, through the impact) continues bitwise.
#[test]
fn resumed_taylor_bar_with_the_anisotropic_kernel_equals_uninterrupted_run() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/taylor_bilinear.toml");
    let set: Vec<String> = [
        "lattice.spacing=1.0667e-3",
        "t_end=1.0e-5",
        "output.snapshot_every=0",
        "method.stretch_h_cap=2.5",
        "method.stretch_kernel=anisotropic",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let loaded = load_scene(&path, &set).expect("scene");
    resumes_exactly(&loaded, "resume-aniso", LateRebuild::Off);
}

/// A piston: the resumed run's cells place the wall by the run's clock and the coordinator
/// carries the work done before the checkpoint, so the run continues bitwise and its energy
/// balance E − W still closes to round-off.
#[test]
fn resumed_piston_run_equals_uninterrupted_run_and_keeps_its_work() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/piston.toml");
    let set: Vec<String> = ["lattice.spacing=0.005", "t_end=0.1"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let loaded = load_scene(&path, &set).expect("scene");
    let again = resumes_exactly(&loaded, "resume-piston", LateRebuild::Off);
    assert!(
        again.energy_drift.abs() < 1e-11,
        "E − W after resume: {:e}",
        again.energy_drift
    );
    let work = again.extra["wall_work"].as_f64().expect("wall_work");
    // about p1 u_p t = 1.407 · 0.1 (the first steps build the shock up)
    assert!((work / 0.1407 - 1.0).abs() < 0.05, "work after resume {work}");
}

fn resumes_exactly(loaded: &LoadedScene, name: &str, late_rebuild: LateRebuild) -> csph::output::summary::Summary {
    // flow mode: generators move (deterministically) and particles migrate
    let cfg = DecompositionConfig {
        cells: 4,
        threads: 2,
        mode: Mode::Flow,
        balance_every: 3,
        checkpoint_every: 7,
        late_rebuild,
        ..Default::default()
    };
    // the uninterrupted run takes no checkpoint at all: checkpointing must not change a number
    let plain = DecompositionConfig {
        checkpoint_every: 0,
        ..cfg.clone()
    };
    let whole = run_parallel_loaded(loaded, &opts(None, plain)).expect("uninterrupted run");
    let steps = whole.outcome.summary.steps;
    let late = whole
        .outcome
        .summary
        .extra
        .get("late_rebuilds")
        .and_then(|v| v.as_u64());
    assert_eq!(
        late.is_some_and(|n| n > 0),
        late_rebuild != LateRebuild::Off,
        "late rebuilds taken: {late:?}"
    );
    assert!(
        steps > 14,
        "only {steps} steps: the last checkpoint must leave steps to resume"
    );
    // a second, identical run leaves its last checkpoint (step 7k < steps) in its folder ...
    let dir = scratch(name);
    let checkpointing = run_parallel_loaded(loaded, &opts(Some(dir.clone()), cfg)).expect("run with checkpoints");
    // taking checkpoints changed no number (they force no rebuild)
    assert_eq!(
        checkpointing.outcome.snapshot.x, whole.outcome.snapshot.x,
        "checkpointing changed the positions"
    );
    assert_eq!(
        checkpointing.outcome.snapshot.scalar("e"),
        whole.outcome.snapshot.scalar("e"),
        "checkpointing changed the energies"
    );
    assert!(dir.join("checkpoint.bin").exists());
    assert!(
        !dir.join("checkpoint.bin.tmp").exists(),
        "temporary checkpoint left behind"
    );
    // ... and resuming it (on one thread) redoes the steps after it
    let again = resume(&dir, Some(1), true).expect("resume");
    assert_eq!(again.outcome.summary.steps, steps);
    let (a, b) = (&whole.outcome.snapshot, &again.outcome.snapshot);
    // bitwise: a checkpoint carries the cells' lists, so it forces no rebuild, and the resumed
    // cells start from the lists the uninterrupted run has
    assert_eq!(a.x, b.x, "positions differ after resume");
    assert_eq!(a.v, b.v, "velocities differ after resume");
    for name in ["rho", "e", "p"] {
        assert_eq!(a.scalar(name), b.scalar(name), "{name} differs after resume");
    }
    assert_eq!(whole.cell_of, again.cell_of, "the decomposition differs after resume");
    let _ = std::fs::remove_dir_all(&dir);
    again.outcome.summary
}

#[test]
fn resume_without_checkpoint_is_an_error() {
    let dir = scratch("none");
    std::fs::create_dir_all(&dir).expect("dir");
    let err = resume(&dir, None, true).err().expect("must fail");
    assert!(err.to_string().contains("used.toml"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_decomposition_parameters_are_errors() {
    let loaded = sedov();
    let base = DecompositionConfig {
        cells: 4,
        threads: 1,
        ..Default::default()
    };
    let cases: Vec<(DecompositionConfig, &str)> = vec![
        (
            DecompositionConfig {
                cells: 0,
                ..base.clone()
            },
            "cells = 0",
        ),
        (
            DecompositionConfig {
                threads: 0,
                ..base.clone()
            },
            "threads = 0",
        ),
        (
            DecompositionConfig {
                cells: 1_000_000,
                ..base.clone()
            },
            "exceeds the number of particles",
        ),
        (
            DecompositionConfig {
                mode: Mode::Balance,
                sigma: 1.5,
                ..base.clone()
            },
            "sigma = 1.5",
        ),
        (
            DecompositionConfig {
                mode: Mode::Balance,
                sigma: -0.1,
                ..base.clone()
            },
            "sigma = -0.1",
        ),
        (
            DecompositionConfig {
                mode: Mode::Balance,
                sigma: 0.0,
                ..base.clone()
            },
            "balance mode needs sigma > 0",
        ),
        (
            DecompositionConfig {
                mode: Mode::Flow,
                sigma: 0.5,
                ..base.clone()
            },
            "flow mode means sigma = 0",
        ),
        (
            DecompositionConfig {
                balance_every: 0,
                ..base.clone()
            },
            "balance_every = 0",
        ),
        (
            DecompositionConfig {
                balance_trigger: 0.5,
                ..base.clone()
            },
            "balance_trigger = 0.5",
        ),
        (
            DecompositionConfig {
                placement: Placement::Crowded { fraction: 0.0 },
                ..base.clone()
            },
            "fraction = 0",
        ),
    ];
    for (cfg, want) in cases {
        let err = run_parallel_loaded(&loaded, &opts(None, cfg.clone()))
            .err()
            .unwrap_or_else(|| panic!("{cfg:?} must fail"));
        assert!(
            format!("{err:#}").contains(want),
            "{cfg:?}: error '{err:#}' does not say '{want}'"
        );
    }
    assert!("diagonal".parse::<Mode>().is_err());
}

#[test]
fn crowded_generators_and_empty_cells_take_part() {
    // generators squeezed into 5 % of the box: far cells are huge, many cells start nearly
    // empty and balancing moves them; the run must finish with the physics of one cell
    let loaded = sedov();
    let one = run_parallel_loaded(
        &loaded,
        &opts(
            None,
            DecompositionConfig {
                cells: 1,
                ..Default::default()
            },
        ),
    )
    .expect("1 cell");
    let cfg = DecompositionConfig {
        cells: 16,
        threads: 2,
        mode: Mode::Balance,
        sigma: 0.5,
        balance_every: 2,
        placement: Placement::Crowded { fraction: 0.05 },
        ..Default::default()
    };
    let many = run_parallel_loaded(&loaded, &opts(None, cfg)).expect("16 crowded cells");
    assert!(!many.load_rows.is_empty());
    let (a, b) = (
        one.outcome.snapshot.scalar("rho").expect("rho"),
        many.outcome.snapshot.scalar("rho").expect("rho"),
    );
    let d = a.iter().zip(b).map(|(x, y)| (x - y).abs() / x).fold(0.0, f64::max);
    // as in the invariance tests: summation order only
    assert!(d < 1e-10, "crowded balanced run differs from 1 cell by {d:e}");
}

/// The kernel-sum density's per-particle calibration is state: it is checkpointed and a
/// resumed run goes on bitwise.
#[test]
fn resumed_run_with_the_kernel_sum_density_equals_uninterrupted_run() {
    resumes_exactly(
        &sedov_with(&["method.density=\"kernel_sum\""]),
        "resume-kernel-sum",
        LateRebuild::Off,
    );
}
