//! The set-up both drivers share: materials, initial particles, the method choice, the
//! output folder, and the stepper's complete description ([`StepperModels`]).

use anyhow::{Result, anyhow, bail};
use csph_physics::Vector;
use csph_physics::boundary::{Domain, Wall, WallSide};
use csph_physics::eos::{Eos, EosModel};
use csph_physics::error::PhysicsError;
use csph_physics::kernel::Kernel;
use csph_physics::scheme::PairScheme;
use csph_physics::solid::SolidTable;
use csph_physics::stepper::{Stepper, StepperConfig};
use csph_physics::store::Particles;

use super::RunOptions;
use crate::models::{MethodChoice, RiemannChoice, SchemeChoice};
use crate::output::{self, OutputDir};
use crate::scene::schema::{Method, RiemannKind, SchemeKind, StretchKernel, WallSideSpec};
use crate::scene::{self, LoadedScene, Scene};

/// A loaded scene made ready to run, whatever the driver: its materials' EOS, its initial
/// particles and its model set.
pub struct Setup<'a> {
    /// The scene.
    pub loaded: &'a LoadedScene,
    /// The scene's file, as errors name it.
    pub origin: String,
    /// Every material's EOS, in material order.
    pub eos: Vec<EosModel>,
    /// The initial particles, in scene order.
    pub init: scene::setup::InitialParticles,
    /// The kernel and scheme the pair loop is monomorphised for.
    pub choice: MethodChoice,
}

impl<'a> Setup<'a> {
    /// Resolves the materials and builds the initial particles; errors name the file, the
    /// material and the key.
    pub fn new(loaded: &'a LoadedScene) -> Result<Self> {
        let eos = resolve_materials(loaded)?;
        let energy_of = |k: usize, rho: f64, p: f64| eos[k].energy(rho, p).map_err(|e| e.to_string());
        let init = scene::setup::build_particles(&loaded.scene, &energy_of)?;
        for (k, (p, made)) in loaded.scene.packings.iter().zip(&loaded.scene.packed).enumerate() {
            tracing::info!(
                packing = %p.label(k),
                bodies = made.bodies.len(),
                fraction = made.fraction,
                "packing generated (fraction: of the box, or of the deposited layer)"
            );
        }
        Ok(Setup {
            loaded,
            origin: loaded.path.display().to_string(),
            eos,
            init,
            choice: method_choice(&loaded.scene),
        })
    }

    /// The particle store and the stepper description for dimension `D`.
    pub fn prepare<const D: usize>(&self, with_gradients: bool) -> Result<Prepared<D>> {
        prepare::<D>(self.loaded, &self.init, &self.eos, with_gradients)
    }
}

/// The output folder of a run, created, with the scene as used written into it
/// (`used.toml`); `None` when the run writes nothing or this MPI rank does not write.
pub fn open_outputs(loaded: &LoadedScene, opts: &RunOptions, writes: bool) -> Result<Option<OutputDir>> {
    if opts.no_output || !writes {
        return Ok(None);
    }
    let dir = OutputDir::create(&opts.out)?;
    output::write_atomic(dir.path("used.toml"), loaded.used_toml.as_bytes())?;
    if !loaded.scene.packed.is_empty() {
        output::write_atomic(dir.path("packings.csv"), packings_table(&loaded.scene).as_bytes())?;
    }
    Ok(Some(dir))
}

/// `packings.csv`: every generated body — its packing, its material index (the `material`
/// column of the particle outputs), centre and radius.
fn packings_table(scene: &scene::schema::Scene) -> String {
    use std::fmt::Write;
    let mut s = String::from("packing,body,material,x,y,z,radius\n");
    for (k, made) in scene.packed.iter().enumerate() {
        let first = scene.first_body_material(k);
        for (b, body) in made.bodies.iter().enumerate() {
            let [x, y, z] = body.center;
            let _ = writeln!(s, "{k},{b},{},{x:e},{y:e},{z:e},{:e}", first + b, body.radius);
        }
    }
    s
}

/// The run-time method choice of a scene.
pub fn method_choice(scene: &Scene) -> MethodChoice {
    let m = &scene.method;
    let scheme = match m.scheme {
        SchemeKind::Sph => SchemeChoice::Sph {
            alpha: m.av_alpha,
            beta: m.av_beta,
        },
        SchemeKind::Csph => SchemeChoice::Csph {
            riemann: match m.riemann {
                RiemannKind::Acoustic => RiemannChoice::Acoustic,
                RiemannKind::Hllc => RiemannChoice::Hllc,
            },
            order: m.order,
            limiter: m.limiter,
            correction: m.correction,
            conduction: m.conduction,
        },
    };
    MethodChoice {
        kernel: m.kernel,
        scheme,
    }
}

