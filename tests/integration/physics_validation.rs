//! Validation of the physics core against exact solutions, through the whole driver
//! (scene → particles → stepping → comparison). Every bound states where it comes from.
//!
//! Bounds are set from the measured errors (README/BENCHMARKS list them) with room for
//! round-off-level changes (~30 %), and from theory where it applies: on solutions with
//! shocks and contacts, L1 errors of consistent schemes fall like h^(1/2)…h^1 (a smeared
//! contact gives h^(1/2) at first order, a captured shock h^1), so the orders asserted are
//! well below 1 but far from 0 — a scheme that stops converging fails.

use crate::common::run_bundled as run;
use csph::run::RunOutcome;

/// The per-particle L1(ρ) (the mean of |ρ − ρ_exact| over the window's particles): the
/// volume-weighted figure gives the dense shells, where the error sits, the least weight.
fn l1_rho(o: &RunOutcome) -> f64 {
    o.validation
        .as_ref()
        .expect("scene declares an exact solution")
        .l1_rho_particle
}

/// Every field finite, density and pressure positive (an ideal gas cannot have p < 0).
fn assert_physical(o: &RunOutcome, what: &str) {
    let v = o.validation.as_ref().expect("validation");
    assert!(v.min_rho > 0.0, "{what}: min density {}", v.min_rho);
    assert!(v.min_p >= 0.0, "{what}: min pressure {}", v.min_p);
    for (name, col) in &o.snapshot.scalars {
        assert!(col.iter().all(|x| x.is_finite()), "{what}: non-finite {name}");
    }
    assert!(
        o.snapshot.v.iter().flatten().all(|x| x.is_finite()),
        "{what}: non-finite velocity"
    );
}

/// Sod L1(ρ) at three resolutions for each method: below a bound at the finest, and
/// converging at a stated order.
#[test]
fn sod_converges_for_every_method() {
    // (method overrides, bound on the per-particle L1(ρ) at spacing 0.00125, minimum
    // observed order). Measured (kernel-sum density, compatible energy): sph 4.44e-3 (order
    // 0.68), csph-o1 6.12e-3 (0.79), csph-o2 2.59e-3 (1.00), csph-o2 hllc 2.59e-3 (1.00);
    // bounds 40 % above.
    let cases: [(&[&str], f64, f64); 4] = [
        (&["method.scheme=\"sph\""], 6.2e-3, 0.5),
        (&["method.order=1"], 8.6e-3, 0.6),
        (&["method.order=2"], 3.6e-3, 0.8),
        (&["method.order=2", "method.riemann=\"hllc\""], 3.6e-3, 0.8),
    ];
    for (method, bound, min_order) in cases {
        let errors: Vec<f64> = ["0.005", "0.0025", "0.00125"]
            .iter()
            .map(|dx| {
                let spacing = format!("lattice.spacing={dx}");
                let mut o: Vec<&str> = method.to_vec();
                o.push(&spacing);
                let out = run("sod.toml", &o);
                assert_physical(&out, "sod");
                l1_rho(&out)
            })
            .collect();
        // h halves twice: order = log2(E_coarse/E_fine)/2
        let order = (errors[0] / errors[2]).log2() / 2.0;
        assert!(
            errors[2] < bound,
            "{method:?}: L1(rho) = {:e} ≥ {bound:e} (all: {errors:?})",
            errors[2]
        );
        assert!(
            order > min_order,
            "{method:?}: observed order {order:.2} ≤ {min_order} ({errors:?})"
        );
        assert!(
            errors[1] < errors[0] && errors[2] < errors[1],
            "{method:?}: not monotone: {errors:?}"
        );
    }
}

/// The pair interactions conserve mass and momentum exactly, and the compatible energy
/// update the total energy to round-off.
#[test]
fn sod_conserves_mass_momentum_and_energy() {
    let o = run("sod.toml", &[]);
    let s = &o.summary;
    // momentum: a sum of antisymmetric pair terms; ~1e-16 per step accumulates to ~1e-14
    assert!(s.momentum_drift < 1e-13, "momentum drift {:e}", s.momentum_drift);
    assert_eq!(s.mass_drift, 0.0, "particle masses are constant");
    // energy: measured 3.9e-15 (the rate form of the energy equation drifted by 9e-6)
    assert!(s.energy_drift < 1e-12, "energy drift {:e}", s.energy_drift);
}

