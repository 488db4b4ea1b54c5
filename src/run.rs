//! The single-cell driver: one particle store, one stepper, a writer thread for output.
//!
//! The run loop is `dt = max_dt → step → (snapshot?)` until `t_end`. Output is handed to a
//! writer thread (the original's "master process" role), so the compute path never waits on
//! disk; every file is written atomically, so a run that fails mid-way leaves what it already
//! wrote intact and reports the step, cell and particle.

use crate::models::{MethodChoice, ModelVisitor, RiemannChoice, SchemeChoice, dispatch};
use crate::output::summary::Summary;
use crate::output::{self, OutputDir, Snapshot};
use crate::scene::{self, LoadedScene, Scene};
use crate::validate::{self, ValidationReport};
use anyhow::{Result, anyhow, bail};
use csph_physics::Vector;
use csph_physics::boundary::{Domain, Wall, WallSide};
use csph_physics::diagnostics::{Drift, Totals};
use csph_physics::eos::{Eos, EosModel};
use csph_physics::kernel::Kernel;
use csph_physics::scheme::PairScheme;
use csph_physics::stepper::{Stepper, StepperConfig};
use csph_physics::store::Particles;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Output folder (created).
    pub out: PathBuf,
    /// `dotted.key=value` overrides.
    pub overrides: Vec<String>,
    /// Show a progress bar (only when stderr is a terminal).
    pub progress: bool,
    /// Write no files at all (tests and benchmarks that only need the numbers).
    pub no_output: bool,
}

/// What a finished run returns.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    /// The summary also written to `summary.json`.
    pub summary: Summary,
    /// Final particle state, ordered by particle id.
    pub snapshot: Snapshot,
    /// Errors against the scene's exact solution, when it declares one.
    pub validation: Option<ValidationReport>,
}

/// Loads a scene file and runs it.
pub fn run_file(path: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let loaded = scene::load_scene(path, &opts.overrides)?;
    run_loaded(&loaded, opts)
}

/// The run-time method choice of a scene.
pub fn method_choice(scene: &Scene) -> MethodChoice {
    let m = &scene.method;
    let scheme = match m.scheme {
        scene::schema::SchemeKind::Sph => SchemeChoice::Sph {
            alpha: m.av_alpha,
            beta: m.av_beta,
        },
        scene::schema::SchemeKind::Csph => SchemeChoice::Csph {
            riemann: match m.riemann {
                scene::schema::RiemannKind::Acoustic => RiemannChoice::Acoustic,
                scene::schema::RiemannKind::Hllc => RiemannChoice::Hllc,
            },
            order: m.order,
            limiter: m.limiter,
            correction: m.correction,
        },
    };
    MethodChoice {
        kernel: m.kernel,
        scheme,
    }
}

/// Runs an already loaded scene.
pub fn run_loaded(loaded: &LoadedScene, opts: &RunOptions) -> Result<RunOutcome> {
    let scene = &loaded.scene;
    let eos = resolve_materials(loaded)?;
    let energy_of = |k: usize, rho: f64, p: f64| eos[k].energy(rho, p).map_err(|e| e.to_string());
    let init = scene::setup::build_particles(scene, &energy_of)?;
    let out = if opts.no_output {
        None
    } else {
        let dir = OutputDir::create(&opts.out)?;
        output::write_atomic(dir.path("used.toml"), loaded.used_toml.as_bytes())?;
        Some(dir)
    };
    let choice = method_choice(scene);
    let ctx = RunContext {
        loaded,
        opts,
        eos,
        init,
        out,
        choice,
    };
    match scene.dimension {
        1 => ctx.run_dim::<1>(),
        2 => ctx.run_dim::<2>(),
        3 => ctx.run_dim::<3>(),
        d => bail!("{}: dimension {d} is not 1, 2 or 3", loaded.path.display()),
    }
}

