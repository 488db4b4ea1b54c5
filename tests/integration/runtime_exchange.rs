//! Exchange strategies (issue 33): inner-first, blocking and bulk-synchronous runs take the
//! same arithmetic in a different order of waits, so their results are bitwise identical;
//! the overlap books say how much communication each hid.

use csph::parallel::{ParallelOptions, ParallelOutcome, run_parallel_loaded};
use csph::run::RunOptions;
use csph::scene::{LoadedScene, load_scene};
use csph_runtime::emulate::{Emulation, NetworkModel};
use csph_runtime::{DecompositionConfig, ExchangeStrategy, Mode};
use std::path::Path;
use std::time::Duration;

fn scene(name: &str, set: &[&str]) -> LoadedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs").join(name);
    load_scene(&path, &set.iter().map(|s| s.to_string()).collect::<Vec<_>>()).expect("scene")
}

fn run(
    loaded: &LoadedScene,
    exchange: ExchangeStrategy,
    delay: Option<Duration>,
    emulate: Option<Emulation>,
) -> ParallelOutcome {
    let opts = ParallelOptions {
        run: RunOptions {
            no_output: true,
            ..Default::default()
        },
        decomposition: DecompositionConfig {
            cells: 4,
            threads: 2,
            mode: Mode::Flow,
            balance_every: 3,
            exchange,
            ..Default::default()
        },
        halo_delay: delay,
        emulate,
    };
    run_parallel_loaded(loaded, &opts).unwrap_or_else(|e| panic!("{exchange:?}: {e:#}"))
}

fn overlap(o: &ParallelOutcome, key: &str) -> f64 {
    o.outcome.summary.extra["overlap"][key].as_f64().expect(key)
}

fn same(a: &ParallelOutcome, b: &ParallelOutcome, what: &str) {
    let (x, y) = (&a.outcome.snapshot, &b.outcome.snapshot);
    assert_eq!(x.x, y.x, "{what}: positions differ");
    assert_eq!(x.v, y.v, "{what}: velocities differ");
    for name in ["rho", "e", "p"] {
        assert_eq!(x.scalar(name), y.scalar(name), "{what}: {name} differs");
    }
}

/// Second order (a gradient exchange per step) and first order, on local threads and on
/// emulated ranks: every strategy gives the inner-first run's numbers, bit for bit.
#[test]
fn the_exchange_strategies_give_bitwise_the_same_results() {
    let cases = [
        (
            "sedov2d.toml",
            &["lattice.spacing=0.025", "t_end=0.01", "output.snapshot_every=0"][..],
        ),
        (
            "sedov2d.toml",
            &[
                "lattice.spacing=0.025",
                "t_end=0.01",
                "output.snapshot_every=0",
                "method.order=1",
            ],
        ),
    ];
    let emulated = Emulation {
        ranks: 2,
        network: NetworkModel::parse("ib-hdr").expect("preset"),
    };
    for (name, set) in cases {
        let loaded = scene(name, set);
        for emulate in [None, Some(emulated.clone())] {
            let base = run(&loaded, ExchangeStrategy::InnerFirst, None, emulate.clone());
            for ex in [ExchangeStrategy::Blocking, ExchangeStrategy::BulkSynchronous] {
                let other = run(&loaded, ex, None, emulate.clone());
                same(
                    &base,
                    &other,
                    &format!("{name} {set:?} {ex:?} emulated={}", emulate.is_some()),
                );
                assert_eq!(base.outcome.summary.steps, other.outcome.summary.steps);
                assert!(overlap(&other, "exchanges") > 0.0);
            }
        }
    }
}

/// With every halo held back 2 ms, inner-first hides part of it behind the own pairs
/// (hidden fraction > 0); blocking and bulk-synchronous compute nothing while a halo is in
/// flight, so they hide exactly nothing. Hidden + exposed never exceed the communication.
#[test]
fn inner_first_hides_a_delayed_halo_and_blocking_hides_nothing() {
    let loaded = scene(
        "sedov2d.toml",
        &["lattice.spacing=0.02", "t_end=0.004", "output.snapshot_every=0"],
    );
    let delay = Some(Duration::from_millis(2));
    let inner = run(&loaded, ExchangeStrategy::InnerFirst, delay, None);
    let f = overlap(&inner, "hidden_fraction");
    assert!(f > 0.0 && f <= 1.0, "inner-first hidden fraction {f}");
    // the delay is communication time: at least 2 ms per exchange
    let per = overlap(&inner, "comm_s") / overlap(&inner, "exchanges");
    assert!(per >= 1.5e-3, "communication per exchange {per:e} s under a 2 ms delay");
    for ex in [ExchangeStrategy::Blocking, ExchangeStrategy::BulkSynchronous] {
        let b = run(&loaded, ex, delay, None);
        assert_eq!(overlap(&b, "hidden_s"), 0.0, "{ex:?} hid communication");
        assert_eq!(overlap(&b, "hidden_fraction"), 0.0);
        same(&inner, &b, &format!("{ex:?} under a halo delay"));
    }
    let (c, h, w) = (
        overlap(&inner, "comm_s"),
        overlap(&inner, "hidden_s"),
        overlap(&inner, "exposed_wait_s"),
    );
    assert!(
        h + w <= c * (1.0 + 1e-9),
        "hidden {h} + exposed {w} > communication {c}"
    );
}
