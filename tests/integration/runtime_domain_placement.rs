//! The `domain` placement: the generator lattice spans the scene's whole domain box, so on
//! the jet scene (matter on the first 0.36 of 1.2 mm) most cells start without particles.
//! Empty cells must not change a number (static and balance runs give the single-cell
//! driver's final state, to the tolerance of the invariance tests), and the balancer must pull
//! them into the matter.

use csph::output::Snapshot;
use csph::parallel::{ParallelOptions, run_parallel_loaded};
use csph::run::{RunOptions, run_loaded};
use csph::scene::load_scene;
use csph_physics::Vector;
use csph_runtime::{DecompositionConfig, Mode, Placement};
use std::path::Path;

fn scene() -> csph::scene::LoadedScene {
    scene_with(&[])
}

fn scene_with(extra: &[&str]) -> csph::scene::LoadedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("inputs")
        .join("jet_groove.toml");
    let set: Vec<String> = ["lattice.spacing=1e-5", "t_end=3e-8"]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect();
    load_scene(&path, &set).expect("scene loads")
}

/// Largest relative difference in ρ, in e against the largest e and in |v| against the
/// largest speed. (tests/integration/runtime_invariance.rs compares e particle by particle; here the
/// cold tin ahead of the shock has e ~ 1e-21 J/kg, round-off of a zero, whose relative
/// differences mean nothing: with the `grid` placement too they reach 1e-5.)
fn max_diff(a: &Snapshot, b: &Snapshot) -> f64 {
    assert_eq!(a.n_particles(), b.n_particles());
    let vmax =
        a.v.iter()
            .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
            .fold(1e-300, f64::max);
    let mut worst: f64 = 0.0;
    for name in ["rho", "e"] {
        let (x, y) = (a.scalar(name).expect("column"), b.scalar(name).expect("column"));
        let scale = x.iter().fold(1e-300_f64, |m, v| m.max(v.abs()));
        for (x, y) in x.iter().zip(y) {
            let s = if name == "rho" { x.abs().max(1e-300) } else { scale };
            worst = worst.max((x - y).abs() / s);
        }
    }
    for (u, w) in a.v.iter().zip(&b.v) {
        let d = ((u[0] - w[0]).powi(2) + (u[1] - w[1]).powi(2) + (u[2] - w[2]).powi(2)).sqrt();
        worst = worst.max(d / vmax);
    }
    worst
}

const CELLS: usize = 16;

fn single_cell(loaded: &csph::scene::LoadedScene) -> csph::run::RunOutcome {
    let opts = RunOptions {
        no_output: true,
        ..Default::default()
    };
    run_loaded(loaded, &opts).expect("single-cell run")
}

/// The domain-placed generators and the cells that start empty: the matter ends at
/// x = 0.36 mm, so every generator past 0.45 mm (half-way to the next lattice column) has no
/// particles.
fn domain_generators(loaded: &csph::scene::LoadedScene) -> (Vec<Vector<2>>, Vec<usize>) {
    let d = &loaded.scene.domain;
    let (lo, hi) = (
        Vector::<2>::new(d.min[0], d.min[1]),
        Vector::<2>::new(d.max[0], d.max[1]),
    );
    let gens0 = csph_runtime::geometry::initial_generators(Placement::Domain, CELLS, &lo, &hi);
    let empty0 = (0..CELLS).filter(|&c| gens0[c][0] > 0.45e-3).collect();
    (gens0, empty0)
}

/// A run on `cells` cells and 2 threads, checked against the single-cell
/// driver's final state to the tolerance of tests/integration/runtime_invariance.rs (differences there
/// are ~1e-14).
fn run_checked(
    loaded: &csph::scene::LoadedScene,
    single: &csph::run::RunOutcome,
    cells: usize,
    decomposition: DecompositionConfig,
    what: &str,
) -> csph::parallel::ParallelOutcome {
    let opts = ParallelOptions {
        run: RunOptions {
            no_output: true,
            ..Default::default()
        },
        decomposition: DecompositionConfig {
            cells,
            threads: 2,
            ..decomposition
        },
        halo_delay: None,
        emulate: None,
    };
    let par = run_parallel_loaded(loaded, &opts).expect("parallel run");
    assert_eq!(
        par.outcome.summary.steps, single.summary.steps,
        "{what}: other step count"
    );
    let diff = max_diff(&single.snapshot, &par.outcome.snapshot);
    assert!(diff <= 1e-10, "{what}: max relative difference {diff:e}");
    par
}