struct RunContext<'a> {
    loaded: &'a LoadedScene,
    opts: &'a RunOptions,
    eos: Vec<EosModel>,
    init: scene::setup::InitialParticles,
    out: Option<OutputDir>,
    choice: MethodChoice,
}

impl RunContext<'_> {
    fn run_dim<const D: usize>(self) -> Result<RunOutcome> {
        let choice = self.choice;
        dispatch::<D, _>(&choice, Simulate::<D> { ctx: self })
            .ok_or_else(|| anyhow!("unsupported method {choice:?}"))?
    }
}

struct Simulate<'a, const D: usize> {
    ctx: RunContext<'a>,
}

impl<const D: usize> ModelVisitor<D> for Simulate<'_, D> {
    type Output = Result<RunOutcome>;
    fn visit<K: Kernel, S: PairScheme<D>>(self, kernel: K, scheme: S) -> Result<RunOutcome> {
        simulate::<D, K, S>(self.ctx, kernel, scheme)
    }
}

fn vec_of<const D: usize>(a: &[f64]) -> Vector<D> {
    Vector::<D>::from_fn(|k, _| a.get(k).copied().unwrap_or(0.0))
}

/// Copies a store into a snapshot ordered by particle id.
pub fn snapshot_of<const D: usize>(p: &Particles<D>, time: f64, step: u64) -> Snapshot {
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by_key(|&i| p.id[i]);
    let pad = |v: &Vector<D>| {
        let mut a = [0.0; 3];
        a[..D].copy_from_slice(v.as_slice());
        a
    };
    let col = |f: &[f64]| order.iter().map(|&i| f[i]).collect::<Vec<f64>>();
    let mut snap = Snapshot {
        dim: D,
        time,
        step,
        x: order.iter().map(|&i| pad(&p.x[i])).collect(),
        v: order.iter().map(|&i| pad(&p.v[i])).collect(),
        scalars: vec![
            ("rho".into(), col(&p.rho)),
            ("p".into(), col(&p.p)),
            ("e".into(), col(&p.e)),
            ("m".into(), col(&p.m)),
            ("h".into(), col(&p.h)),
            ("material".into(), order.iter().map(|&i| p.material[i] as f64).collect()),
        ],
        tensors: vec![],
    };
    if let Some(sf) = p.solid.as_ref() {
        add_solid_fields(&mut snap, &order, &p.p, sf);
    }
    snap
}

/// Appends the solid block's output fields to a snapshot (particles in `order`): the von
/// Mises stress, plastic strain, temperature, damage, failure flag and the Cauchy stress
/// tensor `σ = −p I + S` (tension positive).
pub fn add_solid_fields<const D: usize>(
    snap: &mut Snapshot,
    order: &[usize],
    p: &[f64],
    sf: &csph_physics::store::SolidFields<D>,
) {
    use csph_physics::strength::equivalent_stress;
    let col = |f: &dyn Fn(usize) -> f64| order.iter().map(|&i| f(i)).collect::<Vec<f64>>();
    snap.scalars
        .push(("sigma_eq".into(), col(&|i| equivalent_stress(&sf.s[i]))));
    snap.scalars.push(("eps_p".into(), col(&|i| sf.eps_p[i])));
    snap.scalars.push(("temperature".into(), col(&|i| sf.temperature[i])));
    snap.scalars.push(("damage".into(), col(&|i| sf.damage[i])));
    snap.scalars
        .push(("failed".into(), col(&|i| f64::from(u8::from(sf.failed[i])))));
    let stress = order
        .iter()
        .map(|&i| {
            let s = &sf.s[i];
            [
                s[(0, 0)] - p[i],
                s[(1, 1)] - p[i],
                s[(2, 2)] - p[i],
                s[(0, 1)],
                s[(1, 2)],
                s[(2, 0)],
            ]
        })
        .collect();
    snap.tensors.push(("stress".into(), stress));
}