/// Toro's 123 problem (two rarefactions, p* = 0.00189) and the 1000:0.01 blast stay
/// positive and finite, and are accurate to a stated bound.
#[test]
fn toro_hard_cases_stay_positive() {
    // (scene, method, bound on the per-particle L1(ρ)): measured toro2 o1 1.46e-2, o2
    // 5.04e-3, hllc 5.02e-3; toro3 o1 5.48e-2 (the thin shocked shell, ρ = 6 over 0.05, is
    // smeared at first order), o2 2.93e-2, hllc 3.09e-2; bounds 40 % above
    let cases: [(&str, &[&str], f64); 6] = [
        ("toro2.toml", &["method.order=1"], 2.1e-2),
        ("toro2.toml", &["method.order=2"], 7.1e-3),
        ("toro2.toml", &["method.riemann=\"hllc\""], 7.1e-3),
        ("toro3.toml", &["method.order=1"], 7.7e-2),
        ("toro3.toml", &["method.order=2"], 4.1e-2),
        ("toro3.toml", &["method.riemann=\"hllc\""], 4.3e-2),
    ];
    for (scene, method, bound) in cases {
        let o = run(scene, method);
        assert_physical(&o, scene);
        let e = l1_rho(&o);
        assert!(e < bound, "{scene} {method:?}: L1(rho) = {e:e} ≥ {bound:e}");
    }
}

/// Noh's implosion in 2D and 3D (γ = 5/3, cold inflow at unit speed): no NaN, positive
/// density and pressure, shock in the right place with the right jump.
#[test]
fn noh_2d_and_3d_stay_positive_with_the_right_shock() {
    // 2D at spacing 0.04 (~1700 particles in the window), t = 0.6: shock radius 0.2,
    // post-shock density 16. SPH-type methods under-shoot the plateau (wall heating at the
    // centre; 14 is typical at this resolution): accept 16 ± 25 % between r = 0.08 and 0.16.
    let o = run("noh2d.toml", &["lattice.spacing=0.04"]);
    assert_physical(&o, "noh2d");
    let snap = &o.snapshot;
    let rho = &snap.scalars.iter().find(|(n, _)| n == "rho").expect("rho").1;
    let (mut sum, mut n, mut outside) = (0.0, 0, 0.0f64);
    for (i, x) in snap.x.iter().enumerate() {
        let r = x[0].hypot(x[1]);
        if (0.08..0.16).contains(&r) {
            sum += rho[i];
            n += 1;
        }
        if (0.25..0.35).contains(&r) {
            // pre-shock: ρ = 1 + t/r (2D), 2.7…3.4 here (the disc's free edge is at r = 0.4)
            outside = outside.max((rho[i] / (1.0 + 0.6 / r) - 1.0).abs());
        }
    }
    let plateau = sum / n as f64;
    assert!((plateau / 16.0 - 1.0).abs() < 0.25, "2D post-shock density {plateau}");
    assert!(outside < 0.1, "2D pre-shock density off by {outside}");
    // per particle over r ∈ [0, 0.35], the centre included: measured 0.52
    assert!(l1_rho(&o) < 0.73, "2D L1(rho) = {}", l1_rho(&o));

    let o3 = run("noh3d.toml", &["lattice.spacing=0.06"]);
    assert_physical(&o3, "noh3d");
    // per particle over r ∈ [0, 0.25]: measured 6.5 (post-shock ρ = 64, the centre's dip in)
    assert!(l1_rho(&o3) < 9.1, "3D L1(rho) = {}", l1_rho(&o3));
}

/// Sedov–Taylor in 2D: the blast wave is where the similarity solution puts it and the
/// density profile is within a stated L1 of the exact one.
#[test]
fn sedov_2d_blast_radius_and_profile() {
    // the bundled spacing, 30 spacings to the front: measured per-particle L1(ρ) = 0.296
    // (volume-weighted 0.152; post-shock ρ = 4, the peak is smeared over ~2 h). At 0.02 (15
    // spacings) the kernel-sum density gives 0.56 (volume-weighted 0.33) and the continuity
    // density 0.29 (0.21): the sum needs the shell resolved.
    let o = run("sedov2d.toml", &[]);
    assert_physical(&o, "sedov2d");
    assert!(l1_rho(&o) < 0.41, "L1(rho) = {}", l1_rho(&o));
    // shock radius: the radius of the densest particle, exact R = 0.30 at t_end; the peak
    // sits within about one smoothing length (h ≈ 0.02) behind the front
    let snap = &o.snapshot;
    let rho = &snap.scalars.iter().find(|(n, _)| n == "rho").expect("rho").1;
    let (imax, _) = rho
        .iter()
        .enumerate()
        .fold((0, 0.0), |b, (i, &r)| if r > b.1 { (i, r) } else { b });
    let r_peak = snap.x[imax][0].hypot(snap.x[imax][1]);
    assert!((r_peak - 0.30).abs() < 0.035, "peak density at r = {r_peak}");
}

