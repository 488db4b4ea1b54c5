//! Johnson–Cook damage in the coupled solid update, against its closed-form failure time on a
//! homogeneous path; JC damage declared in a scene; and a coarse Taylor bar (Wilkins–Guinan
//! copper, bilinear J2) against the published simulations of the same problem.

use crate::common::run_bundled as run_scene;
use csph::scene::load_scene;
use csph_physics::damage::{DamageModel, DamageSpec, JohnsonCookDamage};
use csph_physics::solid::{SolidMaterial, kick, kick_drift};
use csph_physics::store::Particles;
use csph_physics::strength::{JohnsonCook, Strength, StrengthModel};
use csph_physics::{Matrix, Vector};
use nalgebra::Matrix3;
use std::path::Path;

/// OFHC copper (JC strength and JC damage presets) with the plastic heating switched off, so
/// that the temperature, and with it T*, stays where the test puts it.
fn copper() -> (JohnsonCook, JohnsonCookDamage) {
    let strength = JohnsonCook {
        taylor_quinney: 0.0,
        ..JohnsonCook::CU_OFHC
    };
    (strength, JohnsonCookDamage::CU_OFHC)
}

/// One particle driven through the solid kick–drift–kick phases of the stepper
/// (`solid::kick_drift`, then `solid::kick` with the velocity gradient the force pass would
/// have accumulated) under the constant isochoric uniaxial rate `L = ε̇ diag(1, −½, −½)`
/// (equivalent strain rate ε̇), at temperature `t`, with the pressure set before every kick
/// to `p = −η Y` so that the triaxiality σ* = −p/σ_eq the damage law sees is η in every
/// plastic step (σ_eq = Y on the yield surface). Returns the time of failure.
fn time_to_failure(eta: f64, rate: f64, t: f64, dt: f64) -> f64 {
    let (strength, damage) = copper();
    let table = vec![Some(SolidMaterial {
        strength: Some(StrengthModel::JohnsonCook(strength)),
        damage: Some(DamageModel::JohnsonCook(damage)),
        free_contact: false,
    })];
    let mut p = Particles::<3>::new(false);
    p.push(0, 0, Vector::<3>::zeros(), Vector::<3>::zeros(), 1.0, 8930.0, 0.0);
    p.enable_solid();
    p.solid.as_mut().unwrap().temperature[0] = t;
    let l = Matrix::<3>::from_diagonal(&Vector::<3>::new(rate, -0.5 * rate, -0.5 * rate));
    let mut s_half = Vec::new();
    for step in 1..10_000_000u64 {
        kick_drift(&table, &mut p, &mut s_half, dt);
        let sf = p.solid.as_mut().unwrap();
        sf.lv[0] = l;
        let st = sf.state(0);
        p.p[0] = -eta * strength.yield_stress(0.0, st.eps_p, rate, st.temperature, 0.0);
        let failed = kick(&table, &mut p, &s_half, dt);
        let sf = p.solid.as_ref().unwrap();
        assert!(sf.damage[0].is_finite() && sf.eps_p[0].is_finite());
        if failed == 1 {
            assert!(sf.failed[0] && sf.damage[0] == 1.0 && sf.s[0] == Matrix3::zeros());
            return step as f64 * dt;
        }
    }
    panic!("no failure");
}

/// The closed form of the same path. On the yield surface the equivalent total strain splits
/// as `ε̇ t = ε_p + Y(ε_p)/(3G)` (radial return, constant flow direction); σ*, ε̇ and T are
/// constant, so ε_f is, and `D = Σ Δε_p/ε_f` reaches 1 when ε_p = ε_f:
/// `t_f = (ε_f + Y(ε_f)/(3G))/ε̇`.
fn analytic_time_to_failure(eta: f64, rate: f64, t: f64) -> f64 {
    let (strength, damage) = copper();
    let eps_f = damage.fracture_strain(eta, rate, t);
    let y = strength.yield_stress(0.0, eps_f, rate, t, 0.0);
    (eps_f + y / (3.0 * strength.shear_modulus)) / rate
}