/// What both drivers start from: the particle store, the box, the integrator parameters and
/// the walls (whose barrier strength is scaled by the fastest initial signal, `max(c + |v|)`).
pub struct Prepared<const D: usize> {
    /// Particles in scene order (ids 0..n).
    pub parts: Particles<D>,
    /// Simulation box and periodic axes.
    pub domain: Domain<D>,
    /// Integrator and neighbour-list parameters.
    pub config: StepperConfig,
    /// Rigid walls.
    pub walls: Vec<Wall>,
    /// Solid models per material (empty for a hydrodynamic scene).
    pub solids: csph_physics::solid::SolidTable,
}

/// Builds the [`Prepared`] start of a scene from its initial particles.
pub fn prepare<const D: usize>(
    loaded: &LoadedScene,
    init: &scene::setup::InitialParticles,
    eos: &[EosModel],
    with_gradients: bool,
) -> Result<Prepared<D>> {
    let scene = &loaded.scene;
    let origin = loaded.path.display().to_string();
    let m = &scene.method;
    let mut parts = Particles::<D>::new(with_gradients);
    let mut c_ref: f64 = 0.0;
    for i in 0..init.x.len() {
        let (rho, e, mat) = (init.rho[i], init.e[i], init.material[i] as usize);
        let state = eos[mat]
            .state(rho, e)
            .map_err(|err| anyhow!("{origin}: initial state (cell 0): particle {i}: {err}"))?;
        let v = vec_of::<D>(&init.v[i]);
        c_ref = c_ref.max(state.c + v.norm());
        parts.push(
            i as u64,
            init.material[i],
            vec_of::<D>(&init.x[i]),
            v,
            init.m[i],
            rho,
            e,
        );
    }
    let domain = Domain::<D> {
        min: vec_of::<D>(&scene.domain.min),
        max: vec_of::<D>(&scene.domain.max),
        periodic: std::array::from_fn(|a| scene.domain.periodic.get(a).copied().unwrap_or(false)),
    };
    let config = StepperConfig {
        eta: m.eta,
        cfl: m.cfl,
        skin: m.skin,
        pipelined_dt: m.pipelined_dt,
        skin_frame: m.skin_frame,
        density: m.density,
    };
    let solids = resolve_solids(loaded, eos)?;
    if !solids.is_empty() {
        parts.enable_solid();
    }
    let walls = scene_walls(scene, c_ref);
    for (k, w) in walls.iter().enumerate() {
        let beyond = parts.x.iter().filter(|x| w.crossed(x)).count();
        if beyond > 0 {
            bail!(
                "{origin}: walls.{k} (axis {}, position {:e}): {beyond} particles start on or beyond \
                 the plane; a wall must bound the matter, not cut through it",
                w.axis,
                w.position
            );
        }
        let inside = parts
            .x
            .iter()
            .filter(|x| w.acceleration(x).is_some_and(|a| a != 0.0))
            .count();
        if inside > 0 {
            tracing::warn!(
                wall = k,
                particles = inside,
                range = w.range,
                "particles start inside walls[{k}]'s barrier and are pushed from t = 0 \
                 (a wall whose first layer sits half a spacing away wants range = 0.5)"
            );
        }
    }
    Ok(Prepared {
        parts,
        domain,
        config,
        walls,
        solids,
    })
}

/// The scene's walls as physics walls; `c_ref` scales the barrier strength (`A = stiffness · c_ref²`).
pub fn scene_walls(scene: &Scene, c_ref: f64) -> Vec<Wall> {
    use scene::schema::WallSideSpec;
    scene
        .walls
        .iter()
        .map(|w| Wall {
            axis: w.axis,
            side: match w.side {
                WallSideSpec::Min => WallSide::Min,
                WallSideSpec::Max => WallSide::Max,
            },
            position: w.position.unwrap_or(match w.side {
                WallSideSpec::Min => scene.domain.min[w.axis],
                WallSideSpec::Max => scene.domain.max[w.axis],
            }),
            range: w.range * scene.lattice.spacing,
            strength: w.stiffness * c_ref * c_ref,
        })
        .collect()
}

