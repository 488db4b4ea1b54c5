//! Shocked states per particle (issue 26): the kernel-sum density against the exact
//! solutions, and walls that cannot be crossed. Bounds come from `python3 bench/shocks.py`
//! (BENCHMARKS.md, "Shocked states"), with room for round-off-level changes.

use crate::common::run_bundled as run;
use csph::run::{RunOptions, run_loaded};
use csph::scene::load_scene;
use std::path::Path;

/// Signed mean relative error of the density over the particles in `(a, b)`.
fn plateau_error(o: &csph::run::RunOutcome, window: (f64, f64), exact: f64) -> f64 {
    plateau_error_of(o, |x| x, window, exact)
}

/// [`plateau_error`] over the particles whose `coord(x)` lies in `(a, b)`.
fn plateau_error_of(o: &csph::run::RunOutcome, coord: fn(f64) -> f64, (a, b): (f64, f64), exact: f64) -> f64 {
    let rho = &o
        .snapshot
        .scalars
        .iter()
        .find(|(n, _)| n == "rho")
        .expect("rho column")
        .1;
    let sel: Vec<f64> = o
        .snapshot
        .x
        .iter()
        .zip(rho.iter())
        .filter(|(x, _)| coord(x[0]) > a && coord(x[0]) < b)
        .map(|(_, r)| *r)
        .collect();
    assert!(sel.len() > 5, "only {} particles in ({a}, {b})", sel.len());
    sel.iter().sum::<f64>() / sel.len() as f64 / exact - 1.0
}

/// Sod's shocked plateau (exact ρ = 0.265574, the middle half between the contact at
/// x = 0.18549 and the shock at x = 0.35043): the continuity density is 1.8–2.0 % low at
/// every resolution (measured), the kernel sum within 0.2 % and falling (−0.16 %, +0.006 %).
#[test]
fn sod_plateau_follows_the_spacing_with_the_kernel_sum() {
    let window = (0.22673, 0.30919);
    for (dx, bound) in [("0.0025", 0.003), ("0.00125", 0.001)] {
        let s = format!("lattice.spacing={dx}");
        let sum = run("sod.toml", &[&s, "method.density=\"kernel_sum\""]);
        let cont = run("sod.toml", &[&s, "method.density=\"continuity\""]);
        let (e_sum, e_cont) = (
            plateau_error(&sum, window, 0.265574),
            plateau_error(&cont, window, 0.265574),
        );
        assert!(e_sum.abs() < bound, "kernel sum at {dx}: plateau error {e_sum:e}");
        assert!(
            e_cont < -0.015,
            "continuity at {dx}: plateau error {e_cont:e} (the known bias)"
        );
    }
}

/// Toro's test 3 (exact shell ρ = 5.99924, Toro 2009 Table 4.2): continuity −4.35 % at every
/// resolution, the kernel sum −0.013 % and −0.009 % (measured).
#[test]
fn toro3_shell_follows_the_spacing_with_the_kernel_sum() {
    // contact at u* t = 0.23517, shock at 23.5175 x 0.012 = 0.28221: the middle half
    let window = (0.24693, 0.27045);
    for dx in ["0.0025", "0.00125"] {
        let s = format!("lattice.spacing={dx}");
        let o = run("toro3.toml", &[&s, "method.density=\"kernel_sum\""]);
        let e = plateau_error(&o, window, 5.99924);
        assert!(e.abs() < 1e-3, "toro3 at {dx}: shell error {e:e}");
    }
}

/// Cold gas (Mach ~775) onto a wall: ρ = 4 behind the shock; continuity −5.67 %, the kernel
/// sum −0.008 % (measured); no particle crosses the wall (the run would fail).
#[test]
fn wall_shock_plateau_with_the_kernel_sum() {
    let o = run("wall_shock.toml", &["method.density=\"kernel_sum\""]);
    let e = plateau_error(&o, (0.05, 0.15), 4.0);
    assert!(e.abs() < 1e-3, "wall shock plateau error {e:e}");
    assert!(o.snapshot.x.iter().all(|x| x[0] > 0.0), "a particle crossed the wall");
}

