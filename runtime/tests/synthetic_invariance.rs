//! Decomposition invariance on synthetic clouds (no scene files): the parallel runtime with
//! 1, 4, 16 cells and 1 or 2 worker threads gives the state of the single-cell stepper.

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use csph_physics::eos::EosSpec;
use csph_physics::kernel::{CubicSpline, Kernel};
use csph_physics::riemann::Acoustic;
use csph_physics::scheme::{Csph, Limiter, PairScheme};
use csph_physics::stepper::{Stepper, StepperConfig};
use csph_physics::store::Particles;
use csph_runtime::{DecompositionConfig, Mode, NoOutput, Placement, RunSpec, Start, run};

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
}

fn cloud<const D: usize>(n: usize, grads: bool) -> Particles<D> {
    let mut rng = Lcg(11);
    let mut p = Particles::<D>::new(grads);
    let dx = 1.0 / n as f64;
    for k in 0..n.pow(D as u32) {
        let mut x = Vector::<D>::zeros();
        let mut rest = k;
        for a in 0..D {
            x[a] = ((rest % n) as f64 + 0.5 + 0.2 * (rng.next() - 0.5)) * dx;
            rest /= n;
        }
        let v = Vector::<D>::from_fn(|_, _| 0.3 * (rng.next() - 0.5));
        let e = if (x - Vector::<D>::repeat(0.5)).norm() < 2.0 * dx {
            50.0
        } else {
            1.0 + 0.1 * rng.next()
        };
        p.push(k as u64, 0, x, v, dx.powi(D as i32), 1.0, e);
    }
    p
}

fn domain<const D: usize>(periodic: bool) -> Domain<D> {
    Domain {
        min: Vector::zeros(),
        max: Vector::repeat(1.0),
        periodic: [periodic; D],
    }
}

fn stepper<const D: usize, K: Kernel, S: PairScheme<D>>(k: K, s: S, periodic: bool) -> Stepper<D, K, S> {
    let eos = vec![EosSpec::IdealGas { gamma: 1.4 }.resolve().expect("valid gamma")];
    Stepper::new(
        k,
        s,
        StepperConfig {
            eta: 1.3,
            cfl: 0.3,
            skin: 0.2,
            pipelined_dt: false,
            skin_frame: Default::default(),
            density: Default::default(),
        },
        eos,
        domain::<D>(periodic),
        vec![],
    )
    .expect("valid config")
}

/// The single-cell reference: the stepper's own loop, dt = min(max_dt, t_end − t).
fn reference<const D: usize, K: Kernel, S: PairScheme<D>>(
    k: K,
    s: S,
    periodic: bool,
    mut p: Particles<D>,
    t_end: f64,
) -> (Particles<D>, u64) {
    let mut st = stepper::<D, K, S>(k, s, periodic);
    st.initialise(&mut p).expect("state");
    let mut t = 0.0;
    while t < t_end * (1.0 - 1e-12) {
        let dt = st.max_dt(&p).0.min(t_end - t);
        st.step(&mut p, dt).expect("step");
        t += dt;
    }
    (p, st.stats.steps)
}

fn max_rel_diff<const D: usize>(a: &Particles<D>, b: &csph_runtime::MergedFrame<D>, dom: &Domain<D>) -> f64 {
    let mut order: Vec<usize> = (0..a.len()).collect();
    order.sort_by_key(|&i| a.id[i]);
    let mut worst: f64 = 0.0;
    let l = dom.length();
    for (k, &i) in order.iter().enumerate() {
        assert_eq!(a.id[i], b.particles.id[k]);
        let rel = |x: f64, y: f64, s: f64| (x - y).abs() / s;
        worst = worst.max(rel(a.rho[i], b.particles.rho[k], a.rho[i].abs()));
        worst = worst.max(rel(a.e[i], b.particles.e[k], a.e[i].abs()));
        worst = worst.max((a.v[i] - b.particles.v[k]).norm() / 1.0);
        let mut dx = a.x[i] - b.particles.x[k];
        for ax in 0..D {
            if dom.periodic[ax] {
                dx[ax] -= l[ax] * (dx[ax] / l[ax]).round();
            }
        }
        worst = worst.max(dx.norm());
    }
    worst
}