fn vec_of<const D: usize>(a: &[f64]) -> Vector<D> {
    Vector::<D>::from_fn(|k, _| a.get(k).copied().unwrap_or(0.0))
}

/// Everything a stepper is built from, complete: the integrator's `[method]` keys, the
/// materials, the box, the walls, the solid models and the method's optional terms. The one
/// way the method keys reach a stepper ([`Self::build`]), for the single cell and for every
/// cell of the runtime alike.
#[derive(Clone)]
pub struct StepperModels<const D: usize> {
    /// Integrator and neighbour-list parameters.
    pub config: StepperConfig,
    /// Every material's EOS.
    pub eos: Vec<EosModel>,
    /// Simulation box and periodic axes.
    pub domain: Domain<D>,
    /// Rigid walls.
    pub walls: Vec<Wall>,
    /// Solid models per material (empty for a hydrodynamic scene).
    pub solids: SolidTable,
    /// Artificial-stress ε (`method.artificial_stress`).
    pub artificial_stress: f64,
    /// The lattice spacing the artificial stress is scaled with.
    pub spacing: f64,
    /// Hourglass-control stiffness (`method.hourglass_stiffness`).
    pub hourglass_stiffness: f64,
    /// Cap of the stretch-following smoothing length (`method.stretch_h_cap`; 1: off).
    pub stretch_h_cap: f64,
    /// Whether the stretch-following kernel is anisotropic (`method.stretch_kernel`).
    pub stretch_anisotropic: bool,
}

impl<const D: usize> StepperModels<D> {
    /// A stepper for the model set `K`, `S`.
    pub fn build<K: Kernel, S: PairScheme<D>>(&self, kernel: K, scheme: S) -> Result<Stepper<D, K, S>, PhysicsError> {
        Stepper::<D, K, S>::new(
            kernel,
            scheme,
            self.config,
            self.eos.clone(),
            self.domain,
            self.walls.clone(),
        )?
        .with_solids(self.solids.clone())?
        .with_artificial_stress(self.artificial_stress, self.spacing)?
        .with_hourglass_stiffness(self.hourglass_stiffness)?
        .with_stretch_h(self.stretch_h_cap, self.stretch_anisotropic)
    }
}

/// The integrator's parameters from the scene's `[method]` keys.
pub fn stepper_config(m: &Method) -> StepperConfig {
    StepperConfig {
        eta: m.eta,
        cfl: m.cfl,
        skin: m.skin,
        pipelined_dt: m.pipelined_dt,
        skin_frame: m.skin_frame,
        density: m.density,
    }
}

/// What both drivers start from: the particle store and the stepper description (whose walls'
/// barrier strength is scaled by the fastest initial signal, `max(c + |v|)`).
pub struct Prepared<const D: usize> {
    /// Particles in scene order (ids 0..n).
    pub parts: Particles<D>,
    /// What the stepper is built from.
    pub models: StepperModels<D>,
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
    let models = StepperModels {
        config: stepper_config(m),
        eos: eos.to_vec(),
        domain,
        walls,
        solids,
        artificial_stress: m.artificial_stress,
        spacing: scene.lattice.spacing,
        hourglass_stiffness: m.hourglass_stiffness,
        stretch_h_cap: m.stretch_h_cap,
        stretch_anisotropic: m.stretch_kernel == StretchKernel::Anisotropic,
    };
    Ok(Prepared { parts, models })
}

/// The scene's walls as physics walls; `c_ref` scales the barrier strength (`A = stiffness · c_ref²`).
pub fn scene_walls(scene: &Scene, c_ref: f64) -> Vec<Wall> {
    scene
        .walls
        .iter()
        .map(|w| {
            let position = w.position.unwrap_or(match w.side {
                WallSideSpec::Min => scene.domain.min[w.axis],
                WallSideSpec::Max => scene.domain.max[w.axis],
            });
            let side = match w.side {
                WallSideSpec::Min => WallSide::Min,
                WallSideSpec::Max => WallSide::Max,
            };
            let mut wall = Wall::fixed(
                w.axis,
                side,
                position,
                w.range * scene.lattice.spacing,
                w.stiffness * c_ref * c_ref,
            );
            wall.motion = w.motion();
            wall.move_to(0.0);
            wall
        })
        .collect()
}

/// Resolves every material's EOS; errors name the file, the material and the key.
pub fn resolve_materials(loaded: &LoadedScene) -> Result<Vec<EosModel>> {
    let origin = loaded.path.display().to_string();
    loaded
        .scene
        .material_list()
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
pub fn resolve_solids(loaded: &LoadedScene, eos: &[EosModel]) -> Result<SolidTable> {
    use csph_physics::solid::SolidMaterial;
    let origin = loaded.path.display().to_string();
    let mats = loaded.scene.material_list();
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
                .map(|d| d.resolve(Some(law)))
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
    Ok(Setup::new(loaded)?.init.x.len())
}