fn run_result(scene: &str, overrides: &[&str]) -> anyhow::Result<csph::run::RunOutcome> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs").join(scene);
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    run_quietly(&load_scene(&path, &overrides)?)
}

/// A loaded scene through the single-cell driver, writing no output.
fn run_quietly(loaded: &csph::scene::LoadedScene) -> anyhow::Result<csph::run::RunOutcome> {
    run_loaded(
        loaded,
        &RunOptions {
            no_output: true,
            ..Default::default()
        },
    )
}

/// A scene given as text (with `--set`-style overrides), run as [`run_result`] runs a file.
fn run_text(text: &str, overrides: &[&str]) -> csph::run::RunOutcome {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let loaded = csph::scene::parse_scene(text, "scene.toml", &overrides).expect("scene loads");
    run_quietly(&loaded).expect("run")
}

/// A wall placed inside the matter is a scene error naming the wall.
#[test]
fn a_wall_inside_matter_is_refused() {
    let err = run_result("wall_shock.toml", &["walls.0.position=0.5"]).expect_err("a wall at x = 0.5 cuts the gas");
    let msg = format!("{err:#}");
    assert!(msg.contains("walls.0") && msg.contains("beyond"), "{msg}");
}

/// A run whose total energy drifts past `output.max_energy_drift` fails: the wall shock
/// with a gas 10⁷ times colder (p = 1e-13, beyond what the wall's energy step limit can
/// follow) meets the compatible update's positivity floor and drifts by ~9e-13 (measured), so
/// a limit of 1e-14 must trip and the default 0.05 must not.
#[test]
fn an_energy_drift_above_the_limit_fails_the_run() {
    let err = run_result(
        "wall_shock.toml",
        &["regions.0.p=1e-13", "output.max_energy_drift=1e-14"],
    )
    .expect_err("drift 9e-13 > 1e-14");
    assert!(format!("{err:#}").contains("max_energy_drift"), "{err:#}");
    run_result("wall_shock.toml", &["regions.0.p=1e-13"]).expect("the default limit passes the colder wall shock");
}

/// The compatible energy update (`csph_physics::stepper`, phase 5) conserves the total
/// energy to round-off on gas scenes, for both schemes and both density updates: Sod,
/// LeBlanc (10⁷ pressure ratio, 10³ density ratio), Toro 3, Sedov 2D, Noh 2D, and with
/// walls the Mach-775 wall shock (its barrier error held below the cold gas's energy by the
/// wall's step limit; 5e-5 before) and Woodward–Colella's two walls. The rate form it
/// replaced drifted by 9e-6 on Sod. Measured drifts are 2e-15 to 7e-13 (Noh 2D, 9 000
/// particles); 1e-11 bounds the growth of round-off over the steps
/// (a random walk of ~1e-16 per particle-step) with room, and is far below any
/// integration error (the rate form's is 10⁶ times larger).
#[test]
fn energy_is_conserved_to_round_off_on_gas_scenes() {
    let cases: &[(&str, &[&str])] = &[
        ("sod.toml", &[]),
        ("sod.toml", &["method.density=\"continuity\""]),
        ("sod.toml", &["method.scheme=\"sph\""]),
        ("leblanc.toml", &["lattice.spacing=0.02", "t_end=2.0"]),
        ("toro3.toml", &["lattice.spacing=0.005"]),
        ("sedov2d.toml", &["lattice.spacing=0.02"]),
        ("noh2d.toml", &["lattice.spacing=0.02", "t_end=0.1"]),
        ("wall_shock.toml", &["lattice.spacing=0.005"]),
        ("woodward_colella.toml", &["lattice.spacing=0.005"]),
    ];
    for (scene, set) in cases {
        let o = run(scene, set);
        assert!(o.summary.steps > 20, "{scene} {set:?}: {} steps", o.summary.steps);
        assert!(
            o.summary.energy_drift.abs() < 1e-11,
            "{scene} {set:?}: energy drift {:e}",
            o.summary.energy_drift
        );
    }
}

