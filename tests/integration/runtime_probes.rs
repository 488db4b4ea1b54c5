//! Probes in decomposed runs: the multi-cell driver records the same histories as the
//! single-cell driver, a resumed run continues them, and a run that fails keeps the records
//! made before the failure.

use csph::parallel::{ParallelOptions, run_parallel_loaded};
use csph::resume::resume_parallel as resume;
use csph::run::{RunOptions, run_loaded};
use csph::scene::{LoadedScene, load_scene};
use csph_runtime::{DecompositionConfig, Mode};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Aluminium spall, shrunk: a particle probe on the free surface and a point probe in the
/// target (aluminium only) recorded every step.
const SET: [&str; 4] = [
    "lattice.spacing=1.0e-5",
    "t_end=1.0e-6",
    "output.snapshot_every=0",
    "probes=[{name=\"fs\", kind=\"particle\", at=[3.0e-3], every=2.0e-8}, {name=\"mid\", kind=\"point\", at=[1.5e-3], material=\"al\"}]",
];

fn spall() -> LoadedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/al_spall.toml");
    let set: Vec<String> = SET.iter().map(|s| s.to_string()).collect();
    load_scene(&path, &set).expect("scene")
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("probes-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn parallel(out: &Path, cfg: DecompositionConfig) -> ParallelOptions {
    ParallelOptions {
        run: RunOptions {
            out: out.to_path_buf(),
            ..Default::default()
        },
        decomposition: cfg,
        halo_delay: None,
        emulate: None,
    }
}

fn flow(cells: usize) -> DecompositionConfig {
    DecompositionConfig {
        cells,
        threads: 2,
        mode: Mode::Flow,
        balance_every: 3,
        ..Default::default()
    }
}

/// Header and rows of a probe CSV.
fn read(path: &Path) -> (String, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head = lines.next().expect("header").to_string();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().expect("number")).collect())
        .collect();
    (head, rows)
}

