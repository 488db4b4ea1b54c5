//! Pair interactions conserve momentum and total energy to round-off, for every scheme,
//! with and without periodic images; the symmetric own–own loop equals two one-sided
//! (halo-style) evaluations.

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use csph_physics::diagnostics::rate_totals;
use csph_physics::eos::EosSpec;
use csph_physics::halo::Halo;
use csph_physics::kernel::{CubicSpline, Kernel, WendlandC2};
use csph_physics::riemann::{Acoustic, Hllc};
use csph_physics::scheme::{self, ClassicSph, Csph, Limiter, PairScheme};
use csph_physics::stepper::{Stepper, StepperConfig};
use csph_physics::store::Particles;

/// Small deterministic generator (no dependency needed for test noise).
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

/// A jittered lattice of `n` per axis in the unit box with random velocities, densities and energies.
fn cloud<const D: usize>(n: usize, grads: bool, seed: u64) -> Particles<D> {
    let mut rng = Lcg(seed);
    let mut p = Particles::<D>::new(grads);
    let dx = 1.0 / n as f64;
    let total = n.pow(D as u32);
    for k in 0..total {
        let mut x = Vector::<D>::zeros();
        let mut rest = k;
        for a in 0..D {
            x[a] = ((rest % n) as f64 + 0.5 + 0.3 * (rng.next() - 0.5)) * dx;
            rest /= n;
        }
        let v = Vector::<D>::from_fn(|_, _| rng.next() - 0.5);
        let rho = 1.0 + 0.5 * rng.next();
        let e = 1.0 + rng.next();
        p.push(k as u64, 0, x, v, rho * dx.powi(D as i32), rho, e);
    }
    p
}

fn stepper<const D: usize, K: Kernel, S: PairScheme<D>>(k: K, s: S, periodic: bool) -> Stepper<D, K, S> {
    let eos = vec![EosSpec::IdealGas { gamma: 1.4 }.resolve().expect("valid gamma")];
    let domain = Domain::<D> {
        min: Vector::zeros(),
        max: Vector::from_element(1.0),
        periodic: [periodic; D],
    };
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
        domain,
        vec![],
    )
    .expect("valid config")
}

/// Returns (|Σ m dv| / Σ m |dv|, |Σ m (de + v·dv)| / Σ m (|de| + |v·dv|)).
fn relative_imbalance<const D: usize>(p: &Particles<D>) -> (f64, f64) {
    let (dp, de) = rate_totals(p);
    let mut sp = 0.0;
    let mut se = 0.0;
    for i in 0..p.len() {
        sp += p.m[i] * p.dvdt[i].norm();
        se += p.m[i] * (p.dedt[i].abs() + p.v[i].dot(&p.dvdt[i]).abs());
    }
    (dp.norm() / sp, de.abs() / se)
}

fn check<const D: usize, K: Kernel, S: PairScheme<D>>(k: K, s: S, periodic: bool, n: usize) {
    let mut p = cloud::<D>(n, S::NEEDS_GRADIENTS, 7 + D as u64);
    let mut st = stepper::<D, K, S>(k, s, periodic);
    st.initialise(&mut p).expect("valid state");
    assert!(!st.pairs().is_empty());
    let (mom, en) = relative_imbalance(&p);
    // Each pair adds equal and opposite terms; summing ~10⁴ terms of mixed sign in double
    // precision leaves ~1e-15 relative per term: 1e-12 bounds the accumulated round-off.
    assert!(
        mom < 1e-12,
        "{}: D={D} periodic={periodic}: momentum imbalance {mom:e}",
        s.name()
    );
    assert!(
        en < 1e-12,
        "{}: D={D} periodic={periodic}: energy imbalance {en:e}",
        s.name()
    );
}