fn check<const D: usize, K: Kernel + Send + 'static, S: PairScheme<D> + Send + 'static>(
    k: K,
    s: S,
    periodic: bool,
    n: usize,
    t_end: f64,
    cells: &[usize],
) {
    let p0 = cloud::<D>(n, S::NEEDS_GRADIENTS);
    let (want, steps) = reference(k, s, periodic, p0.clone(), t_end);
    assert!(steps >= 10, "only {steps} steps");
    let dom = domain::<D>(periodic);
    let mut first: Option<csph_runtime::MergedFrame<D>> = None;
    for &c in cells {
        for threads in [1, 2] {
            let config = DecompositionConfig {
                cells: c,
                threads,
                mode: Mode::Static,
                placement: Placement::Grid,
                ..Default::default()
            };
            let spec = RunSpec {
                config,
                domain: dom,
                t_end,
                snapshot_every: 0.0,
                halo_delay: None,
                checkpoint_path: None,
                probes: Vec::new(),
                stop: None,
            };
            let (k2, s2) = (k, s);
            let res = run(
                &spec,
                Start::Fresh(p0.clone()),
                move || Ok(stepper::<D, K, S>(k2, s2, periodic)),
                Box::new(NoOutput),
            )
            .expect("parallel run");
            assert_eq!(res.steps, steps, "cells {c}");
            let d = max_rel_diff(&want, &res.final_state, &dom);
            // Same arithmetic per pair, different summation order: round-off (1e-16) grown
            // over ~20 steps of a blast; 1e-10 is far below any physical difference.
            assert!(
                d < 1e-10,
                "D={D} periodic={periodic} cells={c} threads={threads}: max difference {d:e}"
            );
            if c == cells[0] && threads == 1 {
                first = Some(res.final_state.clone());
            } else if c == cells[0] {
                // same decomposition, other thread count: bitwise
                assert_eq!(
                    first.as_ref().map(|f| &f.particles),
                    Some(&res.final_state.particles),
                    "threads changed the result"
                );
            }
        }
    }
}

#[test]
fn invariance_2d_periodic_first_order() {
    check::<2, _, _>(
        CubicSpline,
        Csph::<Acoustic, 1, true>::new(Acoustic, Limiter::Minmod),
        true,
        24,
        0.05,
        &[1, 4, 16],
    );
}

#[test]
fn invariance_2d_open_second_order() {
    check::<2, _, _>(
        CubicSpline,
        Csph::<Acoustic, 2, true>::new(Acoustic, Limiter::Minmod),
        false,
        24,
        0.05,
        &[1, 4, 16],
    );
}

#[test]
fn invariance_1d_periodic() {
    check::<1, _, _>(
        CubicSpline,
        Csph::<Acoustic, 1, false>::new(Acoustic, Limiter::Minmod),
        true,
        200,
        0.01,
        &[1, 4, 16],
    );
}

/// The coordinator's combining tree only changes who merges the reports: the run (every
/// particle, the totals, the generators moved by the balancer) is bitwise the same for a
/// flat tree, a binary one, fan-out 3 and the default, with rebuilds and moving generators.
#[test]
fn the_tree_fanout_changes_no_number() {
    let (k, s) = (CubicSpline, Csph::<Acoustic, 1, true>::new(Acoustic, Limiter::Minmod));
    let p0 = cloud::<2>(24, false);
    let mut first: Option<csph_runtime::RunResult<2>> = None;
    for fanout in [0, 2, 3, 16] {
        let config = DecompositionConfig {
            cells: 23,
            threads: 2,
            // flow: generators follow the matter (balance would follow measured timings)
            mode: Mode::Flow,
            balance_every: 3,
            placement: Placement::Grid,
            tree_fanout: fanout,
            ..Default::default()
        };
        let spec = RunSpec {
            config,
            domain: domain::<2>(true),
            t_end: 0.05,
            snapshot_every: 0.0,
            halo_delay: None,
            checkpoint_path: None,
            probes: Vec::new(),
            stop: None,
        };
        let res = run(
            &spec,
            Start::Fresh(p0.clone()),
            move || Ok(stepper::<2, _, _>(k, s, true)),
            Box::new(NoOutput),
        )
        .expect("parallel run");
        assert!(res.rebuilds >= 3, "fan-out {fanout}: only {} rebuilds", res.rebuilds);
        match &first {
            None => first = Some(res),
            Some(f) => {
                assert_eq!(f.steps, res.steps, "fan-out {fanout}");
                assert_eq!(f.final_state.particles, res.final_state.particles, "fan-out {fanout}");
                assert_eq!(f.generators, res.generators, "fan-out {fanout}");
                assert_eq!(
                    format!("{:?}", f.end_totals),
                    format!("{:?}", res.end_totals),
                    "fan-out {fanout}"
                );
            }
        }
    }
}
