//! The skin test in the moving frame ([`SkinFrame::Moving`]): two slabs of gas closing on
//! each other while both fly sideways at several times their closing speed. The pair list
//! must hold every pair within the kernel support at every step (checked against a brute-force
//! search), and measuring displacements against the mid-range velocity must save most of the
//! rebuilds the lab frame takes for the common flight.

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use csph_physics::eos::EosSpec;
use csph_physics::kernel::{CubicSpline, Kernel};
use csph_physics::riemann::Acoustic;
use csph_physics::scheme::{Csph, Limiter};
use csph_physics::stepper::{SkinFrame, Stepper, StepperConfig};
use csph_physics::store::Particles;
use std::collections::HashSet;

type Scheme = Csph<Acoustic, 2, true>;

/// Two 12 x 12 slabs 0.1 apart, closing at 2 u (each at ±u along x), both flying at `flight`.
fn slabs(u: f64, flight: Vector<2>) -> Particles<2> {
    let mut p = Particles::<2>::new(true);
    let dx = 1.0 / 64.0;
    let mut id = 0;
    for (x0, vx) in [(0.2, u), (0.2 + 12.0 * dx + 0.1, -u)] {
        for i in 0..12 {
            for j in 0..12 {
                let x = Vector::<2>::new(x0 + (i as f64 + 0.5) * dx, 0.3 + (j as f64 + 0.5) * dx);
                // cold (c ≈ 0.12): the free edges expand at under 0.6, the slabs close at 0.5
                p.push(id, 0, x, Vector::<2>::new(vx, 0.0) + flight, dx * dx, 1.0, 0.025);
                id += 1;
            }
        }
    }
    p
}

/// Runs 60 steps; after each, every pair within the support must be in the list. Returns
/// the rebuilds taken.
fn run(frame: SkinFrame, flight: Vector<2>) -> u64 {
    let eos = vec![EosSpec::IdealGas { gamma: 1.4 }.resolve().expect("valid gamma")];
    let domain = Domain::<2> {
        min: Vector::<2>::new(-100.0, -100.0),
        max: Vector::<2>::new(100.0, 100.0),
        periodic: [false; 2],
    };
    let config = StepperConfig {
        eta: 1.3,
        cfl: 0.3,
        skin: 0.4,
        pipelined_dt: false,
        skin_frame: frame,
        density: Default::default(),
    };
    let mut st = Stepper::new(
        CubicSpline,
        Scheme::new(Acoustic, Limiter::Minmod),
        config,
        eos,
        domain,
        vec![],
    )
    .expect("valid config");
    let mut p = slabs(0.25, flight);
    st.initialise(&mut p).expect("valid state");
    let half_support = 0.5 * CubicSpline::SUPPORT;
    let mut closest: f64 = f64::INFINITY;
    for step in 0..60 {
        let (dt, _) = st.max_dt(&p);
        st.step(&mut p, dt).expect("step");
        let listed: HashSet<(u32, u32)> = st.pairs().iter().map(|&[a, b]| (a.min(b), a.max(b))).collect();
        let n = p.len();
        for i in 0..n {
            for j in i + 1..n {
                let r = (p.x[i] - p.x[j]).norm();
                if r < half_support * (p.h[i] + p.h[j]) {
                    assert!(
                        listed.contains(&(i as u32, j as u32)),
                        "{frame:?}, step {step}: pair ({i}, {j}) at {r:e} within the support is not listed"
                    );
                }
            }
        }
        // the slabs meet: pairs across the gap must be found as they form
        let gap = (0..144)
            .flat_map(|i| (144..288).map(move |j| (i, j)))
            .map(|(i, j)| (p.x[i] - p.x[j]).norm())
            .fold(f64::INFINITY, f64::min);
        closest = closest.min(gap);
    }
    assert!(
        closest < 1.0 / 64.0,
        "{frame:?}: the slabs never met (closest {closest:e})"
    );
    st.stats.rebuilds
}

#[test]
fn the_moving_frame_keeps_every_pair_and_saves_the_flights_rebuilds() {
    let flight = Vector::<2>::new(6.0, 4.0);
    let lab = run(SkinFrame::Lab, flight);
    let moving = run(SkinFrame::Moving, flight);
    let lab_rest = run(SkinFrame::Lab, Vector::zeros());
    let moving_rest = run(SkinFrame::Moving, Vector::zeros());
    // at rest, the two frames coincide up to the slabs' own asymmetry
    // The flight is 14x the slabs' speed against each other: the lab frame rebuilds on the
    // flight (every step here), the moving frame on the matter's own motion (the closing,
    // the free edges' expansion) only, as at rest.
    assert!(
        2 * moving < lab,
        "moving frame {moving} rebuilds, lab frame {lab} (at rest {moving_rest} / {lab_rest}): the flight still drives them"
    );
    // the moving frame also tries the lab frame: never more rebuilds than it
    assert!(
        moving_rest <= lab_rest && moving.abs_diff(moving_rest) <= 2,
        "in flight {moving}, at rest {moving_rest} (lab at rest {lab_rest}) rebuilds"
    );
}