#[test]
fn every_scheme_conserves_momentum_and_energy() {
    let lim = Limiter::Minmod;
    for periodic in [false, true] {
        check::<1, _, _>(CubicSpline, Csph::<Acoustic, 1, true>::new(Acoustic, lim), periodic, 64);
        check::<2, _, _>(CubicSpline, Csph::<Acoustic, 1, true>::new(Acoustic, lim), periodic, 16);
        check::<3, _, _>(CubicSpline, Csph::<Acoustic, 1, true>::new(Acoustic, lim), periodic, 8);
        check::<2, _, _>(CubicSpline, Csph::<Acoustic, 2, true>::new(Acoustic, lim), periodic, 16);
        check::<3, _, _>(
            WendlandC2,
            Csph::<Hllc, 2, true>::new(Hllc, Limiter::VanLeer),
            periodic,
            8,
        );
        check::<2, _, _>(CubicSpline, Csph::<Hllc, 1, true>::new(Hllc, lim), periodic, 16);
        check::<2, _, _>(
            CubicSpline,
            Csph::<Acoustic, 2, false>::new(Acoustic, lim),
            periodic,
            16,
        );
        check::<3, _, _>(CubicSpline, Csph::<Hllc, 1, false>::new(Hllc, lim), periodic, 8);
        // with the pair conduction (its energy flux is antisymmetric too)
        let hot = Csph::<Acoustic, 2, true>::new(Acoustic, lim).with_conduction(1.0);
        check::<2, _, _>(CubicSpline, hot, periodic, 16);
        check::<3, _, _>(CubicSpline, hot, periodic, 8);
        check::<2, _, _>(CubicSpline, ClassicSph { alpha: 1.0, beta: 2.0 }, periodic, 16);
        check::<3, _, _>(CubicSpline, ClassicSph { alpha: 1.0, beta: 2.0 }, periodic, 8);
    }
}

/// The symmetric loop (each pair once, both sides updated) equals evaluating every particle
/// one-sidedly against a halo holding a copy of all particles (each pair twice).
#[test]
fn symmetric_loop_equals_two_one_sided_evaluations() {
    // with the pair conduction, which reads the halo's internal energies
    let s = Csph::<Hllc, 1, true>::new(Hllc, Limiter::Minmod).with_conduction(1.0);
    let mut p = cloud::<2>(12, false, 3);
    let mut st = stepper::<2, _, _>(CubicSpline, s, false);
    st.initialise(&mut p).expect("valid state");
    let symmetric: Vec<_> = (0..p.len()).map(|i| (p.dvdt[i], p.dedt[i], p.drhodt[i])).collect();

    let mut halo = Halo::<2>::default();
    for i in 0..p.len() {
        halo.push_from(&p, i, &Vector::zeros());
    }
    let mut cross = Vec::new();
    for &[i, j] in st.pairs() {
        cross.push([i, j]);
        cross.push([j, i]);
    }
    cross.sort_unstable();
    p.zero_rates();
    scheme::forces_halo(&CubicSpline, &s, st.materials(), &mut p, &halo, &cross);
    for (i, &(a, de, dr)) in symmetric.iter().enumerate() {
        // the same terms summed in a different order: agreement to ~1e-13 relative to the largest term
        let scale = a.norm().max(1.0);
        assert!(
            (p.dvdt[i] - a).norm() < 1e-12 * scale,
            "dv particle {i}: {:?} vs {:?}",
            p.dvdt[i],
            a
        );
        assert!((p.dedt[i] - de).abs() < 1e-12 * de.abs().max(1.0), "de particle {i}");
        assert!(
            (p.drhodt[i] - dr).abs() < 1e-12 * dr.abs().max(1.0),
            "drho particle {i}"
        );
    }
}

/// A uniform state at rest stays at rest: zero acceleration, zero heating (interior particles
/// of a periodic lattice see a symmetric neighbourhood).
#[test]
fn uniform_periodic_lattice_is_in_equilibrium() {
    let mut p = Particles::<2>::new(true);
    let n = 16;
    let dx = 1.0 / n as f64;
    for k in 0..n * n {
        let x = Vector::<2>::new(((k % n) as f64 + 0.5) * dx, ((k / n) as f64 + 0.5) * dx);
        p.push(k as u64, 0, x, Vector::zeros(), dx * dx, 1.0, 2.5);
    }
    let mut st = stepper::<2, _, _>(
        CubicSpline,
        Csph::<Acoustic, 2, true>::new(Acoustic, Limiter::Minmod),
        true,
    );
    st.initialise(&mut p).expect("valid state");
    for i in 0..p.len() {
        // lattice symmetry makes every sum cancel; round-off of ~20 terms of size p g/ρ² ≈ 10: 1e-12
        assert!(p.dvdt[i].norm() < 1e-12, "particle {i}: a = {:?}", p.dvdt[i]);
        assert!(p.dedt[i].abs() < 1e-12);
        assert!(p.drhodt[i].abs() < 1e-12);
    }
}

// ---------------------------------------------------------------------------------------
// Solids: the stress-carrying pair loop
// ---------------------------------------------------------------------------------------

use csph_physics::damage::{DamageModel, PairDensity};
use csph_physics::solid::SolidMaterial;
use csph_physics::strength::{StrengthModel, StrengthSpec};