/// Cold gas at rest internally (p = 0: no sound speed, no relative motion) moving onto a
/// wall whose barrier does not reach the first layer: the Courant step alone was infinite,
/// so one step of t_end carried the gas through the wall (1 step, energy drift 3.5e20, exit
/// 0). The wall's approach limit now resolves the impact (5 281 steps, drift 1.2e-4).
#[test]
fn cold_gas_cannot_jump_through_a_wall() {
    let o = run("wall_shock.toml", &["regions.0.p=0.0", "walls.0.range=0.5"]);
    assert!(o.summary.steps > 1000, "{} steps", o.summary.steps);
    assert!(o.summary.energy_drift.abs() < 1e-3, "drift {}", o.summary.energy_drift);
    assert!(o.snapshot.x.iter().all(|x| x[0] > 0.0), "a particle crossed the wall");
}

/// Classic SPH on the 3D Sedov blast: with the continuity equation it stops at 30³ with a
/// negative density (step 216, measured) and at 20³ ends with L1(v) = 3.0 (a broken blast);
/// with the kernel-sum density (the default), whose value `κ m Σ W` cannot go negative, it
/// reaches t_end at 20³ with a per-particle L1(ρ) of 0.331 and L1(v) 0.571 (measured; bounds
/// 40 % above).
#[test]
fn classic_sph_runs_a_small_3d_sedov_blast_with_the_kernel_sum() {
    let o = run(
        "sedov3d.toml",
        &[
            "method.scheme=\"sph\"",
            "method.density=\"kernel_sum\"",
            "lattice.spacing=0.05",
        ],
    );
    let v = o.validation.as_ref().expect("sedov reference");
    assert!(
        v.min_rho > 0.0 && v.min_p >= 0.0,
        "min rho {}, min p {}",
        v.min_rho,
        v.min_p
    );
    assert!(
        v.l1_rho_particle < 0.47 && v.l1_v < 0.8,
        "L1(rho) per particle {}, L1(v) {}",
        v.l1_rho_particle,
        v.l1_v
    );
}

/// Planar Noh without a wall (two cold streams colliding at x = 0): the shocked plateau
/// (ρ = 4 over 0.05 < |x| < 0.15) within 1e-3 (measured −3e-6), the centre's heating, the
/// energy of the two particles at x = 0 against the exact 1/2, below 1.3× (measured 1.13×;
/// the same flow against the wall's barrier overheats its first particles 2.4×), and the
/// total energy conserved to round-off (no wall, no floor: measured 1.2e-14).
#[test]
fn planar_noh_keeps_its_plateau_and_a_mild_centre() {
    let o = run("noh1d.toml", &[]);
    let e = plateau_error_abs(&o, (0.05, 0.15), 4.0);
    assert!(e.abs() < 1e-3, "plateau error {e:e}");
    let col = |name: &str| &o.snapshot.scalars.iter().find(|(n, _)| n == name).expect(name).1;
    let (energy, x) = (col("e"), &o.snapshot.x);
    let centre = (0..x.len())
        .min_by(|&a, &b| x[a][0].abs().total_cmp(&x[b][0].abs()))
        .expect("particles");
    assert!(
        energy[centre] / 0.5 < 1.3,
        "centre energy {} against 0.5",
        energy[centre]
    );
    assert!(
        o.summary.energy_drift.abs() < 1e-11,
        "drift {:e}",
        o.summary.energy_drift
    );
}