/// Uniaxial tension (σ* = 1/3), shear (0) and compression (−1/3), each at a strain rate and
/// a temperature that make the D4 and D5 factors active, 2000 steps to the analytic failure
/// time. The tolerance is 2 steps: the kick–drift–kick update has no Ṡ before the first step,
/// so S lags the exact path by half a step; failure is detected at the end of the step in which
/// D crosses 1 (up to one step more); and the radial return evaluates Y at the start-of-step
/// strain, which shifts ε_p by (Y(ε_p,n) − Y(ε_p,n−1))/(3G), below 1e-6 of a step's Δε_p here.
/// Measured: +1.00 step in all three cases (5e-4 of t_f).
#[test]
fn jc_damage_fails_at_the_analytic_time_on_a_homogeneous_path() {
    for (eta, rate, t) in [
        (1.0 / 3.0, 1.0e4, 500.0),
        (0.0, 1.0e3, 294.0),
        (-1.0 / 3.0, 2.0e4, 700.0),
    ] {
        let want = analytic_time_to_failure(eta, rate, t);
        let dt = want / 2000.0;
        let got = time_to_failure(eta, rate, t, dt);
        eprintln!(
            "eta {eta:+.3}: t_f {got:e} s, analytic {want:e} s, {:+.2} steps",
            (got - want) / dt
        );
        assert!(
            (got - want).abs() <= 2.0 * dt,
            "eta {eta}: failed at {got:e} s, analytic {want:e} s (dt {dt:e})"
        );
        // and the damage law is not trivially satisfied: ε_f differs between the cases
        let eps_f = copper().1.fracture_strain(eta, rate, t);
        assert!(eps_f > 0.54, "{eps_f}");
    }
    // the three fracture strains by hand (Johnson & Cook 1985 form, OFHC constants)
    let ef = |eta: f64, rate: f64, t: f64| {
        (0.54 + 4.89 * (-3.03 * eta).exp())
            * (1.0 + 0.014 * f64::ln(rate))
            * (1.0 + 1.12 * (t - 294.0) / (1356.0 - 294.0))
    };
    let m = copper().1;
    for (eta, rate, t) in [
        (1.0 / 3.0, 1.0e4, 500.0),
        (0.0, 1.0e3, 294.0),
        (-1.0 / 3.0, 2.0e4, 700.0),
    ] {
        let (a, b) = (m.fracture_strain(eta, rate, t), ef(eta, rate, t));
        assert!((a - b).abs() <= 1e-14 * b, "{a} vs {b}");
    }
}

/// A failed particle stays failed, carries no deviatoric stress, and further kicks change
/// nothing (no NaN from σ_eq = 0).
#[test]
fn failed_particle_stays_inert_in_the_kick() {
    let (strength, damage) = copper();
    let table = vec![Some(SolidMaterial {
        strength: Some(StrengthModel::JohnsonCook(strength)),
        damage: Some(DamageModel::JohnsonCook(JohnsonCookDamage {
            d1: 0.01,
            d2: 0.0,
            ..damage
        })),
        free_contact: false,
    })];
    let mut p = Particles::<3>::new(false);
    p.push(0, 0, Vector::<3>::zeros(), Vector::<3>::zeros(), 1.0, 8930.0, 0.0);
    p.enable_solid();
    let l = Matrix::<3>::from_diagonal(&Vector::<3>::new(1e5, -5e4, -5e4));
    let mut s_half = Vec::new();
    let mut failures = 0;
    for _ in 0..400 {
        kick_drift(&table, &mut p, &mut s_half, 1e-8);
        p.solid.as_mut().unwrap().lv[0] = l;
        p.p[0] = -1e8;
        failures += kick(&table, &mut p, &s_half, 1e-8);
    }
    let sf = p.solid.as_ref().unwrap();
    assert_eq!(failures, 1);
    assert!(sf.failed[0]);
    assert_eq!(sf.s[0], Matrix3::zeros());
    assert_eq!(sf.damage[0], 1.0);
    assert!(sf.eps_p[0].is_finite() && sf.eps_p[0] > 0.0);
}

/// JC damage is declared in a scene and resolved with the material's name in the errors.
#[test]
fn scene_declares_jc_damage_and_bad_constants_are_named() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/taylor_cu_jc_damage.toml");
    load_scene(&path, &[]).expect("the JC damage scene loads");
    let bad = load_scene(
        &path,
        &[
            "materials.0.damage.d1=-1.0".to_string(),
            "materials.0.damage.d2=0.5".to_string(),
        ],
    )
    .expect_err("d1 + d2 <= 0 must be rejected");
    let msg = format!("{bad:#}");
    assert!(msg.contains("cu") && msg.contains("d2"), "{msg}");
    let spec = DamageSpec::JohnsonCook {
        preset: Some("cu_ofhc".into()),
        d1: None,
        d2: None,
        d3: None,
        d4: None,
        d5: None,
        t_melt: None,
        t_room: None,
        ref_strain_rate: None,
    };
    assert_eq!(
        spec.resolve(None),
        Ok(DamageModel::JohnsonCook(JohnsonCookDamage::CU_OFHC))
    );
}