fn steel() -> StrengthModel {
    // G and Y in the units of the test cloud (ρ ~ 1, e ~ 1): only the algebra is tested here
    StrengthSpec::ElasticPlastic {
        preset: None,
        shear_modulus: Some(0.8),
        poisson_ratio: None,
        yield_stress: Some(0.5),
    }
    .resolve(None)
    .expect("valid strength")
}

/// A solid stepper over the ideal-gas cloud; `pair_rule` adds a pair-density rule that breaks
/// the bonds of the lower-density pairs of the cloud (ρ ∈ [1, 1.5]).
fn solid_stepper<const D: usize, S: PairScheme<D>>(
    s: S,
    periodic: bool,
    pair_rule: bool,
) -> Stepper<D, CubicSpline, S> {
    let damage = pair_rule.then(|| DamageModel::PairDensity(PairDensity::new(0.8, 1.5).expect("valid rule")));
    stepper::<D, _, _>(CubicSpline, s, periodic)
        .with_solids(vec![Some(SolidMaterial {
            strength: Some(steel()),
            damage,
            free_contact: false,
        })])
        .expect("csph supports solids")
}

/// Random symmetric traceless stresses, and every fifth particle failed when `fail`.
fn stress_the_cloud<const D: usize>(p: &mut Particles<D>, seed: u64, fail: bool) {
    let mut rng = Lcg(seed);
    let sf = p.solid.as_mut().expect("solid block allocated by the stepper");
    for i in 0..sf.len() {
        let mut a = nalgebra::Matrix3::<f64>::from_fn(|_, _| rng.next() - 0.5);
        a = 0.5 * (a + a.transpose());
        let tr = a.trace() / 3.0;
        for k in 0..3 {
            a[(k, k)] -= tr;
        }
        sf.s[i] = a * 0.3;
        if fail && i % 5 == 0 {
            sf.failed[i] = true;
            sf.s[i] = nalgebra::Matrix3::zeros();
        }
    }
}

#[test]
fn solid_pairs_conserve_momentum_and_energy() {
    let lim = Limiter::Minmod;
    for periodic in [false, true] {
        for (fail, rule) in [(false, false), (true, false), (false, true)] {
            let mut p = cloud::<2>(16, false, 11);
            let mut st = solid_stepper::<2, _>(Csph::<Hllc, 1, true>::new(Hllc, lim), periodic, rule);
            st.initialise(&mut p).expect("valid state");
            stress_the_cloud(&mut p, 5, fail);
            st.refresh_ghosts(&p);
            st.compute_rates(&mut p);
            let (mom, en) = relative_imbalance(&p);
            // the same bound as the fluid schemes: equal and opposite terms, round-off only
            assert!(
                mom < 1e-12,
                "periodic={periodic} fail={fail} rule={rule}: momentum {mom:e}"
            );
            assert!(en < 1e-12, "periodic={periodic} fail={fail} rule={rule}: energy {en:e}");
            // the velocity gradient's trace is the density rate: tr(∇v) = −(dρ/dt)/ρ, exactly
            let sf = p.solid.as_ref().expect("solid block");
            for i in 0..p.len() {
                let lhs = sf.lv[i].trace();
                let rhs = -p.drhodt[i] / p.rho[i];
                assert!(
                    (lhs - rhs).abs() < 1e-12 * (1.0 + rhs.abs()),
                    "particle {i}: tr(L) = {lhs}, -drho/rho = {rhs}"
                );
            }
        }
        // with Monaghan's artificial stress the exchange stays pairwise antisymmetric
        let mut pa = cloud::<2>(16, false, 12);
        let mut sa = solid_stepper::<2, _>(Csph::<Hllc, 1, true>::new(Hllc, lim), periodic, false)
            .with_artificial_stress(0.3, 1.0 / 16.0)
            .expect("valid artificial stress");
        sa.initialise(&mut pa).expect("valid state");
        stress_the_cloud(&mut pa, 6, false);
        // deviators large enough that some principal stresses are tensile (p ~ 0.75 here)
        let tensile = |p: &mut csph_physics::store::Particles<2>| {
            p.solid.as_mut().expect("solid").s.iter_mut().for_each(|s| *s *= 20.0);
        };
        tensile(&mut pa);
        sa.refresh_ghosts(&pa);
        sa.compute_rates(&mut pa);
        let (mom, en) = relative_imbalance(&pa);
        assert!(mom < 1e-12 && en < 1e-12, "artificial stress: {mom:e} {en:e}");
        // and it acts: the same cloud without it has other accelerations
        let with_art = pa.dvdt.clone();
        let mut plain = solid_stepper::<2, _>(Csph::<Hllc, 1, true>::new(Hllc, lim), periodic, false);
        plain.initialise(&mut pa).expect("valid state");
        stress_the_cloud(&mut pa, 6, false);
        tensile(&mut pa);
        plain.refresh_ghosts(&pa);
        plain.compute_rates(&mut pa);
        let diff: f64 = with_art.iter().zip(&pa.dvdt).map(|(a, b)| (a - b).norm()).sum();
        assert!(diff > 1e-6, "the artificial stress changed nothing ({diff:e})");
        let mut p3 = cloud::<3>(8, true, 13);
        let mut st3 = solid_stepper::<3, _>(Csph::<Acoustic, 2, true>::new(Acoustic, lim), periodic, false);
        st3.initialise(&mut p3).expect("valid state");
        stress_the_cloud(&mut p3, 9, true);
        st3.refresh_ghosts(&p3);
        st3.compute_rates(&mut p3);
        let (mom, en) = relative_imbalance(&p3);
        assert!(mom < 1e-12 && en < 1e-12, "3D o2: {mom:e} {en:e}");
    }
}

