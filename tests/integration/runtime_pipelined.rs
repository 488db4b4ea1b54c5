//! The pipelined time step (`method.pipelined_dt`): the step size comes from the predicted
//! state after the drift, so the runtime reduces it while the cells compute their forces and
//! no cell waits at a per-step barrier. The rebuild decision is a look-ahead from the same
//! state; when the test after the next drift finds a pair list stale anyway, every cell takes
//! that step again as a rebuild step from the state it kept. These tests run the real binary
//! (the stale list is injected through `CSPH_INJECT_FAULT`, read once per process).

use crate::common::final_csv::{max_diff, read_csv};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("csph_pipelined_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `csph run SCENE --set ... --out OUT EXTRA...` with `fault` injected; must succeed.
fn run(scene: &str, set: &[&str], out: &Path, extra: &[&str], fault: Option<&str>) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_csph"));
    c.args(["run", scene, "--quiet", "--out"])
        .arg(out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn");
    for s in set {
        c.args(["--set", s]);
    }
    c.args(extra);
    match fault {
        Some(f) => c.env("CSPH_INJECT_FAULT", f),
        None => c.env_remove("CSPH_INJECT_FAULT"),
    };
    let o = c.output().expect("the csph binary runs");
    assert!(o.status.success(), "{scene} {extra:?} failed\n{}", text(&o));
}

/// A number in `summary.json`'s extra fields.
fn summary_u64(out: &Path, key: &str) -> u64 {
    let s = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let v: serde_json::Value = serde_json::from_str(&s).expect("summary is JSON");
    let find = |v: &serde_json::Value| v.get(key).and_then(|x| x.as_u64());
    find(&v)
        .or_else(|| v.get("extra").and_then(find))
        .unwrap_or_else(|| panic!("no {key} in {s}"))
}

const SEDOV: &[&str] = &["lattice.spacing=0.025", "t_end=0.01", "method.pipelined_dt=true"];

/// 16 cells in balance mode, a window every 3 steps.
const BALANCED: &[&str] = &[
    "--cells",
    "16",
    "--decomposition",
    "balance",
    "--sigma",
    "0.5",
    "--balance-every",
    "3",
];

/// A step redone on every cell gives the single-cell driver's state (the redo is a rebuild
/// step from the kept state, and a rebuild changes only the summation order), and the run
/// counts it. Without the injection the same run redoes nothing here, so the redo is the
/// injected one.
#[test]
fn a_redone_step_leaves_the_single_cell_state() {
    let dir = scratch("redo");
    let (single, plain, redone) = (dir.join("single"), dir.join("plain"), dir.join("redone"));
    run("inputs/sedov2d.toml", SEDOV, &single, &[], None);
    run("inputs/sedov2d.toml", SEDOV, &plain, &["--cells", "4"], None);
    // the injected stale list must fall on a step that keeps its list (a rebuild step has
    // nothing to redo): the plain run's first such step from step 10 on
    let steps = std::fs::read_to_string(plain.join("steps.csv")).expect("steps.csv");
    let head: Vec<&str> = steps.lines().next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect("column");
    let (step_col, rebuild_col) = (col("step"), col("rebuild"));
    let kept = steps
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|f| f[step_col].parse::<u64>().expect("step") >= 10 && f[rebuild_col] == "0")
        .map(|f| f[step_col].to_string())
        .expect("a step that keeps its list");
    let fault = format!("stale:2:{kept}");
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &redone,
        &["--cells", "4"],
        Some(fault.as_str()),
    );
    assert_eq!(summary_u64(&plain, "redos"), 0);
    assert_eq!(summary_u64(&redone, "redos"), 1);
    assert_eq!(summary_u64(&redone, "steps"), summary_u64(&single, "steps"));
    // the decomposition-invariance tolerance of tests/integration/runtime_invariance.rs (round-off from
    // another summation order grows to ~1e-14 here)
    for (what, out) in [("4 cells", &plain), ("4 cells with a redo", &redone)] {
        let d = max_diff(&single.join("final.csv"), &out.join("final.csv"));
        assert!(d <= 1e-10, "{what} vs the single-cell driver: {d:e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Balance mode moves generators every window; with the pipelined step its shifts are
/// decided from the loads one step older, and the state is still the single-cell driver's,
/// with the load measured as compute time (the default) or as busy time.
#[test]
fn pipelined_balancing_leaves_the_single_cell_state() {
    let dir = scratch("balance");
    let (single, bal) = (dir.join("single"), dir.join("balance"));
    run("inputs/sedov2d.toml", SEDOV, &single, &[], None);
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &bal,
        &[BALANCED, &["--threads", "2"]].concat(),
        None,
    );
    let d = max_diff(&single.join("final.csv"), &bal.join("final.csv"));
    assert!(d <= 1e-10, "16 balanced cells vs the single-cell driver: {d:e}");
    // balanced on busy time (compute + exchange): other generator moves, the same state
    let busy = dir.join("busy");
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &busy,
        &[BALANCED, &["--balance-load", "busy"]].concat(),
        None,
    );
    let s = std::fs::read_to_string(busy.join("summary.json")).expect("summary.json");
    assert!(
        s.contains("\"balance_load\": \"busy\""),
        "the busy load was not taken: {s}"
    );
    let d = max_diff(&single.join("final.csv"), &busy.join("final.csv"));
    assert!(
        d <= 1e-10,
        "16 cells balanced on busy time vs the single-cell driver: {d:e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Balanced on the pairs load (work counts, no timing), a run is reproducible: with 1 and 2
/// worker threads the generator moves, and so the final state, are bitwise the same, and it
/// is the single-cell driver's state to the invariance tolerance. (Balanced on measured
/// times, two identical runs move their generators differently.)
#[test]
fn balancing_on_pair_counts_is_reproducible_bit_for_bit() {
    let dir = scratch("pairs");
    let (single, one, two) = (dir.join("single"), dir.join("one"), dir.join("two"));
    run("inputs/sedov2d.toml", SEDOV, &single, &[], None);
    let pairs = ["--balance-load", "pairs", "--balance-weights", "1.0,0.8"];
    run("inputs/sedov2d.toml", SEDOV, &one, &[BALANCED, &pairs].concat(), None);
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &two,
        &[BALANCED, &pairs, &["--threads", "2"]].concat(),
        None,
    );
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    // the load columns (step, time, imbalance, then the cells' loads; not the timings, nor
    // the overlap books, which are timings too)
    let loads = |out: &Path| -> Vec<String> {
        let t = read(&out.join("load.csv"));
        let head: Vec<&str> = t.lines().next().expect("header").split(',').collect();
        t.lines()
            .skip(1)
            .map(|l| {
                l.split(',')
                    .zip(&head)
                    .filter(|(_, h)| {
                        !(h.starts_with("H_")
                            || matches!(
                                **h,
                                "compute_share"
                                    | "balance_bound"
                                    | "rank_imbalance"
                                    | "hidden_fraction"
                                    | "exposed_wait_s"
                                    | "inner_fraction"
                            ))
                    })
                    .map(|(v, _)| v)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    let (l1, l2) = (loads(&one), loads(&two));
    assert!(l1.len() >= 3, "too few balancing windows: {l1:?}");
    assert_eq!(l1, l2, "the pairs load differs between 1 and 2 threads");
    // the loads are not all equal: the balancer had something to do
    assert!(l1.iter().any(|r| !r.split(',').nth(2).unwrap().starts_with("1.000000")));
    assert_eq!(
        read(&one.join("final.csv")),
        read(&two.join("final.csv")),
        "balanced on pair counts, 1 and 2 threads end in different states"
    );
    let d = max_diff(&single.join("final.csv"), &one.join("final.csv"));
    assert!(
        d <= 1e-10,
        "16 cells balanced on pair counts vs the single-cell driver: {d:e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The `late` column of steps.csv: whether each step (from step 0) rebuilt at its end.
fn late_steps(out: &Path) -> Vec<bool> {
    let (head, rows) = read_csv(&out.join("steps.csv"));
    let c = head.iter().position(|h| h == "late").expect("a late column");
    rows.iter().map(|r| r[c] == 1.0).collect()
}

/// Late rebuilds (`--late-rebuild`): a rebuild taken at the end of a step, its links drawn
/// from the geometry the cells sent after the drift and the migration made from the
/// end-of-step state, changes only the summation order, so the state is the single-cell
/// driver's: with the balancing windows' moves rebuilt late; with the skin test's too, on
/// two threads; and with a late step redone (injected stale list), which undoes its
/// migration with the rest of the step. Each run must take late rebuilds, and the injected
/// step must be one of them.
#[test]
fn late_rebuilds_leave_the_single_cell_state() {
    let dir = scratch("late");
    let single = dir.join("single");
    run("inputs/sedov2d.toml", SEDOV, &single, &[], None);
    let (moves, all, redone) = (dir.join("moves"), dir.join("all"), dir.join("redone"));
    let with = |more: &[&'static str]| [BALANCED, more].concat();
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &moves,
        &with(&["--late-rebuild", "moves"]),
        None,
    );
    let late = late_steps(&moves);
    assert!(late[16], "step 16 of the moves run did not rebuild late: {late:?}");
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &all,
        &with(&["--late-rebuild", "all", "--threads", "2"]),
        None,
    );
    run(
        "inputs/sedov2d.toml",
        SEDOV,
        &redone,
        &with(&["--late-rebuild", "moves"]),
        Some("stale:2:16"),
    );
    assert_eq!(summary_u64(&moves, "redos"), 0);
    assert_eq!(summary_u64(&redone, "redos"), 1);
    assert!(!late_steps(&redone)[16], "the redone step 16 still counts as late");
    for (what, out) in [
        ("moves", &moves),
        ("all, 2 threads", &all),
        ("moves, step 16 redone", &redone),
    ] {
        assert!(summary_u64(out, "late_rebuilds") > 0, "{what}: no late rebuild");
        assert_eq!(summary_u64(out, "steps"), summary_u64(&single, "steps"), "{what}");
        let d = max_diff(&single.join("final.csv"), &out.join("final.csv"));
        assert!(d <= 1e-10, "{what} vs the single-cell driver: {d:e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