/// The Gresho–Chan vortex keeps its rotation profile; CSPH beats classic SPH on it.
#[test]
fn gresho_vortex_is_held() {
    let c = run("gresho.toml", &["t_end=0.3"]);
    let s = run("gresho.toml", &["t_end=0.3", "method.scheme=\"sph\""]);
    let (ec, es) = (c.validation.expect("v").l1_v, s.validation.expect("v").l1_v);
    // measured at 50²: csph 0.034, sph 0.102 (peak v_φ = 1)
    assert!(ec < 0.05, "csph L1(v_phi) = {ec}");
    assert!(es < 0.15, "sph L1(v_phi) = {es}");
    assert!(ec < es, "csph {ec} should beat sph {es} on the vortex");
    assert!(
        c.summary.momentum_drift < 1e-12,
        "periodic momentum drift {:e}",
        c.summary.momentum_drift
    );
}

/// 1D tin on a rigid wall at 930 m/s: the shocked pressure matches the Hugoniot
/// P = ρ0 (c0 + s up) up = 26.94 GPa (Steinberg tin).
#[test]
fn tin_on_a_wall_reaches_the_hugoniot_pressure() {
    let o = run("tin_wall.toml", &[]);
    let v = o.validation.expect("hugoniot");
    let (m, e) = (v.mean_p.expect("shocked particles"), v.exact_p.expect("exact"));
    // measured +0.14 % (kernel-sum density; −1.0 % with the continuity density): 3 % is the
    // tolerance of the potential wall and the smeared shock
    assert!((m / e - 1.0).abs() < 0.03, "mean shocked pressure {m:e} vs {e:e}");
}

/// Toro's tests 1, 4 and 5 (second-order CSPH, the scene defaults) and a coarse 3D Sedov blast
/// against their exact solutions, per particle. Measured: toro1 5.2e-3, toro4 2.8e-2, toro5
/// 7.7e-2 (its density reaches ≈ 23 behind the colliding shocks, so this is < 1 %), Sedov
/// 3D at 20³ particles 0.35 (post-shock ρ = 4, the shell is 2 spacings thick at this
/// resolution); the bounds allow 40 % above the measured values.
#[test]
fn toro_1_4_5_and_sedov_3d_match_their_exact_solutions() {
    for (scene, overrides, bound) in [
        ("toro1.toml", &[][..], 7.3e-3),
        ("toro4.toml", &[][..], 3.9e-2),
        ("toro5.toml", &[][..], 0.11),
        ("sedov3d.toml", &["lattice.spacing=0.05"][..], 0.49),
    ] {
        let o = run(scene, overrides);
        assert_physical(&o, scene);
        let e = l1_rho(&o);
        assert!(e < bound, "{scene}: L1(rho) = {e:e} ≥ {bound:e}");
    }
}

/// Regression: tin (Mie–Grüneisen) starts at e = 0 (its reference state) and cold material
/// near the free surfaces loses energy in release, where e may even go negative; the time
/// step must not be limited by the relative change of e there (it collapsed to 1e-21 s at
/// step 48 before). The coarse jet scene runs to its end with finite, positive-density particles.
#[test]
fn tin_jet_runs_through_release_from_the_reference_state() {
    let o = run("jet_groove.toml", &["lattice.spacing=1e-5", "t_end=1e-7"]);
    let rho = &o.snapshot.scalars.iter().find(|(n, _)| n == "rho").expect("rho").1;
    assert!(rho.iter().all(|r| r.is_finite() && *r > 0.0));
    assert!(
        (o.summary.t_end - 1e-7).abs() < 1e-18,
        "stopped at t = {}",
        o.summary.t_end
    );
}