/// With zero deviatoric stress and no fracture the solid pair loop is the fluid one: the only
/// differences are the longitudinal sound speed (here G enters c) — so compare against a
/// fluid run whose sound speeds are overwritten with the same values.
#[test]
fn unstressed_solid_loop_equals_the_fluid_loop() {
    let s = Csph::<Hllc, 2, true>::new(Hllc, Limiter::VanLeer);
    let mut solid = cloud::<2>(14, true, 21);
    let mut st = solid_stepper::<2, _>(s, true, false);
    st.initialise(&mut solid).expect("valid state");
    let mut fluid = solid.clone();
    fluid.solid = None;
    let mut sf = stepper::<2, _, _>(CubicSpline, s, true);
    sf.initialise(&mut fluid).expect("valid state");
    // same positions, same order after the rebuild; force the solid run's c onto the fluid
    assert_eq!(solid.id, fluid.id);
    fluid.c.clone_from(&solid.c);
    sf.refresh_ghosts(&fluid);
    sf.compute_rates(&mut fluid);
    for i in 0..solid.len() {
        let scale = fluid.dvdt[i].norm().max(1.0);
        // the same terms, grouped differently (σ*G built from a traction): 1e-12 relative
        assert!((solid.dvdt[i] - fluid.dvdt[i]).norm() < 1e-12 * scale, "dv {i}");
        assert!(
            (solid.dedt[i] - fluid.dedt[i]).abs() < 1e-12 * fluid.dedt[i].abs().max(1.0),
            "de {i}"
        );
        assert!(
            (solid.drhodt[i] - fluid.drhodt[i]).abs() < 1e-12 * fluid.drhodt[i].abs().max(1.0),
            "drho {i}"
        );
    }
}

/// The symmetric solid loop equals two one-sided evaluations against a halo that carries the
/// in-plane stress and the failure flags (what a neighbour cell sends).
#[test]
fn solid_symmetric_loop_equals_two_one_sided_evaluations() {
    let s = Csph::<Acoustic, 1, true>::new(Acoustic, Limiter::Minmod);
    let mut p = cloud::<2>(12, false, 4);
    let mut st = solid_stepper::<2, _>(s, false, true);
    st.initialise(&mut p).expect("valid state");
    stress_the_cloud(&mut p, 17, true);
    st.compute_rates(&mut p);
    let symmetric: Vec<_> = (0..p.len()).map(|i| (p.dvdt[i], p.dedt[i], p.drhodt[i])).collect();
    let mut halo = Halo::<2>::default();
    for i in 0..p.len() {
        halo.push_from(&p, i, &Vector::zeros());
    }
    assert_eq!(halo.s.len(), p.len(), "the halo must carry the stress");
    let mut cross = Vec::new();
    for &[i, j] in st.pairs() {
        cross.push([i, j]);
        cross.push([j, i]);
    }
    cross.sort_unstable();
    p.zero_rates();
    scheme::forces_halo(&CubicSpline, &s, st.materials(), &mut p, &halo, &cross);
    for (i, &(a, de, dr)) in symmetric.iter().enumerate() {
        let scale = a.norm().max(1.0);
        assert!((p.dvdt[i] - a).norm() < 1e-12 * scale, "dv particle {i}");
        assert!((p.dedt[i] - de).abs() < 1e-12 * de.abs().max(1.0), "de particle {i}");
        assert!(
            (p.drhodt[i] - dr).abs() < 1e-12 * dr.abs().max(1.0),
            "drho particle {i}"
        );
    }
}