/// Noh's 2D implosion at 50 across the disc (spacing 0.04): the wall heating at the centre,
/// the excess energy the shock leaves where it forms (Noh, J. Comput. Phys. 72 (1987) 78).
/// The exact post-shock state is e = 0.5, ρ = 16. Measured: the four centre particles carry
/// 1.263 × 0.5 at ρ 12.8 without the pair conduction, 1.072 × 0.5 at ρ 14.75 with it (the
/// default, α = 1). Bound: 1.15 with the default (the conduction must remove more than
/// half the excess), and above it without, so the test tells the two apart.
#[test]
fn the_pair_conduction_cools_noh_s_centre() {
    let centre_energy = |alpha: &str| {
        let o = run(
            "noh2d.toml",
            &["lattice.spacing=0.04", &format!("method.conduction={alpha}")],
        );
        let col = |name: &str| &o.snapshot.scalars.iter().find(|(n, _)| n == name).expect(name).1;
        let (energy, x) = (col("e"), &o.snapshot.x);
        let centre = (0..x.len())
            .min_by(|&a, &b| {
                let r2 = |k: usize| x[k].iter().map(|c| c * c).sum::<f64>();
                r2(a).total_cmp(&r2(b))
            })
            .expect("particles");
        assert!(
            o.summary.energy_drift.abs() < 1e-11,
            "drift {:e}",
            o.summary.energy_drift
        );
        energy[centre] / 0.5
    };
    let (with, without) = (centre_energy("1"), centre_energy("0"));
    assert!(with < 1.15, "centre energy {with} x the exact with the conduction");
    assert!(without > 1.15, "centre energy {without} x the exact without it");
}

/// [`plateau_error`] over |x| in `(a, b)`.
fn plateau_error_abs(o: &csph::run::RunOutcome, window: (f64, f64), exact: f64) -> f64 {
    plateau_error_of(o, f64::abs, window, exact)
}

/// A piston (a wall moving at u_p = 1) into an ideal gas at rest, γ = 1.4, ρ0 = 1, p0 = 0.1
/// (`inputs/piston.toml`): the shock's state from the Rankine–Hugoniot relations,
/// D = (γ+1)u_p/4 + √(((γ+1)u_p/4)² + c0²) = 1.30711, ρ1 = ρ0 D/(D − u_p) = 4.25620,
/// p1 = p0 + ρ0 D u_p = 1.40711 (Zel'dovich & Raizer, ch. I §10). Measured at Δ = 0.0025:
/// plateau density +5.1e-5, pressure −2.7e-5, velocity −1.3e-5 relative; the piston's work
/// 0.56441 against p1 u_p t = 0.56284 (+0.28 %: the start-up, when the barrier first
/// compresses the gas); the energy balance E = E0 + W to 7e-17. Bounds: 0.5 % on the plateau
/// (the wall-shock scenes' own bias is below 0.2 % with the kernel sum), 1 % on the work,
/// 1e-11 on the balance (round-off, as for fixed walls).
#[test]
fn a_piston_drives_the_hugoniot_shock_and_books_its_work() {
    let o = run("piston.toml", &[]);
    let (gamma, c0_2, up): (f64, f64, f64) = (1.4, 1.4 * 0.1, 1.0);
    let q = 0.25 * (gamma + 1.0) * up;
    let d = q + (q * q + c0_2).sqrt();
    let rho1 = d / (d - up);
    let p1 = 0.1 + d * up;
    let err = plateau_error(&o, (0.43, 0.50), rho1);
    assert!(err.abs() < 5e-3, "plateau density off by {err:e}");
    let col = |name: &str| o.snapshot.scalar(name).unwrap_or_else(|| panic!("{name} column"));
    let (p, rho) = (col("p"), col("rho"));
    let sel: Vec<usize> = (0..o.snapshot.x.len())
        .filter(|&i| o.snapshot.x[i][0] > 0.43 && o.snapshot.x[i][0] < 0.50)
        .collect();
    let p_mean = sel.iter().map(|&i| p[i]).sum::<f64>() / sel.len() as f64;
    assert!((p_mean / p1 - 1.0).abs() < 5e-3, "plateau pressure {p_mean} vs {p1}");
    let u_mean = sel.iter().map(|&i| o.snapshot.v[i][0]).sum::<f64>() / sel.len() as f64;
    assert!((u_mean - up).abs() < 5e-3, "plateau velocity {u_mean}");
    // no particle is behind the piston face (at 0.4 at t_end); the gas 20 spacings ahead of
    // the shock is undisturbed (an explicit scheme's numerical signal runs ahead of the
    // shock, but decays: measured below 2e-10 from 0.05 ahead to 0.75, where the far wall's
    // own start-up wave begins)
    assert!(o.snapshot.x.iter().all(|x| x[0] > 0.4), "a particle crossed the piston");
    let shock = 0.4 * d;
    for (x, r) in o.snapshot.x.iter().zip(rho.iter()) {
        if x[0] > shock + 0.05 && x[0] < 0.75 {
            assert!((r - 1.0).abs() < 1e-6, "gas ahead of the shock disturbed at {x:?}");
        }
    }
    let work = o.summary.extra["wall_work"].as_f64().expect("wall_work in the summary");
    let exact_work = p1 * up * 0.4;
    assert!(
        (work / exact_work - 1.0).abs() < 1e-2,
        "piston work {work} vs {exact_work}"
    );
    assert!(
        o.summary.energy_drift.abs() < 1e-11,
        "E − E0 − W drifted by {:e}",
        o.summary.energy_drift
    );
}