#[test]
fn domain_placed_cells_start_empty_change_nothing_and_are_pulled_into_the_matter() {
    let loaded = scene();
    let single = single_cell(&loaded);
    assert!(single.summary.steps >= 15, "only {} steps", single.summary.steps);
    let (gens0, empty0) = domain_generators(&loaded);
    assert!(empty0.len() >= CELLS / 2, "{} cells start empty", empty0.len());

    for (mode, sigma) in [(Mode::Static, 0.0), (Mode::Balance, 0.5)] {
        let config = DecompositionConfig {
            mode,
            sigma,
            balance_every: 5,
            placement: Placement::Domain,
            ..Default::default()
        };
        let par = run_checked(&loaded, &single, CELLS, config, &format!("{mode:?}"));
        let owners = |c: usize| par.cell_of.iter().filter(|&&o| o as usize == c).count();
        match mode {
            Mode::Static => {
                // the generators stay; the cells far out are still empty at 30 ns
                for (c, g) in par.generators.iter().enumerate() {
                    assert_eq!([g[0], g[1]], [gens0[c][0], gens0[c][1]], "static generator {c} moved");
                }
                let far = empty0.iter().filter(|&&c| gens0[c][0] > 0.6e-3).count();
                let far_empty = empty0
                    .iter()
                    .filter(|&&c| gens0[c][0] > 0.6e-3 && owners(c) == 0)
                    .count();
                assert!(far > 0 && far_empty == far, "{far_empty} of {far} far cells empty");
            }
            _ => {
                // every cell that started empty moved towards the matter (smaller x), and
                // most of them hold particles by now
                for &c in &empty0 {
                    let (x0, x1) = (gens0[c][0], par.generators[c][0]);
                    assert!(x1 < x0 - 0.1e-3, "cell {c}: generator x {x0:e} -> {x1:e}");
                }
                let filled = empty0.iter().filter(|&&c| owners(c) > 0).count();
                assert!(
                    2 * filled >= empty0.len(),
                    "only {filled} of {} empty cells got particles",
                    empty0.len()
                );
                // the work spreads: the share of own pairs (Σ pairs / (N · max pairs), what the
                // compute share would be if time followed the pairs) rises from the first
                // window to the last. Counted, not timed, so that one window slowed by a
                // loaded machine cannot decide it (the emulated share of a window is timed).
                let pair_share = |row: &csph_runtime::LoadRow| {
                    let max = row.work.iter().map(|w| w[0]).fold(0.0, f64::max);
                    row.work.iter().map(|w| w[0]).sum::<f64>() / (row.work.len() as f64 * max)
                };
                let last = par.load_rows.last().expect("balancing windows");
                let first = par.load_rows.first().expect("balancing windows");
                assert!(
                    pair_share(last) > pair_share(first),
                    "share of own pairs {} -> {}",
                    pair_share(first),
                    pair_share(last)
                );
            }
        }
    }
}

/// `balance_defer`: a generator move waits for the next rebuild the skin test asks for (at
/// most that many steps) instead of forcing one of its own. The state stays the single-cell
/// driver's (a rebuild only reorders sums), the run rebuilds less often, and the balancer
/// still pulls the empty cells into the matter.
#[test]
fn deferred_generator_moves_rebuild_less_and_change_nothing() {
    // the skin the jet benchmarks use: the skin test asks for a rebuild every few steps
    let loaded = scene_with(&["method.skin=1.0"]);
    let single = single_cell(&loaded);
    let (gens0, empty0) = domain_generators(&loaded);
    let mut rebuilds = Vec::new();
    for defer in [0, 5] {
        let config = DecompositionConfig {
            mode: Mode::Balance,
            sigma: 0.5,
            balance_every: 2,
            balance_defer: defer,
            placement: Placement::Domain,
            ..Default::default()
        };
        let par = run_checked(&loaded, &single, CELLS, config, &format!("defer {defer}"));
        let n = par.step_stats.iter().filter(|s| s.rebuild).count();
        let windows = par.load_rows.len();
        for &c in &empty0 {
            let (x0, x1) = (gens0[c][0], par.generators[c][0]);
            assert!(
                x1 < x0 - 0.05e-3,
                "defer {defer}, cell {c}: generator x {x0:e} -> {x1:e}"
            );
        }
        // without deferral every window rebuilds; a deferred move waits at most 5 steps
        if defer == 0 {
            assert!(n > windows, "{n} rebuilds in {windows} windows");
        }
        rebuilds.push(n);
    }
    assert!(
        rebuilds[1] < rebuilds[0],
        "rebuilds with deferral {} against {} without",
        rebuilds[1],
        rebuilds[0]
    );
}