#[test]
fn classic_sph_refuses_solids() {
    let r = stepper::<2, _, _>(CubicSpline, ClassicSph { alpha: 1.0, beta: 2.0 }, false).with_solids(vec![Some(
        SolidMaterial {
            strength: Some(steel()),
            damage: None,
            free_contact: false,
        },
    )]);
    let msg = r.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(msg.contains("does not support strength"), "{msg}");
}

/// A second-order force pass needs this step's pre-pass: after `gradients_local` it runs, and
/// a second force pass on the consumed (stale) gradients is refused in debug builds.
#[test]
#[cfg(debug_assertions)]
#[should_panic(expected = "forces_local without gradients_local")]
fn force_pass_on_stale_gradients_is_refused() {
    let s = Csph::<Hllc, 2, false>::new(Hllc, Limiter::Minmod);
    const { assert!(<Csph<Hllc, 2, false> as PairScheme<2>>::NEEDS_GRADIENTS) };
    let mut p = cloud::<2>(8, true, 5);
    let mut st = stepper::<2, _, _>(CubicSpline, s, false);
    st.initialise(&mut p).expect("valid state");
    st.gradients_local(&mut p);
    st.forces_local(&mut p);
    // the pre-pass of that force pass is consumed: this one would use stale gradients
    st.forces_local(&mut p);
}

/// A rebuild split around a migration (the particles that stay sorted and paired first, the
/// ones that join appended and paired after) gives exactly the pair list, and the own–halo
/// pairs, of a brute-force search on the final store: every pair within reach once, sorted
/// by `(i, j)`. The smoothing lengths vary by 3x so that the large-h class of the search is
/// exercised; the joiners are the particles nearest one side plus a scattered few.
#[test]
fn split_rebuild_pairs_equal_brute_force() {
    use csph_physics::neighbour::{brute_force_cross_pairs, brute_force_pairs};
    let mut rng = Lcg(11);
    let mut all = cloud::<2>(24, false, 3);
    let dx = 1.0 / 24.0;
    for h in all.h.iter_mut() {
        *h = dx * (1.1 + 0.5 * rng.next()) * if rng.next() < 0.05 { 3.0 } else { 1.0 };
    }
    let joins: Vec<bool> = all.x.iter().map(|x| x[0] > 0.85 || rng.next() < 0.02).collect();
    let stays: Vec<bool> = joins.iter().map(|&j| !j).collect();
    let mut joiners = all.clone();
    joiners.retain_mask(&joins);
    all.retain_mask(&stays);
    let mut p = all;
    let mut st = stepper::<2, _, _>(CubicSpline, ClassicSph { alpha: 1.0, beta: 2.0 }, false);
    st.self_images = false;
    st.rebuild_start(&mut p).expect("first half");
    let n_old = p.len();
    for k in 0..joiners.len() {
        p.push(
            joiners.id[k],
            0,
            joiners.x[k],
            joiners.v[k],
            joiners.m[k],
            joiners.rho[k],
            joiners.e[k],
        );
        let j = p.len() - 1;
        p.h[j] = joiners.h[k];
    }
    assert!(
        joiners.len() > 50 && n_old > 300,
        "{} joiners, {n_old} staying",
        joiners.len()
    );
    st.rebuild_finish(&mut p, n_old).expect("second half");
    let mut want = Vec::new();
    brute_force_pairs(&p.x, &p.h, st.reach_factor(), 0.0, &mut want);
    assert_eq!(st.pairs(), &want[..], "own pairs after a split rebuild");
    // a halo straddling the joiners' side: its pairs are searched on the whole store
    let mut src = cloud::<2>(24, false, 5);
    for (x, h) in src.x.iter_mut().zip(src.h.iter_mut()) {
        x[0] += 0.8;
        *h = 1.2 * dx;
    }
    let mut halo = Halo::<2>::default();
    for i in 0..src.len() {
        halo.push_from(&src, i, &Vector::zeros());
    }
    let (mut got, mut want) = (Vec::new(), Vec::new());
    st.halo_pairs(&p, &halo, &mut got).expect("halo pairs");
    brute_force_cross_pairs(&p.x, &p.h, &halo.x, &halo.h, st.reach_factor(), 0.0, &mut want);
    assert!(!want.is_empty());
    assert_eq!(got, want, "own-halo pairs after a split rebuild");
}