#[test]
fn probes_of_a_decomposed_run_match_the_single_cell_driver() {
    let loaded = spall();
    let a = scratch("single");
    run_loaded(
        &loaded,
        &RunOptions {
            out: a.clone(),
            ..Default::default()
        },
    )
    .expect("single-cell run");
    let b = scratch("cells");
    run_parallel_loaded(&loaded, &parallel(&b, flow(4))).expect("parallel run");
    for name in ["fs", "mid"] {
        let (ha, ra) = read(&a.join(format!("probe_{name}.csv")));
        let (hb, rb) = read(&b.join(format!("probe_{name}.csv")));
        assert_eq!(ha, hb, "{name}: columns differ");
        assert_eq!(ra.len(), rb.len(), "{name}: {} records against {}", rb.len(), ra.len());
        assert!(ra.len() >= 20, "{name}: only {} records", ra.len());
        // the columns' scales, for relative differences
        let scale: Vec<f64> = (0..ra[0].len())
            .map(|c| ra.iter().map(|r| r[c].abs()).fold(1e-300, f64::max))
            .collect();
        for (x, y) in ra.iter().zip(&rb) {
            // the same particle at the same time (ids exactly; times and states to
            // round-off: the decomposition only changes the summation order, as in the
            // invariance tests, whose tolerance 1e-10 this uses)
            assert_eq!(x[1], y[1], "{name}: another particle at t = {}", x[0]);
            for c in 0..x.len() {
                let d = (x[c] - y[c]).abs() / scale[c];
                assert!(d <= 1e-10, "{name}: column {c} at t = {}: {} vs {}", x[0], x[c], y[c]);
            }
        }
    }
    assert!(b.join("probes.png").is_file());
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn a_resumed_run_continues_the_probe_histories() {
    let loaded = spall();
    // the uninterrupted run takes no checkpoint; the second is cut at its last checkpoint
    // and resumed
    let cfg = DecompositionConfig {
        checkpoint_every: 40,
        ..flow(3)
    };
    let whole = scratch("whole");
    run_parallel_loaded(&loaded, &parallel(&whole, flow(3))).expect("uninterrupted run");
    let dir = scratch("resumed");
    run_parallel_loaded(&loaded, &parallel(&dir, cfg)).expect("run with checkpoints");
    // drop the records the first run wrote: the resumed run must rebuild them all
    for name in ["fs", "mid"] {
        std::fs::remove_file(dir.join(format!("probe_{name}.csv"))).expect("probe written");
    }
    resume(&dir, Some(1), false).expect("resume");
    for name in ["fs", "mid"] {
        let a = std::fs::read_to_string(whole.join(format!("probe_{name}.csv"))).expect("whole");
        let b = std::fs::read_to_string(dir.join(format!("probe_{name}.csv"))).expect("resumed");
        // bitwise, as the resumed state is (a checkpoint forces no rebuild)
        assert_eq!(a, b, "{name}: the resumed history differs");
    }
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_decomposed_run_keeps_its_probe_records() {
    let out = scratch("failed");
    let mut args: Vec<String> = ["run", "inputs/al_spall.toml", "--quiet", "--cells", "4", "--out"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.push(out.to_str().expect("utf8").to_string());
    for s in SET {
        args.push("--set".into());
        args.push(s.into());
    }
    let o = Command::new(env!("CARGO_BIN_EXE_csph"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .env("CSPH_INJECT_FAULT", "fail:2:60")
        .output()
        .expect("the csph binary runs");
    assert!(!o.status.success(), "the injected fault must fail the run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("step 60") && err.contains("cell 2"), "{err}");
    // every step up to the failure was recorded by the point probe (every = 0)
    let (_, rows) = read(&out.join("probe_mid.csv"));
    assert!(rows.len() >= 55 && rows.len() <= 60, "{} records", rows.len());
    assert!(out.join("probes.png").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

/// The single-cell driver's checkpoint carries its probe records: a resumed run rewrites
/// every record, bitwise the uninterrupted run's (the single-cell resume is exact at any
/// step). A signal's early stop (the flag set before the run: it stops after one step) does
/// the same.
#[test]
fn a_resumed_single_cell_run_continues_the_probe_histories() {
    let loaded = spall();
    let whole = scratch("single-whole");
    let run = |out: &Path, every: u64, stop: Option<csph_runtime::stop::StopRule>| RunOptions {
        out: out.to_path_buf(),
        checkpoint_every: every,
        stop,
        ..Default::default()
    };
    run_loaded(&loaded, &run(&whole, 0, None)).expect("uninterrupted run");
    for (name, every, signalled) in [("single-periodic", 40, false), ("single-signal", 0, true)] {
        let dir = scratch(name);
        let rule = csph_runtime::stop::StopRule::new(None);
        if signalled {
            rule.signal_flag().store(true, std::sync::atomic::Ordering::Relaxed);
        }
        let first = run_loaded(&loaded, &run(&dir, every, Some(rule)));
        if signalled {
            let e = first.expect_err("the signalled run stops early");
            let c = e.downcast_ref::<csph::driver::Checkpointed>().expect("a checkpoint");
            assert_eq!(c.step, 1, "{e}");
        } else {
            first.expect("run with checkpoints");
        }
        for p in ["fs", "mid"] {
            let _ = std::fs::remove_file(dir.join(format!("probe_{p}.csv")));
        }
        let opts = csph::resume::ResumeOptions::default();
        csph::resume::resume(&dir, &opts)
            .expect("resume")
            .into_single_cell()
            .expect("the single-cell driver");
        for p in ["fs", "mid"] {
            let a = std::fs::read_to_string(whole.join(format!("probe_{p}.csv"))).expect("whole");
            let b = std::fs::read_to_string(dir.join(format!("probe_{p}.csv"))).expect("resumed");
            assert_eq!(a, b, "{name}, {p}: the resumed history differs");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    let _ = std::fs::remove_dir_all(&whole);
}