/// A piston with a velocity history (at rest until t = 0.05, then ramped to 1 at t = 0.15):
/// the wall follows the table (its face ends where ∫u dt puts it) and the balance holds.
#[test]
fn a_piston_follows_its_velocity_table() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("inputs/piston.toml");
    let text = std::fs::read_to_string(&src)
        .expect("piston scene")
        .replace("velocity = 1.0", "velocity_table = [[0.05, 0.0], [0.15, 1.0]]");
    let o = run_text(&text, &["lattice.spacing=0.005"]);
    // ∫u dt to 0.4: 0.05 (the ramp) + 0.25 = 0.30; the first particle rides within the
    // barrier's range (one spacing) of the face
    let first = o.snapshot.x.iter().map(|x| x[0]).fold(f64::INFINITY, f64::min);
    assert!(first > 0.30 && first < 0.305, "first particle at {first}");
    assert!(
        o.summary.energy_drift.abs() < 1e-11,
        "drift {:e}",
        o.summary.energy_drift
    );
}

/// The mirror image of `inputs/piston.toml` (the `max` wall moving at −1 into gas on
/// [−1, 0]) takes the same steps, books the same work and leaves the mirrored state (to
/// round-off: the sums run in another order).
#[test]
fn a_max_side_piston_mirrors_a_min_side_one() {
    let text = "title = \"mirror\"\ndimension = 1\nt_end = 0.4\n[method]\nscheme = \"csph\"\n\
                [domain]\nmin = [-1.0]\nmax = [0.0]\n\
                [[walls]]\naxis = 0\nside = \"max\"\nvelocity = -1.0\n[[walls]]\naxis = 0\nside = \"min\"\n\
                [lattice]\nspacing = 0.005\n\
                [[materials]]\nname = \"gas\"\neos = { kind = \"ideal_gas\", gamma = 1.4 }\n\
                [[regions]]\nmaterial = \"gas\"\nshape = { kind = \"box\", min = [-1.0], max = [0.0] }\nrho = 1.0\np = 0.1\n";
    let mirror = run_text(text, &[]);
    let plain = run("piston.toml", &["lattice.spacing=0.005"]);
    assert_eq!(mirror.summary.steps, plain.summary.steps);
    let w = |o: &csph::run::RunOutcome| o.summary.extra["wall_work"].as_f64().expect("wall_work");
    assert!(
        (w(&mirror) / w(&plain) - 1.0).abs() < 1e-12,
        "{} vs {}",
        w(&mirror),
        w(&plain)
    );
    let mut a: Vec<f64> = plain.snapshot.x.iter().map(|x| x[0]).collect();
    let mut b: Vec<f64> = mirror.snapshot.x.iter().map(|x| -x[0]).collect();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let d = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
    assert!(d < 1e-12, "positions differ from the mirror image by {d:e}");
}