/// The `counts` placement (generators at the centroids of an equal-count bisection of the
/// particles): the same final state as the single-cell driver in static and balance mode, and
/// no cell without particles, at the start or the end (the domain placement starts more than
/// half the cells empty on this scene).
#[test]
fn count_placed_cells_all_hold_matter_and_change_nothing() {
    let loaded = scene();
    let single = single_cell(&loaded);
    for (mode, sigma) in [(Mode::Static, 0.0), (Mode::Balance, 0.5)] {
        let config = DecompositionConfig {
            mode,
            sigma,
            balance_every: 5,
            placement: Placement::Counts,
            ..Default::default()
        };
        let par = run_checked(&loaded, &single, CELLS, config, &format!("counts, {mode:?}"));
        for c in 0..CELLS {
            let n = par.cell_of.iter().filter(|&&o| o as usize == c).count();
            assert!(n > 0, "counts, {mode:?}: cell {c} ends empty");
        }
        if mode == Mode::Static {
            // the starting generators, unmoved: every one inside the matter (x < 0.36 mm)
            for (c, g) in par.generators.iter().enumerate() {
                assert!(g[0] < 0.36e-3, "cell {c}: generator at x = {:e}", g[0]);
            }
        }
    }
}

/// `balance_trigger`: a balancing window closes early, after at least half of its K steps,
/// once the cells' compute over it is out of balance by more than the trigger. From the
/// domain placement half the cells have no particles and almost no compute, so every window
/// closes at K/2 = 5 steps while the empty cells are pulled in; windows never close before
/// K/2 steps nor after K, and the state stays the single-cell driver's.
#[test]
fn a_balance_trigger_closes_windows_early_while_the_load_is_out_of_balance() {
    let loaded = scene();
    let single = single_cell(&loaded);
    let config = DecompositionConfig {
        mode: Mode::Balance,
        sigma: 0.5,
        balance_every: 10,
        balance_trigger: 1.05,
        placement: Placement::Domain,
        ..Default::default()
    };
    let par = run_checked(&loaded, &single, CELLS, config, "balance trigger");
    let steps: Vec<u64> = par.load_rows.iter().map(|r| r.step).collect();
    assert!(steps.len() >= 2, "windows at steps {steps:?}");
    let mut last = 0;
    for &s in &steps {
        let open = s - last;
        assert!((5..=10).contains(&open), "a window of {open} steps: {steps:?}");
        last = s;
    }
    // the first windows, with the empty cells still empty, close at 5 steps
    assert_eq!(steps[0], 5, "windows at steps {steps:?}");
    let first = &par.load_rows[0];
    assert!(first.imbalance > 1.05, "first window imbalance {}", first.imbalance);
}

/// One cell on the jet's periodic axis: the cell's links to its own images across y carry
/// the periodicity, so 1 cell gives the single-cell driver's state as 4 and 16 do (a single
/// generator once ran as if y were not periodic: 106 steps against 98). Pipelined step,
/// to 40 ns, the counts placement.
#[test]
fn one_cell_on_the_periodic_jet_gives_the_single_cell_state() {
    let loaded = scene_with(&["t_end=4e-8", "method.pipelined_dt=true"]);
    let single = single_cell(&loaded);
    for cells in [1, 4, 16] {
        let config = DecompositionConfig {
            mode: Mode::Static,
            placement: Placement::Counts,
            ..Default::default()
        };
        run_checked(&loaded, &single, cells, config, &format!("{cells} cells"));
    }
}