/// Length (extent along x) and foot diameter (twice the largest distance from the axis of a
/// particle centre within 0.8 mm of the wall end) of a Taylor bar, as bench/taylor_shape.py.
/// `side` picks the bar of a mirror pair: +1 the bar at x > 0, −1 its mirror image at x < 0
/// (measured in mirrored coordinates).
fn bar_shape(x: &[[f64; 3]], side: f64) -> (f64, f64) {
    let x: Vec<[f64; 3]> = x
        .iter()
        .filter(|p| p[0] * side > 0.0)
        .map(|p| [p[0] * side, p[1], p[2]])
        .collect();
    let xmin = x.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
    let xmax = x.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
    let r = x
        .iter()
        .filter(|p| p[0] < xmin + 0.8e-3)
        .map(|p| p[1].hypot(p[2]))
        .fold(0.0, f64::max);
    (xmax - xmin, 2.0 * r)
}

/// The Wilkins–Guinan / Simo (1992) copper bar (inputs/taylor_bilinear.toml: 32.4 mm × R 3.2 mm,
/// 227 m/s, bilinear J2, Y = 400 MPa, H = 100 MPa; a mirror pair, whose symmetry plane is the
/// frictionless wall; polar lattice, the anisotropic stretch-following kernel at η = 1.2) at 6
/// particles across the diameter (1.07 mm, 2 × 840 particles, ~20 s in release) to 80 µs,
/// against the published simulations: final
/// radius of the impact face 7.12 mm (Simo 1992; 7.11 mm Zienkiewicz et al. 1998, 7.22 mm
/// Foulk et al. 2021) and final length 21.42 mm (converged FE runs, see BENCHMARKS.md).
///
/// The bands are the discretisation error this resolution was measured to have, with a
/// margin, and its sign: measured L_f = 22.44 mm (+4.8 %) and R_f = 6.05 mm (−15.0 %); at 8,
/// 12 and 16 across both errors shrink (BENCHMARKS.md table, session 21), so a change that
/// breaks the plastic flow (no hardening: a longer foot; no strength: a splash; a plane that
/// sticks; a kernel that lets the rim crack: a foot that keeps growing) leaves these bands.
/// The length must lie within [+2 %, +8 %] of 21.42 mm and the radius within [−20 %, −10 %]
/// of 7.12 mm. The shape is corrected by the t = 0 offset between
/// the particle centres and the bar's surface, as in the benchmark. The two bars must stay
/// mirror images (the pair solvers are mirror-symmetric): their shapes agree to 1e-9
/// relative, far above the round-off of a symmetric sum (measured: 1e-16) and far below any
/// physical asymmetry.
#[test]
fn coarse_taylor_bar_is_within_its_measured_band_of_the_published_shape() {
    let spacing = "lattice.spacing=1.0667e-3";
    let start = run_scene("taylor_bilinear.toml", &[spacing, "t_end=1.0e-9"]);
    let (l_c0, d_c0) = bar_shape(&start.snapshot.x, 1.0);
    let o = run_scene("taylor_bilinear.toml", &[spacing]);
    let (l_c, d_c) = bar_shape(&o.snapshot.x, 1.0);
    let (l_m, d_m) = bar_shape(&o.snapshot.x, -1.0);
    let length = l_c + 32.4e-3 - l_c0;
    let radius = 0.5 * (d_c + 6.4e-3 - d_c0);
    let (l_err, r_err) = (length / 21.42e-3 - 1.0, radius / 7.12e-3 - 1.0);
    eprintln!(
        "L_f {length:e} m ({l_err:+.4}), R_f {radius:e} m ({r_err:+.4}); mirror bar differs by {:e}, {:e}",
        l_m / l_c - 1.0,
        d_m / d_c - 1.0
    );
    assert!((0.02..=0.08).contains(&l_err), "L_f = {length:e} m ({l_err:+.3})");
    assert!((-0.20..=-0.10).contains(&r_err), "R_f = {radius:e} m ({r_err:+.3})");
    assert!(
        (l_m / l_c - 1.0).abs() < 1e-9 && (d_m / d_c - 1.0).abs() < 1e-9,
        "mirror pair lost its symmetry: L {l_c:e} vs {l_m:e}, D {d_c:e} vs {d_m:e}"
    );
    // the bars have (nearly) stopped: the kinetic energy left is below 1 % of the two bars'
    // 2 x 239.8 J
    let ke: f64 = o
        .snapshot
        .v
        .iter()
        .zip(&o.snapshot.scalars[3].1)
        .map(|(v, m)| 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
        .sum();
    assert!(ke < 4.8, "kinetic energy left {ke} J");
    for (name, col) in &o.snapshot.scalars {
        assert!(col.iter().all(|x| x.is_finite()), "non-finite {name}");
    }
}