enum Job {
    Snapshot(Snapshot, usize),
}

fn simulate<const D: usize, K: Kernel, S: PairScheme<D>>(
    ctx: RunContext<'_>,
    kernel: K,
    scheme: S,
) -> Result<RunOutcome> {
    let scene = &ctx.loaded.scene;
    let origin = ctx.loaded.path.display().to_string();
    let init = &ctx.init;
    let Prepared {
        mut parts,
        domain,
        config,
        walls,
        solids,
    } = prepare::<D>(ctx.loaded, init, &ctx.eos, S::NEEDS_GRADIENTS)?;
    let mut stepper = Stepper::<D, K, S>::new(kernel, scheme, config, ctx.eos.clone(), domain, walls)?
        .with_solids(solids)
        .and_then(|st| st.with_artificial_stress(scene.method.artificial_stress, scene.lattice.spacing))
        .and_then(|st| st.with_hourglass_stiffness(scene.method.hourglass_stiffness))
        .and_then(|st| {
            st.with_stretch_h(
                scene.method.stretch_h_cap,
                scene.method.stretch_kernel == scene::schema::StretchKernel::Anisotropic,
            )
        })
        .map_err(|e| anyhow!("{origin}: {e}"))?;
    stepper
        .initialise(&mut parts)
        .map_err(|e| anyhow!("{origin}: initial state (cell 0): {e}"))?;
    let walls = stepper.walls.clone();
    let start = Totals::of(&parts, &walls);
    let mut probes = crate::probes::Probes::of(scene, D, parts.solid.is_some());
    probes.record(&parts, 0.0, true);

    // writer thread: snapshots are written off the compute path
    let (tx, rx) = mpsc::sync_channel::<Job>(2);
    let writer = ctx.out.clone().map(|dir| {
        let profiles = scene.output.profiles && D == 1;
        std::thread::spawn(move || -> Result<()> {
            let mut series = output::vtk::PvdSeries::new(dir.path("snapshots.pvd"));
            for job in rx {
                match job {
                    Job::Snapshot(snap, k) => {
                        let name = format!("snap_{k:05}.vtu");
                        output::vtk::write_vtu(dir.path(&name), &snap)?;
                        series.add(snap.time, &name)?;
                        if profiles {
                            output::csv::write_profile_csv(dir.path(format!("profile_{k:05}.csv")), &snap)?;
                        }
                    }
                }
            }
            Ok(())
        })
    });

    let t_end = scene.t_end;
    let every = scene.output.snapshot_every;
    let mut next_out = if every > 0.0 { 0.0 } else { f64::INFINITY };
    let mut n_out = 0usize;
    let mut t = 0.0;
    let bar = (ctx.opts.progress && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}% {msg} ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let n = parts.len() as f64;
    tracing::info!(scene = %origin, particles = parts.len(), method = %ctx.choice.label(), "run starts");
    let wall0 = Instant::now();
    let mut failure = None;
    let mut writer_stopped = false;
    // the next step's size when it was taken from the predicted state (pipelined dt)
    let mut predicted: Option<(f64, usize)> = None;
    loop {
        if t >= next_out - 1e-12 * t_end.max(1.0) {
            // a writer that stopped has failed: its error (the real cause) is reported below
            if writer.is_some()
                && tx
                    .send(Job::Snapshot(snapshot_of(&parts, t, stepper.stats.steps), n_out))
                    .is_err()
            {
                writer_stopped = true;
                break;
            }
            n_out += 1;
            next_out += every;
        }
        if t >= t_end * (1.0 - 1e-12) {
            break;
        }
        let (dt_max, limiter) = predicted.take().unwrap_or_else(|| stepper.max_dt(&parts));
        let dt = dt_max
            .min(t_end - t)
            .min(if next_out > t { next_out - t } else { f64::INFINITY });
        if dt.is_nan() || dt <= 1e-14 * t_end {
            failure = Some(anyhow!(
                "time step collapsed to {dt:e} at step {}, t = {t:e} (cell 0, particle {})",
                stepper.stats.steps,
                parts.id[limiter]
            ));
            break;
        }
        let res = if stepper.config.pipelined_dt {
            stepper
                .step_predicting_dt(&mut parts, dt)
                .map(|next| predicted = Some(next))
        } else {
            stepper.step(&mut parts, dt)
        };
        if let Err(e) = res {
            failure = Some(anyhow!("step {} at t = {t:e}, cell 0: {e}", stepper.stats.steps));
            break;
        }
        t += dt;
        if !probes.is_empty() {
            probes.record(&parts, t, false);
        }
        if let Some(b) = &bar {
            let el = wall0.elapsed().as_secs_f64();
            b.set_position((1000.0 * t / t_end) as u64);
            b.set_message(format!(
                "step {} t={t:.4e} {:.3e} particle-steps/s",
                stepper.stats.steps,
                n * stepper.stats.steps as f64 / el.max(1e-9)
            ));
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let wall_s = wall0.elapsed().as_secs_f64();
    drop(tx);
    let writer_result = writer
        .map(|w| w.join().map_err(|_| anyhow!("the output writer panicked"))?)
        .transpose();
    if let Err(e) = writer_result {
        // the outputs written so far are kept (each file is written atomically), and the
        // probe records up to here are written if they can be
        if let Some(dir) = &ctx.out {
            output::optional_output("the probe records", probes.write(dir));
        }
        return Err(e.context(format!(
            "{origin}: run failed at step {}, t = {t:e}: writing the snapshots failed",
            stepper.stats.steps
        )));
    }
    if writer_stopped {
        bail!(
            "{origin}: run failed at step {}: the output writer stopped",
            stepper.stats.steps
        );
    }
    if let Some(f) = failure {
        // keep what was written (and the probe records up to the failure); report the failure
        if let Some(dir) = &ctx.out {
            probes.write(dir)?;
        }
        return Err(f.context(format!("{origin}: run failed")));
    }

    let now = Totals::of(&parts, &walls);
    let drift = Drift::between(&start, &now);
    let snap = snapshot_of(&parts, t, stepper.stats.steps);
    // a comparison that fails is reported after the outputs and the summary are written
    let (validation, validation_error) = match scene.exact.as_ref().map(|ex| validate::compare(ex, &snap)) {
        Some(Ok(v)) => (Some(v), None),
        Some(Err(e)) => (None, Some(e)),
        None => (None, None),
    };
    let steps = stepper.stats.steps;
    let mut summary = Summary {
        n_particles: parts.len(),
        steps,
        wall_s,
        particle_steps_per_s: n * steps as f64 / wall_s.max(1e-12),
        t_end: t,
        mass_drift: drift.mass,
        momentum_drift: drift.momentum,
        energy_drift: drift.energy,
        scene: scene.title.clone().unwrap_or_else(|| origin.clone()),
        method: ctx.choice.label(),
        dim: D,
        threads: 1,
        version: env!("CARGO_PKG_VERSION").to_string(),
        extra: Default::default(),
    };
    summary.extra.insert("rebuilds".into(), stepper.stats.rebuilds.into());
    summary.extra.insert("pairs".into(), stepper.stats.pairs.into());
    summary.extra.insert("cells".into(), 1.into());
    // particle-steps where the compatible energy update was held at its admissible floor
    // (each adds energy: the drift shows by how much)
    summary
        .extra
        .insert("energy_floored".into(), stepper.stats.energy_floored.into());
    if stepper.stats.energy_floored > 0 {
        tracing::warn!(
            particle_steps = stepper.stats.energy_floored,
            drift = drift.energy,
            "the compatible energy update was held at its floor (a step's kinetic-energy error \
             exceeded a particle's internal energy): energy is conserved only to the drift"
        );
    }
    if let Some(v) = &validation {
        summary.extra.insert("validation".into(), serde_json::to_value(v)?);
    }
    if let Some(e) = &validation_error {
        summary.extra.insert("validation_error".into(), format!("{e:#}").into());
    }
    if let Some(dir) = &ctx.out {
        // the summary first: no later output can lose it
        summary.write_json(dir.path("summary.json"))?;
        if scene.output.final_csv {
            output::csv::write_particles_csv(dir.path("final.csv"), &snap)?;
        }
        if D == 1 && scene.output.profiles {
            output::csv::write_profile_csv(dir.path("profile_final.csv"), &snap)?;
        }
        probes.record(&parts, t, true);
        probes.write(dir)?;
        output::optional_output("damage.png", output::write_damage_map(dir.root(), &snap));
    }
    if let Some(e) = validation_error {
        return Err(e.context(format!(
            "{origin}: run finished, but comparing it with [exact] failed (the outputs are kept)"
        )));
    }
    check_energy_drift(&origin, drift.energy, scene.output.max_energy_drift, steps)?;
    tracing::info!(steps, wall_s, "run finished");
    Ok(RunOutcome {
        summary,
        snapshot: snap,
        validation,
    })
}

/// Fails a finished run whose total energy drifted by more than `limit` (relative): its
/// outputs are written, but a run that went wrong never exits 0.
pub fn check_energy_drift(origin: &str, drift: f64, limit: f64, steps: u64) -> Result<()> {
    if drift.is_nan() || drift.abs() > limit {
        bail!(
            "{origin}: run failed: the total energy drifted by {drift:e} over {steps} steps, more \
             than output.max_energy_drift = {limit:e} (the outputs are kept)"
        );
    }
    Ok(())
}

/// Resolves every material's EOS; errors name the file, the material and the key.
pub fn resolve_materials(loaded: &LoadedScene) -> Result<Vec<EosModel>> {
    let origin = loaded.path.display().to_string();
    loaded
        .scene
        .materials
        .iter()
        .map(|mat| {
            mat.eos
                .resolve()
                .map_err(|e| anyhow!("{origin}: material '{}': eos: {e}", mat.name))
        })
        .collect()
}

/// The scene's solid models per material (strength and damage laws resolved against each
/// material's EOS); an empty table when no material declares one (a hydrodynamic scene).
pub fn resolve_solids(loaded: &LoadedScene, eos: &[EosModel]) -> Result<csph_physics::solid::SolidTable> {
    use csph_physics::solid::SolidMaterial;
    let origin = loaded.path.display().to_string();
    let mats = &loaded.scene.materials;
    if mats.iter().all(|m| m.strength.is_none() && m.damage.is_none()) {
        return Ok(Vec::new());
    }
    mats.iter()
        .zip(eos)
        .map(|(m, law)| {
            let strength = m
                .strength
                .as_ref()
                .map(|s| s.resolve(law.bulk_modulus()))
                .transpose()
                .map_err(|e| anyhow!("{origin}: material '{}': strength: {e}", m.name))?;
            let damage = m
                .damage
                .as_ref()
                .map(|d| d.resolve(law.reference_density()))
                .transpose()
                .map_err(|e| anyhow!("{origin}: material '{}': damage: {e}", m.name))?;
            let sm = SolidMaterial {
                strength,
                damage,
                free_contact: m.free_contact,
            };
            Ok(sm.is_solid().then_some(sm))
        })
        .collect()
}

/// Builds a scene's particles (resolving its materials) and returns how many there are.
pub fn count_particles(loaded: &LoadedScene) -> Result<usize> {
    let eos = resolve_materials(loaded)?;
    let energy_of = |k: usize, rho: f64, p: f64| eos[k].energy(rho, p).map_err(|e| e.to_string());
    Ok(scene::setup::build_particles(&loaded.scene, &energy_of)?.x.len())
}