/// A shock in a gas entering a suspension of resolved grains 10⁴ times denser than the gas
/// (stiff stiffened-gas grains of 12 particles, 5 % of the volume, placed by random sequential
/// addition): the interfaces stay stable — every density and energy positive, no particle
/// on the compatible update's energy floor — the total energy (with the piston's work) is
/// conserved to round-off, and the shock reaches the grains and pushes them forward, each as
/// one body. Bounds: 1e-11 on the balance (round-off, as on every gas scene; measured 1e-15);
/// the fastest grain particle above 1e-3 (measured 4.6e-3 after the shock has crossed the
/// first grains: drag and the shock's passage move a grain 10⁴ times denser than the gas
/// slowly; 0 if the shock had not arrived); a grain particle's velocity within 0.02 of its
/// grain's mean (measured 3.5e-3: the grain's own acoustic ringing; a particle torn off by
/// the gas would move at the gas's ~1).
#[test]
fn a_dusty_shock_at_a_density_ratio_of_ten_thousand_stays_positive_and_conserves() {
    let text = r#"
dimension = 2
t_end = 40.0
[method]
scheme = "csph"
order = 1
[domain]
min = [0.0, 0.0]
max = [200.0, 20.0]
periodic = [false, true]
[[walls]]
axis = 0
side = "min"
velocity_table = [[0.0, 0.0], [2.0, 1.0]]
range = 0.5
[[walls]]
axis = 0
side = "max"
range = 0.5
[lattice]
spacing = 1.0
[[materials]]
name = "gas"
eos = { kind = "ideal_gas", gamma = 1.4 }
[[materials]]
name = "dust"
eos = { kind = "stiffened_gas", gamma = 4.0, p_inf = 39999.0 }
[[packings]]
material = "dust"
method = "random_sequential"
min = [60.0, 0.0]
max = [180.0, 20.0]
radius = 2.0
gap = 1.0
fraction = 0.05
seed = 2
rho = 10000.0
p = 1.0
[[regions]]
material = "gas"
shape = { kind = "box", min = [0.0, 0.0], max = [200.0, 20.0] }
rho = 1.0
p = 1.0
"#;
    let o = run_text(text, &[]);
    let col = |name: &str| o.snapshot.scalar(name).unwrap_or_else(|| panic!("{name} column"));
    let (rho, e, material) = (col("rho"), col("e"), col("material"));
    assert!(rho.iter().all(|&r| r > 0.0 && r.is_finite()), "a non-positive density");
    assert!(e.iter().all(|&v| v > 0.0 && v.is_finite()), "a non-positive energy");
    let floored = o.summary.extra["energy_floored"].as_u64().expect("energy_floored");
    assert_eq!(floored, 0, "particle-steps on the energy floor");
    assert!(
        o.summary.energy_drift.abs() < 1e-11,
        "E - E0 - W drifted by {:e}",
        o.summary.energy_drift
    );
    let grains = material.iter().filter(|&&m| m >= 2.0).count();
    assert!(grains > 100, "{grains} grain particles");
    let moved = (0..rho.len())
        .filter(|&i| material[i] >= 2.0)
        .map(|i| o.snapshot.v[i][0])
        .fold(0.0, f64::max);
    // each grain moves as a body: no particle torn from it (the largest departure of a grain
    // particle's velocity from its grain's mean, against the gas's velocity jump of ~1)
    let mut spread = 0.0f64;
    for g in 2..(material.iter().fold(0.0f64, |a, &b| a.max(b)) as usize + 1) {
        let sel: Vec<usize> = (0..rho.len()).filter(|&i| material[i] as usize == g).collect();
        let mean: f64 = sel.iter().map(|&i| o.snapshot.v[i][0]).sum::<f64>() / sel.len() as f64;
        for &i in &sel {
            spread = spread.max((o.snapshot.v[i][0] - mean).abs());
        }
    }
    let m = col("m");
    let dust_momentum: f64 = (0..rho.len())
        .filter(|&i| material[i] >= 2.0)
        .map(|i| m[i] * o.snapshot.v[i][0])
        .sum();
    assert!(
        dust_momentum > 0.0,
        "the gas did not push the grains forward: {dust_momentum}"
    );
    assert!(moved > 1e-3, "the grains did not move: {moved}");
    assert!(
        spread < 0.02,
        "a grain particle departs from its grain's velocity by {spread}"
    );
}
