//! Emulated ranks: the emulator changes timings, never physics; its virtual-time books are
//! consistent; the modelled network is really charged.

use csph::parallel::{ParallelOptions, ParallelOutcome, run_parallel_loaded};
use csph::run::RunOptions;
use csph::scene::load_scene;
use csph_runtime::DecompositionConfig;
use csph_runtime::emulate::{Emulation, NetworkModel};
use std::path::Path;

fn sod() -> csph::scene::LoadedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/sod.toml");
    let set = ["lattice.spacing=0.01", "t_end=0.08"].map(String::from);
    load_scene(&path, &set).expect("scene loads")
}

fn run(cells: usize, emulate: Option<(usize, &str)>) -> ParallelOutcome {
    run_tree(cells, emulate, DecompositionConfig::default().tree_fanout)
}

fn run_tree(cells: usize, emulate: Option<(usize, &str)>, tree_fanout: usize) -> ParallelOutcome {
    let opts = ParallelOptions {
        run: RunOptions {
            no_output: true,
            ..Default::default()
        },
        decomposition: DecompositionConfig {
            cells,
            tree_fanout,
            ..Default::default()
        },
        halo_delay: None,
        emulate: emulate.map(|(ranks, net)| Emulation {
            ranks,
            network: NetworkModel::parse(net).expect("network"),
        }),
    };
    run_parallel_loaded(&sod(), &opts).expect("run")
}

#[test]
fn emulation_changes_timings_not_physics() {
    let local = run(4, None);
    let emu = run(4, Some((2, "ib-hdr")));
    let (a, b) = (&local.outcome.snapshot, &emu.outcome.snapshot);
    assert_eq!(a.x, b.x, "positions differ");
    assert_eq!(a.scalar("rho"), b.scalar("rho"), "densities differ");
    let em = emu.emulation.expect("an emulation report");
    assert_eq!(em.ranks, 2);
    let mut ranks = em.rank_of.clone();
    ranks.sort_unstable();
    ranks.dedup();
    assert_eq!(ranks, vec![0, 1], "both ranks hold cells");
    assert!(local.emulation.is_none());
}

#[test]
fn virtual_books_add_up() {
    // one cell per rank: every virtual second of a cell is booked as compute, wait or
    // exchange, so over the run a rank's books equal the run's predicted time; the two
    // differ only at the ends (the rank's books run from its first report to its last, the
    // run's from the coordinator's first gather to its last: less than one step's time
    // each end), hence the tolerance 2 / steps
    let emu = run(4, Some((4, "ib-hdr")));
    let em = emu.emulation.expect("report");
    let steps: Vec<_> = em.steps.iter().filter(|s| s.step > 0).collect();
    assert!(steps.len() >= 15, "only {} steps", steps.len());
    let total: f64 = steps.iter().map(|s| s.time_s).sum();
    assert!(total > 0.0);
    for r in 0..4 {
        let busy: f64 = steps
            .iter()
            .map(|s| s.ranks[r].compute_s + s.ranks[r].wait_s + s.ranks[r].exchange_s)
            .sum();
        let ratio = busy / total;
        assert!(
            (ratio - 1.0).abs() < 2.0 / steps.len() as f64,
            "rank {r}: books {busy:e} s vs run {total:e} s"
        );
        let compute: f64 = steps.iter().map(|s| s.ranks[r].compute_s).sum();
        assert!(compute > 0.0, "rank {r} never computed");
    }
}

#[test]
fn a_deep_tree_keeps_the_books_and_the_numbers() {
    // a binary tree over 8 cells on 8 ranks: reports climb 3 levels of point-to-point
    // messages, each charged; the physics is the flat tree's, bitwise, and every rank's
    // books still add up to the run's time (tolerance as above)
    let flat = run_tree(8, Some((8, "ib-hdr")), 0);
    let deep = run_tree(8, Some((8, "ib-hdr")), 2);
    assert_eq!(flat.outcome.snapshot.x, deep.outcome.snapshot.x, "positions differ");
    assert_eq!(flat.outcome.snapshot.scalar("rho"), deep.outcome.snapshot.scalar("rho"));
    let em = deep.emulation.expect("report");
    let steps: Vec<_> = em.steps.iter().filter(|s| s.step > 0).collect();
    let total: f64 = steps.iter().map(|s| s.time_s).sum();
    for r in 0..8 {
        let busy: f64 = steps
            .iter()
            .map(|s| s.ranks[r].compute_s + s.ranks[r].wait_s + s.ranks[r].exchange_s)
            .sum();
        assert!(
            (busy / total - 1.0).abs() < 2.0 / steps.len() as f64,
            "rank {r}: books {busy:e} s vs run {total:e} s"
        );
    }
}

#[test]
fn a_slow_network_is_charged() {
    // 1 ms latency: every step has a command, at least one halo round and a report crossing
    // ranks, so a step lasts at least 3 ms of virtual time
    let slow = run(4, Some((2, "custom,L=1000,eager=100000000")));
    let fast = run(4, Some((2, "ideal")));
    let (ts, tf) = (
        slow.emulation.expect("report").time_per_step(0),
        fast.emulation.expect("report").time_per_step(0),
    );
    assert!(ts >= 3e-3, "slow network: {ts:e} s per step");
    assert!(tf < 3e-3, "ideal network: {tf:e} s per step");
}

/// Noh 2D in flow mode on 6 cells and 2 emulated ranks: the cells follow the matter inwards,
/// their particle counts drift apart, and the coordinator re-places them by particle count
/// (reproducible moves) whenever the bisection changes.
fn noh_replaced(replace: Option<f64>) -> ParallelOutcome {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/noh2d.toml");
    let set = ["lattice.spacing=0.02", "t_end=0.03", "output.snapshot_every=0"].map(String::from);
    let loaded = load_scene(&path, &set).expect("scene loads");
    let opts = ParallelOptions {
        run: RunOptions {
            no_output: true,
            ..Default::default()
        },
        decomposition: DecompositionConfig {
            cells: 6,
            mode: csph_runtime::Mode::Flow,
            balance_every: 2,
            replace,
            replace_by: csph_runtime::ReplaceWeight::Particles,
            ..Default::default()
        },
        halo_delay: None,
        emulate: Some(Emulation {
            ranks: 2,
            network: NetworkModel::parse("ib-hdr").expect("network"),
        }),
    };
    run_parallel_loaded(&loaded, &opts).expect("run")
}

#[test]
fn replacing_cells_moves_them_between_ranks_and_changes_no_number() {
    let moved = noh_replaced(Some(0.0));
    let kept = noh_replaced(None);
    let em = moved.emulation.as_ref().expect("report");
    assert!(em.moves > 0, "no cell moved: {:?}", moved.load_rows);
    assert!(em.moved_bytes > 0, "the moves were not charged");
    let rows_moved: usize = moved.load_rows.iter().map(|r| r.moved).sum();
    assert_eq!(rows_moved, em.moves, "load.csv and the emulator disagree on the moves");
    assert_eq!(kept.emulation.as_ref().expect("report").moves, 0);
    assert_ne!(em.rank_of, kept.emulation.as_ref().expect("report").rank_of);
    // where a cell runs is not physics: bitwise the same particles
    let (a, b) = (&moved.outcome.snapshot, &kept.outcome.snapshot);
    assert_eq!(a.x, b.x, "positions differ");
    assert_eq!(a.v, b.v, "velocities differ");
    assert_eq!(a.scalar("e"), b.scalar("e"), "energies differ");
}
